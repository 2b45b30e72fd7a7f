"""The records of the optimal-control problem (:mod:`fesmj.optimal.problem`): what turns a
current into the muscle inputs, and one solve's result.

May use: numpy.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["MuscleDrive", "Solution"]


@dataclasses.dataclass(frozen=True)
class MuscleDrive:
  """What turns a current into the muscle inputs (the stimulator's recruitment and rates)."""

  pulse_width_us: float
  threshold_uc: float
  saturation_uc: float
  smoothstep: bool
  contraction_rate_per_s: float
  relaxation_rate_per_s: float
  frequency_hz: float


@dataclasses.dataclass(frozen=True)
class Solution:
  """One IPOPT solve. Arrays: ``currents_ma`` (n_commands, 2) the decided currents (the fixed
  ones included), ``states`` (n_segments + 1, N_STATE) the shooting nodes, ``node_time_s`` and
  ``node_angle_rad`` (n_nodes,) the predicted knee angle at every RK4 substep's end.

  ``objective`` is J (deg^2 plus the penalties), ``tracking_rms_deg`` the predicted RMS error;
  ``stationarity`` the infinity norm of the Lagrangian's gradient (grad f + J_g' lam_g + lam_x),
  ``constraint_violation`` max |g|, both in the problem's scaled variables (each state over its
  natural size, each current over the ceiling; IPOPT's own scaling aside): the KKT residual;
  ``ipopt_dual_infeasibility`` IPOPT's own (scaled) figure; ``solve_s`` wall time (s)."""

  currents_ma: np.ndarray
  states: np.ndarray
  node_time_s: np.ndarray
  node_angle_rad: np.ndarray
  objective: float
  tracking_rms_deg: float
  stationarity: float
  constraint_violation: float
  ipopt_dual_infeasibility: float
  iterations: int
  success: bool
  status: str
  solve_s: float
