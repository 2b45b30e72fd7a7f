"""``fesmj/KneeFES-v0``: one FES-driven knee as a Gymnasium environment.

One env step is one control period (:class:`fesmj.envs.options.EnvOptions`): the action is held,
the delivery stage turns it into the stimulator's pulses and the muscles' inputs, MuJoCo takes
the physics steps of the period, the sensor measures (:mod:`fesmj.envs.kernel`). The knee runs
on its own ``MjData`` with the compiled muscle callback (and the compiled passive moment where
the plant has one). One env step is one compiled call (:func:`fesmj.envs.kernel.env_step_single`)
that puts the callbacks in MuJoCo's process-global slots for its physics steps only and empties
them before it returns (no Python runs in between, so nothing can raise while they are
installed; it refuses to step, changing nothing, when a slot is taken). :meth:`KneeFESEnv.reset`
takes no physics step. Between env steps no fesmj callback is installed.
Observation, action and reward: :mod:`fesmj.envs.episode`.

Determinism: :meth:`reset` with a seed seeds the env's generator, from which the episode's
domain randomisation and sensor noise are drawn; the same seed and actions give the same
observations and rewards, bit for bit, and :mod:`fesmj.envs.vector`'s sub-envs equal this env
(tested). A pickled env restores its plant, MuJoCo's integration state, the delivery and sensor
stages and the generator, so it reproduces its future.

May use: :mod:`fesmj.envs.episode`, :mod:`fesmj.envs.kernel`, :mod:`fesmj.errors`,
:mod:`fesmj.layouts`, :mod:`fesmj.loop`, :mod:`fesmj.plant`, :mod:`fesmj.render`, gymnasium,
mujoco, numpy.
"""

from __future__ import annotations

import contextlib
from typing import Any

import gymnasium
import mujoco
import numpy as np

from fesmj.envs.episode import Episode
from fesmj.envs.kernel import env_step_packed
from fesmj.envs.options import RECORD_SPEC, EnvOptions
from fesmj.envs.task import KneeTask
from fesmj.layouts import STEP_ACT_DYN_TAKEN, STEP_BAD_ACTION, STEP_DONE

__all__ = ["KneeFESEnv"]

_FLOAT64 = np.dtype(np.float64)  # the dtype of a float64 array is this object


def callback_blocks(plant):
  """The compiled callback blocks of a plant (made once per plant: they find struct offsets)."""
  from fesmj.plant.compiled import compiled_muscle_callbacks, compiled_passive_callbacks
  from fesmj.plant.params import PassiveMoment
  muscle = compiled_muscle_callbacks(plant)
  passive = (compiled_passive_callbacks(plant)
             if plant.params.joint.passive_moment is not PassiveMoment.NONE else None)
  return muscle, passive


@contextlib.contextmanager
def installed(blocks):
  """Installs the (muscle, passive) blocks for the ``with`` block; restores on exit."""
  muscle, passive = blocks
  with muscle, (passive if passive is not None else contextlib.nullcontext()):
    yield


def initial_record(plant, task: KneeTask, data: mujoco.MjData) -> np.ndarray:
  """MuJoCo's state at rest (the ``rest`` keyframe, fesmj's KneeState()) in the record layout."""
  out = np.empty(task.nrec)
  mujoco.mj_getState(plant.model, data, out, RECORD_SPEC)
  return out


class KneeFESEnv(gymnasium.Env):
  """The knee environment (module docstring); keyword options: :class:`EnvOptions`."""

  metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

  def __init__(self, render_mode: str | None = None, **options: Any):
    from fesmj.errors import InputError
    from fesmj.loop.fast import mj_step_address, time_view
    if render_mode not in (None, "rgb_array"):
      raise InputError("render_mode", render_mode, "None or 'rgb_array'")
    self.options = EnvOptions.from_kwargs(options)
    self.task = task = KneeTask(self.options)
    self.render_mode = render_mode
    self.metadata = dict(self.metadata, render_fps=1.0 / task.control_period_s)
    self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (task.n_action,), dtype=np.float64)
    self.observation_space = gymnasium.spaces.Box(task.obs_low, task.obs_high, dtype=np.float64)
    self._step_address = mj_step_address()
    self._time_view = time_view
    self._plant = None
    self.episode: Episode | None = None
    self._view = None

  # --- the plant of an episode --------------------------------------------------------------
  def _bind(self, plant) -> None:
    """Makes ``plant`` this env's MuJoCo model (a new MjData and callback blocks if new)."""
    if plant is self._plant:
      return
    self._plant = plant
    self.model = plant.model
    self.data = mujoco.MjData(self.model)
    self._blocks = callback_blocks(plant)
    self._time = self._time_view(self.data)

  def _rest(self) -> np.ndarray:
    """Puts this env's ``MjData`` at rest (fesmj's initial state, as ``fesmj run`` starts:
    :meth:`KneeTask.rest_state`, made once per plant): MuJoCo's reset (its warning counters
    too) and the rest state set; returns the state's record."""
    integration, record = self.task.rest_state(self._plant)
    mujoco.mj_resetData(self.model, self.data)
    mujoco.mj_setState(self.model, self.data, integration, mujoco.mjtState.mjSTATE_INTEGRATION)
    return record

  def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
    """Starts an episode (module docstring); ``options`` is not used (an error if given).
    Without domain randomisation the episode before is renewed in place (its arrays, this
    env's ``MjData`` and the kernel's arguments kept: :meth:`Episode.renew`), so a reset costs
    a few copies; with it, each reset builds the drawn plant."""
    super().reset(seed=seed)
    if options:
      from fesmj.errors import InputError
      raise InputError("reset options", options, "none: set options at gymnasium.make")
    previous = self.episode
    self.episode = episode = self.task.new_episode(self.np_random, previous)
    self._bind(episode.plant)
    state = self._rest()
    episode.start(state)
    if episode is not previous:  # a new episode's arrays: packed for the kernel
      self._kernel_arguments()
    obs = episode.observation(state, float(self.task.ref[0]))
    return obs, dict(time_s=0.0, randomized=dict(episode.values))

  def _kernel_arguments(self) -> None:
    """The arrays the kernel takes after (action, k), once per episode (the same objects each
    step: the kernel writes into them)."""
    from fesmj.layouts import ENV_ADDRESSES, EA_ACT_DYN, EA_ACT_DYN_SLOT, EA_DATA, EA_MODEL
    from fesmj.layouts import EA_PASSIVE, EA_PASSIVE_SLOT, EA_STEP
    from fesmj.loop.fast import callback_slot_address
    muscle, passive = self._blocks
    addresses = np.zeros(len(ENV_ADDRESSES), dtype=np.int64)
    addresses[EA_STEP] = self._step_address
    addresses[EA_MODEL], addresses[EA_DATA] = self.model._address, self.data._address
    addresses[EA_ACT_DYN_SLOT] = callback_slot_address("mjcb_act_dyn")
    addresses[EA_ACT_DYN] = muscle.address
    addresses[EA_PASSIVE_SLOT] = callback_slot_address("mjcb_passive")
    addresses[EA_PASSIVE] = passive.address if passive is not None else 0
    d, e = self.data, self.episode
    self._arguments = (self.task.h, (addresses, d.ctrl, d.userdata, self._time, d.qpos, d.qvel,
                                     d.act), *e.pack())

  def step(self, action):
    """One env step (module docstring): one compiled call (:func:`fesmj.envs.kernel.
    env_step_packed`), which installs the compiled callbacks for its physics steps only."""
    episode = self.episode
    if episode is None or episode.done:
      raise RuntimeError("call reset() before step() (the episode "
                         + ("has ended)" if episode is not None else "has not started)"))
    if type(action) is not np.ndarray or action.dtype is not _FLOAT64 or action.ndim != 1:
      action = episode.action_values(action)  # or the InputError that names it
    code = env_step_packed(action, episode.k, *self._arguments)
    if code == STEP_BAD_ACTION:  # a NaN, an infinity or a wrong length
      episode.action_values(action)  # raises the InputError that names it
      raise RuntimeError(f"the env's kernel refused the action {action.tolist()}, which "
                         "Episode.action_values takes: a bug, please report it")
    if code != STEP_DONE:
      slot = "mjcb_act_dyn" if code == STEP_ACT_DYN_TAKEN else "mjcb_passive"
      raise RuntimeError(f"another {slot} is installed: the env installs its own for each step "
                         "(uninstall it first, or step MuJoCo with fesmj.plant.callbacks)")
    return episode.finish()

  def mujoco_warnings(self) -> dict[str, int]:
    """MuJoCo's warning counters of this episode's ``MjData``, by name, those > 0."""
    return {mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(self.data.warning)
            if w.number}

  # --- rendering ----------------------------------------------------------------------------
  def render(self):
    """(H, W, 3) uint8: fesmj's knee view (:class:`fesmj.render.scene.KneeView`) of the state
    now, the ghost shank at the reference, tendons coloured by F/F0."""
    if self.render_mode is None:
      gymnasium.logger.warn("render() without render_mode: make the env with "
                            "render_mode='rgb_array'")
      return None
    from fesmj.render.scene import KneeView
    if self.episode is None:
      raise RuntimeError("call reset() before render()")
    if self._view is None:
      self._view = KneeView(self.task.config.preset, self._plant.params)
    state = initial_record(self._plant, self.task, self.data)
    knee = self.episode.state_of(state)
    n_now = int(self.episode.bounds[min(self.episode.k, len(self.episode.bounds) - 1)])
    return self._view.frame(knee["theta"], float(self.task.ref[n_now]),
                            self._view.activation((knee["F_q"], knee["F_h"])))

  def close(self):
    if self._view is not None:
      self._view.close()
      self._view = None

  # --- pickling -----------------------------------------------------------------------------
  def __getstate__(self) -> dict[str, Any]:
    state: dict[str, Any] = dict(options=self.options, render_mode=self.render_mode,
                                 rng=None, episode=None, mujoco=None)
    if self._np_random is not None:
      state["rng"] = self._np_random.bit_generator.state
    if self.episode is not None:
      state["episode"] = self.episode.snapshot()
      size = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_INTEGRATION)
      full = np.empty(size)
      mujoco.mj_getState(self.model, self.data, full, mujoco.mjtState.mjSTATE_INTEGRATION)
      state["mujoco"] = full
    return state

  def __setstate__(self, state: dict[str, Any]) -> None:
    self.__init__(render_mode=state["render_mode"], **dataclasses_dict(state["options"]))
    if state["rng"] is not None:
      self._np_random = np.random.Generator(np.random.PCG64())
      self._np_random.bit_generator.state = state["rng"]
    snap = state["episode"]
    if snap is not None:
      self.episode = self.task.episode_of(snap["values"], snap["noise_seed"])
      self.episode.restore(snap)
      self._bind(self.episode.plant)
      self._kernel_arguments()
      mujoco.mj_setState(self.model, self.data, state["mujoco"],
                         mujoco.mjtState.mjSTATE_INTEGRATION)


def dataclasses_dict(options: EnvOptions) -> dict[str, Any]:
  import dataclasses
  return {f.name: getattr(options, f.name) for f in dataclasses.fields(options)}
