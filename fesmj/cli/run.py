"""``fesmj run``: a controller tracks a reference on the knee (closed loop).

May use: every fesmj module and :mod:`controllers` (the command line is the top layer: it
resolves names), through their public names.
"""

from __future__ import annotations

import sys

from fesmj.cli.options import (add_length_options, add_loop_options, add_overrides, claimed,
                               command_of, loop_overrides, report_result,
                               restore_interrupt_handler)
from fesmj.cli.render import frame_progress, gl_fallback, gl_fallback_possible_or_raise
from fesmj.errors import FesmjError, GLUnavailable, InputError, SimulationError

__all__ = ["add_parser", "run"]

def add_parser(sub) -> None:
  import controllers
  from fesmj.plant.params import PRESET_NAMES
  from fesmj.scenarios.closed_loop import DEFAULT_SCENARIO, SCENARIOS

  run = sub.add_parser(
      "run", help="closed-loop run: a controller tracks a reference (the paper's experiments)",
      description="Runs a controller on the knee (MuJoCo, or the analytic twin) tracking a "
                  "scenario's reference or a CSV file's, and prints its metrics.")
  run.add_argument("scenario", nargs="?", default=None,
                   help=f"one of {', '.join(SCENARIOS)} (default {DEFAULT_SCENARIO}); omit with "
                        "--reference")
  run.add_argument("--reference", default=None, metavar="FILE",
                   help="track the reference in FILE, a CSV with columns time_s,angle_deg "
                        "(knee flexion, deg)")
  run.add_argument("--controller", default=None,
                   help=f"one of {', '.join(controllers.CONTROLLERS)}, an installed "
                        "controller, or your own class as package.module:Class "
                        f"(default {controllers.DEFAULT_CONTROLLER}; under --profile clinical "
                        "the profile's: implicit_smc, nmpc on the gait)")
  run.add_argument("--backend", default="mujoco", help="mujoco (default) or analytic")
  run.add_argument("--preset", default=None,
                   help=f"plant preset: {', '.join(PRESET_NAMES)} (default paper, or the "
                        "profile's)")
  add_overrides(run, "override a parameter: ctrl.* (controller, e.g. ctrl.xi_q=0.3, "
                     "ctrl.period_s=1e-3), stim.*, sensor.*, scenario.* (e.g. "
                     "scenario.time_scale=4), a plant field, or model.FIELD (a plant field of "
                     "the controller's model only, e.g. model.quadriceps.max_force_n=300; "
                     "default the plant's) (repeatable; fesmj list shows all)")
  add_loop_options(run)
  add_length_options(run)
  run.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
  run.add_argument("--out", default=None, metavar="DIR",
                   help="write timeseries.csv, config.json, run.png and metrics.json into DIR")
  run.add_argument("--no-plots", action="store_true", help="with --out: skip the PNG")
  run.add_argument("--config", default=None, metavar="CONFIG.json",
                   help="rerun the run a config.json (of fesmj run --out) describes, bit for bit; "
                        "takes no other option that defines the run")
  run.add_argument("--video", action="store_true",
                   help="with --out: also render DIR/video.mp4 (defaults of fesmj render)")


def run(args) -> int:
  from fesmj.cli.options import parse_override_args

  overrides = loop_overrides(args, parse_override_args(args.overrides))
  if args.video and args.out is None:
    raise InputError("--video", True, "together with --out DIR (the video goes to DIR/video.mp4)")
  from fesmj.outputs.interrupt import ended_cleanly
  # The files the run starts from, which its folder may not hold (writing it would replace them).
  inputs = [("--preset", args.preset), ("--config", args.config), ("--reference", args.reference)]
  # SIGINT and SIGTERM: one line, and the folder as it was or holding the complete new run.
  with ended_cleanly(args.out) as ending:
    # Checked and locked before simulating, until the folder is written.
    with claimed(args.out, inputs=inputs):
      return _run_into(args, overrides, ending)
  return ending.status


def _run_into(args, overrides, ending) -> int:
  from fesmj.outputs.run_files import write_failure, write_run_outputs
  from fesmj.tracking import run_tracking

  gl_ok = True
  if args.video:
    from fesmj.render import check_gl
    try:
      check_gl()  # before simulating; an EGL failure falls back to OSMesa after the run
    except GLUnavailable:
      gl_ok = False
      gl_fallback_possible_or_raise()
  try:
    if args.config is not None:
      from fesmj.tracking import run_config_tracking
      run = run_config_tracking(_read_config(args), progress=not args.json)
    else:
      import controllers
      from fesmj.profiles import profile_controller
      name = args.controller or profile_controller(args.profile, controllers.DEFAULT_CONTROLLER,
                                                   args.scenario)
      run = run_tracking(args.scenario, controller=name, backend=args.backend,
                         preset=args.preset, overrides=overrides, duration_s=args.duration_s,
                         reference_csv=args.reference, timestep_s=args.timestep_s,
                         integrator=args.integrator, progress=not args.json,
                         profile=args.profile, seed=args.seed)
  except SimulationError as err:
    if args.out is not None:
      ending.writing()
      restore_interrupt_handler()
      try:
        written = write_failure(err, args.out, command_of(args))
        print(f"fesmj: kept the partial run in {', '.join(str(p) for p in written)}",
              file=sys.stderr)
      except FesmjError as write_err:  # e.g. a full disk: say so, and still report the failure
        print(f"fesmj: error: {write_err}", file=sys.stderr)
    raise
  ending.writing()  # a signal now stops the writers, which remove what they staged
  status = report_result(args, run.metrics, lambda: _print_run_summary(run),
                   lambda: write_run_outputs(run, args.out, plot=not args.no_plots))
  warning = budget_warning(run.metrics)
  if warning:
    print(f"fesmj: warning: {warning}", file=sys.stderr)
  if args.video:
    from pathlib import Path
    video = Path(args.out) / "video.mp4"
    if gl_ok:
      from fesmj.render import RunSeries, VideoOptions, render_video
      report = render_video(RunSeries.from_tracking_run(run), video, VideoOptions(),
                            progress=None if args.json else frame_progress())
      if not args.json:
        print(f"  wrote {report.path} ({report.frames} frames, {report.wall_s:.1f} s wall)")
    else:
      status = gl_fallback(["render", str(args.out), "--out", str(video)]) or 0
  return status


def _print_run_summary(run) -> None:
  m = run.metrics

  def fmt(values, unit):
    return ", ".join("never" if v is None else f"{v:.2f}" for v in values) + f" {unit}"

  print(f"fesmj run: {m['scenario']} ({run.scenario.description}); controller "
        f"{m['controller']} on {m['backend']}, preset {m['preset']}; {m['duration_s']:g} s")
  print(f"  error: RMS {m['rms_error_deg']:.3f} deg, max {m['max_abs_error_deg']:.3f} deg"
        + (f" (from t = {m['evaluation_start_s']:g} s)" if m["evaluation_start_s"] else ""))
  if m["settle_time_s"]:
    print(f"  settle time per step (|e| within 2 deg): {fmt(m['settle_time_s'], 's')}")
    print(f"  hold RMS error (last 1.5 s of each hold): {fmt(m['hold_rms_error_deg'], 'deg')}")
  i, q = m["max_current_ma"], m["charge_mc"]
  print(f"  peak current: quadriceps {i['quadriceps']:.1f} mA, hamstrings {i['hamstrings']:.1f} "
        f"mA; charge: quadriceps {q['quadriceps']:.3f} mC, hamstrings {q['hamstrings']:.3f} mC")
  if m["computation_median_s"] is not None:
    print(f"  computation per sample (measured, not simulated): median "
          f"{m['computation_median_s'] * 1e3:.3f} ms, 99th percentile "
          f"{m['computation_p99_s'] * 1e3:.3f} ms, max {m['computation_max_s'] * 1e3:.3f} ms; "
          f"budget {m['computation_budget_s'] * 1e3:.3f} ms (simulated); the whole call, "
          f"preparation included: max {m['computation_whole_max_s'] * 1e3:.3f} ms")
  else:
    print(f"  computation budget {m['computation_budget_s'] * 1e3:.3f} ms (simulated; the "
          f"compiled loop ran the law, so its time per sample was not measured)")
  print(f"  wall time {m['wall_s']:.2f} s; MuJoCo warnings: {m['mujoco_warnings'] or 'none'}",
        flush=True)


def budget_warning(metrics) -> str | None:
  """The line that says how many samples took longer than the budget the loop simulated, or
  None: none did, none was measured, or the budget is 0, the idealised loop a law of a few
  operations declares (a command acting at its own measurement: every sample takes longer,
  and ``over_budget_samples`` says so, but no device claim was made to warn about)."""
  over = metrics.get("over_budget_samples")
  if not over or not metrics["computation_budget_s"] > 0.0:
    return None
  return (f"{over} of {metrics['computation_samples']} samples took longer than the "
          f"controller's computation budget of {metrics['computation_budget_s'] * 1e3:.3f} ms "
          f"(max {metrics['computation_max_s'] * 1e3:.3f} ms): the simulation assumed the "
          f"budget (ctrl.budget_s); a device would have had the command later")


#: The options that define a run, which ``--config`` replaces (name, default).
_RUN_OPTIONS = (("scenario", None), ("reference", None), ("overrides", []), ("duration_s", None),
                ("timestep_s", None), ("integrator", None), ("preset", None),
                ("backend", "mujoco"), ("profile", None), ("stimulator", None),
                ("sensor", None), ("seed", 0))


def _read_config(args):
  """The run record of ``--config FILE`` (:func:`read_config_json`)."""
  given = [name for name, default in _RUN_OPTIONS if getattr(args, name) != default]
  if args.controller is not None:
    given.append("controller")
  if given:
    raise InputError("--config", args.config, f"alone: it defines the whole run (also given: "
                     f"{', '.join('--' + g.replace('_', '-') for g in given)})")
  return read_config_json(args.config)


def read_config_json(path: str):
  """The run record of a ``config.json`` that ``fesmj run --out`` wrote (``fesmj run --config
  PATH``). Refused, in one line naming what: a file that is not one; a config.json of another
  command (``fesmj optimal``'s replay of an optimised sequence, ``fesmj compare``'s): the
  record would run its closed-loop controller instead, so the line says what to run; one that
  a newer fesmj wrote (it may record what this version does not rerun as it ran); and any key
  missing or wrong (:meth:`fesmj.config.RunConfig.from_json`)."""
  import json
  import shlex

  from fesmj.config import RunConfig
  from fesmj.version import check_written_by
  try:
    with open(path, encoding="utf-8") as f:
      data = json.load(f)
  except (OSError, ValueError) as err:
    raise InputError("--config", path, f"a config.json written by fesmj run --out ({err})") \
        from None
  if not isinstance(data, dict) or not isinstance(data.get("run"), dict):
    raise InputError("--config", path, "a config.json with a 'run' entry, as fesmj run --out "
                     "writes")
  command = data.get("command")
  if "sequence" in data or not (isinstance(command, list) and command[:2] == ["fesmj", "run"]):
    rerun = (shlex.join(command) if isinstance(command, list)
             and all(isinstance(c, str) for c in command) else "the command that wrote it")
    what = ("fesmj optimal's open-loop replay of an optimised sequence, which --config would "
            "not replay (it would run the record's closed-loop controller)"
            if "sequence" in data or data.get("controller") == "optimal"
            else f"{' '.join(rerun.split()[:2])}'s, not fesmj run's")
    raise InputError("--config", path, f"the config.json of a fesmj run: this one is {what}; "
                     f"rerun it with: {rerun}")
  check_written_by(data.get("versions"), f"{path} versions.fesmj", "config.json")
  return RunConfig.from_json(data["run"])
