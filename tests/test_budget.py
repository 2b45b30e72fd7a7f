"""The computation budget inside the loop (issue 25, items 1-2): a command computed from the
measurement of sample k is sent ``ctrl.budget_s`` after it and delivered after the device's
latency, on both backends, the compiled loop and the env; the controllers' predictions know the
budget; the measured computation is reported beside the simulated result and never changes it."""

from __future__ import annotations

import math

import numpy as np
import pytest

import controllers
from controllers.base import ControlContext, computation_budget_s
from controllers.twin_predictor import TwinPredictor
from fesmj.cli import main
from fesmj.errors import InputError
from fesmj.loop.closed_loop import MEASURED_METRICS, computation_metrics
from fesmj.loop.simulate import simulate
from fesmj.plant.model import load_plant
from fesmj.plant.params import PlantParams
from fesmj.stimulator import StimulationCommand, StimulationParams
from fesmj.stimulator import DEVICES, StimulatorDevice
from fesmj.tracking import run_tracking

H = 1e-4
#: RehaStim 2 at 25 Hz: 400 steps per pulse, its 20 ms latency 200 steps.
STIM = StimulationParams().with_overrides({"device": "rehastim2", "frequency_hz": "25",
                                           "mode": "pulse_train"})
PERIOD_STEPS = 400
LATENCY_STEPS = round(DEVICES[StimulatorDevice.REHASTIM2].command_latency_s / H)


def _numbered(t, angle, rate):
  """Sample k (t = k / 25 s) asks for 20 + 2k mA on the quadriceps and 30 + 2k on the
  hamstrings: every sample's command is its own, on the device's 2 mA grid."""
  k = round(t * 25.0)
  return StimulationCommand(current_q_ma=20.0 + 2.0 * k, current_h_ma=30.0 + 2.0 * k,
                            pulse_width_us=300.0)


@pytest.mark.parametrize("backend", ["mujoco", "analytic"])
@pytest.mark.parametrize("budget_steps", [0, 37, 133, 400])
def test_the_command_of_sample_k_acts_at_budget_plus_latency_after_it(backend, budget_steps):
  plant = load_plant()
  sim = simulate(plant, STIM, _numbered, duration_s=0.5, backend=backend,
                 control_period_steps=None, budget_s=budget_steps * H)
  current = sim.current_ma
  first = LATENCY_STEPS + budget_steps
  # Nothing is delivered before the first command reaches the device.
  assert np.all(current[:first] == 0.0)
  for k in range(0, 10):
    onset = k * PERIOD_STEPS + first
    if onset + PERIOD_STEPS > len(current):
      break
    # Sample k's command from its pulse on, and held until the next one (the device keeps
    # delivering the previous command until then).
    np.testing.assert_array_equal(current[onset:onset + PERIOD_STEPS, 0], 20.0 + 2.0 * k)
    np.testing.assert_array_equal(current[onset:onset + PERIOD_STEPS, 1], 30.0 + 2.0 * k)
    if k:
      assert current[onset - 1, 0] == 20.0 + 2.0 * (k - 1)


def test_a_budget_shifts_the_delivered_stimulation_by_its_steps_on_the_ideal_stimulator():
  plant = load_plant()
  stim = StimulationParams()
  runs = {b: simulate(plant, stim, _numbered, duration_s=0.3, backend="analytic",
                      control_period_steps=40, budget_s=b * H) for b in (0, 17)}
  np.testing.assert_array_equal(runs[17].current_ma[17:], runs[0].current_ma[:-17])
  assert np.all(runs[17].current_ma[:17] == 0.0)


def _clinical(budget, fast, backend="analytic", controller="hosm"):
  over = {"ctrl.max_rate_per_s": "0.5"} if controller == "hosm" else {}
  if budget is not None:
    over["ctrl.budget_s"] = budget
  return run_tracking("steps", controller=controller, backend=backend, profile="clinical",
                      duration_s=2.0, overrides=over, fast=fast, seed=5)


def test_compiled_loop_equals_plain_under_a_budget_and_the_budget_acts():
  plain, compiled = _clinical("0.0123", False), _clinical("0.0123", True)
  for field in ("angle_rad", "force_n", "current_ma", "angle_measured_rad"):
    np.testing.assert_array_equal(getattr(plain.sim, field), getattr(compiled.sim, field))
  none = _clinical("0", True)
  assert not np.array_equal(none.sim.current_ma, compiled.sim.current_ma)
  # The compiled loop does not time the law per sample; the plain path does.
  assert compiled.metrics["computation_median_s"] is None
  assert plain.metrics["computation_samples"] == 60  # 2 s at 30 Hz
  assert plain.metrics["computation_budget_s"] == 0.0123


def test_metrics_do_not_depend_on_the_measured_time():
  # Two runs of the plain path time their samples differently; everything simulated is the
  # same to the last bit.
  a, b = _clinical("0.0057", False), _clinical("0.0057", False)
  np.testing.assert_array_equal(a.sim.angle_rad, b.sim.angle_rad)
  keep = {k: v for k, v in a.metrics.items() if k not in MEASURED_METRICS and k != "wall_s"}
  assert keep == {k: b.metrics[k] for k in keep}


def test_computation_metrics_count_the_samples_over_the_budget():
  m = computation_metrics([0.001, 0.004, 0.002, 0.009, 0.003], 0.0035)
  assert m["computation_median_s"] == 0.003 and m["computation_max_s"] == 0.009
  assert m["over_budget_samples"] == 2 and m["computation_samples"] == 5
  assert m["computation_p99_s"] == pytest.approx(0.009 - 0.01 * 4 * (0.009 - 0.004))
  none = computation_metrics([], 0.002)
  assert none["computation_median_s"] is None and none["over_budget_samples"] is None


def test_each_controller_declares_its_budget_within_the_period():
  for name, cls in controllers.CONTROLLERS.items():
    assert 0.0 <= cls.default_budget_s <= 1.0 / 30.0, name
    assert cls.default_budget_source.startswith("["), name
  assert controllers.CONTROLLERS["nmpc"].default_budget_s == pytest.approx(1.0 / 90.0)
  alloc = controllers.CoContraction(controllers.CoContractionParams(), StimulationParams())
  cls = controllers.CONTROLLERS["implicit_smc"]
  # A law sampled faster than its default budget gets the whole period; an explicit one stays.
  assert computation_budget_s(cls, ControlContext(alloc, 0.002)) == 0.002
  assert computation_budget_s(cls, ControlContext(alloc, 0.04)) == cls.default_budget_s
  assert computation_budget_s(cls, ControlContext(alloc, 0.04, budget_s=0.031)) == 0.031


@pytest.mark.parametrize("value", ["0.05", "-0.001", "nan", "inf", "ten"])
def test_a_budget_outside_zero_to_the_period_is_one_error_naming_it(value):
  with pytest.raises(InputError) as err:
    controllers.make_controller("pid", {"budget_s": value, "period_s": "0.04"},
                                stim=StimulationParams())
  assert err.value.field == "ctrl.budget_s"


def test_the_cli_refuses_a_budget_over_the_pulse_period(capsys):
  assert main(["run", "steps", "--profile", "clinical", "--duration-s", "0.2",
               "--set", "ctrl.budget_s=0.04"]) == 2
  err = capsys.readouterr().err
  assert "ctrl.budget_s" in err and "0.04" in err


def test_the_predictor_adds_the_budget_to_the_latency():
  plant = PlantParams().with_overrides({"quadriceps.electromechanical_delay_s": "0.04"})
  pred = TwinPredictor(plant, STIM, 0.04, observer_gain=0.0, velocity_gain_per_s=0.0,
                       measurement_age_s=0.0, budget_s=0.013)
  assert pred.latency_s == pytest.approx(0.02 + 0.013)
  pred.observe(0.0, math.pi / 2, 0.0)
  before, _ = pred.predict(0.0729, held=(100.0, 0.0))
  after, _ = pred.predict(0.0745, held=(100.0, 0.0))
  assert abs(before[2]) < 1e-9 and after[2] > 0.1  # F_q rises after 20 + 13 + 40 ms


def test_implicit_smc_with_a_budget_predicts_the_loop_it_runs_in():
  # Open loop (no observer correction), the twin the controller integrates follows the plant
  # under a budget as without one: it knows when its commands act.
  from fesmj.config import RunConfig, SolverOptions
  from fesmj.loop.closed_loop import ClosedLoop
  from fesmj.loop.simulate import KneeState
  from fesmj.tracking import prepare_run
  cfg = RunConfig.parse({"ctrl.estimator": "luenberger", "ctrl.observer_gain": "0",
                         "ctrl.velocity_gain_per_s": "0", "ctrl.budget_s": "0.0171"},
                        preset=None, controller="implicit_smc",
                        scenario="steps", duration_s=1.5,
                        solver=SolverOptions(backend="analytic"), profile="clinical")
  prepared = prepare_run(cfg)
  ctrl = prepared.controller
  assert ctrl.budget_s == 0.0171
  sim = simulate(prepared.plant, prepared.stim, ClosedLoop(ctrl, prepared.scenario.reference),
                 duration_s=1.5, backend="analytic", initial=KneeState(),
                 control_period_steps=prepared.control_steps, sensor=cfg.sensor, seed=0)
  twin = ctrl.predictor
  i = int(np.argmin(abs(sim.time_s - twin.time_s)))
  # Measured: the forces 0.34 % and 0.15 % apart after 1.5 s (0.02 % and 0.05 % without a
  # budget); a predictor that leaves the budget out is 16 % and 5 % off, which this fails.
  assert twin.x[2] == pytest.approx(sim.force_n[i, 0], rel=2e-2)
  assert twin.x[3] == pytest.approx(sim.force_n[i, 1], rel=2e-2)
  assert math.degrees(twin.x[4]) == pytest.approx(sim.angle_deg[i], abs=0.4)


def test_the_run_prints_the_measured_computation_and_warns_over_budget(capsys):
  # A budget of 1 us no pulse of the twin's rollouts meets: a warning line.
  assert main(["run", "steps", "--profile", "clinical", "--duration-s", "0.3", "--no-plots",
               "--controller", "implicit_smc", "--set", "ctrl.budget_s=1e-6"]) == 0
  out, err = capsys.readouterr()
  assert "computation per sample (measured, not simulated)" in out
  assert ("9 of 9 samples took longer than the controller's computation budget of 0.001 ms"
          in err)
  # A budget of 0 is the idealised loop: counted in the metrics, no warning.
  assert main(["run", "steps", "--profile", "clinical", "--duration-s", "0.3", "--no-plots",
               "--json", "--controller", "implicit_smc", "--set", "ctrl.budget_s=0"]) == 0
  out, err = capsys.readouterr()
  assert "warning" not in err and '"over_budget_samples": 9' in out


def test_env_budget_delays_the_delivered_actions_by_its_steps():
  gymnasium = pytest.importorskip("gymnasium")
  import fesmj.envs
  logs = {}
  for budget in (0.0, 0.007):
    env = gymnasium.make(fesmj.envs.ENV_ID, profile="clinical", timestep_s=1e-3,
                         budget_s=budget).unwrapped
    env.reset(seed=4)
    for a in np.linspace(-0.9, 0.8, 12):
      env.step(np.array([a, -0.5 * a]))
    logs[budget] = env.episode.log[:env.episode.bounds[env.episode.k]].copy()
  base, late = logs[0.0], logs[0.007]
  np.testing.assert_array_equal(late[7:, 1:3], base[:-7, 1:3])
  assert np.any(base[:, 1:3] != 0.0)
  with pytest.raises(InputError) as err:
    gymnasium.make(fesmj.envs.ENV_ID, profile="clinical", budget_s=0.05)
  assert err.value.field == "budget_s"


def test_a_slow_machine_changes_the_measured_times_and_nothing_simulated(monkeypatch):
  # The clinical gait's default (nmpc) with every clock reading the controller takes 0.2 s
  # later than the last one, as under a heavy load: its measured computation exceeds the
  # whole pulse period, and every simulated result is the quiet run's, bit for bit.
  import time as time_module

  import controllers.nmpc
  import fesmj.loop.closed_loop

  def run():
    return run_tracking("gait", controller="nmpc", profile="clinical", backend="analytic",
                        duration_s=0.8)
  quiet = run()

  class SlowClock:
    now = 0.0

    @classmethod
    def perf_counter(cls):
      cls.now += 0.2
      return cls.now
  for module in (controllers.nmpc, fesmj.loop.closed_loop):
    monkeypatch.setattr(module, "time", SlowClock)
  loaded = run()
  monkeypatch.setattr(controllers.nmpc, "time", time_module)
  assert loaded.metrics["computation_median_s"] >= 0.19 > 1 / 30
  assert loaded.metrics["over_budget_samples"] == loaded.metrics["computation_samples"] == 24
  for field in ("angle_rad", "force_n", "current_ma", "angle_measured_rad"):
    np.testing.assert_array_equal(getattr(quiet.sim, field), getattr(loaded.sim, field))
  simulated = {k for k in quiet.metrics if k not in MEASURED_METRICS and k != "wall_s"
               and not k.startswith("solve_time") and k != "missed_deadlines"}
  assert {k: quiet.metrics[k] for k in simulated} == {k: loaded.metrics[k] for k in simulated}
