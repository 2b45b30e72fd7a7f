"""``fesmj optimal``: the physical limit of a loop, the optimal stimulation sequence replayed
open loop on the exact model (:mod:`fesmj.physical_limit`).

May use: every fesmj module and :mod:`controllers` (the command line is the top layer: it
resolves names), through their public names.
"""

from __future__ import annotations

import sys

from fesmj.cli.options import (add_length_options, add_loop_options, add_overrides, claimed,
                               command_of, int_arg, loop_overrides, report_result)
from fesmj.errors import InputError

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
  from fesmj.plant.params import PRESET_NAMES
  from fesmj.scenarios.closed_loop import DEFAULT_SCENARIO, SCENARIOS

  opt = sub.add_parser(
      "optimal", help="the physical limit: the optimal stimulation sequence (CasADi + IPOPT on "
                      "the twin), replayed open loop on the exact model",
      description="Finds the stimulation sequence (one value per pulse per muscle, on the "
                  "device's grid) that minimises the tracking error of a scenario on its loop, "
                  "by direct multiple shooting on the twin's equations (smoothed), and replays "
                  "it open loop on MuJoCo and the twin (CasADi with IPOPT).")
  opt.add_argument("scenario", nargs="?", default=None,
                   help=f"one of {', '.join(SCENARIOS)} (default {DEFAULT_SCENARIO}); omit with "
                        "--reference")
  opt.add_argument("--reference", default=None, metavar="FILE",
                   help="the limit of tracking the reference in FILE, a CSV with columns "
                        "time_s,angle_deg (knee flexion, deg), as fesmj run --reference")
  opt.add_argument("--backend", default="mujoco",
                   help="the replay reported and written: mujoco (default) or analytic")
  opt.add_argument("--preset", default=None,
                   help=f"plant preset: {', '.join(PRESET_NAMES)} (default paper, or the "
                        "profile's)")
  add_overrides(opt, "override a parameter: opt.* (the problem: opt.charge_weight, "
                     "opt.period_s, opt.step_s, ...), smooth.* (the smoothing widths), stim.*, "
                     "scenario.*, or a plant field (repeatable)")
  # No --sensor: the sequence is replayed open loop, no sensor is read (the option would be
  # ignored). --seed stays: it seeds the noise of a profile's sensor in the recorded columns.
  add_loop_options(opt, sensor=False)
  opt.add_argument("--seed", type=int_arg("--seed", "an integer >= 0"), default=0,
                   help="seed of the recorded sensor noise of a profile's sensor (default 0)")
  add_length_options(opt)
  opt.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
  opt.add_argument("--out", default=None, metavar="DIR",
                   help="write the replay's run folder (as fesmj run --out) into DIR")
  opt.add_argument("--no-plots", action="store_true", help="with --out: skip the PNG")


def run(args) -> int:
  from fesmj.config import RunConfig, SolverOptions
  from fesmj.cli.options import parse_override_args
  try:
    from fesmj.physical_limit import optimal_run, split_options
  except ImportError as err:
    if "casadi" not in str(err):
      raise
    raise InputError("fesmj optimal", "casadi missing",
                     "casadi installed, a dependency of fesmj: pip install 'casadi>=3.6'") from None
  from fesmj.outputs.run_files import write_run_outputs

  overrides = loop_overrides(args, parse_override_args(args.overrides))
  _refuse_what_optimal_ignores(args.scenario, overrides)
  overrides, options, smoothing = split_options(overrides)
  from fesmj.outputs.interrupt import ended_cleanly
  # SIGINT and SIGTERM: one line, and the folder as it was or holding the complete new run.
  inputs = [("--preset", args.preset), ("--reference", args.reference)]
  with ended_cleanly(args.out) as ending, claimed(args.out, inputs=inputs):
    config = RunConfig.parse(overrides, preset=args.preset, controller="hosm",
                             scenario=args.scenario, reference_csv=args.reference,
                             duration_s=args.duration_s,
                             solver=SolverOptions(backend=args.backend,
                                                  timestep_s=args.timestep_s,
                                                  integrator=args.integrator),
                             profile=args.profile, seed=args.seed)
    result = optimal_run(config, options, smoothing,
                         command=command_of(args))
    run = result.run
    ending.writing()  # a signal now stops the writers, which remove what they staged
    return _unless_unconverged(report_result(
        args, run.metrics, lambda: _print_summary(run.metrics),
        lambda: write_run_outputs(run, args.out, plot=not args.no_plots)), run.metrics)
  return ending.status


def _refuse_what_optimal_ignores(scenario: str | None, overrides: dict) -> None:
  """Refuses the settings fesmj optimal would accept and not use, and a scenario it has not,
  each in words of its own options (no controller, no sensor)."""
  from fesmj.scenarios.closed_loop import SCENARIOS
  if scenario is not None and scenario not in SCENARIOS:
    raise InputError("scenario", scenario, f"one of {', '.join(SCENARIOS)} (or --reference "
                     "FILE.csv)")
  for key, value in overrides.items():
    if key.startswith("ctrl."):
      raise InputError(key, value, "no ctrl.* setting with fesmj optimal: it runs no controller "
                       "(opt.* sets the problem, opt.period_s the ideal stimulator's control "
                       "period)")
    if key.startswith("sensor."):
      raise InputError(key, value, "no sensor.* setting with fesmj optimal: its sequence is "
                       "replayed open loop and reads no sensor")


def _print_summary(m) -> None:
  o = m["optimal"]
  print(f"fesmj optimal: {m['scenario']} on the {m['profile']} loop, preset {m['preset']}; "
        f"{o['commands']} commands per muscle")
  print(f"  replayed RMS error: {m['rms_error_deg']:.3f} deg on {m['backend']}, "
        f"{m['rms_error_other_backend_deg']:.3f} deg on {m['other_backend']}; the optimiser's "
        f"prediction {o['predicted_rms_error_deg']:.3f} deg")
  print(f"  IPOPT: {o['ipopt_status']} ({'converged' if o['converged'] else 'NOT converged'}) "
        f"after {o['ipopt_iterations']} iterations, "
        f"{o['solve_s']:.1f} s; KKT stationarity {o['kkt_stationarity']:.2e}, constraints "
        f"{o['kkt_constraint_violation']:.2e}")
  i, q = m["max_current_ma"], m["charge_mc"]
  print(f"  peak current: quadriceps {i['quadriceps']:.1f} mA, hamstrings {i['hamstrings']:.1f} "
        f"mA; charge: quadriceps {q['quadriceps']:.3f} mC, hamstrings {q['hamstrings']:.3f} mC",
        flush=True)


#: The exit status of an optimum IPOPT did not converge to (its outputs written as usual).
UNCONVERGED_STATUS = 5


def _unless_unconverged(status: int, m: dict) -> int:
  """``status``, or :data:`UNCONVERGED_STATUS` with one line on stderr when IPOPT stopped
  before a KKT point (an iteration limit, a restoration failure): its replayed error is then
  that of the last sequence it had, an upper bound on the loop's limit, not the limit
  (docs/optimal.md). The metrics say ``"converged": false`` and the status beside it."""
  o = m["optimal"]
  if status != 0 or o["converged"]:
    return status
  print(f"fesmj optimal: NOT CONVERGED: IPOPT stopped with {o['ipopt_status']} after "
        f"{o['ipopt_iterations']} iterations; the replayed {m['rms_error_deg']:.3f} deg RMS is "
        "not the limit, only an upper bound on it (outputs kept, \"converged\": false; exit "
        f"status {UNCONVERGED_STATUS})", file=sys.stderr, flush=True)
  return UNCONVERGED_STATUS
