"""What a sweep varies: its configuration (:class:`SweepConfig`), the perturbed parameters
(:data:`PARAMETERS`) and their nominal values, and the seeded draw of run k's values.

Run k's generator is ``numpy.random.SeedSequence(seed).spawn(k + 1)[k]``, so its parameters
depend only on (seed, k), whatever executes the run (:mod:`fesmj.sweep`).

May use: :mod:`fesmj.errors`, :mod:`fesmj.config`, :mod:`fesmj.plant.model`,
:mod:`fesmj.stimulator`, :mod:`fesmj.tracking` (the registry,
to prepare the nominal run), numpy.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from fesmj.errors import InputError

__all__ = ["PARAMETERS", "SweepConfig", "nominal_values", "nominal_of", "check_nominal_run",
           "sample_parameters", "perturbed_values"]


#: The dotted parameters a sweep perturbs (:mod:`fesmj.sweep`).
PARAMETERS = ("quadriceps.max_force_n", "hamstrings.max_force_n",
              "quadriceps.max_stiffness_n_per_m", "hamstrings.max_stiffness_n_per_m",
              "stim.contraction_rate_per_s", "stim.relaxation_rate_per_s",
              "stim.threshold_charge_uc", "body.mass_kg", "body.inertia_kgm2")


@dataclasses.dataclass(frozen=True)
class SweepConfig:
  """What to sweep. ``n`` runs of ``scenario`` with ``controller`` on ``backend``, parameters
  within +-``uncertainty``, seeded by ``seed``; ``overrides`` apply to every run first.

  The drawn values are the patient's. The controller is told the nominal patient (the preset
  with ``overrides``, ``model.*`` ones included: :class:`fesmj.config.KnownPatient`), as a
  clinician knows it before calibrating, so that a model-based controller meets the model error
  a sweep is for; ``oracle`` True tells it the drawn patient instead, for comparison.
  """

  scenario: str = "steps"
  n: int = 16
  uncertainty: float = 0.2
  seed: int = 0
  controller: str = "hosm"
  backend: str = "mujoco"
  preset: str = "paper"
  disturbance_nm: float = 0.0
  duration_s: float | None = None
  overrides: tuple[tuple[str, str], ...] = ()
  oracle: bool = False

  def __post_init__(self):
    if not (isinstance(self.n, int) and self.n >= 1):
      raise InputError("--n", self.n, "a whole number of runs >= 1")
    u = self.uncertainty
    if not (isinstance(u, (int, float)) and math.isfinite(u) and 0.0 <= u < 1.0):
      raise InputError("--uncertainty", u, "a fraction 0 <= FRACTION < 1")
    if not (isinstance(self.seed, int) and self.seed >= 0):
      raise InputError("--seed", self.seed, "a whole number >= 0")
    d = self.disturbance_nm
    if not (isinstance(d, (int, float)) and math.isfinite(d) and d >= 0.0):
      raise InputError("--disturbance-nm", d, "a torque >= 0 N m")
    if d > 0 and self.backend != "mujoco":
      raise InputError("--disturbance-nm", d, "0 with the analytic backend (MuJoCo only)")


  def run_config(self, values: dict[str, float] | None = None):
    """The typed configuration of the nominal run, or of a run with drawn ``values``."""
    return _run_config(self, values)

def _run_config(cfg: "SweepConfig", values: dict[str, float] | None = None):
  """The typed configuration of one run of the sweep (:class:`fesmj.config.RunConfig`): the
  sweep's overrides, then the drawn ``values`` (dotted keys of :data:`PARAMETERS`; written with
  ``repr``, which reads back to the same float)."""
  from fesmj.config import KnownPatient, RunConfig, SolverOptions

  def parse(values):
    overrides = {**dict(cfg.overrides), **{k: repr(v) for k, v in (values or {}).items()}}
    return RunConfig.parse(overrides, preset=cfg.preset, controller=cfg.controller,
                           scenario=cfg.scenario, duration_s=cfg.duration_s,
                           solver=SolverOptions(backend=cfg.backend, record_every=10))
  config = parse(values)
  if cfg.oracle:
    return config
  # The controller knows the nominal patient, never the drawn one (class docstring).
  nominal = config if not values else parse(None)
  known = KnownPatient(plant=nominal.plant if nominal.model is None else nominal.model,
                       stimulation=(nominal.stimulation if nominal.model_stimulation is None
                                    else nominal.model_stimulation))
  return dataclasses.replace(config, known=known)


def nominal_values(cfg: SweepConfig) -> dict[str, float]:
  """The nominal value of each of :data:`PARAMETERS` under ``cfg``'s preset and overrides, and
  the bounds of the draws (:func:`nominal_of`)."""
  config = cfg.run_config()
  return nominal_of(config.load_plant().params, config.stimulation)


def nominal_of(plant, stim) -> dict[str, float]:
  """The value of each of :data:`PARAMETERS` in a plant (:class:`~fesmj.plant.params.
  PlantParams`) and stimulator (:class:`~fesmj.stimulator.StimulationParams`), and the bounds of
  the draws: ``_com_m`` (centre of mass distance, m) and ``_saturation_charge_uc`` (recruitment
  saturation charge, uC)."""
  p, s = plant, stim
  return {"quadriceps.max_force_n": p.quadriceps.max_force_n,
          "hamstrings.max_force_n": p.hamstrings.max_force_n,
          "quadriceps.max_stiffness_n_per_m": p.quadriceps.max_stiffness_n_per_m,
          "hamstrings.max_stiffness_n_per_m": p.hamstrings.max_stiffness_n_per_m,
          "stim.contraction_rate_per_s": s.contraction_rate_per_s,
          "stim.relaxation_rate_per_s": s.relaxation_rate_per_s,
          "stim.threshold_charge_uc": s.threshold_charge_uc,
          "body.mass_kg": p.body.mass_kg, "body.inertia_kgm2": p.body.inertia_kgm2,
          "_com_m": p.body.com_m, "_saturation_charge_uc": s.saturation_charge_uc}


def check_nominal_run(cfg: SweepConfig) -> None:
  """Prepares the nominal run once, with every check :func:`fesmj.tracking.run_tracking` makes
  before it simulates (the plant, stimulation, scenario and controller overrides, the step-count
  cap naming the input that set the length, ``ctrl.period_s`` a multiple of the step, the joint
  range holding the rest angle, the backend), so that bad input is one error before any run
  starts or the folder is touched, not a failed row per run."""
  from fesmj.tracking import prepare_run
  prepare_run(cfg.run_config())


def sample_parameters(cfg: SweepConfig, index: int,
                      nominal: dict[str, float]) -> tuple[dict[str, float], dict[str, float], str]:
  """(parameter values, disturbance {onset_s, torque_nm}, note) of run ``index``."""
  seq = np.random.SeedSequence(cfg.seed).spawn(index + 1)[index]
  rng = np.random.default_rng(seq)
  factors = rng.uniform(-cfg.uncertainty, cfg.uncertainty, size=len(PARAMETERS)) + 1.0
  values, notes = perturbed_values(nominal, factors)
  onset, sign = rng.uniform(0.0, 1.0), rng.choice([-1.0, 1.0])
  disturbance = {"onset_frac": float(onset), "torque_nm": float(sign * cfg.disturbance_nm)}
  return values, disturbance, "; ".join(notes)


def perturbed_values(nominal: dict[str, float],
                     factors: np.ndarray) -> tuple[dict[str, float], list[str]]:
  """(values, notes): each of :data:`PARAMETERS` at its nominal value times its factor, kept
  physical: the inertia about the knee at least 1.01 m c^2 (parallel axes), the recruitment
  threshold below saturation. Shared by the sweep and the environments' domain randomisation
  (:mod:`fesmj.envs`)."""
  values = {name: float(nominal[name] * f) for name, f in zip(PARAMETERS, factors)}
  notes = []
  need = values["body.mass_kg"] * nominal["_com_m"] ** 2
  if values["body.inertia_kgm2"] <= need:
    values["body.inertia_kgm2"] = 1.01 * need
    notes.append("inertia raised to 1.01 m c^2")
  if values["stim.threshold_charge_uc"] >= nominal["_saturation_charge_uc"]:
    values["stim.threshold_charge_uc"] = 0.99 * nominal["_saturation_charge_uc"]
    notes.append("threshold capped below saturation")
  return values, notes
