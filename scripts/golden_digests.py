"""Digests of fesmj's documented outputs, so that a refactor can prove it changed no result.

Each case runs commands of the command line in-process (``fesmj run``, ``fesmj compare``,
``fesmj sweep``, ``fesmj render --still``) into a temporary folder and hashes what they wrote:
the CSV bytes, the metrics JSON without its wall-clock fields, the PNG bytes. The render case
was recorded, like the others, on the code before the restructuring (commit c99b007).
``--write`` stores them in ``tests/data/golden_digests.json`` (done once, on the code whose
results are the reference); ``--check`` (the default) recomputes and compares, exiting 1 on any
difference. ``tests/test_golden.py`` runs the same check per case.

Usage::

  python scripts/golden_digests.py --write [--only CASE ...]
  python scripts/golden_digests.py --add-versions   # all the same here: these versions hold too
  python scripts/golden_digests.py [--only CASE ...]
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import sys
import tempfile
from pathlib import Path

GOLDEN = Path(__file__).resolve().parents[1] / "tests" / "data" / "golden_digests.json"

#: case name -> (argv after ``fesmj``, or a list of them run in turn; files to hash). ``{out}``
#: is the case's output folder.
CASES: dict[str, tuple[list[str], list[str]]] = {}
for _scenario in ("steps", "onoff", "gait"):
  for _backend in ("mujoco", "analytic"):
    CASES[f"run-{_scenario}-{_backend}"] = (
        ["run", _scenario, "--backend", _backend, "--json", "--no-plots", "--out", "{out}"],
        ["timeseries.csv", "metrics.json"])
for _controller in ("super_twisting", "smc", "pid"):
  CASES[f"run-steps-mujoco-{_controller}"] = (
      ["run", "steps", "--controller", _controller, "--duration-s", "5", "--json", "--no-plots",
       "--out", "{out}"], ["timeseries.csv", "metrics.json"])
for _scenario in ("alternating", "quad_burst", "ramp"):
  CASES[f"compare-{_scenario}"] = (
      ["compare", _scenario, "--json", "--no-plots", "--out", "{out}"],
      ["comparison.csv", "metrics.json"])
# A still frame of a run's video (the renderer's pixels: scene, ghost, tendon colours, panel).
CASES["render-steps-still"] = (
    [["run", "steps", "--duration-s", "2", "--no-plots", "--out", "{out}"],
     ["render", "{out}", "--still", "1.5", "--width", "320", "--height", "240",
      "--panel-width", "200"]], ["still.png"])
CASES["sweep-steps-seed7"] = (
    ["sweep", "steps", "--n", "2", "--uncertainty", "0.2", "--seed", "7", "--duration-s", "3",
     "--json", "--no-plots", "--out", "{out}"], ["runs.csv"])


#: Outputs added after the digests were recorded, left out of the digest so that the recorded
#: ones still prove every earlier output unchanged: the sensor's two time-series columns (the
#: true angle and velocity for the ideal sensor, checked in tests/test_patient_loop.py), the
#: muscles' fitness (1 without fatigue, checked in tests/test_fatigue.py) and the loop's
#: metrics (profile, device, sensor, seed, clipped commands, pulses).
ADDED_COLUMNS = ("angle_measured_deg", "velocity_estimated_deg_s", "fitness_q", "fitness_h",
                 "fitness_mujoco_q", "fitness_mujoco_h", "fitness_analytic_q",
                 "fitness_analytic_h")
ADDED_METRICS = ("profile", "stimulator", "sensor", "seed", "clipped_commands", "pulses")


def _strip_wall(value):
  """The JSON value without wall-clock timings (they differ run to run) and without the
  metrics added since the recording (:data:`ADDED_METRICS`)."""
  if isinstance(value, dict):
    return {k: _strip_wall(v) for k, v in value.items()
            if not k.startswith("wall") and k not in ADDED_METRICS}
  if isinstance(value, list):
    return [_strip_wall(v) for v in value]
  return value


def _digest(path: Path) -> str:
  data = path.read_bytes()
  if path.suffix == ".json":
    data = json.dumps(_strip_wall(json.loads(data)), sort_keys=True).encode()
  elif path.name in ("runs.csv", "timeseries.csv", "comparison.csv"):
    # runs.csv carries a wall_s column; both may carry columns added since the recording.
    lines = data.decode().splitlines(keepends=path.name != "runs.csv")
    ends = [line[len(line.rstrip("\r\n")):] for line in lines]
    lines = [line.rstrip("\r\n") for line in lines]
    header = lines[0].split(",")
    keep = [i for i, name in enumerate(header)
            if not name.startswith("wall") and name not in ADDED_COLUMNS]
    if path.name == "runs.csv":
      data = "\n".join(",".join(row.split(",")[i] for i in keep) for row in lines).encode()
    else:
      data = "".join(",".join(row.split(",")[i] for i in keep) + end
                     for row, end in zip(lines, ends)).encode()
  return hashlib.sha256(data).hexdigest()


def case_digests(name: str) -> dict[str, str]:
  """Runs case ``name`` and returns {file: sha256}."""
  from fesmj.cli import main

  argv, files = CASES[name]
  with tempfile.TemporaryDirectory() as tmp:
    out = Path(tmp) / "out"
    for command in (argv if isinstance(argv[0], list) else [argv]):
      with contextlib.redirect_stdout(io.StringIO()):
        status = main([a.replace("{out}", str(out)) for a in command])
      if status != 0:
        raise RuntimeError(f"case {name} exited {status}")
    return {f: _digest(out / f) for f in files}


def current_versions() -> dict[str, str]:
  """Versions the digests depend on (bitwise results may change with any of them)."""
  import mujoco
  import numpy
  import scipy
  return dict(mujoco=mujoco.__version__, numpy=numpy.__version__, scipy=scipy.__version__)


def main(argv: list[str] | None = None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--write", action="store_true", help="store the digests (reference run)")
  parser.add_argument("--only", nargs="*", default=None, help="cases to run (default all)")
  parser.add_argument("--add-versions", action="store_true",
                      help="after a check of every case that finds all the same, record this "
                           "interpreter's versions as ones the digests hold for")
  args = parser.parse_args(argv)
  names = args.only or list(CASES)
  stored = json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}
  bad = 0
  for name in names:
    got = case_digests(name)
    if args.write:
      stored[name] = got
      print(f"{name}: recorded")
    elif stored.get(name) != got:
      bad += 1
      print(f"{name}: DIFFERS {got} != {stored.get(name)}")
    else:
      print(f"{name}: same")
  if args.write:
    stored["_versions"] = current_versions()
    stored["_also_verified"] = []
  elif args.add_versions and not bad and args.only is None:
    if current_versions() not in verified_versions(stored):
      stored.setdefault("_also_verified", []).append(current_versions())
    print(f"digests hold for {current_versions()}")
  if args.write or args.add_versions:
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    GOLDEN.write_text(json.dumps(stored, indent=1, sort_keys=True) + "\n")
  return 1 if bad else 0


def verified_versions(stored: dict) -> list[dict[str, str]]:
  """The version sets the digests were recorded with (``_versions``) or checked to hold for,
  every case the same (``_also_verified``, by ``--add-versions``)."""
  return [stored["_versions"]] + list(stored.get("_also_verified", []))


if __name__ == "__main__":
  sys.exit(main())
