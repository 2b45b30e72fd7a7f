"""numba kernels of the environments (:mod:`fesmj.envs`): one env step of one knee, in three
parts, so that the single environment and the vector environment share all but who steps MuJoCo.

1. :func:`segment_inputs` (the vector env: :func:`batch_inputs` over its sub-envs): the
   delivery stage (:func:`fesmj.loop.delivery.deliver`, compiled, no copy) for the physics steps
   n0 .. n0 + nstep - 1 of one held command, written as MuJoCo inputs: row i of ``control`` is
   the ``mjSTATE_CTRL | mjSTATE_USERDATA`` vector (ctrl, then userdata) set before step n0 + i
   (``slots``: where u_q, alpha_q, u_h, alpha_h go), and row i of ``delivered`` what the device
   delivers (I_q mA, I_h mA, PW us). The delivery stage does not depend on the knee's state, so
   it can run ahead of the physics.
2. MuJoCo's steps: :func:`segment_step` (the single env: ``mj_step`` on its own ``MjData``
   through MuJoCo's C address, as :mod:`fesmj.loop.fast_kernel` does) or
   ``mujoco.batch.Batch.rollout`` (the vector env, on MuJoCo's thread pool). Both record after
   each step the ``mjSTATE_TIME | mjSTATE_QPOS | mjSTATE_QVEL | mjSTATE_ACT`` vector.
3. :func:`segment_sense` (:func:`batch_sense`): the sensor (:func:`fesmj.loop.delivery.sense`,
   compiled) at steps n0 + 1 .. n0 + nstep from the recorded states, the squared tracking error
   summed over them, and the episode log.
4. :func:`conclude`: the reward, the episode's status and the observation (the conventions of
   :mod:`fesmj.envs.episode`), from the results of 1 to 3.

The single env runs all four, and the action's mapping (:func:`command`), in one call
(:func:`env_step_single`), which also installs the compiled muscle (and passive) callback in
MuJoCo's process-global slot for its physics steps and restores the slot before it returns: no
Python runs while it is installed, and it is never installed between env steps. It refuses
(returns a code, changing nothing) an action that is not finite or a slot that is taken.

Arrays crossing in: the pipeline's (:mod:`fesmj.loop.delivery`, layouts in
:mod:`fesmj.layouts`); ``records`` (nstep, 1 + nq + nv + na); ``ref`` (n_total + 1,) the
reference angle (rad) at every physics step; ``log`` (n_total + 1, 4): angle (rad) at step n,
and I_q (mA), I_h (mA), PW (us) delivered from step n on; ``res``, ``floats``, ``ints``,
``addresses``: :data:`fesmj.layouts.ENV_RESULTS`, ``ENV_FLOATS``, ``ENV_INTS``,
``ENV_ADDRESSES``; ``bounds`` (n_env_steps + 1,) int64, env step k covering physics steps
bounds[k] .. bounds[k + 1] - 1; ``ref_at_bounds`` the reference at
the bounds (rad), padded with its last value for the preview.

May use: :mod:`fesmj.jit`, :mod:`fesmj.layouts`, :mod:`fesmj.loop.fast_kernel`,
:mod:`fesmj.plant.params`, numba.
"""

# ruff: noqa: F821 - the callees are bound by compile_function
import math

from numba import carray

from fesmj.jit import compile_function as _compiled
from fesmj.layouts import (EA_ACT_DYN, EA_ACT_DYN_SLOT, EA_DATA, EA_MODEL, EA_PASSIVE,
                           EA_PASSIVE_SLOT, EA_STEP, EF_CHARGE_BOUND, EF_CHARGE_WEIGHT,
                           EF_CURRENT_CEILING, EF_ERROR_SCALE, EF_MAX_FORCE_H, EF_MAX_FORCE_Q,
                           EF_PW_HIGH, EF_PW_LOW, EF_RANGE_HIGH, EF_RANGE_LOW, EF_TOP_CHARGE,
                           EI_ACT_H, EI_ACT_Q, EI_ANGLE, EI_N_ACTION, EI_N_ENV_STEPS,
                           EI_OBSERVE_STATE, EI_PREVIEW, EI_VELOCITY, ENV_DIVERGED,
                           ENV_LEFT_RANGE, ENV_RUNNING, RES_ACTION_CLIPPED,
                           RES_ANGLE_MEASURED, RES_CHARGE, RES_GOOD, RES_LARGEST_ANGLE,
                           RES_LEAST_ANGLE, RES_REFERENCE, RES_REWARD, RES_SQUARED_ERROR,
                           RES_STATUS, RES_VELOCITY_ESTIMATED, STEP_ACT_DYN_TAKEN,
                           STEP_BAD_ACTION, STEP_DONE, STEP_PASSIVE_TAKEN, ENV_PACKED_FLOATS,
                           ENV_PACKED_INTS, RES_TIME, RES_ERROR_DEG, RES_ANGLE,
                           RES_TOTAL_SQUARED_ERROR, RES_TOTAL_LARGEST_ERROR, RES_TOTAL_CHARGE,
                           RES_CLIPPED_ACTIONS, RES_CLIPPED_COMMANDS, RES_PULSES, CNT_CLIPPED,
                           CNT_PULSES, RES_LARGEST_ERROR, RES_CURRENT_Q, RES_CURRENT_H,
                           RES_PULSE_WIDTH)
from fesmj.loop import fast_kernel as _kernel
from fesmj.plant.params import ACT_FATIGUE, ACT_FORCE


def _segment_inputs(n0, nstep, command, h, delivery, slots, control, delivered, res):
  """Part 1 (module docstring) for ``command`` = (I_q mA, I_h mA, PW us); ``delivery`` the
  delivery stage's arrays (di, df, stim, cmd_buf, pulse_buf, cnt: fesmj.loop.delivery).
  ``res[RES_CHARGE]``: the delivered charge sum_i (I_q + I_h) PW (mA us)."""
  cmd_q, cmd_h, pw = command
  di, df, stim, cmd_buf, pulse_buf, cnt = delivery
  charge = 0.0
  for i in range(nstep):
    out = deliver(n0 + i, cmd_q, cmd_h, pw, h, di, df, stim, cmd_buf, pulse_buf, cnt)
    for j in range(4):
      control[i, slots[j]] = out[j]
    delivered[i, 0], delivered[i, 1], delivered[i, 2] = out[4], out[5], out[6]
    charge += (out[4] + out[5]) * out[6]
  res[RES_CHARGE] = charge


def _segment_step(mj, n0, nstep, h, control, records):
  """Part 2 for one ``MjData``: sets the inputs of row i, calls ``mj_step``, records the state.
  ``mj`` = (mj_step's address, the mjModel's and mjData's addresses, the mjData arrays ctrl,
  userdata, a view of its time, qpos, qvel, act). Returns the number of steps that ended in a
  finite state at the expected time (MuJoCo resets mjData, time back to 0, when it meets a bad
  state); the records after that are not written."""
  step_address, m_address, d_address, ctrl, userdata, time_view, qpos, qvel, act = mj
  nu, nq, nv, na = ctrl.shape[0], qpos.shape[0], qvel.shape[0], act.shape[0]
  for i in range(nstep):
    for j in range(nu):
      ctrl[j] = control[i, j]
    for j in range(userdata.shape[0]):
      userdata[j] = control[i, nu + j]
    call_step(step_address, m_address, d_address)
    ok = abs(time_view[0] - (n0 + i + 1) * h) < 0.5 * h
    records[i, 0] = time_view[0]
    for j in range(nq):
      records[i, 1 + j] = qpos[j]
      ok = ok and math.isfinite(qpos[j])
    for j in range(nv):
      records[i, 1 + nq + j] = qvel[j]
      ok = ok and math.isfinite(qvel[j])
    for j in range(na):
      records[i, 1 + nq + nv + j] = act[j]
      ok = ok and math.isfinite(act[j])
    if not ok:
      return i
  return nstep


def _segment_sense(n0, nstep, h, records, columns, sensor, ref, delivered, log, res):
  """Part 3 (module docstring) over the leading good records among the first ``nstep``
  (``columns`` = the angle's and the velocity's in a record; ``sensor`` the sensor's arrays,
  si, sf, angle_buf, sst, noise: fesmj.loop.delivery): finite,
  at the expected time (a batch simulation whose warnings rise stops stepping and repeats its
  last record; MuJoCo resets an ``MjData`` it finds in a bad state). Writes ``res``'s entries
  from RES_GOOD to RES_REFERENCE (:data:`fesmj.layouts.ENV_RESULTS`: the good records, the
  measurement, the squared and largest error, the least and largest angle; the angle, the
  delivered stimulation and the reference after the last good record); the measurement's
  entries hold the last one on entry."""
  c_theta, c_omega = columns
  si, sf, angle_buf, sst, noise = sensor
  sq = 0.0
  worst = 0.0
  least, largest = math.inf, -math.inf
  measured_angle = res[RES_ANGLE_MEASURED]  # held if no record is good
  measured_velocity = res[RES_VELOCITY_ESTIMATED]
  good = 0
  for i in range(nstep):
    ok = abs(records[i, 0] - (n0 + i + 1) * h) < 0.5 * h
    for j in range(records.shape[1]):
      ok = ok and math.isfinite(records[i, j])
    if not ok:
      break
    good += 1
    n = n0 + i
    log[n, 1], log[n, 2], log[n, 3] = delivered[i, 0], delivered[i, 1], delivered[i, 2]
    theta, omega = records[i, c_theta], records[i, c_omega]
    measured_angle, measured_velocity = sense(n + 1, theta, omega, si, sf, angle_buf, sst, noise)
    e = theta - ref[n + 1]
    sq += e * e
    least, largest = min(least, theta), max(largest, theta)
    if abs(e) > worst:
      worst = abs(e)
    log[n + 1, 0] = theta
  res[RES_GOOD] = good
  res[RES_ANGLE_MEASURED], res[RES_VELOCITY_ESTIMATED] = measured_angle, measured_velocity
  res[RES_SQUARED_ERROR], res[RES_LARGEST_ERROR] = sq, worst
  res[RES_LEAST_ANGLE], res[RES_LARGEST_ANGLE] = least, largest
  j = good - 1 if good > 0 else 0
  res[RES_ANGLE] = records[good - 1, c_theta] if good > 0 else log[n0, 0]
  res[RES_CURRENT_Q], res[RES_CURRENT_H] = delivered[j, 0], delivered[j, 1]
  res[RES_PULSE_WIDTH] = delivered[j, 2]
  res[RES_REFERENCE] = ref[n0 + good]


def _command(action, floats, ints):
  """(ok, clipped, I_q mA, I_h mA, PW us) of an action (:mod:`fesmj.envs.episode`): ok False
  if it has not ``ints[EI_N_ACTION]`` finite entries; entries outside [-1, 1] clipped onto it
  (``clipped``); I = (a + 1)/2 I_top, I_top the device's ceiling and the charge bound at PW,
  the least; PW = PW_lo + (a + 1)/2 (PW_hi - PW_lo) with a third entry, else PW_lo."""
  n = ints[EI_N_ACTION]
  if action.shape[0] != n:
    return False, False, 0.0, 0.0, 0.0
  clipped = False
  a0 = a1 = a2 = 0.0
  for j in range(n):
    v = action[j]
    if not math.isfinite(v):
      return False, False, 0.0, 0.0, 0.0
    if v > 1.0:
      v, clipped = 1.0, True
    elif v < -1.0:
      v, clipped = -1.0, True
    if j == 0:
      a0 = v
    elif j == 1:
      a1 = v
    else:
      a2 = v
  lo, hi = floats[EF_PW_LOW], floats[EF_PW_HIGH]
  pw = lo + 0.5 * (a2 + 1.0) * (hi - lo) if n == 3 else lo
  top = floats[EF_CURRENT_CEILING]
  if pw > 0.0 and floats[EF_CHARGE_BOUND] / pw < top:
    top = floats[EF_CHARGE_BOUND] / pw
  return True, clipped, 0.5 * (a0 + 1.0) * top, 0.5 * (a1 + 1.0) * top, pw


def _observe(obs, measured, ref_now, k, record, task):
  """The observation after env step k - 1 (:mod:`fesmj.envs.episode`) into ``obs``, clipped
  into [obs_low, obs_high]: the ``measured`` angle and velocity estimate, the reference now and
  at the next ``preview`` control instants; with observe_state the fitness and F/F0 of each
  muscle and the true angle and velocity from ``record`` (the record layout of the state now).
  ``task`` = (ref_at_bounds, floats, ints, obs_low, obs_high): the episode's reference at the
  env steps' bounds and its settings (fesmj.layouts ENV_FLOATS, ENV_INTS)."""
  ref_at_bounds, floats, ints, obs_low, obs_high = task
  angle, velocity = measured
  preview = ints[EI_PREVIEW]
  obs[0], obs[1], obs[2] = angle, velocity, ref_now
  kk = min(k, ints[EI_N_ENV_STEPS])
  for j in range(preview):
    obs[3 + j] = ref_at_bounds[kk + 1 + j]
  if ints[EI_OBSERVE_STATE] != 0:
    aq, ah, b = ints[EI_ACT_Q], ints[EI_ACT_H], 3 + preview
    obs[b] = 1.0 - record[aq + ACT_FATIGUE]
    obs[b + 1] = 1.0 - record[ah + ACT_FATIGUE]
    obs[b + 2] = record[aq + ACT_FORCE] / floats[EF_MAX_FORCE_Q]
    obs[b + 3] = record[ah + ACT_FORCE] / floats[EF_MAX_FORCE_H]
    obs[b + 4], obs[b + 5] = record[ints[EI_ANGLE]], record[ints[EI_VELOCITY]]
  for j in range(obs.shape[0]):
    v = obs[j]
    if v < obs_low[j]:
      v = obs_low[j]
    if v > obs_high[j]:
      v = obs_high[j]
    obs[j] = v


def _conclude(k, n0, nstep, h, records, task, cnt, res, obs):
  """Part 4 (module docstring) for env step k, physics steps n0 .. n0 + nstep - 1 of h s each,
  whose parts 1 to 3 wrote ``res`` and ``records`` (and the action's mapping
  res[RES_ACTION_CLIPPED]): the status (ENV_DIVERGED if a step did not end in a good state,
  ENV_LEFT_RANGE if the angle left the safety range of floats, else ENV_RUNNING), the reward
  exp(-(e / sigma)^2) (1 - w min(c, 1)) (e the RMS error in deg over the good steps, c the
  charge over nstep times the top charge), the time and error after the step, the episode's
  totals, and the observation after the step. ``task`` as :func:`_observe` takes it."""
  floats = task[1]  # (ref_at_bounds, floats, ...): the episode's settings
  good = int(res[RES_GOOD])
  status = ENV_RUNNING
  if good < nstep:
    status = ENV_DIVERGED
  elif not (floats[EF_RANGE_LOW] <= res[RES_LEAST_ANGLE]
            and res[RES_LARGEST_ANGLE] <= floats[EF_RANGE_HIGH]):
    status = ENV_LEFT_RANGE
  res[RES_STATUS] = status
  e_deg = math.degrees(math.sqrt(res[RES_SQUARED_ERROR] / good)) if good > 0 else 0.0
  top = floats[EF_TOP_CHARGE]
  c = res[RES_CHARGE] / (nstep * top) if top > 0.0 else 0.0
  res[RES_REWARD] = (math.exp(-(e_deg / floats[EF_ERROR_SCALE]) ** 2)
                     * (1.0 - floats[EF_CHARGE_WEIGHT] * min(c, 1.0)))
  res[RES_TIME] = (n0 + good) * h
  res[RES_ERROR_DEG] = math.degrees(res[RES_ANGLE] - res[RES_REFERENCE])
  res[RES_TOTAL_SQUARED_ERROR] += res[RES_SQUARED_ERROR]
  if res[RES_LARGEST_ERROR] > res[RES_TOTAL_LARGEST_ERROR]:
    res[RES_TOTAL_LARGEST_ERROR] = res[RES_LARGEST_ERROR]
  res[RES_TOTAL_CHARGE] += res[RES_CHARGE]
  res[RES_CLIPPED_ACTIONS] += res[RES_ACTION_CLIPPED]
  res[RES_CLIPPED_COMMANDS], res[RES_PULSES] = cnt[CNT_CLIPPED], cnt[CNT_PULSES]
  observe(obs, (res[RES_ANGLE_MEASURED], res[RES_VELOCITY_ESTIMATED]), res[RES_REFERENCE], k + 1,
          records[max(good - 1, 0)], task)


def _env_step_single(action, k, h, mj, delivery, sensor, schedule, task, outputs):
  """Env step k of the single env in one call (module docstring): the action's mapping, parts
  1 to 4, the compiled callbacks in MuJoCo's slots for part 2 only (h the physics step, s).
  Packed arguments: ``mj`` = (the addresses of fesmj.layouts.ENV_ADDRESSES, the mjData arrays
  ctrl, userdata, a view of its time, qpos, qvel, act); ``delivery``, ``sensor`` the stages'
  arrays (fesmj.loop.delivery); ``schedule`` = (the control slots, the reference at every
  physics step, the env steps' bounds in physics steps); ``task`` as :func:`_observe` takes
  it; ``outputs`` = (control, delivered, records, log, res, obs), written. Returns STEP_DONE,
  or STEP_BAD_ACTION / STEP_ACT_DYN_TAKEN / STEP_PASSIVE_TAKEN having changed nothing."""
  addresses, ctrl, userdata, time_view, qpos, qvel, act = mj
  slots, ref, bounds = schedule
  floats, ints = task[1], task[2]  # (ref_at_bounds, floats, ints, obs_low, obs_high)
  control, delivered, records, log, res, obs = outputs
  ok, clipped, cmd_q, cmd_h, pw = command(action, floats, ints)
  if not ok:
    return STEP_BAD_ACTION
  act_dyn = carray(word_at(addresses[EA_ACT_DYN_SLOT]), (1,))
  if act_dyn[0] != 0:
    return STEP_ACT_DYN_TAKEN
  with_passive = addresses[EA_PASSIVE] != 0
  passive = carray(word_at(addresses[EA_PASSIVE_SLOT]), (1,))
  if passive[0] != 0:  # somebody's passive force would act in these steps (this knee's or not)
    return STEP_PASSIVE_TAKEN
  n0 = bounds[k]
  nstep = bounds[k + 1] - n0
  segment_inputs(n0, nstep, (cmd_q, cmd_h, pw), h, delivery, slots, control, delivered, res)
  act_dyn[0] = addresses[EA_ACT_DYN]
  if with_passive:
    passive[0] = addresses[EA_PASSIVE]
  n_ok = segment_step((addresses[EA_STEP], addresses[EA_MODEL], addresses[EA_DATA], ctrl,
                       userdata, time_view, qpos, qvel, act), n0, nstep, h, control, records)
  act_dyn[0] = 0  # the slots were empty (checked above): restored
  if with_passive:
    passive[0] = 0
  segment_sense(n0, n_ok, h, records, (ints[EI_ANGLE], ints[EI_VELOCITY]), sensor, ref,
                delivered, log, res)
  res[RES_ACTION_CLIPPED] = 1.0 if clipped else 0.0
  conclude(k, n0, nstep, h, records, task, delivery[5], res, obs)  # delivery[5]: its counters
  return STEP_DONE


# The rows of the packed arrays, by the names of fesmj.layouts (a reordered layout is followed).
(_DF, _STIM, _CMD_BUF, _PULSE_BUF, _SF, _ANGLE_BUF, _SST, _NOISE, _REF, _REF_AT_BOUNDS, _FLOATS,
 _OBS_LOW, _OBS_HIGH, _CONTROL, _DELIVERED, _RECORDS, _LOG, _RES, _OBS) = (
    ENV_PACKED_FLOATS.index(name) for name in (
        "df", "stim", "cmd_buf", "pulse_buf", "sf", "angle_buf", "sst", "noise", "ref",
        "ref_at_bounds", "floats", "obs_low", "obs_high", "control", "delivered", "records",
        "log", "res", "obs"))
_DI, _CNT, _SI, _SLOTS, _BOUNDS, _INTS = (
    ENV_PACKED_INTS.index(name) for name in ("di", "cnt", "si", "slots", "bounds", "ints"))


def _packed_1d(buf, where, j):
  return buf[where[j, 0]:where[j, 0] + where[j, 1]]


def _packed_2d(buf, where, j):
  start, rows, columns = where[j, 0], where[j, 1], where[j, 2]
  return buf[start:start + rows * columns].reshape((rows, columns))


def _env_step_packed(action, k, h, mj, fbuf, ibuf, fwhere, iwhere):
  """:func:`env_step_single` with its arrays packed in two buffers
  (:data:`fesmj.layouts.ENV_PACKED_FLOATS`, ``ENV_PACKED_INTS``; ``fwhere``, ``iwhere`` their
  rows): fewer arguments to a call from Python. ``mj`` as :func:`env_step_single` takes it."""
  delivery = (packed_1d(ibuf, iwhere, _DI), packed_1d(fbuf, fwhere, _DF),
              packed_1d(fbuf, fwhere, _STIM), packed_2d(fbuf, fwhere, _CMD_BUF),
              packed_2d(fbuf, fwhere, _PULSE_BUF), packed_1d(ibuf, iwhere, _CNT))
  sensor = (packed_1d(ibuf, iwhere, _SI), packed_1d(fbuf, fwhere, _SF),
            packed_1d(fbuf, fwhere, _ANGLE_BUF), packed_1d(fbuf, fwhere, _SST),
            packed_1d(fbuf, fwhere, _NOISE))
  schedule = (packed_1d(ibuf, iwhere, _SLOTS), packed_1d(fbuf, fwhere, _REF),
              packed_1d(ibuf, iwhere, _BOUNDS))
  task = (packed_1d(fbuf, fwhere, _REF_AT_BOUNDS), packed_1d(fbuf, fwhere, _FLOATS),
          packed_1d(ibuf, iwhere, _INTS), packed_1d(fbuf, fwhere, _OBS_LOW),
          packed_1d(fbuf, fwhere, _OBS_HIGH))
  outputs = (packed_2d(fbuf, fwhere, _CONTROL), packed_2d(fbuf, fwhere, _DELIVERED),
             packed_2d(fbuf, fwhere, _RECORDS), packed_2d(fbuf, fwhere, _LOG),
             packed_1d(fbuf, fwhere, _RES), packed_1d(fbuf, fwhere, _OBS))
  return env_step_single(action, k, h, mj, delivery, sensor, schedule, task, outputs)


def _batch_inputs(rows, starts, nstep, commands, h, delivery, slots, control, delivered, res):
  """Part 1 for the sub-envs ``rows`` of a vector env, each from its own row of the stacked
  (num_envs, ...) arrays (``starts``, ``commands`` (num_envs, 3): I_q, I_h, PW; ``delivery``
  the delivery stage's arrays stacked)."""
  di, df, stim, cmd_buf, pulse_buf, cnt = delivery
  for j in range(rows.shape[0]):
    i = rows[j]
    segment_inputs(starts[i], nstep, (commands[i, 0], commands[i, 1], commands[i, 2]), h,
                   (di[i], df[i], stim[i], cmd_buf[i], pulse_buf[i], cnt[i]), slots, control[i],
                   delivered[i], res[i])


def _batch_sense(rows, starts, nstep, h, records, columns, sensor, ref, delivered, log, res):
  """Part 3 for the sub-envs ``rows``, ``records`` (len(rows), nstep, nrec) the rollout's
  (``sensor`` the sensor's arrays stacked)."""
  si, sf, angle_buf, sst, noise = sensor
  for j in range(rows.shape[0]):
    i = rows[j]
    segment_sense(starts[i], nstep, h, records[j], columns,
                  (si[i], sf[i], angle_buf[i], sst[i], noise[i]), ref, delivered[i], log[i],
                  res[i])


# The delivery stage inlined (about 1 us less per env step here).
segment_inputs = _compiled(_segment_inputs, deliver=_kernel.delivery_stage(inline=True))
segment_step = _compiled(_segment_step, call_step=_kernel.call_step)
segment_sense = _compiled(_segment_sense, sense=_kernel.sense)
batch_inputs = _compiled(_batch_inputs, segment_inputs=segment_inputs)
batch_sense = _compiled(_batch_sense, segment_sense=segment_sense)
command = _compiled(_command)
observe = _compiled(_observe)
conclude = _compiled(_conclude, observe=observe)
env_step_single = _compiled(_env_step_single, command=command, word_at=_kernel.word_at,
                            segment_inputs=segment_inputs, segment_step=segment_step,
                            segment_sense=segment_sense, conclude=conclude)
packed_1d = _compiled(_packed_1d, inline=True)
packed_2d = _compiled(_packed_2d, inline=True)
env_step_packed = _compiled(_env_step_packed, env_step_single=env_step_single,
                            packed_1d=packed_1d, packed_2d=packed_2d)
