"""``fesmj identify``: fit the knee and muscles to recordings, with confidence intervals and an
identifiability report (:mod:`fesmj.identify`).

May use: every fesmj module and :mod:`controllers` (the command line is the top layer: it
resolves names), through their public names.
"""

from __future__ import annotations

import json
import sys

from fesmj.cli.options import (add_overrides, claimed, command_of, positive_float, report_result,
                               restore_interrupt_handler)
from fesmj.errors import InputError

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
  from fesmj.plant.params import PRESET_NAMES
  ident = sub.add_parser(
      "identify", help="fit plant and muscle parameters to recordings (CSV), with 95 %% intervals",
      description="Replays each recording's delivered stimulation on the knee, fits the --fit "
                  "parameters by bounded least squares, and prints each estimate with its 95 %% "
                  "interval, the correlations, the residual and the parameters the recordings "
                  "cannot identify (docs/identification.md).")
  ident.add_argument("recordings", nargs="+", metavar="RECORDING.csv",
                     help="time_s, current_q_ma, current_h_ma, pulse_width_us and angle_deg "
                          "(free knee) or torque_nm (isometric); fesmj record makes them")
  ident.add_argument("--fit", required=True, metavar="KEY[,KEY...]",
                     help="the parameters to fit: numeric --set keys of the plant or stim.* "
                          "(e.g. quadriceps.max_force_n,stim.contraction_rate_per_s)")
  ident.add_argument("--preset", default=None,
                     help=f"starting plant: {', '.join(PRESET_NAMES)} or a preset FILE "
                          "(.json, .toml; default paper)")
  add_overrides(ident, "a starting or fixed setting (plant or stim.*; repeatable)")
  ident.add_argument("--bound", dest="bounds", action="append", default=[], metavar="KEY=LO,HI",
                     help="search range of a fitted KEY (default: its documented range)")
  ident.add_argument("--backend", default="mujoco",
                     help="replay a free knee on mujoco (default, the compiled muscle callback) "
                          "or analytic (the twin)")
  ident.add_argument("--timestep-s", type=positive_float("--timestep-s"), default=None,
                     help="physics step in s (default: the MJCF's 1e-4); must divide the "
                          "recordings' sample period")
  ident.add_argument("--json", action="store_true", help="print the result as one JSON object")
  ident.add_argument("--out", default=None, metavar="DIR",
                     help="write preset.json (for --preset FILE), fit.png and report.json")


def _bounds(items: list[str]) -> dict[str, tuple[float, float]]:
  from fesmj.cli.options import parse_override_args
  from fesmj.records import parse_decimal
  out = {}
  for key, text in parse_override_args(items).items():
    lo, _, hi = text.partition(",")
    try:  # plain decimals (fesmj.records.parse_decimal): "1_000" is not read as 1000
      out[key] = (parse_decimal(lo, f"--bound {key}"), parse_decimal(hi, f"--bound {key}"))
    except InputError:
      raise InputError(f"--bound {key}", text, "LO,HI: two finite numbers written as plain "
                       "decimals (0.5, 1e-3)") from None  # without a comma, HI is ""
  return out


def run(args) -> int:
  from fesmj.cli.options import parse_override_args
  from fesmj.identify.report import check_settings, identify
  keys = [k.strip() for k in args.fit.split(",") if k.strip()]
  overrides = parse_override_args(args.overrides)
  check_settings(overrides)
  bounds = _bounds(args.bounds)
  for key in bounds:
    if key not in keys:
      raise InputError("--bound", key, f"a key of --fit ({', '.join(keys)})")
  if args.out is None:  # nothing to clean up: an interrupt ends the command at once
    ident = identify(args.recordings, keys, preset=args.preset, overrides=overrides,
                     backend=args.backend, timestep_s=args.timestep_s, bounds=bounds)
    return report_result(args, ident.as_json(), lambda: _summary(ident), lambda: None)
  stop = _SignalStop()  # before the claim: no signal can end the command between the two
  try:
    with claimed(args.out, kind="identify",
                 inputs=[("--preset", args.preset)] + [("RECORDING.csv", path)
                                                      for path in args.recordings]):
      try:
        ident = identify(args.recordings, keys, preset=args.preset, overrides=overrides,
                         backend=args.backend, timestep_s=args.timestep_s, bounds=bounds,
                         progress=lambda _: stop.check())
        stop.check()
      finally:
        stop.restore()  # the writers clean up after a KeyboardInterrupt of their own
      return report_result(args, ident.as_json(), lambda: _summary(ident),
                           lambda: _write(args.out, ident, command_of(args)))
  except _Stopped as err:
    import signal
    name = signal.Signals(err.signum).name
    print(f"fesmj: interrupted ({name}); nothing written, {args.out} is as it was",
          file=sys.stderr, flush=True)
    return 128 + err.signum  # the shell's convention: 130, 143
  finally:
    stop.restore()


class _Stopped(Exception):
  """The fit was stopped by signal ``signum`` (SIGINT or SIGTERM)."""

  def __init__(self, signum: int):
    super().__init__(signum)
    self.signum = signum


class _SignalStop:
  """While a fit writes to ``--out``: SIGINT and SIGTERM are noted, and :meth:`check` (called
  before each simulation) raises :class:`_Stopped`, so that the claimed folder's cleanup runs
  for both alike. A flag, not an exception raised in the handler: the simulation runs inside
  MuJoCo's callbacks and compiled code, where an exception can be swallowed or printed
  (:func:`fesmj.cli.options.restore_interrupt_handler`); the fit stops at the next simulation."""

  def __init__(self):
    import signal
    self.caught: list[int] = []
    self.previous = {}
    for signum in (signal.SIGINT, signal.SIGTERM):
      self.previous[signum] = signal.signal(signum, lambda n, _frame: self.caught.append(n))

  def check(self) -> None:
    if self.caught:
      raise _Stopped(self.caught[0])

  def restore(self) -> None:
    import signal
    for signum, handler in self.previous.items():
      signal.signal(signum, signal.SIG_DFL if handler is None else handler)
    self.previous = {}


def _summary(ident) -> None:
  fit = ident.fit
  print(f"fesmj identify: {len(ident.recordings)} recording(s), {len(fit.estimates)} "
        f"parameter(s), {fit.evaluations} simulations on {ident.backend}, from preset "
        f"{ident.preset or 'paper'}")
  for e in fit.estimates:
    ci = "[{:.6g}, {:.6g}]".format(*e.ci95) if e.ci95 is not None else "[-inf, inf]"
    flags = ("" if e.identifiable else "  NOT IDENTIFIABLE") + ("  AT BOUND" if e.at_bound
                                                                else "")
    print(f"  {e.key} = {e.value:.6g} {e.unit}, 95 % {ci}{flags}")
  for name, channels in fit.residual_rms.items():
    print(f"  residual RMS {name}: " + ", ".join(f"{c} {v:.4g}" for c, v in channels.items()))
  for w in fit.warnings:
    print(f"  warning: {w}")


def _write(out, ident, command):
  from fesmj.identify.report import figure_png, preset_content
  from fesmj.outputs.files import versions
  from fesmj.outputs.folder import write_result
  restore_interrupt_handler()
  preset = json.dumps(preset_content(ident, command), indent=2).encode()
  report = dict(command=command, **ident.as_json(), versions=versions())
  png = figure_png(ident)
  # The preset last: a folder with preset.json holds a finished result.
  return write_result(out, [("report.json", lambda f: f.write(json.dumps(report, indent=2)
                                                              .encode())),
                            ("fit.png", lambda f: f.write(png)),
                            ("preset.json", lambda f: f.write(preset))])
