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

Split as the real-time iteration is (Diehl et al. 2005): the preparation phase
(:meth:`GaussNewtonStep.prepare`), before the measurement arrives, linearises at the state the
rollout is predicted to start from and builds the QP; the feedback phase
(:meth:`GaussNewtonStep.feedback`), once the measured state x0 is known, only moves the QP's
gradient by 2 G' W (dTheta/dx0) (x0 - x_predicted) (the initial-value embedding: the
linearised rollout from the measured state) and by the reference's change (exact), and solves
the QP: the measurement-to-command time is the QP's, not the linearisation's.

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

import dataclasses
import math

import casadi as ca
import numpy as np

from fesmj.layouts import N_STATE
from fesmj.optimal.problem import ESTIMATE_SIZE, ShootingProblem

__all__ = ["GaussNewtonStep", "Prepared"]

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
    # The estimate (d, s_q, s_h, c, s_g) of a problem built with one (ShootingProblem.disturbance).
    estimate = [ca.SX.sym("estimate", ESTIMATE_SIZE)] if p.disturbance else []
    _, theta, _ = p._single_shooting()(x0, cur, ca.SX.zeros(n_nodes), *estimate)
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
    # The gradient's change per unit change of the state the rollout starts from (n, N_STATE):
    # the feedback phase's correction for a measured state off the predicted one.
    state_gain = 2.0 * ca.mtimes(weighted.T, ca.jacobian(theta_deg, x0))
    # ... and per unit change of the estimate (n, ESTIMATE_SIZE; (n, 0) without one).
    estimate_gain = (2.0 * ca.mtimes(weighted.T, ca.jacobian(theta_deg, estimate[0]))
                     if estimate else ca.SX(self.n, 0))
    self._linearise = ca.Function("rti_linearise", [x0, cur, *estimate], [theta_deg, jac])
    self._qp_parts = ca.Function("rti_qp_parts", [x0, cur, ref, *estimate],
                                 [hessian, gradient, z0, state_gain, -2.0 * weighted.T,
                                  estimate_gain])
    self._qp = ca.conic("rti_qp", "daqp", {"h": ca.Sparsity.dense(self.n, self.n),
                                           "a": ca.Sparsity(0, self.n)},
                        {"error_on_fail": False})

  def qp(self, x0, currents_ma: np.ndarray, reference_deg: np.ndarray,
         damping: float | None = None, estimate=None):
    """The step's QP in the scaled currents z = I / I_ceiling (module docstring): (Hessian
    (n, n), gradient (n,), lower and upper bounds of the step (n,), z0 (n,)), n = 2 n_decided,
    order (I_q, I_h) of each decided command in turn; ``damping`` None: the step's own."""
    prepared = self.prepare(x0, currents_ma, reference_deg, estimate)
    mu = self.damping if damping is None else float(damping)
    return (prepared.hessian + 2.0 * mu * np.eye(self.n), prepared.gradient, -prepared.z0,
            1.0 - prepared.z0, prepared.z0)

  def prepare(self, x_predicted, currents_ma: np.ndarray,
              reference_deg: np.ndarray, estimate=None) -> "Prepared":
    """The preparation phase (Diehl et al. 2005), before the measurement arrives: the QP
    linearised at the state the rollout is predicted to start from, ``x_predicted``, and the
    linearisation point ``currents_ma`` (and the ``estimate`` of a problem built with one,
    :meth:`fesmj.optimal.ShootingProblem.estimate_args`)."""
    reference_deg = np.asarray(reference_deg, float)
    args = self.problem.estimate_args(estimate)
    hessian, gradient, z0, state_gain, reference_gain, estimate_gain = self._qp_parts(
        np.asarray(x_predicted, float), np.asarray(currents_ma, float).T, reference_deg, *args)
    return Prepared(x_predicted=np.asarray(x_predicted, float).copy(),
                    currents_ma=np.asarray(currents_ma, float).copy(),
                    reference_deg=reference_deg.copy(),
                    hessian=np.asarray(hessian), gradient=np.asarray(gradient).ravel(),
                    z0=np.asarray(z0).ravel(), state_gain=np.asarray(state_gain),
                    reference_gain=np.asarray(reference_gain),
                    estimate=args[0].copy() if args else None,
                    estimate_gain=np.asarray(estimate_gain).reshape(self.n, -1))

  def feedback(self, prepared: "Prepared", x0, reference_deg=None, factors=(1.0,),
               estimate=None):
    """The feedback phase, from the measured state ``x0`` (and the reference at the nodes,
    default the prepared one): the currents (n_commands, 2) mA after the prepared step, its
    gradient moved by the state's distance from the predicted one (first order: the
    linearisation's own) and by the reference's (exact: the gradient is linear in it), for the
    damping times each of ``factors`` in turn (a generator, one QP per step taken: the
    Levenberg-Marquardt retry of a rejected step with more damping); ``estimate`` (None: the
    prepared one) moves it by the estimate's change, first order as the state's. A QP DAQP
    does not solve gives the linearisation point."""
    p = self.problem
    start = prepared.currents_ma
    if not self.n:
      yield start.copy()
      return
    gradient = prepared.gradient + prepared.state_gain @ (np.asarray(x0, float)
                                                          - prepared.x_predicted)
    if reference_deg is not None:
      gradient = gradient + prepared.reference_gain @ (np.asarray(reference_deg, float)
                                                       - prepared.reference_deg)
    if estimate is not None and prepared.estimate is not None:
      gradient = gradient + prepared.estimate_gain @ (np.asarray(estimate, float)
                                                      - prepared.estimate)
    z0, eye = prepared.z0, np.eye(self.n)
    for factor in factors:
      out = start.copy()
      sol = self._qp(h=prepared.hessian + 2.0 * self.damping * factor * eye, g=gradient,
                     lbx=-z0, ubx=1.0 - z0)
      if self._qp.stats().get("success", False):
        z = np.clip(z0 + np.asarray(sol["x"]).ravel(), 0.0, 1.0)
        out[p.decided] = z.reshape(-1, 2) * p.ceiling_ma
      yield out

  def steps(self, x0, currents_ma: np.ndarray, reference_deg: np.ndarray,
            factors=(1.0,)):
    """:meth:`feedback` of a step prepared at ``x0`` itself (no prediction)."""
    return self.feedback(self.prepare(x0, currents_ma, reference_deg), x0, factors=factors)

  def step(self, x0, currents_ma: np.ndarray, reference_deg: np.ndarray) -> np.ndarray:
    """:meth:`steps` at the step's own damping."""
    return next(self.steps(x0, currents_ma, reference_deg))


@dataclasses.dataclass(frozen=True)
class Prepared:
  """A prepared real-time step (:meth:`GaussNewtonStep.prepare`): the predicted state
  (N_STATE,), the linearisation point (n_commands, 2) mA, the undamped QP's Hessian (n, n) and
  gradient (n,) there for the reference (n_nodes,) deg, z0 (n,) the decided currents over the
  ceiling, and the gradient's change per unit of each state (n, N_STATE), of the reference
  (n, n_nodes) and of the estimate (n, ESTIMATE_SIZE; (n, 0) without one), prepared at
  ``estimate`` (None without one)."""

  x_predicted: np.ndarray
  currents_ma: np.ndarray
  reference_deg: np.ndarray
  hessian: np.ndarray
  gradient: np.ndarray
  z0: np.ndarray
  state_gain: np.ndarray
  reference_gain: np.ndarray
  estimate: np.ndarray | None = None
  estimate_gain: np.ndarray | None = None
