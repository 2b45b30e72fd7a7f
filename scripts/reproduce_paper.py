"""Reproduces the paper's Figs. 6-9 and compares every controller on every scenario.

    python scripts/reproduce_paper.py [--out docs/figures] [--workers 2] [--backend mujoco]

Writes into OUT:
- ``fig6.png``: steps, HOSM with co-contraction: knee angle vs reference, sliding variable s.
- ``fig7.png``: the same run: stimulation currents I_q, I_h and the control u.
- ``fig8.png``: On-Off (xi = 0): knee angle vs reference and the alternating currents.
- ``fig9.png``: Winter's gait at natural cadence: the paper's gains, the same slowed fourfold,
  and the remedies found (docs/paper.md, the gait study).
- ``readings_steps.png``, ``readings_onoff.png``, ``readings_gait.png``: Figs. 6-7, 8 and 9
  under both readings of the paper's law (``ctrl.form=integral``, the printed eqs. 8 and 13, and
  ``ctrl.form=direct``, u = -V_M sign(y2 - g(y1)); docs/paper.md), side
  by side, the paper's gains, with the currents and the delivered charge.
- ``controller_table.md``, ``gait_study.md`` and ``readings_table.md``: the tables printed here.
- ``results.json``: every run's metrics (the readings' runs also their switching:
  ``u_sign_changes_per_s`` and ``largest_current_step_ma``) under ``results``, with the script,
  command, date, fesmj version and the machine's versions (``_docs_data.write_data``).

All runs use the paper body preset and the MJCF model (``--backend analytic`` uses the twin).
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _docs_data
from _docs_data import machine, write_data  # noqa: E402

#: (row label, controller, overrides) of the controller table: the HOSM with the paper's gains,
#: the HOSM with a faster V_M (the gait study's remedy), and the tuned baselines.
CONTROLLERS = (("hosm", "hosm", {}), ("hosm, V_M = 40", "hosm", {"ctrl.max_rate_per_s": 40}),
               ("super_twisting", "super_twisting", {}), ("smc", "smc", {}),
               ("pid", "pid", {}))
SCENARIOS = ("steps", "onoff", "gait")

#: The two readings of the paper's law (``ctrl.form``), each with the paper's gains; their runs
#: keep every physics step (``record_every=1``), so the bang-bang switching at the sampling
#: rate and its charge are counted exactly.
READINGS = (("integral", "printed eqs. 8, 13: u integrated"),
            ("direct", "u = -V_M sign(y2 - g(y1))"))

#: The gait study: (label, controller, overrides). Each is one avenue issue 3 asked about.
GAIT_STUDY = (
    ("HOSM, paper gains (V_M = 1)", "hosm", {}),
    ("  same, gait slowed 2x", "hosm", {"scenario.time_scale": 2}),
    ("  same, gait slowed 4x", "hosm", {"scenario.time_scale": 4}),
    ("  + Levant differentiator for y2", "hosm", {"ctrl.differentiator": "levant"}),
    ("  + inverse-model feedforward", "hosm", {"ctrl.feedforward": "inverse_model"}),
    ("HOSM, V_M = 10", "hosm", {"ctrl.max_rate_per_s": 10}),
    ("HOSM, V_M = 40", "hosm", {"ctrl.max_rate_per_s": 40}),
    ("HOSM, V_M = 80", "hosm", {"ctrl.max_rate_per_s": 80}),
    ("HOSM, V_M = 40 + feedforward", "hosm",
     {"ctrl.max_rate_per_s": 40, "ctrl.feedforward": "inverse_model"}),
    ("HOSM, V_M = 40, control at 1 kHz", "hosm", {"ctrl.max_rate_per_s": 40,
                                                  "ctrl.period_s": 1e-3}),
    ("HOSM, V_M = 40, muscle 2x faster", "hosm",
     {"ctrl.max_rate_per_s": 40, "stim.contraction_rate_per_s": 60,
      "stim.relaxation_rate_per_s": 30}),
    ("super-twisting (default gains)", "super_twisting", {}),
    ("super-twisting + feedforward", "super_twisting", {"ctrl.feedforward": "inverse_model"}),
    ("PID (default gains)", "pid", {}),
)


def _run(job):
  from fesmj.errors import SimulationError
  from fesmj.tracking import run_tracking
  key, scenario, controller, overrides, backend = job
  every = 1 if key[0] == "readings" else 10
  try:
    run = run_tracking(scenario, controller=controller, backend=backend, overrides=overrides,
                       record_every=every)
  except SimulationError as err:
    return key, None, str(err)
  if key[0] == "readings":
    run = _with_switching(run)
  return key, run, None


def _with_switching(run):
  """The run with its switching in the metrics: how often u changes sign (per second; the
  driven muscle swaps) and the largest change of either current between two recorded steps
  (mA; the run keeps every physics step, one control sample each)."""
  import dataclasses

  import numpy as np
  u = np.sign(run.control)
  u = u[u != 0.0]
  changes = int(np.count_nonzero(u[1:] != u[:-1]))
  span = float(run.sim.time_s[-1] - run.sim.time_s[0])
  step = float(np.abs(np.diff(run.sim.current_ma, axis=0)).max())
  metrics = {**run.metrics, "u_sign_changes_per_s": changes / span,
             "largest_current_step_ma": step}
  return dataclasses.replace(run, metrics=metrics)


def cumulative_charge_mc(run):
  """(N, 2) charge delivered to each muscle up to each recorded row (mC), the running sum of
  :func:`fesmj.metrics.tracking_metrics`' ``charge_mc`` (its last row equals it)."""
  import numpy as np
  sim = run.sim
  frequency = run.config["stimulation"]["frequency_hz"]
  rate = sim.current_ma[:-1] * sim.pulse_width_us[:-1, None] * frequency  # mA us Hz = nC/s
  steps = rate * np.diff(sim.time_s)[:, None]
  return np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0) * 1e-6])


def _fmt_list(values, fmt="{:.2f}"):
  return " / ".join("never" if v is None else fmt.format(v) for v in values)


def controller_table(runs) -> str:
  lines = ["| scenario | controller | RMS error (deg) | settle time per step (s) | "
           "hold RMS per hold (deg) | peak I_q / I_h (mA) | charge q / h (mC) |",
           "|---|---|---|---|---|---|---|"]
  for scenario in SCENARIOS:
    for controller, _, _ in CONTROLLERS:
      run, err = runs[("table", scenario, controller)]
      if run is None:
        lines.append(f"| {scenario} | {controller} | failed: {err} | | | | |")
        continue
      m = run.metrics
      steps = _fmt_list(m["settle_time_s"]) if m["settle_time_s"] else "-"
      holds = _fmt_list(m["hold_rms_error_deg"]) if m["hold_rms_error_deg"] else "-"
      i, q = m["max_current_ma"], m["charge_mc"]
      lines.append(f"| {scenario} | {controller} | {m['rms_error_deg']:.2f} | {steps} | {holds} "
                   f"| {i['quadriceps']:.0f} / {i['hamstrings']:.0f} "
                   f"| {q['quadriceps']:.2f} / {q['hamstrings']:.2f} |")
  return "\n".join(lines)


def gait_table(runs) -> str:
  lines = ["| gait, 5 strides (RMS from the 2nd stride) | RMS error (deg) | max error (deg) | "
           "peak I_q / I_h (mA) |", "|---|---|---|---|"]
  for label, _, _ in GAIT_STUDY:
    run, err = runs[("gait", label)]
    if run is None:
      lines.append(f"| {label.strip()} | failed: {err} | | |")
      continue
    m = run.metrics
    i = m["max_current_ma"]
    lines.append(f"| {label.strip()} | {m['rms_error_deg']:.2f} | {m['max_abs_error_deg']:.1f} | "
                 f"{i['quadriceps']:.0f} / {i['hamstrings']:.0f} |")
  return "\n".join(lines)


def readings_table(runs) -> str:
  """Both readings of the paper's law on the paper's three scenarios (paper gains)."""
  lines = ["| scenario | reading (`ctrl.form`) | RMS error (deg) | settle time per step (s) | "
           "hold RMS per hold (deg) | peak I_q / I_h (mA) | charge q / h (mC) | "
           "u sign changes per s | largest current step (mA) |",
           "|---|---|---|---|---|---|---|---|---|"]
  for scenario in SCENARIOS:
    for form, law in READINGS:
      run, err = runs[("readings", scenario, form)]
      label = f"`{form}`: {law}"
      if run is None:
        lines.append(f"| {scenario} | {label} | failed: {err} | | | | | | |")
        continue
      m = run.metrics
      steps = _fmt_list(m["settle_time_s"]) if m["settle_time_s"] else "-"
      holds = _fmt_list(m["hold_rms_error_deg"]) if m["hold_rms_error_deg"] else "-"
      i, q = m["max_current_ma"], m["charge_mc"]
      lines.append(f"| {scenario} | {label} | {m['rms_error_deg']:.2f} | {steps} | {holds} "
                   f"| {i['quadriceps']:.0f} / {i['hamstrings']:.0f} "
                   f"| {q['quadriceps']:.2f} / {q['hamstrings']:.2f} "
                   f"| {m['u_sign_changes_per_s']:.0f} | {m['largest_current_step_ma']:.2f} |")
  return "\n".join(lines)


#: The window (start, length in s) of the readings figures' ``zoom`` panel: 5 ms (50 samples)
#: inside the 130 deg hold of the steps and in the third stride of the gait.
ZOOM_S = {"steps": (3.0, 0.005), "onoff": (3.0, 0.005), "gait": (5.0, 0.005)}


def _readings_figure(runs, scenario: str, panels, title: str, path: Path) -> bool:
  """One figure of ``scenario``: a column per reading, a row per panel (``charge``: the
  cumulative charge per muscle; ``zoom``: the currents over :data:`ZOOM_S`, sample by
  sample)."""
  from matplotlib.figure import Figure

  from fesmj.outputs.run_files import draw_panel
  pair = [(form, runs[("readings", scenario, form)][0]) for form, _ in READINGS]
  if any(run is None for _, run in pair):
    return False
  fig = Figure(figsize=(11, 1.9 * len(panels) + 0.8), layout="constrained")
  axes = fig.subplots(len(panels), len(pair), squeeze=False)
  for col, (form, run) in enumerate(pair):
    for row, panel in enumerate(panels):
      ax = axes[row, col]
      if panel == "charge":
        charge = cumulative_charge_mc(run)
        ax.plot(run.sim.time_s, charge[:, 0], color="C1", lw=1.1, label="quadriceps")
        ax.plot(run.sim.time_s, charge[:, 1], color="C2", lw=1.1, ls=":", label="hamstrings")
        ax.set_ylabel("delivered charge (mC)")
        ax.legend(loc="best", fontsize=8)
      elif panel == "zoom":
        start, length = ZOOM_S[scenario]
        t = run.sim.time_s
        inside = (t >= start) & (t <= start + length)
        ax.step(1e3 * (t[inside] - start), run.sim.current_ma[inside, 0], where="post",
                color="C1", lw=1.1, label="I_q quadriceps")
        ax.step(1e3 * (t[inside] - start), run.sim.current_ma[inside, 1], where="post",
                color="C2", lw=1.1, ls=":", label="I_h hamstrings")
        ax.set_xlabel(f"time after {start:g} s (ms)", fontsize=8)
        ax.set_ylabel("current (mA)")
        ax.legend(loc="best", fontsize=8)
      else:
        draw_panel(ax, run, panel)
    m = run.metrics
    total = sum(m["charge_mc"].values())
    axes[0, col].set_title(f"ctrl.form={form}: RMS {m['rms_error_deg']:.2f} deg, charge "
                           f"{total:.1f} mC", fontsize=9)
    for row, panel in enumerate(panels):
      if panel != "zoom":
        axes[row, col].set_xlabel("time (s)", fontsize=8)
        if scenario == "gait":
          axes[row, col].axvline(m["evaluation_start_s"], color="0.7", lw=0.8)
  fig.suptitle(title)
  fig.savefig(path, format="png", dpi=100)
  return True


def _figures(runs, out: Path) -> list[Path]:
  import matplotlib
  matplotlib.use("Agg")
  import numpy as np
  from matplotlib.figure import Figure

  from fesmj.outputs.run_files import draw_panel, plot_run

  written = []
  steps = runs[("table", "steps", "hosm")][0]
  onoff = runs[("table", "onoff", "hosm")][0]
  for name, run, panels, title in (
      ("fig6.png", steps, ("angle", "sliding"),
       "Fig. 6: steps, HOSM with co-contraction: a) knee angle, b) sliding variable"),
      ("fig7.png", steps, ("currents", "control"),
       "Fig. 7: a) stimulation currents (co-contraction), b) control u"),
      ("fig8.png", onoff, ("angle", "currents"),
       "Fig. 8: On-Off (xi = 0): a) knee angle, b) stimulation currents")):
    if run is None:
      continue
    with open(out / name, "wb") as f:
      plot_run(run, f, panels=panels, title=title, figsize=(8, 5.2))
    written.append(out / name)
  rows = [label for label in ("HOSM, paper gains (V_M = 1)", "  same, gait slowed 4x",
                              "HOSM, V_M = 40", "HOSM, V_M = 40 + feedforward")
          if runs[("gait", label)][0] is not None]
  fig = Figure(figsize=(8, 2.2 * len(rows) + 0.6), layout="constrained")
  axes = np.atleast_1d(fig.subplots(len(rows), 1))
  for ax, label in zip(axes, rows):
    run = runs[("gait", label)][0]
    draw_panel(ax, run, "angle")
    ax.axvline(run.metrics["evaluation_start_s"], color="0.7", lw=0.8)
    ax.set_title(f"{label.strip()}: RMS {run.metrics['rms_error_deg']:.1f} deg", fontsize=9)
  axes[-1].set_xlabel("time (s)")
  fig.suptitle("Fig. 9: HOSM tracking Winter's knee flexion (grey line: RMS counted from here)")
  fig.savefig(out / "fig9.png", format="png", dpi=100)
  written.append(out / "fig9.png")
  for scenario, panels, title in (
      ("steps", ("angle", "sliding", "control", "currents", "zoom", "charge"),
       "Figs. 6-7 under both readings (paper gains, co-contraction xi = 0.2): angle, s, u, "
       "currents (and 5 ms of them), charge"),
      ("onoff", ("angle", "currents", "zoom", "charge"),
       "Fig. 8 under both readings (On-Off, xi = 0): angle, currents (and 5 ms of them), "
       "charge"),
      ("gait", ("angle", "currents", "zoom", "charge"),
       "Fig. 9 under both readings (paper gains, natural cadence; grey line: RMS counted from "
       "here)")):
    path = out / f"readings_{scenario}.png"
    if _readings_figure(runs, scenario, panels, title, path):
      written.append(path)
  return written


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--out", default="docs/figures", help="folder for figures and tables")
  parser.add_argument("--workers", type=int, default=2, help="parallel processes (default 2)")
  parser.add_argument("--backend", default="mujoco", help="mujoco (default) or analytic")
  args = parser.parse_args(argv)
  started = machine()
  out = Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  jobs = [(("table", s, label), s, c, o, args.backend) for s in SCENARIOS
          for label, c, o in CONTROLLERS]
  jobs += [(("gait", label), "gait", c, o, args.backend) for label, c, o in GAIT_STUDY]
  jobs += [(("readings", s, form), s, "hosm", {"ctrl.form": form}, args.backend)
           for s in SCENARIOS for form, _ in READINGS]
  start = time.perf_counter()
  runs = {}
  with multiprocessing.get_context("spawn").Pool(max(1, args.workers)) as pool:
    for n, (key, run, err) in enumerate(pool.imap_unordered(_run, jobs), start=1):
      runs[key] = (run, err)
      if sys.stderr.isatty():
        print(f"\r  {n}/{len(jobs)} runs, {time.perf_counter() - start:.0f} s", end="",
              file=sys.stderr, flush=True)
  if sys.stderr.isatty():
    print(file=sys.stderr)
  table, gait, readings = controller_table(runs), gait_table(runs), readings_table(runs)
  print("Controllers on the paper's scenarios (paper preset, MuJoCo, 1e-4 s RK4):\n")
  print(table)
  print("\nGait at natural cadence unless noted:\n")
  print(gait)
  print("\nBoth readings of the paper's law (paper gains, every physics step kept):\n")
  print(readings)
  (out / "controller_table.md").write_text(table + "\n")
  (out / "gait_study.md").write_text(gait + "\n")
  (out / "readings_table.md").write_text(readings + "\n")
  results = {" | ".join(map(str, k)): (r.metrics if r is not None else {"failed": e})
             for k, (r, e) in runs.items()}
  write_data(out / "results.json", results, started=started)
  written = _figures(runs, out)
  print(f"\nwrote {', '.join(str(p) for p in written)} and the tables into {out} "
        f"({time.perf_counter() - start:.0f} s)")
  return 0


if __name__ == "__main__":
  sys.exit(main())
