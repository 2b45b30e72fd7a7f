"""The NMPC controller (issue 13 item 3): known answers on small cases, and its real-time
figures in the run's metrics."""

import math

import numpy as np
import pytest

import controllers
from fesmj.config import RunConfig
from fesmj.errors import InputError


class Constant:
  """A reference held at ``deg`` (rad, rad/s)."""

  def __init__(self, deg):
    self.angle = math.radians(deg)

  def __call__(self, t):
    return self.angle, 0.0


def _nmpc(ref_deg, **over):
  # Known answers are the law's optimum: solved to convergence by IPOPT (not the run default's
  # real-time iteration), with an effort weight that makes the rest's answer "no current"
  # clear.
  config = RunConfig.parse({}, preset="paper", controller="hosm", scenario="steps")
  plant = config.load_plant().params
  settings = {"period_s": "0.02", "horizon_s": "0.2", "step_s": "0.02", "max_iterations": "50",
              "effort_weight": "1e-5", "scheme": "ipopt", **over}
  return controllers.make_controller("nmpc", settings, stim=config.stimulation,
                                     reference=Constant(ref_deg), plant=plant)


def test_nmpc_at_rest_on_its_reference_recruits_no_fibre():
  # the paper's knee at 90 deg is at rest (gravity and moment arms balance): holding it needs
  # no force, and the effort penalty keeps both currents at or below the 20 mA threshold
  ctrl = _nmpc(90.0)
  for k in range(3):
    cmd = ctrl(0.02 * k, math.pi / 2, 0.0, math.pi / 2, 0.0)
    assert cmd.current_q_ma <= 20.0 + 1e-6 and cmd.current_h_ma <= 20.0 + 1e-6


def test_nmpc_flexes_towards_a_reference_above_the_knee():
  ctrl = _nmpc(110.0)
  cmd = ctrl(0.0, math.pi / 2, 0.0, math.radians(110.0), 0.0)
  assert cmd.current_h_ma > 20.0 > cmd.current_q_ma  # the hamstrings flex, the quadriceps rest
  ctrl = _nmpc(70.0)
  cmd = ctrl(0.0, math.pi / 2, 0.0, math.radians(70.0), 0.0)
  assert cmd.current_q_ma > 20.0 > cmd.current_h_ma


def test_nmpc_reports_its_solve_times_against_the_period():
  ctrl = _nmpc(100.0, period_s="0.001", horizon_s="0.02", step_s="0.005")
  for k in range(4):
    ctrl(0.001 * k, math.pi / 2, 0.0, math.radians(100.0), 0.0)
  m = ctrl.metrics()
  assert m["solves"] == 4
  times = ctrl.solve_times_s
  assert m["missed_deadlines"] == sum(t > 0.001 for t in times)
  assert m["solve_time_max_s"] == max(times) > 0
  assert min(times) <= m["solve_time_median_s"] <= max(times)
  slow = _nmpc(100.0, period_s="2.0", horizon_s="4.0", step_s="0.5")
  slow(0.0, math.pi / 2, 0.0, math.radians(100.0), 0.0)
  assert slow.metrics()["missed_deadlines"] == 0  # a solve takes far less than 2 s


def test_nmpc_refuses_a_period_it_cannot_solve_in():
  with pytest.raises(InputError, match="ctrl.period_s"):
    _nmpc(90.0, period_s="1e-4")


@pytest.mark.parametrize("key", ["xi_q", "u_nom", "tau2", "feedforward"])
def test_nmpc_refuses_and_does_not_list_keys_it_would_ignore(key):
  # It sets both currents itself (no allocation) and its model previews the reference.
  with pytest.raises(InputError, match=f"ctrl.{key}.*nmpc"):
    _nmpc(90.0, **{key: "0.5"})
  assert not any(row[0] == f"ctrl.{key}" for row in controllers.controller_parameter_rows("nmpc"))
  assert any(row[0] == "ctrl.xi_q" for row in controllers.controller_parameter_rows("hosm"))


def test_nmpc_run_puts_its_real_time_figures_in_the_metrics():
  from fesmj.tracking import run_tracking
  run = run_tracking("steps", controller="nmpc", backend="analytic", preset="paper",
                     duration_s=0.2, overrides={"ctrl.period_s": "0.02", "ctrl.horizon_s": "0.1",
                                                "ctrl.step_s": "0.02"})
  m = run.metrics
  assert m["controller"] == "nmpc" and m["solves"] == 10
  assert {"solve_time_max_s", "solve_time_median_s", "missed_deadlines"} <= set(m)
  assert m["control_period_s"] == 0.02


def test_a_scenarios_co_contraction_setting_does_not_reach_nmpc_but_a_users_is_refused():
  from fesmj.scenarios.closed_loop import get_scenario
  from fesmj.tracking import make_run_controller
  config = RunConfig.parse({}, preset="paper", controller="hosm", scenario="onoff")
  onoff = get_scenario("onoff")
  assert dict(onoff.controller_overrides)["xi_q"] is not None  # the scenario sets it
  plant = config.load_plant().params
  ctrl = make_run_controller("nmpc", {"period_s": "0.02"}, onoff, config.stimulation, plant)
  assert ctrl.name == "nmpc"
  hosm = make_run_controller("hosm", {}, onoff, config.stimulation, plant)
  assert hosm.allocation.params.xi_q == float(dict(onoff.controller_overrides)["xi_q"])
  with pytest.raises(InputError, match="ctrl.xi_q"):
    make_run_controller("nmpc", {"period_s": "0.02", "xi_q": "0"}, onoff, config.stimulation,
                        plant)


def test_nmpc_starts_each_solve_from_the_twin_observer_fed_what_it_sent():
  # The state a solve starts from is the twin observer's (controllers.twin_predictor), driven
  # by the commands the NMPC sent and corrected by the measured angles: replayed here on a
  # second observer with the same (distinct) gains, the states agree exactly.
  from controllers.twin_predictor import TwinPredictor
  # The fixed-gain observer (ctrl.estimator luenberger; the Kalman filter's own tests are in
  # tests/test_offset_free.py).
  gains = dict(observer_gain="0.45", velocity_gain_per_s="2.5", measurement_age_s="0.004")
  ctrl = _nmpc(100.0, estimator="luenberger", **gains)
  starts = []
  solve = ctrl.problem.solve

  def spy(x0, *args, **kwargs):
    starts.append(np.array(x0, dtype=float))
    return solve(x0, *args, **kwargs)

  ctrl.problem.solve = spy
  config = RunConfig.parse({}, preset="paper", controller="hosm", scenario="steps")
  twin = TwinPredictor(config.load_plant().params, config.stimulation, 0.02, observer_gain=0.45,
                       velocity_gain_per_s=2.5, measurement_age_s=0.004,
                       budget_s=ctrl.budget_s)
  assert ctrl.budget_s > 0.0  # its default, which its twin must know as well
  measured = [(math.pi / 2, 0.0), (math.pi / 2 + 0.01, 0.3), (math.pi / 2 + 0.03, 0.2)]
  for k, (angle, rate) in enumerate(measured):
    cmd = ctrl(0.02 * k, angle, rate, math.radians(100.0), 0.0)
    twin.observe(0.02 * k, angle, rate)
    np.testing.assert_array_equal(starts[-1], twin.x)
    twin.send(0.02 * k, cmd.current_q_ma, cmd.current_h_ma)
  assert starts[1][4] != starts[0][4]  # the measurement moved the twin
  assert [row[1:] for row in ctrl.predictor.sent] == [row[1:] for row in twin.sent]


def test_nmpc_keeps_its_warm_start_where_a_solve_ends_worse():
  # A solve stopped at its iteration limit can end worse than its warm start (the last plan
  # shifted): then the plan is kept and counted. Here a solve is made to return no current at
  # all for a reference 20 deg above the knee, which the shifted plan tracks far better.
  import dataclasses
  ctrl = _nmpc(110.0)
  ctrl(0.0, math.pi / 2, 0.0, math.radians(110.0), 0.0)
  assert ctrl.metrics()["fallback_solves"] == 0  # a converged solve beats its first guess
  shifted = ctrl._plan[ctrl._past + 1].copy()
  solve = ctrl.problem.solve

  def no_current(*args, **kwargs):
    out = solve(*args, **kwargs)
    currents = out.currents_ma.copy()
    currents[ctrl._past:] = 0.0
    return dataclasses.replace(out, currents_ma=currents)

  ctrl.problem.solve = no_current
  cmd = ctrl(0.02, math.pi / 2, 0.0, math.radians(110.0), 0.0)
  assert ctrl.metrics()["fallback_solves"] == 1
  expected = np.maximum(shifted, ctrl._threshold_ma)
  assert (cmd.current_q_ma, cmd.current_h_ma) == pytest.approx(tuple(expected))
  assert cmd.current_h_ma > 20.0  # the kept plan still flexes


def test_the_compiled_single_shooting_pass_is_the_segment_by_segment_one():
  # ShootingProblem.simulate and .objective (one expanded CasADi function, evaluated at every
  # pulse) against the plain path: the segments called one by one (rollout) and the objective
  # written out (weighted mean square error plus the effort on the decided currents).
  ctrl = _nmpc(104.0, period_s="0.02", horizon_s="0.12", step_s="0.01", effort_weight="3e-6")
  problem = ctrl.problem
  rng = np.random.default_rng(7)
  currents = rng.uniform(0.0, 90.0, size=(problem.n_commands, 2))
  from fesmj.layouts import N_STATE, STATE_NAMES
  start = dict(k_q=310.0, k_h=520.0, F_q=17.0, F_h=29.0, theta=1.61, omega=0.37, phi_q=0.02,
               phi_h=0.05)  # the pulse-driven activation's states at rest (binary input)
  x0 = np.array([start.get(name, 0.0) for name in STATE_NAMES])
  ref = 95.0 + 9.0 * np.sin(np.arange(len(problem.node_time_s)) / 3.0)
  n_seg = len(problem.segments)
  end, theta = problem.rollout(x0, currents, 0, n_seg)
  states = problem.simulate(x0, currents)
  assert states.shape == (n_seg + 1, N_STATE)
  np.testing.assert_allclose(states[0], x0, rtol=0, atol=0)
  np.testing.assert_allclose(states[-1], end, rtol=1e-12, atol=1e-9)
  err = np.degrees(theta) - ref
  plain = (np.dot(problem.node_weight, err * err)
           + 3e-6 * np.sum(currents[problem.decided] ** 2))
  assert problem.objective(x0, currents, ref) == pytest.approx(plain, rel=1e-12)


@pytest.mark.parametrize("worse_by, kept", [(1e-13, False), (1e-6, True)])
def test_the_warm_start_is_kept_only_when_a_solve_is_worse_beyond_round_off(worse_by, kept):
  # Two objectives within round-off of each other (1e-13 relative, the last bits another BLAS
  # or CPU changes) keep the solve; a solve worse by 1e-6 relative, beyond FALLBACK_MARGIN,
  # gives the warm start back.
  from controllers.nmpc import FALLBACK_MARGIN
  assert 1e-13 < FALLBACK_MARGIN < 1e-6
  ctrl = _nmpc(110.0)
  ctrl(0.0, math.pi / 2, 0.0, math.radians(110.0), 0.0)
  calls = []

  def solve_slightly_worse(x, currents, ref, accel=0.0):
    # The warm start's objective (asked first), then the solve's: 2.5 deg^2 and that much more.
    calls.append(currents)
    return 2.5 if len(calls) % 2 == 1 else 2.5 * (1.0 + worse_by)

  ctrl.problem.objective = solve_slightly_worse
  ctrl(0.02, math.pi / 2, 0.0, math.radians(110.0), 0.0)
  assert len(calls) == 2
  assert ctrl.metrics()["fallback_solves"] == int(kept)
