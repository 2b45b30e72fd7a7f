"""Issue 22, items 4 and 5: inputs are read as written, and ``fesmj run --config`` reruns what
its file describes or refuses. Every case gives one line naming the input, exit status 2, no
traceback, and leaves a folder written before as it was."""

import copy
import json
import shlex
from pathlib import Path

import pytest

from cli_errors import one_error_line

import fesmj
from fesmj.cli import main
from fesmj.config import RunConfig
from fesmj.errors import InputError
from fesmj.records import parse_decimal, parse_whole

# A short closed-loop run on the twin (about 0.1 s of wall time).
QUICK_RUN = ["run", "steps", "--controller", "pid", "--backend", "analytic", "--duration-s", "0.3",
             "--no-plots"]


def _one_error_line(capsys, argv, status=2):
  """Its single stderr line: :func:`cli_errors.one_error_line`."""
  return one_error_line(capsys, argv, status)[0]


def _snapshot(folder: Path) -> dict:
  return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def earlier_run(tmp_path_factory):
  """A run folder written before the bad command, and its config.json as read."""
  folder = tmp_path_factory.mktemp("earlier") / "run"
  assert main(QUICK_RUN + ["--json", "--out", str(folder)]) == 0
  return folder


def _refused_and_kept(capsys, argv, earlier_run):
  """The bad command's one line, after checking it left the earlier folder byte for byte."""
  before = _snapshot(earlier_run)
  line = _one_error_line(capsys, argv + ["--out", str(earlier_run)])
  assert _snapshot(earlier_run) == before
  return line


# -- One reader of a number: a plain decimal, nothing Python's float() reads otherwise --------

@pytest.mark.parametrize("text, value", [("0.5", 0.5), ("-2", -2.0), ("1e-3", 1e-3),
                                          (".25", 0.25), ("7.", 7.0), (" +3E+2 ", 300.0)])
def test_a_plain_decimal_reads_as_its_value(text, value):
  assert parse_decimal(text, "x") == value


@pytest.mark.parametrize("text", ["0_5", "1_000", "١٢", "٣.٥", "0x10", "5.0.1", "e3", "", "½",
                                  "1e5_0", ["1"]])
def test_what_is_not_a_plain_decimal_is_refused_naming_the_field(text):
  with pytest.raises(InputError) as info:
    parse_decimal(text, "joint.damping_nms", "N m s/rad")
  assert info.value.field == "joint.damping_nms" and info.value.value == text
  assert "plain decimal" in info.value.allowed and "(N m s/rad)" in info.value.allowed


@pytest.mark.parametrize("text", ["nan", "-inf", "Infinity", "1e999"])
def test_non_finite_numbers_are_refused_as_not_finite(text):
  with pytest.raises(InputError, match="a finite number"):
    parse_decimal(text, "body.mass_kg")


def test_a_whole_number_is_digits_only():
  assert parse_whole("1000", "--seed") == 1000 and parse_whole("-7", "--n") == -7
  for text in ("1_000", "١٠٠٠", "1.0", "1e3"):
    with pytest.raises(InputError, match="in digits 0-9"):
      parse_whole(text, "--seed", "an integer >= 0")


@pytest.mark.parametrize("extra, named", [
    (["--set", "joint.damping_nms=0_5"], "joint.damping_nms='0_5'"),
    (["--set", "body.mass_kg=٣"], "body.mass_kg='٣'"),
    (["--set", "ctrl.period_s=1_0e-4"], "ctrl.period_s='1_0e-4'"),
    (["--set", "scenario.duration_s=0_2"], "scenario.duration_s='0_2'"),
    (["--seed", "1_000"], "--seed='1_000'"),
    (["--seed", "١"], "--seed='١'"),
    (["--timestep-s", "1_0e-5"], "--timestep-s='1_0e-5'"),
    (["--set", "stim.pulse_width_us=1e-300"], "stim.pulse_width_us=1e-300"),
    (["--set", "stim.pulse_width_us=9.5"], "stim.pulse_width_us=9.5"),
])
def test_run_refuses_numbers_not_written_as_plain_decimals(capsys, earlier_run, extra, named):
  line = _refused_and_kept(capsys, QUICK_RUN + extra, earlier_run)
  assert named in line, line


def test_the_shortest_pulse_width_is_the_shortest_a_cited_device_delivers():
  from fesmj.stimulator import StimulationParams
  from fesmj.stimulator.params import STIM_MIN_PULSE_WIDTH_US
  assert StimulationParams(pulse_width_us=STIM_MIN_PULSE_WIDTH_US).pulse_width_us == 10.0
  with pytest.raises(InputError, match=r">= 10 and <= 500 \(us\)"):
    StimulationParams().with_overrides({"pulse_width_us": "9.99"})


def test_compare_refuses_a_number_with_an_underscore(capsys):
  line = _one_error_line(capsys, ["compare", "--set", "scenario.quad_ma=4_0"])
  assert "scenario.quad_ma='4_0'" in line


def test_a_reference_csv_cell_with_an_underscore_is_refused_naming_line_and_column(
    capsys, tmp_path, earlier_run):
  csv = tmp_path / "ref.csv"
  csv.write_text("time_s,angle_deg\n0,90\n1_0,95\n")
  line = _refused_and_kept(capsys, ["run", "--reference", str(csv), "--no-plots"], earlier_run)
  assert "time_s (line 3)='1_0'" in line and "plain decimal" in line


# -- Preset files: read as written ------------------------------------------------------------

def _preset(tmp_path, text, name="preset.json"):
  path = tmp_path / name
  path.write_text(text)
  return str(path)


@pytest.mark.parametrize("text, named", [
    ('{"base": ["paper"]}', "base=['paper']"),
    ('{"base": {"name": "paper"}}', "base={'name': 'paper'}"),
    ('{"base": "paper", "settings": ' + "[" * 100_000 + "]" * 100_000 + "}", "nested too deep"),
    ('{"base": "paper", "settings": {"joint.damping_nms": {"value": "0.3", "source": "a"}, '
     '"joint.damping_nms": {"value": "0.6", "source": "b"}}}', "key='joint.damping_nms'"),
    ('{"base": "paper", "base": "winter"}', "key='base'"),
    ('{"base": "paper", "settings": {"body.mass_kg": {"value": 7, "source": "scale", '
     '"unit": "lb"}}}', "settings.body.mass_kg.unit='lb'"),
    ('{"base": "paper", "settings": {"body.mass_kg": {"value": [3], "source": "a"}}}',
     "settings.body.mass_kg.value=[3]"),
    ('{"base": "paper", "settings": {"body.mass_kg": {"value": NaN, "source": "a"}}}',
     "value='NaN'"),
    ('{"base": "paper", "settings": {"joint.damping_nms": {"value": "0_5", "source": "a"}}}',
     "joint.damping_nms='0_5'"),
])
def test_a_preset_file_is_read_as_written_or_refused(capsys, tmp_path, earlier_run, text, named):
  path = _preset(tmp_path, text)
  line = _refused_and_kept(capsys, QUICK_RUN + ["--preset", path], earlier_run)
  assert named in line, line


def test_a_deep_toml_preset_is_one_line(capsys, tmp_path):
  path = _preset(tmp_path, 'base = "paper"\nx = ' + "[" * 100_000 + "]" * 100_000 + "\n",
                 "deep.toml")
  assert "nested too deep" in _one_error_line(capsys, ["list", "--preset", path])


def test_a_preset_files_numbers_keep_their_value(tmp_path):
  from fesmj.presets import load_preset_file
  path = _preset(tmp_path, '{"base": "winter", "settings": {"joint.damping_nms": {"value": 0.43, '
                           '"source": "a"}, "body.mass_kg": {"value": "3.7", "source": "b"}}}')
  preset, _ = load_preset_file(path)
  assert preset.overrides()["joint.damping_nms"] == "0.43"
  config = RunConfig.parse({}, preset=path)
  assert config.plant.joint.damping_nms == 0.43 and config.plant.body.mass_kg == 3.7
  assert config.preset == "winter"


# -- fesmj optimal: what it would ignore, and options it does not have ------------------------

@pytest.mark.parametrize("extra, named, allowed", [
    (["--set", "opt.max_iterations=1.5"], "opt.max_iterations=1.5", "a whole number >= 1"),
    (["--set", "ctrl.xi_q=0.15"], "ctrl.xi_q='0.15'", "it runs no controller"),
    (["--set", "ctrl.period_s=0.02"], "ctrl.period_s='0.02'", "opt.period_s"),
    (["--set", "sensor.kind=imu"], "sensor.kind='imu'", "reads no sensor"),
    (["--sensor", "goniometer"], "unrecognized arguments: --sensor", ""),
    (["--set", "stim.pulse_width_us=1e-300"], "stim.pulse_width_us=1e-300", ">= 10"),
    (["--set", "opt.charge_weight=1_0"], "opt.charge_weight='1_0'", "plain decimal"),
])
def test_optimal_refuses_what_it_would_ignore_or_misread(capsys, earlier_run, extra, named,
                                                        allowed):
  line = _refused_and_kept(capsys, ["optimal", "steps", "--duration-s", "0.4"] + extra,
                           earlier_run)
  assert named in line and allowed in line, line


@pytest.mark.parametrize("scenario", ["reference", "stairs"])
def test_optimal_names_no_option_it_does_not_have(capsys, scenario):
  line = _one_error_line(capsys, ["optimal", scenario])
  assert f"scenario='{scenario}'" in line and "steps, onoff, gait" in line
  assert "or --reference FILE.csv" in line  # the option it has for any other reference


def test_nmpc_iterations_are_whole_too():
  import controllers
  with pytest.raises(InputError, match="ctrl.max_iterations=2.5 is not allowed: a whole number"):
    controllers.make_controller("nmpc", {"max_iterations": "2.5"},
                                stim=fesmj.StimulationParams(), plant=fesmj.PlantParams())


# -- fesmj run --config: reruns what the file describes, or refuses --------------------------

def _damaged_config(earlier_run, tmp_path, damage):
  data = json.loads((earlier_run / "config.json").read_text())
  damage(data)
  path = tmp_path / "config.json"
  path.write_text(json.dumps(data))
  return str(path)


@pytest.mark.parametrize("damage, named", [
    (lambda d: d["run"]["plant"]["joint"].pop("damping_nms"),
     "config.json run.plant.joint='without damping_nms'"),
    (lambda d: d["run"]["stimulation"].pop("command_latency_s"),
     "config.json run.stimulation='without command_latency_s'"),
    (lambda d: d["run"]["sensor"].pop("kind"), "config.json run.sensor='without kind'"),
    (lambda d: d["run"].pop("sensor"), "config.json run='without sensor'"),
    (lambda d: d["run"].pop("profile"), "config.json run='without profile'"),
    (lambda d: d["run"]["solver"].pop("integrator"), "config.json run.solver='without integrator'"),
    (lambda d: d["run"]["scenario"].pop("reference_sha256"),
     "config.json run.scenario='without reference_sha256'"),
    (lambda d: d["run"].update(profile="bogus"), "config.json run.profile='bogus'"),
    (lambda d: d["run"]["solver"].update(record_every=1e12),
     "config.json run.solver.record_every=1000000000000.0"),
    (lambda d: d["run"]["solver"].update(record_every=3_000_000),
     "config.json run.solver.record_every=3000000"),
    (lambda d: d["run"]["solver"].update(record_every=0), "config.json run.solver.record_every=0"),
    (lambda d: d["run"].update(seed=-4), "config.json run.seed=-4"),
    (lambda d: d["run"]["solver"].update(speed=2), "config.json run.solver.speed=2"),
    (lambda d: d["versions"].update(fesmj="99.0"), "versions.fesmj='99.0'"),
    (lambda d: d["versions"].pop("fesmj"), "versions.fesmj=None"),
])
def test_a_config_with_a_key_missing_or_out_of_range_is_refused_naming_it(
    capsys, tmp_path, earlier_run, damage, named):
  path = _damaged_config(earlier_run, tmp_path, damage)
  line = _refused_and_kept(capsys, ["run", "--config", path, "--no-plots"], earlier_run)
  assert named in line, line


def test_a_config_of_a_newer_fesmj_says_which_to_rerun_it_with(capsys, tmp_path, earlier_run):
  path = _damaged_config(earlier_run, tmp_path, lambda d: d["versions"].update(fesmj="0.10.2"))
  line = _one_error_line(capsys, ["run", "--config", path])
  assert f"fesmj {fesmj.__version__} or earlier" in line and "with fesmj 0.10.2" in line
  older = _damaged_config(earlier_run, tmp_path, lambda d: d["versions"].update(fesmj="0.0.9"))
  assert main(["run", "--config", older, "--json"]) == 0  # an older one is read key by key
  capsys.readouterr()


def test_the_missing_key_is_not_filled_in_the_library_either(earlier_run):
  run = json.loads((earlier_run / "config.json").read_text())["run"]
  assert RunConfig.from_json(copy.deepcopy(run)).plant.joint.damping_nms == 0.5
  del run["plant"]["joint"]["damping_nms"]
  with pytest.raises(InputError, match="without damping_nms"):
    RunConfig.from_json(run)


def _as_optimal_folder(data):
  # The keys an optimal folder's config.json adds to a run's (fesmj.physical_limit.optimal_run).
  data.update(controller="optimal", command=["fesmj", "optimal", "steps", "--duration-s", "0.3"],
              sequence=dict(time_s=[0.0], current_q_ma=[12.0], current_h_ma=[0.0]))


@pytest.mark.parametrize("damage, says", [
    (_as_optimal_folder, "open-loop replay"),
    (lambda d: d.update(command=["fesmj", "compare", "ramp"]), "fesmj compare's"),
])
def test_a_config_of_another_command_is_refused_with_the_command_to_run(
    capsys, tmp_path, earlier_run, damage, says):
  path = _damaged_config(earlier_run, tmp_path, damage)
  line = _refused_and_kept(capsys, ["run", "--config", path, "--no-plots"], earlier_run)
  data = json.loads(Path(path).read_text())
  assert says in line and line.endswith(f"rerun it with: {shlex.join(data['command'])}"), line


@pytest.mark.slow
def test_the_config_of_a_real_optimal_folder_is_refused_and_names_its_command(
    capsys, tmp_path, earlier_run, monkeypatch):
  out = tmp_path / "limit"
  argv = ["optimal", "steps", "--duration-s", "0.4", "--set", "opt.period_s=0.05", "--set",
          "opt.step_s=0.01", "--json", "--out", str(out)]
  monkeypatch.setattr("sys.argv", ["fesmj", *argv])  # the command fesmj optimal records
  assert main(argv) == 0
  capsys.readouterr()
  line = _refused_and_kept(capsys, ["run", "--config", str(out / "config.json"), "--no-plots"],
                           earlier_run)
  assert "open-loop replay" in line, line
  assert line.endswith(f"rerun it with: {shlex.join(['fesmj', *argv])}"), line


@pytest.mark.parametrize("bound", ["9_00,1100", "900", "900,1e999", "٩٠٠,1100"])
def test_identify_bounds_are_two_plain_decimals(capsys, tmp_path, bound):
  argv = ["identify", str(tmp_path / "rec.csv"), "--fit", "quadriceps.max_force_n",
          "--bound", f"quadriceps.max_force_n={bound}"]
  line = _one_error_line(capsys, argv)
  assert f"--bound quadriceps.max_force_n='{bound}'" in line and "plain decimals" in line, line
