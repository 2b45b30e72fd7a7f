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
  are clipped and counted (``info["clipped_actions"]``); a NaN or infinite entry, and anything
  but real numbers (a string, bytes, a dict or set, booleans) is an
  :class:`~fesmj.errors.InputError` naming the action.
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
- terminated when the simulation diverges (``info["diverged"]``: the time and the last finite
  state) or, with the opt-in ``safety_range_deg``, when the knee angle leaves that range at any
  physics step of the env step (``info["left_range"]``: the first such step's time and angle);
  truncated when the scenario's reference ends. Reaching the joint's stop does not terminate:
  MuJoCo's joint limit holds the knee there, a normal state of a knee.

May use: :mod:`fesmj.envs.kernel`, :mod:`fesmj.envs.task`, :mod:`fesmj.errors`,
:mod:`fesmj.layouts`, :mod:`fesmj.loop`, :mod:`fesmj.metrics`, :mod:`fesmj.plant`,
:mod:`fesmj.sensors`, numpy.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping, Set as AbstractSet
from typing import Any

import numpy as np

from fesmj.envs.kernel import command, conclude, observe
from fesmj.errors import InputError
from fesmj.layouts import (STATE_NAMES, SEN_PERIOD, EF_CHARGE_BOUND, EF_CHARGE_WEIGHT,
                           EF_CURRENT_CEILING, EF_ERROR_SCALE, EF_MAX_FORCE_H, EF_MAX_FORCE_Q,
                           EF_PW_HIGH, EF_PW_LOW, EF_RANGE_HIGH, EF_RANGE_LOW, EF_TOP_CHARGE,
                           EI_ACT_H, EI_ACT_Q, EI_ANGLE, EI_N_ACTION, EI_N_ENV_STEPS,
                           EI_OBSERVE_STATE, EI_PREVIEW, EI_VELOCITY, ENV_DIVERGED, ENV_FLOATS,
                           ENV_INTS, ENV_RUNNING, N_ENV_RESULTS, RES_ACTION_CLIPPED,
                           RES_ANGLE_MEASURED, RES_CLIPPED_ACTIONS, RES_CLIPPED_COMMANDS,
                           RES_CURRENT_H, RES_CURRENT_Q, RES_ERROR_DEG, RES_GOOD,
                           RES_PULSE_WIDTH, RES_PULSES, RES_REWARD, RES_STATUS, RES_TIME,
                           RES_TOTAL_CHARGE, RES_TOTAL_LARGEST_ERROR, RES_TOTAL_SQUARED_ERROR,
                           RES_VELOCITY_ESTIMATED)

__all__ = ["Episode", "RENEWED_ARRAYS"]

#: The episode's own arrays that its steps write (the pipeline's are found by type), restored by
#: :meth:`Episode.renew`.
RENEWED_ARRAYS = ("log", "control", "delivered", "records", "res", "obs")


class Episode:
  """One episode of one knee: the delivery and sensor stages' arrays (a fresh
  :class:`fesmj.loop.delivery.Pipeline`), the env-step clock, the log, the counters."""

  def __init__(self, task, plant, stim, values: dict[str, float], noise_seed: int):
    from fesmj.loop.delivery import make_pipeline
    self.task = task
    self.plant, self.values, self.noise_seed = plant, values, noise_seed
    self.pipe = make_pipeline(self.plant.params, stim, task.config.sensor, timestep_s=task.h,
                              n_steps=task.n_total, control_period_steps=task.control_period_steps,
                              seed=noise_seed, budget_s=task.options.budget_s)
    self.stim = stim
    bounds = np.append(self.pipe.control_steps(task.n_total, task.h), task.n_total)
    self.bounds = [int(b) for b in bounds]  # env step k: physics steps [bounds[k], bounds[k+1])
    self.n_env_steps = len(self.bounds) - 1
    # The reference at the control instants, padded with its last value for the preview.
    self.ref_at_bounds = np.append(task.ref[bounds], [task.ref[bounds[-1]]] * task.options.preview)
    self.k = 0  # env steps taken
    self.log = np.zeros((task.n_total + 1, 4))
    self.done = False
    longest = int(np.diff(bounds).max())
    self.control = np.zeros((longest, task.nc))
    self.delivered = np.zeros((longest, 3))
    self.records = np.zeros((longest, task.nrec))
    #: the kernels' results of the last env step (fesmj.layouts.ENV_RESULTS)
    self.res = np.zeros(N_ENV_RESULTS)
    self.obs = np.zeros(task.n_obs)  # the kernels' observation (a copy is returned)
    self.bounds_array = np.asarray(bounds, dtype=np.int64)
    self.floats, self.ints = self._kernel_parameters()

  @property
  def task_arrays(self) -> tuple[np.ndarray, ...]:
    """(ref_at_bounds, floats, ints, obs_low, obs_high), as the kernels' observation reads
    them (:func:`fesmj.envs.kernel.observe`; after :meth:`pack`, views into its buffers)."""
    return self.ref_at_bounds, self.floats, self.ints, self.task.obs_low, self.task.obs_high

  def _pipe_arrays(self) -> list[str]:
    return [f.name for f in dataclasses.fields(self.pipe)
            if isinstance(getattr(self.pipe, f.name), np.ndarray)]

  def initial_arrays(self) -> dict[str, np.ndarray]:
    """Copies of the arrays :meth:`renew` restores (call it before the first step): every
    array the stages and kernels write, the pipeline's and :data:`RENEWED_ARRAYS`, but the
    sensor noise (drawn again from the new seed). Every new episode of one plant has them."""
    out = {name: getattr(self.pipe, name).copy() for name in self._pipe_arrays()
           if name != "noise"}
    out.update((name, getattr(self, name).copy()) for name in RENEWED_ARRAYS)
    return out

  def nbytes(self) -> int:
    """The bytes of this episode's arrays (its pipeline's and its own)."""
    own = [getattr(self, name) for name in RENEWED_ARRAYS + (
        "bounds_array", "ref_at_bounds", "floats", "ints")]
    return sum(a.nbytes for a in own) + sum(getattr(self.pipe, name).nbytes
                                            for name in self._pipe_arrays())

  def renew(self, noise_seed: int, initial: dict[str, np.ndarray]) -> None:
    """Makes this episode a new one of the same plant and stimulator, with sensor-noise seed
    ``noise_seed``, in place: every array the stages and kernels write back to ``initial``
    (:meth:`initial_arrays` of a new episode of this plant), the noise drawn as
    :func:`fesmj.loop.delivery.make_pipeline` draws it. No array is made or moved, so the
    views the envs hold (the single env's packed buffers, the vector env's stacked rows) stay
    valid: a reset costs a few copies (:meth:`fesmj.envs.task.KneeTask.new_episode`)."""
    from fesmj.sensors import sensor_noise
    for name, values in initial.items():
      owner = self if name in RENEWED_ARRAYS else self.pipe
      getattr(owner, name)[...] = values
    noise = self.pipe.noise
    noise[...] = sensor_noise(self.task.config.sensor, noise.shape[0], noise_seed,
                            float(self.pipe.sf[SEN_PERIOD]))
    self.noise_seed = noise_seed
    self.k = 0
    self.done = False

  def _kernel_parameters(self) -> tuple[np.ndarray, np.ndarray]:
    """The episode's ENV_FLOATS and ENV_INTS (:mod:`fesmj.layouts`) for the kernels."""
    t, params = self.task, self.plant.params
    floats = np.zeros(len(ENV_FLOATS))
    floats[EF_ERROR_SCALE] = t.options.error_scale_deg
    floats[EF_CHARGE_WEIGHT] = t.options.charge_weight
    floats[EF_TOP_CHARGE] = t.top_charge
    # The opt-in safety range (rad); none: every angle stays within (-inf, inf).
    safety = t.options.safety_range_deg
    floats[EF_RANGE_LOW], floats[EF_RANGE_HIGH] = ((math.radians(safety[0]),
                                                    math.radians(safety[1]))
                                                   if safety is not None else (-math.inf, math.inf))
    floats[EF_MAX_FORCE_Q] = params.quadriceps.max_force_n
    floats[EF_MAX_FORCE_H] = params.hamstrings.max_force_n
    floats[EF_PW_LOW], floats[EF_PW_HIGH] = t.pw_range
    floats[EF_CURRENT_CEILING] = t.current_ceiling
    floats[EF_CHARGE_BOUND] = t.charge_bound
    ints = np.zeros(len(ENV_INTS), dtype=np.int64)
    ints[EI_ANGLE], ints[EI_VELOCITY] = t.c_theta, t.c_omega
    ints[EI_ACT_Q], ints[EI_ACT_H] = (t.c_act + a for a in self.plant.act_adr)
    ints[EI_PREVIEW] = t.options.preview
    ints[EI_OBSERVE_STATE] = int(t.options.observe_state)
    ints[EI_N_ACTION] = t.n_action
    ints[EI_N_ENV_STEPS] = self.n_env_steps
    return floats, ints

  def pack(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(fbuf, ibuf, fwhere, iwhere): the arrays of :data:`fesmj.layouts.ENV_PACKED_FLOATS` and
    ``ENV_PACKED_INTS`` moved into one float64 and one int64 buffer for the single env's kernel
    (:func:`fesmj.envs.kernel.env_step_packed`). The episode and its pipeline keep views of
    them (the values unchanged); the task's arrays are copied, not moved."""
    from fesmj.layouts import ENV_PACKED_FLOATS, ENV_PACKED_INTS
    pipe_names = {f.name for f in dataclasses.fields(self.pipe)}
    task_names = {"ref", "obs_low", "obs_high", "slots"}
    own = {"bounds": "bounds_array"}

    def owner(name):
      if name in pipe_names:
        return self.pipe, name
      return (self.task, name) if name in task_names else (self, own.get(name, name))

    out = []
    for names, dtype in ((ENV_PACKED_FLOATS, np.float64), (ENV_PACKED_INTS, np.int64)):
      arrays = [getattr(*owner(name)) for name in names]
      where = np.zeros((len(names), 3), dtype=np.int64)
      start = 0
      for j, a in enumerate(arrays):
        if a.dtype != dtype or a.ndim not in (1, 2):
          raise RuntimeError(f"{names[j]} is {a.dtype} {a.shape}: the packing takes 1-D or "
                             f"2-D {np.dtype(dtype).name} arrays")
        where[j] = start, a.shape[0], (a.shape[1] if a.ndim == 2 else 0)
        start += a.size
      buf = np.zeros(start, dtype=dtype)
      for j, (name, a) in enumerate(zip(names, arrays)):
        view = buf[where[j, 0]:where[j, 0] + a.size].reshape(a.shape)
        view[...] = a
        obj, attr = owner(name)
        if obj is not self.task:
          setattr(obj, attr, view)
      out.append((buf, where))
    (fbuf, fwhere), (ibuf, iwhere) = out
    return fbuf, ibuf, fwhere, iwhere

  # --- before the physics -------------------------------------------------------------------
  def start(self, state: np.ndarray) -> None:
    """The sensor at step 0 (``state`` the record layout of the initial state)."""
    from fesmj.loop.delivery import sense  # the kernels' function, run once in Python
    p, t = self.pipe, self.task
    self.log[0, 0] = state[t.c_theta]
    self.res[RES_ANGLE_MEASURED], self.res[RES_VELOCITY_ESTIMATED] = sense(
        0, state[t.c_theta], state[t.c_omega], p.si, p.sf, p.angle_buf, p.sst, p.noise)

  @property
  def segment(self) -> tuple[int, int]:
    """(first physics step, number of steps) of the next env step."""
    k = self.k
    return self.bounds[k], self.bounds[k + 1] - self.bounds[k]

  def action_values(self, action) -> np.ndarray:
    """An action as a float64 array of ``n_action`` finite numbers, or an InputError naming it
    (a NaN, an infinity, a complex, masked or missing entry, a wrong length or shape; a string,
    bytes, a dict or set, whose items would be taken for numbers, or a boolean entry)."""
    t = self.task
    values, why = _real_numbers(action)
    if values is not None and len(values) != t.n_action:
      values, why = None, f"{len(values)} entries are not one action"
    elif values is not None and not all(math.isfinite(v) for v in values):
      values, why = None, "a NaN or infinite action is not a stimulation"
    if values is None:  # an array named by its values, on one line
      shown = action.tolist() if isinstance(action, np.ndarray) else action
      raise InputError("action", shown, f"{t.n_action} finite numbers in [-1, 1] (quadriceps, "
                       "hamstrings" + (", pulse width)" if t.n_action == 3 else ")")
                       + f"; {why}")
    return np.array(values, dtype=np.float64)

  def command(self, action) -> tuple[float, float, float]:
    """(I_q mA, I_h mA, PW us) of an action (module docstring; :meth:`action_values`), marking
    in ``res`` whether it was clipped (:func:`fesmj.envs.kernel.conclude` counts it)."""
    values = self.action_values(action)
    _, clipped, cmd_q, cmd_h, pw = command(values, self.floats, self.ints)
    self.res[RES_ACTION_CLIPPED] = 1.0 if clipped else 0.0  # counted by conclude
    return cmd_q, cmd_h, pw

  # --- after the physics --------------------------------------------------------------------
  # The episode's totals and the last measurement, kept by the kernels in ``res``.
  @property
  def sq_error(self) -> float:
    """The sum of squared tracking errors over the physics steps so far (rad^2)."""
    return float(self.res[RES_TOTAL_SQUARED_ERROR])

  @property
  def worst_error(self) -> float:
    """The largest |tracking error| so far (rad)."""
    return float(self.res[RES_TOTAL_LARGEST_ERROR])

  @property
  def charge(self) -> float:
    """The charge delivered so far, both muscles (mA us)."""
    return float(self.res[RES_TOTAL_CHARGE])

  @property
  def clipped_actions(self) -> int:
    """The actions clipped into [-1, 1] so far."""
    return int(self.res[RES_CLIPPED_ACTIONS])

  @property
  def measured(self) -> tuple[float, float]:
    """The sensor's last (measured angle rad, velocity estimate rad/s)."""
    return float(self.res[RES_ANGLE_MEASURED]), float(self.res[RES_VELOCITY_ESTIMATED])

  def conclude(self, records: np.ndarray) -> None:
    """Part 4 of the kernels (:func:`fesmj.envs.kernel.conclude`: reward, status, totals,
    observation) after parts 1 to 3 ran elsewhere (the vector env); the single env's kernel
    runs it itself."""
    t = self.task
    n0, nstep = self.segment
    conclude(self.k, n0, nstep, t.h, records, self.task_arrays, self.pipe.cnt, self.res,
             self.obs)

  def finish(self, records: np.ndarray | None = None) -> tuple[np.ndarray, float, bool, bool,
                                                               dict[str, Any]]:
    """(observation, reward, terminated, truncated, info) of the env step whose kernels have
    run, parts 1 to 4 (``records``, default ``self.records``; ``self.res``, read once as Python
    floats; ``self.obs``, copied). Kept short: it runs after MuJoCo's steps, on cold caches."""
    res = self.res.tolist()
    self.k += 1
    info = {"time_s": res[RES_TIME], "error_deg": res[RES_ERROR_DEG],
            "current_ma": (res[RES_CURRENT_Q], res[RES_CURRENT_H]),
            "pulse_width_us": res[RES_PULSE_WIDTH],
            "clipped_actions": int(res[RES_CLIPPED_ACTIONS]),
            "clipped_commands": int(res[RES_CLIPPED_COMMANDS]), "pulses": int(res[RES_PULSES])}
    if res[RES_STATUS] == ENV_RUNNING and self.k < self.n_env_steps:
      return self.obs.copy(), res[RES_REWARD], False, False, info
    return self._end(res, info, self.records if records is None else records)

  def _end(self, res: list[float], info: dict[str, Any], records: np.ndarray):
    """:meth:`finish` at the episode's end: why it ended, and the metrics."""
    t = self.task
    n_ok = int(res[RES_GOOD])
    n0 = self.bounds[self.k - 1]
    terminated = res[RES_STATUS] != ENV_RUNNING
    if res[RES_STATUS] == ENV_DIVERGED:
      info["diverged"] = dict(time_s=(n0 + n_ok + 1) * t.h,  # and the last finite state
                              state=self.state_of(records[max(n_ok - 1, 0)]))
    elif terminated:  # the first physics step of the env step outside the range
      lo, hi = self.floats[EF_RANGE_LOW], self.floats[EF_RANGE_HIGH]  # the safety range
      angles = records[:n_ok, t.c_theta]
      first = int(np.flatnonzero((angles < lo) | (angles > hi))[0])
      info["left_range"] = dict(time_s=float(records[first, 0]),
                                angle_deg=math.degrees(angles[first]))
    self.done = True
    info["metrics"] = self.metrics(n0 + n_ok)
    return self.obs.copy(), res[RES_REWARD], terminated, not terminated, info

  def state_of(self, record: np.ndarray) -> dict[str, float]:
    """The knee state of a record by name (:data:`fesmj.layouts.STATE_NAMES`), each read where
    :data:`fesmj.layouts.STATE_IN_MUJOCO` puts it (a record holds act, qpos, qvel from these
    columns on)."""
    t, p = self.task, self.plant
    start = (t.c_act, t.c_theta - p.qpos_adr, t.c_omega - p.dof_adr)
    return {name: float(record[start[source] + i])
            for name, (source, i) in zip(STATE_NAMES, p.state_addresses())}

  def observation(self, record: np.ndarray, ref_now: float) -> np.ndarray:
    """The observation now (module docstring; the kernels' :func:`fesmj.envs.kernel.observe`),
    clipped into its box: ``ref_now`` the reference angle (rad), ``record`` the state's record
    (read with ``observe_state`` only)."""
    observe(self.obs, (self.res[RES_ANGLE_MEASURED], self.res[RES_VELOCITY_ESTIMATED]),
            ref_now, self.k, record, self.task_arrays)
    return self.obs.copy()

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
                log=self.log.copy(), done=self.done,
                res=self.res.copy(), obs=self.obs.copy(),
                pipe={f.name: (getattr(p, f.name).copy()
                               if isinstance(getattr(p, f.name), np.ndarray)
                               else getattr(p, f.name)) for f in dataclasses.fields(p)})

  def restore(self, snap: dict[str, Any]) -> None:
    if "obs" not in snap or np.shape(snap["res"]) != self.res.shape:
      raise ValueError("this episode snapshot was made by an older fesmj (its kernel results "
                       f"have {np.size(snap['res'])} entries, not {self.res.size}): pickle the "
                       "env again with this version")
    for key in ("k", "done"):
      setattr(self, key, snap[key])
    self.log[...] = snap["log"]
    self.res[...] = snap["res"]
    self.obs[...] = snap["obs"]
    for name, value in snap["pipe"].items():
      current = getattr(self.pipe, name)
      if isinstance(current, np.ndarray):
        current[...] = value


def _real_numbers(action) -> tuple[list[float] | None, str]:
  """(the entries of ``action`` as floats, "") if it is a sequence or iterable of real numbers
  (NumPy's included), else (None, why not). A string, bytes, a dict (its keys) or a set (no
  order) iterate as numbers without being a stimulation, and a boolean is not a current."""
  if isinstance(action, (str, bytes, bytearray, memoryview, Mapping, AbstractSet)):
    return None, f"a {type(action).__name__} is not a stimulation"
  if isinstance(action, np.ndarray):
    if action.dtype.kind not in "fiuO" or np.ma.isMaskedArray(action):
      kind = "masked" if np.ma.isMaskedArray(action) else action.dtype.name
      return None, f"an array of {kind} entries is not a stimulation"
    if action.ndim != 1:
      return None, f"an array of shape {action.shape} is not one action"
    items = action.tolist()
  else:
    try:
      items = list(action)
    except TypeError:
      return None, f"a {type(action).__name__} is not a stimulation"
  for item in items:
    if not isinstance(item, numbers.Real) or isinstance(item, (bool, np.bool_)):
      return None, f"an entry {item!r} ({type(item).__name__}) is not a real number"
  return [float(v) for v in items], ""
