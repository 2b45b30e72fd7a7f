"""Arithmetic whose every bit is fixed by its inputs: no BLAS, no LAPACK, no SIMD kernel.

numpy's ``dot``, ``@`` and ``linalg`` call OpenBLAS (and LAPACK on it), whose kernel is chosen for
the CPU (or by ``OPENBLAS_CORETYPE``) and sums in its own order: their last bits move from one
computer to another. Where a result must be the same on every computer (the paper's gait
reference, :mod:`fesmj.scenarios.references`), fesmj computes it here, in plain Python floats
with correctly rounded sums (``math.fsum``: the exact sum, rounded once, in any order).

May use: the standard library only.
"""

from __future__ import annotations

import math
from typing import Sequence

__all__ = ["fsum_dot", "fourier_basis", "householder_least_squares"]


def fourier_basis(t: Sequence[float], period_s: float, harmonics: int) -> list[list[float]]:
  """The Fourier basis of period ``period_s`` at times ``t`` (rows: times; columns cos k w t
  for k = 0..K, then sin k w t for k = 1..K; w = 2 pi / period), with math.cos and math.sin."""
  w = 2.0 * math.pi / period_s
  return [[math.cos(k * w * x) for k in range(harmonics + 1)]
          + [math.sin(k * w * x) for k in range(1, harmonics + 1)] for x in t]


def fsum_dot(a: Sequence[float], b: Sequence[float]) -> float:
  """sum_i a_i b_i, each product rounded, the sum correctly rounded (math.fsum)."""
  return math.fsum(x * y for x, y in zip(a, b))


def householder_least_squares(rows: list[list[float]], y: Sequence[float]) -> list[float]:
  """argmin_c |A c - y| for A given by ``rows`` (m x n, m >= n, full column rank), by
  Householder QR (Golub & Van Loan, *Matrix Computations*, 4th ed., algorithm 5.3.2) in plain
  Python with correctly rounded sums (math.fsum): no BLAS or LAPACK, so the same bits whatever
  kernel or CPU (numpy's lstsq calls LAPACK, whose results move in the last bit with
  OpenBLAS's kernel)."""
  m, n = len(rows), len(rows[0])
  cols = [[float(rows[i][j]) for i in range(m)] for j in range(n)]
  b = [float(v) for v in y]
  for j in range(n):
    x = cols[j][j:]
    norm = math.sqrt(math.fsum(v * v for v in x))
    alpha = -norm if x[0] >= 0.0 else norm
    v = [x[0] - alpha] + x[1:]
    vv = math.fsum(e * e for e in v)
    if vv == 0.0:
      continue
    for k in range(j, n):
      c = cols[k]
      f = 2.0 * math.fsum(vi * c[j + i] for i, vi in enumerate(v)) / vv
      for i, vi in enumerate(v):
        c[j + i] -= f * vi
    f = 2.0 * math.fsum(vi * b[j + i] for i, vi in enumerate(v)) / vv
    for i, vi in enumerate(v):
      b[j + i] -= f * vi
  coef = [0.0] * n
  for j in reversed(range(n)):
    coef[j] = (b[j] - math.fsum(cols[k][j] * coef[k] for k in range(j + 1, n))) / cols[j][j]
  return coef
