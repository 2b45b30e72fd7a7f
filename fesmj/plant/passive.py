"""The passive elastic knee moment of Riener & Edrich 1999, its potential and its stiffness
(pure functions on plain numbers).

Riener R, Edrich T. Identification of passive elastic joint moments in the lower extremities.
J Biomech 1999;32(5):539-544, doi:10.1016/S0021-9290(99)00009-3 (ten healthy subjects; a
double-exponential fit per joint). Their knee moment, angles in degrees, moment in N m:

  M_K = exp(1.800 - 0.0460 phi_A - 0.0352 phi_K + 0.0217 phi_H)
        - exp(-3.971 - 0.0004 phi_A + 0.0495 phi_K - 0.0128 phi_H)
        - 4.820 + exp(2.220 - 0.150 phi_K)

Sign convention (checked, not only copied): phi_K is knee flexion (0 = full extension) and M_K
is positive in the flexing direction, exactly fesmj's Theta and joint torque (MODEL.md section
1: positive torque increases flexion). The fit proves it: dM_K/dphi_K < 0 everywhere, as a
passive spring must be, only with that pairing; the hyperextension term exp(2.220 - 0.150 phi_K)
pushes into flexion near 0 deg, the hamstrings term (+0.0217 phi_H) flexes the knee more as the
hip flexes and the rectus femoris term (-0.0128 phi_H) extends it more as the hip extends.
phi_H is hip flexion; phi_A is the ankle angle with **plantarflexion positive** (0 = foot
perpendicular to the shank): the gastrocnemius term grows as phi_A decreases, i.e. with
dorsiflexion, which stretches it (a public MATLAB copy, used by Miller et al. 2012, flips that
sign on purpose and says so). The coefficients were checked against four independent public
implementations; one of them prints the last exponent as 1.50 phi_K instead of 0.150 phi_K
(a typo): the three others agree on 0.150.

fesmj fixes the hip and ankle angles of the seated posture (``joint.hip_angle_deg``,
``joint.ankle_angle_deg``) and converts Theta (rad) to degrees inside. The viscous part of the
passive knee is fesmj's joint damping ``joint.damping_nms`` (MODEL.md section 3).

May use: the standard library only.
"""

from __future__ import annotations

import math

__all__ = ["riener_edrich_knee_moment", "passive_knee_moment", "passive_knee_potential",
           "passive_knee_stiffness", "DEG_PER_RAD"]

#: Degrees per radian (the fit's angles are in degrees).
DEG_PER_RAD = 180.0 / math.pi


def riener_edrich_knee_moment(knee_deg, hip_deg, ankle_deg):
  """M_K (N m, flexing positive) of Riener & Edrich 1999 at knee flexion ``knee_deg``, hip
  flexion ``hip_deg`` and ankle plantarflexion ``ankle_deg`` (all in degrees)."""
  return (math.exp(1.800 - 0.0460 * ankle_deg - 0.0352 * knee_deg + 0.0217 * hip_deg)
          - math.exp(-3.971 - 0.0004 * ankle_deg + 0.0495 * knee_deg - 0.0128 * hip_deg)
          - 4.820 + math.exp(2.220 - 0.150 * knee_deg))


def passive_knee_moment(theta, hip_deg, ankle_deg):
  """The passive elastic knee moment (N m, flexing positive) at knee flexion ``theta`` (rad):
  :func:`riener_edrich_knee_moment` of ``theta`` in degrees. Called by the twin's rhs and by
  both MuJoCo passive-force callbacks (the same function, compiled for the compiled paths)."""
  return riener_edrich_knee_moment(theta * DEG_PER_RAD, hip_deg, ankle_deg)


def passive_knee_potential(theta, hip_deg, ankle_deg):
  """Potential energy V(theta) (J) of the passive moment, M = -dV/dtheta, V(0) = 0 [derived].

  Each term exp(a + b phi) with phi = c theta (c = 180/pi) integrates to exp(a + b c theta)/(b c),
  and the constant -4.820 to -4.820 theta; V is minus that antiderivative, less its value at 0.
  """
  def v(t):
    k = t * DEG_PER_RAD
    a1 = 1.800 - 0.0460 * ankle_deg + 0.0217 * hip_deg
    a2 = -3.971 - 0.0004 * ankle_deg - 0.0128 * hip_deg
    return -(math.exp(a1 - 0.0352 * k) / (-0.0352 * DEG_PER_RAD)
             - math.exp(a2 + 0.0495 * k) / (0.0495 * DEG_PER_RAD)
             - 4.820 * t + math.exp(2.220 - 0.150 * k) / (-0.150 * DEG_PER_RAD))
  return v(theta) - v(0.0)


def passive_knee_stiffness(theta, hip_deg, ankle_deg):
  """-dM/dtheta (N m/rad) at ``theta`` (rad): the passive moment's elastic stiffness."""
  k = theta * DEG_PER_RAD
  return DEG_PER_RAD * (
      0.0352 * math.exp(1.800 - 0.0460 * ankle_deg - 0.0352 * k + 0.0217 * hip_deg)
      + 0.0495 * math.exp(-3.971 - 0.0004 * ankle_deg + 0.0495 * k - 0.0128 * hip_deg)
      + 0.150 * math.exp(2.220 - 0.150 * k))
