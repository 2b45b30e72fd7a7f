"""``fesmj render``: a run folder or a scenario to an MP4 video or a still, offscreen.

May use: every fesmj module and :mod:`controllers` (the command line is the top layer: it
resolves names), through their public names.
"""

from __future__ import annotations

import sys
from typing import Sequence

from fesmj.cli.options import add_overrides, float_arg, int_arg, positive_float
from fesmj.errors import GLUnavailable

__all__ = ["add_parser", "run", "gl_fallback", "gl_fallback_possible_or_raise",
           "frame_progress", "video_options"]

def add_parser(sub) -> None:
  import controllers
  from fesmj.plant.params import PRESET_NAMES
  from fesmj.scenarios.closed_loop import SCENARIOS

  ren = sub.add_parser(
      "render", help="render a run to an MP4 video (offscreen, EGL or OSMesa)",
      description="Renders a run folder written by fesmj run --out, or runs a scenario and "
                  "renders it: the knee from the side camera, a ghost shank at the reference, "
                  "tendons coloured by activation, and a side panel plotting angle and currents.")
  ren.add_argument("source", help=f"a run folder, or a scenario ({', '.join(SCENARIOS)})")
  ren.add_argument("--out", default=None, metavar="FILE.mp4",
                   help="the video file (default: RUN_DIR/video.mp4, or SCENARIO.mp4)")
  ren.add_argument("--fps", type=float_arg("--fps"), default=30.0,
                   help="frames per second (default 30)")
  ren.add_argument("--width", type=int_arg("--width", "a whole number of pixels"), default=640,
                   help="3D view width in pixels (default 640)")
  ren.add_argument("--height", type=int_arg("--height", "a whole number of pixels"), default=480,
                   help="3D view height in pixels (default 480)")
  ren.add_argument("--speed", type=float_arg("--speed"), default=1.0,
                   help="simulated seconds per video second: 0.25 slow motion, 4 fast forward")
  ren.add_argument("--panel-width", type=int_arg("--panel-width", "a whole number of pixels"),
                   default=400,
                   help="side panel width in pixels (0: no panel; default 400)")
  ren.add_argument("--camera", default="side", help="scene camera (side, oblique)")
  ren.add_argument("--still", type=float_arg("--still"), default=None, metavar="T",
                   help="write only the frame at time T (s) as a PNG (default RUN_DIR/still.png)")
  ren.add_argument("--shadows", action="store_true",
                   help="shadows and reflections (about 4x slower on a CPU)")
  ren.add_argument("--controller", default=controllers.DEFAULT_CONTROLLER,
                   help="with a SCENARIO: the controller")
  ren.add_argument("--backend", default="mujoco", help="with a SCENARIO: mujoco or analytic")
  ren.add_argument("--preset", default="paper",
                   help=f"with a SCENARIO: body preset ({', '.join(PRESET_NAMES)}) or a "
                        "preset file (JSON or TOML, fesmj identify --out writes one)")
  add_overrides(ren, "with a SCENARIO: overrides, as for fesmj run")
  ren.add_argument("--duration-s", type=positive_float("--duration-s"), default=None,
                   help="with a SCENARIO: simulated time in s")


def video_options(args):
  from fesmj.render import VideoOptions
  return VideoOptions(fps=args.fps, width=args.width, height=args.height, speed=args.speed,
                      panel_width=args.panel_width, camera=args.camera, shadows=args.shadows)


def gl_fallback(argv: Sequence[str]) -> int | None:
  """Checks offscreen OpenGL; if EGL (fesmj's own choice) fails, reruns this command with
  OSMesa in a child process and returns its exit status. None: this process can render."""
  import os
  import subprocess

  from fesmj import gl as _gl
  from fesmj.render import check_gl
  try:
    check_gl()
    return None
  except GLUnavailable as err:
    choice = _gl.choose()
    if choice.origin != "fesmj" or choice.backend != "egl" or not _gl.library_found("osmesa"):
      raise
    reason = str(err).split("; install")[0]
    print(f"fesmj: {reason}; rendering with OSMesa instead", file=sys.stderr, flush=True)
    # mujoco.egl set PYOPENGL_PLATFORM=egl in this process; the child must use osmesa.
    env = dict(os.environ, MUJOCO_GL="osmesa", PYOPENGL_PLATFORM="osmesa",
               FESMJ_GL_FALLBACK=reason)
    # The child works in the folders this process holds locked (the run folder of fesmj render
    # or of fesmj run --video): hand it the locks, else it would be refused by its own parent.
    from fesmj.outputs.folder import lock_handover
    lock_env, lock_fds = lock_handover()
    env.update(lock_env)
    return subprocess.call([sys.executable, "-m", "fesmj", *argv], env=env, pass_fds=lock_fds)


def gl_fallback_possible_or_raise() -> None:
  from fesmj import gl as _gl
  from fesmj.render import check_gl
  choice = _gl.choose()
  if choice.origin != "fesmj" or choice.backend != "egl" or not _gl.library_found("osmesa"):
    check_gl()  # raises the clear error


def run(args) -> int:
  import contextlib
  from pathlib import Path

  from fesmj.outputs.folder import locked
  from fesmj.scenarios.closed_loop import SCENARIOS

  source = Path(args.source)
  if args.source in SCENARIOS and not source.is_dir():
    return _render(args, None)
  # A run folder is locked while it is read and its video made: a run into it meanwhile is
  # refused (else the old run's video would land beside the new run's files), and so is this
  # render while a run writes it. (Not a folder: RunSeries.from_run_dir says so.)
  with locked(source, field="run folder") if source.is_dir() else contextlib.nullcontext():
    return _render(args, source)


def _render(args, run_dir) -> int:
  """Renders the run folder ``run_dir``, or (None) the scenario ``args.source``."""
  from pathlib import Path

  options = video_options(args)
  is_scenario = run_dir is None
  suffix = ".png" if args.still is not None else ".mp4"
  stem = "still" if args.still is not None else "video"
  default_out = f"{args.source}{suffix}" if is_scenario else Path(args.source) / f"{stem}{suffix}"
  out = Path(args.out) if args.out is not None else Path(default_out)
  # The folder the file goes to is held as a run holds its folder (no run replaces it while the
  # video is made); it may not be another command's result (its files are that result's).
  with _out_folder_held(out, run_dir):
    return _render_into(args, run_dir, out, options)


#: The files of a run folder that fesmj render writes (its defaults); the run's others are the
#: run's own, which no render replaces.
_RENDER_NAMES = ("video.mp4", "still.png")


def _out_folder_held(out, run_dir):
  """The lock of the folder ``out`` goes to (:func:`fesmj.outputs.folder.locked`; a folder that
  does not exist is left to :func:`fesmj.render.check_output_path`), after refusing an ``out`` in
  a folder holding a fesmj result other than the run folder rendered (``run_dir``), or one of the
  rendered run's own files but a video or a still."""
  import contextlib
  import os

  from fesmj.errors import InputError
  from fesmj.outputs.folder import OUTPUT_NAMES, SWEEP_NAMES, locked, result_in
  folder = out.parent
  if not folder.is_dir():
    return contextlib.nullcontext()
  same = run_dir is not None and os.path.samefile(folder, run_dir)
  if same and out.name in (OUTPUT_NAMES | SWEEP_NAMES) - set(_RENDER_NAMES):
    raise InputError("--out", str(out), f"a file other than the rendered run's own {out.name} "
                     f"(fesmj render writes {' or '.join(_RENDER_NAMES)} into a run folder)")
  held = None if same else result_in(folder)
  if held is not None:
    what, names = held
    raise InputError("--out", str(out), f"a file outside {folder}, which holds {what} "
                     f"({', '.join(names[:3])}{' ...' if len(names) > 3 else ''}): fesmj render "
                     "writes into the run folder it renders or a folder without a fesmj result")
  return locked(folder, field="--out")


def _render_into(args, run_dir, out, options) -> int:
  """Renders (the rest of :func:`_render`) into ``out``, its folder checked and held."""
  from fesmj.render import RunSeries, check_output_path, frame_count, render_video

  is_scenario = run_dir is None
  if is_scenario:  # every input of the run checked, and its length bounded, before running it
    from fesmj.config import RunConfig, SolverOptions
    from fesmj.cli.options import parse_override_args
    from fesmj.tracking import prepare_run
    config = RunConfig.parse(parse_override_args(args.overrides), preset=args.preset,
                             controller=args.controller, scenario=args.source,
                             duration_s=args.duration_s, solver=SolverOptions(backend=args.backend))
    prepared = prepare_run(config)
    duration, length = prepared.scenario.duration_s, prepared.length_source
  else:
    series = RunSeries.from_run_dir(run_dir)  # input errors before any GL work
    duration, length = series.duration_s, ("run folder", str(run_dir))
  if args.still is None:  # the frame count is bounded before a run or any GL work
    frame_count(duration, options.fps, options.speed, length=length)
  check_output_path(out.with_suffix(".mp4") if args.still is not None else out)
  status = gl_fallback(args.argv)
  if status is not None:
    return status
  if is_scenario:
    from fesmj.tracking import run_config_tracking
    series = RunSeries.from_tracking_run(run_config_tracking(config, progress=True))
  if args.still is not None:
    from fesmj.render import render_still
    print(f"fesmj render: wrote {render_still(series, out, args.still, options)}")
    return 0
  report = render_video(series, out, options, progress=frame_progress())
  print(f"fesmj render: wrote {report.path} ({report.frames} frames at {report.fps:g} fps, "
        f"{report.frame_shape[1]}x{report.frame_shape[0]}, {series.duration_s:g} s simulated); "
        f"{report.wall_s:.1f} s wall, peak memory {report.peak_rss_mb:.0f} MB, "
        f"OpenGL {report.gl_backend}")
  return 0


def frame_progress():
  """fesmj's one progress bar (:mod:`fesmj.outputs.progress`) counting rendered frames, or None
  when stderr is not a terminal."""
  from fesmj.outputs.progress import counter
  return counter("frames")
