"""The ``fesmj`` command line: a thin shell over the library.

    fesmj compare [SCENARIO] [--json] [--out DIR] [--preset NAME] [--set KEY=VALUE ...]
    fesmj run [SCENARIO | --reference FILE] [--controller NAME] [--backend mujoco|analytic]
              [--json] [--out DIR] [--no-plots] [--preset NAME] [--set KEY=VALUE ...]
    fesmj optimal [SCENARIO] [--profile NAME] [--json] [--out DIR] [--set opt.KEY=VALUE ...]
    fesmj render RUN_DIR | SCENARIO [--out FILE.mp4] [--fps F] [--width W] [--height H]
                 [--speed X] [--panel-width P]
    fesmj sweep SCENARIO --n N --uncertainty FRACTION --out DIR [--workers K]
                [--scheduler ADDRESS] [--seed S] [--controller NAME] [--disturbance-nm A]
    fesmj bench [--json] [--steps N] [--rounds R] [--no-scenario]
    fesmj list
    fesmj record PROTOCOL FILE.csv [--preset NAME|FILE] [--set KEY=VALUE ...] [--seed S]
    fesmj identify RECORDING.csv [...] --fit KEY[,KEY...] [--preset NAME|FILE] [--json]
                   [--out DIR]

Errors in the input print one line, ``fesmj: error: ...``, and exit with status 2 (so does an
output file that cannot be written: a full disk, a folder in the way); a diverging simulation
prints where it diverged and exits with status 3; no usable offscreen OpenGL exits with status 4
(the message says what to install); an interrupt prints one line and exits with 130, also during
the imports. When stdout's reader goes away (``| head``) fesmj stops printing without a
traceback and still writes its ``--out`` folder; a command whose only output was the printing
(``fesmj list``) then exits with 141, as a shell reports a command ended by a closed pipe.

One module per verb (:mod:`fesmj.cli.run`, ``optimal``, ``compare``, ``render``, ``sweep``,
``bench``, ``listing``, ``validate``, ``record``, ``identify``), each with ``add_parser(sub)`` and
``run(args) -> status``; shared option helpers in :mod:`fesmj.cli.options`. The command line
calls only public names of the library.

May use: every fesmj module and :mod:`controllers` (the command line is the top layer: it
resolves names), through their public names.
"""

from __future__ import annotations

import argparse
import errno
import sys
from typing import Sequence

from fesmj.cli import (bench, compare, identify, listing, optimal, record, render, run, sweep,
                       validate)
from fesmj.cli.options import Parser, detach_stdout, restore_interrupt_handler
from fesmj.errors import FesmjError, GLUnavailable, InputError, SimulationError

__all__ = ["main"]

#: The verbs, in the order ``fesmj --help`` lists them.
VERBS = {"compare": compare, "run": run, "optimal": optimal, "render": render, "bench": bench,
         "sweep": sweep, "list": listing, "validate": validate, "record": record,
         "identify": identify}


def _build_parser() -> argparse.ArgumentParser:
  parser = Parser(prog="fesmj", description="FES-driven knee in MuJoCo, with an analytic twin.")
  sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
  for verb in VERBS.values():
    verb.add_parser(sub)
  return parser


def main(argv: Sequence[str] | None = None) -> int:
  """Entry point; returns the exit status (0 ok, 2 bad input, 3 simulation failed, 4 cannot
  render, 5 fesmj optimal's IPOPT did not converge (outputs kept), 130 interrupted, 141 stdout
  closed by its reader before the output was printed)."""
  try:
    parser = _build_parser()  # imports MuJoCo and the controllers: an interrupt may land here
    try:
      args = parser.parse_args(argv)
    except SystemExit as stop:
      return int(stop.code or 0)
    if args.command in ("sweep", "render"):  # they clean up on KeyboardInterrupt
      restore_interrupt_handler()
    status = _dispatch(args, argv)
    sys.stdout.flush()  # a full disk behind stdout shows here, not at the interpreter's exit
    return status
  except (KeyboardInterrupt, ImportError) as err:
    if not _by_interrupt(err):
      raise
    print("fesmj: interrupted", file=sys.stderr)
    return 130
  except BrokenPipeError:  # stdout's reader went away (| head) while fesmj was printing
    detach_stdout()
    return 141  # 128 + SIGPIPE, what a shell reports for a command ended by a closed pipe
  except OSError as err:
    # Printing to a stdout that cannot take it (a full disk: fesmj run --json > /dev/full).
    # Errors of fesmj's own files are InputErrors already, named by their file.
    if err.filename is not None or err.errno not in _STDOUT_ERRORS:
      raise
    detach_stdout()
    print(f"fesmj: error: cannot write to standard output ({err.strerror})", file=sys.stderr)
    return 2


#: errno values of a write to stdout that failed for lack of room or a device error.
_STDOUT_ERRORS = frozenset({errno.ENOSPC, errno.EIO, errno.EDQUOT, errno.EFBIG})


def _by_interrupt(err: BaseException | None) -> bool:
  """Whether ``err`` is, or was caused by, a Ctrl-C (an extension module's init turns one into
  ``ImportError: initialization failed``)."""
  while err is not None:
    if isinstance(err, KeyboardInterrupt):
      return True
    err = err.__cause__ or err.__context__
  return False


def _dispatch(args, argv: Sequence[str] | None) -> int:
  try:
    # What each verb's records note as its command (fesmj.cli.options.command_of).
    args.argv = list(argv if argv is not None else sys.argv[1:])
    return VERBS[args.command].run(args)
  except InputError as err:
    print(f"fesmj: error: {err}", file=sys.stderr)
    return 2
  except SimulationError as err:
    print(f"fesmj: simulation failed: {err}", file=sys.stderr)
    return 3
  except GLUnavailable as err:
    print(f"fesmj: cannot render: {err}", file=sys.stderr)
    return 4
  except FesmjError as err:
    print(f"fesmj: error: {err}", file=sys.stderr)
    return 2
