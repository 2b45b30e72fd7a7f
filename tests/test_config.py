"""The typed run configuration (fesmj.config.RunConfig): parsed once, serialised to config.json
and read back to an equal record that builds the same plant."""

import json

import numpy as np
import pytest
from conftest import DISTINCT

import fesmj
from fesmj.config import ControllerSpec, RunConfig, ScenarioSpec, SolverOptions
from fesmj.errors import InputError


def _config():
  overrides = {**DISTINCT, "ctrl.xi_q": "0.12", "scenario.duration_s": "2.5",
               "stim.mode": "pulse_train", "stim.recruitment": "smoothstep"}
  return RunConfig.parse(overrides, preset="winter", controller="pid", scenario="steps",
                         solver=SolverOptions(backend="analytic", timestep_s=2e-4,
                                              integrator="Euler", record_every=3,
                                              acceleration="plain"))


def test_parse_splits_every_section_once_and_resolves_the_records():
  config = _config()
  assert config.controller == ControllerSpec("pid", (("xi_q", "0.12"),))
  assert config.scenario == ScenarioSpec("steps", (("duration_s", "2.5"),), None, None)
  assert config.stimulation.threshold_charge_uc == 5.5
  assert config.stimulation.mode is fesmj.StimulationMode.PULSE_TRAIN
  assert config.plant.quadriceps.max_stiffness_n_per_m == 13100.0
  assert config.plant.body.mass_kg == 3.3 and config.preset == "winter"
  assert config.plant_overrides["hamstrings.max_force_n"] == "640"
  assert "ctrl.xi_q" not in config.plant_overrides


def test_json_round_trip_gives_an_equal_record_and_the_same_plant():
  config = _config()
  again = RunConfig.from_json(json.loads(json.dumps(config.to_json())))
  assert again == config
  a, b = config.load_plant(), again.load_plant()
  assert a.params == b.params and a.integrator == "Euler" and a.timestep_s == 2e-4
  for name in ("body_mass", "actuator_dynprm", "tendon_stiffness", "site_pos", "dof_damping"):
    assert np.array_equal(getattr(a.model, name), getattr(b.model, name)), name
  direct = fesmj.load_plant("winter", {k: v for k, v in DISTINCT.items()
                                       if not k.startswith("stim.")},
                            timestep_s=2e-4, integrator="Euler")
  assert direct.params == a.params
  assert np.array_equal(direct.model.actuator_dynprm, a.model.actuator_dynprm)


def test_what_a_study_tells_the_controller_round_trips_and_a_bad_entry_is_named():
  import dataclasses

  from fesmj.config import KnownPatient
  config = _config()
  nominal = RunConfig.parse({}, preset="physio")
  known = KnownPatient(plant=nominal.plant, stimulation=nominal.stimulation)
  told = dataclasses.replace(config, known=known)
  data = json.loads(json.dumps(told.to_json()))
  again = RunConfig.from_json(data)
  assert again == told and again.known.plant == nominal.plant != config.plant
  data["known"] = {"plant": data["known"]["plant"]}
  with pytest.raises(InputError, match="run.known"):
    RunConfig.from_json(data)


@pytest.mark.parametrize("broken, field", [
    (lambda d: d.pop("plant"), "config.json run"),
    (lambda d: d["plant"]["body"].update(mass_kg=-1.0), "ShankBody.mass_kg"),
    (lambda d: d["stimulation"].update(frequency_hz=1e6), "frequency_hz"),
    (lambda d: d["plant"].update(wheels=4), "PlantParams.wheels"),
])
def test_a_damaged_serialisation_is_an_input_error_naming_the_field(broken, field):
  data = _config().to_json()
  broken(data)
  with pytest.raises(InputError) as info:
    RunConfig.from_json(data)
  assert field in str(info.value)


def test_run_config_json_reruns_the_run_bit_for_bit(tmp_path, capsys):
  from fesmj.cli import main
  first, second = tmp_path / "first", tmp_path / "second"
  argv = ["run", "steps", "--backend", "analytic", "--duration-s", "1.5", "--no-plots",
          "--controller", "smc", "--set", "ctrl.xi_q=0.13"]
  for key, value in DISTINCT.items():
    argv += ["--set", f"{key}={value}"]
  assert main(argv + ["--out", str(first)]) == 0
  assert main(["run", "--config", str(first / "config.json"), "--no-plots",
               "--out", str(second)]) == 0
  assert (first / "timeseries.csv").read_bytes() == (second / "timeseries.csv").read_bytes()
  a, b = (json.loads((d / "config.json").read_text()) for d in (first, second))
  assert a["run"] == b["run"] and a["run"]["controller"]["name"] == "smc"
  capsys.readouterr()
  assert main(["run", "gait", "--config", str(first / "config.json")]) == 2
  err = capsys.readouterr().err
  assert "--config" in err and "--scenario" in err


def test_render_draws_the_plant_of_the_runs_record(tmp_path):
  from fesmj.cli import main
  from fesmj.render import RunSeries
  out = tmp_path / "run"
  assert main(["run", "steps", "--duration-s", "0.5", "--no-plots", "--out", str(out),
               "--set", "geometry.pulley_radius_m=0.012", "--set", "stim.frequency_hz=35"]) == 0
  series = RunSeries.from_run_dir(out)
  assert series.plant.geometry.pulley_radius_m == pytest.approx(0.012, rel=1e-12)
  config = json.loads((out / "config.json").read_text())
  del config["run"]
  (out / "config.json").write_text(json.dumps(config))
  with pytest.raises(InputError, match="without a 'run' record"):
    RunSeries.from_run_dir(out)


def test_run_config_with_a_csv_reference_reruns_from_another_folder_and_sees_an_edit(
    tmp_path, capsys, monkeypatch):
  from fesmj.cli import main
  work = tmp_path / "work"
  work.mkdir()
  (work / "ref.csv").write_text("time_s,angle_deg\n0,90\n0.4,100\n0.8,95\n")
  monkeypatch.chdir(work)
  assert main(["run", "--reference", "ref.csv", "--no-plots", "--out", "first"]) == 0
  config = str(work / "first" / "config.json")
  monkeypatch.chdir(tmp_path)  # elsewhere: the record holds the CSV's absolute path
  assert main(["run", "--config", config, "--no-plots", "--out", "second"]) == 0
  assert ((work / "first" / "timeseries.csv").read_bytes()
          == (tmp_path / "second" / "timeseries.csv").read_bytes())
  (work / "ref.csv").write_text("time_s,angle_deg\n0,90\n0.4,110\n0.8,95\n")
  capsys.readouterr()
  assert main(["run", "--config", config]) == 2
  assert "the file has changed since" in capsys.readouterr().err


@pytest.mark.parametrize("damage, field", [
    (lambda r: r["stimulation"].update(recruitment="cubic"), "StimulationParams.recruitment"),
    (lambda r: r.update(overrides=["body.mass_kg=3"]), "run.overrides"),
    (lambda r: r.update(preset="nosuch"), "run.preset"),
])
def test_a_damaged_config_json_is_one_line_naming_the_field(tmp_path, capsys, damage, field):
  from fesmj.cli import main
  assert main(["run", "--duration-s", "0.2", "--no-plots", "--out", str(tmp_path / "a")]) == 0
  path = tmp_path / "a" / "config.json"
  data = json.loads(path.read_text())
  damage(data["run"])
  path.write_text(json.dumps(data))
  capsys.readouterr()
  assert main(["run", "--config", str(path)]) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert len(err) == 1 and field in err[0], err
