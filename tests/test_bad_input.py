"""The bad-input campaign of issue 9 (all but the sweep cases): each case gives one line and the
documented exit status, no traceback, no half or mixed output folder, and loses no result that
was already computed."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from cli_errors import one_error_line
from scipy.interpolate import CubicSpline

import fesmj
from fesmj.cli import main
from fesmj.scenarios.references import TabulatedReference, load_reference_csv
from fesmj.render import MAX_FRAMES, frame_count
from fesmj.loop.simulate import MAX_PHYSICS_STEPS, steps_for

ROOT = Path(__file__).resolve().parents[1]
# A short closed-loop run on the twin (about 0.1 s of wall time).
QUICK_RUN = ["run", "steps", "--controller", "pid", "--backend", "analytic", "--duration-s", "0.3"]


def _one_error_line(capsys, argv, status=2):
  """(its single stderr line, its stdout): :func:`cli_errors.one_error_line`."""
  return one_error_line(capsys, argv, status)


def _csv(path, text):
  path.write_text(textwrap.dedent(text).lstrip("\n"))
  return str(path)


def _files(folder):
  return sorted(p.name for p in Path(folder).iterdir())


def _command(args, **kwargs):
  """The fesmj command in a fresh process (``python -m fesmj``) from this checkout."""
  env = dict(os.environ, PYTHONPATH=str(ROOT))
  return subprocess.run([sys.executable, "-m", "fesmj", *args], env=env, capture_output=True,
                        text=True, timeout=300, **kwargs)


# -- Lengths computed from input are bounded before anything is allocated ---------------------

def test_step_cap_is_exact_at_its_limit():
  assert MAX_PHYSICS_STEPS == 2_000_000
  assert steps_for(200.0, 1e-4) == MAX_PHYSICS_STEPS  # 200 s at the default step: allowed
  with pytest.raises(fesmj.InputError) as info:
    steps_for(200.0002, 1e-4)  # two steps more
  assert info.value.field == "duration_s" and "2,000,000 physics steps" in info.value.allowed


@pytest.mark.parametrize("argv, field", [
    (["run", "--timestep-s", "1e-12"], "timestep_s=1e-12"),
    (["run", "--duration-s", "1e9"], "duration_s=1000000000.0"),
    (["run", "--set", "scenario.duration_s=3e8"], "scenario.duration_s='3e8'"),
    (["run", "gait", "--set", "scenario.time_scale=7e5"], "scenario.time_scale='7e5'"),
    (["run", "--reference", "@long"], "long.csv: time_s (line 3)=1000000000.0"),
    (["compare", "--duration-s", "2e9"], "duration_s=2000000000.0"),
    (["compare", "--timestep-s", "3e-12"], "timestep_s=3e-12"),
])
def test_huge_step_counts_are_one_line_before_simulating(capsys, tmp_path, argv, field):
  # Each of these asked numpy for TiB of rows before; now the cap stops them at once.
  long_csv = _csv(tmp_path / "long.csv", """
      time_s,angle_deg
      0,90
      1e9,95
      """)
  argv = [long_csv if a == "@long" else a for a in argv]
  line, out = _one_error_line(capsys, argv + ["--out", str(tmp_path / "out")])
  assert field in line and "at most 2,000,000 physics steps" in line, line
  assert out == "" and not (tmp_path / "out").exists()  # the folder it made is removed


def test_library_run_longer_than_the_cap_is_refused(paper_plant, stim):
  source = fesmj.open_loop(lambda t: fesmj.StimulationCommand(12.0, 0.0, 250.0))
  with pytest.raises(fesmj.InputError) as info:
    fesmj.simulate(paper_plant, stim, source, duration_s=4e5, backend="analytic")
  assert info.value.field == "duration_s" and info.value.value == 4e5


def test_frame_cap_is_exact_at_its_limit():
  assert MAX_FRAMES == 100_000
  assert frame_count(MAX_FRAMES / 25.0, 25.0) == MAX_FRAMES
  with pytest.raises(fesmj.InputError) as info:
    frame_count(MAX_FRAMES / 25.0 + 0.1, 25.0)  # 2.5 frames more
  assert info.value.field == "--fps"
  with pytest.raises(fesmj.InputError) as info:
    frame_count(12.0, 30.0, speed=1e-3)  # 360 000 frames: slow motion is the cause
  assert info.value.field == "--speed" and info.value.value == 1e-3


@pytest.fixture
def run_dir(tmp_path, capsys):
  out = tmp_path / "run"
  assert main(QUICK_RUN + ["--no-plots", "--out", str(out)]) == 0
  capsys.readouterr()
  return out


@pytest.mark.parametrize("argv, field", [
    (["@run", "--fps", "1e9"], "--fps=1000000000.0"),
    (["@run", "--speed", "1e-9"], "--speed=1e-09"),
    (["steps", "--speed", "2e-9"], "--speed=2e-09"),  # a scenario: refused before running it
])
def test_huge_frame_counts_are_one_line_before_rendering(capsys, run_dir, argv, field):
  before = _files(run_dir)
  argv = [str(run_dir) if a == "@run" else a for a in argv]
  line, out = _one_error_line(capsys, ["render", *argv])
  assert field in line and "at most 100,000 video frames" in line, line
  assert _files(run_dir) == before and out == ""


# -- MuJoCo's compile errors name the field -----------------------------------------------------

@pytest.mark.parametrize("overrides, field, value", [
    ({"body.mass_kg": "1e-16"}, "body.mass_kg", 1e-16),
    ({"body.mass_kg": "3e-20", "body.inertia_kgm2": "7e-21", "joint.damping_nms": "0.4"},
     "body.mass_kg, body.inertia_kgm2", (3e-20, 7e-21)),
])
def test_mujoco_compile_error_names_the_override(overrides, field, value):
  with pytest.raises(fesmj.InputError) as info:
    fesmj.load_plant("paper", overrides)
  assert info.value.field == field and info.value.value == value
  assert "mjMINVAL" in info.value.allowed and "shank" in info.value.allowed


def test_tiny_mass_on_the_command_line_is_one_line(capsys):
  line, _ = _one_error_line(capsys, ["compare", "--set", "body.mass_kg=2e-16", "--duration-s",
                                     "0.1"])
  assert line.startswith("fesmj: error: body.mass_kg=2e-16 is not allowed: a value MuJoCo can "
                         "compile"), line


# -- Writing outputs: a full disk or a folder in the way is one line; the metrics stay ---------

@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_disk_full_while_writing_keeps_the_printed_metrics_and_no_half_folder(capsys, tmp_path,
                                                                               monkeypatch):
  from fesmj.outputs import files
  real_mkstemp = files.tempfile.mkstemp

  def mkstemp(*args, prefix="", **kwargs):  # run.png goes to /dev/full: the kernel's ENOSPC
    if prefix.startswith(".run.png."):
      return os.open("/dev/full", os.O_WRONLY), str(tmp_path / "never-created.part")
    return real_mkstemp(*args, prefix=prefix, **kwargs)

  monkeypatch.setattr(files.tempfile, "mkstemp", mkstemp)
  out = tmp_path / "out"
  line, printed = _one_error_line(capsys, QUICK_RUN + ["--json", "--out", str(out)])
  assert "run.png" in line and "No space left on device" in line, line
  metrics = json.loads(printed)  # printed before the write failed, and kept
  assert metrics["controller"] == "pid" and metrics["duration_s"] == pytest.approx(0.3)
  # The CSV and config written before run.png were removed, and the folder the run made.
  assert not out.exists()


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_disk_full_while_keeping_a_failed_run_still_reports_the_failure(capsys, tmp_path,
                                                                         monkeypatch):
  from fesmj.outputs import files
  real_mkstemp = files.tempfile.mkstemp

  def mkstemp(*args, prefix="", **kwargs):
    if prefix.startswith(".failed.json."):
      return os.open("/dev/full", os.O_WRONLY), str(tmp_path / "never-created.part")
    return real_mkstemp(*args, prefix=prefix, **kwargs)

  monkeypatch.setattr(files.tempfile, "mkstemp", mkstemp)
  out = tmp_path / "out"
  # The twin has no joint limit: Kp = 20 (5x the default) overshoots past 150 deg and fails.
  status = main(["run", "steps", "--controller", "pid", "--set", "ctrl.proportional=20",
                 "--backend", "analytic", "--duration-s", "4", "--out", str(out)])
  err = capsys.readouterr().err.strip().splitlines()
  assert status == 3 and len(err) == 2, err
  assert "failed.json" in err[0] and "No space left on device" in err[0]
  assert err[1].startswith("fesmj: simulation failed: knee angle")
  assert not out.exists()


def test_a_folder_in_the_way_of_an_output_file_is_one_line(capsys, tmp_path, monkeypatch):
  out = tmp_path / "out"
  (out / "metrics.json").mkdir(parents=True)
  line, printed = _one_error_line(capsys, QUICK_RUN + ["--out", str(out)])
  assert "metrics.json" in line and "a folder or link" in line and printed == ""
  # The same appearing while the result is written (after the folder was checked).
  (out / "metrics.json").rmdir()
  from fesmj.outputs import folder as output_folder
  real_clear = output_folder.clear

  def clear_then_block(folder):
    real_clear(folder)
    (folder / "run.png").mkdir()

  monkeypatch.setattr(output_folder, "clear", clear_then_block)
  line, printed = _one_error_line(capsys, QUICK_RUN + ["--json", "--out", str(out)])
  assert "run.png" in line and "Is a directory" in line, line
  assert json.loads(printed)["controller"] == "pid"
  assert _files(out) == ["run.png"]


# -- Output folders: one result, never two mixed, never a user's file deleted -----------------

def test_a_rerun_removes_every_file_of_the_earlier_result(capsys, tmp_path):
  out = tmp_path / "out"
  assert main(["compare", "ramp", "--duration-s", "0.2", "--no-adaptive", "--out", str(out)]) == 0
  assert _files(out) == ["comparison.csv", "comparison.png", "config.json", "metrics.json"]
  assert main(["compare", "ramp", "--duration-s", "0.1", "--no-adaptive", "--no-plots",
               "--out", str(out)]) == 0
  assert _files(out) == ["comparison.csv", "config.json", "metrics.json"]  # no stale figure
  out = tmp_path / "run"  # (a run into the compare folder is refused: tests/test_bounded_and_kept)
  assert main(QUICK_RUN + ["--out", str(out)]) == 0
  assert _files(out) == ["config.json", "metrics.json", "run.png", "timeseries.csv"]
  (out / "video.mp4").write_bytes(b"stale video of the earlier run")
  assert main(QUICK_RUN + ["--no-plots", "--out", str(out)]) == 0
  capsys.readouterr()
  assert _files(out) == ["config.json", "metrics.json", "timeseries.csv"]  # no stale run.png


@pytest.mark.parametrize("name, content", [
    ("notes.txt", "my notes"),
    ("config.json", '{"my": "settings"}'),  # a fesmj name, but not written by fesmj
    ("run.png", "a picture"),  # a fesmj name, and nothing in the folder says fesmj wrote it
])
def test_a_folder_with_files_fesmj_did_not_write_is_refused_untouched(capsys, tmp_path, name,
                                                                      content):
  out = tmp_path / "mine"
  out.mkdir()
  (out / name).write_text(content)
  line, printed = _one_error_line(capsys, QUICK_RUN + ["--out", str(out)])
  assert line.startswith(f"fesmj: error: --out='{out}' is not allowed") and name in line, line
  assert "deletes nothing it did not write" in line and printed == ""
  assert _files(out) == [name] and (out / name).read_text() == content


def test_a_folder_another_fesmj_is_writing_is_refused(capsys, tmp_path):
  out = tmp_path / "shared"
  holder = subprocess.Popen(
      [sys.executable, "-c", "import sys\nfrom fesmj.outputs.folder import claimed\n"
       f"with claimed({str(out)!r}):\n  print('held', flush=True)\n  sys.stdin.read()"],
      env=dict(os.environ, PYTHONPATH=str(ROOT)), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
      text=True)
  try:
    assert holder.stdout.readline() == "held\n"
    line, printed = _one_error_line(capsys, QUICK_RUN + ["--out", str(out)])
    assert "another fesmj run, compare, sweep or render holds it now" in line and printed == ""
    assert _files(out) == []
  finally:
    holder.communicate("", timeout=60)
  assert main(QUICK_RUN + ["--out", str(out)]) == 0  # free again once the holder is done
  capsys.readouterr()
  assert _files(out) == ["config.json", "metrics.json", "run.png", "timeseries.csv"]


@pytest.mark.parametrize("command", [QUICK_RUN, ["compare", "ramp", "--duration-s", "0.2"]])
def test_empty_out_is_refused(capsys, tmp_path, monkeypatch, command):
  monkeypatch.chdir(tmp_path)
  line, _ = _one_error_line(capsys, command + ["--out", ""])
  assert "--out='' is not allowed" in line and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, field", [
    (["run", "--timestep-s", "1e-12"], "timestep_s=1e-12"),
    (QUICK_RUN + ["--duration-s", "1e9"], "duration_s=1000000000.0"),
    (["run", "--reference", "@long"], "long.csv: time_s (line 3)=1000000000.0"),
    (["compare", "--set", "body.mass_kg=2e-16", "--duration-s", "0.1"], "body.mass_kg=2e-16"),
])
def test_a_failing_command_removes_the_empty_folders_it_made_and_no_other(capsys, tmp_path, argv,
                                                                          field):
  long_csv = _csv(tmp_path / "long.csv", """
      time_s,angle_deg
      0,90
      1e9,95
      """)
  argv = [long_csv if a == "@long" else a for a in argv]
  made = tmp_path / "new" / "deeper" / "out"  # three folders the command creates
  line, _ = _one_error_line(capsys, argv + ["--out", str(made)])
  assert field in line, line
  assert _files(tmp_path) == ["long.csv"]  # all three removed again
  existing = tmp_path / "mine"
  existing.mkdir()
  line, _ = _one_error_line(capsys, argv + ["--out", str(existing / "out")])
  assert field in line and _files(existing) == []  # the folder that was there stays
  line, _ = _one_error_line(capsys, argv + ["--out", str(existing)])
  assert existing.is_dir() and _files(existing) == []


def test_a_folder_lock_is_handed_to_a_child_fesmj_and_to_no_other_process(tmp_path):
  """The OSMesa fallback reruns fesmj render in a child while the parent holds the run folder
  (fesmj render RUN_DIR, fesmj run --video): the child gets the parent's lock, a stranger is
  refused."""
  from fesmj.outputs.folder import claimed, lock_handover
  out = tmp_path / "held"
  code = ("import sys\nfrom fesmj.errors import InputError\n"
          "from fesmj.outputs.folder import claimed\ntry:\n"
          f"  with claimed({str(out)!r}):\n    print('claimed')\n"
          "except InputError as err:\n  print(err)\n")
  env = dict(os.environ, PYTHONPATH=str(ROOT))
  with claimed(out):
    entries, fds = lock_handover()
    assert len(fds) == 1
    child = subprocess.run([sys.executable, "-c", code], env={**env, **entries}, pass_fds=fds,
                           capture_output=True, text=True, timeout=120)
    stranger = subprocess.run([sys.executable, "-c", code], env={**env, **entries},
                              capture_output=True, text=True, timeout=120)
  assert child.stdout == "claimed\n", child.stderr
  assert "another fesmj run, compare, sweep or render holds it now" in stranger.stdout, \
      stranger.stderr
  assert lock_handover() == ({}, ())  # nothing held once the block is left


def test_render_holds_the_run_folder_so_no_run_replaces_it_meanwhile(capsys, run_dir,
                                                                      monkeypatch):
  """A run into the folder while fesmj render makes its video is refused (else the old run's
  video would land beside the new run's files); a render while a run holds it is refused."""
  import fesmj.render
  before = {name: (run_dir / name).read_bytes() for name in _files(run_dir)}
  seen = {}

  def render_while_a_run_asks_for_the_folder(series, out, options, progress=None):
    seen["run"] = _command(QUICK_RUN + ["--duration-s", "0.2", "--out", str(run_dir)])
    Path(out).write_bytes(b"the video of the run that was read")
    return fesmj.render.VideoReport(path=Path(out), frames=9, fps=30.0, frame_shape=(16, 16),
                                    wall_s=0.0, peak_rss_mb=0.0, gl_backend="test")

  monkeypatch.setattr(fesmj.render, "render_video", render_while_a_run_asks_for_the_folder)
  monkeypatch.setattr("fesmj.cli.render.gl_fallback", lambda argv: None)
  assert main(["render", str(run_dir)]) == 0
  capsys.readouterr()
  assert seen["run"].returncode == 2, seen["run"].stderr
  assert "another fesmj run, compare, sweep or render holds it now" in seen["run"].stderr
  assert {name: (run_dir / name).read_bytes() for name in before} == before  # the run it read
  holder = subprocess.Popen(
      [sys.executable, "-c", "import sys\nfrom fesmj.outputs.folder import claimed\n"
       f"with claimed({str(run_dir)!r}):\n  print('held', flush=True)\n  sys.stdin.read()"],
      env=dict(os.environ, PYTHONPATH=str(ROOT)), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
      text=True)
  try:
    assert holder.stdout.readline() == "held\n"
    line, _ = _one_error_line(capsys, ["render", str(run_dir)])
    assert line.startswith(f"fesmj: error: run folder='{run_dir}' is not allowed") and \
        "another fesmj run, compare, sweep or render holds it now" in line, line
  finally:
    holder.communicate("", timeout=60)


def test_render_refuses_an_incomplete_run_folder(capsys, run_dir, tmp_path):
  failed = tmp_path / "failed"
  failed.mkdir()
  (failed / "failed.json").write_text("{}")
  (failed / "timeseries.partial.csv").write_text("time_s\n0\n")
  line, _ = _one_error_line(capsys, ["render", str(failed)])
  assert "missing timeseries.csv and metrics.json" in line and "failed.json" in line, line
  # A time series cut short of the run's 0.3 s.
  lines = (run_dir / "timeseries.csv").read_text().splitlines()
  (run_dir / "timeseries.csv").write_text("\n".join(lines[:151]) + "\n")  # to 0.149 s
  line, _ = _one_error_line(capsys, ["render", str(run_dir)])
  assert "ends at 0.149 s" in line and "end of the run, 0.3 s" in line, line
  # Only the header: numpy's "no data" warning must not leak into the error, which names the
  # file and its row count (the columns are fine).
  (run_dir / "timeseries.csv").write_text(lines[0] + "\n")
  line, _ = _one_error_line(capsys, ["render", str(run_dir)])
  assert f"{run_dir / 'timeseries.csv'}='0 data rows' is not allowed" in line, line
  assert "at least 2 rows" in line and "angle_ref_deg" not in line, line
  (run_dir / "timeseries.csv").write_text("\n".join(lines[:2]) + "\n")
  line, _ = _one_error_line(capsys, ["render", str(run_dir)])
  assert "='1 data row' is not allowed" in line, line


def test_render_refuses_a_time_series_with_nan_naming_file_column_and_line(capsys, run_dir):
  path = run_dir / "timeseries.csv"
  lines = path.read_text().splitlines()
  header = lines[0].split(",")
  column = header.index("angle_deg")
  for k in range(100, 145):  # 45 rows, from file line 101, with the angle set to nan
    cells = lines[k].split(",")
    cells[column] = "nan"
    lines[k] = ",".join(cells)
  lines.insert(50, "")  # a blank line before them: it is no row, but it is a line of the file
  path.write_text("\n".join(lines) + "\n")
  line, out = _one_error_line(capsys, ["render", str(run_dir)])
  assert line.startswith(f"fesmj: error: {path}: angle_deg (line 102)=nan is not allowed"), line
  assert "45 of 301 rows" in line and out == "", line
  assert "video.mp4" not in _files(run_dir)


def test_render_names_the_input_that_made_the_run_too_long(capsys, tmp_path):
  line, _ = _one_error_line(capsys, ["render", "steps", "--duration-s", "1e9"])
  assert line.startswith("fesmj: error: duration_s=1000000000.0 is not allowed"), line
  assert "--fps" not in line, line
  # The frame cap names the length when the run alone is too long at the default 30 fps and
  # speed 1, and the option that exceeds its default by more otherwise.
  with pytest.raises(fesmj.InputError) as info:
    frame_count(5e4, 30.0, length=("run folder", "long"))
  assert (info.value.field, info.value.value) == ("run folder", "long")
  assert "a shorter run, or --speed >= 15 or --fps <= 2" in info.value.allowed
  with pytest.raises(fesmj.InputError) as info:
    frame_count(4e3, 3e3, length=("run folder", "long"))  # 1.2x too long, but 100x the fps
  assert info.value.field == "--fps"
  with pytest.raises(fesmj.InputError) as info:
    frame_count(4e3, 30.0, 0.5, length=("duration_s", 4e3))  # 1.2x too long, 2x slow motion
  assert info.value.field == "--speed"


# -- Reference CSVs -----------------------------------------------------------------------------

def test_a_spline_that_overshoots_the_joint_range_is_refused(capsys, tmp_path):
  # Every sample is inside 0-150 deg; two closely spaced ones beside a long gap make the cubic
  # spline swing to 8e7 deg, which the run would have tracked (and exited 0).
  path = _csv(tmp_path / "swing.csv", """
      time_s,angle_deg
      0,90
      1,150
      1.000001,10
      2,90
      3,90
      """)
  line, _ = _one_error_line(capsys, ["run", "--reference", path])
  assert "angle_deg between lines 2 and 3=" in line and "joint range [0, 150] deg" in line, line


def test_a_spline_reaching_the_limit_is_kept_and_the_interpolant_is_unchanged(tmp_path):
  t = [0.0, 1.5, 3.0]
  angle = [90.0, 150.0, 90.0]  # a parabola through 3 samples: its peak is exactly 150 deg
  ref = TabulatedReference(t, angle)
  probe = np.linspace(0.05, 2.95, 59)
  spline = CubicSpline(t, np.radians(angle))  # the documented interpolant, bit for bit
  assert [ref(x)[0] for x in probe] == [float(spline(x)) for x in probe]
  assert [ref(x)[1] for x in probe] == [float(spline(x, 1)) for x in probe]


def test_a_bom_at_the_start_of_a_csv_reads_as_the_plain_header(capsys, tmp_path):
  rows = "time_s,angle_deg\n0,90\n0.4,104\n0.8,97\n"
  plain = tmp_path / "plain.csv"
  plain.write_text(rows)
  excel = tmp_path / "excel.csv"
  excel.write_bytes(b"\xef\xbb\xbf" + rows.encode())  # Excel's "CSV UTF-8"
  results = []
  for path in (plain, excel):
    assert main(["run", "--reference", str(path), "--backend", "analytic", "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    results.append({k: v for k, v in metrics.items() if k != "wall_s"})
  assert results[0] == results[1] and results[0]["duration_s"] == pytest.approx(0.8)


def test_csv_errors_give_the_files_line_counting_blank_lines(tmp_path):
  path = _csv(tmp_path / "gaps.csv", """
      time_s,angle_deg

      0,90


      1,nan
      """)
  with pytest.raises(fesmj.InputError) as info:
    load_reference_csv(path)
  assert info.value.field.endswith("angle_deg (line 6)")


def test_a_csv_with_only_negative_times_says_the_time_column_must_pass_zero(capsys, tmp_path):
  path = _csv(tmp_path / "past.csv", """
      time_s,angle_deg
      -2,90
      -1,100
      """)
  line, _ = _one_error_line(capsys, ["run", "--reference", path])
  assert "past.csv: time_s (line 3)=-1.0" in line and "reaches past 0 s" in line, line
  assert "duration_s" not in line


# -- Messages -------------------------------------------------------------------------------------

@pytest.mark.parametrize("argv, wording", [
    (["sweep", "steps", "--n", "ten", "--uncertainty", "0.1", "--out", "@"],
     "a whole number of runs"),
    (["sweep", "steps", "--n", "3", "--seed", "0.5", "--uncertainty", "0.1", "--out", "@"],
     "a whole number (the random seed)"),
    (["sweep", "steps", "--n", "3", "--workers", "2.5", "--uncertainty", "0.1", "--out", "@"],
     "a whole number of worker processes"),
    (["bench", "--steps", "1e4"], "a whole number of physics steps"),
    (["bench", "--rounds", "three"], "a whole number of rounds"),
    (["render", "steps", "--width", "64.5"], "a whole number of pixels"),
])
def test_whole_number_options_say_what_they_count(capsys, tmp_path, argv, wording):
  argv = [str(tmp_path / "sweep") if a == "@" else a for a in argv]
  line, _ = _one_error_line(capsys, argv)
  assert wording in line, line
  assert ("pixels" in line) == (wording == "a whole number of pixels")


@pytest.mark.parametrize("argv, start", [
    (QUICK_RUN + ["--set", "joint.range_min_deg=100"], "joint.range_min_deg=100.0 is not allowed: "
     "at most 90 deg"),
    (QUICK_RUN + ["--set", "joint.range_max_deg=80"], "joint.range_max_deg=80.0 is not allowed: "
     "at least 90 deg"),
    (["compare", "--set", "joint.range_min_deg=95"], "joint.range_min_deg=95.0 is not allowed"),
])
def test_a_joint_range_without_the_rest_angle_names_the_range_in_degrees(capsys, argv, start):
  line, _ = _one_error_line(capsys, argv)
  assert line.startswith(f"fesmj: error: {start}") and "initial.angle_rad" not in line, line


def test_list_with_a_bad_preset_prints_nothing_but_the_error(capsys):
  line, out = _one_error_line(capsys, ["list", "--preset", "giant"])
  assert out == "" and "preset='giant'" in line


@pytest.mark.parametrize("backend", ["mujoco", "analytic"])
@pytest.mark.parametrize("returned", [None, {"current_q_ma": 20.0}])
def test_a_command_source_returning_something_else_is_an_input_error(paper_plant, stim, backend,
                                                                     returned):
  with pytest.raises(fesmj.InputError) as info:
    fesmj.simulate(paper_plant, stim, lambda t, angle, rate: returned, duration_s=0.01,
                   backend=backend)
  assert info.value.field == "the command source's return value"
  assert info.value.value == returned and "StimulationCommand or a fesmj.MuscleInputs" in \
      info.value.allowed


# -- Closed pipes and interrupts, in real processes ---------------------------------------------

def _with_stdout_closed(args):
  """Runs the command with a stdout pipe whose reader is already gone (as ``| head`` after it
  has read what it wanted): every write fails with EPIPE."""
  read, write = os.pipe()
  os.close(read)
  try:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "fesmj", *args], env=env, stdout=write,
                          stderr=subprocess.PIPE, text=True, timeout=300)
  finally:
    os.close(write)


def test_a_closed_stdout_is_no_traceback_and_the_folder_is_still_written(tmp_path):
  out = tmp_path / "out"
  done = _with_stdout_closed(QUICK_RUN + ["--json", "--out", str(out)])
  assert done.returncode == 0 and done.stderr == "", done.stderr
  assert _files(out) == ["config.json", "metrics.json", "run.png", "timeseries.csv"]
  done = _with_stdout_closed(["list"])
  assert done.returncode == 141 and done.stderr == "", done.stderr


_INTERRUPT_AT_IMPORT = """\
import os, signal, sys
class Interrupt:  # a real SIGINT, as from Ctrl-C, the moment {module} starts importing
  def find_spec(self, name, path=None, target=None):
    if name == {module!r}:
      os.kill(os.getpid(), signal.SIGINT)
    return None
sys.meta_path.insert(0, Interrupt())
from fesmj.cli import main
sys.exit(main())
"""


@pytest.mark.parametrize("module, args", [
    ("mujoco", ["list"]),  # inside `import fesmj`, in a pybind11 module's init
    ("controllers", ["list"]),  # while the command line is built
    ("numba", QUICK_RUN[:2] + ["--duration-s", "0.2"]),  # loading the compiled loop
])
def test_ctrl_c_during_imports_is_one_line_and_exit_130(tmp_path, module, args):
  script = tmp_path / "fesmj"  # what the console script is named, as the command would be
  script.write_text(_INTERRUPT_AT_IMPORT.format(module=module))
  env = dict(os.environ, PYTHONPATH=str(ROOT))
  done = subprocess.run([sys.executable, str(script), *args], env=env, capture_output=True,
                        text=True, timeout=300)
  assert (done.returncode, done.stderr, done.stdout) == (130, "fesmj: interrupted\n", "")


def test_importing_fesmj_in_a_program_keeps_its_ctrl_c():
  # The program's handler before the import, whatever it is: Python's own, or SIG_IGN where the
  # program was started in the background of a shell without job control.
  done = subprocess.run(
      [sys.executable, "-c", "import signal\nbefore = signal.getsignal(signal.SIGINT)\n"
       "import fesmj\nprint(signal.getsignal(signal.SIGINT) is before)"],
      env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True, timeout=120)
  assert done.stdout == "True\n", done.stderr


# -- Library functions leave the user's matplotlib backend alone ------------------------------

def test_writing_figures_does_not_switch_the_matplotlib_backend(tmp_path):
  code = textwrap.dedent(f"""
      import matplotlib
      matplotlib.use("svg")
      from fesmj.cli import main
      from fesmj.render import Panel, RunSeries
      assert main({QUICK_RUN + ["--out", str(tmp_path / "run")]!r}) == 0
      assert main(["compare", "ramp", "--duration-s", "0.2", "--no-adaptive", "--out",
                   {str(tmp_path / "cmp")!r}]) == 0
      Panel(RunSeries.from_run_dir({str(tmp_path / "run")!r}), 200, 160)
      print(matplotlib.get_backend())
      """)
  done = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, PYTHONPATH=str(ROOT)),
                        capture_output=True, text=True, timeout=300)
  assert done.returncode == 0, done.stderr
  assert done.stdout.splitlines()[-1] == "svg"
  assert (tmp_path / "run" / "run.png").is_file()
  assert (tmp_path / "cmp" / "comparison.png").is_file()
  used = [p.name for p in (ROOT / "fesmj").rglob("*.py") if "matplotlib.use(" in p.read_text()]
  assert used == []  # the sweep's figure (fesmj/sweep/plot.py) included


@pytest.mark.parametrize("setting, named, other", [
    ("stim.threshold_charge_uc=50", "stim.threshold_charge_uc", "stim.saturation_charge_uc=45"),
    ("quadriceps.contractile_length_m=1e-9", "quadriceps.contractile_length_m",
     "quadriceps.max_force_n=1000"),
])
def test_a_check_between_fields_names_the_field_the_user_set(capsys, setting, named, other):
  assert main(["run", "--duration-s", "0.1", "--set", setting]) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and err[0].startswith(f"fesmj: error: {named}="), err
  assert other in err[0]
