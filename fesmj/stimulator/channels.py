"""A stimulation as the channel records a stimulator update takes, and back.

The channel records have the shape of s2mLab's ``pyScienceMode`` (the Python interface of the
RehaStim 2 and P24; not a dependency): a stimulation is a list of :class:`Channel` records
(mode, channel number, amplitude in mA, pulse width in us), updated once per pulse, as
``Rehastim2.start_stimulation(upd_list_channels=...)`` takes them. :func:`channels_of` maps a
fesmj command to that list (quadriceps on channel 1, hamstrings on channel 2) and
:func:`command_of` maps it back, so a controller written for fesmj can later drive the device:
each pulse, send ``channels_of(controller(...))`` to ``start_stimulation``.

Units: currents (amplitudes) in mA, pulse widths in us.

May use: :mod:`fesmj.errors`, :mod:`fesmj.stimulator.params`.
"""

from __future__ import annotations

import dataclasses
import enum
import math

from fesmj.errors import InputError
from fesmj.stimulator.params import StimulationCommand

__all__ = ["ChannelMode", "Channel", "QUADRICEPS_CHANNEL", "HAMSTRINGS_CHANNEL", "channels_of",
           "command_of"]


class ChannelMode(enum.Enum):
  """pyScienceMode's channel modes (``Modes``): one pulse, or two or three in quick succession
  per period. fesmj simulates single pulses."""

  SINGLE = "SINGLE"
  DOUBLET = "DOUBLET"
  TRIPLET = "TRIPLET"


@dataclasses.dataclass(frozen=True)
class Channel:
  """One output channel's setting, shaped as pyScienceMode's ``Channel(mode, no_channel,
  amplitude, pulse_width, name)``: amplitude in mA, pulse width in us, channel numbers from 1."""

  mode: ChannelMode = ChannelMode.SINGLE
  no_channel: int = 1
  amplitude: float = 0.0
  pulse_width: float = 0.0
  name: str = ""


#: Channels fesmj's two muscles use (pyScienceMode numbers channels from 1).
QUADRICEPS_CHANNEL, HAMSTRINGS_CHANNEL = 1, 2


def channels_of(command) -> list[Channel]:
  """A :class:`StimulationCommand` as the channel list a pyScienceMode update
  takes (quadriceps on channel 1, hamstrings on channel 2, single pulses)."""
  return [Channel(ChannelMode.SINGLE, QUADRICEPS_CHANNEL, float(command.current_q_ma),
                  float(command.pulse_width_us), "quadriceps"),
          Channel(ChannelMode.SINGLE, HAMSTRINGS_CHANNEL, float(command.current_h_ma),
                  float(command.pulse_width_us), "hamstrings")]


def command_of(channels):
  """The :class:`StimulationCommand` of a channel list (channels 1 and 2; a
  missing channel is off). The two channels must share one pulse width, as fesmj's runs do."""
  by_number = {c.no_channel: c for c in channels}
  q, h = by_number.get(QUADRICEPS_CHANNEL), by_number.get(HAMSTRINGS_CHANNEL)
  widths = {c.pulse_width for c in (q, h) if c is not None and c.amplitude > 0}
  if len(widths) > 1:
    raise InputError("channels.pulse_width", sorted(widths), "one pulse width for both channels")
  pw = widths.pop() if widths else next((c.pulse_width for c in (q, h) if c is not None), 0.0)
  if not (math.isfinite(pw) and pw > 0):
    raise InputError("channels.pulse_width", pw, "a pulse width > 0 us")
  return StimulationCommand(current_q_ma=q.amplitude if q else 0.0,
                            current_h_ma=h.amplitude if h else 0.0, pulse_width_us=pw)
