"""The NMPC's real-time iteration (issue 25, item 3; fesmj.optimal.rti): the linearisation
is the rollout's own derivative, the QP's answer satisfies its optimality conditions and equals
another solver's, and iterated on one problem the step reaches IPOPT's optimum."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from fesmj.config import RunConfig
from fesmj.optimal.rti import GaussNewtonStep
from fesmj.tracking import prepare_run


@pytest.fixture(scope="module")
def gait_nmpc():
  """The clinical gait's NMPC (physio knee), a state and reference of mid-stride, and a plan:
  distinct currents per command, inside the recruitment's slope. Its problem without an
  estimate (ctrl.estimator luenberger, no disturbance gain); with one: tests/test_offset_free.py."""
  cfg = RunConfig.parse({"ctrl.estimator": "luenberger"}, preset=None, controller="nmpc",
                        scenario="gait", profile="clinical")
  prepared = prepare_run(cfg)
  ctrl = prepared.controller
  x = np.zeros(12)
  x[4], x[5] = math.radians(63.0), -0.7
  ref = np.array([math.degrees(prepared.scenario.reference(3.1 + t)[0])
                  for t in ctrl.problem.node_time_s])
  n = ctrl.problem.n_commands
  plan = np.column_stack([np.linspace(31.0, 47.0, n), np.linspace(44.0, 29.0, n)])
  return ctrl, x, ref, plan


def test_the_linearisation_is_the_rollouts_derivative(gait_nmpc):
  ctrl, x, ref, plan = gait_nmpc
  p = ctrl.problem
  step = GaussNewtonStep(p, 1.0)
  theta0, jac = step._linearise(x, plan.T)
  jac = np.asarray(jac) / p.ceiling_ma  # deg per (I / I_ceiling) -> deg per mA
  for column, (c, i) in ((0, (p.decided[0], 0)), (7, (p.decided[3], 1)),
                         (2 * len(p.decided) - 2, (p.decided[-1], 0))):
    delta = 1e-4  # mA; central differences of the rollout (deg)
    up, down = plan.copy(), plan.copy()
    up[c, i] += delta
    down[c, i] -= delta
    fd = (np.asarray(step._linearise(x, up.T)[0]) - np.asarray(step._linearise(x, down.T)[0]))
    fd = fd.ravel() / (2 * delta)
    assert np.abs(fd).max() > 1e-6  # the current moves the knee (the last one, barely)
    np.testing.assert_allclose(jac[:, column], fd, rtol=1e-5, atol=1e-8)
  # Theta0 is the single-shooting rollout's angle, in degrees.
  _, theta, _ = p._single_shooting()(x, plan.T, ref)
  np.testing.assert_allclose(np.asarray(theta0).ravel(), np.degrees(np.asarray(theta).ravel()),
                             rtol=1e-14)


def test_the_qp_answer_meets_its_optimality_conditions_and_another_solvers(gait_nmpc):
  ctrl, x, ref, plan = gait_nmpc
  step = GaussNewtonStep(ctrl.problem, 0.37)
  hessian, gradient, lower, upper, z0 = step.qp(x, plan, ref)
  np.testing.assert_allclose(hessian, hessian.T, rtol=0, atol=1e-12)
  assert np.linalg.eigvalsh(hessian).min() >= 2 * 0.37 * (1 - 1e-9)  # the damping's floor
  out = step.step(x, plan, ref)
  d = out[ctrl.problem.decided].ravel() / ctrl.problem.ceiling_ma - z0
  # Box QP optimality: the gradient H d + g is >= 0 at a lower bound, <= 0 at an upper one,
  # 0 between.
  r = hessian @ d + gradient
  at_lower, at_upper = np.isclose(d, lower, atol=1e-9), np.isclose(d, upper, atol=1e-9)
  free = ~(at_lower | at_upper)
  assert free.any() and (at_lower | at_upper).any()  # both kinds of bound occur here
  scale = np.abs(gradient).max()
  assert np.all(np.abs(r[free]) <= 1e-8 * scale)
  assert np.all(r[at_lower] >= -1e-8 * scale) and np.all(r[at_upper] <= 1e-8 * scale)
  # qpOASES, the active-set solver acados pairs with full condensing, finds the same step.
  n = len(d)
  qpoases = ca.conic("q", "qpoases", {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity(0, n)},
                     {"printLevel": "none"})
  other = np.asarray(qpoases(h=hessian, g=gradient, lbx=lower, ubx=upper)["x"]).ravel()
  assert qpoases.stats()["success"]
  np.testing.assert_allclose(d, other, atol=1e-9)
  # The fixed commands are kept, and no current leaves [0, ceiling].
  np.testing.assert_array_equal(out[:ctrl.problem.n_fixed], plan[:ctrl.problem.n_fixed])
  assert out.min() >= 0.0 and out.max() <= ctrl.problem.ceiling_ma


def test_iterated_on_one_problem_the_step_does_as_well_as_ipopts_iterations(gait_nmpc):
  # The real-time iteration converges over the pulses as the problem moves; held still, its
  # damped steps decrease the objective monotonically: measured 745 -> 396 deg^2 in 8 steps,
  # 0.64 of what IPOPT's 5 iterations (the ipopt scheme's) reach from the same start.
  ctrl, x, ref, _ = gait_nmpc
  p = ctrl.problem
  guess = np.full((p.n_commands, 2), ctrl._guess_ma)
  step = GaussNewtonStep(p, 100.0)
  plan = guess
  objectives = [p.objective(x, plan, ref)]
  for _ in range(8):
    plan = step.step(x, plan, ref)
    objectives.append(p.objective(x, plan, ref))
  assert all(b <= a * (1 + 1e-9) for a, b in zip(objectives, objectives[1:]))  # monotone
  ipopt = p.objective(x, p.solve(x, ref, guess).currents_ma, ref)
  assert objectives[-1] <= ipopt and objectives[-1] < 0.6 * objectives[0]


def test_the_nmpc_takes_one_step_per_pulse_and_reports_its_scheme():
  from fesmj.tracking import run_tracking
  m = run_tracking("gait", controller="nmpc", profile="clinical", backend="analytic",
                   duration_s=1.0).metrics
  assert m["nmpc_scheme"] == "rti" and m["unconverged_solves"] is None
  assert m["solves"] == m["computation_samples"] == 30
  ipopt = run_tracking("gait", controller="nmpc", profile="clinical", backend="analytic",
                       duration_s=1.0, overrides={"ctrl.scheme": "ipopt"}).metrics
  assert ipopt["nmpc_scheme"] == "ipopt" and ipopt["unconverged_solves"] >= 0
  assert ipopt["rms_error_deg"] != m["rms_error_deg"]


def test_a_retried_step_is_damped_more_on_the_same_linearisation(gait_nmpc):
  # The Levenberg-Marquardt retry: each factor's step is shorter than the last, and the first
  # is the step at the damping itself.
  ctrl, x, ref, plan = gait_nmpc
  step = GaussNewtonStep(ctrl.problem, 0.53)
  plans = list(step.steps(x, plan, ref, (1.0, 10.0, 100.0)))
  np.testing.assert_array_equal(plans[0], step.step(x, plan, ref))
  lengths = [np.linalg.norm(p - plan) for p in plans]
  assert lengths[0] > lengths[1] > lengths[2] > 0.0
  # Each is the QP's answer at its damping (the same linearisation).
  for factor, p in zip((1.0, 10.0, 100.0), plans):
    hessian, gradient, lower, upper, z0 = step.qp(x, plan, ref, damping=0.53 * factor)
    d = p[ctrl.problem.decided].ravel() / ctrl.problem.ceiling_ma - z0
    free = (d > lower + 1e-9) & (d < upper - 1e-9)
    r = hessian @ d + gradient
    assert np.all(np.abs(r[free]) <= 1e-8 * np.abs(gradient).max())


def test_the_qp_built_in_casadi_is_the_plain_numpy_one(gait_nmpc):
  # The QP is assembled in CasADi's own arithmetic (no BLAS); the plain reference: the
  # Gauss-Newton formulas of the module docstring in numpy, from the same linearisation.
  ctrl, x, ref, plan = gait_nmpc
  p = ctrl.problem
  step = GaussNewtonStep(p, 0.29)
  theta, jac = (np.asarray(a) for a in step._linearise(x, plan.T))
  theta = theta.ravel()
  w = np.asarray(p.node_weight)
  charge_weight, effort_weight = p._weights
  e = effort_weight * p.ceiling_ma ** 2
  z0 = plan[p.decided].ravel() / p.ceiling_ma
  per = np.repeat(p.period_s[p.decided], 2)
  charge = (charge_weight * per * p.drive.pulse_width_us * p.drive.frequency_hz * 1e-6
            * p.ceiling_ma)
  hessian = 2 * jac.T @ (w[:, None] * jac) + 2 * (e + 0.29) * np.eye(len(z0))
  gradient = 2 * jac.T @ (w * (theta - ref)) + charge + 2 * e * z0
  h, g, lower, upper, z = step.qp(x, plan, ref)
  np.testing.assert_allclose(h, hessian, rtol=1e-12, atol=1e-12 * np.abs(hessian).max())
  np.testing.assert_allclose(g, gradient, rtol=1e-12, atol=1e-12 * np.abs(gradient).max())
  np.testing.assert_array_equal(z, z0)
  np.testing.assert_array_equal(lower, -z0)
  np.testing.assert_array_equal(upper, 1.0 - z0)


def test_the_feedback_phase_corrects_the_prepared_step_for_the_state_and_the_reference(gait_nmpc):
  # Prepared at a predicted state and reference, the feedback from the measured ones: exact in
  # the reference (the gradient is linear in it); in the state, the initial-value embedding of
  # the real-time iteration: the linearised rollout's change 2 G' W (dTheta/dx0) dx, checked
  # against central differences of the rollout.
  ctrl, x, ref, plan = gait_nmpc
  step = GaussNewtonStep(ctrl.problem, 0.41)
  other_ref = ref + np.linspace(-3.0, 2.0, len(ref))
  prepared = step.prepare(x, plan, ref)
  exact = step.prepare(x, plan, other_ref)
  moved = (prepared.gradient + prepared.reference_gain @ (other_ref - prepared.reference_deg))
  np.testing.assert_allclose(moved, exact.gradient, rtol=1e-10,
                             atol=1e-10 * np.abs(exact.gradient).max())
  theta0, jac = (np.asarray(a) for a in step._linearise(x, plan.T))
  w = np.asarray(ctrl.problem.node_weight)
  for index, size in ((4, math.radians(1.5)), (5, 0.2), (2, 40.0), (0, 500.0)):
    offset = np.zeros(12)
    offset[index] = size * 1e-6
    up = np.asarray(step._linearise(x + offset, plan.T)[0]).ravel()
    down = np.asarray(step._linearise(x - offset, plan.T)[0]).ravel()
    expected = 2.0 * jac.T @ (w * (up - down) / 2.0)
    assert np.abs(expected).max() > 0.0, index
    np.testing.assert_allclose(prepared.state_gain @ offset, expected, rtol=1e-5,
                               atol=1e-6 * np.abs(expected).max())
  # The feedback's plan at the predicted state itself is the unprepared step's.
  np.testing.assert_array_equal(next(step.feedback(prepared, x)), step.step(x, plan, ref))


def test_the_nmpc_prepares_each_pulse_at_the_predicted_state_and_times_only_the_feedback():
  from fesmj.tracking import run_tracking
  m = run_tracking("gait", controller="nmpc", profile="clinical", backend="analytic",
                   duration_s=0.5).metrics
  # The computation the budget bounds is the feedback phase; the whole call adds the
  # preparation of the next pulse.
  assert m["computation_whole_max_s"] > m["computation_max_s"] > 0.0
