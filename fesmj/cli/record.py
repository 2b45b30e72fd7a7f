"""``fesmj record``: a recording made by fesmj itself (:mod:`fesmj.identify.protocols`), to test
identification on a knee whose parameters are known.

May use: every fesmj module and :mod:`controllers` (the command line is the top layer: it
resolves names), through their public names.
"""

from __future__ import annotations

from fesmj.cli.options import add_overrides, command_of, float_arg, int_arg, positive_float

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
  from fesmj.identify.protocols import PROTOCOLS, TORQUE_NOISE_NM
  from fesmj.plant.params import PRESET_NAMES
  rec = sub.add_parser(
      "record", help="write a recording (CSV) of a protocol simulated by fesmj, with noise",
      description="Simulates a protocol (" + "; ".join(f"{k}: {v}" for k, v in PROTOCOLS.items())
                  + ") and writes what was delivered and measured, with the sensor's noise, as a "
                  "recording fesmj identify reads.")
  rec.add_argument("protocol", help=f"one of {', '.join(PROTOCOLS)}")
  rec.add_argument("out", metavar="FILE.csv", help="the recording to write")
  rec.add_argument("--preset", default=None,
                   help=f"plant preset: {', '.join(PRESET_NAMES)} or a preset FILE (default paper)")
  add_overrides(rec, "a plant or stim.* setting of the recorded knee, sensor.* (free knee), or "
                     "ctrl.* and scenario.* (steps); a setting the protocol ignores is refused "
                     "(repeatable)")
  rec.add_argument("--sensor", default="goniometer",
                   help="the angle sensor whose noise the recording carries (default goniometer; "
                        "ideal: none)")
  rec.add_argument("--torque-noise-nm", type=float_arg("--torque-noise-nm"),
                   default=TORQUE_NOISE_NM,
                   help=f"SD of the torque noise, N m (default {TORQUE_NOISE_NM:g})")
  rec.add_argument("--seed", type=int_arg("--seed", "an integer >= 0"), default=0,
                   help="seed of the noise (default 0)")
  rec.add_argument("--backend", default="mujoco", help="mujoco (default) or analytic")
  rec.add_argument("--duration-s", type=positive_float("--duration-s"), default=None,
                   help="length in s (default: the protocol's)")
  rec.add_argument("--timestep-s", type=positive_float("--timestep-s"), default=None,
                   help="physics step in s (default: the MJCF's 1e-4)")


def run(args) -> int:
  from pathlib import Path

  from fesmj.config import RunConfig, SolverOptions
  from fesmj.cli.options import parse_override_args
  from fesmj.errors import InputError
  from fesmj.identify.replay import BACKENDS
  from fesmj.identify.protocols import check_settings, make_recording
  from fesmj.identify.recording import recording_bytes
  from fesmj.outputs.files import atomic_write
  _check_target(args.out)  # before simulating: nothing is computed for a file it may not write
  settings = parse_override_args(args.overrides)
  # None the protocol would ignore reaches the header, from --set or the preset file alike.
  check_settings(args.protocol, settings, preset=args.preset)
  overrides = {"sensor.kind": args.sensor, **settings}
  if args.backend not in BACKENDS:
    raise InputError("--backend", args.backend, f"one of {', '.join(BACKENDS)}")
  config = RunConfig.parse(overrides, preset=args.preset, seed=args.seed,
                           solver=SolverOptions(backend=args.backend,
                                                timestep_s=args.timestep_s))
  header = {"command": " ".join(command_of(args)),
            "preset": args.preset or "paper",
            **{f"set.{k}": v for k, v in settings.items()}}
  recording = make_recording(args.protocol, config, backend=args.backend,
                             duration_s=args.duration_s, torque_noise_nm=args.torque_noise_nm,
                             name=Path(args.out).name, header=header)
  path = Path(args.out)
  try:
    atomic_write(path, lambda f: f.write(recording_bytes(recording)))
  except OSError as err:
    raise InputError("FILE.csv", args.out, f"a file fesmj can write ({err.strerror})") from None
  print(f"fesmj record: {args.protocol} ({recording.kind} knee, {len(recording.time_s)} samples, "
        f"{recording.duration_s:g} s) -> {path}")
  return 0


def _check_target(out: str) -> None:
  """Refuses a FILE.csv that would destroy something written before: one in a missing folder or
  in a folder holding a fesmj result (a run's, a sweep's, ...: its files are that result's), or
  an existing file (or link, or folder) but a recording fesmj record wrote (its header names the
  command), which a new recording replaces."""
  import os
  from pathlib import Path

  from fesmj.errors import InputError
  from fesmj.outputs.folder import result_in
  path = Path(out)
  if not path.parent.is_dir():
    raise InputError("FILE.csv", out, "a file in an existing folder")
  held = result_in(path.parent)
  if held is not None:
    raise InputError("FILE.csv", out, f"a file outside {path.parent}, which holds {held[0]} "
                     f"({', '.join(held[1][:3])}): fesmj record writes nothing into another "
                     "command's result")
  if os.path.lexists(path):
    if path.is_symlink() or not path.is_file() or not _is_recording(path):
      raise InputError("FILE.csv", out, "a new file, or a recording fesmj record wrote (it "
                       "replaces no other file: this one was not written by fesmj record)")


def _is_recording(path) -> bool:
  """Whether ``path`` starts as a recording of fesmj record does: ``# KEY=VALUE`` header lines,
  one of them ``# command=fesmj record ...`` (the first 64 kB are read)."""
  try:
    with open(path, "rb") as f:
      head = f.read(65536).decode("utf-8", errors="replace")
  except OSError:
    return False
  for line in head.splitlines():
    if not line.startswith("#"):
      return False
    if line.startswith("# command=fesmj record "):
      return True
  return False
