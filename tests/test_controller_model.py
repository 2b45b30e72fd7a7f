"""model.* settings: the controller's model of the knee apart from the plant it drives
(fesmj.config.RunConfig.model, fesmj.tracking.prepare_run)."""

import numpy as np
import pytest

from fesmj.config import RunConfig
from fesmj.errors import InputError
from fesmj.layouts import pack_plant
from fesmj.loop.closed_loop import MEASURED_METRICS
from fesmj.tracking import prepare_run, run_tracking

GAIT = dict(preset=None, controller="implicit_smc", scenario="gait", profile="clinical")


def test_model_settings_change_the_controllers_model_and_not_the_plant():
  config = RunConfig.parse({"model.quadriceps.max_force_n": "333",
                            "model.hamstrings.electromechanical_delay_s": "0.027"}, **GAIT)
  plain = RunConfig.parse({}, **GAIT)
  assert config.plant == plain.plant  # the plant the run drives is the profile's
  assert config.model.quadriceps.max_force_n == 333.0
  assert config.model.hamstrings.electromechanical_delay_s == 0.027
  assert config.model.hamstrings.max_force_n == plain.plant.hamstrings.max_force_n
  prepared = prepare_run(config)
  assert prepared.plant.params == plain.plant
  twin = prepared.controller.predictor
  np.testing.assert_array_equal(twin.p, np.array(pack_plant(config.model), dtype=float))
  assert twin.delay_h == pytest.approx(prepared.stim.command_latency_s
                                       + prepared.controller.budget_s + 0.027, abs=1e-15)


def test_a_model_equal_to_the_plant_runs_bit_for_bit_as_none_and_another_differs():
  def metrics(over):
    m = run_tracking("steps", controller="implicit_smc", profile="clinical", backend="analytic",
                     duration_s=1.5, overrides=over).metrics
    m.pop("wall_s")
    for key in MEASURED_METRICS:  # this machine's timings, not the run's result
      m.pop(key)
    return m

  same = RunConfig.parse({}, **GAIT).plant.quadriceps.max_force_n
  base = metrics({})
  assert metrics({"model.quadriceps.max_force_n": repr(same)}) == base
  weaker = metrics({"model.quadriceps.max_force_n": repr(0.8 * same)})
  assert weaker["rms_error_deg"] != base["rms_error_deg"]


def test_model_settings_round_trip_through_the_run_record():
  config = RunConfig.parse({"model.quadriceps.max_force_n": "321"}, **GAIT)
  back = RunConfig.from_json(config.to_json())
  assert back == config and back.model.quadriceps.max_force_n == 321.0
  assert "model" not in RunConfig.parse({}, **GAIT).to_json()


def test_model_settings_are_refused_for_a_controller_without_a_model():
  config = RunConfig.parse({"model.quadriceps.max_force_n": "300"}, preset=None,
                           controller="pid", scenario="steps", profile="clinical")
  with pytest.raises(InputError, match=r"model\.quadriceps\.max_force_n.*pid"):
    prepare_run(config)
  with pytest.raises(InputError, match=r"model\.quadriceps\.bogus"):
    RunConfig.parse({"model.quadriceps.bogus": "1"}, **GAIT)


def test_the_physical_limit_refuses_a_controller_model():
  from fesmj.physical_limit import optimal_run
  config = RunConfig.parse({"model.quadriceps.max_force_n": "300"}, **GAIT)
  with pytest.raises(InputError, match=r"model\.quadriceps\.max_force_n.*fesmj optimal"):
    optimal_run(config)


def test_the_nmpc_plans_and_observes_on_the_controllers_model():
  config = RunConfig.parse({"model.quadriceps.max_force_n": "345",
                            "model.hamstrings.max_stiffness_n_per_m": "4321"},
                           preset=None, controller="nmpc", scenario="gait", profile="clinical")
  ctrl = prepare_run(config).controller
  assert ctrl.problem.plant == tuple(pack_plant(config.model))
  np.testing.assert_array_equal(ctrl.predictor.p, np.array(pack_plant(config.model), float))
  assert tuple(pack_plant(config.plant)) != ctrl.problem.plant


def test_model_settings_are_refused_where_no_controller_has_a_model(tmp_path):
  import json

  from fesmj.compare import compare_config
  from fesmj.envs.options import EnvOptions
  from fesmj.identify.report import check_settings
  from fesmj.presets import load_preset_file
  with pytest.raises(InputError, match=r"model\.quadriceps\.max_force_n.*compare"):
    compare_config(RunConfig.parse({"model.quadriceps.max_force_n": "300"}))
  with pytest.raises(InputError, match=r"model\.hamstrings\.max_force_n"):
    check_settings({"model.hamstrings.max_force_n": "300"})
  with pytest.raises(InputError, match=r"model\.quadriceps\.max_force_n.*policy"):
    EnvOptions(overrides={"model.quadriceps.max_force_n": "300"})
  path = tmp_path / "fit.json"
  path.write_text(json.dumps({"base": "physio", "settings": {
      "model.quadriceps.max_force_n": {"value": "300", "source": "[fit] a test"}}}))
  with pytest.raises(InputError, match=r"settings\.model\.quadriceps\.max_force_n"):
    load_preset_file(str(path))


def test_model_stim_settings_change_the_stimulation_the_controller_assumes_and_not_the_run():
  # Distinct values in every slot the twin reads of the stimulation (issue 26, item 2).
  over = {"model.stim.threshold_charge_uc": "7.25", "model.stim.saturation_charge_uc": "41.5",
          "model.stim.contraction_rate_per_s": "27.5", "model.stim.relaxation_rate_per_s": "13.5",
          "model.stim.pulse_active_s": "0.0135", "model.stim.recruitment": "smoothstep"}
  config = RunConfig.parse(over, **GAIT)
  plain = RunConfig.parse({}, **GAIT)
  assert config.stimulation == plain.stimulation and config.model is None
  prepared = prepare_run(config)
  assert prepared.stim == plain.stimulation  # the run's device delivers as before
  twin = prepared.controller.predictor
  assert twin.stage[2:] == (0.0135, 27.5, 13.5, 7.25, 41.5, True)
  assert twin.stage[0] == plain.stimulation.pulse_width_us  # the device's, not the model's
  again = RunConfig.from_json(config.to_json())
  assert again == config and again.model_stimulation.threshold_charge_uc == 7.25


@pytest.mark.parametrize("key, value, says", [
    ("model.stim.device", "rehamove3", "a controller knows its stimulator"),
    ("model.stim.max_current_ma", "90", "model.stim.threshold_charge_uc"),
    ("model.stim.threshold_charge_uc", "-1", ">= 0"),
])
def test_a_model_stim_setting_outside_the_muscles_response_is_refused_naming_it(key, value,
                                                                                 says):
  with pytest.raises(InputError) as err:
    RunConfig.parse({key: value}, **GAIT)
  assert err.value.field == key and says in str(err.value)


def test_model_stim_settings_are_refused_where_no_controller_has_a_model():
  with pytest.raises(InputError, match="no model.* setting with hosm"):
    prepare_run(RunConfig.parse({"model.stim.pulse_active_s": "0.011"}, preset=None,
                                controller="hosm", scenario="steps", profile="clinical"))
