"""The physical limit (``fesmj optimal``) and the NMPC on steps and gait: docs/data/optimal.json.

    python scripts/optimal_study.py                  # every case, then the JSON
    python scripts/optimal_study.py --case NAME ...  # some cases only (kept in --work)
    python scripts/optimal_study.py --merge          # the JSON from the cases in --work
    python scripts/optimal_study.py --pages          # docs/optimal.md from the stored JSON

Cases: ``optimal_{steps,gait}_{ideal,clinical}`` (the optimum, replayed on MuJoCo, with the
twin's replay, the optimiser's prediction and its KKT figures) and ``nmpc_{steps,gait}_
clinical`` (``fesmj run --controller nmpc`` on MuJoCo, with its solve times against the 33 ms
pulse period). Each case's metrics are written to ``--work/NAME.json`` as it finishes; the page
docs/optimal.md shows them through generated blocks (scripts/docs_pages.py), its two tables
from :func:`limit_table` and :func:`nmpc_table`; ``--pages`` rewrites them from the stored
docs/data/optimal.json and runs nothing. Solve times are wall times on the machine that ran
the script (it says which in ``machine``), shared with other work: they vary from run to run.

A limit IPOPT did not converge to (its ``optimal.converged`` false, e.g. at
``opt.max_iterations``) is not the limit but an upper bound on it, and a ratio taken against it
a lower bound on the ratio: the tables say so in the cell (:data:`UNCONVERGED_LIMIT`,
:data:`UNCONVERGED_RATIO`), from the status stored with each case.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))  # _docs_data
from _docs_data import machine, write_data  # noqa: E402

OUT = ROOT / "docs" / "data" / "optimal.json"
CASES = ("optimal_steps_ideal", "optimal_steps_clinical", "optimal_gait_ideal",
         "optimal_gait_clinical", "nmpc_steps_clinical", "nmpc_gait_clinical")
PAGE = "docs/optimal.md"
#: What a table says beside a limit IPOPT did not converge to, and beside a ratio against it.
UNCONVERGED_LIMIT = "(not converged: an upper bound on the limit)"
UNCONVERGED_RATIO = "(vs an unconverged limit: the ratio is at least this)"


def _study(data: dict) -> dict:
  """The study itself: ``data``, or its ``results`` where the file is a scripts/_docs_data.py
  payload (the command, the machine and the results)."""
  return data.get("results", data)


def converged(case: dict) -> bool:
  """Whether IPOPT converged on an ``optimal_*`` case (its stored ``optimal.converged``)."""
  return bool(case["optimal"]["converged"])


def limit_table(data: dict) -> str:
  """docs/optimal.md's table of the limits: one row per scenario and loop."""
  data = _study(data)
  lines = ["| scenario | loop | RMS replayed (deg) | on the twin | predicted | deviation max (deg) "
           "| KKT | IPOPT | solve (s) | peak I (mA) | charge (mC) |", "|---|" + "---|" * 10]
  for scenario in ("steps", "gait"):
    for loop in ("ideal", "clinical"):
      m = data["cases"][f"optimal_{scenario}_{loop}"]
      o, i, q = m["optimal"], m["max_current_ma"], m["charge_mc"]
      ok = converged(m)
      ipopt = (f"converged, {o['ipopt_iterations']} iterations" if ok else
               f"**not converged**: `{o['ipopt_status']}` at {o['ipopt_iterations']} iterations")
      rms = f"{m['rms_error_deg']:.2f}" + ("" if ok else f" {UNCONVERGED_LIMIT}")
      lines.append(
          f"| {scenario} | {loop} | {rms} | {m['rms_error_other_backend_deg']:.2f} | "
          f"{o['predicted_rms_error_deg']:.2f} | {o['replay_deviation_max_deg']:.2f} | "
          f"{o['kkt_stationarity']:.1e} | {ipopt} | {o['solve_s']:.0f} | "
          f"{i['quadriceps']:.0f} / {i['hamstrings']:.0f} | "
          f"{q['quadriceps']:.2f} / {q['hamstrings']:.2f} |")
  return "\n".join(lines)


def nmpc_table(data: dict) -> str:
  """docs/optimal.md's table of the NMPC on the clinical loop, its RMS error over the limit of
  the same scenario and loop (labelled where that limit did not converge)."""
  data = _study(data)
  lines = ["| scenario | RMS (deg) | ratio to the limit | solve median (ms) | solve max (ms) | "
           "missed deadlines | warm start kept | peak I (mA) |", "|---|" + "---|" * 7]
  for scenario in ("steps", "gait"):
    m = data["cases"][f"nmpc_{scenario}_clinical"]
    ratio = f"{data[f'nmpc_over_limit_{scenario}_clinical']:.2f}"
    if not converged(data["cases"][f"optimal_{scenario}_clinical"]):
      ratio += f" {UNCONVERGED_RATIO}"
    i = m["max_current_ma"]
    lines.append(
        f"| {scenario} | {m['rms_error_deg']:.2f} | {ratio} | "
        f"{1e3 * m['solve_time_median_s']:.0f} | {1e3 * m['solve_time_max_s']:.0f} | "
        f"{m['missed_deadlines']} of {m['solves']} | {m['fallback_solves']} | "
        f"{i['quadriceps']:.0f} / {i['hamstrings']:.0f} |")
  return "\n".join(lines)


def write_page() -> list[str]:
  """Rewrites docs/optimal.md's generated blocks from the stored JSON (runs nothing)."""
  sys.path.insert(0, str(ROOT / "scripts"))
  import docs_pages
  return docs_pages.write(ROOT, (PAGE,))


def run_case(name: str) -> dict:
  kind, scenario, profile = name.split("_")
  profile_name = None if profile == "ideal" else profile
  if kind == "optimal":
    from fesmj.config import RunConfig
    from fesmj.physical_limit import optimal_run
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
  parser.add_argument("--pages", action="store_true",
                      help=f"only rewrite {PAGE} from {OUT.relative_to(ROOT)} (runs nothing)")
  args = parser.parse_args()
  started = machine()
  if args.pages:
    print(f"rewrote {', '.join(write_page()) or f'nothing: {PAGE} was current'}")
    return 0
  work = Path(args.work)
  work.mkdir(parents=True, exist_ok=True)
  if not args.merge:
    for name in args.case or CASES:
      metrics = run_case(name)
      (work / f"{name}.json").write_text(json.dumps(metrics, indent=1))
      unconverged = "optimal" in metrics and not metrics["optimal"]["converged"]
      print(f"{name}: RMS {metrics['rms_error_deg']:.3f} deg"
            + (f", NOT CONVERGED ({metrics['optimal']['ipopt_status']}): an upper bound on the "
               "limit" if unconverged else ""), flush=True)
    if args.case:
      return 0
  data = dict(cases={name: json.loads((work / f"{name}.json").read_text()) for name in CASES})
  for scenario in ("steps", "gait"):
    limit = data["cases"][f"optimal_{scenario}_clinical"]["rms_error_deg"]
    nmpc = data["cases"][f"nmpc_{scenario}_clinical"]["rms_error_deg"]
    data[f"nmpc_over_limit_{scenario}_clinical"] = nmpc / limit
  # The script, command, date, fesmj's version and the machine's versions beside the results.
  write_data(OUT, data, started=started)
  return 0


if __name__ == "__main__":
  sys.exit(main())
