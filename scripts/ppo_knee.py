"""A worked example: Stable-Baselines3's PPO trained on ``fesmj/KneeFES-v0`` to track the steps
reference, against fesmj's feedback controllers on the same loop (docs/envs.md).

    pip install 'fesmj[train]' torch --index-url https://download.pytorch.org/whl/cpu \\
        --extra-index-url https://pypi.org/simple
    python scripts/ppo_knee.py [--timesteps N] [--envs K] [--seed S] [--data FILE]
    python scripts/ppo_knee.py --figure-only   # redraw the figure from FILE

Trains PPO (SB3's defaults but for the ones below, each a choice said here) on K copies of the
env with its default options (the paper's knee, the ideal stimulator, one action every 20 ms,
RK4 at 1 ms), evaluates the policy (deterministic) on the 12 s steps reference, and runs each
feedback controller on the same loop: ``fesmj run steps --controller C --timestep-s 1e-3
--set ctrl.period_s=0.02`` (the controller samples every 20 ms and holds its command, as the
policy does; the sensor and stimulator are the ideal ones in both). Writes the learning curve
(mean episode reward and RMS error every ``--eval-every`` steps), the tracking metrics of
each, the wall time of training on this machine, and a figure (docs/figures/ppo_knee.png).
CI does not train; tests/test_envs.py checks the env itself.

PPO settings [choice]: n_steps 1024 per env, batch 256, gamma 0.98 (a 1 s horizon at 50 Hz:
the reference holds for 3 s), learning rate 3e-4, two 64-unit layers (SB3's MLP); the policy
sees the observation as the env gives it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
from _docs_data import DATA, machine, write_data  # noqa: E402

FIGURES = ROOT / "docs" / "figures"

CONTROLLERS = ("hosm", "super_twisting", "smc", "pid")
#: The physics step PPO trains and is evaluated at (s): 1 ms, the step its results on
#: docs/envs.md were trained at and the one the feedback controllers run at beside it
#: (``--timestep-s 1e-3``); the env's default is 2 ms since (fesmj.envs.options).
TIMESTEP_S = 1e-3


def evaluate(model, seed: int = 1000) -> dict:
  """The policy's tracking on one full steps episode (deterministic actions)."""
  import gymnasium

  import fesmj.envs
  env = gymnasium.make(fesmj.envs.ENV_ID, timestep_s=TIMESTEP_S)
  obs, _ = env.reset(seed=seed)
  total = 0.0
  while True:
    action, _ = model.predict(obs, deterministic=True)
    obs, reward, terminated, truncated, info = env.step(action)
    total += reward
    if terminated or truncated:
      break
  m = info["metrics"]
  u = env.unwrapped
  log = u.episode.log
  return dict(reward=total, terminated=bool(terminated), time_s=info["time_s"],
              rms_error_deg=m["rms_error_deg"], max_abs_error_deg=m["max_abs_error_deg"],
              settle_time_s=m["settle_time_s"], hold_rms_error_deg=m["hold_rms_error_deg"],
              charge_mc=m["charge_mc"], trace=dict(
                  time_s=(np.arange(len(log)) * u.task.h)[::20].tolist(),
                  angle_deg=np.degrees(log[::20, 0]).tolist(),
                  ref_deg=np.degrees(u.task.ref[::20]).tolist()))


def feedback(controller: str) -> dict:
  """``fesmj run steps`` with ``controller`` on the env's loop (module docstring)."""
  env = dict(os.environ)
  env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
  done = subprocess.run([sys.executable, "-m", "fesmj", "run", "steps", "--controller",
                         controller, "--timestep-s", "1e-3", "--set", "ctrl.period_s=0.02",
                         "--json"], capture_output=True, text=True, env=env, check=False)
  if done.returncode not in (0, 3):
    sys.exit(f"fesmj run {controller} failed: {done.stderr}")
  if done.returncode == 3:  # a failed simulation (left the range): say so, with its error
    return dict(failed=done.stderr.strip().splitlines()[-1])
  m = json.loads(done.stdout)
  return {k: m[k] for k in ("rms_error_deg", "max_abs_error_deg", "settle_time_s",
                            "hold_rms_error_deg", "charge_mc")}


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--timesteps", type=int, default=300_000)
  parser.add_argument("--envs", type=int, default=4)
  parser.add_argument("--seed", type=int, default=0)
  parser.add_argument("--eval-every", type=int, default=50_000)
  parser.add_argument("--data", default=str(DATA / "ppo_knee.json"))
  parser.add_argument("--figure-only", action="store_true",
                      help="redraw docs/figures/ppo_knee.png from FILE, no training")
  args = parser.parse_args(argv)
  if args.figure_only:
    _figure(json.loads(Path(args.data).read_text())["results"])
    return 0
  started = machine()
  import gymnasium
  import torch
  from stable_baselines3 import PPO
  from stable_baselines3.common.callbacks import BaseCallback
  from stable_baselines3.common.env_util import make_vec_env

  import fesmj.envs
  torch.set_num_threads(1)  # the envs and the update share the machine's cores
  vec = make_vec_env(lambda: gymnasium.make(fesmj.envs.ENV_ID, timestep_s=TIMESTEP_S),
                     n_envs=args.envs,
                     seed=args.seed)
  model = PPO("MlpPolicy", vec, n_steps=1024, batch_size=256, gamma=0.98, learning_rate=3e-4,
              seed=args.seed, verbose=0, device="cpu")
  curve = []

  class Curve(BaseCallback):
    def _on_step(self) -> bool:
      if self.num_timesteps % args.eval_every < args.envs:
        point = evaluate(self.model)
        curve.append(dict(timesteps=self.num_timesteps, reward=point["reward"],
                          rms_error_deg=point["rms_error_deg"], wall_s=time.perf_counter()
                          - start))
        print(f"  {self.num_timesteps:8d} steps: reward {point['reward']:.1f}, RMS "
              f"{point['rms_error_deg']:.2f} deg", flush=True)
      return True
  start = time.perf_counter()
  model.learn(total_timesteps=args.timesteps, callback=Curve())
  train_s = time.perf_counter() - start
  final = evaluate(model)
  import mujoco
  results = dict(
      timesteps=args.timesteps, envs=args.envs, seed=args.seed, train_s=train_s,
      steps_per_s=args.timesteps / train_s, curve=curve, ppo=final,
      controllers={c: feedback(c) for c in CONTROLLERS},
      versions=dict(torch=torch.__version__, stable_baselines3=__import__(
          "stable_baselines3").__version__, gymnasium=gymnasium.__version__,
          mujoco=mujoco.__version__, python=platform.python_version()))
  write_data(Path(args.data), results, started=started)
  _figure(results)
  print(json.dumps({k: results[k] for k in ("train_s", "steps_per_s")}
                   | {"ppo_rms_error_deg": final["rms_error_deg"]}))
  return 0


def _figure(results: dict) -> None:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
  curve = results["curve"]
  a.plot([p["timesteps"] / 1e3 for p in curve], [p["rms_error_deg"] for p in curve], "o-")
  a.set_xlabel("env steps trained, thousands")
  a.set_ylabel("RMS error on the steps, deg")
  a.set_title("PPO learning curve")
  trace = results["ppo"]["trace"]
  b.plot(trace["time_s"], trace["ref_deg"], "k--", label="reference")
  b.plot(trace["time_s"], trace["angle_deg"], label="PPO policy")
  b.set_xlabel("time, s")
  b.set_ylabel("knee flexion, deg")
  b.legend()
  fig.tight_layout()
  FIGURES.mkdir(parents=True, exist_ok=True)
  fig.savefig(FIGURES / "ppo_knee.png", dpi=110)
  assert not math.isnan(results["ppo"]["rms_error_deg"])


if __name__ == "__main__":
  raise SystemExit(main())
