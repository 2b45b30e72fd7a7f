"""What docs/identification.md says: which protocol identifies which parameter, and how well.

    python scripts/identify_study.py [--quick] [--data FILE]

A known knee (the ``paper`` preset with Riener's fatigue on the quadriceps, and nine parameters
moved from their starting values by the factors of :data:`TRUTH`, each a different one) is
recorded by ``fesmj record``'s protocols (:mod:`fesmj.identify.protocols`: the sensor's and the
torque's noise, seed :data:`SEED`), one at a time and all together, and every recording set is
fitted from the starting knee over all nine parameters (:func:`fesmj.identify.identify`), so
that the report says, per protocol, which parameters it identifies (a 95 % interval narrower
than half the value), each estimate's error against the truth and whether its interval covers
it. Free knees are replayed on the analytic twin and every run takes a 1 ms step (recording and
fit alike) [choice: the study's cost; a slow test of ``tests/test_identify.py`` checks the
MuJoCo path at the MJCF's step on a noisy multisine, docs/identification.md says to which bars].

Writes FILE (default docs/data/identify_study.json); ``python scripts/docs_pages.py --write``
renders the page's table from it. About two minutes on two shared cores; ``--quick`` (two
protocols, three parameters) for the test.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _docs_data
from _docs_data import DATA, machine, write_data

PRESET = "paper"
#: The recorded knee's settings beside the preset's (not fitted): a fatiguing quadriceps.
FIXED = {"quadriceps.fatigue.model": "riener"}
#: Each fitted parameter's true value over its starting value [choice: 10-30 %, distinct].
TRUTH = {"body.inertia_kgm2": 1.1, "joint.damping_nms": 1.3, "quadriceps.max_force_n": 1.2,
         "quadriceps.max_stiffness_n_per_m": 0.8, "stim.contraction_rate_per_s": 1.15,
         "stim.relaxation_rate_per_s": 0.75, "stim.threshold_charge_uc": 1.25,
         "quadriceps.fatigue.fatigue_time_s": 0.85, "hamstrings.max_force_n": 0.9}
#: The recording sets fitted: name -> protocols recorded.
SETS = {"pendulum": ("pendulum",), "twitches": ("twitches",),
        "isometric_timing": ("isometric_timing",), "fatigue": ("fatigue",),
        "multisine": ("multisine",),
        "all": ("pendulum", "twitches", "fatigue", "multisine")}
QUICK_SETS = {"twitches": ("twitches",), "pendulum": ("pendulum",)}
QUICK_KEYS = ("body.inertia_kgm2", "quadriceps.max_force_n", "stim.threshold_charge_uc")
SEED = 1
TIMESTEP_S = 1e-3


def study(sets: dict, keys: tuple[str, ...], folder: Path) -> dict:
  from fesmj.cli import main
  from fesmj.config import RunConfig
  from fesmj.identify import identify
  start = RunConfig.parse(FIXED, preset=PRESET)
  starting = {k: _value(start, k) for k in keys}
  truth = {k: starting[k] * TRUTH[k] for k in keys}
  true_sets = [a for k, v in {**FIXED, **{k: repr(v) for k, v in truth.items()}}.items()
               for a in ("--set", f"{k}={v}")]
  made = {}
  for protocol in sorted({p for ps in sets.values() for p in ps}):
    path = folder / f"{protocol}.csv"
    status = main(["record", protocol, str(path), "--preset", PRESET, *true_sets, "--seed",
                   str(SEED), "--backend", "analytic", "--timestep-s", f"{TIMESTEP_S:g}"])
    assert status == 0, protocol
    made[protocol] = str(path)
  rows = []
  for name, protocols in sets.items():
    began = time.perf_counter()
    ident = identify([made[p] for p in protocols], keys, preset=PRESET, overrides=FIXED,
                     backend="analytic", timestep_s=TIMESTEP_S)
    estimates = {}
    for e in ident.fit.estimates:
      t = truth[e.key]
      estimates[e.key] = dict(
          value=e.value, truth=t, start=e.start, error_pct=100 * (e.value / t - 1),
          ci95=None if e.ci95 is None else list(e.ci95),
          ci_half_width_pct=None if e.ci95 is None else 50 * (e.ci95[1] - e.ci95[0]) / e.value,
          identifiable=e.identifiable, at_bound=e.at_bound,
          covers_truth=e.ci95 is not None and e.ci95[0] <= t <= e.ci95[1])
    rows.append(dict(set=name, protocols=list(protocols), estimates=estimates,
                     residual_rms=ident.fit.residual_rms, warnings=list(ident.fit.warnings),
                     simulations=ident.fit.evaluations, wall_s=time.perf_counter() - began))
    print(f"{name}: {sum(e['identifiable'] for e in estimates.values())} of {len(keys)} "
          f"identifiable, {ident.fit.evaluations} simulations", file=sys.stderr)
  return dict(preset=PRESET, fixed=FIXED, truth_over_start=TRUTH, seed=SEED,
              timestep_s=TIMESTEP_S, keys=list(keys), sets=rows)


def _value(config, key: str) -> float:
  record = config.stimulation if key.startswith("stim.") else config.plant
  for name in key.removeprefix("stim.").split("."):
    record = getattr(record, name)
  return float(record)


SHORT = {"body.inertia_kgm2": "I", "joint.damping_nms": "F_v", "quadriceps.max_force_n": "F0 q",
         "quadriceps.max_stiffness_n_per_m": "K0 q", "stim.contraction_rate_per_s": "U_c",
         "stim.relaxation_rate_per_s": "U_r", "stim.threshold_charge_uc": "Q_th",
         "quadriceps.fatigue.fatigue_time_s": "T_fat q", "hamstrings.max_force_n": "F0 h"}


def table(results: dict) -> str:
  """Markdown: one row per recording set, one column per parameter: the error and 95 %
  half-width (% of the value) where identifiable, "—" where not; † where the interval misses
  the truth."""
  keys = results["keys"]
  lines = ["| recordings | " + " | ".join(SHORT.get(k, k) for k in keys) + " |",
           "|---|" + "---|" * len(keys)]
  for row in results["sets"]:
    cells = []
    for k in keys:
      e = row["estimates"][k]
      if not e["identifiable"]:
        cells.append("—")
      else:
        cells.append(f"{e['error_pct']:+.1f} ± {e['ci_half_width_pct']:.1f}"
                     + ("" if e["covers_truth"] else " †"))
    lines.append(f"| {' + '.join(row['protocols'])} | " + " | ".join(cells) + " |")
  return "\n".join(lines)


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--quick", action="store_true")
  parser.add_argument("--data", default=str(DATA / "identify_study.json"))
  args = parser.parse_args(argv)
  started = machine()
  with tempfile.TemporaryDirectory() as folder:
    results = study(QUICK_SETS if args.quick else SETS,
                    QUICK_KEYS if args.quick else tuple(TRUTH), Path(folder))
  write_data(args.data, results, started=started)
  print(table(results))
  return 0


if __name__ == "__main__":
  sys.exit(main())
