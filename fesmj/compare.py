"""MuJoCo model versus analytic twin on an open-loop scenario.

Three runs under the same zero-order-held inputs: the MJCF with injected muscles (MuJoCo's own
integrator), the analytic twin with the same fixed-step RK4, and the analytic twin with an
adaptive ``solve_ivp`` (DOP853) as a reference for both.

Metrics (:class:`Comparison`): angle differences in degrees over every recorded step; force
differences relative to the muscle's peak |F_c| in the run (1 N floor, so a muscle that stays
off is compared in newtons), the largest of the two muscles.

May use: :mod:`fesmj.config`, :mod:`fesmj.loop.simulate`, :mod:`fesmj.outputs.files`,
:mod:`fesmj.outputs.folder`, :mod:`fesmj.plant.model`, :mod:`fesmj.plant.params`,
:mod:`fesmj.scenarios.open_loop`, :mod:`fesmj.stimulator`, matplotlib, numpy.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from fesmj.outputs.files import csv_bytes, plain, versions
from fesmj.plant.model import check_rest_in_joint_range
from fesmj.config import RunConfig, SolverOptions
from fesmj.errors import InputError
from fesmj.plant.params import PlantParams
from fesmj.stimulator import StimulationParams
from fesmj.scenarios.open_loop import DEFAULT_SCENARIO, OpenLoopScenario, get_scenario
from fesmj.loop.simulate import (Adaptive, Backend, KneeState, SimResult, steps_for, open_loop,
                                 period_to_steps, simulate)

__all__ = ["Comparison", "compare", "compare_config", "angle_and_force_differences",
           "write_outputs"]


@dataclasses.dataclass(frozen=True)
class Comparison:
  """Result of :func:`compare`: metrics plus the three runs."""

  scenario: str
  preset: str
  duration_s: float
  timestep_s: float
  integrator: str
  max_angle_diff_deg: float
  rms_angle_diff_deg: float
  max_force_rel_diff: float
  adaptive_max_angle_diff_deg: float
  adaptive_max_force_rel_diff: float
  mujoco: SimResult
  analytic: SimResult
  adaptive: SimResult | None
  config: dict = dataclasses.field(default_factory=dict)

  def metrics(self) -> dict[str, Any]:
    """The metrics as a JSON-ready dict (the ``--json`` object)."""
    return dict(
        scenario=self.scenario, preset=self.preset, duration_s=self.duration_s,
        timestep_s=self.timestep_s, integrator=self.integrator,
        max_angle_diff_deg=self.max_angle_diff_deg, rms_angle_diff_deg=self.rms_angle_diff_deg,
        max_force_rel_diff=self.max_force_rel_diff,
        adaptive_max_angle_diff_deg=_finite_or_none(self.adaptive_max_angle_diff_deg),
        adaptive_max_force_rel_diff=_finite_or_none(self.adaptive_max_force_rel_diff),
        angle_range_deg=[float(self.mujoco.angle_deg.min()), float(self.mujoco.angle_deg.max())],
        peak_force_n=[float(v) for v in self.mujoco.force_n.max(axis=0)],
        mujoco_warnings=self.mujoco.mujoco_warnings,
        wall_s=dict(mujoco=self.mujoco.wall_s, analytic=self.analytic.wall_s,
                    adaptive=self.adaptive.wall_s if self.adaptive else None))


def _finite_or_none(value: float) -> float | None:
  return value if np.isfinite(value) else None


def angle_and_force_differences(a: SimResult, b: SimResult) -> tuple[float, float, float]:
  """(max |d angle| deg, RMS d angle deg, max relative d F_c) between two aligned runs."""
  if a.time_s.shape != b.time_s.shape or not np.allclose(a.time_s, b.time_s, rtol=0, atol=1e-12):
    raise ValueError("runs are not recorded at the same times")
  d_angle = np.degrees(a.angle_rad - b.angle_rad)
  scale = np.maximum(np.abs(b.force_n).max(axis=0), 1.0)
  rel_force = np.abs(a.force_n - b.force_n) / scale
  return (float(np.abs(d_angle).max()), float(np.sqrt(np.mean(d_angle ** 2))),
          float(rel_force.max()))


def compare(scenario: str = DEFAULT_SCENARIO, *, preset: str | None = None,
            overrides: Mapping[str, Any] | None = None, duration_s: float | None = None,
            timestep_s: float | None = None, integrator: str | None = None,
            adaptive: bool = True, record_every: int = 1,
            profile: str | None = None) -> Comparison:
  """Runs MuJoCo, the fixed-step twin and (optionally) the adaptive twin on a scenario.

  Args:
    scenario: a name of :data:`fesmj.scenarios.open_loop.SCENARIOS`.
    preset: body preset (``paper``, ``winter``).
    overrides: dotted overrides; ``stim.*`` go to the stimulation, ``scenario.*`` to the
      scenario, the rest to the plant.
    duration_s: simulated time (s); default the scenario's.
    timestep_s: physics step (s); default the MJCF's 1e-4 s.
    integrator: MuJoCo integrator (``RK4`` default, ``Euler``, ``implicitfast``, ``implicit``);
      the twin takes the same fixed step.
    adaptive: also run the adaptive solve_ivp reference.
    record_every: keep every n-th step in the runs (metrics use the kept steps).
    profile: a loop profile (:mod:`fesmj.profiles`) whose settings come before ``overrides``
      (open loop: its device and delays apply, its sensor has nothing to measure for).
  """
  config = RunConfig.parse(overrides, preset=preset, scenario=scenario, duration_s=duration_s,
                           solver=SolverOptions(timestep_s=timestep_s, integrator=integrator,
                                                record_every=record_every),
                           profile=profile)
  return compare_config(config, adaptive=adaptive)


def compare_config(config: RunConfig, *, adaptive: bool = True) -> Comparison:
  """:func:`compare` of a typed run configuration (:class:`fesmj.config.RunConfig`)."""
  if config.controller.overrides:
    key, value = config.controller.overrides[0]
    raise InputError(f"ctrl.{key}", value, "no ctrl.* key: fesmj compare runs open loop, with "
                     "no controller (fesmj run takes ctrl.*)")
  if config.model is not None or config.model_stimulation is not None:
    key, value = config.model_setting()
    raise InputError(key, value, "no model.* setting: fesmj compare runs open loop, with no "
                     "controller or model of it (fesmj run takes model.*)")
  if not config.sensor.ideal:
    raise InputError("sensor.kind", config.sensor.kind.value, "ideal: fesmj compare runs open "
                     "loop, nothing reads a sensor (fesmj run takes sensor.*)")
  stim, preset = config.stimulation, config.preset
  duration_s, record_every = config.scenario.duration_s, config.solver.record_every
  timestep_s = config.solver.timestep_s
  scen_over = dict(config.scenario.overrides)
  scen = get_scenario(config.scenario.name or DEFAULT_SCENARIO).with_overrides(
      scen_over).resolved(stim)
  plant = config.load_plant()
  if scen.initial_angle_deg is None:
    check_rest_in_joint_range(plant.params, math.degrees(KneeState().angle_rad))
    initial = KneeState()
  else:
    j = plant.params.joint
    initial = KneeState(angle_rad=math.radians(
        scen.check_initial_angle((j.range_min_deg, j.range_max_deg))))
  duration = scen.duration_s if duration_s is None else duration_s
  # Bound the run's length before anything is sized from it, naming the input that set it.
  steps_for(duration, plant.timestep_s, blame=(
      ("duration_s", duration_s) if duration_s is not None else
      ("scenario.duration_s", scen_over["duration_s"]) if "duration_s" in scen_over else
      ("timestep_s", timestep_s) if timestep_s is not None else ("duration_s", duration)))
  source = open_loop(scen.command)
  kwargs = dict(duration_s=duration, record_every=record_every, initial=initial,
                control_period_steps=period_to_steps(scen.control_period_s, plant.timestep_s,
                                                     "scenario.control_period_s"))
  mj = simulate(plant, stim, source, backend=Backend.MUJOCO, **kwargs)
  an = simulate(plant, stim, source, backend=Backend.ANALYTIC, **kwargs)
  max_a, rms_a, max_f = angle_and_force_differences(mj, an)
  ad = None
  ad_a = ad_f = float("nan")
  if adaptive:
    ad = simulate(plant, stim, source, backend=Backend.ANALYTIC, solver=Adaptive(), **kwargs)
    ad_a, _, ad_f = angle_and_force_differences(an, ad)
  return Comparison(scenario=scen.name, preset=preset, duration_s=float(mj.time_s[-1]),
                    timestep_s=plant.timestep_s, integrator=plant.integrator,
                    max_angle_diff_deg=max_a, rms_angle_diff_deg=rms_a, max_force_rel_diff=max_f,
                    adaptive_max_angle_diff_deg=ad_a, adaptive_max_force_rel_diff=ad_f,
                    mujoco=mj, analytic=an, adaptive=ad,
                    config=dict(run_config(scen, preset, dict(config.overrides), plant.params,
                                           stim, duration, plant.timestep_s, plant.integrator,
                                           adaptive, config.profile), run=config.to_json()))


def run_config(scenario: OpenLoopScenario, preset: str, overrides: dict, params: PlantParams,
               stim: StimulationParams, duration_s: float, timestep_s: float, integrator: str,
               adaptive: bool, profile: str | None = None) -> dict[str, Any]:
  """Everything needed to rerun a comparison, with the versions that produced it."""
  return dict(
      command=["fesmj", "compare", scenario.name, "--preset", preset, "--duration-s",
               repr(duration_s), "--timestep-s", repr(timestep_s), "--integrator", integrator]
      + [a for k, v in overrides.items() for a in ("--set", f"{k}={v}")]
      + ([] if adaptive else ["--no-adaptive"]) + ([] if profile is None else
                                                      ["--profile", profile]),
      preset=preset, overrides={k: str(v) for k, v in overrides.items()},
      duration_s=duration_s, timestep_s=timestep_s, integrator=integrator,
      scenario=plain(scenario), plant=plain(params), stimulation=plain(stim),
      versions=versions())


def write_outputs(result: Comparison, out_dir: str | os.PathLike, *, csv_every_s: float = 1e-3,
                  plot: bool = True) -> list[Path]:
  """Writes ``comparison.csv``, ``metrics.json``, ``config.json`` and ``comparison.png``.

  ``config.json`` holds everything needed to rerun (the command, parameters, versions).

  The CSV keeps one row per ``csv_every_s`` (default 1 ms). Columns: ``time_s``,
  ``angle_mujoco_deg``, ``angle_analytic_deg``, ``angle_adaptive_deg``, ``force_q_mujoco_n``,
  ``force_q_analytic_n``, ``force_h_mujoco_n``, ``force_h_analytic_n``, ``current_q_ma``,
  ``current_h_ma``, ``alpha_q``, ``alpha_h``, ``fitness_mujoco_q``, ``fitness_mujoco_h``,
  ``fitness_analytic_q``, ``fitness_analytic_h`` (the muscles' fatigue state, 1 rested).

  The folder is claimed, cleared of an earlier result and written as :mod:`fesmj.outputs.folder`
  says; ``metrics.json`` is written last.
  """
  from fesmj.outputs.folder import write_result

  mj, an, ad = result.mujoco, result.analytic, result.adaptive
  stride = max(1, int(round(csv_every_s / (mj.time_s[1] - mj.time_s[0]))))
  rows = slice(None, None, stride)
  columns = {
      "time_s": mj.time_s[rows], "angle_mujoco_deg": mj.angle_deg[rows],
      "angle_analytic_deg": an.angle_deg[rows],
      "angle_adaptive_deg": ad.angle_deg[rows] if ad else np.full_like(mj.time_s[rows], np.nan),
      "force_q_mujoco_n": mj.force_n[rows, 0], "force_q_analytic_n": an.force_n[rows, 0],
      "force_h_mujoco_n": mj.force_n[rows, 1], "force_h_analytic_n": an.force_n[rows, 1],
      "current_q_ma": mj.current_ma[rows, 0], "current_h_ma": mj.current_ma[rows, 1],
      "alpha_q": mj.alpha[rows, 0], "alpha_h": mj.alpha[rows, 1],
      "fitness_mujoco_q": mj.fitness[rows, 0], "fitness_mujoco_h": mj.fitness[rows, 1],
      "fitness_analytic_q": an.fitness[rows, 0], "fitness_analytic_h": an.fitness[rows, 1],
  }

  def write_csv(f):
    f.write(csv_bytes(columns, lineterminator="\r\n"))

  files = [("comparison.csv", write_csv),
           ("config.json", lambda f: f.write(json.dumps(result.config, indent=2).encode()))]
  if plot:
    files.append(("comparison.png", lambda f: _plot(result, f)))
  files.append(("metrics.json", lambda f: f.write(json.dumps(result.metrics(), indent=2).encode())))
  return write_result(out_dir, files)


def _plot(result: Comparison, f) -> None:
  from matplotlib.figure import Figure

  mj, an = result.mujoco, result.analytic
  fig = Figure(figsize=(8, 8), layout="constrained")
  ax = fig.subplots(4, 1, sharex=True)
  ax[0].plot(mj.time_s, mj.angle_deg, lw=2.5, color="0.7", label="MuJoCo")
  ax[0].plot(an.time_s, an.angle_deg, lw=1, ls="--", color="C0", label="analytic (RK4)")
  ax[0].set_ylabel("knee flexion (deg)")
  ax[0].legend(loc="best")
  ax[1].plot(mj.time_s, mj.angle_deg - an.angle_deg, lw=0.6, color="C3")
  ax[1].set_ylabel("MuJoCo − analytic (deg)")
  for j, (name, c) in enumerate((("quadriceps", "C1"), ("hamstrings", "C2"))):
    ax[2].plot(mj.time_s, mj.force_n[:, j], lw=2.5, color=c, alpha=0.4, label=f"{name} MuJoCo")
    ax[2].plot(an.time_s, an.force_n[:, j], lw=1, ls="--", color=c, label=f"{name} analytic")
    ax[3].plot(mj.time_s, mj.current_ma[:, j], color=c, label=name)
  ax[2].set_ylabel("F_c (N)")
  ax[2].legend(loc="best", fontsize=8)
  ax[3].set_ylabel("current (mA)")
  ax[3].set_xlabel("time (s)")
  ax[3].legend(loc="best", fontsize=8)
  fig.suptitle(f"{result.scenario}, preset {result.preset}: max |Δθ| = "
               f"{result.max_angle_diff_deg:.2e} deg, max rel ΔF = {result.max_force_rel_diff:.2e}")
  fig.savefig(f, format="png", dpi=110)
