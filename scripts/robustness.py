"""Robustness of each controller to model uncertainty: the step scenario on perturbed knees.

    python scripts/robustness.py [--n 32] [--workers 2] [--out docs/figures/robustness]
                                 [--keep-sweeps DIR]

For every controller (HOSM with the paper's gains, HOSM with V_M = 40, and the baselines) and
every uncertainty (+-20 %, +-40 %), a seeded sweep (fesmj.sweep: F0, K0, U_c, U_r, recruitment
threshold, shank mass and inertia drawn within the band) of the paper's 12 s step scenario on
the MuJoCo knee. Prints the fraction of knees that meet the step bar (every step settled within
1.5 s, every hold within 1 deg RMS) and the RMS error distribution, writes robustness.md,
robustness.json (the summaries under ``results``, with the script, command, date and versions:
``_docs_data.write_data``) and robustness.png. Each sweep's own folder (runs.csv, summary.json,
sweep.png) goes to a temporary folder, or is kept under ``--keep-sweeps DIR``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _docs_data
from _docs_data import machine, write_data  # noqa: E402

ROWS = (("hosm (paper gains)", "hosm", ()), ("hosm, V_M = 40", "hosm",
                                             (("ctrl.max_rate_per_s", "40"),)),
        ("super_twisting", "super_twisting", ()), ("smc", "smc", ()), ("pid", "pid", ()))
FRACTIONS = (0.2, 0.4)


def table(results: dict) -> str:
  """The Markdown table of {(row label, fraction): sweep summary} (also rendered into
  docs/paper.md from robustness.json by scripts/docs_pages.py)."""
  lines = ["| controller | uncertainty | meet the step bar | RMS error median (5-95 %) deg | "
           "never settled | failed |", "|---|---|---|---|---|---|"]
  for (label, fraction), s in results.items():
    rms = s["rms_error_deg"]
    spread = f"{rms['median']:.2f} ({rms['p5']:.2f}-{rms['p95']:.2f})" if rms.get("n") else "-"
    lines.append(f"| {label} | +-{100 * fraction:g} % | {100 * s['fraction_meeting_bar']:.0f} % "
                 f"of {s['finished']} | {spread} | {s['never_settled']} | {s['failed']} |")
  return "\n".join(lines)


def main(argv=None) -> int:
  from fesmj.sweep import SweepConfig, run_sweep
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--n", type=int, default=32)
  parser.add_argument("--workers", type=int, default=2)
  parser.add_argument("--seed", type=int, default=2026)
  parser.add_argument("--out", default="docs/figures/robustness")
  parser.add_argument("--keep-sweeps", default=None, metavar="DIR",
                      help="keep each sweep's folder under DIR (default: a temporary folder)")
  args = parser.parse_args(argv)
  started = machine()
  out = Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  results = {}
  with tempfile.TemporaryDirectory() as tmp:
    sweeps = Path(args.keep_sweeps) if args.keep_sweeps else Path(tmp)
    for label, controller, overrides in ROWS:
      for fraction in FRACTIONS:
        cfg = SweepConfig(scenario="steps", n=args.n, uncertainty=fraction, seed=args.seed,
                          controller=controller, overrides=overrides)
        folder = sweeps / f"{controller}{'_vm40' if overrides else ''}_{int(100 * fraction)}"
        results[(label, fraction)] = run_sweep(cfg, folder, workers=args.workers)
        print(f"  {label}, +-{100 * fraction:g} %: done", file=sys.stderr, flush=True)
  text = table(results)
  print(text)
  (out / "robustness.md").write_text(text + "\n")
  write_data(out / "robustness.json", {f"{k[0]} | {k[1]}": v for k, v in results.items()},
             started=started)
  _plot(results, out / "robustness.png")
  return 0


def _plot(results, path: Path) -> None:
  import matplotlib
  matplotlib.use("Agg")
  import numpy as np
  from matplotlib.figure import Figure
  labels = [r[0] for r in ROWS]
  fig = Figure(figsize=(8, 3.6), layout="constrained")
  ax = fig.subplots()
  x = np.arange(len(labels))
  for j, fraction in enumerate(FRACTIONS):
    values = [100 * results[(label, fraction)]["fraction_meeting_bar"] for label in labels]
    ax.bar(x + (j - 0.5) * 0.38, values, width=0.38, label=f"+-{100 * fraction:g} %")
  ax.set_xticks(x, labels, fontsize=8)
  ax.set_ylabel("knees meeting the step bar (%)")
  ax.set_ylim(0, 105)
  ax.legend()
  ax.set_title("Steps scenario on perturbed knees (F0, K0, U_c, U_r, threshold, m, I)")
  fig.savefig(path, format="png", dpi=100)


if __name__ == "__main__":
  sys.exit(main())
