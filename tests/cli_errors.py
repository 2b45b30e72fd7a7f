"""The one check of a refused command line that the bad-input tests share: it exits with the
expected status, prints exactly one line on stderr, no traceback and no warning, and a refused
input (status 2) says so as ``fesmj: error: ...``.

Test modules import it by name (pytest puts this folder on ``sys.path``, as for
``sweep_runs.py``).
"""

from fesmj.cli import main


def one_error_line(capsys, argv, status=2):
  """Runs the command line ``argv``; returns (its single stderr line, its stdout). Output
  captured before the call is dropped first, so only this command's is judged."""
  capsys.readouterr()
  got = main(argv)
  captured = capsys.readouterr()
  lines = captured.err.strip().splitlines()
  assert got == status and len(lines) == 1, (got, captured.err)
  assert "Traceback" not in captured.err and "Warning" not in captured.err, captured.err
  assert status != 2 or lines[0].startswith("fesmj: error:"), captured.err
  return lines[0], captured.out
