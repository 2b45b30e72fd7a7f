"""Stimulator devices: what stands between a controller's command and the muscle.

A device takes one command per pulse. The ``ideal`` stimulator (the paper's, and fesmj's
default) applies any current and pulse width at once, at every control instant. A real device
(:data:`DEVICES`: Hasomed's RehaStim 2 and RehaMove 3) has a pulse clock at
``stim.frequency_hz``: a command reaches it ``stim.command_latency_s`` after it was sent, takes
effect at the next pulse onset, and is delivered on the device's grid (current and pulse-width
resolution) within its range. A command outside the range is clipped to it and counted, never
delivered as asked (the run's ``clipped_commands``). The per-step arithmetic is in
:mod:`fesmj.loop.delivery`; :func:`deliverable` is its one rule for a value.

The pyScienceMode channel records a device update takes are in :mod:`fesmj.stimulator.channels`.

Units: currents in mA, pulse widths in us, frequencies in Hz, latency in s.

May use: :mod:`fesmj.errors`.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Any

from fesmj.errors import InputError

__all__ = ["StimulatorDevice", "DeviceProfile", "DEVICES", "device_profile", "deliverable",
           "device_defaults", "check_device_settings"]


class StimulatorDevice(enum.Enum):
  """Which stimulator delivers the commands (``--stimulator NAME``, ``stim.device``)."""

  IDEAL = "ideal"          # any value, at once, at every control instant (the paper)
  REHASTIM2 = "rehastim2"  # Hasomed RehaStim 2, ScienceMode 2 channel-list mode
  REHAMOVE3 = "rehamove3"  # Hasomed RehaMove 3, ScienceMode 3/4 low-level mode


@dataclasses.dataclass(frozen=True)
class DeviceProfile:
  """What a stimulator can deliver, each figure with its source (``sources``, keyed by field).

  Attributes:
    name: the device (``stim.device``).
    channels: independent output channels (fesmj uses two: quadriceps, hamstrings).
    current_max_ma, current_step_ma: current range [0, max] (mA) and its resolution (mA).
    pulse_width_min_us, pulse_width_max_us, pulse_width_step_us: pulse-width range (us) and its
      resolution (us).
    frequency_min_hz, frequency_max_hz: pulse-rate range of one channel (Hz).
    command_latency_s: time from sending a command to the device holding it (s).
  """

  name: str
  channels: int
  current_max_ma: float
  current_step_ma: float
  pulse_width_min_us: float
  pulse_width_max_us: float
  pulse_width_step_us: float
  frequency_min_hz: float
  frequency_max_hz: float
  command_latency_s: float
  sources: tuple[tuple[str, str], ...] = ()

  def source(self, field: str) -> str:
    return dict(self.sources).get(field, "")

  def rows(self) -> list[tuple[str, float, str, str]]:
    """(field, value, unit, source) of every figure (for ``fesmj list --profiles``)."""
    units = dict(channels="-", current_max_ma="mA", current_step_ma="mA",
                 pulse_width_min_us="us", pulse_width_max_us="us", pulse_width_step_us="us",
                 frequency_min_hz="Hz", frequency_max_hz="Hz", command_latency_s="s")
    return [(name, getattr(self, name), unit, self.source(name)) for name, unit in units.items()]


_SM2 = "Hasomed ScienceMode 2 protocol description v1.24 (2012)"
_PYSM = "s2mLab pyScienceMode 66b8454"
_SM3 = "Hasomed ScienceMode3 README (RehaMove 3 specification)"

#: The device profiles, from the devices' public interfaces; ``sources`` gives each figure's.
DEVICES: dict[StimulatorDevice, DeviceProfile] = {
    StimulatorDevice.REHASTIM2: DeviceProfile(
        name="rehastim2", channels=8, current_max_ma=130.0, current_step_ma=2.0,
        pulse_width_min_us=20.0, pulse_width_max_us=500.0, pulse_width_step_us=1.0,
        frequency_min_hz=1000.0 / 1025.0, frequency_max_hz=125.0, command_latency_s=0.02,
        sources=(
            ("channels", f"[device] 8 (two current sources of 4 outputs), {_SM2} sec. 1.2"),
            ("current_max_ma", f"[device] 0-130 mA, {_SM2} p. 18 (StartChannelListMode); "
                               f"pyScienceMode checks 0-130 ({_PYSM} channel.py)"),
            ("current_step_ma", "[device] 2 mA: '0-130 mA in 65 steps' (RehaStim 2 user manual "
                                "2.5c, 2021, sec. 4.1); Hasomed's ScienceMode2 README gives "
                                "'0-126 mA (2 mA steps)' at 1 kOhm"),
            ("pulse_width_min_us", f"[device] 20 us ('if pw < 20 then pw = 20'), {_SM2} p. 18"),
            ("pulse_width_max_us", f"[device] 500 us, {_SM2} p. 18; {_PYSM} checks 0-500"),
            ("pulse_width_step_us", "[device] 1 us (ScienceMode2 README)"),
            ("frequency_min_hz", f"[device] main stimulation interval up to 1025 ms, {_SM2} "
                                 "p. 17; pyScienceMode check_stimulation_interval [8, 1025] ms"),
            ("frequency_max_hz", f"[device] interval from 8 ms ('minimum main stimulation "
                                 f"interval is 8 ms'), {_SM2} p. 17; 1-50 Hz when all 8 "
                                 "channels are used (ibid. Table 1)"),
            ("command_latency_s", "[device] 20 ms: 'latency in the execution of stim. commands: "
                                  f"10-24 ms' (ScienceMode2 README); average response < 20 ms "
                                  f"({_SM2} Table 7)"),
        )),
    StimulatorDevice.REHAMOVE3: DeviceProfile(
        name="rehamove3", channels=4, current_max_ma=130.0, current_step_ma=0.5,
        pulse_width_min_us=10.0, pulse_width_max_us=500.0, pulse_width_step_us=1.0,
        frequency_min_hz=1000.0 / 16383.0, frequency_max_hz=500.0, command_latency_s=0.001,
        sources=(
            ("channels", f"[device] 4, {_SM3}"),
            ("current_max_ma", f"[device] 0-130 mA at 1 kOhm, {_SM3}"),
            ("current_step_ma", f"[device] 0.5 mA, {_SM3}; ScienceMode 4 C library "
                                "smpt_definitions_data_types.h (Smpt_point.current)"),
            ("pulse_width_min_us", f"[device] 10 us ('0; 10-65520 us'), {_SM3}"),
            ("pulse_width_max_us", "[choice] 500 us, fesmj's hard bound STIM_MAX_PULSE_WIDTH_US "
                                   f"(the device allows 65520 us, {_SM3})"),
            ("pulse_width_step_us", f"[device] 1 us, {_SM3}"),
            ("frequency_min_hz", "[device] channel period up to 16383 ms, ScienceMode 4 C "
                                 "library smpt_ml_definitions_data_types.h"),
            ("frequency_max_hz", f"[device] 'up to 500 Hz using 4 channels', {_SM3}"),
            ("command_latency_s", f"[device] 'latency in the execution of stim. commands: 1 ms', "
                                  f"{_SM3} (the maker's figure, not a measurement); low-level "
                                  "mode takes one command per pulse (smpt_ll_client.h)"),
        )),
}


def device_profile(device: StimulatorDevice) -> DeviceProfile | None:
  """The profile of ``device``, None for the ideal stimulator."""
  return DEVICES.get(device)


def deliverable(value: float, hi: float, step: float) -> tuple[float, bool]:
  """(delivered, clipped) of one commanded value on a device with range [0, ``hi``] and
  resolution ``step`` (> 0; 0 means no grid).

  The value is clipped into the range (``clipped`` True when that changed it), then rounded to
  the nearest grid point, half up (``floor(v / step + 0.5)``, the same operations in Python and
  compiled code), never above the range's last grid point.
  """
  clipped = False
  v = value
  if v < 0.0:
    v, clipped = 0.0, True
  elif v > hi:
    v, clipped = hi, True
  if step > 0.0:
    n = math.floor(v / step + 0.5)
    if n * step > hi:
      n = math.floor(hi / step)
    v = n * step
  return v, clipped


def device_defaults(device: StimulatorDevice) -> dict[str, Any]:
  """The stimulation settings a device brings [device]: pulse-train chemical input (a device
  sends pulses), its command latency, and its largest current as I_max (the controllers scale
  to what the device delivers). Empty for the ideal stimulator."""
  profile = device_profile(device)
  if profile is None:
    return {}
  return dict(mode="pulse_train", command_latency_s=profile.command_latency_s,
              max_current_ma=profile.current_max_ma)


def check_device_settings(stim) -> None:
  """Raises InputError (naming the field) unless the device settings of a
  :class:`~fesmj.stimulator.StimulationParams` lie within what its device allows."""
  profile = stim.profile
  if profile is None:
    return
  name = profile.name
  checks = (
      ("frequency_hz", stim.frequency_hz, profile.frequency_min_hz, profile.frequency_max_hz,
       "Hz", "frequency_min_hz", "frequency_max_hz"),
      ("pulse_width_us", stim.pulse_width_us, profile.pulse_width_min_us,
       profile.pulse_width_max_us, "us", "pulse_width_min_us", "pulse_width_max_us"),
      ("max_current_ma", stim.max_current_ma, 0.0, profile.current_max_ma, "mA",
       "current_max_ma", "current_max_ma"))
  for field, value, lo, hi, unit, lo_source, hi_source in checks:
    if not lo <= value <= hi:
      source = profile.source(lo_source if value < lo else hi_source)
      raise InputError(f"stim.{field}", value, f"{lo:g} to {hi:g} {unit}: the range of the "
                       f"{name} (stim.device={name}; {source})")
