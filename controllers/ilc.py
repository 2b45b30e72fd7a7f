"""Iterative learning control across gait strides, on top of the implicit sliding-mode law
(``ilc``) and of the NMPC (``ilc_nmpc``).

**Why.** A gait repeats: the error a feedback law leaves in one stride is, to first order, the
error it will leave in the next (the muscle's lag, the limits of a one-move prediction, the
pulse grid). Iterative learning control uses that (Arimoto, Kawamura & Miyazaki 1984, J. Robot.
Syst. 1(2):123-140; the standard for cyclic FES: Freeman et al. 2012, IEEE Control Systems
Magazine 32(1):18-43). Here in the *serial* architecture of the survey of Bristow, Tharayil &
Alleyne (2006, IEEE Control Systems Magazine 26(3):96-114, fig. 3): the learned signal adjusts
the reference that the feedback law (:class:`controllers.discrete_smc.ImplicitSMC`) is asked to
track, rather than being added to its u, which a model-based law would cancel at its next
sample (it solves for the whole u). The learning needs no model of its own.

**The law.** With the stride period P and tau = (t - t_0) mod P, the feedback law tracks
Theta_d(t) + Delta_j(tau) in stride j (and dDelta/dt, so that its preview sees it; not the
second derivative, which the grid's second difference makes noisy). After stride j, with
e_j(tau) = Theta_d - Theta (the twin observer's angle, not the noisy measurement) on a grid of
``bins`` points per stride, set to 0 at the samples where the law's u sat at its bound (there
the error is the muscle's limit, which learning cannot move, only pile up),

    Delta_(j+1)(tau) = Q[ alpha Delta_j(tau) + gamma e_j(tau + delta) ]

a P-type update (Arimoto et al. 1984) with forgetting factor alpha, learning gain gamma,
phase lead delta (Bristow et
al. 2006, section "Design techniques", the lead that keeps learning stable across a plant's
lag) and Q a zero-phase circular moving average of width ``filter_s`` (the robustness filter of
the same survey: it stops learning above its band, where the model and the plant part). Before
t_0 (the end of the gait reference's blend, ``GaitReference.gait_start_s``) Delta is 0 and
nothing is learnt.

**Tuning.** By hand on ``gait --profile clinical`` (physio knee, analytic twin backend, the
law's default gains), RMS error over the evaluated strides: gamma 0.3 / 0.6 / 0.9 gave 1.08 /
0.82 / 0.78 deg (the law alone 1.50 deg); 0.6 was kept, short of the largest that still
helped, for margin. A lead of 0.05 s instead of 0.1 s gave 1.05 deg, no forgetting (alpha =
1) 0.85 deg. Without the saturation mask and the forgetting, and with the second derivative
of Delta passed on, learning made later strides worse than the first.

**On the NMPC** (``ilc_nmpc``, :class:`ILCNMPC`): the same learning, the NMPC's plan tracking
Theta_d + Delta at every node of its horizon (its preview; the RTI's feedback phase corrects a
prepared step for the reference's change exactly). Its gain and lead were tuned by hand on the
clinical gait of four training patients (those of :mod:`controllers.estimation`'s tuning, the
model nominal, the Kalman filter on; median RMS over the four, the exact knee in brackets):
the NMPC alone 1.07 deg (0.43); gain 0.6, lead 0.1 s: 0.97 (0.48); 0.3 and 0.1 s: 0.90 (0.42);
0.3 and 0.05 s: 0.88 (0.40), kept; no forgetting (1): 0.89. On a gait of five strides the
learning has four strides to act: a longer walk gives it more.

Not compiled: it runs the Python loop.

May use: :mod:`controllers.base`, :mod:`controllers.discrete_smc`, :mod:`controllers.nmpc`,
:mod:`fesmj.errors`,
:mod:`fesmj.records`, numpy.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from controllers.base import register_controller
from controllers.discrete_smc import ImplicitSMC, ImplicitSMCParams
from controllers.nmpc import NMPC, NMPCParams
from fesmj.errors import InputError
from fesmj.records import documented, quantity, validate_fields

__all__ = ["ILCParams", "StrideLearning", "ILCImplicitSMC", "ILCNMPCParams", "ILCNMPC"]


def _filter_s():
  """A fresh field of the learning's ``filter_s`` (both learning records declare it)."""
  return quantity(
    0.15, "s", lo=0.0, hi=1.0,
    source="[choice] width of the Q filter's moving average (its first zero at 6.7 Hz): it "
           "passes the stride's first harmonics (1-3 Hz at natural cadence) nearly whole and "
           "stops the pulse rate's 30 Hz (module docstring, tuning)")


def _forgetting():
  """A fresh field of the learning's ``forgetting`` (both learning records declare it)."""
  return quantity(
    0.9, "-", lo=0.0, hi=1.0,
    source="[choice] alpha of Delta_(j+1) = Q[alpha Delta_j + gamma e_j]: below 1 the "
           "learning forgets what it cannot reach (the muscle's limits) instead of piling it "
           "up (module docstring, tuning)")


def _bins():
  """A fresh field of the learning's ``bins`` (both learning records declare it)."""
  return quantity(200, "-", lo=8, hi=100000,
                  source="[choice] grid points per stride (5.5 ms at natural cadence)")


def _stride_period_s():
  """A fresh field of the learning's ``stride_period_s`` (both learning records declare it)."""
  return quantity(
    0.0, "s", lo=0.0,
    source="[choice] P; 0 takes the reference's stride (GaitReference.stride_s)")


@documented
@dataclasses.dataclass(frozen=True)
class ILCParams(ImplicitSMCParams):
  """The implicit law's gains (:class:`ImplicitSMCParams`) and the learning's
  (:class:`StrideLearning` reads them by name, as it does :class:`ILCNMPCParams`')."""

  learning_gain: float = quantity(
      0.6, "-", lo=0.0, hi=2.0,
      source="[choice] gamma of the P-type update (module docstring, tuning). Tried again "
             "with the 10 ms budget in the loop (clinical gait, twin backend): 0.4 1.01 deg, "
             "0.6 0.85, 0.8 0.83, 1.0 0.79: kept, the margin below the largest gain that helps "
             "as before")
  learning_lead_s: float = quantity(
      0.1, "s", lo=0.0, hi=1.0,
      source="[choice] delta, the phase lead of the update: about the closed loop's lag "
             "(module docstring, tuning)")
  filter_s: float = _filter_s()
  forgetting: float = _forgetting()
  bins: int = _bins()
  stride_period_s: float = _stride_period_s()

  def __post_init__(self):
    validate_fields(self)


@documented
@dataclasses.dataclass(frozen=True)
class ILCNMPCParams(NMPCParams):
  """The NMPC's settings (:class:`controllers.nmpc.NMPCParams`) and the learning's, as
  :class:`ILCParams`' with the gain and lead tuned on the NMPC (module docstring, tuning)."""

  learning_gain: float = quantity(
      0.3, "-", lo=0.0, hi=2.0,
      source="[choice] gamma on the NMPC: on four training patients (controllers.estimation's, "
             "clinical gait, twin backend) 0.6 gave 0.97 deg median RMS, 0.3 0.90 (the NMPC "
             "alone 1.07), on the exact knee 0.48 and 0.42 (alone 0.43)")
  learning_lead_s: float = quantity(
      0.05, "s", lo=0.0, hi=1.0,
      source="[choice] delta on the NMPC, whose plan already leads by its horizon: 0.05 s "
             "gave 0.88 deg median on the training patients, 0.1 s 0.90")
  filter_s: float = _filter_s()
  forgetting: float = _forgetting()
  bins: int = _bins()
  stride_period_s: float = _stride_period_s()

  def __post_init__(self):
    validate_fields(self)


class StrideLearning:
  """Delta on a stride's grid and its P-type update (module docstring)."""

  def __init__(self, period_s: float, start_s: float, params: ILCParams):
    self.period_s, self.start_s, self.params = float(period_s), float(start_s), params
    self.grid = np.arange(params.bins) * (self.period_s / params.bins)
    self.reset()

  def reset(self) -> None:
    n = self.params.bins
    self.delta = np.zeros(n)
    self.stride = 0
    self.samples: list[tuple[float, float]] = []  # (tau s, e rad) of the current stride

  def _stride_of(self, time_s: float) -> tuple[int, float]:
    k = math.floor((time_s - self.start_s) / self.period_s)
    return k, time_s - self.start_s - k * self.period_s

  def offset(self, time_s: float) -> tuple[float, float]:
    """(Delta, dDelta/dt) at ``time_s`` (rad, rad/s): linear interpolation on the circular
    grid and its slope there."""
    if time_s < self.start_s:
      return 0.0, 0.0
    step = self.period_s / self.params.bins
    _, tau = self._stride_of(time_s)
    i = tau / step
    j = int(math.floor(i)) % self.params.bins
    f = i - math.floor(i)
    d = self.delta
    n = self.params.bins

    def at(k):
      return d[k % n]

    value = (1.0 - f) * at(j) + f * at(j + 1)
    rate = (at(j + 1) - at(j)) / step
    return float(value), float(rate)

  def record(self, time_s: float, error_rad: float) -> None:
    """Adds one sample's error; at a new stride, updates Delta from the last one's."""
    if time_s < self.start_s:
      return
    k, tau = self._stride_of(time_s)
    if k > self.stride:
      self._update()
      self.stride = k
    self.samples.append((tau, error_rad))

  def _update(self) -> None:
    p = self.params
    if len(self.samples) >= 2:
      tau, e = np.array(self.samples).T
      order = np.argsort(tau)
      # e_j(tau + delta) on the grid, periodic.
      shifted = (self.grid + p.learning_lead_s) % self.period_s
      e_grid = np.interp(shifted, tau[order], e[order], period=self.period_s)
      self.delta = self._filtered(p.forgetting * self.delta + p.learning_gain * e_grid)
    self.samples = []

  def _filtered(self, values: np.ndarray) -> np.ndarray:
    """Q: a centred circular moving average of ``filter_s`` (zero phase)."""
    n = self.params.bins
    half = int(round(self.params.filter_s / (self.period_s / n) / 2.0))
    if half <= 0:
      return values
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    padded = np.concatenate([values[-half:], values, values[:half]])
    return np.convolve(padded, kernel, mode="valid")


@register_controller
class ILCImplicitSMC(ImplicitSMC):
  """:class:`ImplicitSMC` tracking the reference adjusted by stride learning."""

  name = "ilc"
  params_type = ILCParams

  def __init__(self, params, context):
    self.learning = _stride_learning(params, context.reference)
    super().__init__(params, context)

  def _reset(self) -> None:
    super()._reset()
    self.learning.reset()

  def _reference(self, time_s, ref_angle_rad, ref_velocity_rad_s):
    angle, rate, accel = super()._reference(time_s, ref_angle_rad, ref_velocity_rad_s)
    d, dd = self.learning.offset(time_s)
    return angle + d, rate + dd, accel

  def _control(self, time_s, angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s):
    result = super()._control(time_s, angle_rad, velocity_rad_s, ref_angle_rad,
                              ref_velocity_rad_s)
    # The twin observer's angle at this sample (observe() ran in the law): the error learnt.
    estimate = self.predictor.angle_rad
    saturated = abs(result[1]) >= self.params.max_control
    # Where the law is at its bound the error is the muscle's limit: nothing to learn there.
    self.learning.record(time_s, 0.0 if saturated else ref_angle_rad - estimate)
    return result


def _stride_learning(params, reference) -> StrideLearning:
  """The learning of a controller's ``params`` (its stride period, else the reference's)."""
  period = params.stride_period_s or getattr(reference, "stride_s", 0.0)
  if not period:
    raise InputError("ctrl.stride_period_s", params.stride_period_s,
                     "> 0 s, or a cyclic reference (the gait scenario) whose stride it takes")
  return StrideLearning(period, getattr(reference, "gait_start_s", 0.0), params)


@register_controller
class ILCNMPC(NMPC):
  """:class:`controllers.nmpc.NMPC` planning on the reference adjusted by stride learning: the
  serial architecture of the module docstring with the NMPC as the feedback law. Its plan sees
  Theta_d + Delta at every node of its horizon; the error learnt is the twin observer's, set to
  0 at the pulses where either current sat at the ceiling (the muscle's limit)."""

  name = "ilc_nmpc"
  params_type = ILCNMPCParams

  def __init__(self, params, context):
    self.learning = _stride_learning(params, context.reference)
    super().__init__(params, context)

  def _reset(self) -> None:
    super()._reset()
    self.learning.reset()

  def _reference_deg(self, time_s: float) -> np.ndarray:
    learnt = np.array([math.degrees(self.learning.offset(time_s + t)[0])
                       for t in self.problem.node_time_s])
    return super()._reference_deg(time_s) + learnt

  def __call__(self, time_s, angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s):
    cmd = super().__call__(time_s, angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s)
    saturated = max(cmd.current_q_ma, cmd.current_h_ma) >= self._ceiling
    estimate = self.predictor.angle_rad  # the observer's, corrected at this pulse
    self.learning.record(time_s, 0.0 if saturated else ref_angle_rad - estimate)
    return cmd
