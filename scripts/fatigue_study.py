"""What docs/fatigue.md says: each controller on a long task under fatigue (physio preset).

    python scripts/fatigue_study.py [--quick] [--data FILE] [--figure FILE]

On the MuJoCo knee with ``--preset physio`` (Riener's fitness on both muscles, the passive knee
moment, EMD, pulse-train input; 1e-4 s RK4, the MJCF's step), with fesmj.tracking.run_tracking:

- the task: the ``steps`` scenario's cycle on the physio knee (its rest, about 72 deg; 40 deg
  above it for 1-4 s, 40 deg below for 6-9 s: the paper's 90/130/50 deg on the paper's knee,
  :mod:`fesmj.scenarios.closed_loop`; the paper's own 130 deg is beyond the physio hamstrings,
  ``fesmj list --reach --preset physio``) repeated
  :data:`CYCLES` times, given as a CSV reference (``reference_csv``): the ``steps`` scenario does
  not repeat, and a cubic-spline reference cannot jump, so each step is a quintic blend over
  :data:`TRANSITION_S` [choice: a tenth of the HOSM's settling bar, short beside the 3 s holds];
- each configuration of :data:`CONFIGS` (every controller at its defaults; HOSM also at
  xi = 0, the paper's On-Off, and at a higher xi) twice: fatigue on (the preset) and fatigue off
  (``*.fatigue.model=none``, everything else the same), so that what fatigue costs is told apart
  from what the controller misses on a rested knee;
- per cycle (the window, one cycle long so that every window holds the same task): the RMS
  tracking error, the charge delivered to each muscle (the integral of I PW f, as
  fesmj.metrics), each muscle's fitness at the cycle's end;
- the time the task is held: the start of the first cycle that is not held (the whole run if
  every cycle is). A cycle is held when its RMS error is below the no-stimulation RMS (the
  reference's RMS about the rest: what a knee left at rest misses it by; a controller above
  it does no better than none) and exceeds the rested run's RMS on the same cycle by at most
  :data:`BAR_EXTRA_DEG` (what fatigue may cost). A fixed bar such as 5 deg RMS cannot be used:
  on the physio knee every controller misses the paper's steps by more than that rested
  (docs/fatigue.md).

Writes FILE (default docs/data/fatigue_study.json) and the figure (default
docs/figures/fatigue_study.png); ``python scripts/docs_pages.py --write`` renders the page from
the JSON. About 10-15 minutes on two shared cores; ``--quick`` (two cycles, HOSM at its default
and On-Off only, for the test) under a minute.
"""

from __future__ import annotations

import argparse
import functools
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
sys.path.insert(0, str(Path(__file__).resolve().parent))  # _docs_data
from _docs_data import DATA, ROOT, machine, write_data

CYCLE_S = 12.0                  # the paper's scenario length: one cycle
CYCLES = 12                     # 144 s [choice]: the "about 3 minutes", within budget
QUICK_CYCLES = 2
TRANSITION_S = 0.15             # quintic step blend [choice, see the module docstring]
SAMPLE_S = 0.01                 # CSV sample spacing [choice]: 15 samples per blend
BAR_EXTRA_DEG = 5.0             # what fatigue may add to a cycle's RMS error [choice]
RECORD_EVERY = 10               # 1 ms rows, as the CSV outputs
HIGH_XI = 0.4                   # the higher co-contraction [choice]: twice the default

#: (label, controller, ctrl.* overrides) studied; QUICK_CONFIGS for --quick.
CONFIGS = (
    ("hosm", "hosm", {}),
    ("hosm_onoff", "hosm", {"ctrl.xi_q": 0.0, "ctrl.xi_h": 0.0}),
    ("hosm_xi_high", "hosm", {"ctrl.xi_q": HIGH_XI, "ctrl.xi_h": HIGH_XI}),
    ("super_twisting", "super_twisting", {}),
    ("smc", "smc", {}),
    ("pid", "pid", {}),
)
QUICK_CONFIGS = CONFIGS[:2]
NO_FATIGUE = {"quadriceps.fatigue.model": "none", "hamstrings.fatigue.model": "none"}
MUSCLES = ("quadriceps", "hamstrings")


def _blend(x: np.ndarray) -> np.ndarray:
  """Quintic 10x^3 - 15x^4 + 6x^5 on [0, 1] (zero slope and curvature at both ends)."""
  x = np.clip(x, 0.0, 1.0)
  return x ** 3 * (10.0 - 15.0 * x + 6.0 * x * x)


@functools.cache
def cycle() -> tuple[float, tuple[tuple[float, float, float], ...]]:
  """(base deg, holds (t_start s, t_end s, angle deg)) of the ``steps`` scenario on the physio
  knee, as fesmj run builds it: its steps about the knee's rest (fesmj.reach.rest_angle_deg)."""
  from fesmj.config import RunConfig
  from fesmj.reach import rest_angle_deg
  from fesmj.scenarios.closed_loop import get_scenario
  rest = rest_angle_deg(RunConfig.parse(None, preset="physio").plant)
  steps = get_scenario("steps", rest_deg=rest).reference
  return steps.base_deg, steps.holds


def reference_deg(time_s: np.ndarray) -> np.ndarray:
  """The repeated steps cycle (deg) at ``time_s`` (s): each hold's jump blended over
  TRANSITION_S from its start and end."""
  base, holds = cycle()
  phase = np.asarray(time_s, dtype=float) % CYCLE_S
  angle = np.full_like(phase, base)
  for t0, t1, hold in holds:
    angle += (hold - base) * (_blend((phase - t0) / TRANSITION_S)
                              - _blend((phase - t1) / TRANSITION_S))
  return angle


def write_reference(path: Path, cycles: int) -> Path:
  t = np.round(np.arange(0.0, cycles * CYCLE_S + SAMPLE_S / 2, SAMPLE_S), 6)
  rows = "".join(f"{x:.3f},{a:.9g}\n" for x, a in zip(t, reference_deg(t)))
  path.write_text("time_s,angle_deg\n" + rows)
  return path


def per_cycle(run, cycles: int) -> dict:
  """RMS error (deg), charge per muscle (mC) and end fitness per muscle (-) of every cycle."""
  t = run.sim.time_s
  e = run.error_deg
  stim = run.config["stimulation"]
  current, width = run.sim.current_ma, run.sim.pulse_width_us
  rate = current[:-1] * width[:-1, None] * stim["frequency_hz"] * 1e-6  # mA us Hz = nC/s -> mC/s
  dt = np.diff(t)
  rms, charge, fitness = [], {m: [] for m in MUSCLES}, {m: [] for m in MUSCLES}
  for k in range(cycles):
    t0, t1 = k * CYCLE_S, (k + 1) * CYCLE_S
    inside = (t >= t0) & (t < t1)
    rms.append(float(np.sqrt(np.mean(e[inside] ** 2))))
    step = (t[:-1] >= t0) & (t[:-1] < t1)
    end = int(np.flatnonzero(t <= t1)[-1])
    for j, m in enumerate(MUSCLES):
      charge[m].append(float((rate[step, j] * dt[step]).sum()))
      fitness[m].append(float(run.sim.fitness[end, j]))
  return dict(rms_error_deg=rms, charge_mc=charge, fitness_end=fitness)


def one_run(csv: Path, controller: str, overrides: dict, cycles: int) -> dict:
  from fesmj.errors import SimulationError
  from fesmj.tracking import run_tracking
  started = time.perf_counter()
  try:
    run = run_tracking(None, reference_csv=csv, controller=controller, preset="physio",
                       overrides=overrides, record_every=RECORD_EVERY)
  except SimulationError as err:  # a diverged run: say when, keep the others
    return dict(failed=str(err), failed_at_s=err.time_s)
  out = per_cycle(run, cycles)
  m = run.metrics
  out.update(xi_q=run.config["allocation"]["xi_q"], xi_h=run.config["allocation"]["xi_h"],
             rms_error_deg_total=m["rms_error_deg"], charge_mc_total=m["charge_mc"],
             fitness_final={mu: float(run.sim.fitness[-1, j]) for j, mu in enumerate(MUSCLES)},
             fitness_min={mu: float(run.sim.fitness[:, j].min()) for j, mu in enumerate(MUSCLES)},
             wall_s=round(time.perf_counter() - started, 2))
  # The series the figure draws, thinned to 0.5 s (the fitness moves over seconds: T_fat 9 s).
  keep = slice(None, None, max(1, round(0.5 / float(run.sim.time_s[1] - run.sim.time_s[0]))))
  out["series"] = dict(time_s=run.sim.time_s[keep].round(4).tolist(),
                       fitness_q=run.sim.fitness[keep, 0].round(5).tolist(),
                       fitness_h=run.sim.fitness[keep, 1].round(5).tolist())
  return out


def no_stimulation_rms_deg() -> float:
  """The RMS (deg) by which a knee left at rest misses one cycle, on a 1 ms grid."""
  base, _ = cycle()
  return float(np.sqrt(np.mean((reference_deg(np.arange(0.0, CYCLE_S, 1e-3)) - base) ** 2)))


def held(fatigued: dict, rested: dict, bar_deg: float) -> dict:
  """When the task is lost: the first cycle whose RMS error is not below ``bar_deg`` (the
  no-stimulation RMS) or exceeds the rested run's by more than BAR_EXTRA_DEG; ``held_s`` its
  start (s), or the whole run (``lost`` False). ``rested_cycles_below_bar``: how many cycles the
  rested run itself tracks better than no stimulation."""
  if "failed" in fatigued or "failed" in rested:
    return dict(held_s=None, lost=None, excess_deg=None, rested_cycles_below_bar=None)
  tired, fresh = fatigued["rms_error_deg"], rested["rms_error_deg"]
  excess = [a - b for a, b in zip(tired, fresh)]
  lost = next((k for k, (a, x) in enumerate(zip(tired, excess))
               if not a < bar_deg or x > BAR_EXTRA_DEG), None)
  return dict(held_s=(len(excess) if lost is None else lost) * CYCLE_S, lost=lost is not None,
              excess_deg=excess, rested_cycles_below_bar=sum(b < bar_deg for b in fresh))


def study(quick: bool) -> dict:
  cycles = QUICK_CYCLES if quick else CYCLES
  configs = QUICK_CONFIGS if quick else CONFIGS
  bar = no_stimulation_rms_deg()
  rows = []
  with tempfile.TemporaryDirectory() as tmp:
    csv = write_reference(Path(tmp) / "steps_cycle.csv", cycles)
    for label, controller, ctrl in configs:
      fatigued = one_run(csv, controller, dict(ctrl), cycles)
      rested = one_run(csv, controller, {**ctrl, **NO_FATIGUE}, cycles)
      print(f"{label}: fatigued {fatigued.get('wall_s', 'failed')} s, rested "
            f"{rested.get('wall_s', 'failed')} s", file=sys.stderr)
      rows.append(dict(label=label, controller=controller, xi=fatigued.get("xi_q"),
                       overrides={k: str(v) for k, v in ctrl.items()}, fatigue=fatigued,
                       no_fatigue=rested, **held(fatigued, rested, bar)))
  return dict(quick=quick, preset="physio", cycle_s=CYCLE_S, cycles=cycles,
              duration_s=cycles * CYCLE_S, transition_s=TRANSITION_S,
              bar_extra_rms_deg=BAR_EXTRA_DEG, no_stimulation_rms_deg=bar,
              rest_deg=cycle()[0], hold_deg=[hold for _, _, hold in cycle()[1]],
              record_every=RECORD_EVERY, runs=rows)


# --- tables (the page renders these from the JSON: scripts/docs_pages.py) ------------------

LABELS = {"hosm": "HOSM, ξ = 0.2 (default)", "hosm_onoff": "HOSM, ξ = 0 (On-Off)",
          "hosm_xi_high": f"HOSM, ξ = {HIGH_XI:g}", "super_twisting": "super-twisting, ξ = 0.2",
          "smc": "SMC, ξ = 0.2", "pid": "PID, ξ = 0.2"}


def table(results: dict) -> str:
  """Per configuration: RMS error of the first and last cycle (fatigued / rested), the time
  held, the charge and each muscle's fitness at the end."""
  n = results["cycles"]
  lines = [f"| controller | RMS error, cycle 1 (deg) | RMS error, cycle {n} (deg) | rested "
           "cycles below the bar | task held (s) | charge Q / H (mC) | fitness Q / H at the end |",
           "|---|---|---|---|---|---|---|"]
  for row in results["runs"]:
    f, r = row["fatigue"], row["no_fatigue"]
    name = LABELS.get(row["label"], row["label"])
    if "failed" in f or "failed" in r:
      lines.append(f"| {name} | failed: {f.get('failed') or r.get('failed')} | | | | | |")
      continue
    held_s = f"{row['held_s']:.0f}" + ("" if row["lost"] else " (all)")
    q, h = f["charge_mc_total"]["quadriceps"], f["charge_mc_total"]["hamstrings"]
    lines.append(
        f"| {name} | {f['rms_error_deg'][0]:.1f} / {r['rms_error_deg'][0]:.1f} | "
        f"{f['rms_error_deg'][-1]:.1f} / {r['rms_error_deg'][-1]:.1f} | "
        f"{row['rested_cycles_below_bar']} / {n} | {held_s} | "
        f"{q:.0f} / {h:.0f} | {f['fitness_final']['quadriceps']:.2f} / "
        f"{f['fitness_final']['hamstrings']:.2f} |")
  return "\n".join(lines)


def cycles_table(results: dict) -> str:
  """Per configuration and cycle: the RMS error fatigued (rested) and the charge, fatigued."""
  n = results["cycles"]
  lines = ["| controller | | " + " | ".join(str(k + 1) for k in range(n)) + " |",
           "|---|---|" + "---|" * n]
  for row in results["runs"]:
    f, r = row["fatigue"], row["no_fatigue"]
    if "failed" in f or "failed" in r:
      continue
    name = LABELS.get(row["label"], row["label"])
    lines.append(f"| {name} | RMS error (deg), fatigued | "
                 + " | ".join(f"{v:.1f}" for v in f["rms_error_deg"]) + " |")
    lines.append("| | RMS error (deg), rested | "
                 + " | ".join(f"{v:.1f}" for v in r["rms_error_deg"]) + " |")
    charge = [a + b for a, b in zip(f["charge_mc"]["quadriceps"], f["charge_mc"]["hamstrings"])]
    lines.append("| | charge Q + H (mC), fatigued | "
                 + " | ".join(f"{v:.0f}" for v in charge) + " |")
  return "\n".join(lines)


def figure(results: dict, path: Path) -> Path:
  import matplotlib
  matplotlib.use("Agg")
  from matplotlib.figure import Figure
  fig = Figure(figsize=(9.0, 8.0), layout="constrained")
  err, fq, fh = fig.subplots(3, 1, sharex=True)
  colours = matplotlib.colormaps["tab10"]
  mid = (np.arange(results["cycles"]) + 0.5) * results["cycle_s"]
  for i, row in enumerate(results["runs"]):
    f, r = row["fatigue"], row["no_fatigue"]
    if "failed" in f or "failed" in r:
      continue
    c, name = colours(i), LABELS.get(row["label"], row["label"])
    err.plot(mid, f["rms_error_deg"], "o-", color=c, label=name)
    err.plot(mid, r["rms_error_deg"], "x--", color=c, alpha=0.6)
    s = f["series"]
    fq.plot(s["time_s"], s["fitness_q"], color=c)
    fh.plot(s["time_s"], s["fitness_h"], color=c)
  err.axhline(results["no_stimulation_rms_deg"], color="k", lw=0.8, ls=":",
              label="no stimulation (the knee left at rest)")
  err.set_ylabel("RMS error per cycle (deg)")
  err.set_title("fatigued (solid) and rested (dashed), physio preset, steps cycle repeated")
  fig.legend(*err.get_legend_handles_labels(), loc="outside lower center", ncol=4, fontsize=7)
  fq.set_ylabel("quadriceps fitness")
  fh.set_ylabel("hamstrings fitness")
  fh.set_xlabel("time (s)")
  for ax in (err, fq, fh):
    ax.grid(alpha=0.3)
  path.parent.mkdir(parents=True, exist_ok=True)
  fig.savefig(path, dpi=90)
  print(f"wrote {path}", file=sys.stderr)
  return path


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--quick", action="store_true",
                      help=f"{QUICK_CYCLES} cycles, HOSM default and On-Off only (a test)")
  parser.add_argument("--data", default=str(DATA / "fatigue_study.json"),
                      help="JSON file (default docs/data/fatigue_study.json)")
  parser.add_argument("--figure", default=str(ROOT / "docs" / "figures" / "fatigue_study.png"),
                      help="PNG file (default docs/figures/fatigue_study.png)")
  args = parser.parse_args(argv)
  started = machine()
  t0 = time.perf_counter()
  results = study(args.quick)
  results["wall_s"] = round(time.perf_counter() - t0, 1)
  write_data(args.data, results, started=started)
  figure(results, Path(args.figure))
  print(table(results))
  return 0


if __name__ == "__main__":
  sys.exit(main())
