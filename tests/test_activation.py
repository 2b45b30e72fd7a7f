"""The pulse-driven activation (``activation.model`` ding2003): Ding, Wexler & Binder-Macleod
2003's calcium stage in front of the Hill-Huxley element. Its physics (force-frequency, fusion,
the doublet's summation, Ding's own isometric dynamics without a series spring), its numerics
(convergence with the step) and its paths (MuJoCo and the twin, compiled and plain, the
controllers' twin predictor, the optimiser's CasADi model), and what refuses it."""

import math

import numpy as np
import pytest

from fesmj.config import RunConfig
from fesmj.errors import InputError
from fesmj.layouts import ACT_CALCIUM, ACT_FORCE, ACT_RELEASE
from fesmj.loop.delivery import pulse_release
from fesmj.plant.muscle import activation_drive
from fesmj.validation.isometric import (isometric_force, isometric_states, pulse_inputs,
                                        train_inputs)
from fesmj.validation.protocols import _full_current

PULSED = {"quadriceps.activation.model": "ding2003", "hamstrings.activation.model": "ding2003"}
H = 1e-4


@pytest.fixture(scope="module")
def physio():
  return RunConfig.parse(PULSED, preset="physio")


def _steady(config, frequency_hz, h=H, start=0.1, end=1.6):
  """Mean isometric force over the last 0.3 s of a train at full recruitment, and its ripple
  ((max - min) / max) over the train's last three periods."""
  stim, q = config.stimulation, config.plant.quadriceps
  u, a = train_inputs(stim, q, current_ma=_full_current(stim), trains=[(start, end)],
                      duration_s=end, timestep_s=h, frequency_hz=float(frequency_hz))
  force, _ = isometric_force(q, u, a, h)
  t = np.arange(len(force)) * h
  last = force[(t >= end - 3.0 / frequency_hz) & (t < end)]
  return float(force[(t >= end - 0.3) & (t < end)].mean()), float(np.ptp(last) / last.max())


def test_force_frequency_rises_strictly_from_10_to_100_hz_where_the_binary_input_saturates(
    physio):
  pulsed = {f: _steady(physio, f)[0] for f in (10, 20, 30, 50, 80, 100)}
  ratio = {f: v / pulsed[100] for f, v in pulsed.items()}
  values = [ratio[f] for f in sorted(ratio)]
  assert all(b > a for a, b in zip(values, values[1:])), ratio
  # Ding et al. 2003's model with its rest parameters gives 0.53, 0.76, 0.85, 0.93 at 10, 20,
  # 30, 50 Hz (fesmj/data/validation/force_frequency.csv); the series spring and the
  # stiffness state move fesmj's by < 0.02 (measured), held within 0.05.
  for f, ding in ((10, 0.53), (20, 0.76), (30, 0.85), (50, 0.93)):
    assert abs(ratio[f] - ding) < 0.05, (f, ratio[f])
  binary = RunConfig.parse({}, preset="physio")
  b50, b80 = _steady(binary, 50)[0], _steady(binary, 80)[0]
  assert b80 / b50 < 1.0 + 1e-6  # the binary window is on throughout above 35.7 Hz


def test_a_30_hz_train_is_fused(physio):
  _, ripple = _steady(physio, 30)
  assert ripple <= 0.02, ripple  # Ding's 30 Hz contraction ripples about 0.4 %
  assert _steady(RunConfig.parse({}, preset="physio"), 30)[1] > 0.02  # the binary one is not


def _force_time_integral(config, times):
  stim, q = config.stimulation, config.plant.quadriceps
  u, a = pulse_inputs(stim, q, current_ma=_full_current(stim), pulse_times_s=times,
                      duration_s=1.2, timestep_s=H)
  force, _ = isometric_force(q, u, a, H)
  return float(force.sum() * H)


def test_a_doublet_at_train_onset_raises_the_force_time_integral(physio):
  # Bickel et al. 2004's trains: six pulses 70 ms apart, or the same with the first two 5 ms
  # apart (the catch-like property, Binder-Macleod & Barker 1991).
  single = [0.1 + 0.07 * k for k in range(6)]
  doublet = [0.1, 0.105] + single[1:]
  gain = _force_time_integral(physio, doublet) / _force_time_integral(physio, single)
  # Bickel et al. measured +6 % in fatigued chronic-SCI quadriceps, +18 % able-bodied (no
  # spread given: a model property here, not a validation).
  assert 1.02 < gain < 1.25, gain
  # The binary chemical input cannot sum two pulses: the second one 5 ms later only extends
  # its 28 ms window by 5 ms. The calcium stage sums them (measured 4.9 % against 2.8 %).
  binary = RunConfig.parse({}, preset="physio")
  window = _force_time_integral(binary, doublet) / _force_time_integral(binary, single)
  assert gain - 1.0 > 1.5 * (window - 1.0), (gain, window)


def test_without_a_series_spring_the_isometric_force_is_dings_own_model():
  """Ding 2003's force equation dF/dt = A x - F / (tau1 + tau2 x), A = F0 / (tau1 + tau2), is
  the Hill-Huxley element's isometric limit with a stiff series spring: integrated here by
  hand (explicit Euler at 1e-5 s) from the same CN, it matches to the hand integration's
  error."""
  config = RunConfig.parse({**PULSED, "quadriceps.series_stiffness_n_per_m": "1e9",
                            "quadriceps.max_stiffness_n_per_m": "1e3",
                            "quadriceps.fatigue.model": "none"}, preset="physio")
  q, stim = config.plant.quadriceps, config.stimulation
  h = 1e-5
  u, a = train_inputs(stim, q, current_ma=_full_current(stim), trains=[(0.0, 0.5)],
                      duration_s=0.8, timestep_s=h, frequency_hz=25.0)
  states = isometric_states(q, u, a, h)
  act = q.activation
  force, ding = states[:, ACT_FORCE], np.zeros(len(states))
  for n in range(len(states) - 1):
    _, fraction = activation_drive(states[n, ACT_RELEASE], states[n, ACT_CALCIUM], act.km,
                                   act.tau1_s, act.tau2_s, 1.0)
    x = max(states[n, ACT_CALCIUM], 0.0) / (act.km + max(states[n, ACT_CALCIUM], 0.0))
    tau = act.tau1_s + act.tau2_s * x
    rate = a[n] * q.max_force_n / (act.tau1_s + act.tau2_s) * x - ding[n] / tau
    ding[n + 1] = ding[n] + h * rate
    assert fraction == pytest.approx(x * tau / (act.tau1_s + act.tau2_s), rel=1e-14)
  # Measured 3.8e-5 of the peak, halving with the step (the hand integration's Euler error).
  assert np.abs(force - ding).max() < 4e-3 * force.max(), np.abs(force - ding).max()


def test_the_release_of_each_pulse_is_dings_facilitation_over_one_step():
  cnt = np.array([-1], dtype=np.int64)
  h, tau_c, r0 = 2.5e-4, 0.017, 1.37
  assert pulse_release(40, 5.0, 40.0, h, 1, 30.0, tau_c, r0, cnt, 0) == 1.0 / h  # the first
  assert cnt[0] == 40
  assert pulse_release(41, 5.0, 40.0, h, 1, 30.0, tau_c, r0, cnt, 0) == 0.0  # between pulses
  second = pulse_release(60, 5.0, 60.0, h, 1, 30.0, tau_c, r0, cnt, 0)
  assert second == pytest.approx((1.0 + 0.37 * math.exp(-20 * h / tau_c)) / h, rel=1e-15)
  assert pulse_release(80, 0.0, 80.0, h, 1, 30.0, tau_c, r0, cnt, 0) == 0.0  # 0 mA: no pulse
  assert cnt[0] == 60


def test_the_pulse_driven_muscle_converges_with_the_step(physio):
  forces = [_steady(physio, 30, h=h, end=0.8)[0] for h in (2e-4, 1e-4, 5e-5)]
  d1, d2 = abs(forces[0] - forces[1]), abs(forces[1] - forces[2])
  assert d2 < 0.75 * d1 and d2 / forces[2] < 2e-3, forces


@pytest.fixture(scope="module")
def pulsed_runs():
  from fesmj.tracking import run_tracking
  kw = dict(preset="physio", scenario="steps", duration_s=2.5, overrides=PULSED)
  return {(backend, fast): run_tracking(backend=backend, fast=fast, **kw)
          for backend in ("mujoco", "analytic") for fast in (False, True)}


def test_mujoco_and_the_twin_agree_and_the_compiled_loop_is_the_plain_one(pulsed_runs):
  for backend in ("mujoco", "analytic"):
    plain, fast = pulsed_runs[backend, False].sim, pulsed_runs[backend, True].sim
    for name in ("angle_rad", "force_n", "release", "calcium", "chemical_input_per_s"):
      assert np.array_equal(getattr(plain, name), getattr(fast, name)), (backend, name)
  mj, twin = pulsed_runs["mujoco", True].sim, pulsed_runs["analytic", True].sim
  assert np.abs(mj.angle_deg - twin.angle_deg).max() < 4e-12  # measured 4.3e-14 deg
  assert mj.calcium.max() > 0.5 and mj.release.max() > 0.5  # the activation ran
  assert np.ptp(mj.angle_deg) > 10.0  # and moved the knee


def test_the_controllers_twin_predictor_follows_the_pulse_driven_clinical_loop():
  # With no measurement correction the twin implicit_smc integrates follows the plant it
  # drives (analytic backend, the clinical loop: device, latency, EMD, fatigue) with both
  # muscles pulse-driven: measured 7.6e-6 deg and CN equal to 1e-15 after 2 s.
  from fesmj.config import SolverOptions
  from fesmj.layouts import STATE_NAMES
  from fesmj.loop.closed_loop import ClosedLoop
  from fesmj.loop.simulate import KneeState, simulate
  from fesmj.tracking import prepare_run
  cfg = RunConfig.parse({**PULSED, "ctrl.estimator": "luenberger", "ctrl.observer_gain": "0",
                         "ctrl.velocity_gain_per_s": "0"},
                        preset=None, controller="implicit_smc", scenario="steps", duration_s=2.0,
                        solver=SolverOptions(backend="analytic"), profile="clinical")
  prepared = prepare_run(cfg)
  ctrl = prepared.controller
  sim = simulate(prepared.plant, prepared.stim, ClosedLoop(ctrl, prepared.scenario.reference),
                 duration_s=2.0, backend="analytic", initial=KneeState(),
                 control_period_steps=prepared.control_steps, sensor=cfg.sensor, seed=0)
  twin = dict(zip(STATE_NAMES, ctrl.predictor.x))
  i = int(np.argmin(abs(sim.time_s - ctrl.predictor.time_s)))
  assert sim.time_s[i] == pytest.approx(ctrl.predictor.time_s, abs=1e-9)
  assert math.degrees(twin["theta"]) == pytest.approx(sim.angle_deg[i], abs=1e-3)
  assert twin["F_h"] == pytest.approx(sim.force_n[i, 1], rel=1e-4)
  for k, m in enumerate(("q", "h")):
    assert twin[f"CN_{m}"] == pytest.approx(sim.calcium[i, k], abs=1e-12)
    assert twin[f"E_{m}"] == pytest.approx(sim.release[i, k], abs=1e-12)
  assert sim.calcium.max() > 0.5 and np.ptp(sim.angle_deg) > 20.0


def test_the_optimiser_models_the_pulse_driven_muscle_its_replay_follows_within_smoothing():
  # fesmj optimal's CasADi model (and the nmpc controller built on it): the steps' first 1.3 s
  # on the paper knee, pulse-driven at 30 Hz; the replay on the exact loop deviates from the
  # optimiser's smoothed prediction by 0.40 deg at most (measured; 0.37 deg with the binary
  # input), the tolerance that of the binary test (tests/test_optimal.py).
  from fesmj.physical_limit import optimal_run, split_options
  over, opt, smooth = split_options({"opt.period_s": "0.05", "opt.step_s": "0.01", **PULSED,
                                     "stim.mode": "pulse_train"})
  config = RunConfig.parse(over, preset="paper", controller="hosm", scenario="steps",
                           duration_s=1.3)
  result = optimal_run(config, opt, smooth)
  m = result.run.metrics
  assert result.solution.success and result.solution.stationarity < 1e-6
  assert m["optimal"]["replay_deviation_max_deg"] < 1.5
  assert abs(m["rms_error_deg"] - m["optimal"]["predicted_rms_error_deg"]) < 0.5


def test_a_pulse_driven_muscle_without_pulses_is_refused():
  from fesmj.tracking import run_tracking
  with pytest.raises(InputError, match="stim.mode.*pulse_train"):
    run_tracking(preset="physio", scenario="steps", duration_s=0.1,
                 overrides={**PULSED, "stim.mode": "envelope"})


def test_entry_points_that_cannot_follow_a_pulse_driven_muscle_refuse_it_by_name():
  import controllers
  from fesmj.loop.results import KneeState
  from fesmj.physical_limit import loop_problem, split_options
  from fesmj.stimulator import MuscleInputs
  import fesmj
  # The twin predictor releases one pulse per command: a device sampled at its pulses only.
  ideal = RunConfig.parse({**PULSED, "stim.mode": "pulse_train"}, preset="paper")
  with pytest.raises(InputError, match="ctrl.period_s"):
    controllers.make_controller("implicit_smc", stim=ideal.stimulation, plant=ideal.plant,
                                period_s=0.01)
  # Raw muscle inputs would bypass the delivery stage's release.
  plant = fesmj.load_plant("paper", PULSED)
  stim = fesmj.StimulationParams(mode=fesmj.StimulationMode.PULSE_TRAIN)
  with pytest.raises(InputError, match="MuscleInputs"):
    fesmj.simulate(plant, stim, lambda t, a, w: MuscleInputs(10.0, 0.5, 0.0, 0.0),
                   duration_s=0.01)
  # fesmj optimal checks the stimulation mode before it builds a problem.
  over, opt, smooth = split_options({**PULSED, "stim.mode": "envelope"})
  config = RunConfig.parse(over, preset="paper", controller="hosm", scenario="steps",
                           duration_s=0.2)
  with pytest.raises(InputError, match="stim.mode"):
    loop_problem(config, opt, smooth)
  # An initial calcium must be a concentration.
  with pytest.raises(InputError, match="initial.calcium_h"):
    KneeState(calcium=(0.0, -0.1)).check(plant.params)
