"""The controller interface and the co-contraction allocation shared by every controller.

A controller is built from its parameter record and a :class:`ControlContext` (the allocation,
the sampling period, the stimulation, the model, the reference), offers ``reset()``, and is
called once per control sample with

    (time_s, angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s)

(knee flexion and its rate, measured and desired; MODEL.md section 1 conventions: rad, rad/s,
flexion positive) and returns a :class:`fesmj.StimulationCommand` (currents in mA, pulse width in
us). It never touches MuJoCo data (the plant, the controller and the loop stay separate): the
simulation loop samples it every ``period_s`` (an integer number of physics steps) and holds the
command, identically for the MJCF model and for the analytic twin.

Every controller here computes one normalised control ``u`` (dimensionless; ``u > 0`` calls for
extension, i.e. the quadriceps, MODEL.md section 6) and maps it to the two currents with
:class:`CoContraction` (paper eqs. 11-12 with |u|). After each call ``controller.signals`` holds
the sample's sliding variable ``s`` (rad/s; NaN for a controller without one) and ``u``.

May use: :mod:`fesmj.errors`, :mod:`fesmj.records`, :mod:`fesmj.stimulator`.
"""

from __future__ import annotations

import abc
import dataclasses
import math
from typing import Any, Callable, Mapping

from fesmj.errors import InputError
from fesmj.stimulator import StimulationCommand
from fesmj.records import apply_overrides, documented, quantity, validate_fields
from fesmj.stimulator import StimulationParams

__all__ = ["Controller", "ControlContext", "computation_budget_s", "CONTROLLERS",
           "register_controller", "ControlSignals",
           "CoContractionParams", "CoContraction",
           "sliding_variable", "sign", "SIGN_ZERO", "allocate"]


#: |x| at or below which sign(x) is 0 [choice]. At an exact rest (90 deg, no velocity) s is
#: zero up to rounding (about 1e-17 rad/s, and 1e-13 rad/s^2 in its finite difference); without
#: a numerical zero that noise, different in MuJoCo and in the twin, picks which muscle a
#: discontinuous law drives first, and the two backends then follow different phases of the
#: same limit cycle (0.8 deg RMS apart on the steps scenario instead of 1e-14 deg). 1e-9 is far
#: above rounding and far below any physical signal.
SIGN_ZERO = 1e-9


def sign(x: float) -> float:
  """sign(x) in {-1, 0, 1} as in the paper's laws, with |x| <= :data:`SIGN_ZERO` counted as 0."""
  return (x > SIGN_ZERO) - (x < -SIGN_ZERO)


def sliding_variable(angle_rad: float, velocity_rad_s: float, ref_angle_rad: float,
                     ref_velocity_rad_s: float, slope_per_s: float) -> float:
  """s = (dTheta_d - dTheta) + lambda (Theta_d - Theta) (rad/s) [paper eq. 3, MODEL.md sec. 6].

  s > 0 means the knee is behind a flexing reference: it calls for the hamstrings.
  """
  return (ref_velocity_rad_s - velocity_rad_s) + slope_per_s * (ref_angle_rad - angle_rad)


@dataclasses.dataclass(frozen=True)
class ControlSignals:
  """The last sample's internal signals: sliding variable s (rad/s) and control u (-)."""

  s: float = math.nan
  u: float = 0.0


@documented
@dataclasses.dataclass(frozen=True)
class CoContractionParams:
  """How the normalised control u becomes two currents (paper eqs. 11-12, MODEL.md section 6).

  u > 0: I_q = min(tau1 |u| / u_nom, 1) I_max, I_h = xi_q I_q;
  u < 0: I_h = min(tau2 |u| / u_nom, 1) I_max, I_q = xi_h I_h. xi = 0 is the paper's On-Off
  strategy. tau1, tau2 are the sign-dependent scale factors of the paper's section IV ("the
  resulting control variable u was scaled, according to its sign by tau_1 (respectively tau_2) to
  the normalized amplitude of the current stimulation"). I_max and the pulse width are the
  stimulator's (``stim.max_current_ma``, ``stim.pulse_width_us``), not fields of this record.
  """

  xi_q: float = quantity(
      0.2, "-", lo=0.0, hi=1.0,
      source="[choice] hamstrings co-contraction while the quadriceps is driven. The paper gives "
             "no value; 0.2 keeps the antagonist below or near its recruitment threshold "
             "(20 mA) for the currents the steps need, so it adds stiffness only in large "
             "efforts, and costs little charge")
  xi_h: float = quantity(
      0.2, "-", lo=0.0, hi=1.0,
      source="[choice] quadriceps co-contraction while the hamstrings are driven; as xi_q")
  u_nom: float = quantity(
      1.0, "-", lo=0.0, lo_open=True,
      source="[choice] u_nom of paper eqs. 11-12, the nominal |u| that maps to I_max; "
             "the paper gives no value (docs/paper.md). 1 matches the "
             "HOSM saturation |u| <= 1 of paper eq. 8, so the whole control range maps onto "
             "0..I_max")
  tau1: float = quantity(
      1.0, "-", lo=0.0, lo_open=True,
      source="[choice] tau_1 of the paper's section IV, the scale of u > 0 (quadriceps) to "
             "the normalised current amplitude; the paper gives no value. 1 applies eq. 11 as "
             "printed (and keeps every earlier result bit for bit)")
  tau2: float = quantity(
      1.0, "-", lo=0.0, lo_open=True,
      source="[choice] tau_2 of the paper's section IV, the scale of u < 0 (hamstrings), as "
             "tau1; 1 applies eq. 12 as printed")

  def __post_init__(self):
    validate_fields(self)


class CoContraction:
  """Maps u to a :class:`StimulationCommand` of the stimulator ``stim``: currents clipped to
  [0, ``stim.max_current_ma``], every pulse ``stim.pulse_width_us`` wide (the paper modulates
  the current; the pulse width stays the stimulator's one setting)."""

  def __init__(self, params: CoContractionParams, stim: StimulationParams):
    if not isinstance(stim, StimulationParams):
      raise TypeError(f"CoContraction needs StimulationParams, got {type(stim).__name__}")
    self.params = params
    self.max_current_ma = float(stim.max_current_ma)
    self.pulse_width_us = float(stim.pulse_width_us)

  def __call__(self, u: float) -> StimulationCommand:
    p = self.params
    i_q, i_h = allocate(u, p.xi_q, p.xi_h, p.u_nom, p.tau1, p.tau2, self.max_current_ma)
    return StimulationCommand(current_q_ma=i_q, current_h_ma=i_h,
                              pulse_width_us=self.pulse_width_us)


def allocate(u: float, xi_q: float, xi_h: float, u_nom: float, tau1: float, tau2: float,
             max_current_ma: float) -> tuple[float, float]:
  """(I_q, I_h) in mA for control u [paper eqs. 11-12 with |u|, scaled by tau1 (u > 0) or tau2
  (u < 0) as in its section IV; MODEL.md section 6]; plain numbers, also compiled by
  :mod:`fesmj.loop.fast`. tau = 1 multiplies exactly, so it changes no bit."""
  scale = tau1 if u > 0.0 else tau2
  drive = min(scale * abs(u) / u_nom, 1.0) * max_current_ma
  if u > 0.0:
    i_q, i_h = drive, xi_q * drive
  elif u < 0.0:
    i_q, i_h = xi_h * drive, drive
  else:
    i_q = i_h = 0.0
  return min(i_q, max_current_ma), min(i_h, max_current_ma)


@dataclasses.dataclass(frozen=True)
class ControlContext:
  """What every controller is built with besides its gains: one constructor signature,
  ``Controller(params, context)``, for every law (fesmj's and a user's).

  Attributes:
    allocation: the co-contraction mapping of u to the two currents (the stimulator's limits and
      pulse width inside).
    period_s: the sampling period (s) the law is discretised with.
    stim: the stimulation (I_max, pulse width, recruitment, the device); None in a bare test.
    plant: the controller's model of the knee (:class:`fesmj.plant.params.PlantParams`), which
      a model-based law predicts on (``fesmj run`` passes :attr:`fesmj.config.RunConfig.model`);
      None: none given.
    reference: the reference the run tracks (t -> (angle rad, velocity rad/s)), for a law that
      previews it; None: none given.
    feedforward: an optional t -> u_ff added to the law's u before the allocation
      (:mod:`controllers.feedforward`).
    budget_s: the law's computation budget (s, ``ctrl.budget_s``): how long after a sample its
      command is ready, 0 <= budget_s <= period_s (:func:`computation_budget_s`); None: the
      law's declared default (:attr:`Controller.default_budget_s`, at most the period).
  """

  allocation: "CoContraction"
  period_s: float
  stim: StimulationParams | None = None
  plant: Any = None
  reference: Any = None
  feedforward: Callable[[float], float] | None = None
  budget_s: float | None = None


def computation_budget_s(cls: type, context: ControlContext) -> float:
  """The computation budget (s) a law of class ``cls`` runs with in ``context``: the context's
  (``ctrl.budget_s``), else the law's :attr:`Controller.default_budget_s`, capped at the
  sampling period (a law sampled faster than it computes is given the whole period, and its
  measured overruns say so). The loop delivers the command computed from the measurement of
  sample k ``budget_s`` after that measurement, plus the device's command latency
  (docs/loop.md, the computation budget)."""
  budget = context.budget_s
  if budget is not None:
    if not (isinstance(budget, (int, float)) and not isinstance(budget, bool)
            and math.isfinite(budget) and 0.0 <= budget <= context.period_s):
      raise InputError("ctrl.budget_s", budget, f"a computation budget from 0 s to the sampling "
                       f"period, {context.period_s:g} s (the next sample needs the law free)")
    return float(budget)
  return min(float(cls.default_budget_s), float(context.period_s))


#: Every controller of fesmj by name, in the order they are registered
#: (:func:`register_controller`; ``controllers/__init__.py`` imports their modules in order).
CONTROLLERS: dict[str, type] = {}


def register_controller(cls: type) -> type:
  """Class decorator: registers a controller under its ``name`` (``fesmj run --controller
  NAME``). A user's class needs none: it runs as ``package.module:Class`` or through an entry
  point (docs/your_controller.md)."""
  if not cls.name or cls.name in CONTROLLERS or ":" in cls.name:
    raise ValueError(f"{cls.__name__}: a controller needs a unique name without ':', "
                     f"got {cls.name!r}")
  CONTROLLERS[cls.name] = cls
  return cls


class Controller(abc.ABC):
  """A sampled controller: parameters at construction, ``reset()``, one call per sample.

  Subclasses implement :meth:`_control` (the law, returning u) and :meth:`_reset`; the base class
  does the allocation and keeps :attr:`signals`. ``params`` is the law's record (a frozen
  dataclass with units and sources), ``context`` what it is built with (:class:`ControlContext`:
  ``allocation``, ``period_s``, ``feedforward`` are kept as attributes of the same names).
  """

  #: name used by ``fesmj run --controller`` and in result files.
  name: str = ""
  #: the law's parameter record type: a frozen dataclass of gains, each field a ``ctrl.`` key
  #: with its unit and source (:func:`fesmj.records.quantity`).
  params_type: type = object
  #: whether the law predicts on a model of the knee: its context then always carries ``plant``
  #: (the loop's model, :attr:`fesmj.config.RunConfig.model`; the paper's knee when none is
  #: given), and it takes no feedforward (its model previews the reference).
  needs_model: bool = False
  #: the law's computation budget when ``ctrl.budget_s`` is not set (s; capped at the sampling
  #: period, :func:`computation_budget_s`): 0 for a law of a few arithmetic operations, whose
  #: call (tens of microseconds in Python, less compiled) ends within the physics step
  #: (1e-4 s) it was sampled in, so the loop's step-rounded budget is 0 steps [choice]. A law
  #: that computes longer declares its own, with its source.
  default_budget_s: float = 0.0
  #: where :attr:`default_budget_s` comes from (``fesmj list``, docs/controllers.md).
  default_budget_source: str = ("[choice] 0 s: a few arithmetic operations per sample, "
                                "within the physics step it was sampled in")
  #: the wall time (s) of the last call from the measurement to the command, where the law
  #: does part of its work after sending the command (the NMPC prepares its next step then);
  #: None: the whole call. The loop's computation figures, which the budget bounds, time this.
  last_feedback_s: float | None = None
  #: whether the law's u goes through the co-contraction allocation (``ctrl.xi_q`` ...);
  #: False for a law that sets both currents itself.
  uses_allocation: bool = True

  def metrics(self) -> dict[str, Any]:
    """The law's own figures for the run's metrics (e.g. the NMPC's solve times); none here."""
    return {}

  def compiled_sample(self) -> Any:
    """The law compiled for the compiled loop (:class:`fesmj.loop.fast.CompiledSample`), or
    None: the loop then samples this object in Python."""
    return None

  def __init__(self, params: Any, context: ControlContext):
    if not isinstance(params, self.params_type):
      raise TypeError(f"{type(self).__name__} needs {self.params_type.__name__}, got "
                      f"{type(params).__name__}")
    if not isinstance(context, ControlContext):
      raise TypeError(f"{type(self).__name__} needs a ControlContext, got "
                      f"{type(context).__name__}")
    period_s = context.period_s
    if not (isinstance(period_s, (int, float)) and math.isfinite(period_s) and period_s > 0):
      raise InputError("ctrl.period_s", period_s, "a finite sampling period > 0 s")
    self.params = params
    self.context = context
    self.allocation = context.allocation
    self.period_s = float(period_s)
    self.feedforward = context.feedforward
    #: the computation budget (s) the loop gives this law (:func:`computation_budget_s`).
    self.budget_s = computation_budget_s(type(self), context)
    self.signals = ControlSignals()
    self.reset()

  def reset(self) -> None:
    """Back to the initial internal state (u = 0, no memory of earlier samples)."""
    self.signals = ControlSignals()
    self._reset()

  def __call__(self, time_s: float, angle_rad: float, velocity_rad_s: float,
               ref_angle_rad: float, ref_velocity_rad_s: float) -> StimulationCommand:
    s, u = self._control(time_s, angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s)
    if self.feedforward is not None:
      u += self.feedforward(time_s)
    self.signals = ControlSignals(s=s, u=u)
    return self.allocation(u)

  @abc.abstractmethod
  def _reset(self) -> None:
    ...

  @abc.abstractmethod
  def _control(self, time_s: float, angle_rad: float, velocity_rad_s: float,
               ref_angle_rad: float, ref_velocity_rad_s: float) -> tuple[float, float]:
    """Returns (s, u) of this sample."""


def make_params(params_type: type, overrides: Mapping[str, Any], prefix: str = "ctrl.",
                base: Any = None) -> Any:
  """``base`` (default: the default record of ``params_type``) with dotted overrides; records
  validate themselves, errors name the key as ``prefix + field``."""
  return apply_overrides(params_type() if base is None else base, overrides, prefix)
