"""The physical limit of a loop (``fesmj optimal SCENARIO``): the optimal stimulation sequence,
replayed open loop on the exact model.

:func:`optimal_run` builds the loop of a run configuration (plant, device, delays: exactly what
``fesmj run`` would run), solves the optimal-control problem of :mod:`fesmj.optimal.problem`
on it, rounds the continuous optimum to the device's current grid (a device takes 2 mA steps:
fesmj solves the continuous problem, then rounds to the grid pulse by pulse on the model,
:func:`sequential_rounding`, and replays; the rounding is part of what the replay measures), and
replays the sequence open loop through
:func:`fesmj.loop.simulate.simulate`, the loop of ``fesmj run``, on MuJoCo and on the twin.
The figure reported (``rms_error_deg``) is the replay's on the chosen backend; the optimiser's
own prediction and the replay's deviation from it are reported beside it. The optimiser knows
the whole reference and the exact model, so its replayed error bounds from below what a
feedback controller can reach on that loop (up to the optimiser finding a local optimum: IPOPT
is a local method, and the problem is not convex), where IPOPT converged: a solve stopped
before a KKT point (``optimal.converged`` false beside IPOPT's ``ipopt_status`` in the metrics;
``fesmj optimal`` then says NOT CONVERGED and exits with status 5) replays the last sequence
it had, whose error is only an upper bound on the limit.

The ideal stimulator has no pulse clock: the optimiser holds each value for ``opt.period_s``
(default 10 ms, a choice), and the replay samples at that period.

May use: :mod:`fesmj.optimal`, :mod:`fesmj.config`, :mod:`fesmj.tracking`, :mod:`fesmj.loop`,
:mod:`fesmj.layouts`, :mod:`fesmj.records`, :mod:`fesmj.sensors`, :mod:`fesmj.stimulator`,
:mod:`fesmj.outputs.files`, numpy.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

import numpy as np

from fesmj.config import RunConfig
from fesmj.errors import InputError
from fesmj.layouts import pack_plant
from fesmj.loop.simulate import steps_for
from fesmj.optimal.symbolic import Smoothing
from fesmj.outputs.files import versions
from fesmj.optimal.problem import MuscleDrive, ShootingProblem, Solution
from fesmj.optimal.schedule import LoopTiming, loop_segments, pulse_driven_timing
from fesmj.records import apply_overrides, documented, plain, quantity, validate_fields
from fesmj.sensors import latency_steps
from fesmj.stimulator import STIM_MAX_CHARGE_PER_PHASE_UC, RecruitmentShape, StimulationCommand
from fesmj.stimulator import StimulationMode
from fesmj.stimulator.devices import deliverable
from fesmj.tracking import TrackingRun, prepare_run, record_run

__all__ = ["OptimalOptions", "OptimalRun", "optimal_run", "split_options", "loop_problem",
           "sequential_rounding"]


@documented
@dataclasses.dataclass(frozen=True)
class OptimalOptions:
  """Settings of the optimal-control problem (``--set opt.KEY=VALUE``)."""

  period_s: float = quantity(
      0.01, "s", lo=0.0, lo_open=True,
      source="[choice] the ideal stimulator's control period (it has no pulse clock): 10 ms, a "
             "tenth of the muscle's 70-100 ms time constants; a device's pulse period replaces it")
  step_s: float = quantity(
      5e-3, "s", lo=0.0, lo_open=True,
      source="[choice] the optimiser's longest RK4 substep: 5 ms, 1/20 of the knee's fastest "
             "period on these plants (about 0.1 s); the replay steps at the plant's 1e-4 s")
  charge_weight: float = quantity(
      0.0, "deg^2/mC", lo=0.0,
      source="[choice] the charge penalty; 0: the pure tracking limit")
  effort_weight: float = quantity(
      1e-7, "deg^2/mA^2", lo=0.0,
      source="[choice] a small quadratic penalty on the currents that makes the optimum unique "
             "where the error does not depend on a current (1e-7 deg^2/mA^2: under 1e-3 deg^2 "
             "at 80 mA on both muscles over a run)")
  max_iterations: float = quantity(
      400, "-", lo=1.0, whole=True, source="[choice] IPOPT's iteration limit")
  guess_fraction: float = quantity(
      0.3, "-", lo=0.0, hi=1.0,
      source="[choice] the initial guess: every current at this recruited fraction (from below "
             "the threshold the recruitment is flat and IPOPT sees no gradient)")

  def __post_init__(self):
    validate_fields(self)


def split_options(overrides: Mapping[str, Any]) -> tuple[dict[str, Any], OptimalOptions,
                                                         Smoothing]:
  """(the run's overrides, the ``opt.*`` options, the ``smooth.*`` widths) of dotted overrides."""
  run, opt, smooth = {}, {}, {}
  for key, value in overrides.items():
    if key.startswith("opt."):
      opt[key[4:]] = value
    elif key.startswith("smooth."):
      smooth[key[7:]] = value
    else:
      run[key] = value
  return (run, apply_overrides(OptimalOptions(), opt, "opt."),
          apply_overrides(Smoothing(), smooth, "smooth."))


@dataclasses.dataclass(frozen=True)
class OptimalRun:
  """The optimum and its replay. ``run``: the replay on the chosen backend (a
  :class:`fesmj.tracking.TrackingRun`, its metrics with the optimiser's figures);
  ``other``: the replay on the other backend; ``solution``: the IPOPT solve;
  ``currents_ma`` (n_commands, 2): the replayed sequence (on the device's grid)."""

  run: TrackingRun
  other: TrackingRun
  solution: Solution
  currents_ma: np.ndarray
  instants_s: np.ndarray


class _Playback:
  """A command source that plays a sequence back, one row per control instant, and ignores
  the measurement; ``signals`` as a controller's (s NaN, u = (I_q - I_h) / I_max)."""

  @dataclasses.dataclass(frozen=True)
  class Signals:
    s: float = math.nan
    u: float = 0.0

  def __init__(self, currents_ma, instants_s, pulse_width_us, max_current_ma):
    self.currents, self.instants = np.asarray(currents_ma), np.asarray(instants_s)
    self.pulse_width_us, self.max_current_ma = pulse_width_us, max_current_ma
    self.k, self.signals = 0, self.Signals()

  def __call__(self, time_s, angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s):
    del angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s
    k = self.k
    if k >= len(self.currents) or abs(self.instants[k] - time_s) > 1e-9:
      raise RuntimeError(f"playback out of step at t = {time_s} s (sample {k})")
    self.k += 1
    i_q, i_h = (float(v) for v in self.currents[k])
    self.signals = self.Signals(u=(i_q - i_h) / self.max_current_ma)
    return StimulationCommand(current_q_ma=i_q, current_h_ma=i_h,
                              pulse_width_us=self.pulse_width_us)


def loop_problem(config: RunConfig, options: OptimalOptions, smoothing: Smoothing):
  """(prepared run, timing, segments, control instants (steps), problem, ceiling) of a config."""
  from fesmj.loop.delivery import check_pulse_driven
  prepared = prepare_run(config)
  plant, stim, scen = prepared.plant, prepared.stim, prepared.scenario
  check_pulse_driven(plant.params, stim)  # before a problem is built and solved
  h = plant.timestep_s
  device = stim.profile is not None
  if device:  # the chemical input's switch spans the half grid step that rounds to 0 (off)
    smoothing = dataclasses.replace(
        smoothing, current_ma=max(smoothing.current_ma, 0.5 * stim.profile.current_step_ma))
  timing = LoopTiming(
      timestep_s=h, device=device, on_pulses=prepared.control_steps is None,
      control_steps=prepared.control_steps or 1, frequency_hz=stim.frequency_hz,
      latency_steps=latency_steps(stim.command_latency_s, h),
      emd_steps=(latency_steps(plant.params.quadriceps.electromechanical_delay_s, h),
                 latency_steps(plant.params.hamstrings.electromechanical_delay_s, h)),
      pulse_train=stim.mode is StimulationMode.PULSE_TRAIN, pulse_active_s=stim.pulse_active_s,
      **pulse_driven_timing(plant.params))
  n_steps = steps_for(scen.duration_s, h)
  segments, instants = loop_segments(timing, n_steps)
  ceiling = min(stim.max_current_ma, STIM_MAX_CHARGE_PER_PHASE_UC * 1e3 / stim.pulse_width_us)
  if device:
    ceiling = min(ceiling, stim.profile.current_max_ma)
  drive = MuscleDrive(
      pulse_width_us=stim.pulse_width_us, threshold_uc=stim.threshold_charge_uc,
      saturation_uc=stim.saturation_charge_uc,
      smoothstep=stim.recruitment is RecruitmentShape.SMOOTHSTEP,
      contraction_rate_per_s=stim.contraction_rate_per_s,
      relaxation_rate_per_s=stim.relaxation_rate_per_s, frequency_hz=stim.frequency_hz)
  period = np.diff(np.append(instants, n_steps)) * h
  # The nodes the objective weighs are those the replay's metrics take (fesmj.metrics): from
  # the scenario's evaluation start, or the whole run when it ends before that start.
  evaluation_start_s = (scen.evaluation_start_s if scen.duration_s >= scen.evaluation_start_s
                        else 0.0)
  problem = ShootingProblem(
      segments, len(instants), timestep_s=h, plant=pack_plant(plant.params), drive=drive,
      smoothing=smoothing, ceiling_ma=ceiling, evaluation_start_s=evaluation_start_s,
      step_s=options.step_s, charge_weight=options.charge_weight,
      effort_weight=options.effort_weight, angle_range_rad=plant.params.range_rad,
      max_iterations=int(options.max_iterations), period_s=period, step_field="opt.step_s",
      segments_field=(("stim.frequency_hz", stim.frequency_hz) if device else
                      ("opt.period_s", options.period_s)))
  return prepared, timing, segments, instants, problem, ceiling


def sequential_rounding(problem: ShootingProblem, x0, reference_deg: np.ndarray,
                        currents_ma: np.ndarray, step_ma: float, ceiling_ma: float,
                        lookahead_s: float = 0.2) -> np.ndarray:
  """The continuous optimum (n, 2) on the device's grid, pulse by pulse in the order the pulses
  act: of the two grid neighbours of each muscle's continuous current (four pairs), the pair
  whose effect over the next ``lookahead_s`` [choice: 0.2 s, the muscle's rise] tracks
  ``reference_deg`` best on the smoothed model, from the state that the pulses rounded before
  gave, the later pulses still continuous. Rounding each current to its nearest grid point
  instead lets the open-loop replay drift: its small force errors add up. No grid
  (``step_ma`` 0): the currents as they are."""
  cont = np.clip(np.asarray(currents_ma, float), 0.0, ceiling_ma)
  if step_ma <= 0.0:
    return cont.copy()
  top = deliverable(ceiling_ma, ceiling_ma, step_ma)[0]
  out = cont.copy()
  firsts = [(problem.first_segment(c), c) for c in range(len(cont))]
  order = sorted((f, c) for f, c in firsts if f >= 0)
  x, at = np.asarray(x0, float), 0
  n_seg = len(problem.segments)
  for first, c in order:
    if first > at:
      x, _ = problem.rollout(x, out, at, first)
      at = first
    t_end = problem.node_time_s[problem.node_range(first, first + 1)][0] + lookahead_s
    last = first + 1
    while last < n_seg and problem.node_time_s[problem.node_range(last, last + 1)][0] < t_end:
      last += 1
    nodes = problem.node_range(first, last)
    options = [sorted({min(math.floor(v / step_ma) * step_ma, top),
                       min(math.ceil(v / step_ma) * step_ma, top)}) for v in cont[c]]
    best, best_cost = None, math.inf
    for i_q in options[0]:
      for i_h in options[1]:
        out[c] = (i_q, i_h)
        _, theta = problem.rollout(x, out, first, last)
        cost = float(np.sum((np.degrees(theta) - reference_deg[nodes]) ** 2))
        if cost < best_cost:
          best, best_cost = (i_q, i_h), cost
    out[c] = best
  unused = [c for f, c in firsts if f < 0]
  out[unused] = 0.0
  return out


def _guess_current(stim, fraction: float, ceiling: float) -> float:
  charge = stim.threshold_charge_uc + fraction * (stim.saturation_charge_uc
                                                  - stim.threshold_charge_uc)
  return min(charge * 1e3 / stim.pulse_width_us, ceiling)


def optimal_run(config: RunConfig, options: OptimalOptions = OptimalOptions(),
                smoothing: Smoothing = Smoothing(), *, guess_ma: np.ndarray | None = None,
                command: list[str] | None = None) -> OptimalRun:
  """Solves the loop's optimal-control problem and replays the optimum (module docstring).

  ``config`` is a ``fesmj run`` configuration (its controller is not used); on the ideal
  stimulator without ``ctrl.period_s`` the control period is ``options.period_s``.
  ``guess_ma`` (n_commands, 2): the initial guess (default :attr:`OptimalOptions.
  guess_fraction`). Raises InputError (bad input), SimulationError (a replay diverged)."""
  if config.model is not None or config.model_stimulation is not None:
    key, value = config.model_setting()
    raise InputError(key, value, "no model.* setting with fesmj optimal: the limit is found "
                     "on the plant itself (model.* is a controller's model, for fesmj run)")
  if config.stimulation.profile is None and "period_s" not in dict(config.controller.overrides):
    config = dataclasses.replace(config, controller=dataclasses.replace(
        config.controller, overrides=(*config.controller.overrides,
                                      ("period_s", repr(options.period_s)))))
  prepared, timing, segments, instants, problem, ceiling = loop_problem(config, options,
                                                                        smoothing)
  plant, stim, scen = prepared.plant, prepared.stim, prepared.scenario
  h = plant.timestep_s
  x0 = prepared.initial.as_vector()  # the knee at rest, as the run starts
  ref = np.array([np.degrees(scen.reference(float(t))[0]) for t in problem.node_time_s])
  if guess_ma is None:
    guess_ma = np.full((len(instants), 2), _guess_current(stim, options.guess_fraction, ceiling))
  elif np.shape(guess_ma) != (len(instants), 2):
    raise InputError("guess_ma", np.shape(guess_ma), f"shape ({len(instants)}, 2)")
  solution = problem.solve(x0, ref, guess_ma)
  step = stim.profile.current_step_ma if stim.profile is not None else 0.0
  currents = sequential_rounding(problem, x0, ref, solution.currents_ma, step, ceiling)
  instants_s = instants * h
  runs = {}
  for backend in ("mujoco", "analytic"):
    runs[backend] = _replay(config, prepared, currents, instants_s, backend)
  main = config.solver.backend if config.solver.backend in runs else "mujoco"
  twin = runs["analytic"]
  replay_theta = np.interp(solution.node_time_s, twin.sim.time_s, twin.sim.angle_rad)
  deviation = float(np.degrees(np.max(np.abs(replay_theta - solution.node_angle_rad))))
  other = runs["analytic" if main == "mujoco" else "mujoco"]
  extra = dict(
      controller="optimal", optimal=dict(
          predicted_rms_error_deg=solution.tracking_rms_deg, objective=solution.objective,
          kkt_stationarity=solution.stationarity,
          kkt_constraint_violation=solution.constraint_violation,
          ipopt_dual_infeasibility=solution.ipopt_dual_infeasibility,
          ipopt_iterations=solution.iterations, ipopt_status=solution.status,
          converged=solution.success, solve_s=solution.solve_s,
          replay_deviation_max_deg=deviation, commands=int(len(instants)),
          segments=len(segments), current_grid_ma=step, ceiling_ma=ceiling,
          options=plain(options), smoothing=plain(smoothing)),
      rms_error_other_backend_deg=other.metrics["rms_error_deg"],
      other_backend=other.metrics["backend"])
  run = runs[main]
  metrics = {**run.metrics, **extra}
  saved = dict(run.config, controller="optimal",
               command=command or ["fesmj", "optimal", scen.name],
               replay_note="an open-loop replay of 'sequence' on the loop that 'run' describes; "
                           "run's controller is not used (fesmj run --config would run it, not "
                           "the replay)",
               sequence=dict(time_s=instants_s.tolist(), current_q_ma=currents[:, 0].tolist(),
                             current_h_ma=currents[:, 1].tolist()))
  run = dataclasses.replace(run, controller="optimal", metrics=metrics, config=saved)
  return OptimalRun(run=run, other=other, solution=solution, currents_ma=currents,
                    instants_s=instants_s)


def _replay(config: RunConfig, prepared, currents, instants_s, backend: str) -> TrackingRun:
  """The sequence played open loop through :func:`fesmj.loop.simulate.simulate` (the loop of
  ``fesmj run``), with the run's record built as :func:`fesmj.tracking.run_config_tracking`
  builds it."""
  plant, stim, scen = prepared.plant, prepared.stim, prepared.scenario
  playback = _Playback(currents, instants_s, stim.pulse_width_us, stim.max_current_ma)

  def saved(sim) -> dict[str, Any]:
    return dict(scenario=scen.name, description=scen.description, duration_s=scen.duration_s,
                controller="optimal", control_period_s=float(np.min(np.diff(instants_s)))
                if len(instants_s) > 1 else scen.duration_s, backend=sim.backend,
                preset=config.preset, timestep_s=sim.timestep_s, integrator=sim.integrator,
                plant=plain(plant.params), stimulation=plain(stim), sensor=plain(config.sensor),
                seed=config.seed, run=config.to_json(), versions=versions())
  return record_run(config, prepared, playback, "optimal", saved, backend=backend)
