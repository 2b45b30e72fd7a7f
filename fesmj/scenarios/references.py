"""Reference trajectories of knee flexion for the closed-loop scenarios.

A reference is called with a time (s) and returns (Theta_d in rad, dTheta_d/dt in rad/s), knee
flexion as in MODEL.md section 1 (0 = extension, 90 deg = rest). Three kinds:

- :class:`StepReference`: piecewise-constant holds (the paper's steps, section IV; velocity 0 as
  the paper assumes for the step case, eq. 5).
- :class:`GaitReference`: the knee flexion of Winter's walking subject (Table A.1 markers),
  fitted by a periodic low-pass Fourier series, repeated over strides, entered smoothly from rest.
- :class:`TabulatedReference`: any trajectory given as samples (a CSV file with columns
  ``time_s,angle_deg``), interpolated by a cubic spline that must stay in the joint range.

May use: :mod:`fesmj.errors`, :mod:`fesmj.exact`, :mod:`fesmj.records`, numpy, scipy.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import math
from importlib import resources
from pathlib import Path
from typing import Protocol, Sequence

import numpy as np

from fesmj.errors import InputError
from fesmj.exact import fourier_basis, fsum_dot, householder_least_squares
from fesmj.records import parse_decimal

__all__ = ["Reference", "StepReference", "GaitReference", "TabulatedReference",
           "winter_knee_flexion", "GaitFit", "fit_gait", "load_reference_csv",
           "MAX_REFERENCE_ROWS", "smoothstep5"]

#: Most rows (blank ones included) a reference CSV may have after its header [choice]: a sample
#: every 0.2 ms over the longest run fesmj takes (200 s, fesmj.loop.results.MAX_PHYSICS_STEPS at
#: the default 1e-4 s step), finer than any reference needs; the reader holds about 300 bytes a
#: row, so it stays near 300 MB, where a 10-million-row file took 5.5 GB.
MAX_REFERENCE_ROWS = 1_000_000


class Reference(Protocol):
  """t (s) -> (desired flexion rad, desired flexion rate rad/s)."""

  def __call__(self, time_s: float) -> tuple[float, float]:
    ...


@dataclasses.dataclass(frozen=True)
class StepReference:
  """Holds at ``base_deg`` except during each (t_start, t_end, angle_deg) of ``holds``.

  The paper's experiment [paper section IV; MODEL.md section 7]: 130 deg for 1 s < t < 4 s,
  50 deg for 6 s < t < 9 s, 90 deg otherwise. The velocity reference is 0.
  """

  holds: tuple[tuple[float, float, float], ...] = ((1.0, 4.0, 130.0), (6.0, 9.0, 50.0))
  base_deg: float = 90.0

  def angle_deg(self, time_s: float) -> float:
    for t0, t1, angle in self.holds:
      if t0 < time_s < t1:
        return angle
    return self.base_deg

  def __call__(self, time_s: float) -> tuple[float, float]:
    return math.radians(self.angle_deg(time_s)), 0.0

  def step_times_s(self, duration_s: float) -> list[float]:
    """Times (s) at which the reference jumps, within (0, duration_s)."""
    times = sorted({t for t0, t1, _ in self.holds for t in (t0, t1) if 0.0 < t < duration_s})
    return [t for t in times
            if self.angle_deg(t - 1e-9) != self.angle_deg(t + 1e-9)]


# -- Winter's gait -----------------------------------------------------------------------------

def winter_knee_flexion() -> tuple[np.ndarray, np.ndarray]:
  """(time s, knee flexion deg) of Winter's Table A.1 (shipped in ``fesmj/data``).

  Flexion is the angle between the thigh (hip -> knee markers) and the leg (knee -> ankle
  markers) in the sagittal plane, positive when the knee bends [MODEL.md section 7]. The raw
  markers are 2-D coordinates in cm, about 70 frames per second.
  """
  text = resources.files("fesmj").joinpath("data/winter_table_a1.txt").read_text()
  a = np.loadtxt(text.splitlines()[2:])
  time_s = a[:, 1]
  hip, knee, ankle = a[:, 4:6], a[:, 6:8], a[:, 10:12]
  thigh, leg = knee - hip, ankle - knee
  cross = thigh[:, 0] * leg[:, 1] - thigh[:, 1] * leg[:, 0]
  # The subject walks in +x: a bent knee turns the leg clockwise from the thigh (cross < 0).
  flexion = -np.degrees(np.arctan2(cross, np.sum(thigh * leg, axis=1)))
  return time_s, flexion


@dataclasses.dataclass(frozen=True)
class GaitFit:
  """A periodic fit theta(t) = a0 + sum_k a_k cos(2 pi k t/P) + b_k sin(2 pi k t/P) (deg).

  Attributes:
    period_s: stride period P (s), fitted.
    cos_deg, sin_deg: (K+1,) coefficients (deg); index 0 of sin is unused.
    rms_residual_deg: RMS of raw minus fit over all frames (marker noise and what the low-pass
      removes).
    cutoff_hz: the highest harmonic kept is below this frequency.
  """

  period_s: float
  cos_deg: np.ndarray
  sin_deg: np.ndarray
  rms_residual_deg: float
  cutoff_hz: float

  # Evaluated in plain Python (math.cos, math.sin, math.fsum: correctly rounded sums), not with
  # numpy's dot (BLAS) or vector cos (a SIMD kernel chosen by the CPU): the same bits on every
  # computer (tests/test_scenarios_reproduce.py).
  def angle_deg(self, time_s: float) -> float:
    w = 2.0 * math.pi / self.period_s
    return math.fsum([c * math.cos(k * w * time_s) for k, c in enumerate(self.cos_deg.tolist())]
                     + [s * math.sin(k * w * time_s) for k, s in enumerate(self.sin_deg.tolist())])

  def rate_deg_s(self, time_s: float) -> float:
    w = 2.0 * math.pi / self.period_s
    return math.fsum([k * w * s * math.cos(k * w * time_s)
                      for k, s in enumerate(self.sin_deg.tolist())]
                     + [-(k * w * c) * math.sin(k * w * time_s)
                        for k, c in enumerate(self.cos_deg.tolist())])


def _fourier_basis(t: np.ndarray, period_s: float, harmonics: int) -> np.ndarray:
  w = 2.0 * math.pi / period_s
  k = np.arange(harmonics + 1)
  return np.hstack([np.cos(np.outer(t, k * w)), np.sin(np.outer(t, k[1:] * w))])


@functools.lru_cache(maxsize=8)
def fit_gait(cutoff_hz: float = 6.0) -> GaitFit:
  """Fits Winter's knee flexion with a periodic Fourier series, all frames, period fitted.

  Low-pass [choice]: harmonics of the stride frequency below ``cutoff_hz`` (6 Hz, the cut-off
  Winter recommends for gait kinematics, *Biomechanics and Motor Control of Human Movement*,
  ch. 2). A truncated Fourier series is an exactly periodic, smooth low-pass with analytic
  derivatives, so strides repeat without a seam. The period is the least-squares best over all
  106 frames (about 1.5 strides), searched around the 70 frames of one stride.

  The search ranks candidate periods by numpy's least squares; of those within a relative
  1e-12 of the best (round-off, which moves with the BLAS kernel), the shortest is taken, and
  the coefficients at that period are solved without BLAS (:func:`fesmj.exact.householder_least_squares`):
  the fit, and so every gait reference, is the same to the last bit on every computer.
  """
  t, flexion = winter_knee_flexion()
  frame_s = math.fsum(np.diff(t).tolist()) / (len(t) - 1)  # plain Python: the same bits anywhere

  def fit(period_s):
    harmonics = max(1, int(math.floor(cutoff_hz * period_s - 1e-9)))
    basis = _fourier_basis(t, period_s, harmonics)
    coef, *_ = np.linalg.lstsq(basis, flexion, rcond=None)
    resid = flexion - basis @ coef
    return float(np.sqrt(np.mean(resid ** 2))), coef, harmonics

  candidates = np.linspace(66 * frame_s, 74 * frame_s, 801)
  scores = [fit(p)[0] for p in candidates]
  best = float(candidates[next(i for i, s in enumerate(scores)
                               if s <= min(scores) * (1.0 + 1e-12))])
  harmonics = max(1, int(math.floor(cutoff_hz * best - 1e-9)))
  coef = np.array(householder_least_squares(fourier_basis(t.tolist(), best, harmonics),
                                            flexion.tolist()))
  fitted = [fsum_dot(row, coef.tolist()) for row in fourier_basis(t.tolist(), best, harmonics)]
  rms = math.sqrt(math.fsum((f - g) ** 2 for f, g in zip(flexion.tolist(), fitted))
                  / len(fitted))
  cos = coef[:harmonics + 1]
  sin = np.concatenate([[0.0], coef[harmonics + 1:]])
  cos.setflags(write=False)
  sin.setflags(write=False)
  return GaitFit(period_s=float(best), cos_deg=cos, sin_deg=sin, rms_residual_deg=rms,
                 cutoff_hz=cutoff_hz)


def smoothstep5(x: float) -> tuple[float, float]:
  """Quintic blend w(x) = 10x^3 - 15x^4 + 6x^5 on [0, 1] and dw/dx (zero slope and curvature at
  both ends)."""
  if x <= 0.0:
    return 0.0, 0.0
  if x >= 1.0:
    return 1.0, 0.0
  return x ** 3 * (10.0 - 15.0 * x + 6.0 * x * x), 30.0 * x * x * (1.0 - x) ** 2


@dataclasses.dataclass(frozen=True)
class GaitReference:
  """Winter's knee flexion (paper Fig. 9), shifted, time-scaled, repeated, entered from rest.

  theta_d(t) = (1 - w) rest + w (theta_W(phase) + offset), where theta_W is :func:`fit_gait`,
  phase = (t - rest_s) / time_scale, and w rises from 0 to 1 over ``blend_s`` after ``rest_s``
  (quintic), so the reference starts at rest with zero velocity and joins the gait smoothly.

  Attributes:
    time_scale: 1 is natural cadence (stride about 1.0 s); 4 slows the gait fourfold.
    strides: full strides after the blend.
    offset_deg: added to Winter's flexion [choice]: the seated model's joint stops at 0 deg and
      Winter's knee reaches about -2 deg at heel strike; +12 deg keeps the whole stride at or
      above 10 deg, the margin kept for any reference (shape and speed are unchanged).
    rest_s, blend_s: hold at rest (s), then blend into the gait (s).
    rest_deg: the rest angle (deg).
  """

  time_scale: float = 1.0
  strides: int = 5
  offset_deg: float = 12.0
  rest_s: float = 0.5
  blend_s: float = 2.0
  rest_deg: float = 90.0

  def __post_init__(self):
    if not (math.isfinite(self.time_scale) and self.time_scale > 0):
      raise InputError("scenario.time_scale", self.time_scale, "a finite factor > 0")
    if not (isinstance(self.strides, int) and self.strides >= 1):
      raise InputError("scenario.strides", self.strides, "an integer >= 1")

  @property
  def stride_s(self) -> float:
    return fit_gait().period_s * self.time_scale

  @property
  def gait_start_s(self) -> float:
    """End of the blend: the reference is pure gait from here."""
    return self.rest_s + self.blend_s

  @property
  def duration_s(self) -> float:
    return self.gait_start_s + self.strides * self.stride_s

  def __call__(self, time_s: float) -> tuple[float, float]:
    fit = fit_gait()
    phase = (time_s - self.rest_s) / self.time_scale
    gait = fit.angle_deg(phase) + self.offset_deg
    gait_rate = fit.rate_deg_s(phase) / self.time_scale
    w, dw = smoothstep5((time_s - self.rest_s) / self.blend_s)
    angle = (1.0 - w) * self.rest_deg + w * gait
    rate = dw / self.blend_s * (gait - self.rest_deg) + w * gait_rate
    return math.radians(angle), math.radians(rate)


# -- Tabulated references ----------------------------------------------------------------------

class TabulatedReference:
  """A reference through given samples: a C2 cubic spline (scipy, not-a-knot ends).

  Before the first sample and after the last, the first and last angles hold with zero
  velocity. Samples must have strictly increasing times and finite angles inside the joint
  range (``angle_range_deg``), and so must the spline between them: a cubic spline through
  in-range samples can overshoot far outside (closely spaced samples beside a long gap), so its
  extremes (the roots of its derivative, exactly, piece by piece) are checked too.

  The interpolant stays the cubic spline [choice]: it is the documented one (README) and valid
  references keep their results exactly; a shape-preserving PCHIP would never overshoot but
  would change every CSV run and is only C1. A spline that leaves the range is refused instead.

  Args:
    time_s: (N,) sample times (s), N >= 2.
    angle_deg: (N,) knee flexion (deg).
    source: where the samples came from (for error messages).
    lines: (N,) the file line of each sample, for error messages (default: row 1 .. N).
  """

  def __init__(self, time_s: Sequence[float], angle_deg: Sequence[float], *,
               angle_range_deg: tuple[float, float] = (0.0, 150.0), source: str = "reference",
               lines: Sequence[int] | None = None):
    from scipy.interpolate import CubicSpline

    t = np.asarray(time_s, dtype=float)
    a = np.asarray(angle_deg, dtype=float)
    if t.ndim != 1 or t.shape != a.shape or t.size < 2:
      raise InputError(f"{source}", f"{t.size} samples", "at least 2 (time_s, angle_deg) rows")
    self.source = source
    self._lines = tuple(lines) if lines is not None else None
    where = self._where
    for name, values in (("time_s", t), ("angle_deg", a)):
      bad = np.flatnonzero(~np.isfinite(values))
      if bad.size:
        raise InputError(f"{source}: {name} ({where(bad[0])})", float(values[bad[0]]),
                         "a finite number")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
      i = back[0] + 1
      raise InputError(f"{source}: time_s ({where(i)})", float(t[i]),
                       f"strictly increasing times (> {t[i - 1]:g} s of the sample before)")
    lo, hi = angle_range_deg
    out = np.flatnonzero((a < lo) | (a > hi))
    if out.size:
      raise InputError(f"{source}: angle_deg ({where(out[0])})", float(a[out[0]]),
                       f"an angle inside the joint range [{lo:g}, {hi:g}] deg")
    self.time_s = t
    self.angle_deg = a
    self._spline = CubicSpline(t, np.radians(a))
    self._rate = self._spline.derivative()
    self._check_spline_range(lo, hi)

  def _where(self, i: int) -> str:
    """Where sample ``i`` is: its file line, or its row among the samples."""
    return f"line {self._lines[i]}" if self._lines is not None else f"row {i + 1}"

  def _between(self, i: int) -> str:
    """Where samples ``i`` and ``i + 1`` are, e.g. ``lines 7 and 8``."""
    if self._lines is not None:
      return f"lines {self._lines[i]} and {self._lines[i + 1]}"
    return f"rows {i + 1} and {i + 2}"

  @property
  def last_time_field(self) -> str:
    """The field that names the last sample's time (it sets a run's duration)."""
    return f"{self.source}: time_s ({self._where(len(self.time_s) - 1)})"

  def rate_roots(self) -> np.ndarray:
    """Times (s) between the first and last samples where the spline's slope vanishes."""
    extremes = self._rate.roots(extrapolate=False)
    return extremes[np.isfinite(extremes)]  # a piece with zero slope reports (start, nan)

  def _check_spline_range(self, lo_deg: float, hi_deg: float) -> None:
    """Refuses a spline whose extremes between the samples leave [lo_deg, hi_deg]."""
    extremes = self.rate_roots()
    if not extremes.size:
      return
    angle = np.degrees(self._spline(extremes))
    slack = 1e-9  # deg: rounding of a spline through a sample at the limit
    out = np.flatnonzero((angle < lo_deg - slack) | (angle > hi_deg + slack))
    if out.size:
      k = out[np.argmax(np.abs(angle[out] - 0.5 * (lo_deg + hi_deg)))]
      i = int(np.clip(np.searchsorted(self.time_s, extremes[k], side="right") - 1, 0,
                      len(self.time_s) - 2))
      raise InputError(
          f"{self.source}: angle_deg between {self._between(i)}", float(angle[k]),
          f"a reference whose cubic spline stays inside the joint range [{lo_deg:g}, "
          f"{hi_deg:g}] deg: between t = {self.time_s[i]:g} and {self.time_s[i + 1]:g} s it "
          f"reaches {angle[k]:.4g} deg at t = {extremes[k]:.6g} s (add samples there, or space "
          "them more evenly)")

  @property
  def duration_s(self) -> float:
    return float(self.time_s[-1])

  def __call__(self, time_s: float) -> tuple[float, float]:
    if time_s <= self.time_s[0]:
      return math.radians(self.angle_deg[0]), 0.0
    if time_s >= self.time_s[-1]:
      return math.radians(self.angle_deg[-1]), 0.0
    return float(self._spline(time_s)), float(self._rate(time_s))


def load_reference_csv(path: str | Path, *,
                       angle_range_deg: tuple[float, float] = (0.0, 150.0)) -> TabulatedReference:
  """Reads a reference CSV with a header row naming at least ``time_s`` and ``angle_deg``.

  Raises :class:`InputError` naming the file, the line (counted in the file, header and blank
  lines included) and the problem: unreadable file, missing columns, a value that is not a
  number, non-increasing time, NaN, an angle outside the joint range (at a sample or on the
  spline between two), or no sample after t = 0.
  """
  path = Path(path)
  source = f"--reference {path}"
  try:
    # utf-8-sig: Excel's "CSV UTF-8" starts with a byte-order mark, which is not part of the header.
    with path.open(newline="", encoding="utf-8-sig") as f:
      reader = csv.reader(f)
      rows = []
      for row in reader:  # bounded while reading: a huge file is refused before it is held
        if len(rows) > MAX_REFERENCE_ROWS:  # the header and MAX_REFERENCE_ROWS rows are held
          raise InputError(f"{source}: rows", f"over {MAX_REFERENCE_ROWS:,} (line "
                           f"{reader.line_num})", f"at most {MAX_REFERENCE_ROWS:,} rows after "
                           "the header (a sample every 0.2 ms of the longest run fesmj takes, "
                           "200 s)")
        rows.append((reader.line_num, row))
  except OSError as err:
    raise InputError("--reference", str(path), f"a readable CSV file ({err.strerror})") from None
  except (UnicodeDecodeError, csv.Error) as err:
    raise InputError("--reference", str(path), f"a text CSV file ({err})") from None
  if not rows:
    raise InputError("--reference", str(path), "a CSV file with a header time_s,angle_deg")
  header = [h.strip() for h in rows[0][1]]
  missing = [c for c in ("time_s", "angle_deg") if c not in header]
  if missing:
    raise InputError(f"{source}: columns", ",".join(header),
                     f"a header with time_s and angle_deg (missing {', '.join(missing)})")
  it, ia = header.index("time_s"), header.index("angle_deg")
  times, angles, lines = [], [], []
  for line, row in rows[1:]:
    if not any(cell.strip() for cell in row):
      continue
    for idx, name, store in ((it, "time_s", times), (ia, "angle_deg", angles)):
      cell = row[idx] if idx < len(row) else ""  # a plain decimal: "1_0" is not read as 10
      store.append(parse_decimal(cell, f"{source}: {name} (line {line})"))
    lines.append(line)
  ref = TabulatedReference(times, angles, angle_range_deg=angle_range_deg, source=source,
                           lines=lines)
  if ref.duration_s <= 0.0:
    raise InputError(ref.last_time_field, ref.duration_s,
                     "a time column that reaches past 0 s (a run starts at t = 0 and lasts "
                     "until the last sample)")
  return ref
