"""Grid search that chose the baseline controllers' gains (controllers/baselines.py).

Each baseline runs the paper's steps scenario (paper preset, analytic twin, 1e-4 s RK4) over a
small grid; a setting is scored by its worst hold RMS error and worst settle time (steps that
never settle count as 12 s). The printed table is the tuning source the gains' docstrings cite.

    python scripts/tune_baselines.py [--workers 2]
"""

from __future__ import annotations

import argparse
import itertools
import multiprocessing
import sys

GRIDS = {
    "super_twisting": {"sqrt_gain": [0.15, 0.3, 0.6, 1.2], "integral_gain": [0.5, 1, 2, 4]},
    "smc": {"gain": [0.5, 1.0], "boundary_layer_rad_s": [0.25, 0.5, 1.0, 2.0]},
    "pid": {"proportional": [1, 2, 4], "integral": [1, 2, 4], "derivative": [0.1, 0.2, 0.4]},
}


def _score(job):
  from fesmj.errors import SimulationError
  from fesmj.tracking import run_tracking
  controller, gains = job
  overrides = {f"ctrl.{k}": v for k, v in gains.items()}
  try:
    m = run_tracking("steps", controller=controller, backend="analytic", overrides=overrides,
                     record_every=10).metrics
  except SimulationError as err:
    return controller, gains, None, None, f"failed at t={err.time_s:.3g} s"
  settle = max(12.0 if t is None else t for t in m["settle_time_s"])
  return controller, gains, max(m["hold_rms_error_deg"]), settle, ""


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--workers", type=int, default=2)
  parser.add_argument("--controller", choices=list(GRIDS), default=None)
  args = parser.parse_args(argv)
  jobs = [(name, dict(zip(grid, values)))
          for name, grid in GRIDS.items() if args.controller in (None, name)
          for values in itertools.product(*grid.values())]
  with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
    results = pool.map(_score, jobs)
  print(f"{'controller':16s} {'gains':60s} {'worst hold RMS':>15s} {'worst settle':>13s}")
  best = {}
  for controller, gains, hold, settle, _ in results:
    if hold is not None and settle <= 1.5 and (controller not in best
                                               or hold < best[controller][1]):
      best[controller] = (gains, hold)
  for controller, gains, hold, settle, note in results:
    text = ", ".join(f"{k}={v:g}" for k, v in gains.items())
    if hold is None:
      print(f"{controller:16s} {text:60s} {note:>29s}")
    else:
      print(f"{controller:16s} {text:60s} {hold:12.3f} deg {settle:10.2f} s")
  print("chosen (every step settles within 1.5 s, smallest worst-hold RMS):")
  for controller, (gains, hold) in best.items():
    print(f"  {controller}: " + ", ".join(f"{k}={v:g}" for k, v in gains.items())
          + f" ({hold:.3f} deg)")
  return 0


if __name__ == "__main__":
  sys.exit(main())
