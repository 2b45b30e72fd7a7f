"""The kinds of fesmj output folder, the files of each, and how fesmj tells its own files: what
:mod:`fesmj.outputs.folder` checks before a command writes into a folder.

A folder holds one kind of result, one verb's: a run's (``fesmj run`` or ``optimal``), a
compare's, a validate report, an identify result or a sweep. A file of a kind's name is
fesmj's when it is a regular file and, for the JSON and CSV ones, reads as fesmj wrote it (a
``command`` beginning with ``fesmj``, the time series' header, ...). Temporary names of
interrupted writes (``.NAME.*.part``, ...) are fesmj's too.

May use: :mod:`fesmj.errors`.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Sequence

from fesmj.errors import InputError

__all__ = ["RUN_NAMES", "COMPARE_NAMES", "VALIDATE_NAMES", "IDENTIFY_NAMES", "OUTPUT_NAMES",
           "SWEEP_NAMES", "KINDS", "refuse", "check_contents", "check_inputs", "result_in",
           "kind_of_files"]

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
#: The kinds of output folder, their files, and how a message names a folder of each. Each verb
#: has its own (``fesmj optimal`` writes a run's folder, which ``fesmj render`` reads as one):
#: no verb deletes the files of another's result.
KINDS = {"run": (frozenset(RUN_NAMES), "a fesmj run result", "run output folder",
                 "config.json, metrics.json, failed.json or time series"),
         "compare": (frozenset(COMPARE_NAMES), "a fesmj compare result", "compare output folder",
                     "config.json, metrics.json or comparison.csv"),
         "validate": (frozenset(VALIDATE_NAMES), "a fesmj validate report",
                      "validate output folder", "validation.json"),
         "identify": (frozenset(IDENTIFY_NAMES), "a fesmj identify result",
                      "identify output folder", "report.json or preset.json"),
         "sweep": (SWEEP_NAMES, "a fesmj sweep", "sweep folder", "runs.csv or summary.json")}
#: Names of both a run's and a compare's files: whose a ``config.json`` is, its command says.
_SHARED = frozenset(RUN_NAMES) & frozenset(COMPARE_NAMES)
_TEMPORARY = re.compile(r"^\..+(\.part|\.partial\.mp4|\.probe|\.csv\.partial)$")
_CSV_HEADERS = {"timeseries.csv": "time_s,angle_deg,angle_ref_deg,",
                "timeseries.partial.csv": "time_s,angle_deg,angle_ref_deg,",
                "comparison.csv": "time_s,angle_mujoco_deg,angle_analytic_deg,",
                "runs.csv": "run,seed,status,"}
#: Summary keys that every sweep's ``summary.json`` has (:func:`fesmj.sweep.runs.summarise`).
_SUMMARY_KEYS = ("scenario", "n", "uncertainty", "seed", "parameters", "finished")


def refuse(out: Path, allowed: str) -> InputError:
  """The one-line error of an ``--out`` folder fesmj will not write into."""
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


def _kind_of_name(name: str) -> str | None:
  """The kind of output folder whose files include ``name`` (the first, for a shared name)."""
  for kind, (names, *_) in KINDS.items():
    if name in names:
      return kind
  return None


def _owner(entry: Path, kind: str | None) -> str | None:
  """The kind of result whose file ``entry`` is: its name's, and for a name of both a run's and
  a compare's files, ``config.json`` by the verb of its command, any other (``metrics.json``)
  the asking ``kind``'s if that is one of the two."""
  name = entry.name
  if name not in _SHARED:
    return _kind_of_name(name)
  if name == "config.json":
    try:
      command = json.loads(entry.read_text()).get("command")
      return "compare" if command[1] == "compare" else "run"
    except (OSError, UnicodeDecodeError, ValueError, AttributeError, TypeError, IndexError):
      pass
  return kind if kind in ("run", "compare") else "run"


def check_contents(out: Path, kind: str) -> None:
  """Refuses a folder that holds anything but a fesmj result of ``kind`` (``run``, ``compare``,
  ``validate``, ``identify``, ``sweep``): another kind's files, or files fesmj did not write."""
  names, _, folder_words, markers = KINDS[kind]
  identified = False
  others: list[str] = []
  theirs: dict[str, list[str]] = {}  # another kind -> its files found here
  theirs_identified: list[str] = []  # the other kinds with a file that reads as fesmj's
  for entry in sorted(out.iterdir()):
    name = entry.name
    if _TEMPORARY.match(name):
      continue
    regular = entry.is_file() and not entry.is_symlink()
    readable = entry.suffix in (".json", ".csv")
    owner = _owner(entry, kind) if regular else _kind_of_name(name)
    if owner == kind or (name in names and not regular):
      if not regular:
        raise refuse(out, f"a folder where fesmj can write {name} (it holds a folder or link of "
                     "that name; fesmj deletes nothing it did not write)")
      if readable:
        if not _is_fesmj_file(entry):
          raise refuse(out, f"an empty folder or a fesmj {folder_words} (its {name} was not "
                       "written by fesmj; fesmj deletes nothing it did not write)")
        identified = True
    elif owner is not None and regular and (not readable or _is_fesmj_file(entry)):
      theirs.setdefault(owner, []).append(name)
      if readable and owner not in theirs_identified:
        theirs_identified.append(owner)
    else:
      others.append(name)
  if theirs_identified:
    other = theirs_identified[0]
    raise refuse(out, f"an empty folder or a fesmj {folder_words} (it holds "
                 f"{KINDS[other][1]}: {_shown(theirs[other])}; a folder holds one kind of "
                 "result, so choose another folder for this one)")
  others = sorted(others + [name for found in theirs.values() for name in found])
  if others:
    raise refuse(out, f"an empty folder or a fesmj {folder_words} (it holds {_shown(others)}, "
                 "which fesmj did not write; fesmj deletes nothing it did not write)")
  named = sorted(e.name for e in out.iterdir() if e.name in names)
  if named and not identified:
    raise refuse(out, f"an empty folder or a fesmj {folder_words} (it holds {', '.join(named)} "
                 f"but no {markers} written by fesmj; fesmj deletes nothing it did not write)")


def result_in(folder: str | os.PathLike) -> tuple[str, list[str]] | None:
  """(what, files) of the fesmj result ``folder`` holds (``what`` as a message names it, e.g.
  ``a fesmj run result``), or None: a folder holding no file of a fesmj result that
  reads as fesmj wrote it (or no folder). ``fesmj render --out`` and ``fesmj record`` use it to
  write nothing into another command's result."""
  found: dict[str, list[str]] = {}
  identified: list[str] = []
  try:
    entries = sorted(Path(folder).iterdir())
  except OSError:
    return None
  for entry in entries:
    if not entry.is_file():
      continue
    owner = _owner(entry, None)
    if owner is None:
      continue
    found.setdefault(owner, []).append(entry.name)
    if entry.suffix in (".json", ".csv") and _is_fesmj_file(entry) and owner not in identified:
      identified.append(owner)
  if not identified:
    return None
  return KINDS[identified[0]][1], found[identified[0]]


def check_inputs(out: Path, inputs: Sequence[tuple[str, object]]) -> None:
  """Refuses ``out`` if a file the command reads (``inputs``: (option, path or None), e.g.
  ``("--preset", "runs/x/preset.json")``) lies in it: writing the result would replace or remove
  the file the command was started from. Links are resolved on both sides."""
  try:
    out_stat = os.stat(out)
  except OSError:
    return
  for option, value in inputs:
    if value is None or not os.path.isfile(os.fspath(value)):
      continue  # a preset name, or nothing: no file of the folder
    parent = Path(os.path.realpath(os.fspath(value))).parent
    try:
      parent_stat = os.stat(parent)
    except OSError:
      continue
    if (parent_stat.st_dev, parent_stat.st_ino) == (out_stat.st_dev, out_stat.st_ino):
      raise refuse(out, f"a folder apart from {option} {value}, which this command reads "
                   "(writing its result there would replace or remove that file)")


def kind_of_files(names: Sequence[str]) -> str:
  """The kind of result whose files ``names`` all are (``run`` when no one kind's are)."""
  kinds = [kind for kind, (files, *_) in KINDS.items() if set(names) <= files]
  return kinds[0] if len(kinds) == 1 else "run"
