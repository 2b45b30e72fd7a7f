"""The headline runs under several OpenBLAS kernels: the same results on another computer's BLAS.

    python scripts/reproduce_kernels.py [--kernels Sandybridge Haswell ...] [--fesmj CMD]

Runs, in a fresh process per kernel (``OPENBLAS_CORETYPE``, which numpy's and scipy's OpenBLAS
read when they load): the paper preset's steps and gait (``fesmj run``, MuJoCo), and the
clinical gait (``--profile clinical``, ``nmpc``) on the exact physio knee and on a knee 10-15 %
off the controller's model (``--set model.*``). It fails (exit 1, naming the run and the
kernels) when a paper run's ``timeseries.csv`` differs by one byte between kernels, or a clinical
run's RMS error by more than :data:`CLINICAL_RTOL` of the first kernel's. ``.ci/run`` runs it.
Default kernels: Sandybridge and Haswell (every x86-64 CPU with AVX2 runs both), and SkylakeX
where the CPU has AVX-512.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

#: [choice] The clinical runs' stated tolerance across kernels, relative, of the RMS error: 1 %
#: (the reproducibility issue's bar). Measured on this machine: 0 (bit-identical), the nmpc's
#: IPOPT taking CasADi's own BLAS, which OPENBLAS_CORETYPE does not choose.
CLINICAL_RTOL = 0.01

#: The controller's model 10-15 % off the physio knee (1250 N, 400 N, 3.5 kg, 30 kN/m).
OFF_MODEL = ("model.quadriceps.max_force_n=1437.5", "model.hamstrings.max_force_n=340",
             "model.body.mass_kg=3.85", "model.quadriceps.max_stiffness_n_per_m=25500")
#: name -> (fesmj run arguments, paper: bit for bit or clinical: within CLINICAL_RTOL).
RUNS = {
    "paper steps": (["run", "steps"], "paper"),
    "paper gait": (["run", "gait"], "paper"),
    "clinical gait, exact knee": (["run", "gait", "--profile", "clinical"], "clinical"),
    "clinical gait, model off": (["run", "gait", "--profile", "clinical",
                                  *[a for s in OFF_MODEL for a in ("--set", s)]], "clinical"),
}


def default_kernels() -> list[str]:
  kernels = ["Sandybridge", "Haswell"]
  try:
    if "avx512f" in Path("/proc/cpuinfo").read_text():
      kernels.append("SkylakeX")
  except OSError:
    pass
  return kernels


def run_under(kernel: str, fesmj: list[str], args: list[str], out: Path) -> tuple[str, float]:
  """(sha256 of timeseries.csv, RMS error deg) of ``fesmj ARGS`` under ``kernel``."""
  env = dict(os.environ, OPENBLAS_CORETYPE=kernel)
  done = subprocess.run([*fesmj, *args, "--no-plots", "--json", "--out", str(out)],
                        capture_output=True, text=True, env=env, check=False)
  if done.returncode != 0:
    sys.exit(f"fesmj {' '.join(args)} under {kernel} failed (exit {done.returncode}):\n"
             f"{done.stderr}")
  digest = hashlib.sha256((out / "timeseries.csv").read_bytes()).hexdigest()
  return digest, float(json.loads(done.stdout)["rms_error_deg"])


def main(argv: list[str] | None = None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--kernels", nargs="+", default=None,
                      help="OpenBLAS kernels (default: Sandybridge Haswell [SkylakeX])")
  parser.add_argument("--fesmj", default=f"{sys.executable} -m fesmj",
                      help="the fesmj command (default: this interpreter's -m fesmj)")
  args = parser.parse_args(argv)
  kernels = args.kernels or default_kernels()
  fesmj = args.fesmj.split()
  bad = 0
  with tempfile.TemporaryDirectory() as tmp:
    for name, (run_args, kind) in RUNS.items():
      results = {k: run_under(k, fesmj, run_args, Path(tmp) / f"{name}-{k}".replace(" ", "_"))
                 for k in kernels}
      first = results[kernels[0]]
      line = ", ".join(f"{k} {rms!r} deg" for k, (_, rms) in results.items())
      if kind == "paper":
        same = all(d == first[0] for d, _ in results.values())
        print(f"{name}: {'bit-identical' if same else 'DIFFERS'} ({line})")
      else:
        same = all(abs(rms - first[1]) <= CLINICAL_RTOL * abs(first[1])
                   for _, rms in results.values())
        print(f"{name}: {'within' if same else 'OUTSIDE'} {CLINICAL_RTOL:.0%} ({line})")
      bad += not same
  return 1 if bad else 0


if __name__ == "__main__":
  sys.exit(main())
