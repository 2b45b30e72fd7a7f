"""One episode of one knee of an environment, without Gymnasium (:class:`Episode`): its delivery
and sensor stages, the action's mapping onto the stimulator, the observation, the reward, the
termination and the metrics (options: :mod:`fesmj.envs.options`; plant and reference:
:mod:`fesmj.envs.task`). :mod:`fesmj.envs.knee` (one knee on its own ``MjData``) and
:mod:`fesmj.envs.vector` (N knees on ``mujoco.batch``) differ only in who steps MuJoCo
(:mod:`fesmj.envs.kernel`).

Conventions at the boundary (angles in radians, knee flexion positive, 0 = full extension):

- action (n_action,) in [-1, 1]: the quadriceps and hamstrings currents, I = (a + 1)/2 I_top,
  I_top the largest current the stimulator delivers at the pulse width (the device's ceiling and
  the charge bound, :func:`fesmj.loop.delivery.deliver`); with ``pulse_width_action`` a third
  entry, PW = PW_lo + (a + 1)/2 (PW_hi - PW_lo) on the device's range. Entries outside [-1, 1]
  are clipped and counted (``info["clipped_actions"]``); a NaN or infinite entry is an
  :class:`~fesmj.errors.InputError`.
- observation (n_obs,) float64: the sensor's measured angle (rad) and velocity estimate (rad/s)
  (:mod:`fesmj.sensors`), the reference angle now and at the next ``preview`` control instants
  (rad); with ``observe_state`` also the fitness mu and the force over F0 of each muscle, and
  the true angle and velocity. Each entry is clipped into the finite bounds of
  :meth:`KneeTask.observation_bounds` (a noisy measurement can leave the joint range).
- reward in [0, 1] per env step: exp(-(e / sigma)^2) (1 - w c), e the RMS tracking error (deg)
  over the physics steps of the env step (true angle), sigma ``error_scale_deg``, c in [0, 1]
  the delivered charge over the most the stimulator can deliver in that time (both muscles at
  I_top and the largest pulse width), w ``charge_weight`` in [0, 1] [choice: a Gaussian of the
  error, as MyoSuite's pose reward, and a linear charge cost, fesmj's fatigue proxy].
- terminated when the knee angle leaves the joint range at any physics step of the env step
  (``info["left_range"]``: the first such step's time and angle) or the simulation diverges
  (``info["diverged"]``: the time and the last finite state); truncated when the scenario's
  reference ends.

May use: :mod:`fesmj.envs.kernel`, :mod:`fesmj.envs.task`, :mod:`fesmj.errors`,
:mod:`fesmj.layouts`, :mod:`fesmj.loop`, :mod:`fesmj.metrics`, :mod:`fesmj.plant`, numpy.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from fesmj.errors import InputError
from fesmj.layouts import CNT_CLIPPED, CNT_PULSES

__all__ = ["Episode"]


class Episode:
  """One episode of one knee: the delivery and sensor stages' arrays (a fresh
  :class:`fesmj.loop.delivery.Pipeline`), the env-step clock, the log, the counters."""

  def __init__(self, task, plant, stim, values: dict[str, float], noise_seed: int):
    from fesmj.loop.delivery import make_pipeline
    self.task = task
    self.plant, self.values, self.noise_seed = plant, values, noise_seed
    self.pipe = make_pipeline(self.plant.params, stim, task.config.sensor, timestep_s=task.h,
                              n_steps=task.n_total,
                              control_period_steps=task.control_period_steps, seed=noise_seed)
    self.stim = stim
    bounds = np.append(self.pipe.control_steps(task.n_total, task.h), task.n_total)
    self.bounds = [int(b) for b in bounds]  # env step k: physics steps [bounds[k], bounds[k+1])
    self.n_env_steps = len(self.bounds) - 1
    # The reference at the control instants, padded with its last value for the preview.
    self.ref_at_bounds = np.append(task.ref[bounds], [task.ref[bounds[-1]]] * task.options.preview)
    self.k = 0  # env steps taken
    self.log = np.zeros((task.n_total + 1, 4))
    self.sq_error = 0.0  # sum of squared errors over the physics steps so far (rad^2)
    self.worst_error = 0.0
    self.clipped_actions = 0
    self.charge = 0.0  # mA us summed over physics steps
    self.measured = (0.0, 0.0)
    self.done = False
    longest = int(np.diff(bounds).max())
    self.control = np.zeros((longest, task.nc))
    self.delivered = np.zeros((longest, 3))
    self.records = np.zeros((longest, task.nrec))
    #: kernel results of the last env step (fesmj.envs.kernel.segment_sense): charge, steps
    #: done, measured angle and velocity, sum of squared errors, largest |error|, least and
    #: largest angle, and the angle, delivered stimulation and reference after the last step
    self.res = np.zeros(13)
    self._obs = np.zeros(task.n_obs)

  # --- before the physics -------------------------------------------------------------------
  def start(self, state: np.ndarray) -> None:
    """The sensor at step 0 (``state`` the record layout of the initial state)."""
    from fesmj.loop.delivery import sense  # the kernels' function, run once in Python
    p, t = self.pipe, self.task
    self.log[0, 0] = state[t.c_theta]
    self.measured = sense(0, state[t.c_theta], state[t.c_omega], p.si, p.sf,
                                  p.angle_buf, p.sst, p.noise)
    self.res[2], self.res[3] = self.measured

  @property
  def segment(self) -> tuple[int, int]:
    """(first physics step, number of steps) of the next env step."""
    k = self.k
    return self.bounds[k], self.bounds[k + 1] - self.bounds[k]

  def command(self, action) -> tuple[float, float, float]:
    """(I_q mA, I_h mA, PW us) of an action (module docstring), counting clipped entries."""
    t = self.task
    try:
      values = action.tolist() if isinstance(action, np.ndarray) else [float(v) for v in action]
      ok = len(values) == t.n_action and all(math.isfinite(v) for v in values)
    except (TypeError, ValueError):
      ok = False
    if not ok:
      raise InputError("action", action, f"{t.n_action} finite numbers in [-1, 1] (quadriceps, "
                       "hamstrings" + (", pulse width)" if t.n_action == 3 else ")")
                       + "; a NaN or infinite action is not a stimulation")
    clipped = [v if -1.0 <= v <= 1.0 else (1.0 if v > 1.0 else -1.0) for v in values]
    if clipped != values:
      self.clipped_actions += 1
    lo, hi = t.pw_range
    pw = lo + 0.5 * (clipped[2] + 1.0) * (hi - lo) if t.n_action == 3 else lo
    top = t.current_top(pw)
    return 0.5 * (clipped[0] + 1.0) * top, 0.5 * (clipped[1] + 1.0) * top, pw

  # --- after the physics --------------------------------------------------------------------
  def finish(self, records: np.ndarray | None = None) -> tuple[np.ndarray, float, bool, bool,
                                                               dict[str, Any]]:
    """(observation, reward, terminated, truncated, info) of the env step whose kernels have
    run (``records``, default ``self.records``; ``self.res``, read once as Python floats)."""
    t = self.task
    (charge, good, m_angle, m_velocity, sq, worst, least, largest, theta, i_q, i_h, pw,
     ref_now) = self.res.tolist()
    n_ok = int(good)
    n0, nstep = self.segment
    self.measured = (m_angle, m_velocity)
    self.sq_error += sq
    if worst > self.worst_error:
      self.worst_error = worst
    self.charge += charge
    self.k += 1
    lo, hi = t.range_rad
    info: dict[str, Any] = {}
    terminated = False
    if n_ok < nstep or not (lo <= least and largest <= hi):
      records = self.records if records is None else records
      terminated = True
      if n_ok < nstep:
        info["diverged"] = dict(time_s=(n0 + n_ok + 1) * t.h,  # and the last finite state
                                state=self.state_of(records[max(n_ok - 1, 0)]))
      else:  # the first physics step of the env step outside the range
        angles = records[:n_ok, t.c_theta]
        first = int(np.flatnonzero((angles < lo) | (angles > hi))[0])
        info["left_range"] = dict(time_s=float(records[first, 0]),
                                  angle_deg=math.degrees(angles[first]))
    truncated = not terminated and self.k >= self.n_env_steps
    e_deg = math.degrees(math.sqrt(sq / n_ok)) if n_ok else 0.0
    c = charge / (nstep * t.top_charge) if t.top_charge > 0 else 0.0
    options = t.options
    reward = (math.exp(-(e_deg / options.error_scale_deg) ** 2)
              * (1.0 - options.charge_weight * min(c, 1.0)))
    n_now = n0 + n_ok
    cnt = self.pipe.cnt
    info.update(time_s=n_now * t.h, error_deg=math.degrees(theta - ref_now),
                current_ma=(i_q, i_h), pulse_width_us=pw, clipped_actions=self.clipped_actions,
                clipped_commands=int(cnt[CNT_CLIPPED]), pulses=int(cnt[CNT_PULSES]))
    self.done = terminated or truncated
    if self.done:
      info["metrics"] = self.metrics(n_now)
    record = None
    if options.observe_state:
      records = self.records if records is None else records
      record = records[max(n_ok - 1, 0)]
    return self.observation(record, ref_now), reward, terminated, truncated, info

  def state_of(self, record: np.ndarray) -> dict[str, float]:
    """The knee state of a record, by name (:data:`fesmj.layouts.STATE_NAMES`' quantities)."""
    from fesmj.plant.params import ACT_FATIGUE, ACT_FORCE, ACT_STIFFNESS
    t = self.task
    aq, ah = (t.c_act + a for a in self.plant.act_adr)
    return dict(theta=float(record[t.c_theta]), omega=float(record[t.c_omega]),
                k_q=float(record[aq + ACT_STIFFNESS]), k_h=float(record[ah + ACT_STIFFNESS]),
                F_q=float(record[aq + ACT_FORCE]), F_h=float(record[ah + ACT_FORCE]),
                phi_q=float(record[aq + ACT_FATIGUE]), phi_h=float(record[ah + ACT_FATIGUE]))

  def observation(self, record: np.ndarray | None, ref_now: float) -> np.ndarray:
    """The observation now (module docstring), clipped into its box: ``ref_now`` the reference
    angle (rad), ``record`` the state's record (read with ``observe_state`` only)."""
    t = self.task
    obs = self._obs
    obs[0], obs[1], obs[2] = self.measured[0], self.measured[1], ref_now
    preview = t.options.preview
    k = min(self.k, self.n_env_steps)
    obs[3:3 + preview] = self.ref_at_bounds[k + 1:k + 1 + preview]
    if t.options.observe_state:
      from fesmj.plant.params import ACT_FATIGUE, ACT_FORCE
      aq, ah = (t.c_act + a for a in self.plant.act_adr)
      params = self.plant.params
      obs[3 + preview:] = (1.0 - record[aq + ACT_FATIGUE], 1.0 - record[ah + ACT_FATIGUE],
                           record[aq + ACT_FORCE] / params.quadriceps.max_force_n,
                           record[ah + ACT_FORCE] / params.hamstrings.max_force_n,
                           record[t.c_theta], record[t.c_omega])
    out = np.maximum(obs, t.obs_low)
    return np.minimum(out, t.obs_high, out=out)

  def metrics(self, n_now: int) -> dict[str, Any]:
    """The run metrics fesmj computes (:func:`fesmj.metrics.tracking_metrics`) over the
    episode so far (degrees; the last row repeats the last delivered pulse)."""
    from fesmj.metrics import tracking_metrics
    t = self.task
    rows = self.log[:n_now + 1].copy()
    if n_now > 0:
      rows[n_now, 1:] = rows[n_now - 1, 1:]
    time_s = np.arange(n_now + 1) * t.h
    out = tracking_metrics(time_s, np.degrees(rows[:, 0]), np.degrees(t.ref[:n_now + 1]),
                           rows[:, 1:3], rows[:, 3],
                           step_times_s=[s for s in t.scenario.step_times_s()
                                         if s < time_s[-1]],
                           frequency_hz=self.stim.frequency_hz,
                           evaluation_start_s=t.scenario.evaluation_start_s)
    out.update(clipped_actions=self.clipped_actions, clipped_commands=self.pipe.clipped_commands,
               pulses=self.pipe.pulses, env_steps=self.k)
    return out

  # --- snapshots (pickling) -----------------------------------------------------------------
  def snapshot(self) -> dict[str, Any]:
    p = self.pipe
    return dict(values=dict(self.values), noise_seed=self.noise_seed, k=self.k,
                log=self.log.copy(), sq_error=self.sq_error,
                worst_error=self.worst_error, clipped_actions=self.clipped_actions,
                charge=self.charge, measured=tuple(self.measured), done=self.done,
                res=self.res.copy(),
                pipe={f.name: (getattr(p, f.name).copy()
                               if isinstance(getattr(p, f.name), np.ndarray)
                               else getattr(p, f.name)) for f in dataclasses.fields(p)})

  def restore(self, snap: dict[str, Any]) -> None:
    for key in ("k", "sq_error", "worst_error", "clipped_actions", "charge", "measured", "done"):
      setattr(self, key, snap[key])
    self.log[...] = snap["log"]
    self.res[...] = snap["res"]
    for name, value in snap["pipe"].items():
      current = getattr(self.pipe, name)
      if isinstance(current, np.ndarray):
        current[...] = value
