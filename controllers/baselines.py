"""Baseline controllers under the same interface as the HOSM law (controllers.base).

Each maps the same sliding variable or tracking error to a normalised control u (u > 0 extends,
quadriceps; MODEL.md section 6) which :class:`controllers.base.CoContraction` turns into
currents. Their gains were chosen by the grid search of ``scripts/tune_baselines.py`` on the
paper preset's steps scenario (analytic twin, 1e-4 s RK4): among the settings that settle every
step within 1.5 s, the one with the smallest worst-hold RMS error. In this noise-free model the
best settings lie at the top of each grid (higher gains keep helping until the loop goes
unstable: the PID diverges at Kp = 4, Ki = 4 with Kd = 0.1); with sensor noise or a real
stimulator's current steps they would be lower. The HOSM keeps the paper's gains.
``scripts/reproduce_paper.py`` prints how each does on every scenario.

- :class:`SuperTwisting`: Levant's super-twisting algorithm (Levant 1993, Int. J. Control 58(6);
  the form of Moreno & Osorio 2012, IEEE TAC 57(4), eq. 2)
      u = -k1 |s|^(1/2) sign(s) + w,   dw/dt = -k2 sign(s),
  a 2-sliding law for relative degree one. Here u acts on s through the muscle's activation
  (relative degree two from current to s), which the law ignores: a common use in FES and the
  reason it is a baseline, not the method. w is clamped to |w| <= 1 (the control range).
- :class:`BoundaryLayerSMC`: classical first-order sliding mode with a boundary layer
  (Slotine & Li, *Applied Nonlinear Control*, 1991, section 7.2), u = -K sat(s / Phi).
- :class:`PID`: u = -(Kp e + Ki int e + Kd de/dt) on e = Theta_d - Theta, with the derivative
  from the measured velocity (de/dt = dTheta_d - dTheta, no derivative kick from the reference's
  velocity jumps: steps have zero velocity) and conditional-integration anti-windup (Astrom &
  Hagglund, *Advanced PID Control*, 2006, section 3.5: the integral freezes while u saturates
  in the direction the error pushes it).

May use: :mod:`controllers.base`, :mod:`fesmj.records`.
"""

from __future__ import annotations

import dataclasses
import math

from controllers.base import Controller, register_controller, sign, sliding_variable
from fesmj.records import documented, quantity, validate_fields

__all__ = ["SuperTwistingParams", "SuperTwisting", "BoundaryLayerParams", "BoundaryLayerSMC",
           "PIDParams", "PID"]


@documented
@dataclasses.dataclass(frozen=True)
class SuperTwistingParams:
  """Gains of the super-twisting algorithm (Levant 1993)."""

  slope_per_s: float = quantity(10.0, "1/s", lo=0.0, lo_open=True,
                                source="[paper] lambda of the sliding variable, eq. 3 (as HOSM)")
  sqrt_gain: float = quantity(
      1.2, "(rad/s)^(-1/2)", lo=0.0, lo_open=True,
      source="[choice] k1, scripts/tune_baselines.py on the steps scenario")
  integral_gain: float = quantity(
      4.0, "1/s", lo=0.0, lo_open=True,
      source="[choice] k2, scripts/tune_baselines.py on the steps scenario")

  def __post_init__(self):
    validate_fields(self)


@register_controller
class SuperTwisting(Controller):
  """Super-twisting on s, integrated with explicit Euler at the sampling period."""

  name = "super_twisting"
  params_type = SuperTwistingParams

  def _reset(self) -> None:
    self._w = 0.0

  def _control(self, time_s, angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s):
    p = self.params
    s = sliding_variable(angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s,
                         p.slope_per_s)
    u = -p.sqrt_gain * math.sqrt(abs(s)) * sign(s) + self._w
    self._w = min(1.0, max(-1.0, self._w - self.period_s * p.integral_gain * sign(s)))
    return s, u


@documented
@dataclasses.dataclass(frozen=True)
class BoundaryLayerParams:
  """Gains of the first-order sliding mode with a boundary layer (Slotine & Li 1991)."""

  slope_per_s: float = quantity(10.0, "1/s", lo=0.0, lo_open=True,
                                source="[paper] lambda of the sliding variable, eq. 3 (as HOSM)")
  gain: float = quantity(1.0, "-", lo=0.0, lo_open=True,
                         source="[choice] K: the whole control range outside the layer "
                                "(scripts/tune_baselines.py)")
  boundary_layer_rad_s: float = quantity(
      0.25, "rad/s", lo=0.0, lo_open=True,
      source="[choice] Phi, scripts/tune_baselines.py on the steps scenario. Inside |s| < Phi "
             "the law is proportional, u = -K s/Phi, which leaves a steady error of about "
             "Phi u_hold/(K lambda): 0.35 deg when holding 50 deg (u_hold ~ 0.25)")

  def __post_init__(self):
    validate_fields(self)


@register_controller
class BoundaryLayerSMC(Controller):
  """u = -K sat(s / Phi)."""

  name = "smc"
  params_type = BoundaryLayerParams

  def _reset(self) -> None:
    pass

  def _control(self, time_s, angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s):
    p = self.params
    s = sliding_variable(angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s,
                         p.slope_per_s)
    return s, -p.gain * max(-1.0, min(1.0, s / p.boundary_layer_rad_s))


@documented
@dataclasses.dataclass(frozen=True)
class PIDParams:
  """Gains of the PID baseline (error in rad, u dimensionless)."""

  proportional: float = quantity(4.0, "1/rad", lo=0.0,
                                 source="[choice] Kp, scripts/tune_baselines.py")
  integral: float = quantity(4.0, "1/(rad s)", lo=0.0,
                             source="[choice] Ki, scripts/tune_baselines.py")
  derivative: float = quantity(0.4, "s/rad", lo=0.0,
                               source="[choice] Kd, scripts/tune_baselines.py")
  output_limit: float = quantity(1.0, "-", lo=0.0, lo_open=True,
                                 source="[choice] |u| limit, the HOSM's control range")

  def __post_init__(self):
    validate_fields(self)


@register_controller
class PID(Controller):
  """PID with conditional-integration anti-windup; s is not defined (NaN)."""

  name = "pid"
  params_type = PIDParams

  def _reset(self) -> None:
    self._integral = 0.0

  def _control(self, time_s, angle_rad, velocity_rad_s, ref_angle_rad, ref_velocity_rad_s):
    p = self.params
    e = ref_angle_rad - angle_rad
    de = ref_velocity_rad_s - velocity_rad_s
    u_raw = -(p.proportional * e + p.integral * self._integral + p.derivative * de)
    u = max(-p.output_limit, min(p.output_limit, u_raw))
    # Integrate unless saturated with the error pushing further into saturation (-Ki e has the
    # sign of the push).
    if u == u_raw or sign(-e) != sign(u_raw):
      self._integral += self.period_s * e
    return math.nan, u
