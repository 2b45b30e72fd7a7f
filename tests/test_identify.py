"""fesmj identify and fesmj record (issue 15): recovery of a known knee from its own recordings,
the identifiability report, malformed recordings, interrupted fits and the fitted preset file.

The knee recorded differs from the paper preset in five parameters, each by a different factor
(so that two swapped slots fail): F0 x1.2, K0 x0.8, U_c x1.15, U_r x0.75, Q_th x1.25.
"""

import json
import math

import numpy as np
import pytest

from fesmj.cli import main

TRUTH = {"quadriceps.max_force_n": 1200.0, "quadriceps.max_stiffness_n_per_m": 8000.0,
         "stim.contraction_rate_per_s": 34.5, "stim.relaxation_rate_per_s": 11.25,
         "stim.threshold_charge_uc": 7.5}
START = {"quadriceps.max_force_n": 1000.0, "quadriceps.max_stiffness_n_per_m": 1e4,
         "stim.contraction_rate_per_s": 30.0, "stim.relaxation_rate_per_s": 15.0,
         "stim.threshold_charge_uc": 6.0}
FIVE = ",".join(TRUTH)


def _sets(values):
  return [a for k, v in values.items() for a in ("--set", f"{k}={v!r}")]


def _record(tmp_path, protocol, *extra, name=None):
  path = tmp_path / (name or f"{protocol}.csv")
  assert main(["record", protocol, str(path), *_sets(TRUTH), *extra]) == 0
  return path


def _identify_json(capsys, *argv):
  capsys.readouterr()
  assert main(["identify", *argv, "--json"]) == 0
  return json.loads(capsys.readouterr().out)


def test_start_differs_from_truth_by_10_to_30_percent():
  from fesmj.config import RunConfig
  config = RunConfig.parse({}, preset="paper")
  assert config.plant.quadriceps.max_force_n == START["quadriceps.max_force_n"]
  assert config.stimulation.threshold_charge_uc == START["stim.threshold_charge_uc"]
  for key, value in TRUTH.items():
    assert 0.1 <= abs(value / START[key] - 1) <= 0.3, key


def test_noisy_recording_recovers_each_within_5_percent_and_its_interval_covers(tmp_path,
                                                                                capsys):
  # Seed 1: a 95 % interval misses its truth one time in twenty, so five of them all cover in
  # about 77 % of seeds; the slow test below counts coverage over several seeds.
  path = _record(tmp_path, "twitches", "--seed", "1")
  out = _identify_json(capsys, str(path), "--fit", FIVE)
  assert out["keys"] == list(TRUTH)
  for key, truth in TRUTH.items():
    e = out["estimates"][key]
    assert abs(e["value"] / truth - 1) < 0.05, (key, e)
    assert e["ci95"][0] <= truth <= e["ci95"][1], (key, e)
    assert e["identifiable"] and not e["at_bound"]
  rms = out["residual_rms"][path.name]["torque_nm"]
  assert 0.18 < rms < 0.22  # the recording's 0.2 N m noise, no more: the fit reached the data
  corr = np.array(out["correlation"])
  assert corr.shape == (5, 5) and np.allclose(np.diag(corr), 1.0)
  assert out["warnings"] == []


def test_noise_free_recording_recovers_each_within_half_a_percent(tmp_path, capsys):
  path = _record(tmp_path, "twitches", "--sensor", "ideal", "--torque-noise-nm", "0")
  out = _identify_json(capsys, str(path), "--fit", FIVE)
  for key, truth in TRUTH.items():
    assert abs(out["estimates"][key]["value"] / truth - 1) < 0.005, key


def test_free_knee_multisine_on_both_backends_recovers_without_noise(tmp_path, capsys):
  # A coarse 1 ms step on both sides: the replay is exact at any step the recording shares.
  for backend in ("analytic", "mujoco"):
    path = _record(tmp_path, "multisine", "--sensor", "ideal", "--timestep-s", "1e-3",
                   "--duration-s", "2", "--backend", backend, name=f"ms_{backend}.csv")
    out = _identify_json(capsys, str(path), "--fit", FIVE, "--timestep-s", "1e-3",
                         "--backend", backend)
    for key, truth in TRUTH.items():
      e = out["estimates"][key]
      if key == "stim.relaxation_rate_per_s":  # the current never stops: U_r never acts
        assert e["identifiable"] is False and e["ci95"] is None, backend
      else:
        assert abs(e["value"] / truth - 1) < 0.005, (backend, key)
        assert e["identifiable"], (backend, key)


@pytest.mark.slow
def test_slow_mujoco_at_the_mjcf_step_with_noise_recovers_the_multisine_parameters(tmp_path,
                                                                                  capsys):
  # What docs/identification.md says of the MuJoCo path: a 4 s multisine with the goniometer's
  # noise, recorded and fitted at the MJCF's 1e-4 s step. K0 is the weakly informed one (its
  # interval is about +-25 %, it trades off with U_c): its interval must cover the truth, the
  # others' must too and they must be within 5 %.
  four = [k for k in TRUTH if k != "stim.relaxation_rate_per_s"]  # U_r never acts here
  path = _record(tmp_path, "multisine", "--duration-s", "4")
  out = _identify_json(capsys, str(path), "--fit", ",".join(four))
  for key in four:
    e, truth = out["estimates"][key], TRUTH[key]
    assert e["identifiable"] and e["ci95"][0] <= truth <= e["ci95"][1], (key, e)
    if key != "quadriceps.max_stiffness_n_per_m":
      assert abs(e["value"] / truth - 1) < 0.05, (key, e)
  assert 0.18 < out["residual_rms"][path.name]["angle_deg"] < 0.22  # the sensor's 0.2 deg


def test_a_parameter_the_recording_cannot_inform_is_reported_not_identifiable(tmp_path, capsys):
  # Quadriceps only: the hamstrings never act. Only F0 differs from the start, so that the model
  # explains the recording (four other parameters held wrong would leave a residual far above
  # the noise, and then nothing is identifiable: tests/test_identify_trust.py).
  path = tmp_path / "isometric_timing.csv"
  assert main(["record", "isometric_timing", str(path), "--set",
               "quadriceps.max_force_n=1200.0"]) == 0
  out = _identify_json(capsys, str(path), "--fit", "quadriceps.max_force_n,hamstrings.max_force_n")
  ham = out["estimates"]["hamstrings.max_force_n"]
  assert ham["identifiable"] is False and ham["ci95"] is None
  assert out["estimates"]["quadriceps.max_force_n"]["identifiable"] is True
  assert any(w.startswith("hamstrings.max_force_n: not identifiable") for w in out["warnings"])
  capsys.readouterr()
  assert main(["identify", str(path), "--fit", "hamstrings.max_force_n"]) == 0
  assert "NOT IDENTIFIABLE" in capsys.readouterr().out


def test_an_estimate_held_at_its_bound_is_reported(tmp_path, capsys):
  path = _record(tmp_path, "isometric_timing")
  out = _identify_json(capsys, str(path), "--fit", "quadriceps.max_force_n",
                       "--bound", "quadriceps.max_force_n=900,1100")
  e = out["estimates"]["quadriceps.max_force_n"]
  assert e["at_bound"] is True and e["value"] == pytest.approx(1100, rel=1e-6)
  assert any("at its upper bound 1100" in w for w in out["warnings"])


def _csv(rows, header="time_s,current_q_ma,current_h_ma,pulse_width_us,torque_nm"):
  return header + "\n" + "\n".join(rows) + "\n"


@pytest.mark.parametrize("text, field", [
    (_csv(["0,0,0,300,0", "0.001,0,0,300,0"],
          "time_s,current_q_ma,pulse_width_us,torque_nm"), "columns"),
    (_csv(["0,0,0,300,0", "0.002,0,0,300,0", "0.001,0,0,300,0"]), "line 4 time_s"),
    (_csv(["0,0,0,300,0", "0.001,nan,0,300,0"]), "line 3 current_q_ma"),
    (_csv(["0,0,0,300,0", "0.001,250,0,300,0"]), "line 3 current_q_ma"),
    (_csv(["0,0,0,300,0", "0.001,0,0,600,0"]), "line 3 pulse_width_us"),
    (_csv(["0,0,0,300,0,1", "0.001,0,0,300,0,2"],
          "time_s,current_q_ma,current_h_ma,pulse_width_us,torque_nm,torque_nm"), "repeated"),
    (_csv(["0,0,0,300,0", "0.001,0,0,300,0,7"]), "line 3"),   # a row with an extra field
    (_csv(["0,0,0,300,0", "0.001,0,0,300"]), "line 3"),       # a row one field short
])
def test_a_malformed_recording_is_a_one_line_error(tmp_path, capsys, text, field):
  path = tmp_path / "bad.csv"
  path.write_text(text)
  capsys.readouterr()
  assert main(["identify", str(path), "--fit", "quadriceps.max_force_n"]) == 2
  err = capsys.readouterr().err
  assert len(err.strip().splitlines()) == 1 and err.startswith("fesmj: error: bad.csv")
  assert field in err


def test_a_spreadsheets_byte_order_mark_is_skipped_and_values_print_as_plain_numbers(tmp_path,
                                                                                    capsys):
  from fesmj.config import RunConfig
  from fesmj.identify.recording import parse_recording
  stim = RunConfig.parse({}, preset="paper").stimulation
  text = "# kind=isometric\n" + _csv(["0,0,0,300,0.5", "0.001,12,0,300,1.5"])
  plain = parse_recording(text.encode(), "a.csv", stim)
  marked = parse_recording(b"\xef\xbb\xbf" + text.encode(), "b.csv", stim)
  assert marked.header == plain.header == {"kind": "isometric"}
  assert np.array_equal(marked.measured["torque_nm"], [0.5, 1.5])
  path = tmp_path / "neg.csv"
  path.write_text(_csv(["0,0,0,300,0", "0.001,-5,0,300,0"]))
  capsys.readouterr()
  assert main(["identify", str(path), "--fit", "quadriceps.max_force_n"]) == 2
  err = capsys.readouterr().err
  assert "current_q_ma=-5.0 is not allowed" in err and "np.float64" not in err


def test_a_delay_that_starts_at_0_is_fitted(tmp_path, capsys):
  # The paper's EMD is 0: the fit's finite difference must still probe it (by a physics step).
  path = tmp_path / "emd.csv"  # the paper knee but for the two fitted (the others exact)
  assert main(["record", "emd", str(path), "--set", "quadriceps.electromechanical_delay_s=0.025",
               "--set", "quadriceps.max_force_n=1200.0"]) == 0
  out = _identify_json(capsys, str(path), "--fit",
                       "quadriceps.electromechanical_delay_s,quadriceps.max_force_n")
  emd = out["estimates"]["quadriceps.electromechanical_delay_s"]
  assert emd["start"] == 0.0 and emd["identifiable"] and not emd["at_bound"]
  assert abs(emd["value"] / 0.025 - 1) < 0.05 and emd["ci95"][0] <= 0.025 <= emd["ci95"][1]
  f0 = out["estimates"]["quadriceps.max_force_n"]
  assert abs(f0["value"] / 1200.0 - 1) < 0.05 and f0["ci95"][0] <= 1200.0 <= f0["ci95"][1]


def test_record_refuses_settings_its_protocol_ignores_and_names_the_backend_it_used(tmp_path,
                                                                                   capsys):
  for protocol, bad in (("emd", "scenario.duration_s=3"), ("emd", "ctrl.kind=pid"),
                        ("twitches", "sensor.noise_sd_deg=0.5"),
                        ("steps", "scenario.duration_s=3")):
    path = tmp_path / f"{protocol}.csv"
    capsys.readouterr()
    assert main(["record", protocol, str(path), "--set", bad]) == 2, bad
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and bad.partition("=")[0] in err
    assert not path.exists()
  from fesmj.config import RunConfig
  from fesmj.identify.recording import read_recording
  stim = RunConfig.parse({}, preset="paper").stimulation
  iso = _record(tmp_path, "emd", "--backend", "analytic", "--duration-s", "0.3")
  free = _record(tmp_path, "multisine", "--backend", "analytic", "--duration-s", "0.3",
                 "--timestep-s", "1e-3", "--set", "sensor.noise_sd_deg=0.3")
  assert read_recording(iso, stim).header["backend"] == "isometric"  # no MuJoCo, no twin
  header = read_recording(free, stim).header
  assert header["backend"] == "analytic" and header["set.sensor.noise_sd_deg"] == "0.3"


def _fesmj_command(tmp_path):
  """A script named ``fesmj``, so that fesmj installs the command's start-up SIGINT handler."""
  import sys
  script = tmp_path / "bin" / "fesmj"
  script.parent.mkdir()
  script.write_text("import sys\nfrom fesmj.cli import main\nsys.exit(main())\n")
  return [sys.executable, str(script)]


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_a_real_signal_during_the_fit_leaves_no_out_folder(tmp_path, signame):
  import os
  import signal
  import subprocess
  import time
  from pathlib import Path
  path = _record(tmp_path, "twitches")
  out = tmp_path / "fit"
  env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
  proc = subprocess.Popen([*_fesmj_command(tmp_path), "identify", str(path), "--fit", FIVE,
                           "--out", str(out)], env=env, stderr=subprocess.PIPE, text=True)
  deadline = time.monotonic() + 120
  while not out.exists() and proc.poll() is None and time.monotonic() < deadline:
    time.sleep(0.05)
  assert out.exists(), "the fit never claimed its --out folder"
  proc.send_signal(getattr(signal, signame))
  _, err = proc.communicate(timeout=120)
  signum = getattr(signal, signame).value
  assert proc.returncode == 128 + signum, err
  assert f"interrupted ({signame})" in err and not out.exists()


def test_an_interrupted_fit_leaves_no_preset(tmp_path, monkeypatch, capsys):
  from fesmj.identify import replay as model
  path = _record(tmp_path, "emd")
  calls = []
  real = model.predict

  def interrupted(recording, config, **kw):
    calls.append(1)
    if len(calls) > 3:
      raise KeyboardInterrupt
    return real(recording, config, **kw)
  monkeypatch.setattr(model, "predict", interrupted)
  out = tmp_path / "fit"
  assert main(["identify", str(path), "--fit", "quadriceps.max_force_n", "--out", str(out)]) == 130
  assert len(calls) == 4
  assert not (out / "preset.json").exists() and not out.exists()


def test_the_fitted_preset_reruns_and_config_names_it(tmp_path, capsys):
  import hashlib
  path = _record(tmp_path, "emd")
  out = tmp_path / "fit"
  assert main(["identify", str(path), "--fit", "quadriceps.max_force_n", "--set",
               "stim.threshold_charge_uc=7.5", "--out", str(out)]) == 0
  preset = out / "preset.json"
  content = json.loads(preset.read_text())
  fitted = float(content["settings"]["quadriceps.max_force_n"]["value"])
  # Only F0 is fitted, the other four stay wrong: F0 moves towards the truth, not onto it.
  assert content["base"] == "paper" and 1100 < fitted < 1300
  assert (out / "fit.png").stat().st_size > 1000 and (out / "report.json").exists()
  run_dir = tmp_path / "run"
  assert main(["run", "steps", "--preset", str(preset), "--duration-s", "0.05",
               "--out", str(run_dir), "--no-plots"]) == 0
  run = json.loads((run_dir / "config.json").read_text())["run"]
  assert run["preset_file"] == str(preset.resolve())
  assert run["preset_sha256"] == hashlib.sha256(preset.read_bytes()).hexdigest()
  assert run["plant"]["quadriceps"]["max_force_n"] == fitted
  assert run["stimulation"]["threshold_charge_uc"] == 7.5
  assert main(["run", "--config", str(run_dir / "config.json"), "--out",
               str(tmp_path / "rerun"), "--no-plots"]) == 0
  assert ((tmp_path / "rerun" / "timeseries.csv").read_bytes()
          == (run_dir / "timeseries.csv").read_bytes())


def test_preset_files_in_json_and_toml_load_alike_and_need_a_source(tmp_path):
  from fesmj.config import RunConfig
  from fesmj.errors import InputError
  (tmp_path / "p.json").write_text(json.dumps({"base": "physio", "settings": {
      "quadriceps.max_force_n": {"value": "1111", "source": "[test] a value"}}}))
  (tmp_path / "p.toml").write_text('base = "physio"\n[settings."quadriceps.max_force_n"]\n'
                                   'value = "1111"\nsource = "[test] a value"\n')
  a = RunConfig.parse({}, preset=str(tmp_path / "p.json"))
  b = RunConfig.parse({}, preset=str(tmp_path / "p.toml"))
  physio = RunConfig.parse({}, preset="physio")
  assert a.plant == b.plant and a.plant.quadriceps.max_force_n == 1111.0
  assert a.stimulation == physio.stimulation and a.preset == "physio"
  assert a.plant.hamstrings == physio.plant.hamstrings
  (tmp_path / "q.json").write_text(json.dumps({"base": "paper", "settings": {
      "quadriceps.max_force_n": {"value": "1111"}}}))
  with pytest.raises(InputError, match="settings.quadriceps.max_force_n"):
    RunConfig.parse({}, preset=str(tmp_path / "q.json"))
  (tmp_path / "typo.json").write_text(json.dumps({"base": "paper", "setings": {
      "quadriceps.max_force_n": {"value": "1111", "source": "[test] a value"}}}))
  with pytest.raises(InputError, match="setings") as err:
    RunConfig.parse({}, preset=str(tmp_path / "typo.json"))
  assert err.value.field.endswith("keys") and "settings" in err.value.allowed
  (tmp_path / "r.json").write_text(json.dumps({"base": "nobody"}))
  with pytest.raises(InputError, match="base"):
    RunConfig.parse({}, preset=str(tmp_path / "r.json"))


def test_a_recording_round_trips_and_its_noise_follows_the_seed(tmp_path):
  from fesmj.config import RunConfig
  from fesmj.identify.protocols import make_recording
  from fesmj.identify.recording import parse_recording, recording_bytes
  config = RunConfig.parse({"sensor.kind": "goniometer"}, preset="paper", seed=7)
  rec = make_recording("pendulum", config, backend="analytic", duration_s=1.0)
  again = parse_recording(recording_bytes(rec), "r.csv", config.stimulation)
  assert np.allclose(again.measured["angle_deg"], rec.measured["angle_deg"], rtol=1e-11)
  assert again.kind == "free" and again.initial_angle_deg == 0.0
  assert again.noise_sd["angle_deg"] == pytest.approx(math.hypot(0.2, 0.1 / math.sqrt(12)))
  other = make_recording("pendulum", RunConfig.parse({"sensor.kind": "goniometer"},
                                                     preset="paper", seed=8),
                         backend="analytic", duration_s=1.0)
  same = make_recording("pendulum", config, backend="analytic", duration_s=1.0)
  assert np.array_equal(same.measured["angle_deg"], rec.measured["angle_deg"])
  assert not np.array_equal(other.measured["angle_deg"], rec.measured["angle_deg"])
  steps = np.round(rec.measured["angle_deg"] / 0.1)
  assert np.allclose(rec.measured["angle_deg"], 0.1 * steps)  # the goniometer's resolution


def test_identify_refuses_settings_a_replay_does_not_take(tmp_path, capsys):
  path = _record(tmp_path, "emd")
  for bad in (["--set", "stim.device=rehastim2"], ["--set", "sensor.kind=imu"],
              ["--fit", "stim.recruitment"]):
    argv = ["identify", str(path), "--fit", "quadriceps.max_force_n", *bad]
    assert main(argv) == 2, bad
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
  assert main(["record", "emd", str(tmp_path / "d.csv"), "--set", "stim.device=rehamove3"]) == 2
  assert "stim.device" in capsys.readouterr().err and not (tmp_path / "d.csv").exists()


@pytest.mark.slow
def test_slow_intervals_cover_the_truth_in_most_seeds(tmp_path, capsys):
  covered, total = 0, 0
  for seed in range(6):
    path = _record(tmp_path, "twitches", "--seed", str(seed), name=f"t{seed}.csv")
    out = _identify_json(capsys, str(path), "--fit", FIVE)
    for key, truth in TRUTH.items():
      e = out["estimates"][key]
      assert abs(e["value"] / truth - 1) < 0.05, (seed, key)
      covered += e["ci95"][0] <= truth <= e["ci95"][1]
      total += 1
  assert covered / total >= 0.8  # 95 % expected; 30 intervals, so a margin for chance


def test_protocol_study_script_says_which_protocol_identifies_which_parameter(tmp_path):
  import importlib.util
  from pathlib import Path
  root = Path(__file__).resolve().parents[1]
  spec = importlib.util.spec_from_file_location("identify_study",
                                                root / "scripts" / "identify_study.py")
  study = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(study)
  data = tmp_path / "study.json"
  assert study.main(["--quick", "--data", str(data)]) == 0
  results = json.loads(data.read_text())["results"]
  rows = {row["set"]: row["estimates"] for row in results["sets"]}
  # The pendulum moves no muscle; the isometric twitches do not move the knee.
  assert rows["pendulum"]["body.inertia_kgm2"]["identifiable"]
  assert not rows["pendulum"]["quadriceps.max_force_n"]["identifiable"]
  assert not rows["twitches"]["body.inertia_kgm2"]["identifiable"]
  for key in ("quadriceps.max_force_n", "stim.threshold_charge_uc"):
    e = rows["twitches"][key]
    assert e["identifiable"] and abs(e["error_pct"]) < 5, key
  assert "| twitches | — |" in study.table(results)


def test_the_identification_page_states_the_identifiability_rule_beside_its_table():
  from pathlib import Path

  from fesmj.identify.fit import IDENTIFIABLE_REL_CI
  text = (Path(__file__).resolve().parents[1] / "docs" / "identification.md").read_text()
  before = text.split("<!-- begin generated: scripts/identify_study.py: table -->")[0]
  section = " ".join(before.rsplit("\n## ", 1)[1].split())  # the table's section, one line
  assert section.startswith("Which protocol identifies which parameter")
  assert IDENTIFIABLE_REL_CI == 0.5  # the page says "half": change both together
  assert "95 % half-width is under half its value (`IDENTIFIABLE_REL_CI`" in section
