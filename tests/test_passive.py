"""The passive elastic knee moment (Riener & Edrich 1999) in MuJoCo and in the twin, the
pendulum scenario, and the leg-drop figures (issue 12, items 2, 4 and 5)."""

import math

import mujoco
import numpy as np
import pytest
from conftest import AGREEMENT_ANGLE_TOL_DEG, DISTINCT_PLANT
from scipy.optimize import brentq

import fesmj
from fesmj import layouts
from fesmj.compare import compare
from fesmj.errors import InputError
from fesmj.plant import compiled
from fesmj.plant.callbacks import CallbackBindingError, installed_callbacks, passive_callbacks
from fesmj.plant.passive import (passive_knee_moment, passive_knee_potential,
                                 passive_knee_stiffness)
from fesmj.twin import analytic
from fesmj.validation import pendulum_figures, published_leg_drop

PASSIVE = {"joint.passive_moment": "riener1999"}
#: Distinct parameters everywhere, the passive moment on at hip 83 deg, ankle 4.5 deg.
DISTINCT_PASSIVE = {**DISTINCT_PLANT, **PASSIVE}
HIP = float(DISTINCT_PLANT["joint.hip_angle_deg"])
ANKLE = float(DISTINCT_PLANT["joint.ankle_angle_deg"])
FIELDS = ("time_s", "angle_rad", "velocity_rad_s", "force_n", "stiffness_n_per_m", "alpha")
OFF = fesmj.StimulationCommand(current_q_ma=0.0, current_h_ma=0.0, pulse_width_us=300.0)
needs_numba = pytest.mark.skipif(not compiled.available(), reason="numba is not installed")


def riener_edrich(knee_deg, hip_deg, ankle_deg):
  """The paper's knee moment written out here, independently of fesmj (N m, degrees)."""
  return (math.exp(1.800 - 0.0460 * ankle_deg - 0.0352 * knee_deg + 0.0217 * hip_deg)
          - math.exp(-3.971 - 0.0004 * ankle_deg + 0.0495 * knee_deg - 0.0128 * hip_deg)
          - 4.820 + math.exp(2.220 - 0.150 * knee_deg))


def _identical(a, b):
  return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in FIELDS)


@pytest.fixture(scope="module")
def passive_plant():
  return fesmj.load_plant("paper", DISTINCT_PASSIVE)


def test_the_mjcf_carries_the_passive_moment_by_name(passive_plant):
  j = passive_plant.params.joint
  assert j.passive_moment is fesmj.plant.params.PassiveMoment.RIENER1999
  assert (j.hip_angle_deg, j.ankle_angle_deg) == (HIP, ANKLE)
  assert list(passive_plant.model.numeric("knee_passive_moment").data) == [1.0, HIP, ANKLE]
  packed = layouts.pack_plant(passive_plant.params)
  assert (packed[layouts.PASSIVE_MOMENT], packed[layouts.HIP_ANGLE],
          packed[layouts.ANKLE_ANGLE]) == (1.0, HIP, ANKLE)
  assert layouts.pack_plant(fesmj.load_plant("paper").params)[layouts.PASSIVE_MOMENT] == 0.0


@pytest.mark.parametrize("hip, ankle", [(HIP, ANKLE), (90.0, 0.0), (40.0, -15.0)])
def test_the_moment_is_a_restoring_spring_in_fesmj_sign(hip, ankle):
  # Flexing positive, knee flexion in rad: it pushes out of hyperextension and stiffens both
  # ways (dM/dtheta < 0 over the whole range), the derivative and potential match it.
  thetas = np.radians(np.linspace(0.0, 150.0, 31))
  moments = [passive_knee_moment(t, hip, ankle) for t in thetas]
  assert all(np.diff(moments) < 0) and moments[0] > 0 > moments[-1]
  assert passive_knee_moment(0.0, hip, ankle) == riener_edrich(0.0, hip, ankle)
  h = 1e-6
  for t in thetas[1:-1]:
    numeric_stiffness = -(passive_knee_moment(t + h, hip, ankle)
                          - passive_knee_moment(t - h, hip, ankle)) / (2 * h)
    assert passive_knee_stiffness(t, hip, ankle) == pytest.approx(numeric_stiffness, rel=1e-6)
    minus_dv = -(passive_knee_potential(t + h, hip, ankle)
                 - passive_knee_potential(t - h, hip, ankle)) / (2 * h)
    assert minus_dv == pytest.approx(passive_knee_moment(t, hip, ankle), rel=1e-6, abs=1e-7)
  assert passive_knee_potential(0.0, hip, ankle) == 0.0


def test_the_twin_adds_exactly_the_closed_form(passive_plant):
  off = passive_plant.params.with_overrides({"joint.passive_moment": "none"})
  inertia = passive_plant.params.body.inertia_kgm2
  for deg in (3.0, 47.0, 90.0, 133.0):
    from fesmj.layouts import N_STATE, OMEGA, THETA
    x = [0.0] * N_STATE
    x[THETA] = math.radians(deg)
    u = [0.0, 0.0, 0.0, 0.0]
    rates_on, rates_off = analytic.rhs(0, x, u, passive_plant.params), analytic.rhs(0, x, u, off)
    moment = (rates_on[OMEGA] - rates_off[OMEGA]) * inertia
    assert moment == pytest.approx(riener_edrich(deg, HIP, ANKLE), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("block", ["python", "compiled"])
def test_mujoco_adds_exactly_the_closed_form(passive_plant, block):
  if block == "compiled" and not compiled.available():
    pytest.skip("numba is not installed")
  m, dof = passive_plant.model, passive_plant.dof_adr
  d = mujoco.MjData(m)
  make = passive_callbacks if block == "python" else compiled.compiled_passive_callbacks
  from fesmj.plant.callbacks import muscle_callbacks
  with muscle_callbacks(passive_plant), make(passive_plant):
    for deg in (3.0, 47.0, 90.0, 133.0):
      d.qpos[passive_plant.qpos_adr], d.qvel[dof] = math.radians(deg), 0.0
      mujoco.mj_forward(m, d)
      # The damping adds 0 at rest, so qfrc_passive is the moment itself, bit for bit the
      # fesmj function (the same in both callbacks) and the paper's formula to round-off.
      assert d.qfrc_passive[dof] == passive_knee_moment(math.radians(deg), HIP, ANKLE)
      assert d.qfrc_passive[dof] == pytest.approx(riener_edrich(deg, HIP, ANKLE), rel=1e-12)


def test_energy_is_conserved_without_damping():
  # Passive moment on, damping 0, no stimulation: kinetic + gravity + the passive moment's
  # potential is constant to RK4 accuracy. Measured drift 3.3e-13 J over 2 s, kinetic energy
  # up to 3.7 J (h = 1e-4 s, MuJoCo 4.0.1, x86_64): bound 100x above; the swing proves it moved.
  plant = fesmj.load_plant("paper", {**DISTINCT_PASSIVE, "joint.damping_nms": "0"})
  run = fesmj.simulate(plant, fesmj.StimulationParams(), fesmj.open_loop(lambda t: OFF),
                       duration_s=2.0, backend="analytic",
                       initial=fesmj.KneeState(angle_rad=math.radians(20.0)), record_every=10)
  energy = np.array([analytic.mechanical_energy(th, om, plant.params)
                     for th, om in zip(run.angle_rad, run.velocity_rad_s)])
  assert np.ptp(run.angle_deg) > 40.0
  assert np.abs(energy - energy[0]).max() < 3e-11
  # Without the passive potential the same energy is not conserved (the test can fail).
  partial = [analytic.mechanical_energy(th, om, plant.params.with_overrides(
      {"joint.passive_moment": "none"})) for th, om in zip(run.angle_rad, run.velocity_rad_s)]
  assert np.ptp(partial) > 0.1


@pytest.mark.parametrize("backend", ["mujoco", "analytic"])
def test_static_equilibrium_matches_its_closed_form(backend):
  # m g c cos(theta) + M_p(theta) = 0 solved by brentq; a damped knee released 5 deg away
  # settles there (overdamped at F_v = 2 N m s/rad: 5 deg * exp(-6.4/s * 3 s) ~ 2e-8 deg).
  plant = fesmj.load_plant("paper", {**DISTINCT_PASSIVE, "joint.damping_nms": "2"})
  b, g = plant.params.body, plant.params.gravity_m_s2
  eq = brentq(lambda t: b.mass_kg * g * b.com_m * math.cos(t) + passive_knee_moment(t, HIP, ANKLE),
              0.0, math.radians(150.0), xtol=1e-15)
  assert 50.0 < math.degrees(eq) < 85.0  # not the paper's rest (90 deg): the moment acts
  run = fesmj.simulate(plant, fesmj.StimulationParams(), fesmj.open_loop(lambda t: OFF),
                       duration_s=3.0, backend=backend, record_every=100,
                       initial=fesmj.KneeState(angle_rad=eq + math.radians(5.0)))
  assert abs(run.angle_deg[-1] - math.degrees(eq)) < 1e-6


def test_mujoco_agrees_with_the_twin_on_the_pendulum():
  c = compare("pendulum", overrides=DISTINCT_PASSIVE, duration_s=2.5, adaptive=False)
  assert c.mujoco.angle_deg[0] == 0.0 and c.mujoco.angle_deg.max() > 60.0
  assert c.max_angle_diff_deg <= AGREEMENT_ANGLE_TOL_DEG
  assert c.mujoco.mujoco_warnings == {}


@pytest.mark.slow
@pytest.mark.parametrize("preset, least", [("paper", 2), ("winter", 5)])
def test_the_released_leg_swings_towards_rest_with_decaying_oscillations_slow(preset, least):
  # Measured (MuJoCo 4.0.1): paper 2 oscillations, first period 0.44 s (its small inertia and
  # F_v = 0.5 damp it hard, zeta 0.36); winter 7, first period 0.88 s.
  c = compare("pendulum", preset=preset, overrides=PASSIVE)
  assert c.max_angle_diff_deg <= AGREEMENT_ANGLE_TOL_DEG
  f = pendulum_figures(c.mujoco.time_s, c.mujoco.angle_deg)
  heights = np.array(f.flexion_peaks_deg) - f.resting_angle_deg
  assert f.oscillations >= least and all(np.diff(heights[:f.oscillations]) < 0)
  assert 0.3 < f.first_period_s < 1.5 and 0 < f.damping_ratio < 0.5
  assert 0.0 < f.resting_angle_deg < 90.0


@needs_numba
@pytest.mark.parametrize("integrator", ["RK4", "Euler"])
def test_compiled_callbacks_are_bit_identical_with_the_passive_moment(integrator):
  plant = fesmj.load_plant("paper", DISTINCT_PASSIVE, integrator=integrator)
  stim = fesmj.StimulationParams()
  from fesmj.scenarios.open_loop import SCENARIOS
  scen = SCENARIOS["alternating"].resolved(stim)
  runs = [fesmj.simulate(plant, stim, fesmj.open_loop(scen.command), duration_s=1.5,
                         control_period_steps=10, acceleration=path,
                         initial=fesmj.KneeState(angle_rad=0.2))
          for path in ("plain", "compiled")]
  assert _identical(*runs)
  off = fesmj.simulate(fesmj.load_plant("paper", DISTINCT_PLANT, integrator=integrator), stim,
                       fesmj.open_loop(scen.command), duration_s=1.5, control_period_steps=10,
                       initial=fesmj.KneeState(angle_rad=0.2))
  assert np.abs(off.angle_deg - runs[0].angle_deg).max() > 5.0  # the moment acted


@needs_numba
@pytest.mark.parametrize("backend", ["mujoco", "analytic"])
def test_compiled_loop_is_bit_identical_with_the_passive_moment(backend):
  from fesmj.tracking import run_tracking
  plain, fast = [run_tracking("steps", backend=backend, duration_s=1.5,
                              overrides=DISTINCT_PASSIVE, fast=f) for f in (False, True)]
  assert _identical(plain.sim, fast.sim) and np.array_equal(plain.control, fast.control)
  rest = plain.scenario.reference.base_deg  # the passive moment lifts the rest from 90 deg
  assert rest < 80.0 and plain.sim.angle_deg.max() > rest + 30.0  # it follows the step up


def test_the_callback_is_installed_only_with_a_passive_moment_and_only_during_the_run(stim):
  seen = []

  def source(t, angle, velocity):
    seen.append(installed_callbacks()["mjcb_passive"])
    return OFF
  for overrides, on in (({}, False), (PASSIVE, True)):
    seen.clear()
    fesmj.simulate(fesmj.load_plant("paper", overrides), stim, source, duration_s=0.01,
                   control_period_steps=10)
    assert all((fn is not None) is on for fn in seen) and seen
    assert installed_callbacks()["mjcb_passive"] is None


def test_callbacks_are_restored_when_a_run_fails(passive_plant, stim):
  def failing(t, angle, velocity):
    raise ZeroDivisionError("command source failed")
  for acceleration in ("plain", "auto"):
    with pytest.raises(ZeroDivisionError):
      fesmj.simulate(passive_plant, stim, failing, duration_s=0.01, acceleration=acceleration)
    assert all(fn is None for fn in installed_callbacks().values())


def test_python_passive_callback_delegates_to_the_one_installed_before(passive_plant):
  other = fesmj.load_plant("paper", PASSIVE)
  d = mujoco.MjData(other.model)
  with passive_callbacks(other), passive_callbacks(passive_plant):
    mujoco.mj_forward(other.model, d)  # served by the outer block, bound to `other`
    assert d.qfrc_passive[other.dof_adr] == passive_knee_moment(math.pi / 2, 90.0, 0.0)
  with passive_callbacks(passive_plant):
    with pytest.raises(CallbackBindingError):
      mujoco.mj_forward(other.model, d)
  assert installed_callbacks()["mjcb_passive"] is None


@needs_numba
def test_compiled_passive_block_refuses_nesting_and_restores_on_errors(passive_plant, stim):
  with passive_callbacks(passive_plant):
    with pytest.raises(RuntimeError, match="another mjcb_passive"):
      with compiled.compiled_passive_callbacks(passive_plant):
        pass
    # auto then takes the Python passive callback, with the same results as plain.
    scen = fesmj.open_loop(lambda t: OFF)
    runs = [fesmj.simulate(passive_plant, stim, scen, duration_s=0.2, acceleration=a,
                           initial=fesmj.KneeState(angle_rad=0.3)) for a in ("auto", "plain")]
    assert _identical(*runs)
  with pytest.raises(ZeroDivisionError):
    with compiled.compiled_passive_callbacks(passive_plant):
      raise ZeroDivisionError("inside the block")
  assert installed_callbacks()["mjcb_passive"] is None


@pytest.mark.parametrize("key, value, field", [
    ("joint.passive_moment", "kelvin", "joint.passive_moment"),
    ("joint.hip_angle_deg", "200", "joint.hip_angle_deg"),
    ("joint.ankle_angle_deg", "nan", "joint.ankle_angle_deg"),
    ("scenario.initial_angle_deg", "-5", "scenario.initial_angle_deg"),
])
def test_bad_passive_and_pendulum_input_names_the_field(key, value, field):
  with pytest.raises(InputError) as err:
    compare("pendulum", overrides={key: value}, duration_s=0.01, adaptive=False)
  assert err.value.field == field


def test_pendulum_figures_of_a_damped_oscillation():
  # theta = 70 + 60 exp(-zeta w t) cos(w_d t): period 2 pi / w_d, decrement 2 pi zeta / sqrt(1-z^2).
  t = np.arange(0.0, 25.0, 1e-3)  # long enough for the last second to be at rest
  zeta, period = 0.07, 1.1
  wd = 2 * math.pi / period
  wn = wd / math.sqrt(1 - zeta ** 2)
  a = 70.0 + 60.0 * np.exp(-zeta * wn * t) * np.cos(wd * t)
  f = pendulum_figures(t, a)
  assert f.first_period_s == pytest.approx(period, abs=1e-6)
  assert f.damping_ratio == pytest.approx(zeta, rel=1e-4)
  assert f.resting_angle_deg == pytest.approx(70.0, abs=0.05)
  # The interior flexion peaks k = 1, 2, ... rise 60 exp(-zeta wn T k) above rest: more than
  # 1 deg for k < ln(60)/(zeta wn T) = 9.3.
  assert f.oscillations == math.floor(math.log(60.0) / (zeta * wn * period)) == 9
  stiffness, damping = f.equivalent_linear(0.334)
  assert stiffness == pytest.approx(0.334 * wn ** 2, rel=1e-4)
  assert damping == pytest.approx(2 * zeta * wn * 0.334, rel=1e-3)
  with pytest.raises(InputError):
    pendulum_figures(t, a[:-1])


def test_the_published_leg_drop_figures_are_cited():
  rows = published_leg_drop()
  assert float(rows["relaxed_stiffness"]["value"]) == 15.3
  assert float(rows["relaxed_damping"]["spread"]) == 0.21
  assert float(rows["first_period"]["value"]) == 1.10
  assert int(rows["number_of_oscillations"]["value"]) == 8
  assert all(r["source"] in ("[1]", "[2]") and r["unit"] and r["verified"] for r in rows.values())
