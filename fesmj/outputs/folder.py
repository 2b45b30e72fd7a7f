"""The ``--out`` folder of ``fesmj run``, ``compare`` and ``sweep``: one result, never two mixed.

A folder given to ``--out`` holds one result, of one kind: a run or compare result
(:data:`OUTPUT_NAMES`) or a sweep (:data:`SWEEP_NAMES`). fesmj

- refuses ``--out ''`` (it would write into the current folder), a non-empty folder holding
  anything but the files of its kind (each a regular file, the JSON and CSV ones reading as fesmj
  wrote them, at least one of those present), so it never deletes a file it did not write, and a
  folder holding the other kind of fesmj result (a run's files beside a sweep's, or the reverse);
- locks the folder while a command uses it (``fcntl.flock`` on the folder itself, so no lock
  file is left behind; the lock ends with the process, also when it is killed) and refuses a
  second fesmj that asks for it meanwhile (a run, compare, sweep, or a render reading a run
  folder: :func:`locked`), so two concurrent commands never mix their files. A fesmj that reruns
  itself in a child process (the OSMesa fallback of ``render``) hands the child its locks
  (:func:`lock_handover`);
- removes the folder again (and the parents it made) when it made it and the command fails
  leaving it empty: bad input leaves no empty folder behind, and a folder that existed before is
  never removed;
- before it writes a new run or compare result, removes every file of :data:`OUTPUT_NAMES` that
  an earlier result left (``metrics.json`` first), so that a stale ``run.png``, ``video.mp4`` or
  ``failed.json`` never sits beside the new result (a sweep replaces its own files as its first
  run finishes: :class:`fesmj.sweep.runs.RowWriter`);
- writes each file atomically (:func:`fesmj.outputs.files.atomic_write`), and turns a failing write
  (disk full, a folder where the file goes) into one :class:`InputError`, after removing what it
  had written of this result (also on an interrupt): the folder is then empty of results, never
  half written.

Temporary names of interrupted writes (``.NAME.*.part``, ``.NAME.partial.mp4``, ``.NAME.probe``,
a sweep's ``.runs.csv.partial``) are fesmj's too: they are allowed in the folder and left alone
(a render or a sweep may be writing them).

May use: :mod:`fesmj.errors`, :mod:`fesmj.outputs.files`.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
from pathlib import Path
from typing import Callable, Iterator, Sequence

from fesmj.errors import InputError

__all__ = ["OUTPUT_NAMES", "SWEEP_NAMES", "claimed", "locked", "lock_handover",
           "write_result"]

#: Files fesmj run (with fesmj render's defaults) and fesmj compare write into an output folder.
RUN_NAMES = ("timeseries.csv", "config.json", "run.png", "metrics.json", "failed.json",
             "timeseries.partial.csv", "video.mp4", "still.png")
COMPARE_NAMES = ("comparison.csv", "config.json", "comparison.png", "metrics.json")
#: ``fesmj validate --out``: the report and one figure per protocol
#: (:data:`fesmj.validation.protocols.PROTOCOLS`).
VALIDATE_NAMES = ("validation.json", "pendulum.png", "isometric_timing.png",
                  "force_frequency.png", "force_velocity.png", "fatigue.png", "emd.png")
#: ``fesmj identify --out``: the fitted preset file, the data against the fit, the report.
IDENTIFY_NAMES = ("preset.json", "fit.png", "report.json")
OUTPUT_NAMES = frozenset(RUN_NAMES + COMPARE_NAMES + VALIDATE_NAMES + IDENTIFY_NAMES)
#: Files fesmj sweep writes into its folder (:mod:`fesmj.sweep`).
SWEEP_NAMES = frozenset(("runs.csv", "summary.json", "sweep.png"))
#: The kinds of output folder, their files, and how a message names a folder of each.
_KINDS = {"run": (OUTPUT_NAMES, "a fesmj run or compare result", "run/compare output folder",
                  "config.json, metrics.json or time series"),
          "sweep": (SWEEP_NAMES, "a fesmj sweep", "sweep folder", "runs.csv or summary.json")}
_TEMPORARY = re.compile(r"^\..+(\.part|\.partial\.mp4|\.probe|\.csv\.partial)$")
_CSV_HEADERS = {"timeseries.csv": "time_s,angle_deg,angle_ref_deg,",
                "timeseries.partial.csv": "time_s,angle_deg,angle_ref_deg,",
                "comparison.csv": "time_s,angle_mujoco_deg,angle_analytic_deg,",
                "runs.csv": "run,seed,status,"}
#: Summary keys that every sweep's ``summary.json`` has (:func:`fesmj.sweep.runs.summarise`).
_SUMMARY_KEYS = ("scenario", "n", "uncertainty", "seed", "parameters", "finished")
#: The environment variable that hands a child fesmj the folder locks of its parent
#: (:func:`lock_handover`): the numbers of the inherited descriptors, comma-separated.
LOCK_HANDOVER_ENV = "FESMJ_INHERITED_FOLDER_LOCKS"

try:
  import fcntl
except ImportError:  # not POSIX: no folder lock
  fcntl = None

#: Folders this process holds: (st_dev, st_ino) -> [fd, depth]; nested claims reuse the lock.
_HELD: dict[tuple[int, int], list[int]] = {}


def _refuse(out: Path, allowed: str) -> InputError:
  return InputError("--out", str(out), allowed)


def _is_fesmj_file(path: Path) -> bool:
  """Whether a JSON or CSV file of an output name reads as fesmj wrote it."""
  try:
    if path.suffix == ".json":
      value = json.loads(path.read_text())
      if not isinstance(value, dict):
        return False
      if path.name == "metrics.json":
        return "scenario" in value
      if path.name == "summary.json":
        return all(key in value for key in _SUMMARY_KEYS)
      command = value.get("command")
      return isinstance(command, list) and command[:1] == ["fesmj"]
    with path.open() as f:
      return f.readline().startswith(_CSV_HEADERS[path.name])
  except (OSError, UnicodeDecodeError, ValueError):
    return False


def _shown(names: list[str]) -> str:
  return ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")


def _check_contents(out: Path, kind: str) -> None:
  """Refuses a folder that holds anything but a fesmj result of ``kind`` (``run``: run or
  compare; ``sweep``)."""
  names, _, folder_words, markers = _KINDS[kind]
  other = "sweep" if kind == "run" else "run"
  other_names, other_words = _KINDS[other][:2]
  identified = False
  others: list[str] = []
  theirs: list[str] = []
  theirs_identified = False
  for entry in sorted(out.iterdir()):
    name = entry.name
    if _TEMPORARY.match(name):
      continue
    regular = entry.is_file() and not entry.is_symlink()
    readable = entry.suffix in (".json", ".csv")
    if name in names:
      if not regular:
        raise _refuse(out, f"a folder where fesmj can write {name} (it holds a folder or link of "
                      "that name; fesmj deletes nothing it did not write)")
      if readable:
        if not _is_fesmj_file(entry):
          raise _refuse(out, f"an empty folder or a fesmj {folder_words} (its {name} was not "
                        "written by fesmj; fesmj deletes nothing it did not write)")
        identified = True
    elif name in other_names and regular and (not readable or _is_fesmj_file(entry)):
      theirs.append(name)
      theirs_identified = theirs_identified or readable
    else:
      others.append(name)
  if theirs_identified:
    raise _refuse(out, f"an empty folder or a fesmj {folder_words} (it holds {other_words}: "
                  f"{_shown(theirs)}; a folder holds one kind of result, so choose another "
                  "folder for this one)")
  others = sorted(others + theirs)
  if others:
    raise _refuse(out, f"an empty folder or a fesmj {folder_words} (it holds {_shown(others)}, "
                  "which fesmj did not write; fesmj deletes nothing it did not write)")
  named = sorted(e.name for e in out.iterdir() if e.name in names)
  if named and not identified:
    raise _refuse(out, f"an empty folder or a fesmj {folder_words} (it holds {', '.join(named)} "
                  f"but no {markers} written by fesmj; fesmj deletes nothing it did not write)")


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


@contextlib.contextmanager
def claimed(out_dir: str | os.PathLike, *, kind: str = "run") -> Iterator[Path]:
  """Creates, checks and locks the output folder for the ``with`` block (module docstring);
  ``kind`` is the result it is for: ``run`` (fesmj run or compare) or ``sweep``.

  Raises :class:`InputError` for ``''``, a folder that cannot be created or written, one that is
  not a fesmj output folder of ``kind``, or one another fesmj holds. Nested claims in one process
  share the lock. If the block fails and the folder, which this claim created, is still empty,
  it is removed (with the parents the claim created).
  """
  from fesmj.outputs.files import make_out_dir

  if kind not in _KINDS:
    raise ValueError(f"kind must be one of {', '.join(_KINDS)}, not {kind!r}")
  out, created = make_out_dir(out_dir)
  key = _lock(out)  # refused: another fesmj holds the folder, which is then not ours to remove
  try:
    _check_contents(out, kind)
    yield out
  except BaseException:
    _remove_created(created)  # while still locked: no other fesmj is using it
    raise
  finally:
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


def write_result(out_dir: str | os.PathLike,
                 files: Sequence[tuple[str, Callable]]) -> list[Path]:
  """Writes one result: claims the folder, clears the earlier result, then writes each
  (name, write(f)) atomically in order (the last marks the result complete). Returns the paths.

  Raises :class:`InputError` if a write fails (disk full, ...), after removing the files of this
  result it had written.
  """
  from fesmj.outputs.files import atomic_write

  with claimed(out_dir) as out:
    clear(out)
    written: list[Path] = []
    for name, write in files:
      try:
        atomic_write(out / name, write)
      except BaseException as err:  # a full disk, an interrupt: no half result stays
        for path in written:
          _remove(path)
        if not isinstance(err, OSError):
          raise
        reason = err.strerror or str(err) or type(err).__name__
        raise _refuse(out, f"a folder where fesmj can write {name} ({reason}); nothing of this "
                      "result was left in it") from None
      written.append(out / name)
    return written
