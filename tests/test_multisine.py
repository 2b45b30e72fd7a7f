"""The slow multisine scenario (fesmj.scenarios.multisine): its closed form, its derivative, its
bound and its start at rest, about each knee's rest."""

import math

import numpy as np
import pytest

from fesmj.errors import InputError
from fesmj.scenarios.closed_loop import get_scenario
from fesmj.scenarios.multisine import MultisineReference

#: Distinct values in every slot.
REF = MultisineReference(rest_deg=71.5, amplitude_deg=23.0, frequencies_hz=(0.07, 0.19),
                         phases_rad=(0.3, 1.1), rest_s=0.4, blend_s=1.7, duration_s=11.0)


def by_hand(t):
  """The module docstring's formula written out here (deg)."""
  x = min(max((t - 0.4) / 1.7, 0.0), 1.0)
  w = x ** 3 * (10 - 15 * x + 6 * x * x)
  mean = (math.sin(2 * math.pi * 0.07 * (t - 0.4) + 0.3)
          + math.sin(2 * math.pi * 0.19 * (t - 0.4) + 1.1)) / 2
  return 71.5 + w * 23.0 * mean


def test_the_multisine_is_its_closed_form_and_its_velocity_its_derivative():
  for t in (0.0, 0.3, 0.9, 1.6, 2.05, 3.7, 8.2, 10.9):
    angle, velocity = REF(t)
    assert abs(math.degrees(angle) - by_hand(t)) < 1e-12
    h = 1e-6
    numeric = (REF(t + h)[0] - REF(t - h)[0]) / (2 * h)
    assert abs(velocity - numeric) < 1e-7
  assert REF(0.0) == (math.radians(71.5), 0.0)  # at rest, still, as every run starts


def test_the_multisine_stays_within_its_amplitude_of_the_rest_and_uses_it():
  t = np.arange(0.0, REF.duration_s, 1e-3)
  angles = np.array([REF.angle_deg(float(x)) for x in t])
  assert np.max(np.abs(angles - 71.5)) <= 23.0
  assert np.max(np.abs(angles - 71.5)) > 0.6 * 23.0


def test_the_scenario_is_about_the_knees_rest_and_takes_its_amplitude():
  scen = get_scenario("multisine", {"amplitude_deg": "17.5"}, rest_deg=73.25)
  assert scen.reference.rest_deg == 73.25 and scen.reference.amplitude_deg == 17.5
  assert scen.evaluation_start_s == scen.reference.rest_s + scen.reference.blend_s
  assert get_scenario("multisine").reference == MultisineReference()
  with pytest.raises(InputError, match="scenario.amplitude_deg"):
    get_scenario("multisine", {"amplitude_deg": "-3"})
  with pytest.raises(InputError, match="scenario.time_scale"):
    get_scenario("multisine", {"time_scale": "2"})


def test_a_multisine_run_on_the_clinical_physio_knee_starts_at_its_rest():
  from fesmj.tracking import run_tracking
  run = run_tracking("multisine", controller="implicit_smc", profile="clinical",
                     backend="analytic", duration_s=3.0, progress=False)
  rest = run.scenario.reference.rest_deg
  assert 70.0 < rest < 75.0
  assert run.sim.angle_deg[0] == pytest.approx(rest, abs=1e-12)
  assert np.isfinite(run.metrics["rms_error_deg"]) and run.metrics["clipped_commands"] == 0
