"""How a sweep scales with local workers: the same sweep on 1 and 2 processes, interleaved.

    python scripts/bench_sweep.py [--n 8] [--rounds 5] [--data FILE]

Runs the paper's step scenario (12 s, HOSM, MuJoCo) on N perturbed knees (+-20 %), alternating
1 and 2 workers in each round, and prints the wall times and their ratio measured in the same
run (this machine is noisy: the ratio, not the seconds, is the result), as the minimum and the
median over the rounds. Checks that both give the same per-run results.

Where the time goes: each run is timed inside its worker (start and end, on the wall clock), so
the bench splits a sweep's wall time into the start of its workers (from the sweep's start to
the first run's start: spawning the process and importing fesmj), the first run's extra time
over the median run (loading numba's compiled code, MuJoCo's model), the runs, and the tail
after the last run (ending the workers, writing the summary). The start, the first-run load and
the tail are paid once per worker in parallel, so they are the part of the wall time a second
worker cannot halve.

The command as a user types it, ``fesmj sweep steps --n N --uncertainty 0.2 --workers W``, is
timed too, in the same rounds (a subprocess, its whole wall time): it adds what no worker count
changes, Python's start and fesmj's import in the parent and the drawing of ``sweep.png``.

Writes every round to FILE (default docs/data/sweep_scaling.json), which docs/speed.md is
rendered from (scripts/docs_pages.py). The compiled-code cache is warmed by a first, untimed
sweep: a cold cache compiles in every worker at once (see docs/speed.md).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _docs_data
from _docs_data import DATA, machine, write_data

#: The file each worker appends its runs' times to (set by main for the workers it spawns:
#: spawned processes inherit the environment).
TIMELINE_ENV = "FESMJ_BENCH_SWEEP_TIMELINE"


def timed_run(cfg, index):
  """:func:`fesmj.sweep.run_one`, with its wall-clock start and end appended to the timeline
  file (one line per run: pid, start, end, in seconds since the epoch)."""
  from fesmj.sweep import run_one
  start = time.time()
  row = run_one(cfg, index)
  end = time.time()
  with open(os.environ[TIMELINE_ENV], "a") as f:
    f.write(f"{os.getpid()} {start!r} {end!r}\n")
  return row


def _split(timeline: Path, started: float, ended: float) -> dict[str, float]:
  """A sweep's wall time in parts (module docstring), in seconds."""
  runs = sorted(tuple(map(float, line.split()[1:])) for line in timeline.read_text().splitlines())
  durations = [b - a for a, b in runs]
  typical = statistics.median(durations)
  return {"wall_s": ended - started, "worker_start_s": runs[0][0] - started,
          "first_run_extra_s": durations[0] - typical, "median_run_s": typical,
          "tail_s": ended - max(b for _, b in runs)}


def main(argv=None) -> int:
  from fesmj.sweep import SweepConfig, read_runs, run_sweep
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--n", type=int, default=8)
  parser.add_argument("--rounds", type=int, default=5)
  parser.add_argument("--data", default=str(DATA / "sweep_scaling.json"),
                      help="JSON file for the timings (default docs/data/sweep_scaling.json)")
  args = parser.parse_args(argv)
  started = machine()
  cfg = SweepConfig(scenario="steps", n=args.n, uncertainty=0.2, seed=1)
  parts = {1: [], 2: []}
  cli = {1: [], 2: []}
  rows = {}
  with tempfile.TemporaryDirectory() as tmp:
    run_sweep(SweepConfig(scenario="steps", n=2, uncertainty=0.2, seed=1), Path(tmp) / "warm",
              workers=2, plot=False)  # the compiled-code cache, warm for every timed sweep
    for r in range(args.rounds):
      for workers in (1, 2):
        folder = Path(tmp) / f"w{workers}_{r}"
        timeline = Path(tmp) / f"timeline_w{workers}_{r}.txt"
        os.environ[TIMELINE_ENV] = str(timeline)
        start = time.time()
        run_sweep(cfg, folder, workers=workers, plot=False, run=timed_run)
        parts[workers].append(_split(timeline, start, time.time()))
        rows[workers] = [(x["run"], x["rms_error_deg"]) for x in read_runs(folder / "runs.csv")]
        command = [sys.executable, "-m", "fesmj", "sweep", "steps", "--n", str(args.n),
                   "--uncertainty", "0.2", "--seed", "1", "--workers", str(workers),
                   "--out", str(Path(tmp) / f"cli_w{workers}_{r}")]
        start = time.time()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        cli[workers].append(time.time() - start)
  same = rows[1] == rows[2]
  walls = {w: [p["wall_s"] for p in parts[w]] for w in parts}
  ratios = [a / b for a, b in zip(walls[1], walls[2])]
  print(f"{args.n}-run sweep of the 12 s step scenario, {args.rounds} interleaved rounds: "
        f"1 worker {min(walls[1]):.1f} s min, {statistics.median(walls[1]):.1f} s median; "
        f"2 workers {min(walls[2]):.1f} s min, {statistics.median(walls[2]):.1f} s median; "
        f"speed-up {statistics.median(ratios):.2f}x median of the rounds' ratios "
        f"({min(ratios):.2f}x to {max(ratios):.2f}x); identical per-run results: {same}")
  cli_ratios = [a / b for a, b in zip(cli[1], cli[2])]
  print(f"  the command fesmj sweep: 1 worker {statistics.median(cli[1]):.1f} s, 2 workers "
        f"{statistics.median(cli[2]):.1f} s (medians); speed-up {statistics.median(cli_ratios):.2f}x "
        f"({min(cli_ratios):.2f}x to {max(cli_ratios):.2f}x)")
  for w in (1, 2):
    med = {k: statistics.median(p[k] for p in parts[w]) for k in parts[w][0]}
    print(f"  {w} worker(s), medians: start {med['worker_start_s']:.2f} s, first run's load "
          f"{med['first_run_extra_s']:.2f} s, a run {med['median_run_s']:.2f} s, "
          f"tail {med['tail_s']:.2f} s")
  write_data(args.data, {
      "n": args.n, "rounds": args.rounds, "scenario": cfg.scenario,
      "uncertainty": cfg.uncertainty, "seed": cfg.seed,
      "wall_s_per_round": {str(w): walls[w] for w in walls},
      "wall_s_min": {str(w): min(walls[w]) for w in walls},
      "wall_s_median": {str(w): statistics.median(walls[w]) for w in walls},
      "speedup_per_round": ratios, "speedup_median": statistics.median(ratios),
      "speedup_min": min(ratios), "speedup_max": max(ratios),
      "parts_median": {str(w): {k: statistics.median(p[k] for p in parts[w])
                                for k in parts[w][0]} for w in parts},
      "cli_wall_s_per_round": {str(w): cli[w] for w in cli},
      "cli_wall_s_median": {str(w): statistics.median(cli[w]) for w in cli},
      "cli_speedup_per_round": cli_ratios, "cli_speedup_median": statistics.median(cli_ratios),
      "cli_speedup_min": min(cli_ratios), "cli_speedup_max": max(cli_ratios),
      "identical_results": same}, started=started)
  return 0 if same else 1


if __name__ == "__main__":
  sys.exit(main())
