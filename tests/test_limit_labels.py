"""A physical limit is a limit only where IPOPT converged: the pages' tables and findings label
a limit IPOPT did not converge to, and every ratio taken against it, from the status stored
with it (scripts/optimal_study.py, scripts/clinical_control.py; docs/optimal.md). No solve:
the stored study, its convergence flags set both ways."""

import copy
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))

import clinical_control  # noqa: E402  (scripts/ is not a package)
import optimal_study  # noqa: E402

STUDY = json.loads((ROOT / "docs" / "data" / "optimal.json").read_text())


def _with_convergence(flags: dict[str, bool]) -> dict:
  """The stored study with ``optimal.converged`` of the named cases set (and a status to
  match), the others as they are."""
  study = copy.deepcopy(STUDY)
  cases = study.get("results", study)["cases"]
  for name, flag in flags.items():
    cases[name]["optimal"].update(converged=flag, ipopt_status="Solve_Succeeded" if flag
                                  else "Maximum_Iterations_Exceeded")
  return study


def _rows(table: str) -> dict[str, str]:
  """Table body rows by their first two cells (scenario, loop) or first cell."""
  rows = {}
  for line in table.splitlines()[2:]:
    cells = [c.strip() for c in line.strip("|").split("|")]
    rows[cells[0] if cells[1][0].isdigit() else f"{cells[0]} {cells[1]}"] = line
  return rows


@pytest.mark.parametrize("steps_ok, gait_ok", [(False, True), (True, False)])
def test_limit_table_labels_exactly_the_unconverged_limits(steps_ok, gait_ok):
  flags = {"optimal_steps_clinical": steps_ok, "optimal_gait_clinical": gait_ok,
           "optimal_steps_ideal": gait_ok, "optimal_gait_ideal": steps_ok}
  rows = _rows(optimal_study.limit_table(_with_convergence(flags)))
  for name, ok in flags.items():
    _, scenario, loop = name.split("_")
    row = rows[f"{scenario} {loop}"]
    assert (optimal_study.UNCONVERGED_LIMIT in row) is (not ok), row
    assert ("**not converged**: `Maximum_Iterations_Exceeded`" in row) is (not ok), row
    assert ("| converged," in row) is ok, row


@pytest.mark.parametrize("steps_ok, gait_ok", [(False, True), (True, False)])
def test_nmpc_ratio_is_labelled_where_its_limit_did_not_converge(steps_ok, gait_ok):
  study = _with_convergence({"optimal_steps_clinical": steps_ok,
                             "optimal_gait_clinical": gait_ok,
                             "optimal_steps_ideal": True, "optimal_gait_ideal": True})
  rows = _rows(optimal_study.nmpc_table(study))
  cases = study.get("results", study)
  for scenario, ok in (("steps", steps_ok), ("gait", gait_ok)):
    ratio = f"{cases[f'nmpc_over_limit_{scenario}_clinical']:.2f}"
    assert f"| {ratio} {optimal_study.UNCONVERGED_RATIO} |" in rows[scenario] or ok
    assert (optimal_study.UNCONVERGED_RATIO in rows[scenario]) is (not ok)
  # the ideal limits' flags do not reach the NMPC's ratio (it is against the clinical loop's)
  assert optimal_study.nmpc_table(_with_convergence(
      {"optimal_steps_ideal": False, "optimal_gait_ideal": False})).count("unconverged") == (
      optimal_study.nmpc_table(STUDY).count("unconverged"))


def _clinical_results(steps_ok: bool, gait_ok: bool) -> dict:
  results = json.loads((ROOT / "docs" / "data" / "clinical_control.json").read_text())["results"]
  clinical_control.add_limits(results, _with_convergence(
      {"optimal_steps_clinical": steps_ok, "optimal_gait_clinical": gait_ok}))
  return results


@pytest.mark.parametrize("steps_ok, gait_ok", [(False, True), (True, False)])
def test_clinical_page_labels_every_ratio_against_an_unconverged_limit(steps_ok, gait_ok):
  results = _clinical_results(steps_ok, gait_ok)
  assert results["optimal_converged"]["clinical|steps"]["converged"] is steps_ok
  label = clinical_control.UNCONVERGED_RATIO
  for scenario, ok in (("steps", steps_ok), ("gait", gait_ok)):
    table = clinical_control.table(results, scenario)
    for line in table.splitlines()[2:]:
      ratio_cell = line.strip("|").split("|")[-1]
      clinical = line.startswith("| clinical (physio knee) |")
      # only the clinical (physio knee) rows have a limit; each labelled iff it did not converge
      assert (label in ratio_cell) is (clinical and not ok), line
    found = [line for line in clinical_control.findings(results).splitlines()
             if line.startswith(f"- `{scenario}`, clinical (physio knee): the physical limit")]
    assert len(found) == 1
    assert ("did NOT converge (IPOPT: `Maximum_Iterations_Exceeded`)" in found[0]) is (not ok)
    assert (label in found[0]) is (not ok)
  bar = [line for line in clinical_control.findings(results).splitlines()
         if f"{clinical_control.LIMIT_BAR:g}× of" in line]
  assert len(bar) == 1 and ("of an unconverged limit" in bar[0]) is (not gait_ok)
