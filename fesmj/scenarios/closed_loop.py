"""Closed-loop scenarios: what a controller is asked to track, and for how long.

Scenarios (:data:`SCENARIOS`, ``fesmj run SCENARIO``):

- ``steps``: the paper's Fig. 6-7, steps of +-40 deg about the knee's rest (``rest_deg``, where
  the relaxed knee hangs: :func:`fesmj.reach.rest_angle_deg`): rest + 40 deg for 1-4 s, rest -
  40 deg for 6-9 s, the rest otherwise, from rest, 12 s, co-contraction at the controller's
  default xi. On the paper's knee the rest is 90 deg, so these are the paper's 130 and 50 deg
  exactly; on ``physio`` (rest about 72 deg) about 112 and 32 deg [choice, issue 26: a step
  the knee can reach and hold, taken from where it starts].
- ``onoff``: the same with xi_q = xi_h = 0, the On-Off strategy of the paper's Fig. 8 (a
  scenario may start the controller from ``ctrl.*`` settings; it never builds one).
- ``gait``: Winter's knee flexion (Fig. 9) at natural cadence, 5 strides after a 2 s entry from
  rest (``rest_deg``); ``scenario.time_scale`` slows it down.
- ``multisine``: a slow multisine of three components within 30 deg of the rest, entered from
  rest, 30 s (:mod:`fesmj.scenarios.multisine`); ``scenario.amplitude_deg`` changes its reach.
- ``reference``: any reference from a CSV file (``--reference FILE``).

May use: :mod:`fesmj.errors`, :mod:`fesmj.records`, :mod:`fesmj.scenarios.references`,
:mod:`fesmj.scenarios.multisine`.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Callable, Mapping

from fesmj.errors import InputError
from fesmj.records import parse_decimal
from fesmj.scenarios.multisine import MultisineReference
from fesmj.scenarios.references import GaitReference, StepReference, load_reference_csv

__all__ = ["TrackingScenario", "SCENARIOS", "DEFAULT_SCENARIO", "get_scenario",
           "STEP_AMPLITUDE_DEG", "PAPER_REST_DEG", "UNREACHABLE_KEY", "UNREACHABLE_CHOICES"]


@dataclasses.dataclass(frozen=True)
class TrackingScenario:
  """A named closed-loop experiment.

  Attributes:
    name, description: identification.
    reference: the reference trajectory (:mod:`fesmj.scenarios.references`).
    duration_s: simulated time (s).
    controller_overrides: ``ctrl.*`` settings the scenario starts the controller from (keys
      without the prefix; the user's ``--set ctrl.*`` apply on top): ``onoff`` sets xi = 0.
    evaluation_start_s: the RMS and max error are taken from here on (s).
    source: the CSV file of a ``reference`` scenario (else None).
  """

  name: str
  description: str
  reference: Any
  duration_s: float
  controller_overrides: tuple[tuple[str, str], ...] = ()
  evaluation_start_s: float = 0.0
  source: str | None = None

  def step_times_s(self) -> list[float]:
    steps = getattr(self.reference, "step_times_s", None)
    return steps(self.duration_s) if steps else []


#: The steps' amplitude about the rest (deg) [paper section IV: 130 and 50 deg about its 90 deg].
STEP_AMPLITUDE_DEG = 40.0
#: The paper's rest (deg, MODEL.md section 1): the shank hanging from a horizontal thigh.
PAPER_REST_DEG = 90.0


def _steps(name: str, description: str, xi: float | None,
           rest_deg: float = PAPER_REST_DEG) -> TrackingScenario:
  ctrl = () if xi is None else (("xi_q", repr(xi)), ("xi_h", repr(xi)))
  up, down = rest_deg + STEP_AMPLITUDE_DEG, rest_deg - STEP_AMPLITUDE_DEG
  reference = StepReference(holds=((1.0, 4.0, up), (6.0, 9.0, down)), base_deg=rest_deg)
  if rest_deg != PAPER_REST_DEG:
    description = (f"{description.split(':')[0]}: the steps about this knee's rest, {up:.4g} deg "
                   f"1-4 s, {down:.4g} deg 6-9 s, {rest_deg:.4g} deg otherwise"
                   + ("; co-contraction" if xi is None else " (On-Off)"))
  return TrackingScenario(name=name, description=description, reference=reference,
                          duration_s=12.0, controller_overrides=ctrl)


def _gait(reference: GaitReference) -> TrackingScenario:
  entry = "" if reference.rest_deg == PAPER_REST_DEG else f" from {reference.rest_deg:.4g} deg"
  return TrackingScenario(
      name="gait",
      description=f"Winter's knee flexion (+{reference.offset_deg:g} deg), stride "
                  f"{reference.stride_s:.3f} s (time scale {reference.time_scale:g}), "
                  f"{reference.strides} strides after a {reference.gait_start_s:g} s entry{entry}",
      reference=reference, duration_s=reference.duration_s,
      evaluation_start_s=reference.gait_start_s + reference.stride_s)


def _multisine(reference: MultisineReference) -> TrackingScenario:
  return TrackingScenario(
      name="multisine",
      description=f"a slow multisine within {reference.amplitude_deg:g} deg of the rest "
                  f"({reference.rest_deg:.4g} deg), components at "
                  f"{', '.join(f'{f:g}' for f in reference.frequencies_hz)} Hz, entered from "
                  "rest",
      reference=reference, duration_s=reference.duration_s,
      evaluation_start_s=reference.evaluation_start_s)


#: Each scenario made for a knee resting at ``rest_deg`` (deg; default the paper's 90).
SCENARIOS: dict[str, Callable[..., TrackingScenario]] = {
    "steps": lambda rest_deg=PAPER_REST_DEG: _steps(
        "steps", "paper Fig. 6-7: 130 deg 1-4 s, 50 deg 6-9 s, 90 deg otherwise; "
        "co-contraction", None, rest_deg),
    "onoff": lambda rest_deg=PAPER_REST_DEG: _steps(
        "onoff", "paper Fig. 8: the steps with xi_q = xi_h = 0 (On-Off)", 0.0, rest_deg),
    "gait": lambda rest_deg=PAPER_REST_DEG: _gait(GaitReference(rest_deg=rest_deg)),
    "multisine": lambda rest_deg=PAPER_REST_DEG: _multisine(
        MultisineReference(rest_deg=rest_deg)),
}
DEFAULT_SCENARIO = "steps"
GAIT_KEYS = ("time_scale", "strides", "offset_deg")
#: ``scenario.unreachable=run`` runs a reference outside the knee's reachable range anyway
#: (default ``refuse``: one line naming the angle and the range, :mod:`fesmj.reach`).
UNREACHABLE_KEY = "unreachable"
UNREACHABLE_CHOICES = ("refuse", "run")


def get_scenario(name: str | None, overrides: Mapping[str, Any] | None = None, *,
                 reference_csv: str | Path | None = None,
                 angle_range_deg: tuple[float, float] = (0.0, 150.0),
                 rest_deg: float = PAPER_REST_DEG) -> TrackingScenario:
  """Builds scenario ``name`` (or the CSV ``reference_csv``) with ``scenario.*`` overrides, for
  a knee resting at ``rest_deg`` (deg: the steps are about it, the gait enters from it).

  Overrides (keys without the prefix): ``duration_s`` for any scenario; ``time_scale``,
  ``strides`` and ``offset_deg`` for ``gait``; ``amplitude_deg`` for ``multisine``;
  ``unreachable`` is not the scenario's (the run reads it, :data:`UNREACHABLE_KEY`) and is
  ignored here.
  """
  overrides = dict(overrides or {})
  if reference_csv is not None:
    if name not in (None, "reference"):
      raise InputError("--reference", str(reference_csv),
                       f"either a scenario name or --reference, not both (got {name!r})")
    ref = load_reference_csv(reference_csv, angle_range_deg=angle_range_deg)
    scen = TrackingScenario(name="reference", description=f"reference from {reference_csv}",
                            reference=ref, duration_s=ref.duration_s,
                            source=str(reference_csv))
  else:
    name = name or DEFAULT_SCENARIO
    if name == "reference":
      raise InputError("scenario", name, "the reference scenario needs --reference FILE")
    if name not in SCENARIOS:
      raise InputError("scenario", name,
                       f"one of {', '.join(SCENARIOS)}, or --reference FILE.csv")
    if name == "gait":
      gait = {}
      for key in GAIT_KEYS:
        if key in overrides:
          raw = overrides.pop(key)
          gait[key] = _number(f"scenario.{key}", raw, integer=(key == "strides"))
      scen = (_gait(GaitReference(**gait, rest_deg=rest_deg)) if gait
              else SCENARIOS[name](rest_deg))
    elif name == "multisine" and "amplitude_deg" in overrides:
      amplitude = _number("scenario.amplitude_deg", overrides.pop("amplitude_deg"))
      scen = _multisine(MultisineReference(rest_deg=rest_deg, amplitude_deg=amplitude))
    else:
      scen = SCENARIOS[name](rest_deg)
  if "duration_s" in overrides:
    value = _number("scenario.duration_s", overrides.pop("duration_s"))
    scen = dataclasses.replace(scen, duration_s=value)
  overrides.pop(UNREACHABLE_KEY, None)
  if overrides:
    key = next(iter(overrides))
    allowed = ["duration_s", UNREACHABLE_KEY] + (list(GAIT_KEYS) if scen.name == "gait" else [])
    allowed += ["amplitude_deg"] if scen.name == "multisine" else []
    raise InputError(f"scenario.{key}", overrides[key],
                     f"a key of scenario {scen.name}: scenario.{', scenario.'.join(allowed)}")
  return scen


def _number(field: str, raw: Any, integer: bool = False) -> float | int:
  if isinstance(raw, str):  # a plain decimal: "1_0" is not read as 10
    value = parse_decimal(raw, field)
  else:
    try:
      value = float(raw)
    except (TypeError, ValueError):
      raise InputError(field, raw, "a number") from None
  if not math.isfinite(value) or value <= 0:
    raise InputError(field, raw, "a finite number > 0")
  if integer:
    if value != int(value):
      raise InputError(field, raw, "a whole number >= 1")
    return int(value)
  return value
