"""The optimal-control problem: direct multiple shooting on the twin's equations, solved by IPOPT.

Decision: one pair of currents (I_q, I_h) per control instant (per pulse of a device), within
[0, I_ceiling] (the least of ``stim.max_current_ma``, the device's maximum and the charge bound
65 uC / PW). The dynamics are the smoothed twin (:mod:`fesmj.optimal.symbolic`) over the loop's
segments (:mod:`fesmj.optimal.schedule`), each integrated by classical RK4 in substeps of at
most ``step_s``; the states at every segment's start are decision variables too (multiple
shooting: Bock & Plitt 1984, IFAC Proc. 17(2):1603), tied by continuity constraints. Objective:

  J = sum_nodes w_n (Theta_n - Theta_d(t_n))^2 / sum w_n   [deg^2, nodes from the evaluation start]
      + charge_weight * charge (mC) + effort_weight * sum I^2 (mA^2)

with w_n the substep length: the mean square tracking error, the square of the RMS error fesmj
reports. Commands whose effect starts after the horizon stay 0. :class:`ShootingProblem` is also
the NMPC's (:mod:`controllers.nmpc`): its first ``n_fixed`` commands are parameters (already
sent), the rest decisions, and it can be solved again from a warm start.

IPOPT: Waechter & Biegler 2006, Math. Program. 106:25; CasADi: Andersson et al. 2019, Math.
Program. Comput. 11:1.

May use: :mod:`fesmj.errors`, :mod:`fesmj.layouts`, :mod:`fesmj.optimal.records`,
:mod:`fesmj.optimal.symbolic`,
:mod:`fesmj.optimal.schedule`, :mod:`fesmj.optimal.size`, casadi, numpy.
"""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from fesmj.layouts import (ACTIVATION_ONLY_INDEX, AP_MODEL, H_ACTIVATION, H_MAX_FORCE,
                           H_MAX_STIFFNESS, N_STATE, Q_ACTIVATION, Q_MAX_FORCE, Q_MAX_STIFFNESS,
                           STATE_NAMES, THETA)
from fesmj.optimal.records import MuscleDrive, Solution
from fesmj.optimal.symbolic import Smoothing, chemical_on, rk4_segment, smooth_recruitment
from fesmj.optimal.schedule import Segment
from fesmj.optimal.size import MAX_NODES, MAX_VARIABLES, check_size

__all__ = ["MuscleDrive", "ShootingProblem", "Solution", "MAX_NODES", "MAX_VARIABLES",
           "ESTIMATE_SIZE", "NO_ESTIMATE"]

#: An estimate's entries (d rad/s^2, s_q, s_h, c, s_g: fesmj.optimal.symbolic.symbolic_rhs), and the
#: estimate that changes nothing.
ESTIMATE_SIZE = 5
NO_ESTIMATE = (0.0, 1.0, 1.0, 1.0, 1.0)

_DEG = 180.0 / math.pi
class ShootingProblem:
  """The NLP of the module docstring on given segments.

  Args:
    segments: the loop's segments (start, steps, command per muscle).
    n_commands: control instants; ``n_fixed`` of them (the first) are parameters.
    timestep_s: the physics step (segments count steps of it).
    plant: the packed plant parameters; ``drive``: :class:`MuscleDrive`.
    ceiling_ma: the highest deliverable current (mA).
    evaluation_start_s: nodes before this time carry no tracking weight (s, from the first
      segment's start).
    step_s: the longest RK4 substep (s).
    charge_weight (deg^2/mC), effort_weight (deg^2/mA^2): penalties.
    angle_range_rad: bounds on Theta at the shooting nodes (the joint range).
    max_iterations: IPOPT's limit; ``ipopt_options``: more IPOPT options (a warm start's).
    step_field, segments_field: the input a too large problem names (:data:`MAX_NODES`,
      :data:`MAX_VARIABLES`): the substep's (e.g. ``opt.step_s``), and (field, value) of what
      set the number of segments (default: the segments' count).
  """

  def __init__(self, segments: list[Segment], n_commands: int, *, n_fixed: int = 0,
               timestep_s: float, plant, drive: MuscleDrive, smoothing: Smoothing,
               ceiling_ma: float, evaluation_start_s: float = 0.0, step_s: float = 5e-3,
               charge_weight: float = 0.0, effort_weight: float = 0.0,
               angle_range_rad: tuple[float, float] = (0.0, math.pi),
               max_iterations: int = 500, period_s: np.ndarray | None = None,
               ipopt_options: dict | None = None, step_field: str = "step_s",
               segments_field: tuple[str, object] | None = None, disturbance: bool = False):
    self.segments, self.n_commands, self.n_fixed = segments, n_commands, n_fixed
    #: Whether the model takes an estimate (d rad/s^2, s_q, s_h, c, s_g), held over the horizon (the
    #: ``estimate`` of :meth:`objective`, :meth:`solve`...; :func:`fesmj.optimal.symbolic.
    #: symbolic_rhs`): an offset-free NMPC's disturbance and its estimator's scales. Without
    #: it the problem's expressions are the twin's exactly.
    self.disturbance = bool(disturbance)
    self.h, self.plant, self.drive, self.smoothing = timestep_s, tuple(plant), drive, smoothing
    #: Per muscle, a pulse-driven activation (its segment input is its pulses' release).
    self.pulsed = tuple(self.plant[offset + AP_MODEL] > 0.5
                        for offset in (Q_ACTIVATION, H_ACTIVATION))
    #: The states the problem solves (indices of STATE_NAMES): a binary muscle's E and CN stay
    #: at rest, so without a pulse-driven muscle they are left out (the NLP of the paper's
    #: eight states); x0, :meth:`simulate`, :meth:`rollout` and a Solution's states are full.
    self.solved = tuple(i for i in range(N_STATE)
                        if any(self.pulsed) or i not in ACTIVATION_ONLY_INDEX)
    self.ceiling_ma = float(ceiling_ma)
    used = sorted({c for s in segments for c in s.command if c >= 0})
    self.decided = [c for c in used if c >= n_fixed]  # commands that reach the horizon
    check_size(segments, len(self.decided), timestep_s, step_s, step_field, segments_field,
                len(self.solved))
    t0 = segments[0].start * timestep_s
    self._functions: dict[tuple[int, int], ca.Function] = {}
    node_t, node_w, self._plan, self._node_start = [], [], [], []
    for seg in segments:
      self._node_start.append(len(node_t))
      duration = seg.steps * timestep_s
      substeps = max(1, math.ceil(duration / step_s - 1e-9))
      self._plan.append((self._segment_function(seg.steps, substeps), seg))
      for j in range(substeps):
        t = seg.start * timestep_s - t0 + (j + 1) * duration / substeps
        node_t.append(t)
        node_w.append(duration / substeps if t > evaluation_start_s + 1e-12 else 0.0)
    self.node_time_s = np.array(node_t)
    weights = np.array(node_w)
    self.node_weight = weights / max(weights.sum(), 1e-300)
    self.period_s = (np.full(n_commands, 1.0 / drive.frequency_hz) if period_s is None
                     else np.asarray(period_s, float))
    # A long problem keeps its segments as function calls (memory and time grow with the
    # expanded graph); a short one (the NMPC's) is expanded, faster per iteration.
    self._expand = len(segments) <= 100
    self._build(charge_weight, effort_weight, angle_range_rad, max_iterations,
                dict(ipopt_options or {}))
    if self._expand:  # built now, not inside the first NMPC pulse's time
      self._single_shooting()

  def _segment_function(self, steps: int, substeps: int) -> ca.Function:
    key = (steps, substeps)
    if key not in self._functions:
      # x: the solved states; v = (on_q, alpha_q, on_h, alpha_h).
      x, v = ca.SX.sym("x", len(self.solved)), ca.SX.sym("v", 4)
      a = ca.SX.sym("estimate", ESTIMATE_SIZE) if self.disturbance else None
      d = self.drive
      # A pulse-driven muscle's v[2 i] is its release input (1/s; symbolic_rhs's first entry).
      inputs = [(v[2 * i], v[2 * i], v[2 * i + 1], v[2 * i]) if self.pulsed[i] else
                (v[2 * i] * d.contraction_rate_per_s,
                 v[2 * i] * d.contraction_rate_per_s + (1 - v[2 * i]) * d.relaxation_rate_per_s,
                 v[2 * i + 1], v[2 * i]) for i in range(2)]
      end, nodes = rk4_segment(self._full(x), inputs, self.plant, self.smoothing,
                               steps * self.h, substeps, estimate=a)
      self._functions[key] = ca.Function(f"seg_{steps}_{substeps}",
                                         [x, v] if a is None else [x, v, a],
                                         [self._reduced(end),
                                          ca.vertcat(*[n[THETA] for n in nodes])])
    return self._functions[key]

  def _call(self, fn, x, v, estimate):
    """A segment function at (x, v) and, with :attr:`disturbance`, ``estimate``."""
    return fn(x, v, estimate) if self.disturbance else fn(x, v)

  def _full(self, x):
    """The whole state (CasADi) from the solved states, the others at rest (0)."""
    if len(self.solved) == N_STATE:
      return x
    where = {i: k for k, i in enumerate(self.solved)}
    return ca.vertcat(*[x[where[i]] if i in where else 0.0 for i in range(N_STATE)])

  def _reduced(self, x):
    """The solved states of a whole state (CasADi)."""
    return x if len(self.solved) == N_STATE else ca.vertcat(*[x[i] for i in self.solved])

  def _expand_rows(self, states: np.ndarray) -> np.ndarray:
    """(n, N_STATE) whole states from (n, len(solved)) solved ones (the others 0)."""
    full = np.zeros((states.shape[0], N_STATE))
    full[:, list(self.solved)] = states
    return full

  def _segment_inputs(self, seg: Segment, current) -> list:
    """A segment function's muscle inputs v = (on_q, alpha_q, on_h, alpha_h): zeros for a
    muscle no command drives (``seg.command[i]`` -1), else :meth:`_muscle_inputs` of
    ``current(c, i)``, command c's current for muscle i (CasADi or numbers alike). A
    pulse-driven muscle's first entry is its release input instead: on R_i / h in the step a
    pulse reaches it (``seg.release``; :func:`fesmj.loop.delivery.pulse_release`), else 0."""
    v = []
    for i, c in enumerate(seg.command):
      on, alpha = (0.0, 0.0) if c < 0 else self._muscle_inputs(current(c, i))
      if self.pulsed[i]:  # (the binary input's on-fraction as it is: not even a * 1.0)
        on = on * (seg.release[i] / self.h) if seg.release[i] else 0.0
      v += [on, alpha]
    return v

  def _numeric_inputs(self, seg: Segment, currents_ma: np.ndarray) -> list[float]:
    """:meth:`_segment_inputs` of the currents (n_commands, 2) as numbers."""
    return [float(y) for y in self._segment_inputs(seg, lambda c, i: currents_ma[c, i])]

  def _muscle_inputs(self, current):
    d = self.drive
    return (chemical_on(current, self.smoothing),
            smooth_recruitment(current, d.pulse_width_us, d.threshold_uc, d.saturation_uc,
                               d.smoothstep, self.smoothing))

  def _build(self, charge_weight, effort_weight, angle_range_rad, max_iterations,
             ipopt_options) -> None:
    n_seg, n_dec = len(self.segments), len(self.decided)
    # Scaled decision variables (IPOPT converges poorly on N/m next to rad): each state over
    # its natural size (K0, F0, 1 rad, 10 rad/s, 1), each current over the ceiling.
    pk = self.plant
    natural = dict(k_q=pk[Q_MAX_STIFFNESS], k_h=pk[H_MAX_STIFFNESS], F_q=pk[Q_MAX_FORCE],
                   F_h=pk[H_MAX_FORCE], theta=1.0, omega=10.0, phi_q=1.0, phi_h=1.0,
                   E_q=1.0, E_h=1.0, CN_q=1.0, CN_h=1.0)
    self._scale = np.array([natural[STATE_NAMES[i]] for i in self.solved])
    sx = ca.DM(self._scale)
    Xs = ca.MX.sym("X", len(self.solved), n_seg + 1)
    Us = ca.MX.sym("U", 2, n_dec)
    X = Xs * ca.repmat(sx, 1, n_seg + 1)
    U = Us * self.ceiling_ma
    x0 = ca.MX.sym("x0", N_STATE)
    fixed = ca.MX.sym("fixed", 2, self.n_fixed)
    ref = ca.MX.sym("ref", len(self.node_time_s))
    estimate = ca.MX.sym("estimate", ESTIMATE_SIZE) if self.disturbance else None
    slot = {c: j for j, c in enumerate(self.decided)}

    def current(c, i):
      return fixed[i, c] if c < self.n_fixed else U[i, slot[c]]

    g, thetas = [(X[:, 0] - self._reduced(x0)) / sx], []
    for s, (fn, seg) in enumerate(self._plan):
      end, nodes = self._call(fn, X[:, s], ca.vertcat(*self._segment_inputs(seg, current)),
                              estimate)
      g.append((X[:, s + 1] - end) / sx)
      thetas.append(nodes)
    theta = ca.vertcat(*thetas)
    self._weights = (charge_weight, effort_weight)
    f = self._objective(theta, U, ref)
    w = ca.vertcat(ca.vec(Xs), ca.vec(Us))
    p = ca.vertcat(x0, ca.vec(fixed), ref, *([estimate] if self.disturbance else []))
    gg = ca.vertcat(*g)
    self._n_w, self._n_x, self._n_g = w.numel(), X.numel(), gg.numel()
    self._theta = ca.Function("theta", [w, p], [theta, f])
    self._shooting = None  # the single-shooting pass (_single_shooting): a short problem's is
    #                        built at construction, a long one's only if asked for
    opts = {"expand": self._expand, "print_time": False,
            "ipopt": {"print_level": 0, "sb": "yes", "max_iter": int(max_iterations),
                      "tol": 1e-8, **ipopt_options}}
    self._solver = ca.nlpsol("ocp", "ipopt", {"x": w, "p": p, "f": f, "g": gg}, opts)
    lam = ca.MX.sym("lam", gg.numel())
    lam_x = ca.MX.sym("lam_x", w.numel())
    grad = ca.gradient(f + ca.dot(lam, gg), w) + lam_x
    self._kkt = ca.Function("kkt", [w, p, lam, lam_x], [grad, gg]).expand()
    lo, hi = angle_range_rad
    lbx = np.full((len(self.solved), n_seg + 1), -np.inf)
    ubx = np.full((len(self.solved), n_seg + 1), np.inf)
    row = self.solved.index(THETA)
    lbx[row, :], ubx[row, :] = lo, hi
    self._lbx = np.concatenate([lbx.ravel(order="F"), np.zeros(2 * n_dec)])
    self._ubx = np.concatenate([ubx.ravel(order="F"), np.ones(2 * n_dec)])

  def _objective(self, theta, decided_ma, reference_deg):
    """The objective (module docstring) of knee angles ``theta`` (rad, at the nodes) and the
    decided currents (2, n_decided; mA): one expression for the NLP and the single-shooting
    pass, CasADi MX or SX alike."""
    charge_weight, effort_weight = self._weights
    err = theta * _DEG - reference_deg
    f = ca.dot(ca.DM(self.node_weight), err * err)
    d = self.drive
    if self.decided:
      per = ca.DM(self.period_s[self.decided]).T
      f = f + (charge_weight * ca.sum2(ca.sum1(decided_ma) * per) * d.pulse_width_us
               * d.frequency_hz * 1e-6)
      f = f + effort_weight * ca.sumsqr(decided_ma)
    return f

  def _single_shooting(self) -> ca.Function:
    """(x0 (N_STATE,), currents (2, n_commands) mA, reference (n_nodes,) deg[, the estimate
    (ESTIMATE_SIZE,) with :attr:`disturbance`]) -> (solved states (len(solved), n_segments +
    1), theta (n_nodes,) rad, objective): the segments chained from x0 as one expanded function
    (a short problem's: the NMPC evaluates it at every pulse)."""
    if self._shooting is None:
      x0 = ca.SX.sym("x0", N_STATE)
      cur = ca.SX.sym("I", 2, self.n_commands)
      ref = ca.SX.sym("ref", len(self.node_time_s))
      estimate = ca.SX.sym("estimate", ESTIMATE_SIZE) if self.disturbance else None
      x = self._reduced(x0)
      states, thetas = [x], []
      for fn, seg in self._plan:
        v = self._segment_inputs(seg, lambda c, i: cur[i, c])
        x, nodes = self._call(fn, x, ca.vertcat(*v), estimate)
        states.append(x)
        thetas.append(nodes)
      theta = ca.vertcat(*thetas)
      decided = (cur[:, self.decided] if self.decided else ca.SX(2, 0))
      self._shooting = ca.Function("single_shooting",
                                   [x0, cur, ref] + ([estimate] if self.disturbance else []),
                                   [ca.horzcat(*states), theta,
                                    self._objective(theta, decided, ref)])
    return self._shooting

  def estimate_args(self, estimate=None) -> list:
    """The estimate argument of the shooting functions: ``[estimate]`` (ESTIMATE_SIZE,) with
    :attr:`disturbance` (None: :data:`NO_ESTIMATE`), none without (where it must be None or
    :data:`NO_ESTIMATE`)."""
    value = NO_ESTIMATE if estimate is None else tuple(float(v) for v in estimate)
    if len(value) != ESTIMATE_SIZE:
      raise ValueError(f"an estimate of {ESTIMATE_SIZE} values (d, s_q, s_h, c, s_g), not {value}")
    if self.disturbance:
      return [np.array(value)]
    if value != NO_ESTIMATE:
      raise ValueError("an estimate of a problem built without one (disturbance=True)")
    return []

  def objective(self, x0, currents_ma: np.ndarray, reference_deg: np.ndarray,
                estimate=None) -> float:
    """The objective of ``currents_ma`` (n_commands, 2) rolled through the smoothed model from
    ``x0`` (single shooting: a feasible trajectory, unlike a stopped solve's iterate), with
    ``reference_deg`` at :attr:`node_time_s` (and the ``estimate``, :meth:`estimate_args`)."""
    _, _, f = self._single_shooting()(np.asarray(x0, float), np.asarray(currents_ma, float).T,
                                       np.asarray(reference_deg, float),
                                       *self.estimate_args(estimate))
    return float(f)

  def rollout(self, x, currents_ma: np.ndarray, first: int, last: int, estimate=None):
    """(state at the start of segment ``last``, knee angles (rad) at the nodes of segments
    ``first`` to ``last`` - 1) of the smoothed model from state ``x`` at segment ``first``."""
    x = np.asarray(x, float)[list(self.solved)]
    thetas = []
    extra = self.estimate_args(estimate)
    for fn, seg in self._plan[first:last]:
      end, nodes = fn(x, self._numeric_inputs(seg, currents_ma), *extra)
      x = np.asarray(end).ravel()
      thetas.append(np.asarray(nodes).ravel())
    return self._expand_rows(x[None, :])[0], (np.concatenate(thetas) if thetas else np.zeros(0))

  def node_range(self, first: int, last: int) -> slice:
    """The nodes of segments ``first`` to ``last`` - 1 (indices into :attr:`node_time_s`)."""
    stop = self._node_start[last] if last < len(self._node_start) else len(self.node_time_s)
    return slice(self._node_start[first], stop)

  def first_segment(self, command: int) -> int:
    """The first segment in which ``command`` drives a muscle (-1: none)."""
    for j, (_, seg) in enumerate(self._plan):
      if command in seg.command:
        return j
    return -1

  def simulate(self, x0, currents_ma: np.ndarray, estimate=None) -> np.ndarray:
    """The smoothed model's shooting nodes (n_segments + 1, N_STATE) under ``currents_ma``
    (n_commands, 2): a forward pass, the feasible start of a solve (a short problem's through
    the compiled single-shooting pass, a long one's segment by segment)."""
    if self._expand:
      states, _, _ = self._single_shooting()(np.asarray(x0, float),
                                             np.asarray(currents_ma, float).T,
                                             np.zeros(len(self.node_time_s)),
                                             *self.estimate_args(estimate))
      return self._expand_rows(np.asarray(states).T)
    x = np.asarray(x0, float)[list(self.solved)]
    states = [x]
    extra = self.estimate_args(estimate)
    for fn, seg in self._plan:
      x = np.asarray(fn(x, self._numeric_inputs(seg, currents_ma), *extra)[0]).ravel()
      states.append(x)
    return self._expand_rows(np.array(states))

  def solve(self, x0, reference_deg: np.ndarray, currents_ma: np.ndarray,
            states: np.ndarray | None = None, multipliers=None,
            estimate=None) -> Solution:
    """Solves from the guess ``currents_ma`` (n_commands, 2; the first ``n_fixed`` rows are the
    fixed commands) and ``states`` (default: :meth:`simulate` of the guess); ``reference_deg``
    at :attr:`node_time_s`. ``multipliers`` (lam_g, lam_x) of an earlier solve warm-start the
    duals; ``estimate`` as :meth:`estimate_args`'s."""
    currents_ma = np.clip(np.asarray(currents_ma, float), 0.0, self.ceiling_ma)
    if states is None:
      states = self.simulate(x0, currents_ma, estimate)
    w0 = np.concatenate([(np.asarray(states)[:, list(self.solved)] / self._scale).T.ravel(
                             order="F"),
                         currents_ma[self.decided].T.ravel(order="F") / self.ceiling_ma])
    p = np.concatenate([np.asarray(x0, float),
                        currents_ma[:self.n_fixed].T.ravel(order="F"),
                        np.asarray(reference_deg, float), *self.estimate_args(estimate)])
    args = dict(x0=w0, p=p, lbx=self._lbx, ubx=self._ubx, lbg=0.0, ubg=0.0)
    if multipliers is not None:
      args.update(lam_g0=multipliers[0], lam_x0=multipliers[1])
    start = time.perf_counter()
    out = self._solver(**args)
    solve_s = time.perf_counter() - start
    stats = self._solver.stats()
    w = np.asarray(out["x"]).ravel()
    lam_g, lam_x = np.asarray(out["lam_g"]).ravel(), np.asarray(out["lam_x"]).ravel()
    self.last_multipliers = (lam_g, lam_x)
    grad, g = self._kkt(w, p, lam_g, lam_x)
    theta, f = self._theta(w, p)
    theta = np.asarray(theta).ravel()
    err = theta * _DEG - np.asarray(reference_deg, float)
    currents = currents_ma.copy()
    u = w[self._n_x:].reshape(-1, 2) * self.ceiling_ma
    currents[self.decided] = u
    unused = np.ones(len(currents), dtype=bool)
    unused[:self.n_fixed] = False
    unused[self.decided] = False
    currents[unused] = 0.0  # their effect starts after the horizon
    iterations = stats.get("iterations", {})
    inf_du = iterations.get("inf_du", [math.nan])
    return Solution(
        currents_ma=currents,
        states=self._expand_rows(w[:self._n_x].reshape(-1, len(self.solved)) * self._scale),
        node_time_s=self.node_time_s.copy(), node_angle_rad=theta,
        objective=float(f), tracking_rms_deg=float(np.sqrt(np.dot(self.node_weight, err * err))),
        stationarity=float(np.max(np.abs(np.asarray(grad)))) if self._n_w else 0.0,
        constraint_violation=float(np.max(np.abs(np.asarray(g)))) if self._n_g else 0.0,
        ipopt_dual_infeasibility=float(inf_du[-1]) if len(inf_du) else math.nan,
        iterations=int(stats.get("iter_count", 0)), success=bool(stats.get("success", False)),
        status=str(stats.get("return_status", "")), solve_s=solve_s)
