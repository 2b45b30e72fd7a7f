"""N knees of ``fesmj/KneeFES-v0`` stepped together on MuJoCo's thread pool (``mujoco.batch``).

``gymnasium.make_vec("fesmj/KneeFES-v0", num_envs=N, vectorization_mode="vector_entry_point",
nthread=T)`` makes a :class:`KneeFESVectorEnv`: one ``mujoco.batch.Batch`` of N simulations on
T threads (0: every CPU), with the compiled muscle callback (a C function, which the batch's
threads may call; a Python callback makes the batch raise) installed around each call only.
Per env step, each sub-env's delivery stage writes its muscles' inputs for every physics step of
the period (:func:`fesmj.envs.kernel.segment_inputs`, the single env's function, called for
every sub-env in one compiled call on rows of stacked arrays), one
``Batch.rollout`` steps all sub-envs whose period has that many physics steps (a device's pulses
are 16 or 17 steps of 2 ms apart at 30 Hz: at most two calls) and records their states, and each
sub-env's sensor, reward and observation follow (:func:`fesmj.envs.kernel.segment_sense`). MuJoCo
guarantees the batch is bit-identical to one ``MjData`` per simulation at any thread count, and
the delivery and sensor stages are the single env's, so sub-env i equals a single env reset with
the same seed and given the same actions, bit for bit (tested).

Pickling: a vector env cannot be pickled (a clear TypeError); single envs can.

Seeds: ``reset(seed=s)`` seeds sub-env i with s + i (as Gymnasium's ``SyncVectorEnv``).
Autoreset: Gymnasium's ``NEXT_STEP`` mode: the step after a sub-env's episode ended resets it
(its action is ignored; reward 0, not terminated, not truncated). ``info`` is Gymnasium's vector
form (a key's values per sub-env, with its ``_key`` mask).

May use: :mod:`fesmj.envs.episode`, :mod:`fesmj.envs.kernel`, :mod:`fesmj.envs.knee`,
:mod:`fesmj.errors`, :mod:`fesmj.loop`, :mod:`fesmj.render`, gymnasium, mujoco, numpy.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import mujoco
import numpy as np
from gymnasium.vector import AutoresetMode

from fesmj.envs.episode import Episode
from fesmj.envs.kernel import batch_inputs, batch_sense
from fesmj.envs.options import CONTROL_SPEC, RECORD_SPEC, EnvOptions
from fesmj.envs.task import KneeTask
from fesmj.envs.knee import callback_blocks, initial_record, installed
from fesmj.errors import InputError

__all__ = ["KneeFESVectorEnv"]

#: The stacked arrays of the delivery stage and of the sensor, in the kernels' order.
DELIVERY = ("di", "df", "stim", "cmd_buf", "pulse_buf", "cnt")
SENSOR = ("si", "sf", "angle_buf", "sst", "noise")

#: Most sub-envs of one vector env [choice]: 4,096, far more than MuJoCo's thread pool steps
#: usefully on one machine (per env step the batch loops over them), so that ``num_envs`` cannot
#: size the batch and the stacked arrays from a mistyped number.
MAX_NUM_ENVS = 4096
#: Most bytes the sub-envs' episode arrays may take together [choice]: 4 GiB, the budget of one
#: ``fesmj run`` (fesmj.loop.results.MAX_PHYSICS_STEPS); checked before any is made.
MAX_VECTOR_BYTES = 4 * 2**30
#: Most threads of MuJoCo's pool [choice]: 256, more than the CPUs of any one machine the env
#: runs on (0: every CPU); a thread count is a size of the pool, bounded before it is made.
MAX_THREADS = 256
#: The arrays of a sub-env's episode stacked across sub-envs (:meth:`KneeFESVectorEnv._stack`).
PIPE_ARRAYS = ("di", "df", "stim", "cmd_buf", "pulse_buf", "cnt", "si", "sf", "angle_buf",
               "sst", "noise")
EPISODE_ARRAYS = ("control", "delivered", "log", "res", "obs")


class KneeFESVectorEnv(gymnasium.vector.VectorEnv):
  """N knees on one ``mujoco.batch.Batch`` (module docstring); options: :class:`EnvOptions`."""

  metadata = {"render_modes": ["rgb_array"], "render_fps": 50,
              "autoreset_mode": AutoresetMode.NEXT_STEP}

  def __init__(self, num_envs: int = 1, *, nthread: int = 1, render_mode: str | None = None,
               max_episode_steps: int | None = None, **options: Any):
    from mujoco.batch import Batch
    for name, value, low, high in (("num_envs", num_envs, 1, MAX_NUM_ENVS),
                                   ("nthread", nthread, 0, MAX_THREADS)):
      if not (isinstance(value, (int, np.integer)) and not isinstance(value, bool)
              and low <= value <= high):
        raise InputError(name, value, f"a whole number >= {low} and <= {high:,}")
    if max_episode_steps is not None:
      raise InputError("max_episode_steps", max_episode_steps,
                       "None: the scenario's duration is the time limit (scenario.duration_s)")
    if render_mode not in (None, "rgb_array"):
      raise InputError("render_mode", render_mode, "None or 'rgb_array'")
    self.options = EnvOptions.from_kwargs(options)
    self.task = task = KneeTask(self.options)
    self.num_envs = int(num_envs)
    self._check_memory()
    self.render_mode = render_mode
    self.metadata = dict(self.metadata, render_fps=1.0 / task.control_period_s)
    self.single_action_space = gymnasium.spaces.Box(-1.0, 1.0, (task.n_action,),
                                                    dtype=np.float64)
    self.single_observation_space = gymnasium.spaces.Box(task.obs_low, task.obs_high,
                                                         dtype=np.float64)
    self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space,
                                                           self.num_envs)
    self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space,
                                                                self.num_envs)
    self.batch = Batch(task.plant.model, self.num_envs, int(nthread))
    self._blocks = callback_blocks(task.plant)  # the compiled cfuncs serve every fesmj knee model
    self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
    self.episodes: list[Episode | None] = [None] * self.num_envs
    self._models_randomized = False
    self._views: dict[int, Any] = {}
    self._stacked: dict[str, np.ndarray] | None = None

  def _check_memory(self) -> None:
    """Refuses, before the batch and the stacked arrays are made, a ``num_envs`` whose sub-envs'
    episode arrays (one episode's, measured on the task's own plant) would pass
    :data:`MAX_VECTOR_BYTES`."""
    one = self.task.episode_bytes()
    if self.num_envs * one > MAX_VECTOR_BYTES:
      raise InputError("num_envs", self.num_envs,
                       f"at most {MAX_VECTOR_BYTES // one:,} sub-envs of these options (each "
                       f"episode holds {one / 2**20:.3g} MiB of arrays, {self.task.n_total:,} "
                       f"physics steps; all of them at most {MAX_VECTOR_BYTES / 2**30:g} GiB): "
                       "fewer sub-envs, a shorter scenario or a longer timestep_s")

  # --- resets -------------------------------------------------------------------------------
  def _reset_one(self, i: int) -> tuple[np.ndarray, dict[str, Any]]:
    """Resets sub-env i as the single env resets (:meth:`fesmj.envs.knee.KneeFESEnv.reset`):
    its episode renewed in place (its stacked rows kept) without domain randomisation, else a
    new one stacked; MuJoCo's state the rest state."""
    previous = self.episodes[i]
    episode = self.task.new_episode(self._rngs[i], previous)
    if episode is not previous:
      self.episodes[i] = episode
      self._stack(i, episode)
    full, state = self.task.rest_state(episode.plant)  # fesmj's initial state
    self.batch.state[i, :] = full
    episode.start(state)
    return (episode.observation(state, float(self.task.ref[0])),
            dict(time_s=0.0, randomized=dict(episode.values)))

  def _stack(self, i: int, episode: Episode) -> None:
    """Makes sub-env i's per-episode arrays rows of (num_envs, ...) arrays, so that one compiled
    call serves every sub-env (:func:`fesmj.envs.kernel.batch_inputs`, ``batch_sense``); the
    episode keeps views of its rows and works as the single env's."""
    pairs = [(episode.pipe, name) for name in PIPE_ARRAYS] + [(episode, name)
                                                              for name in EPISODE_ARRAYS]
    if self._stacked is None:
      self._stacked = {name: np.zeros((self.num_envs, *getattr(owner, name).shape),
                                      dtype=getattr(owner, name).dtype)
                       for owner, name in pairs}
    for owner, name in pairs:
      stacked, own = self._stacked[name], getattr(owner, name)
      if own.shape != stacked.shape[1:]:  # fixed by the options, not by the drawn plant
        raise RuntimeError(f"sub-env {i}'s {name} has shape {own.shape}, not "
                           f"{stacked.shape[1:]}")
      stacked[i] = own
      setattr(owner, name, stacked[i])

  def _update_models(self) -> None:
    if self.task.nominal is not None:  # each sub-env on its own drawn plant
      self.batch.set_models([e.plant.model for e in self.episodes])
      self._models_randomized = True

  def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
    """Resets every sub-env; ``seed`` an int (sub-env i gets seed + i) or one per sub-env."""
    from gymnasium.utils import seeding
    if options:
      raise InputError("reset options", options, "none: set options at gymnasium.make_vec")
    if seed is None:
      seeds = [None] * self.num_envs
    elif isinstance(seed, (int, np.integer)):
      seeds = [int(seed) + i for i in range(self.num_envs)]
    else:
      seeds = list(seed)
      if len(seeds) != self.num_envs:
        raise InputError("seed", seed, f"an int or {self.num_envs} seeds (one per sub-env)")
    obs = np.empty((self.num_envs, self.task.n_obs))
    infos = []
    for i, s in enumerate(seeds):
      self._rngs[i], _ = seeding.np_random(s)
      obs[i], info = self._reset_one(i)
      infos.append(info)
    self._update_models()
    return obs, _vector_infos(infos)

  # --- steps --------------------------------------------------------------------------------
  def step(self, actions):
    if any(e is None for e in self.episodes):
      raise RuntimeError("call reset() before step()")
    raw = np.asarray(actions)
    # Booleans, strings, bytes and dicts are not currents (as the single env's action_values).
    if raw.dtype.kind not in "fiu" or isinstance(actions, np.ma.MaskedArray):
      raise InputError("actions", raw.tolist(), "real numbers, one action per sub-env (not "
                       f"{raw.dtype.name}{', masked' if np.ma.isMaskedArray(actions) else ''})")
    actions = raw.astype(np.float64)
    if actions.shape != (self.num_envs, self.task.n_action):
      raise InputError("actions", f"shape {actions.shape}",
                       f"shape ({self.num_envs}, {self.task.n_action}): one action per sub-env")
    n = self.num_envs
    obs = np.empty((n, self.task.n_obs))
    rewards = np.zeros(n)
    terminated = np.zeros(n, dtype=bool)
    truncated = np.zeros(n, dtype=bool)
    infos: list[dict[str, Any] | None] = [None] * n
    resets = [i for i, e in enumerate(self.episodes) if e.done]
    groups: dict[int, list[int]] = {}
    commands = np.zeros((n, 3))
    starts = np.zeros(n, dtype=np.int64)
    for i, episode in enumerate(self.episodes):
      if not episode.done:
        commands[i] = episode.command(actions[i])
        starts[i], nstep = episode.segment
        groups.setdefault(nstep, []).append(i)
    st, t = self._stacked, self.task
    for nstep, ids in groups.items():
      rows = np.array(ids, dtype=np.int64)
      batch_inputs(rows, starts, nstep, commands, t.h, tuple(st[name] for name in DELIVERY),
                   t.slots, st["control"], st["delivered"], st["res"])
      control = st["control"][rows, :nstep]
      with installed(self._blocks):
        out = self.batch.rollout(nstep, control, CONTROL_SPEC, record=(RECORD_SPEC,),
                                 ids=rows)
      records = out[RECORD_SPEC]
      batch_sense(rows, starts, nstep, t.h, records, (t.c_theta, t.c_omega),
                  tuple(st[name] for name in SENSOR), t.ref, st["delivered"], st["log"],
                  st["res"])
      for j, i in enumerate(ids):
        episode = self.episodes[i]
        episode.conclude(records[j])  # reward, status, observation: the single env's kernel's
        obs[i], rewards[i], terminated[i], truncated[i], infos[i] = episode.finish(records[j])
    for i in resets:
      obs[i], infos[i] = self._reset_one(i)
    if resets:
      self._update_models()
    return obs, rewards, terminated, truncated, _vector_infos(infos)

  def mujoco_warnings(self) -> list[dict[str, int]]:
    """MuJoCo's warning counters per sub-env, by name, those > 0."""
    return [{mujoco.mjtWarning(k).name: int(v) for k, v in enumerate(np.ravel(row)) if v}
            for row in np.asarray(self.batch.warning).reshape(self.num_envs, -1)]

  def render(self):
    """A tuple of each sub-env's frame (:meth:`fesmj.envs.knee.KneeFESEnv.render`)."""
    if self.render_mode is None:
      return None
    if any(e is None for e in self.episodes):
      raise RuntimeError("call reset() before render()")
    from fesmj.render.scene import KneeView
    frames = []
    for i, episode in enumerate(self.episodes):
      if i not in self._views:
        self._views[i] = KneeView(self.task.config.preset, episode.plant.params)
      data = self.batch.get_data(i)
      state = initial_record(episode.plant, self.task, data)
      knee = episode.state_of(state)
      view = self._views[i]
      n_now = int(episode.bounds[min(episode.k, len(episode.bounds) - 1)])
      frames.append(view.frame(knee["theta"], float(self.task.ref[n_now]),
                               view.activation((knee["F_q"], knee["F_h"]))))
    return tuple(frames)

  def __getstate__(self):
    raise TypeError("a KneeFESVectorEnv cannot be pickled (MuJoCo's Batch holds its state); "
                    "pickle single envs (fesmj.envs.KneeFESEnv), which restore their future")

  def close_extras(self, **kwargs):
    for view in self._views.values():
      view.close()
    self._views.clear()


def _vector_infos(infos: list[dict[str, Any]]) -> dict[str, Any]:
  """Gymnasium's vector ``info``: each key's values per sub-env (a float, int or bool array
  where they are all numbers of one kind, else an object array), and its ``_key`` mask."""
  n = len(infos)
  out: dict[str, Any] = {}
  keys: dict[str, None] = {}
  for info in infos:
    keys.update(dict.fromkeys(info))
  for key in keys:
    mask = np.array([key in info for info in infos])
    values = [info.get(key) for info in infos]
    present = [v for v in values if v is not None]
    kinds = {type(v) for v in present}
    if kinds <= {float} or kinds <= {int} or kinds <= {bool}:
      dtype = {float: np.float64, int: np.int64, bool: np.bool_}[kinds.pop()] if kinds else float
      array = np.zeros(n, dtype=dtype)
      for i, v in enumerate(values):
        if v is not None:
          array[i] = v
    else:
      array = np.empty(n, dtype=object)
      for i, v in enumerate(values):
        array[i] = v
    out[key], out[f"_{key}"] = array, mask
  return out
