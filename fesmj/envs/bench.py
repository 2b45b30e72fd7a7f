"""The environments' rows of ``fesmj bench``: env steps per second, and an env step's cost over
the same number of plain physics steps, measured interleaved in one run.

Every row runs uniform random actions on the whole action space, seeded, as an RL user's random
policy does, and (the rows but ``*_no_reset``) includes the resets: a measurement is
``episodes`` whole episodes, each its env steps and then its reset, as training pays them. Rows:

- ``single``: ``gymnasium.make("fesmj/KneeFES-v0")`` with its defaults, timed between two runs
  of its plain physics steps: ``mujoco.mj_step(m, d, nstep=N)`` on the env's own model with the
  compiled callbacks installed, N the physics steps the env took (the loop in C: what an env
  step adds over MuJoCo and the muscle is the env's overhead);
- ``single_no_reset``: the same env and actions, one episode's env steps with its reset untimed;
- ``vector_1_thread``, ``vector_2_threads``: ``gymnasium.make_vec(..., num_envs=K,
  vectorization_mode="vector_entry_point", nthread=T)``, env steps counted over the K sub-envs,
  the step that autoresets a sub-env (Gymnasium's next-step mode) included and counted, timed
  between plain runs of all K x N physics steps on one thread;
- ``myosuite`` (when MyoSuite is importable): the field's anchor, MyoSuite's
  ``myoElbowPose1D6MRandom-v0`` under random actions, resets included (its episodes end at its
  time limit), timed between its own plain physics steps (``mj_step`` of its model,
  ``frame_skip`` per env step) in the same rounds; ``myosuite_no_reset``: one of its episodes,
  its reset untimed.

Ratios are a row's time over the mean of the plain times just before and after it, in the same
round (:func:`fesmj.timing.interleaved_rounds`); steps per second are medians and best over
rounds. No timing is asserted in tests.

May use: :mod:`fesmj.timing`, :mod:`fesmj.envs`, gymnasium, mujoco, numpy.
"""

from __future__ import annotations

import statistics
import time
from typing import Any, Callable

import mujoco
import numpy as np

from fesmj.timing import interleaved_rounds

__all__ = ["run_env_bench", "MYOSUITE_ENV", "MYOSUITE_STEPS"]

MYOSUITE_ENV = "myoElbowPose1D6MRandom-v0"
#: MyoSuite's env steps per measurement, resets included [choice]: 1,000, ten of its 100-step
#: episodes, about as long as the knee's 600-step episode takes.
MYOSUITE_STEPS = 1000


class _EnvTimer:
  """Times ``episodes`` episodes of random actions (with ``resets``: each episode's reset after
  its end timed too; without: one episode, its reset untimed); remembers the env steps and
  physics steps taken."""

  def __init__(self, env, n_envs: int, env_steps: int, episodes: int, resets: bool,
               seed: int = 0):
    self.env, self.n_envs, self.resets = env, n_envs, resets
    self.steps = env_steps * (episodes if resets else 1)
    if resets and n_envs > 1:
      self.steps += episodes  # the step after each episode's end autoresets the sub-envs
    space = env.action_space
    space.seed(seed)
    self.actions = [space.sample() for _ in range(self.steps)]
    self.physics_steps = 0
    self.taken = 0

  def __call__(self) -> float:
    """Seconds per env step (per sub-env step for a vector env)."""
    env = self.env
    env.reset(seed=0)
    if self.n_envs == 1:
      elapsed, self.taken, self.physics_steps = self._single()
    else:
      elapsed, self.taken, self.physics_steps = self._vector()
    return elapsed / (self.taken * self.n_envs)

  def _single(self) -> tuple[float, int, int]:
    """(seconds, env steps, physics steps) of the single env's run."""
    env, u = self.env, self.env.unwrapped
    physics = taken = 0
    start = time.perf_counter()
    for action in self.actions:  # the loop MyoSuite's row runs: plain bools, no NumPy call
      _, _, terminated, truncated, _ = env.step(action)
      taken += 1
      if terminated or truncated:
        physics += u.episode.bounds[u.episode.k]  # once per episode: the steps it took
        if not self.resets:
          break
        env.reset()
    elapsed = time.perf_counter() - start
    if not u.episode.done:
      physics += u.episode.bounds[u.episode.k]
    return elapsed, taken, physics

  def _vector(self) -> tuple[float, int, int]:
    """(seconds, env steps of each sub-env, physics steps of all) of the vector env's run."""
    env = self.env
    physics = 0
    start = time.perf_counter()
    for action in self.actions:
      _, _, terminated, truncated, _ = env.step(action)
      if terminated.any() or truncated.any():  # rare: count the ended episodes' steps
        physics += sum(e.bounds[e.k] for e in env.episodes if e.done)
    elapsed = time.perf_counter() - start
    physics += sum(e.bounds[e.k] for e in env.episodes if not e.done)
    return elapsed, len(self.actions), physics


def _plain(env, timer: _EnvTimer) -> Callable[[], float]:
  """The plain physics steps of ``timer``'s last measurement, per env step (s)."""
  from fesmj.envs.knee import callback_blocks, installed
  task = env.unwrapped.task if hasattr(env.unwrapped, "task") else env.task
  blocks = callback_blocks(task.plant)
  m = task.plant.model

  def measure() -> float:
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("rest").id)
    n = max(timer.physics_steps, 1)
    with installed(blocks):
      start = time.perf_counter()
      mujoco.mj_step(m, d, nstep=n)
      elapsed = time.perf_counter() - start
    return elapsed / (timer.taken * timer.n_envs)
  return measure


def _myosuite_model(u) -> tuple[mujoco.MjModel, mujoco.MjData]:
  """MyoSuite's MjModel and MjData (``model``/``data`` in 3.0; ``mj_model``/``mj_data``, now
  deprecated, before)."""
  model = getattr(u, "model", None)
  if isinstance(model, mujoco.MjModel):
    return model, u.data
  return u.mj_model, u.mj_data


def _myosuite(steps: int) -> dict[str, tuple[Callable[[], float], Callable[[], float]]] | str:
  """{row: (plain, env)} measurements of MyoSuite's anchor env (``myosuite``: ``steps`` random
  actions, resets included; ``myosuite_no_reset``: one episode, its reset untimed), or why it
  is not measured."""
  try:
    import gymnasium
    import myosuite  # noqa: F401 - registers its envs
  except ImportError as err:
    return f"MyoSuite is not installed here ({err})"
  env = gymnasium.make(MYOSUITE_ENV)
  u = env.unwrapped
  env.reset(seed=0)
  env.action_space.seed(0)
  actions = [env.action_space.sample() for _ in range(steps)]
  taken = {"myosuite": steps, "myosuite_no_reset": steps}

  def run(resets: bool) -> float:
    env.reset(seed=0)
    n = 0
    start = time.perf_counter()
    for a in actions:
      _, _, terminated, truncated, _ = env.step(a)
      n += 1
      if terminated or truncated:
        if not resets:
          break
        env.reset()
    elapsed = time.perf_counter() - start
    taken["myosuite" if resets else "myosuite_no_reset"] = n
    return elapsed / n

  def plain(row: str) -> Callable[[], float]:
    def measure() -> float:
      m, data = _myosuite_model(u)
      d = mujoco.MjData(m)
      mujoco.mj_copyData(d, m, data)
      start = time.perf_counter()
      mujoco.mj_step(m, d, nstep=taken[row] * u.frame_skip)
      return (time.perf_counter() - start) / taken[row]
    return measure
  return {"myosuite": (plain("myosuite"), lambda: run(True)),
          "myosuite_no_reset": (plain("myosuite_no_reset"), lambda: run(False))}


def run_env_bench(rounds: int = 5, vector_envs: int = 8, episodes: int = 1) -> dict[str, Any]:
  """Measures the rows of the module docstring, interleaved (``episodes`` whole episodes per
  measurement of a row with resets); returns the report."""
  import gymnasium

  import fesmj.envs  # noqa: F401 - registers fesmj/KneeFES-v0
  single = gymnasium.make(fesmj.envs.ENV_ID)
  episode_steps = single.unwrapped.task.n_total  # physics steps; env steps below
  env_steps = single.unwrapped.task.new_episode(np.random.default_rng(0)).n_env_steps
  timers: dict[str, tuple[Any, _EnvTimer]] = {
      "single": (single, _EnvTimer(single, 1, env_steps, episodes, resets=True)),
      "single_no_reset": (single, _EnvTimer(single, 1, env_steps, episodes, resets=False))}
  for threads in (1, 2):
    vec = gymnasium.make_vec(fesmj.envs.ENV_ID, num_envs=vector_envs,
                             vectorization_mode="vector_entry_point", nthread=threads)
    name = f"vector_{threads}_thread" + ("s" if threads > 1 else "")
    timers[name] = (vec, _EnvTimer(vec, vector_envs, env_steps, episodes, resets=True))
  groups: dict[str, Any] = {}
  for name, (env, timer) in timers.items():
    timer()  # warm up (compilation, first calls); sets the physics step count
    groups[name] = (_plain(env, timer), {"env": timer})
  anchor = _myosuite(MYOSUITE_STEPS)
  if not isinstance(anchor, str):
    for name, (plain, run_env) in anchor.items():
      run_env()  # warm up; sets the env steps its plain row takes
      groups[name] = (plain, {"env": run_env})
  measured = interleaved_rounds(groups, rounds)
  rows: dict[str, Any] = {}
  for name, record in measured.items():
    per_step = record["times"]["env"]
    ratios = record["ratios"]["env"]
    rows[name] = dict(
        env_steps_per_s=1.0 / statistics.median(per_step),
        env_steps_per_s_best=1.0 / min(per_step),
        ratio_to_plain=statistics.median(ratios), ratio_to_plain_min=min(ratios),
        ratio_per_round=list(ratios), env_steps_per_s_per_round=[1.0 / t for t in per_step],
        resets_timed=not name.endswith("_no_reset"))
  for name, (env, timer) in timers.items():
    task = env.unwrapped.task if name.startswith("single") else env.task
    rows[name].update(num_envs=timer.n_envs, env_steps_timed=timer.taken,
                      physics_steps_per_env_step=timer.physics_steps / (timer.taken
                                                                         * timer.n_envs),
                      timestep_s=task.h, integrator=task.plant.integrator,
                      control_period_s=task.control_period_s)
  if "myosuite" in rows:
    import myosuite
    u = gymnasium.make(MYOSUITE_ENV).unwrapped
    for name in ("myosuite", "myosuite_no_reset"):
      rows[name].update(env=MYOSUITE_ENV, version=getattr(myosuite, "__version__", "?"),
                        frame_skip=int(u.frame_skip),
                        timestep_s=float(_myosuite_model(u)[0].opt.timestep))
  for env, _ in timers.values():
    env.close()
  return dict(rounds=rounds, episodes=episodes, episode_physics_steps=episode_steps, rows=rows,
              anchor=None if isinstance(anchor, str) else MYOSUITE_ENV,
              anchor_missing=anchor if isinstance(anchor, str) else None,
              method="uniform random actions on the action space; each measurement of a row "
                     "with resets is whole episodes, each its steps and its reset; each round "
                     "times, per row: its plain physics steps, the env, the plain steps again; "
                     "a ratio is the env's time over the mean of the plain times beside it; "
                     "steps per second are the median and the best over rounds")
