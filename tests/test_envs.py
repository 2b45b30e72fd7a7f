"""The Gymnasium environment ``fesmj/KneeFES-v0`` and its vector env (issue 14).

Physics and numerics: the env's trajectory equals a plain-Python loop over the same pure
functions with MuJoCo stepped from Python (the Python muscle callback), bit for bit; the vector
env's sub-envs equal single envs bit for bit at 1 and 2 threads, through autoresets and domain
randomisation; a pickled env reproduces its future; the action maps onto the device's grid and
limits; the episode metrics equal fesmj's metrics of the logged run.
"""

from __future__ import annotations

import math
import pickle

import mujoco
import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import fesmj.envs  # noqa: E402 - registers fesmj/KneeFES-v0
from fesmj.envs.options import DEFAULT_TIMESTEP_S, EnvOptions  # noqa: E402
from fesmj.envs.task import KneeTask  # noqa: E402
from fesmj.errors import InputError  # noqa: E402
from fesmj.plant.callback_state import installed_callbacks  # noqa: E402

ENV = fesmj.envs.ENV_ID
#: A short clinical episode: 0.5 s of the steps scenario (15 pulses at 30 Hz).
SHORT = {"scenario.duration_s": "0.5"}


def _no_callbacks() -> bool:
  return all(v is None for v in installed_callbacks().values())


def _rollout(env, seed, actions):
  obs, _ = env.reset(seed=seed)
  out = [obs]
  rewards = []
  for a in actions:
    obs, r, terminated, truncated, info = env.step(a)
    out.append(obs)
    rewards.append(r)
    if terminated or truncated:
      break
  return np.array(out), np.array(rewards), info


# --- Gymnasium's own checker ----------------------------------------------------------------

@pytest.mark.parametrize("options", [{}, {"profile": "clinical"}], ids=["default", "clinical"])
def test_check_env_passes_with_render_mode(options):
  from gymnasium.utils.env_checker import check_env
  env = gymnasium.make(ENV, render_mode="rgb_array", **options)
  with __import__("warnings").catch_warnings():
    __import__("warnings").simplefilter("error")  # the checker's warnings fail the test
    check_env(env.unwrapped)
  env.reset(seed=0)
  frame = env.render()
  assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
  assert frame.std() > 0  # a picture, not a blank
  # one env step is one control period, and the video runs at that rate
  assert env.metadata["render_fps"] == pytest.approx(1.0 / env.unwrapped.task.control_period_s)
  env.close()
  assert _no_callbacks()


@pytest.mark.parametrize("timestep_s, apart, total", [
    (None, {16, 17}, 100),  # the default 2 ms: pulses 16 or 17 steps apart
    (1e-3, {33, 34}, 200),
])
def test_one_env_step_is_one_pulse_of_the_device(timestep_s, apart, total):
  options = {} if timestep_s is None else {"timestep_s": timestep_s}
  env = gymnasium.make(ENV, profile="clinical", **options).unwrapped
  h = env.task.h
  assert h == (2e-3 if timestep_s is None else timestep_s)
  assert env.task.control_period_s == pytest.approx(1 / 30)  # RehaStim 2 at 30 Hz
  env.reset(seed=1)
  counts = []
  for _ in range(6):
    n0, nstep = env.episode.segment
    counts.append(nstep)
    _, _, _, _, info = env.step(np.array([0.0, -1.0]))
  # six pulses of 1/30 s span 200 ms of physics steps, each pulse a whole number of them
  assert set(counts) <= apart and sum(counts) == total
  # the device's clock starts with the first command, 20 ms late (its latency, 20 ms / h
  # steps): onsets at m = n - 0.02 / h with a new floor(m h f), m < total - 0.02 / h
  last = total - round(0.02 / h) - 1
  assert info["pulses"] == math.floor(last * h * 30 + 1e-9) + 1
  default = gymnasium.make(ENV).unwrapped
  assert default.task.control_period_s == pytest.approx(0.02)
  assert env.metadata["render_fps"] == pytest.approx(30.0)


# --- determinism, vector env, pickling --------------------------------------------------------

def test_same_seed_and_actions_give_identical_observations_and_rewards():
  actions = np.random.default_rng(7).uniform(-1, 0.2, size=(40, 2))
  a = gymnasium.make(ENV, profile="clinical", randomize=0.15)
  b = gymnasium.make(ENV, profile="clinical", randomize=0.15)
  oa, ra, _ = _rollout(a, 21, actions)
  ob, rb, _ = _rollout(b, 21, actions)
  assert np.array_equal(oa, ob) and np.array_equal(ra, rb)
  oc, rc, _ = _rollout(b, 22, actions)  # another seed: other noise and another plant
  assert not np.array_equal(oa[:len(oc)], oc[:len(oa)])


@pytest.mark.parametrize("nthread, randomize", [(1, 0.2), (2, 0.2), (1, 0.0)],
                         ids=["1-thread", "2-threads", "renewed-episodes"])
def test_vector_sub_envs_equal_single_envs_bit_for_bit(nthread, randomize):
  """Through autoresets: with randomize a new episode (and plant) per reset, without it the
  episode renewed in place (Episode.renew) in both envs."""
  options = dict(profile="clinical", randomize=randomize, overrides=SHORT)
  n = 3
  vec = gymnasium.make_vec(ENV, num_envs=n, vectorization_mode="vector_entry_point",
                           nthread=nthread, **options)
  singles = [gymnasium.make(ENV, **options) for _ in range(n)]
  obs_v, _ = vec.reset(seed=40)
  first = list(vec.episodes)
  obs_s = [s.reset(seed=40 + i)[0] for i, s in enumerate(singles)]
  assert all(np.array_equal(obs_v[i], obs_s[i]) for i in range(n))
  rng = np.random.default_rng(3)
  ends = 0
  for _ in range(40):  # past the 15-step episodes: sub-envs autoreset on the next step
    actions = rng.uniform(-1, 0.5, size=(n, 2))
    obs_v, rew_v, term_v, trunc_v, info_v = vec.step(actions)
    for i, single in enumerate(singles):
      if single.unwrapped.episode.done:  # Gymnasium's next-step autoreset
        obs, _ = single.reset()
        assert np.array_equal(obs_v[i], obs) and rew_v[i] == 0.0
        assert not term_v[i] and not trunc_v[i]
        continue
      obs, r, term, trunc, info = single.step(actions[i])
      assert np.array_equal(obs_v[i], obs) and rew_v[i] == r
      assert term_v[i] == term and trunc_v[i] == trunc
      assert info_v["clipped_commands"][i] == info["clipped_commands"]
      ends += term or trunc
  assert ends >= n  # every sub-env ended an episode and went on
  renewed = [a is b for a, b in zip(vec.episodes, first)]
  assert renewed == [randomize == 0.0] * n  # which reset path ran
  vec.close()
  assert _no_callbacks()


def test_pickled_env_reproduces_its_future():
  env = gymnasium.make(ENV, profile="clinical", randomize=0.1).unwrapped
  env.reset(seed=5)
  rng = np.random.default_rng(11)
  for _ in range(12):
    env.step(rng.uniform(-1, 0, 2))
  clone = pickle.loads(pickle.dumps(env))
  for _ in range(20):
    a = rng.uniform(-1, 0.3, 2)
    o1, r1, t1, u1, i1 = env.step(a)
    o2, r2, t2, u2, i2 = clone.step(a)
    assert np.array_equal(o1, o2) and r1 == r2 and (t1, u1) == (t2, u2)
  # and the generator: the next episodes draw the same plant and noise
  assert np.array_equal(env.reset()[0], clone.reset()[0])
  assert env.episode.values == clone.episode.values != {}


# --- the env against a plain reference path -----------------------------------------------

def test_env_equals_a_plain_python_loop_of_the_same_functions():
  """Reference: MuJoCo stepped from Python with the Python muscle and passive callbacks, the
  delivery and sensor stages called per physics step as fesmj.loop.simulate does, the action
  mapped, the preview taken and the reward computed as docs/envs.md says."""
  from gymnasium.utils import seeding

  from fesmj.loop.delivery import MAX_CHARGE_UC, deliver, sense
  from fesmj.loop.results import KneeState
  from fesmj.loop.steppers import MujocoStepper
  from fesmj.plant.callbacks import muscle_callbacks, passive_callbacks

  options = dict(profile="clinical", randomize=0.2, preview=3, error_scale_deg=7.0,
                 charge_weight=0.3)
  actions = np.random.default_rng(2).uniform(-1, 0.4, size=(25, 2))
  env_obs, env_rewards, _ = _rollout(gymnasium.make(ENV, **options), 9, actions)

  task = KneeTask(EnvOptions(**options))
  episode = task.new_episode(seeding.np_random(9)[0])
  plant, p, h, stim = episode.plant, episode.pipe, task.h, episode.stim
  profile = stim.profile
  pw = stim.pulse_width_us
  top = min(profile.current_max_ma, stim.max_current_ma, MAX_CHARGE_UC * 1e3 / pw)
  reference = task.scenario.reference
  from fesmj.reach import rest_angle_deg
  # The drawn knee starts where it rests (its passive moment lifts it from 90 deg), as fesmj run.
  stepper = MujocoStepper(plant, KneeState(angle_rad=math.radians(rest_angle_deg(plant.params))))
  x = stepper.state()
  m = sense(0, x[4], x[5], p.si, p.sf, p.angle_buf, p.sst, p.noise)
  bounds = episode.bounds
  expect_obs, expect_rewards = [], []

  def observation(m, k):
    ahead = [reference(min(bounds[min(k + j, len(bounds) - 1)], bounds[-1]) * h)[0]
             for j in range(1, 4)]
    return [m[0], m[1], reference(bounds[k] * h)[0]] + ahead
  expect_obs.append(observation(m, 0))
  with muscle_callbacks(plant), passive_callbacks(plant):
    for k, a in enumerate(actions):
      cmd_q, cmd_h = 0.5 * (a[0] + 1) * top, 0.5 * (a[1] + 1) * top
      sq, charge = 0.0, 0.0
      for n in range(bounds[k], bounds[k + 1]):
        out = deliver(n, cmd_q, cmd_h, pw, h, p.di, p.df, p.stim, p.cmd_buf, p.pulse_buf,
                      p.cnt)
        charge += (out[4] + out[5]) * out[6]
        assert stepper.step(out[:4])
        x = stepper.state()
        m = sense(n + 1, x[4], x[5], p.si, p.sf, p.angle_buf, p.sst, p.noise)
        sq += math.degrees(x[4] - reference((n + 1) * h)[0]) ** 2
      nstep = bounds[k + 1] - bounds[k]
      c = charge / (nstep * 2 * top * pw)
      expect_rewards.append(math.exp(-(math.sqrt(sq / nstep) / 7.0) ** 2) * (1 - 0.3 * c))
      expect_obs.append(observation(m, k + 1))
  assert np.array_equal(env_obs[:, :2], np.array(expect_obs)[:, :2])  # the sensor, bit for bit
  assert np.allclose(env_obs, expect_obs, rtol=1e-12, atol=0)  # reference and its preview
  assert np.allclose(env_rewards, expect_rewards, rtol=1e-9, atol=0)
  assert len(set(np.round(env_rewards, 6))) > 5  # the rewards vary: the check has teeth
  assert _no_callbacks()


def test_episode_metrics_are_fesmj_metrics_of_the_logged_run():
  env = gymnasium.make(ENV, overrides={"scenario.duration_s": "1.0"}).unwrapped
  env.reset(seed=0)
  rewards = []
  while True:
    obs, r, term, trunc, info = env.step(np.array([-0.5, -0.9]))
    rewards.append(r)
    if term or trunc:
      break
  assert trunc and not term and env.episode.k == 50  # 1 s of 20 ms steps
  metrics = info["metrics"]
  log, ref = env.episode.log, env.task.ref
  e = np.degrees(log[:, 0] - ref)
  assert metrics["rms_error_deg"] == pytest.approx(math.sqrt(np.mean(e ** 2)), rel=1e-12)
  assert metrics["max_abs_error_deg"] == pytest.approx(np.abs(e).max(), rel=1e-12)
  # the running RMS over physics steps 1..N and the episode's agree to the one extra row (t=0)
  n = len(e) - 1
  assert info["error_deg"] == pytest.approx(e[-1], rel=1e-12)
  assert math.sqrt(env.episode.sq_error / n) == pytest.approx(
      math.radians(math.sqrt(np.mean(e[1:] ** 2))), rel=1e-12)
  q_top = env.task.current_top(env.task.pw_range[0])
  assert metrics["max_current_ma"]["quadriceps"] == pytest.approx(0.25 * q_top, rel=1e-12)
  assert all(0.0 <= r <= 1.0 for r in rewards)


# --- actions, observations, termination ---------------------------------------------------------

@pytest.mark.parametrize("options", [{}, {"profile": "clinical"}], ids=["default", "clinical"])
def test_random_actions_raise_no_error_and_no_mujoco_warning(options):
  env = gymnasium.make(ENV, **options)
  env.action_space.seed(0)
  env.reset(seed=0)
  for _ in range(1000):
    obs, r, term, trunc, _ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and 0.0 <= r <= 1.0
    assert env.unwrapped.mujoco_warnings() == {}
    if term or trunc:
      env.reset()
  assert _no_callbacks()


def test_actions_outside_the_space_are_clipped_and_counted_nan_is_an_error():
  env = gymnasium.make(ENV, profile="clinical").unwrapped
  env.reset(seed=0)
  _, _, _, _, info = env.step(np.array([3.0, -7.0]))
  assert info["clipped_actions"] == 1
  inside = env.episode.command(np.array([1.0, -1.0]))
  assert env.episode.command(np.array([3.0, -7.0])) == inside  # clipped onto the bounds
  top = env.task.current_top(env.task.pw_range[0])
  assert inside[0] == top and inside[1] == 0.0
  k, log, res = env.episode.k, env.episode.log.copy(), env.episode.res.copy()
  masked = np.ma.masked_array([0.1, 0.2], mask=[True, False])
  for bad in ([float("nan"), 0.0], [0.0, float("inf")], [0.1], [0.1, 0.2, 0.3], [[0.1, 0.2]],
              "ab", np.array([0.1, 0.2], dtype=np.float32)[:1], np.array([0.25 + 1j, -0.5]),
              masked, [None, 0.1], np.array([[0.1], [0.2]])):
    with pytest.raises(InputError, match="action") as err:
      env.step(np.array(bad) if isinstance(bad, list) and None not in bad else bad)
    assert "\n" not in str(err.value) and "finite" in str(err.value)
  # Refused before anything ran: nothing of the episode changed.
  assert env.episode.k == k and np.array_equal(env.episode.log, log)
  assert np.array_equal(env.episode.res, res)
  # A float32 or list action is taken as float64 (the same step as the float64 array).
  twin = gymnasium.make(ENV, profile="clinical").unwrapped
  twin.reset(seed=0)
  twin.step(np.array([3.0, -7.0]))
  a = np.array([0.25, -0.5])
  assert np.array_equal(env.step(a.astype(np.float32))[0], twin.step(a)[0])
  assert np.array_equal(env.step(a.tolist())[0], twin.step(a)[0])
  assert np.array_equal(env.step(v for v in a)[0], twin.step(a)[0])  # any iterable of numbers
  assert _no_callbacks()


def test_delivered_stimulation_lies_on_the_device_grid_and_pulse_width_action():
  env = gymnasium.make(ENV, profile="clinical", pulse_width_action=True).unwrapped
  assert env.action_space.shape == (3,)
  lo, hi = env.task.pw_range
  profile = env.task.stim.profile
  assert (lo, hi) == (profile.pulse_width_min_us, profile.pulse_width_max_us)
  env.reset(seed=0)
  for a in ([0.3, -0.2, -1.0], [0.1, 0.05, 1.0], [0.77, 0.0, 0.123]):
    _, _, _, _, info = env.step(np.array(a))
  log = env.episode.log[:env.episode.bounds[env.episode.k]]
  on = log[:, 1] > 0
  assert on.any()
  step = profile.current_step_ma
  assert np.allclose(log[on, 1] / step, np.round(log[on, 1] / step), atol=1e-9)
  assert log[:, 3].min() >= lo and log[:, 3].max() <= hi
  assert np.allclose(log[:, 3] / profile.pulse_width_step_us,
                     np.round(log[:, 3] / profile.pulse_width_step_us), atol=1e-9)


def test_the_joint_stop_does_not_terminate_the_knee_rests_on_it():
  """Full hamstrings flex the paper knee onto its 150 deg stop, full quadriceps extend it onto
  0 deg: MuJoCo's joint limit holds it there, a normal state, and the episode goes on."""
  env = gymnasium.make(ENV).unwrapped
  lo, hi = (math.degrees(v) for v in env.task.range_rad)
  for action, stop in (([-1.0, 1.0], hi), ([1.0, -1.0], lo)):
    env.reset(seed=0)
    for _ in range(200):  # 4 s, of which the knee spends most on the stop
      obs, _, term, trunc, info = env.step(np.array(action))
      assert not (term or trunc) and env.observation_space.contains(obs)
    angle = np.degrees(env.episode.log[:env.episode.bounds[env.episode.k] + 1, 0])
    assert abs(angle[-1] - stop) < 0.5  # resting on the stop (measured: within 0.004 deg)
    assert "left_range" not in info and env.mujoco_warnings() == {}


@pytest.mark.parametrize("action, side", [([-1.0, 1.0], "high"), ([1.0, -1.0], "low")])
def test_leaving_the_opt_in_safety_range_terminates_with_the_time_and_angle(action, side):
  env = gymnasium.make(ENV, safety_range_deg=(20.0, 125.0)).unwrapped  # rest: 90 deg
  env.reset(seed=0)
  for _ in range(200):
    _, _, term, trunc, info = env.step(np.array(action))
    if term or trunc:
      break
  assert term and not trunc
  left = info["left_range"]
  outside = (lambda a: a > 125.0) if side == "high" else (lambda a: a < 20.0)
  assert outside(left["angle_deg"]) and 0 < left["time_s"] <= info["time_s"]
  n = round(left["time_s"] / env.task.h)  # the first physics step outside the range
  log = np.degrees(env.episode.log[:, 0])
  assert log[n] == pytest.approx(left["angle_deg"], abs=0) and 20.0 <= log[n - 1] <= 125.0
  assert "metrics" in info
  with pytest.raises(RuntimeError, match="reset"):
    env.step(np.array([0.0, 0.0]))


@pytest.mark.parametrize("options", [{}, {"profile": "clinical"}], ids=["default", "clinical"])
def test_an_episode_under_random_actions_reaches_its_time_limit(options):
  """Uniform random actions on the whole box (the knee reaches its stops): the single env and
  every sub-env of the vector env run to the scenario's end and truncate, never terminate."""
  env = gymnasium.make(ENV, **options)
  env.action_space.seed(1)
  env.reset(seed=1)
  steps = 0
  while True:
    _, _, term, trunc, info = env.step(env.action_space.sample())
    steps += 1
    if term or trunc:
      break
  n_env_steps = env.unwrapped.episode.n_env_steps
  assert trunc and not term and steps == n_env_steps
  assert info["time_s"] == pytest.approx(env.unwrapped.task.scenario.duration_s, abs=1e-9)
  vec = gymnasium.make_vec(ENV, num_envs=2, vectorization_mode="vector_entry_point", **options)
  vec.action_space.seed(2)
  vec.reset(seed=2)
  for step in range(1, n_env_steps + 1):
    _, _, term_v, trunc_v, _ = vec.step(vec.action_space.sample())
    assert not term_v.any() and trunc_v.all() == (step == n_env_steps)
  vec.close()


def test_a_diverging_state_still_terminates_in_the_single_and_the_vector_env():
  """A velocity past MuJoCo's bound (1e10) makes MuJoCo reset its data: the env ends the
  episode as diverged, with the time and the last finite state."""
  env = gymnasium.make(ENV).unwrapped
  env.reset(seed=0)
  for _ in range(3):
    env.step(np.array([-0.5, -0.7]))
  env.data.qvel[env.episode.plant.dof_adr] = 1e12
  _, _, term, trunc, info = env.step(np.array([-0.5, -0.7]))
  assert term and not trunc and "diverged" in info and "left_range" not in info
  assert info["diverged"]["time_s"] == pytest.approx(3 * 0.02 + env.task.h, abs=1e-9)
  vec = gymnasium.make_vec(ENV, num_envs=2, vectorization_mode="vector_entry_point")
  vec.reset(seed=0)
  nq = vec.task.plant.model.nq
  state = np.array(vec.batch.state)
  state[1, 1 + nq + vec.task.plant.dof_adr] = 1e12  # sub-env 1's velocity (mjSTATE_INTEGRATION)
  vec.batch.state[:] = state
  _, _, term_v, trunc_v, info_v = vec.step(np.full((2, 2), -0.6))
  assert term_v.tolist() == [False, True] and not trunc_v.any()
  assert info_v["_diverged"].tolist() == [False, True]
  vec.close()


def test_segment_sense_stops_at_the_first_bad_record():
  """A diverged step (NaN, or MuJoCo's reset of the time) ends the good records."""
  from fesmj.envs.kernel import segment_sense
  task = KneeTask(EnvOptions())
  episode = task.new_episode(np.random.default_rng(0))
  rec = np.zeros((6, task.nrec))
  rec[:, 0] = (np.arange(6) + 1) * task.h
  rec[:, task.c_theta] = 1.5
  for bad, expect in ((lambda r: r.__setitem__((3, task.c_omega), np.nan), 3),
                      (lambda r: r.__setitem__((4, 0), 0.0), 4), (lambda r: None, 6)):
    records = rec.copy()
    bad(records)
    p = episode.pipe
    segment_sense(0, 6, task.h, records, (task.c_theta, task.c_omega),
                  (p.si, p.sf, p.angle_buf, p.sst, p.noise), task.ref, episode.delivered,
                  episode.log, episode.res)
    assert episode.res[1] == expect


def test_observation_hides_state_unless_asked():
  hidden = gymnasium.make(ENV, preview=3)
  shown = gymnasium.make(ENV, preview=3, observe_state=True, fatigue=True)
  assert hidden.observation_space.shape == (6,)
  assert shown.observation_space.shape == (12,)
  assert np.isfinite(shown.observation_space.low).all()
  assert np.isfinite(shown.observation_space.high).all()
  shown.reset(seed=0)
  for _ in range(30):
    obs, _, term, trunc, _ = shown.step(np.array([-0.4, -1.0]))
    assert not (term or trunc)
  fitness_q, force_q = obs[6], obs[8]
  assert fitness_q < 1.0 and force_q > 0.0  # fatigue on: the stimulated quadriceps tires
  # the preview is the reference at the next control instants
  task = shown.unwrapped.task
  k = shown.unwrapped.episode.k
  bounds = shown.unwrapped.episode.bounds
  assert np.array_equal(obs[3:6], task.ref[bounds[k + 1:k + 4]])


def test_domain_randomisation_is_seeded_and_within_its_range():
  from fesmj.sweep.config import PARAMETERS
  env = gymnasium.make(ENV, randomize=0.2).unwrapped
  _, info_a = env.reset(seed=3)
  _, info_b = env.reset(seed=3)
  _, info_c = env.reset(seed=4)
  assert info_a["randomized"] == info_b["randomized"] != info_c["randomized"]
  nominal = env.task.nominal
  for name in PARAMETERS:
    ratio = info_a["randomized"][name] / nominal[name]
    assert 0.8 <= ratio <= 1.2 or name == "body.inertia_kgm2"
  plant = env.episode.plant.params  # the last reset's
  assert plant.quadriceps.max_force_n == info_c["randomized"]["quadriceps.max_force_n"]
  assert env.episode.pipe.stim[0] != 0  # the drawn stimulator rates reach the delivery stage


@pytest.mark.parametrize("options, field", [
    (dict(randomize=1.5), "randomize"), (dict(control_period_s=0.0125), "control_period_s"),
    (dict(charge_weight=2.0), "charge_weight"), (dict(colour="red"), "colour"),
    (dict(profile="hospital"), "profile"), (dict(preview=-1), "preview"),
    (dict(fatigue="yes"), "fatigue"), (dict(overrides={"quadriceps.max_force_n": "-3"}),
                                       "quadriceps.max_force_n")])
def test_bad_options_are_one_line_errors_naming_the_field(options, field):
  with pytest.raises(InputError) as err:
    gymnasium.make(ENV, **options)
  assert field in str(err.value) and "\n" not in str(err.value)


def test_options_accept_numpy_numbers_and_a_reference_csv(tmp_path):
  env = gymnasium.make(ENV, randomize=np.float32(0.125), preview=np.int64(2),
                       error_scale_deg=2.5).unwrapped
  assert env.options.preview == 2 and isinstance(env.options.preview, int)
  assert env.options.randomize == 0.125 and env.observation_space.shape == (5,)
  assert gymnasium.make(ENV, preview=3.0).observation_space.shape == (6,)
  csv = tmp_path / "ref.csv"
  csv.write_text("time_s,angle_deg\n0,90\n0.5,80\n1.0,70\n")
  env = gymnasium.make(ENV, reference_csv=str(csv)).unwrapped  # no scenario needed
  obs, _ = env.reset(seed=0)
  assert env.task.scenario.name == "reference" and env.task.n_total == 500  # 1 s at 2 ms
  assert obs[3] == pytest.approx(math.radians(90 - 20 * 0.02), rel=1e-9)  # interpolated preview
  assert gymnasium.make(ENV).unwrapped.task.scenario.name == "steps"
  for options, field in ((dict(preview=2.5), "preview"), (dict(timestep_s=7e-4), "timestep_s"),
                         (dict(randomize=np.float64(1.0)), "randomize")):
    with pytest.raises(InputError, match=field):
      gymnasium.make(ENV, **options)


def test_vector_env_refuses_render_before_reset_and_pickling():
  vec = gymnasium.make_vec(ENV, num_envs=2, vectorization_mode="vector_entry_point",
                           render_mode="rgb_array")
  with pytest.raises(RuntimeError, match="reset"):
    vec.render()
  with pytest.raises(TypeError, match="single envs"):
    pickle.dumps(vec)
  vec.reset(seed=0)
  frames = vec.render()
  assert len(frames) == 2 and frames[0].shape == frames[1].shape
  vec.close()


def _slots_empty() -> bool:
  """MuJoCo's own mjcb_act_dyn and mjcb_passive pointers (not what Python says it set)."""
  import ctypes

  from fesmj.loop.fast import callback_slot_address
  return all(ctypes.c_void_p.from_address(callback_slot_address(name)).value is None
             for name in ("mjcb_act_dyn", "mjcb_passive"))


def test_step_installs_the_callbacks_for_its_physics_steps_only():
  env = gymnasium.make(ENV, preset="physio").unwrapped  # muscle and passive callbacks
  env.reset(seed=0)
  assert env._blocks[1] is not None and _slots_empty()
  angles = []
  for _ in range(5):
    obs, *_ = env.step(np.array([0.4, -1.0]))
    angles.append(obs[0])
    assert _slots_empty() and _no_callbacks()
  # The muscle did act: the quadriceps extended the knee from rest (flexion falls).
  assert angles[-1] < angles[0] - math.radians(1.0)


def test_step_refuses_a_passive_callback_also_where_the_knee_has_none():
  from fesmj.plant.compiled import compiled_passive_callbacks
  env = gymnasium.make(ENV).unwrapped  # the paper knee: no passive moment of its own
  env.reset(seed=0)
  assert env._blocks[1] is None
  other = compiled_passive_callbacks(
      gymnasium.make(ENV, preset="physio").unwrapped.task.plant)
  with other, pytest.raises(RuntimeError, match="mjcb_passive"):
    env.step(np.array([0.0, -1.0]))
  assert env.episode.k == 0 and _slots_empty()


@pytest.mark.parametrize("slot", ["mjcb_act_dyn", "mjcb_passive"])
def test_step_refuses_a_taken_callback_slot_and_loses_nothing(slot):
  from fesmj.plant.compiled import compiled_muscle_callbacks, compiled_passive_callbacks
  actions = np.random.default_rng(4).uniform(-1, 0.3, size=(6, 2))
  reference = gymnasium.make(ENV, preset="physio").unwrapped
  expect, _, _ = _rollout(reference, 5, actions)
  env = gymnasium.make(ENV, preset="physio").unwrapped
  got = [env.reset(seed=5)[0]]
  got += [env.step(a)[0] for a in actions[:3]]
  k, log = env.episode.k, env.episode.log.copy()
  other = (compiled_muscle_callbacks if slot == "mjcb_act_dyn" else compiled_passive_callbacks)(
      env.episode.plant)
  with other:  # somebody else's callback in the slot
    with pytest.raises(RuntimeError, match=slot):
      env.step(actions[3])
    assert getattr(mujoco, f"get_{slot}")() is not None  # theirs, left in place
  assert env.episode.k == k and np.array_equal(env.episode.log, log)  # the step did not start
  got += [env.step(a)[0] for a in actions[3:]]
  assert np.array_equal(np.array(got), expect)  # and the episode goes on as if never refused
  assert _slots_empty() and _no_callbacks()


@pytest.mark.slow
def test_env_bench_reports_steps_per_second_and_overhead():
  """Random actions with the resets timed (an episode's 600 steps and its reset; the vector
  env's next step autoresets, a step without physics), and the single env without them."""
  from fesmj.envs.bench import run_env_bench
  report = run_env_bench(rounds=1, vector_envs=2)
  rows = report["rows"]
  for name, steps in (("single", 600), ("single_no_reset", 600), ("vector_1_thread", 601),
                      ("vector_2_threads", 601)):
    row = rows[name]
    assert row["env_steps_per_s"] > 0 and row["ratio_to_plain"] > 0
    assert row["env_steps_timed"] == steps and row["resets_timed"] == (name != "single_no_reset")
    # every episode ran to its time limit under random actions: 12 s of the default 2 ms steps
    assert row["physics_steps_per_env_step"] * steps == pytest.approx(6000, rel=1e-12)
    assert row["timestep_s"] == DEFAULT_TIMESTEP_S == 2e-3
  assert rows["vector_2_threads"]["num_envs"] == 2


def test_vector_env_refuses_actions_that_are_not_real_numbers():
  vec = gymnasium.make_vec(ENV, num_envs=2, vectorization_mode="vector_entry_point")
  vec.reset(seed=0)
  for bad in (np.array([[0.1 + 1j, 0.0], [0.0, 0.0]]),
              np.ma.masked_array([[0.1, 0.0], [0.0, 0.0]], mask=[[1, 0], [0, 0]]),
              [["a", "b"], ["c", "d"]], np.zeros((2, 3)), [[0.0, float("nan")], [0.0, 0.0]],
              [["1", "1"], ["1", "1"]], ["11", "11"], [b"\x01\x01", b"\x01\x01"],
              {0: [1, 1], 1: [1, 1]}, [[True, False], [False, True]]):
    with pytest.raises(InputError, match="action") as err:
      vec.step(bad)
    assert "\n" not in str(err.value)
  assert all(e.k == 0 for e in vec.episodes)  # nothing stepped
  vec.close()


# --- bad input: sizes, actions that only look like numbers, option precedence (issue 22) -----

@pytest.mark.parametrize("make, field, allowed", [
    (lambda: gymnasium.make(ENV, preview=10**8), "preview", "<= 1000"),
    (lambda: gymnasium.make_vec(ENV, num_envs=10**7, vectorization_mode="vector_entry_point"),
     "num_envs", "<= 4,096"),
    (lambda: gymnasium.make_vec(ENV, num_envs=2, nthread=10**6,
                                vectorization_mode="vector_entry_point"), "nthread", "<= 256"),
    # 4,096 sub-envs of a 200 s episode at 1 ms: about 9 MiB each, 36 GiB together
    (lambda: gymnasium.make_vec(ENV, num_envs=4096, vectorization_mode="vector_entry_point",
                                overrides={"scenario.duration_s": "200"}), "num_envs",
     "at most 4 GiB"),
    (lambda: gymnasium.make(ENV, timestep_s=1e-9), "timestep_s", "2,000,000 physics steps"),
    (lambda: gymnasium.make(ENV, overrides={"scenario.duration_s": "1e9"}),
     "scenario.duration_s", "2,000,000 physics steps")])
def test_sizes_from_user_input_are_bounded_before_allocating(make, field, allowed):
  with pytest.raises(InputError) as err:
    make()
  assert err.value.field == field and allowed in str(err.value)
  assert "\n" not in str(err.value)


def test_sizes_at_their_bounds_are_taken():
  from fesmj.envs.options import MAX_PREVIEW
  env = gymnasium.make(ENV, preview=MAX_PREVIEW)
  obs, _ = env.reset(seed=0)
  assert obs.shape == (3 + MAX_PREVIEW,) and env.observation_space.contains(obs)
  assert obs[-1] == pytest.approx(env.unwrapped.task.ref[-1], abs=0)  # past the end: the last
  vec = gymnasium.make_vec(ENV, num_envs=3, nthread=3, vectorization_mode="vector_entry_point",
                           overrides=SHORT)
  assert vec.reset(seed=0)[0].shape == (3, 8)
  vec.close()


@pytest.mark.parametrize("value", [(10.0,), (50.0, 10.0), ("a", 3.0), (float("nan"), 3.0),
                                   (0.0, float("inf")), 120.0, (True, 90.0)])
def test_a_bad_safety_range_is_one_error_naming_it(value):
  with pytest.raises(InputError, match="safety_range_deg") as err:
    gymnasium.make(ENV, safety_range_deg=value)
  assert "low < high" in str(err.value) and "\n" not in str(err.value)


def test_actions_that_only_look_like_numbers_are_refused():
  """A string, bytes, a dict (its keys), a set or strings of digits iterate into numbers
  without being a stimulation; so do booleans. Each is one InputError naming the action, and
  nothing of the episode changes."""
  env = gymnasium.make(ENV).unwrapped
  env.reset(seed=0)
  env.step(np.array([-0.5, -0.8]))
  k, log, res = env.episode.k, env.episode.log.copy(), env.episode.res.copy()
  for bad, why in (("11", "str"), (b"\x01\x01", "bytes"), (bytearray(b"\x01\x01"), "bytearray"),
                   ({0: 1, 1: 1}, "dict"), (["1", "1"], "'1'"), ({0.25, -0.5}, "set"),
                   ([True, False], "bool"), (np.array([True, False]), "bool"),
                   (np.array(["1", "1"]), "str"), (np.array([b"1", b"1"]), "bytes")):
    with pytest.raises(InputError, match="action") as err:
      env.step(bad)
    assert err.value.field == "action" and why in str(err.value), (bad, str(err.value))
    assert "finite numbers" in str(err.value) and "\n" not in str(err.value)
  assert env.episode.k == k and np.array_equal(env.episode.log, log)
  assert np.array_equal(env.episode.res, res)
  # Numbers of any real kind still are actions: NumPy scalars and ints, in a list or tuple.
  twin = gymnasium.make(ENV).unwrapped
  twin.reset(seed=0)
  twin.step(np.array([-0.5, -0.8]))
  assert np.array_equal(env.step((np.float32(0.25), -1))[0], twin.step(np.array([0.25, -1.0]))[0])


@pytest.mark.parametrize("option, key, given, pair", [
    ("sensor", "sensor.kind", "ideal", "imu"), ("sensor", "sensor.kind", "goniometer", "ideal"),
    ("device", "stim.device", "ideal", "rehamove3"),
    ("device", "stim.device", "rehastim2", "ideal")])
def test_an_override_wins_over_its_option_as_on_the_command_line(option, key, given, pair):
  """``make(sensor=X, overrides={"sensor.kind": Y})`` gives Y, as ``fesmj run --sensor X --set
  sensor.kind=Y`` does (fesmj.cli.options.loop_overrides, the command line's own function)."""
  import argparse

  from fesmj.cli.options import loop_overrides
  env = gymnasium.make(ENV, **{option: given}, overrides={key: pair}).unwrapped
  config = env.task.config
  got = (config.sensor.kind.value if option == "sensor"
         else (config.stimulation.profile.name if config.stimulation.profile else "ideal"))
  assert got == pair
  args = argparse.Namespace(sensor=given if option == "sensor" else None,
                            stimulator=given if option == "device" else None)
  assert loop_overrides(args, {key: pair})[key] == env.options.run_overrides()[key] == pair


def test_fatigue_override_wins_over_the_fatigue_option():
  env = gymnasium.make(ENV, fatigue=True,
                       overrides={"hamstrings.fatigue.model": "none"}).unwrapped
  params = env.task.plant.params
  assert params.quadriceps.fatigue.model.value == "riener"
  assert params.hamstrings.fatigue.model.value == "none"


# --- resets: the episode renewed in place equals a new one (issue 22) ----------------------

def _arrays(episode):
  out = {f"pipe.{f}": np.array(getattr(episode.pipe, f)) for f in episode._pipe_arrays()}
  out.update((name, np.array(getattr(episode, name))) for name in (
      "log", "control", "delivered", "records", "res", "obs", "bounds_array", "ref_at_bounds",
      "floats", "ints"))
  return out


def test_a_reset_renews_the_episode_as_a_new_one():
  """The fast path (the episode's arrays restored in place, MuJoCo's data reset to the cached
  rest state) against the plain one (a new Episode, a new MjData and MujocoStepper's rest)."""
  from fesmj.envs.episode import Episode
  from fesmj.loop.results import KneeState
  from fesmj.loop.steppers import MujocoStepper
  options = dict(profile="clinical", overrides=SHORT)  # a noisy goniometer: the noise renewed
  env = gymnasium.make(ENV, **options).unwrapped
  env.reset(seed=3)
  first = env.episode
  for _ in range(20):  # past the end of the 15-pulse episode: it ends
    if env.step(np.array([0.3, -0.2]))[2:4] != (False, False):
      break
  assert first.done
  env.reset()
  episode = env.episode
  assert episode is first and episode.k == 0 and not episode.done  # renewed in place
  fresh = Episode(env.task, env.task.plant, env.task.stim, {}, episode.noise_seed)
  rest = env.task.rest_state(env.task.plant)[1]
  fresh.start(rest)
  fresh.observation(rest, float(env.task.ref[0]))  # as reset() starts an episode
  got, expect = _arrays(episode), _arrays(fresh)
  assert got.keys() == expect.keys()
  for name in expect:
    assert np.array_equal(got[name], expect[name]), name
  assert np.std(got["pipe.noise"]) > 0  # the noise is there, drawn from the new seed
  from fesmj.reach import rest_angle_deg
  rest_rad = math.radians(rest_angle_deg(env.task.plant.params))
  stepper = MujocoStepper(env.task.plant, KneeState(angle_rad=rest_rad))
  size = mujoco.mj_stateSize(env.model, mujoco.mjtState.mjSTATE_INTEGRATION)
  here, there = np.empty(size), np.empty(size)
  mujoco.mj_getState(env.model, env.data, here, mujoco.mjtState.mjSTATE_INTEGRATION)
  mujoco.mj_getState(env.model, stepper.d, there, mujoco.mjtState.mjSTATE_INTEGRATION)
  assert np.array_equal(here, there)


@pytest.mark.parametrize("options", [dict(profile="clinical"), dict(preset="physio")],
                         ids=["clinical", "physio"])
def test_renewed_episodes_run_as_rebuilt_ones_bit_for_bit(options):
  rng = np.random.default_rng(8)
  actions = rng.uniform(-1, 1, size=(60, 2))
  fast = gymnasium.make(ENV, overrides=SHORT, **options).unwrapped
  plain = gymnasium.make(ENV, overrides=SHORT, **options).unwrapped
  runs = {}
  for name, env in (("fast", fast), ("plain", plain)):
    out = []
    for episode in range(3):
      if name == "plain":  # rebuild: a new Episode, MjData, callback blocks and packing
        env.episode, env._plant = None, None
      out.append(env.reset(seed=11 if episode == 0 else None)[0])
      for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        out.append(np.append(obs, r))
        if term or trunc:
          break
    runs[name] = np.concatenate(out)
  assert np.array_equal(runs["fast"], runs["plain"])
  assert len(runs["fast"]) > 3 * 15 * 8  # three whole episodes were compared



def test_a_reference_too_long_for_the_step_is_an_error_naming_the_csv(tmp_path):
  csv = tmp_path / "long.csv"
  csv.write_text("time_s,angle_deg\n0,90\n6000,80\n")  # 3e6 physics steps at the default 2 ms
  with pytest.raises(InputError) as err:
    gymnasium.make(ENV, reference_csv=str(csv))
  assert err.value.field == "reference_csv" and "2,000,000 physics steps" in str(err.value)
