"""``fesmj list``: body presets, scenarios, profiles and every ``--set`` key with its unit and
source.

May use: every fesmj module and :mod:`controllers` (the command line is the top layer: it
resolves names), through their public names.
"""

from __future__ import annotations

__all__ = ["add_parser", "run"]

def add_parser(sub) -> None:
  lst = sub.add_parser("list", help="list body presets, scenarios and every --set key")
  lst.add_argument("--preset", default=None,
                   help="show parameter values of this preset (a name or a preset file; "
                        "default: the profile's, else paper)")
  lst.add_argument("--sources", action="store_true", help="print each parameter's full source")
  lst.add_argument("--controller", default=None, metavar="NAME",
                   help="list only this controller's ctrl.* keys (fesmj's, an installed one, or "
                        "package.module:Class)")
  lst.add_argument("--profiles", action="store_true",
                   help="print the loop profiles, stimulator devices and sensors with sources")
  lst.add_argument("--profile", default=None, metavar="NAME",
                   help="the loop profile whose device the knee's reachable range is for "
                        "(default: none, the ideal stimulator; clinical: the RehaStim 2, and "
                        "the physio knee unless --preset says otherwise)")
  lst.add_argument("--reach", action="store_true",
                   help="print only where the knee rests and the range its stimulator holds "
                        "it in (fesmj.reach)")


def run(args) -> int:
  from fesmj.plant.params import BODY_PRESETS
  from fesmj.config import RunConfig
  from fesmj.records import parameter_rows
  from fesmj.scenarios.open_loop import DEFAULT_SCENARIO, SCENARIOS
  # An explicit --preset wins over the profile's (None: the profile's, else paper).
  config = RunConfig.parse({}, preset=args.preset, profile=args.profile)  # a bad --preset (a
  plant = config.load_plant()                       # name or file) fails before any print
  shown_preset = args.preset if args.preset is not None else config.preset
  if args.reach:
    _list_reach(config, plant)
    return 0
  if args.profiles:
    _list_profiles()
    return 0
  if args.controller is not None:
    _list_controllers([args.controller], args)
    return 0
  from fesmj.presets import PRESETS
  print("presets (--preset; the physio settings with their sources: fesmj list --preset physio "
        "--sources, docs/physiology.md):")
  for name, preset in PRESETS.items():
    body = BODY_PRESETS[preset.body]
    print(f"  {name:12s} {preset.description}; shank m = {body.mass_kg:g} kg, I = "
          f"{body.inertia_kgm2:.4g} kg m^2, com = {body.com_m:.4g} m"
          + (f"; {len(preset.settings)} settings" if preset.settings else ""))
  print("scenarios (fesmj compare SCENARIO):")
  for name, s in SCENARIOS.items():
    mark = " (default)" if name == DEFAULT_SCENARIO else ""
    print(f"  {name:12s} {s.description}; {s.duration_s:g} s{mark}")
  print(f"parameters (--set KEY=VALUE; values of preset {shown_preset}):")
  from fesmj.sensors import SensorParams
  rows = (parameter_rows(plant.params)
          + parameter_rows(config.stimulation, "stim.")
          + parameter_rows(SensorParams(), "sensor."))
  set_by_preset = {key: src for key, _, src in _preset_of(shown_preset).settings}
  for key, value, unit, source in rows:
    source = set_by_preset.get(key, source)  # the preset's setting carries its own source
    shown = f"{value:.6g}" if isinstance(value, float) else str(value)
    text = source if args.sources else source.split("]")[0] + "]"
    print(f"  {key:38s} {shown:>10s} {unit:10s} {text}")
  print("  scenario.quad_ma, scenario.ham_ma (mA), scenario.duration_s, "
        "scenario.control_period_s (s)")
  _list_reach(config, plant)
  _list_run(args)
  return 0


def _list_reach(config, plant) -> None:
  """Where the knee rests and what its stimulator can hold it at (:func:`fesmj.reach.reach`)."""
  from fesmj.reach import reach
  r = reach(plant.params, config.stimulation, plant.timestep_s)
  device = config.stimulation.device.value
  print(f"the knee (--preset {config.preset}"
        + (f", --profile {config.profile}" if config.profile else "")
        + f", stimulator {device}): {r.describe()}")
  print("  the steps are +-40 deg about the rest; a reference outside the range is refused "
        "(--set scenario.unreachable=run runs it anyway)")


def _preset_of(name: str):
  """The named preset, or a preset file's (its base's settings then its own, each with its
  source: :func:`fesmj.presets.load_preset_file`)."""
  from fesmj.presets import PRESETS, is_preset_file, load_preset_file
  return load_preset_file(name)[0] if is_preset_file(name) else PRESETS[name]


def _list_profiles() -> None:
  """Each loop profile's settings, each device's and sensor's figures, with their sources."""
  from fesmj.profiles import PROFILES
  from fesmj.sensors import SENSOR_PROFILES
  from fesmj.stimulator import DEVICES
  print("loop profiles (--profile NAME; settings applied before --set):")
  for profile in PROFILES.values():
    print(f"  {profile.name}: {profile.description}")
    for key, value, source in profile.settings:
      print(f"    {key} = {value}  {source}")
    if profile.note:
      print(f"    note: {profile.note}")
  print("stimulator devices (--stimulator NAME, stim.device; ideal: any value at once):")
  for device in DEVICES.values():
    print(f"  {device.name}:")
    for name, value, unit, source in device.rows():
      print(f"    {name:22s} {value:>10.6g} {unit:4s} {source}")
  print("sensors (--sensor NAME, sensor.kind; ideal: the true angle and velocity):")
  for kind, settings in SENSOR_PROFILES.items():
    print(f"  {kind.value}:")
    for name, (value, source) in settings.items():
      print(f"    {name:22s} {value:>10.6g}      {source}")


def _list_run(args) -> None:
  import controllers
  from fesmj.scenarios.closed_loop import DEFAULT_SCENARIO, SCENARIOS
  print("closed-loop scenarios (fesmj run SCENARIO):")
  for name, make in SCENARIOS.items():
    s = make()
    mark = " (default)" if name == DEFAULT_SCENARIO else ""
    print(f"  {name:12s} {s.description}; {s.duration_s:.3g} s{mark}")
  print("  reference    any CSV with columns time_s,angle_deg (fesmj run --reference FILE)")
  print("  scenario.duration_s (s); gait: scenario.time_scale (-), scenario.strides (-), "
        "scenario.offset_deg (deg)")
  _list_controllers(list(controllers.CONTROLLERS), args)


def _list_controllers(names: list[str], args) -> None:
  """Each controller's ``ctrl.*`` keys with default, unit and source (a user's class resolved
  first: a bad name fails before anything is printed)."""
  import controllers
  rows = {name: controllers.controller_parameter_rows(name) for name in names}
  for name in names:
    mark = " (default)" if name == controllers.DEFAULT_CONTROLLER else ""
    print(f"controller {name}{mark} (fesmj run --controller {name} --set ctrl.KEY=VALUE):")
    for key, value, unit, source in rows[name]:
      shown = f"{value:.6g}" if isinstance(value, float) else str(value)
      text = source if args.sources else source.split("]")[0] + "]"
      print(f"  {key:38s} {shown:>10s} {unit:10s} {text}")
    print(f"  {'ctrl.period_s':38s} {controllers.DEFAULT_PERIOD_S:>10g} {'s':10s} [paper]")
    law = controllers.controller_class(name)
    source = law.default_budget_source
    print(f"  {'ctrl.budget_s':38s} {law.default_budget_s:>10.6g} {'s':10s} "
          f"{source if args.sources else source.split(']')[0] + ']'}")
