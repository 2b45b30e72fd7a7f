"""Each controller's law on small cases with known answers: signs, saturation, allocation,
finite-time convergence of the 2-sliding laws on a double integrator, differentiators."""

import math

import numpy as np
import pytest

import controllers
from controllers.base import (SIGN_ZERO, CoContraction, CoContractionParams, ControlContext,
                              sign)
from controllers.baselines import (PID, BoundaryLayerParams, BoundaryLayerSMC, PIDParams,
                                   SuperTwisting, SuperTwistingParams)
from controllers.differentiators import FiniteDifference, LevantDifferentiator
from controllers.feedforward import inverse_recruitment
from controllers.hosm import (Differentiator, HOSMParams, PrescribedConvergence,
                              convergence_curve)
from fesmj.errors import InputError
from fesmj.stimulator import recruitment
from fesmj.stimulator import RecruitmentShape, StimulationParams

STIM = StimulationParams()
ONOFF = CoContraction(CoContractionParams(xi_q=0.0, xi_h=0.0), STIM)


def test_sign_has_a_numerical_zero_only():
  assert sign(0.0) == 0 and sign(SIGN_ZERO) == 0 and sign(-SIGN_ZERO / 2) == 0
  assert sign(1e-6) == 1 and sign(-1e-6) == -1 and sign(3.0) == 1


def test_sliding_variable_sign_convention():
  # Knee at 80 deg, reference 90 deg: behind a flexing reference, s > 0 (paper eq. 3).
  s = controllers.sliding_variable(math.radians(80), 0.0, math.radians(90), 0.0, 10.0)
  assert s == pytest.approx(10.0 * math.radians(10))
  # Moving toward the reference at the right speed cancels it.
  assert controllers.sliding_variable(0.0, 1.0, 0.1, 0.0, 10.0) == pytest.approx(0.0)


def test_allocation_follows_paper_eqs_11_12():
  alloc = CoContraction(CoContractionParams(xi_q=0.3, xi_h=0.1, u_nom=0.5),
                        StimulationParams(max_current_ma=200.0))
  cmd = alloc(0.25)  # u > 0: quadriceps at u/u_nom I_max, hamstrings xi_q of it
  assert cmd.current_q_ma == pytest.approx(100.0) and cmd.current_h_ma == pytest.approx(30.0)
  cmd = alloc(-0.1)  # u < 0: hamstrings driven, quadriceps xi_h of it
  assert cmd.current_h_ma == pytest.approx(40.0) and cmd.current_q_ma == pytest.approx(4.0)
  cmd = alloc(-3.0)  # |u| beyond u_nom saturates at I_max
  assert cmd.current_h_ma == 200.0 and cmd.current_q_ma == pytest.approx(20.0)
  assert alloc(0.0).current_q_ma == alloc(0.0).current_h_ma == 0.0
  for u in np.linspace(-2, 2, 41):
    cmd = ONOFF(u)
    assert min(cmd.current_q_ma, cmd.current_h_ma) == 0.0  # On-Off: never both


def _hosm(period_s=1e-4, **gains):
  return PrescribedConvergence(HOSMParams(**gains), ControlContext(ONOFF, period_s))


def _feed_s(ctrl, s):
  """Calls a controller so that its sliding variable equals s (angle and reference 0)."""
  ctrl(0.0, 0.0, 0.0, 0.0, s)
  return ctrl.signals


def test_hosm_moves_u_against_s():
  # s > 0 with ds/dt = 0 lies above the curve y2 = g(y1) < 0: u must fall (hamstrings).
  ctrl = _hosm()
  sig = _feed_s(ctrl, 0.5)
  assert sig.s == 0.5 and sig.u == pytest.approx(-1e-4)
  assert ctrl.allocation(sig.u).current_h_ma > 0 and ctrl.allocation(sig.u).current_q_ma == 0


def test_hosm_saturation_law_closed_form():
  # V_M T = 0.3 per sample: u = -0.3, -0.6, -0.9, -1.2, then du/dt = -u decays exactly by
  # exp(-T) while |u| > 1 (paper eq. 8), and the sign law resumes once |u| <= 1.
  ctrl = _hosm(period_s=0.3)
  us = [_feed_s(ctrl, 1.0).u for _ in range(6)]
  expected = [-0.3, -0.6, -0.9, -1.2, -1.2 * math.exp(-0.3), -1.2 * math.exp(-0.3) - 0.3]
  assert us == pytest.approx(expected, rel=1e-12)


def test_hosm_u_stays_in_the_saturation_band():
  ctrl = _hosm(max_rate_per_s=5.0)
  us = [_feed_s(ctrl, 2.0 * math.sin(0.001 * k)).u for k in range(20000)]
  assert max(abs(u) for u in us) <= 1.0 + 5.0 * 1e-4 + 1e-15


def test_convergence_curve_is_paper_eq_9():
  assert convergence_curve(0.5, 20.0, 0.7) == pytest.approx(-20.0 * 0.5 ** 0.7)
  assert convergence_curve(-0.5, 20.0, 0.7) == pytest.approx(20.0 * 0.5 ** 0.7)
  assert convergence_curve(0.0, 20.0, 0.7) == 0.0


def _double_integrator(ctrl, *, gain, disturbance, s0, duration_s, relative_degree, substeps=10):
  """Closes a sampled law around y1'' = gain u + d(t) (degree 2) or y1' = gain u + d(t)
  (degree 1), integrated with substeps of RK-free exact updates between samples."""
  period = ctrl.period_s
  y1, y2 = s0, 0.0
  out = []
  for k in range(int(round(duration_s / period))):
    t = k * period
    u = _feed_s(ctrl, y1).u
    h = period / substeps
    for j in range(substeps):
      tj = t + j * h
      if relative_degree == 2:
        a = gain * u + disturbance(tj)
        y1 += h * y2 + 0.5 * h * h * a
        y2 += h * a
      else:
        y1 += h * (gain * u + disturbance(tj))
    out.append((t + period, y1, y2))
  return np.array(out)


def test_hosm_converges_in_finite_time_on_a_double_integrator():
  # The paper's law sets du/dt (eq. 8), so for the plant y' = gamma u + d(t) it is a 2-sliding
  # law on the double integrator y'' = gamma du/dt + d'(t) (Levant 1993: the control's
  # derivative as the new control). Gamma_m = 1000 and |d'| <= 50 satisfy eq. 10 with the paper
  # gains: V_M = 1 > (Phi + sup|g' g|) / Gamma_m, sup|g' g| = rho lambda_1^2 |y|^(2 rho - 1)
  # <= 212 on |y| <= 0.5. On the curve y2 = g(y1), |y1|^(1-rho) falls at (1 - rho) lambda_1:
  # 0.135 s from y0 = 0.5, after a short reaching phase.
  def d(t):
    return 10.0 * math.sin(5.0 * t)

  errs = {}
  for period in (2e-4, 1e-4):
    ctrl = _hosm(period_s=period)
    run = _double_integrator(ctrl, gain=1000.0, disturbance=d, s0=0.5, duration_s=1.0,
                             relative_degree=1)
    t, y1 = run[:, 0], run[:, 1]
    inside = np.abs(y1) < 1e-3
    first = t[np.argmax(inside)]
    assert inside.any() and first < 0.4, first
    assert inside[t >= first].all()  # and stays: a sliding mode, not a pass
    errs[period] = np.abs(y1[t > 0.6]).max()
  # 2-sliding accuracy is of order T^2 in y (Levant 1993): halving T shrinks it about 4x.
  assert errs[1e-4] < errs[2e-4] / 2.5, errs


def test_super_twisting_converges_on_a_first_order_plant():
  # y' = u + d(t), |d'| <= C = 2: Levant's k1 = 1.5 sqrt(C), k2 = 1.1 C converge in finite time.
  c = 2.0
  ctrl = SuperTwisting(SuperTwistingParams(sqrt_gain=1.5 * math.sqrt(c), integral_gain=1.1 * c),
                       ControlContext(ONOFF, 1e-4))

  def d(t):
    return 0.3 + 0.5 * math.sin(4.0 * t) * (c / 2.0)

  run = _double_integrator(ctrl, gain=1.0, disturbance=d, s0=0.5, duration_s=4.0,
                           relative_degree=1)
  t, y1 = run[:, 0], run[:, 1]
  assert np.abs(y1[t > 2.5]).max() < 1e-4


def test_boundary_layer_law_closed_form():
  ctrl = BoundaryLayerSMC(BoundaryLayerParams(gain=0.8, boundary_layer_rad_s=2.0),
                          ControlContext(ONOFF, 1e-4))
  assert _feed_s(ctrl, 1.0).u == pytest.approx(-0.4)
  assert _feed_s(ctrl, -5.0).u == pytest.approx(0.8)
  assert _feed_s(ctrl, 0.0).u == 0.0


def test_pid_closed_form_and_anti_windup():
  p = PIDParams(proportional=1.0, integral=2.0, derivative=0.1, output_limit=1.0)
  ctrl = PID(p, ControlContext(ONOFF, 1e-3))
  e = 0.1  # reference 0.1 rad above the knee, still: u = -(Kp e + Ki sum(e T) + Kd 0)
  us = []
  for _ in range(100):
    ctrl(0.0, 0.0, 0.0, e, 0.0)
    us.append(ctrl.signals.u)
  expected = [-(1.0 * e + 2.0 * e * 1e-3 * k) for k in range(100)]
  assert us == pytest.approx(expected, rel=1e-12)
  assert math.isnan(ctrl.signals.s)
  # A large error saturates u; the integral must not wind up meanwhile.
  ctrl.reset()
  for _ in range(5000):
    ctrl(0.0, 0.0, 0.0, 2.0, 0.0)
  assert ctrl.signals.u == -1.0
  ctrl(0.0, 0.0, 0.0, -0.1, 0.0)  # error reverses: out of saturation at once
  assert ctrl.signals.u > -1.0


def test_reset_restarts_every_controller():
  from fesmj.scenarios.references import StepReference
  for name in controllers.CONTROLLERS:
    # The stride learners learn over a stride.
    settings = {"stride_period_s": 1.0} if name in ("ilc", "ilc_nmpc") else {}
    samples, period = 50, 1e-4
    extra = {}
    if name in ("nmpc", "ilc_nmpc"):  # a solve per sample, at a period it can solve in
      settings = {"period_s": 0.05, **settings}
      samples, period = 3, 0.05
      extra = dict(reference=StepReference())
    ctrl = controllers.make_controller(name, settings, stim=STIM, **extra)
    inputs = [(k * period, 1.5 - 1e-3 * k, 0.1, 1.6, 0.0) for k in range(samples)]
    first = [ctrl(*x) for x in inputs]
    ctrl.reset()
    assert [ctrl(*x) for x in inputs] == first, name


def test_finite_difference_is_exact_on_lines():
  fd = FiniteDifference(1e-3)
  values = [fd(2.0 + 3.0 * k * 1e-3) for k in range(10)]
  assert values[0] == 0.0 and values[1:] == pytest.approx([3.0] * 9)


def test_levant_differentiator_converges_to_the_derivative():
  # f = sin(t): |f''| <= 1 = L. After the transient the estimate error is of order L T^(1/2).
  period = 1e-4
  diff = LevantDifferentiator(lipschitz=1.0, period_s=period)
  t = np.arange(0, 8.0, period)
  est = np.array([diff(math.sin(x)) for x in t])
  late = t > 4.0
  assert np.abs(est[late] - np.cos(t[late])).max() < 0.02


def test_hosm_with_levant_differentiator_converges_on_a_double_integrator():
  # L bounds |y''| = |gamma du/dt + d'| <= 1000 + 20: take L = 1.5e3.
  ctrl = _hosm(differentiator=Differentiator.LEVANT, lipschitz_per_s3=1.5e3)
  run = _double_integrator(ctrl, gain=1000.0, disturbance=lambda t: 20.0 * math.cos(t), s0=0.5,
                           duration_s=1.0, relative_degree=1)
  assert np.abs(run[run[:, 0] > 0.6, 1]).max() < 2e-4


def test_inverse_recruitment_inverts_recruitment():
  for shape in RecruitmentShape:
    stim = StimulationParams(recruitment=shape)
    for alpha in (0.05, 0.3, 0.77, 1.0):
      current = inverse_recruitment(alpha, 300.0, stim)
      assert recruitment(current, 300.0, stim) == pytest.approx(alpha, abs=1e-9)
  assert inverse_recruitment(0.0, 300.0, STIM) == 0.0


def test_make_controller_rejects_bad_input():
  with pytest.raises(InputError, match="--controller='bang_bang'.*hosm"):
    controllers.make_controller("bang_bang", stim=STIM)
  with pytest.raises(InputError, match=r"ctrl.convergence_gain=-20.0 is not allowed.*> 0"):
    controllers.make_controller("hosm", {"convergence_gain": "-20"}, stim=STIM)
  with pytest.raises(InputError, match=r"ctrl.proportional=-1 is not allowed.*>= 0"):
    controllers.make_controller("pid", {"proportional": -1}, stim=STIM)
  with pytest.raises(InputError, match=r"ctrl.exponent=1 is not allowed.*< 1"):
    controllers.make_controller("hosm", {"exponent": 1}, stim=STIM)
  with pytest.raises(InputError, match="ctrl.lamda=.*slope_per_s"):
    controllers.make_controller("hosm", {"lamda": 3}, stim=STIM)
  with pytest.raises(InputError, match="ctrl.feedforward='inverse_model'.*reference"):
    controllers.make_controller("hosm", {"feedforward": "inverse_model"}, stim=STIM)
