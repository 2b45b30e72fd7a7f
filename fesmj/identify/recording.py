"""A recording of a knee: what was delivered and what was measured, read and checked.

The file is a CSV. Its header lines ``# KEY=VALUE`` (before the column names) describe the
experiment; then the columns:

* ``time_s`` (s): strictly increasing sample times;
* ``current_q_ma``, ``current_h_ma`` (mA), ``pulse_width_us`` (us): the stimulation the
  stimulator *delivered*, held from each sample to the next (zero-order hold, the loop's own
  convention, :mod:`fesmj.loop.simulate`);
* what was measured: ``angle_deg`` (knee flexion, deg) of a free knee, or ``torque_nm`` (knee
  extension moment, N m, extension positive) of a knee held isometric by a dynamometer.

Header keys fesmj reads (:data:`READ_KEYS`): ``kind`` (``free`` or ``isometric``; default:
``isometric`` when the measured column is ``torque_nm``), ``initial_angle_deg`` (a free knee's
angle at rest at the first sample; default the first measured angle), ``knee_angle_deg`` (an
isometric knee's angle; default 90), ``angle_noise_sd_deg`` and ``torque_noise_sd_nm`` (the
measurement noise, which weighs the recording's residual and against which the fit checks that
the model explains the recording; when absent the fit estimates it from its own residual).
The notes ``fesmj record`` writes (:data:`NOTE_KEYS`: ``protocol``, ``backend``, ``seed``,
``command``, ``preset``, ``set.*``) and a user's ``note.*`` are kept as text (``preset`` also
chooses the knee a fit starts from, :func:`fesmj.identify.report.identify`); any other key
(a misspelt ``angle_noise_sd_dg``) is refused, as is a key given twice. A ``#`` line without
``=`` is a comment.

:func:`read_recording` refuses, in one :class:`~fesmj.errors.InputError` naming the file, the
column and the row: a missing or repeated column, both measured columns (a free knee measures
its angle, an isometric one its torque: which was meant is not ours to guess), a row with more
or fewer values than columns, a value that is not a plain decimal (``1_0`` is not read as 10,
:func:`fesmj.records.parse_decimal`) or not finite, time that does not increase, a stimulation
the stimulator could not deliver (:func:`fesmj.stimulator.check_command` against the run's
:class:`~fesmj.stimulator.StimulationParams`), a noise SD outside :data:`NOISE_SD_RANGE`, a
header key of the other kind of recording, a file over :data:`MAX_RECORDING_BYTES` or
:data:`MAX_RECORDING_ROWS` lines (refused before it is parsed). The angles are checked against
the knee's joint range where the knee is known (:func:`fesmj.identify.replay.check_recording`).
A UTF-8 byte-order mark (a spreadsheet's) is skipped.

:func:`recording_bytes` writes a header value's characters that are not printable (a line break
in a file name that ``fesmj record`` notes in ``command``) as Python escapes (``\\n``), so
that every header line stays one line and the file always reads back.

May use: :mod:`fesmj.errors`, :mod:`fesmj.records`, :mod:`fesmj.stimulator`,
:mod:`fesmj.outputs`, numpy.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from fesmj.errors import InputError

__all__ = ["Recording", "read_recording", "recording_bytes", "STIMULATION_COLUMNS",
           "MEASURED_COLUMNS", "KINDS", "READ_KEYS", "NOTE_KEYS", "NOISE_SD_RANGE",
           "MAX_RECORDING_ROWS", "MAX_RECORDING_BYTES"]

#: The delivered stimulation, held from each sample to the next.
STIMULATION_COLUMNS = ("current_q_ma", "current_h_ma", "pulse_width_us")
#: What a recording may have measured, with the unit of each.
MEASURED_COLUMNS = {"angle_deg": "deg", "torque_nm": "N m"}
#: The experiments a recording can be of: a free knee (the angle) or an isometric one (torque).
KINDS = ("free", "isometric")
#: The header keys the reader interprets, each with the kind of recording that uses it (None:
#: both kinds).
READ_KEYS = {"kind": None, "initial_angle_deg": "free", "knee_angle_deg": "isometric",
             "angle_noise_sd_deg": "free", "torque_noise_sd_nm": "isometric"}
#: The notes ``fesmj record`` writes (kept as text), besides its ``set.KEY`` lines; a user's
#: own notes go under ``note.``.
NOTE_KEYS = ("protocol", "backend", "seed", "command", "preset")
#: The noise SD a header may state, in the channel's unit (deg or N m) [choice]: from 1e-6 (far
#: below any goniometer's 0.1 deg or dynamometer's 0.1 N m, and small enough that a residual of
#: a million units divided by it stays a finite float when squared: 1e-300 overflowed scipy)
#: to 1e3 (an angle noise of several turns, a torque noise beyond any knee's moment: not a
#: measurement).
NOISE_SD_RANGE = (1e-6, 1e3)
#: Most lines (header, column names and samples) a recording may have [choice]: the same
#: bound as a reference CSV's (:data:`fesmj.scenarios.references.MAX_REFERENCE_ROWS`), a sample
#: every 0.2 ms of the longest run fesmj simulates (200 s); a recorded session at a
#: stimulator's 20-50 Hz or a goniometer's 1 kHz fits many times over. The reader holds the
#: file's text, its lines and their fields at once (about 400 bytes a row), so the bound keeps it
#: near 400 MB, where a 10-million-row file grew to several GB (issue 22, item 1).
MAX_RECORDING_ROWS = 1_000_000
#: Most bytes a recording file may have [choice]: its row bound at 200 bytes a row (a row of five
#: numbers written by ``fesmj record`` takes about 60), checked before the file is read.
MAX_RECORDING_BYTES = 200 * MAX_RECORDING_ROWS


@dataclasses.dataclass(frozen=True)
class Recording:
  """One recording (module docstring). Arrays have one value per sample, shape (N,).

  Attributes:
    name: the file's name (or a label), for messages and reports.
    time_s, current_q_ma, current_h_ma, pulse_width_us: the samples' times and stimulation.
    measured: column name -> (N,) measured values (``angle_deg`` and/or ``torque_nm``).
    kind: ``free`` or ``isometric``.
    initial_angle_deg: a free knee's angle at the first sample (at rest).
    knee_angle_deg: an isometric knee's fixed angle.
    noise_sd: column name -> the measurement noise's SD (in its unit) where the header gives it.
    header: every ``# KEY=VALUE`` of the file, as text.
    sha256: the file's digest (None for a recording made in memory).
  """

  name: str
  time_s: np.ndarray
  current_q_ma: np.ndarray
  current_h_ma: np.ndarray
  pulse_width_us: np.ndarray
  measured: Mapping[str, np.ndarray]
  kind: str = "free"
  initial_angle_deg: float = 90.0
  knee_angle_deg: float = 90.0
  noise_sd: Mapping[str, float] = dataclasses.field(default_factory=dict)
  header: Mapping[str, str] = dataclasses.field(default_factory=dict)
  sha256: str | None = None

  def __post_init__(self):
    for f in dataclasses.fields(self):
      value = getattr(self, f.name)
      if isinstance(value, np.ndarray):
        value.setflags(write=False)
    for value in self.measured.values():
      value.setflags(write=False)

  @property
  def duration_s(self) -> float:
    return float(self.time_s[-1] - self.time_s[0])

  @property
  def channels(self) -> tuple[str, ...]:
    """The measured columns the fit compares: the angle of a free knee, the torque of an
    isometric one."""
    return ("angle_deg",) if self.kind == "free" else ("torque_nm",)


def _number(text: str, field: str) -> float:
  """The finite plain decimal ``text`` (``1_0``, ``nan`` and ``infinity`` refused)."""
  from fesmj.records import parse_decimal
  return parse_decimal(text, field)


def read_recording(path: str | Path, stim: Any) -> Recording:
  """The recording in CSV file ``path`` (module docstring), checked against the stimulator
  ``stim`` (:class:`fesmj.stimulator.StimulationParams`: the largest current, pulse width, duty
  cycle and charge it can deliver). Raises InputError naming the file, column and row."""
  path = Path(path)
  try:
    size = path.stat().st_size  # before reading: a huge file is refused before it is held
    if size > MAX_RECORDING_BYTES:
      raise InputError(f"{path.name} size", f"{size:,} bytes",
                       f"at most {MAX_RECORDING_BYTES:,} bytes (200 a row of the "
                       f"{MAX_RECORDING_ROWS:,} rows a recording may have)")
    data = path.read_bytes()
  except OSError as err:
    raise InputError("recording", str(path), f"a readable CSV file ({err.strerror})") from None
  return parse_recording(data, path.name, stim, sha256=hashlib.sha256(data).hexdigest())


def parse_recording(data: bytes, name: str, stim: Any, *, sha256: str | None = None) -> Recording:
  """:func:`read_recording` of a file's bytes ``data``; ``name`` names it in errors."""
  from fesmj.stimulator import StimulationCommand, check_command
  lines_in_file = data.count(b"\n") + (not data.endswith(b"\n"))
  if lines_in_file > MAX_RECORDING_ROWS:  # counted in the bytes, before any line is made
    raise InputError(f"{name} rows", f"{lines_in_file:,} lines",
                     f"at most {MAX_RECORDING_ROWS:,} lines, header included (a sample every "
                     "0.2 ms of the longest run fesmj takes, 200 s)")
  try:
    text = data.decode("utf-8-sig")  # -sig: the byte-order mark a spreadsheet writes first
  except UnicodeDecodeError:
    raise InputError(name, "(binary data)", "a UTF-8 CSV file") from None
  lines = text.splitlines()
  header: dict[str, str] = {}
  body_start = 0
  for body_start, line in enumerate(lines):
    if not line.startswith("#"):
      break
    key, sep, value = line[1:].partition("=")
    key = key.strip()
    if not sep:
      continue  # a comment
    if not (key in READ_KEYS or key in NOTE_KEYS or key.startswith(("set.", "note."))):
      # A misspelt key (angle_noise_sd_dg) kept as a note would leave the fit unweighted.
      raise InputError(f"{name} line {body_start + 1} header key", key,
                       f"one of {', '.join(READ_KEYS)}, a note fesmj record writes "
                       f"({', '.join(NOTE_KEYS)}, set.KEY) or note.KEY; a comment is a # line "
                       "without =")
    if key in header:
      raise InputError(f"{name} line {body_start + 1} header key", key,
                       "each key once (which value was meant is not ours to guess)")
    header[key] = value.strip()
  else:
    body_start = len(lines)
  rows = list(csv.reader(io.StringIO("\n".join(lines[body_start:]))))
  if not rows:
    raise InputError(name, "(no columns)", "a CSV with a header row: time_s, "
                     f"{', '.join(STIMULATION_COLUMNS)} and angle_deg or torque_nm")
  columns = [c.strip() for c in rows[0]]
  repeated = sorted({c for c in columns if columns.count(c) > 1})
  if repeated:  # which of two angle_deg columns was measured is not ours to guess
    raise InputError(f"{name} columns", ",".join(columns),
                     f"each column once ({', '.join(repeated)} repeated)")
  for needed in ("time_s", *STIMULATION_COLUMNS):
    if needed not in columns:
      raise InputError(f"{name} columns", ",".join(columns), f"a column {needed!r} (needed: "
                       f"time_s, {', '.join(STIMULATION_COLUMNS)} and angle_deg or torque_nm)")
  measured_names = [c for c in MEASURED_COLUMNS if c in columns]
  if len(measured_names) != 1:  # both: the fit would compare one and silently drop the other
    raise InputError(f"{name} columns", ",".join(columns),
                     "one measured column: angle_deg (free knee) or torque_nm (isometric)"
                     + (", not both" if measured_names else ""))
  wanted = ("time_s", *STIMULATION_COLUMNS, *measured_names)
  index = {c: columns.index(c) for c in wanted}
  values = {c: np.empty(len(rows) - 1) for c in wanted}
  for r, row in enumerate(rows[1:]):
    line = body_start + r + 2  # the file's line number (1-based, after the column names)
    if len(row) != len(columns):  # a missing or extra field shifts the values: refuse the row
      raise InputError(f"{name} line {line}", ",".join(row), f"one value per column "
                       f"({len(columns)} columns, this row has {len(row)})")
    for c in wanted:
      values[c][r] = _number(row[index[c]].strip(), f"{name} line {line} {c}")
  t = values["time_s"]
  if len(t) < 2:
    raise InputError(f"{name} rows", len(t), "at least two samples")
  steps = np.diff(t)
  if not np.all(steps > 0):
    bad = int(np.argmax(~(steps > 0)))
    raise InputError(f"{name} line {body_start + bad + 3} time_s", float(t[bad + 1]),
                     f"a time after the previous sample's {t[bad]:g} s (time must increase)")
  for r in range(len(t)):
    command = StimulationCommand(float(values["current_q_ma"][r]),
                                 float(values["current_h_ma"][r]),
                                 float(values["pulse_width_us"][r]))
    try:
      check_command(command, stim, float(t[r]))
    except InputError as err:
      column = err.field.removeprefix("command.")
      raise InputError(f"{name} line {body_start + r + 2} {column}", err.value,
                       f"{err.allowed}: what the stimulator can deliver (stim.*)") from None
  kind = header.get("kind", "isometric" if "torque_nm" in measured_names else "free")
  if kind not in KINDS:
    raise InputError(f"{name} kind", kind, f"one of {', '.join(KINDS)}")
  channel = "angle_deg" if kind == "free" else "torque_nm"
  if channel not in measured_names:
    raise InputError(f"{name} columns", ",".join(columns), f"a {channel} column for a {kind} "
                     "knee")
  for key, used_by in READ_KEYS.items():
    if key in header and used_by not in (None, kind):  # it would be ignored: say so
      raise InputError(f"{name} {key}", header[key], f"a key of a {used_by} knee's recording "
                       f"(this one is {kind}: no such key)")
  noise = {}
  lo_sd, hi_sd = NOISE_SD_RANGE
  for column, key in (("angle_deg", "angle_noise_sd_deg"), ("torque_nm", "torque_noise_sd_nm")):
    if key in header:
      noise[column] = _number(header[key], f"{name} {key}")
      if not lo_sd <= noise[column] <= hi_sd:
        raise InputError(f"{name} {key}", noise[column], f"a noise SD in [{lo_sd:g}, "
                         f"{hi_sd:g}] ({MEASURED_COLUMNS[column]})")
  initial = (_number(header["initial_angle_deg"], f"{name} initial_angle_deg")
             if "initial_angle_deg" in header else
             float(values["angle_deg"][0]) if "angle_deg" in values else 90.0)
  knee = (_number(header["knee_angle_deg"], f"{name} knee_angle_deg")
          if "knee_angle_deg" in header else 90.0)
  return Recording(name=name, time_s=t, current_q_ma=values["current_q_ma"],
                   current_h_ma=values["current_h_ma"], pulse_width_us=values["pulse_width_us"],
                   measured={c: values[c] for c in measured_names}, kind=kind,
                   initial_angle_deg=initial, knee_angle_deg=knee, noise_sd=noise, header=header,
                   sha256=sha256)


def recording_bytes(recording: Recording) -> bytes:
  """The CSV of ``recording`` (header lines, then the columns, 12 significant digits), which
  :func:`read_recording` reads back: a header key it would refuse is an InputError here."""
  from fesmj.outputs.files import csv_bytes
  header = dict(recording.header)
  header.update(kind=recording.kind)
  if recording.kind == "free":
    header["initial_angle_deg"] = f"{recording.initial_angle_deg:.12g}"
  else:
    header["knee_angle_deg"] = f"{recording.knee_angle_deg:.12g}"
  for column, key in (("angle_deg", "angle_noise_sd_deg"), ("torque_nm", "torque_noise_sd_nm")):
    if column in recording.noise_sd:
      header[key] = f"{recording.noise_sd[column]:.12g}"
  for key in header:  # what the reader would refuse is not written (the file must re-read)
    if "=" in key or not (READ_KEYS.get(key, recording.kind) in (None, recording.kind)
                          and (key in READ_KEYS or key in NOTE_KEYS
                               or key.startswith(("set.", "note.")))):
      raise InputError(f"{recording.name} header key", key, f"a key read_recording takes "
                       f"for a {recording.kind} knee: {', '.join(READ_KEYS)}, "
                       f"{', '.join(NOTE_KEYS)}, set.KEY or note.KEY")
  lines = "".join(f"# {_one_line(k)}={_one_line(v)}\n" for k, v in header.items())
  columns = {"time_s": recording.time_s, "current_q_ma": recording.current_q_ma,
             "current_h_ma": recording.current_h_ma, "pulse_width_us": recording.pulse_width_us,
             **recording.measured}
  return lines.encode() + csv_bytes(columns)


def _one_line(text) -> str:
  """``text`` with each character that is not printable (a line break, a tab, U+2028) written
  as its Python escape, so that a header value stays on its line (str.splitlines, which the
  reader uses, also breaks at U+2028 and U+0085)."""
  return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))
