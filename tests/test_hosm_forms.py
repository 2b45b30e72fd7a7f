"""The two readings of the paper's law (``ctrl.form``, docs/paper.md) and
the allocation's free parameters of its section IV (u_nom, tau1, tau2): small cases with known
answers, the compiled loop against the Python loop for the direct form, and (slow) the bars the
direct form meets on the ideal loop with the paper's gains (issue 13, "Must show")."""

import math

import numpy as np
import pytest

import controllers
from controllers.base import CoContraction, CoContractionParams, ControlContext
from controllers.hosm import (HOSMForm, HOSMParams, PrescribedConvergence, convergence_curve,
                              direct_convergence_control)
from fesmj.errors import InputError
from fesmj.metrics import BAR_HOLD_RMS_DEG, BAR_SETTLE_S
from fesmj.stimulator import StimulationParams
from fesmj.tracking import run_tracking

STIM = StimulationParams(max_current_ma=180.0)
ONOFF = CoContraction(CoContractionParams(xi_q=0.0, xi_h=0.0), STIM)


def _direct(period_s=1e-4, allocation=ONOFF, **gains):
  return PrescribedConvergence(HOSMParams(form=HOSMForm.DIRECT, **gains),
                               ControlContext(allocation, period_s))


def _feed_s(ctrl, s):
  """Calls a controller so that its sliding variable equals s (angle and reference 0)."""
  ctrl(0.0, 0.0, 0.0, 0.0, s)
  return ctrl.signals


def test_direct_law_sets_u_against_the_surface():
  # y2 - g(y1) > 0 (above the curve): u = -V_M (hamstrings); below: u = +V_M; on it: 0.
  gain, rho, v_m = 17.0, 0.65, 0.6
  g = convergence_curve(0.3, gain, rho)
  assert direct_convergence_control(0.3, 0.0, v_m, gain, rho) == -v_m  # 0 > g(0.3) < 0
  assert direct_convergence_control(0.3, g - 0.01, v_m, gain, rho) == v_m
  assert direct_convergence_control(-0.3, 0.0, v_m, gain, rho) == v_m
  assert direct_convergence_control(0.3, g, v_m, gain, rho) == 0.0
  assert direct_convergence_control(0.0, 0.0, v_m, gain, rho) == 0.0


def test_direct_law_saturates_at_one():
  # |u| <= 1 means I_max: a V_M above 1 is clipped, in both directions.
  assert direct_convergence_control(0.4, 0.0, 3.5, 20.0, 0.7) == -1.0
  assert direct_convergence_control(-0.4, 0.0, 3.5, 20.0, 0.7) == 1.0
  ctrl = _direct(max_rate_per_s=2.5)
  us = [_feed_s(ctrl, 2.0 * math.sin(0.003 * k)).u for k in range(3000)]
  assert max(abs(u) for u in us) == 1.0 and set(us) <= {-1.0, 0.0, 1.0}


def test_direct_form_has_no_memory_of_u_and_integral_form_ramps():
  # The first sample (y2 = 0) of s = 0.5: direct u = -V_M at once, integral u = -T V_M.
  direct = _direct(period_s=2e-3, max_rate_per_s=0.7)
  integral = PrescribedConvergence(HOSMParams(max_rate_per_s=0.7), ControlContext(ONOFF, 2e-3))
  assert _feed_s(direct, 0.5).u == -0.7
  assert _feed_s(integral, 0.5).u == pytest.approx(-0.7 * 2e-3, rel=1e-12)
  # Three more samples: the integral form keeps ramping, the direct form stays at -V_M.
  for k in range(2, 5):
    assert _feed_s(direct, 0.5).u == -0.7
    assert _feed_s(integral, 0.5).u == pytest.approx(-0.7 * 2e-3 * k, rel=1e-12)
  # A jump of s to below the curve flips the direct u in one sample (y2 = -250 / s).
  assert _feed_s(direct, 0.0).u == 0.7
  cmd = direct.allocation(direct.signals.u)
  assert cmd.current_q_ma == pytest.approx(0.7 * 180.0) and cmd.current_h_ma == 0.0


def test_tau1_and_tau2_scale_u_by_its_sign_and_u_nom_normalises():
  alloc = CoContraction(CoContractionParams(xi_q=0.3, xi_h=0.1, u_nom=0.8, tau1=0.5, tau2=1.5),
                        STIM)
  cmd = alloc(0.4)  # u > 0: I_q = tau1 u / u_nom I_max = 0.25 * 180 mA, I_h = xi_q I_q
  assert cmd.current_q_ma == pytest.approx(45.0) and cmd.current_h_ma == pytest.approx(13.5)
  cmd = alloc(-0.2)  # u < 0: I_h = tau2 |u| / u_nom I_max = 0.375 * 180 mA, I_q = xi_h I_h
  assert cmd.current_h_ma == pytest.approx(67.5) and cmd.current_q_ma == pytest.approx(6.75)
  cmd = alloc(-0.6)  # tau2 |u| / u_nom = 1.125 > 1: I_max
  assert cmd.current_h_ma == 180.0 and cmd.current_q_ma == pytest.approx(18.0)
  assert alloc(0.0).current_q_ma == alloc(0.0).current_h_ma == 0.0
  # The direct form with V_M = 1 and u_nom = 2: the bang-bang amplitude is I_max / 2.
  half = CoContraction(CoContractionParams(xi_q=0.0, xi_h=0.0, u_nom=2.0), STIM)
  ctrl = _direct(allocation=half)
  cmd = ctrl(0.0, 0.0, 0.0, 0.0, 0.5)
  assert cmd.current_h_ma == 90.0 and cmd.current_q_ma == 0.0


def test_feedforward_inverts_the_scaled_allocation():
  from controllers.feedforward import InverseModelFeedforward
  from fesmj import load_plant
  from fesmj.scenarios.references import StepReference
  ref = StepReference()
  plant = load_plant("paper").params
  plain = InverseModelFeedforward(ref, plant, STIM, u_nom=0.9)
  scaled = InverseModelFeedforward(ref, plant, STIM, u_nom=0.9, tau1=0.6, tau2=1.6)
  alloc = CoContraction(CoContractionParams(xi_q=0.0, xi_h=0.0, u_nom=0.9, tau1=0.6, tau2=1.6),
                        STIM)
  plain_alloc = CoContraction(CoContractionParams(xi_q=0.0, xi_h=0.0, u_nom=0.9), STIM)
  assert scaled(2.0) * scaled(7.0) < 0.0  # the 130 and 50 deg holds need opposite muscles
  for t in (2.0, 7.0):
    a, b = alloc(scaled(t)), plain_alloc(plain(t))
    assert max(a.current_q_ma, a.current_h_ma) > 1.0
    assert a.current_q_ma == pytest.approx(b.current_q_ma, rel=1e-12)
    assert a.current_h_ma == pytest.approx(b.current_h_ma, rel=1e-12)


def test_direct_law_converges_in_finite_time_on_a_relative_degree_two_plant():
  # y1'' = gamma u + d(t): the plant the direct reading is made for (paper eq. 7). Gamma_m =
  # 1000, |d| <= Phi = 10 and sup|g' g| <= 212 on |y1| <= 0.5 satisfy eq. 10 with the paper
  # gains (V_M = 1 > 222 / 1000); on the curve y2 = g(y1), |y1|^(1-rho) falls linearly, so y1
  # reaches zero in finite time and stays (2-sliding accuracy of order T^2).
  ctrl = _direct()
  period, h = ctrl.period_s, ctrl.period_s / 10
  y1, y2, hits = 0.5, 0.0, []
  for k in range(10000):
    u = _feed_s(ctrl, y1).u
    for j in range(10):
      a = 1000.0 * u + 10.0 * math.sin(5.0 * (k * period + j * h))
      y1, y2 = y1 + h * y2 + 0.5 * h * h * a, y2 + h * a
    hits.append(abs(y1) < 1e-3)
  hits = np.array(hits)
  first = np.argmax(hits) * period
  assert hits.any() and first < 0.4, first
  assert hits[np.argmax(hits):].all()


def test_bad_form_tau_and_u_nom_are_one_line_input_errors():
  stim = StimulationParams()
  cases = [({"form": "derivative"}, r"ctrl.form='derivative' is not allowed: one of integral, "
                                    r"direct"),
           ({"tau1": "0"}, r"ctrl.tau1=0.0 is not allowed: .*> 0"),
           ({"tau2": "-1.5"}, r"ctrl.tau2=-1.5 is not allowed: .*> 0"),
           ({"tau1": "fast"}, r"ctrl.tau1='fast' is not allowed: a number"),
           ({"u_nom": "0"}, r"ctrl.u_nom=0.0 is not allowed: .*> 0")]
  for overrides, pattern in cases:
    with pytest.raises(InputError, match=pattern) as err:
      controllers.make_controller("hosm", overrides, stim=stim)
    assert "\n" not in str(err.value)


def test_cli_refuses_a_bad_form_with_exit_2(capsys, tmp_path):
  from fesmj.cli import main
  assert main(["run", "steps", "--set", "ctrl.form=both", "--no-plots",
               "--out", str(tmp_path / "out")]) == 2
  err = capsys.readouterr().err.strip()
  assert "ctrl.form='both'" in err and "integral, direct" in err and "\n" not in err


_DISTINCT_ALLOC = {"ctrl.u_nom": "0.95", "ctrl.tau1": "0.9", "ctrl.tau2": "0.7",
                   "ctrl.xi_q": "0.12", "ctrl.xi_h": "0.17"}


@pytest.mark.parametrize("backend", ["mujoco", "analytic"])
@pytest.mark.parametrize("overrides", [
    {"ctrl.form": "direct"},
    {"ctrl.form": "direct", "ctrl.max_rate_per_s": "0.85", **_DISTINCT_ALLOC},
    {"ctrl.form": "integral", "ctrl.max_rate_per_s": "3", **_DISTINCT_ALLOC}])
def test_compiled_loop_is_bit_identical_to_the_python_loop_for_both_forms(backend, overrides):
  # Distinct allocation values: a swapped slot of the packed law or allocation changes a bit.
  plain, fast = [run_tracking("steps", backend=backend, duration_s=2.5, overrides=overrides,
                              fast=f) for f in (False, True)]
  for name in ("time_s", "angle_rad", "velocity_rad_s", "force_n", "current_ma", "alpha"):
    assert np.array_equal(getattr(plain.sim, name), getattr(fast.sim, name)), name
  assert np.array_equal(plain.sliding, fast.sliding)
  assert np.array_equal(plain.control, fast.control)
  assert plain.sim.angle_deg.max() > 110.0  # it tracked the 130 deg step


def test_compiled_loop_applies_to_the_direct_form():
  from fesmj.loop import fast as fastloop
  ctrl = controllers.make_controller("hosm", {"form": "direct"}, stim=StimulationParams())
  assert fastloop.supports(ctrl, "mujoco", None)


def test_direct_form_switches_bang_bang_at_the_sampling_rate():
  # Fast check of the direct form's behaviour on the knee: the first step of the paper's steps
  # (90 -> 130 deg at 1 s), 2 s on the twin: the current is 0 or I_max, never between.
  run = run_tracking("steps", backend="analytic", duration_s=2.0,
                     overrides={"ctrl.form": "direct", "ctrl.xi_q": "0", "ctrl.xi_h": "0"})
  current = run.sim.current_ma
  i_max = StimulationParams().max_current_ma
  assert set(np.unique(current)) <= {0.0, i_max}
  assert run.metrics["settle_time_s"][0] < BAR_SETTLE_S


@pytest.mark.slow
def test_slow_direct_form_tracks_the_gait_within_one_degree():
  # Issue 13, "Must show": the paper's gains, ideal loop, natural cadence.
  direct = run_tracking("gait", overrides={"ctrl.form": "direct"})
  integral = run_tracking("gait")
  assert direct.metrics["rms_error_deg"] <= 1.0
  assert integral.metrics["rms_error_deg"] > 10.0  # the printed reading misses it
  # Both readings' charge is reported; the bang-bang one costs several times more.
  charge = {k: sum(r.metrics["charge_mc"].values()) for k, r in
            (("direct", direct), ("integral", integral))}
  assert charge["direct"] > 3.0 * charge["integral"] > 0.0


@pytest.mark.slow
def test_slow_direct_form_meets_the_step_bar():
  m = run_tracking("steps", overrides={"ctrl.form": "direct"}).metrics
  assert m["settle_time_s"] and all(t is not None and t <= BAR_SETTLE_S
                                    for t in m["settle_time_s"])
  assert all(h <= BAR_HOLD_RMS_DEG for h in m["hold_rms_error_deg"])
