"""Digests of fesmj's documented outputs, so that a refactor can prove it changed no result.

Each case runs commands of the command line in-process (``fesmj run``, ``fesmj compare``,
``fesmj sweep``, ``fesmj render --still``) into a temporary folder and hashes what they wrote:
the CSV bytes, the metrics JSON without its wall-clock fields, the PNG bytes. The render case
was recorded, like the others, on the code before the restructuring (commit c99b007).
``--write`` stores them in ``tests/data/golden_digests.json`` (done once, on the code whose
results are the reference); ``--check`` (the default) recomputes and compares, exiting 1 on any
difference. ``tests/test_golden.py`` runs the same check per case.

The digests hold bit for bit only on the versions they were recorded or verified with, under the
OpenBLAS kernel they were recorded under (:data:`RECORDED_BLAS_CORE`; ``OPENBLAS_CORETYPE``
chooses it, on any x86-64 CPU with AVX2). Beside
them, each case's numbers (every number of its metrics JSON, every numeric cell of a sweep's
``runs.csv``, without wall-clock fields) are stored in ``tests/data/golden_metrics.json``
(``--write-metrics``), and checked on any versions within :data:`METRICS_RTOL`: the
version-tolerant golden, which never skips.

Usage::

  python scripts/golden_digests.py --write [--only CASE ...]
  python scripts/golden_digests.py --add-versions   # all the same here: these versions hold too
  python scripts/golden_digests.py --write-metrics  # store the numbers (version-tolerant golden)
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
GOLDEN_METRICS = GOLDEN.with_name("golden_metrics.json")

#: Relative tolerance of the version-tolerant golden, with an absolute floor of
#: :data:`METRICS_ATOL` (in the metric's own unit: deg, N, s, mA, mC) for the metrics that are
#: themselves round-off, such as the two backends' largest difference (1e-14 deg). Measured: the
#: paper's runs differ by at most 2e-16 relative between OpenBLAS kernels (31.71563889263873
#: against ...736 on the gait), so 1e-9 sits far above round-off and its amplification by a
#: switching law over a few thousand samples, and far below any change of the physics or the
#: laws, which moves a metric by 1e-4 or more.
METRICS_RTOL = 1e-9
METRICS_ATOL = 1e-9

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
#: muscles' fitness (1 without fatigue, checked in tests/test_fatigue.py), a pulse-driven
#: activation's calcium (0 with the binary input, checked in tests/test_muscle.py) and the
#: loop's metrics (profile, device, sensor, seed, clipped commands, pulses) and the
#: controller's computation against its budget (the budget 0 on every case here, its effect
#: checked in tests/test_budget.py; the times measured, not simulated).
ADDED_COLUMNS = ("angle_measured_deg", "velocity_estimated_deg_s", "fitness_q", "fitness_h",
                 "fitness_mujoco_q", "fitness_mujoco_h", "fitness_analytic_q",
                 "fitness_analytic_h", "calcium_q", "calcium_h")
ADDED_METRICS = ("profile", "stimulator", "sensor", "seed", "clipped_commands", "pulses",
                 "computation_budget_s", "computation_median_s", "computation_p99_s",
                 "computation_max_s", "computation_samples", "over_budget_samples",
                 "computation_whole_p99_s", "computation_whole_max_s")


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


def _numbers(value, prefix: str = "") -> dict[str, float]:
  """Every number of a JSON value by its '/'-separated path (booleans and strings left out)."""
  if isinstance(value, dict):
    out = {}
    for k, v in value.items():
      out.update(_numbers(v, f"{prefix}{k}/"))
    return out
  if isinstance(value, list):
    out = {}
    for i, v in enumerate(value):
      out.update(_numbers(v, f"{prefix}{i}/"))
    return out
  if isinstance(value, (int, float)) and not isinstance(value, bool):
    return {prefix.rstrip("/"): float(value)}
  return {}


def _file_numbers(path: Path) -> dict[str, float]:
  """The numbers of one output file that the version-tolerant golden compares: a metrics
  JSON's (without wall-clock fields), a sweep's ``runs.csv`` numeric cells by row and column;
  none for images and time series (their digests hold them)."""
  if path.suffix == ".json":
    return _numbers(_strip_wall(json.loads(path.read_text())))
  if path.name == "runs.csv":
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    out = {}
    for r, row in enumerate(lines[1:]):
      for name, cell in zip(header, row.split(",")):
        if name.startswith("wall"):
          continue
        try:
          out[f"{r}/{name}"] = float(cell)
        except ValueError:
          pass
    return out
  return {}


def case_results(name: str) -> tuple[dict[str, str], dict[str, float]]:
  """Runs case ``name`` once: ({file: sha256}, {file/path: number}) (:func:`_file_numbers`)."""
  from fesmj.cli import main

  argv, files = CASES[name]
  with tempfile.TemporaryDirectory() as tmp:
    out = Path(tmp) / "out"
    for command in (argv if isinstance(argv[0], list) else [argv]):
      with contextlib.redirect_stdout(io.StringIO()):
        status = main([a.replace("{out}", str(out)) for a in command])
      if status != 0:
        raise RuntimeError(f"case {name} exited {status}")
    digests = {f: _digest(out / f) for f in files}
    numbers = {f"{f}/{k}": v for f in files for k, v in _file_numbers(out / f).items()}
    return digests, numbers


def case_digests(name: str) -> dict[str, str]:
  """Runs case ``name`` and returns {file: sha256}."""
  return case_results(name)[0]


def largest_relative_difference(got: dict[str, float], stored: dict[str, float]) -> float:
  """The largest |got - stored| / max(|stored|, METRICS_ATOL) over the numbers both hold."""
  return max((abs(got[k] - v) / max(abs(v), METRICS_ATOL) for k, v in stored.items() if k in got),
             default=0.0)


def metric_differences(got: dict[str, float], stored: dict[str, float]) -> list[str]:
  """One line per number that is missing, new, or off by more than the tolerance."""
  problems = []
  for key in sorted(set(got) | set(stored)):
    if key not in got:
      problems.append(f"{key}: stored {stored[key]!r}, not computed")
    elif key not in stored:
      problems.append(f"{key}: computed {got[key]!r}, not stored")
    elif not abs(got[key] - stored[key]) <= METRICS_ATOL + METRICS_RTOL * abs(stored[key]):
      problems.append(f"{key}: computed {got[key]!r}, stored {stored[key]!r}")
  return problems


#: The OpenBLAS kernel the digests are recorded under, and that ``.ci/run`` asks for with
#: ``OPENBLAS_CORETYPE`` when it requires them to hold [choice]: Haswell (AVX2), which every
#: x86-64 CPU of the last decade runs, so that the check is portable across CI machines. The
#: compare's last bits move with the kernel, the runs' do not (below).
RECORDED_BLAS_CORE = "Haswell"
#: The cases whose digests hold only under :data:`RECORDED_BLAS_CORE`: ``fesmj compare``'s
#: adaptive reference (scipy's ``solve_ivp``, whose Runge-Kutta steps and error norms are BLAS
#: dot products) moves in the last bits with OpenBLAS's kernel. Every other case has no BLAS in
#: its result path (the gait's fit and evaluation are plain Python,
#: :func:`fesmj.scenarios.references.householder_least_squares`): its digests hold under every
#: kernel, on the recorded versions, which ``.ci/run`` checks under several kernels.
KERNEL_DEPENDENT = ("compare-alternating", "compare-quad_burst", "compare-ramp")


def conditions(case: str, versions: dict[str, str]) -> dict[str, str]:
  """What ``case``'s digest depends on, of ``versions`` (:func:`current_versions` or a stored
  entry): every version, and the kernel only for a case of :data:`KERNEL_DEPENDENT`."""
  return {k: v for k, v in versions.items()
          if k != "openblas_core" or case in KERNEL_DEPENDENT}


def blas_core() -> str:
  """The kernel the loaded scipy-openblas libraries (numpy's and scipy's wheels bundle one each)
  chose for this CPU, or that ``OPENBLAS_CORETYPE`` forced: their ``*get_corename*`` answer,
  several joined by ``+`` if they differ; ``"unknown"`` where it cannot be read (not Linux, or
  a BLAS other than OpenBLAS)."""
  import ctypes

  import numpy  # noqa: F401 - loads numpy's OpenBLAS
  import scipy.linalg  # noqa: F401 - loads scipy's
  try:
    with open("/proc/self/maps") as maps:
      # numpy's and scipy's wheels bundle scipy-openblas; CasADi's own OpenBLAS (IPOPT's,
      # built for one core type) computes none of the digests' cases.
      paths = sorted({line.split()[-1] for line in maps if "scipy_openblas" in line.lower()
                      and line.split()[-1].startswith("/")})
  except OSError:
    return "unknown"
  cores = set()
  for path in paths:
    try:
      lib = ctypes.CDLL(path)
    except OSError:
      continue
    for symbol in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename",
                   "openblas_get_corename64_", "openblas_get_corename"):
      function = getattr(lib, symbol, None)
      if function is not None:
        function.restype = ctypes.c_char_p
        cores.add(function().decode())
        break
  return "+".join(sorted(cores)) or "unknown"


def current_versions() -> dict[str, str]:
  """What the digests depend on (bitwise results may change with any of them): the versions,
  and the OpenBLAS kernel (:func:`blas_core`)."""
  import mujoco
  import numpy
  import scipy
  return dict(mujoco=mujoco.__version__, numpy=numpy.__version__, scipy=scipy.__version__,
              openblas_core=blas_core())


def main(argv: list[str] | None = None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--write", action="store_true", help="store the digests (reference run)")
  parser.add_argument("--only", nargs="*", default=None, help="cases to run (default all)")
  parser.add_argument("--write-metrics", action="store_true",
                      help="store the cases' numbers for the version-tolerant golden "
                           f"({GOLDEN_METRICS.name})")
  parser.add_argument("--add-versions", action="store_true",
                      help="after a check of every case that finds all the same, record this "
                           "interpreter's versions as ones the digests hold for")
  args = parser.parse_args(argv)
  names = args.only or list(CASES)
  stored = json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}
  stored_numbers = json.loads(GOLDEN_METRICS.read_text()) if GOLDEN_METRICS.exists() else {}
  bad = 0
  for name in names:
    got, numbers = case_results(name)
    if args.write_metrics:
      stored_numbers[name] = numbers
    elif name in stored_numbers and metric_differences(numbers, stored_numbers[name]):
      bad += 1
      print(f"{name}: NUMBERS DIFFER: " + "; ".join(
          metric_differences(numbers, stored_numbers[name])[:5]))
    elif name in stored_numbers:
      print(f"{name}: numbers within tolerance (largest relative difference "
            f"{largest_relative_difference(numbers, stored_numbers[name]):.1e})")
    if args.write:
      stored[name] = got
      print(f"{name}: recorded")
    elif stored.get(name) != got:
      bad += 1
      print(f"{name}: DIFFERS {got} != {stored.get(name)}")
    else:
      print(f"{name}: same")
  if args.write_metrics:
    stored_numbers["_versions"] = current_versions()
    GOLDEN_METRICS.write_text(json.dumps(stored_numbers, indent=1, sort_keys=True) + "\n")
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
