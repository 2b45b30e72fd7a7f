"""The knee's statics: where it rests, and the range its stimulator can hold it in.

* The **rest** is where the relaxed knee stays with no stimulation: the angle at which gravity
  and the passive elastic moment balance, the zero of the knee's acceleration at zero velocity
  with relaxed muscles (MODEL.md section 3: I theta'' = m g beta L1 cos theta + M_p(theta) with
  no muscle force and omega = 0), the stable one nearest 90 deg. Without a passive moment (the
  paper's knee) it is exactly 90 deg: cos theta = 0 (the shank hanging; MODEL.md section 1).
* The **reachable range** is the set of angles at which the knee can be *held* still: theta is
  holdable when the quadriceps at its most can overcome what flexes the knee there and the
  hamstrings at their most can overcome what extends it, acc(theta; F_q^max, 0) <= 0 <=
  acc(theta; 0, F_h^max), with acc the twin's own acceleration
  (:func:`fesmj.twin.analytic.rhs`). The range reported is the interval of holdable angles that
  holds the rest, within the joint's range.
* F^max, what a muscle holds **fully recruited**, is the mean isometric force over one pulse
  period once a train at the device's largest current (``stim.max_current_ma``, at the run's
  pulse width and frequency) has settled, delivered by the simulator's own delivery stage and
  integrated by the muscle's own law (:func:`fesmj.validation.isometric.train_inputs`,
  :func:`fesmj.validation.isometric.isometric_force`), unfatigued [choice: the knee's inertia
  filters the pulse ripple, so the mean force is what holds it; a fatigued muscle holds less,
  which a run shows as it happens]. The muscle model has no force-length relation (MODEL.md
  section 4), so this force does not depend on the angle.

Angles in deg (flexion, 0 = extension, MODEL.md section 1), forces in N.

May use: :mod:`fesmj.plant.params`, :mod:`fesmj.twin.analytic`, :mod:`fesmj.state`,
:mod:`fesmj.stimulator.devices`,
:mod:`fesmj.loop.results`, :mod:`fesmj.stimulator`, :mod:`fesmj.validation.isometric`, numpy,
scipy.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from fesmj.loop.results import KneeState
from fesmj.plant.params import FatigueParams, MuscleParams, PassiveMoment, PlantParams
from fesmj.state import OMEGA
from fesmj.stimulator import StimulationMode, StimulationParams, recruitment
from fesmj.stimulator.devices import deliverable
from fesmj.twin.analytic import rhs

__all__ = ["Reach", "rest_angle_deg", "held_force_n", "largest_current_ma", "reach", "SETTLE_S"]

#: How long the train of :func:`held_force_n` runs before its last period is averaged (s)
#: [choice]: the force settles with a time constant of about 75 ms (D / U_c, MODEL.md section
#: 8); 1 s is over a dozen of them, so the mean is settled to far below a newton.
SETTLE_S = 1.0
#: Grid on which holdable angles are searched before each boundary is refined (deg) [choice]:
#: finer than any reference needs; the boundary itself is solved to machine precision.
GRID_DEG = 0.1


@dataclasses.dataclass(frozen=True)
class Reach:
  """A knee's rest and reachable range under its stimulator (module docstring).

  Attributes:
    rest_deg: where the relaxed knee rests (deg).
    extension_deg, flexion_deg: the reachable range's ends (deg).
    extension_by, flexion_by: what sets each end: ``"muscle"`` (the most the muscle holds) or
      ``"joint"`` (the joint's range ends first).
    quadriceps_n, hamstrings_n: what each muscle holds fully recruited (N, mean over a pulse
      period, unfatigued).
    current_ma, pulse_width_us, recruited: the largest current and the run's pulse width it is
      delivered at, and the fraction of fibres that recruits (-).
  """

  rest_deg: float
  extension_deg: float
  flexion_deg: float
  extension_by: str
  flexion_by: str
  quadriceps_n: float
  hamstrings_n: float
  current_ma: float
  pulse_width_us: float
  recruited: float

  def contains(self, angle_deg: float) -> bool:
    return self.extension_deg <= angle_deg <= self.flexion_deg

  def describe(self) -> str:
    """One line: the rest, the range, and what sets it."""
    return (f"rests at {self.rest_deg:.4g} deg; holds {self.extension_deg:.4g} to "
            f"{self.flexion_deg:.4g} deg (extension set by the "
            f"{self._by(self.extension_by, 'quadriceps')}, flexion by the "
            f"{self._by(self.flexion_by, 'hamstrings')}; quadriceps "
            f"{self.quadriceps_n:.4g} N, hamstrings {self.hamstrings_n:.4g} N fully recruited at "
            f"{self.current_ma:g} mA x {self.pulse_width_us:g} us, {self.recruited:.1%} of the "
            "fibres, unfatigued)")

  @staticmethod
  def _by(by: str, muscle: str) -> str:
    return muscle if by == "muscle" else "joint's range"


def _acceleration(theta_rad: float, params: PlantParams, force_q: float, force_h: float) -> float:
  """The knee's angular acceleration (rad/s^2) held still at theta with the muscles' contractile
  forces (N): the twin's own equation (:func:`fesmj.twin.analytic.rhs`)."""
  state = KneeState(angle_rad=theta_rad, force_n=(force_q, force_h)).as_vector()
  return rhs(0.0, state, (0.0, 0.0, 0.0, 0.0), params)[OMEGA]


def _roots(f, lo_rad: float, hi_rad: float) -> list[tuple[float, float]]:
  """Each (root, slope sign) of ``f`` on [lo, hi], bracketed on :data:`GRID_DEG` and refined."""
  from scipy.optimize import brentq
  n = max(2, int(math.ceil(math.degrees(hi_rad - lo_rad) / GRID_DEG)) + 1)
  xs = np.linspace(lo_rad, hi_rad, n)
  vals = [f(float(x)) for x in xs]
  found = []
  for i in range(n - 1):
    a, b = vals[i], vals[i + 1]
    if a == 0.0:
      found.append((float(xs[i]), math.copysign(1.0, b)))
    elif a * b < 0.0:
      found.append((brentq(f, float(xs[i]), float(xs[i + 1]), xtol=1e-13),
                    math.copysign(1.0, b - a)))
  return found


def rest_angle_deg(params: PlantParams) -> float:
  """Where the relaxed knee rests (deg; module docstring). Exactly 90 without a passive
  moment; else the stable zero of the acceleration nearest 90 deg, or the end of the joint's
  range the knee falls to when it has none inside it."""
  if params.joint.passive_moment is PassiveMoment.NONE:
    return math.degrees(math.pi / 2)  # cos theta = 0: the shank hangs (90.0 exactly)
  lo, hi = params.range_rad
  stable = [x for x, slope in _roots(lambda x: _acceleration(x, params, 0.0, 0.0), lo, hi)
            if slope < 0]
  if stable:
    return math.degrees(min(stable, key=lambda x: abs(x - math.pi / 2)))
  return math.degrees(hi if _acceleration(0.5 * (lo + hi), params, 0.0, 0.0) > 0 else lo)


def largest_current_ma(stim: StimulationParams) -> float:
  """The largest current the stimulator delivers (mA): ``stim.max_current_ma`` below the
  device's maximum and on its current grid (:func:`fesmj.stimulator.devices.deliverable`, as
  the delivery stage rounds it), the setting itself on the ideal stimulator."""
  device = stim.profile
  if device is None:
    return float(stim.max_current_ma)
  ceiling = min(float(device.current_max_ma), float(stim.max_current_ma))
  return deliverable(ceiling, ceiling, float(device.current_step_ma))[0]


@functools.lru_cache(maxsize=64)
def held_force_n(muscle: MuscleParams, stim: StimulationParams, timestep_s: float) -> float:
  """What ``muscle`` holds fully recruited (N; module docstring): the mean isometric force over
  the last pulse period of a :data:`SETTLE_S` train at the largest current the stimulator
  delivers (:func:`largest_current_ma`), unfatigued, integrated at ``timestep_s`` (s)."""
  current_ma = largest_current_ma(stim)
  if stim.mode is StimulationMode.ENVELOPE and not muscle.activation.pulse_driven:
    # The chemical input is +U_c while the current is on; at dL/dt = 0 the force settles where
    # its drive alpha F0 u - |u| F_c vanishes (MODEL.md section 4): alpha F0 exactly.
    return recruitment(current_ma, stim.pulse_width_us, stim) * muscle.max_force_n
  from fesmj.validation.isometric import isometric_force, train_inputs
  rested = dataclasses.replace(muscle, fatigue=FatigueParams())  # the muscle never tires
  duration_s = SETTLE_S + muscle.electromechanical_delay_s + stim.command_latency_s
  u, alpha = train_inputs(stim, rested, current_ma=current_ma,
                          trains=[(0.0, duration_s)], duration_s=duration_s,
                          timestep_s=timestep_s)
  force, _ = isometric_force(rested, u, alpha, timestep_s)
  period = max(1, int(round(1.0 / (stim.frequency_hz * timestep_s))))
  return float(np.mean(force[-period:]))


def reach(params: PlantParams, stim: StimulationParams, timestep_s: float = 1e-4) -> Reach:
  """The knee's rest and reachable range under ``stim`` (module docstring); ``timestep_s``
  (s) the step the held forces are integrated at (the plant's)."""
  rest = rest_angle_deg(params)
  f_q = held_force_n(params.quadriceps, stim, timestep_s)
  f_h = held_force_n(params.hamstrings, stim, timestep_s)
  lo, hi = params.range_rad
  theta = math.radians(rest)
  # Below the rest the quadriceps must hold the knee up; above it the hamstrings must hold it.
  ext = [x for x, _ in _roots(lambda x: _acceleration(x, params, f_q, 0.0), lo, theta)]
  flex = [x for x, _ in _roots(lambda x: _acceleration(x, params, 0.0, f_h), theta, hi)]
  extension, extension_by = (max(ext), "muscle") if ext else (lo, "joint")
  flexion, flexion_by = (min(flex), "muscle") if flex else (hi, "joint")
  return Reach(rest_deg=rest, extension_deg=math.degrees(extension),
               flexion_deg=math.degrees(flexion), extension_by=extension_by,
               flexion_by=flexion_by, quadriceps_n=f_q, hamstrings_n=f_h,
               current_ma=largest_current_ma(stim), pulse_width_us=stim.pulse_width_us,
               recruited=recruitment(largest_current_ma(stim), stim.pulse_width_us, stim))
