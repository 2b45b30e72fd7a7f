"""The analytic twin's right-hand side in CasADi, with smoothed copies of its non-smooth parts.

:func:`symbolic_rhs` writes, term for term, the equations of :func:`fesmj.twin.kernel.rhs`
(MODEL.md sections 2-5) on CasADi expressions, so that IPOPT gets exact first and second
derivatives. Where the exact law is not differentiable the optimiser sees a smoothed copy
(:class:`Smoothing`, each width a documented choice); the figure fesmj reports is always the
optimal sequence replayed on the exact model (:mod:`fesmj.physical_limit`). The smoothed parts:

* the contractile element's branch s_v = sign(w) (MODEL.md section 4, the kink of dk_c/dt) and
  |v|: w / sqrt(w^2 + (K_s e_v)^2) and sqrt(v^2 + e_v^2) - e_v;
* the tension-only tendon max(F_c, 0): (F + sqrt(F^2 + e_F^2)) / 2;
* the recruitment's clip of the charge fraction x to [0, 1] (MODEL.md section 5): two softplus
  corners of width e_x, then the linear or smoothstep shape as in
  :func:`fesmj.stimulator.recruited_fraction`;
* whether the chemical input is on (I > 0): on(I) = 1 - exp(-I / e_I), so that u_ch =
  on U_c - (1 - on) U_r while the pulse is active (exact at I = 0, and within exp(-10) of the
  exact law from 10 e_I on).

Everything else (moment arm, gravity, damping, passive moment, fatigue) is smooth and written
as it is. ``p`` is the packed plant (:func:`fesmj.layouts.pack_plant`); the state layout is
:data:`fesmj.layouts.STATE_NAMES`.

May use: :mod:`fesmj.layouts`, :mod:`fesmj.records`, casadi.
"""

from __future__ import annotations

import dataclasses

import casadi as ca

from fesmj.layouts import (ANKLE_ANGLE, AP_KM, AP_MODEL, AP_RATE_SCALE, AP_RELEASE_TIME,
                           AP_TAU1, AP_TAU2, COM, DAMPING, GRAVITY, H_ACTIVATION,
                           H_CONTRACTILE_LENGTH, Q_ACTIVATION,
                           H_FATIGUE_MODEL, H_FATIGUE_TIME, H_MAX_FORCE, H_MAX_STIFFNESS,
                           H_MIN_FITNESS, H_RECOVERY_TIME, H_SERIES_STIFFNESS,
                           HAMSTRINGS_INSERTION, HIP_ANGLE, INERTIA, MASS, PASSIVE_MOMENT,
                           PULLEY_RADIUS, Q_CONTRACTILE_LENGTH, Q_FATIGUE_MODEL, Q_FATIGUE_TIME,
                           Q_MAX_FORCE, Q_MAX_STIFFNESS, Q_MIN_FITNESS, Q_RECOVERY_TIME,
                           Q_SERIES_STIFFNESS, STATE_NAMES, THIGH_LENGTH)
from fesmj.records import documented, quantity, validate_fields

__all__ = ["Smoothing", "symbolic_rhs", "smooth_recruitment", "chemical_on", "rk4_segment"]

_DEG = 180.0 / 3.141592653589793


@documented
@dataclasses.dataclass(frozen=True)
class Smoothing:
  """The widths of the smoothed parts of the muscle law the optimiser sees (module docstring)."""

  velocity_m_s: float = quantity(
      1e-3, "m/s", lo=0.0, lo_open=True,
      source="[choice] e_v: 1 mm/s, under 1 % of the contractile velocities of the steps "
             "(r omega about 0.04 m x 3 rad/s) and of the gait")
  force_n: float = quantity(
      1.0, "N", lo=0.0, lo_open=True,
      source="[choice] e_F: 1 N, under 0.1 % of F0 (1000-1250 N); the smoothed tendon carries "
             "at most e_F / 2 at F_c = 0")
  recruitment: float = quantity(
      0.01, "-", lo=0.0, lo_open=True,
      source="[choice] e_x: 1 % of the threshold-to-saturation charge span")
  current_ma: float = quantity(
      0.005, "mA", lo=0.0, lo_open=True,
      source="[choice] e_I: 5 uA on the ideal stimulator. The optimum uses sub-threshold "
             "currents (any I > 0 turns the chemical input on, which speeds the muscle's "
             "relaxation, MODEL.md section 5); a width of 0.2 mA let it reach inputs the exact "
             "law cannot give (4 deg of replay deviation on a 1.3 s steps problem, 0.37 deg at "
             "5 uA). On a device at least half its current step: a current below it rounds to "
             "0, off (1.0 mA on the RehaStim 2: 0.3 deg of deviation on the clinical steps' "
             "first second, 3 deg at 5 uA)")
  calcium: float = quantity(
      1e-4, "-", lo=0.0, lo_open=True,
      source="[choice] e_CN: CN >= 0 as (CN + sqrt(CN^2 + e^2)) / 2, off by e^2 / (4 CN), "
             "about 1e-8 at a contraction's CN of 0.5, and of curvature 1 / (2 e) at CN = 0 "
             "(an unstimulated muscle's nodes sit there); a pulse-driven muscle only")

  def __post_init__(self):
    validate_fields(self)


def _softplus(x, width):
  """width log(1 + exp(x / width)), a smooth max(x, 0), written without overflow."""
  return ca.fmax(x, 0.0) + width * ca.log1p(ca.exp(-ca.fabs(x) / width))


def smooth_recruitment(current_ma, pulse_width_us, threshold_uc, saturation_uc, smoothstep,
                       smoothing: Smoothing):
  """alpha(I) of :func:`fesmj.stimulator.recruited_fraction` with the clip to [0, 1] smoothed."""
  x = (current_ma * pulse_width_us * 1e-3 - threshold_uc) / (saturation_uc - threshold_uc)
  e = smoothing.recruitment
  x = _softplus(x, e)
  x = x - _softplus(x - 1.0, e)
  return x * x * (3.0 - 2.0 * x) if smoothstep else x


def chemical_on(current_ma, smoothing: Smoothing):
  """Smoothed [I > 0] for I >= 0: 1 - exp(-I / e_I) (module docstring)."""
  return 1.0 - ca.exp(-current_ma / smoothing.current_ma)


def _contractile_rates(k, f, length_rate, u_plus, u_abs, alpha, f0, k0, ks, lc0, s: Smoothing):
  """(dk_c/dt, dF_c/dt) of :func:`fesmj.plant.muscle.contractile_rates`, s_v and |v| smoothed.

  With u_plus = |u|+ and u_abs = |u| given (the chemical input is on or off, not a sign to
  take): w = K_s dL/dt - A, den = K_s + k_c - s_v F_c / L_c0, v = w / den."""
  drive = alpha * f0 * u_plus - u_abs * f
  w = ks * length_rate - drive
  ew = ks * s.velocity_m_s
  s_v = w / ca.sqrt(w * w + ew * ew)
  v = w / (ks + k - s_v * f / lc0)
  v_abs = ca.sqrt(v * v + s.velocity_m_s ** 2) - s.velocity_m_s
  force_rate = ks * (length_rate - v)
  stiffness_rate = -(u_abs + v_abs / lc0) * k + alpha * k0 * u_plus
  return stiffness_rate, force_rate


def _fatigue_rate(phi, active, model, mu_min, t_fat, t_rec):
  """:func:`fesmj.plant.muscle.fatigue_rate` with a = alpha while on (``active``); 0 without
  fatigue (``model`` 0, a number known when the problem is built)."""
  if model < 0.5:
    return 0.0 * phi
  return (1.0 - mu_min - phi) * active / t_fat - phi * (1.0 - active) / t_rec


def _passive_moment(theta, hip_deg, ankle_deg):
  """:func:`fesmj.plant.passive.riener_edrich_knee_moment` of theta (rad), in N m."""
  k = theta * _DEG
  return (ca.exp(1.800 - 0.0460 * ankle_deg - 0.0352 * k + 0.0217 * hip_deg)
          - ca.exp(-3.971 - 0.0004 * ankle_deg + 0.0495 * k - 0.0128 * hip_deg)
          - 4.820 + ca.exp(2.220 - 0.150 * k))


def _smooth_tendon(f, s: Smoothing):
  return 0.5 * (f + ca.sqrt(f * f + s.force_n ** 2))


def _activation(release, calcium, u, p, offset, smoothing: Smoothing):
  """(dE/dt, dCN/dt, the element's rate u 1/s, the fraction of the recruited fibres it
  drives) of a pulse-driven muscle: :func:`fesmj.plant.muscle.activation_rates` and
  :func:`fesmj.plant.muscle.activation_drive`, CN >= 0 smoothed as (CN + sqrt(CN^2 + e^2)) / 2
  with e = ``smoothing.calcium`` (the exact law's max(CN, 0); CN is never below 0 on the exact
  dynamics, but a shooting node may set it there)."""
  tau_c, km = p[offset + AP_RELEASE_TIME], p[offset + AP_KM]
  tau1, tau2 = p[offset + AP_TAU1], p[offset + AP_TAU2]
  e = smoothing.calcium
  c = 0.5 * (calcium + ca.sqrt(calcium * calcium + e * e))
  bound = c / (km + c)
  tau = tau1 + tau2 * bound
  return (u - release / tau_c, (release - calcium) / tau_c, p[offset + AP_RATE_SCALE] / tau,
          bound * tau / (tau1 + tau2))


def _estimated(p, estimate):
  """The packed plant with an estimate's scales applied (``estimate`` = (d, s_q, s_h, c, s_g):
  :func:`symbolic_rhs`): each muscle's F0, K0 and K_s times its strength, the inertia times c,
  the mass times s_g."""
  q = list(p)
  for scale, slots in ((estimate[1], (Q_MAX_FORCE, Q_MAX_STIFFNESS, Q_SERIES_STIFFNESS)),
                       (estimate[2], (H_MAX_FORCE, H_MAX_STIFFNESS, H_SERIES_STIFFNESS)),
                       (estimate[3], (INERTIA,)), (estimate[4], (MASS,))):
    for slot in slots:
      q[slot] = p[slot] * scale
  return q


def symbolic_rhs(x, inputs, p, smoothing: Smoothing, estimate=None):
  """dx/dt (a CasADi column of N_STATE) of the knee-muscle plant, :func:`fesmj.twin.kernel.rhs`
  with the smoothed parts of the module docstring.

  Args:
    x: the state, N_STATE entries in :data:`fesmj.layouts.STATE_NAMES` order.
    inputs: per muscle (quadriceps, hamstrings) (u_plus 1/s, u_abs 1/s, alpha -, on -):
      |u_ch|+, |u_ch|, the recruited fraction and whether u_ch > 0 (the fatigue's activation
      is alpha on), already smoothed by the caller.
    p: the packed plant parameters (plain floats, :func:`fesmj.layouts.pack_plant`).
    estimate: None, or what a controller's estimator says the model gets wrong (CasADi or
      numbers): (d, s_q, s_h, c, s_g), an angular acceleration d (rad/s^2) added to the knee's (the
      offset-free disturbance, :meth:`controllers.twin_predictor.TwinPredictor.observe`), the
      quadriceps' and hamstrings' strengths (F0, K0 and K_s scaled together), the inertia's
      and the shank mass's scales (:mod:`controllers.estimation`); None leaves the expression
      the twin's exactly.
  """
  accel = None
  if estimate is not None:
    p, accel = _estimated(p, estimate), estimate[0]
  v = {name: x[i] for i, name in enumerate(STATE_NAMES)}  # by name (fesmj.state)
  k_q, k_h, f_q, f_h, phi_q, phi_h = v["k_q"], v["k_h"], v["F_q"], v["F_h"], v["phi_q"], v["phi_h"]
  theta, omega = v["theta"], v["omega"]
  (up_q, ua_q, a_q, on_q), (up_h, ua_h, a_h, on_h) = inputs
  r = p[PULLEY_RADIUS]
  l0, lii = p[THIGH_LENGTH], p[HAMSTRINGS_INSERTION]
  d_h = l0 * lii * ca.sin(theta) / ca.sqrt(l0 * l0 + lii * lii + 2.0 * l0 * lii * ca.cos(theta))
  # A pulse-driven muscle (activation.model ding2003, a plain float here): its input up is its
  # pulses' release, its calcium stage drives the element and the fatigue
  # (fesmj.plant.muscle.muscle_rates); the binary input leaves E and CN at rest.
  activation = {}
  for m, offset in (("q", Q_ACTIVATION), ("h", H_ACTIVATION)):
    if p[offset + AP_MODEL] != 0.0:
      activation[m] = _activation(v[f"E_{m}"], v[f"CN_{m}"], up_q if m == "q" else up_h, p,
                                  offset, smoothing)
  if "q" in activation:
    _, _, up_q, fraction = activation["q"]
    ua_q, a_q, on_q = up_q, a_q * fraction, 1.0
  if "h" in activation:
    _, _, up_h, fraction = activation["h"]
    ua_h, a_h, on_h = up_h, a_h * fraction, 1.0
  dk_q, df_q = _contractile_rates(k_q, f_q, r * omega, up_q, ua_q, a_q * (1.0 - phi_q),
                                  p[Q_MAX_FORCE], p[Q_MAX_STIFFNESS], p[Q_SERIES_STIFFNESS],
                                  p[Q_CONTRACTILE_LENGTH], smoothing)
  dk_h, df_h = _contractile_rates(k_h, f_h, -d_h * omega, up_h, ua_h, a_h * (1.0 - phi_h),
                                  p[H_MAX_FORCE], p[H_MAX_STIFFNESS], p[H_SERIES_STIFFNESS],
                                  p[H_CONTRACTILE_LENGTH], smoothing)
  dphi_q = _fatigue_rate(phi_q, a_q * on_q, p[Q_FATIGUE_MODEL], p[Q_MIN_FITNESS],
                         p[Q_FATIGUE_TIME], p[Q_RECOVERY_TIME])
  dphi_h = _fatigue_rate(phi_h, a_h * on_h, p[H_FATIGUE_MODEL], p[H_MIN_FITNESS],
                         p[H_FATIGUE_TIME], p[H_RECOVERY_TIME])
  torque = (-r * _smooth_tendon(f_q, smoothing) + d_h * _smooth_tendon(f_h, smoothing)
            + p[MASS] * p[GRAVITY] * p[COM] * ca.cos(theta) - p[DAMPING] * omega)
  if p[PASSIVE_MOMENT] != 0.0:
    torque = torque + _passive_moment(theta, p[HIP_ANGLE], p[ANKLE_ANGLE])
  acc = torque / p[INERTIA] if accel is None else torque / p[INERTIA] + accel
  rates = dict(k_q=dk_q, k_h=dk_h, F_q=df_q, F_h=df_h, theta=omega, omega=acc,
               phi_q=dphi_q, phi_h=dphi_h, E_q=0.0, E_h=0.0, CN_q=0.0, CN_h=0.0)
  for m in activation:
    rates[f"E_{m}"], rates[f"CN_{m}"] = activation[m][0], activation[m][1]
  return ca.vertcat(*(rates[name] for name in STATE_NAMES))


def rk4_segment(x, inputs, p, smoothing: Smoothing, duration_s, substeps: int,
                estimate=None):
  """The state after ``substeps`` classical RK4 steps of ``duration_s / substeps`` with the
  inputs held (MuJoCo's RK4 tableau, :func:`fesmj.twin.kernel.rk4_step`), and the list of the
  states at the end of each substep; ``estimate`` as :func:`symbolic_rhs`'s."""
  h = duration_s / substeps
  nodes = []
  for _ in range(substeps):
    k1 = symbolic_rhs(x, inputs, p, smoothing, estimate)
    k2 = symbolic_rhs(x + 0.5 * h * k1, inputs, p, smoothing, estimate)
    k3 = symbolic_rhs(x + 0.5 * h * k2, inputs, p, smoothing, estimate)
    k4 = symbolic_rhs(x + h * k3, inputs, p, smoothing, estimate)
    x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    nodes.append(x)
  return x, nodes
