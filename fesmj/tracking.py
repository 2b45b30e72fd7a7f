"""Closed-loop tracking runs by name: the registry that resolves a scenario, a controller and a
plant into objects and runs them (:func:`run_tracking`), and the run's record
(:class:`TrackingRun`).

This and the command line are the only parts of fesmj that import :mod:`controllers` (to look a
controller up by name); the loop (:mod:`fesmj.loop`) takes controller objects. The plant
(:mod:`fesmj.plant`), the controller and the loop stay separate: :class:`fesmj.loop.closed_loop.
ClosedLoop` turns a controller and a reference into the loop's command source. Scenarios are in
:mod:`fesmj.scenarios.closed_loop`, metrics in :mod:`fesmj.metrics`.

May use: :mod:`controllers`, :mod:`fesmj.config`, :mod:`fesmj.plant`, :mod:`fesmj.stimulator`,
:mod:`fesmj.scenarios`, :mod:`fesmj.loop`, :mod:`fesmj.metrics`, :mod:`fesmj.outputs`,
:mod:`fesmj.reach`, numpy.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

import controllers
from fesmj.config import RunConfig, SolverOptions
from fesmj.errors import InputError
from fesmj.loop.closed_loop import ClosedLoop, computation_metrics
from fesmj.loop.simulate import (Backend, KneeState, SimResult, steps_for,
                                 period_to_steps, simulate)
from fesmj.metrics import tracking_metrics
from fesmj.outputs.progress import Progress
from fesmj.plant.model import Plant, check_rest_in_joint_range
from fesmj.scenarios.references import TabulatedReference
from fesmj.reach import Reach, reach, rest_angle_deg
from fesmj.scenarios.closed_loop import (DEFAULT_SCENARIO, GAIT_KEYS, UNREACHABLE_CHOICES,
                                         UNREACHABLE_KEY, TrackingScenario, get_scenario)
from fesmj.scenarios.extremes import check_reachable
from fesmj.stimulator import StimulationParams

__all__ = ["TrackingRun", "PreparedRun", "run_tracking", "run_config_tracking", "record_run",
           "prepare_tracking", "prepare_run", "make_run_controller", "uses_plant_model",
           "loop_metrics"]


@dataclasses.dataclass(frozen=True)
class TrackingRun:
  """An immutable record of one closed-loop run.

  Attributes:
    scenario, controller, backend, preset: what ran.
    sim: the plant's run (:class:`fesmj.loop.simulate.SimResult`; time on axis 0).
    ref_angle_rad, ref_velocity_rad_s: (N,) the reference at ``sim.time_s``.
    sliding: (N,) the controller's sliding variable s (rad/s; NaN for PID), held per sample.
    control: (N,) the normalised control u (-), held per sample.
    metrics: :func:`tracking_metrics` of the run (JSON-ready).
    config: everything needed to rerun it (JSON-ready).
  """

  scenario: TrackingScenario
  controller: str
  backend: str
  preset: str
  sim: SimResult
  ref_angle_rad: np.ndarray
  ref_velocity_rad_s: np.ndarray
  sliding: np.ndarray
  control: np.ndarray
  metrics: dict
  config: dict

  def __post_init__(self):
    for name in ("ref_angle_rad", "ref_velocity_rad_s", "sliding", "control"):
      getattr(self, name).setflags(write=False)

  @property
  def error_deg(self) -> np.ndarray:
    """(N,) Theta - Theta_d (deg)."""
    return np.degrees(self.sim.angle_rad - self.ref_angle_rad)


def run_tracking(scenario: str | None = DEFAULT_SCENARIO, *, controller: str = "hosm",
                 backend: Backend | str = Backend.MUJOCO, preset: str | None = None,
                 overrides: Mapping[str, Any] | None = None, duration_s: float | None = None,
                 reference_csv: str | Path | None = None, timestep_s: float | None = None,
                 integrator: str | None = None, record_every: int = 1,
                 progress: bool = False, disturbance: dict | None = None,
                 fast: bool = True, profile: str | None = None, seed: int = 0) -> TrackingRun:
  """Runs one closed-loop scenario.

  Args:
    scenario: ``steps``, ``onoff``, ``gait`` (or None / ``reference`` with ``reference_csv``).
    controller: a name of :data:`controllers.CONTROLLERS`.
    backend: ``mujoco`` (the MJCF with injected muscles) or ``analytic`` (the twin).
    preset: body preset (``paper``, ``winter``).
    overrides: dotted overrides: ``ctrl.*`` the controller (law, allocation, ``period_s``),
      ``stim.*`` the stimulation, ``scenario.*`` the scenario, the rest the plant.
    duration_s: simulated time (s); default the scenario's.
    reference_csv: a CSV with columns ``time_s,angle_deg`` to track.
    timestep_s, integrator: physics step and MuJoCo integrator (default the MJCF's).
    record_every: keep every n-th physics step.
    progress: show a progress bar on stderr (if it is a terminal and the run takes > 1 s).
    disturbance: ``{"onset_frac": f, "torque_nm": A}``: an external torque A (N m, flexing
      positive) on the knee for 1 s from f * (duration - 1) s (MuJoCo backend only).
    fast: :attr:`~fesmj.loop.simulate.Acceleration.AUTO` (compiled code where it applies: the
      numba callback, the compiled loop for HOSM) or, with ``fast=False``, ``PLAIN``: the whole
      plain path, the Python loop and the Python muscle callback. Bit-identical.
    profile: a loop profile (:data:`fesmj.profiles.PROFILES`) whose settings come before
      ``overrides``.
    seed: the sensor noise's seed.

  Raises:
    InputError: bad input (named field, value and what is allowed), before simulating.
    SimulationDiverged / JointRangeExceeded: with the time, state and partial result.
  """
  config = RunConfig.parse(overrides, preset=preset, controller=controller, scenario=scenario,
                           reference_csv=None if reference_csv is None else str(reference_csv),
                           duration_s=duration_s,
                           solver=SolverOptions(
                               backend=backend.value if isinstance(backend, Backend) else backend,
                               timestep_s=timestep_s, integrator=integrator,
                               record_every=record_every, acceleration="auto" if fast else "plain"),
                           profile=profile, seed=seed)
  return run_config_tracking(config, progress=progress, disturbance=disturbance)


def run_config_tracking(config: RunConfig, *, progress: bool = False,
                        disturbance: dict | None = None) -> TrackingRun:
  """:func:`run_tracking` of a typed run configuration (:class:`fesmj.config.RunConfig`): what
  ``fesmj run`` and ``fesmj run --config`` call; ``config.json``'s ``run`` entry is ``config``."""
  prepared = prepare_run(config)
  preset, controller = config.preset, config.controller.name
  scen, ctrl, plant, stim = prepared.scenario, prepared.controller, prepared.plant, prepared.stim
  torque = None
  if disturbance is not None and disturbance.get("torque_nm"):
    onset = disturbance["onset_frac"] * max(scen.duration_s - 1.0, 0.0)
    amplitude = float(disturbance["torque_nm"])

    def torque(t: float) -> float:
      return amplitude if onset <= t < onset + 1.0 else 0.0

  def saved(sim: SimResult) -> dict[str, Any]:
    return dict(_run_config(scen, controller, ctrl, sim, preset, dict(config.overrides), plant,
                            stim, config.scenario.duration_s, config), run=config.to_json())
  return record_run(config, prepared, ctrl, controller, saved, progress=progress,
                    external_torque=torque, extra_metrics=ctrl.metrics)


def record_run(config: RunConfig, prepared: "PreparedRun", source, name: str,
               saved: Callable[[SimResult], dict[str, Any]], *, backend: str | None = None,
               progress: bool = False, external_torque: Callable[[float], float] | None = None,
               extra_metrics: Callable[[], dict[str, Any]] | None = None) -> TrackingRun:
  """The run's tail, written once (``fesmj run``, and ``fesmj optimal``'s replays): ``source``
  (a controller, or any object the loop samples) against the scenario's reference through
  :func:`fesmj.loop.simulate.simulate`, then the reference at the recorded times, the tracking
  metrics (:func:`fesmj.metrics.tracking_metrics`, with ``extra_metrics()``'s figures after
  them) and the record, ``saved(sim)`` its configuration. ``name`` names the controller in the
  metrics; ``backend`` defaults to the configuration's."""
  scen, plant, stim = prepared.scenario, prepared.plant, prepared.stim
  # A controller computes within its budget (controllers.base.computation_budget_s), which
  # the loop simulates; any other source (fesmj optimal's replay of a computed sequence)
  # computes nothing per pulse, and its calls are not timed as a controller's.
  loop = ClosedLoop(source, scen.reference)
  is_controller = isinstance(source, controllers.Controller)
  bar = Progress(scen.duration_s, progress)
  try:
    sim = simulate(plant, stim, loop, duration_s=scen.duration_s,
                   backend=config.solver.backend if backend is None else backend,
                   initial=prepared.initial, control_period_steps=prepared.control_steps,
                   record_every=config.solver.record_every, progress=bar,
                   external_torque=external_torque, acceleration=config.solver.acceleration,
                   sensor=config.sensor, seed=config.seed)
  finally:
    bar.close()
  t = sim.time_s
  ref = np.array([scen.reference(float(x)) for x in t], dtype=float).reshape(-1, 2)
  sig = loop.signals_at(t)
  metrics = tracking_metrics(t, sim.angle_deg, np.degrees(ref[:, 0]), sim.current_ma,
                             sim.pulse_width_us, step_times_s=scen.step_times_s(),
                             frequency_hz=stim.frequency_hz,
                             evaluation_start_s=scen.evaluation_start_s)
  metrics = dict(scenario=scen.name, controller=name, backend=sim.backend,
                 preset=config.preset, duration_s=float(t[-1]), **metrics,
                 mujoco_warnings=sim.mujoco_warnings, wall_s=sim.wall_s,
                 **loop_metrics(config, sim),
                 **computation_metrics(loop.compute_s if is_controller else (), loop.budget_s,
                                      loop.call_s if is_controller else ()))
  if extra_metrics is not None:
    metrics.update(extra_metrics())  # a controller's own figures (the NMPC's solve times)
  return TrackingRun(scenario=scen, controller=name, backend=sim.backend, preset=config.preset,
                     sim=sim, ref_angle_rad=ref[:, 0].copy(), ref_velocity_rad_s=ref[:, 1].copy(),
                     sliding=sig["s"], control=sig["u"], metrics=metrics, config=saved(sim))


@dataclasses.dataclass(frozen=True)
class PreparedRun:
  """What :func:`run_tracking` builds before it simulates, every input checked.

  Attributes:
    scenario: the scenario, its ``duration_s`` the run's length (s).
    controller: the controller object (fresh: it has not run).
    plant: the compiled knee; ``stim``: the stimulation parameters.
    control_steps: the control period in physics steps (>= 1), or None: one sample per pulse
      of the stimulator device (``stim.device``, unless ``ctrl.period_s`` is set).
    length_source: (field, value) of the input that set the run's number of steps.
    initial: the state the run starts from: the knee at rest (:func:`fesmj.reach.
      rest_angle_deg`, velocity 0, muscles relaxed and rested).
    reach: the knee's rest and reachable range under its stimulator (:func:`fesmj.reach.
      reach`), which the reference was checked against (None: ``scenario.unreachable=run``).
  """

  scenario: TrackingScenario
  controller: controllers.Controller
  plant: Plant
  stim: StimulationParams
  control_steps: int | None
  length_source: tuple[str, Any]
  initial: KneeState = KneeState()
  reach: Reach | None = None


def prepare_tracking(scenario: str | None = DEFAULT_SCENARIO, *, controller: str = "hosm",
                     backend: Backend | str = Backend.MUJOCO, preset: str | None = None,
                     overrides: Mapping[str, Any] | None = None,
                     duration_s: float | None = None, reference_csv: str | Path | None = None,
                     timestep_s: float | None = None,
                     integrator: str | None = None) -> PreparedRun:
  """Everything :func:`run_tracking` does before simulating (arguments as there): resolves and
  checks the plant, stimulation, scenario, run length, controller, control period and backend.
  A sweep calls it once on its nominal configuration, so that bad input is one error before any
  run starts.

  Raises:
    InputError: bad input (named field, value and what is allowed).
  """
  return prepare_run(RunConfig.parse(
      overrides, preset=preset, controller=controller, scenario=scenario,
      reference_csv=None if reference_csv is None else str(reference_csv), duration_s=duration_s,
      solver=SolverOptions(backend=backend.value if isinstance(backend, Backend) else backend,
                           timestep_s=timestep_s, integrator=integrator)))


def prepare_run(config: RunConfig) -> PreparedRun:
  """Everything a run does before simulating, from its typed configuration: the plant, the
  stimulation, the scenario, the run length, the controller, the control period and the backend,
  each checked (InputError naming the field)."""
  stim, scen_over = config.stimulation, dict(config.scenario.overrides)
  ctrl_over, controller = dict(config.controller.overrides), config.controller.name
  duration_s, timestep_s = config.scenario.duration_s, config.solver.timestep_s
  reference_csv, backend = config.scenario.reference_csv, config.solver.backend
  if config.scenario.reference_sha256 is not None:
    _check_reference_unchanged(reference_csv, config.scenario.reference_sha256)
  plant = config.load_plant()
  # Every run starts at rest, where the relaxed knee hangs (90 deg on the paper's knee).
  rest_deg = rest_angle_deg(plant.params)
  check_rest_in_joint_range(plant.params, rest_deg)
  unreachable = str(scen_over.get(UNREACHABLE_KEY, "refuse"))
  if unreachable not in UNREACHABLE_CHOICES:
    raise InputError(f"scenario.{UNREACHABLE_KEY}", unreachable,
                     f"one of {', '.join(UNREACHABLE_CHOICES)} (run: a reference outside the "
                     "knee's reachable range runs anyway)")
  lo, hi = (math.degrees(v) for v in plant.params.range_rad)
  scen = get_scenario(config.scenario.name, scen_over, reference_csv=reference_csv,
                      angle_range_deg=(lo, hi), rest_deg=rest_deg)
  if duration_s is not None:
    scen = dataclasses.replace(scen, duration_s=duration_s)
  length = _length_source(scen, duration_s, scen_over, timestep_s)
  # Bound the run's length before anything is sized from it, naming the input that set it.
  steps_for(scen.duration_s, plant.timestep_s, blame=length)
  knee_reach = None
  if unreachable == "refuse":
    knee_reach = reach(plant.params, stim, plant.timestep_s)
    check_reachable(scen, knee_reach)
  on_pulses = (stim.profile is not None and "period_s" not in ctrl_over
               and "period_s" not in dict(scen.controller_overrides))
  if on_pulses:  # one command per pulse: the controller's period is the device's
    ctrl_over = {**ctrl_over, "period_s": 1.0 / stim.frequency_hz}
  # The controller's model of the knee and stimulation: what a study tells it (the nominal
  # patient), else the plant's (with model.* changed) and the run's stimulation.
  if config.known is not None:
    model, known_stim = config.known.plant, config.known.stimulation
  else:
    model = plant.params if config.model is None else config.model
    known_stim = stim if config.model_stimulation is None else config.model_stimulation
  ctrl = make_run_controller(controller, ctrl_over, scen, known_stim, model)
  if config.known is None and (config.model is not None or config.model_stimulation is not None
                               ) and not uses_plant_model(ctrl):
    key, value = config.model_setting()
    with_model = ", ".join(n for n, c in controllers.CONTROLLERS.items()
                           if c.needs_model)
    raise InputError(key, value, f"no model.* setting with {controller}: it has no model of the "
                     f"knee (model.* is for {with_model}, or ctrl.feedforward=inverse_model)")
  control_steps = (None if on_pulses else
                   period_to_steps(ctrl.period_s, plant.timestep_s, "ctrl.period_s"))
  if not isinstance(backend, Backend) and backend not in {b.value for b in Backend}:
    raise InputError("backend", backend, f"one of {', '.join(b.value for b in Backend)}")
  return PreparedRun(scenario=scen, controller=ctrl, plant=plant, stim=stim,
                     control_steps=control_steps, length_source=length,
                     initial=KneeState(angle_rad=math.radians(rest_deg)), reach=knee_reach)


def _check_reference_unchanged(path: str, sha256: str) -> None:
  """A configured run's CSV reference must be the file it was configured with."""
  try:
    data = Path(path).read_bytes()
  except OSError as err:
    raise InputError("reference_csv", path, f"the CSV the run was configured with "
                     f"({err.strerror})") from None
  if hashlib.sha256(data).hexdigest() != sha256:
    raise InputError("reference_csv", path, f"the CSV the run was configured with (sha256 "
                     f"{sha256[:12]}...): the file has changed since")


def uses_plant_model(ctrl: controllers.Controller) -> bool:
  """Whether a controller works on a model of the knee (a twin, an inverse model): what
  ``model.*`` settings change."""
  return bool(type(ctrl).needs_model or ctrl.feedforward is not None)


def make_run_controller(name: str, ctrl_overrides: Mapping[str, Any], scenario: TrackingScenario,
                        stim: StimulationParams, plant_params) -> controllers.Controller:
  """Controller ``name`` for a scenario: the scenario's ``ctrl.*`` settings that the controller
  takes (``onoff``'s zero co-contraction means nothing to ``nmpc``, which sets both currents
  itself), then the user's (keys without the prefix; every one must be the controller's), the
  stimulator's limits and pulse width, and the reference and plant an inverse-model
  feedforward needs."""
  keys = controllers.controller_keys(name)
  scenario_settings = {k: v for k, v in scenario.controller_overrides if k in keys}
  return controllers.make_controller(
      name, {**scenario_settings, **dict(ctrl_overrides)}, stim=stim,
      reference=scenario.reference, plant=plant_params)


def _length_source(scen: TrackingScenario, duration_s: float | None,
                   scen_over: Mapping[str, Any], timestep_s: float | None) -> tuple[str, Any]:
  """(field, value) of the input that set the run's number of steps, for a length error."""
  if duration_s is not None:
    return "duration_s", duration_s
  if "duration_s" in scen_over:
    return "scenario.duration_s", scen_over["duration_s"]
  if isinstance(scen.reference, TabulatedReference):
    return scen.reference.last_time_field, scen.reference.duration_s
  for key in GAIT_KEYS:
    if scen.name == "gait" and key in scen_over:
      return f"scenario.{key}", scen_over[key]
  if timestep_s is not None:
    return "timestep_s", timestep_s
  return "duration_s", scen.duration_s


def loop_metrics(config: RunConfig, sim: SimResult) -> dict[str, Any]:
  """What the loop was and did: the profile, device, sensor and seed, the commands the device
  clipped (``clipped_commands``) and the pulses it delivered."""
  return dict(profile=config.profile or "ideal", stimulator=config.stimulation.device.value,
              sensor=config.sensor.kind.value, seed=config.seed,
              clipped_commands=sim.clipped_commands, pulses=sim.pulses)


def _run_config(scen: TrackingScenario, controller: str, ctrl: controllers.Controller,
                sim: SimResult, preset: str, overrides: dict, plant, stim: StimulationParams,
                duration_s: float | None, config: RunConfig) -> dict[str, Any]:
  """Everything needed to rerun: the command, every parameter, the versions."""
  from fesmj.outputs.files import plain, versions

  command = ["fesmj", "run"]
  command += ["--reference", scen.source] if scen.source else [scen.name]
  command += ["--controller", controller, "--backend", sim.backend, "--preset", preset]
  if duration_s is not None:
    command += ["--duration-s", repr(duration_s)]
  command += ["--timestep-s", repr(sim.timestep_s), "--integrator", sim.integrator]
  if config.profile is not None:
    command += ["--profile", config.profile]
  command += ["--seed", str(config.seed)]
  command += [a for k, v in overrides.items() for a in ("--set", f"{k}={v}")]
  reference: dict[str, Any] = dict(type=type(scen.reference).__name__)
  if scen.source:
    data = Path(scen.source).read_bytes()
    reference.update(path=str(Path(scen.source).resolve()),
                     sha256=hashlib.sha256(data).hexdigest())
  elif dataclasses.is_dataclass(scen.reference):
    reference.update(plain(scen.reference))
  return dict(
      command=command, scenario=scen.name, description=scen.description,
      duration_s=scen.duration_s, reference=reference, controller=controller,
      controller_params=plain(ctrl.params), allocation=plain(ctrl.allocation.params),
      control_period_s=ctrl.period_s, backend=sim.backend, preset=preset,
      overrides={k: str(v) for k, v in overrides.items()}, timestep_s=sim.timestep_s,
      integrator=sim.integrator, plant=plain(plant.params), stimulation=plain(stim),
      sensor=plain(config.sensor), seed=config.seed,
      seed_note="the sensor noise's seed (numpy default_rng); the rest of a run is deterministic",
      versions=versions())
