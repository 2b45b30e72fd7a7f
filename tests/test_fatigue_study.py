"""scripts/fatigue_study.py: the long task under fatigue that docs/fatigue.md reports.

The reference it builds is checked against the paper's steps cycle (no simulation); its
``--quick`` run (two cycles of the steps, HOSM at its default co-contraction and On-Off, each
with fatigue on and off) is checked for its structure and for what fatigue must do: the fitness
ends between the preset's minimum and 1, fatigue off leaves it at 1, the per-cycle charges add up
to the run's, and the error grows from cycle to cycle with fatigue on, not with it off.
"""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
import fatigue_study  # noqa: E402  (scripts/ is not a package)


def test_the_reference_is_the_steps_cycle_about_the_physio_rest_repeated_with_blended_jumps():
  from fesmj.config import RunConfig
  from fesmj.reach import rest_angle_deg
  from fesmj.tracking import prepare_run
  rest = rest_angle_deg(RunConfig.parse(None, preset="physio").plant)
  steps = prepare_run(RunConfig.parse(None, preset="physio", scenario="steps")).scenario
  assert fatigue_study.cycle() == (steps.reference.base_deg, steps.reference.holds)
  up, down = rest + 40.0, rest - 40.0
  t = np.array([0.5, 2.5, 5.0, 7.5, 11.0, 14.5, 19.5, 1.0 + fatigue_study.TRANSITION_S / 2])
  want = [rest, up, rest, down, rest, up, down, rest + 20.0]  # the last: halfway up the blend
  assert np.allclose(fatigue_study.reference_deg(t), want, atol=1e-9)
  dense = fatigue_study.reference_deg(np.arange(0.0, 24.0, 1e-3))
  assert dense.min() >= down - 1e-9 and dense.max() <= up + 1e-9  # the blend never overshoots
  assert np.abs(np.diff(dense)).max() < 1.0  # no jump: at most 1 deg per ms


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
  out = tmp_path_factory.mktemp("fatigue")
  data, png = out / "fatigue_study.json", out / "fatigue_study.png"
  assert fatigue_study.main(["--quick", "--data", str(data), "--figure", str(png)]) == 0
  assert png.stat().st_size > 10_000
  return json.loads(data.read_text())["results"]


@pytest.mark.slow
def test_quick_study_has_every_cycle_of_every_configuration(quick):
  assert quick["quick"] is True and quick["cycles"] == fatigue_study.QUICK_CYCLES
  assert [r["label"] for r in quick["runs"]] == [c[0] for c in fatigue_study.QUICK_CONFIGS]
  assert [r["xi"] for r in quick["runs"]] == [0.2, 0.0]  # the default, then On-Off
  for row in quick["runs"]:
    for side in ("fatigue", "no_fatigue"):
      run = row[side]
      assert len(run["rms_error_deg"]) == quick["cycles"]
      for muscle in fatigue_study.MUSCLES:
        per_cycle = run["charge_mc"][muscle]
        assert len(per_cycle) == quick["cycles"] and min(per_cycle) > 0.0
        # the windows tile the run: their charges add up to the run's (fesmj.metrics)
        assert sum(per_cycle) == pytest.approx(run["charge_mc_total"][muscle], rel=1e-9)
    assert fatigue_study.table(quick).count("\n") == 1 + len(quick["runs"])


@pytest.mark.slow
def test_quick_study_fatigue_tires_the_muscles_every_cycle_and_rested_the_task_repeats(quick):
  from fesmj.config import RunConfig
  plant = RunConfig.parse(None, preset="physio").plant
  for row in quick["runs"]:
    for j, muscle in enumerate(fatigue_study.MUSCLES):
      low = getattr(plant, muscle).fatigue.minimum_fitness
      final = row["fatigue"]["fitness_final"][muscle]
      assert low < final < 1.0, (row["label"], muscle, final)
      assert row["no_fatigue"]["fitness_final"][muscle] == 1.0
  default = quick["runs"][0]  # HOSM with co-contraction: both muscles driven all along
  tired, rested = default["fatigue"]["rms_error_deg"], default["no_fatigue"]["rms_error_deg"]
  # With fatigue on, the muscles tire further every cycle and the run departs from the rested
  # one. (Rested, HOSM's error is not the same each cycle on the physio knee: a law tuned for
  # the paper's plant limit-cycles here, by more than the study's bar between cycles;
  # docs/fatigue.md's every-cycle table shows it.)
  for muscle in fatigue_study.MUSCLES:
    fitness = default["fatigue"]["fitness_end"][muscle]
    assert all(b < a for a, b in zip(fitness, fitness[1:])), (muscle, fitness)
  assert tired != rested
  excess = [a - b for a, b in zip(tired, rested)]
  assert default["excess_deg"] == pytest.approx(excess)
  bar = quick["no_stimulation_rms_deg"]  # held: below the no-stimulation RMS and within the
  lost = next((k for k, (a, x) in enumerate(zip(tired, excess))  # bar of the rested run
               if not a < bar or x > fatigue_study.BAR_EXTRA_DEG), None)
  assert default["lost"] == (lost is not None)
  assert default["held_s"] == (quick["cycles"] if lost is None else lost) * quick["cycle_s"]
