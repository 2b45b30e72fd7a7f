"""The run configuration: one typed record of what a run is, parsed once from ``--set``.

:class:`RunConfig` holds the preset and the resolved plant (:class:`~fesmj.plant.params.
PlantParams`), the resolved stimulator (:class:`~fesmj.stimulator.StimulationParams`), the
controller (:class:`ControllerSpec`: a name and its ``ctrl.*`` settings, built by the registry
:mod:`fesmj.tracking`), the scenario (:class:`ScenarioSpec`) and the solver options
(:class:`SolverOptions`). :meth:`RunConfig.parse` splits dotted ``--set`` overrides by section
(:func:`split_overrides`) and validates them once; ``fesmj run``, ``compare``, ``sweep`` and
``render`` consume the record. :meth:`RunConfig.to_json` is its serialisation (the ``run`` entry
of ``config.json``) and :meth:`RunConfig.from_json` reads it back: ``fesmj run --config
config.json`` (:func:`fesmj.cli.run.read_config_json`) reproduces the run bit for bit
(tested), or refuses a config.json with a key missing, of another command or of a newer fesmj.

The loop's profile (``--profile``, :mod:`fesmj.profiles`) is a set of dotted settings applied
before the user's; the sensor (``sensor.*``, :class:`fesmj.sensors.SensorParams`) and its noise
seed are part of the record. ``model.*`` settings (plant fields, e.g.
``model.quadriceps.max_force_n``) give the controller a model of the knee that differs from
the plant it drives (:attr:`RunConfig.model`): a model-based controller's twin, or an
inverse-model feedforward, then works on the plant's parameters with those changed, as on a
patient whose parameters were identified, not known.

May use: :mod:`fesmj.errors`, :mod:`fesmj.records`, :mod:`fesmj.plant`, :mod:`fesmj.stimulator`,
:mod:`fesmj.sensors`, :mod:`fesmj.profiles`, :mod:`fesmj.presets`, :mod:`fesmj.loop.results`
(the step cap), :mod:`fesmj.user_code` (a user's controller file and its digest).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

from fesmj import user_code
from fesmj.errors import InputError
from fesmj.plant.params import PlantParams

__all__ = ["split_overrides", "RunConfig", "ControllerSpec",
           "ScenarioSpec", "SolverOptions", "KnownPatient", "SECTIONS", "MODEL_STIM_KEYS"]

#: The ``--set`` sections that are not plant fields.
SECTIONS = ("stim", "scenario", "ctrl", "sensor", "model")
#: The stimulation fields a controller's model may assume otherwise than the run
#: (``model.stim.*``): the muscle's response (recruitment, chemical input), not the device.
MODEL_STIM_KEYS = ("threshold_charge_uc", "saturation_charge_uc", "recruitment",
                   "contraction_rate_per_s", "relaxation_rate_per_s", "pulse_active_s")


def split_overrides(overrides: Mapping[str, Any],
                    sections: tuple[str, ...] = ("stim", "scenario")) -> tuple[dict, ...]:
  """Splits dotted overrides by their prefix into (plant, *sections) groups.

  ``sections`` are the prefixes that are not plant fields (``stim`` and ``scenario`` by
  default; ``fesmj run`` adds ``ctrl``). Each group's keys lose their prefix.
  """
  plant: dict[str, Any] = {}
  groups: dict[str, dict[str, Any]] = {name: {} for name in sections}
  plant_heads = {f.name for f in dataclasses.fields(PlantParams)}
  for key, value in overrides.items():
    head, _, rest = key.partition(".")
    if head not in plant_heads and head not in groups:
      allowed = ", ".join(sorted(plant_heads) + list(sections))
      raise InputError(key, value, f"a key starting with one of {allowed} (fesmj list shows all)")
    if head in groups:
      if not rest:
        raise InputError(key, value, f"{head}.FIELD=VALUE (fesmj list shows the fields)")
      groups[head][rest] = value
    else:
      plant[key] = value
  return (plant, *groups.values())


def _pairs(mapping: Mapping[str, Any] | None,
           field: str = "overrides") -> tuple[tuple[str, str], ...]:
  if mapping is not None and not isinstance(mapping, Mapping):
    raise InputError(field, mapping, "an object of KEY: VALUE settings")
  return tuple((str(k), str(v)) for k, v in (mapping or {}).items())


@dataclasses.dataclass(frozen=True)
class ControllerSpec:
  """A controller by name (:data:`controllers.CONTROLLERS`, an installed one, or a user's
  ``package.module:Class``) and its ``ctrl.*`` settings (keys without the prefix, values as
  given); the registry builds it for a scenario. A user's class is recorded with its source
  file (an absolute path) and that file's sha256 when the run was configured."""

  name: str = "hosm"
  overrides: tuple[tuple[str, str], ...] = ()
  source_file: str | None = None
  source_sha256: str | None = None


@dataclasses.dataclass(frozen=True)
class ScenarioSpec:
  """A scenario by name, or a CSV reference, with its ``scenario.*`` settings; ``duration_s``
  (s) replaces the scenario's length when given."""

  name: str | None = None
  overrides: tuple[tuple[str, str], ...] = ()
  reference_csv: str | None = None  # an absolute path
  duration_s: float | None = None
  reference_sha256: str | None = None  # the CSV's digest when the run was configured


@dataclasses.dataclass(frozen=True)
class SolverOptions:
  """How the run is integrated: ``backend`` (mujoco, analytic), the physics step (s) and
  MuJoCo integrator (None: the MJCF's), every ``record_every``-th step kept, and the
  acceleration (auto, compiled, plain: :class:`fesmj.loop.simulate.Acceleration`)."""

  backend: str = "mujoco"
  timestep_s: float | None = None
  integrator: str | None = None
  record_every: int = 1
  acceleration: str = "auto"


@dataclasses.dataclass(frozen=True)
class KnownPatient:
  """What a study tells a run's controller the patient is, in place of the truth: ``plant``
  (PlantParams: its model of the knee, the nominal knee with any ``model.*`` settings) and
  ``stimulation`` (StimulationParams: the recruitment and chemical rates it assumes). The run
  itself drives :attr:`RunConfig.plant` with :attr:`RunConfig.stimulation`."""

  plant: Any
  stimulation: Any


@dataclasses.dataclass(frozen=True)
class RunConfig:
  """Everything a run is (module docstring). ``overrides`` keeps the dotted ``--set`` pairs as
  given, for the command line that reproduces the run."""

  preset: str
  plant: Any  # PlantParams, resolved (preset body and plant overrides applied)
  stimulation: Any  # StimulationParams, resolved
  controller: ControllerSpec = ControllerSpec()
  scenario: ScenarioSpec = ScenarioSpec()
  solver: SolverOptions = SolverOptions()
  overrides: tuple[tuple[str, str], ...] = ()
  sensor: Any = None  # SensorParams, resolved (None: the ideal sensor)
  seed: int = 0  # the sensor noise's seed
  profile: str | None = None  # the loop profile whose settings came before ``overrides``
  preset_file: str | None = None  # ``--preset FILE``: its absolute path (``preset`` its base)
  preset_sha256: str | None = None  # and its digest when the run was configured
  #: PlantParams the controller's model uses: the plant's with the ``model.*`` settings (None:
  #: no such setting, the controller's model is the plant).
  model: Any = None
  #: StimulationParams the controller's model assumes: the run's with the ``model.stim.*``
  #: settings (None: no such setting; :data:`MODEL_STIM_KEYS` may be set).
  model_stimulation: Any = None
  #: What a study tells the controller the patient is (:class:`KnownPatient`; None: the run's
  #: plant, with the ``model.*`` settings, and stimulation). A sweep sets the nominal knee and
  #: stimulation, so that a drawn parameter is the patient's and never the controller's.
  known: Any = None

  def __post_init__(self):
    if self.sensor is None:
      from fesmj.sensors import SensorParams
      object.__setattr__(self, "sensor", SensorParams())
    if not (isinstance(self.seed, int) and not isinstance(self.seed, bool) and self.seed >= 0):
      raise InputError("--seed", self.seed, "an integer >= 0")

  @classmethod
  def parse(cls, overrides: Mapping[str, Any] | None = None, *, preset: str | None = None,
            controller: str = "hosm", scenario: str | None = None,
            reference_csv: str | None = None, duration_s: float | None = None,
            solver: SolverOptions = SolverOptions(), profile: str | None = None,
            seed: int = 0) -> "RunConfig":
    """The configuration of dotted overrides (``--set``) split by section once: plant fields,
    ``stim.*``, ``scenario.*``, ``ctrl.*``, ``sensor.*``, ``model.*`` (plant fields of the
    controller's model, :attr:`model`, and ``model.stim.*``, the stimulation it assumes,
    :attr:`model_stimulation`); a ``preset``'s settings come first,
    then a ``profile``'s. ``preset`` None: the profile's preset, else ``paper``.
    The plant, the stimulator and the sensor are resolved and validated here; the controller
    and scenario settings when they are built."""
    from fesmj.plant.model import plant_params
    from fesmj.profiles import profile_overrides
    from fesmj.sensors import SensorParams
    from fesmj.stimulator import StimulationParams

    _pairs(overrides)  # a mapping, or an error naming it
    from fesmj.profiles import profile_preset
    preset = preset or profile_preset(profile) or "paper"
    preset_settings, preset_file, preset_sha256 = _preset_settings(preset)
    if preset_file is not None:
      preset = preset_settings.pop(_BASE)
    merged = {**preset_settings, **profile_overrides(profile), **dict(overrides or {})}
    plant_over, stim_over, scen_over, ctrl_over, sensor_over, model_over = split_overrides(
        merged, sections=SECTIONS)
    digest = None
    if reference_csv is not None:
      import hashlib
      from pathlib import Path
      path = Path(reference_csv)
      try:
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
      except OSError as err:
        raise InputError("--reference", str(reference_csv),
                         f"a readable CSV file ({err.strerror})") from None
      reference_csv = str(path.resolve())
    plant = plant_params(preset, plant_over)
    model = model_stim = None
    stimulation = StimulationParams().with_overrides(stim_over)
    model_stim_over = {k[len("stim."):]: v for k, v in model_over.items() if k.startswith("stim.")}
    model_over = {k: v for k, v in model_over.items() if not k.startswith("stim.")}
    for key in model_stim_over:
      if key not in MODEL_STIM_KEYS:
        raise InputError(f"model.stim.{key}", model_stim_over[key], "a field of the muscle's "
                         "response to stimulation the controller's model assumes: "
                         f"model.stim.{', model.stim.'.join(MODEL_STIM_KEYS)} (the device, its "
                         "limits and timing are the run's: a controller knows its stimulator)")
    if model_stim_over:
      try:
        model_stim = stimulation.with_overrides(model_stim_over)
      except InputError as err:  # name the model.stim.* key, not the field it would set
        raise InputError(f"model.stim.{str(err.field).rpartition('.')[2]}", err.value,
                         err.allowed) from None
    if model_over:
      try:
        model = plant.with_overrides(model_over)
      except InputError as err:  # name the model.* key, not the plant field it would set
        raise InputError(f"model.{err.field}" if not str(err.field).startswith("model.")
                         else err.field, err.value, err.allowed) from None
    return cls(preset=preset, plant=plant, stimulation=stimulation,
               controller=ControllerSpec(controller, _pairs(ctrl_over),
                                         *(user_code.source_of("--controller", controller)
                                           if user_code.is_spec(controller) else (None, None))),
               scenario=ScenarioSpec(scenario, _pairs(scen_over), reference_csv, duration_s,
                                     digest),
               solver=solver, overrides=_pairs(overrides),
               sensor=SensorParams().with_overrides(sensor_over), seed=seed, profile=profile,
               preset_file=preset_file, preset_sha256=preset_sha256, model=model,
               model_stimulation=model_stim)

  def model_setting(self) -> tuple[str, str]:
    """The first ``model.*`` setting (key, value) to name in an error: the user's, else a
    placeholder for one that came with a profile."""
    return next(((k, v) for k, v in self.overrides if k.startswith("model.")),
                ("model.*", "(a profile's setting)"))

  @property
  def plant_overrides(self) -> dict[str, str]:
    """The plant's dotted overrides as given (to name them in MuJoCo's compile errors)."""
    heads = {f.name for f in dataclasses.fields(PlantParams)}
    return {k: v for k, v in self.overrides if k.partition(".")[0] in heads}

  def load_plant(self, *, scene: bool = False):
    """The compiled knee of this configuration (:func:`fesmj.plant.model.plant_from_params`)."""
    from fesmj.plant.model import plant_from_params
    return plant_from_params(self.plant, self.preset, scene=scene,
                             timestep_s=self.solver.timestep_s,
                             integrator=self.solver.integrator, overrides=self.plant_overrides)

  def to_json(self) -> dict[str, Any]:
    """A JSON-ready dict that :meth:`from_json` reads back to an equal record."""
    from fesmj.records import plain
    return dict(preset=self.preset, plant=plain(self.plant), stimulation=plain(self.stimulation),
                controller=dict(name=self.controller.name,
                                overrides=dict(self.controller.overrides),
                                **({} if self.controller.source_file is None else dict(
                                    source_file=self.controller.source_file,
                                    source_sha256=self.controller.source_sha256))),
                scenario=dict(name=self.scenario.name, overrides=dict(self.scenario.overrides),
                              reference_csv=self.scenario.reference_csv,
                              duration_s=self.scenario.duration_s,
                              reference_sha256=self.scenario.reference_sha256),
                solver=dataclasses.asdict(self.solver), overrides=dict(self.overrides),
                sensor=plain(self.sensor), seed=self.seed, profile=self.profile,
                **({} if self.preset_file is None else dict(
                    preset_file=self.preset_file, preset_sha256=self.preset_sha256)),
                **({} if self.model is None else dict(model=plain(self.model))),
                **({} if self.model_stimulation is None
                   else dict(model_stimulation=plain(self.model_stimulation))),
                **({} if self.known is None
                   else dict(known=dict(plant=plain(self.known.plant),
                                        stimulation=plain(self.known.stimulation)))))

  @classmethod
  def from_json(cls, data: Mapping[str, Any]) -> "RunConfig":
    """The record :meth:`to_json` wrote; raises InputError naming what is missing or wrong.
    Every key :meth:`to_json` writes must be there (a missing one is refused, naming it, not
    filled with a default: the paper's or the ideal loop's is not the run's), and no other."""
    from fesmj.presets import PRESETS
    from fesmj.profiles import PROFILES
    from fesmj.records import from_plain
    from fesmj.sensors import SensorParams
    from fesmj.stimulator import StimulationParams
    _check_keys(data, "run", _RUN_KEYS, ("preset_file", "preset_sha256", "model",
                                         "model_stimulation", "known"))
    if "known" in data:
      _check_keys(data["known"], "run.known", ("plant", "stimulation"))
    ctrl, scen = data["controller"], data["scenario"]
    _check_keys(ctrl, "run.controller", ("name", "overrides"), ("source_file", "source_sha256"))
    if ("source_file" in ctrl) != ("source_sha256" in ctrl):
      raise InputError("config.json run.controller", "one of source_file and source_sha256",
                       "both or none")
    if "source_file" in ctrl:
      user_code.check_unchanged("config.json run.controller", ctrl["name"],
                                ctrl["source_file"], ctrl["source_sha256"])
    _check_keys(scen, "run.scenario", ("name", "overrides", "reference_csv", "duration_s",
                                       "reference_sha256"))
    _check_keys(data["solver"], "run.solver", tuple(f.name for f in
                                                    dataclasses.fields(SolverOptions)))
    _check_record_every(data["solver"]["record_every"])
    if ("preset_file" in data) != ("preset_sha256" in data):  # the file is checked by its digest
      raise InputError("config.json run", "one of preset_file and preset_sha256", "both or none")
    if not isinstance(data["preset"], str) or data["preset"] not in PRESETS:
      raise InputError("run.preset", data["preset"], f"one of {', '.join(PRESETS)}")
    if data["profile"] is not None and (not isinstance(data["profile"], str)
                                        or data["profile"] not in PROFILES):
      raise InputError("config.json run.profile", data["profile"],
                       f"null or one of {', '.join(PROFILES)}")
    seed = data["seed"]
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
      raise InputError("config.json run.seed", seed, "an integer >= 0")
    try:
      return cls(preset=data["preset"],
                 plant=from_plain(PlantParams(), data["plant"], complete=True,
                                  where="config.json run.plant"),
                 stimulation=from_plain(StimulationParams(), data["stimulation"], complete=True,
                                        where="config.json run.stimulation"),
                 controller=ControllerSpec(ctrl["name"], _pairs(ctrl["overrides"],
                                                                "run.controller.overrides"),
                                           ctrl.get("source_file"), ctrl.get("source_sha256")),
                 scenario=ScenarioSpec(scen["name"], _pairs(scen["overrides"],
                                                            "run.scenario.overrides"),
                                       scen["reference_csv"], scen["duration_s"],
                                       scen["reference_sha256"]),
                 solver=SolverOptions(**data["solver"]),
                 overrides=_pairs(data["overrides"], "run.overrides"),
                 sensor=from_plain(SensorParams(), data["sensor"], complete=True,
                                   where="config.json run.sensor"),
                 seed=seed, profile=data["profile"],
                 preset_file=data.get("preset_file"), preset_sha256=data.get("preset_sha256"),
                 model=(None if data.get("model") is None
                        else from_plain(PlantParams(), data["model"], complete=True,
                                        where="config.json run.model")),
                 model_stimulation=(None if data.get("model_stimulation") is None
                                    else from_plain(StimulationParams(),
                                                    data["model_stimulation"], complete=True,
                                                    where="config.json run.model_stimulation")),
                 known=(None if data.get("known") is None else KnownPatient(
                     from_plain(PlantParams(), data["known"]["plant"], complete=True,
                                where="config.json run.known.plant"),
                     from_plain(StimulationParams(), data["known"]["stimulation"],
                                complete=True, where="config.json run.known.stimulation"))))
    except (KeyError, TypeError, AttributeError) as err:
      raise InputError("config.json run", type(err).__name__ + f" {err}",
                       "the 'run' entry fesmj run --out wrote") from None


#: The keys of the ``run`` entry that :meth:`RunConfig.to_json` always writes.
_RUN_KEYS = ("preset", "plant", "stimulation", "controller", "scenario", "solver", "overrides",
             "sensor", "seed", "profile")


def _check_keys(data: Any, where: str, required: tuple[str, ...],
                optional: tuple[str, ...] = ()) -> None:
  """Refuses ``data`` unless it is an object with every ``required`` key and no key but these
  and ``optional`` (named as ``config.json WHERE``)."""
  if not isinstance(data, Mapping):
    raise InputError(f"config.json {where}", data, "an object, as fesmj run --out writes it")
  missing = [k for k in required if k not in data]
  if missing:
    raise InputError(f"config.json {where}", f"without {missing[0]}", "every key fesmj run "
                     "--out writes (a missing one is not filled with a default, which may not be "
                     "the run's)")
  unknown = sorted(set(data) - set(required) - set(optional))
  if unknown:
    raise InputError(f"config.json {where}.{unknown[0]}", data[unknown[0]],
                     f"a key of {where}: {', '.join(required + optional)}")


def _check_record_every(value: Any) -> None:
  """``record_every`` of a read-back record: a whole number of steps, at most the most steps one
  run takes (a larger one keeps nothing but the first and the last state)."""
  from fesmj.loop.results import MAX_PHYSICS_STEPS
  if not (isinstance(value, int) and not isinstance(value, bool)
          and 1 <= value <= MAX_PHYSICS_STEPS):
    raise InputError("config.json run.solver.record_every", value,
                     f"a whole number of physics steps from 1 to {MAX_PHYSICS_STEPS:,} (the most "
                     "one run takes)")


#: The key under which :func:`_preset_settings` hands back a preset file's base preset.
_BASE = " base"


def _preset_settings(preset: str) -> tuple[dict, str | None, str | None]:
  """(settings, file, sha256) of ``--preset``: a named preset's settings, or a preset file's
  (:func:`fesmj.presets.load_preset_file`; its base's name under :data:`_BASE`)."""
  from fesmj.presets import is_preset_file, load_preset_file, preset_overrides
  if not is_preset_file(preset):
    return preset_overrides(preset), None, None
  from pathlib import Path
  loaded, digest = load_preset_file(preset)
  return {**loaded.overrides(), _BASE: loaded.name}, str(Path(preset).resolve()), digest
