"""The physical limit (``fesmj optimal``) and the NMPC on steps and gait: docs/data/optimal.json.

    python scripts/optimal_study.py                  # every case, then the JSON
    python scripts/optimal_study.py --case NAME ...  # some cases only (kept in --work)
    python scripts/optimal_study.py --merge          # the JSON from the cases in --work

Cases: ``optimal_{steps,gait}_{ideal,clinical}`` (the optimum, replayed on MuJoCo, with the
twin's replay, the optimiser's prediction and its KKT figures) and ``nmpc_{steps,gait}_
clinical`` (``fesmj run --controller nmpc`` on MuJoCo, with its solve times against the 33 ms
pulse period). Each case's metrics are written to ``--work/NAME.json`` as it finishes; the page
docs/optimal.md shows them through generated blocks (scripts/docs_pages.py). Solve times are
wall times on the machine that ran the script (it says which in ``machine``), shared with
other work: they vary from run to run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

OUT = ROOT / "docs" / "data" / "optimal.json"
CASES = ("optimal_steps_ideal", "optimal_steps_clinical", "optimal_gait_ideal",
         "optimal_gait_clinical", "nmpc_steps_clinical", "nmpc_gait_clinical")


def run_case(name: str) -> dict:
  kind, scenario, profile = name.split("_")
  profile_name = None if profile == "ideal" else profile
  if kind == "optimal":
    from fesmj.config import RunConfig
    from fesmj.optimal.limit import optimal_run
    config = RunConfig.parse({}, preset=None, controller="hosm", scenario=scenario,
                             profile=profile_name)
    result = optimal_run(config, command=["fesmj", "optimal", scenario]
                         + ([] if profile_name is None else ["--profile", profile_name]))
    return result.run.metrics
  from fesmj.tracking import run_tracking
  return run_tracking(scenario, controller="nmpc", profile=profile_name).metrics


def main() -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--case", action="append", choices=CASES)
  parser.add_argument("--merge", action="store_true")
  parser.add_argument("--work", default=str(ROOT / "build" / "optimal_study"))
  args = parser.parse_args()
  work = Path(args.work)
  work.mkdir(parents=True, exist_ok=True)
  if not args.merge:
    for name in args.case or CASES:
      metrics = run_case(name)
      (work / f"{name}.json").write_text(json.dumps(metrics, indent=1))
      print(f"{name}: RMS {metrics['rms_error_deg']:.3f} deg", flush=True)
    if args.case:
      return 0
  data = dict(machine=dict(processor=platform.processor() or platform.machine(),
                           cpus=os.cpu_count(), python=platform.python_version()),
              cases={name: json.loads((work / f"{name}.json").read_text()) for name in CASES})
  for scenario in ("steps", "gait"):
    limit = data["cases"][f"optimal_{scenario}_clinical"]["rms_error_deg"]
    nmpc = data["cases"][f"nmpc_{scenario}_clinical"]["rms_error_deg"]
    data[f"nmpc_over_limit_{scenario}_clinical"] = nmpc / limit
  OUT.write_text(json.dumps(data, indent=1) + "\n")
  print(f"wrote {OUT}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
