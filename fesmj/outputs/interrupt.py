"""SIGINT and SIGTERM while a command makes a result for ``--out`` (``fesmj run``, ``optimal``):
the command ends in one line and leaves the folder as it was, or holding the complete new result.

:func:`ended_cleanly` installs a handler of both signals for its ``with`` block and restores the
previous handlers after it. Two phases:

- while the command computes (nothing of the result written yet): the handler removes the
  folders the command's claim created and that are still empty
  (:func:`fesmj.outputs.folder.remove_created_now`), prints one line and ends the process at once
  with the shell's status 128 + the signal's number (130, 143). At once, not by an exception:
  the simulation runs inside MuJoCo's callbacks and compiled code, where an exception can be
  swallowed or printed as a traceback;
- after :meth:`Ending.writing` (the command writes its files, in Python): the handler raises
  :class:`Interrupted` (a KeyboardInterrupt), so that the writers remove what they staged
  (:func:`fesmj.outputs.folder.write_result` puts a complete result in place with both signals
  held back, so an earlier result is never lost half way); the block then ends the exception
  with one line, and :attr:`Ending.status` is the status to exit with.

May use: :mod:`fesmj.outputs.folder`.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from typing import Iterator

__all__ = ["Interrupted", "Ending", "ended_cleanly"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
  """SIGINT or SIGTERM (``signum``) arrived while the command wrote its result."""

  def __init__(self, signum: int):
    super().__init__(signum)
    self.signum = signum


class Ending:
  """The state of :func:`ended_cleanly`'s block: ``out`` the folder, ``status`` None until a
  signal ended the block (then 128 + its number)."""

  def __init__(self, out):
    self.out = out
    self.status: int | None = None
    self._writing = False

  def writing(self) -> None:
    """From here on a signal raises :class:`Interrupted` (the command writes files)."""
    self._writing = True

  def _handle(self, signum, frame) -> None:
    del frame
    if self._writing:
      raise Interrupted(signum)
    from fesmj.outputs.folder import remove_created_now
    remove_created_now()
    name = signal.Signals(signum).name
    os.write(2, f"fesmj: interrupted ({name}); nothing written, {self.out} is as it was\n"
             .encode())
    os._exit(128 + signum)


@contextlib.contextmanager
def ended_cleanly(out) -> Iterator[Ending]:
  """Handles SIGINT and SIGTERM for the block (module docstring) when ``out`` is a folder; with
  ``out`` None (nothing written), or outside the main thread, the signals keep their handlers. An :class:`Interrupted` that
  leaves the block is printed as one line and ends there (:attr:`Ending.status` says which)."""
  import threading
  ending = Ending(out)
  if out is None or threading.current_thread() is not threading.main_thread():
    yield ending  # (only the main thread may set a signal handler)
    return
  previous = {signum: signal.signal(signum, ending._handle) for signum in _SIGNALS}
  try:
    yield ending
  except Interrupted as err:
    name = signal.Signals(err.signum).name
    print(f"fesmj: interrupted ({name}); {out} holds no half result", file=sys.stderr,
          flush=True)
    ending.status = 128 + err.signum
  finally:
    for signum, handler in previous.items():
      signal.signal(signum, signal.SIG_DFL if handler is None else handler)
