"""Identification that cannot be fooled into confidence (issue 22, item 2): settings a replay
must not take, from a preset file as from --set; a recording the model cannot explain; the
header's preset; a recording given twice; a constraint the solver runs into; malformed headers
and values; header lines that always re-read; and the 95 % intervals' level, pinned against an
independent computation and counted over many noise seeds.

The recorded knees differ from the paper preset's start in F0 (1200 N against 1000 N) and U_c
(34.5 1/s against 30 1/s), each by a different factor.
"""

import json
import math
import shutil

import numpy as np
import pytest

from cli_errors import one_error_line

from fesmj.cli import main

F0, UC = "quadriceps.max_force_n", "stim.contraction_rate_per_s"
TRUTH = {F0: 1200.0, UC: 34.5}
#: Search ranges given to the fits of this file: a finite range skips the bisection that narrows
#: an open one (most of a short fit's time), and contains the truth and the start.
BOUNDS = {F0: (500.0, 2000.0), UC: (10.0, 80.0)}
COLUMNS = "time_s,current_q_ma,current_h_ma,pulse_width_us"


def _one_error_line(capsys, argv, status=2):
  """Its single stderr line: :func:`cli_errors.one_error_line`."""
  return one_error_line(capsys, argv, status)[0]


def _write(path, header, rows, measured="torque_nm"):
  path.write_text("".join(f"# {h}\n" for h in header) + f"{COLUMNS},{measured}\n"
                  + "\n".join(rows) + "\n")
  return str(path)


def _record(tmp_path, protocol, name, *extra, truth=TRUTH):
  path = tmp_path / name
  sets = [a for k, v in truth.items() for a in ("--set", f"{k}={v!r}")]
  assert main(["record", protocol, str(path), *sets, *extra]) == 0
  return path


def _bounds_args():
  return [a for k, (lo, hi) in BOUNDS.items() for a in ("--bound", f"{k}={lo:g},{hi:g}")]


def _identify_json(capsys, *argv):
  capsys.readouterr()
  assert main(["identify", *argv, "--json"]) == 0
  return json.loads(capsys.readouterr().out)


# -- Settings a replay does not take, wherever they come from ---------------------------------

@pytest.mark.parametrize("key, value", [("stim.device", "rehastim2"),
                                        ("stim.command_latency_s", "0.004"),
                                        ("sensor.noise_sd_deg", "0.7")])
def test_a_preset_files_device_latency_or_sensor_is_refused_by_identify_and_record(
    tmp_path, capsys, key, value):
  # Through the preset file the device acted again on the delivered stimulation: F0 came back
  # 2001 N (truth 1000 N), "identifiable", with no warning.
  preset = tmp_path / "p.json"
  preset.write_text(json.dumps({"base": "paper", "settings": {
      key: {"value": value, "source": "[test] a device"}}}))
  recording = _write(tmp_path / "r.csv", ["kind=isometric"],
                     ["0,0,0,300,0.1", "0.001,0,0,300,0.2"])
  out = tmp_path / "out"
  line = _one_error_line(capsys, ["identify", recording, "--fit", F0, "--preset", str(preset),
                                  "--out", str(out)])
  assert f"p.json settings.{key}={value!r} is not allowed" in line and not out.exists()
  target = tmp_path / "made.csv"
  line = _one_error_line(capsys, ["record", "emd", str(target), "--preset", str(preset)])
  assert f"p.json settings.{key}" in line and not target.exists()


# -- A recording given twice ------------------------------------------------------------------

def test_the_same_file_twice_is_refused_and_an_earlier_result_survives(tmp_path, capsys):
  path = _record(tmp_path, "emd", "emd.csv", "--duration-s", "0.3")
  out = tmp_path / "fit"
  assert main(["identify", str(path), "--fit", F0, *_bounds_args()[:2], "--out",
               str(out)]) == 0
  before = {p.name: p.read_bytes() for p in out.iterdir()}
  copy = tmp_path / "copy.csv"
  shutil.copyfile(path, copy)  # another name, the same content: the same recording
  for second in (path, copy):
    line = _one_error_line(capsys, ["identify", str(path), str(second), "--fit", F0,
                                    "--out", str(out)])
    assert f"recording={str(second)!r} is not allowed: each recording once" in line
    assert f"as {path}," in line and "sqrt(2)" in line
  assert {p.name: p.read_bytes() for p in out.iterdir()} == before


# -- Malformed headers and values --------------------------------------------------------------

ISO = ["0,0,0,300,0.1", "0.001,0,0,300,0.2"]
FREE = ["0,0,0,300,90", "0.01,0,0,300,90.5"]


@pytest.mark.parametrize("header, rows, measured, field", [
    # A weight of 1e300 overflowed the solver (a scipy traceback).
    (["kind=isometric", "torque_noise_sd_nm=1e-300"], ISO, "torque_nm", "torque_noise_sd_nm"),
    (["kind=free", "angle_noise_sd_deg=1e-300"], FREE, "angle_deg", "angle_noise_sd_deg"),
    (["kind=isometric", "torque_noise_sd_nm=5e3"], ISO, "torque_nm", "torque_noise_sd_nm"),
    (["kind=isometric", "knee_angle_deg=720"], ISO, "torque_nm", "knee_angle_deg"),
    (["kind=free", "initial_angle_deg=-40"], FREE, "angle_deg", "initial_angle_deg"),
    (["kind=free"], ["0,0,0,300,90", "0.01,0,0,300,1e9"], "angle_deg", "angle_deg at t=0.01"),
    (["kind=free"], ["0,0,0,300,90", "0.01,0,0,300,-25"], "angle_deg", "angle_deg at t=0.01"),
    # A torque in N mm (a knee's 35 N m written as 35000) was fitted as it stood.
    (["kind=isometric"], ["0,0,0,300,0.1", "0.001,0,0,300,35000"], "torque_nm",
     "torque_nm at t=0.001 s=35000.0 is not allowed: a knee moment within +-1000 N m"),
    (["kind=isometric"], ["0,0,0,300,-1000.5", "0.001,0,0,300,0.2"], "torque_nm",
     "torque_nm at t=0 s=-1000.5"),
    # Both measured columns: the angle was silently dropped.
    (["kind=isometric"], ["0,0,0,300,90,0.1", "0.001,0,0,300,90,0.2"], "angle_deg,torque_nm",
     "columns"),
    # A misspelt key was kept as a note: the fit then ran unweighted.
    (["kind=isometric", "torque_noise_sd_mn=0.2"], ISO, "torque_nm", "header key"),
    (["kind=isometric", "kind=free"], ISO, "torque_nm", "line 2 header key"),
    (["kind=isometric", "initial_angle_deg=30"], ISO, "torque_nm", "initial_angle_deg"),
    (["kind=isometric", "torque_noise_sd_nm=0_2"], ISO, "torque_nm", "torque_noise_sd_nm"),
    (["kind=isometric"], ["0,0,0,300,0.1", "0.001,1_0,0,300,0.2"], "torque_nm",
     "line 4 current_q_ma"),
])
def test_a_malformed_header_or_value_is_one_line(tmp_path, capsys, header, rows, measured,
                                                 field):
  path = _write(tmp_path / "bad.csv", header, rows, measured)
  out = tmp_path / "out"
  line = _one_error_line(capsys, ["identify", path, "--fit", F0, "--out", str(out)])
  assert line.startswith("fesmj: error: bad.csv") and field in line, line
  assert not out.exists()


def test_comments_and_notes_are_kept_apart_from_the_keys_the_reader_takes():
  from fesmj.config import RunConfig
  from fesmj.identify.recording import parse_recording
  stim = RunConfig.parse({}).stimulation
  text = ("# a comment without an equals sign\n# note.operator=J. Doe\n# set.stim.mode=envelope\n"
          "# kind=isometric\n# torque_noise_sd_nm=0.3\n" + f"{COLUMNS},torque_nm\n"
          + "\n".join(ISO) + "\n")
  rec = parse_recording(text.encode(), "ok.csv", stim)
  assert rec.header == {"note.operator": "J. Doe", "set.stim.mode": "envelope",
                        "kind": "isometric", "torque_noise_sd_nm": "0.3"}
  assert rec.noise_sd == {"torque_nm": 0.3}


def test_a_file_name_with_a_line_break_is_escaped_in_the_header_and_re_reads(tmp_path, capsys,
                                                                            monkeypatch):
  from fesmj.config import RunConfig
  from fesmj.identify.recording import read_recording
  for odd in ("a\nb.csv", "c\u2028d.csv"):  # str.splitlines breaks at U+2028 too
    path = tmp_path / odd
    argv = ["record", "emd", str(path), "--duration-s", "0.2"]
    monkeypatch.setattr("sys.argv", ["fesmj", *argv])  # the header's command is the process's
    assert main(argv) == 0
    text = path.read_text()
    assert text.count("\n") == len(text.splitlines())  # every line one line: nothing broken
    rec = read_recording(path, RunConfig.parse({}).stimulation)
    assert repr(odd)[1:-1] in rec.header["command"] and rec.kind == "isometric"


def test_a_header_the_reader_would_refuse_is_not_written():
  import dataclasses

  from fesmj.config import RunConfig
  from fesmj.errors import InputError
  from fesmj.identify.protocols import make_recording
  from fesmj.identify.recording import parse_recording, recording_bytes
  config = RunConfig.parse({})
  rec = make_recording("emd", config, duration_s=0.05, header={"note.who": "me"})
  again = parse_recording(recording_bytes(rec), "again.csv", config.stimulation)
  assert again.header["note.who"] == "me" and again.header["protocol"] == "emd"
  for key in ("operator", "initial_angle_deg", "set.a=b"):  # unknown, the other kind's, an =
    odd = dataclasses.replace(rec, header={**rec.header, key: "30"})
    with pytest.raises(InputError, match="header key"):
      recording_bytes(odd)


# -- A recording the model cannot explain, and the header's preset ----------------------------

def test_a_recording_in_the_wrong_unit_is_not_identifiable_and_says_why(tmp_path, capsys):
  # The angle column in radians: F0 came back "identifiable" with an interval of +-3e-8 N and a
  # residual 160 times the noise the header states.
  path = _record(tmp_path, "multisine", "ms.csv", "--backend", "analytic", "--timestep-s",
                 "1e-3", "--duration-s", "1.5", truth={F0: 1200.0})
  lines = path.read_text().splitlines()
  start = next(i for i, s in enumerate(lines) if not s.startswith("#"))
  column = lines[start].split(",").index("angle_deg")
  for i in range(start + 1, len(lines)):
    cells = lines[i].split(",")
    cells[column] = repr(math.radians(float(cells[column])))
    lines[i] = ",".join(cells)
  radians = tmp_path / "radians.csv"
  radians.write_text("\n".join(lines) + "\n")
  common = ["--fit", F0, "--backend", "analytic", "--timestep-s", "1e-3", *_bounds_args()[:2]]
  good = _identify_json(capsys, str(path), *common)
  assert good["explains_recordings"] is True and good["estimates"][F0]["identifiable"]
  assert 0.5 < good["residual_to_noise"]["ms.csv"]["angle_deg"] < 1.2
  bad = _identify_json(capsys, str(radians), *common)
  e = bad["estimates"][F0]
  assert bad["explains_recordings"] is False
  assert e["identifiable"] is False and e["ci95"] is None
  ratio = bad["residual_to_noise"]["radians.csv"]["angle_deg"]
  assert ratio > 20  # degrees read as radians: tens of degrees of misfit against 0.2
  assert any(w.startswith("radians.csv: the model cannot explain it") and f"{ratio:.3g} times"
             in w for w in bad["warnings"])


def test_the_headers_preset_is_the_start_and_another_is_warned_of(tmp_path, capsys):
  # A physio recording fitted on paper came back at a bound, "identifiable".
  path = _record(tmp_path, "emd", "physio.csv", "--preset", "physio", "--duration-s", "0.4",
                 truth={F0: 1500.0})
  own = _identify_json(capsys, str(path), "--fit", F0, "--bound", f"{F0}=500,3000")
  assert own["preset"] == "physio" and own["explains_recordings"] is True
  assert abs(own["estimates"][F0]["value"] / 1500.0 - 1) < 0.01 and own["warnings"] == []
  other = _identify_json(capsys, str(path), "--fit", F0, "--preset", "paper", "--bound",
                         f"{F0}=500,3000")
  assert other["preset"] == "paper" and other["explains_recordings"] is False
  assert other["estimates"][F0]["identifiable"] is False
  assert other["warnings"][0].startswith("physio.csv: recorded on preset physio, fitted from "
                                         "paper")


def test_a_header_preset_that_cannot_be_used_is_one_line(tmp_path, capsys):
  a = _write(tmp_path / "a.csv", ["kind=isometric", "preset=physio"], ISO)
  b = _write(tmp_path / "b.csv", ["kind=isometric", "preset=paper"], ["0,0,0,300,0.3",
                                                                      "0.001,0,0,300,0.4"])
  line = _one_error_line(capsys, ["identify", a, b, "--fit", F0])
  assert "--preset='(not given)'" in line and "a.csv: physio" in line and "b.csv: paper" in line
  c = _write(tmp_path / "c.csv", ["kind=isometric", f"preset={tmp_path / 'p.json'}"], ISO)
  line = _one_error_line(capsys, ["identify", c, "--fit", F0])
  assert "--preset" in line and "give --preset FILE" in line


# -- A constraint between fitted parameters ----------------------------------------------------

def test_a_constraint_the_solver_runs_into_is_reported_not_an_exit(tmp_path):
  # A 20-key fit exited 2 when a value the solver itself tried broke Q_th < Q_sat. Here the data
  # pull the threshold above the saturation (a torque linear in both, fitted directly): the fit
  # must end on the constraint, with no interval for either, and say so.
  from fesmj.config import RunConfig
  from fesmj.identify.fit import fit
  from fesmj.identify.recording import Recording
  t = np.arange(200) * 1e-3
  a, b = np.sin(7 * t), np.cos(3 * t)
  data = 14.0 * a + 9.0 * b + 0.01 * np.random.default_rng(3).standard_normal(t.size)
  rec = Recording(name="linear", time_s=t, current_q_ma=0 * t, current_h_ma=0 * t,
                  pulse_width_us=0 * t + 300, measured={"torque_nm": data}, kind="isometric",
                  noise_sd={"torque_nm": 0.01})

  def predict(_recording, config):
    stim = config.stimulation
    return {"torque_nm": stim.threshold_charge_uc * a + stim.saturation_charge_uc * b}
  keys = ["stim.threshold_charge_uc", "stim.saturation_charge_uc"]
  result = fit([rec], keys, lambda v: RunConfig.parse({k: repr(x) for k, x in v.items()}),
               predict)
  q_th, q_sat = result.estimates
  assert q_th.value <= q_sat.value and q_th.value == pytest.approx(q_sat.value, rel=1e-4)
  assert 6.0 < q_th.value < 14.0  # moved from its start towards the data, stopped at Q_sat
  for e in result.estimates:
    assert e.at_bound and e.ci95 is None and not e.identifiable
    assert any(w.startswith(f"{e.key}: against a constraint") for w in result.warnings)


# -- The intervals' level ----------------------------------------------------------------------

def test_the_interval_of_a_linear_model_is_the_textbook_95_percent_interval():
  # y = c0 + c1 x + noise, fitted through fit(): the exact least-squares covariance
  # s^2 (X^T X)^-1 and Student's t(0.975, m - 2), computed here with numpy alone.
  from scipy.stats import t as student_t

  from fesmj.config import RunConfig
  from fesmj.identify.fit import fit
  from fesmj.identify.recording import Recording
  m = 150
  x = np.linspace(0.0, 1.0, m)
  y = 42.0 + 900.0 * x + 2.5 * np.random.default_rng(9).standard_normal(m)
  rec = Recording(name="line", time_s=x + 1.0, current_q_ma=0 * x, current_h_ma=0 * x,
                  pulse_width_us=0 * x + 300, measured={"torque_nm": y}, kind="isometric",
                  noise_sd={"torque_nm": 2.0})
  keys = ["stim.contraction_rate_per_s", "quadriceps.max_force_n"]

  def predict(_recording, config):
    return {"torque_nm": config.stimulation.contraction_rate_per_s
            + config.plant.quadriceps.max_force_n * x}
  result = fit([rec], keys, lambda v: RunConfig.parse({k: repr(x) for k, x in v.items()}),
               predict, bounds={keys[0]: (0.0, 100.0), keys[1]: (1.0, 2000.0)})
  design = np.column_stack([np.ones(m), x])
  coef, *_ = np.linalg.lstsq(design, y, rcond=None)
  resid = y - design @ coef
  s2 = resid @ resid / (m - 2)
  half = student_t.ppf(0.975, m - 2) * np.sqrt(s2 * np.diag(np.linalg.inv(design.T @ design)))
  for e, c, h in zip(result.estimates, coef, half):
    # Measured: the value and the width (the finite-difference J of a linear model is exact)
    # within 1.2e-9.
    assert e.value == pytest.approx(c, rel=1e-7)
    assert (e.ci95[1] - e.ci95[0]) / 2 == pytest.approx(h, rel=1e-7), e.key


def test_the_interval_of_a_recording_is_95_percent_of_an_independent_jacobian(tmp_path, capsys):
  # The level on fesmj's own muscle: an isometric recording with the stated noise, its
  # Jacobian computed here by central differences of the model (not the fit's forward ones),
  # the 95 % half-width t(0.975, m - 2) sd from the residual's variance, and 1.96 sd from the
  # stated noise. A 99 % interval labelled 95 % is 31 % wider.
  from scipy.stats import norm
  from scipy.stats import t as student_t

  from fesmj.config import RunConfig
  from fesmj.identify.replay import predict
  from fesmj.identify.recording import read_recording
  path = _record(tmp_path, "emd", "emd.csv", "--seed", "11", "--duration-s", "0.6")
  out = _identify_json(capsys, str(path), "--fit", f"{F0},{UC}", *_bounds_args())
  values = {k: out["estimates"][k]["value"] for k in (F0, UC)}
  config = lambda v: RunConfig.parse({k: repr(x) for k, x in v.items()})  # noqa: E731
  rec = read_recording(path, config(values).stimulation)
  columns = []
  for key in (F0, UC):
    h = 1e-4 * values[key]
    up = predict(rec, config({**values, key: values[key] + h}))["torque_nm"]
    down = predict(rec, config({**values, key: values[key] - h}))["torque_nm"]
    columns.append((up - down) / (2 * h))
  jac = np.column_stack(columns)
  resid = predict(rec, config(values))["torque_nm"] - rec.measured["torque_nm"]
  m = resid.size
  inverse = np.linalg.inv(jac.T @ jac)
  from_residual = student_t.ppf(0.975, m - 2) * np.sqrt(resid @ resid / (m - 2)
                                                        * np.diag(inverse))
  stated = rec.noise_sd["torque_nm"]
  from_stated = norm.ppf(0.975) * stated * np.sqrt(np.diag(inverse))
  for key, independent, nominal in zip((F0, UC), from_residual, from_stated):
    low, high = out["estimates"][key]["ci95"]
    half = (high - low) / 2
    # Measured: within 1e-5 (forward against central differences).
    assert half == pytest.approx(independent, rel=1e-3), key
    # The residual's SD is the stated noise within chance: its relative SD is 1/sqrt(2m)
    # (2.9 % here), the band five of them (measured 1.7 %; t(0.975, 599) is 0.2 % above 1.96).
    assert half == pytest.approx(nominal, rel=5 / math.sqrt(2 * m)), key


@pytest.mark.slow
def test_slow_coverage_is_95_percent_and_the_width_is_the_spread_across_seeds(tmp_path):
  # 200 noise seeds of one isometric recording, F0 and U_c fitted: 400 intervals. Coverage of a
  # true 95 % interval is binomial, SD sqrt(0.95 * 0.05 / 400) = 1.1 %: the band 95 % +- 3.3 %
  # (3 SD) holds it but for 0.3 % of the seed sets, and excludes a 99 % interval labelled 95 %
  # (coverage 99 %, SD 0.5 %) in over 90 % of them; the seeds are fixed, so the verdict is too.
  # The half-width / 1.96 must match the SD of the estimates across seeds: the sample SD of 200
  # has a relative SD of 1/sqrt(2 * 199) = 5 %, so the band is +-15 % (3 SD); a 99 % width is
  # 31 % too wide. Measured on these seeds: coverage 97.25 %, width / spread 1.09 (F0) and 1.11
  # (U_c); on seeds 200-399, 94.5 %, 0.96 and 1.02 (chance, then). With the quantile of a 99 %
  # interval these seeds give a coverage of 100 % and ratios of 1.44 and 1.46: both fail.
  from fesmj.config import RunConfig
  from fesmj.identify.protocols import make_recording
  from fesmj.identify.recording import recording_bytes
  from fesmj.identify.report import identify
  seeds = range(200)
  estimates, halves, covered = [], [], 0
  for seed in seeds:
    config = RunConfig.parse({k: repr(v) for k, v in TRUTH.items()}, seed=seed)
    rec = make_recording("emd", config, duration_s=0.6, name=f"s{seed}.csv",
                         header={"preset": "paper"})
    path = tmp_path / f"s{seed}.csv"
    path.write_bytes(recording_bytes(rec))
    fit = identify([str(path)], [F0, UC], bounds=BOUNDS).fit
    assert fit.explains_recordings, seed
    estimates.append([e.value for e in fit.estimates])
    halves.append([(e.ci95[1] - e.ci95[0]) / 2 for e in fit.estimates])
    covered += sum(e.ci95[0] <= TRUTH[e.key] <= e.ci95[1] for e in fit.estimates)
  coverage = covered / (2 * len(seeds))
  assert 0.917 <= coverage <= 0.983, coverage
  spread = np.std(estimates, axis=0, ddof=1)
  width_sd = np.mean(halves, axis=0) / 1.96
  assert np.all(np.abs(width_sd / spread - 1) < 0.15), (width_sd, spread)
