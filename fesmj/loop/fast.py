"""The compiled closed loop: the HOSM controller, the stimulator and MuJoCo's step in one
numba-compiled loop, bit-identical to :func:`fesmj.loop.simulate.simulate` with
:class:`fesmj.loop.closed_loop.ClosedLoop` (tested).

The Python loop costs about 10 us per physics step in interpreter overhead (controller object,
command record, input mapping, recording), twice MuJoCo's own step. Here the same pure functions
the Python path calls (:func:`controllers.base.sliding_variable`,
:func:`controllers.hosm.prescribed_convergence_step` or
:func:`controllers.hosm.direct_convergence_control`, :func:`controllers.base.allocate`,
:func:`fesmj.stimulator.recruited_fraction`, :func:`fesmj.stimulator.chemical_rate`) are
compiled with ``numba.njit`` (no fast-math: the same IEEE operations in the same order) and
called from one compiled loop, which calls ``mj_step`` through its C address (taken from
MuJoCo's own shared library at run time, so nothing process-specific is compiled in and the code
is cached on disk). The muscles come from the compiled ``mjcb_act_dyn``
(:mod:`fesmj.plant.compiled`), installed around the loop, with the compiled ``mjcb_passive``
where the plant has a passive knee moment. The reference is sampled at the
control instants beforehand, in Python.

The analytic twin gets the same treatment (its RK4 and semi-implicit Euler are
:mod:`fesmj.twin.kernel`'s, compiled). The two loops are cached on disk under a key of all the
source they compile, callees included, and the versions (:mod:`fesmj.jit`), so an edit of any
law they inline recompiles them. Supported: either backend, a controller with a compiled sample
(:func:`compiled_sample`: ``hosm`` in either ``ctrl.form`` with the finite-difference y2 and
no feedforward), any
reference and stimulation mode, no external torque. Anything else runs the Python loop
(:func:`supports` says which); results are the same either way.

May use: :mod:`fesmj.errors`, :mod:`fesmj.jit`, :mod:`fesmj.layouts`, :mod:`fesmj.loop`,
:mod:`fesmj.loop.results`, :mod:`fesmj.loop.steppers`, :mod:`fesmj.plant`,
:mod:`fesmj.plant.callback_state`, :mod:`fesmj.plant.compiled`, mujoco, numpy.
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import math
import os
import time

import mujoco
import numpy as np

from fesmj.errors import InputError, SimulationDiverged

__all__ = ["CompiledSample", "compiled_sample", "supports", "run_compiled"]

_STEP_ADDRESS: int | None = None


def _mujoco_library() -> ctypes.CDLL:
  """MuJoCo's own shared library, the one the ``mujoco`` package loaded."""
  folder = os.path.dirname(mujoco.__file__)
  names = sorted(f for f in os.listdir(folder) if f.startswith("libmujoco.so"))
  if not names:
    raise RuntimeError("MuJoCo's shared library was not found next to the mujoco package")
  return ctypes.CDLL(os.path.join(folder, names[-1]))


def mj_step_address() -> int:
  """The C address of ``mj_step`` (compiled loops call it; nothing process-specific is
  compiled in)."""
  global _STEP_ADDRESS
  if _STEP_ADDRESS is None:
    _STEP_ADDRESS = int(ctypes.cast(_mujoco_library().mj_step, ctypes.c_void_p).value)
  return _STEP_ADDRESS


@functools.lru_cache(maxsize=None)
def callback_slot_address(name: str) -> int:
  """The address of MuJoCo's process-global callback pointer ``name`` (``"mjcb_act_dyn"``,
  ``"mjcb_passive"``): a compiled loop that installs its callback itself writes it there and
  restores it (:mod:`fesmj.envs.kernel`). ``mujoco.get_mjcb_*`` report what Python installed."""
  from fesmj.plant.callback_state import CALLBACK_NAMES
  if name not in CALLBACK_NAMES:
    raise ValueError(f"{name!r} is not one of MuJoCo's callbacks {CALLBACK_NAMES}")
  return int(ctypes.addressof(ctypes.c_void_p.in_dll(_mujoco_library(), name)))


_CACHE_ENABLED: set[int] = set()


def _cached(loop):
  """``loop`` (a kernel entry point) with numba's disk cache enabled under the key of
  everything it compiles (:func:`fesmj.jit.enable_disk_cache`), once per process."""
  if id(loop) not in _CACHE_ENABLED:
    from fesmj import jit
    jit.enable_disk_cache(loop)
    _CACHE_ENABLED.add(id(loop))
  return loop


@dataclasses.dataclass(frozen=True)
class CompiledSample:
  """What a controller gives the compiled loop (its ``compiled_sample()`` method): a numba
  function ``(u, last, first, angle, velocity, ref_angle, ref_rate, law, alloc) -> (u, s, I_q,
  I_h)`` (state u and the last sliding variable; currents in mA), the float arrays it reads,
  and the pulse width (us) its commands carry: the compiled loop takes the pulse width from the
  controller's commands, as the Python loop does (one path from ``stim.pulse_width_us`` to the
  muscle: the stimulation, the controller's allocation, its commands). A controller without one
  runs the Python loop."""

  function: object
  law: np.ndarray
  alloc: np.ndarray
  pulse_width_us: float


def compiled_sample(controller) -> CompiledSample | None:
  """The controller's compiled sample (its ``compiled_sample()``, declared on
  :class:`controllers.Controller`), or None: it has none for these settings, or it is a
  command source of another kind (any object the loop can call)."""
  method = getattr(controller, "compiled_sample", None)  # the loop takes any command source
  return method() if callable(method) else None


def supports(controller, backend: str, external_torque) -> bool:
  """Whether :func:`run_compiled` can run this combination (else use the Python loop)."""
  from fesmj.plant import compiled
  from fesmj.plant.callback_state import installed_callbacks
  return (compiled.available() and backend in ("mujoco", "analytic") and external_torque is None
          and installed_callbacks()["mjcb_act_dyn"] is None
          and installed_callbacks()["mjcb_passive"] is None
          and compiled_sample(controller) is not None)


def time_view(data: mujoco.MjData) -> np.ndarray:
  """A (1,) float64 view of ``data.time`` (offset found by a distinctive value, verified)."""
  from fesmj.plant.compiled import find_words
  saved = data.time
  probe = 8765.4321  # a distinctive value: the first 8-byte word holding it is mjData.time
  data.time = probe
  try:
    offset = find_words(data._address, {"time": int(np.float64(probe).view(np.uint64))})["time"]
  finally:
    data.time = saved
  view = np.ctypeslib.as_array((ctypes.c_double * 1).from_address(data._address + offset))
  data.time = 1.25
  ok = view[0] == 1.25
  data.time = saved
  if not ok:
    raise RuntimeError("mjData.time offset did not verify")
  return view


def run_compiled(plant, stim, controller, reference, *, backend: str, duration_s: float,
                 pipe, record_every: int, initial):
  """Runs the compiled loop on ``backend`` (``mujoco`` or ``analytic``); returns
  (SimResult, log (n_samples, 5): t, ref, ref rate, s, u).

  Raises :class:`SimulationDiverged` / :class:`JointRangeExceeded` (with the partial result)
  as the Python loop does.
  """
  from fesmj import layouts
  from fesmj.errors import JointRangeExceeded
  from fesmj.layouts import LoopStatus, pack_plant
  from fesmj.loop.results import Backend, build_result, steps_for
  from fesmj.loop.steppers import TwinMethod, MujocoStepper

  initial.check(plant.params)
  h = plant.timestep_s
  n_steps = steps_for(duration_s, h)
  cps = pipe.control_period_steps
  control_steps = pipe.control_steps(n_steps, h)
  n_ctrl = len(control_steps)
  ref = np.empty((n_ctrl, 2))
  for k, n in enumerate(control_steps):
    ref[k] = reference(int(n) * h)
  delivery = (pipe.di, pipe.df, pipe.stim, pipe.cmd_buf, pipe.pulse_buf, pipe.cnt)
  sensor = (pipe.si, pipe.sf, pipe.angle_buf, pipe.sst, pipe.noise)
  sample = compiled_sample(controller)
  control = (ref, sample.law, sample.alloc, float(sample.pulse_width_us))
  # Recorded rows (ceil(n_steps / record_every)), the final state, and one spare row that holds
  # the last finite state when a run stops.
  rows = np.empty((n_steps // record_every + 3, layouts.N_ROW_COLUMNS))
  log = np.empty((n_ctrl, 5))
  iq, ih = plant.actuator_ids
  aq, ah = plant.act_adr
  ints = np.array([dict(qpos_adr=plant.qpos_adr, dof_adr=plant.dof_adr, act_adr_q=aq,
                        act_adr_h=ah, actuator_q=iq, actuator_h=ih, n_steps=n_steps,
                        control_period_steps=cps, record_every=record_every)[name]
                   for name in layouts.LOOP_INTS], dtype=np.int64)
  from fesmj.loop import fast_kernel as kernel
  mujoco_loop, twin_loop = kernel.loops_for(sample.function)
  if backend == "mujoco":
    import contextlib

    from fesmj.plant.compiled import compiled_muscle_callbacks, compiled_passive_callbacks
    from fesmj.plant.params import PassiveMoment
    stepper = MujocoStepper(plant, initial)
    d, m = stepper.d, plant.model
    clock = time_view(d)
    callbacks = compiled_muscle_callbacks(plant)  # offsets and compiled code, before timing
    passive = (compiled_passive_callbacks(plant)
               if plant.params.joint.passive_moment is not PassiveMoment.NONE
               else contextlib.nullcontext())
    mj = (mj_step_address(), m._address, d._address, d.qpos, d.qvel, d.act, d.ctrl,
          d.userdata, clock, plant.state_addresses())
    start = time.perf_counter()
    loop = _cached(mujoco_loop)
    with callbacks, passive:
      status, n_rows, n_at = loop(mj, ints, h, control, delivery, sensor, rows, log)
    wall = time.perf_counter() - start
    result = build_result(rows[:n_rows], plant, Backend.MUJOCO, wall, stepper.warnings(),
                          clipped_commands=pipe.clipped_commands, pulses=pipe.pulses)
  else:
    method = TwinMethod.for_plant(plant)
    lo, hi = plant.params.range_rad
    loop = _cached(twin_loop)
    start = time.perf_counter()
    twin = (np.array(pack_plant(plant.params)), method is TwinMethod.RK4,
            method is TwinMethod.EULER_IMPLICIT_DAMPING, lo, hi)
    status, n_rows, n_at = loop(np.array(initial.as_vector(), dtype=float), ints, h, control,
                                delivery, sensor, twin, rows, log)
    wall = time.perf_counter() - start
    result = build_result(rows[:n_rows], plant, Backend.ANALYTIC, wall, {},
                          clipped_commands=pipe.clipped_commands, pulses=pipe.pulses)
  status = LoopStatus(status)
  first = layouts.ROW_STATE
  state = (dict(zip(layouts.STATE_NAMES,
                    (float(v) for v in rows[n_rows, first:first + layouts.N_STATE])))
           if status in (LoopStatus.DIVERGED, LoopStatus.LEFT_RANGE) else {})
  if status is LoopStatus.DIVERGED:
    raise SimulationDiverged("the simulation diverged", time_s=n_at * h, state=state,
                             partial=result)
  if status is LoopStatus.LEFT_RANGE:
    angle = state["theta"]
    lo_deg, hi_deg = (math.degrees(v) for v in plant.params.range_rad)
    raise JointRangeExceeded(
        f"knee angle {math.degrees(angle):.4g} deg left the joint range [{lo_deg:g}, "
        f"{hi_deg:g}] deg; the analytic twin has no joint-limit model, choose a scenario that "
        "stays inside", time_s=(n_at + 1) * h, state=state, partial=result)
  if status is LoopStatus.BAD_COMMAND:
    raise InputError("command.current_q_ma", "nan", f"a finite current (at t={n_at * h:g} s)")
  return result, log
