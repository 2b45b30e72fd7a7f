"""The simulation loop: one :func:`simulate` entry for the MuJoCo model and the analytic twin,
with its solver and its acceleration as objects.

One loop drives either backend. At every control instant (an integer number of physics steps)
it asks the command source for a stimulation command, validates it, and holds it; at every
physics step it maps the held command to the paper's input vector
U = (u_q, alpha_q, u_h, alpha_h) (:func:`fesmj.stimulator.muscle_inputs`; pulse-train timing is
sampled at the step's start time) and holds U over the step. Both backends therefore see the
same zero-order-held inputs.

- Solvers (in the spirit of diffrax's solver objects): :class:`FixedStep`, MuJoCo's integrator
  at the plant's step and the twin's kernel with the same method (:mod:`fesmj.loop.steppers`);
  :class:`Adaptive`, the twin by DOP853 piecewise over the held inputs
  (:mod:`fesmj.loop.adaptive`).
- :class:`Acceleration`: the plain Python path, or compiled code (the numba muscle callback,
  and the compiled closed loop :mod:`fesmj.loop.fast`), bit-identical to it.

The run's record and the boundary types are in :mod:`fesmj.loop.results`.

May use: mujoco, :mod:`fesmj.plant`, :mod:`fesmj.stimulator`, :mod:`fesmj.sensors`,
:mod:`fesmj.twin`, :mod:`fesmj.layouts`, the other modules of :mod:`fesmj.loop`.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import time
from typing import Callable

from fesmj.errors import InputError, JointRangeExceeded, SimulationDiverged
from fesmj.loop import fast
from fesmj.loop.adaptive import simulate_adaptive
from fesmj.loop.closed_loop import ClosedLoop
from fesmj.loop.delivery import control_instant, deliver, make_pipeline, sense
from fesmj.loop.results import (MAX_PHYSICS_STEPS, Backend, CommandSource, KneeState, SimResult,
                                backend_of, build_result, check_step_counts, steps_for,
                                open_loop, period_to_steps)
from fesmj.loop.steppers import TwinMethod, TwinStepper, MujocoStepper
from fesmj.layouts import OMEGA, THETA
from fesmj.plant.callbacks import muscle_callbacks
from fesmj.plant.model import Plant
from fesmj.sensors import SensorParams
from fesmj.stimulator import (MuscleInputs, StimulationCommand, StimulationParams, check_command,
                              check_command_finite)
from fesmj.twin import analytic

__all__ = ["Backend", "KneeState", "SimResult", "CommandSource", "simulate", "open_loop",
           "period_to_steps", "FixedStep", "Adaptive", "Acceleration", "MAX_PHYSICS_STEPS",
           "TwinMethod"]


@dataclasses.dataclass(frozen=True)
class FixedStep:
  """MuJoCo's integrator (the plant's ``opt.integrator``) at the plant's step; the twin follows
  it step for step (:class:`fesmj.loop.steppers.TwinMethod`)."""


@dataclasses.dataclass(frozen=True)
class Adaptive:
  """The analytic twin by ``scipy.integrate.solve_ivp`` (DOP853), one solve per interval over
  which the held inputs stay constant (no step straddles a discontinuity). ``rtol``, ``atol``:
  solve_ivp's tolerances (atol in the state's units: rad, rad/s, N, N/m)."""

  rtol: float = 1e-10
  atol: float = 1e-10

  def __post_init__(self):
    for name in ("rtol", "atol"):
      value = getattr(self, name)
      if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise InputError(f"Adaptive.{name}", value, "a finite tolerance > 0")


class Acceleration(enum.Enum):
  """Which code runs a simulation (results are bit-identical)."""

  AUTO = "auto"          # compiled where numba is installed (and no other act_dyn callback)
  COMPILED = "compiled"  # the numba muscle callback, and the compiled closed loop where it applies
  PLAIN = "plain"        # the reference path: the Python loop and the Python muscle callback


def simulate(plant: Plant, stim: StimulationParams, command: CommandSource, *, duration_s: float,
             backend: Backend | str = Backend.MUJOCO, initial: KneeState = KneeState(),
             solver: FixedStep | Adaptive = FixedStep(),
             acceleration: Acceleration | str = Acceleration.AUTO,
             control_period_steps: int | None = 1, record_every: int = 1,
             progress: Callable[[float], None] | None = None,
             external_torque: Callable[[float], float] | None = None,
             sensor: SensorParams = SensorParams(), seed: int | None = 0,
             budget_s: float | None = None) -> SimResult:
  """Runs one simulation of the knee under a command source.

  Args:
    plant: the compiled knee (:func:`fesmj.plant.model.load_plant`); its timestep and parameters are
      used by both backends.
    stim: stimulation parameters (recruitment, chemical input, current limit).
    command: called at every control instant with (t, angle, velocity) as the sensor
      measures them; its command is held until the next call and delivered by the stimulator
      device ``stim.device`` (:mod:`fesmj.loop.delivery`).
    duration_s: simulated time (s), rounded to whole physics steps.
    backend: ``mujoco`` (the MJCF with injected muscles) or ``analytic`` (the twin).
    initial: initial state; default rest (90 deg, relaxed muscles).
    control_period_steps: control period in physics steps (integer >= 1), or None: at the
      pulse onsets of the device ``stim.device`` (one command per pulse).
    record_every: keep every n-th step (and the last).
    progress: called with the simulated time (s) every 1000 steps and at the end.
    solver: :class:`FixedStep` (default: MuJoCo's integrator at the plant's step; the twin takes
      the same step) or :class:`Adaptive` (the twin only, open-loop sources only).
    acceleration: :class:`Acceleration`: ``plain`` (the reference path: the Python loop and the
      Python muscle callback), ``compiled`` (the numba muscle callback, and the compiled loop
      for a :class:`~fesmj.loop.closed_loop.ClosedLoop` whose controller has a compiled sample),
      or ``auto`` (compiled where numba is installed and no other act_dyn callback is
      installed). Bit-identical results (tested).
    external_torque: t (s) -> torque (N m, flexing positive) applied to the knee over each
      step from t (MuJoCo's ``qfrc_applied``); MuJoCo backend only.
    sensor: what the command source is told (:class:`fesmj.sensors.SensorParams`; default the
      ideal sensor: the true angle and velocity).
    seed: the sensor noise's seed (:func:`fesmj.sensors.sensor_noise`).
    budget_s: the command source's computation budget (s; None: a
      :class:`~fesmj.loop.closed_loop.ClosedLoop`'s, its controller's
      :attr:`controllers.Controller.budget_s`, else 0): each command is sent that long after the
      measurement it was computed from, then delivered after the device's latency
      (:mod:`fesmj.loop.delivery`); simulated, so that the result never depends on how long
      the source took on this machine.

  Raises:
    InputError: a bad argument or a command outside the stimulator's limits.
    SimulationDiverged: the state became non-finite; carries time, state and the partial result.
    JointRangeExceeded: the analytic twin left the joint range (it has no limit model).
  """
  backend = backend_of(backend)
  acceleration = acceleration_of(acceleration)
  if control_period_steps is None:
    check_step_counts(record_every=record_every)
  else:
    check_step_counts(control_period_steps=control_period_steps, record_every=record_every)
  h = plant.timestep_s
  n_steps = steps_for(duration_s, h)
  if budget_s is None:
    budget_s = command.budget_s if isinstance(command, ClosedLoop) else 0.0
  pipe = make_pipeline(plant.params, stim, sensor, timestep_s=h, n_steps=n_steps,
                       control_period_steps=control_period_steps, seed=seed,
                       budget_s=budget_s)
  if isinstance(solver, Adaptive):
    if not sensor.ideal:
      raise InputError("sensor.kind", sensor.kind.value, "ideal with the Adaptive solver (it "
                       "runs open-loop sources, which read no sensor)")
    if backend is not Backend.ANALYTIC:
      raise InputError("solver", "Adaptive", "FixedStep with the MuJoCo backend (MuJoCo steps "
                       "at its own fixed step); Adaptive runs the analytic twin")
    if isinstance(command, ClosedLoop) or external_torque is not None:
      raise InputError("solver", "Adaptive", "an open-loop command source and no external "
                       "torque (the adaptive reference integrates held inputs)")
    return simulate_adaptive(plant, stim, lambda t: command(t, math.nan, math.nan),
                             duration_s=duration_s, initial=initial, pipe=pipe,
                             record_every=record_every, rtol=solver.rtol, atol=solver.atol)
  if not isinstance(solver, FixedStep):
    raise InputError("solver", solver, "fesmj.FixedStep() or fesmj.Adaptive(rtol, atol)")
  if (acceleration is not Acceleration.PLAIN and isinstance(command, ClosedLoop)
      and fast.supports(command.controller, backend.value, external_torque)):
    sim, log = fast.run_compiled(plant, stim, command.controller, command.reference,
                                 backend=backend.value, duration_s=duration_s, pipe=pipe,
                                 record_every=record_every, initial=initial)
    command.set_log(log)
    return sim
  if external_torque is not None and backend is not Backend.MUJOCO:
    raise InputError("external_torque", "given", "None with the analytic backend (MuJoCo only)")
  params = plant.params
  initial.check(params)
  if backend is Backend.MUJOCO:
    stepper = MujocoStepper(plant, initial)
  else:
    stepper = TwinStepper(plant, initial)
  lo, hi = params.range_rad
  rows: list[tuple] = []
  x = stepper.state()
  inputs = None
  direct = None  # U held from a MuscleInputs command, else None
  currents = (math.nan, math.nan, math.nan)
  measured = (math.nan, math.nan)
  cps, on_pulses, f = pipe.control_period_steps, pipe.on_pulses, pipe.frequency_hz
  stage = (h, pipe.di, pipe.df, pipe.stim, pipe.cmd_buf, pipe.pulse_buf, pipe.cnt)
  start = time.perf_counter()

  def partial() -> SimResult:
    return build_result(rows, plant, backend, time.perf_counter() - start, stepper.warnings(),
                        clipped_commands=pipe.clipped_commands, pulses=pipe.pulses)

  def run() -> None:
    nonlocal x, inputs, direct, currents, measured
    cmd = None
    for n in range(n_steps):
      t = n * h
      angle, rate = sense(n, x[THETA], x[OMEGA], pipe.si, pipe.sf, pipe.angle_buf, pipe.sst,
                          pipe.noise)
      measured = (float(angle), float(rate))  # plain floats for the controller (exact)
      if control_instant(n, cps, on_pulses, h, f):
        cmd = command(t, measured[0], measured[1])
        if not isinstance(cmd, (StimulationCommand, MuscleInputs)):
          raise InputError("the command source's return value", cmd,
                           "a fesmj.StimulationCommand or a fesmj.MuscleInputs at every control "
                           f"instant (at t={t:g} s it returned {type(cmd).__name__})")
        if isinstance(cmd, MuscleInputs):
          if plant.params.pulse_driven_muscles:
            raise InputError("the command source's return value", "MuscleInputs",
                             "a StimulationCommand with a pulse-driven muscle (its input is "
                             "its pulses' calcium release, which the delivery stage makes) "
                             f"(at t={t:g} s)")
          if not pipe.trivial:
            raise InputError("the command source's return value", "MuscleInputs",
                             "a StimulationCommand with a stimulator device, a latency or an "
                             "electromechanical delay (MuscleInputs set U directly, past "
                             f"them) (at t={t:g} s)")
          direct = cmd.as_tuple()
          currents = (math.nan, math.nan, math.nan)
        else:
          if pipe.device:  # a device clips what it cannot deliver, and counts it
            check_command_finite(cmd, t)
          else:
            check_command(cmd, stim, t)
          direct = None
      if direct is not None:  # MuscleInputs bypass the device, the latency and the EMD
        inputs = direct
      else:
        out = deliver(n, cmd.current_q_ma, cmd.current_h_ma, cmd.pulse_width_us, *stage)
        inputs, currents = tuple(map(float, out[:4])), tuple(map(float, out[4:]))
      if n % record_every == 0:
        rows.append((t, *x, *inputs, *currents, *measured))  # layouts.ROW_LAYOUT order
      if external_torque is not None:
        stepper.d.qfrc_applied[plant.dof_adr] = external_torque(t)
      ok = stepper.step(inputs)
      x_next = stepper.state()
      if not ok or not all(math.isfinite(v) for v in x_next):
        raise SimulationDiverged("the simulation diverged", time_s=t,
                                 state=dict(zip(analytic.STATE_NAMES, x)),
                                 partial=partial())
      if backend is Backend.ANALYTIC and not lo <= x_next[4] <= hi:
        # The time of the state outside the range, (n + 1) h from the step count as the
        # compiled loop computes it (fesmj.loop.fast): t + h differs from it in the last bit
        # for many step counts (at h = 1e-4 s, n = 934 or 2010 among others).
        raise JointRangeExceeded(
            f"knee angle {math.degrees(x_next[4]):.4g} deg left the joint range "
            f"[{math.degrees(lo):g}, {math.degrees(hi):g}] deg; the analytic twin has no "
            "joint-limit model, choose a scenario that stays inside", time_s=(n + 1) * h,
            state=dict(zip(analytic.STATE_NAMES, x_next)), partial=partial())
      x = x_next
      if progress is not None and n % 1000 == 999:
        progress((n + 1) * h)
    rows.append((n_steps * h, *x, *inputs, *currents, *measured))
    if progress is not None:
      progress(n_steps * h)

  if backend is Backend.MUJOCO:
    with _callbacks_for(plant, acceleration):
      run()
  else:
    run()
  return partial()


def _callbacks_for(plant: Plant, acceleration: Acceleration):
  """The callback context of the chosen acceleration (see :func:`simulate`): the muscles, and
  the passive knee moment where the plant has one (``joint.passive_moment`` not ``none``)."""
  import contextlib

  from fesmj.plant import compiled
  from fesmj.plant.callback_state import installed_callbacks
  from fesmj.plant.callbacks import passive_callbacks
  from fesmj.plant.params import PassiveMoment

  def use_compiled(name: str) -> bool:
    return acceleration is Acceleration.COMPILED or (
        acceleration is Acceleration.AUTO and compiled.available()
        and installed_callbacks()[name] is None)

  blocks = [compiled.compiled_muscle_callbacks(plant) if use_compiled("mjcb_act_dyn")
            else muscle_callbacks(plant)]
  if plant.params.joint.passive_moment is not PassiveMoment.NONE:
    blocks.append(compiled.compiled_passive_callbacks(plant) if use_compiled("mjcb_passive")
                  else passive_callbacks(plant))
  stack = contextlib.ExitStack()

  @contextlib.contextmanager
  def all_installed():
    with stack:
      for block in blocks:
        stack.enter_context(block)
      yield
  return all_installed()


def acceleration_of(value: Acceleration | str) -> Acceleration:
  if isinstance(value, Acceleration):
    return value
  try:
    return Acceleration(value)
  except ValueError:
    raise InputError("acceleration", value,
                     f"one of {', '.join(a.value for a in Acceleration)}") from None
