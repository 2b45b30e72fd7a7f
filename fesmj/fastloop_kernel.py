"""numba kernels of :mod:`fesmj.fastloop` (imported only when numba is installed).

Every law here is the Python path's own function, compiled: the loop below is
:func:`fesmj.simulate.simulate`'s loop with :class:`fesmj.tracking.ClosedLoop` and
:class:`controllers.hosm.PrescribedConvergence`, statement for statement.
"""

import math
import types as _pytypes

import numpy as np

import numba
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from controllers import base as _base
from controllers import hosm as _hosm
from fesmj import muscle as _muscle

_jit = numba.njit(cache=True, error_model="numpy")
#: small helpers inlined into the loops at numba's IR level (no call overhead per step).
_inline = numba.njit(cache=True, inline="always", error_model="numpy")


def _compiled(function, **callees):
  """``function`` compiled, with the functions it calls by name replaced by their compiled
  versions (numba calls only compiled code): the same source, no copy of it."""
  if callees:
    function = _pytypes.FunctionType(function.__code__, {**function.__globals__, **callees},
                                     function.__name__, function.__defaults__,
                                     function.__closure__)
  return _jit(function)


sign = _compiled(_base.sign)
sliding_variable = _compiled(_base.sliding_variable)
allocate = _compiled(_base.allocate)
recruited_fraction = _compiled(_muscle.recruited_fraction)
chemical_rate = _compiled(_muscle.chemical_rate)
convergence_curve = _compiled(_hosm.convergence_curve, sign=sign)
prescribed_convergence_step = _compiled(_hosm.prescribed_convergence_step, sign=sign,
                                        convergence_curve=convergence_curve)


@_inline
def control_sample(u, last, first, angle, velocity, ra, rv, law, alloc):
  """One controller sample (ClosedLoop + PrescribedConvergence + CoContraction): returns
  (u, s, I_q, I_h)."""
  y1 = sliding_variable(angle, velocity, ra, rv, law[0])
  y2 = 0.0 if first else (y1 - last) / law[1]
  u = prescribed_convergence_step(u, y1, y2, law[1], law[2], law[3], law[4], law[5])
  cur_q, cur_h = allocate(u, alloc[0], alloc[1], alloc[2], alloc[3])
  return u, y1, cur_q, cur_h


@_inline
def stimulator_inputs(cur_q, cur_h, t, pw, stim):
  """fesmj.muscle.muscle_inputs: (u_q, alpha_q, u_h, alpha_h)."""
  smooth, pulse = stim[2] > 0.5, stim[5] > 0.5
  return (chemical_rate(cur_q, t, stim[3], stim[4], pulse, stim[6], stim[7]),
          recruited_fraction(cur_q, pw, stim[0], stim[1], smooth),
          chemical_rate(cur_h, t, stim[3], stim[4], pulse, stim[6], stim[7]),
          recruited_fraction(cur_h, pw, stim[0], stim[1], smooth))


@_inline
def write_row(row, t, x, inputs, cur_q, cur_h, pw):
  row[0] = t
  for i in range(6):
    row[1 + i] = x[i]
  row[7], row[8], row[9], row[10] = inputs[0], inputs[1], inputs[2], inputs[3]
  row[11], row[12], row[13] = cur_q, cur_h, pw


@_inline
def before_step(n, h, cps, rec_every, x, u, last, cur_q, cur_h, ref, law, alloc, stim, rows, r,
                log):
  """The loop's work before the physics step n: a controller sample every cps steps (logged),
  the stimulator inputs, and every rec_every steps a recorded row. Returns
  (ok, u, s, I_q, I_h, inputs, rows written); ok False: a non-finite command."""
  t = n * h
  pw = alloc[4]
  ok = True
  if n % cps == 0:
    k = n // cps
    u, last, cur_q, cur_h = control_sample(u, last, n == 0, x[4], x[5], ref[k, 0], ref[k, 1],
                                           law, alloc)
    log[k, 0], log[k, 1], log[k, 2], log[k, 3], log[k, 4] = t, ref[k, 0], ref[k, 1], last, u
    ok = math.isfinite(cur_q) and math.isfinite(cur_h)
  inputs = stimulator_inputs(cur_q, cur_h, t, pw, stim)
  if ok and n % rec_every == 0:
    write_row(rows[r], t, x, inputs, cur_q, cur_h, pw)
    r += 1
  return ok, u, last, cur_q, cur_h, inputs, r


@intrinsic
def _call_step(typingctx, function, model, data):
  """Calls the C function ``void f(const mjModel*, mjData*)`` at address ``function``."""
  sig = types.void(types.int64, types.int64, types.int64)

  def codegen(context, builder, signature, args):
    address, m, d = args
    pointer = ir.IntType(8).as_pointer()
    fnty = ir.FunctionType(ir.VoidType(), [pointer, pointer])
    fn = builder.inttoptr(address, fnty.as_pointer())
    builder.call(fn, [builder.inttoptr(m, pointer), builder.inttoptr(d, pointer)])
    return context.get_dummy_value()
  return sig, codegen


@_jit
def hosm_mujoco_loop(step_address, m_address, d_address, qpos, qvel, act, ctrl, userdata,
                     time_view, ints, h, ref, law, alloc, stim, rows, log):
  """Returns (status 0 ok / 1 diverged / 2 non-finite command, rows written, step index); on
  1, rows[rows written] holds the last finite state."""
  qadr, dadr, aq, ah, iq, ih = ints[0], ints[1], ints[2], ints[3], ints[4], ints[5]
  n_steps, cps, rec_every = ints[6], ints[7], ints[8]
  x = np.array([act[aq], act[ah], act[aq + 1], act[ah + 1], qpos[qadr], qvel[dadr]])
  nxt = np.empty(6)
  u = last = cur_q = cur_h = 0.0
  inputs = (0.0, 0.0, 0.0, 0.0)
  r = 0
  for n in range(n_steps):
    ok, u, last, cur_q, cur_h, inputs, r = before_step(n, h, cps, rec_every, x, u, last, cur_q,
                                                       cur_h, ref, law, alloc, stim, rows, r,
                                                       log)
    if not ok:
      return 2, r, n
    userdata[iq], ctrl[iq], userdata[ih], ctrl[ih] = inputs[0], inputs[1], inputs[2], inputs[3]
    _call_step(step_address, m_address, d_address)
    nxt[0], nxt[1], nxt[2], nxt[3] = act[aq], act[ah], act[aq + 1], act[ah + 1]
    nxt[4], nxt[5] = qpos[qadr], qvel[dadr]
    # MuJoCo resets mjData (time back to 0) when it meets a bad state: as _MujocoStepper.
    ok = abs(time_view[0] - (n + 1) * h) < 0.5 * h
    for i in range(6):
      ok = ok and math.isfinite(nxt[i])
    if not ok:
      write_row(rows[r], n * h, x, inputs, cur_q, cur_h, alloc[4])
      return 1, r, n
    x[:] = nxt
  write_row(rows[r], n_steps * h, x, inputs, cur_q, cur_h, alloc[4])
  return 0, r + 1, n_steps

contractile_rates = _compiled(_muscle.contractile_rates)
tendon_force = _compiled(_muscle.tendon_force)


@_jit
def rhs(x, uq, alq, uh, alh, P):
  """fesmj.analytic.rhs on plain numbers. P: r, L0, L_ii, F0/K0/K_s/L_c0 (quadriceps then
  hamstrings), m, g, beta L1, I, F_v."""
  k_q, k_h, f_q, f_h, theta, omega = x[0], x[1], x[2], x[3], x[4], x[5]
  r, l0, lii = P[0], P[1], P[2]
  d_h = (l0 * lii * math.sin(theta)
         / math.sqrt(l0 * l0 + lii * lii + 2.0 * l0 * lii * math.cos(theta)))
  dk_q, df_q = contractile_rates(k_q, f_q, r * omega, uq, alq, P[3], P[4], P[5], P[6])
  dk_h, df_h = contractile_rates(k_h, f_h, -d_h * omega, uh, alh, P[7], P[8], P[9], P[10])
  torque = (-r * tendon_force(f_q) + d_h * tendon_force(f_h)
            + P[11] * P[12] * P[13] * math.cos(theta) - P[15] * omega)
  return (dk_q, dk_h, df_q, df_h, omega, torque / P[14])


@_jit
def rk4_step(x, uq, alq, uh, alh, h, P, out):
  # fesmj.analytic.rk4_step, same operations in the same order.
  k1 = rhs(x, uq, alq, uh, alh, P)
  x2 = np.empty(6)
  for i in range(6):
    x2[i] = x[i] + 0.5 * h * k1[i]
  k2 = rhs(x2, uq, alq, uh, alh, P)
  x3 = np.empty(6)
  for i in range(6):
    x3[i] = x[i] + 0.5 * h * k2[i]
  k3 = rhs(x3, uq, alq, uh, alh, P)
  x4 = np.empty(6)
  for i in range(6):
    x4[i] = x[i] + h * k3[i]
  k4 = rhs(x4, uq, alq, uh, alh, P)
  for i in range(6):
    out[i] = x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@_jit
def euler_step(x, uq, alq, uh, alh, h, P, implicit, out):
  # fesmj.analytic.semi_implicit_euler_step
  dx = rhs(x, uq, alq, uh, alh, P)
  acc = dx[5]
  if implicit:
    inertia = P[14]
    acc *= inertia / (inertia + h * P[15])
  omega = x[5] + h * acc
  for i in range(4):
    out[i] = x[i] + h * dx[i]
  out[4] = x[4] + h * omega
  out[5] = omega


@_jit
def hosm_analytic_loop(x_init, ints, h, ref, law, alloc, stim, P, method, lo, hi, rows, log):
  """The twin's loop (fesmj.simulate with _AnalyticStepper). method 0 RK4, 1 Euler with
  implicit damping, 2 Euler without. Returns (status 0 ok / 1 diverged / 2 non-finite command /
  3 left the joint range, rows written, step index); on 1 and 3 rows[rows written] holds the
  state (3: the state outside the range, at t + h)."""
  n_steps, cps, rec_every = ints[6], ints[7], ints[8]
  x = x_init.copy()
  nxt = np.empty(6)
  u = last = cur_q = cur_h = 0.0
  inputs = (0.0, 0.0, 0.0, 0.0)
  r = 0
  for n in range(n_steps):
    ok, u, last, cur_q, cur_h, inputs, r = before_step(n, h, cps, rec_every, x, u, last, cur_q,
                                                       cur_h, ref, law, alloc, stim, rows, r,
                                                       log)
    if not ok:
      return 2, r, n
    if method == 0:
      rk4_step(x, inputs[0], inputs[1], inputs[2], inputs[3], h, P, nxt)
    else:
      euler_step(x, inputs[0], inputs[1], inputs[2], inputs[3], h, P, method == 1, nxt)
    finite = True
    for i in range(6):
      finite = finite and math.isfinite(nxt[i])
    if not finite:
      write_row(rows[r], n * h, x, inputs, cur_q, cur_h, alloc[4])
      return 1, r, n
    if not (lo <= nxt[4] <= hi):
      write_row(rows[r], (n + 1) * h, nxt, inputs, cur_q, cur_h, alloc[4])
      return 3, r, n
    x[:] = nxt
  write_row(rows[r], n_steps * h, x, inputs, cur_q, cur_h, alloc[4])
  return 0, r + 1, n_steps
