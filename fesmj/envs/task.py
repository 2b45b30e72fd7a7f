"""The plant, stimulator, sensor and reference an environment's options build
(:class:`KneeTask`), once per env; domain randomisation draws a perturbed plant per episode.

May use: :mod:`fesmj.config`, :mod:`fesmj.envs.episode`, :mod:`fesmj.envs.options`,
:mod:`fesmj.errors`, :mod:`fesmj.loop`, :mod:`fesmj.reach`, :mod:`fesmj.scenarios`,
:mod:`fesmj.sweep`, mujoco, numpy.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from fesmj.envs.options import (CONTROL_SPEC, DEFAULT_CONTROL_PERIOD_S, DEFAULT_TIMESTEP_S,
                                RECORD_SPEC, VELOCITY_BOUND_RAD_S, EnvOptions)
from fesmj.errors import InputError

if TYPE_CHECKING:
  from fesmj.envs.episode import Episode

__all__ = ["KneeTask"]


class KneeTask:
  """The plant, stimulator, sensor and reference of :class:`EnvOptions`, built once (each reset
  with ``randomize`` builds a perturbed copy of the plant: :meth:`randomized`)."""

  def __init__(self, options: EnvOptions):
    from fesmj.config import RunConfig, SolverOptions
    from fesmj.loop.results import MAX_PHYSICS_STEPS, period_to_steps, steps_for
    from fesmj.reach import rest_angle_deg
    from fesmj.scenarios.closed_loop import get_scenario
    self.options = options
    self.config = RunConfig.parse(
        options.run_overrides(), preset=options.preset, profile=options.profile,
        scenario=options.scenario, reference_csv=options.reference_csv,
        solver=SolverOptions(timestep_s=options.timestep_s, integrator=options.integrator))
    self.plant = self.config.load_plant()
    self.stim = self.config.stimulation
    self.h = self.plant.timestep_s
    lo, hi = self.plant.params.range_rad
    self.range_rad = (lo, hi)
    # The steps are about the knee's rest and the gait enters from it, as in fesmj run.
    self.scenario = get_scenario(self.config.scenario.name, dict(self.config.scenario.overrides),
                                 reference_csv=self.config.scenario.reference_csv,
                                 angle_range_deg=(math.degrees(lo), math.degrees(hi)),
                                 rest_deg=rest_angle_deg(self.plant.params))
    # Every per-step array is sized from n_total: bounded (MAX_PHYSICS_STEPS) before any is made,
    # naming timestep_s when the duration fits at the default step (the step set the count),
    # else what set the duration (the reference CSV or the scenario).
    blame = None
    if self.h < DEFAULT_TIMESTEP_S and self.scenario.duration_s / DEFAULT_TIMESTEP_S < (
        MAX_PHYSICS_STEPS):
      blame = ("timestep_s", self.h)
    elif options.reference_csv is not None:
      blame = ("reference_csv", options.reference_csv)
    self.n_total = steps_for(self.scenario.duration_s, self.h, "scenario.duration_s",
                             blame=blame)
    device = self.stim.profile is not None
    if options.control_period_s is None:
      self.control_period_steps = None
      if not device:
        try:
          self.control_period_steps = period_to_steps(DEFAULT_CONTROL_PERIOD_S, self.h)
        except InputError:  # the default period does not fit the chosen step: say both
          raise InputError("timestep_s", self.h, f"a step that divides the default control "
                           f"period {DEFAULT_CONTROL_PERIOD_S:g} s of the ideal stimulator, or "
                           "set control_period_s to a multiple of it") from None
    else:
      self.control_period_steps = period_to_steps(options.control_period_s, self.h,
                                                  "control_period_s")
    self.control_period_s = (1.0 / self.stim.frequency_hz if self.control_period_steps is None
                             else self.control_period_steps * self.h)
    if options.budget_s > self.control_period_s:
      raise InputError("budget_s", options.budget_s, f"from 0 s to one env step, "
                       f"{self.control_period_s:g} s (the next observation needs the policy "
                       "free)")
    # The reference at every physics step (rad), computed once: episodes share it.
    t = np.arange(self.n_total + 1) * self.h
    self.ref = np.array([self.scenario.reference(float(x))[0] for x in t], dtype=float)
    self.nominal = None
    if options.randomize > 0:  # the values each draw perturbs: this task's own
      from fesmj.sweep.config import nominal_of
      self.nominal = nominal_of(self.plant.params, self.stim)
    m = self.plant.model
    self.n_action = 3 if options.pulse_width_action else 2
    self.n_obs = 3 + options.preview + (6 if options.observe_state else 0)
    self.nc = mujoco.mj_stateSize(m, CONTROL_SPEC)
    self.nrec = mujoco.mj_stateSize(m, RECORD_SPEC)
    iq, ih = self.plant.actuator_ids
    # u_ch goes to userdata[actuator id], alpha to ctrl[actuator id] (MujocoStepper's layout).
    self.slots = np.array([m.nu + iq, iq, m.nu + ih, ih], dtype=np.int64)
    self.c_theta = 1 + self.plant.qpos_adr
    self.c_omega = 1 + m.nq + self.plant.dof_adr
    self.c_act = 1 + m.nq + m.nv
    self._pulse_width_range()
    self.obs_low, self.obs_high = self.observation_bounds()
    self._rest = None  # the task's own plant's rest state (rest_state), made once
    self._initial = None  # a new episode's arrays on the task's own plant (Episode.renew)

  def new_episode(self, rng: np.random.Generator, previous: "Episode | None" = None
                  ) -> "Episode":
    """A fresh episode, its plant (:meth:`randomized`) and sensor-noise seed drawn from
    ``rng`` (the env's seeded generator), in that order. ``previous`` (an episode of this task)
    is renewed in place (:meth:`Episode.renew`) when the drawn plant is its own (no
    ``randomize``): the same episode as a new one, without building its arrays again."""
    from fesmj.envs.episode import Episode
    plant, stim, values = self.randomized(rng)
    noise_seed = int(rng.integers(0, 2**63 - 1))
    if (previous is not None and previous.task is self and previous.plant is plant
        and not values and self._initial is not None):
      previous.renew(noise_seed, self._initial)
      return previous
    return self._remember(Episode(self, plant, stim, values, noise_seed))

  def _remember(self, episode: "Episode") -> "Episode":
    """``episode`` (new, no step taken), whose arrays are kept as :meth:`new_episode` renews
    episodes when it is the first on the task's own plant."""
    if self._initial is None and episode.plant is self.plant and not episode.values:
      self._initial = episode.initial_arrays()
    return episode

  def episode_bytes(self) -> int:
    """The bytes of one episode's arrays (:meth:`Episode.nbytes`; its shapes are fixed by the
    options, not by a drawn plant), measured on a new episode of the task's own plant."""
    from fesmj.envs.episode import Episode
    return Episode(self, self.plant, self.stim, {}, 0).nbytes()

  def rest_state(self, plant) -> tuple[np.ndarray, np.ndarray]:
    """(MuJoCo's ``mjSTATE_INTEGRATION`` vector, the record of :data:`RECORD_SPEC`) of
    ``plant`` at rest: fesmj's initial state (the knee where it rests, :func:`fesmj.reach.
    rest_angle_deg`: the ``rest`` keyframe's 90 deg on the paper's knee), as ``fesmj run``
    starts; a drawn plant starts at its own rest. Made once for the task's own plant (shared:
    never write into them)."""
    if plant is self.plant and self._rest is not None:
      return self._rest
    from fesmj.loop.results import KneeState
    from fesmj.loop.steppers import MujocoStepper
    from fesmj.reach import rest_angle_deg
    rest = KneeState(angle_rad=math.radians(rest_angle_deg(plant.params)))
    stepper = MujocoStepper(plant, rest)
    m = plant.model
    integration = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION))
    mujoco.mj_getState(m, stepper.d, integration, mujoco.mjtState.mjSTATE_INTEGRATION)
    record = np.empty(self.nrec)
    mujoco.mj_getState(m, stepper.d, record, RECORD_SPEC)
    if plant is self.plant:
      self._rest = integration, record
    return integration, record

  def episode_of(self, values: dict[str, float], noise_seed: int) -> "Episode":
    """The episode of drawn ``values`` (a snapshot's), without drawing."""
    from fesmj.envs.episode import Episode
    if not values:
      return self._remember(Episode(self, self.plant, self.stim, {}, noise_seed))
    plant, stim = self._perturbed(values)
    return Episode(self, plant, stim, dict(values), noise_seed)

  def _pulse_width_range(self) -> None:
    """(PW_lo, PW_hi) of the action's third entry, and I_top at each PW (module docstring)."""
    from fesmj.loop.delivery import MAX_CHARGE_UC
    profile, stim = self.stim.profile, self.stim
    if self.options.pulse_width_action:
      if profile is not None:
        lo, hi = profile.pulse_width_min_us, profile.pulse_width_max_us
      else:
        lo, hi = 0.0, float(stim.pulse_width_us)
    else:
      lo = hi = float(stim.pulse_width_us)
    self.pw_range = (float(lo), float(hi))
    ceiling = (min(profile.current_max_ma, stim.max_current_ma) if profile is not None
               else float(stim.max_current_ma))
    self.current_ceiling = float(ceiling)
    self.charge_bound = MAX_CHARGE_UC * 1e3
    # The most charge (mA us) both muscles can take per physics step: the reward's c scale.
    self.top_charge = 2.0 * min(ceiling, self.charge_bound / hi) * hi if hi > 0 else 0.0

  def current_top(self, pw_us: float) -> float:
    """I_top (mA) at pulse width ``pw_us``: the ceiling and the charge bound, the least."""
    if pw_us <= 0.0:
      return self.current_ceiling
    return min(self.current_ceiling, self.charge_bound / pw_us)

  def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the observation (module docstring): angles within the joint range widened
    by 10 deg [choice: room for sensor noise and MuJoCo's soft limit], velocities within
    +-:data:`VELOCITY_BOUND_RAD_S`, fitness and F/F0 within [0, 2]."""
    lo, hi = self.range_rad
    pad = math.radians(10.0)
    v = VELOCITY_BOUND_RAD_S
    low = [lo - pad, -v] + [lo - pad] * (1 + self.options.preview)
    high = [hi + pad, v] + [hi + pad] * (1 + self.options.preview)
    if self.options.observe_state:
      low += [0.0, 0.0, 0.0, 0.0, lo - pad, -v]
      high += [1.0, 1.0, 2.0, 2.0, hi + pad, v]
    return np.array(low, dtype=np.float64), np.array(high, dtype=np.float64)

  def randomized(self, rng: np.random.Generator):
    """(plant, stimulation, drawn values) for one episode: the task's own without
    ``randomize``, else a perturbed copy (module docstring of :class:`EnvOptions`)."""
    if self.nominal is None:
      return self.plant, self.stim, {}
    from fesmj.sweep.config import PARAMETERS, perturbed_values
    factors = rng.uniform(-self.options.randomize, self.options.randomize,
                          size=len(PARAMETERS)) + 1.0
    values, _ = perturbed_values(self.nominal, factors)
    return (*self._perturbed(values), values)

  def _perturbed(self, values: dict[str, float]):
    from fesmj.config import RunConfig, SolverOptions
    config = RunConfig.parse({**dict(self.config.overrides),
                              **{k: repr(v) for k, v in values.items()}},
                             preset=self.config.preset, profile=self.config.profile,
                             scenario=self.config.scenario.name,
                             solver=SolverOptions(timestep_s=self.options.timestep_s,
                                                  integrator=self.options.integrator))
    return config.load_plant(), config.stimulation
