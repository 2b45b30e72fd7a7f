"""An inverse-model feedforward: the control u a known reference needs, ahead of time.

Not in the paper: one of the avenues issue 3 asks to try for the gait, where a feedback law
alone must first see an error before the slow muscle answers. The reference is known in advance
(a recorded gait), so the feedforward evaluates it ``lead_s`` ahead to cover the muscle's force
lag, and inverts the plant's static chain:

1. Joint dynamics (MODEL.md section 3) solved for the muscle torque the reference needs:
     T_m = I theta_d'' + F_v theta_d' - m g beta L1 cos(theta_d),
   with T_m = -r F_q + d_h(theta_d) F_h.
2. One muscle supplies it: T_m < 0 the quadriceps, F_q = -T_m / r; T_m > 0 the hamstrings,
   F_h = T_m / d_h. The steady isometric force of the contractile element is alpha F0
   (MODEL.md section 4 with eps' = 0), so alpha = F / F0, capped at 1.
3. Recruitment inverted (MODEL.md section 5): the current whose charge I PW gives alpha.
4. u_ff = +-(I / I_max) u_nom / tau, the inverse of the co-contraction allocation (paper
   eqs. 11-12; tau = tau1 for the quadriceps, tau2 for the hamstrings, section IV).

theta_d'' is the central difference of the reference's velocity over ``accel_step_s``. The
feedforward is added to the feedback law's u (:class:`controllers.base.Controller`); the law's
own state (the HOSM's integrated u) is unchanged by it.

May use: :mod:`fesmj.plant.params`, :mod:`fesmj.records`, :mod:`fesmj.stimulator`,
:mod:`fesmj.twin.analytic`.
"""

from __future__ import annotations

import dataclasses
import enum
import math

from fesmj.twin.analytic import hamstrings_moment_arm
from fesmj.plant.params import PlantParams
from fesmj.records import documented, enum_quantity, quantity, validate_fields
from fesmj.stimulator import RecruitmentShape, StimulationParams

__all__ = ["FeedforwardMode", "FeedforwardParams", "InverseModelFeedforward", "inverse_recruitment"]


class FeedforwardMode(enum.Enum):
  NONE = "none"
  INVERSE_MODEL = "inverse_model"


@documented
@dataclasses.dataclass(frozen=True)
class FeedforwardParams:
  """Feedforward settings (``ctrl.feedforward``, ``ctrl.feedforward_lead_s``)."""

  feedforward: FeedforwardMode = enum_quantity(
      FeedforwardMode.NONE, "[choice] none (the paper: feedback only) or inverse_model")
  feedforward_lead_s: float = quantity(
      0.07, "s", lo=0.0,
      source="[choice] preview of the reference: about the isometric force time constant "
             "D/U_c = 75 ms of the default muscle (README, muscle timing)")
  feedforward_accel_step_s: float = quantity(
      1e-3, "s", lo=0.0, lo_open=True,
      source="[choice] central-difference step for theta_d'' (1 ms: far shorter than a stride's "
             "features, far longer than rounding matters)")

  def __post_init__(self):
    validate_fields(self)


def inverse_recruitment(alpha: float, pulse_width_us: float, stim: StimulationParams) -> float:
  """The current (mA) whose charge recruits ``alpha`` (the inverse of fesmj.stimulator.recruitment).

  alpha <= 0 gives 0 mA (no stimulation); otherwise the charge is
  Q = Q_th + x (Q_sat - Q_th) with x = alpha (linear) or the root of 3x^2 - 2x^3 = alpha
  (smoothstep, by bisection).
  """
  if alpha <= 0.0:
    return 0.0
  alpha = min(alpha, 1.0)
  if stim.recruitment is RecruitmentShape.SMOOTHSTEP:
    lo, hi = 0.0, 1.0
    for _ in range(50):
      mid = 0.5 * (lo + hi)
      if mid * mid * (3.0 - 2.0 * mid) < alpha:
        lo = mid
      else:
        hi = mid
    x = 0.5 * (lo + hi)
  else:
    x = alpha
  charge_uc = stim.threshold_charge_uc + x * (stim.saturation_charge_uc - stim.threshold_charge_uc)
  return charge_uc * 1e3 / pulse_width_us  # uC / us = A -> mA


class InverseModelFeedforward:
  """t (s) -> u_ff (-) for a known reference (module docstring).

  Args:
    reference: t -> (theta_d rad, theta_d' rad/s), evaluated up to ``lead_s`` ahead.
    plant: the plant's parameters (the model the feedforward inverts).
    stim: stimulation parameters (recruitment, I_max, the pulse width of every command).
    u_nom, tau1, tau2: of the allocation the feedback law uses
      (:class:`controllers.base.CoContractionParams`).
    params: lead and difference step.
  """

  def __init__(self, reference, plant: PlantParams, stim: StimulationParams, *, u_nom: float,
               tau1: float = 1.0, tau2: float = 1.0,
               params: FeedforwardParams = FeedforwardParams()):
    self.reference = reference
    self.plant = plant
    self.stim = stim
    self.u_nom = u_nom
    self.tau1, self.tau2 = tau1, tau2
    self.params = params

  def torque_nm(self, time_s: float) -> float:
    """Muscle torque T_m (N m) the reference needs at ``time_s`` (no lead)."""
    p, h = self.plant, self.params.feedforward_accel_step_s
    theta, rate = self.reference(time_s)
    accel = (self.reference(time_s + h)[1] - self.reference(time_s - h)[1]) / (2.0 * h)
    body = p.body
    return (body.inertia_kgm2 * accel + p.joint.damping_nms * rate
            - body.mass_kg * p.gravity_m_s2 * body.com_m * math.cos(theta))

  def __call__(self, time_s: float) -> float:
    t = time_s + self.params.feedforward_lead_s
    torque = self.torque_nm(t)
    theta = self.reference(t)[0]
    if torque < 0.0:
      alpha = -torque / self.plant.geometry.pulley_radius_m / self.plant.quadriceps.max_force_n
      direction, scale = 1.0, self.tau1
    else:
      arm = hamstrings_moment_arm(theta, self.plant.geometry)
      alpha = torque / max(arm, 1e-6) / self.plant.hamstrings.max_force_n
      direction, scale = -1.0, self.tau2
    current = inverse_recruitment(alpha, self.stim.pulse_width_us, self.stim)
    return direction * min(current / self.stim.max_current_ma, 1.0) * self.u_nom / scale
