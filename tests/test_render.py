"""Offscreen rendering: semantic pixel facts on small images, the video file, bad input.

No golden images: the tests segment the frames (MuJoCo's segmentation rendering gives each
pixel's object) and check where the shank, the ghost and the tendons are and what colour."""

import json
import math
import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from fesmj import gl as _gl
from fesmj.cli import main
from fesmj.render import (ACTIVE_RGBA, REST_RGBA, KneeView, RunSeries, VideoOptions,
                          frame_times, render_video, tendon_rgba, video_info)

SMALL = VideoOptions(width=200, height=150, panel_width=0)


@pytest.fixture(scope="module")
def view():
  v = KneeView(options=SMALL)
  yield v
  v.close()


def _segment(view, angle_deg, ref_deg=None, activation=(0.0, 0.0), segments=True):
  """Per-pixel (object id, object type); the ghost hidden unless a reference is given (in a
  segmentation image an opaque ghost would cover the shank it overlaps)."""
  view.renderer.enable_segmentation_rendering()
  view.show_ghost(ref_deg is not None)
  view.scene_option.geomgroup[1] = int(segments)  # the tendons run inside the segments
  try:
    ref = angle_deg if ref_deg is None else ref_deg
    seg = view.frame(math.radians(angle_deg), math.radians(ref), activation)
  finally:
    view.renderer.disable_segmentation_rendering()
    view.show_ghost(True)
    view.scene_option.geomgroup[1] = 1
  return seg


def _geom_pixels(view, seg, *names):
  ids = [view.model.geom(n).id for n in names]
  return np.isin(seg[..., 0], ids) & (seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM)


def _centroid(mask):
  rows, cols = np.nonzero(mask)
  assert rows.size > 20, "object not visible"
  return cols.mean(), rows.mean()


def test_gl_backend_is_chosen_before_mujoco_and_works():
  assert _gl.CHOICE is not None and _gl.CHOICE.backend in ("egl", "osmesa")
  assert mujoco.GLContext.__module__.startswith(f"mujoco.{_gl.CHOICE.backend}")


def test_importing_fesmj_changes_no_environment_variable():
  code = ("import json, os; before = dict(os.environ); import fesmj; from fesmj import gl; "
          "print(json.dumps([gl.CHOICE.origin, gl.CHOICE.backend, dict(os.environ) == before]))")
  env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
  out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
  origin, backend, unchanged = json.loads(out.stdout)
  assert origin == "fesmj" and backend in ("egl", "osmesa") and unchanged, out.stderr


def test_frames_change_only_when_the_knee_moves(view):
  a = view.frame(math.radians(90), math.radians(90), (0, 0)).copy()
  b = view.frame(math.radians(90), math.radians(90), (0, 0)).copy()
  c = view.frame(math.radians(60), math.radians(90), (0, 0)).copy()
  assert a.shape == (150, 200, 3) and a.dtype == np.uint8
  assert np.array_equal(a, b)
  assert np.abs(a.astype(int) - c).sum(axis=2).astype(bool).mean() > 0.01


def test_shank_pixels_move_with_the_angle(view):
  # The side camera looks along +y with image x along world +x: extension (smaller flexion)
  # swings the shank forward (right) and up.
  centres = [_centroid(_geom_pixels(view, _segment(view, a), "shank", "foot"))
             for a in (130, 90, 50, 20)]
  xs, ys = zip(*centres)
  assert all(x1 > x0 + 3 for x0, x1 in zip(xs, xs[1:])), xs
  assert ys[-1] < ys[1] - 5, ys  # nearly straight knee: the shank is higher than at rest


def test_ghost_shows_the_reference_angle(view):
  at_rest = _centroid(_geom_pixels(view, _segment(view, 90, ref_deg=90), "ghost_shank"))
  extended = _centroid(_geom_pixels(view, _segment(view, 90, ref_deg=40), "ghost_shank"))
  shank = _centroid(_geom_pixels(view, _segment(view, 90), "shank"))
  assert extended[0] > at_rest[0] + 5 and extended[1] < at_rest[1]
  assert abs(shank[0] - at_rest[0]) < 2  # the ghost at rest covers the real shank at rest


def _tendon_mask(view, seg, name):
  return (seg[..., 0] == view.model.tendon(name).id) & (seg[..., 1] == mujoco.mjtObj.mjOBJ_TENDON)


def test_tendon_colour_follows_activation(view):
  seg = _segment(view, 90, segments=False)
  quad = _tendon_mask(view, seg, "quadriceps")
  ham = _tendon_mask(view, seg, "hamstrings")
  assert quad.sum() > 20 and ham.sum() > 20

  def redness(img, mask):
    px = img[mask].astype(float)
    return float(np.mean(px[:, 0] - px[:, 1]))

  rest = view.frame(math.radians(90), math.radians(90), (0.0, 0.0)).copy()
  active = view.frame(math.radians(90), math.radians(90), (1.0, 0.0)).copy()
  assert redness(active, quad) > redness(rest, quad) + 40
  assert abs(redness(active, ham) - redness(rest, ham)) < 5  # the other tendon stays grey
  assert np.allclose(tendon_rgba(0.0), REST_RGBA) and np.allclose(tendon_rgba(1.0), ACTIVE_RGBA)
  assert tendon_rgba(0.25)[0] == pytest.approx(REST_RGBA[0] + 0.5 * (ACTIVE_RGBA - REST_RGBA)[0])


def test_frame_times_are_decoupled_from_the_physics_rate():
  t = frame_times(12.0, 30.0)
  assert len(t) == 360 and t[1] == pytest.approx(1 / 30) and t[-1] < 12.0
  assert len(frame_times(12.0, 30.0, speed=4.0)) == 90  # fast forward: 3 s of video
  assert len(frame_times(2.0, 25.0, speed=0.25)) == 200  # slow motion: 8 s of video


def _series(duration_s, dt=1e-3):
  t = np.arange(0.0, duration_s + dt / 2, dt)
  angle = 90.0 - 40.0 * np.sin(2 * np.pi * 0.5 * t)
  ref = 90.0 - 40.0 * np.sin(2 * np.pi * 0.5 * (t + 0.05))
  wave = np.sin(np.pi * t)
  current = np.c_[np.clip(80 * wave, 0, None), np.clip(-60 * wave, 0, None)]
  force = np.c_[np.clip(500 * np.sin(np.pi * t), 0, None), np.zeros_like(t)]
  return RunSeries(time_s=t, angle_deg=angle, angle_ref_deg=ref, current_ma=current,
                   force_n=force, title="synthetic")


def _write_run_dir(folder, series):
  folder.mkdir(parents=True, exist_ok=True)
  cols = dict(time_s=series.time_s, angle_deg=series.angle_deg,
              angle_ref_deg=series.angle_ref_deg, current_q_ma=series.current_ma[:, 0],
              current_h_ma=series.current_ma[:, 1], force_q_n=series.force_n[:, 0],
              force_h_n=series.force_n[:, 1])
  np.savetxt(folder / "timeseries.csv", np.c_[tuple(cols.values())], delimiter=",",
             header=",".join(cols), comments="", fmt="%.9g")
  (folder / "config.json").write_text(json.dumps({"preset": "paper", "overrides": {}}))
  # metrics.json marks a complete run (written last by fesmj run); render reads its duration.
  (folder / "metrics.json").write_text(json.dumps({"duration_s": float(series.time_s[-1])}))
  return folder


def test_short_video_has_exactly_the_expected_frames(tmp_path):
  out = tmp_path / "clip.mp4"
  options = VideoOptions(fps=15, width=160, height=120, panel_width=120)
  report = render_video(_series(2.0), out, options)
  info = video_info(out)
  assert report.frames == 30 and info["frames"] == 30 and info["ok"]
  assert info["codec"] == "h264" and (info["width"], info["height"]) == (280, 120)
  assert [p.name for p in tmp_path.iterdir()] == ["clip.mp4"]


def test_interrupted_render_leaves_no_file_under_the_final_name(tmp_path, monkeypatch):
  out = tmp_path / "clip.mp4"
  calls = []
  original = KneeView.frame

  def frame_then_interrupt(self, *args):
    calls.append(1)
    if len(calls) == 5:
      raise KeyboardInterrupt
    return original(self, *args)

  monkeypatch.setattr(KneeView, "frame", frame_then_interrupt)
  with pytest.raises(KeyboardInterrupt):
    render_video(_series(2.0), out, VideoOptions(fps=15, width=160, height=120, panel_width=0))
  assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, field", [
    (["--fps", "0"], "--fps=0.0"),
    (["--fps", "-5"], "--fps=-5.0"),
    (["--width", "0"], "--width=0"),
    (["--height", "-480"], "--height=-480"),
    (["--width", "641"], "--width=641"),
    (["--speed", "0"], "--speed=0.0"),
    (["--out", "/proc/fesmj/video.mp4"], "--out='/proc/fesmj/video.mp4'"),
    (["--out", "@video.avi"], "ending in .mp4"),
    (["--camera", "top"], "--camera='top'"),
])
def test_render_bad_input_is_one_line(tmp_path, capsys, argv, field):
  run_dir = _write_run_dir(tmp_path / "run", _series(1.0))
  argv = [str(tmp_path / a[1:]) if a.startswith("@") else a for a in argv]
  status = main(["render", str(run_dir), *argv])
  err = capsys.readouterr().err.strip().splitlines()
  assert status == 2 and len(err) == 1 and field in err[0], err
  assert sorted(p.name for p in run_dir.iterdir()) == ["config.json", "metrics.json",
                                                       "timeseries.csv"]


def test_render_a_folder_without_time_series_is_an_error(tmp_path, capsys):
  (tmp_path / "empty").mkdir()
  assert main(["render", str(tmp_path / "empty")]) == 2
  err = capsys.readouterr().err
  assert "timeseries.csv" in err and "Traceback" not in err


def _fesmj(args, env=None, cwd=None):
  full_env = dict(os.environ)
  full_env.pop("MUJOCO_GL", None)
  full_env.pop("PYOPENGL_PLATFORM", None)
  full_env.update(env or {})
  return subprocess.run([sys.executable, "-m", "fesmj", *args], capture_output=True, text=True,
                        env=full_env, cwd=cwd, timeout=600)


def test_unknown_mujoco_gl_is_a_clear_error_and_is_not_changed(tmp_path):
  run_dir = _write_run_dir(tmp_path / "run", _series(0.5))
  done = _fesmj(["render", str(run_dir)], env={"MUJOCO_GL": "vulkan"})
  assert done.returncode == 2, done.stderr
  assert "MUJOCO_GL='vulkan' is not allowed" in done.stderr and "Traceback" not in done.stderr
  # Simulation still works with the bad value set, and fesmj leaves the user's value alone.
  code = ("import os, fesmj; from fesmj import gl as _gl; "
          "print(os.environ['MUJOCO_GL'], _gl.CHOICE.rejected)")
  env = dict(os.environ, MUJOCO_GL="vulkan")
  out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
  assert out.stdout.split() == ["vulkan", "vulkan"], out.stderr


def test_user_choice_and_mujoco_imported_first_are_respected():
  code = ("import os, fesmj; from fesmj import gl as _gl; "
          "print(os.environ.get('MUJOCO_GL'), _gl.CHOICE.origin)")
  env = dict(os.environ, MUJOCO_GL="egl")
  out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
  assert out.stdout.split() == ["egl", "user"], out.stderr
  env.pop("MUJOCO_GL")
  pre = subprocess.run([sys.executable, "-c", "import mujoco; " + code], capture_output=True,
                       text=True, env=env)
  assert pre.stdout.split() == ["None", "preimported"], pre.stderr


# FESMJ_REQUIRE_OSMESA=1 (.ci/run sets it) turns the skip into a failure, so CI cannot pass
# without running the fallback.
_REQUIRE_OSMESA = os.environ.get("FESMJ_REQUIRE_OSMESA") == "1"


@pytest.mark.skipif(not _gl.library_found("osmesa") and not _REQUIRE_OSMESA,
                    reason="needs libOSMesa (apt libosmesa6)")
def test_render_falls_back_to_osmesa_when_egl_fails_needs_osmesa(tmp_path):
  if not _gl.library_found("osmesa"):
    pytest.fail("FESMJ_REQUIRE_OSMESA=1 but libOSMesa cannot be loaded: install libosmesa6 "
                "(apt-get update && apt-get install -y libosmesa6)")
  # No EGL vendor library: the EGL device display cannot be made, as on a machine without one.
  run_dir = _write_run_dir(tmp_path / "run", _series(1.0))
  out = tmp_path / "fallback.mp4"
  done = _fesmj(["render", str(run_dir), "--out", str(out), "--fps", "10", "--width", "160",
                 "--height", "120", "--panel-width", "0"],
                env={"__EGL_VENDOR_LIBRARY_FILENAMES": str(tmp_path / "none.json")})
  assert done.returncode == 0, done.stderr
  assert "rendering with OSMesa instead" in done.stderr and "OpenGL osmesa" in done.stdout
  assert video_info(out)["frames"] == 10


@pytest.mark.skipif(not _gl.library_found("osmesa") and not _REQUIRE_OSMESA,
                    reason="needs libOSMesa (apt libosmesa6)")
def test_run_video_falls_back_to_osmesa_inside_its_locked_folder_needs_osmesa(tmp_path):
  """fesmj run --video holds its run folder locked while the OSMesa rerun of fesmj render (a
  child process) writes the video into it: the child gets the parent's lock, not a refusal."""
  if not _gl.library_found("osmesa"):
    pytest.fail("FESMJ_REQUIRE_OSMESA=1 but libOSMesa cannot be loaded: install libosmesa6 "
                "(apt-get update && apt-get install -y libosmesa6)")
  out = tmp_path / "run"
  done = _fesmj(["run", "steps", "--backend", "analytic", "--duration-s", "0.5", "--no-plots",
                 "--out", str(out), "--video"],
                env={"__EGL_VENDOR_LIBRARY_FILENAMES": str(tmp_path / "none.json")})
  assert done.returncode == 0, done.stderr
  assert "rendering with OSMesa instead" in done.stderr and "OpenGL osmesa" in done.stdout
  assert video_info(out / "video.mp4")["frames"] == 15 and (out / "metrics.json").is_file()


def test_run_video_renders_into_the_run_folder(tmp_path, capsys):
  out = tmp_path / "run"
  assert main(["run", "steps", "--backend", "analytic", "--duration-s", "1.5", "--out", str(out),
               "--no-plots", "--video"]) == 0
  assert video_info(out / "video.mp4")["frames"] == 45
  assert (out / "metrics.json").is_file()
  assert main(["run", "steps", "--duration-s", "1", "--video"]) == 2
  assert "--video=True is not allowed" in capsys.readouterr().err


@pytest.mark.slow
def test_12s_run_renders_at_30fps_with_panel_and_memory_does_not_grow(tmp_path):
  # The bar: a 12 s run at 30 fps, 640x480 plus panel, exactly 360 frames; peak memory
  # must not grow with the video's length (4 s vs 12 s, each in a fresh process).
  reports = {}
  for seconds in (4, 12):
    run_dir = _write_run_dir(tmp_path / f"run{seconds}", _series(float(seconds)))
    out = tmp_path / f"v{seconds}.mp4"
    done = _fesmj(["render", str(run_dir), "--out", str(out)])
    assert done.returncode == 0, done.stderr
    reports[seconds] = done.stdout
    info = video_info(out)
    assert info["frames"] == 30 * seconds and (info["width"], info["height"]) == (1040, 480)
  import re
  rss = {s: float(re.search(r"peak memory (\d+) MB", text).group(1))
         for s, text in reports.items()}
  wall = float(re.search(r"; ([\d.]+) s wall", reports[12]).group(1))
  print(f"12 s at 30 fps, 1040x480: {wall:.1f} s wall; peak RSS 4 s {rss[4]:.0f} MB, "
        f"12 s {rss[12]:.0f} MB")
  assert rss[12] - rss[4] < 30.0  # 240 more frames held would be 360 MB


def test_still_frame_is_a_png_of_the_frame(tmp_path, capsys):
  run_dir = _write_run_dir(tmp_path / "run", _series(1.0))
  assert main(["render", str(run_dir), "--still", "0.5", "--width", "160", "--height", "120",
               "--panel-width", "100"]) == 0
  from PIL import Image
  with Image.open(run_dir / "still.png") as img:
    assert img.size == (260, 120)
  assert main(["render", str(run_dir), "--still", "5"]) == 2
  assert "--still=5.0 is not allowed: a time within the run" in capsys.readouterr().err
