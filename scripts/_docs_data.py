"""Where the scripts put the numbers that the documentation pages show (docs/data/*.json).

Every measured number on a page under docs/ sits in a generated block that
``scripts/docs_pages.py`` renders from one of these files; this module writes them, each with the
command that made it and the machine it ran on, so a page can say where its numbers come from.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "docs" / "data"


def machine() -> dict[str, Any]:
  """The machine a measurement ran on: CPUs this process may use, the load average (a busy
  machine slows timings; the pages say so), the processor and the versions that matter (results
  may change in the last bits with any of them)."""
  import casadi
  import mujoco
  import numba
  import numpy
  import scipy
  try:
    cpus = len(os.sched_getaffinity(0))
  except AttributeError:  # not on Linux
    cpus = os.cpu_count()
  return dict(cpus=cpus, load_average_1min=round(os.getloadavg()[0], 2),
              processor=platform.processor() or platform.machine(),
              python=platform.python_version(), mujoco=mujoco.__version__,
              numpy=numpy.__version__, scipy=scipy.__version__, numba=numba.__version__,
              casadi=casadi.__version__)


def write_data(path: str | os.PathLike, results: Any, *, started: dict[str, Any]) -> Path:
  """Writes ``results`` as JSON to ``path`` (under a temporary name, then renamed, so a page is
  never rendered from half a file), with the command that made it and the machine before and
  after the measurement (``started``: :func:`machine` called when the script began)."""
  import fesmj
  path = Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  script = Path(sys.argv[0]).resolve()
  try:
    script_name = script.relative_to(ROOT).as_posix()
  except ValueError:
    script_name = script.name
  payload = {
      "script": script_name,
      "command": " ".join(["python", script_name] + sys.argv[1:]),
      "written": datetime.date.today().isoformat(),
      "fesmj": fesmj.__version__,
      "machine_at_start": started,
      "machine_at_end": machine(),
      "results": results,
  }
  tmp = path.with_name(f".{path.name}.partial")
  tmp.write_text(json.dumps(payload, indent=2, default=str) + "\n")
  os.replace(tmp, path)
  print(f"wrote {path}", file=sys.stderr)
  return path
