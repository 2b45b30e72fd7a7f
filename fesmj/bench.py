"""``fesmj bench``: cost per physics step of each path, measured interleaved in one run.

Variants, each stepping the same knee geometry from rest under a constant stimulation
(alpha = 0.3, u_ch = +U_c on the quadriceps; hamstrings at rest):

- ``reference``: MuJoCo's built-in muscle actuator (``dyntype/gaintype/biastype muscle``,
  activation time constants 10/40 ms) on the same tendons, F0 as fesmj's. Its ``lengthrange``
  is set from a sweep of the joint range: MuJoCo's automatic computation does not converge on
  the pulley geometry.
- ``python``: fesmj's MJCF with the Python muscle callback (:mod:`fesmj.callbacks`).
- ``compiled``: the same with the numba callback (:mod:`fesmj.compiled`).
- ``analytic``: the analytic twin's fixed step in Python (:mod:`fesmj.analytic`).

MuJoCo variants run ``mj_step(m, d, nstep=N)`` (the loop in C: what is measured is MuJoCo plus
the callback); the twin runs a Python loop of N steps. Each round measures every variant once,
in turn, and the ratios to the reference are taken within a round; the report gives the median
over rounds (this machine is noisy; no timing is asserted in tests). The end-to-end wall time of
the paper's 12 s step scenario (HOSM, 1e-4 s) is measured with :func:`fesmj.tracking.run_tracking`
on both backends, with the compiled loop (:mod:`fesmj.fastloop`) and with the Python loop, and
the start-up (import, model compilation, loading the cached compiled code) in a fresh process.
"""

from __future__ import annotations

import math
import platform
import statistics
import subprocess
import sys
import time
from typing import Any

import mujoco
import numpy as np

from fesmj import analytic
from fesmj.model import load_plant, model_path

__all__ = ["reference_model", "run_bench", "BENCH_INTEGRATORS"]

BENCH_INTEGRATORS = ("Euler", "implicitfast", "RK4")


def reference_model(integrator: str = "RK4") -> mujoco.MjModel:
  """The knee with MuJoCo's built-in muscles on the same tendons (module docstring)."""
  spec = mujoco.MjSpec.from_file(str(model_path()))
  plant = load_plant("paper", integrator=integrator)
  m_plant = plant.model
  # Tendon length range over the joint range, by kinematics on the plant.
  d = mujoco.MjData(m_plant)
  lo, hi = plant.params.range_rad
  lengths = []
  for q in np.linspace(lo, hi, 151):
    d.qpos[plant.qpos_adr] = q
    mujoco.mj_kinematics(m_plant, d)
    mujoco.mj_comPos(m_plant, d)
    mujoco.mj_tendon(m_plant, d)
    lengths.append(d.ten_length.copy())
  lengths = np.array(lengths)
  for k, actuator in enumerate(spec.actuators):
    tendon = m_plant.actuator_trnid[k, 0]
    force = float(m_plant.actuator_dynprm[k, 0])
    # MuJoCo's default <muscle> parameters (MJCF reference, actuator/muscle): activation and
    # deactivation time constants 10/40 ms, operating range 0.75-1.05 L0, lmin 0.5, lmax 1.6,
    # vmax 1.5 L0/s, fpmax 1.3, fvmax 1.2; force = fesmj's F0 so the two muscles are as strong.
    actuator.set_to_muscle(timeconst=[0.01, 0.04], tausmooth=0.0, range=[0.75, 1.05],
                           force=force, scale=200.0, lmin=0.5, lmax=1.6, vmax=1.5, fpmax=1.3,
                           fvmax=1.2)
    actuator.lengthrange = [float(lengths[:, tendon].min()), float(lengths[:, tendon].max())]
    actuator.forcerange = [0.0, 0.0]
    actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
    actuator.dyntype = mujoco.mjtDyn.mjDYN_MUSCLE
    actuator.actdim = 1
  for key in spec.keys:  # one activation state per built-in muscle instead of fesmj's two
    key.act = [0.0] * len(spec.actuators)
  spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
  return spec.compile()


def _stepper(model: mujoco.MjModel, data: mujoco.MjData, n: int):
  def run() -> float:
    start = time.perf_counter()
    mujoco.mj_step(model, data, nstep=n)
    return time.perf_counter() - start
  return run


def _variants(integrator: str, n: int) -> dict[str, Any]:
  """name -> timing function (seconds for n steps) for one integrator."""
  from fesmj.callbacks import muscle_callbacks
  from fesmj.compiled import compiled_muscle_callbacks
  from fesmj.params import StimulationParams

  u_c = StimulationParams().contraction_rate_per_s
  plant = load_plant("paper", integrator=integrator)
  ref = reference_model(integrator)
  ref_data = mujoco.MjData(ref)
  ref_data.ctrl[:] = [0.3, 0.0]
  data = {}
  for name in ("python", "compiled"):
    d = mujoco.MjData(plant.model)
    mujoco.mj_resetDataKeyframe(plant.model, d, plant.model.key("rest").id)
    iq, ih = plant.actuator_ids
    d.ctrl[iq], d.userdata[iq] = 0.3, u_c
    d.ctrl[ih], d.userdata[ih] = 0.0, -15.0
    data[name] = d
  contexts = {"python": muscle_callbacks(plant), "compiled": compiled_muscle_callbacks(plant)}
  h = plant.timestep_s
  params = plant.params
  if integrator == "RK4":
    step = analytic.rk4_step
  else:
    def step(x, u, h, p):
      return analytic.semi_implicit_euler_step(x, u, h, p, implicit_damping=True)
  state = {"x": [0.0, 0.0, 0.0, 0.0, math.pi / 2, 0.0]}
  inputs = (u_c, 0.3, -15.0, 0.0)

  def run_analytic() -> float:
    x = state["x"]
    start = time.perf_counter()
    for _ in range(n):
      x = step(x, inputs, h, params)
    state["x"] = x
    return time.perf_counter() - start

  def with_callbacks(name):
    run = _stepper(plant.model, data[name], n)

    def timed() -> float:
      with contexts[name]:  # installed only around the measurement
        return run()
    return timed

  return {"reference": _stepper(ref, ref_data, n), "python": with_callbacks("python"),
          "compiled": with_callbacks("compiled"), "analytic": run_analytic}


def _startup_s() -> float:
  code = ("import time; t = time.perf_counter(); import fesmj; from fesmj import compiled; "
          "from fesmj import fastloop_kernel; p = fesmj.load_plant('paper'); "
          "compiled.compiled_muscle_callbacks(p); print(time.perf_counter() - t)")
  done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
  return float(done.stdout.strip()) if done.returncode == 0 else float("nan")


def run_bench(steps: int = 20000, rounds: int = 5, scenario: bool = True) -> dict[str, Any]:
  """Measures every variant for every integrator (module docstring); returns the report."""
  if steps < 1 or rounds < 1:
    from fesmj.errors import InputError
    raise InputError("--steps" if steps < 1 else "--rounds", steps if steps < 1 else rounds,
                     "an integer >= 1")
  names = ("reference", "python", "compiled", "analytic")
  per_step = {name: {} for name in names}
  ratios = {name: {} for name in names if name != "reference"}
  for integrator in BENCH_INTEGRATORS:
    variants = _variants(integrator, steps)
    for fn in variants.values():  # warm up: first calls, caches, compilation
      fn()
    samples = {name: [] for name in names}
    round_ratios = {name: [] for name in ratios}
    for _ in range(rounds):
      times = {name: variants[name]() / steps * 1e6 for name in names}
      for name in names:
        samples[name].append(times[name])
      for name in ratios:
        round_ratios[name].append(times[name] / times["reference"])
    for name in names:
      per_step[name][integrator] = statistics.median(samples[name])
    for name in ratios:
      ratios[name][integrator] = statistics.median(round_ratios[name])
  report: dict[str, Any] = {
      "reference_us_per_step": per_step["reference"],
      "python_us_per_step": per_step["python"],
      "compiled_us_per_step": per_step["compiled"],
      "analytic_us_per_step": per_step["analytic"],
      "ratio_to_reference": ratios,
      "steps_per_measurement": steps, "rounds": rounds,
      "machine": dict(python=platform.python_version(), mujoco=mujoco.__version__,
                      processor=platform.processor() or platform.machine()),
  }
  if scenario:
    from fesmj.tracking import run_tracking
    for backend in ("mujoco", "analytic"):  # warm up: load the compiled loops
      run_tracking("steps", backend=backend, duration_s=0.1)
    samples: dict[str, list[float]] = {}
    for _ in range(max(1, min(rounds, 3))):
      for backend in ("mujoco", "analytic"):
        for fast in (True, False):
          key = backend if fast else f"{backend}_python_loop"
          wall = run_tracking("steps", backend=backend, fast=fast,
                              record_every=10).metrics["wall_s"]
          samples.setdefault(key, []).append(wall)
    walls = {k: statistics.median(v) for k, v in samples.items()}
    report["steps_scenario_wall_s"] = walls
    report["steps_scenario_us_per_step"] = {k: v / 120000 * 1e6 for k, v in walls.items()}
    # Closed loop (HOSM + both muscles, compiled) per step with each integrator, against the
    # reference's open-loop step with the same integrator.
    closed = {}
    for integrator in BENCH_INTEGRATORS:
      closed[integrator] = statistics.median(
          run_tracking("steps", integrator=integrator, record_every=10).metrics["wall_s"]
          for _ in range(max(1, min(rounds, 3)))) / 120000 * 1e6
    report["closed_loop_us_per_step"] = closed
    report["closed_loop_ratio_to_reference"] = {
        i: closed[i] / per_step["reference"][i] for i in BENCH_INTEGRATORS}
    report["startup_s"] = _startup_s()
  return report
