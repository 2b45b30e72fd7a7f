"""The fit's uncertainty: the covariance of the estimates, their 95 % intervals, and whether the
model explains the recordings at all (without which the intervals mean nothing).

Intervals (the linearised model at the optimum, as ``mujoco.sysid`` and ``curve_fit`` give
them): cov = s^2 (J^T J)^-1, s^2 = |r|^2 / (m - n) the weighted residual's variance per degree
of freedom, and the 95 % half-width t(0.975, m - n) sd (Student's t; 1.96 sd for many samples).
A direction of J (unit-norm columns) whose singular value is below 1e-8 of the largest is not
informed at all: every parameter it involves (weight > 0.1) has an infinite interval.
``tests/test_identify_trust.py`` pins the level against an independent computation and counts
the coverage over many noise seeds.

Whether the model explains the recordings: where a header states the noise SD, the residual
RMS of that channel is compared with it. The linearised intervals assume the residual is that
noise; a residual above :data:`RESIDUAL_EXCESS` times it (and above chance: the 1 - 1e-6
quantile of chi^2(m) / m for m samples, which only matters for a few samples) means the model
cannot reproduce the recording (a column in the wrong unit, a wrong preset, a parameter held at
a wrong value), so :func:`fesmj.identify.fit.fit` reports no estimate identifiable nor gives it
an interval, and the warning names the recording and the ratio. Without a stated noise the
weight comes from the residual itself and the check cannot be made; the warning says so.

May use: scipy, numpy.
"""

from __future__ import annotations

import numpy as np

__all__ = ["covariance", "half_width_95", "residual_to_noise", "RESIDUAL_EXCESS"]

#: Residual RMS, in stated noise SDs, above which the model is said not to explain a recording
#: [choice]: 1.5, a misfit whose variance exceeds the noise's by 1.25 times; a correct model's
#: ratio is 1 within sqrt(1/(2m)) (0.6 % for the 12 000 samples of the twitches), so chance
#: never reaches it, while a recording the model can reproduce only roughly (its angle in
#: radians: 160 times the noise) is far beyond.
RESIDUAL_EXCESS = 1.5


def half_width_95(sd: float, dof: int) -> float:
  """The half-width of the two-sided 95 % interval of an estimate of standard deviation ``sd``
  whose variance was estimated with ``dof`` degrees of freedom: t(0.975, dof) sd."""
  from scipy.stats import t as student_t
  return float(student_t.ppf(0.975, dof)) * sd


def residual_to_noise(recordings, channels, pred) -> tuple[dict, bool, list[str]]:
  """({recording: {channel: residual RMS / stated noise SD}}, whether every ratio is within
  :data:`RESIDUAL_EXCESS` and chance, warnings) at the optimum ``pred`` ({id(recording):
  {channel: (N,)}}), for the ``channels`` (recording, channel) fitted (module docstring)."""
  from scipy.stats import chi2
  ratios, explained, warnings = {}, True, []
  for r, c in channels:
    rms = float(np.sqrt(np.mean((pred[id(r)][c] - r.measured[c]) ** 2)))
    if c not in r.noise_sd:
      warnings.append(f"{r.name}: no {c} noise SD in its header, so the fit weighs it by its "
                      "own residual and cannot tell whether the model explains it")
      continue
    ratio = rms / r.noise_sd[c]
    ratios.setdefault(r.name, {})[c] = ratio
    m = len(r.time_s)
    limit = max(RESIDUAL_EXCESS ** 2, float(chi2.ppf(1 - 1e-6, m)) / m)
    if ratio ** 2 > limit:
      explained = False
      warnings.append(f"{r.name}: the model cannot explain it: its {c} residual RMS "
                      f"{rms:.4g} is {ratio:.3g} times the noise SD its header states "
                      f"({r.noise_sd[c]:.4g}; a column in another unit, another preset, a "
                      "parameter held at a wrong value?); the intervals assume the residual is "
                      "that noise, so no parameter is reported identifiable or has an interval")
  return ratios, explained, warnings


def covariance(jac: np.ndarray, s2: float) -> tuple[np.ndarray, np.ndarray]:
  """(s^2 (J^T J)^+, informed mask) in the scaled coordinates (module docstring)."""
  norms = np.linalg.norm(jac, axis=0)
  informed = norms > 0
  safe = np.where(informed, norms, 1.0)
  _, sv, vt = np.linalg.svd(jac / safe, full_matrices=False)
  weak = sv < 1e-8 * max(sv.max(), 1e-300)
  for k in np.flatnonzero(weak):
    informed &= np.abs(vt[k]) <= 0.1
  inv = np.where(weak, 0.0, 1.0 / np.where(weak, 1.0, sv) ** 2)
  cov = (vt.T * inv) @ vt
  return s2 * cov / np.outer(safe, safe), informed
