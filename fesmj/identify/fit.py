"""Fitting a knee to recordings: bounded least squares, confidence intervals, identifiability.

:func:`fit` minimises the weighted residual of every recording's measured channel against the
model's prediction (:func:`fesmj.identify.replay.predict`) over the parameters ``keys`` (any
numeric ``--set`` key of the plant or ``stim.*``), within bounds that default to each field's
documented range (its ``quantity`` metadata, :mod:`fesmj.records`), narrowed to where the record
still validates with the other parameters at their starting values (a cross-field check such as
Q_th < Q_sat), found by bisection.

Solver: ``scipy.optimize.least_squares`` (trust-region reflective, bounds, forward differences)
[choice]. scipy is already a dependency and its TRF is a well-kept bounded Gauss-Newton whose
result carries the Jacobian at the optimum and the active bounds, which the intervals below
need. ``mujoco.minimize`` (MuJoCo's Python least squares, behind ``mujoco.sysid``) solves the
same box-constrained problem, but its rollouts expect a model whose inputs are MuJoCo controls,
whereas fesmj's muscles run through a callback and the twin has no MjModel; ``least_squares``
takes fesmj's own simulation as a plain function.

Each parameter is scaled by its starting value (z = x / x0), so that the finite-difference step
(relative 1e-6, [choice]; one physics step for a delay, which the loop rounds to whole steps) and
the tolerances mean the same for a force in N and a rate in 1/s. A parameter that starts at 0
(the paper's electromechanical delay) is scaled by its bound width w instead and measured from
one width below its start (z = (x + w) / w, so z = 1 at the start): a relative step of a z near
0 would probe nothing. The residual of a channel is
divided by its noise SD (the recording's header, else estimated from a first fit's residual, then
refitted: a two-stage weighted fit).

Intervals: cov = s^2 (J^T J)^-1, x +- t(0.975, m - n) sd (:mod:`fesmj.identify.intervals`,
which also says whether the model explains the recordings). Identifiability: a parameter that
changes no sample (its forward difference at the start leaves every prediction as it was) is
held at its start, with an infinite interval, as is one in a direction J does not inform
(:func:`~fesmj.identify.intervals.covariance`); a parameter is reported identifiable when its
95 % half-width is below
:data:`IDENTIFIABLE_REL_CI` of its value. A trial point where the simulation diverges counts as
a residual of :data:`DIVERGED_RESIDUAL` per sample, which the solver steps back from. A
parameter within 1e-6 of a bound (relative) or held there by the solver is ``at_bound``; pairs
correlated above :data:`CORRELATION_WARNING` are warned of.

A trial point the record refuses (a cross-field check between two fitted parameters, such as
Q_th < Q_sat, which the per-key bounds cannot express) counts as a diverged one: the solver
steps back. When one of the forward differences at the optimum was refused, the optimum lies
on that constraint: the parameter stepped is ``at_bound`` with no interval (its column of J is
dropped: the linearised model does not hold across the constraint), and the fit says so.

May use: :mod:`fesmj.identify`, :mod:`fesmj.config`, :mod:`fesmj.records`, :mod:`fesmj.plant`,
:mod:`fesmj.stimulator`, scipy, numpy.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Mapping, Sequence

import numpy as np

from fesmj.errors import InputError, SimulationError

__all__ = ["Estimate", "FitResult", "fit", "field_bounds", "IDENTIFIABLE_REL_CI",
           "CORRELATION_WARNING"]

#: Largest 95 % half-width (relative to the value) of an identifiable parameter [choice]: 50 %;
#: wider, the recording says little more than the bounds do.
IDENTIFIABLE_REL_CI = 0.5
#: |correlation| above which a pair of estimates is warned of [choice] (they trade off).
CORRELATION_WARNING = 0.95
_DIFF_STEP = 1e-6
#: The weighted residual of every sample at a trial point where the simulation diverged
#: [choice]: a million noise SDs, far above any fit's.
DIVERGED_RESIDUAL = 1e6
_KEYS_NOT_FITTED = ("stim.device", "stim.command_latency_s")


@dataclasses.dataclass(frozen=True)
class Estimate:
  """One fitted parameter: ``value`` and its 95 % interval ``ci95`` (None where infinite) in
  ``unit``; ``start`` the value it started from; ``bounds`` the search range."""

  key: str
  value: float
  ci95: tuple[float, float] | None
  sd: float
  identifiable: bool
  at_bound: bool
  unit: str
  start: float
  bounds: tuple[float, float]

  def as_json(self) -> dict:
    finite = lambda v: v if math.isfinite(v) else None  # noqa: E731
    return dict(value=self.value, ci95=None if self.ci95 is None else list(self.ci95),
                identifiable=self.identifiable, at_bound=self.at_bound, unit=self.unit,
                sd=finite(self.sd), start=self.start, bounds=[finite(b) for b in self.bounds])


@dataclasses.dataclass(frozen=True)
class FitResult:
  """The fit: ``estimates`` in ``keys`` order, ``correlation`` (n, n) (NaN where a parameter is
  not informed), ``residual_rms`` {recording: {channel: RMS in the channel's unit}},
  ``noise_sd`` the weights used, ``warnings``, ``predictions`` {recording: {channel: (N,)}} at
  the optimum, and the solver's ``evaluations`` and ``message``."""

  estimates: tuple[Estimate, ...]
  correlation: np.ndarray
  residual_rms: dict
  noise_sd: dict
  warnings: tuple[str, ...]
  predictions: dict
  evaluations: int
  message: str
  #: {recording: {channel: residual RMS / the noise SD its header states}} where it states one.
  residual_to_noise: dict = dataclasses.field(default_factory=dict)
  #: False when a residual exceeds the stated noise (:mod:`fesmj.identify.intervals`).
  explains_recordings: bool = True

  def as_json(self) -> dict:
    corr = [[None if not math.isfinite(v) else float(v) for v in row] for row in self.correlation]
    return dict(estimates={e.key: e.as_json() for e in self.estimates},
                residual_rms=self.residual_rms, correlation=corr, warnings=list(self.warnings),
                noise_sd=self.noise_sd, evaluations=self.evaluations, message=self.message,
                residual_to_noise=self.residual_to_noise,
                explains_recordings=self.explains_recordings)

  @property
  def values(self) -> dict[str, float]:
    return {e.key: e.value for e in self.estimates}


def _field(key: str):
  """(metadata, current value) of the numeric field ``key`` of the plant or ``stim.*``."""
  from fesmj.plant.params import PlantParams
  from fesmj.stimulator import StimulationParams
  record = StimulationParams() if key.startswith("stim.") else PlantParams()
  path = key.removeprefix("stim.").split(".")
  for name in path:
    fields = {f.name: f for f in dataclasses.fields(record)} if dataclasses.is_dataclass(
        record) else {}
    if name not in fields:
      raise InputError("--fit", key, "a numeric --set key of the plant or stim.* (fesmj list "
                       "shows them)")
    field, record = fields[name], getattr(record, name)
  if "unit" not in field.metadata or not isinstance(record, (int, float)):
    raise InputError("--fit", key, "a numeric parameter (an enum or a record cannot be fitted)")
  return field.metadata


def field_bounds(key: str) -> tuple[float, float]:
  """The documented range of ``key`` (its field's ``lo``/``hi``; open ends nudged inside)."""
  meta = _field(key)
  lo = -math.inf if meta["lo"] is None else float(meta["lo"])
  hi = math.inf if meta["hi"] is None else float(meta["hi"])
  if meta["lo_open"]:
    lo = lo + max(abs(lo), 1.0) * 1e-9
  if meta["hi_open"]:
    hi = hi - max(abs(hi), 1.0) * 1e-9
  return lo, hi


def _valid(make_config: Callable, key: str, value: float) -> bool:
  try:
    make_config({key: float(value)})
    return True
  except InputError:
    return False


def _narrowed(make_config: Callable, key: str, start: float, bound: float) -> float:
  """The bound, or the value nearest it (bisection, 1e-7 relative) at which the record still
  validates (module docstring)."""
  if math.isfinite(bound) and _valid(make_config, key, bound):
    return bound
  ok = start
  if math.isfinite(bound):
    bad = bound
  else:  # search outward for the first invalid value, up to 2^30 times the start
    step = max(abs(start), 1.0) * math.copysign(1.0, bound)
    for _ in range(30):
      if not _valid(make_config, key, ok + step):
        break
      ok, step = ok + step, 2 * step
    else:
      return bound
    bad = ok + step
  while abs(bad - ok) > 1e-7 * max(abs(ok), 1e-12):
    mid = 0.5 * (ok + bad)
    ok, bad = (mid, bad) if _valid(make_config, key, mid) else (ok, mid)
  return ok


def fit(recordings: Sequence, keys: Sequence[str], make_config: Callable, predict: Callable, *,
        bounds: Mapping[str, tuple[float, float]] | None = None, timestep_s: float = 1e-4,
        max_evaluations: int = 400, progress: Callable[[int], None] | None = None) -> FitResult:
  """Fits ``keys`` to ``recordings`` (module docstring).

  Args:
    recordings: :class:`fesmj.identify.recording.Recording` records, fitted together.
    keys: dotted keys (``quadriceps.max_force_n``, ``stim.contraction_rate_per_s``, ...).
    make_config: {key: value} -> the :class:`fesmj.config.RunConfig` with those values set
      (over the starting settings); its values at ``{}`` are the starting point.
    predict: (recording, config) -> {channel: (N,) prediction}.
    bounds: key -> (lo, hi) replacing the documented range.
    timestep_s: the physics step (a delay's finite-difference step).
    max_evaluations: about how many simulations the solver may run (its iterations times the
      parameters fitted plus one; at least ten iterations).
    progress: called with the number of simulations run so far, after each.
  """
  from scipy.optimize import least_squares
  from fesmj.identify.intervals import covariance, half_width_95, residual_to_noise
  keys = list(dict.fromkeys(keys))
  if not keys:
    raise InputError("--fit", "", "at least one KEY")
  for key in keys:
    if key in _KEYS_NOT_FITTED or not (key.startswith("stim.") or key.partition(".")[0] in (
        "geometry", "body", "joint", "quadriceps", "hamstrings", "gravity_m_s2")):
      raise InputError("--fit", key, "a plant or stim.* muscle parameter (the recording holds "
                       "the delivered stimulation: no device or latency acts on it)")
    _field(key)  # a numeric field, or an error naming it
  base = make_config({})
  start = np.array([_value(base, k) for k in keys])
  lo, hi = np.empty(len(keys)), np.empty(len(keys))
  for i, key in enumerate(keys):
    b = (bounds or {}).get(key) or field_bounds(key)
    if not (b[0] <= start[i] <= b[1] and b[0] < b[1]):
      raise InputError(f"--bound {key}", f"{b[0]:g},{b[1]:g}", f"lo < hi around the starting "
                       f"value {start[i]:g}")
    lo[i] = _narrowed(make_config, key, float(start[i]), float(b[0]))
    hi[i] = _narrowed(make_config, key, float(start[i]), float(b[1]))
  scale = np.where(start != 0, np.abs(start), np.where(np.isfinite(hi - lo), hi - lo, 1.0))
  steps = np.array([max(_DIFF_STEP, timestep_s / s) if k.endswith("_delay_s") else _DIFF_STEP
                    for k, s in zip(keys, scale)])
  # A parameter that starts at 0 (the paper's electromechanical delay) is measured from one
  # scale below its start, so that it starts at z = 1 as the others do: scipy's relative
  # diff_step is that fraction of |z|, which at z ~ 0 would be no step at all.
  origin = np.where(start != 0, 0.0, start - scale)
  z_lo, z_hi = (lo - origin) / scale, (hi - origin) / scale
  inside = lambda z: 1e-9 * np.abs(np.where(np.isfinite(z), z, 0.0)) + 1e-12  # noqa: E731
  z0 = np.clip((start - origin) / scale, z_lo + inside(z_lo), z_hi - inside(z_hi))
  channels = [(r, c) for r in recordings for c in r.channels]
  count = [0]

  def predictions(z):
    count[0] += 1
    if progress is not None:
      progress(count[0])
    config = make_config(dict(zip(keys, (float(v) for v in z * scale + origin))))
    return {id(r): predict(r, config) for r in recordings}

  size = sum(len(r.time_s) for r, _ in channels)
  refused = []  # (z, message) of each trial point the record refused

  def residual(z, sd):
    try:
      pred = predictions(z)
    except SimulationError:
      if count[0] == 1:  # the starting knee itself cannot replay the recordings: say so
        raise
      # A trial point where the knee diverges (a rate so fast that the fixed step is unstable,
      # the twin leaving the joint range): a residual far above any fit's, so that the solver
      # rejects the step and shrinks its trust region [choice].
      return np.full(size, DIVERGED_RESIDUAL)
    except InputError as err:
      if count[0] == 1:  # the start itself is refused: the user's input, say so
        raise
      # A value the solver tried broke a check between parameters (Q_th < Q_sat): not the
      # user's input, a point outside the feasible set, which the solver steps back from.
      refused.append((np.array(z, dtype=float), str(err)))
      return np.full(size, DIVERGED_RESIDUAL)
    return np.concatenate([(pred[id(r)][c] - r.measured[c]) / sd[(id(r), c)]
                           for r, c in channels])

  sd = {(id(r), c): r.noise_sd.get(c, 1.0) for r, c in channels}
  # A parameter the recordings do not depend on at all (its forward difference changes no
  # sample) is held at its start, reported not identifiable: a zero column in J leaves the
  # trust-region steps undetermined along it, which stalls the others' fit.
  free = _informing(lambda z: residual(z, sd), z0, steps, z_lo, z_hi)
  iterations = max(10, max_evaluations // (int(free.sum()) + 1))

  def solve(z_start):
    if not free.any():  # nothing to fit: every parameter is reported not identifiable
      import types
      res = types.SimpleNamespace(fun=residual(z_start, sd), success=True,
                                  message="no sample depends on any of the parameters")
      return z_start, res, np.zeros((res.fun.size, len(keys))), np.zeros(len(keys), dtype=int)

    def sub(zf):
      z = z_start.copy()
      z[free] = zf
      return residual(z, sd)
    res = least_squares(sub, z_start[free], bounds=(z_lo[free], z_hi[free]),
                        diff_step=steps[free], method="trf", x_scale=1.0, xtol=1e-12,
                        ftol=1e-12, gtol=1e-12, max_nfev=iterations)
    z = z_start.copy()
    z[free] = res.x
    jac = np.zeros((res.fun.size, len(keys)))
    jac[:, free] = res.jac
    active = np.zeros(len(keys), dtype=int)
    active[free] = res.active_mask
    return z, res, jac, active

  z, result, jac, active = solve(z0)
  if any(c not in r.noise_sd for r, c in channels):  # weights from the first fit's residual
    pred = predictions(z)
    for r, c in channels:
      if c not in r.noise_sd:
        rms = float(np.sqrt(np.mean((pred[id(r)][c] - r.measured[c]) ** 2)))
        sd[(id(r), c)] = max(rms, 1e-9 * max(float(np.abs(r.measured[c]).max()), 1e-12))
    if len(channels) > 1:  # (one channel: a weight scales J and the residual alike, and the
      z, result, jac, active = solve(z)  # intervals with them: no refit needed)
  x = z * scale + origin
  if np.all(result.fun == DIVERGED_RESIDUAL):
    raise InputError("--fit", ",".join(keys), "parameters at which the knee can replay the "
                     "recordings (the fit ended where the simulation diverges: give --bound)")
  # A forward difference at the optimum that the record refused: the optimum lies on a
  # constraint between parameters. That column of J is a jump to DIVERGED_RESIDUAL, not a
  # derivative (it would give an interval of nothing): drop it.
  against = np.zeros(len(keys), dtype=bool)
  constraint = {}
  probe = 2 * steps * np.maximum(np.abs(z), 1.0)
  for z_refused, message in refused:
    moved = z_refused != z
    if moved.any() and np.all(np.abs(z_refused - z) <= probe):
      for i in np.flatnonzero(moved):
        against[i] = True
        constraint.setdefault(i, message)
  jac = np.where(against, 0.0, jac)
  m, n = result.fun.size, len(keys)
  dof = max(m - n, 1)
  s2 = float(result.fun @ result.fun) / dof
  cov, informed = covariance(jac, s2)
  cov = cov * np.outer(scale, scale)
  sd_x = np.sqrt(np.maximum(np.diag(cov), 0.0))
  sd_x[~informed] = math.inf
  pred = predictions(z)
  ratios, explained, warnings = residual_to_noise(recordings, channels, pred)
  estimates = []
  for i, key in enumerate(keys):
    half = half_width_95(sd_x[i], dof)
    ok = bool(math.isfinite(half) and half < IDENTIFIABLE_REL_CI * abs(x[i]) and explained)
    near = 1e-6 * (max(abs(x[i]), 1e-12) if start[i] != 0 else scale[i])
    at_bound = bool(active[i] != 0 or x[i] - lo[i] <= near or hi[i] - x[i] <= near
                    or against[i])
    # No interval where the model does not explain the recordings: it would be the noise's
    # interval around a fit to something else.
    ci = (float(x[i] - half), float(x[i] + half)) if math.isfinite(half) and explained else None
    estimates.append(Estimate(key, float(x[i]), ci, float(sd_x[i]), ok, at_bound,
                              _field(key)["unit"], float(start[i]), (float(lo[i]), float(hi[i]))))
    if against[i]:
      warnings.append(f"{key}: against a constraint between the fitted parameters (a step "
                      f"from the optimum is refused: {constraint[i]}); no interval")
    elif not free[i]:
      warnings.append(f"{key}: not identifiable from these recordings (no sample depends on "
                      "it; held at its starting value)")
    elif not ok and explained:
      width = "infinite" if not math.isfinite(half) else f"+-{100 * half / abs(x[i]):.3g} %"
      warnings.append(f"{key}: not identifiable from these recordings (95 % interval {width}; "
                      "the recordings barely depend on it, or it trades off with another)")
    if at_bound and not against[i]:
      side = "lower" if x[i] - lo[i] <= hi[i] - x[i] else "upper"
      warnings.append(f"{key}: at its {side} bound {lo[i] if side == 'lower' else hi[i]:g} "
                      "(the interval assumes an interior optimum)")
  with np.errstate(invalid="ignore", divide="ignore"):
    corr = cov / np.outer(sd_x, sd_x)
  corr[~informed, :] = np.nan
  corr[:, ~informed] = np.nan
  for i in range(n):
    for j in range(i + 1, n):
      if math.isfinite(corr[i, j]) and abs(corr[i, j]) > CORRELATION_WARNING:
        warnings.append(f"{keys[i]} and {keys[j]} are correlated ({corr[i, j]:+.3f}): the "
                        "recordings constrain a combination of them better than each")
  if not result.success:
    warnings.append(f"the solver stopped before converging: {result.message}")
  rms = {}
  for r, c in channels:
    rms.setdefault(r.name, {})[c] = float(np.sqrt(np.mean((pred[id(r)][c] - r.measured[c]) ** 2)))
  return FitResult(estimates=tuple(estimates), correlation=corr, residual_rms=rms,
                   noise_sd={r.name: {c: float(sd[(id(r), c)]) for c in r.channels}
                             for r in recordings},
                   warnings=tuple(warnings),
                   predictions={r.name: pred[id(r)] for r in recordings},
                   evaluations=count[0], message=str(result.message),
                   residual_to_noise=ratios, explains_recordings=explained)


def _value(config, key: str) -> float:
  record = config.stimulation if key.startswith("stim.") else config.plant
  for name in key.removeprefix("stim.").split("."):
    record = getattr(record, name)
  return float(record)


def _informing(residual, z0, steps, lo, hi) -> np.ndarray:
  """(n,) whether each parameter changes any sample: a forward difference from ``z0`` (backward
  at an upper bound) of relative step ``steps``."""
  r0 = residual(z0)
  mask = np.zeros(z0.size, dtype=bool)
  for i in range(z0.size):
    d = steps[i] * max(abs(z0[i]), 1e-12)
    z = z0.copy()
    z[i] = z0[i] + d if z0[i] + d <= hi[i] else z0[i] - d
    mask[i] = bool(np.any(residual(z) != r0))
  return mask
