"""The analytic twin: the knee-muscle equations integrated without MuJoCo.

It uses the closed-form muscle paths (paper section II-A, MODEL.md section 2) where the MuJoCo
model uses tendon routing, so the two implementations check each other.

State and input layout (paper section II-C):

* ``x = [k_q, k_h, F_q, F_h, theta, omega]``: contractile stiffness (N/m) and force (N) of the
  quadriceps and hamstrings, knee flexion (rad) and its rate (rad/s).
* ``u = [u_q, alpha_q, u_h, alpha_h]``: chemical inputs (1/s) and recruited fractions (-).
"""

from __future__ import annotations

import math
from typing import Sequence

from fesmj.muscle import contractile_rates, tendon_force
from fesmj.params import Geometry, PlantParams

__all__ = ["quadriceps_length", "hamstrings_length", "hamstrings_moment_arm",
           "quadriceps_length_constant", "rhs", "rk4_step", "semi_implicit_euler_step",
           "mechanical_energy", "STATE_NAMES"]

#: Names of the analytic state vector's entries, in order (paper section II-C).
STATE_NAMES = ("k_q", "k_h", "F_q", "F_h", "theta", "omega")


def quadriceps_length(theta: float, g: Geometry) -> float:
  """L_q(theta) = sqrt(L0^2 - r^2) + r theta + sqrt(L_iq^2 - r^2) (m) [paper section II-A]."""
  r = g.pulley_radius_m
  return (math.sqrt(g.thigh_length_m ** 2 - r * r) + r * theta
          + math.sqrt(g.quadriceps_insertion_m ** 2 - r * r))


def quadriceps_length_constant(g: Geometry) -> float:
  """Length a tendon wrapped over the pulley's front adds to L_q (m) [derived].

  With both attachments on the segment axes, the wrap angle is
  pi + theta - acos(r/L0) - acos(r/L_iq), so the wrapped length is L_q(theta) plus
  r (pi - acos(r/L0) - acos(r/L_iq)): MODEL.md section 2's "constant".
  """
  r = g.pulley_radius_m
  return r * (math.pi - math.acos(r / g.thigh_length_m) - math.acos(r / g.quadriceps_insertion_m))


def hamstrings_length(theta: float, g: Geometry) -> float:
  """L_h(theta) = sqrt(L0^2 + L_ii^2 + 2 L0 L_ii cos theta) (m) [paper section II-A]."""
  l0, lii = g.thigh_length_m, g.hamstrings_insertion_m
  return math.sqrt(l0 * l0 + lii * lii + 2.0 * l0 * lii * math.cos(theta))


def hamstrings_moment_arm(theta: float, g: Geometry) -> float:
  """d_h(theta) = L0 L_ii sin theta / L_h = -dL_h/dtheta (m) [paper section II-A, OH]."""
  return (g.thigh_length_m * g.hamstrings_insertion_m * math.sin(theta)
          / hamstrings_length(theta, g))


def rhs(t: float, x: Sequence[float], u: Sequence[float], params: PlantParams) -> list[float]:
  """dx/dt of the knee-muscle plant; pure, no MuJoCo (MODEL.md sections 2-4).

  Joint dynamics (MODEL.md section 3, the paper's signs corrected by virtual work):

    I theta'' = -r F_q + d_h(theta) F_h + m g beta L1 cos(theta) - F_v theta'

  with the tendon forces transmitted tension-only (:func:`fesmj.muscle.tendon_force`). Muscle
  strain rates: dL_q/dt = r omega, dL_h/dt = -d_h(theta) omega (MODEL.md section 4).

  Args:
    t: time (s); unused (the plant is autonomous), kept for the ``f(t, x, u, params)`` signature.
    x: state, layout :data:`STATE_NAMES`.
    u: input ``[u_q, alpha_q, u_h, alpha_h]``.
    params: the plant.

  Returns:
    dx/dt in the layout of ``x``.
  """
  del t
  k_q, k_h, f_q, f_h, theta, omega = x
  u_q, alpha_q, u_h, alpha_h = u
  g, body, q, h = params.geometry, params.body, params.quadriceps, params.hamstrings
  r = g.pulley_radius_m
  d_h = hamstrings_moment_arm(theta, g)
  dk_q, df_q = contractile_rates(k_q, f_q, r * omega, u_q, alpha_q, q.max_force_n,
                                 q.max_stiffness_n_per_m, q.series_stiffness_n_per_m,
                                 q.contractile_length_m)
  dk_h, df_h = contractile_rates(k_h, f_h, -d_h * omega, u_h, alpha_h, h.max_force_n,
                                 h.max_stiffness_n_per_m, h.series_stiffness_n_per_m,
                                 h.contractile_length_m)
  torque = (-r * tendon_force(f_q) + d_h * tendon_force(f_h)
            + body.mass_kg * params.gravity_m_s2 * body.com_m * math.cos(theta)
            - params.joint.damping_nms * omega)
  return [dk_q, dk_h, df_q, df_h, omega, torque / body.inertia_kgm2]


def rk4_step(x: Sequence[float], u: Sequence[float], h: float, params: PlantParams) -> list[float]:
  """One classical Runge-Kutta step with ``u`` held, the tableau MuJoCo's RK4 uses."""
  k1 = rhs(0.0, x, u, params)
  x2 = [xi + 0.5 * h * ki for xi, ki in zip(x, k1)]
  k2 = rhs(0.0, x2, u, params)
  x3 = [xi + 0.5 * h * ki for xi, ki in zip(x, k2)]
  k3 = rhs(0.0, x3, u, params)
  x4 = [xi + h * ki for xi, ki in zip(x, k3)]
  k4 = rhs(0.0, x4, u, params)
  return [xi + h / 6.0 * (a + 2.0 * b + 2.0 * c + d)
          for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]


def semi_implicit_euler_step(x: Sequence[float], u: Sequence[float], h: float,
                             params: PlantParams, implicit_damping: bool = True) -> list[float]:
  """One step of MuJoCo's Euler integrator with ``u`` held (and of implicit, implicitfast).

  MuJoCo's Euler (mj_Euler, then mj_advance): activations explicit, act += h act_dot; velocity
  with the joint damping implicit (``eulerdamp``, on by default),
  omega += h tau / (I + h F_v), tau the total torque of :func:`rhs`; position with the new
  velocity, theta += h omega_next. MuJoCo's implicit and implicitfast integrators take the
  same step on this plant: the only velocity derivative of its smooth force is the damping
  (the muscle force is -F_c, a state, and one hinge has no Coriolis term).
  """
  dx = rhs(0.0, x, u, params)
  acc = dx[5]
  if implicit_damping:
    inertia = params.body.inertia_kgm2
    acc *= inertia / (inertia + h * params.joint.damping_nms)
  omega = x[5] + h * acc
  return [x[0] + h * dx[0], x[1] + h * dx[1], x[2] + h * dx[2], x[3] + h * dx[3],
          x[4] + h * omega, omega]


def mechanical_energy(theta: float, omega: float, params: PlantParams) -> float:
  """Kinetic plus gravitational energy of the shank (J), zero potential at the knee height.

  E = I omega^2 / 2 - m g beta L1 sin(theta): the gravity torque m g beta L1 cos(theta) is
  -dV/dtheta of V = -m g beta L1 sin(theta) (MODEL.md section 3).
  """
  b = params.body
  return (0.5 * b.inertia_kgm2 * omega * omega
          - b.mass_kg * params.gravity_m_s2 * b.com_m * math.sin(theta))
