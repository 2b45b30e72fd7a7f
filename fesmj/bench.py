"""``fesmj bench``: cost per physics step of each path, measured interleaved in one run.

Variants, each stepping the same knee geometry from rest under a constant stimulation
(alpha = 0.3, u_ch = +U_c on the quadriceps; hamstrings at rest):

- ``reference``: MuJoCo's built-in muscle actuator (``dyntype/gaintype/biastype muscle``,
  activation time constants 10/40 ms) on the same tendons, F0 as fesmj's. Its ``lengthrange``
  is set from a sweep of the joint range: MuJoCo's automatic computation does not converge on
  the pulley geometry.
- ``python``: fesmj's MJCF with the Python muscle callback (:mod:`fesmj.plant.callbacks`).
- ``compiled``: the same with the numba callback (:mod:`fesmj.plant.compiled`).
- ``analytic``: the analytic twin's fixed step in Python, as the Python loop takes it
  (:mod:`fesmj.twin.kernel`, the plant packed once).
- ``closed_loop`` (unless ``scenario=False``): the paper's 12 s step scenario (HOSM, both
  muscles, 1e-4 s) with the compiled loop (:mod:`fesmj.loop.fast`) and this integrator, through
  :func:`fesmj.tracking.run_tracking`; its time per step is the loop's (``SimResult.wall_s``
  over the 120 000 steps).
- ``closed_loop_clinical`` (with ``closed_loop``): the same under ``--profile clinical`` (the
  RehaStim 2 at 30 Hz, the goniometer, EMD: the patient-like loop's stages every step, the
  controller once per pulse), timed between the same references.

With ``controllers=True`` (the default; ``--no-controllers`` skips them) the report's
``controllers`` entry holds, per clinical controller (:data:`CLINICAL_CONTROLLERS`), its
computation per pulse on the clinical gait against the budget the loop simulates
(:func:`_controller_rows`).

With ``env=True`` (``fesmj bench``'s default when Gymnasium is installed) the report's ``env``
entry holds the environments' rows (:mod:`fesmj.envs.bench`): env steps per second of
``fesmj/KneeFES-v0`` and of its vector env on 1 and 2 threads, each env step's time over the
same number of plain physics steps, and MyoSuite's anchor env in the same rounds when MyoSuite
is installed.

MuJoCo variants run ``mj_step(m, d, nstep=N)`` (the loop in C: what is measured is MuJoCo plus
the callback); the twin runs a Python loop of N steps.

Interleaving (:func:`fesmj.timing.interleaved_rounds`): each round, for each integrator in turn,
times the reference, then every variant followed by the reference again (reference, python,
reference, compiled, ..., closed_loop, reference); a variant's ratio in a round is its time over the
mean of the two reference times beside it. The report gives, per variant and integrator, the median
and the minimum of the per-round ratios, their spread (max / min: how noisy the rounds were, after
the interleaving) and every round's ratio, and the spread of the reference's own times (how noisy
the machine was). No timing is asserted in tests.

End to end, the step scenario is timed in the same rounds on both backends, with the compiled
and with the Python loop, two ways: the loop alone (``SimResult.wall_s``) and the whole
``run_tracking`` call (plant compilation, the compiled callback's set-up, the 120 000 reference
samples, the loop and the metrics). The start-up (import, model compilation, loading the cached
compiled code) is measured once, in a fresh process.

May use: :mod:`fesmj.envs.bench`, :mod:`fesmj.errors`, :mod:`fesmj.timing`, :mod:`fesmj.layouts`,
:mod:`fesmj.config`, :mod:`fesmj.plant.callbacks`,
:mod:`fesmj.plant.compiled`, :mod:`fesmj.plant.model`, :mod:`fesmj.scenarios.closed_loop`,
:mod:`fesmj.stimulator`, :mod:`fesmj.tracking`, :mod:`fesmj.twin`, :mod:`fesmj.loop.results`,
mujoco, numpy.
"""

from __future__ import annotations

import platform
import statistics
import subprocess
import sys
import time
from typing import Any, Callable

import mujoco
import numpy as np

from fesmj.plant.model import load_plant, model_path
from fesmj.timing import Measurement, interleaved_rounds

__all__ = ["reference_model", "run_bench", "BENCH_INTEGRATORS"]

BENCH_INTEGRATORS = ("Euler", "implicitfast", "implicit", "RK4")
#: Bounds of ``--steps`` and ``--rounds`` (a measurement of 1e7 RK4 steps takes about a
#: minute here; more is a mistake, and MuJoCo's ``nstep`` is a C int).
MAX_STEPS = 10_000_000
MAX_ROUNDS = 1000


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
  for key in spec.keys:  # one activation state per built-in muscle instead of fesmj's three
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
  from fesmj.plant.callbacks import muscle_callbacks
  from fesmj.plant.compiled import compiled_muscle_callbacks
  from fesmj.stimulator import StimulationParams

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
  # The twin's Python step as the Python loop takes it (fesmj.loop.simulate's stepper: the
  # plant packed once, the kernel's stepper called per step).
  from fesmj.layouts import pack_plant
  from fesmj.twin import kernel
  h = plant.timestep_s
  packed = pack_plant(plant.params)
  if integrator == "RK4":
    def step(x, u):
      return kernel.rk4_step(x, u[0], u[1], u[2], u[3], h, packed)
  else:
    def step(x, u):
      return kernel.semi_implicit_euler_step(x, u[0], u[1], u[2], u[3], h, packed, True)
  from fesmj.loop.results import KneeState
  state = {"x": tuple(KneeState().as_vector())}  # rest, rested (fesmj.layouts.STATE_NAMES)
  inputs = (u_c, 0.3, -15.0, 0.0)

  def run_analytic() -> float:
    x = state["x"]
    start = time.perf_counter()
    for _ in range(n):
      x = step(x, inputs)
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
  code = ("import time; t = time.perf_counter(); import fesmj; from fesmj.plant import compiled; "
          "from fesmj.loop import fast_kernel; p = fesmj.load_plant('paper'); "
          "compiled.compiled_muscle_callbacks(p); print(time.perf_counter() - t)")
  done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
  return float(done.stdout.strip()) if done.returncode == 0 else float("nan")


def _scenario_steps() -> int:
  """Physics steps of the paper's step scenario at the MJCF's step."""
  from fesmj.scenarios.closed_loop import get_scenario
  return round(get_scenario("steps").duration_s / load_plant("paper").timestep_s)


def _scenario_run(*, backend: str = "mujoco", integrator: str | None = None, fast: bool = True,
                  duration_s: float | None = None,
                  profile: str | None = None) -> tuple[float, float, int]:
  """One run of the paper's step scenario (HOSM, 1e-4 s, recorded every 10 steps): (the loop's
  wall time ``SimResult.wall_s``, the whole ``run_tracking`` call's wall time, physics steps).
  The whole call adds the plant's compilation, the compiled callback's set-up, the reference
  samples and the metrics to the loop."""
  from fesmj.tracking import run_tracking
  start = time.perf_counter()
  run = run_tracking("steps", backend=backend, integrator=integrator, fast=fast,
                     duration_s=duration_s, record_every=10, profile=profile)
  whole_s = time.perf_counter() - start
  return run.sim.wall_s, whole_s, round(run.scenario.duration_s / run.sim.timestep_s)


class _ScenarioTimer:
  """A measurement (for :func:`fesmj.timing.interleaved_rounds`) of one step-scenario
  configuration: each call runs it once and returns the loop's microseconds per physics step,
  and keeps the loop's and the whole call's wall times of every run in ``loop_s`` and
  ``whole_run_s``."""

  def __init__(self, **options):
    self.options = options
    self.loop_s: list[float] = []
    self.whole_run_s: list[float] = []

  def warm_up(self) -> None:
    _scenario_run(**self.options, duration_s=0.1)  # loads the compiled loop; not recorded

  def __call__(self) -> float:
    loop_s, whole_s, steps = _scenario_run(**self.options)
    self.loop_s.append(loop_s)
    self.whole_run_s.append(whole_s)
    return loop_s / steps * 1e6


VARIANTS = ("python", "compiled", "analytic")
#: Env rounds per bench round (:func:`_env_rows`).
ENV_ROUNDS_PER_ROUND = 3


def _env_rows(rounds: int) -> dict[str, Any]:
  """The environments' rows (module docstring), or why there are none."""
  try:
    import gymnasium  # noqa: F401
  except ImportError:
    return dict(missing="Gymnasium is not installed: pip install 'fesmj[rl]'")
  from fesmj.envs.bench import run_env_bench
  # One env round takes about a tenth of a second: three per bench round make their medians
  # steadier on a noisy machine at little cost.
  return run_env_bench(rounds=ENV_ROUNDS_PER_ROUND * rounds)


#: The clinical controllers whose computation per pulse ``fesmj bench`` reports (their
#: ``controllers`` rows): the model-based laws made for the pulse-rate loop.
CLINICAL_CONTROLLERS = ("implicit_smc", "ilc", "nmpc")


def _controller_rows(duration_s: float | None = None) -> dict[str, Any]:
  """Per clinical controller, its computation per pulse on the clinical gait (``fesmj run gait
  --profile clinical --controller NAME``, the analytic twin; ``duration_s`` None: the
  scenario's whole length): the median, 99th percentile and maximum wall time of a pulse's
  computation (from the measurement to the command) against the budget the loop simulates,
  how many pulses exceeded it, and the whole call's (a preparation for the next included)
  (:func:`fesmj.loop.closed_loop.computation_metrics`). One run each: the times are a
  distribution over its pulses, measured beside the simulation, which they never change."""
  from fesmj.tracking import run_tracking
  rows = {}
  for name in CLINICAL_CONTROLLERS:
    m = run_tracking("gait", controller=name, profile="clinical", backend="analytic",
                     duration_s=duration_s).metrics
    rows[name] = {k: m[k] for k in ("computation_budget_s", "computation_median_s",
                                    "computation_p99_s", "computation_max_s",
                                    "computation_samples", "over_budget_samples",
                                    "computation_whole_p99_s", "computation_whole_max_s")}
  from fesmj.config import RunConfig
  period = 1.0 / RunConfig.parse(profile="clinical").stimulation.frequency_hz
  for row in rows.values():
    row["pulse_period_s"] = period
  return dict(scenario="gait", profile="clinical", backend="analytic", rows=rows)


def run_bench(steps: int = 20000, rounds: int = 5, scenario: bool = True,
              env: bool = True, controllers: bool = True) -> dict[str, Any]:
  """Measures every variant for every integrator, interleaved (module docstring); returns the
  report (the README lists its keys). ``controllers``: also the clinical controllers'
  computation per pulse (:func:`_controller_rows`, the report's ``controllers``)."""
  from fesmj.errors import InputError
  if not 1 <= steps <= MAX_STEPS:
    raise InputError("--steps", steps, f"a whole number of physics steps, 1 to {MAX_STEPS:,}")
  if not 1 <= rounds <= MAX_ROUNDS:
    raise InputError("--rounds", rounds, f"a whole number of rounds, 1 to {MAX_ROUNDS:,}")
  groups: dict[str, tuple[Measurement | None, dict[str, Measurement]]] = {}
  closed_loops: dict[str, _ScenarioTimer] = {}
  for integrator in BENCH_INTEGRATORS:
    timed = _variants(integrator, steps)

    def per_step(fn: Callable[[], float]) -> Measurement:
      return lambda: fn() / steps * 1e6
    measures = {name: per_step(timed[name]) for name in VARIANTS}
    groups[integrator] = (per_step(timed["reference"]), measures)
    if scenario:
      # The closed loop runs the whole 12 s scenario: its reference steps as many physics
      # steps right before and after it, so that both cover the same stretch of time.
      closed_loops[integrator] = _ScenarioTimer(integrator=integrator)
      n_closed = _scenario_steps()
      reference = _variants(integrator, n_closed)["reference"]
      clinical = _ScenarioTimer(integrator=integrator, profile="clinical")
      groups[f"closed_loop:{integrator}"] = (lambda r=reference, n=n_closed: r() / n * 1e6,
                                             {"closed_loop": closed_loops[integrator],
                                              "closed_loop_clinical": clinical})
  extra: dict[str, _ScenarioTimer] = {}
  if scenario:  # the rest of the end-to-end set; the compiled MuJoCo one is the RK4 closed loop
    extra = {"analytic": _ScenarioTimer(backend="analytic"),
             "mujoco_python_loop": _ScenarioTimer(fast=False),
             "analytic_python_loop": _ScenarioTimer(backend="analytic", fast=False)}
    groups["steps_scenario"] = (None, dict(extra))
  # Warm up: first calls, caches, compilation.
  for reference, measures in groups.values():
    for fn in ([reference] if reference is not None else []) + list(measures.values()):
      if isinstance(fn, _ScenarioTimer):
        fn.warm_up()
      else:
        fn()
  measured = interleaved_rounds(groups, rounds)
  names = VARIANTS + (("closed_loop", "closed_loop_clinical") if scenario else ())

  def group(i, name):
    return measured[f"closed_loop:{i}" if name.startswith("closed_loop") else i]

  def over_integrators(statistic, name):
    return {i: statistic(group(i, name)["ratios"][name]) for i in BENCH_INTEGRATORS}

  report: dict[str, Any] = {
      "rounds": rounds, "steps_per_measurement": steps,
      "method": "each round times, per integrator: reference, python, reference, compiled, "
                "reference, analytic, reference" + ("; then reference, closed_loop, reference, "
                "closed_loop_clinical, reference, the reference stepping as many steps as the "
                "closed loop's scenario"
                if scenario else "")
                + "; a ratio is a variant's time over the mean of the reference times just "
                "before and after it, in the same round; the us per step are medians over "
                "rounds",
      "reference_us_per_step": {i: statistics.median(measured[i]["reference"])
                                for i in BENCH_INTEGRATORS},
  }
  for name in names:
    report[f"{name}_us_per_step"] = {i: statistics.median(group(i, name)["times"][name])
                                     for i in BENCH_INTEGRATORS}
  report["ratio_to_reference"] = {n: over_integrators(statistics.median, n) for n in names}
  report["ratio_to_reference_min"] = {n: over_integrators(min, n) for n in names}
  report["ratio_spread"] = {n: over_integrators(lambda r: max(r) / min(r), n) for n in names}
  report["ratio_per_round"] = {n: over_integrators(list, n) for n in names}
  report["reference_spread"] = {i: max(measured[i]["reference"]) / min(measured[i]["reference"])
                                for i in BENCH_INTEGRATORS}
  report["machine"] = dict(python=platform.python_version(), mujoco=mujoco.__version__,
                           processor=platform.processor() or platform.machine())
  if scenario:
    runs = {"mujoco": closed_loops["RK4"], **extra}
    report["steps_scenario"] = {
        key: {"loop_s": statistics.median(t.loop_s),
              "whole_run_s": statistics.median(t.whole_run_s),
              "loop_s_per_round": list(t.loop_s), "whole_run_s_per_round": list(t.whole_run_s)}
        for key, t in runs.items()}
    report["closed_loop_whole_run_s"] = {i: statistics.median(closed_loops[i].whole_run_s)
                                         for i in BENCH_INTEGRATORS}
    report["startup_s"] = _startup_s()
  if env:
    report["env"] = _env_rows(rounds)
  if controllers:
    report["controllers"] = _controller_rows()
  return report
