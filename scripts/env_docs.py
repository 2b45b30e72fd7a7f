"""The numbers of docs/envs.md: the env's speed against MyoSuite's, what its default physics step
costs in accuracy, and the environment it was measured in.

    python scripts/env_docs.py [--rounds R] [--reference-python PY] [--data FILE]

Then ``python scripts/docs_pages.py --write`` puts its numbers on docs/envs.md.

Run it in an environment made by ``pip install '.[rl]' myosuite`` (docs/envs.md says how): it
records the versions pip resolved there and ``pip check``'s verdict, then

1. the default physics step's cost (RK4 at 1 ms against the MJCF's 1e-4 s), with the default
   options and with ``profile="clinical"``: a proportional policy (below) tracks the 12 s steps
   reference in the env at both steps (each run's RMS tracking error), and an open-loop
   multisine stimulation is replayed at both (the largest difference of the knee angle at the
   control instants);
2. ``fesmj.envs.bench.run_env_bench`` (``fesmj bench``'s env rows: uniform random actions,
   resets included, and the rows without resets; MyoSuite's ``myoElbowPose1D6MRandom-v0``
   timed in the same rounds when it is installed);
3. with ``--reference-python PY`` (another environment's interpreter, e.g. the README's
   ``.venv`` on MuJoCo 4.0), ``fesmj run steps --duration-s 2 --json`` in both, and whether
   their metrics are equal.

The proportional policy [choice, a fixed test signal, not a controller fesmj offers]: e = the
measured angle minus the reference (rad); a_q = clip(-1 + 2 k e), a_h = clip(-1 - 2 k e), k = 0.5
per rad (full current at an error of 2 rad: a gentle loop that keeps the knee in its range on both
knees).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
from _docs_data import DATA, machine, write_data  # noqa: E402

GAIN_PER_RAD = 0.5
REFERENCE_STEP_S = 1e-4


def policy(obs: np.ndarray) -> np.ndarray:
  e = obs[0] - obs[2]
  return np.clip(np.array([-1.0 + 2 * GAIN_PER_RAD * e, -1.0 - 2 * GAIN_PER_RAD * e]), -1, 1)


def multisine(k: int, obs: np.ndarray, period_s: float) -> np.ndarray:
  """The open-loop test signal [choice]: each muscle's current a slow sine between none and
  80 % (quadriceps, 3 s period) or 40 % (hamstrings, 2.1 s) of I_top."""
  t = k * period_s
  return np.array([-1.0 + 0.8 * (0.5 + 0.5 * math.sin(2 * math.pi * t / 3.0)),
                   -1.0 + 0.4 * (0.5 + 0.5 * math.sin(2 * math.pi * t / 2.1))])


def tracked(options: dict, timestep_s: float, signal) -> dict:
  """One steps episode under ``signal(k, obs, period)``: RMS error, the angle at the control
  instants, and when it ended."""
  import gymnasium

  import fesmj.envs
  env = gymnasium.make(fesmj.envs.ENV_ID, timestep_s=timestep_s, **options)
  obs, _ = env.reset(seed=0)
  period = env.unwrapped.task.control_period_s
  k = 0
  while True:
    obs, _, terminated, truncated, info = env.step(signal(k, obs, period))
    k += 1
    if terminated or truncated:
      break
  episode = env.unwrapped.episode
  instants = episode.bounds[:episode.k + 1]
  return dict(rms_error_deg=info["metrics"]["rms_error_deg"], terminated=bool(terminated),
              time_s=info["time_s"], angle_deg=np.degrees(episode.log[instants, 0]).tolist())


def accuracy() -> dict:
  """Per options: the closed loop's RMS error at both steps (:func:`policy`), and the open-loop
  replay's largest angle difference between the steps over the time both ran
  (:func:`multisine`; on the paper knee it reaches the end of the joint range and rests on the
  joint's stop, which no longer ends the episode: only a divergence would end it early)."""
  from fesmj.envs.options import DEFAULT_TIMESTEP_S
  out = {}
  for name, options in (("default", {}), ("clinical", {"profile": "clinical"})):
    closed = [tracked(options, h, lambda k, obs, T: policy(obs))
              for h in (DEFAULT_TIMESTEP_S, REFERENCE_STEP_S)]
    replay = [tracked(options, h, multisine) for h in (DEFAULT_TIMESTEP_S, REFERENCE_STEP_S)]
    n = min(len(r["angle_deg"]) for r in replay)
    diff = np.abs(np.array(replay[0]["angle_deg"][:n]) - np.array(replay[1]["angle_deg"][:n]))
    out[name] = dict(timestep_s=DEFAULT_TIMESTEP_S, reference_timestep_s=REFERENCE_STEP_S,
                     rms_error_deg=closed[0]["rms_error_deg"],
                     reference_rms_error_deg=closed[1]["rms_error_deg"],
                     rms_error_change_deg=closed[0]["rms_error_deg"]
                     - closed[1]["rms_error_deg"],
                     closed_loop_terminated=closed[0]["terminated"] or closed[1]["terminated"],
                     replay_max_angle_difference_deg=float(diff.max()),
                     replay_s=min(r["time_s"] for r in replay))
  return out


def environment() -> dict:
  """What pip resolved here, and ``pip check``'s verdict."""
  from importlib import metadata
  names = ("fesmj", "mujoco", "gymnasium", "myosuite", "numpy", "numba", "scipy")
  versions = {}
  for name in names:
    try:
      versions[name] = metadata.version(name)
    except metadata.PackageNotFoundError:
      versions[name] = None
  check = subprocess.run([sys.executable, "-m", "pip", "check"], capture_output=True, text=True)
  return dict(versions=versions, pip_check_ok=check.returncode == 0,
              pip_check=(check.stdout + check.stderr).strip().splitlines()[:5])


def run_steps(python: str) -> dict:
  env = dict(os.environ)
  env.pop("PYTHONPATH", None)
  done = subprocess.run([python, "-m", "fesmj", "run", "steps", "--duration-s", "2", "--json"],
                        capture_output=True, text=True, env=env, cwd=str(ROOT.parent),
                        check=False)
  if done.returncode != 0:
    sys.exit(f"{python} -m fesmj run steps failed: {done.stderr}")
  metrics = json.loads(done.stdout)
  import_mujoco = subprocess.run([python, "-c", "import mujoco; print(mujoco.__version__)"],
                                 capture_output=True, text=True, check=True)
  return dict(mujoco=import_mujoco.stdout.strip(),
              metrics={k: v for k, v in metrics.items() if k != "wall_s"})


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--rounds", type=int, default=15)
  parser.add_argument("--reference-python", default=None)
  parser.add_argument("--data", default=str(DATA / "envs.json"))
  args = parser.parse_args(argv)
  started = machine()
  from fesmj.envs.bench import run_env_bench
  results = dict(environment=environment(), accuracy=accuracy(),
                 bench=run_env_bench(rounds=args.rounds))
  if args.reference_python:
    here, there = run_steps(sys.executable), run_steps(args.reference_python)
    results["same_run"] = dict(here=here, reference=there,
                               equal=here["metrics"] == there["metrics"])
  write_data(args.data, results, started=started)
  rows = results["bench"]["rows"]
  print(json.dumps({k: round(v["env_steps_per_s"]) for k, v in rows.items()}))
  assert all(math.isfinite(v["ratio_to_plain"]) for v in rows.values())
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
