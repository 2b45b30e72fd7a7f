"""The options of ``fesmj/KneeFES-v0`` (:class:`EnvOptions`) and the env's fixed choices: the
default physics step and control period, the MuJoCo state recorded and the inputs set per step.

May use: :mod:`fesmj.errors`, mujoco.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Any

import mujoco
import numpy as np

from fesmj.errors import InputError

#: The scenario of an env without ``scenario`` or ``reference_csv``: the paper's steps.
DEFAULT_SCENARIO = "steps"

__all__ = ["EnvOptions", "DEFAULT_TIMESTEP_S", "DEFAULT_CONTROL_PERIOD_S", "RECORD_SPEC",
           "CONTROL_SPEC", "VELOCITY_BOUND_RAD_S", "MAX_PREVIEW"]

#: The env's default physics step (s) [choice]: RK4 at 2 ms, MyoSuite's step (its elbow env: 10 x
#: 2 ms an env step). A physics step costs what MuJoCo's RK4 costs, about 7 us on this machine
#: whatever the callbacks do, so the step count decides an env step's cost: at 1 ms the default
#: env was slower than MyoSuite's under random actions with resets (issue 22). What 2 ms costs
#: in accuracy against the MJCF's 1e-4 s (an open-loop replay's largest angle difference, the
#: closed loop's RMS error) and both speeds are on docs/envs.md (scripts/env_docs.py). Delays
#: round to whole steps (fesmj.sensors.latency_steps): the clinical profile's 31 ms EMD acts
#: after 32 ms, its 20 ms latency exactly; set ``timestep_s=1e-3`` (or 1e-4) where that matters.
DEFAULT_TIMESTEP_S = 2e-3
#: One env step with the ideal stimulator (s) [choice]: 20 ms, a 50 Hz stimulation rate within
#: the RehaStim 2's 1-50 Hz range (pyScienceMode's documentation) and MyoSuite's env step
#: (10 x 2 ms).
#: With a device, one env step is one of its pulses (its period).
DEFAULT_CONTROL_PERIOD_S = 0.02
#: MuJoCo state recorded after every physics step, and the inputs set before each.
RECORD_SPEC = int(mujoco.mjtState.mjSTATE_TIME | mujoco.mjtState.mjSTATE_QPOS
                  | mujoco.mjtState.mjSTATE_QVEL | mujoco.mjtState.mjSTATE_ACT)
CONTROL_SPEC = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_USERDATA)
#: Bound of the velocity entries of the observation (rad/s) [choice]: 30 rad/s, above the
#: knee's fastest swing in gait (about 7 rad/s, Winter) and the MJCF's range over a pulse.
VELOCITY_BOUND_RAD_S = 30.0
#: Most future reference samples an observation previews [choice]: 1,000 control instants, 20 s
#: ahead at the default 20 ms period (longer than the 12 s steps scenario; past the reference's
#: end the preview repeats its last value), so that ``preview`` cannot size an array from a
#: mistyped number.
MAX_PREVIEW = 1000


def _number(options, field: str, integer: bool = False, zero: bool = False,
            below: float | None = None, at_most: float | None = None) -> None:
  """Checks option ``field`` (any real number, NumPy's included; a whole number where
  ``integer``) and stores it as a Python int or float, or raises InputError naming it."""
  value = getattr(options, field)
  ok = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
  if ok:
    number = float(value)
    ok = (math.isfinite(number) and (number >= 0 if zero else number > 0)
          and (not integer or number.is_integer())
          and (below is None or number < below) and (at_most is None or number <= at_most))
  if not ok:
    kind = "a whole number" if integer else "a finite number"
    bounds = ">= 0" if zero else "> 0"
    bounds += f" and < {below:g}" if below is not None else ""
    bounds += f" and <= {at_most:g}" if at_most is not None else ""
    raise InputError(field, value, f"{kind} {bounds}")
  object.__setattr__(options, field, int(number) if integer else number)


def _angle_range(value) -> tuple[float, float]:
  """``safety_range_deg`` as (low, high) Python floats, or the InputError naming it."""
  ok = isinstance(value, (tuple, list)) and len(value) == 2 and all(
      isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) for v in value)
  if ok:
    low, high = float(value[0]), float(value[1])
    ok = math.isfinite(low) and math.isfinite(high) and low < high
  if not ok:
    raise InputError("safety_range_deg", value, "None (no angle terminates) or (low, high): two "
                     "finite angles in deg, low < high")
  return low, high


@dataclasses.dataclass(frozen=True)
class EnvOptions:
  """The options of ``gymnasium.make("fesmj/KneeFES-v0", **options)``.

  Attributes:
    scenario: a tracking scenario (``steps``, ``onoff``, ``gait``) whose reference the knee
      tracks and whose duration is the time limit (truncation); None: ``steps``, or the CSV of
      ``reference_csv`` when that is given.
    reference_csv: a CSV ``time_s,angle_deg`` to track instead (``fesmj run --reference``).
    profile, preset, device, sensor: as ``fesmj run --profile/--preset/--stimulator/--sensor``
      (None: the profile's or fesmj's defaults; ``paper`` preset, ideal loop).
    fatigue: True turns Riener's fatigue on in both muscles, False off, None as the preset.
    randomize: domain randomisation: each reset draws every parameter of the sweep
      (:data:`fesmj.sweep.config.PARAMETERS`) uniformly within +-``randomize`` of its value, as
      ``fesmj sweep --uncertainty`` does, from the env's seeded generator; 0 keeps the plant.
    timestep_s, integrator: the physics step (s) and MuJoCo integrator (None: the MJCF's RK4).
    control_period_s: one env step (s); None: one pulse with a device, else
      :data:`DEFAULT_CONTROL_PERIOD_S`. A whole number of physics steps.
    budget_s: the policy's computation budget (s), from 0 to one env step: the action chosen
      from the observation at an env step is sent that long after it and delivered after the
      device's latency (:mod:`fesmj.loop.delivery`, as ``ctrl.budget_s`` for ``fesmj run``); 0
      (the default) as before: the action acts at the observation's instant.
    preview: how many future reference samples (at the next control instants) are observed,
      0 to :data:`MAX_PREVIEW`.
    pulse_width_action: a third action entry sets the pulse width (a device's range; the
      ideal stimulator's is 0 to its ``stim.pulse_width_us``).
    observe_state: also observe fatigue, forces and the true knee state (hidden by default).
    error_scale_deg, charge_weight: the reward's sigma (deg) and w (module docstring).
    safety_range_deg: an opt-in safety range (low, high) of the knee angle (deg): leaving it at
      any physics step terminates the episode (``info["left_range"]``). None (the default): no
      angle terminates; at the end of its joint range the knee rests on the joint's stop, which
      MuJoCo's joint limit holds, a normal state of a knee. Divergence always terminates.
    overrides: more ``--set KEY=VALUE`` pairs (a plant field, ``stim.*``, ``sensor.*``). As on
      the command line (``fesmj run --sensor imu --set sensor.kind=goniometer``), a pair wins
      over the option that stands for the same key: ``device`` (``stim.device``), ``sensor``
      (``sensor.kind``), ``fatigue`` (``quadriceps.fatigue.model``,
      ``hamstrings.fatigue.model``).
  """

  scenario: str | None = None
  reference_csv: str | None = None
  profile: str | None = None
  preset: str | None = None
  device: str | None = None
  sensor: str | None = None
  fatigue: bool | None = None
  randomize: float = 0.0
  timestep_s: float = DEFAULT_TIMESTEP_S
  integrator: str | None = None
  control_period_s: float | None = None
  budget_s: float = 0.0
  preview: int = 5
  pulse_width_action: bool = False
  observe_state: bool = False
  error_scale_deg: float = 10.0
  charge_weight: float = 0.1
  safety_range_deg: tuple[float, float] | None = None
  overrides: tuple[tuple[str, str], ...] = ()

  def __post_init__(self):
    for name in ("fatigue",):
      value = getattr(self, name)
      if value is not None and not isinstance(value, bool):
        raise InputError(name, value, "True, False or None (the preset's)")
    for name in ("pulse_width_action", "observe_state"):
      if not isinstance(getattr(self, name), bool):
        raise InputError(name, getattr(self, name), "True or False")
    _number(self, "randomize", zero=True, below=1.0)
    _number(self, "timestep_s")
    if self.control_period_s is not None:
      _number(self, "control_period_s")
    _number(self, "budget_s", zero=True)
    _number(self, "preview", integer=True, zero=True, at_most=MAX_PREVIEW)
    _number(self, "error_scale_deg")
    _number(self, "charge_weight", zero=True, at_most=1.0)  # keeps the reward within [0, 1]
    if self.safety_range_deg is not None:
      object.__setattr__(self, "safety_range_deg", _angle_range(self.safety_range_deg))
    if self.scenario is None and self.reference_csv is None:
      object.__setattr__(self, "scenario", DEFAULT_SCENARIO)
    pairs = self.overrides
    if isinstance(pairs, dict):
      object.__setattr__(self, "overrides", tuple((str(k), str(v)) for k, v in pairs.items()))
    elif not (isinstance(pairs, tuple) and all(isinstance(p, tuple) and len(p) == 2
                                                for p in pairs)):
      raise InputError("overrides", pairs, "a dict or tuple of (KEY, VALUE) pairs (--set)")
    for key, value in self.overrides:
      if str(key).startswith(("ctrl.", "model.")):
        raise InputError(f"overrides {key}", value, "a plant field, stim.* or sensor.*: the "
                         "policy is the env's controller (no ctrl.* or model.* setting)")

  @classmethod
  def from_kwargs(cls, kwargs: dict[str, Any]) -> "EnvOptions":
    """The options of ``gymnasium.make``'s keyword arguments; an unknown one is an error naming
    the known ones."""
    names = [f.name for f in dataclasses.fields(cls)]
    for key in kwargs:
      if key not in names:
        raise InputError(key, kwargs[key], f"an option of fesmj/KneeFES-v0: {', '.join(names)}")
    return cls(**kwargs)

  def run_overrides(self) -> dict[str, str]:
    """The dotted ``--set`` pairs these options stand for: ``device``, ``sensor`` and
    ``fatigue`` as their keys in front, then ``overrides``, so that an explicit pair of the same
    key wins, as ``fesmj run``'s ``--set`` wins over ``--stimulator`` and ``--sensor``
    (:func:`fesmj.cli.options.loop_overrides`)."""
    front = {}
    if self.device is not None:
      front["stim.device"] = str(self.device)
    if self.sensor is not None:
      front["sensor.kind"] = str(self.sensor)
    if self.fatigue is not None:
      for muscle in ("quadriceps", "hamstrings"):
        front[f"{muscle}.fatigue.model"] = "riener" if self.fatigue else "none"
    return {**front, **dict(self.overrides)}
