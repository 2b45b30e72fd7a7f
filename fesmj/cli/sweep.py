"""``fesmj sweep``: a Monte Carlo robustness sweep over model uncertainty.

May use: every fesmj module and :mod:`controllers` (the command line is the top layer: it
resolves names), through their public names.
"""

from __future__ import annotations

import json
import sys

from fesmj.cli.options import add_overrides, float_arg, int_arg, positive_float
from fesmj.errors import InputError  # noqa: F401

__all__ = ["add_parser", "run"]

def add_parser(sub) -> None:
  import controllers
  from fesmj.scenarios.closed_loop import SCENARIOS

  sw = sub.add_parser("sweep", help="Monte Carlo robustness sweep over model uncertainty",
                      description="Runs a scenario on N knees whose F0, K0, U_c, U_r, "
                                  "recruitment threshold, shank mass and inertia are each drawn "
                                  "within +-FRACTION (seeded), on local worker processes or a "
                                  "Dask cluster, and writes runs.csv, summary.json, sweep.png.")
  sw.add_argument("scenario", help=f"one of {', '.join(SCENARIOS)}")
  sw.add_argument("--n", type=int_arg("--n", "a whole number of runs"), required=True,
                  help="number of runs")
  sw.add_argument("--uncertainty", type=float_arg("--uncertainty"), required=True,
                  metavar="FRACTION", help="relative half-width of the uniform draws, [0, 1)")
  sw.add_argument("--out", required=True, metavar="DIR", help="folder for the results")
  sw.add_argument("--seed", type=int_arg("--seed", "a whole number (the random seed)"),
                  default=0, help="random seed (default 0)")
  sw.add_argument("--workers", type=int_arg("--workers", "a whole number of worker processes"),
                  default=1, help="local worker processes, at most one per CPU (default 1)")
  sw.add_argument("--scheduler", default=None, metavar="ADDRESS",
                  help="run on this Dask distributed scheduler (e.g. tcp://host:8786)")
  sw.add_argument("--controller", default=controllers.DEFAULT_CONTROLLER,
                  help=f"one of {', '.join(controllers.CONTROLLERS)}, an installed "
                       "controller, or your own class as package.module:Class")
  sw.add_argument("--backend", default="mujoco", help="mujoco (default) or analytic")
  sw.add_argument("--preset", default="paper", help="body preset")
  sw.add_argument("--disturbance-nm", type=float_arg("--disturbance-nm"), default=0.0,
                  help="external torque step (N m, random sign and onset, 1 s) in every run")
  sw.add_argument("--duration-s", type=positive_float("--duration-s"), default=None,
                  help="simulated time per run in s (default: the scenario's)")
  add_overrides(sw, "override applied to every run before the draws, as for fesmj run")
  sw.add_argument("--oracle", action="store_true",
                  help="tell a model-based controller each run's drawn patient (default: the "
                       "nominal one, as a clinician knows it)")
  sw.add_argument("--json", action="store_true", help="print the summary as one JSON object")
  sw.add_argument("--no-plots", action="store_true", help="skip sweep.png")


def run(args) -> int:
  import signal

  from fesmj.cli.options import parse_override_args
  from fesmj.sweep import SweepConfig, SweepInterrupted, progress_bar, run_sweep
  from fesmj.scenarios.closed_loop import SCENARIOS

  if args.scenario not in SCENARIOS:
    raise InputError("scenario", args.scenario, f"one of {', '.join(SCENARIOS)}")
  cfg = SweepConfig(scenario=args.scenario, n=args.n, uncertainty=args.uncertainty,
                    seed=args.seed, controller=args.controller, backend=args.backend,
                    preset=args.preset, disturbance_nm=args.disturbance_nm,
                    duration_s=args.duration_s, oracle=args.oracle,
                    overrides=tuple(parse_override_args(args.overrides).items()))
  progress = None if args.json else progress_bar()
  try:
    summary = run_sweep(cfg, args.out, workers=args.workers, scheduler=args.scheduler,
                        progress=progress, plot=not args.no_plots)
  except SweepInterrupted as stop:
    if stop.summary is None:
      kept = f"no run had finished, {args.out} is as it was"
    else:
      kept = (f"kept the {stop.summary['finished']} finished of {cfg.n} runs in {args.out}/runs.csv"
              " and summary.json")
    bar_open = progress is not None  # the bar's line is not finished
    print(("\n" if bar_open else "") + f"fesmj: interrupted ({stop.signal_name}); {kept}",
          file=sys.stderr, flush=True)
    return 128 + signal.Signals[stop.signal_name].value  # the shell's convention: 130, 143
  if args.json:
    print(json.dumps(summary, default=str), flush=True)
    return 0
  frac = summary["fraction_meeting_bar"]
  rms = summary["rms_error_deg"]
  print(f"fesmj sweep: {cfg.controller} on {cfg.scenario}, {summary['finished']} of {cfg.n} runs "
        f"(+-{100 * cfg.uncertainty:g} %, seed {cfg.seed}): {summary['ok']} ok, "
        f"{summary['failed']} failed, {summary['wall_s']:.1f} s wall")
  if rms.get("n"):
    print(f"  RMS error median {rms['median']:.2f} deg (5-95 %: {rms['p5']:.2f}-{rms['p95']:.2f})"
          f"; meeting the step bar: {'n/a' if frac is None else f'{100 * frac:.0f} %'}")
  print(f"  wrote {args.out}/runs.csv, summary.json" + ("" if args.no_plots else ", sweep.png"))
  return 0
