"""``fesmj compare``: the MuJoCo knee against the analytic twin on an open-loop scenario.

May use: every fesmj module and :mod:`controllers` (the command line is the top layer: it
resolves names), through their public names.
"""

from __future__ import annotations

from fesmj.cli.options import (add_length_options, add_loop_options, add_overrides, claimed,
                               loop_overrides, report_result)

__all__ = ["add_parser", "run"]

def add_parser(sub) -> None:
  from fesmj.plant.params import PRESET_NAMES
  from fesmj.scenarios.open_loop import DEFAULT_SCENARIO, SCENARIOS

  cmp = sub.add_parser("compare", help="MuJoCo model vs analytic twin on an open-loop scenario",
                       description="Runs the MJCF model (injected muscles, MuJoCo's integrator), "
                                   "the analytic twin with the same fixed-step RK4, and the twin "
                                   "with adaptive solve_ivp, under the same inputs, and prints "
                                   "their differences.")
  cmp.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO,
                   help=f"one of {', '.join(SCENARIOS)} (default {DEFAULT_SCENARIO})")
  cmp.add_argument("--preset", default=None,
                   help=f"plant preset: {', '.join(PRESET_NAMES)} (default paper, or the "
                        "profile's)")
  add_overrides(cmp, "override a parameter, e.g. body.mass_kg=3.2, stim.pulse_width_us=250, "
                     "scenario.quad_ma=60 (repeatable; docs/manual.md)")
  add_loop_options(cmp, sensor=False)
  add_length_options(cmp, integrator_help="MuJoCo integrator (default: the MJCF's RK4); the twin "
                                          "takes the same fixed step")
  cmp.add_argument("--no-adaptive", action="store_true",
                   help="skip the adaptive solve_ivp reference run")
  cmp.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
  cmp.add_argument("--out", default=None, metavar="DIR",
                   help="also write comparison.csv, metrics.json, config.json and comparison.png "
                        "into DIR")
  cmp.add_argument("--no-plots", action="store_true", help="with --out: skip the PNG")


def run(args) -> int:
  from fesmj.compare import compare, write_outputs
  from fesmj.cli.options import parse_override_args

  overrides = loop_overrides(args, parse_override_args(args.overrides))
  # Checked and locked before simulating, until the folder is written.
  with claimed(args.out, kind="compare", inputs=[("--preset", args.preset)]):
    result = compare(args.scenario, preset=args.preset, overrides=overrides,
                     duration_s=args.duration_s, timestep_s=args.timestep_s,
                     integrator=args.integrator, adaptive=not args.no_adaptive,
                     profile=args.profile)
    return report_result(args, result.metrics(), lambda: _print_summary(result),
                   lambda: write_outputs(result, args.out, plot=not args.no_plots))


def _print_summary(result) -> None:
  m = result.metrics()
  from fesmj.scenarios.open_loop import get_scenario
  print(f"fesmj compare: {result.scenario} ({get_scenario(result.scenario).description}); "
        f"preset {result.preset}; {result.duration_s:g} s at {result.timestep_s:g} s, "
        f"{result.integrator}")
  print(f"  knee angle {m['angle_range_deg'][0]:.2f} to {m['angle_range_deg'][1]:.2f} deg; "
        f"peak F_c quadriceps {m['peak_force_n'][0]:.1f} N, "
        f"hamstrings {m['peak_force_n'][1]:.1f} N")
  print(f"  MuJoCo vs analytic (both {result.integrator}): max |dtheta| "
        f"{result.max_angle_diff_deg:.3e} deg, RMS {result.rms_angle_diff_deg:.3e} deg, "
        f"max rel dF {result.max_force_rel_diff:.3e}")
  if result.adaptive is not None:
    print(f"  analytic {result.integrator} vs adaptive DOP853 (rtol 1e-10): max |dtheta| "
          f"{result.adaptive_max_angle_diff_deg:.3e} deg, max rel dF "
          f"{result.adaptive_max_force_rel_diff:.3e}")
  walls = ", ".join(f"{k} {v:.2f} s" for k, v in m["wall_s"].items() if v is not None)
  print(f"  wall time: {walls}; MuJoCo warnings: {m['mujoco_warnings'] or 'none'}", flush=True)
