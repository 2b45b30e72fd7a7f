"""Writing results: atomic files, the one CSV and JSON encoders, records as plain JSON, and the
versions a result was produced with.

May use: :mod:`fesmj.errors`, :mod:`fesmj.records`, numpy.
"""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from fesmj.errors import InputError
from fesmj.records import plain  # re-exported: the one JSON form of a record

__all__ = ["plain", "atomic_write", "staged_write", "make_out_dir", "csv_bytes", "json_bytes",
           "versions"]


def staged_write(path: Path, write) -> str:
  """Writes ``write(f)`` into a temporary file beside ``path`` (``.NAME.*.part``, the usual
  mode) and returns its name, for the caller to rename into place; a failure removes it."""
  fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
  try:
    with os.fdopen(fd, "wb") as f:
      write(f)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual mode
  except BaseException:
    if os.path.exists(tmp):
      os.unlink(tmp)
    raise
  return tmp


def atomic_write(path: Path, write) -> None:
  """Writes through a temporary file in the same folder, then renames: never a half file."""
  tmp = staged_write(path, write)
  try:
    os.replace(tmp, path)
  except BaseException:
    if os.path.exists(tmp):
      os.unlink(tmp)
    raise


def make_out_dir(out_dir: str | os.PathLike) -> tuple[Path, list[Path]]:
  """Creates the output folder and proves it writable (a probe file), else InputError; returns
  it with the folders this call created (outermost first;
  each made by this call's own ``mkdir``, so a folder another process made meanwhile is not
  among them). A failure removes them again before it raises."""
  if os.fspath(out_dir) == "":
    raise InputError("--out", "", "a folder name (an empty one would mean the current folder)")
  out = Path(out_dir)
  missing = []
  for path in (out, *out.parents):
    if os.path.lexists(path):
      break
    missing.append(path)
  created: list[Path] = []
  try:
    for path in reversed(missing):
      try:
        os.mkdir(path)
        created.append(path)
      except FileExistsError:  # made meanwhile by another process: not ours
        pass
    out.mkdir(parents=True, exist_ok=True)  # what is still missing, and the usual errors
    with tempfile.TemporaryFile(dir=out):
      pass
  except OSError as err:
    for path in reversed(created):
      try:
        os.rmdir(path)
      except OSError:
        break
    raise InputError("--out", str(out_dir),
                     f"a folder that can be created and written ({err.strerror})") from None
  return out, created


def csv_bytes(columns: dict[str, np.ndarray], *, lineterminator: str = "\n") -> bytes:
  """A CSV of equal-length columns (header = the keys), every value with 12 significant
  digits. ``fesmj compare`` writes its CSV with ``\\r\\n`` (the csv module's default), ``fesmj
  run`` with ``\\n``; both are kept as they were published."""
  text = io.StringIO()
  writer = csv.writer(text, lineterminator=lineterminator)
  writer.writerow(columns)
  for row in zip(*columns.values()):
    writer.writerow([f"{v:.12g}" for v in row])
  return text.getvalue().encode()


def _json_default(value: Any) -> Any:
  if isinstance(value, np.generic):
    return value.item()
  raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def json_bytes(value: Any, *, strict: bool = True) -> bytes:
  """Indented JSON; ``strict`` refuses NaN and infinity (not JSON)."""
  return json.dumps(value, indent=2, allow_nan=not strict, default=_json_default).encode()


def versions() -> dict[str, str]:
  """The versions a result was produced with (recorded in every ``config.json``)."""
  import platform

  import mujoco
  import scipy

  from fesmj.version import __version__
  return dict(fesmj=__version__, mujoco=mujoco.__version__, numpy=np.__version__,
              scipy=scipy.__version__, python=platform.python_version())
