"""The controllers for the pulse-rate loop against fesmj's earlier ones (docs/clinical_control.md).

    nice python scripts/clinical_control.py [--data FILE] [--figure FILE] [--quick]
    python scripts/clinical_control.py --limits-from docs/data/optimal.json

``--limits-from`` runs nothing: it takes the physical limits from the optimal study's JSON
(``scripts/optimal_study.py``: ``fesmj optimal`` replayed on MuJoCo, its cases
``optimal_SCENARIO_clinical``, the clinical profile on the physio knee) and writes each clinical
run's ratio to its limit into FILE, with IPOPT's status for each limit: a ratio against a
limit IPOPT did not converge to is labelled on the page (:data:`UNCONVERGED_RATIO`), since that
limit is only an upper bound on the limit. FILE keeps the command, date and machine of its
runs. The study has no limit for the other two loops (its ideal
loop commands every 10 ms, the runs here every 2 ms or 1e-4 s; it has no paper-knee clinical
case), so those ratios stay unmeasured.

Every controller runs ``steps`` and ``gait`` on the MuJoCo knee (1e-4 s RK4) in three loops:

- ``ideal``: the paper's loop on the paper's knee (no profile);
- ``clinical, paper knee``: ``--profile clinical --preset paper``, the clinical loop's effects
  alone (RehaStim 2 at 30 Hz, 20 ms latency, its grid and pulse train, the goniometer, 31 ms
  EMD), as docs/loop.md's ``clinical profile`` row;
- ``clinical``: ``--profile clinical`` as it stands, on the physio knee (``--preset physio``).

Controllers: ``hosm`` (the paper's law as printed), ``super_twisting``, ``smc``, ``pid``,
``implicit_smc`` (:mod:`controllers.discrete_smc`), on ``gait`` only (it learns across
strides) ``ilc`` (:mod:`controllers.ilc`), and in the clinical loops ``nmpc``
(:mod:`controllers.nmpc`, one solve per pulse; its solve times are kept with its metrics). In
the ideal loop the earlier four keep their defaults; in both clinical loops they take the gains
docs/loop.md's search chose for the clinical profile (docs/data/loop_study.json), their best
there. ``implicit_smc``, ``ilc`` and ``nmpc`` keep their defaults everywhere, except that in
the ideal loop the first two sample every 2 ms (``ctrl.period_s=0.002``, a choice: at the
paper's 1e-4 s the predictor's rollouts would cost 20x more for a loop they are not made
for).

Each run's metrics: RMS error (gait: from the end of the first stride), the worst settle time
and the number of steps that never settle, the worst hold RMS error, whether the step bar is
met, the peak current (the larger muscle's), the delivered charge of both muscles, an NMPC's
solve times, and, after ``--limits-from``, the ratio of the RMS error to the optimum replayed
on the exact model. The physio knee's rest and reachable range in the clinical loop
(fesmj.reach) are also recorded: the steps, 40 deg about the rest, lie inside it.

A model mismatch (:data:`MISMATCH`): the model-based controllers (``implicit_smc``, ``ilc``,
``nmpc``) run the clinical gait again with their model's muscle strengths off the plant's
(``--set model.quadriceps.max_force_n=...``, :attr:`fesmj.config.RunConfig.model`), with their
default Kalman filter of the model's error and with the first releases' fixed-gain observer
(:data:`ESTIMATORS`): what their results owe to knowing the plant exactly, and what the
estimate gives back.

Writes FILE (default docs/data/clinical_control.json) and the figure (default
docs/figures/clinical_control.png); ``python scripts/docs_pages.py --write`` renders the page.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _docs_data
from _docs_data import DATA, ROOT, machine, write_data

OLD = ("hosm", "super_twisting", "smc", "pid")
NEW = ("implicit_smc", "ilc", "nmpc")
SCENARIOS = ("steps", "gait")
#: (name, label, profile, preset)
LOOPS = (("ideal", "ideal (paper knee)", None, None),
         ("clinical_paper", "clinical loop, paper knee", "clinical", "paper"),
         ("clinical", "clinical (physio knee)", "clinical", None))
IDEAL_PERIOD_S = "0.002"  # [choice] the predictive laws' sample period in the ideal loop
#: Issue 13's bar on the clinical gait: RMS error within this factor of the physical limit.
LIMIT_BAR = 1.5
#: What the pages say beside a ratio against a limit IPOPT did not converge to: that limit is
#: an upper bound on the limit, so the ratio is a lower bound on the ratio to the limit.
UNCONVERGED_RATIO = "(vs an unconverged limit: the ratio is at least this)"


def unconverged_limit(results: dict, key: str) -> str | None:
  """IPOPT's status where the limit ``key`` (``loop|scenario``) did not converge, else None
  (converged, or no limit)."""
  entry = results.get("optimal_converged", {}).get(key)
  return entry["status"] if entry is not None and not entry["converged"] else None


def controllers_for(scenario: str, loop: str) -> tuple[str, ...]:
  """Every controller but ``ilc`` off the gait (it learns across strides) and ``nmpc`` in the
  ideal loop (one solve per 2 ms sample over a 0.7 s horizon: 350 pulses' currents a solve)."""
  new = [c for c in NEW if (c != "ilc" or scenario == "gait") and (c != "nmpc" or loop != "ideal")]
  return OLD + tuple(new)


def loop_gains() -> dict:
  """The earlier controllers' gains for the clinical loops: docs/loop.md's clinical choice."""
  data = json.loads((DATA / "loop_study.json").read_text())
  return data["results"]["gains"]["clinical"]


def overrides_for(loop: str, controller: str, gains: dict) -> dict:
  if controller in NEW:
    return {"ctrl.period_s": IDEAL_PERIOD_S} if loop == "ideal" else {}
  if loop == "ideal":
    return {}
  return {f"ctrl.{k}": str(v) for k, v in gains[controller].items()}


def summarise(metrics: dict) -> dict:
  from fesmj.metrics import BAR_HOLD_RMS_DEG, BAR_SETTLE_S
  settle, holds = metrics["settle_time_s"], metrics["hold_rms_error_deg"]
  settled = [t for t in settle if t is not None]
  row = dict(rms_error_deg=metrics["rms_error_deg"],
             max_abs_error_deg=metrics["max_abs_error_deg"],
             peak_current_ma=max(metrics["max_current_ma"].values()),
             charge_mc=sum(metrics["charge_mc"].values()),
             clipped_commands=metrics["clipped_commands"], wall_s=metrics["wall_s"])
  for key in ("solve_time_median_s", "solve_time_max_s", "missed_deadlines", "solves",
              "unconverged_solves", "fallback_solves",
              "control_period_s",  # an NMPC's real-time figures
              "computation_budget_s", "computation_median_s", "computation_p99_s",
              "computation_max_s", "computation_samples", "over_budget_samples",
              "computation_whole_p99_s", "computation_whole_max_s"):
    if key in metrics:
      row[key] = metrics[key]
  if settle:
    row.update(worst_settle_s=max(settled) if settled else None,
               never_settled=len(settle) - len(settled), steps=len(settle),
               worst_hold_rms_deg=max(holds), settle_time_s=settle, hold_rms_error_deg=holds,
               meets_step_bar=(len(settled) == len(settle) and max(settled) <= BAR_SETTLE_S
                               and max(holds) <= BAR_HOLD_RMS_DEG))
  return row


def add_limits(results: dict, study: dict) -> None:
  """Fills ``optimal_rms_deg``, ``optimal_converged`` (IPOPT's convergence and status per
  limit) and each run's ``ratio_to_limit`` from the optimal study's cases (module docstring):
  the clinical loop (physio knee) only."""
  study = study.get("results", study)  # a scripts/_docs_data.py payload, or the study itself
  converged = results["optimal_converged"] = {}
  for scenario in SCENARIOS:
    case = study["cases"].get(f"optimal_{scenario}_clinical")
    if case is not None:
      results["optimal_rms_deg"][f"clinical|{scenario}"] = float(case["rms_error_deg"])
      # IPOPT's status beside the limit: one it did not converge to is only an upper bound
      converged[f"clinical|{scenario}"] = dict(converged=bool(case["optimal"]["converged"]),
                                               status=case["optimal"]["ipopt_status"])
      # what the replay drifts by: the optimum is replayed open loop, so the replay is an
      # upper bound wherever a feedback controller beats it
      results.setdefault("optimal_replay", {})[f"clinical|{scenario}"] = dict(
          predicted_rms_deg=float(case["optimal"]["predicted_rms_error_deg"]),
          deviation_max_deg=float(case["optimal"]["replay_deviation_max_deg"]))
  for entry in results["runs"]:
    best = results["optimal_rms_deg"].get(f"{entry['loop']}|{entry['scenario']}")
    if best and "metrics" in entry:
      entry["metrics"]["ratio_to_limit"] = entry["metrics"]["rms_error_deg"] / best
  results["optimal_available"] = any(results["optimal_rms_deg"].values())
  results["limits_from"] = "docs/data/optimal.json (scripts/optimal_study.py)"


def knee_reach() -> dict:
  """The physio knee's rest and reachable range in the clinical loop (fesmj.reach.reach: what
  each muscle holds at the RehaStim 2's largest current), which the steps lie inside."""
  from fesmj.config import RunConfig
  from fesmj.reach import reach
  cfg = RunConfig.parse({}, preset=None, scenario="steps", profile="clinical")
  plant = cfg.load_plant()
  return dataclasses.asdict(reach(plant.params, cfg.stimulation, plant.timestep_s))


#: The controller's model off the plant [choice]: (label, quadriceps F0 factor, hamstrings F0
#: factor). 15 %, in opposite directions so that the model's balance of the two muscles is
#: wrong too: a mismatch of the size an identification from a short recording could leave, not
#: a measured figure.
MISMATCH = (("model: quadriceps F0 -15 %, hamstrings F0 +15 %", 0.85, 1.15),
            ("model: quadriceps F0 +15 %, hamstrings F0 -15 %", 1.15, 0.85))
MODEL_BASED = ("implicit_smc", "ilc", "nmpc")
EXACT_MODEL = "model exact"
#: How the model-based controllers correct their twin in the mismatch runs (``ctrl.estimator``):
#: the default Kalman filter of the model's error (controllers.estimation), and the first
#: releases' fixed-gain observer of the angle and velocity alone.
ESTIMATORS = (("Kalman filter (default)", {}),
              ("fixed-gain observer", {"ctrl.estimator": "luenberger"}))


def run_mismatch() -> list[dict]:
  """The model-based controllers on the clinical gait (physio knee, MuJoCo) with their model's
  muscle strengths off the plant's (``model.*``, :data:`MISMATCH`), with each of
  :data:`ESTIMATORS` (the default's exact-model run is the main runs' own)."""
  from fesmj.config import RunConfig
  from fesmj.tracking import run_tracking
  plant = RunConfig.parse({}, preset=None, controller="pid", scenario="gait",
                          profile="clinical").plant
  rows = []
  for estimator, settings in ESTIMATORS:
    cases = MISMATCH if not settings else ((EXACT_MODEL, 1.0, 1.0), *MISMATCH)
    for label, fq, fh in cases:
      over = dict(settings)
      if label != EXACT_MODEL:
        over.update({"model.quadriceps.max_force_n": repr(fq * plant.quadriceps.max_force_n),
                     "model.hamstrings.max_force_n": repr(fh * plant.hamstrings.max_force_n)})
      for controller in MODEL_BASED:
        run = run_tracking("gait", controller=controller, profile="clinical", overrides=over)
        rows.append(dict(label=label, controller=controller, estimator=estimator,
                         overrides=over, metrics=summarise(run.metrics)))
        print(f"mismatch {label}, {estimator}: {controller:13s} "
              f"RMS {run.metrics['rms_error_deg']:.2f} deg", flush=True)
  return rows


#: The computation budgets the model-based controllers run the clinical gait with besides their
#: defaults (``ctrl.budget_s``): 0, the instantaneous loop every run had before the budget
#: was simulated (a command acting at the measurement it was computed from), and one whole
#: pulse period of the clinical profile's 30 Hz, the most a budget may be.
BUDGETS = (("instantaneous", "0"), ("one pulse period", repr(1.0 / 30.0)))


def run_budgets() -> list[dict]:
  """The model-based controllers on the clinical gait (physio knee, MuJoCo, model exact) at
  each of :data:`BUDGETS`: what the computation budget costs."""
  from fesmj.tracking import run_tracking
  rows = []
  for label, budget in BUDGETS:
    for controller in MODEL_BASED:
      run = run_tracking("gait", controller=controller, profile="clinical",
                         overrides={"ctrl.budget_s": budget})
      rows.append(dict(label=label, controller=controller, budget_s=float(budget),
                       metrics=summarise(run.metrics)))
      print(f"budget {label}: {controller:13s} RMS {run.metrics['rms_error_deg']:.3f} deg",
            flush=True)
  return rows


def budget_table(results: dict) -> str:
  """Per model-based controller on the clinical gait: the RMS error at its default budget (the
  runs of the gait table) and at each of :data:`BUDGETS`, each over the physical limit where
  one was measured, and its measured computation per pulse against its default budget."""
  rows = results.get("budgets", [])
  if not rows:
    return "(not run: --quick)"
  limit = results["optimal_rms_deg"].get("clinical|gait")

  def cell(m, budget_s):
    ratio = f" ({m['rms_error_deg'] / limit:.2f}×)" if limit else ""
    return f"{m['rms_error_deg']:.3f}°{ratio} at {1e3 * budget_s:.1f} ms"
  labels = [label for label, _ in BUDGETS]
  lines = ["| controller | its default budget | " + " | ".join(labels)
           + " | measured per pulse: median / 99th percentile / max | pulses over its budget |",
           "|" + "---|" * (4 + len(labels))]
  for controller in MODEL_BASED:
    m = _run(results, "clinical", "gait", controller)
    if m is None or "computation_budget_s" not in m:
      continue
    cells = [f"`{controller}`", cell(m, m["computation_budget_s"])]
    for label in labels:
      r = next((r for r in rows if r["label"] == label and r["controller"] == controller), None)
      cells.append(cell(r["metrics"], r["budget_s"]) if r else "n/a")
    timed = m["computation_median_s"] is not None
    cells.append(" / ".join(f"{1e3 * m[k]:.1f} ms" for k in ("computation_median_s",
                                                             "computation_p99_s",
                                                             "computation_max_s"))
                 if timed else "not timed")
    cells.append(f"{m['over_budget_samples']} of {m['computation_samples']}" if timed else "")
    lines.append("| " + " | ".join(cells) + " |")
  return "\n".join(lines)


def mismatch_table(results: dict) -> str:
  """RMS error of each model-based controller on the clinical gait, with its model exact and
  with each :data:`MISMATCH`, under each of :data:`ESTIMATORS`."""
  rows = results.get("mismatch", [])
  if not rows:
    return "(not run: --quick)"
  labels = [label for label, _, _ in MISMATCH]
  lines = ["| controller | estimator | model exact | " + " | ".join(labels) + " |",
           "|" + "---|" * (3 + len(labels))]
  for controller in MODEL_BASED:
    for estimator, settings in ESTIMATORS:
      def rms(label):
        if label == EXACT_MODEL and not settings:
          m = _run(results, "clinical", "gait", controller)
        else:
          m = next((r["metrics"] for r in rows if r["label"] == label
                    and r["controller"] == controller
                    and r.get("estimator", ESTIMATORS[0][0]) == estimator), None)
        return f"{m['rms_error_deg']:.2f}°" if m else "n/a"
      cells = [f"`{controller}`", estimator, *(rms(label) for label in (EXACT_MODEL, *labels))]
      lines.append("| " + " | ".join(cells) + " |")
  return "\n".join(lines)


def run_all(quick: bool) -> tuple[dict, dict]:
  from fesmj.tracking import run_tracking
  gains = loop_gains()
  runs, series = [], {}
  loops = LOOPS[1:] if quick else LOOPS
  for loop, label, profile, preset in loops:
    for scenario in SCENARIOS:
      for controller in controllers_for(scenario, loop):
        if quick and controller not in ("pid", "implicit_smc"):
          continue
        over = overrides_for(loop, controller, gains)
        started = time.perf_counter()
        entry = dict(loop=loop, scenario=scenario, controller=controller, overrides=over)
        try:
          run = run_tracking(scenario, controller=controller, profile=profile, preset=preset,
                             overrides=over, duration_s=2.0 if quick else None)
        except Exception as err:  # a failing controller is shown failing
          entry.update(failed=f"{type(err).__name__}: {err}"[:300])
        else:
          entry.update(metrics=summarise(run.metrics))
          if loop == "clinical":
            step = max(1, int(round(0.01 / run.sim.timestep_s)))
            series[(scenario, controller)] = dict(
                t=run.sim.time_s[::step].tolist(), angle=run.sim.angle_deg[::step].tolist(),
                ref=[math.degrees(v) for v in run.ref_angle_rad[::step]])
        entry["wall_s"] = time.perf_counter() - started
        print(f"{loop:15s} {scenario:6s} {controller:15s} "
              + (entry.get("failed") or f"RMS {entry['metrics']['rms_error_deg']:.2f} deg"),
              flush=True)
        runs.append(entry)
  # The limits are the optimal study's (--limits-from), not solved here: one fesmj optimal per
  # loop and scenario would take longer than every run above together.
  optimal = {f"{loop}|{scenario}": None for loop, _, _, _ in loops for scenario in SCENARIOS}
  return dict(loops=[dict(name=n, label=lab, profile=p, preset=s) for n, lab, p, s in loops],
              runs=runs, optimal_rms_deg=optimal, optimal_available=False,
              mismatch=[] if quick else run_mismatch(),
              budgets=[] if quick else run_budgets(),
              knee_reach=knee_reach(), gains_clinical=gains,
              ideal_period_s=float(IDEAL_PERIOD_S), quick=quick), series


def _cell_settle(m: dict) -> str:
  if m["never_settled"]:
    return f"never ({m['never_settled']}/{m['steps']})"
  return f"{m['worst_settle_s']:.2f} s"


def table(results: dict, scenario: str) -> str:
  """The comparison table of one scenario: a row per loop and controller."""
  labels = {loop["name"]: loop["label"] for loop in results["loops"]}
  steps = scenario == "steps"
  head = ["loop", "controller", "RMS error"]
  head += ["worst settle", "worst hold RMS", "step bar"] if steps else []
  head += ["peak current", "charge", "ratio to the physical limit"]
  lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
  for entry in results["runs"]:
    if entry["scenario"] != scenario:
      continue
    cells = [labels[entry["loop"]], f"`{entry['controller']}`"]
    if "failed" in entry:
      cells += ["failed"] + [""] * (len(head) - 3)
    else:
      m = entry["metrics"]
      cells.append(f"{m['rms_error_deg']:.2f}°")
      if steps:
        cells += [_cell_settle(m), f"{m['worst_hold_rms_deg']:.2f}°",
                  "**✓**" if m["meets_step_bar"] else "✗"]
      ratio = m.get("ratio_to_limit")
      label = ("" if unconverged_limit(results, f"{entry['loop']}|{scenario}") is None
               else f" {UNCONVERGED_RATIO}")
      cells += [f"{m['peak_current_ma']:.0f} mA", f"{m['charge_mc']:.2f} mC",
                f"{ratio:.2f}{label}" if ratio else "n/a"]
    lines.append("| " + " | ".join(cells) + " |")
  return "\n".join(lines)


def best(results: dict, loop: str, scenario: str, key: str = "rms_error_deg") -> dict:
  """The run with the smallest ``key`` of a loop and scenario."""
  rows = [e for e in results["runs"] if e["loop"] == loop and e["scenario"] == scenario
          and "metrics" in e]
  return min(rows, key=lambda e: e["metrics"][key])


def _run(results: dict, loop: str, scenario: str, controller: str) -> dict | None:
  for e in results["runs"]:
    if (e["loop"], e["scenario"], e["controller"]) == (loop, scenario, controller):
      return e.get("metrics")
  return None


def _steps_text(m: dict) -> str:
  settle = ", ".join("never" if t is None else f"{t:.2f} s" for t in m["settle_time_s"])
  holds = ", ".join(f"{h:.2f}°" for h in m["hold_rms_error_deg"])
  return f"settle {settle}; holds {holds}"


def findings(results: dict) -> str:
  """The page's findings, one bullet each, from the results alone."""
  lines = []
  loops = {loop["name"] for loop in results["loops"]}
  for loop in ("clinical_paper", "clinical"):
    if loop not in loops:
      continue
    label = next(x["label"] for x in results["loops"] if x["name"] == loop)
    m = _run(results, loop, "steps", "implicit_smc")
    if m:
      verdict = "meets the step bar" if m["meets_step_bar"] else "misses the step bar"
      lines.append(f"- `steps`, {label}: `implicit_smc` {verdict} ({_steps_text(m)})")
    old = [e for e in results["runs"] if e["loop"] == loop and e["scenario"] == "steps"
           and e["controller"] in OLD and "metrics" in e]
    met = [e["controller"] for e in old if e["metrics"]["meets_step_bar"]]
    lines.append(f"- `steps`, {label}: earlier controllers meeting the bar: "
                 f"{', '.join(met) if met else 'none'}")
    g_old = best(dict(results, runs=[e for e in results["runs"] if e["controller"] in OLD]),
                 loop, "gait")
    parts = [f"`{c}` {_run(results, loop, 'gait', c)['rms_error_deg']:.2f}°"
             for c in NEW if _run(results, loop, "gait", c)]
    lines.append(f"- `gait`, {label}: {', '.join(parts)} RMS; the best earlier controller "
                 f"`{g_old['controller']}` {g_old['metrics']['rms_error_deg']:.2f}°")
  r = results["knee_reach"]
  from fesmj.scenarios.closed_loop import STEP_AMPLITUDE_DEG as step
  lines.append(f"- physio knee in the clinical loop: rests at {r['rest_deg']:.1f}°, held from "
               f"{r['extension_deg']:.1f}° to {r['flexion_deg']:.1f}° (what each muscle holds "
               f"at {r['current_ma']:.0f} mA; `fesmj list --reach --profile clinical`): the "
               f"steps, {r['rest_deg'] + step:.1f}° and {r['rest_deg'] - step:.1f}° about the "
               "rest, lie inside it")
  if "ideal" in loops:
    m = _run(results, "ideal", "steps", "implicit_smc")
    g = _run(results, "ideal", "gait", "implicit_smc")
    lines.append(f"- ideal loop: `implicit_smc` "
                 f"{'meets' if m['meets_step_bar'] else 'misses'} the step bar "
                 f"({_steps_text(m)}); gait {g['rms_error_deg']:.2f}° RMS")
  if not results["optimal_available"]:
    lines.append("- ratio to the physical limit: not measured (the limits come from the "
                 "optimal study: --limits-from docs/data/optimal.json)")
  else:
    for scenario in SCENARIOS:
      limit = results["optimal_rms_deg"].get(f"clinical|{scenario}")
      if limit is None:
        continue
      rows = [r for r in results["runs"] if r["loop"] == "clinical" and r["scenario"] == scenario
              and "ratio_to_limit" in r.get("metrics", {})]
      cells = ", ".join(f"`{r['controller']}` {r['metrics']['ratio_to_limit']:.2f}×"
                        for r in rows)
      status = unconverged_limit(results, f"clinical|{scenario}")
      what = (f"is {limit:.2f}° RMS; over it" if status is None else
              f"did NOT converge (IPOPT: `{status}`), its {limit:.2f}° RMS an upper bound on "
              f"the limit; over it, each {UNCONVERGED_RATIO}")
      lines.append(f"- `{scenario}`, clinical (physio knee): the physical limit (`fesmj "
                   f"optimal`, replayed) {what}: {cells}")
      below = [r["controller"] for r in rows if r["metrics"]["ratio_to_limit"] < 1.0]
      replay = results.get("optimal_replay", {}).get(f"clinical|{scenario}")
      if below and replay:
        names = ", ".join(f"`{c}`" for c in below)
        lines.append(f"- `{scenario}`, clinical (physio knee): {names} beats the replayed "
                     f"optimum: the optimum is replayed open loop, and its "
                     f"replay drifts from the optimiser's own prediction "
                     f"({replay['predicted_rms_deg']:.2f}° RMS) by up to "
                     f"{replay['deviation_max_deg']:.1f}°, so here the replay is only an upper "
                     "bound on the limit")
      if scenario == "gait" and rows:
        top = min(rows, key=lambda r: r["metrics"]["ratio_to_limit"])
        m = top["metrics"]
        verdict = "within" if m["ratio_to_limit"] <= LIMIT_BAR else "not within"
        of = "the limit" if status is None else "an unconverged limit"
        lines.append(f"- `gait`, clinical (physio knee): the best, `{top['controller']}` "
                     f"({m['rms_error_deg']:.2f}° RMS), is {verdict} {LIMIT_BAR:g}× of {of} "
                     f"({m['rms_error_deg']:.2f}° against {LIMIT_BAR * limit:.2f}°)")
      for r in rows:
        m = r["metrics"]
        if m.get("computation_median_s") is not None and m["computation_budget_s"] > 0:
          lines.append(f"- `{scenario}`, clinical (physio knee): `{r['controller']}` runs with "
                       f"a computation budget of {1e3 * m['computation_budget_s']:.1f} ms "
                       f"(simulated); measured per pulse {1e3 * m['computation_p99_s']:.1f} ms "
                       f"at the 99th percentile: {m['over_budget_samples']} of "
                       f"{m['computation_samples']} pulses over it")
      nmpc = next((r["metrics"] for r in rows if r["controller"] == "nmpc"), None)
      if nmpc and "solve_time_median_s" in nmpc:
        lines.append(f"- `{scenario}`, clinical (physio knee): `nmpc` solves in "
                     f"{1e3 * nmpc['solve_time_median_s']:.0f} ms (median), "
                     f"{1e3 * nmpc['solve_time_max_s']:.0f} ms at most, against the "
                     f"{1e3 * nmpc['control_period_s']:.1f} ms pulse period: "
                     f"{nmpc['missed_deadlines']} of {nmpc['solves']} deadlines missed")
  return "\n".join(lines)


def figure(series: dict, path: Path) -> None:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  fig, axes = plt.subplots(2, 1, figsize=(9, 6.5))
  for ax, scenario in zip(axes, SCENARIOS):
    shown = [c for c in ("hosm", "pid", "implicit_smc", "ilc", "nmpc") if (scenario, c) in series]
    if not shown:
      continue
    ref = series[(scenario, shown[0])]
    ax.plot(ref["t"], ref["ref"], "k--", lw=1.2, label="reference")
    for c in shown:
      s = series[(scenario, c)]
      ax.plot(s["t"], s["angle"], lw=1.0, label=c)
    ax.set_title(f"{scenario} --profile clinical (physio knee, MuJoCo)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("knee flexion (deg)")
    ax.legend(loc="upper right", fontsize=8, ncol=5)
  fig.tight_layout()
  path.parent.mkdir(parents=True, exist_ok=True)
  fig.savefig(path, dpi=90)


def main(argv: list[str] | None = None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--data", default=str(DATA / "clinical_control.json"))
  parser.add_argument("--figure", default=str(ROOT / "docs" / "figures" / "clinical_control.png"))
  parser.add_argument("--quick", action="store_true", help="two controllers, 2 s runs")
  parser.add_argument("--limits-from", default=None,
                      help="only fill the ratios to the limit from this optimal_study JSON")
  args = parser.parse_args(argv)
  started, t0 = machine(), time.perf_counter()
  if args.limits_from:
    path = Path(args.data)
    payload = json.loads(path.read_text())
    add_limits(payload["results"], json.loads(Path(args.limits_from).read_text()))
    print(findings(payload["results"]))
    # It runs nothing: the file keeps the command, the date and the machine (versions) its
    # runs were measured with, and takes the new results under a temporary name, renamed.
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(json.dumps(payload, indent=2, default=str) + "\n")
    tmp.replace(path)
    return 0
  results, series = run_all(args.quick)
  results["wall_s"] = time.perf_counter() - t0
  if not args.quick:
    figure(series, Path(args.figure))
  for scenario in SCENARIOS:
    print(table(results, scenario))
  print(findings(results))
  write_data(args.data, results, started=started)
  return 0


if __name__ == "__main__":
  sys.exit(main())
