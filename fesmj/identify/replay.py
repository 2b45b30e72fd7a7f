"""What the model predicts a recording measured: its delivered stimulation replayed on a knee.

* A free knee (``angle_deg``): :func:`fesmj.loop.simulate.simulate` runs the recording's
  stimulation, held from sample to sample (a command source that returns each sample's
  currents and pulse width at the control instants, every sample a whole number of physics
  steps), from rest at the recording's initial angle, on the MuJoCo model (the compiled muscle
  callback, the default) or on the analytic twin (``backend="analytic"``); the prediction is the
  true knee angle at the sample times (the recording's noise is the sensor's).
* An isometric knee (``torque_nm``): the knee is held at ``knee_angle_deg``, so each muscle's
  length is constant; each muscle's contractile element is integrated by
  :func:`fesmj.validation.isometric.isometric_force` (the twin's muscle law with dL/dt = 0, RK4,
  compiled) under the inputs the simulator's own delivery stage gives the stimulation
  (:func:`fesmj.loop.delivery.deliver`: recruitment, chemical input, electromechanical delay).
  The torque is r F_q - d_h(theta) F_h (tension only, MODEL.md sections 2 and 4): the MJCF
  knee cannot be locked without changing the model, so both backends use this path.

The recording's stimulation is what was delivered, so it is replayed on the ideal stimulator
(no device grid, no command latency: those made the delivered values, they do not act again).
:func:`check_recording` refuses a recording whose angles the knee cannot have: an initial or
isometric angle outside the joint range, a measured angle more than :data:`ANGLE_MARGIN_DEG`
beyond it.

May use: :mod:`fesmj.loop`, :mod:`fesmj.plant`, :mod:`fesmj.stimulator`, :mod:`fesmj.sensors`,
:mod:`fesmj.twin`, :mod:`fesmj.validation`, :mod:`fesmj.config`, :mod:`fesmj.jit`, numpy.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from fesmj.errors import InputError
from fesmj.loop.delivery import deliver

__all__ = ["sample_steps", "predict", "check_recording", "BACKENDS", "ANGLE_MARGIN_DEG"]

#: The backends a free-knee recording can be replayed on.
BACKENDS = ("mujoco", "analytic")
#: How far (deg) a measured angle may lie beyond the joint range [choice]: a goniometer's noise
#: (0.2 deg) and a few degrees of misplacement, far below an angle written in the wrong unit or
#: a knee turned over.
ANGLE_MARGIN_DEG = 10.0
#: The largest knee moment (N m) a recording's torque column may hold [choice]: about three
#: times the strongest knee extension moments measured in adults (peak isometric and isokinetic
#: moments of strong subjects lie near 250-350 N m), so any real measurement passes while a
#: column written in N cm or N mm, or a load cell's raw counts, is refused.
MAX_TORQUE_NM = 1000.0


def check_recording(recording, config, *, measured: bool = True) -> None:
  """Raises InputError unless the knee of ``config`` can have ``recording``'s angles: a free
  knee's initial angle and an isometric knee's angle within the joint range, and (``measured``)
  every measured angle within :data:`ANGLE_MARGIN_DEG` of it, every measured torque within
  :data:`MAX_TORQUE_NM`."""
  lo, hi = config.plant.joint.range_min_deg, config.plant.joint.range_max_deg
  if recording.kind == "free" and not lo <= recording.initial_angle_deg <= hi:
    raise InputError(f"{recording.name} initial_angle_deg", recording.initial_angle_deg,
                     f"within the joint range [{lo:g}, {hi:g}] deg")
  if recording.kind == "isometric" and not lo <= recording.knee_angle_deg <= hi:
    raise InputError(f"{recording.name} knee_angle_deg", recording.knee_angle_deg,
                     f"within the joint range [{lo:g}, {hi:g}] deg")
  torque = recording.measured.get("torque_nm") if measured else None
  if torque is not None and (np.abs(torque) > MAX_TORQUE_NM).any():
    k = int(np.argmax(np.abs(torque) > MAX_TORQUE_NM))
    raise InputError(f"{recording.name} torque_nm at t={recording.time_s[k]:g} s",
                     float(torque[k]), f"a knee moment within +-{MAX_TORQUE_NM:g} N m (about "
                     "three times the strongest measured; is the column in N m?)")
  angle = recording.measured.get("angle_deg") if measured else None
  if angle is not None:
    outside = (angle < lo - ANGLE_MARGIN_DEG) | (angle > hi + ANGLE_MARGIN_DEG)
    if outside.any():
      k = int(np.argmax(outside))
      raise InputError(f"{recording.name} angle_deg at t={recording.time_s[k]:g} s",
                       float(angle[k]), f"a knee angle within {ANGLE_MARGIN_DEG:g} deg of the "
                       f"joint range [{lo:g}, {hi:g}] deg")


def sample_steps(recording, timestep_s: float) -> np.ndarray:
  """(N,) the physics step of each sample (from the first); raises InputError unless every
  sample lies on a whole number of steps (1e-6 of a step)."""
  elapsed = (recording.time_s - recording.time_s[0]) / timestep_s
  steps = np.round(elapsed).astype(np.int64)
  off = np.abs(elapsed - steps)
  if off.max() > 1e-6:
    bad = int(np.argmax(off))
    raise InputError(f"{recording.name} time_s", float(recording.time_s[bad]),
                     f"sample times on whole physics steps of {timestep_s:g} s from the first "
                     "sample (choose --timestep-s to divide the sample period)")
  return steps


def _commands(recording):
  from fesmj.stimulator import StimulationCommand
  return [StimulationCommand(float(q), float(h), float(pw)) for q, h, pw in
          zip(recording.current_q_ma, recording.current_h_ma, recording.pulse_width_us)]


def predict(recording, config, *, backend: str = "mujoco") -> dict[str, np.ndarray]:
  """{column: (N,) predicted values} of what ``recording`` measured (``angle_deg`` of a free
  knee, ``torque_nm`` of an isometric one), on the knee and stimulator of ``config``
  (:class:`fesmj.config.RunConfig`; its solver's timestep is the physics step)."""
  if backend not in BACKENDS:
    raise InputError("--backend", backend, f"one of {', '.join(BACKENDS)}")
  check_recording(recording, config, measured=False)  # (a protocol's truth has no measurement)
  _check_replay_length(recording, config)
  if recording.kind == "free":
    return {"angle_deg": _free_angle(recording, config, backend)}
  return {"torque_nm": _isometric_torque(recording, config)}


def _check_replay_length(recording, config) -> None:
  """Refuses a replay of more than :data:`fesmj.loop.results.MAX_PHYSICS_STEPS` physics steps
  (the isometric one, like a free knee's, makes arrays of one row per step) before any is made,
  naming ``--timestep-s`` when it was chosen, else the recording's last sample time."""
  from fesmj.loop.results import steps_for
  h = config.solver.timestep_s or 1e-4  # the MJCF's step by default
  span = float(recording.time_s[-1] - recording.time_s[0])
  if span > 0:
    steps_for(span, h, blame=("timestep_s", h) if config.solver.timestep_s is not None else
              (f"{recording.name} time_s (last sample)", float(recording.time_s[-1])))


def _free_angle(recording, config, backend: str) -> np.ndarray:
  from fesmj.loop.simulate import KneeState, simulate
  plant = config.load_plant()
  h = plant.timestep_s
  steps = sample_steps(recording, h)
  every = int(np.gcd.reduce(np.diff(steps)))
  commands = _commands(recording)

  def source(time_s: float, angle_rad: float, velocity_rad_s: float):
    del angle_rad, velocity_rad_s
    n = int(round(time_s / h))
    return commands[int(np.searchsorted(steps, n, side="right")) - 1]

  sim = simulate(plant, config.stimulation, source, duration_s=float(steps[-1]) * h,
                 backend=backend, control_period_steps=every, record_every=every,
                 initial=KneeState(angle_rad=math.radians(recording.initial_angle_deg)))
  return sim.angle_deg[steps // every]


def _deliver_all(i_q, i_h, pw, h, di, df, stim, cmd_buf, pulse_buf, cnt, out):
  """The delivery stage over every step: out[k] = U at step k (u_q, alpha_q, u_h, alpha_h)."""
  for k in range(out.shape[0]):
    u = deliver(k, i_q[k], i_h[k], pw[k], h, di, df, stim, cmd_buf, pulse_buf, cnt)
    out[k, 0], out[k, 1], out[k, 2], out[k, 3] = u[0], u[1], u[2], u[3]


@functools.cache
def _delivery_loop():
  """:func:`_deliver_all` compiled around the compiled loop's own ``deliver`` (the same source,
  :mod:`fesmj.loop.fast_kernel`), once per process."""
  from fesmj.jit import compile_function
  from fesmj.loop import fast_kernel
  return compile_function(_deliver_all, deliver=fast_kernel.deliver)


def _isometric_torque(recording, config) -> np.ndarray:
  from fesmj.loop.delivery import make_pipeline
  from fesmj.sensors import SensorParams
  from fesmj.twin.analytic import hamstrings_moment_arm
  from fesmj.validation.isometric import isometric_force
  params, stim = config.plant, config.stimulation
  h = config.solver.timestep_s or 1e-4
  steps = sample_steps(recording, h)
  n = int(steps[-1]) + 1
  pipe = make_pipeline(params, stim, SensorParams(), timestep_s=h, n_steps=n,
                       control_period_steps=1, seed=0)
  which = np.searchsorted(steps, np.arange(n), side="right") - 1
  i_q = recording.current_q_ma[which]
  i_h = recording.current_h_ma[which]
  pw = recording.pulse_width_us[which]
  inputs = np.empty((n, 4))
  _delivery_loop()(np.ascontiguousarray(i_q), np.ascontiguousarray(i_h),
                   np.ascontiguousarray(pw), h, pipe.di, pipe.df, pipe.stim, pipe.cmd_buf,
                   pipe.pulse_buf, pipe.cnt, inputs)
  force_q, _ = isometric_force(params.quadriceps, inputs[:, 0], inputs[:, 1], h)
  force_h, _ = isometric_force(params.hamstrings, inputs[:, 2], inputs[:, 3], h)
  arm_h = hamstrings_moment_arm(math.radians(recording.knee_angle_deg), params.geometry)
  torque = (params.geometry.pulley_radius_m * np.maximum(force_q, 0.0)
            - arm_h * np.maximum(force_h, 0.0))
  return torque[steps]
