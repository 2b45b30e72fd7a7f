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

Arrays crossing in: the pipeline's (:mod:`fesmj.loop.delivery`, layouts in
:mod:`fesmj.layouts`); ``records`` (nstep, 1 + nq + nv + na); ``ref`` (n_total + 1,) the
reference angle (rad) at every physics step; ``log`` (n_total + 1, 4): angle (rad) at step n,
and I_q (mA), I_h (mA), PW (us) delivered from step n on.

May use: :mod:`fesmj.jit`, :mod:`fesmj.loop.fast_kernel`, numpy.
"""

# ruff: noqa: F821 - the callees are bound by compile_function
import math

from fesmj.jit import compile_function as _compiled
from fesmj.loop import fast_kernel as _kernel


def _segment_inputs(n0, nstep, cmd_q, cmd_h, pw, h, di, df, stim, cmd_buf, pulse_buf, cnt,
                    slots, control, delivered, res):
  """Part 1 (module docstring). ``res[0]``: the delivered charge sum_i (I_q + I_h) PW (mA us)."""
  charge = 0.0
  for i in range(nstep):
    out = deliver(n0 + i, cmd_q, cmd_h, pw, h, di, df, stim, cmd_buf, pulse_buf, cnt)
    for j in range(4):
      control[i, slots[j]] = out[j]
    delivered[i, 0], delivered[i, 1], delivered[i, 2] = out[4], out[5], out[6]
    charge += (out[4] + out[5]) * out[6]
  res[0] = charge


def _segment_step(step_address, m_address, d_address, ctrl, userdata, time_view, qpos, qvel, act,
                  n0, nstep, h, control, records):
  """Part 2 for one ``MjData``: sets the inputs of row i, calls ``mj_step``, records the state.
  Returns the number of steps that ended in a finite state at the expected time (MuJoCo resets
  mjData, time back to 0, when it meets a bad state); the records after that are not written."""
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


def _segment_sense(n0, nstep, h, records, c_theta, c_omega, si, sf, angle_buf, sst, noise, ref,
                   delivered, log, res):
  """Part 3 (module docstring) over the leading good records among the first ``nstep``: finite,
  at the expected time (a batch simulation whose warnings rise stops stepping and repeats its
  last record; MuJoCo resets an ``MjData`` it finds in a bad state). ``res[1:8]`` = (good
  records, measured angle rad, velocity estimate rad/s, sum of squared true errors rad^2,
  largest |error| rad, least and largest knee angle rad), ``res[8:13]`` the knee angle (rad),
  the delivered I_q, I_h (mA) and PW (us), and the reference angle (rad) after the last good
  record; ``res[2:4]`` hold the last measurement on entry."""
  sq = 0.0
  worst = 0.0
  least, largest = math.inf, -math.inf
  measured_angle, measured_velocity = res[2], res[3]  # held if no record is good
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
  res[1], res[2], res[3], res[4], res[5] = good, measured_angle, measured_velocity, sq, worst
  res[6], res[7] = least, largest
  j = good - 1 if good > 0 else 0
  res[8] = records[good - 1, c_theta] if good > 0 else log[n0, 0]
  res[9], res[10], res[11] = delivered[j, 0], delivered[j, 1], delivered[j, 2]
  res[12] = ref[n0 + good]


def _segment_single(step_address, m_address, d_address, ctrl, userdata, time_view, qpos, qvel,
                    act, n0, nstep, cmd_q, cmd_h, pw, h, di, df, stim, cmd_buf, pulse_buf, cnt,
                    slots, control, delivered, records, c_theta, c_omega, si, sf, angle_buf, sst,
                    noise, ref, log, res):
  """Parts 1 to 3 for the single env in one call (one dispatch from Python)."""
  segment_inputs(n0, nstep, cmd_q, cmd_h, pw, h, di, df, stim, cmd_buf, pulse_buf, cnt, slots,
                 control, delivered, res)
  n_ok = segment_step(step_address, m_address, d_address, ctrl, userdata, time_view, qpos, qvel,
                      act, n0, nstep, h, control, records)
  segment_sense(n0, n_ok, h, records, c_theta, c_omega, si, sf, angle_buf, sst, noise, ref,
                delivered, log, res)


def _batch_inputs(rows, starts, nstep, commands, h, di, df, stim, cmd_buf, pulse_buf, cnt, slots,
                  control, delivered, res):
  """Part 1 for the sub-envs ``rows`` of a vector env, each from its own row of the stacked
  (num_envs, ...) arrays (``starts``, ``commands`` (num_envs, 3): I_q, I_h, PW)."""
  for j in range(rows.shape[0]):
    i = rows[j]
    segment_inputs(starts[i], nstep, commands[i, 0], commands[i, 1], commands[i, 2], h, di[i],
                   df[i], stim[i], cmd_buf[i], pulse_buf[i], cnt[i], slots, control[i],
                   delivered[i], res[i])


def _batch_sense(rows, starts, nstep, h, records, c_theta, c_omega, si, sf, angle_buf, sst,
                 noise, ref, delivered, log, res):
  """Part 3 for the sub-envs ``rows``, ``records`` (len(rows), nstep, nrec) the rollout's."""
  for j in range(rows.shape[0]):
    i = rows[j]
    segment_sense(starts[i], nstep, h, records[j], c_theta, c_omega, si[i], sf[i],
                  angle_buf[i], sst[i], noise[i], ref, delivered[i], log[i], res[i])


segment_inputs = _compiled(_segment_inputs, deliver=_kernel.deliver)
segment_step = _compiled(_segment_step, call_step=_kernel.call_step)
segment_sense = _compiled(_segment_sense, sense=_kernel.sense)
batch_inputs = _compiled(_batch_inputs, segment_inputs=segment_inputs)
batch_sense = _compiled(_batch_sense, segment_sense=segment_sense)
segment_single = _compiled(_segment_single, segment_inputs=segment_inputs,
                           segment_step=segment_step, segment_sense=segment_sense)
