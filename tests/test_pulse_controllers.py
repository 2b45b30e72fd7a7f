"""The pulse-rate loop's controllers (issue 13, item 3): the implicit sliding-mode law on the
twin's predictor (controllers.discrete_smc), its predictor and dither
(controllers.twin_predictor), stride learning (controllers.ilc), and the clinical profile's
default controller (item 5), on small cases with known answers; the clinical bars (slow)."""

import json
import math

import numpy as np
import pytest

import controllers
from controllers.discrete_smc import ImplicitSMCParams, implicit_selection
from controllers.ilc import ILCParams, StrideLearning
from controllers.twin_predictor import TwinPredictor
from fesmj.cli import main
from fesmj.config import RunConfig, SolverOptions
from fesmj.errors import InputError
from fesmj.loop.closed_loop import ClosedLoop
from fesmj.loop.simulate import KneeState, simulate
from fesmj.metrics import BAR_HOLD_RMS_DEG, BAR_SETTLE_S
from fesmj.plant.params import PlantParams
from fesmj.stimulator import StimulationParams
from fesmj.tracking import prepare_run, run_tracking


def test_implicit_selection_takes_the_root_inside_and_the_bound_outside():
  # sigma(u) = 2 (u - 0.3): the root 0.3 inside [-0.6, 0.6], to within the last bracket.
  u = implicit_selection(lambda u: 2.0 * (u - 0.3), 0.6, 12)
  assert u == pytest.approx(0.3, abs=1.2 / 2 ** 12)
  # No root in the range: the bound that pushes sigma toward zero (u = -V sign(sigma)).
  assert implicit_selection(lambda u: u + 5.0, 0.6, 12) == -0.6
  assert implicit_selection(lambda u: u - 5.0, 0.7, 12) == 0.7
  # Fewer bisections, a coarser answer: the bracket halves at each step.
  coarse = implicit_selection(lambda u: u - 0.123, 1.0, 3)
  assert abs(coarse - 0.123) <= 2.0 / 2 ** 3 and coarse != pytest.approx(0.123, abs=1e-3)


def _predictor(stim_overrides, period_s=1 / 30):
  stim = StimulationParams().with_overrides(stim_overrides)
  return TwinPredictor(PlantParams(), stim, period_s, observer_gain=0.0, velocity_gain_per_s=0.0,
                       measurement_age_s=0.0)


def test_dither_delivers_the_wanted_mean_on_the_device_grid():
  pred = _predictor({"device": "rehastim2", "frequency_hz": "30"})
  sent = np.array([pred.dither(35.3, 12.9) for _ in range(200)])
  assert set(np.unique(sent[:, 0])) == {34.0, 36.0} and set(np.unique(sent[:, 1])) == {12.0, 14.0}
  assert sent[:, 0].mean() == pytest.approx(35.3, abs=0.02)
  assert sent[:, 1].mean() == pytest.approx(12.9, abs=0.02)
  # No current stays no current (no residual pulse leaks into a silent muscle).
  assert pred.dither(0.0, 0.0) == (0.0, 0.0)


def test_predictor_waits_the_latency_and_the_emd_before_a_command_acts():
  # Rest at 90 deg (no gravity moment there, paper knee): with 100 mA sent at t = 0, the twin
  # stays at rest until latency + EMD has passed, then the quadriceps extends it.
  plant = PlantParams().with_overrides({"quadriceps.electromechanical_delay_s": "0.04",
                                        "hamstrings.electromechanical_delay_s": "0.035"})
  stim = StimulationParams().with_overrides({"device": "rehastim2", "frequency_hz": "25"})
  pred = TwinPredictor(plant, stim, 0.04, observer_gain=0.0, velocity_gain_per_s=0.0,
                       measurement_age_s=0.0)
  pred.observe(0.0, math.pi / 2, 0.0)
  assert pred.delay_q == pytest.approx(0.02 + 0.04) and pred.delay_h == pytest.approx(0.055)
  before, _ = pred.predict(0.0599, held=(100.0, 0.0))
  soon, _ = pred.predict(0.07, held=(100.0, 0.0))
  after, _ = pred.predict(0.2, held=(100.0, 0.0))
  assert abs(before[2]) < 1e-9 and before[4] == pytest.approx(math.pi / 2, abs=1e-9)
  assert soon[2] > 1.0 and after[4] < math.pi / 2 - 0.01


def test_predictor_follows_the_clinical_loop_open_loop():
  # With no measurement correction the twin the controller integrates must follow the plant it
  # drives (analytic backend, the clinical loop: device grid, latency, EMD, pulse train,
  # fatigue): 0.004 deg apart after 2 s, measured (the fixed-gain observer at zero gains).
  cfg = RunConfig.parse({"ctrl.estimator": "luenberger", "ctrl.observer_gain": "0",
                         "ctrl.velocity_gain_per_s": "0"},
                        preset=None, controller="implicit_smc", scenario="steps", duration_s=2.0,
                        solver=SolverOptions(backend="analytic"), profile="clinical")
  prepared = prepare_run(cfg)
  ctrl = prepared.controller
  sim = simulate(prepared.plant, prepared.stim, ClosedLoop(ctrl, prepared.scenario.reference),
                 duration_s=2.0, backend="analytic", initial=KneeState(),
                 control_period_steps=prepared.control_steps, sensor=cfg.sensor, seed=0)
  twin = ctrl.predictor
  i = int(np.argmin(abs(sim.time_s - twin.time_s)))
  assert sim.time_s[i] == pytest.approx(twin.time_s, abs=1e-9)
  assert math.degrees(twin.x[4]) == pytest.approx(sim.angle_deg[i], abs=0.4)
  assert twin.x[3] == pytest.approx(sim.force_n[i, 1], rel=1e-3)
  assert 1.0 - twin.x[7] == pytest.approx(sim.fitness[i, 1], abs=1e-3)


def test_implicit_smc_is_built_with_its_twin_and_refuses_a_feedforward():
  stim = StimulationParams()
  ctrl = controllers.make_controller("implicit_smc", {"horizon_s": 0.07, "slope_per_s": 6.0},
                                     stim=stim, plant=PlantParams())
  assert ctrl.params.horizon_s == 0.07 and ctrl.params.slope_per_s == 6.0
  # The paper's loop: no latency, no EMD; its 10 ms budget capped at the 1e-4 s period.
  assert ctrl.budget_s == 1e-4 and ctrl.predictor.delay_q == 1e-4
  with pytest.raises(InputError, match="ctrl.feedforward"):
    controllers.make_controller("implicit_smc", {"feedforward": "inverse_model"}, stim=stim,
                                plant=PlantParams(), reference=lambda t: (1.0, 0.0))
  with pytest.raises(InputError, match="horizon_s"):
    ImplicitSMCParams(horizon_s=-0.1)


def test_implicit_smc_holds_without_chattering_where_the_direct_law_does(tmp_path):
  # The clinical loop, a 4 s hold at 80 deg: the implicit law's u never touches its bounds once
  # the knee is held, the direct reading's explicit sign does at most pulses.
  csv = tmp_path / "hold.csv"
  csv.write_text("time_s,angle_deg\n0,80\n4,80\n")

  def hold(name, overrides):
    run = run_tracking(None, controller=name, profile="clinical", backend="analytic",
                       reference_csv=csv, overrides=overrides)
    late = run.sim.time_s >= 2.0
    return run, np.abs(run.control[late])
  run, u = hold("implicit_smc", {})
  _, u_direct = hold("hosm", {"ctrl.form": "direct"})
  assert u.max() < 0.99 and np.mean(u_direct >= 0.999) > 0.9
  assert np.abs(run.error_deg[run.sim.time_s >= 2.0]).max() < 1.0


def test_stride_learning_updates_delta_by_the_p_type_law():
  params = ILCParams(learning_gain=0.5, learning_lead_s=0.0, filter_s=0.0, forgetting=0.8,
                     bins=10)
  learn = StrideLearning(period_s=1.0, start_s=2.0, params=params)
  for t in np.arange(0.0, 3.0, 0.05):  # nothing learnt before start_s; stride 0 sees e = 0.2
    learn.record(float(t), 0.2)
  assert learn.offset(2.5) == (0.0, 0.0)
  learn.record(3.0, 0.0)  # stride 1 begins: Delta_1 = 0.8 * 0 + 0.5 * 0.2
  assert learn.offset(3.55)[0] == pytest.approx(0.1) and learn.offset(3.55)[1] == pytest.approx(0)
  for t in np.arange(3.05, 4.0, 0.05):
    learn.record(float(t), 0.1)
  learn.record(4.0, 0.0)  # Delta_2 = 0.8 * 0.1 + 0.5 * 0.1 (the samples of stride 1, ~0.1)
  assert learn.offset(4.5)[0] == pytest.approx(0.13, abs=0.011)


def test_stride_learning_phase_lead_and_filter():
  # A ramp error e(tau) = tau over a 1 s stride: the lead shifts it, the filter averages it.
  params = ILCParams(learning_gain=1.0, learning_lead_s=0.2, filter_s=0.0, forgetting=1.0,
                     bins=20)
  learn = StrideLearning(period_s=1.0, start_s=0.0, params=params)
  for t in np.arange(0.0, 1.0, 0.01):
    learn.record(float(t), float(t))
  learn.record(1.0, 0.0)
  assert learn.offset(1.3)[0] == pytest.approx(0.5, abs=0.02)  # e(0.3 + 0.2)
  assert learn.offset(1.3)[1] == pytest.approx(1.0, abs=0.05)  # its slope
  smooth = StrideLearning(1.0, 0.0, ILCParams(learning_gain=1.0, learning_lead_s=0.0,
                                               filter_s=0.25, forgetting=1.0, bins=20))
  for t in np.arange(0.0, 1.0, 0.01):
    smooth.record(float(t), 1.0 if 0.45 <= t < 0.55 else 0.0)
  smooth.record(1.0, 0.0)
  assert smooth.offset(1.5)[0] == pytest.approx(0.4, abs=0.1)  # a 0.1 s pulse over 0.25 s


def test_ilc_needs_a_stride():
  with pytest.raises(InputError, match="ctrl.stride_period_s"):
    controllers.make_controller("ilc", {}, stim=StimulationParams(), plant=PlantParams(),
                                reference=lambda t: (1.0, 0.0))


def _run_json(argv, capsys):
  assert main(argv) == 0
  return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_clinical_profile_runs_its_controllers_by_default_and_nothing_else_changes(capsys):
  base = ["run", "steps", "--backend", "analytic", "--duration-s", "0.3", "--json"]
  assert _run_json(base + ["--profile", "clinical"], capsys)["controller"] == "implicit_smc"
  assert _run_json(base, capsys)["controller"] == "hosm"
  assert _run_json(base + ["--profile", "ideal"], capsys)["controller"] == "hosm"
  chosen = _run_json(base + ["--profile", "clinical", "--controller", "pid"], capsys)
  assert chosen["controller"] == "pid"
  gait = ["run", "gait", "--backend", "analytic", "--duration-s", "0.3", "--json"]
  assert _run_json(gait + ["--profile", "clinical"], capsys)["controller"] == "nmpc"
  assert _run_json(gait, capsys)["controller"] == "hosm"


@pytest.mark.slow
def test_clinical_steps_bar_on_the_loop_alone():
  # The clinical loop on the paper's knee (--preset paper: the loop's effects alone, as in
  # docs/loop.md): every step settles within the bar and every hold stays within it.
  m = run_tracking("steps", controller="implicit_smc", profile="clinical", preset="paper").metrics
  assert all(t is not None and t <= BAR_SETTLE_S for t in m["settle_time_s"])
  assert max(m["hold_rms_error_deg"]) <= BAR_HOLD_RMS_DEG


@pytest.mark.slow
def test_clinical_steps_physio_meet_the_whole_step_bar():
  # fesmj run steps --profile clinical (physio knee, MuJoCo): the steps are 40 deg about the
  # knee's rest (issue 26, item 4), both inside what its muscles hold, so every step settles
  # and every hold meets the bar (the paper's 130 deg, beyond the physio hamstrings, is gone).
  run = run_tracking("steps", controller="implicit_smc", profile="clinical")
  m = run.metrics
  assert len(m["settle_time_s"]) == 4
  assert all(t is not None and t <= BAR_SETTLE_S for t in m["settle_time_s"])
  assert max(m["hold_rms_error_deg"]) <= BAR_HOLD_RMS_DEG
  assert m["clipped_commands"] == 0 and m["mujoco_warnings"] == {}
  ref = run.scenario.reference
  assert max(a for _, _, a in ref.holds) < 129.0  # below what the hamstrings hold


@pytest.mark.slow
def test_clinical_gait_is_tracked_within_a_degree_or_two_and_learning_helps():
  # stride learning (ilc) and the law alone on the clinical gait; every controller
  # fesmj had before missed it by more than 20 deg RMS (docs/loop.md). Its ratio to the
  # physical limit is on docs/clinical_control.md where fesmj optimal exists.
  law = run_tracking("gait", controller="implicit_smc", profile="clinical").metrics
  learnt = run_tracking("gait", controller="ilc", profile="clinical").metrics
  assert law["rms_error_deg"] <= 2.5 and learnt["rms_error_deg"] <= 1.5
  assert learnt["rms_error_deg"] < 0.8 * law["rms_error_deg"]


@pytest.mark.slow
def test_clinical_gait_default_is_within_the_bar_of_the_physical_limit(capsys):
  # Issue 13: fesmj run gait --profile clinical (its default, nmpc, on MuJoCo) within 1.5x of
  # the physical limit, fesmj optimal gait --profile clinical (replayed on MuJoCo). Both are
  # computed here; docs/clinical_control.md gives the measured ratio.
  run = _run_json(["run", "gait", "--profile", "clinical", "--json"], capsys)
  assert run["controller"] == "nmpc" and run["backend"] == "mujoco"
  limit = _run_json(["optimal", "gait", "--profile", "clinical", "--json"], capsys)
  assert run["rms_error_deg"] <= 1.5 * limit["rms_error_deg"]


@pytest.mark.slow
def test_clinical_control_script_reports_the_runs_it_made(tmp_path):
  # scripts/clinical_control.py --quick: its numbers are run_tracking's on the same loop.
  import sys
  from pathlib import Path
  sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
  import clinical_control
  data = tmp_path / "clinical.json"
  assert clinical_control.main(["--quick", "--data", str(data)]) == 0
  results = json.loads(data.read_text())["results"]
  entry = next(e for e in results["runs"] if (e["loop"], e["scenario"], e["controller"])
               == ("clinical", "gait", "implicit_smc"))
  direct = run_tracking("gait", controller="implicit_smc", profile="clinical", duration_s=2.0)
  assert entry["metrics"]["rms_error_deg"] == direct.metrics["rms_error_deg"]
  assert entry["metrics"]["charge_mc"] == pytest.approx(sum(direct.metrics["charge_mc"].values()))
  # the limits come from the optimal study only (--limits-from), never from the runs
  assert "ratio_to_limit" not in entry["metrics"] and not results["optimal_available"]
  rows = [e for e in results["runs"] if e["scenario"] == "gait"]
  assert len(clinical_control.table(results, "gait").splitlines()) == 2 + len(rows)


def test_stride_learning_on_nmpc_moves_its_plans_reference_by_what_it_learnt():
  # ilc_nmpc (controllers.ilc.ILCNMPC): after one stride with a constant error e (no bound
  # reached), Delta = Q[gamma e] = gamma e (the filter of a constant is the constant), and
  # every node of the NMPC's plan sees the reference shifted by it; what a pulse records is
  # the reference minus the twin observer's angle.
  from fesmj.scenarios.references import StepReference
  ctrl = controllers.make_controller(
      "ilc_nmpc", {"period_s": "0.05", "stride_period_s": "1.0", "learning_gain": "0.45",
                   "forgetting": "0.7"},
      stim=StimulationParams(), plant=PlantParams(), reference=StepReference())
  assert ctrl.params.learning_gain == 0.45 and ctrl.params.forgetting == 0.7
  base = ctrl._reference_deg(1.2)
  for t in np.arange(0.0, 1.0, 0.01):
    ctrl.learning.record(float(t), 0.02)
  ctrl.learning.record(1.0, 0.0)  # a new stride: Delta_1 = 0.7 * 0 + 0.45 * 0.02
  np.testing.assert_allclose(ctrl._reference_deg(1.2) - base, math.degrees(0.45 * 0.02),
                             rtol=1e-12)
  ctrl.reset()
  assert np.array_equal(ctrl._reference_deg(1.2), base)
  ctrl(1.0, 1.5, 0.0, 1.6, 0.0)
  (tau, error), = ctrl.learning.samples
  assert tau == pytest.approx(0.0) and error == pytest.approx(1.6 - ctrl.predictor.angle_rad)
  with pytest.raises(InputError, match="ctrl.stride_period_s"):
    controllers.make_controller("ilc_nmpc", {"period_s": "0.05"}, stim=StimulationParams(),
                                plant=PlantParams(), reference=StepReference())
