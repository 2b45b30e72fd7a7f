"""Renders the generated blocks of the documentation pages from the scripts' JSON, or checks them.

    python scripts/docs_pages.py --write   # rewrite every block from docs/data/*.json & co.
    python scripts/docs_pages.py --check   # exit 1 if a page and its script's output disagree

Every measured number on README.md and the pages under docs/ sits in a block that names the
script whose JSON it comes from, a table on lines of its own or a value inside a sentence::

  <!-- begin generated: scripts/compare_all.py: table -->
  ...the table...
  <!-- end generated -->
  a <!-- begin generated: scripts/bench_sweep.py: value results/n d -->16<!-- end generated -->-run

(a value never starts a line: a line that starts with an HTML comment opens a raw-HTML block in
Markdown). A block's spec is either the name of a renderer below (tables and composite text),
or ``value [min|max|median|count|sum] PATH FORMAT``: the JSON value at PATH ('/' between keys
or list indices; ``*`` for every item and ``FIELD=NUMBER`` for the list items whose FIELD equals
NUMBER, then reduced by min, max, median or sum, or counted), formatted with a Python format spec
optionally followed by ``*FACTOR`` (``.0f*1000``: seconds shown as ms). The numbers come only
out of the JSON files that the scripts write (:data:`DATA_FILES`); this module only selects and
formats them. ``tests/test_docs.py`` runs :func:`differences` (no simulation), so the suite and
CI fail when a page and its data disagree; rerun the script, then ``--write``.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import statistics
import sys
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = ROOT / "scripts"

#: The pages that may hold generated blocks.
PAGES = ("README.md", "docs/manual.md", "docs/controllers.md", "docs/parameters.md",
         "docs/validation.md", "docs/paper.md", "docs/speed.md", "docs/loop.md",
         "docs/physiology.md", "docs/fatigue.md", "docs/envs.md", "docs/identification.md",
         "docs/clinical_control.md", "docs/optimal.md", "docs/architecture.md", "docs/index.md",
         "docs/your_controller.md")

#: Which JSON file each script writes (relative to the repository root).
DATA_FILES = {
    "scripts/compare_all.py": "docs/data/validation.json",
    "scripts/bench_docs.py": "docs/data/bench.json",
    "scripts/bench_sweep.py": "docs/data/sweep_scaling.json",
    "scripts/model_facts.py": "docs/data/model_facts.json",
    "scripts/steps_study.py": "docs/data/steps_study.json",
    "scripts/loop_study.py": "docs/data/loop_study.json",
    "scripts/validate_docs.py": "docs/data/physiology.json",
    "scripts/render_docs.py": "docs/data/render.json",
    "scripts/reproduce_paper.py": "docs/figures/results.json",
    "scripts/robustness.py": "docs/figures/robustness/robustness.json",
    "scripts/fatigue_study.py": "docs/data/fatigue_study.json",
    "scripts/env_docs.py": "docs/data/envs.json",
    "scripts/ppo_knee.py": "docs/data/ppo_knee.json",
    "scripts/identify_study.py": "docs/data/identify_study.json",
    "scripts/clinical_control.py": "docs/data/clinical_control.json",
    "scripts/optimal_study.py": "docs/data/optimal.json",
}

BLOCK = re.compile(r"<!-- begin generated: (?P<script>[^:\s]+): (?P<spec>.*?) -->"
                   r"(?P<body>.*?)<!-- end generated -->", re.S)
BEGIN = "<!-- begin generated:"
END = "<!-- end generated -->"


class DocsError(Exception):
  """A page that cannot be rendered: an unknown script or block, a missing file or key."""


# --- the renderers of named blocks: (script, name) -> function(data) -> body -----------------

RENDERERS: dict[tuple[str, str], Callable[[Any], str]] = {}


def renderer(script: str, name: str, *, table: bool = True):
  """Registers a named block; a table's body sits on lines of its own between the markers."""
  def register(fn):
    RENDERERS[(script, name)] = (lambda data: f"\n\n{fn(data)}\n\n") if table else fn
    return fn
  return register


def _script(name: str) -> types.ModuleType:
  """A script of scripts/ as a module, for its own table formatter (one formatter per table:
  the script's printout and the page cannot drift apart)."""
  if str(SCRIPTS) not in sys.path:
    sys.path.insert(0, str(SCRIPTS))
  return __import__(name)


@renderer("scripts/compare_all.py", "table")
def _validation_table(data):
  return _script("compare_all").table(data["results"]["comparisons"])


def _paper_runs(data) -> dict:
  """results.json back into the ``runs`` mapping of reproduce_paper's table functions."""
  runs = {}
  for key, metrics in data["results"].items():
    run = None if "failed" in metrics else types.SimpleNamespace(metrics=metrics)
    runs[tuple(key.split(" | "))] = (run, metrics.get("failed"))
  return runs


@renderer("scripts/identify_study.py", "table")
def _identify_table(data):
  return _script("identify_study").table(data["results"])


@renderer("scripts/reproduce_paper.py", "controller_table")
def _controller_table(data):
  return _script("reproduce_paper").controller_table(_paper_runs(data))


@renderer("scripts/reproduce_paper.py", "gait_table")
def _gait_table(data):
  return _script("reproduce_paper").gait_table(_paper_runs(data))


@renderer("scripts/reproduce_paper.py", "readings_table")
def _readings_table(data):
  return _script("reproduce_paper").readings_table(_paper_runs(data))


@renderer("scripts/robustness.py", "table")
def _robustness_table(data):
  results = {}
  for key, summary in data["results"].items():
    label, fraction = key.rsplit(" | ", 1)
    results[(label, float(fraction))] = summary
  return _script("robustness").table(results)


@renderer("scripts/robustness.py", "baselines_meeting_bar", table=False)
def _baselines_meeting_bar(data):
  """The lowest fraction of knees meeting the step bar over the baselines' rows (not HOSM)."""
  rows = [s for key, s in data["results"].items() if not key.startswith("hosm")]
  return f"{100 * min(s['fraction_meeting_bar'] for s in rows):.0f} %"


#: The rows of fesmj.envs.bench, with the resets timed but in the "without resets" rows.
ENV_ROWS = (("single", "`fesmj/KneeFES-v0`, defaults"),
            ("single_no_reset", "`fesmj/KneeFES-v0`, defaults, without resets"),
            ("vector_1_thread", "vector env, 8 knees, 1 thread"),
            ("vector_2_threads", "vector env, 8 knees, 2 threads"),
            ("myosuite", "MyoSuite `myoElbowPose1D6MRandom-v0` (the anchor)"),
            ("myosuite_no_reset", "MyoSuite's anchor, without resets"))


@renderer("scripts/env_docs.py", "speed_table")
def _env_speed_table(data):
  rows = data["results"]["bench"]["rows"]
  lines = ["| env | env steps per s (median, best) | physics steps per env step | env step "
           "over its plain physics steps (median, min) |", "|---|---|---|---|"]
  for key, label in ENV_ROWS:
    if key not in rows:
      continue
    r = rows[key]
    physics = (r["physics_steps_per_env_step"] if "physics_steps_per_env_step" in r
               else r["frame_skip"])
    step = r["timestep_s"]
    lines.append(f"| {label} | {r['env_steps_per_s']:,.0f}, {r['env_steps_per_s_best']:,.0f} | "
                 f"{physics:g} × {step * 1e3:g} ms | {r['ratio_to_plain']:.2f}×, "
                 f"{r['ratio_to_plain_min']:.2f}× |")
  return "\n".join(lines)


#: The issue's overhead bar for the single env (its time over its plain physics steps).
ENV_OVERHEAD_BAR = 1.2


@renderer("scripts/env_docs.py", "speed_verdict", table=False)
def _env_speed_verdict(data):
  """The two speed bars, as measured: the single env against MyoSuite's env steps per second
  (medians of the same rounds), and its overhead against the bar."""
  rows = data["results"]["bench"]["rows"]
  single = rows["single"]
  parts = []
  if "myosuite" in rows:
    ours, theirs = single["env_steps_per_s"], rows["myosuite"]["env_steps_per_s"]
    best, their_best = single["env_steps_per_s_best"], rows["myosuite"]["env_steps_per_s_best"]
    how = "under random actions with resets, " if single.get("resets_timed") else ""
    parts.append(f"{how}the single env took {ours:,.0f} env steps per second against MyoSuite's "
                 f"{theirs:,.0f} (medians of the same rounds: "
                 + ("at least as many" if ours >= theirs else "fewer")
                 + f"; their best rounds {best:,.0f} and {their_best:,.0f}: "
                 + ("at least as many" if best >= their_best else "fewer") + ")")
  ratio = single["ratio_to_plain"]
  parts.append(f"its overhead was {ratio:.2f}× (median; "
               + ("within" if ratio <= ENV_OVERHEAD_BAR else "above")
               + f" the {ENV_OVERHEAD_BAR:g}× bar)")
  return "; ".join(parts)


@renderer("scripts/env_docs.py", "accuracy_table")
def _env_accuracy_table(data):
  acc = data["results"]["accuracy"]
  step_ms = 1e3 * acc["default"]["timestep_s"]  # the env's default step the data was made at
  lines = [f"| options | closed loop: RMS error at {step_ms:g} ms, deg | at 1e-4 s, deg | "
           "open-loop replay: largest angle difference, deg (over its first s) |",
           "|---|---|---|---|"]
  for key, label in (("default", "defaults (paper knee, ideal loop)"),
                     ("clinical", "`profile=\"clinical\"`")):
    a = acc[key]
    lines.append(f"| {label} | {a['rms_error_deg']:.3f} | {a['reference_rms_error_deg']:.3f} | "
                 f"{a['replay_max_angle_difference_deg']:.2g} ({a['replay_s']:.1f}) |")
  return "\n".join(lines)


@renderer("scripts/env_docs.py", "versions", table=False)
def _env_versions(data):
  v = data["results"]["environment"]["versions"]
  return f"MuJoCo {v['mujoco']}, Gymnasium {v['gymnasium']} and MyoSuite {v['myosuite']}"


@renderer("scripts/env_docs.py", "compatibility", table=False)
def _env_compatibility(data):
  """What pip check said in the measured environment, and whether fesmj run gave the same
  metrics there as under the reference interpreter (its MuJoCo named)."""
  r = data["results"]
  check = "passed" if r["environment"]["pip_check_ok"] else "failed"
  same = r.get("same_run")
  if same is None:
    return f"`pip check` {check}"
  verdict = "the same metrics" if same["equal"] else "different metrics"
  return (f"`pip check` {check}, and `fesmj run steps --duration-s 2` gave {verdict} on "
          f"MuJoCo {same['here']['mujoco']} as on MuJoCo {same['reference']['mujoco']}")


@renderer("scripts/ppo_knee.py", "table")
def _ppo_table(data):
  from fesmj.metrics import BAR_HOLD_RMS_DEG, BAR_SETTLE_S
  res = data["results"]
  lines = ["| controller | RMS error, deg | max error, deg | steps settled (within the bar) | "
           "holds within the bar | charge, mC (quadriceps, hamstrings) |",
           "|---|---|---|---|---|---|"]

  def row(label, m):
    if "failed" in m:
      return f"| {label} | failed: {m['failed']} | | | | |"
    settle = m["settle_time_s"]
    settled = sum(s is not None for s in settle)
    within = sum(s is not None and s <= BAR_SETTLE_S for s in settle)
    holds = m["hold_rms_error_deg"][1:]  # the holds after a step
    held = sum(h <= BAR_HOLD_RMS_DEG for h in holds)
    return (f"| {label} | {m['rms_error_deg']:.2f} | {m['max_abs_error_deg']:.1f} | "
            f"{settled} ({within}) of {len(settle)} | {held} of {len(holds)} | "
            f"{m['charge_mc']['quadriceps']:.2f}, {m['charge_mc']['hamstrings']:.2f} |")
  lines.append(row("PPO policy (trained here)", res["ppo"]))
  for name, m in res["controllers"].items():
    lines.append(row(f"`{name}`", m))
  return "\n".join(lines)


BENCH_ROWS = (("reference: MuJoCo's built-in muscle", "reference"),
              ("fesmj, Python callback", "python"),
              ("fesmj, compiled callback (default)", "compiled"),
              ("analytic twin, Python step", "analytic"),
              ("closed loop: HOSM + both muscles, compiled", "closed_loop"),
              ("closed loop, --profile clinical (device, sensor, EMD, physio knee), compiled",
               "closed_loop_clinical"))


@renderer("scripts/bench_docs.py", "table")
def _bench_table(data):
  bench = data["results"]["bench"]
  integrators = list(bench["reference_us_per_step"])
  lines = ["| µs per physics step (ratio: median, minimum) | " + " | ".join(integrators) + " |",
           "|---|" + "---|" * len(integrators)]
  for label, path in BENCH_ROWS:
    cells = []
    for i in integrators:
      us = bench[f"{path}_us_per_step"][i]
      if path == "reference":
        cells.append(f"{us:.2f}")
      else:
        cells.append(f"{us:.2f} ({bench['ratio_to_reference'][path][i]:.2f}×, "
                     f"{bench['ratio_to_reference_min'][path][i]:.2f}×)")
    lines.append(f"| {label} | " + " | ".join(cells) + " |")
  return "\n".join(lines)


@renderer("scripts/bench_docs.py", "scenario_table")
def _bench_scenario_table(data):
  runs = data["results"]["bench"]["steps_scenario"]
  labels = {"mujoco": "MuJoCo knee, compiled loop", "analytic": "analytic twin, compiled loop",
            "mujoco_python_loop": "MuJoCo knee, Python loop",
            "analytic_python_loop": "analytic twin, Python loop"}
  lines = ["| 12 s step scenario | whole run (s): median, minimum | loop alone (s): median, "
           "minimum |", "|---|---|---|"]
  for key, label in labels.items():
    r = runs[key]
    lines.append(f"| {label} | {r['whole_run_s']:.2f}, {min(r['whole_run_s_per_round']):.2f} | "
                 f"{r['loop_s']:.3f}, {min(r['loop_s_per_round']):.3f} |")
  return "\n".join(lines)


@renderer("scripts/bench_docs.py", "spread", table=False)
def _bench_spread(data):
  """The noise of the measurement, as the bench reports it: ranges over the integrators."""
  bench = data["results"]["bench"]
  ref = bench["reference_spread"].values()
  ratio = [v for per in bench["ratio_spread"].values() for v in per.values()]
  return (f"the reference's own times spread by {min(ref):.2f}–{max(ref):.2f}× between rounds, "
          f"the per-round ratios by {min(ratio):.2f}–{max(ratio):.2f}×")


@renderer("scripts/bench_docs.py", "machine", table=False)
def _bench_machine(data):
  return _machine(data)


@renderer("scripts/bench_sweep.py", "machine", table=False)
def _sweep_machine(data):
  return _machine(data)


@renderer("scripts/compare_all.py", "machine", table=False)
def _validation_machine(data):
  return _machine(data)


@renderer("scripts/render_docs.py", "machine", table=False)
def _render_machine(data):
  return _machine(data)


def _machine(data) -> str:
  start, end = data["machine_at_start"], data["machine_at_end"]
  return (f"{start['cpus']} CPU cores, 1-minute load average {start['load_average_1min']:.1f} "
          f"at the start and {end['load_average_1min']:.1f} at the end, {data['written']}")


@renderer("scripts/steps_study.py", "co_contraction_table")
def _co_contraction_table(data):
  lines = ["| ξ_q = ξ_h | settle time per step (s) | hold RMS per hold (deg) | largest "
           "antagonist current (mA) |", "|---|---|---|---|"]
  for row in data["results"]["co_contraction"]:
    if "failed" in row:
      lines.append(f"| {row['xi']:g} | failed: {row['failed']} | | |")
      continue
    settle = " / ".join("never" if v is None else f"{v:.2f}" for v in row["settle_time_s"])
    holds = " / ".join(f"{v:.2f}" for v in row["hold_rms_error_deg"])
    lines.append(f"| {row['xi']:g} | {settle} | {holds} | {row['max_antagonist_current_ma']:.1f} |")
  return "\n".join(lines)


@renderer("scripts/steps_study.py", "limit_cycles", table=False)
def _limit_cycles(data):
  holds = data["results"]["steps_hosm"]["holds"]
  return ", ".join(f"±{h['amplitude_deg']:.1f}° at {h['frequency_hz']:.1f} Hz on the "
                   f"{h['reference_deg']:.0f}° hold" for h in holds)


@renderer("scripts/validate_docs.py", "held_out_table")
def _physiology_held_out(data):
  return _script("validate_docs").checks_table(data["results"]["checks"], "held_out")


@renderer("scripts/validate_docs.py", "pulse_driven_table")
def _physiology_pulse_driven(data):
  return _script("validate_docs").pulse_driven_table(data["results"]["pulse_driven"])


@renderer("scripts/validate_docs.py", "fits_table")
def _physiology_fits(data):
  return _script("validate_docs").checks_table(data["results"]["checks"], "fit")


@renderer("scripts/validate_docs.py", "properties_table")
def _physiology_properties(data):
  return _script("validate_docs").checks_table(data["results"]["properties"])


@renderer("scripts/validate_docs.py", "not_run_table")
def _physiology_not_run(data):
  return _script("validate_docs").not_run_table(data["results"]["not_run"])


@renderer("scripts/validate_docs.py", "settings_table")
def _physiology_settings(data):
  return _script("validate_docs").settings_table(data["results"]["settings"])


@renderer("scripts/loop_study.py", "loops_table")
def _loop_loops_table(data):
  return _script("loop_study").loops_table(data["results"])


@renderer("scripts/loop_study.py", "gains_table")
def _loop_gains_table(data):
  return _script("loop_study").gains_table(data["results"])


@renderer("scripts/loop_study.py", "grids_table")
def _loop_grids_table(data):
  return _script("loop_study").grids_table(data["results"])


@renderer("scripts/loop_study.py", "findings")
def _loop_findings(data):
  return _script("loop_study").findings(data["results"])


@renderer("scripts/loop_study.py", "steps_table")
def _loop_steps_table(data):
  return _script("loop_study").scenario_table(data["results"], "steps")


@renderer("scripts/loop_study.py", "onoff_table")
def _loop_onoff_table(data):
  return _script("loop_study").scenario_table(data["results"], "onoff")


@renderer("scripts/loop_study.py", "gait_table")
def _loop_gait_table(data):
  return _script("loop_study").scenario_table(data["results"], "gait")


@renderer("scripts/clinical_control.py", "findings")
def _clinical_findings(data):
  return _script("clinical_control").findings(data["results"])


@renderer("scripts/clinical_control.py", "steps_table")
def _clinical_steps_table(data):
  return _script("clinical_control").table(data["results"], "steps")


@renderer("scripts/clinical_control.py", "gait_table")
def _clinical_gait_table(data):
  return _script("clinical_control").table(data["results"], "gait")


@renderer("scripts/clinical_control.py", "mismatch_table")
def _clinical_mismatch_table(data):
  return _script("clinical_control").mismatch_table(data["results"])


@renderer("scripts/clinical_control.py", "budget_table")
def _clinical_budget_table(data):
  return _script("clinical_control").budget_table(data["results"])


@renderer("scripts/optimal_study.py", "limit_table")
def _optimal_limit_table(data):
  return _script("optimal_study").limit_table(data)


@renderer("scripts/optimal_study.py", "nmpc_table")
def _optimal_nmpc_table(data):
  return _script("optimal_study").nmpc_table(data)


@renderer("scripts/clinical_control.py", "machine", table=False)
def _clinical_machine(data):
  return _machine(data)


@renderer("scripts/loop_study.py", "machine", table=False)
def _loop_machine(data):
  return _machine(data)


@renderer("scripts/fatigue_study.py", "table")
def _fatigue_table(data):
  return _script("fatigue_study").table(data["results"])


@renderer("scripts/fatigue_study.py", "cycles_table")
def _fatigue_cycles_table(data):
  return _script("fatigue_study").cycles_table(data["results"])


@renderer("scripts/fatigue_study.py", "machine", table=False)
def _fatigue_machine(data):
  return _machine(data)


# --- value blocks ---------------------------------------------------------------------------

def _walk(data: Any, path: str) -> list[Any]:
  """The values at a '/'-separated path; ``*`` takes every item of a list or dict, ``F=X`` the
  items of a list whose field F equals the number X."""
  values = [data]
  for key in path.split("/"):
    nxt = []
    for v in values:
      if key == "*":
        nxt.extend(v.values() if isinstance(v, dict) else v)
      elif isinstance(v, list) and "=" in key:  # the items whose field equals a number
        field, want = key.split("=", 1)
        nxt.extend(x for x in v if isinstance(x, dict) and x.get(field) == float(want))
      elif isinstance(v, list):
        nxt.append(v[int(key)])
      elif isinstance(v, dict) and key in v:
        nxt.append(v[key])
      else:
        raise DocsError(f"no key {key!r} in the path {path!r}")
    values = nxt
  return values


def _value(data: Any, spec: str) -> str:
  words = spec.split(" ")
  if len(words) < 3 or words[0] != "value":
    raise DocsError(f"not a block name nor 'value [min|max|median|count|sum] PATH FORMAT': "
                    f"{spec!r}")
  reduce = None
  if words[1] in ("min", "max", "median", "count", "sum"):
    reduce = {"min": min, "max": max, "median": statistics.median, "count": len,
              "sum": math.fsum}[words[1]]
    words = words[1:]
  path, fmt = " ".join(words[1:-1]), words[-1]
  values = _walk(data, path)
  if reduce is not None:
    values = [reduce(values)]
  elif len(values) != 1:
    raise DocsError(f"{path!r} names {len(values)} values: add min or max")
  factor = 1.0
  if "*" in fmt:
    fmt, scale = fmt.split("*", 1)
    factor = float(scale)
  value = values[0]
  if isinstance(value, bool) or not isinstance(value, (int, float)):
    raise DocsError(f"{path!r} is {value!r}, not a number")
  return format(value * factor if factor != 1.0 else value, fmt)


# --- pages ----------------------------------------------------------------------------------

def _load(script: str, root: Path, cache: dict) -> Any:
  if script not in DATA_FILES:
    raise DocsError(f"unknown script {script!r} (scripts/docs_pages.py DATA_FILES)")
  if script not in cache:
    path = root / DATA_FILES[script]
    if not path.is_file():
      raise DocsError(f"{DATA_FILES[script]} is missing: run python {script}")
    cache[script] = json.loads(path.read_text())
  return cache[script]


def render_block(script: str, spec: str, root: Path = ROOT, cache: dict | None = None) -> str:
  """The body of one block, from its script's JSON."""
  data = _load(script, root, {} if cache is None else cache)
  try:
    if (script, spec) in RENDERERS:
      return RENDERERS[(script, spec)](data)
    return _value(data, spec)
  except (KeyError, IndexError, TypeError, ValueError) as err:  # data of another shape
    raise DocsError(f"{DATA_FILES[script]} has no {spec!r} ({type(err).__name__}: {err}): "
                    f"rerun python {script}") from None


def _check_markers(text: str) -> None:
  if text.count(BEGIN) != len(BLOCK.findall(text)) or text.count(END) != text.count(BEGIN):
    raise DocsError("a begin marker without its end marker (or the reverse)")


def render_page(text: str, root: Path = ROOT, cache: dict | None = None) -> str:
  """The page with every block's body rendered afresh."""
  cache = {} if cache is None else cache
  _check_markers(text)
  return BLOCK.sub(lambda m: (f"{BEGIN} {m['script']}: {m['spec']} -->"
                              + render_block(m["script"], m["spec"], root, cache) + END), text)


def blocks(text: str) -> list[re.Match]:
  return list(BLOCK.finditer(text))


def differences(root: Path = ROOT, pages: tuple[str, ...] = PAGES) -> list[str]:
  """One message per block whose body differs from what its script's JSON gives: the page and
  the line of the block's first differing line, the block, and that line as the page has it and
  as the JSON gives it."""
  problems = []
  cache: dict = {}
  for page in pages:
    path = root / page
    if not path.is_file():
      problems.append(f"{page}: missing")
      continue
    text = path.read_text()
    try:
      _check_markers(text)
    except DocsError as err:
      problems.append(f"{page}: {err}")
      continue
    for m in blocks(text):
      line = text.count("\n", 0, m.start()) + 1
      where = f"{page}:{line}: block '{m['script']}: {m['spec']}'"
      try:
        want = render_block(m["script"], m["spec"], root, cache)
      except DocsError as err:
        problems.append(f"{where}: {err}")
        continue
      if m["body"] != want:
        have_lines, want_lines = m["body"].split("\n"), want.split("\n")
        n = next((i for i, (a, b) in enumerate(zip(have_lines, want_lines)) if a != b),
                 min(len(have_lines), len(want_lines)))
        have = have_lines[n] if n < len(have_lines) else "<end of block>"
        wanted = want_lines[n] if n < len(want_lines) else "<end of block>"
        problems.append(f"{page}:{line + n}: block '{m['script']}: {m['spec']}' (begun on line "
                        f"{line}): the page has {have!r}; {DATA_FILES[m['script']]} gives "
                        f"{wanted!r}")
  return problems


def write(root: Path = ROOT, pages: tuple[str, ...] = PAGES) -> list[str]:
  """Rewrites every page's blocks; returns the pages that changed. Every page is rendered
  before any is written, so a page that cannot be rendered leaves all of them as they were."""
  cache: dict = {}
  rendered = {}
  for page in pages:
    text = (root / page).read_text()
    new = render_page(text, root, cache)
    if new != text:
      rendered[page] = new
  for page, new in rendered.items():
    (root / page).write_text(new)
  return list(rendered)


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  mode = parser.add_mutually_exclusive_group(required=True)
  mode.add_argument("--write", action="store_true", help="rewrite the blocks from the JSON")
  mode.add_argument("--check", action="store_true", help="exit 1 where a page disagrees")
  parser.add_argument("--root", type=Path, default=ROOT,
                      help="repository root holding the pages and the data (default this one)")
  args = parser.parse_args(argv)
  if args.write:
    try:
      changed = write(args.root)
    except DocsError as err:
      print(f"docs_pages: {err}", file=sys.stderr)
      return 1
    print("rewrote " + (", ".join(changed) if changed else "nothing: every page was current"))
    return 0
  problems = differences(args.root)
  for p in problems:
    print(p, file=sys.stderr)
  if problems:
    print(f"docs_pages: {len(problems)} block(s) disagree with their scripts' output; rerun the "
          "script, then python scripts/docs_pages.py --write", file=sys.stderr)
    return 1
  print("docs_pages: every generated block agrees with its script's output")
  return 0


if __name__ == "__main__":
  sys.exit(main())
