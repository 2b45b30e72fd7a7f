"""fesmj bench: the reference model and the report's structure (no timing is asserted)."""

import json
import math

import mujoco
import numpy as np
import pytest

import fesmj
from fesmj.analytic import hamstrings_length, quadriceps_length
from fesmj.bench import BENCH_INTEGRATORS, reference_model, run_bench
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


def test_bench_report_has_every_path_and_integrator():
  report = run_bench(steps=300, rounds=2, scenario=False)
  for key in KEYS:
    assert set(report[key]) == set(BENCH_INTEGRATORS)
    assert all(v > 0 and math.isfinite(v) for v in report[key].values())
  assert set(report["ratio_to_reference"]) == {"python", "compiled", "analytic"}
  assert all(v > 0 for r in report["ratio_to_reference"].values() for v in r.values())


def test_bench_cli_json_and_bad_input(capsys):
  assert main(["bench", "--json", "--steps", "200", "--rounds", "1", "--no-scenario"]) == 0
  report = json.loads(capsys.readouterr().out)
  for key in KEYS:
    assert key in report
  assert main(["bench", "--steps", "0"]) == 2
  assert "--steps=0 is not allowed" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_scenario_part_reports_the_closed_loop():
  report = run_bench(steps=300, rounds=1, scenario=True)
  walls = report["steps_scenario_wall_s"]
  assert set(walls) == {"mujoco", "analytic", "mujoco_python_loop", "analytic_python_loop"}
  assert all(v > 0 for v in walls.values())
  assert set(report["closed_loop_us_per_step"]) == set(BENCH_INTEGRATORS)
  ratios = report["closed_loop_ratio_to_reference"]
  for i in BENCH_INTEGRATORS:
    assert ratios[i] == pytest.approx(report["closed_loop_us_per_step"][i]
                                      / report["reference_us_per_step"][i])
  assert report["startup_s"] > 0
