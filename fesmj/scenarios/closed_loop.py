"""Closed-loop scenarios: what a controller is asked to track, and for how long.

Scenarios (:data:`SCENARIOS`, ``fesmj run SCENARIO``):

- ``steps``: the paper's Fig. 6-7 (130 deg for 1-4 s, 50 deg for 6-9 s, 90 deg otherwise, from
  rest), 12 s, co-contraction at the controller's default xi.
- ``onoff``: the same with xi_q = xi_h = 0, the On-Off strategy of the paper's Fig. 8 (a
  scenario may start the controller from ``ctrl.*`` settings; it never builds one).
- ``gait``: Winter's knee flexion (Fig. 9) at natural cadence, 5 strides after a 2 s entry from
  rest; ``scenario.time_scale`` slows it down.
- ``reference``: any reference from a CSV file (``--reference FILE``).

May use: :mod:`fesmj.errors`, :mod:`fesmj.records`, :mod:`fesmj.scenarios.references`.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Callable, Mapping

from fesmj.errors import InputError
from fesmj.records import parse_decimal
from fesmj.scenarios.references import GaitReference, StepReference, load_reference_csv

__all__ = ["TrackingScenario", "SCENARIOS", "DEFAULT_SCENARIO", "get_scenario"]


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


def _steps(name: str, description: str, xi: float | None) -> TrackingScenario:
  ctrl = () if xi is None else (("xi_q", repr(xi)), ("xi_h", repr(xi)))
  return TrackingScenario(name=name, description=description, reference=StepReference(),
                          duration_s=12.0, controller_overrides=ctrl)


def _gait(reference: GaitReference) -> TrackingScenario:
  return TrackingScenario(
      name="gait",
      description=f"Winter's knee flexion (+{reference.offset_deg:g} deg), stride "
                  f"{reference.stride_s:.3f} s (time scale {reference.time_scale:g}), "
                  f"{reference.strides} strides after a {reference.gait_start_s:g} s entry",
      reference=reference, duration_s=reference.duration_s,
      evaluation_start_s=reference.gait_start_s + reference.stride_s)


SCENARIOS: dict[str, Callable[[], TrackingScenario]] = {
    "steps": lambda: _steps("steps", "paper Fig. 6-7: 130 deg 1-4 s, 50 deg 6-9 s, 90 deg "
                            "otherwise; co-contraction", None),
    "onoff": lambda: _steps("onoff", "paper Fig. 8: the steps with xi_q = xi_h = 0 (On-Off)",
                            0.0),
    "gait": lambda: _gait(GaitReference()),
}
DEFAULT_SCENARIO = "steps"
GAIT_KEYS = ("time_scale", "strides", "offset_deg")


def get_scenario(name: str | None, overrides: Mapping[str, Any] | None = None, *,
                 reference_csv: str | Path | None = None,
                 angle_range_deg: tuple[float, float] = (0.0, 150.0)) -> TrackingScenario:
  """Builds scenario ``name`` (or the CSV ``reference_csv``) with ``scenario.*`` overrides.

  Overrides (keys without the prefix): ``duration_s`` for any scenario; ``time_scale``,
  ``strides`` and ``offset_deg`` for ``gait``.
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
      scen = _gait(GaitReference(**gait)) if gait else SCENARIOS[name]()
    else:
      scen = SCENARIOS[name]()
  if "duration_s" in overrides:
    value = _number("scenario.duration_s", overrides.pop("duration_s"))
    scen = dataclasses.replace(scen, duration_s=value)
  if overrides:
    key = next(iter(overrides))
    allowed = ["duration_s"] + (list(GAIT_KEYS) if scen.name == "gait" else [])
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
