"""One run of a sweep and its record: :func:`run_one` (sample k to a row), the columns of
``runs.csv`` and its writer (rows appended as runs finish), the failed row of a run that raised,
the summary (``summary.json``) and :func:`read_runs`.

May use: :mod:`fesmj.metrics`, :mod:`fesmj.sweep.config`, :mod:`fesmj.tracking` (run_tracking,
the closed-loop run of one sample), numpy.
"""

from __future__ import annotations

import csv
import io
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from fesmj.metrics import BAR_HOLD_RMS_DEG, BAR_SETTLE_S
from fesmj.sweep.config import PARAMETERS, SweepConfig, nominal_values, sample_parameters

__all__ = ["run_one", "COLUMNS", "RowWriter", "error_text", "failed_row", "checked_row",
           "summarise", "read_runs"]


def run_one(cfg: SweepConfig, index: int) -> dict[str, Any]:
  """Runs sample ``index``; returns its row (parameters, metrics, status). Never raises for a
  failure of the run itself: the row says ``failed`` with the error."""
  start = time.perf_counter()
  row: dict[str, Any] = {"run": index, "seed": cfg.seed, "status": "ok", "error": ""}
  try:
    nominal = nominal_values(cfg)
    values, disturbance, note = sample_parameters(cfg, index, nominal)
    row.update(values)
    row["disturbance_nm"] = disturbance["torque_nm"]
    row["note"] = note
    from fesmj.tracking import run_config_tracking
    m = run_config_tracking(cfg.run_config(values),
                            disturbance=disturbance if cfg.disturbance_nm > 0 else None).metrics
    settle = m["settle_time_s"]
    worst_settle = (math.inf if any(t is None for t in settle) else max(settle)) if settle \
        else math.nan
    worst_hold = max(m["hold_rms_error_deg"]) if m["hold_rms_error_deg"] else math.nan
    row.update(rms_error_deg=m["rms_error_deg"], max_abs_error_deg=m["max_abs_error_deg"],
               worst_settle_s=worst_settle, worst_hold_rms_deg=worst_hold,
               meets_bar=bool(settle) and worst_settle <= BAR_SETTLE_S
               and worst_hold <= BAR_HOLD_RMS_DEG,
               peak_current_q_ma=m["max_current_ma"]["quadriceps"],
               peak_current_h_ma=m["max_current_ma"]["hamstrings"],
               charge_q_mc=m["charge_mc"]["quadriceps"], charge_h_mc=m["charge_mc"]["hamstrings"])
  except Exception as err:  # a failed run is a result, not the end of the sweep
    row.update(status="failed", error=error_text(err))
  row["wall_s"] = time.perf_counter() - start
  return row


COLUMNS = (("run", "seed", "status") + PARAMETERS
           + ("disturbance_nm", "rms_error_deg", "max_abs_error_deg", "worst_settle_s",
              "worst_hold_rms_deg", "meets_bar", "peak_current_q_ma", "peak_current_h_ma",
              "charge_q_mc", "charge_h_mc", "wall_s", "note", "error"))


class RowWriter:
  """Writes runs.csv one row per finished run, flushed, so an interrupt keeps them.

  The rows go to ``.runs.csv.partial``, which replaces ``runs.csv`` when the first row is in it;
  a previous sweep's ``summary.json`` and ``sweep.png`` are removed just before, so the folder
  never pairs new runs with an old summary, and never loses an old result for nothing.
  """

  def __init__(self, out: Path):
    self.path = out / "runs.csv"
    self._partial = out / ".runs.csv.partial"
    self._file = self._partial.open("w", newline="")
    self._file.write(_csv_line(dict(zip(COLUMNS, COLUMNS))))
    self._file.flush()
    self.rows = 0

  def write(self, row: dict[str, Any]) -> None:
    # One write call: an interrupt (a Python-level signal handler) cannot split the row.
    self._file.write(_csv_line({k: _cell(row.get(k, "")) for k in COLUMNS}))
    self._file.flush()
    if self.rows == 0:
      for stale in ("summary.json", "sweep.png"):
        (self.path.parent / stale).unlink(missing_ok=True)
      os.replace(self._partial, self.path)  # the open file now is runs.csv
    self.rows += 1

  def close(self) -> None:
    self._file.close()
    if self.rows == 0:
      self._partial.unlink(missing_ok=True)


def _csv_line(row: dict[str, Any]) -> str:
  buffer = io.StringIO()
  csv.DictWriter(buffer, fieldnames=COLUMNS, extrasaction="ignore").writerow(row)
  return buffer.getvalue()


def _cell(value: Any) -> Any:
  if isinstance(value, float):
    return f"{value:.10g}"
  return value


def error_text(err: BaseException) -> str:
  return f"{type(err).__name__}: {' '.join(str(err).split())}"[:300]


def failed_row(cfg: SweepConfig, index: int, err: BaseException | str) -> dict[str, Any]:
  """The row of run ``index`` whose run function raised ``err`` (or a description) instead of
  returning its row."""
  return {"run": index, "seed": cfg.seed, "status": "failed",
          "error": err if isinstance(err, str) else error_text(err)}


def checked_row(cfg: SweepConfig, index: int, row: Any) -> dict[str, Any]:
  """``row`` if it is run ``index``'s row, else a failed row saying what the run function
  returned instead."""
  if isinstance(row, dict) and row.get("run") == index:
    return row
  what = f"run {row.get('run')!r}'s row" if isinstance(row, dict) else type(row).__name__
  return failed_row(cfg, index, f"the run function returned {what} instead of run {index}'s row")


def _distribution(values: list[float]) -> dict[str, Any]:
  finite = np.array([v for v in values if isinstance(v, float) and math.isfinite(v)])
  if not finite.size:
    return {"n": 0}
  return {"n": int(finite.size), "mean": float(finite.mean()), "median": float(np.median(finite)),
          "p5": float(np.percentile(finite, 5)), "p95": float(np.percentile(finite, 95)),
          "min": float(finite.min()), "max": float(finite.max())}


def summarise(cfg: SweepConfig, rows: list[dict[str, Any]], *, workers: int,
              scheduler: str | None, wall_s: float, interrupted: bool,
              interrupted_by: str | None = None) -> dict[str, Any]:
  """The sweep's summary (``summary.json``). ``interrupted``: runs were cancelled, by the signal
  ``interrupted_by`` (``SIGINT``, ``SIGTERM``)."""
  ok = [r for r in rows if r.get("status") == "ok"]
  meets = [r for r in ok if r.get("meets_bar")]
  return {
      "scenario": cfg.scenario, "controller": cfg.controller, "backend": cfg.backend,
      "preset": cfg.preset, "n": cfg.n, "uncertainty": cfg.uncertainty, "seed": cfg.seed,
      "oracle": cfg.oracle,
      "disturbance_nm": cfg.disturbance_nm, "parameters": list(PARAMETERS),
      "finished": len(rows), "ok": len(ok), "failed": len(rows) - len(ok),
      "interrupted": interrupted, "interrupted_by": interrupted_by,
      "fraction_meeting_bar": len(meets) / len(rows) if rows else None,
      "bar": {"settle_s": BAR_SETTLE_S, "hold_rms_deg": BAR_HOLD_RMS_DEG},
      "rms_error_deg": _distribution([r.get("rms_error_deg") for r in ok]),
      "worst_settle_s": _distribution([r.get("worst_settle_s") for r in ok]),
      "never_settled": sum(1 for r in ok if r.get("worst_settle_s") == math.inf),
      "workers": workers, "scheduler": scheduler, "wall_s": wall_s,
  }


def read_runs(path: str | os.PathLike) -> list[dict[str, str]]:
  """The rows of a ``runs.csv`` (strings), sorted by run."""
  with open(path, newline="") as f:
    return sorted(csv.DictReader(f), key=lambda r: int(r["run"]))
