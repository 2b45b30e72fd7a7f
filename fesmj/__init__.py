"""fesmj: knee movement driven by functional electrical stimulation, in MuJoCo.

The knee of Mohammed et al. (HOSM knee FES paper; ``MODEL.md`` fixes one consistent reading of
its equations): a fixed thigh, a shank on a knee hinge, a quadriceps over a pulley and a
straight hamstrings, each a Hill-Huxley contractile element with series spring whose dynamics
are injected into MuJoCo through its actuator-dynamics callback; and an analytic twin of the
same equations for validation.
"""

from fesmj import _gl

_gl.choose()  # before anything imports mujoco: MuJoCo reads MUJOCO_GL once, on import

# ruff: noqa: E402  (the imports below must follow _gl.choose())
from fesmj.errors import (FesmjError, GLUnavailable, InputError, JointRangeExceeded,
                          SimulationDiverged, SimulationError)
from fesmj.model import Plant, load_plant, model_path, read_plant_params
from fesmj.muscle import MuscleInputs, StimulationCommand
from fesmj.params import (BODY_PRESETS, Geometry, JointParams, MuscleParams, PlantParams,
                          RecruitmentShape, ShankBody, StimulationMode, StimulationParams)
from fesmj.simulate import Backend, KneeState, SimResult, open_loop, simulate, simulate_adaptive

__version__ = "0.1.0"

__all__ = [
    "FesmjError", "GLUnavailable", "InputError", "JointRangeExceeded", "SimulationDiverged",
    "SimulationError",
    "Plant", "load_plant", "model_path", "read_plant_params", "StimulationCommand", "MuscleInputs",
    "BODY_PRESETS", "Geometry", "JointParams", "MuscleParams", "PlantParams", "RecruitmentShape",
    "ShankBody", "StimulationMode", "StimulationParams", "Backend", "KneeState", "SimResult",
    "open_loop", "simulate", "simulate_adaptive", "__version__",
]
