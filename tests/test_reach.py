"""Where the knee rests and what its stimulator can hold it at (fesmj.reach), and the steps about
the rest (issue 26, item 4): closed forms, the MuJoCo knee holding where the statics say, the
paper's steps unchanged, and a reference outside the range refused in one line."""

import dataclasses
import math

import numpy as np
import pytest
from conftest import DISTINCT_PLANT, DISTINCT_STIM
from scipy.optimize import brentq

import fesmj
from fesmj.cli import main
from fesmj.config import RunConfig
from fesmj.plant.params import FatigueParams
from fesmj.reach import held_force_n, reach, rest_angle_deg
from fesmj.scenarios.closed_loop import get_scenario
from fesmj.scenarios.extremes import angle_extremes_deg
from fesmj.scenarios.references import GaitReference, StepReference, TabulatedReference
from fesmj.stimulator import recruitment
from fesmj.tracking import prepare_run

OFF = fesmj.StimulationCommand(current_q_ma=0.0, current_h_ma=0.0, pulse_width_us=300.0)
#: The distinct plant with the passive moment (hip 83 deg, ankle 4.5 deg) and no fatigue.
PASSIVE = {**DISTINCT_PLANT, "joint.passive_moment": "riener1999",
           "quadriceps.fatigue.model": "none", "hamstrings.fatigue.model": "none"}
#: Muscles weak enough that both ends of the reachable range lie inside the joint's range.
WEAK = {**PASSIVE, "quadriceps.max_force_n": "520", "hamstrings.max_force_n": "180"}
PULSES = {**DISTINCT_STIM, "stim.mode": "pulse_train", "stim.max_current_ma": "120"}


def riener_edrich(knee_deg, hip_deg, ankle_deg):
  """Riener & Edrich 1999's knee moment written out here, independently of fesmj (N m, deg)."""
  return (math.exp(1.800 - 0.0460 * ankle_deg - 0.0352 * knee_deg + 0.0217 * hip_deg)
          - math.exp(-3.971 - 0.0004 * ankle_deg + 0.0495 * knee_deg - 0.0128 * hip_deg)
          - 4.820 + math.exp(2.220 - 0.150 * knee_deg))


def _config(overrides, **kw):
  return RunConfig.parse(overrides, **kw)


def test_the_papers_knee_rests_at_exactly_90_deg_and_its_steps_are_the_papers():
  config = _config(DISTINCT_PLANT)
  assert rest_angle_deg(config.plant) == 90.0
  prepared = prepare_run(_config({}, scenario="steps"))
  assert prepared.scenario.reference == StepReference()  # 130 deg 1-4 s, 50 deg 6-9 s, 90 else
  assert prepared.initial == fesmj.KneeState()            # the rest keyframe's 90 deg
  assert get_scenario("gait").reference == GaitReference()


def test_the_rest_is_the_closed_form_equilibrium_and_the_relaxed_knee_stays_there():
  plant = fesmj.load_plant("paper", PASSIVE)
  b, g, j = plant.params.body, plant.params.gravity_m_s2, plant.params.joint
  eq = brentq(lambda t: b.mass_kg * g * b.com_m * math.cos(t)
              + riener_edrich(math.degrees(t), j.hip_angle_deg, j.ankle_angle_deg),
              0.0, math.radians(150.0), xtol=1e-15)
  rest = rest_angle_deg(plant.params)
  assert 50.0 < rest < 85.0 and abs(rest - math.degrees(eq)) < 1e-9
  for backend in ("mujoco", "analytic"):
    run = fesmj.simulate(plant, fesmj.StimulationParams(), fesmj.open_loop(lambda t: OFF),
                         duration_s=1.0, backend=backend, record_every=100,
                         initial=fesmj.KneeState(angle_rad=math.radians(rest)))
    assert np.max(np.abs(run.angle_deg - rest)) < 1e-6
    assert run.mujoco_warnings == {}


def test_the_held_force_in_envelope_mode_is_alpha_f0_as_the_simulated_train_settles():
  from fesmj.validation.isometric import isometric_force, train_inputs
  config = _config({**DISTINCT_PLANT, **DISTINCT_STIM, "stim.max_current_ma": "120"})
  stim, tiring = config.stimulation, config.plant.quadriceps
  muscle = dataclasses.replace(tiring, fatigue=FatigueParams())  # what it holds unfatigued
  assert held_force_n(tiring, stim, 1e-4) == held_force_n(muscle, stim, 1e-4)
  alpha = recruitment(120.0, stim.pulse_width_us, stim)
  assert 0.5 < alpha < 0.9  # partly recruited: alpha and F0 both count
  fast = held_force_n(muscle, stim, 1e-4)
  assert fast == alpha * 930.0
  u, a = train_inputs(stim, muscle, current_ma=120.0, trains=[(0.0, 1.0)], duration_s=1.0,
                      timestep_s=1e-4)
  force, _ = isometric_force(muscle, u, a, 1e-4)  # the plain path: the muscle's own law
  assert abs(force[-1] - fast) < 1e-6 * fast


@pytest.mark.parametrize("end", ["extension", "flexion"])
def test_the_knee_holds_at_the_end_of_its_reachable_range_where_the_statics_say(end):
  # Measured (MuJoCo 4.1.0): the pulse train's mean angle over the last second sits 0.009 deg
  # from the computed end, with a ripple of 0.02 deg.
  config = _config({**WEAK, **PULSES})
  plant, stim = config.load_plant(), config.stimulation
  r = reach(plant.params, stim, plant.timestep_s)
  assert r.extension_by == r.flexion_by == "muscle"
  assert 5.0 < r.extension_deg < r.rest_deg < r.flexion_deg < 145.0
  full = stim.max_current_ma
  cmd = fesmj.StimulationCommand(current_q_ma=full if end == "extension" else 0.0,
                                 current_h_ma=full if end == "flexion" else 0.0,
                                 pulse_width_us=stim.pulse_width_us)
  run = fesmj.simulate(plant, stim, fesmj.open_loop(lambda t: cmd), duration_s=6.0,
                       initial=fesmj.KneeState(angle_rad=math.radians(r.rest_deg)))
  held = float(np.mean(run.angle_deg[run.time_s >= 5.0]))
  target = r.extension_deg if end == "extension" else r.flexion_deg
  assert abs(held - target) < 0.5
  assert run.mujoco_warnings == {}


def test_the_range_ends_at_the_joint_where_a_muscle_holds_beyond_it():
  r = reach(_config({}).plant, _config({}).stimulation)
  assert (r.extension_deg, r.flexion_deg) == (0.0, 150.0)
  assert r.extension_by == r.flexion_by == "joint"
  assert (r.quadriceps_n, r.hamstrings_n) == (1000.0, 600.0)


def test_the_clinical_steps_on_physio_are_40_deg_about_its_rest_from_rest():
  prepared = prepare_run(_config({}, profile="clinical", scenario="steps",
                                 controller="implicit_smc"))
  rest = rest_angle_deg(prepared.plant.params)
  assert 70.0 < rest < 75.0  # the physio knee's passive moment lifts it from 90 deg
  ref = prepared.scenario.reference
  assert ref.base_deg == rest and ref.holds == ((1.0, 4.0, rest + 40.0), (6.0, 9.0, rest - 40.0))
  assert prepared.initial.angle_rad == math.radians(rest)
  assert prepared.reach.contains(rest + 40.0) and prepared.reach.contains(rest - 40.0)
  assert prepared.plant.params.hamstrings.max_force_n == 400.0  # its sourced value, kept


def test_a_reference_the_knee_cannot_hold_is_one_line_and_exit_2(tmp_path, capsys):
  csv = tmp_path / "far.csv"
  csv.write_text("time_s,angle_deg\n0,72\n1,100\n2,135\n3,72\n")
  assert main(["run", "--reference", str(csv), "--profile", "clinical"]) == 2
  err = capsys.readouterr().err.strip()
  assert len(err.splitlines()) == 1
  assert "angle_deg=135.06" in err and "129.1 deg" in err and "scenario.unreachable=run" in err
  # Asked to run anyway, it is prepared (the spline's 135.06 deg peak checked, then kept).
  prepared = prepare_run(_config({"scenario.unreachable": "run"}, profile="clinical",
                                 reference_csv=str(csv), controller="implicit_smc"))
  assert prepared.reach is None
  assert main(["run", "--duration-s", "0.1", "--set", "scenario.unreachable=maybe"]) == 2
  assert "scenario.unreachable='maybe'" in capsys.readouterr().err


def test_reference_extremes_are_exact_for_steps_and_splines_and_dense_for_the_gait():
  steps = StepReference(holds=((1.0, 4.0, 117.5), (6.0, 9.0, 31.25)), base_deg=74.5)
  assert angle_extremes_deg(steps, 12.0) == ((7.5, 31.25), (2.5, 117.5))
  assert angle_extremes_deg(steps, 0.5) == ((0.0, 74.5), (0.0, 74.5))
  spline = TabulatedReference([0.0, 1.0, 1.1, 3.0], [40.0, 60.0, 61.0, 20.0])
  (t_lo, lo), (t_hi, hi) = angle_extremes_deg(spline, 3.0)
  dense = np.linspace(0.0, 3.0, 300001)
  angles = np.degrees([spline(float(t))[0] for t in dense])
  assert abs(hi - angles.max()) < 1e-6 and abs(lo - angles.min()) < 1e-6 and hi > 61.0
  gait = GaitReference(rest_deg=71.0, strides=2)
  (_, lo), (_, hi) = angle_extremes_deg(gait, gait.duration_s)
  dense = np.arange(0.0, gait.duration_s, 1e-4)
  angles = np.degrees([gait(float(t))[0] for t in dense])
  assert abs(lo - angles.min()) < 1e-2 and abs(hi - angles.max()) < 1e-2


def test_the_reach_is_held_at_the_current_the_device_delivers():
  # 41 mA on the RehaStim 2's 2 mA grid is delivered as 40 mA (below the setting, on the grid):
  # the reach reports and holds what is delivered; the ideal stimulator delivers 41 mA itself.
  from fesmj.reach import largest_current_ma

  def of(current, profile):
    config = RunConfig.parse({"stim.max_current_ma": current}, preset="physio", profile=profile,
                             controller="pid")
    return config, reach(config.plant, config.stimulation)
  config, on_grid = of("41", "clinical")
  _, at_40 = of("40", "clinical")
  assert largest_current_ma(config.stimulation) == 40.0
  assert on_grid.current_ma == 40.0 and on_grid.recruited == at_40.recruited < 1.0
  assert on_grid.quadriceps_n == at_40.quadriceps_n
  ideal, off_grid = of("41", None)
  assert largest_current_ma(ideal.stimulation) == 41.0 and off_grid.current_ma == 41.0


def test_list_shows_the_preset_asked_for_under_a_profile(capsys):
  # An explicit --preset wins over the profile's own (physio under clinical).
  assert main(["list", "--reach", "--preset", "paper", "--profile", "clinical"]) == 0
  assert "--preset paper, --profile clinical" in capsys.readouterr().out
  assert main(["list", "--reach", "--profile", "clinical"]) == 0
  assert "--preset physio, --profile clinical" in capsys.readouterr().out
