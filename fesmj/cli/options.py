"""Option helpers shared by every verb: the one-line argument parser, number parsers that
name the option, the blocks of options several verbs share, and the printing of a result.

May use: every fesmj module and :mod:`controllers` (the command line is the top layer: it
resolves names), through their public names.
"""

from __future__ import annotations

import argparse
import json
import sys

__all__ = ["Parser", "command_of", "positive_float", "int_arg", "float_arg", "claimed",
           "report_result", "restore_interrupt_handler", "detach_stdout", "add_overrides",
           "add_length_options", "add_loop_options", "loop_overrides", "parse_override_args"]


class Parser(argparse.ArgumentParser):
  """An argument parser whose errors are one line, like fesmj's own."""

  def error(self, message: str):  # noqa: D401 - argparse API
    self.exit(2, f"fesmj: error: {message} (see: {self.prog} --help)\n")


def parse_override_args(items: list[str] | tuple[str, ...]) -> dict[str, str]:
  """Parses ``KEY=VALUE`` strings (the command line's ``--set``) into a dict."""
  from fesmj.errors import InputError
  result: dict[str, str] = {}
  for item in items:
    key, sep, value = item.partition("=")
    key, value = key.strip(), value.strip()
    if not sep or not key or not value:
      raise InputError("--set", item, "KEY=VALUE, e.g. body.mass_kg=3.2 or stim.pulse_width_us=250")
    result[key] = value
  return result


def command_of(args) -> list[str]:
  """The command line a verb was given, as a record of it writes it (``fesmj VERB ARG ...``):
  the arguments :func:`fesmj.cli.main` parsed (``args.argv``), not the interpreter's
  ``sys.argv``, which is another program's when fesmj runs inside one (a test, a notebook)."""
  return ["fesmj", *args.argv]


def positive_float(name: str):
  """A parser of a finite number > 0 written as a plain decimal (:func:`fesmj.records.
  parse_decimal`: "1_0" or "١" are refused, not read as 10 or 1)."""
  def parse(text: str) -> float:
    value = _decimal(name, text)
    if not value > 0:
      raise argparse.ArgumentTypeError(f"{name}={text!r} is not allowed: a finite number > 0")
    return value
  return parse


def int_arg(name: str, what: str):
  """A parser of a whole number in digits 0-9 (:func:`fesmj.records.parse_whole`); ``what``
  says what it counts, for the error."""
  def parse(text: str) -> int:
    from fesmj.errors import InputError
    from fesmj.records import parse_whole
    try:
      return parse_whole(text, name, what)
    except InputError as err:
      raise argparse.ArgumentTypeError(str(err)) from None
  return parse


def float_arg(name: str):
  """A parser of a finite number written as a plain decimal (:func:`fesmj.records.
  parse_decimal`)."""
  def parse(text: str) -> float:
    return _decimal(name, text)
  return parse


def _decimal(name: str, text: str) -> float:
  """``text`` read by :func:`fesmj.records.parse_decimal`, its error as argparse's."""
  from fesmj.errors import InputError
  from fesmj.records import parse_decimal
  try:
    return parse_decimal(text, name)
  except InputError as err:
    raise argparse.ArgumentTypeError(str(err)) from None


def claimed(out, *, kind: str = "run", inputs=()):
  """The ``--out`` folder claimed for the command (:mod:`fesmj.outputs.folder`), or nothing:
  ``kind`` the result it holds (run, compare, validate, identify), ``inputs`` the (option,
  path) files the command reads, which the folder may not hold."""
  import contextlib
  if out is None:
    return contextlib.nullcontext()
  from fesmj.outputs.folder import claimed
  return claimed(out, kind=kind, inputs=inputs)


def report_result(args, metrics: dict, print_summary, write) -> int:
  """Prints the metrics (JSON or summary) first, so that they survive a failed write, then
  writes the output folder if asked."""
  restore_interrupt_handler()
  try:
    if args.json:
      print(json.dumps(metrics), flush=True)
    else:
      print_summary()
  except BrokenPipeError:  # the reader stopped reading (| head): the folder is still written
    detach_stdout()
  if args.out is not None:
    written = write()
    if not args.json:
      try:
        print(f"  wrote {', '.join(str(p) for p in written)}", flush=True)
      except BrokenPipeError:
        detach_stdout()
  return 0


def detach_stdout() -> None:
  """Points stdout at /dev/null after its reader went away, so that nothing more (nor Python's
  flush at exit) raises BrokenPipeError (Python docs, "Note on SIGPIPE")."""
  import os
  devnull = os.open(os.devnull, os.O_WRONLY)
  os.dup2(devnull, sys.stdout.fileno())
  os.close(devnull)


def add_overrides(parser, help_text: str) -> None:
  """``--set KEY=VALUE`` (repeatable)."""
  parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                      help=help_text)


def add_length_options(parser, *, integrator_help: str = "MuJoCo integrator (default: the "
                       "MJCF's RK4)") -> None:
  """``--duration-s``, ``--timestep-s`` and ``--integrator``."""
  from fesmj.plant.model import INTEGRATORS
  parser.add_argument("--duration-s", type=positive_float("--duration-s"), default=None,
                      help="simulated time in s (default: the scenario's)")
  parser.add_argument("--timestep-s", type=positive_float("--timestep-s"), default=None,
                      help="physics step in s (default: the MJCF's 1e-4)")
  parser.add_argument("--integrator", choices=INTEGRATORS, default=None, help=integrator_help)


def restore_interrupt_handler() -> None:
  """From here on a Ctrl-C raises KeyboardInterrupt again, in place of the start-up handler that
  ``fesmj/__init__.py`` installs in the command (one line, exit 130 at once). The command keeps
  that handler while it only computes (imports, model compile, loading compiled code, the
  simulation: a KeyboardInterrupt inside numba's or MuJoCo's own calls can print a traceback or
  be swallowed) and restores Python's before it writes files, where the writers remove what they
  had written, and for sweep and render, which clean up on KeyboardInterrupt."""
  import signal

  import fesmj
  if signal.getsignal(signal.SIGINT) is fesmj.interrupted_while_starting:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def add_loop_options(parser, *, sensor: bool = True) -> None:
  """``--profile``, ``--stimulator`` and (closed loop) ``--sensor`` and ``--seed``: the loop
  between controller and knee (:mod:`fesmj.profiles`, :mod:`fesmj.stimulator.devices`,
  :mod:`fesmj.sensors`)."""
  from fesmj.profiles import PROFILES
  from fesmj.sensors import SensorKind
  from fesmj.stimulator import StimulatorDevice
  parser.add_argument("--profile", default=None,
                      help=f"loop profile: {', '.join(PROFILES)} (default: ideal, the paper's "
                           "loop; its settings come before --set; fesmj list --profiles)")
  parser.add_argument("--stimulator", default=None,
                      help=f"stimulator device: {', '.join(d.value for d in StimulatorDevice)} "
                           "(= --set stim.device=NAME; default ideal)")
  if sensor:
    parser.add_argument("--sensor", default=None,
                        help=f"angle sensor: {', '.join(k.value for k in SensorKind)} "
                             "(= --set sensor.kind=NAME; default ideal)")
    parser.add_argument("--seed", type=int_arg("--seed", "an integer >= 0"), default=0,
                        help="seed of the sensor noise (default 0)")


def loop_overrides(args, overrides: dict) -> dict:
  """``overrides`` with ``--stimulator`` / ``--sensor`` as their ``--set`` keys in front (an
  explicit ``--set`` of the same key wins)."""
  front = {}
  if getattr(args, "stimulator", None) is not None:
    front["stim.device"] = args.stimulator
  if getattr(args, "sensor", None) is not None:
    front["sensor.kind"] = args.sensor
  return {**front, **overrides}
