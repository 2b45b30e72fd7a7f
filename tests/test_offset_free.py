"""Offset-free estimation on the twin (issue 26, item 3): the twin predictor's disturbance, an
angular acceleration it adds to its own and estimates from the angle's residual
(controllers.twin_predictor), against MuJoCo under a known torque, its convergence with the step,
and a controller holding a knee its model gets wrong with no steady error."""

import math

import numpy as np
import pytest

from controllers.twin_predictor import TwinPredictor, _compiled_roll
from fesmj.config import RunConfig, SolverOptions
from fesmj.layouts import N_STATE, OMEGA, THETA, pack_plant
from fesmj.loop.closed_loop import ClosedLoop
from fesmj.loop.simulate import KneeState, simulate
from fesmj.plant.model import load_plant
from fesmj.plant.params import PlantParams
from fesmj.stimulator import StimulationCommand, StimulationParams
from fesmj.tracking import prepare_run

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


def _held(tmp_path, gain, controller="implicit_smc", duration_s=8.0):
  """``controller`` holding the physio knee at 80 deg (clinical loop, analytic backend) where the
  patient's shank is 4.55 kg and the controller's model keeps the nominal 3.5 kg."""
  csv = tmp_path / "hold.csv"
  csv.write_text(f"time_s,angle_deg\n0,80\n{duration_s},80\n")
  cfg = RunConfig.parse({"body.mass_kg": "4.55", "model.body.mass_kg": "3.5",
                         "ctrl.disturbance_gain_per_s2": repr(gain)},
                        controller=controller, reference_csv=str(csv), profile="clinical",
                        solver=SolverOptions(backend="analytic"))
  prepared = prepare_run(cfg)
  reference = prepared.scenario.reference
  assert reference(duration_s - 1.0)[0] == pytest.approx(math.radians(80.0))
  predictor, estimates = prepared.controller.predictor, []
  observe = predictor.observe

  def logged(time_s, angle_rad, velocity_rad_s):  # the estimate after each sample's correction
    observe(time_s, angle_rad, velocity_rad_s)
    estimates.append((time_s, predictor.disturbance_rad_s2))
  predictor.observe = logged
  sim = simulate(prepared.plant, prepared.stim, ClosedLoop(prepared.controller, reference),
                 duration_s=duration_s, backend="analytic", initial=prepared.initial,
                 control_period_steps=prepared.control_steps, sensor=cfg.sensor, seed=3)
  late = sim.time_s >= duration_s - 3.0
  estimates = np.array(estimates)
  return prepared, sim.angle_deg[late] - 80.0, estimates[estimates[:, 0] >= duration_s - 3.0, 1]


@pytest.mark.parametrize("controller", ["implicit_smc", "nmpc"])
def test_offset_free_hold_estimates_the_model_error_and_leaves_no_steady_error(tmp_path,
                                                                               controller):
  prepared, error, estimates = _held(tmp_path, 10.0, controller)
  # The model's error at the hold, in closed form: the gravity moment of the missing 1.05 kg
  # at 80 deg over the model's inertia (MODEL.md section 3), all else the model has exactly.
  body, g = prepared.plant.params.body, prepared.plant.params.gravity_m_s2
  want = (4.55 - 3.5) * g * body.com_m * math.cos(math.radians(80.0)) / body.inertia_kgm2
  assert body.mass_kg == 4.55 and want > 1.0
  # Its mean over the last 3 s (one sample's estimate carries the goniometer's noise).
  assert np.mean(estimates) == pytest.approx(want, rel=0.05)
  last = prepared.controller.predictor.disturbance_rad_s2
  assert prepared.controller.metrics()["disturbance_torque_nm"] == pytest.approx(
      last * body.inertia_kgm2)
  # Without the estimate the same hold keeps a steady offset (measured 1.71 deg implicit_smc,
  # 1.45 deg nmpc); with it what is left is the noise's and, for nmpc, its effort weight's
  # (measured 0.02 and 0.08 deg).
  _, plain, unestimated = _held(tmp_path, 0.0, controller)
  assert not unestimated.any()
  assert abs(np.mean(plain)) > 1.0
  assert abs(np.mean(error)) < 0.25 * abs(np.mean(plain))


def test_disturbance_gain_is_validated_and_off_by_default():
  from controllers.discrete_smc import ImplicitSMCParams
  from fesmj.errors import InputError
  assert ImplicitSMCParams().disturbance_gain_per_s2 == 0.0
  with pytest.raises(InputError, match="disturbance_gain_per_s2"):
    ImplicitSMCParams(disturbance_gain_per_s2=-1.0)
  pred = TwinPredictor(PlantParams(), STIM, 0.02, observer_gain=0.0, velocity_gain_per_s=0.0,
                       measurement_age_s=0.0, disturbance_gain_per_s2=0.0)
  pred.observe(0.0, 1.5, 0.0)
  pred.observe(0.02, 1.6, 0.0)
  assert pred.disturbance_rad_s2 == 0.0


def _nmpc(gain):
  cfg = RunConfig.parse({"ctrl.disturbance_gain_per_s2": repr(gain)}, controller="nmpc",
                        scenario="gait", profile="clinical",
                        solver=SolverOptions(backend="analytic"))
  return prepare_run(cfg)


def test_nmpc_problem_takes_the_disturbance_as_its_twin_does():
  with_estimate, without = _nmpc(10.0).controller, _nmpc(0.0).controller
  assert with_estimate.problem.disturbance and not without.problem.disturbance
  x = np.zeros(N_STATE)
  x[THETA] = math.radians(70.0)
  guess = with_estimate._guess()
  ref = with_estimate._reference_deg(0.0)
  # At no disturbance the two problems are one (the same objective to round-off) ...
  assert with_estimate.problem.objective(x, guess, ref, 0.0) == pytest.approx(
      without.problem.objective(x, guess, ref), rel=1e-12)
  with pytest.raises(ValueError, match="disturbance"):
    without.problem.objective(x, guess, ref, 1.0)
  # ... and a disturbance a moves the first node's angle by a t^2 / 2 (the muscles' answer to
  # the motion is second order in t over the first few ms).
  accel = 2.5
  states0 = with_estimate.problem.simulate(x, guess, 0.0)
  states1 = with_estimate.problem.simulate(x, guess, accel)
  t = with_estimate.problem.node_time_s
  moved = states1[:, THETA] - states0[:, THETA]
  assert moved[0] == 0.0 and moved[-1] > 0.0
  first = with_estimate.problem.segments[0].steps * with_estimate.problem.h
  assert moved[1] == pytest.approx(0.5 * accel * first ** 2, rel=0.02)
  assert t[0] > 0.0


def test_nmpc_rti_feedback_moves_the_gradient_by_the_disturbance_as_by_the_state():
  # The feedback phase's correction for the disturbance is the Gauss-Newton one, as the state's
  # (rti module docstring): 2 G' W dTheta/da, G the prepared Jacobian; dTheta/da here by a
  # central difference of the rollout.
  ctrl = _nmpc(10.0).controller
  x = np.zeros(N_STATE)
  x[THETA] = math.radians(70.0)
  guess, ref = ctrl._guess(), ctrl._reference_deg(0.0)
  step = ctrl.rti
  prepared = step.prepare(x, guess, ref, 0.4)
  delta = 1e-4
  theta_up = np.asarray(step._linearise(x, guess.T, 0.4 + delta)[0]).ravel()
  theta_down = np.asarray(step._linearise(x, guess.T, 0.4 - delta)[0]).ravel()
  _, jac = step._linearise(x, guess.T, 0.4)
  weighted = np.asarray(jac) * np.asarray(ctrl.problem.node_weight)[:, None]
  want = 2.0 * weighted.T @ ((theta_up - theta_down) / (2 * delta))
  assert np.abs(want).max() > 1.0
  assert prepared.accel_gain[:, 0] == pytest.approx(want, rel=1e-5, abs=1e-6 * np.abs(want).max())
  # feedback() applies it: a plan under another disturbance differs from the prepared one's.
  same = next(step.feedback(prepared, x, ref, accel=0.4))
  other = next(step.feedback(prepared, x, ref, accel=3.0))
  assert np.abs(other - same).max() > 1e-3
