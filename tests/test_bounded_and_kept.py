"""Issue 22, items 1 and 3: every size taken from input is bounded before anything is allocated,
and no command destroys what another wrote (a run folder, the file a run started from, a run's
series), also when SIGTERM or SIGINT stops it. Each case is one line and exit status 2 (130 or
143 for a signal), with no traceback."""

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from cli_errors import one_error_line

import fesmj
from fesmj.cli import main

ROOT = Path(__file__).resolve().parents[1]
# A short closed-loop run on the twin (about 0.1 s of wall time).
QUICK_RUN = ["run", "steps", "--controller", "pid", "--backend", "analytic", "--duration-s", "0.3"]


def _one_error_line(capsys, argv, status=2):
  """Its single stderr line: :func:`cli_errors.one_error_line`."""
  return one_error_line(capsys, argv, status)[0]


def _folder_bytes(folder):
  return {p.name: p.read_bytes() for p in sorted(Path(folder).iterdir())}


@pytest.fixture
def run_dir(tmp_path, capsys):
  out = tmp_path / "run"
  assert main(QUICK_RUN + ["--no-plots", "--out", str(out)]) == 0
  capsys.readouterr()
  return out


def _no_replay(monkeypatch):
  """Makes any replay or simulation of a recording fail the test: a bound that refuses must do
  so before one starts (and before its per-sample arrays are made)."""
  import fesmj.identify.replay as model
  import fesmj.identify.protocols as protocols

  def never(*args, **kwargs):
    raise AssertionError("the recording was replayed before its length was checked")
  monkeypatch.setattr(model, "_isometric_torque", never)
  monkeypatch.setattr(model, "_free_angle", never)
  monkeypatch.setattr(protocols, "_trains", never)
  monkeypatch.setattr(protocols, "_steps_run", never)


# -- Item 1: sizes from input are bounded before anything is allocated -------------------------

@pytest.mark.parametrize("argv, named", [
    (["pendulum", "--duration-s", "1e6"], "duration_s=1000000.0"),
    (["fatigue", "--duration-s", "1e4"], "duration_s=10000.0"),
    (["twitches", "--timestep-s", "1e-8"], "timestep_s=1e-08"),
    (["multisine", "--timestep-s", "0.05"], "timestep_s=0.05"),
    (["steps", "--timestep-s", "0.002"], "timestep_s=0.002"),
])
def test_record_lengths_are_bounded_before_the_recording_is_made(capsys, tmp_path, monkeypatch,
                                                                 argv, named):
  _no_replay(monkeypatch)
  target = tmp_path / "rec.csv"
  line = _one_error_line(capsys, ["record", argv[0], str(target), *argv[1:]])
  assert line.startswith(f"fesmj: error: {named} is not allowed"), line
  if argv[2] in ("0.05", "0.002"):
    assert f"sample period {'0.01' if argv[0] == 'multisine' else '0.001'} s" in line, line
  else:
    assert "2,000,000 physics steps" in line, line
  assert not target.exists()


def _isometric_recording(path, last_time_s):
  path.write_text(textwrap.dedent(f"""\
      # kind=isometric
      time_s,current_q_ma,current_h_ma,pulse_width_us,torque_nm
      0,0,0,300,0.1
      0.5,0,0,300,0.3
      {last_time_s},0,0,300,0.2
      """))
  return str(path)


@pytest.mark.parametrize("last_time_s, options, named", [
    ("1e5", [], "rec.csv time_s (last sample)=100000.0"),
    ("1", ["--timestep-s", "1e-8"], "timestep_s=1e-08"),
])
def test_identify_replay_is_bounded_before_it_is_made(capsys, tmp_path, monkeypatch, last_time_s,
                                                      options, named):
  _no_replay(monkeypatch)
  recording = _isometric_recording(tmp_path / "rec.csv", last_time_s)
  out = tmp_path / "new" / "fit"
  line = _one_error_line(capsys, ["identify", recording, "--fit", "quadriceps.max_force_n",
                                  *options, "--out", str(out)])
  assert line.startswith(f"fesmj: error: {named} is not allowed: at most 2,000,000 physics "
                         "steps"), line
  assert not (tmp_path / "new").exists()  # the folders it made are removed again


def test_isometric_train_inputs_are_bounded_before_the_arrays():
  from fesmj.plant.params import MuscleParams
  from fesmj.validation.isometric import train_inputs
  with pytest.raises(fesmj.InputError, match="2,000,000 physics steps"):
    train_inputs(fesmj.StimulationParams(), MuscleParams(), current_ma=47.0, trains=[(0.1, 0.9)],
                 duration_s=3.5e3, timestep_s=1e-4)


def test_a_recording_is_bounded_in_lines_and_bytes_before_it_is_parsed(capsys, tmp_path,
                                                                      monkeypatch):
  from fesmj.identify import recording as rec
  monkeypatch.setattr(rec, "MAX_RECORDING_ROWS", 5)
  monkeypatch.setattr(rec, "MAX_RECORDING_BYTES", 400)
  path = tmp_path / "rec.csv"
  _isometric_recording(path, "1")  # 5 lines: read (the fit itself is not what is tested here)
  assert len(rec.read_recording(path, fesmj.StimulationParams()).time_s) == 3
  # A sixth line is refused before any line is parsed: the row after it is not a number.
  path.write_text(path.read_text() + "not,a,row\n")
  out = tmp_path / "fit"
  line = _one_error_line(capsys, ["identify", str(path), "--fit", "quadriceps.max_force_n",
                                  "--out", str(out)])
  assert line.startswith("fesmj: error: rec.csv rows='6 lines' is not allowed: at most 5 "
                         "lines, header included"), line
  # A file over the byte bound is refused before it is read.
  path.write_text("# note.pad=" + "x" * 400 + "\n")
  line = _one_error_line(capsys, ["identify", str(path), "--fit", "quadriceps.max_force_n",
                                  "--out", str(out)])
  assert line.startswith("fesmj: error: rec.csv size='412 bytes' is not allowed: at most 400 "
                         "bytes"), line
  assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.csv"]


def test_reference_rows_are_bounded_while_the_file_is_read(capsys, tmp_path, monkeypatch):
  from fesmj.scenarios import references
  monkeypatch.setattr(references, "MAX_REFERENCE_ROWS", 4)
  path = tmp_path / "ref.csv"
  path.write_text("time_s,angle_deg\n0,90\n0.2,95\n0.4,100\n0.6,96\n")
  assert references.load_reference_csv(path).duration_s == pytest.approx(0.6)  # 4 rows: kept
  # A fifth row is refused as it is read: the line after it, not a number, is never reached.
  path.write_text("time_s,angle_deg\n0,90\n0.2,95\n0.4,100\n0.6,96\n0.8,93\nnot,numbers\n")
  line = _one_error_line(capsys, ["run", "--reference", str(path), "--controller", "pid",
                                  "--backend", "analytic", "--out", str(tmp_path / "out")])
  assert line.startswith(f"fesmj: error: --reference {path}: rows='over 4 (line 6)' is not "
                         "allowed: at most 4 rows after the header"), line
  assert sorted(p.name for p in tmp_path.iterdir()) == ["ref.csv"]


@pytest.mark.parametrize("setting, named, bound", [
    ("opt.step_s=1e-9", "opt.step_s=1e-09", "150,000 RK4 nodes"),
    ("opt.period_s=1e-4", "opt.period_s=0.0001", "200,000 decision variables"),
])
def test_optimal_problem_size_is_bounded_before_it_is_built(capsys, tmp_path, monkeypatch,
                                                            setting, named, bound):
  pytest.importorskip("casadi")
  from fesmj.optimal.problem import MAX_NODES, MAX_VARIABLES, ShootingProblem
  assert (MAX_NODES, MAX_VARIABLES) == (150_000, 200_000)

  def never(self, *args, **kwargs):
    raise AssertionError("the problem was built before its size was checked")
  monkeypatch.setattr(ShootingProblem, "_build", never)
  out = tmp_path / "opt"
  line = _one_error_line(capsys, ["optimal", "--set", setting, "--out", str(out)])
  assert line.startswith(f"fesmj: error: {named} is not allowed: at most {bound}"), line
  assert not out.exists()


# -- Item 3: nothing written is destroyed by another command ---------------------------------

@pytest.mark.parametrize("command", [
    ["identify", "@rec", "--fit", "quadriceps.max_force_n"],
    ["validate", "--only", "emd"],
])
@pytest.mark.parametrize("through_link", [False, True])
def test_identify_and_validate_refuse_a_run_folder_untouched(capsys, run_dir, tmp_path, command,
                                                             through_link):
  before = _folder_bytes(run_dir)
  recording = _isometric_recording(tmp_path / "rec.csv", "1")
  command = [recording if a == "@rec" else a for a in command]
  out = run_dir
  if through_link:
    out = tmp_path / "link"
    out.symlink_to(run_dir, target_is_directory=True)
  line = _one_error_line(capsys, command + ["--out", str(out)])
  assert f"--out='{out}' is not allowed" in line, line
  assert "it holds a fesmj run result: config.json, metrics.json, timeseries.csv" \
      in line, line
  assert _folder_bytes(run_dir) == before


def test_a_run_and_a_compare_never_replace_each_others_result(capsys, run_dir, tmp_path):
  compared = tmp_path / "compared"
  assert main(["compare", "ramp", "--duration-s", "0.15", "--no-adaptive", "--no-plots",
               "--out", str(compared)]) == 0
  capsys.readouterr()
  run_files, compare_files = _folder_bytes(run_dir), _folder_bytes(compared)
  line = _one_error_line(capsys, QUICK_RUN + ["--out", str(compared)])
  assert "it holds a fesmj compare result: comparison.csv, config.json" in line, line
  line = _one_error_line(capsys, ["compare", "ramp", "--duration-s", "0.15", "--no-adaptive",
                                  "--out", str(run_dir)])
  assert "it holds a fesmj run result: config.json, timeseries.csv" in line, line
  assert _folder_bytes(run_dir) == run_files and _folder_bytes(compared) == compare_files


def test_a_run_refuses_an_identify_folder_and_the_folder_of_its_own_config(capsys, run_dir,
                                                                           tmp_path):
  fitted = tmp_path / "fitted"
  fitted.mkdir()
  preset = {"command": ["fesmj", "identify", "rec.csv"], "base": "paper", "settings": {}}
  (fitted / "preset.json").write_text(json.dumps(preset))
  (fitted / "report.json").write_text(json.dumps({"command": ["fesmj", "identify"]}))
  identify_files = _folder_bytes(fitted)
  line = _one_error_line(capsys, QUICK_RUN + ["--preset", str(fitted / "preset.json"),
                                              "--out", str(fitted)])
  assert "--preset" in line and "which this command reads" in line, line
  assert _folder_bytes(fitted) == identify_files
  line = _one_error_line(capsys, QUICK_RUN + ["--out", str(fitted)])  # what the folder holds
  assert "it holds a fesmj identify result: preset.json, report.json" in line, line
  run_files = _folder_bytes(run_dir)
  line = _one_error_line(capsys, ["run", "--config", str(run_dir / "config.json"),
                                  "--out", str(run_dir)])
  assert f"a folder apart from --config {run_dir / 'config.json'}" in line, line
  assert _folder_bytes(run_dir) == run_files


def test_render_refuses_another_results_folder_and_the_runs_own_files(capsys, run_dir,
                                                                      tmp_path):
  other = tmp_path / "other"
  assert main(QUICK_RUN + ["--no-plots", "--duration-s", "0.2", "--out", str(other)]) == 0
  capsys.readouterr()
  before, other_before = _folder_bytes(run_dir), _folder_bytes(other)
  line = _one_error_line(capsys, ["render", str(run_dir), "--out", str(other / "video.mp4")])
  assert line.startswith(f"fesmj: error: --out='{other / 'video.mp4'}' is not allowed: a file "
                         f"outside {other}, which holds a fesmj run result"), line
  line = _one_error_line(capsys, ["render", str(run_dir), "--still", "0.1",
                                  "--out", str(other / "run.png")])
  assert f"a file outside {other}, which holds a fesmj run result" in line, line
  line = _one_error_line(capsys, ["render", str(run_dir), "--still", "0.1",
                                  "--out", str(run_dir / "timeseries.csv")])
  assert "a file other than the rendered run's own timeseries.csv" in line, line
  assert _folder_bytes(run_dir) == before and _folder_bytes(other) == other_before


def test_render_takes_the_lock_of_the_folder_it_writes_into(capsys, run_dir, tmp_path):
  target = tmp_path / "videos"
  holder = subprocess.Popen(
      [sys.executable, "-c", "import sys\nfrom fesmj.outputs.folder import claimed\n"
       f"with claimed({str(target)!r}):\n  print('held', flush=True)\n  sys.stdin.read()"],
      env=dict(os.environ, PYTHONPATH=str(ROOT)), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
      text=True)
  try:
    assert holder.stdout.readline() == "held\n"
    line = _one_error_line(capsys, ["render", str(run_dir), "--out", str(target / "a.mp4")])
    assert line.startswith(f"fesmj: error: --out='{target}' is not allowed") and \
        "another fesmj run, compare, sweep or render holds it now" in line, line
  finally:
    holder.communicate("", timeout=60)
  assert list(target.iterdir()) == []


def test_record_overwrites_no_file_it_did_not_write(capsys, run_dir, tmp_path, monkeypatch):
  _no_replay(monkeypatch)
  before = _folder_bytes(run_dir)
  line = _one_error_line(capsys, ["record", "emd", str(run_dir / "timeseries.csv")])
  assert "which holds a fesmj run result" in line, line
  line = _one_error_line(capsys, ["record", "emd", str(run_dir / "new.csv")])
  assert "fesmj record writes nothing into another command's result" in line, line
  assert _folder_bytes(run_dir) == before
  mine = tmp_path / "mine.csv"
  mine.write_text("time_s,angle_deg\n0,90\n")
  line = _one_error_line(capsys, ["record", "emd", str(mine)])
  assert line.startswith(f"fesmj: error: FILE.csv='{mine}' is not allowed: a new file, or a "
                         "recording fesmj record wrote"), line
  assert mine.read_text() == "time_s,angle_deg\n0,90\n"


def test_record_replaces_a_recording_it_wrote(capsys, tmp_path, monkeypatch):
  import numpy as np

  import fesmj.identify.protocols as protocols
  from fesmj.identify.recording import Recording

  def tiny(protocol, config, **kwargs):
    t = np.array([0.0, 0.001, 0.002])
    return Recording(name="rec.csv", time_s=t, current_q_ma=np.zeros(3),
                     current_h_ma=np.zeros(3), pulse_width_us=np.full(3, 300.0),
                     measured={"torque_nm": np.array([0.1, 0.2, 0.3 + config.seed])},
                     kind="isometric",
                     initial_angle_deg=90.0, knee_angle_deg=90.0,
                     header={"protocol": protocol, **kwargs["header"]})
  monkeypatch.setattr(protocols, "make_recording", tiny)
  target = tmp_path / "rec.csv"
  assert main(["record", "emd", str(target)]) == 0
  first = target.read_bytes()
  # The command it was given (not the interpreter's sys.argv: here pytest's)
  command = f"# command=fesmj record emd {target}\n".encode()
  assert command in first
  assert main(["record", "emd", str(target), "--seed", "3"]) == 0  # its own file: replaced
  capsys.readouterr()
  assert target.read_bytes() == first.replace(b"0.002,0,0,300,0.3\n", b"0.002,0,0,300,3.3\n"
                                              ).replace(command, command[:-1] + b" --seed 3\n")


def test_a_new_result_replaces_the_old_only_once_complete(tmp_path):
  from fesmj.outputs.folder import write_result
  out = tmp_path / "out"
  old = [("report.json", lambda f: f.write(b'{"command": ["fesmj", "identify", "old"]}')),
         ("preset.json", lambda f: f.write(b'{"command": ["fesmj", "identify", "old"]}'))]
  write_result(out, old)
  before = _folder_bytes(out)

  def interrupted(f):
    f.write(b"half")
    raise KeyboardInterrupt
  with pytest.raises(KeyboardInterrupt):
    write_result(out, [("report.json", lambda f: f.write(b'{"command": ["fesmj", "x"]}')),
                       ("fit.png", interrupted),
                       ("preset.json", lambda f: f.write(b"{}"))])
  assert _folder_bytes(out) == before  # the old result whole, no temporary file left


def test_a_rerun_removes_the_part_files_a_killed_run_left(capsys, run_dir):
  stale = run_dir / ".metrics.json.k1ll3d.part"
  stale.write_bytes(b"half of a metrics.json")
  kept = run_dir / ".video.partial.mp4"  # a render's name: not a result file's temporary
  kept.write_bytes(b"a render's")
  assert main(QUICK_RUN + ["--no-plots", "--duration-s", "0.25", "--out", str(run_dir)]) == 0
  capsys.readouterr()
  assert sorted(p.name for p in run_dir.iterdir()) == [
      ".video.partial.mp4", "config.json", "metrics.json", "timeseries.csv"]


def test_run_restores_the_signal_handlers_it_had(capsys, tmp_path):
  def mine(signum, frame):
    del signum, frame
  previous = signal.signal(signal.SIGTERM, mine)
  try:
    assert main(QUICK_RUN + ["--no-plots", "--out", str(tmp_path / "a")]) == 0
    assert signal.getsignal(signal.SIGTERM) is mine
  finally:
    signal.signal(signal.SIGTERM, previous)
  capsys.readouterr()


# -- SIGTERM and SIGINT in run and optimal (a fresh process each) ---------------------------

def _stopped(tmp_path, argv, pause, signum):
  """Runs ``fesmj argv`` in a fresh process in which ``pause`` (module, name) prints 'paused'
  and sleeps; sends ``signum`` once it has paused; returns the finished process."""
  module, name = pause
  code = textwrap.dedent(f"""\
      import sys, time
      import {module} as where
      def paused(*args, **kwargs):
        print("paused", flush=True)
        time.sleep(120)
      where.{name} = paused
      from fesmj.cli import main
      sys.exit(main({argv!r}))
      """)
  child = subprocess.Popen([sys.executable, "-c", code], env=dict(os.environ, PYTHONPATH=str(ROOT)),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           cwd=tmp_path)
  try:
    for line in child.stdout:  # (a run prints its summary before it writes)
      if line == "paused\n":
        break
    child.send_signal(signum)
    out, err = child.communicate(timeout=60)
  finally:
    if child.poll() is None:
      child.kill()
  return child.returncode, err


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_while_a_run_computes_leaves_no_folder_it_made(tmp_path, signum):
  out = tmp_path / "new" / "run"
  status, err = _stopped(tmp_path, QUICK_RUN + ["--out", str(out)],
                         ("fesmj.tracking", "run_tracking"), signum)
  name = signal.Signals(signum).name
  assert status == 128 + signum and err.strip().splitlines() == [
      f"fesmj: interrupted ({name}); nothing written, {out} is as it was"], err
  assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.slow
def test_sigterm_while_a_run_rewrites_a_folder_keeps_the_complete_old_run(tmp_path, run_dir):
  before = _folder_bytes(run_dir)
  status, err = _stopped(tmp_path, QUICK_RUN + ["--duration-s", "0.2", "--out", str(run_dir)],
                         ("fesmj.outputs.run_files", "plot_run"), signal.SIGTERM)
  assert status == 143 and err.strip().splitlines()[-1] == (
      f"fesmj: interrupted (SIGTERM); {run_dir} holds no half result"), err
  assert "Traceback" not in err
  assert _folder_bytes(run_dir) == before  # the old run whole, and no .part file beside it


@pytest.mark.slow
def test_sigterm_while_optimal_computes_leaves_no_folder_it_made(tmp_path):
  pytest.importorskip("casadi")
  out = tmp_path / "opt"
  status, err = _stopped(tmp_path, ["optimal", "--out", str(out)],
                         ("fesmj.physical_limit", "optimal_run"), signal.SIGTERM)
  assert status == 143 and err.strip().splitlines() == [
      f"fesmj: interrupted (SIGTERM); nothing written, {out} is as it was"], err
  assert not out.exists()
