"""fesmj: knee movement driven by functional electrical stimulation, in MuJoCo.

The knee of Mohammed et al. (HOSM knee FES paper; ``MODEL.md`` fixes one consistent reading of
its equations): a fixed thigh, a shank on a knee hinge, a quadriceps over a pulley and a
straight hamstrings, each a Hill-Huxley contractile element with series spring whose dynamics
are injected into MuJoCo through its actuator-dynamics callback; and an analytic twin of the
same equations for validation.

May use: every module of fesmj (it re-exports the public API); imports mujoco with the GL
backend :mod:`fesmj.gl` chooses, the environment left as it was.
"""

import os as _os
import signal as _signal
import sys as _sys


def _started_as_command() -> bool:
  """Whether this process is the ``fesmj`` command: its console script, or ``python -m fesmj``
  (from the interpreter's own command line, so worker processes, whose ``sys.argv`` multiprocessing
  copies from their parent, are not)."""
  argv = list(getattr(_sys, "orig_argv", []))[1:]
  if "-m" in argv:
    return argv[argv.index("-m") + 1:argv.index("-m") + 2] in (["fesmj"], ["fesmj.cli"])
  return "-c" not in argv and bool(argv) and _os.path.basename(argv[0]) == "fesmj"


def interrupted_while_starting(signum, frame) -> None:
  """SIGINT handler of the command while nothing is written yet: it says so in one line and
  exits 130 at once. A KeyboardInterrupt raised instead would surface as a traceback from inside
  an import (an extension module's init even turns it into ``ImportError: initialization
  failed``) or from numba's callbacks. fesmj.cli restores Python's handler before the command
  writes files (see ``fesmj.cli.options.restore_interrupt_handler``)."""
  del signum, frame
  _os.write(2, b"fesmj: interrupted\n")
  _os._exit(130)


if _started_as_command():  # only the command's own process: a program importing fesmj keeps its
  _signal.signal(_signal.SIGINT, interrupted_while_starting)

# ruff: noqa: E402  (the imports below must follow the handler and _gl.choose())
from fesmj import gl as _gl
_gl.choose()  # before anything imports mujoco: MuJoCo reads MUJOCO_GL once, on import

from fesmj.errors import (FesmjError, GLUnavailable, InputError, JointRangeExceeded,
                          SimulationDiverged, SimulationError)
from fesmj.plant.model import Plant, load_plant, model_path, read_plant_params
from fesmj.stimulator import MuscleInputs, StimulationCommand
from fesmj.plant.params import (BODY_PRESETS, Geometry, JointParams, MuscleParams, PlantParams,
                                ShankBody)
from fesmj.stimulator import RecruitmentShape, StimulationMode, StimulationParams
from fesmj.loop.simulate import (Acceleration, Adaptive, Backend, FixedStep, KneeState, SimResult,
                                 open_loop, simulate)

from fesmj.version import __version__

__all__ = [
    "FesmjError", "GLUnavailable", "InputError", "JointRangeExceeded", "SimulationDiverged",
    "SimulationError",
    "Plant", "load_plant", "model_path", "read_plant_params", "StimulationCommand", "MuscleInputs",
    "BODY_PRESETS", "Geometry", "JointParams", "MuscleParams", "PlantParams", "RecruitmentShape",
    "ShankBody", "StimulationMode", "StimulationParams", "Backend", "KneeState", "SimResult",
    "open_loop", "simulate", "FixedStep", "Adaptive", "Acceleration", "__version__",
]
