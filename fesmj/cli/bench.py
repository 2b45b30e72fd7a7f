"""``fesmj bench``: cost per physics step of each path against MuJoCo's built-in muscle.

May use: every fesmj module and :mod:`controllers` (the command line is the top layer: it
resolves names), through their public names.
"""

from __future__ import annotations

import json

from fesmj.cli.options import int_arg

__all__ = ["add_parser", "run"]

def add_parser(sub) -> None:
  bench = sub.add_parser("bench", help="cost per step of each path vs MuJoCo's built-in muscle",
                         description="Measures, interleaved in one run, the microseconds per "
                                     "physics step of MuJoCo's built-in muscle on the same "
                                     "geometry (the reference), fesmj with Python callbacks, "
                                     "fesmj compiled, the analytic twin and the compiled closed "
                                     "loop, for Euler, implicitfast and RK4, each timed between "
                                     "two reference runs of the same round; and the 12 s step "
                                     "scenario, the loop alone and the whole run.")
  bench.add_argument("--json", action="store_true", help="print the report as one JSON object")
  bench.add_argument("--steps", type=int_arg("--steps", "a whole number of physics steps"),
                     default=20000,
                     help="physics steps per measurement (default 20000)")
  bench.add_argument("--rounds", type=int_arg("--rounds", "a whole number of rounds"), default=5,
                     help="interleaved rounds; ratios are taken within each round, and their "
                          "median, minimum and spread reported (default 5)")
  bench.add_argument("--no-scenario", action="store_true",
                     help="skip the closed loop, the 12 s step scenario and the start-up time")
  bench.add_argument("--no-env", action="store_true",
                     help="skip the Gymnasium environments' rows (env steps per second)")
  bench.add_argument("--no-controllers", action="store_true",
                     help="skip the clinical controllers' rows (computation per pulse against "
                          "the budget, on the clinical gait)")


def run(args) -> int:
  from fesmj.bench import BENCH_INTEGRATORS, run_bench
  report = run_bench(steps=args.steps, rounds=args.rounds, scenario=not args.no_scenario,
                     env=not args.no_env, controllers=not args.no_controllers)
  if args.json:
    print(json.dumps(report), flush=True)
    return 0
  print(f"fesmj bench: us per physics step, median of {args.rounds} rounds of {args.steps} "
        "steps;\n  each path is timed between two runs of MuJoCo's built-in muscle (the "
        "reference) in the same round,\n  and its ratio is to their mean: (median, minimum) over "
        "rounds")
  print(f"  {'path':20s}" + "".join(f"{i:>26s}" for i in BENCH_INTEGRATORS))
  names = ["reference", "python", "compiled", "analytic"]
  names += ["closed_loop", "closed_loop_clinical"] if "closed_loop_us_per_step" in report else []
  for name in names:
    row = report[f"{name}_us_per_step"]
    cells = []
    for i in BENCH_INTEGRATORS:
      ratio = report["ratio_to_reference"].get(name, {}).get(i)
      low = report["ratio_to_reference_min"].get(name, {}).get(i)
      cells.append(f"{row[i]:8.2f}" + (f" ({ratio:5.2f}x, {low:5.2f}x)" if ratio else ""))
    print(f"  {name.replace('closed_loop_', 'closed_loop ')[:20]:20s}"
          + "".join(f"{c:>26s}" for c in cells))
  spreads = report["ratio_spread"]
  worst = max(((spreads[n][i], n, i) for n in spreads for i in BENCH_INTEGRATORS))
  ref_spread = max(report["reference_spread"].values())
  print(f"  noise: per-round ratios spread (max/min) up to {worst[0]:.3f} ({worst[1]}, "
        f"{worst[2]});\n    the reference's own times up to {ref_spread:.3f}")
  if "steps_scenario" in report:
    w = report["steps_scenario"]

    def both(key):
      return f"{w[key]['whole_run_s']:.2f} s ({w[key]['loop_s']:.3f} s loop)"
    print("  12 s step scenario (HOSM, 1e-4 s RK4), the whole run_tracking call (the loop "
          f"alone):\n    compiled loop: MuJoCo {both('mujoco')}, analytic twin "
          f"{both('analytic')};\n    Python loop: MuJoCo {both('mujoco_python_loop')}, twin "
          f"{both('analytic_python_loop')}")
    print(f"  start-up (import, model, cached compiled code): {report['startup_s']:.2f} s")
  if "env" in report:
    _print_env(report["env"])
  if "controllers" in report:
    _print_controllers(report["controllers"])
  return 0


def _print_controllers(entry: dict) -> None:
  print(f"  clinical controllers, computation per pulse on the {entry['scenario']} "
        f"(--profile {entry['profile']}), measured against the simulated budget:")
  for name, r in entry["rows"].items():
    print(f"    {name:14s} median {r['computation_median_s'] * 1e3:7.3f} ms, 99th percentile "
          f"{r['computation_p99_s'] * 1e3:7.3f} ms, max {r['computation_max_s'] * 1e3:7.3f} ms; "
          f"budget {r['computation_budget_s'] * 1e3:6.3f} ms of the "
          f"{r['pulse_period_s'] * 1e3:.1f} ms pulse period; {r['over_budget_samples']} of "
          f"{r['computation_samples']} pulses over it")


def _print_env(env: dict) -> None:
  if "missing" in env:
    print(f"  environments: not measured ({env['missing']})")
    return
  print("  environments (fesmj/KneeFES-v0): env steps per second (median, best), and an env "
        "step's time\n    over the same physics steps in plain mj_step (median, minimum):")
  for name, row in env["rows"].items():
    print(f"    {name:18s} {row['env_steps_per_s']:9.0f} {row['env_steps_per_s_best']:9.0f}"
          f"   {row['ratio_to_plain']:5.2f}x {row['ratio_to_plain_min']:5.2f}x")
  if env.get("anchor_missing"):
    print(f"    (MyoSuite's anchor not measured: {env['anchor_missing']})")
