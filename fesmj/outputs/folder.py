"""The ``--out`` folder of ``fesmj run``, ``optimal``, ``compare``, ``validate``, ``identify``
and ``sweep``: one result, never two mixed, nothing written before destroyed.

A folder given to ``--out`` holds one result, of one verb's kind (:mod:`fesmj.outputs.kinds`): a
run's (``fesmj optimal`` writes a run's), a compare's, a validate report, an identify result or
a sweep. fesmj

- refuses ``--out ''`` (it would write into the current folder), a non-empty folder holding
  anything but the files of its kind (each a regular file, the JSON and CSV ones reading as fesmj
  wrote them, at least one of those present), so it never deletes a file it did not write, a
  folder holding another kind of fesmj result (a run's files and ``fesmj identify --out`` or
  ``fesmj compare --out``, also through a symbolic link: the folder's contents are checked,
  wherever it is), and the folder holding a file the command reads (its ``--preset``,
  ``--config`` or ``--reference``);
- locks the folder while a command uses it (``fcntl.flock`` on the folder itself, so no lock
  file is left behind; the lock ends with the process, also when it is killed) and refuses a
  second fesmj that asks for it meanwhile (a run, compare, sweep, or a render reading a run
  folder or writing into a folder: :func:`locked`), so two concurrent commands never mix their
  files. A fesmj that reruns itself in a child process (the OSMesa fallback of ``render``) hands
  the child its locks (:func:`lock_handover`);
- removes the folder again (and the parents it made) when it made it and the command fails
  leaving it empty: bad input leaves no empty folder behind, and a folder that existed before is
  never removed (:func:`remove_created_now` does it for a signal handler that ends the process);
- writes a new result's files under temporary names first, and only once every one is written,
  with SIGINT and SIGTERM held back, removes every file of the kind an earlier result left
  (``metrics.json`` first, so that a stale ``run.png``, ``video.mp4`` or ``failed.json`` never
  sits beside the new result) and renames the new files into place (:func:`write_result`): an
  earlier result is never removed before the new one is complete (a sweep replaces its own files
  as its first run finishes: :class:`fesmj.sweep.runs.RowWriter`);
- turns a failing write (disk full, a folder where the file goes) into one :class:`InputError`,
  after removing what it had written of this result (also on an interrupt).

Temporary names of interrupted writes (``.NAME.*.part``, ``.NAME.partial.mp4``, ``.NAME.probe``,
a sweep's ``.runs.csv.partial``) are fesmj's too: they are allowed in the folder and left alone
(a render or a sweep may be writing them), but for the ``.NAME.*.part`` of a result's files,
which only a fesmj killed while writing leaves: :func:`write_result` removes them under the
folder's lock.

May use: :mod:`fesmj.errors`, :mod:`fesmj.outputs.files`, :mod:`fesmj.outputs.kinds`.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Callable, Iterator, Sequence

from fesmj.errors import InputError
from fesmj.outputs.kinds import (KINDS, OUTPUT_NAMES, SWEEP_NAMES, check_contents, check_inputs,
                                 kind_of_files, refuse, result_in)

__all__ = ["OUTPUT_NAMES", "SWEEP_NAMES", "claimed", "locked", "lock_handover",
           "write_result", "result_in", "remove_created_now"]

#: The environment variable that hands a child fesmj the folder locks of its parent
#: (:func:`lock_handover`): the numbers of the inherited descriptors, comma-separated.
LOCK_HANDOVER_ENV = "FESMJ_INHERITED_FOLDER_LOCKS"

try:
  import fcntl
except ImportError:  # not POSIX: no folder lock
  fcntl = None

#: Folders this process holds: (st_dev, st_ino) -> [fd, depth]; nested claims reuse the lock.
_HELD: dict[tuple[int, int], list[int]] = {}


def _inherited(fd_key: tuple[int, int]) -> bool:
  """Whether the parent fesmj handed this process its lock of the folder ``fd_key`` (a
  descriptor named in :data:`LOCK_HANDOVER_ENV` that is open on that folder and holds its lock:
  ``flock`` on a descriptor that shares the lock holder's open file succeeds, on any other it
  fails while the lock is held)."""
  for item in os.environ.get(LOCK_HANDOVER_ENV, "").split(","):
    try:
      fd = int(item)
      stat = os.fstat(fd)
    except (ValueError, OSError):
      continue
    if (stat.st_dev, stat.st_ino) == fd_key:
      try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
      except OSError:
        return False
      return True
  return False


def _lock(out: Path, field: str = "--out") -> tuple[int, int] | None:
  if fcntl is None:
    return None
  try:
    fd = os.open(out, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
  except OSError as err:  # removed meanwhile, or not a folder
    raise InputError(field, str(out), f"a folder that can be opened ({err.strerror})") from None
  stat = os.fstat(fd)
  key = (stat.st_dev, stat.st_ino)
  if key in _HELD:
    os.close(fd)
    _HELD[key][1] += 1
    return key
  if not _inherited(key):
    try:
      fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
      os.close(fd)
      raise InputError(field, str(out), "a folder no other fesmj is using (another fesmj run, "
                       "compare, sweep or render holds it now: wait for it to finish, or choose "
                       "another folder)") from None
  _HELD[key] = [fd, 1]
  return key


def _unlock(key: tuple[int, int] | None) -> None:
  if key is None:
    return
  held = _HELD[key]
  held[1] -= 1
  if held[1] == 0:
    del _HELD[key]
    os.close(held[0])  # closing the descriptor releases the flock


def lock_handover() -> tuple[dict[str, str], tuple[int, ...]]:
  """(environment entries, descriptors) that hand the folder locks this process holds to a
  child fesmj it starts and waits for (``subprocess.call(..., env={**env, **entries},
  pass_fds=descriptors)``): the child then uses those folders instead of being refused by its
  own parent's lock."""
  fds = tuple(held[0] for held in _HELD.values())
  return ({LOCK_HANDOVER_ENV: ",".join(str(fd) for fd in fds)} if fds else {}), fds


def _remove_created(created: list[Path]) -> None:
  """Removes the folders this command created (outermost first in ``created``) that are still
  empty, innermost first; a folder that holds anything stays, and so do those above it."""
  for path in reversed(created):
    try:
      os.rmdir(path)
    except OSError:
      return


#: The folders each active claim of this process created (outermost first), so that a signal
#: handler that ends the process at once can remove them (:func:`remove_created_now`).
_CREATED_BY_CLAIMS: list[list[Path]] = []


def remove_created_now() -> None:
  """Removes the folders the active claims created that are still empty: for a signal handler
  that ends the command at once with ``os._exit`` (which skips the claims' own cleanup), while
  nothing of the result is written (:mod:`fesmj.outputs.interrupt`)."""
  for created in reversed(_CREATED_BY_CLAIMS):
    _remove_created(created)


@contextlib.contextmanager
def claimed(out_dir: str | os.PathLike, *, kind: str = "run",
            inputs: Sequence[tuple[str, object]] = ()) -> Iterator[Path]:
  """Creates, checks and locks the output folder for the ``with`` block (module docstring);
  ``kind`` is the result it is for: ``run`` (fesmj run or optimal), ``compare``,
  ``validate``, ``identify`` or ``sweep``; ``inputs`` the files the command reads, (option, path or None),
  none of which may lie in the folder.

  Raises :class:`InputError` for ``''``, a folder that cannot be created or written, one that is
  not a fesmj output folder of ``kind`` (another kind's result, files fesmj did not write), one
  holding an input file, or one another fesmj holds. Nested claims in one process share the
  lock. If the block fails and the folder, which this claim created, is still empty, it is
  removed (with the parents the claim created).
  """
  from fesmj.outputs.files import make_out_dir

  if kind not in KINDS:
    raise ValueError(f"kind must be one of {', '.join(KINDS)}, not {kind!r}")
  out, created = make_out_dir(out_dir)
  _CREATED_BY_CLAIMS.append(created)
  try:
    key = _lock(out)  # refused: another fesmj holds the folder, which is then not ours to remove
  except BaseException:
    _CREATED_BY_CLAIMS.remove(created)
    raise
  try:
    check_inputs(out, inputs)
    check_contents(out, kind)
    yield out
  except BaseException:
    _remove_created(created)  # while still locked: no other fesmj is using it
    raise
  finally:
    _CREATED_BY_CLAIMS.remove(created)
    _unlock(key)


@contextlib.contextmanager
def locked(folder: str | os.PathLike, *, field: str) -> Iterator[Path]:
  """Locks the existing ``folder`` for the ``with`` block, as :func:`claimed` does, without
  creating or checking it: ``fesmj render RUN_DIR`` holds its run folder so that no run replaces
  it while the video is made (a video of the old run beside the new run's files). Raises
  :class:`InputError` naming ``field`` while another fesmj holds it."""
  path = Path(folder)
  key = _lock(path, field)
  try:
    yield path
  finally:
    _unlock(key)


def _remove(path: Path) -> None:
  try:
    os.unlink(path)
  except FileNotFoundError:
    pass


def clear(out: Path) -> None:
  """Removes every file an earlier fesmj result left in ``out``, ``metrics.json`` first (so the
  folder never looks complete while it is cleared)."""
  _remove(out / "metrics.json")
  for name in sorted(OUTPUT_NAMES):
    _remove(out / name)


def _remove_stale_parts(out: Path) -> None:
  """Removes the ``.NAME.*.part`` files of result files a killed fesmj left in ``out`` (SIGKILL,
  a power cut), which this process holds locked: no other fesmj is writing them now."""
  for entry in out.iterdir():
    name = entry.name
    if name.endswith(".part") and any(name.startswith(f".{result}.") for result in OUTPUT_NAMES):
      _remove(entry)


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
  """SIGINT and SIGTERM held back (blocked, delivered when the block ends) while a complete
  result replaces the earlier one, so that no signal stops the swap half way."""
  import signal
  if not hasattr(signal, "pthread_sigmask"):
    yield
    return
  held = {signal.SIGINT, signal.SIGTERM}
  previous = signal.pthread_sigmask(signal.SIG_BLOCK, held)
  try:
    yield
  finally:
    signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _write_error(out: Path, name: str, err: OSError) -> InputError:
  reason = err.strerror or str(err) or type(err).__name__
  return refuse(out, f"a folder where fesmj can write {name} ({reason}); nothing of this "
                "result was left in it")


def write_result(out_dir: str | os.PathLike,
                 files: Sequence[tuple[str, Callable]]) -> list[Path]:
  """Writes one result: claims the folder, writes each (name, write(f)) under a temporary name
  beside its place, and only once every file is written, with SIGINT and SIGTERM held back,
  clears the earlier result and renames the new files into place in order (the last marks the
  result complete). Returns the paths.

  An earlier result is thus never removed before the new one is complete: an interrupt or a
  failing write (disk full, ...) while the files are written removes the temporary files and
  leaves the folder as it was. Raises :class:`InputError` if a write fails; a rename that fails
  (a folder put in the way meanwhile) removes what this result had put in place.
  """
  from fesmj.outputs.files import staged_write

  with claimed(out_dir, kind=kind_of_files([name for name, _ in files])) as out:
    _remove_stale_parts(out)  # (before this result stages its own)
    staged: list[tuple[str, str]] = []  # (temporary path, name), in order
    try:
      for name, write in files:
        staged.append((staged_write(out / name, write), name))
    except BaseException as err:  # a full disk, an interrupt: the earlier result stays
      for tmp, _ in staged:
        _remove(Path(tmp))
      if not isinstance(err, OSError):
        raise
      raise _write_error(out, name, err) from None
    written: list[Path] = []
    with _signals_held():
      try:
        clear(out)
        for tmp, name in staged:
          os.replace(tmp, out / name)
          written.append(out / name)
      except OSError as err:
        for path in written:
          _remove(path)
        for tmp, _ in staged:
          _remove(Path(tmp))
        raise _write_error(out, name, err) from None
    return written
