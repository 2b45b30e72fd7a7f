"""A predictor on the analytic twin: what the knee will do while the commands already sent are
still on their way (the stimulator's command latency, the electromechanical delay), and what a
candidate command would do after that.

On the clinical loop (``--profile clinical``: RehaStim 2 at 30 Hz, 20 ms command latency, 31 ms
EMD, a goniometer with a low-pass velocity) a command sent at t_k first reaches the muscle at
t_k + 51 ms, and the muscle's force takes a further ~0.2 s (U_c = 10/s) to follow it
(docs/loop.md: the EMD is the costliest single effect, and no feedback law of fesmj has a
predictor). This module is the classical remedy, a Smith predictor (Smith 1957, Chem. Eng. Prog.
53:217) with a model of the full plant: the controller keeps the twin's state (MODEL.md
sections 2-5, :mod:`fesmj.twin.kernel`, fatigue and passive moment included) in step with the
commands it sent, corrected by the measured angle (a Luenberger observer on the angle's
residual), and rolls it forward through the pending commands.

The twin is driven exactly as :mod:`fesmj.loop.delivery` drives the plant: a command sent at
t_k is delivered at t_k + latency, on the device's current grid and below its ceiling
(:func:`fesmj.stimulator.devices.deliverable`), and held for one pulse period; muscle i feels it
from t_k + latency + EMD_i: a device's pulse train gives u_ch = +U_c for ``pulse_active_s``
after the pulse's onset (if its current is above 0), -U_r otherwise, the envelope +U_c while
I > 0; alpha is :func:`fesmj.stimulator.recruited_fraction` of the delivered current. The twin
is integrated with the classical RK4 step of :func:`fesmj.twin.kernel.rk4_step`, compiled by
numba (the compiled loop's own :mod:`fesmj.loop.fast_kernel`).

May use: :mod:`controllers.estimation`, :mod:`fesmj.errors`,
:mod:`fesmj.layouts`, :mod:`fesmj.loop.fast_kernel`,
:mod:`fesmj.plant.params`, :mod:`fesmj.stimulator`, :mod:`fesmj.jit`, :mod:`fesmj.records`,
numpy.
"""

# ruff: noqa: F821 - recruited_fraction, rk4_step and rhs are bound when compiled (_compiled_roll)
from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from controllers.estimation import (Estimator, JointKalman, KalmanParams, estimate_metrics,
                                    estimate_of)
from fesmj.errors import InputError
from fesmj.layouts import INERTIA, N_STATE, OMEGA, THETA, pack_plant
from fesmj.plant.params import PlantParams
from fesmj.records import documented, quantity, validate_fields
from fesmj.stimulator import StimulationMode, StimulationParams
from fesmj.stimulator.devices import deliverable

__all__ = ["TwinPredictor", "ObserverParams", "MODEL_STEP_S"]

#: [choice] the predictor's RK4 step (s): the MJCF's physics step, so that the twin the
#: controller integrates is stepped as the plant is (the open-loop predictor then follows the
#: analytic backend within 0.004 deg over 2 s of the clinical steps,
#: tests/test_pulse_controllers.py).
MODEL_STEP_S = 1e-4


def _inputs(t, step, times, cur, delay, stage, release):
  """(u, alpha) of one muscle over the step [t, t + step) from the commands (times, cur) it
  feels ``delay`` after they were sent (module docstring); ``stage`` = (pulse width us,
  pulse_train, pulse_active s, U_c, U_r, threshold uC, saturation uC, smoothstep): the
  stimulator's (:attr:`TwinPredictor.stage`); ``release`` = (pulse-driven, tau_c s, R0) of the
  muscle's activation. A pulse-driven muscle's u is its pulse's release R_j / step in the step
  the pulse reaches it (each command one pulse; R_j Ding's facilitation from the previous
  pulse sent with a current, 1 if none is in the history), else 0, as
  :func:`fesmj.loop.delivery.pulse_release` gives it."""
  pw, pulse_train, pulse_active, u_c, u_r, thr, sat, smooth = stage
  pulsed, release_time, r0 = release
  tau = t - delay
  j = -1
  for i in range(times.shape[0]):
    if times[i] <= tau + 1e-12:
      j = i
  if j < 0 or cur[j] <= 0.0:
    return (0.0 if pulsed else -u_r), 0.0
  alpha = recruited_fraction(cur[j], pw, thr, sat, smooth)
  if pulsed:
    if times[j] <= tau - step + 1e-12:  # it reached the muscle in an earlier step
      return 0.0, alpha
    facilitation = 1.0
    for i in range(j - 1, -1, -1):
      if cur[i] > 0.0:
        facilitation = 1.0 + (r0 - 1.0) * math.exp(-(times[j] - times[i]) / release_time)
        break
    return facilitation / step, alpha
  if pulse_train and tau - times[j] >= pulse_active:
    return -u_r, alpha
  return u_c, alpha


def roll(x0, t0, t1, h, commands, delays, stage, releases, p, accel, out):
  """Integrates the twin from x0 at t0 to t1 (steps of about h, inputs held over each step)
  under the ``commands`` (times s, I_q mA, I_h mA), each muscle feeling them its ``delays``
  (s, s) later through the ``stage`` and its ``releases`` entry of :func:`_inputs`, with a
  constant angular acceleration ``accel`` (rad/s^2: the estimated disturbance torque over the
  inertia, :meth:`TwinPredictor.observe`) added to the knee's, and writes the final state into
  ``out`` (N_STATE,); returns the angular acceleration (rad/s^2) at t1.

  The disturbance enters by Strang splitting (Strang 1968, SIAM J. Numer. Anal. 5:506): half
  its velocity kick, the twin's RK4 step, the other half, second order in the step as RK4's
  coupling to it is; with ``accel`` 0 the step is the twin's RK4 step exactly (no kick)."""
  times, cur_q, cur_h = commands
  delay_q, delay_h = delays
  release_q, release_h = releases
  n = max(1, int(math.floor((t1 - t0) / h + 0.5)))
  step = (t1 - t0) / n
  for i in range(N_STATE):
    out[i] = x0[i]
  for k in range(n):
    t = t0 + k * step
    uq, aq = _inputs(t, step, times, cur_q, delay_q, stage, release_q)
    uh, ah = _inputs(t, step, times, cur_h, delay_h, stage, release_h)
    if accel != 0.0:
      out[OMEGA] += 0.5 * step * accel
    nxt = rk4_step(out, uq, aq, uh, ah, step, p)
    for i in range(N_STATE):
      out[i] = nxt[i]
    if accel != 0.0:
      out[OMEGA] += 0.5 * step * accel
  uq, aq = _inputs(t1, step, times, cur_q, delay_q, stage, release_q)
  uh, ah = _inputs(t1, step, times, cur_h, delay_h, stage, release_h)
  acc = rhs(out, uq, aq, uh, ah, p)[OMEGA]
  return acc + accel if accel != 0.0 else acc


@documented
@dataclasses.dataclass(frozen=True)
class ObserverParams(KalmanParams):
  """The twin observer's settings (:meth:`TwinPredictor.observe`), shared by the controllers
  that keep a twin (``implicit_smc``, ``ilc``, ``nmpc``): ``ctrl.observer_gain`` etc.; the
  Kalman filter's (:class:`controllers.estimation.KalmanParams`) first."""

  observer_gain: float = quantity(
      0.3, "-", lo=0.0, hi=1.0,
      source="[choice] the share of the measured angle's residual fed into the twin's angle at "
             "each sample: the residual decays over a few samples, the goniometer's 0.2 deg "
             "noise reaches the twin at 0.3 of its size")
  velocity_gain_per_s: float = quantity(
      3.0, "1/s", lo=0.0,
      source="[choice] the residual's gain on the twin's velocity (a second-order observer, "
             "its pole pair well inside the unit circle at 30 Hz with observer_gain)")
  measurement_age_s: float = quantity(
      0.007, "s", lo=0.0, hi=1.0,
      source="[choice] the measured angle's age: the goniometer's 2 ms latency and half its "
             "10 ms sample period (fesmj.sensors.SENSOR_PROFILES)")
  disturbance_gain_per_s2: float = quantity(
      0.0, "1/s^2", lo=0.0, hi=1e4,
      source="[choice] the residual's gain on the estimated disturbance, an angular "
             "acceleration held constant between samples (offset-free estimation, "
             "TwinPredictor.observe; ctrl.estimator luenberger). 0: no estimate, the first "
             "releases' twin. 10/s^2 puts the error's poles at 0.86-0.90 with the default "
             "gains at 30 Hz (40/s^2 leaves the unit circle); measured: controllers.estimation")

  def __post_init__(self):
    validate_fields(self)


@functools.cache
def _compiled_roll():
  """:func:`roll` compiled with the compiled loop's twin kernel (once per process)."""
  from fesmj.jit import compile_function
  from fesmj.loop import fast_kernel
  inputs = compile_function(_inputs, recruited_fraction=fast_kernel.recruited_fraction)
  return compile_function(roll, _inputs=inputs, rk4_step=fast_kernel.rk4_step,
                          rhs=fast_kernel.rhs)


class TwinPredictor:
  """The twin's state kept in step with the commands sent (module docstring).

  Args:
    plant: the plant the twin models (its EMDs are the muscles' delays).
    stim: the stimulation (device, grid, latency, pulse train, recruitment).
    period_s: the controller's sampling period (s): one command per period.
    observer_gain: the fraction of the angle residual fed back at each sample (-).
    velocity_gain_per_s: the residual's gain on the velocity (1/s).
    disturbance_gain_per_s2: the residual's gain on the estimated disturbance (1/s^2), an
      angular acceleration the twin adds to its own (:meth:`observe`); 0: none.
    kalman: with ``estimator`` kalman, the joint Kalman filter's settings
      (:class:`controllers.estimation.KalmanParams`): it corrects the twin instead of the
      fixed gains, and scales its muscles' strengths, its inertia and its mass.
    measurement_age_s: how old the measured angle is when the controller reads it (s): the
      sensor's latency plus half its sample period; the residual compares the measurement with
      the twin's angle that long ago (stepped back along the twin's velocity).
    budget_s: the controller's computation budget (s): a command sampled at t_k is sent at
      t_k + budget_s and delivered ``stim.command_latency_s`` later, as the loop does
      (:mod:`fesmj.loop.delivery`, the computation budget).
  """

  def __init__(self, plant: PlantParams, stim: StimulationParams, period_s: float, *,
               observer_gain: float, velocity_gain_per_s: float, measurement_age_s: float,
               budget_s: float = 0.0, disturbance_gain_per_s2: float = 0.0,
               kalman: KalmanParams | None = None):
    if plant.pulse_driven_muscles and stim.mode is not StimulationMode.PULSE_TRAIN:
      raise InputError("stim.mode", stim.mode.value, "pulse_train with a pulse-driven muscle "
                       "(activation.model ding2003: its calcium follows each pulse)")
    if plant.pulse_driven_muscles and (stim.profile is None
                                       or abs(period_s * stim.frequency_hz - 1.0) > 1e-6):
      # Its rollout releases calcium once per command: exact only when each command is one
      # of the device's pulses (the ideal stimulator's pulse clock drifts from the control
      # instants, a device run at another period holds a command over several pulses).
      raise InputError("ctrl.period_s", period_s,
                       f"1 / stim.frequency_hz on a device (stim.device rehastim2 or rehamove3; "
                       f"here {stim.device.value}) with a pulse-driven muscle: the twin "
                       "predictor releases one pulse's calcium per command")
    self.p = np.array(pack_plant(plant), dtype=float)
    self._nominal_p = self.p.copy()  # the model's own values, which the filter's scales scale
    self.kalman = (JointKalman(kalman) if kalman is not None
                   and kalman.estimator is Estimator.KALMAN else None)
    #: Each muscle's activation as :func:`_inputs` reads it (pulse-driven, tau_c s, R0).
    self.releases = tuple((m.activation.pulse_driven, float(m.activation.release_time_s),
                           float(m.activation.r0)) for m in (plant.quadriceps, plant.hamstrings))
    self.period_s = float(period_s)
    # From the sample to the device: the computation budget, then the command latency.
    self.latency_s = float(stim.command_latency_s) + float(budget_s)
    self.delay_q = self.latency_s + plant.quadriceps.electromechanical_delay_s
    self.delay_h = self.latency_s + plant.hamstrings.electromechanical_delay_s
    self.pw = float(stim.pulse_width_us)
    device = stim.profile
    self.pulse_train = device is not None or stim.mode is StimulationMode.PULSE_TRAIN
    self.pulse_active_s = float(stim.pulse_active_s)
    if device is None:
      self.ceiling_ma, self.grid_ma = float(stim.max_current_ma), 0.0
      if stim.mode is StimulationMode.PULSE_TRAIN:  # pulses on the stimulator's clock k/f
        self.pulse_active_s = min(self.pulse_active_s, 1.0 / stim.frequency_hz)
    else:
      self.ceiling_ma = min(float(device.current_max_ma), float(stim.max_current_ma))
      self.grid_ma = float(device.current_step_ma)
    #: What :func:`_inputs` reads of the stimulator (its ``stage``).
    self.stage = (self.pw, self.pulse_train, self.pulse_active_s,
                  float(stim.contraction_rate_per_s), float(stim.relaxation_rate_per_s),
                  float(stim.threshold_charge_uc), float(stim.saturation_charge_uc),
                  stim.recruitment.value == "smoothstep")
    self.observer_gain = float(observer_gain)
    self.velocity_gain_per_s = float(velocity_gain_per_s)
    self.disturbance_gain_per_s2 = float(disturbance_gain_per_s2)
    self.measurement_age_s = float(measurement_age_s)
    self.history = max(2, int(math.ceil(max(self.delay_q, self.delay_h) / self.period_s)) + 2)
    self._roll = _compiled_roll()
    self.reset()

  @classmethod
  def observing(cls, plant: PlantParams, stim: StimulationParams, period_s: float,
                gains: ObserverParams, budget_s: float = 0.0) -> "TwinPredictor":
    """The predictor with a controller's observer gains (:class:`ObserverParams`) and its
    computation budget (s). Every controller that keeps a twin builds it here, so the gains
    are checked here (each controller's record overrides ``__post_init__``): a fixed gain set
    beside the Kalman filter, which computes its own, is refused rather than ignored."""
    if gains.estimator is Estimator.KALMAN:
      for field in ("observer_gain", "velocity_gain_per_s", "disturbance_gain_per_s2"):
        value, default = getattr(gains, field), getattr(ObserverParams, field)
        if value != default:
          raise InputError(f"ctrl.{field}", value,
                           f"its default {default:g} with ctrl.estimator kalman (the filter "
                           "sets its own gains), or ctrl.estimator=luenberger")
    return cls(plant, stim, period_s, observer_gain=gains.observer_gain,
               velocity_gain_per_s=gains.velocity_gain_per_s,
               measurement_age_s=gains.measurement_age_s, budget_s=budget_s,
               disturbance_gain_per_s2=gains.disturbance_gain_per_s2, kalman=gains)

  def compile(self) -> None:
    """Compiles the rollout now (numba compiles a function at its first call): a controller
    that times its pulses calls this before the run, so that no pulse pays for it."""
    out = np.empty(N_STATE)
    self._roll(np.zeros(N_STATE), 0.0, MODEL_STEP_S, MODEL_STEP_S,
               (np.zeros(1), np.zeros(1), np.zeros(1)), (self.delay_q, self.delay_h),
               self.stage, self.releases, self.p, 0.0, out)

  def reset(self) -> None:
    self.x = None
    self.time_s = 0.0
    self.sent = []  # (time s, I_q mA, I_h mA) of the recent commands, as delivered
    self.angle_rad = math.nan  # the twin's angle at the last sample, corrected (rad)
    #: The estimated disturbance, an angular acceleration (rad/s^2) the twin adds to its own
    #: (observe): what the model gets wrong, as a torque over its inertia.
    self.disturbance_rad_s2 = 0.0
    self.acceleration_rad_s2 = 0.0  # the twin's at its time (with the disturbance)
    self._last_observed_s = None  # the last sample's time (s)
    if self.kalman is not None:
      self.kalman.reset()
      self.p = self._nominal_p.copy()
    self.residual = [0.0, 0.0]  # the dither's carried rounding residual per muscle (mA)

  def delivered(self, current_ma: float, grid: bool = True) -> float:
    """The current the device delivers for a command (mA); ``grid=False``: clipped to its
    ceiling only, as if it had no current grid (a candidate before it is dithered)."""
    return deliverable(current_ma, self.ceiling_ma, self.grid_ma if grid else 0.0)[0]

  def dither(self, current_q_ma: float, current_h_ma: float) -> tuple[float, float]:
    """The currents to send for wanted ones, on the device's grid with error feedback (a
    first-order sigma-delta quantiser, Inose, Yasuda & Murakami 1962): each muscle's rounding
    residual is carried into its next command, so that over a few pulses the delivered mean
    is the wanted current, not the nearest grid point (a 2 mA step of the RehaStim 2 moves
    the physio knee's hold by about a degree)."""
    sent = []
    for i, wanted in enumerate((current_q_ma, current_h_ma)):
      target = wanted + self.residual[i] if wanted > 0.0 else 0.0
      out = self.delivered(target)
      self.residual[i] = (target - out) if wanted > 0.0 else 0.0
      sent.append(out)
    return sent[0], sent[1]

  def observe(self, time_s: float, angle_rad: float, velocity_rad_s: float) -> None:
    """Advances the twin to ``time_s`` under the commands sent and corrects it with the
    measured angle. The first call starts the twin at rest at the measured angle.

    The correction is a Luenberger observer of the twin's angle, velocity and, with
    ``disturbance_gain_per_s2`` > 0, a disturbance: an angular acceleration d modelled as
    constant (d' = 0) and added to the twin's (:func:`roll`), corrected by the same residual.
    This is the disturbance model of offset-free MPC (Muske & Badgwell 2002, J. Process Control
    12:617-632; Pannocchia & Rawlings 2003, AIChE J. 49:426-437): whatever the model gets
    wrong at the joint (a muscle's strength, the shank's mass, a torque) shows as a residual
    that d integrates until the twin's angle agrees with the measurement, so that a constant
    model error leaves no steady error in the prediction a controller acts on."""
    if self.x is None:
      self.x = np.zeros(N_STATE)  # at rest: no stiffness, force or fatigue
      self.x[THETA], self.x[OMEGA] = angle_rad, velocity_rad_s
      self.time_s = time_s
    elif time_s > self.time_s:
      self._advance(time_s)
    # The twin's angle when the measurement was taken, measurement_age_s ago (a first-order
    # step back along the twin's velocity: the age is a fraction of a pulse period).
    seen = self.x[THETA] - self.measurement_age_s * self.x[OMEGA]
    residual = angle_rad - seen
    if self.kalman is not None:
      self._filter(time_s, residual)
    else:
      self.x[THETA] += self.observer_gain * residual
      self.x[OMEGA] += self.velocity_gain_per_s * residual
      self.disturbance_rad_s2 += self.disturbance_gain_per_s2 * residual
    self.angle_rad = float(self.x[THETA])
    self._last_observed_s = time_s

  def _filter(self, time_s: float, residual: float) -> None:
    """The joint Kalman filter's correction (:meth:`controllers.estimation.JointKalman.
    correct_twin`) over the time since the last sample."""
    last = self._last_observed_s
    period = self.period_s if last is None or time_s <= last else time_s - last
    self.disturbance_rad_s2 = self.kalman.correct_twin(
        self.x, self.p, self._nominal_p, self.acceleration_rad_s2, period, residual)

  @property
  def estimates(self) -> bool:
    """Whether the twin estimates its model's error (a disturbance gain, or the filter)."""
    return self.kalman is not None or self.disturbance_gain_per_s2 > 0.0

  @property
  def estimate(self) -> tuple[float, ...]:
    """(d rad/s^2, s_q, s_h, c, s_g) the twin runs with (:func:`~controllers.estimation.
    estimate_of`)."""
    return estimate_of(self.disturbance_rad_s2, self.kalman)

  def estimate_metrics(self) -> dict:
    """The estimate's last values for the run's metrics (none without an estimator)."""
    return estimate_metrics(self.disturbance_torque_nm, self.kalman) if self.estimates else {}

  @property
  def disturbance_torque_nm(self) -> float:
    """The estimated disturbance as a torque on the knee (N m, flexing positive): its angular
    acceleration times the model's inertia (the packed plant's ``body.inertia_kgm2``)."""
    return self.disturbance_rad_s2 * float(self.p[INERTIA])

  def send(self, time_s: float, current_q_ma: float, current_h_ma: float) -> None:
    """Records the command sent at ``time_s`` (as the device will deliver it)."""
    self.sent = (self.sent + [(time_s, self.delivered(current_q_ma),
                               self.delivered(current_h_ma))])[-self.history:]

  def _arrays(self, extra=()):
    rows = self.sent + list(extra)
    if not rows:
      return np.zeros(0), np.zeros(0), np.zeros(0)
    a = np.array(rows, dtype=float)
    return a[:, 0].copy(), a[:, 1].copy(), a[:, 2].copy()

  def _advance(self, time_s: float) -> None:
    times, cq, ch = self._arrays()
    out = np.empty(N_STATE)
    self.acceleration_rad_s2 = self._roll(
        self.x, self.time_s, time_s, MODEL_STEP_S, (times, cq, ch), (self.delay_q, self.delay_h),
        self.stage, self.releases, self.p, self.disturbance_rad_s2, out)
    self.x, self.time_s = out, time_s

  def predict(self, t1: float, held=None, x0=None, t0=None) -> tuple[np.ndarray, float]:
    """(state at t1, angular acceleration at t1) of the twin from its current state (or x0 at
    t0) under the commands sent and, with ``held = (I_q, I_h)``, that command sent at every
    period from now on (below the device's ceiling, off its grid: the dither's mean)."""
    extra = []
    if held is not None:
      q, h = self.delivered(held[0], grid=False), self.delivered(held[1], grid=False)
      n = int(math.ceil((t1 - self.time_s) / self.period_s)) + 1
      extra = [(self.time_s + k * self.period_s, q, h) for k in range(n)]
    times, cq, ch = self._arrays(extra)
    out = np.empty(N_STATE)
    start_x = self.x if x0 is None else x0
    start_t = self.time_s if t0 is None else t0
    acc = self._roll(start_x, start_t, t1, MODEL_STEP_S, (times, cq, ch),
                     (self.delay_q, self.delay_h), self.stage, self.releases, self.p,
                     self.disturbance_rad_s2, out)
    return out, acc
