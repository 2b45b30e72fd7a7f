"""The paper's 2-sliding controller: the prescribed convergence law (MODEL.md section 6), in
the two readings argued in docs/paper.md, "Both readings of the paper's law" (``ctrl.form``).

With the sliding variable s = (dTheta_d - dTheta) + lambda (Theta_d - Theta) [paper eq. 3],
y1 = s and y2 = ds/dt, the printed law (``form=integral``, the default) is [paper eqs. 8, 9, 13]

    du/dt = -u                                if |u| > 1
    du/dt = -V_M sign(y2 - g(y1))             if |u| <= 1
    g(y1) = -lambda_1 |y1|^rho sign(y1),      lambda_1 > 0, 0.5 <= rho < 1

(Levant 1993, "Sliding order and sliding accuracy in sliding mode control", Int. J. Control
58(6), the "algorithm with a prescribed law of variation of s"; Fridman & Levant 2002). The
state trajectory is driven onto the curve y2 = g(y1), along which s reaches zero in finite time
(|s|^(1-rho) falls linearly at rate (1-rho) lambda_1).

The law sets du/dt, not u: it is 2-sliding for a plant in which u acts on ds/dt (relative degree
one, s'' = phi + gamma du/dt, the control's derivative as the new control, Levant 1993), and
keeps u continuous. In the knee the current acts on the muscle force rate, one integration
further from s (relative degree two in u, the paper's eq. 7); the finite-time guarantee of
eq. 10 then holds only as far as the muscle's force follows its recruitment quickly. The tests
check the law on the double integrator it is made for; the steps scenario shows it on the knee.

``form=direct`` is the other reading: the same switching law applied to u itself,

    u = -V_M sign(y2 - g(y1)),   clipped to |u| <= 1 (|u| = 1 meaning I_max with u_nom = 1),

Levant's 2-sliding law for a plant of relative degree two in u, s'' = phi + gamma u, which is
what the paper's eqs. 4-7 derive (eq. 7) and what its condition 10 is written for (V_M >
(Phi + sup|g' g|) / Gamma_m bounds phi against gamma u; Levant 1993, the "algorithm with a
prescribed law of variation of s" for a relative degree of two). The paper prints eqs. 8 and
13 with u integrated, and does not say which it ran (docs/paper.md); V_M is then the
magnitude of u (dimensionless) rather than its rate. u is bang-bang in {-V_M, 0, V_M}, so with
V_M = 1 the driven muscle's current switches between I_max and its antagonist's xi I_max (or
0 with xi = 0) at the sampling rate.

Discretisation at the sampling period T (the paper samples at 1e-4 s): y2 is a finite difference
of s (the paper's choice) or Levant's robust exact differentiator; u is advanced with explicit
Euler, u_(k+1) = u_k - T V_M sign(y2 - g(y1)) inside |u| <= 1, and with the exact decay
u_(k+1) = u_k exp(-T) outside; the new u is applied over the next sample. The direct form
computes u_(k+1) from the same y1, y2 with no memory of u. Sign: u > 0 extends (quadriceps),
MODEL.md section 6. The allocation's u_nom, tau1 and tau2 (paper eqs. 11-12 and section IV) are
:class:`controllers.base.CoContractionParams` fields, shared by both forms.

May use: :mod:`controllers.base`, :mod:`controllers.differentiators`, :mod:`fesmj.jit`,
:mod:`fesmj.loop.fast`, :mod:`fesmj.records`, numpy.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math

from controllers.base import Controller, allocate, register_controller, sign, sliding_variable
from controllers.differentiators import FiniteDifference, LevantDifferentiator
from fesmj.records import documented, enum_quantity, quantity, validate_fields

__all__ = ["ConvergenceGains", "Differentiator", "HOSMForm", "HOSMParams", "PrescribedConvergence",
           "convergence_curve", "prescribed_convergence_step", "direct_convergence_control",
           "hosm_sample"]


class Differentiator(enum.Enum):
  FINITE_DIFFERENCE = "finite_difference"
  LEVANT = "levant"


class HOSMForm(enum.Enum):
  """Which reading of the paper's law (module docstring, docs/paper.md)."""
  INTEGRAL = "integral"  # du/dt = -V_M sign(y2 - g(y1)): eqs. 8 and 13 as printed
  DIRECT = "direct"      # u = -V_M sign(y2 - g(y1)): Levant's law for relative degree 2


@dataclasses.dataclass(frozen=True)
class ConvergenceGains:
  """The gains of the paper's prescribed convergence, shared by every law built on it (the
  HOSM law here, the implicit law of :mod:`controllers.discrete_smc`): the sliding variable's
  slope and the curve g (paper eqs. 3 and 9, MODEL.md section 6)."""

  slope_per_s: float = quantity(10.0, "1/s", lo=0.0, lo_open=True,
                                source="[paper] lambda of the sliding variable, eq. 3")
  convergence_gain: float = quantity(
      20.0, "(rad/s)^(1-rho)/s", lo=0.0, lo_open=True,
      source="[paper] lambda_1 of the prescribed convergence curve g, eq. 9")
  exponent: float = quantity(0.7, "-", lo=0.5, hi=1.0, hi_open=True,
                             source="[paper] rho of g, eq. 9 (0.5 <= rho < 1)")

  def __post_init__(self):
    validate_fields(self)


@documented
@dataclasses.dataclass(frozen=True)
class HOSMParams(ConvergenceGains):
  """Gains of the prescribed convergence law (paper section III, MODEL.md section 6): the
  convergence gains, then the law's own."""

  max_rate_per_s: float = quantity(
      1.0, "1/s", lo=0.0, lo_open=True,
      source="[paper] V_M, the rate of u in eq. 8; with form=direct the magnitude of u itself "
             "(-, the same number), clipped to 1")
  form: HOSMForm = enum_quantity(
      HOSMForm.INTEGRAL,
      "[paper] which reading of the law: 'integral' integrates u (eqs. 8 and 13 as printed); "
      "'direct' applies u = -V_M sign(y2 - g(y1)) to u itself, |u| <= 1 meaning I_max (the "
      "relative-degree-2 law eqs. 4-7 and condition 10 call for; docs/paper.md, "
      "docs/MODEL.md section 6). The paper does not say which it ran")
  differentiator: Differentiator = enum_quantity(
      Differentiator.FINITE_DIFFERENCE,
      "[paper] y2 by a finite difference of s (section III.B); 'levant' selects Levant's "
      "robust exact differentiator")
  lipschitz_per_s3: float = quantity(
      2000.0, "rad/s^3", lo=0.0, lo_open=True,
      source="[choice] L of the Levant differentiator, a bound on |d^2 s/dt^2|: lambda times "
             "the largest angular acceleration in the steps scenario (about 200 rad/s^2 with the "
             "paper body); used only with differentiator=levant")

  def __post_init__(self):
    validate_fields(self)


def convergence_curve(y1: float, gain: float, exponent: float) -> float:
  """g(y1) = -lambda_1 |y1|^rho sign(y1) [paper eq. 9]."""
  return -gain * abs(y1) ** exponent * sign(y1)


def prescribed_convergence_step(u: float, y1: float, y2: float, period_s: float,
                                max_rate: float, gain: float, exponent: float,
                                decay: float) -> float:
  """One sample of paper eq. 8: u exp(-T) where |u| > 1 (decay = exp(-T)), else
  u - T V_M sign(y2 - g(y1)); plain numbers, also compiled by :mod:`fesmj.loop.fast`."""
  if abs(u) > 1.0:
    return u * decay
  return u - period_s * max_rate * sign(y2 - convergence_curve(y1, gain, exponent))


def direct_convergence_control(y1: float, y2: float, max_rate: float, gain: float,
                               exponent: float) -> float:
  """One sample of the direct reading: u = -V_M sign(y2 - g(y1)) clipped to [-1, 1] (module
  docstring); plain numbers, also compiled by :mod:`fesmj.loop.fast`."""
  u = -max_rate * sign(y2 - convergence_curve(y1, gain, exponent))
  return min(max(u, -1.0), 1.0)


@register_controller
class PrescribedConvergence(Controller):
  """HOSM with the prescribed convergence law (paper eqs. 3, 8, 9, 13), sampled at T, in
  either reading (``params.form``)."""

  name = "hosm"
  params_type = HOSMParams

  def _reset(self) -> None:
    p = self.params
    if p.differentiator is Differentiator.LEVANT:
      self._diff = LevantDifferentiator(p.lipschitz_per_s3, self.period_s)
    else:
      self._diff = FiniteDifference(self.period_s)
    self._u = 0.0
    self._decay = math.exp(-self.period_s)

  def _control(self, time_s, angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s):
    p = self.params
    y1 = sliding_variable(angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s,
                          p.slope_per_s)
    y2 = self._diff(y1)
    if p.form is HOSMForm.DIRECT:
      self._u = direct_convergence_control(y1, y2, p.max_rate_per_s, p.convergence_gain,
                                           p.exponent)
    else:
      self._u = prescribed_convergence_step(self._u, y1, y2, self.period_s, p.max_rate_per_s,
                                            p.convergence_gain, p.exponent, self._decay)
    return y1, self._u

  def compiled_sample(self):
    """This controller's sample for fesmj's compiled loop (:mod:`fesmj.loop.fast`), or None
    where it has none (Levant's differentiator, a feedforward): :func:`hosm_sample` compiled,
    with its parameters packed as it reads them."""
    if (self.feedforward is not None
        or self.params.differentiator is not Differentiator.FINITE_DIFFERENCE):
      return None
    import numpy as np

    from fesmj.loop.fast import CompiledSample
    p, a = self.params, self.allocation
    values = dict(slope_per_s=p.slope_per_s, period_s=self.period_s,
                  max_rate_per_s=p.max_rate_per_s, convergence_gain=p.convergence_gain,
                  exponent=p.exponent, decay=math.exp(-self.period_s),
                  direct=float(p.form is HOSMForm.DIRECT),
                  xi_q=a.params.xi_q, xi_h=a.params.xi_h, u_nom=a.params.u_nom,
                  tau1=a.params.tau1, tau2=a.params.tau2, max_current_ma=a.max_current_ma)
    law = np.array([values[name] for name in LAW_LAYOUT])
    alloc = np.array([values[name] for name in ALLOC_LAYOUT])
    return CompiledSample(function=_compiled_hosm_sample(), law=law, alloc=alloc,
                          pulse_width_us=a.pulse_width_us)


#: Slots of the packed law and allocation of :func:`hosm_sample` (units: 1/s, s, 1/s,
#: (rad/s)^(1-rho)/s, -, -, - (1 for form=direct, else 0); -, -, -, -, -, mA).
LAW_LAYOUT = ("slope_per_s", "period_s", "max_rate_per_s", "convergence_gain", "exponent",
              "decay", "direct")
ALLOC_LAYOUT = ("xi_q", "xi_h", "u_nom", "tau1", "tau2", "max_current_ma")
_SLOPE, _PERIOD, _MAX_RATE, _GAIN, _EXPONENT, _DECAY, _DIRECT = range(len(LAW_LAYOUT))
_XI_Q, _XI_H, _U_NOM, _TAU1, _TAU2, _I_MAX = range(len(ALLOC_LAYOUT))


def hosm_sample(u, last, first, angle, velocity, ref_angle, ref_rate, law, alloc):
  """One sample of :class:`PrescribedConvergence` with the finite-difference y2 and its
  co-contraction allocation, on plain numbers: returns (u, s, I_q, I_h). ``law`` and ``alloc``
  are packed in :data:`LAW_LAYOUT` and :data:`ALLOC_LAYOUT` order
  (:meth:`PrescribedConvergence.compiled_sample`). The compiled loop calls it compiled."""
  period = law[_PERIOD]
  y1 = sliding_variable(angle, velocity, ref_angle, ref_rate, law[_SLOPE])
  y2 = 0.0 if first else (y1 - last) / period
  if law[_DIRECT] != 0.0:
    u = direct_convergence_control(y1, y2, law[_MAX_RATE], law[_GAIN], law[_EXPONENT])
  else:
    u = prescribed_convergence_step(u, y1, y2, period, law[_MAX_RATE], law[_GAIN],
                                    law[_EXPONENT], law[_DECAY])
  cur_q, cur_h = allocate(u, alloc[_XI_Q], alloc[_XI_H], alloc[_U_NOM], alloc[_TAU1],
                          alloc[_TAU2], alloc[_I_MAX])
  return u, y1, cur_q, cur_h


@functools.cache
def _compiled_hosm_sample():
  """:func:`hosm_sample` and its callees compiled by numba (once per process)."""
  from fesmj.jit import compile_function
  sign_jit = compile_function(sign)
  curve = compile_function(convergence_curve, sign=sign_jit)
  step = compile_function(prescribed_convergence_step, sign=sign_jit, convergence_curve=curve)
  direct = compile_function(direct_convergence_control, sign=sign_jit, convergence_curve=curve)
  return compile_function(
      hosm_sample, inline=True, sliding_variable=compile_function(sliding_variable),
      prescribed_convergence_step=step, direct_convergence_control=direct,
      allocate=compile_function(allocate))
