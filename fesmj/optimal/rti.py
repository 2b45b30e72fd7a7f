"""One real-time iteration of a :class:`fesmj.optimal.problem.ShootingProblem`: a Gauss-Newton
SQP step, condensed onto the decided currents, its QP solved by DAQP.

The real-time iteration (Diehl, Bock & Schloeder 2005, SIAM J. Control Optim. 43(5):1714-1736;
Diehl, Bock, Schloeder, Findeisen, Nagy & Allgoewer 2002, J. Process Control 12:577) takes one
SQP step per sample from the last plan shifted, instead of iterating to convergence: the plan
converges over the samples as the problem moves. Here the step is the Gauss-Newton one of the
problem's objective (its module docstring)

  J(u) = sum_n w_n (Theta_n(x0, u) - Theta_d,n)^2 + c' u + e |u|^2   (Theta in deg)

with the states eliminated (full condensing, as acados's ``FULL_CONDENSING_QPOASES``: the
states are the single-shooting rollout of the smoothed model from the measured state x0, so the
QP is over the 2 n_decided currents alone): at the linearisation point u0,
Theta(x0, u0 + d) ~ Theta0 + G d with G = dTheta/du (CasADi's algorithmic differentiation of
the expanded rollout), and the step d solves the box-constrained QP

  min_d 1/2 d' (2 G' W G + 2 e I + 2 mu I) d + (2 G' W (Theta0 - Theta_d) + c + 2 e u0)' d
  s.t.  0 <= u0 + d <= I_ceiling,

mu a Levenberg-Marquardt damping (Levenberg 1944, Marquardt 1963) that keeps a full step from
leaving the region where the linearisation holds. Scaled: currents over the ceiling, deg.

Why DAQP (Arnstroem, Bemporad & Axehill 2022, IEEE Trans. Automat. Contr. 67(8):4362-4369, a
dual active-set method with recursive LDL' updates, made for the small dense QPs of embedded
MPC): the condensed QP is small and dense (2 x 20 currents on the clinical gait) with bounds
only, which an active-set method solves in a few iterations, as acados pairs full condensing
with a dense active-set solver (qpOASES; DAQP's step here equals qpOASES's within 1e-9,
tested, and DAQP prints nothing, where qpOASES writes its banner to stdout); it comes with
CasADi's wheels (no further dependency). HPIPM, the structure-exploiting interior-point
solver, pays off for the uncondensed QP of long horizons with many states per stage; here the
states are eliminated cheaply (one rollout's Jacobian).

Arrays: ``x0`` (N_STATE,) the state the rollout starts from (:data:`fesmj.layouts.STATE_NAMES`
order); ``currents_ma`` (n_commands, 2) mA, its first ``n_fixed`` rows the commands already
sent; ``reference_deg`` (n_nodes,) deg at the problem's node times.

May use: :mod:`fesmj.layouts`, :mod:`fesmj.optimal.problem`, casadi, numpy.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from fesmj.layouts import N_STATE
from fesmj.optimal.problem import ShootingProblem

__all__ = ["GaussNewtonStep"]

_DEG = 180.0 / math.pi


class GaussNewtonStep:
  """The real-time iteration of ``problem`` (module docstring) with damping ``damping``
  (deg^2 per (current / ceiling)^2, the mu of the QP)."""

  def __init__(self, problem: ShootingProblem, damping: float):
    p = self.problem = problem
    self.damping = float(damping)
    n_nodes, n_dec = len(p.node_time_s), len(p.decided)
    self.n = 2 * n_dec
    x0 = ca.SX.sym("x0", N_STATE)
    cur = ca.SX.sym("I", 2, p.n_commands)
    ref = ca.SX.sym("ref", n_nodes)
    _, theta, _ = p._single_shooting()(x0, cur, ca.SX.zeros(n_nodes))
    decided = ca.vec(cur[:, p.decided]) if n_dec else ca.SX(0, 1)
    ceiling = p.ceiling_ma
    # Theta (deg) and its Jacobian over the decided currents scaled by the ceiling (deg per
    # (I / I_ceiling)), column order (I_q, I_h) of each decided command in turn.
    theta_deg = theta * _DEG
    jac = ca.jacobian(theta_deg, decided) * ceiling
    charge_weight, effort_weight = p._weights
    d = p.drive
    per = np.repeat(p.period_s[p.decided], 2) if n_dec else np.zeros(0)
    # The charge term's gradient per decided current (deg^2 per I / I_ceiling).
    charge = charge_weight * per * d.pulse_width_us * d.frequency_hz * 1e-6 * ceiling
    e = effort_weight * ceiling ** 2
    z0 = decided / ceiling
    weighted = jac * ca.repmat(ca.DM(np.asarray(p.node_weight, float)), 1, self.n)
    # The undamped QP, built in CasADi's own arithmetic (no BLAS: the same bits under every
    # OpenBLAS kernel, as the rest of the NMPC's path).
    hessian = 2.0 * ca.mtimes(jac.T, weighted) + 2.0 * e * ca.SX.eye(self.n)
    gradient = (2.0 * ca.mtimes(weighted.T, theta_deg - ref) + ca.DM(charge)
                + 2.0 * e * z0)
    self._linearise = ca.Function("rti_linearise", [x0, cur], [theta_deg, jac])
    self._qp_parts = ca.Function("rti_qp_parts", [x0, cur, ref], [hessian, gradient, z0])
    self._qp = ca.conic("rti_qp", "daqp", {"h": ca.Sparsity.dense(self.n, self.n),
                                           "a": ca.Sparsity(0, self.n)},
                        {"error_on_fail": False})

  def qp(self, x0, currents_ma: np.ndarray, reference_deg: np.ndarray,
         damping: float | None = None):
    """The step's QP in the scaled currents z = I / I_ceiling (module docstring): (Hessian
    (n, n), gradient (n,), lower and upper bounds of the step (n,), z0 (n,)), n = 2 n_decided,
    order (I_q, I_h) of each decided command in turn; ``damping`` None: the step's own."""
    hessian, gradient, lower, upper, z0 = self._undamped(x0, currents_ma, reference_deg)
    mu = self.damping if damping is None else float(damping)
    return hessian + 2.0 * mu * np.eye(self.n), gradient, lower, upper, z0

  def _undamped(self, x0, currents_ma, reference_deg):
    hessian, gradient, z0 = self._qp_parts(np.asarray(x0, float),
                                           np.asarray(currents_ma, float).T,
                                           np.asarray(reference_deg, float))
    z0 = np.asarray(z0).ravel()
    return np.asarray(hessian), np.asarray(gradient).ravel(), -z0, 1.0 - z0, z0

  def steps(self, x0, currents_ma: np.ndarray, reference_deg: np.ndarray,
            factors=(1.0,)):
    """The currents (n_commands, 2) mA after one Gauss-Newton step from ``currents_ma`` (the
    linearisation point, the fixed rows kept) from state ``x0``, for the damping times each of
    ``factors`` in turn (a generator: one linearisation, one QP per step taken; the
    Levenberg-Marquardt retry of a rejected step with more damping). A QP DAQP does not solve
    gives the linearisation point."""
    p = self.problem
    start = np.asarray(currents_ma, float).copy()
    if not self.n:
      yield start
      return
    hessian, gradient, lower, upper, z0 = self._undamped(x0, start, reference_deg)
    eye = np.eye(self.n)
    for factor in factors:
      out = start.copy()
      sol = self._qp(h=hessian + 2.0 * self.damping * factor * eye, g=gradient, lbx=lower,
                     ubx=upper)
      if self._qp.stats().get("success", False):
        z = np.clip(z0 + np.asarray(sol["x"]).ravel(), 0.0, 1.0)
        out[p.decided] = z.reshape(-1, 2) * p.ceiling_ma
      yield out

  def step(self, x0, currents_ma: np.ndarray, reference_deg: np.ndarray) -> np.ndarray:
    """:meth:`steps` at the step's own damping."""
    return next(self.steps(x0, currents_ma, reference_deg))
