"""The paper's experiments in closed loop: steps, On-Off, gait and CSV references; metrics."""

import math

import numpy as np
import pytest

from fesmj.scenarios.references import GaitReference, StepReference, fit_gait, winter_knee_flexion
from fesmj.metrics import HOLD_WINDOW_S, tracking_metrics
from fesmj.tracking import run_tracking
from fesmj.stimulator import StimulationParams

I_MAX = StimulationParams().max_current_ma


@pytest.fixture(scope="session")
def steps_mujoco():
  return run_tracking("steps", controller="hosm", backend="mujoco")


@pytest.fixture(scope="session")
def steps_analytic():
  return run_tracking("steps", controller="hosm", backend="analytic")


def test_steps_hosm_meets_the_bar(steps_mujoco):
  m = steps_mujoco.metrics
  assert m["step_times_s"] == [1.0, 4.0, 6.0, 9.0]
  assert len(m["settle_time_s"]) == 4 and len(m["hold_rms_error_deg"]) == 5
  assert all(t is not None and t <= 1.5 for t in m["settle_time_s"]), m["settle_time_s"]
  assert max(m["hold_rms_error_deg"]) <= 1.0, m["hold_rms_error_deg"]
  current = steps_mujoco.sim.current_ma
  assert current.min() >= 0.0 and current.max() <= I_MAX
  assert m["mujoco_warnings"] == {}
  # It reached the targets: within 2 deg of 130 and 50 deg at the end of those holds.
  t, angle = steps_mujoco.sim.time_s, steps_mujoco.sim.angle_deg
  assert abs(angle[np.searchsorted(t, 3.9)] - 130.0) < 2.0
  assert abs(angle[np.searchsorted(t, 8.9)] - 50.0) < 2.0


def test_steps_analytic_twin_agrees_with_mujoco(steps_mujoco, steps_analytic):
  d = steps_mujoco.sim.angle_deg - steps_analytic.sim.angle_deg
  assert math.sqrt(np.mean(d ** 2)) <= 0.5
  # The only differences are rounding: the discontinuous law sees the same signs throughout.
  assert np.abs(d).max() < 1e-9


def test_steps_sliding_variable_reaches_zero_after_each_step(steps_mujoco):
  # Paper Fig. 6(b): finite-time convergence of s in about 1 s. After each step s jumps by
  # lambda * 40 deg = 7 rad/s, keeps its sign while it falls (the reaching phase along
  # g(s), MODEL.md section 6) until |s| < 0.1 rad/s within 1.5 s (measured 0.26-0.38 s), and
  # from 1.5 s after the step to the next one stays near zero, where the discrete law's limit
  # cycle keeps it (measured: at most 0.50 rad/s, RMS at most 0.35 rad/s). A single zero
  # crossing of a still large s, or a late overshoot, fails it.
  t, s = steps_mujoco.sim.time_s, steps_mujoco.sliding
  steps = steps_mujoco.metrics["step_times_s"]
  for step, end in zip(steps, steps[1:] + [t[-1]]):
    window = (t > step) & (t < end)
    tw, sw = t[window], s[window]
    assert abs(sw[0]) > 6.0  # the jump
    first = int(np.argmax(np.abs(sw) < 0.1))
    assert abs(sw[first]) < 0.1 and tw[first] - step <= 1.5
    assert np.all(np.sign(sw[:first]) == np.sign(sw[0]))
    held = sw[tw >= step + 1.5]
    assert np.abs(held).max() < 1.0 and math.sqrt(np.mean(held ** 2)) < 0.5


@pytest.mark.slow
def test_onoff_never_stimulates_both_muscles():
  run = run_tracking("onoff", controller="hosm", backend="mujoco", record_every=5)
  current = run.sim.current_ma
  assert np.all(np.minimum(current[:, 0], current[:, 1]) == 0.0)
  assert run.metrics["co_stimulation_s"] == 0.0
  assert current[:, 0].max() > 20.0 and current[:, 1].max() > 20.0  # both muscles were used
  assert all(t is not None and t <= 1.5 for t in run.metrics["settle_time_s"])


def _write_csv(path, t, angle):
  np.savetxt(path, np.c_[t, angle], delimiter=",", header="time_s,angle_deg", comments="")
  return path


@pytest.mark.parametrize("centre, amplitude", [(45.0, 30.0), (110.0, 25.0)])
def test_csv_reference_is_tracked(tmp_path, centre, amplitude):
  # Smooth references inside 10-140 deg, entered from rest over the first second.
  t = np.arange(0.0, 5.0 + 1e-9, 0.02)
  shape = amplitude * (0.7 * np.sin(2 * np.pi * 0.3 * t) + 0.3 * np.sin(2 * np.pi * 0.55 * t + 1))
  blend = np.minimum(t, 1.0) ** 2 * (3 - 2 * np.minimum(t, 1.0))
  angle = 90.0 + blend * (centre + shape - 90.0)
  assert 10.0 <= angle.min() and angle.max() <= 140.0
  path = _write_csv(tmp_path / "ref.csv", t, angle)
  run = run_tracking(None, reference_csv=path, controller="hosm", backend="mujoco",
                     record_every=10)
  assert run.metrics["scenario"] == "reference" and run.metrics["duration_s"] == pytest.approx(5.0)
  # The reference the loop used passes through the file's samples (spline knots).
  at = np.searchsorted(run.sim.time_s, t[::25] - 1e-9)
  assert np.degrees(run.ref_angle_rad[at]) == pytest.approx(angle[::25], abs=1e-9)
  assert run.metrics["rms_error_deg"] < 3.0, run.metrics
  assert run.metrics["settle_time_s"] == [] and run.metrics["hold_rms_error_deg"] == []


@pytest.mark.slow
def test_gait_at_natural_cadence_and_slowed():
  # The paper says the gait curves "match very well"; with the paper's gains they do not at
  # natural cadence (README: gait). Slowing the gait must make tracking better, and the
  # remedy the README reports (V_M = 40) must hold its number.
  natural = run_tracking("gait", backend="mujoco", record_every=10).metrics
  slowed = run_tracking("gait", backend="mujoco", record_every=10,
                        overrides={"scenario.time_scale": 4}).metrics
  fast_law = run_tracking("gait", backend="mujoco", record_every=10,
                          overrides={"ctrl.max_rate_per_s": 40}).metrics
  assert natural["rms_error_deg"] > 10.0
  assert slowed["rms_error_deg"] < natural["rms_error_deg"] / 5
  assert fast_law["rms_error_deg"] < 5.0
  for m in (natural, slowed, fast_law):
    assert m["evaluation_start_s"] > 2.5 and m["settle_time_s"] == []


def test_metrics_closed_forms():
  # e(t) = 40 exp(-(t - 1)/tau) after a step at 1 s: settles (|e| <= 2) at tau ln(20).
  tau, dt = 0.2, 1e-4
  t = np.arange(0.0, 4.0 + dt / 2, dt)
  ref = np.where(t >= 1.0, 130.0, 90.0)
  err = np.where(t >= 1.0, -40.0 * np.exp(-(t - 1.0) / tau), 0.0)
  current = np.zeros((len(t), 2))
  current[:, 0] = 100.0  # 100 mA for 4 s at 300 us and 30 Hz: 100 * 300 * 30 * 4 nC = 3.6 mC
  m = tracking_metrics(t, ref + err, ref, current, np.full(len(t), 300.0), step_times_s=[1.0],
                       frequency_hz=30.0)
  assert m["settle_time_s"][0] == pytest.approx(tau * math.log(20.0), abs=2 * dt)
  tail = t >= 4.0 - HOLD_WINDOW_S
  assert m["hold_rms_error_deg"][1] == pytest.approx(math.sqrt(np.mean(err[tail] ** 2)))
  assert m["hold_rms_error_deg"][0] == 0.0
  assert m["charge_mc"]["quadriceps"] == pytest.approx(3.6, rel=1e-9)
  assert m["charge_mc"]["hamstrings"] == 0.0
  assert m["max_abs_error_deg"] == pytest.approx(40.0)
  # A step that never settles reports None.
  m = tracking_metrics(t, ref - 5.0 * (t >= 1.0), ref, current, np.full(len(t), 300.0),
                       step_times_s=[1.0], frequency_hz=30.0)
  assert m["settle_time_s"] == [None]
  # A run that ends before its evaluation start is measured over the whole run, and says so.
  m = tracking_metrics(t, ref + err, ref, current, np.full(len(t), 300.0), step_times_s=[1.0],
                       frequency_hz=30.0, evaluation_start_s=5.0)
  assert m["evaluation_start_s"] == 0.0
  assert m["rms_error_deg"] == pytest.approx(math.sqrt(np.mean(err ** 2)))
  m = tracking_metrics(t, ref + err, ref, current, np.full(len(t), 300.0), step_times_s=[1.0],
                       frequency_hz=30.0, evaluation_start_s=3.0)
  assert m["evaluation_start_s"] == 3.0
  assert m["rms_error_deg"] == pytest.approx(math.sqrt(np.mean(err[t >= 3.0] ** 2)))


def test_step_reference_is_the_paper_experiment():
  ref = StepReference()
  assert [round(math.degrees(ref(t)[0]), 9) for t in (0.5, 2.0, 5.0, 7.0, 10.0)] == [
      90.0, 130.0, 90.0, 50.0, 90.0]
  assert all(ref(t)[1] == 0.0 for t in (0.5, 2.0, 7.0))
  assert ref.step_times_s(12.0) == [1.0, 4.0, 6.0, 9.0]


def test_gait_fit_is_periodic_smooth_and_close_to_the_markers():
  fit = fit_gait()
  t, raw = winter_knee_flexion()
  frame = np.mean(np.diff(t))
  assert 66 * frame < fit.period_s < 74 * frame  # one stride is about 70 frames
  assert fit.rms_residual_deg < 1.5
  assert -6.0 < min(raw) and max(raw) < 65.0  # flexion, not its negative: -4 to 68 deg range
  fitted = np.array([fit.angle_deg(x) for x in t])
  assert np.max(np.abs(fitted - raw)) < 4.0
  for x in (0.1, 0.37, 0.8):
    assert fit.angle_deg(x + fit.period_s) == pytest.approx(fit.angle_deg(x), abs=1e-9)
    h = 1e-6
    numeric = (fit.angle_deg(x + h) - fit.angle_deg(x - h)) / (2 * h)
    assert fit.rate_deg_s(x) == pytest.approx(numeric, rel=1e-6, abs=1e-6)


def test_gait_reference_enters_from_rest_and_stays_in_range():
  ref = GaitReference()
  angle, rate = ref(0.0)
  assert angle == pytest.approx(math.pi / 2) and rate == 0.0
  times = np.arange(0.0, ref.duration_s, 1e-3)
  values = np.array([ref(x) for x in times])
  assert np.degrees(values[:, 0]).min() >= 10.0 - 1e-6
  assert np.degrees(values[:, 0]).max() < 90.0 + 1e-9
  # The velocity is the derivative of the angle (the blend included).
  numeric = np.gradient(values[:, 0], times)
  assert np.abs(numeric[1:-1] - values[1:-1, 1]).max() < 0.05
  slow = GaitReference(time_scale=4.0)
  assert slow.stride_s == pytest.approx(4.0 * ref.stride_s)


@pytest.mark.slow
def test_reproduce_paper_script_writes_every_figure_and_table(tmp_path):
  import pathlib
  import subprocess
  import sys
  script = pathlib.Path(__file__).resolve().parent.parent / "scripts" / "reproduce_paper.py"
  done = subprocess.run([sys.executable, str(script), "--out", str(tmp_path), "--workers", "2"],
                        capture_output=True, text=True, timeout=900)
  assert done.returncode == 0, done.stderr
  for name in ("fig6.png", "fig7.png", "fig8.png", "fig9.png", "controller_table.md",
               "gait_study.md", "results.json"):
    assert (tmp_path / name).stat().st_size > 0, name
  table = (tmp_path / "controller_table.md").read_text()
  for scenario in ("steps", "onoff", "gait"):
    for controller in ("hosm", "super_twisting", "smc", "pid"):
      assert f"| {scenario} | {controller} |" in table
  assert "failed" not in table
  assert "| steps | hosm |" in done.stdout and "HOSM, paper gains" in done.stdout
