"""A Kalman filter of what the twin gets wrong at the joint: its angle and velocity, a
disturbance and four scales (the quadriceps' and the hamstrings' strength, the shank's inertia
and its mass), estimated from the measured angle at every sample.

**Why.** A controller's twin is the nominal knee; a patient's muscles are weaker or stronger
and the shank heavier (docs/physiology.md gives the spreads). A constant disturbance
(:meth:`controllers.twin_predictor.TwinPredictor.observe`, offset-free estimation) removes a
constant error, but an error in a muscle's strength or in the inertia makes the torque error
follow the motion, which a constant cannot do within a gait stride. The scales can: they are
parameters of the twin itself, estimated by augmenting the filter's state with them (the
extended Kalman filter as a parameter estimator: Ljung 1979, IEEE TAC 24(1):36-50; Simon 2006,
Optimal State Estimation, sec. 13.4).

**The model of the error** (sample to sample, period T; the twin's own rollout carries the
nonlinear part, the filter only the error's linearisation about it). The knee's acceleration
is, with the twin's torques at the sample (MODEL.md section 3),

    omega' = (s_q tau_q + s_h tau_h + s_g tau_g + tau_rest) / (c I) + d

tau_q = -r F_q+ and tau_h = d_h(theta) F_h+ the muscles' torques, tau_g = m g beta L1 cos(theta)
gravity's, tau_rest damping and the passive moment, I the model's inertia; s_q, s_h (muscle
strength: F0, K0 and K_s scaled together, under which the contractile law, MODEL.md section 4,
scales the muscle's force), c (inertia) and s_g (the shank's mass) are 1 on the nominal knee, d
(rad/s^2) is 0. Its sensitivities at the twin's state are the regressors

    phi = (1, tau_q / (s_q c I), tau_h / (s_h c I), -(omega' - d) / c, tau_g / (s_g c I))

for (d, s_q, s_h, c, s_g), and the error state e = (theta, omega, d, s_q, s_h, c, s_g) moves as

    theta += T omega + T^2/2 phi . dp,  omega += T phi . dp,  p constant,

each parameter a random walk (its ``*_walk`` per square root of a second), omega driven by an
acceleration noise (the model's error the scales do not explain). The measurement is the angle
(the goniometer's noise). The coupling of theta and omega into the dynamics (gravity's and the
passive moment's stiffness, damping) is left out over one period, as the fixed-gain observer
leaves it.

**Tuning** [choice], by hand, on four training patients (seeds 1-4 of scratch draws, each of
seven fields uniform within +-20 % of the physio knee: both muscles' F0, the shank's mass and
inertia, the damping, both EMDs), the controllers' model nominal, clinical profile, twin
backend; the gait's RMS error with ``nmpc`` (median of the four; the exact knee's in brackets),
one change at a time: without any estimate 5.22 deg (0.44); the model the patient itself (the
oracle) 0.60. First settings (0.2 deg, 2 rad/s^2, walks 1 rad/s^2 and 0.02): 1.70 (0.82); the
disturbance's walk 0.2: 1.55; the mass scale added: 1.46; the scales' walk 0.005: 1.38 (0.69),
0.002: 1.33 (0.60); the acceleration noise 1: 1.24 (0.56); the assumed angle noise 0.4 deg:
1.18 (0.49); then 0.5 rad/s^2: 1.07 (0.43), kept (0.25: 1.09; the walk 0.001: 1.05; the
disturbance's 0.05: 1.11; a 0.4 prior: 1.11). With the kept settings: the multisine 0.17 deg
(``nmpc``) and 0.12 deg (``implicit_smc``) median, 0.14 and 0.08 on the exact knee; the steps
with ``implicit_smc`` settle in 0.46 s at most and hold within 0.86 deg RMS on all four. The
fixed-gain disturbance alone (``ctrl.estimator=luenberger``, ``disturbance_gain_per_s2``), on
one such patient (F0 -15 % and +15 %, mass +15 %, inertia +20 %, damping +25 %, EMD 38 and
36 ms; gain 0 / 10 / 20): ``implicit_smc`` multisine 2.89 / 0.70 / 0.47 deg, gait 12.2 / 6.8 /
7.6; ``nmpc`` multisine 3.94 / 0.58, gait 12.4 / 7.8 / 8.9 (the filter: 2.7 on the gait before
the tuning above), its gait's remainder the inertia's error, which a constant cannot follow.
These are training figures, not a cohort's: a cohort study (issue 26) must measure the settings
on patients they were not tuned on.

May use: :mod:`fesmj.layouts`, :mod:`fesmj.records`, :mod:`fesmj.state`, :mod:`fesmj.twin`,
numpy.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np

from fesmj.layouts import (H_MAX_FORCE, H_MAX_STIFFNESS, H_SERIES_STIFFNESS, HAMSTRINGS_INSERTION,
                           INERTIA, PULLEY_RADIUS, Q_MAX_FORCE, Q_MAX_STIFFNESS,
                           COM, GRAVITY, MASS, OMEGA, Q_SERIES_STIFFNESS, THETA,
                           THIGH_LENGTH)
from fesmj.records import documented, enum_quantity, quantity, validate_fields
from fesmj.state import STATE_NAMES
from fesmj.twin.kernel import hamstrings_moment_arm

__all__ = ["Estimator", "KalmanParams", "JointKalman", "SCALE_BOUNDS", "N_PARAMETERS",
           "estimate_of", "estimate_metrics"]

#: The scales' bounds [choice]: a third to three times the model's, beyond any patient of the
#: cohort's spreads; an estimate is clipped to them (a filter driven by a saturated muscle's
#: residual must not invert a muscle).
SCALE_BOUNDS = (1.0 / 3.0, 3.0)
#: The estimated parameters (d, s_q, s_h, c, s_g), after theta and omega in the filter's state.
N_PARAMETERS = 5
# The muscle states a strength scales (fesmj.state's names), and the packed plant's slots each
# scale multiplies (a muscle's F0, K0 and K_s; the inertia; the mass).
_K_Q, _K_H = STATE_NAMES.index("k_q"), STATE_NAMES.index("k_h")
_F_Q, _F_H = STATE_NAMES.index("F_q"), STATE_NAMES.index("F_h")
_SCALED_SLOTS = ((1, (Q_MAX_FORCE, Q_MAX_STIFFNESS, Q_SERIES_STIFFNESS)),
                 (2, (H_MAX_FORCE, H_MAX_STIFFNESS, H_SERIES_STIFFNESS)), (3, (INERTIA,)),
                 (4, (MASS,)))


class Estimator(enum.Enum):
  """What corrects the twin at each sample (``ctrl.estimator``)."""

  LUENBERGER = "luenberger"  # fixed gains on angle, velocity and disturbance (TwinPredictor)
  KALMAN = "kalman"          # this module: angle, velocity, disturbance and four scales


@documented
@dataclasses.dataclass(frozen=True)
class KalmanParams:
  """The joint Kalman filter's noise levels (module docstring): ``ctrl.*`` of the controllers
  that keep a twin, used with ``ctrl.estimator=kalman``."""

  estimator: Estimator = enum_quantity(
      Estimator.KALMAN,
      "[choice] how the twin is corrected at each sample: 'kalman', the joint Kalman filter "
      "of controllers.estimation (angle, velocity, disturbance, the muscles' strengths, the "
      "inertia and the mass), the default since a patient is never the model; 'luenberger', "
      "the first releases' fixed gains (observer_gain, velocity_gain_per_s, "
      "disturbance_gain_per_s2)")
  angle_noise_deg: float = quantity(
      0.4, "deg", lo=0.0, lo_open=True, hi=20.0,
      source="[choice] the measured angle's noise the filter assumes: twice the clinical "
             "goniometer's 0.2 deg (fesmj.sensors.SENSOR_PROFILES), for its quantisation and "
             "the measurement's age besides; tuning in the module docstring")
  acceleration_noise_rad_s2: float = quantity(
      0.5, "rad/s^2", lo=0.0, lo_open=True,
      source="[choice] the acceleration error the scales do not explain (white, over a "
             "sample), the filter's trust in its own model; tuning in the module docstring")
  disturbance_walk_rad_s2: float = quantity(
      0.2, "rad/s^2/sqrt(s)", lo=0.0,
      source="[choice] how fast the disturbance may drift: 0.2 rad/s^2 in a second; tuning in "
             "the module docstring")
  scale_walk: float = quantity(
      0.002, "1/sqrt(s)", lo=0.0,
      source="[choice] how fast a scale may drift: 0.2 % in a second, 3 % over three minutes "
             "(the twin's own fatigue law carries the rest); tuning in the module docstring")
  scale_prior: float = quantity(
      0.25, "-", lo=0.0, lo_open=True, hi=2.0,
      source="[choice] the scales' prior standard deviation: the 10-25 % a patient differs "
             "from the nominal knee (issue 26), at its upper end")

  def __post_init__(self):
    validate_fields(self)


class JointKalman:
  """The filter of the module docstring. ``parameters`` holds the estimate of p = (d rad/s^2,
  s_q -, s_h -, c -, s_g -); :meth:`correct` is called once per sample.

  The prior [choice]: the angle as uncertain as one measurement (the twin starts at the
  measured angle), the velocity to 0.1 rad/s (it starts from rest), the disturbance to
  ``disturbance_prior_rad_s2`` (5 rad/s^2: a few times the acceleration error of a shank 10 %
  heavier than the model's at 45 deg on the physio knee, 0.62 N m over 0.33 kg m^2 = 1.9
  rad/s^2), each scale to ``scale_prior``."""

  def __init__(self, params: KalmanParams, disturbance_prior_rad_s2: float = 5.0):
    self.params = params
    self._r = math.radians(params.angle_noise_deg) ** 2
    self._prior = np.diag([self._r, 1e-2, disturbance_prior_rad_s2 ** 2]
                          + [params.scale_prior ** 2] * (N_PARAMETERS - 1))
    self.reset()

  def reset(self) -> None:
    #: (d, s_q, s_h, c, s_g): the estimated disturbance and scales.
    self.parameters = np.array([0.0] + [1.0] * (N_PARAMETERS - 1))
    self.covariance = self._prior.copy()

  def correct(self, period_s: float, regressors: np.ndarray, residual_rad: float) -> np.ndarray:
    """Propagates the covariance over ``period_s`` with the sensitivities ``regressors``
    (phi, N_PARAMETERS, module docstring), updates it with the angle ``residual_rad`` (measured
    minus twin) and returns the correction (7,) of (theta rad, omega rad/s, d, s_q, s_h, c,
    s_g); the parameters are moved by it here (and clipped to :data:`SCALE_BOUNDS`)."""
    t, p = float(period_s), self.params
    a = np.eye(2 + N_PARAMETERS)
    a[0, 1] = t
    a[0, 2:] = 0.5 * t * t * regressors
    a[1, 2:] = t * regressors
    q = np.diag([0.0, (p.acceleration_noise_rad_s2 * t) ** 2, p.disturbance_walk_rad_s2 ** 2 * t]
                + [p.scale_walk ** 2 * t] * (N_PARAMETERS - 1))
    # A P A' + Q by _product, not numpy's matmul: a BLAS kernel's summation order would make
    # the estimate, and the run, depend on the CPU (elementwise numpy is exact per element).
    cov = _product(_product(a, self.covariance), a.T) + q
    gain = cov[:, 0] / (cov[0, 0] + self._r)
    self.covariance = cov - np.outer(gain, cov[0, :])
    self.covariance = 0.5 * (self.covariance + self.covariance.T)  # symmetric to round-off
    correction = gain * residual_rad
    self.parameters = self.parameters + correction[2:]
    self.parameters[1:] = np.clip(self.parameters[1:], *SCALE_BOUNDS)
    return correction

  def correct_twin(self, x: np.ndarray, p: np.ndarray, nominal_p: np.ndarray,
                   acceleration_rad_s2: float, period_s: float, residual_rad: float) -> float:
    """:meth:`correct` of a twin's state ``x`` (N_STATE,) and packed plant ``p``, in place:
    the regressors from its torques (module docstring; ``acceleration_rad_s2`` its angular
    acceleration at ``x``, the disturbance included), its angle and velocity corrected, its
    muscles' F0, K0, K_s and its inertia set to ``nominal_p``'s times the new scales, and a
    muscle's force and stiffness states moved with its strength. Returns the disturbance."""
    d, s_q, s_h, c, s_g = self.parameters
    inertia = p[INERTIA]
    theta = x[THETA]
    tau_q = -p[PULLEY_RADIUS] * max(x[_F_Q], 0.0)
    tau_h = (hamstrings_moment_arm(theta, p[THIGH_LENGTH], p[HAMSTRINGS_INSERTION])
             * max(x[_F_H], 0.0))
    tau_g = p[MASS] * p[GRAVITY] * p[COM] * math.cos(theta)
    regressors = np.array([1.0, tau_q / (s_q * inertia), tau_h / (s_h * inertia),
                           -(acceleration_rad_s2 - d) / c, tau_g / (s_g * inertia)])
    correction = self.correct(period_s, regressors, residual_rad)
    x[THETA] += correction[0]
    x[OMEGA] += correction[1]
    new = self.parameters
    for k, f, old, now in ((_K_Q, _F_Q, s_q, new[1]), (_K_H, _F_H, s_h, new[2])):
      x[k] *= now / old
      x[f] *= now / old
    for index, slots in _SCALED_SLOTS:
      for slot in slots:
        p[slot] = nominal_p[slot] * new[index]
    return float(new[0])


def _product(left: np.ndarray, right: np.ndarray) -> np.ndarray:
  """left @ right summed term by term in index order (the same bits on every CPU; the
  filter's matrices are 7 x 7)."""
  out = np.zeros((left.shape[0], right.shape[1]))
  for k in range(left.shape[1]):
    out += left[:, k:k + 1] * right[k:k + 1, :]
  return out


def estimate_of(disturbance_rad_s2: float, kalman: JointKalman | None):
  """(d rad/s^2, s_q, s_h, c, s_g): a twin's disturbance and, with the filter, its scales (1
  without: the fixed-gain observer estimates the disturbance alone)."""
  if kalman is None:
    return (float(disturbance_rad_s2), 1.0, 1.0, 1.0, 1.0)
  return tuple(float(v) for v in kalman.parameters)


def estimate_metrics(disturbance_torque_nm: float, kalman: JointKalman | None) -> dict:
  """A run's metrics of its estimate: the disturbance as a torque (N m, flexing positive) and,
  with the filter, the muscles' strength scales, the inertia's and the mass's."""
  out = dict(disturbance_torque_nm=float(disturbance_torque_nm))
  if kalman is not None:
    _, s_q, s_h, c, s_g = estimate_of(0.0, kalman)
    out.update(quadriceps_strength_scale=s_q, hamstrings_strength_scale=s_h, inertia_scale=c,
               mass_scale=s_g)
  return out
