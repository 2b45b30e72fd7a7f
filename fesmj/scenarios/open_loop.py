"""Open-loop stimulation scenarios for checking the MuJoCo model against the analytic twin.

A scenario is a set of current segments per muscle: each segment ramps linearly from
``level_start`` to ``level_end`` (fractions of the muscle's amplitude) over ``[t_start, t_end)``;
outside every segment the muscle is off. Amplitudes are chosen so that the paper body stays
well inside the 0-150 deg range (the analytic twin has no joint-limit model): with the default
recruitment (20 mA threshold, 150 mA saturation at 300 us), 50 mA on the quadriceps holds the
paper shank near 45 deg and 32 mA on the hamstrings near 125 deg.

A scenario starts at rest (90 deg, the shank hanging, muscles relaxed) unless it says
``initial_angle_deg``: ``pendulum``, the leg-drop (pendulum) test, releases the relaxed leg from
full extension (0 deg) with no stimulation, and lasts 10 s, past the published trace's 8.5 s
of oscillations (``fesmj/data/validation/leg_drop.csv``). It is meant for a knee with a passive
moment (``--set joint.passive_moment=riener1999``, ``--preset physio``); without one only
gravity and the damping act, and a shank heavier than the paper's (``winter``) swings past the
150 deg limit. ``fatigue`` runs Bickel et al. 2004's contraction count and duty cycle on the
free knee, then rests and tests recovery; it is meant for a knee with fatigue (``--preset
physio``), and its peak force per contraction is read from ``comparison.csv``.

May use: :mod:`fesmj.errors`, :mod:`fesmj.records`, :mod:`fesmj.stimulator`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

from fesmj.errors import InputError
from fesmj.records import parse_decimal
from fesmj.stimulator import StimulationCommand
from fesmj.stimulator import StimulationParams

__all__ = ["Segment", "OpenLoopScenario", "SCENARIOS", "DEFAULT_SCENARIO", "get_scenario",
           "FATIGUE_CONTRACTIONS"]

#: Contractions of the ``fatigue`` scenario: Bickel et al. 2004's protocol (J Rehabil Res Dev
#: 41:33; fesmj/data/validation/fatigue.csv).
FATIGUE_CONTRACTIONS = 180


@dataclasses.dataclass(frozen=True)
class Segment:
  """One stimulation segment of one muscle (``"q"`` or ``"h"``); times in s, levels in [0, 1]."""

  muscle: str
  t_start: float
  t_end: float
  level_start: float = 1.0
  level_end: float = 1.0

  def level(self, t: float) -> float:
    if not self.t_start <= t < self.t_end:
      return 0.0
    frac = (t - self.t_start) / (self.t_end - self.t_start)
    return self.level_start + (self.level_end - self.level_start) * frac


@dataclasses.dataclass(frozen=True)
class OpenLoopScenario:
  """A named open-loop stimulation pattern.

  Attributes:
    name, description: identification.
    duration_s: default simulated time (s).
    quad_ma, ham_ma: current amplitudes of quadriceps and hamstrings (mA).
    segments: the current segments.
    pulse_width_us: pulse width of every command (us): the stimulator's
      ``stim.pulse_width_us``, filled in by :meth:`resolved` (None until then); not a setting of
      the scenario.
    control_period_s: how often the stimulator takes a new command (s); the command is held
      in between. 1 ms: a stimulator updated at 1 kHz, a multiple of the 1e-4 s step.
    initial_angle_deg: knee flexion the run starts from at rest (deg, velocity 0, muscles
      relaxed); None: the rest posture, 90 deg. Must lie in the joint range (checked by
      :meth:`check_initial_angle`).
  """

  name: str
  description: str
  duration_s: float
  quad_ma: float
  ham_ma: float
  segments: tuple[Segment, ...]
  pulse_width_us: float | None = None
  control_period_s: float = 1e-3
  initial_angle_deg: float | None = None

  def command(self, t: float) -> StimulationCommand:
    """The stimulation command at time ``t`` (s)."""
    q = sum(s.level(t) for s in self.segments if s.muscle == "q")
    h = sum(s.level(t) for s in self.segments if s.muscle == "h")
    return StimulationCommand(current_q_ma=q * self.quad_ma, current_h_ma=h * self.ham_ma,
                              pulse_width_us=self.pulse_width_us)

  def resolved(self, stim: StimulationParams) -> "OpenLoopScenario":
    """This scenario with the stimulator's pulse width ``stim.pulse_width_us``, then checked.

    A scenario given another pulse width is refused: the stimulator's is the run's one setting.
    """
    if self.pulse_width_us not in (None, stim.pulse_width_us):
      raise InputError("scenario.pulse_width_us", self.pulse_width_us,
                       f"unset (None): every command takes stim.pulse_width_us = "
                       f"{stim.pulse_width_us:g} us, the stimulator's pulse width")
    scen = dataclasses.replace(self, pulse_width_us=stim.pulse_width_us)
    scen.check(stim)
    return scen

  def check(self, stim: StimulationParams) -> None:
    """Raises :class:`InputError` if an amplitude exceeds the stimulator's I_max."""
    for name in ("quad_ma", "ham_ma"):
      value = getattr(self, name)
      if not (isinstance(value, (int, float)) and 0.0 <= value <= stim.max_current_ma):
        raise InputError(f"scenario.{name}", value,
                         f"0 <= I <= stim.max_current_ma = {stim.max_current_ma:g} mA (scenario "
                         f"{self.name}'s amplitude: lower it with --set scenario.{name}=..., or "
                         "raise stim.max_current_ma)")

  def check_initial_angle(self, range_deg: tuple[float, float]) -> float:
    """The initial knee flexion (deg; 90 unless set), refused outside ``range_deg`` (the joint
    range, deg)."""
    angle = 90.0 if self.initial_angle_deg is None else self.initial_angle_deg
    lo, hi = range_deg
    if not (math.isfinite(angle) and lo <= angle <= hi):
      raise InputError("scenario.initial_angle_deg", angle,
                       f"within the joint range [{lo:g}, {hi:g}] deg (joint.range_min_deg, "
                       "joint.range_max_deg)")
    return angle

  def with_overrides(self, overrides: Mapping[str, Any]) -> "OpenLoopScenario":
    """A copy with ``quad_ma``, ``ham_ma``, ``duration_s``, ``control_period_s`` or
    ``initial_angle_deg`` changed (the pulse width is the stimulator's:
    ``stim.pulse_width_us``)."""
    allowed = ("quad_ma", "ham_ma", "duration_s", "control_period_s", "initial_angle_deg")
    changes = {}
    for key, raw in overrides.items():
      if key == "pulse_width_us":
        raise InputError("scenario.pulse_width_us", raw,
                         "no scenario key: set stim.pulse_width_us, the stimulator's pulse width "
                         "(one setting for every command of the run)")
      if key not in allowed:
        raise InputError(f"scenario.{key}", raw, f"one of scenario.{', scenario.'.join(allowed)}")
      if isinstance(raw, str):  # a plain decimal: "0_5" is not read as 5
        value = parse_decimal(raw, f"scenario.{key}")
      else:
        try:
          value = float(raw)
        except (TypeError, ValueError):
          raise InputError(f"scenario.{key}", raw, "a number") from None
      if value != value:
        raise InputError(f"scenario.{key}", raw, "a number, not NaN")
      changes[key] = value
    return dataclasses.replace(self, **changes)


SCENARIOS: dict[str, OpenLoopScenario] = {s.name: s for s in (
    OpenLoopScenario(
        name="alternating",
        description="quadriceps 0.5-1.5 s, hamstrings 2.0-3.0 s, quadriceps 3.5-4.5 s",
        duration_s=5.0, quad_ma=50.0, ham_ma=32.0,
        segments=(Segment("q", 0.5, 1.5), Segment("h", 2.0, 3.0), Segment("q", 3.5, 4.5))),
    OpenLoopScenario(
        name="quad_burst",
        description="one quadriceps burst 0.5-2.5 s, then relaxation",
        duration_s=5.0, quad_ma=50.0, ham_ma=0.0, segments=(Segment("q", 0.5, 2.5),)),
    OpenLoopScenario(
        name="ramp",
        description="quadriceps current ramp 0 to 60 mA over 0.5-4.5 s, then off",
        duration_s=5.0, quad_ma=60.0, ham_ma=0.0,
        segments=(Segment("q", 0.5, 4.5, level_start=0.0, level_end=1.0),)),
    OpenLoopScenario(
        name="fatigue",
        description="fatigue protocol on the free knee: 180 quadriceps contractions of 0.35 s "
                    "every 0.7 s (Bickel et al. 2004's count and 50 % duty cycle, at the "
                    "stimulator's pulse rate), 60 s of rest, 3 test contractions",
        duration_s=FATIGUE_CONTRACTIONS * 0.7 + 60.0 + 3 * 0.7, quad_ma=36.0, ham_ma=0.0,
        segments=tuple(Segment("q", 0.7 * k, 0.7 * k + 0.35)
                       for k in range(FATIGUE_CONTRACTIONS))
        + tuple(Segment("q", FATIGUE_CONTRACTIONS * 0.7 + 60.0 + 0.7 * k,
                        FATIGUE_CONTRACTIONS * 0.7 + 60.0 + 0.7 * k + 0.35) for k in range(3))),
    OpenLoopScenario(
        name="pendulum",
        description="leg-drop test: the relaxed leg released from full extension (0 deg), "
                    "no stimulation",
        duration_s=10.0, quad_ma=0.0, ham_ma=0.0, segments=(), initial_angle_deg=0.0),
)}
DEFAULT_SCENARIO = "alternating"


def get_scenario(name: str) -> OpenLoopScenario:
  """The scenario called ``name``; :class:`InputError` listing the names otherwise."""
  try:
    return SCENARIOS[name]
  except KeyError:
    raise InputError("scenario", name, f"one of {', '.join(SCENARIOS)}") from None
