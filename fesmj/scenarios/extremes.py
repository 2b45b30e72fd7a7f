"""A reference's extremes, and the check that the knee can hold every angle it asks for.

:func:`angle_extremes_deg` finds where a reference is lowest and highest over a run;
:func:`check_reachable` refuses a scenario whose reference leaves the knee's reachable range
(:func:`fesmj.reach.reach`) in one line naming the angle, its time and the range.

Angles in deg (flexion, MODEL.md section 1), times in s.

May use: :mod:`fesmj.scenarios`, :mod:`fesmj.reach`, numpy.
"""

from __future__ import annotations

import math

import numpy as np

from fesmj.errors import InputError
from fesmj.scenarios.closed_loop import UNREACHABLE_KEY, TrackingScenario
from fesmj.scenarios.references import GaitReference, StepReference, TabulatedReference

__all__ = ["angle_extremes_deg", "check_reachable", "EXTREMES_SAMPLE_S"]

#: The step at which a reference without a closed form is sampled for its extremes (s) [choice]:
#: 1 ms: the gait moves at most about 0.4 deg in it (Winter's knee peaks near 400 deg/s), and
#: between two samples a smooth extreme is missed by far less, a few thousandths of a degree.
EXTREMES_SAMPLE_S = 1e-3


def angle_extremes_deg(reference, duration_s: float) -> tuple[tuple[float, float],
                                                                 tuple[float, float]]:
  """((t_min s, min deg), (t_max s, max deg)) of a reference's angle over [0, duration_s].

  Exact for :class:`StepReference` (its holds and base inside the run) and
  :class:`TabulatedReference` (its samples and its spline's extremes); a
  :class:`GaitReference` repeats its stride, so its entry and first stride are sampled every
  :data:`EXTREMES_SAMPLE_S`; any other reference is sampled so over the whole run.
  """
  if isinstance(reference, StepReference):
    points = [(0.0, reference.angle_deg(0.0))] + [
        (0.5 * (t0 + min(t1, duration_s)), a) for t0, t1, a in reference.holds
        if t0 < duration_s]
  elif isinstance(reference, TabulatedReference):
    inside = reference.time_s <= duration_s
    points = [(float(t), float(a)) for t, a in zip(reference.time_s[inside],
                                                    reference.angle_deg[inside])]
    roots = reference.rate_roots()
    roots = roots[np.isfinite(roots) & (roots <= duration_s)]
    points += [(float(t), math.degrees(float(reference(float(t))[0]))) for t in roots]
    if not points:
      points = [(0.0, math.degrees(reference(0.0)[0]))]
  else:
    end = duration_s
    if isinstance(reference, GaitReference):
      end = min(duration_s, reference.gait_start_s + reference.stride_s)
    times = np.append(np.arange(0.0, end, EXTREMES_SAMPLE_S), end)
    points = [(float(t), math.degrees(reference(float(t))[0])) for t in times]
  low = min(points, key=lambda p: p[1])
  high = max(points, key=lambda p: p[1])
  return low, high


def check_reachable(scen: TrackingScenario, knee_reach) -> None:
  """Refuses a reference that leaves the knee's reachable range (``knee_reach``, a
  :class:`fesmj.reach.Reach`) in one line naming the angle, its time and the range;
  ``scenario.unreachable=run`` runs it anyway."""
  (t_lo, low), (t_hi, high) = angle_extremes_deg(scen.reference, scen.duration_s)
  r = knee_reach
  for t, angle in ((t_lo, low), (t_hi, high)):
    if not r.contains(angle):
      field = f"--reference {scen.source}" if scen.source else f"scenario {scen.name}"
      raise InputError(
          f"{field}: angle_deg", round(angle, 4),
          f"angles this knee can hold under its stimulator, {r.extension_deg:.4g} to "
          f"{r.flexion_deg:.4g} deg (the reference reaches {angle:.4g} deg at t = {t:.4g} s; "
          f"the knee rests at {r.rest_deg:.4g} deg, the quadriceps holds {r.quadriceps_n:.4g} "
          f"N and the hamstrings {r.hamstrings_n:.4g} N at {r.current_ma:g} mA x "
          f"{r.pulse_width_us:g} us: fesmj list --reach), or --set "
          f"scenario.{UNREACHABLE_KEY}=run to run it anyway")
