"""The control laws and the electromechanical delay against sequences computed by hand.

Every expected value here comes from the equations of docs/MODEL.md (section 6: the sliding
variable, the prescribed convergence law and its saturation decay, the co-contraction
allocation; section 5 and docs/loop.md: the delay as whole physics steps), re-implemented in a
few lines in this file, never from fesmj's own functions, at gains that differ from the defaults
and from each other (so a swapped slot or a changed constant fails). Both paths are checked:
the plain controller objects and the Python loop, and the compiled sample and the compiled loop.
"""

import math

import numpy as np
import pytest

import controllers
import fesmj
from fesmj.loop.closed_loop import ClosedLoop
from fesmj.plant import compiled
from fesmj.scenarios.references import StepReference

needs_numba = pytest.mark.skipif(not compiled.available(), reason="numba is not installed")

#: Gains of the paper's law, none at its default (lambda 10, lambda_1 20, rho 0.7, V_M 1), T s.
LAMBDA, LAMBDA_1, RHO, V_M, T = 7.3, 13.1, 0.63, 23.0, 1.7e-3
#: The allocation (paper eqs. 11-12 with tau1, tau2 of its section IV), none at its default.
XI_Q, XI_H, U_NOM, TAU1, TAU2, I_MAX = 0.31, 0.17, 0.83, 1.21, 0.74, 157.0


def _sign(x):
  # The laws' sign with the numerical zero of controllers.base (1e-9, docs/controllers.md).
  return 0.0 if abs(x) <= 1e-9 else math.copysign(1.0, x)


def _hand_allocation(u):
  """(I_q, I_h) mA of u (MODEL.md section 6, with tau1, tau2)."""
  if u > 0:
    drive = min(TAU1 * u / U_NOM, 1.0) * I_MAX
    return drive, XI_Q * drive
  if u < 0:
    drive = min(TAU2 * -u / U_NOM, 1.0) * I_MAX
    return XI_H * drive, drive
  return 0.0, 0.0


def _hand_hosm(samples, max_rate, direct=False):
  """[(s, u, I_q, I_h)] of the prescribed convergence law (MODEL.md section 6) over samples of
  (Theta, dTheta, Theta_d, dTheta_d): y2 a finite difference (0 at the first sample), u
  integrated by explicit Euler inside |u| <= 1 and decayed exactly, u exp(-T), outside
  (du/dt = -u); ``direct``: u = -V_M sign(y2 - g(y1)) clipped to [-1, 1]."""
  u, last, out = 0.0, None, []
  for theta, omega, theta_d, omega_d in samples:
    s = (omega_d - omega) + LAMBDA * (theta_d - theta)
    y2 = 0.0 if last is None else (s - last) / T
    last = s
    g = -LAMBDA_1 * abs(s) ** RHO * _sign(s)
    if direct:
      u = max(-1.0, min(1.0, -max_rate * _sign(y2 - g)))
    elif abs(u) > 1.0:
      u = u * math.exp(-T)
    else:
      u = u - T * max_rate * _sign(y2 - g)
    out.append((s, u, *_hand_allocation(u)))
  return out


def _samples():
  """80 samples that switch the law both ways, then 120 at a fixed error that calls for the
  quadriceps (s < 0 held: y2 = 0 < g(s)), so u ramps past 1 and decays back, twice or more."""
  rng = np.random.default_rng(7)
  varied = [(1.2 + 0.4 * rng.standard_normal(), 2.0 * rng.standard_normal(),
             1.3 + 0.3 * rng.standard_normal(), 0.5 * rng.standard_normal()) for _ in range(80)]
  return varied + [(1.9, 0.0, 1.6, 0.0)] * 120


def _controller(max_rate, form="integral"):
  stim = fesmj.StimulationParams(max_current_ma=I_MAX)
  overrides = dict(slope_per_s=LAMBDA, convergence_gain=LAMBDA_1, exponent=RHO,
                   max_rate_per_s=max_rate, form=form, xi_q=XI_Q, xi_h=XI_H, u_nom=U_NOM,
                   tau1=TAU1, tau2=TAU2)
  return controllers.make_controller("hosm", overrides, stim=stim, period_s=T)


def _plain_sequence(ctrl, samples):
  out = []
  for k, (theta, omega, theta_d, omega_d) in enumerate(samples):
    cmd = ctrl(k * T, theta, omega, theta_d, omega_d)
    out.append((ctrl.signals.s, ctrl.signals.u, cmd.current_q_ma, cmd.current_h_ma))
  return out


def _compiled_sequence(ctrl, samples):
  """The compiled sample as the compiled loop calls it (fesmj/loop/fast_kernel.py)."""
  sample = ctrl.compiled_sample()
  u = last = 0.0
  out = []
  for k, (theta, omega, theta_d, omega_d) in enumerate(samples):
    u, last, i_q, i_h = sample.function(u, last, k == 0, theta, omega, theta_d, omega_d,
                                        sample.law, sample.alloc)
    out.append((last, u, i_q, i_h))
  return out


def _assert_sequences_equal(got, want):
  assert len(got) == len(want)
  for k, (g, w) in enumerate(zip(got, want)):
    # rounding of the same operations: measured 0; the law's steps are T V_M = 0.039
    assert g == pytest.approx(w, rel=1e-12, abs=1e-12), f"sample {k}"


def _decays(sequence):
  """The runs of samples after u first exceeds 1: (peak, the u that follow while above 1)."""
  u = [row[1] for row in sequence]
  runs, k = [], 0
  while k < len(u):
    if u[k] > 1.0:
      j = k + 1
      while j < len(u) and u[j - 1] > 1.0:
        j += 1
      runs.append((u[k], u[k + 1:j]))
      k = j
    else:
      k += 1
  return runs


def test_hand_sequence_exercises_both_branches_of_the_law():
  want = _hand_hosm(_samples(), V_M)
  u = np.array([row[1] for row in want])
  steps = np.diff(u)
  # Inside |u| <= 1 u moves by exactly T V_M; outside it decays by the factor exp(-T).
  assert np.any(np.isclose(steps, T * V_M)) and np.any(np.isclose(steps, -T * V_M))
  runs = _decays(want)
  assert len(runs) >= 2
  for peak, after in runs:
    assert peak > 1.0 and len(after) >= 5  # (1 + T V_M) exp(-jT) > 1 for about 20 samples
    # the closed form of du/dt = -u over j samples from the peak, u_peak exp(-j T)
    assert after == pytest.approx([peak * math.exp(-j * T) for j in range(1, len(after) + 1)],
                                  rel=1e-12)


def test_hosm_integral_law_by_hand_plain():
  samples = _samples()
  _assert_sequences_equal(_plain_sequence(_controller(V_M), samples), _hand_hosm(samples, V_M))


@needs_numba
def test_hosm_integral_law_by_hand_compiled():
  samples = _samples()
  _assert_sequences_equal(_compiled_sequence(_controller(V_M), samples),
                          _hand_hosm(samples, V_M))


@pytest.mark.parametrize("max_rate", [0.61, 1.7])  # below 1, and clipped to 1
def test_hosm_direct_law_by_hand_both_paths(max_rate):
  samples = _samples()
  want = _hand_hosm(samples, max_rate, direct=True)
  assert {row[1] for row in want} == {-min(max_rate, 1.0), min(max_rate, 1.0)}
  _assert_sequences_equal(_plain_sequence(_controller(max_rate, "direct"), samples), want)
  if compiled.available():
    _assert_sequences_equal(_compiled_sequence(_controller(max_rate, "direct"), samples), want)


# -- the baselines (plain path only: they have no compiled sample) ---------------------------

def test_super_twisting_by_hand():
  k1, k2, lam = 0.83, 6.1, 8.7  # none at its default (1.2, 4, 10)
  ctrl = controllers.make_controller(
      "super_twisting", dict(sqrt_gain=k1, integral_gain=k2, slope_per_s=lam, xi_q=XI_Q,
                             xi_h=XI_H, u_nom=U_NOM, tau1=TAU1, tau2=TAU2),
      stim=fesmj.StimulationParams(max_current_ma=I_MAX), period_s=T)
  w = 0.0
  samples = _samples()
  for k, (theta, omega, theta_d, omega_d) in enumerate(samples):
    # Levant's super-twisting, u = -k1 |s|^(1/2) sign s + w, dw/dt = -k2 sign s, |w| <= 1
    s = (omega_d - omega) + lam * (theta_d - theta)
    u = -k1 * math.sqrt(abs(s)) * _sign(s) + w
    w = min(1.0, max(-1.0, w - T * k2 * _sign(s)))
    cmd = ctrl(k * T, theta, omega, theta_d, omega_d)
    assert (ctrl.signals.u, cmd.current_q_ma, cmd.current_h_ma) == pytest.approx(
        (u, *_hand_allocation(u)), rel=1e-12, abs=1e-12), k
  assert w == 1.0  # the long stretch at s < 0 drove w to its bound


def test_boundary_layer_smc_by_hand():
  gain, layer, lam = 0.77, 0.41, 6.9
  ctrl = controllers.make_controller(
      "smc", dict(gain=gain, boundary_layer_rad_s=layer, slope_per_s=lam),
      stim=fesmj.StimulationParams(), period_s=T)
  for k, (theta, omega, theta_d, omega_d) in enumerate(_samples()):
    s = (omega_d - omega) + lam * (theta_d - theta)
    ctrl(k * T, theta, omega, theta_d, omega_d)
    assert ctrl.signals.u == pytest.approx(-gain * max(-1.0, min(1.0, s / layer)), rel=1e-12)


def test_pid_by_hand():
  kp, ki, kd, limit = 3.3, 5.9, 0.27, 0.88
  ctrl = controllers.make_controller(
      "pid", dict(proportional=kp, integral=ki, derivative=kd, output_limit=limit),
      stim=fesmj.StimulationParams(), period_s=T)
  integral, saturated = 0.0, 0
  for k, (theta, omega, theta_d, omega_d) in enumerate(_samples()):
    e, de = theta_d - theta, omega_d - omega
    raw = -(kp * e + ki * integral + kd * de)
    u = max(-limit, min(limit, raw))
    # conditional integration: frozen while saturated with -Ki e pushing further out
    if u == raw or _sign(-e) != _sign(raw):
      integral += T * e
    else:
      saturated += 1
    ctrl(k * T, theta, omega, theta_d, omega_d)
    assert ctrl.signals.u == pytest.approx(u, rel=1e-12, abs=1e-15), k
  assert saturated > 0  # the anti-windup branch ran


# -- the electromechanical delay: the exact physics step of the force's onset -----------------

H = 1e-4  # the paper plant's physics step (s)
EMD_Q_S, EMD_H_S = 0.0123, 0.0071  # distinct delays: 123 and 71 physics steps
ONSET_S = 0.02345  # off the step grid: the first step after it is 235
LATENCIES_S = [0.0, 0.0037]  # none, and the command latency of 37 physics steps


def _delayed_plant():
  return fesmj.load_plant("paper", {"quadriceps.electromechanical_delay_s": str(EMD_Q_S),
                                    "hamstrings.electromechanical_delay_s": str(EMD_H_S)})


def _first_nonzero(values, floor=0.0):
  return int(np.flatnonzero(np.abs(values) > floor)[0])


def _assert_onset(sim, muscle, latency_s):
  """The stimulation of ``muscle`` (0 quadriceps, 1 hamstrings; the other silent) is commanded
  at step n_c, delivered at n0 = n_c + latency / h; its inputs (alpha) change at step
  n0 + d / h, the inputs of row n being those held over step n; its force first differs from 0
  in the row after (the state after that step). Exact steps, no slack."""
  assert sim.timestep_s == H
  n0 = math.floor(ONSET_S / H) + 1 + round(latency_s / H)
  assert _first_nonzero(sim.current_ma[:, muscle]) == n0
  at = n0 + round((EMD_Q_S, EMD_H_S)[muscle] / H)
  # the other muscle silent until the force has risen (a closed loop may brake after it)
  assert not np.any(sim.current_ma[:at + 2, 1 - muscle])
  assert _first_nonzero(sim.alpha[:, muscle]) == at
  # At rest the force drifts by rounding (the twin: 1e-37 N); one step of a recruited muscle
  # raises it by about alpha F0 U_c h, some newtons.
  assert _first_nonzero(sim.force_n[:, muscle], 1e-9) == at + 1


@pytest.mark.parametrize("latency_s", LATENCIES_S)
@pytest.mark.parametrize("muscle", [0, 1])
@pytest.mark.parametrize("backend", ["mujoco", "analytic"])
def test_emd_onset_is_the_exact_physics_step_open_loop(backend, muscle, latency_s):
  def command(t):
    on = 93.0 if t > ONSET_S else 0.0
    return fesmj.StimulationCommand(*((on, 0.0) if muscle == 0 else (0.0, on)))
  stim = fesmj.StimulationParams(command_latency_s=latency_s)
  sim = fesmj.simulate(_delayed_plant(), stim, fesmj.open_loop(command), duration_s=0.05,
                       backend=backend, control_period_steps=1, acceleration="plain")
  _assert_onset(sim, muscle, latency_s)


@pytest.mark.parametrize("acceleration", [
    "plain", pytest.param("compiled", marks=[needs_numba, pytest.mark.slow])])  # compiles loops
@pytest.mark.parametrize("backend", ["mujoco", "analytic"])
@pytest.mark.parametrize("muscle, target_deg", [(0, 55.0), (1, 120.0)])
@pytest.mark.parametrize("latency_s", LATENCIES_S)
def test_emd_onset_is_the_exact_physics_step_in_both_loops(backend, acceleration, muscle,
                                                           target_deg, latency_s):
  # The direct law at rest is silent (s = 0); at the reference's step it drives one muscle at
  # once, I = min(tau V_M / u_nom, 1) I_max, the other not at all (xi = 0). "compiled" runs
  # the compiled loop (its delivery stage compiled), "plain" the Python loop.
  from fesmj.loop import fast
  ctrl = controllers.make_controller(
      "hosm", dict(form="direct", max_rate_per_s=0.9, xi_q=0.0, xi_h=0.0, tau1=TAU1, tau2=TAU2,
                   u_nom=U_NOM),
      stim=fesmj.StimulationParams(max_current_ma=I_MAX), period_s=H)
  if acceleration == "compiled":
    assert fast.supports(ctrl, backend, None)
  loop = ClosedLoop(ctrl, StepReference(holds=((ONSET_S, 1.0, target_deg),)))
  stim = fesmj.StimulationParams(max_current_ma=I_MAX, command_latency_s=latency_s)
  sim = fesmj.simulate(_delayed_plant(), stim, loop, duration_s=0.05, backend=backend,
                       acceleration=acceleration)
  _assert_onset(sim, muscle, latency_s)
  drive = min((TAU1, TAU2)[muscle] * 0.9 / U_NOM, 1.0) * I_MAX
  delivered = math.floor(ONSET_S / H) + 1 + round(latency_s / H)
  assert sim.current_ma[delivered, muscle] == pytest.approx(drive, rel=1e-12)
