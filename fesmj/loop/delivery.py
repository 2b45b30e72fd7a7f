"""The patient-like loop between the knee and the muscle inputs: the sensor (what the controller
is told), the stimulator device (what is delivered, and when) and the electromechanical delay
(when the muscle feels it). One implementation on plain numbers and arrays: the Python loop
(:func:`fesmj.loop.simulate.simulate`) calls these functions as they are, the compiled loop
(:mod:`fesmj.loop.fast_kernel`) compiles the same functions, so both backends and both paths
see the same measurements and the same inputs, bit for bit.

Per physics step n (t = n h), in this order:

1. :func:`sense`: a real sensor keeps the true angle in a ring buffer; every ``sample_steps``
   steps it samples the angle ``latency_steps`` ago (the initial angle before t = 0), adds the
   pre-drawn noise sample (:func:`fesmj.sensors.sensor_noise`), quantises to its resolution
   (``r floor(x / r + 1/2)``) and updates the velocity estimate (finite difference; its
   first-order low-pass, gain ``1 - exp(-2 pi f_c T_s)``; or Levant's robust exact
   differentiator, Levant 1998, Automatica 34(3):379-384, with lambda_1 = 1.5 sqrt(L),
   lambda_0 = 1.1 L after Levant 2003, Euler-discretised at the sample period). The estimate
   before the second sample is 0 (the knee starts from rest). The ideal sensor returns the true
   angle and velocity.
2. The controller samples, at a control instant, the sensor's held output
   (:func:`control_instant`: every ``control_period_steps`` steps, or at the device's pulse
   onsets).
3. :func:`deliver`: the held command enters a ring buffer; the device reads it
   ``latency_steps`` later: the controller's computation budget (``ctrl.budget_s``, from a
   sample to its command being sent) plus the device's command latency, each rounded to whole
   steps. The device's pulse clock counts from there: the command of sample k takes effect at
   the pulse budget + latency after its measurement, the device delivering the previous one
   until then (a real-time loop's schedule: sample, compute within the budget, send; the
   budget simulated, never this machine's computing time). The ideal stimulator delivers it as
   it is. A device delivers only at its pulse onsets (:func:`pulse_onset`, at steps m with
   floor(m h f + 1e-9) new, m counted from the budget and latency), on its grid and within its
   range (:func:`fesmj.stimulator.devices.deliverable`; the current ceiling is the device's,
   I_max and the charge bound at the pulse width, the least of them), counting each clipped
   command, and holds the pulse's values until the next onset. Before the first command has
   arrived nothing is delivered.
4. Electromechanical delay: muscle i's inputs at step n come from the pulse delivered
   ``emd_i_steps`` earlier: U = (u_ch, alpha) of that pulse (MODEL.md section 5), with the
   pulse-train chemical input timed from that pulse's onset for a device, from the
   stimulator's clock k/f for the ideal stimulator (:func:`fesmj.stimulator.chemical_rate`); a
   pulse-driven muscle (``activation.model`` ding2003) gets instead each pulse's calcium
   release R_i / h in the step the pulse reaches it, R_i Ding's facilitation timed from the
   last pulse that reached it (:func:`pulse_release`).

With the ideal sensor and stimulator, zero latency and zero EMD every stage is the identity and
the inputs are :func:`fesmj.stimulator.muscle_inputs` of the command, the same floating-point
operations as before these stages existed (tested bit for bit against recorded digests).
Latencies and delays are rounded to whole physics steps.

Arrays (layouts in :mod:`fesmj.layouts`): ``di``/``df`` the delivery stage's integers and floats
(``DELIVERY_INTS``, ``DELIVERY_FLOATS``), ``cnt`` its counters (``DELIVERY_COUNTERS``),
``cmd_buf`` (command_buffer, 3) held commands (mA, mA, us), ``pulse_buf`` (pulse_buffer, 4)
delivered (I_q mA, I_h mA, PW us, onset step); ``si``/``sf``/``sst`` the sensor's
(``SENSOR_INTS``, ``SENSOR_FLOATS``, ``SENSOR_STATE``), ``angle_buf`` (angle_buffer,) rad,
``noise`` (samples,) rad.

May use: :mod:`fesmj.layouts`, :mod:`fesmj.stimulator`, :mod:`fesmj.sensors`, numpy.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from fesmj.layouts import (CNT_CLIPPED, CNT_LAST_ONSET, CNT_LAST_PULSE_H, CNT_LAST_PULSE_Q,
                           CNT_PULSES, DEL_COMMAND_BUFFER,
                           DEL_CONTROL_ON_PULSES, DEL_CURRENT_MAX, DEL_CURRENT_STEP, DEL_DEVICE,
                           DEL_EMD_H, DEL_EMD_Q, DEL_FREQUENCY, DEL_LATENCY, DEL_PULSE_BUFFER,
                           DEL_PULSES_H, DEL_PULSES_Q, DEL_R0_H, DEL_R0_Q, DEL_RELEASE_TIME_H,
                           DEL_RELEASE_TIME_Q, DEL_PW_MAX, DEL_PW_MIN, DEL_PW_STEP,
                           DELIVERY_COUNTERS, DELIVERY_FLOATS, DELIVERY_INTS, ESTIMATOR_CODES,
                           SEN_ANGLE_BUFFER,
                           SEN_ESTIMATOR, SEN_LATENCY, SEN_LEVANT_L, SEN_LOWPASS_GAIN, SEN_ON,
                           SEN_PERIOD, SEN_RESOLUTION, SEN_SAMPLE_STEPS, SENSOR_FLOATS,
                           SENSOR_INTS, SENSOR_STATE, SST_ANGLE, SST_PREVIOUS, SST_SAMPLES,
                           SST_VELOCITY, SST_Z0, SST_Z1, STIM_CONTRACTION_RATE, STIM_FREQUENCY,
                           STIM_PULSE_ACTIVE, STIM_PULSE_TRAIN, STIM_RELAXATION_RATE,
                           STIM_SATURATION, STIM_SMOOTHSTEP, STIM_THRESHOLD, pack_stimulator)
from fesmj.stimulator import STIM_MAX_CHARGE_PER_PHASE_UC, chemical_rate, recruited_fraction
from fesmj.stimulator.devices import deliverable

__all__ = ["Pipeline", "make_pipeline", "sense", "deliver", "pulse_onset", "control_instant",
           "muscle_rate", "pulse_release", "delayed_inputs", "deliverable_width", "LEVANT_LAMBDA_0",
           "LEVANT_LAMBDA_1"]

#: Levant's first-order robust exact differentiator (Levant 1998, Automatica 34(3):379-384),
#: with the gains lambda_1 = 1.5, lambda_0 = 1.1 of its first order that Levant 2003 (Int J
#: Control 76(9-10):924-941) lists, for a Lipschitz constant L of the second derivative.
LEVANT_LAMBDA_1 = 1.5
LEVANT_LAMBDA_0 = 1.1
#: The charge bound of fesmj's stimulators (uC per phase), as a plain float for compiled code.
MAX_CHARGE_UC = float(STIM_MAX_CHARGE_PER_PHASE_UC)


def pulse_onset(m, h, frequency_hz):
  """Whether step m (>= 0, counted on the device's clock) starts a pulse: m = 0, or the pulse
  index floor(m h f + 1e-9) is new (the 1e-9 keeps m h f at a whole number from rounding down)."""
  if m == 0:
    return True
  return (math.floor(m * h * frequency_hz + 1e-9)
          > math.floor((m - 1) * h * frequency_hz + 1e-9))


def control_instant(n, cps, on_pulses, h, frequency_hz):
  """Whether the controller samples at step n: every ``cps`` steps, or (``on_pulses``) at the
  device's pulse grid, so that each command meets one pulse ``latency`` later."""
  if on_pulses:
    return pulse_onset(n, h, frequency_hz)
  return n % cps == 0


def deliverable_width(value, lo, hi, step):
  """(delivered, clipped) pulse width on a device with range [lo, hi] us and resolution
  ``step`` us: clipped into the range, then rounded to the grid as
  :func:`fesmj.stimulator.devices.deliverable`."""
  clipped = False
  v = value
  if v < lo:
    v, clipped = lo, True
  elif v > hi:
    v, clipped = hi, True
  if step > 0.0:
    v = math.floor(v / step + 0.5) * step
    if v > hi:
      v = math.floor(hi / step) * step
    if v < lo:
      v = math.ceil(lo / step) * step
  return v, clipped


def muscle_rate(current, e, onset, h, device, stim):
  """u_ch (1/s) of a muscle whose pulse (``current`` mA) was delivered at step e (MODEL.md
  section 5): the ideal stimulator's :func:`fesmj.stimulator.chemical_rate` at t = e h; a
  device's pulse train +U_c for ``pulse_active_s`` from the pulse's onset step, else -U_r."""
  u_c, u_r = stim[STIM_CONTRACTION_RATE], stim[STIM_RELAXATION_RATE]
  pulse_train = stim[STIM_PULSE_TRAIN] > 0.5
  if device == 0:
    return chemical_rate(current, e * h, u_c, u_r, pulse_train, stim[STIM_FREQUENCY],
                         stim[STIM_PULSE_ACTIVE])
  if current <= 0.0:
    return -u_r
  if pulse_train and (e - onset) * h >= stim[STIM_PULSE_ACTIVE]:
    return -u_r
  return u_c


def deliver(n, cmd_q, cmd_h, cmd_pw, h, di, df, stim, cmd_buf, pulse_buf, cnt):
  """Step n of the delivery stage (module docstring, 3 and 4) for the command held at step n.

  Returns (u_q, alpha_q, u_h, alpha_h, I_q, I_h, PW): the muscle inputs U and what the device
  delivers at step n (mA, mA, us)."""
  n_cmd, n_pulse = di[DEL_COMMAND_BUFFER], di[DEL_PULSE_BUFFER]
  device = di[DEL_DEVICE]
  j = n % n_cmd
  cmd_buf[j, 0], cmd_buf[j, 1], cmd_buf[j, 2] = cmd_q, cmd_h, cmd_pw
  m = n - di[DEL_LATENCY]
  if m >= 0:
    j = m % n_cmd
    req_q, req_h, req_pw = cmd_buf[j, 0], cmd_buf[j, 1], cmd_buf[j, 2]
  else:
    req_q, req_h, req_pw = 0.0, 0.0, cmd_pw
  if device == 0:
    out_q, out_h, out_pw = req_q, req_h, req_pw
  elif m >= 0 and pulse_onset(m, h, df[DEL_FREQUENCY]):
    out_pw, clip_pw = deliverable_width(req_pw, df[DEL_PW_MIN], df[DEL_PW_MAX], df[DEL_PW_STEP])
    ceiling = df[DEL_CURRENT_MAX]
    charge_ceiling = MAX_CHARGE_UC * 1e3 / out_pw
    if charge_ceiling < ceiling:
      ceiling = charge_ceiling
    out_q, clip_q = deliverable(req_q, ceiling, df[DEL_CURRENT_STEP])
    out_h, clip_h = deliverable(req_h, ceiling, df[DEL_CURRENT_STEP])
    if clip_q or clip_h or clip_pw:
      cnt[CNT_CLIPPED] += 1
    cnt[CNT_PULSES] += 1
    cnt[CNT_LAST_ONSET] = n
  elif cnt[CNT_LAST_ONSET] >= 0:
    j = (n - 1) % n_pulse
    out_q, out_h, out_pw = pulse_buf[j, 0], pulse_buf[j, 1], pulse_buf[j, 2]
  else:  # no pulse yet: nothing delivered, the pulse width shown on the device's grid
    out_pw, clip_pw = deliverable_width(req_pw, df[DEL_PW_MIN], df[DEL_PW_MAX], df[DEL_PW_STEP])
    out_q, out_h = 0.0, 0.0
  j = n % n_pulse
  pulse_buf[j, 0], pulse_buf[j, 1], pulse_buf[j, 2] = out_q, out_h, out_pw
  pulse_buf[j, 3] = cnt[CNT_LAST_ONSET]
  u_q, alpha_q = delayed_inputs(n - di[DEL_EMD_Q], 0, out_pw, h, device, stim, pulse_buf,
                                di[DEL_PULSES_Q], df[DEL_RELEASE_TIME_Q], df[DEL_R0_Q], cnt,
                                CNT_LAST_PULSE_Q)
  u_h, alpha_h = delayed_inputs(n - di[DEL_EMD_H], 1, out_pw, h, device, stim, pulse_buf,
                                di[DEL_PULSES_H], df[DEL_RELEASE_TIME_H], df[DEL_R0_H], cnt,
                                CNT_LAST_PULSE_H)
  return u_q, alpha_q, u_h, alpha_h, out_q, out_h, out_pw


def pulse_release(e, current, onset, h, device, frequency_hz, release_time_s, r0, cnt, slot):
  """The chemical input of a pulse-driven muscle at its step e (1/s): R_i / h in the step a
  pulse i reaches it (a current > 0, at a device's onset or the ideal stimulator's clock
  :func:`pulse_onset`), else 0, so that its release E jumps by R_i over the step
  (:func:`fesmj.plant.muscle.activation_rates`). Ding, Wexler & Binder-Macleod 2003's
  facilitation R_i = 1 + (R0 - 1) exp(-(t_i - t_(i-1)) / tau_c), the first pulse's R 1; the
  step of the last pulse is kept in ``cnt[slot]``. Held over the step, the impulse adds R_i to E
  under MuJoCo's Euler and R_i (1 - h / (2 tau_c)) under RK4 (0.25 % less at 1e-4 s): first
  order in h, the same in MuJoCo and the twin for the same integrator."""
  if e < 0 or current <= 0.0:
    return 0.0
  if device == 0:
    if not pulse_onset(e, h, frequency_hz):
      return 0.0
  elif e != onset:
    return 0.0
  last = cnt[slot]
  facilitation = 1.0
  if last >= 0:
    facilitation = 1.0 + (r0 - 1.0) * math.exp(-(e - last) * h / release_time_s)
  cnt[slot] = e
  return facilitation / h


def delayed_inputs(e, column, out_pw, h, device, stim, pulse_buf, pulsed, release_time_s, r0,
                   cnt, slot):
  """(u, alpha) of one muscle from the pulse delivered at step e (its step n minus its EMD;
  ``column`` 0 quadriceps, 1 hamstrings of ``pulse_buf``): nothing before the first step, the
  pulse width then ``out_pw``. u is the binary u_ch (:func:`muscle_rate`), or for a
  pulse-driven muscle (``pulsed``) its pulses' release (:func:`pulse_release`)."""
  cur, pw, onset = 0.0, out_pw, -1.0
  if e >= 0:
    j = e % pulse_buf.shape[0]
    cur, pw, onset = pulse_buf[j, column], pulse_buf[j, 2], pulse_buf[j, 3]
  if pulsed:
    u = pulse_release(e, cur, onset, h, device, stim[STIM_FREQUENCY], release_time_s, r0, cnt,
                      slot)
  else:
    u = muscle_rate(cur, e, onset, h, device, stim)
  return (u, recruited_fraction(cur, pw, stim[STIM_THRESHOLD], stim[STIM_SATURATION],
                                stim[STIM_SMOOTHSTEP] > 0.5))


def sense(n, theta, omega, si, sf, angle_buf, sst, noise):
  """Step n of the sensor (module docstring, 1): (measured angle rad, velocity estimate rad/s)
  held since the last sample; the ideal sensor's (theta, omega)."""
  if si[SEN_ON] == 0:
    return theta, omega
  n_buf = si[SEN_ANGLE_BUFFER]
  angle_buf[n % n_buf] = theta
  if n % si[SEN_SAMPLE_STEPS] == 0:
    m = n - si[SEN_LATENCY]
    seen = angle_buf[m % n_buf] if m >= 0 else angle_buf[0]
    k = int(sst[SST_SAMPLES])
    measured = seen + noise[k]
    resolution = sf[SEN_RESOLUTION]
    if resolution > 0.0:
      measured = resolution * math.floor(measured / resolution + 0.5)
    period = sf[SEN_PERIOD]
    estimator = si[SEN_ESTIMATOR]
    if k == 0:
      sst[SST_PREVIOUS], sst[SST_Z0], sst[SST_Z1], sst[SST_VELOCITY] = measured, measured, 0.0, 0.0
    difference = (measured - sst[SST_PREVIOUS]) / period
    if estimator == 0:
      velocity = difference
    elif estimator == 1:
      velocity = sst[SST_VELOCITY] + sf[SEN_LOWPASS_GAIN] * (difference - sst[SST_VELOCITY])
    else:
      lipschitz = sf[SEN_LEVANT_L]
      err = sst[SST_Z0] - measured
      sign = 1.0 if err > 0.0 else (-1.0 if err < 0.0 else 0.0)
      root = math.sqrt(lipschitz * abs(err))
      z1 = sst[SST_Z1]
      sst[SST_Z0] = sst[SST_Z0] + period * (z1 - LEVANT_LAMBDA_1 * root * sign)
      sst[SST_Z1] = z1 - period * LEVANT_LAMBDA_0 * lipschitz * sign
      velocity = sst[SST_Z1]
    sst[SST_ANGLE], sst[SST_VELOCITY], sst[SST_PREVIOUS] = measured, velocity, measured
    sst[SST_SAMPLES] = k + 1
  return sst[SST_ANGLE], sst[SST_VELOCITY]


@dataclasses.dataclass
class Pipeline:
  """The arrays of one run's sensor and delivery stages (module docstring), fresh per run; the
  Python loop and the compiled loop take the same ones. ``clipped_commands`` and ``pulses``
  read the counters after the run."""

  di: np.ndarray
  df: np.ndarray
  stim: np.ndarray
  cmd_buf: np.ndarray
  pulse_buf: np.ndarray
  cnt: np.ndarray
  si: np.ndarray
  sf: np.ndarray
  angle_buf: np.ndarray
  sst: np.ndarray
  noise: np.ndarray
  control_period_steps: int
  frequency_hz: float

  @property
  def on_pulses(self) -> bool:
    return bool(self.di[DEL_CONTROL_ON_PULSES])

  @property
  def device(self) -> bool:
    return bool(self.di[DEL_DEVICE])

  @property
  def trivial(self) -> bool:
    """The ideal loop: ideal stimulator and sensor, no latency, no EMD (every stage is the
    identity)."""
    return not (self.device or self.si[SEN_ON] or self.di[DEL_LATENCY] or self.di[DEL_EMD_Q]
                or self.di[DEL_EMD_H])

  @property
  def clipped_commands(self) -> int:
    return int(self.cnt[CNT_CLIPPED])

  @property
  def pulses(self) -> int:
    return int(self.cnt[CNT_PULSES])

  def control_steps(self, n_steps: int, h: float) -> np.ndarray:
    """(n_samples,) the steps at which the controller samples (:func:`control_instant`,
    vectorised with the same floating-point operations)."""
    if not self.on_pulses:
      return np.arange(0, n_steps, self.control_period_steps)
    m = np.arange(n_steps)
    index = np.floor(m * h * self.frequency_hz + 1e-9)
    onset = np.empty(n_steps, dtype=bool)
    onset[0] = True
    onset[1:] = index[1:] > index[:-1]
    return np.flatnonzero(onset)


def check_pulse_driven(plant_params, stim) -> None:
  """Refuses a pulse-driven muscle (``activation.model`` ding2003) without pulses to drive it:
  its calcium follows the pulses, so the stimulator must run in pulse-train mode."""
  from fesmj.errors import InputError
  for name in ("quadriceps", "hamstrings"):
    if (getattr(plant_params, name).activation.pulse_driven
        and stim.mode.value != "pulse_train"):
      raise InputError("stim.mode", stim.mode.value,
                       f"pulse_train with {name}.activation.model=ding2003 (its calcium "
                       "follows each pulse)")


def make_pipeline(plant_params, stim, sensor, *, timestep_s: float, n_steps: int,
                  control_period_steps: int | None, seed: int | None,
                  budget_s: float = 0.0) -> Pipeline:
  """The arrays of one run (``control_period_steps`` None: the controller samples at the
  device's pulse onsets, which needs a device; ``budget_s`` the controller's computation
  budget, s, delaying each command before the device's latency, module docstring 3)."""
  from fesmj.errors import InputError
  from fesmj.sensors import latency_steps, sample_steps, sensor_noise
  h = timestep_s
  profile = stim.profile
  if control_period_steps is None and profile is None:
    raise InputError("control_period_steps", None, "an integer >= 1 with the ideal stimulator "
                     "(only a device has pulse onsets to sample at)")
  if not (isinstance(budget_s, (int, float)) and math.isfinite(budget_s) and budget_s >= 0.0):
    raise InputError("ctrl.budget_s", budget_s, "a finite computation budget >= 0 s")
  lat = latency_steps(stim.command_latency_s, h) + latency_steps(budget_s, h)
  emd_q = latency_steps(plant_params.quadriceps.electromechanical_delay_s, h)
  emd_h = latency_steps(plant_params.hamstrings.electromechanical_delay_s, h)
  check_pulse_driven(plant_params, stim)
  act_q, act_h = plant_params.quadriceps.activation, plant_params.hamstrings.activation
  ints = dict(device=int(profile is not None), latency_steps=lat, emd_q_steps=emd_q,
              emd_h_steps=emd_h, command_buffer=lat + 1, pulse_buffer=max(emd_q, emd_h) + 1,
              control_on_pulses=int(control_period_steps is None),
              pulses_q=int(act_q.pulse_driven), pulses_h=int(act_h.pulse_driven))
  floats = dict(current_max_ma=stim.max_current_ma, current_step_ma=0.0,
                pulse_width_min_us=0.0, pulse_width_max_us=0.0, pulse_width_step_us=0.0,
                frequency_hz=stim.frequency_hz, release_time_q_s=act_q.release_time_s,
                release_time_h_s=act_h.release_time_s, r0_q=act_q.r0, r0_h=act_h.r0)
  if profile is not None:
    floats.update(current_max_ma=min(profile.current_max_ma, stim.max_current_ma),
                  current_step_ma=profile.current_step_ma,
                  pulse_width_min_us=profile.pulse_width_min_us,
                  pulse_width_max_us=profile.pulse_width_max_us,
                  pulse_width_step_us=profile.pulse_width_step_us)
  s_steps = sample_steps(sensor, h)
  s_lat = 0 if sensor.ideal else latency_steps(sensor.latency_s, h)
  period = s_steps * h
  s_ints = dict(sensor=int(not sensor.ideal), sample_steps=s_steps, latency_steps=s_lat,
                angle_buffer=s_lat + 1,
                estimator=ESTIMATOR_CODES.index(sensor.estimator.value))
  s_floats = dict(resolution_rad=math.radians(sensor.resolution_deg),
                  lowpass_gain=1.0 - math.exp(-2.0 * math.pi * sensor.lowpass_cutoff_hz * period),
                  levant_lipschitz=sensor.levant_lipschitz_rad_s2, sample_period_s=period)
  n_samples = (n_steps - 1) // s_steps + 2
  counters = dict(last_onset_step=-1, clipped_commands=0, pulses=0, last_pulse_q=-1,
                  last_pulse_h=-1)
  return Pipeline(
      di=np.array([ints[k] for k in DELIVERY_INTS], dtype=np.int64),
      df=np.array([floats[k] for k in DELIVERY_FLOATS], dtype=float),
      stim=np.array(pack_stimulator(stim), dtype=float),
      cmd_buf=np.zeros((lat + 1, 3)), pulse_buf=np.zeros((ints["pulse_buffer"], 4)),
      cnt=np.array([counters[k] for k in DELIVERY_COUNTERS], dtype=np.int64),
      si=np.array([s_ints[k] for k in SENSOR_INTS], dtype=np.int64),
      sf=np.array([s_floats[k] for k in SENSOR_FLOATS], dtype=float),
      angle_buf=np.zeros(s_lat + 1), sst=np.zeros(len(SENSOR_STATE)),
      noise=sensor_noise(sensor, n_samples, seed, period),
      control_period_steps=1 if control_period_steps is None else int(control_period_steps),
      frequency_hz=float(stim.frequency_hz))
