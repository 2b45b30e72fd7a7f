"""Estimation on the twin (issue 26, item 3): the twin predictor's disturbance, an angular
acceleration it adds to its own (controllers.twin_predictor), against MuJoCo under a known
torque and converging with the step; the joint Kalman filter of its strengths, inertia and mass
(controllers.estimation) on its own model and on a patient; the NMPC's plan under the estimate;
and controllers holding a knee their model gets wrong with no steady error."""

import math

import numpy as np
import pytest

from controllers.twin_predictor import TwinPredictor, _compiled_roll
from fesmj.config import RunConfig, SolverOptions
from fesmj.layouts import INERTIA, N_STATE, OMEGA, THETA, pack_plant
from fesmj.loop.closed_loop import ClosedLoop
from fesmj.loop.simulate import KneeState, simulate
from fesmj.plant.model import load_plant
from fesmj.plant.params import PlantParams
from fesmj.stimulator import StimulationCommand, StimulationParams
from fesmj.optimal.problem import NO_ESTIMATE
from fesmj.tracking import prepare_run, run_config_tracking

STIM = StimulationParams()


def _silent(t, angle, velocity):
  return StimulationCommand(current_q_ma=0.0, current_h_ma=0.0, pulse_width_us=STIM.pulse_width_us)


def _roll(plant, accel, t1, h):
  """The twin's state at t1 from rest at 90 deg, no command, with ``accel`` added (rad/s^2)."""
  out = np.empty(N_STATE)
  x0 = np.zeros(N_STATE)
  x0[THETA] = math.pi / 2
  stage = (STIM.pulse_width_us, False, STIM.pulse_active_s, STIM.contraction_rate_per_s,
           STIM.relaxation_rate_per_s, STIM.threshold_charge_uc, STIM.saturation_charge_uc, False)
  releases = ((False, 0.02, 1.0), (False, 0.02, 1.0))
  _compiled_roll()(x0, 0.0, t1, h, (np.zeros(0), np.zeros(0), np.zeros(0)), (0.0, 0.0), stage,
                   releases, np.array(pack_plant(plant), dtype=float), accel, out)
  return out


def test_twin_with_a_disturbance_follows_mujoco_under_that_torque():
  # The paper's knee from rest at 90 deg, no stimulation, a constant 1.3 N m flexing torque
  # (MuJoCo's qfrc_applied): the twin with accel = torque / I follows it; without, it stays.
  plant = load_plant()
  torque, t1 = 1.3, 0.4
  sim = simulate(plant, STIM, _silent, duration_s=t1, backend="mujoco",
                 initial=KneeState(), external_torque=lambda t: torque)
  accel = torque / plant.params.body.inertia_kgm2
  twin = _roll(plant.params, accel, t1, 1e-4)
  assert abs(sim.angle_deg[-1] - 90.0) > 20.0  # the torque moved the knee a long way
  assert math.degrees(twin[THETA]) == pytest.approx(sim.angle_deg[-1], abs=1e-3)
  assert twin[OMEGA] == pytest.approx(sim.velocity_rad_s[-1], abs=1e-4)
  still = _roll(plant.params, 0.0, t1, 1e-4)
  assert math.degrees(still[THETA]) == pytest.approx(90.0, abs=1e-9)


def test_twin_disturbance_splitting_converges_with_the_step():
  # The disturbance enters by Strang splitting around the RK4 step: halving the step divides
  # the error (against a 1e-6 s reference) by at least 4 (second order; measured about 4-16).
  plant = PlantParams()
  ref = _roll(plant, 3.1, 0.3, 1e-6)[THETA]
  errors = [abs(_roll(plant, 3.1, 0.3, h)[THETA] - ref) for h in (4e-3, 2e-3, 1e-3)]
  assert errors[0] > 0.0 and errors[1] > 0.0
  assert errors[0] / errors[1] > 3.5 and errors[1] / errors[2] > 3.5


def _held(tmp_path, settings, controller="implicit_smc", duration_s=8.0):
  """``controller`` (``ctrl.*`` ``settings``) holding the physio knee at 80 deg (clinical loop,
  analytic backend) where the patient's shank is 4.55 kg and the controller's model keeps the
  nominal 3.5 kg; over the last 3 s, the angle's error (deg), and at each sample the
  disturbance d (rad/s^2) and the twin's own angular acceleration before its correction
  (rad/s^2: 0 where its model, estimate included, explains the hold)."""
  csv = tmp_path / "hold.csv"
  csv.write_text(f"time_s,angle_deg\n0,80\n{duration_s},80\n")
  cfg = RunConfig.parse({"body.mass_kg": "4.55", "model.body.mass_kg": "3.5",
                         **{f"ctrl.{k}": v for k, v in settings.items()}},
                        controller=controller, reference_csv=str(csv), profile="clinical",
                        solver=SolverOptions(backend="analytic"))
  prepared = prepare_run(cfg)
  reference = prepared.scenario.reference
  assert reference(duration_s - 1.0)[0] == pytest.approx(math.radians(80.0))
  predictor, explained = prepared.controller.predictor, []
  observe = predictor.observe

  def logged(time_s, angle_rad, velocity_rad_s):
    observe(time_s, angle_rad, velocity_rad_s)
    explained.append((time_s, predictor.disturbance_rad_s2, predictor.acceleration_rad_s2))
  predictor.observe = logged
  sim = simulate(prepared.plant, prepared.stim, ClosedLoop(prepared.controller, reference),
                 duration_s=duration_s, backend="analytic", initial=prepared.initial,
                 control_period_steps=prepared.control_steps, sensor=cfg.sensor, seed=3)
  late = sim.time_s >= duration_s - 3.0
  explained = np.array(explained)
  return prepared, sim.angle_deg[late] - 80.0, explained[explained[:, 0] >= duration_s - 3.0, 1:]


LUENBERGER = {"estimator": "luenberger", "disturbance_gain_per_s2": "10"}


@pytest.mark.parametrize("controller", ["implicit_smc", "nmpc"])
@pytest.mark.parametrize("settings", [LUENBERGER, {}], ids=["luenberger", "kalman"])
def test_offset_free_hold_estimates_the_model_error_and_leaves_no_steady_error(
    tmp_path, controller, settings):
  prepared, error, estimated = _held(tmp_path, settings, controller)
  # The model's error at the hold, in closed form: the gravity moment of the missing 1.05 kg
  # at 80 deg over the model's inertia (MODEL.md section 3), all else the model has exactly.
  body, g = prepared.plant.params.body, prepared.plant.params.gravity_m_s2
  want = (4.55 - 3.5) * g * body.com_m * math.cos(math.radians(80.0)) / body.inertia_kgm2
  assert body.mass_kg == 4.55 and want > 1.0
  # Means over the last 3 s (one sample's estimate carries the goniometer's noise). The fixed
  # gains' d is that error (measured within 1.3 %); the filter spreads it over d and its
  # scales, so its check is the twin's acceleration at the hold: 0 when the estimate explains
  # the hold, negative without one (the model's lighter shank, held by the same forces).
  if settings is LUENBERGER:
    assert np.mean(estimated[:, 0]) == pytest.approx(want, rel=0.05)
  assert abs(np.mean(estimated[:, 1])) < 0.15 * want  # (measured 0.04 want; 0.53 without)
  metrics = prepared.controller.metrics()
  assert metrics["disturbance_torque_nm"] == pytest.approx(
      prepared.controller.predictor.disturbance_rad_s2 * prepared.controller.predictor.p[
          INERTIA])
  # Without an estimate the same hold keeps a steady offset (measured 1.71 deg implicit_smc,
  # 1.45 deg nmpc); with one what is left is the noise's and, for nmpc, its effort weight's
  # (measured 0.02-0.08 deg).
  _, plain, unestimated = _held(tmp_path, {"estimator": "luenberger"}, controller)
  assert not unestimated[:, 0].any()
  assert np.mean(unestimated[:, 1]) < -0.3 * want  # (measured -0.53 want: the observer's
  #                                                   corrections carry the rest)
  assert abs(np.mean(plain)) > 1.0
  assert abs(np.mean(error)) < 0.25 * abs(np.mean(plain))


def test_estimator_settings_are_validated_and_the_filter_is_the_default():
  from controllers.discrete_smc import ImplicitSMCParams
  from controllers.estimation import Estimator
  from fesmj.errors import InputError
  assert ImplicitSMCParams().disturbance_gain_per_s2 == 0.0
  assert ImplicitSMCParams().estimator is Estimator.KALMAN
  for field in ("disturbance_gain_per_s2", "angle_noise_deg", "scale_prior"):
    with pytest.raises(InputError, match=field):
      ImplicitSMCParams(**{field: -1.0})
  pred = TwinPredictor(PlantParams(), STIM, 0.02, observer_gain=0.0, velocity_gain_per_s=0.0,
                       measurement_age_s=0.0, disturbance_gain_per_s2=0.0)
  pred.observe(0.0, 1.5, 0.0)
  pred.observe(0.02, 1.6, 0.0)
  assert pred.disturbance_rad_s2 == 0.0 and not pred.estimates
  assert pred.estimate == (0.0, 1.0, 1.0, 1.0, 1.0) and pred.estimate_metrics() == {}


@pytest.mark.parametrize("controller", ["implicit_smc", "ilc", "nmpc", "ilc_nmpc"])
def test_a_fixed_gain_beside_the_filter_is_refused_by_every_twin_controller(controller):
  # Each controller's parameter record has its own __post_init__; the check sits where every
  # one of them builds its twin (TwinPredictor.observing), so none ignores the gain silently.
  import controllers
  from fesmj.errors import InputError
  from fesmj.scenarios.references import StepReference
  extra = {"implicit_smc": {}, "ilc": {"stride_period_s": "1.0"}, "nmpc": {"period_s": "0.05"},
           "ilc_nmpc": {"period_s": "0.05", "stride_period_s": "1.0"}}[controller]
  for field, value in (("observer_gain", "0.45"), ("velocity_gain_per_s", "2.5"),
                       ("disturbance_gain_per_s2", "7")):
    with pytest.raises(InputError, match=f"ctrl.{field}"):
      controllers.make_controller(controller, {field: value, **extra}, stim=STIM,
                                  plant=PlantParams(), reference=StepReference())
  built = controllers.make_controller(controller, {"estimator": "luenberger",
                                                   "observer_gain": "0.45", **extra},
                                      stim=STIM, plant=PlantParams(), reference=StepReference())
  assert built.predictor.observer_gain == 0.45 and built.predictor.kalman is None


def test_joint_kalman_converges_to_known_parameters_on_a_double_integrator():
  # The filter's own model, simulated exactly: theta'' = phi(t) . p_true with p_true = (d,
  # s_q - 1, ...) as deviations, regressors that excite each parameter differently, the angle
  # measured with white noise of the assumed size. The estimate must come to p_true, far
  # inside its prior (0.25).
  from controllers.estimation import JointKalman, KalmanParams
  params = KalmanParams(angle_noise_deg=0.05, acceleration_noise_rad_s2=0.01,
                        disturbance_walk_rad_s2=0.0, scale_walk=0.0, scale_prior=0.25)
  kf = JointKalman(params, disturbance_prior_rad_s2=2.0)
  truth = np.array([0.7, -0.12, 0.09, 0.15, -0.06])  # d rad/s^2, then the scales' deviations
  rng = np.random.default_rng(11)
  t_s, period = 0.0, 1.0 / 30.0
  theta = omega = twin_theta = twin_omega = 0.0
  for _ in range(3000):
    phi = np.array([1.0, 4.0 * math.sin(1.3 * t_s), 3.0 * math.cos(2.1 * t_s),
                    -5.0 * math.sin(0.7 * t_s + 1.0), 2.0 * math.cos(0.4 * t_s)])
    acc_true = float(np.sum(phi * truth))
    estimate = kf.parameters - np.array([0.0, 1.0, 1.0, 1.0, 1.0])
    acc_twin = float(np.sum(phi * estimate))
    theta, omega = theta + period * omega + 0.5 * period ** 2 * acc_true, omega + period * acc_true
    twin_theta = twin_theta + period * twin_omega + 0.5 * period ** 2 * acc_twin
    twin_omega = twin_omega + period * acc_twin
    measured = theta + math.radians(0.05) * rng.standard_normal()
    correction = kf.correct(period, phi, measured - twin_theta)
    twin_theta += correction[0]
    twin_omega += correction[1]
    t_s += period
  got = kf.parameters - np.array([0.0, 1.0, 1.0, 1.0, 1.0])
  np.testing.assert_allclose(got, truth, atol=0.02)
  # The covariance stays symmetric and positive definite.
  assert np.allclose(kf.covariance, kf.covariance.T)
  assert np.linalg.eigvalsh(kf.covariance).min() > 0.0


def test_the_filter_identifies_each_muscles_strength_on_a_multisine():
  # The physio knee with its quadriceps 20 % weaker and its hamstrings 20 % stronger than the
  # model (clinical loop, implicit_smc, a 15 s multisine): the filter's strength scales come to
  # the ratios (measured 0.795 and 1.197), and the run is tracked as on the exact knee.
  cfg = RunConfig.parse({"quadriceps.max_force_n": "1000", "model.quadriceps.max_force_n": "1250",
                         "hamstrings.max_force_n": "480", "model.hamstrings.max_force_n": "400"},
                        controller="implicit_smc", scenario="multisine", profile="clinical",
                        duration_s=15.0, solver=SolverOptions(backend="analytic",
                                                              record_every=10))
  metrics = run_config_tracking(cfg).metrics
  assert metrics["quadriceps_strength_scale"] == pytest.approx(0.8, abs=0.05)
  assert metrics["hamstrings_strength_scale"] == pytest.approx(1.2, abs=0.05)
  assert metrics["rms_error_deg"] < 0.5


def _nmpc(settings):
  cfg = RunConfig.parse({f"ctrl.{k}": v for k, v in settings.items()}, controller="nmpc",
                        scenario="gait", profile="clinical",
                        solver=SolverOptions(backend="analytic"))
  return prepare_run(cfg)


def test_nmpc_problem_takes_the_estimate_as_its_twin_does():
  with_estimate = _nmpc({}).controller
  without = _nmpc({"estimator": "luenberger"}).controller
  assert with_estimate.problem.disturbance and not without.problem.disturbance
  x = np.zeros(N_STATE)
  x[THETA] = math.radians(70.0)
  guess = with_estimate._guess()
  ref = with_estimate._reference_deg(0.0)
  # At no estimate the two problems are one (the same objective to round-off) ...
  assert with_estimate.problem.objective(x, guess, ref, NO_ESTIMATE) == pytest.approx(
      without.problem.objective(x, guess, ref), rel=1e-12)
  with pytest.raises(ValueError, match="estimate"):
    without.problem.objective(x, guess, ref, (1.0, 1.0, 1.0, 1.0, 1.0))
  # ... a disturbance a moves the first node's angle by a t^2 / 2 (the muscles' answer to the
  # motion is second order in t over the first few ms) ...
  accel = 2.5
  states0 = with_estimate.problem.simulate(x, guess, NO_ESTIMATE)
  states1 = with_estimate.problem.simulate(x, guess, (accel, 1.0, 1.0, 1.0, 1.0))
  moved = states1[:, THETA] - states0[:, THETA]
  assert moved[0] == 0.0 and moved[-1] > 0.0
  first = with_estimate.problem.segments[0].steps * with_estimate.problem.h
  assert moved[1] == pytest.approx(0.5 * accel * first ** 2, rel=0.02)
  # ... and the scales are the twin's: a heavier shank flexes the knee more at 70 deg, a
  # doubled inertia halves the first node's angular acceleration's effect.
  heavier = with_estimate.problem.simulate(x, guess, (0.0, 1.0, 1.0, 1.0, 1.3))
  assert heavier[1, THETA] > states0[1, THETA]
  fall = states0[1, THETA] - x[THETA]
  half = with_estimate.problem.simulate(x, guess, (0.0, 1.0, 1.0, 2.0, 1.0))[1, THETA] - x[THETA]
  assert half == pytest.approx(0.5 * fall, rel=0.02)


def test_nmpc_rti_feedback_moves_the_gradient_by_the_estimate_as_by_the_state():
  # The feedback phase's correction for the estimate is the Gauss-Newton one, as the state's
  # (rti module docstring): 2 G' W dTheta/dp, G the prepared Jacobian; dTheta/dp here by a
  # central difference of the rollout in each entry.
  ctrl = _nmpc({}).controller
  x = np.zeros(N_STATE)
  x[THETA] = math.radians(70.0)
  guess, ref = ctrl._guess(), ctrl._reference_deg(0.0)
  step = ctrl.rti
  at = np.array([0.4, 0.9, 1.1, 1.05, 0.95])
  prepared = step.prepare(x, guess, ref, at)
  _, jac = step._linearise(x, guess.T, at)
  weighted = np.asarray(jac) * np.asarray(ctrl.problem.node_weight)[:, None]
  for k, delta in enumerate((1e-4, 1e-6, 1e-6, 1e-6, 1e-6)):
    up, down = at.copy(), at.copy()
    up[k] += delta
    down[k] -= delta
    theta_up = np.asarray(step._linearise(x, guess.T, up)[0]).ravel()
    theta_down = np.asarray(step._linearise(x, guess.T, down)[0]).ravel()
    want = 2.0 * weighted.T @ ((theta_up - theta_down) / (2 * delta))
    assert np.abs(want).max() > 1e-3
    assert prepared.estimate_gain[:, k] == pytest.approx(
        want, rel=1e-4, abs=1e-5 * np.abs(want).max())
  # feedback() applies it: a plan under another disturbance differs from the prepared one's.
  same = next(step.feedback(prepared, x, ref, estimate=at))
  other = next(step.feedback(prepared, x, ref, estimate=at + np.array([3.0, 0, 0, 0, 0])))
  assert np.abs(other - same).max() > 1e-3
