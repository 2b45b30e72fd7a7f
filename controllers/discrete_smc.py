"""A discrete-time sliding-mode law for the pulse-rate loop: the paper's prescribed-convergence
law, discretised implicitly (Acary & Brogliato 2010) and evaluated on a predictor of the twin.

**Why.** At 20-50 Hz the explicit discretisations of every sliding-mode law fesmj has chatter:
the sign of the sliding variable is taken at t_k and held for a whole pulse period, so u
switches between its bounds once per pulse (docs/loop.md: no controller survives the clinical
profile). Acary & Brogliato (2010, "Implicit Euler numerical scheme and chattering-free
implementation of sliding mode systems", Systems & Control Letters 59:284-293; also Acary,
Brogliato & Orlov 2012, IEEE TAC 57(5):1087-1101) take the set-valued sign at the *next*
sample instead, u_k in -V_M Sgn(sigma_(k+1)(u_k)): where some |u| <= V_M brings sigma to zero
that u is chosen (the discrete equivalent control, no chattering), and the bound otherwise
(the reaching phase, at full effort, in finite time). In the clinical loop a command acts only
after the command latency and the electromechanical delay, and through a muscle whose force
lags by ~0.2 s, so "the next sample" is the instant the command has taken effect: sigma is
evaluated on the twin's prediction (:class:`controllers.twin_predictor.TwinPredictor`, a Smith
predictor) ``horizon_s`` after the command reaches the muscle, with the command held.

**The law.** With s = (dTheta_d - dTheta) + lambda (Theta_d - Theta) (paper eq. 3) and the
prescribed convergence curve g(s) = -lambda_1 |s|^rho sign(s) (paper eq. 9), the surface of
the paper's 2-sliding law is sigma = ds/dt - g(s) = 0, along which s reaches zero in finite time
(|s|^(1-rho) falls at the rate (1 - rho) lambda_1; Levant 1993, Int. J. Control 58(6)). At the
sample t_k:

    t_e = t_k + latency + EMD,   t_H = t_e + horizon_s
    sigma(u) = ds/dt(t_H) - g(s(t_H))   on the twin rolled to t_H with u sent at every period
    u_k = the root of sigma(u) = 0 in [-V_M, V_M] (bisection), or -V_M sign(sigma) at a bound

The reference is read at t_H (a preview: the reference of a tracking task is known ahead,
as the inverse-model feedforward also assumes). sigma increases with u (u > 0 extends; s
grows as the knee extends below a reference), so the root is unique where it exists. The
direct reading of the paper's law (``hosm`` ``ctrl.form=direct``, u = -V_M sign(sigma)) is this
law's explicit limit: the same surface, the sign taken at t_k.

**Tuning.** lambda, lambda_1 and rho keep the paper's values. The horizon was chosen by hand
on ``steps`` and ``gait --profile clinical`` (analytic twin backend; paper and physio knees):
0.03, 0.04, 0.05, 0.07 and 0.1 s. Shorter horizons hold the steps as well but follow the gait
worse (physio gait RMS 2.2 deg at 0.03 s, 1.5 at 0.04, 1.3 at 0.05, 1.6 at 0.07); from 0.05 s
on, some steps on the paper knee stop settling (a slow oscillation about the target); 0.04 s
settles every step the knee can reach on both knees. The observer gains change the physio
gait by less than 0.2 deg RMS between 0.15 and 0.6 (angle) and 0 and 10/s (velocity); the
middle values were kept.

Not compiled for fesmj's compiled loop: it runs the Python loop (its predictor is compiled).

May use: :mod:`controllers.base`, :mod:`controllers.hosm`, :mod:`controllers.twin_predictor`,
:mod:`fesmj.errors`, :mod:`fesmj.plant.params`, :mod:`fesmj.records`, :mod:`fesmj.stimulator`.
"""

from __future__ import annotations

import dataclasses

from controllers.base import (Controller, ControlSignals, computation_budget_s,
                              register_controller, sign, sliding_variable)
from controllers.hosm import ConvergenceGains, convergence_curve
from controllers.twin_predictor import OMEGA, THETA, ObserverParams, TwinPredictor
from fesmj.errors import InputError
from fesmj.records import documented, quantity, validate_fields

__all__ = ["ImplicitSMCParams", "ImplicitSMC", "implicit_selection"]


@documented
@dataclasses.dataclass(frozen=True)
class ImplicitSMCParams(ConvergenceGains, ObserverParams):
  """Gains of the implicit, predictive prescribed-convergence law (module docstring): the twin
  observer's (:class:`controllers.twin_predictor.ObserverParams`) first, then the convergence
  gains it shares with HOSM (:class:`controllers.hosm.ConvergenceGains`), then its own."""

  max_control: float = quantity(
      1.0, "-", lo=0.0, lo_open=True, hi=1.0,
      source="[paper] V_M of the direct reading, the bound of |u| (1: I_max)")
  horizon_s: float = quantity(
      0.04, "s", lo=0.0, lo_open=True, hi=2.0,
      source="[choice] how long after the command reaches the muscle sigma is evaluated, a "
             "little over one 30 Hz pulse period: of 0.03-0.1 s on the clinical steps and gait "
             "(paper and physio knee; module docstring), the one that settles every reachable "
             "step and follows the gait best. Tried again with the 10 ms budget in the loop "
             "(twin backend; physio gait RMS, physio and paper steps' worst hold): 0.03 s 1.98, "
             "4.59, -; 0.04 s 1.42, 4.63, 0.14 deg; 0.05 s 1.23, 4.62, 0.61 deg; 0.07 s 1.55, "
             "4.63 deg: kept, for the paper knee's holds")
  bisection_steps: int = quantity(
      10, "-", lo=1, hi=40,
      source="[choice] bisection steps of the root: 2^-10 of the control range is 0.16 mA at "
             "80 mA, below the RehaStim 2's 2 mA grid")
  def __post_init__(self):
    validate_fields(self)


def implicit_selection(sigma, max_control: float, steps: int) -> float:
  """u in [-V, V] with u in -V Sgn(sigma(u)) for an increasing sigma (Acary & Brogliato 2010):
  -V where sigma(-V) >= 0, +V where sigma(V) <= 0, else the root of sigma by ``steps``
  bisections (the midpoint of the last bracket)."""
  lo, hi = -max_control, max_control
  if sign(sigma(lo)) >= 0:
    return lo
  if sign(sigma(hi)) <= 0:
    return hi
  for _ in range(steps):
    mid = 0.5 * (lo + hi)
    if sigma(mid) > 0.0:
      hi = mid
    else:
      lo = mid
  return 0.5 * (lo + hi)


@register_controller
class ImplicitSMC(Controller):
  """The implicit prescribed-convergence law on the twin's predictor (module docstring)."""

  name = "implicit_smc"
  params_type = ImplicitSMCParams
  needs_model = True
  default_budget_s = 0.01
  default_budget_source = (
      "[choice] 10 ms: a pulse's computation (the observer's and the law's twin rollouts) "
      "took 3.8 ms median and 5.6 ms at the 99th percentile on the clinical gait on a 2-core "
      "laptop-class machine (fesmj run's computation_* metrics); about twice that, within a "
      "third of the RehaStim 2's 33 ms pulse period")

  def __init__(self, params, context):
    if context.plant is None or context.stim is None:
      raise InputError("--controller", self.name, "a run with a plant and the stimulation (its "
                       "twin predicts)")
    self.plant, self.stim, self.reference = context.plant, context.stim, context.reference
    self.predictor = TwinPredictor.observing(self.plant, self.stim, context.period_s, params,
                                             computation_budget_s(type(self), context))
    self.predictor.compile()  # numba compiles at the first call: not inside the first pulse
    super().__init__(params, context)

  def _reset(self) -> None:
    self.predictor.reset()
    self._command = None

  def metrics(self) -> dict:
    """The estimator's last values, if it has one
    (:meth:`controllers.twin_predictor.TwinPredictor.estimate_metrics`)."""
    return self.predictor.estimate_metrics()

  def __call__(self, time_s, angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s):
    """The sample's command: the allocation of u, dithered onto the device's grid."""
    s, u = self._control(time_s, angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s)
    self.signals = ControlSignals(s=s, u=u)
    return self._command

  def _reference(self, time_s, ref_angle_rad, ref_velocity_rad_s):
    """(Theta_d, dTheta_d, d2Theta_d) at ``time_s``: the reference's, or the last sample's
    held (no preview) without one."""
    if self.reference is None:
      return ref_angle_rad, ref_velocity_rad_s, 0.0
    h = 1e-3
    angle, rate = self.reference(time_s)
    accel = (self.reference(time_s + h)[1] - self.reference(time_s - h)[1]) / (2.0 * h)
    return angle, rate, accel

  def _control(self, time_s, angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s):
    p, pred = self.params, self.predictor
    pred.observe(time_s, angle_rad, velocity_rad_s)
    t_e = time_s + min(pred.delay_q, pred.delay_h)
    t_h = t_e + p.horizon_s
    x_e, _ = pred.predict(t_e)
    ref, ref_rate, ref_acc = self._reference(t_h, ref_angle_rad, ref_velocity_rad_s)

    def sigma(u: float) -> float:
      cmd = self.allocation(u)
      x, acc = pred.predict(t_h, held=(cmd.current_q_ma, cmd.current_h_ma), x0=x_e, t0=t_e)
      s = sliding_variable(float(x[THETA]), float(x[OMEGA]), ref, ref_rate, p.slope_per_s)
      ds = (ref_acc - float(acc)) + p.slope_per_s * (ref_rate - float(x[OMEGA]))
      return ds - convergence_curve(s, p.convergence_gain, p.exponent)

    u = implicit_selection(sigma, p.max_control, p.bisection_steps)
    cmd = self.allocation(u)
    i_q, i_h = pred.dither(cmd.current_q_ma, cmd.current_h_ma)
    pred.send(time_s, i_q, i_h)
    self._command = dataclasses.replace(cmd, current_q_ma=i_q, current_h_ma=i_h)
    s_now = sliding_variable(angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s,
                             p.slope_per_s)
    return s_now, u
