"""fesmj bench: the reference model, the interleaving (on a fake clock: each ratio within its
round), the report's structure. No timing is asserted."""

import json
import math
import statistics

import mujoco
import numpy as np
import pytest

import fesmj
from fesmj.twin.analytic import hamstrings_length, quadriceps_length
from fesmj.bench import BENCH_INTEGRATORS, interleaved_rounds, reference_model, run_bench
from fesmj.cli import main

KEYS = ("reference_us_per_step", "python_us_per_step", "compiled_us_per_step",
        "analytic_us_per_step")


def test_reference_model_is_the_builtin_muscle_on_the_same_tendons():
  ref = reference_model("RK4")
  plant = fesmj.load_plant("paper")
  assert list(ref.actuator_dyntype) == [mujoco.mjtDyn.mjDYN_MUSCLE] * 2
  assert list(ref.actuator_gaintype) == [mujoco.mjtGain.mjGAIN_MUSCLE] * 2
  assert ref.actuator_gainprm[0, 2] == 1000.0 and ref.actuator_gainprm[1, 2] == 600.0
  # lengthrange from the sweep of the joint range: the closed-form lengths at its ends (the
  # MJCF quadriceps length differs from the closed form by a constant, checked elsewhere).
  g = plant.params.geometry
  lo, hi = plant.params.range_rad
  ham = sorted([hamstrings_length(lo, g), hamstrings_length(hi, g)])
  assert ref.actuator_lengthrange[1] == pytest.approx(ham, abs=1e-6)
  quad_span = quadriceps_length(hi, g) - quadriceps_length(lo, g)
  assert np.diff(ref.actuator_lengthrange[0])[0] == pytest.approx(quad_span, abs=1e-6)
  d = mujoco.MjData(ref)
  d.ctrl[:] = [0.5, 0.0]
  mujoco.mj_step(ref, d, nstep=2000)
  assert d.actuator_force[0] < -50.0 and d.qpos[0] < math.pi / 2  # the quadriceps extends
  assert not any(w.number for w in d.warning)


class _Machine:
  """A fake clock for the bench: every measurement takes its cost times a drift factor that
  grows by 5 % per measurement (a machine slowing down as it goes), so a ratio taken against a
  reference measured earlier is off, while one against the mean of the references just before
  and after is exact."""

  def __init__(self):
    self.calls = 0
    self.log: list[str] = []
    self.durations: list[float] = []  # the cost of each measurement, before the drift

  def measure(self, label: str, cost: float) -> float:
    self.calls += 1
    self.log.append(label)
    self.durations.append(cost)
    return cost * (1.0 + 0.05 * self.calls)


def test_interleaved_rounds_sandwich_each_variant_between_references_of_its_round():
  machine = _Machine()
  groups = {
      "g1": (lambda: machine.measure("ref1", 2.0),
             {"a": lambda: machine.measure("a", 3.0), "b": lambda: machine.measure("b", 1.0)}),
      "g2": (None, {"c": lambda: machine.measure("c", 5.0)}),
  }
  out = interleaved_rounds(groups, rounds=3)
  assert machine.log == ["ref1", "a", "ref1", "b", "ref1", "c"] * 3
  assert out["g1"]["ratios"]["a"] == pytest.approx([1.5] * 3, rel=1e-12)
  assert out["g1"]["ratios"]["b"] == pytest.approx([0.5] * 3, rel=1e-12)
  assert len(out["g1"]["reference"]) == 9 and len(out["g1"]["times"]["a"]) == 3
  assert out["g2"]["ratios"] == {} and len(out["g2"]["times"]["c"]) == 3
  # The ratio of medians, as the bench did before, is off on this drifting machine.
  medians = statistics.median(out["g1"]["times"]["b"]) / statistics.median(out["g1"]["reference"])
  assert abs(medians - 0.5) > 0.01


# Cost of each path in us per step (fake), distinct for every path and integrator; the compiled
# callback is noisy: its k-th call costs NOISE[k] times more (call 0 is the warm-up).
COST_US = {"reference": {"Euler": 2.0, "implicitfast": 2.5, "implicit": 2.9, "RK4": 7.0},
           "python": {"Euler": 6.5, "implicitfast": 7.0, "implicit": 7.4, "RK4": 23.0},
           "compiled": {"Euler": 2.2, "implicitfast": 2.6, "implicit": 3.1, "RK4": 7.7},
           "analytic": {"Euler": 1.5, "implicitfast": 1.75, "implicit": 1.8, "RK4": 8.4},
           "closed_loop": {"Euler": 2.1, "implicitfast": 2.75, "implicit": 3.2, "RK4": 7.35},
           "closed_loop_clinical": {"Euler": 2.15, "implicitfast": 2.8, "implicit": 3.3,
                                    "RK4": 7.45}}
NOISE = [1.0, 1.0, 1.25, 0.8]
SETUP_S = 0.375  # what run_tracking adds to the loop (fake)


@pytest.fixture
def fake_bench(monkeypatch):
  import fesmj.bench as bench
  machine = _Machine()
  compiled_calls = {i: 0 for i in BENCH_INTEGRATORS}

  def variants(integrator, n):
    def timer(name):
      def run():
        noise = 1.0
        if name == "compiled":
          noise = NOISE[compiled_calls[integrator] % len(NOISE)]
          compiled_calls[integrator] += 1
        return machine.measure(f"{name} {integrator}",
                               COST_US[name][integrator] * noise * n * 1e-6)
      return run
    return {name: timer(name) for name in ("reference", "python", "compiled", "analytic")}

  def scenario_run(*, backend="mujoco", integrator=None, fast=True, duration_s=None,
                   profile=None):
    steps = 120000
    key = integrator or "RK4"
    name = "closed_loop" if profile is None else f"closed_loop_{profile}"
    cost = COST_US[name][key] * (1 if fast else 2) * (0.5 if backend == "analytic" else 1)
    label = f"scenario {backend} {integrator} {fast}" + ("" if profile is None else f" {profile}")
    loop_s = machine.measure(label, cost * steps * 1e-6)
    return loop_s, loop_s + SETUP_S, steps

  monkeypatch.setattr(bench, "_variants", variants)
  monkeypatch.setattr(bench, "_scenario_run", scenario_run)
  monkeypatch.setattr(bench, "_startup_s", lambda: 0.625)
  monkeypatch.setattr(bench, "_env_rows", lambda rounds: dict(
      rows={"single": dict(env_steps_per_s=5000.0 + rounds, env_steps_per_s_best=5100.0,
                           ratio_to_plain=1.125, ratio_to_plain_min=1.0625)},
      anchor_missing="not installed"))
  monkeypatch.setattr(bench, "_scenario_steps", lambda: 120000)
  monkeypatch.setattr(bench, "_controller_rows", lambda: dict(
      scenario="gait", profile="clinical", backend="analytic",
      rows={"nmpc": dict(computation_budget_s=0.0111, computation_median_s=0.0301,
                         computation_p99_s=0.0405, computation_max_s=0.0452,
                         computation_samples=223, over_budget_samples=221,
                         pulse_period_s=1 / 30)}))
  return machine


def test_bench_report_takes_every_ratio_within_its_round_and_says_how_noisy(fake_bench):
  report = run_bench(steps=100, rounds=3, scenario=True)
  assert report["rounds"] == 3 and report["steps_per_measurement"] == 100
  names = ("python", "compiled", "analytic", "closed_loop", "closed_loop_clinical")
  for key in ("ratio_to_reference", "ratio_to_reference_min", "ratio_spread", "ratio_per_round"):
    assert set(report[key]) == set(names), key
  for i in BENCH_INTEGRATORS:
    ref = COST_US["reference"][i]
    for name in ("python", "analytic", "closed_loop", "closed_loop_clinical"):
      true = COST_US[name][i] / ref
      assert report["ratio_per_round"][name][i] == pytest.approx([true] * 3, rel=1e-12)
      assert report["ratio_to_reference"][name][i] == pytest.approx(true, rel=1e-12)
      assert report["ratio_spread"][name][i] == pytest.approx(1.0, rel=1e-12)
    true = COST_US["compiled"][i] / ref
    assert report["ratio_per_round"]["compiled"][i] == pytest.approx(
        [true * k for k in NOISE[1:]], rel=1e-12)
    assert report["ratio_to_reference"]["compiled"][i] == pytest.approx(true, rel=1e-12)
    assert report["ratio_to_reference_min"]["compiled"][i] == pytest.approx(0.8 * true, rel=1e-12)
    assert report["ratio_spread"]["compiled"][i] == pytest.approx(1.25 / 0.8, rel=1e-12)
    assert report["reference_spread"][i] > 1.0  # the machine drifted
    for name in ("reference", "python", "compiled", "analytic", "closed_loop",
                 "closed_loop_clinical"):
      assert report[f"{name}_us_per_step"][i] > COST_US[name][i] * (0.8 if name == "compiled"
                                                                     else 1.0)
  scen = report["steps_scenario"]
  assert set(scen) == {"mujoco", "analytic", "mujoco_python_loop", "analytic_python_loop"}
  for key, timing in scen.items():
    assert len(timing["loop_s_per_round"]) == len(timing["whole_run_s_per_round"]) == 3
    assert [w - l for w, l in zip(timing["whole_run_s_per_round"], timing["loop_s_per_round"])
            ] == pytest.approx([SETUP_S] * 3, rel=1e-12), key
  # The compiled MuJoCo run of the scenario is the RK4 closed loop's, timed in its round.
  assert scen["mujoco"]["loop_s"] == pytest.approx(
      report["closed_loop_us_per_step"]["RK4"] * 0.12, rel=1e-12)
  assert set(report["closed_loop_whole_run_s"]) == set(BENCH_INTEGRATORS)
  assert report["startup_s"] == 0.625
  # Every measurement of a round, in order: the closed loop sits between references of as many
  # physics steps as it takes (120000 here, the others 100).
  rk4 = [e for e in fake_bench.log if "RK4" in e]
  assert rk4[-12:] == ["reference RK4", "python RK4", "reference RK4", "compiled RK4",
                       "reference RK4", "analytic RK4", "reference RK4",
                       "reference RK4", "scenario mujoco RK4 True", "reference RK4",
                       "scenario mujoco RK4 True clinical", "reference RK4"]
  last_reference = max(k for k, e in enumerate(fake_bench.log) if e == "reference RK4")
  assert fake_bench.durations[last_reference] == pytest.approx(COST_US["reference"]["RK4"] * 0.12)


def test_bench_cli_prints_the_interleaved_report(fake_bench, capsys):
  assert main(["bench", "--steps", "100", "--rounds", "2"]) == 0
  out = capsys.readouterr().out
  assert "closed_loop" in out and "whole run_tracking call" in out and "spread" in out
  assert "KneeFES-v0" in out and "5002" in out and "1.12x" in out  # the env rows, as given
  assert main(["bench", "--json", "--steps", "100", "--rounds", "2"]) == 0
  report = json.loads(capsys.readouterr().out)
  assert report["rounds"] == 2 and len(report["ratio_per_round"]["compiled"]["RK4"]) == 2
  assert report["env"]["rows"]["single"]["env_steps_per_s"] == 5002.0
  assert report["controllers"]["rows"]["nmpc"]["over_budget_samples"] == 221
  assert main(["bench", "--json", "--steps", "100", "--rounds", "2", "--no-env"]) == 0
  assert "env" not in json.loads(capsys.readouterr().out)
  assert main(["bench", "--steps", "100", "--rounds", "2", "--no-env"]) == 0
  out = capsys.readouterr().out
  assert "nmpc" in out and "40.500 ms" in out and "221 of 223 pulses over it" in out
  assert main(["bench", "--json", "--steps", "100", "--rounds", "2", "--no-controllers"]) == 0
  assert "controllers" not in json.loads(capsys.readouterr().out)


def test_bench_controller_rows_time_each_pulse_against_its_budget():
  from fesmj import bench
  entry = bench._controller_rows(duration_s=0.6)
  assert set(entry["rows"]) == set(bench.CLINICAL_CONTROLLERS)
  for name, row in entry["rows"].items():
    assert row["computation_samples"] == 18  # 0.6 s at 30 Hz, one computation per pulse
    assert 0.0 < row["computation_median_s"] <= row["computation_p99_s"] \
        <= row["computation_max_s"], name
    assert row["computation_budget_s"] <= row["pulse_period_s"] == pytest.approx(1 / 30)
    assert 0 <= row["over_budget_samples"] <= 18


def test_bench_report_has_every_path_and_integrator():
  report = run_bench(steps=300, rounds=2, scenario=False, env=False, controllers=False)
  for key in KEYS:
    assert set(report[key]) == set(BENCH_INTEGRATORS)
    assert all(v > 0 and math.isfinite(v) for v in report[key].values())
  assert set(report["ratio_to_reference"]) == {"python", "compiled", "analytic"}
  assert all(v > 0 for r in report["ratio_to_reference"].values() for v in r.values())
  for name, per_integrator in report["ratio_per_round"].items():
    for i, ratios in per_integrator.items():
      assert len(ratios) == 2
      assert report["ratio_to_reference_min"][name][i] == min(ratios)
      assert report["ratio_spread"][name][i] == pytest.approx(max(ratios) / min(ratios))
  assert "steps_scenario" not in report and "closed_loop_us_per_step" not in report


def test_bench_cli_json_and_bad_input(capsys):
  assert main(["bench", "--json", "--steps", "200", "--rounds", "1", "--no-scenario",
               "--no-controllers"]) == 0
  report = json.loads(capsys.readouterr().out)
  for key in KEYS:
    assert key in report
  assert report["rounds"] == 1
  assert main(["bench", "--steps", "0"]) == 2
  assert "--steps=0 is not allowed" in capsys.readouterr().err
  assert main(["bench", "--steps", "100000000000"]) == 2
  assert "--steps=100000000000 is not allowed: a whole number of physics steps, 1 to 10,000,000" \
      in capsys.readouterr().err
  assert main(["bench", "--rounds", "5000"]) == 2
  assert "--rounds=5000 is not allowed" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_scenario_part_reports_the_closed_loop_and_the_whole_run():
  report = run_bench(steps=300, rounds=1, scenario=True)
  scen = report["steps_scenario"]
  assert set(scen) == {"mujoco", "analytic", "mujoco_python_loop", "analytic_python_loop"}
  for timing in scen.values():  # the whole call contains the loop
    assert 0 < timing["loop_s"] < timing["whole_run_s"]
  assert set(report["closed_loop_us_per_step"]) == set(BENCH_INTEGRATORS)
  for i in BENCH_INTEGRATORS:
    assert report["ratio_per_round"]["closed_loop"][i] == [
        report["ratio_to_reference"]["closed_loop"][i]]
  assert scen["mujoco"]["loop_s"] == pytest.approx(
      report["closed_loop_us_per_step"]["RK4"] * 0.12)
  assert report["startup_s"] > 0
