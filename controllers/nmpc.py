"""Nonlinear model predictive control on the analytic twin, re-solved at every sample.

The law: at each control instant (each pulse of a device), minimise over the next
``horizon_s`` the mean square angle error (deg^2) plus ``effort_weight`` * sum I^2 (mA^2) over
one pair of currents (I_q, I_h) per coming pulse, subject to the twin's equations (smoothed,
:mod:`fesmj.optimal.symbolic`), the loop's command latency and electromechanical delays (the
commands already sent and still in flight are known and fixed) and 0 <= I <= I_ceiling; send
the first pair (on the device's grid), shift the rest as the next solve's warm start. This is
the NMPC of FES control (Cocofest's NMPC: Benoussaad et al., Cocofest, and Mohammed, Poignet,
Fraisse & Guiraud 2012, Robotica 30:1; direct multiple shooting as Bock & Plitt 1984), here on
the twin's own equations.

Scheme (``ctrl.scheme``): by default the real-time iteration (Diehl, Bock & Schloeder 2005):
one Gauss-Newton step per pulse from the shifted plan, the states condensed away and the QP of
the currents solved by DAQP (:class:`fesmj.optimal.rti.GaussNewtonStep`), damped by
``rti_damping``; the plan converges over the pulses as the problem moves. The step is split as
the scheme is: after sending a command the NMPC prepares the next pulse's step, linearised at
the twin observer's state predicted for that pulse; at the pulse it only corrects the prepared
QP for the measured state and solves it (its ``last_feedback_s``, what the computation budget
bounds, is that feedback phase; the whole call, preparation included, fits the period).
``ipopt``: IPOPT's ``max_iterations`` on the multiple-shooting problem from the same warm
start, the first release's scheme, which takes most of the 33 ms pulse period on this machine.
The real-time iteration's step and the fallback below are all it computes: a few ms a pulse.

Estimation: the twin observer of ``implicit_smc`` (:class:`controllers.twin_predictor.
TwinPredictor`: the exact twin, not the smoothed prediction model, driven by the commands sent
as the loop delivers them and corrected by the measured angle's residual, gains
:class:`~controllers.twin_predictor.ObserverParams`) gives the state each solve starts from,
and its estimate of the model's error (by default the Kalman filter, :mod:`controllers.
estimation`), which the plan's model carries over the horizon (``ShootingProblem.disturbance``).
Where a solve's currents, rolled through the smoothed model from that state, predict a larger
objective over the horizon than the warm start (the last plan shifted by a pulse) does, the warm
start is kept: a solve stopped at its iteration limit can be worse than where it began
(multiple shooting's iterates are not feasible trajectories), and on the gait one such solve
cost a stride 1.9 deg RMS. Each kept warm start is counted (``fallback_solves``). The solve
must be worse by more than :data:`FALLBACK_MARGIN` (relative) for the warm start to be kept, so
that the decision does not hinge on the objectives' last bits (round-off that another computer's
BLAS or CPU changes). The other discrete decisions on computed values: the currents' rounding
onto the device's grid (:func:`fesmj.stimulator.devices.deliverable`, half-way values up) and
the recruitment threshold of the shifted warm start; IPOPT's own iterations stop at
``max_iterations``, so a solve is not converged and its iterate carries its round-off.

Real time: the loop simulates the NMPC's computation budget (``ctrl.budget_s``, default
:attr:`NMPC.default_budget_s`, a third of the RehaStim 2's pulse period): each command is sent
that long after its measurement, whatever the solve took on this machine, and the prediction
knows it (the budget is added to the command latency of its timing). The wall time of each
pulse's whole call (the observer, the step, the fallback's check and, with the real-time
iteration, the next pulse's preparation) is kept as its solve time; the feedback phase alone
(measurement to command, :attr:`NMPC.last_feedback_s`) is what the run's ``computation_*``
metrics compare with the budget (:func:`fesmj.loop.closed_loop.computation_metrics`), and
:meth:`NMPC.metrics` reports ``solve_time_max_s``, ``solve_time_median_s``,
``missed_deadlines`` (whole calls longer than the control period) and ``fallback_solves``.

Tuning [choice], by hand on the clinical gait (twin backend; RMS error from the end of the
first stride; goniometer noise seed 0 unless said), one change at a time, with IPOPT (the
real-time iteration kept every setting and chose its damping, ``rti_damping``), from the first
release's settings (0.6 s horizon, RK4 substeps of 10 ms, 20 IPOPT iterations, effort weight
1e-5 deg^2/mA^2, the smoothed model's own rollout as the estimate, corrected in the angle):

- estimate: the first release 0.82 deg; the twin observer 0.66 deg (the observer's gains are
  ``implicit_smc``'s).
- effort weight, with the first estimate: 1e-7 gave 0.74 deg.
- fallback, with the observer, 1e-7 and 20 iterations: 1.07 deg without it (one stride at
  1.9 deg), 0.48 deg with it.
- iterations per solve from the warm start, with the fallback: 3: 1.04 deg, 5: 0.42 deg, 20:
  0.48 deg (5 iterations took 43 ms per solve, median, against the 33 ms pulse period).
- RK4 substeps of at most 40 ms (one per segment at 30 Hz, where the pulses cut every segment
  below 33 ms): 0.45 deg, the solve's median down to 20 ms. The plan's integration is coarse;
  the state it starts from is the exact twin's, corrected at every pulse.
- horizon and effort weight, seeds 0/1/2: 0.6 s, 1e-7: 0.45/0.49/0.48 deg; 0.7 s, 1e-7:
  0.43/0.42/0.61 deg (seed 2's last stride: the fatigued quadriceps at its ceiling after
  strides of co-contraction, which a small effort weight does not discourage); 0.8 s, 1e-7:
  0.43/0.43/0.47 deg at 26-35 ms per solve; 0.7 s, 1e-6: 0.47/0.45/0.45 deg at 25-27 ms, kept
  (the least spread within the period); 3e-6 (seed 2) 0.49 deg.

The shifted warm start keeps each coming current at least at the recruitment threshold (below
it the recruitment is flat and a solve finds no gradient). Solve times in this list are IPOPT's
alone, on this 2-core machine with another run beside it; the run's metrics time the whole
pulse. The settings' final figures (the fallback then keeping the duals of the plan it keeps,
the single-shooting check compiled) are those of docs/clinical_control.md.

May use: :mod:`controllers.base`, :mod:`fesmj.errors`, :mod:`fesmj.records`,
:mod:`fesmj.stimulator`, :mod:`fesmj.plant.params`, :mod:`fesmj.layouts`, :mod:`fesmj.optimal`,
:mod:`fesmj.sensors`, :mod:`fesmj.loop.delivery` (the device's pulse rule),
:mod:`controllers.twin_predictor`, numpy.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import time

import numpy as np

from controllers.base import (Controller, ControlSignals, computation_budget_s,
                              register_controller)
from controllers.twin_predictor import ObserverParams, TwinPredictor
from fesmj.errors import InputError
from fesmj.layouts import pack_plant
from fesmj.loop.delivery import pulse_onset
from fesmj.optimal import (
  GaussNewtonStep,
  LoopTiming,
  MuscleDrive,
  ShootingProblem,
  cut_segments,
  split_segments,
  Smoothing,
  loop_segments,
  pulse_driven_timing,
)
from fesmj.records import documented, enum_quantity, quantity, validate_fields
from fesmj.sensors import latency_steps
from fesmj.stimulator import (
  STIM_MAX_CHARGE_PER_PHASE_UC,
  RecruitmentShape,
  StimulationCommand,
  StimulationMode,
)
from fesmj.stimulator.devices import deliverable

__all__ = ["NMPC", "NMPCParams"]

#: The grid (s) on which the controller lays out the loop's timing [choice]: the MJCF's step.
MODEL_STEP_S = 1e-4
#: The prediction's recruitment smoothing [choice]: 5 % of the threshold-to-saturation span,
#: wider than the optimal-control problem's 1 %: a solve of a few iterations that starts below
#: the threshold, where the recruitment is flat, otherwise finds no gradient.
RECRUITMENT_SMOOTHING = 0.05
#: The currents' first guess, as a recruited fraction [choice]: inside the recruitment's slope.
GUESS_FRACTION = 0.3
#: Shortest control period the NMPC accepts (s) [choice]: one IPOPT solve takes milliseconds.
MIN_PERIOD_S = 1e-3
#: How much worse (relative) a solve's predicted objective must be than the warm start's for
#: the warm start to be kept (module docstring) [choice]: 1e-9, far above the objectives'
#: round-off (about 1e-15 relative) and far below the differences that matter (the 1.9 deg
#: stride a bad solve cost came from an objective several times the warm start's).
FALLBACK_MARGIN = 1e-9
#: The real-time iteration's dampings, as factors of ``rti_damping``, tried in turn on one
#: linearisation until a step predicts no worse than the warm start [choice]: the
#: Levenberg-Marquardt rule (a rejected step is retried with ten times the damping, Marquardt
#: 1963), at most twice: each retry costs one small QP and one rollout (under a millisecond).
RTI_RETRY_DAMPING = (1.0, 10.0, 100.0)


class NMPCScheme(enum.Enum):
  """How the NMPC solves each pulse's problem (:attr:`NMPCParams.scheme`)."""

  RTI = "rti"
  IPOPT = "ipopt"


@documented
@dataclasses.dataclass(frozen=True)
class NMPCParams(ObserverParams):
  """The NMPC's settings (module docstring); the twin observer's gains
  (:class:`controllers.twin_predictor.ObserverParams`) come first."""

  horizon_s: float = quantity(
      0.7, "s", lo=0.0, lo_open=True,
      source="[choice] the prediction horizon: the clinical loop's 51 ms of latency and delay "
             "plus the physio muscle's rise and fall (0.2-0.3 s) and more: 0.3 s held 90 deg "
             "to 5 deg RMS on the clinical steps' first second, 0.6 s to 3.4 deg; 0.6-0.8 s on "
             "the clinical gait (module docstring, tuning)")
  step_s: float = quantity(
      0.04, "s", lo=0.0, lo_open=True,
      source="[choice] the prediction's longest RK4 substep: one per segment at 30 Hz (the "
             "muscle's time constants are 70-100 ms); 10 ms tracked the gait about as well (0.42 "
             "against 0.45 deg) in twice the solve time (module docstring, tuning)")
  effort_weight: float = quantity(
      1e-6, "deg^2/mA^2", lo=0.0,
      source="[choice] a small quadratic penalty on the currents: 1e-5 traded tracking for "
             "current on the clinical gait, 1e-7 let co-contraction fatigue the muscles "
             "(module docstring, tuning)")
  max_iterations: float = quantity(
      5, "-", lo=1.0, whole=True,
      source="[choice] IPOPT iterations per solve from the warm start (scheme ipopt): the "
             "real-time budget (3 lost the gait, 20 did no better than 5; module docstring, "
             "tuning)")
  scheme: NMPCScheme = enum_quantity(
      NMPCScheme.RTI,
      "[choice] how each pulse's problem is solved: 'rti', the real-time iteration (one "
      "condensed Gauss-Newton step from the shifted plan, its QP by DAQP: "
      "fesmj.optimal.rti; Diehl, Bock & Schloeder 2005), within a third of the 30 Hz pulse "
      "period; 'ipopt', IPOPT's iterations on the multiple-shooting problem "
      "(max_iterations), which take most of the period (module docstring, real time)")
  rti_damping: float = quantity(
      1.0, "deg^2", lo=0.0,
      source="[choice] the real-time iteration's Levenberg-Marquardt damping, per (current / "
             "ceiling)^2: keeps a full Gauss-Newton step where its linearisation holds. On the "
             "clinical gait and steps (twin backend, with the retries of RTI_RETRY_DAMPING), RMS "
             "deg and warm starts kept: 0.01: 0.43 (27) and 13.6 (195); 0.1: 0.43 and 5.0 (28); "
             "0.3: 0.44 and 5.1 (15); 1: 0.42 and 3.86; 3: 0.45 and 3.78; 10: 0.51 and 3.76. "
             "Without the retries, 1e-3 left the joint range on the gait. 1: the gait's best, "
             "a decade from where the steps degrade")

  def __post_init__(self):
    validate_fields(self)


@register_controller
class NMPC(Controller):
  """Nonlinear MPC on the twin (module docstring). Needs the reference, the plant parameters
  and the stimulation (``make_controller`` passes them)."""

  name = "nmpc"
  params_type = NMPCParams
  needs_model = True  # make_controller passes the reference, the plant and the stimulation
  default_budget_s = 1.0 / 90.0
  default_budget_source = (
      "[choice] a third of the RehaStim 2's 33 ms pulse period (1/90 s): with its 20 ms command "
      "latency the command still meets the next pulse, and the controller keeps two thirds of "
      "the period free. The real-time iteration (scheme rti) meets it (docs/clinical_control.md); "
      "IPOPT's solves (scheme ipopt, about 30 ms median) do not: the run's over_budget_samples "
      "count them")
  #: It sets both currents itself: the co-contraction keys (xi, u_nom, tau) do not apply.
  uses_allocation = False

  def __init__(self, params, context):
    reference, plant, stim, period_s = (context.reference, context.plant, context.stim,
                                        context.period_s)
    if reference is None or plant is None or stim is None:
      raise InputError("--controller", "nmpc", "a run with a reference, the plant and the "
                       "stimulation (fesmj run builds them)")
    if not (isinstance(period_s, (int, float)) and period_s >= MIN_PERIOD_S):
      raise InputError("ctrl.period_s", period_s, f">= {MIN_PERIOD_S:g} s for nmpc (one solve "
                       "per sample): a device's pulse period, or e.g. --set ctrl.period_s=0.01")
    self.reference, self.plant_params, self.stim = reference, plant, stim
    budget = computation_budget_s(type(self), context)
    self.predictor = TwinPredictor.observing(plant, stim, float(period_s), params, budget)
    self.predictor.compile()  # not inside the first pulse's time
    self._setup(params, float(period_s), budget)
    super().__init__(params, context)

  def _setup(self, params: NMPCParams, period_s: float, budget_s: float) -> None:
    stim, plant, h = self.stim, self.plant_params, MODEL_STEP_S
    device = stim.profile is not None
    # From the sample to the device: the computation budget, then the command latency (each
    # in whole steps, as the loop rounds them, fesmj.loop.delivery.make_pipeline).
    lat = latency_steps(stim.command_latency_s, h) + latency_steps(budget_s, h)
    emd = (latency_steps(plant.quadriceps.electromechanical_delay_s, h),
           latency_steps(plant.hamstrings.electromechanical_delay_s, h))
    period_steps = max(1, int(round(period_s / h)))
    past = math.ceil((lat + max(emd)) / period_steps) + 1
    ahead = max(2, math.ceil(params.horizon_s / period_s - 1e-9))
    timing = LoopTiming(timestep_s=h, device=device, on_pulses=device,
                        control_steps=period_steps, frequency_hz=stim.frequency_hz,
                        latency_steps=lat, emd_steps=emd,
                        pulse_train=stim.mode is StimulationMode.PULSE_TRAIN,
                        pulse_active_s=stim.pulse_active_s, **pulse_driven_timing(plant))
    segments, instants = loop_segments(timing, (past + ahead) * period_steps + 1)
    now, nxt = int(instants[past]), int(instants[past + 1])
    segments = cut_segments(split_segments(segments, nxt), now)
    segments = [s for s in segments if s.start < ahead * period_steps]
    self._past = past
    self._n_commands = past + ahead
    self._on_pulses = device
    ceiling = min(stim.max_current_ma, STIM_MAX_CHARGE_PER_PHASE_UC * 1e3 / stim.pulse_width_us)
    self._grid = 0.0
    if device:
      ceiling = min(ceiling, stim.profile.current_max_ma)
      self._grid = stim.profile.current_step_ma
    self._ceiling = ceiling
    self._threshold_ma = min(ceiling, stim.threshold_charge_uc * 1e3 / stim.pulse_width_us)
    self._guess_ma = min(ceiling, (stim.threshold_charge_uc + GUESS_FRACTION * (
        stim.saturation_charge_uc - stim.threshold_charge_uc)) * 1e3 / stim.pulse_width_us)
    drive = MuscleDrive(
        pulse_width_us=stim.pulse_width_us, threshold_uc=stim.threshold_charge_uc,
        saturation_uc=stim.saturation_charge_uc,
        smoothstep=stim.recruitment is RecruitmentShape.SMOOTHSTEP,
        contraction_rate_per_s=stim.contraction_rate_per_s,
        relaxation_rate_per_s=stim.relaxation_rate_per_s, frequency_hz=stim.frequency_hz)
    self.problem = ShootingProblem(
        segments, self._n_commands, n_fixed=past, timestep_s=h, plant=pack_plant(plant),
        drive=drive, smoothing=Smoothing(recruitment=RECRUITMENT_SMOOTHING), ceiling_ma=ceiling,
        step_s=params.step_s,
        effort_weight=params.effort_weight, angle_range_rad=plant.range_rad,
        max_iterations=int(params.max_iterations),
        period_s=np.full(self._n_commands, period_s),
        ipopt_options=dict(warm_start_init_point="yes", mu_init=1e-4, tol=1e-6,
                           acceptable_tol=1e-4, acceptable_iter=2),
        disturbance=self.predictor.estimates)
    self.rti = (GaussNewtonStep(self.problem, params.rti_damping)
                if params.scheme is NMPCScheme.RTI else None)

  def _reset(self) -> None:
    self.predictor.reset()
    self._sent = np.zeros((self._past, 2))  # the last commands, oldest first
    self._plan = np.full((self._n_commands, 2), self._guess_ma)
    self._multipliers = None
    self.solve_times_s: list[float] = []  # each pulse's whole call (both phases)
    self._prepared = None  # (time s, guess, reference, GaussNewtonStep.prepare's) of the next
    self.unconverged = 0
    self.fallbacks = 0

  def _control(self, time_s, angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s):
    raise NotImplementedError  # __call__ allocates both currents itself

  def _guess(self) -> np.ndarray:
    """The shifted plan, each coming current at least at the recruitment threshold: the last
    commands of a horizon barely act and fall to 0, where the flat recruitment would hold them
    (and, shifted, every later solve) with no gradient."""
    ahead = np.maximum(np.vstack([self._plan[self._past + 1:], self._plan[-1:]]),
                       self._threshold_ma)
    return np.clip(np.vstack([self._sent, ahead]), 0.0, self._ceiling)

  def _next_sample_s(self, time_s: float) -> float:
    """The next control instant after ``time_s`` (s) on the loop's grid of MODEL_STEP_S steps:
    a device's next pulse onset (:func:`fesmj.loop.delivery.pulse_onset`'s rule), else one
    period on."""
    h = MODEL_STEP_S
    n = int(round(time_s / h))
    if not self._on_pulses:
      return (n + int(round(self.period_s / h))) * h
    m = n + 1
    while not pulse_onset(m, h, self.stim.frequency_hz):
      m += 1
    return m * h

  def _reference_deg(self, time_s: float) -> np.ndarray:
    return np.array([math.degrees(self.reference(time_s + t)[0])
                     for t in self.problem.node_time_s])

  def __call__(self, time_s, angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s):
    # The feedback phase, from the measurement to the command: the observer, the step (with
    # the real-time iteration, prepared at the end of the last call) and the fallback check.
    started = time.perf_counter()
    # The solve's initial state: the twin observer's (module docstring, estimation).
    self.predictor.observe(time_s, angle_rad, velocity_rad_s)
    x = self.predictor.x.copy()
    # What the estimator says the model gets wrong, the plan's model made with it (None: no
    # estimator, ctrl.disturbance_gain_per_s2 0 and ctrl.estimator luenberger).
    estimate = self.predictor.estimate if self.predictor.estimates else None
    prepared = self._prepared
    self._prepared = None
    ref = self._reference_deg(time_s)
    if prepared is not None and abs(prepared[0] - time_s) <= 0.5 * MODEL_STEP_S:
      _, guess, step = prepared
    else:  # the first pulse, or one off the grid: prepared here, at the measured state
      guess = self._guess()
      step = self.rti.prepare(x, guess, ref, estimate) if self.rti is not None else None
    # Keep the warm start where the step predicts worse, or nothing finite (module docstring);
    # its duals then stay those of the plan kept. Worse by more than FALLBACK_MARGIN, relative:
    # two objectives within round-off of each other keep the step, whatever their last bits.
    kept = self.problem.objective(x, guess, ref, estimate)

    def better(candidate) -> bool:
      solved = self.problem.objective(x, candidate, ref, estimate)
      return solved <= kept + FALLBACK_MARGIN * abs(kept)
    if self.rti is not None:
      # One Gauss-Newton step from the shifted plan; a step predicted worse is taken again
      # with more damping (Levenberg-Marquardt: RTI_RETRY_DAMPING), on the same linearisation.
      plan = next((p for p in self.rti.feedback(step, x, ref, RTI_RETRY_DAMPING, estimate)
                   if better(p)), None)
    else:
      solution = self.problem.solve(x, ref, guess, multipliers=self._multipliers,
                                    estimate=estimate)
      self.unconverged += not solution.success
      plan = solution.currents_ma.copy()
      if not better(plan):
        plan = None
      else:
        self._multipliers = self.problem.last_multipliers
    if plan is None:
      plan = guess
      self.fallbacks += 1
    i_q, i_h = (deliverable(float(v), self._ceiling, self._grid)[0] for v in plan[self._past])
    plan[self._past] = (i_q, i_h)
    self.predictor.send(time_s, i_q, i_h)
    self._plan = plan
    self._sent = np.vstack([self._sent[1:], [[i_q, i_h]]])
    self.signals = ControlSignals(s=math.nan, u=(i_q - i_h) / self.stim.max_current_ma)
    self.last_feedback_s = time.perf_counter() - started
    if self.rti is not None:
      # The preparation phase, after the command is sent and before the next measurement:
      # the next pulse's step linearised at the twin's state predicted for it (the observer's
      # advance under the commands sent, before its correction by that measurement).
      t_next = self._next_sample_s(time_s)
      x_next, _ = self.predictor.predict(t_next)
      guess_next = self._guess()
      self._prepared = (t_next, guess_next,
                        self.rti.prepare(x_next, guess_next, self._reference_deg(t_next),
                                         estimate))
    self.solve_times_s.append(time.perf_counter() - started)
    return StimulationCommand(current_q_ma=i_q, current_h_ma=i_h,
                              pulse_width_us=self.stim.pulse_width_us)

  def metrics(self) -> dict:
    """The real-time figures of the run: the scheme, each solve's wall time against the period,
    the solves IPOPT did not converge in its iterations (None for the real-time iteration,
    one step by design) and those whose plan was not kept."""
    t = np.array(self.solve_times_s)
    return dict(**self.predictor.estimate_metrics(), nmpc_scheme=self.params.scheme.value,
                solve_time_max_s=float(t.max()) if len(t) else 0.0,
                solve_time_median_s=float(np.median(t)) if len(t) else 0.0,
                missed_deadlines=int(np.sum(t > self.period_s)), solves=int(len(t)),
                unconverged_solves=None if self.rti is not None else int(self.unconverged),
                fallback_solves=int(self.fallbacks), control_period_s=self.period_s)
