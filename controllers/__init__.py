"""Controllers for the fesmj knee: the paper's HOSM law with co-contraction, and baselines.

A controller gets its parameters at construction, offers ``reset()``, and maps (time, measured
angle and velocity, reference angle and velocity) to a :class:`fesmj.StimulationCommand`; it never
touches MuJoCo data. See :mod:`controllers.base` for the interface and the
allocation, :mod:`controllers.hosm` for the paper's law, :mod:`controllers.baselines` for the
others. :func:`make_controller` builds one by name with dotted ``ctrl.*`` overrides; a name is
fesmj's, an installed package's (entry point group ``fesmj.controllers``) or a user's class as
``package.module:Class`` (docs/your_controller.md).

May use: :mod:`fesmj.errors`, :mod:`fesmj.plant.params`, :mod:`fesmj.records`,
:mod:`fesmj.stimulator`, :mod:`fesmj.user_code` (a user's controller class); :mod:`controllers.nmpc`
also :mod:`fesmj.optimal` (casadi, a core dependency).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

from controllers.base import (CONTROLLERS, CoContraction, CoContractionParams, ControlContext,
                              Controller, ControlSignals, make_params, register_controller,
                              sliding_variable)
# The laws register themselves (@register_controller) as their modules are imported: this order
# is the order of CONTROLLERS (fesmj list, error messages).
from controllers.hosm import Differentiator, HOSMParams, PrescribedConvergence
from controllers.baselines import (PID, BoundaryLayerParams, BoundaryLayerSMC, PIDParams,
                                   SuperTwisting, SuperTwistingParams)
from controllers.discrete_smc import ImplicitSMC, ImplicitSMCParams
from controllers.ilc import ILCImplicitSMC, ILCNMPC, ILCNMPCParams, ILCParams
from controllers.nmpc import NMPC  # needs casadi, a core dependency
from controllers.feedforward import FeedforwardMode, FeedforwardParams, InverseModelFeedforward
from fesmj import user_code
from fesmj.errors import InputError
from fesmj.plant.params import PlantParams
from fesmj.records import parse_decimal
from fesmj.stimulator import StimulationParams

__all__ = ["Controller", "ControlSignals", "CoContraction", "CoContractionParams",
           "PrescribedConvergence", "HOSMParams", "Differentiator", "SuperTwisting",
           "SuperTwistingParams", "FeedforwardMode", "FeedforwardParams",
           "InverseModelFeedforward", "ImplicitSMC", "ImplicitSMCParams", "ILCImplicitSMC",
           "ILCParams", "ILCNMPC", "ILCNMPCParams", "BoundaryLayerSMC", "BoundaryLayerParams",
           "PID", "PIDParams",
           "CONTROLLERS", "DEFAULT_CONTROLLER", "DEFAULT_PERIOD_S", "make_controller",
           "sliding_variable", "controller_parameter_rows", "controller_keys",
           "checked_controller_class", "controller_class", "ENTRY_POINT_GROUP", "ControlContext",
           "register_controller", "NMPC"]

DEFAULT_CONTROLLER = "hosm"
#: [paper] "The simulation sampling period was set to 1e-4 sec" (section IV): the controller
#: samples at every physics step of the MJCF's 1e-4 s.
DEFAULT_PERIOD_S = 1e-4


#: The entry-point group an installed package registers its controllers in
#: (``[project.entry-points."fesmj.controllers"] mylaw = "mypackage.mylaw:MyLaw"``).
ENTRY_POINT_GROUP = "fesmj.controllers"


def _installed(name: str):
  """The entry point of group :data:`ENTRY_POINT_GROUP` called ``name``, or None."""
  from importlib.metadata import entry_points
  return next(iter(entry_points(group=ENTRY_POINT_GROUP, name=name)), None)


def _controller_class(name: str) -> type[Controller]:
  """A controller class by name: fesmj's (:data:`CONTROLLERS`), an installed package's (entry
  point group :data:`ENTRY_POINT_GROUP`), or a user's as ``package.module:Class``."""
  if name in CONTROLLERS:
    return CONTROLLERS[name]
  entry = None if user_code.is_spec(name) else _installed(name)
  if entry is None and not user_code.is_spec(name):
    raise InputError("--controller", name, f"one of {', '.join(CONTROLLERS)}, an installed "
                     f"controller ({ENTRY_POINT_GROUP} entry point) or package.module:Class")
  cls = user_code.load_class("--controller", entry.value if entry is not None else name)
  return checked_controller_class(name, cls)


def controller_class(name: str) -> type[Controller]:
  """The class of controller ``name`` (fesmj's, an installed package's or a user's
  ``package.module:Class``), or the InputError that names it."""
  return _controller_class(name)


def checked_controller_class(name: str, cls: Any) -> type[Controller]:
  """``cls`` if it can run as a controller: a :class:`Controller` whose ``params_type`` is a
  dataclass of gains with defaults (each a ``ctrl.`` key); else an InputError naming ``name``."""
  if not (isinstance(cls, type) and issubclass(cls, Controller)):
    raise InputError("--controller", name, "a subclass of controllers.Controller")
  record = cls.params_type
  if not dataclasses.is_dataclass(record):
    raise InputError("--controller", name, "a controller whose params_type is a dataclass of "
                     "its gains")
  try:
    record()
  except Exception as err:
    raise InputError("--controller", name, f"a params_type whose defaults are valid "
                     f"({type(err).__name__}: {err})") from None
  return cls


def make_controller(name: str = DEFAULT_CONTROLLER, overrides: Mapping[str, Any] | None = None,
                    *, stim: StimulationParams, period_s: float | None = None,
                    allocation: CoContractionParams | None = None, reference: Any = None,
                    plant: PlantParams | None = None) -> Controller:
  """Builds controller ``name`` from its default gains with ``ctrl.*`` overrides.

  Args:
    name: one of :data:`CONTROLLERS` (``hosm``, ``super_twisting``, ``smc``, ``pid``).
    overrides: keys without the ``ctrl.`` prefix: a field of the law's record (e.g.
      ``convergence_gain``, ``form``), of :class:`CoContractionParams` (``xi_q``, ``xi_h``,
      ``u_nom``, ``tau1``, ``tau2``),
      of :class:`FeedforwardParams` (``feedforward``, ``feedforward_lead_s``,
      ``feedforward_accel_step_s``), ``period_s`` (s) or ``budget_s`` (s, the computation
      budget, :func:`controllers.base.computation_budget_s`). ``pulse_width_us`` is refused: the
      pulse width is the stimulator's, ``stim.pulse_width_us``.
    stim: the stimulation (I_max and the pulse width of every command; recruitment for a
      feedforward).
    period_s: sampling period (s) when not overridden; default :data:`DEFAULT_PERIOD_S`.
    allocation: the co-contraction record the overrides apply to (default: its defaults;
      a scenario such as ``onoff`` passes xi = 0).
    reference, plant: the reference and plant parameters an inverse-model feedforward needs;
      a model-based law (``implicit_smc``, ``ilc``, ``nmpc``) predicts on the twin of
      ``plant`` (default the paper's; ``fesmj run`` passes the controller's model,
      :attr:`fesmj.config.RunConfig.model`) and previews ``reference``.
  """
  cls = _controller_class(name)
  groups = _parameter_groups(cls)
  fields = {key: {f.name for f in dataclasses.fields(t)} for key, t in groups.items()}
  split: dict[str, dict[str, Any]] = {key: {} for key in groups}
  period = period_s if period_s is not None else DEFAULT_PERIOD_S
  budget = None  # the law's default (controllers.base.computation_budget_s)
  for key, value in (overrides or {}).items():
    group = next((g for g, names in fields.items() if key in names), None)
    if group is not None:
      split[group][key] = value
    elif key == "pulse_width_us":
      raise InputError("ctrl.pulse_width_us", value,
                       "no controller key: set stim.pulse_width_us, the stimulator's pulse width "
                       "(one setting for every command of the run)")
    elif key in ("period_s", "budget_s"):
      if isinstance(value, str):  # a plain decimal: "1_0e-4" is not read as 1e-3
        number = parse_decimal(value, f"ctrl.{key}", "s")
      else:
        try:
          number = float(value)
        except (TypeError, ValueError):
          raise InputError(f"ctrl.{key}", value, "a number (s)") from None
      if key == "period_s":
        period = number
      else:
        budget = number
    else:
      allowed = ", ".join(sorted(set().union(*fields.values()) | {"period_s", "budget_s"}))
      why = ""
      if key in {f.name for f in dataclasses.fields(CoContractionParams)}:
        why = f"{name} sets both currents itself (no co-contraction allocation); "
      elif key in {f.name for f in dataclasses.fields(FeedforwardParams)}:
        why = f"{name}'s model already previews the reference (no feedforward); "
      raise InputError(f"ctrl.{key}", value, f"{why}a key of the {name} controller: {allowed}")
  params = make_params(cls.params_type, split["law"])
  alloc = make_params(CoContractionParams, split.get("alloc", {}), base=allocation)
  ff_params = make_params(FeedforwardParams, split.get("ff", {}))
  feedforward = None
  if ff_params.feedforward is FeedforwardMode.INVERSE_MODEL:
    if reference is None or plant is None:
      raise InputError("ctrl.feedforward", ff_params.feedforward.value,
                       "none, unless a reference and the plant are given")
    feedforward = InverseModelFeedforward(reference, plant, stim, u_nom=alloc.u_nom,
                                          tau1=alloc.tau1, tau2=alloc.tau2, params=ff_params)
  if cls.needs_model and feedforward is not None:  # a model-based law: its model previews
    raise InputError("ctrl.feedforward", ff_params.feedforward.value,
                     f"none with {name}: its model already previews the reference")
  model = PlantParams() if plant is None and cls.needs_model else plant
  return cls(params, ControlContext(CoContraction(alloc, stim), period, stim=stim, plant=model,
                                    reference=reference, feedforward=feedforward,
                                    budget_s=budget))


def _parameter_groups(cls) -> dict[str, type]:
  """The records whose fields are a controller's ``ctrl.`` keys: its law's; the co-contraction
  allocation's unless it sets both currents itself (``uses_allocation = False``: NMPC); the
  feedforward's unless it is model-based (``needs_model``: its model previews the reference)."""
  groups: dict[str, type] = {"law": cls.params_type}
  if cls.uses_allocation:
    groups["alloc"] = CoContractionParams
  if not cls.needs_model:
    groups["ff"] = FeedforwardParams
  return groups


def controller_keys(name: str) -> frozenset[str]:
  """The ``ctrl.`` keys (without the prefix) controller ``name`` takes."""
  return frozenset({f.name for record in _parameter_groups(_controller_class(name)).values()
                    for f in dataclasses.fields(record)} | {"period_s", "budget_s"})


def controller_parameter_rows(name: str) -> list[tuple[str, Any, str, str]]:
  """(``ctrl.`` key, default, unit, source) of the records a controller takes
  (:func:`_parameter_groups`)."""
  from fesmj.records import parameter_rows
  return [row for record in _parameter_groups(_controller_class(name)).values()
          for row in parameter_rows(record(), "ctrl.")]
