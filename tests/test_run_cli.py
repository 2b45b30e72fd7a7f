"""``fesmj run``: the metrics object, the run folder, rerunning from config.json, bad input."""

import csv
import json

import numpy as np
import pytest

from fesmj.cli import main
from fesmj.outputs.run_files import TIMESERIES_COLUMNS, read_timeseries

REQUIRED_METRICS = ("rms_error_deg", "max_abs_error_deg", "settle_time_s", "hold_rms_error_deg",
                    "max_current_ma", "charge_mc", "wall_s")


def test_run_json_prints_the_metrics_object(capsys):
  assert main(["run", "steps", "--backend", "analytic", "--duration-s", "5", "--json"]) == 0
  captured = capsys.readouterr()
  lines = captured.out.strip().splitlines()
  assert len(lines) == 1 and captured.err == ""  # no progress bar with --json
  m = json.loads(lines[0])
  for key in REQUIRED_METRICS:
    assert key in m, key
  assert m["step_times_s"] == [1.0, 4.0] and len(m["settle_time_s"]) == 2
  assert len(m["hold_rms_error_deg"]) == 3
  assert set(m["max_current_ma"]) == set(m["charge_mc"]) == {"quadriceps", "hamstrings"}
  assert m["controller"] == "hosm" and m["backend"] == "analytic" and m["duration_s"] == 5.0
  assert m["charge_mc"]["hamstrings"] > 0  # the 130 deg hold is held by the hamstrings


def test_run_out_writes_the_folder_and_config_reruns_it(tmp_path, capsys):
  out = tmp_path / "a"
  argv = ["run", "steps", "--controller", "pid", "--backend", "analytic", "--duration-s", "2.5",
          "--set", "ctrl.proportional=1.5", "--out", str(out)]
  assert main(argv) == 0
  assert "settle time per step" in capsys.readouterr().out
  assert sorted(p.name for p in out.iterdir()) == ["config.json", "metrics.json", "run.png",
                                                   "timeseries.csv"]
  series = read_timeseries(out / "timeseries.csv")
  assert tuple(series) == TIMESERIES_COLUMNS
  assert len(series["time_s"]) == 2501 and series["time_s"][-1] == pytest.approx(2.5)
  step = series["time_s"] > 1.0
  assert np.all(series["angle_ref_deg"][step] == 130.0)
  assert np.all(np.isnan(series["s"]))  # PID has no sliding variable
  config = json.loads((out / "config.json").read_text())
  assert config["controller_params"]["proportional"] == 1.5
  assert config["versions"]["mujoco"] and config["seed"] == 0  # the sensor noise's (default)
  metrics = json.loads((out / "metrics.json").read_text())
  # Rerun from the recorded command: the same time series, byte for byte.
  rerun = tmp_path / "b"
  assert main(config["command"][1:] + ["--out", str(rerun), "--no-plots"]) == 0
  assert (rerun / "timeseries.csv").read_bytes() == (out / "timeseries.csv").read_bytes()
  assert json.loads((rerun / "metrics.json").read_text())["rms_error_deg"] == \
      metrics["rms_error_deg"]


def _csv(path, header, rows):
  with open(path, "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(header)
    w.writerows(rows)
  return str(path)


@pytest.fixture
def bad_references(tmp_path):
  good_t = [0.0, 1.0, 2.0]
  return {
      "missing": _csv(tmp_path / "missing.csv", ["time_s", "knee_deg"],
                      [(t, 90.0) for t in good_t]),
      "backwards": _csv(tmp_path / "back.csv", ["time_s", "angle_deg"],
                        [(0.0, 90), (1.0, 80), (0.5, 70)]),
      "nan": _csv(tmp_path / "nan.csv", ["time_s", "angle_deg"], [(0.0, 90), (1.0, "nan")]),
      "range": _csv(tmp_path / "range.csv", ["time_s", "angle_deg"], [(0.0, 90), (1.0, 170)]),
      "text": _csv(tmp_path / "text.csv", ["time_s", "angle_deg"], [(0.0, 90), (1.0, "bent")]),
  }


@pytest.mark.parametrize("argv, field", [
    (["run", "--controller", "bang_bang"], "--controller='bang_bang'"),
    (["run", "stairs"], "scenario='stairs'"),
    (["run", "--reference", "@missing"], "columns='time_s,knee_deg'"),
    (["run", "--reference", "@backwards"], "time_s (line 4)=0.5"),  # file lines, header is 1
    (["run", "--reference", "@nan"], "angle_deg (line 3)='nan'"),
    (["run", "--reference", "@range"], "angle_deg (line 3)=170.0"),
    (["run", "--reference", "@text"], "angle_deg (line 3)='bent'"),
    (["run", "--reference", "/nonexistent/ref.csv"], "--reference='/nonexistent/ref.csv'"),
    (["run", "steps", "--reference", "@range"], "either a scenario name or --reference"),
    (["run", "--set", "ctrl.period_s=1.5e-4"], "ctrl.period_s=0.00015"),
    (["run", "--set", "ctrl.convergence_gain=-20"], "ctrl.convergence_gain=-20.0"),
    (["run", "--controller", "pid", "--set", "ctrl.integral=-1"], "ctrl.integral=-1.0"),
    (["run", "--set", "ctrl.xi_q=1.5"], "ctrl.xi_q=1.5"),
    (["run", "--set", "ctrl.gain=2"], "ctrl.gain"),
    (["run", "gait", "--set", "scenario.time_scale=0"], "scenario.time_scale='0'"),
    (["run", "steps", "--set", "scenario.time_scale=2"], "scenario.time_scale"),
    (["run", "--backend", "bullet"], "backend='bullet'"),
])
def test_run_bad_input_is_one_line_and_leaves_no_run(capsys, tmp_path, bad_references, argv,
                                                     field):
  argv = [bad_references[a[1:]] if a.startswith("@") else a for a in argv]
  out = tmp_path / "out"
  status = main(argv + ["--out", str(out)])
  captured = capsys.readouterr()
  assert status == 2
  lines = captured.err.strip().splitlines()
  assert len(lines) == 1, captured.err
  assert lines[0].startswith("fesmj: error:") and field in lines[0], lines[0]
  assert "Traceback" not in captured.err and captured.out == ""
  assert not out.exists() or list(out.iterdir()) == []


def test_a_failed_run_keeps_its_partial_series_and_no_metrics(tmp_path, capsys, monkeypatch):
  # The analytic twin has no joint limit: a PID with Kp = 20 (5x the default) overshoots the
  # 130 deg step past 150 deg, and the run stops with the time and state.
  out = tmp_path / "gait"
  # A complete result from an earlier run: the failure must not sit beside any of its files.
  assert main(["run", "steps", "--controller", "pid", "--backend", "analytic", "--duration-s",
               "0.3", "--out", str(out)]) == 0
  assert (out / "run.png").is_file() and (out / "metrics.json").is_file()
  capsys.readouterr()
  status = main(["run", "steps", "--controller", "pid", "--set", "ctrl.proportional=20",
                 "--backend", "analytic", "--duration-s", "4", "--out", str(out)])
  captured = capsys.readouterr()
  assert status == 3
  assert "fesmj: simulation failed: knee angle" in captured.err and "theta=" in captured.err
  assert sorted(p.name for p in out.iterdir()) == ["failed.json", "timeseries.partial.csv"]
  failed = json.loads((out / "failed.json").read_text())
  assert failed["error"] == "JointRangeExceeded" and 0 < failed["time_s"] < 4
  series = read_timeseries(out / "timeseries.partial.csv")
  assert series["time_s"][-1] == pytest.approx(failed["time_s"], abs=2e-3)


class _Terminal:
  def __init__(self, tty):
    self.tty, self.text = tty, ""

  def isatty(self):
    return self.tty

  def write(self, text):
    self.text += text

  def flush(self):
    pass


@pytest.mark.parametrize("tty, enabled, shown", [(True, True, True), (False, True, False),
                                                 (True, False, False)])
def test_progress_bar_only_on_a_terminal_and_when_asked(monkeypatch, tty, enabled, shown):
  from fesmj.outputs import progress
  term = _Terminal(tty)
  monkeypatch.setattr(progress.sys, "stderr", term)
  bar = progress.Progress(12.0, enabled)
  bar(1.0)
  assert term.text == ""  # nothing during the first second of wall time
  bar.start -= 5.0
  bar(6.0)
  bar.close()
  assert (" 50%" in term.text and "6.00/12 s simulated" in term.text) == shown
  assert term.text.endswith("\n") == shown
