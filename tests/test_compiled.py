"""The compiled (numba) muscle callback against the Python reference path: bit for bit."""

import ctypes
import subprocess
import sys

import mujoco
import numpy as np
import pytest

import fesmj
from fesmj.plant import compiled
from fesmj.plant.callback_state import installed_callbacks
from fesmj.plant.callbacks import muscle_callbacks
from fesmj.scenarios.open_loop import SCENARIOS
from fesmj.loop.closed_loop import ClosedLoop

pytestmark = pytest.mark.skipif(not compiled.available(), reason="numba is not installed")


def test_struct_offsets_are_derived_and_hold_on_new_instances(paper_plant):
  offsets = compiled.struct_offsets(paper_plant.model)
  assert set(offsets) == {f"data.{f}" for f in compiled.DATA_FIELDS} | {
      f"model.{f}" for f in compiled.MODEL_FIELDS}
  assert all(v % 8 == 0 for v in offsets.values())
  assert len({v for k, v in offsets.items() if k.startswith("data.")}) == len(compiled.DATA_FIELDS)
  d = mujoco.MjData(paper_plant.model)
  for field in compiled.DATA_FIELDS:
    word = ctypes.c_uint64.from_address(d._address + offsets[f"data.{field}"]).value
    assert word == getattr(d, field).ctypes.data


def _runs(plant, stim, source, **kwargs):
  return [fesmj.simulate(plant, stim, source, acceleration=path, **kwargs)
          for path in ("plain", "compiled")]


def _assert_identical(a, b):
  for name in ("angle_rad", "velocity_rad_s", "stiffness_n_per_m", "force_n", "alpha"):
    assert np.array_equal(getattr(a, name), getattr(b, name)), name


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
@pytest.mark.parametrize("integrator", ["RK4", "Euler"])
def test_compiled_path_is_bit_identical_open_loop(stim, scenario, integrator):
  plant = fesmj.load_plant("paper", integrator=integrator)
  scen = SCENARIOS[scenario].resolved(stim)
  python, fast = _runs(plant, stim, fesmj.open_loop(scen.command), duration_s=2.0,
                       control_period_steps=10)
  _assert_identical(python, fast)


def test_compiled_path_is_bit_identical_in_closed_loop(paper_plant, stim):
  import controllers
  from fesmj.scenarios.references import StepReference
  runs = []
  for path in ("plain", "compiled"):  # compiled: the compiled loop and callback
    ctrl = controllers.make_controller("hosm", stim=stim)
    loop = ClosedLoop(ctrl, StepReference(holds=((0.3, 3.0, 120.0),)))
    runs.append(fesmj.simulate(paper_plant, stim, loop, duration_s=1.5, acceleration=path))
  _assert_identical(*runs)
  assert runs[0].angle_deg.max() > 100  # it moved


def test_compiled_block_restores_the_previous_callback_on_errors(paper_plant):
  with pytest.raises(ZeroDivisionError):
    with compiled.compiled_muscle_callbacks(paper_plant):
      assert installed_callbacks()["mjcb_act_dyn"] is not None
      raise ZeroDivisionError("inside the block")
  assert installed_callbacks()["mjcb_act_dyn"] is None


def test_auto_uses_python_when_another_callback_is_installed(paper_plant, stim):
  # The compiled callback cannot delegate calls for other models; nested blocks take the
  # Python path, which can.
  with muscle_callbacks(paper_plant):
    with pytest.raises(RuntimeError, match="another mjcb_act_dyn"):
      with compiled.compiled_muscle_callbacks(paper_plant):
        pass
    run = fesmj.simulate(paper_plant, stim, fesmj.open_loop(lambda t: fesmj.StimulationCommand()),
                         duration_s=0.01)
  assert len(run.time_s) == 101


def test_bad_callback_path_is_an_input_error(paper_plant, stim):
  with pytest.raises(fesmj.InputError, match="acceleration='numba'.*auto, compiled, plain"):
    fesmj.simulate(paper_plant, stim, fesmj.open_loop(lambda t: fesmj.StimulationCommand()),
                   duration_s=0.01, acceleration="numba")


def test_compiled_code_is_cached_on_disk(tmp_path):
  code = ("import fesmj; from fesmj.plant import compiled; p = fesmj.load_plant('paper'); "
          "c = compiled.compiled_muscle_callbacks(p); print(c._cfunc.cache_hits)")
  env = {**__import__("os").environ, "FESMJ_CACHE_DIR": str(tmp_path)}
  first = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
  second = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
  assert first.returncode == 0 and second.returncode == 0, first.stderr + second.stderr
  assert first.stdout.strip() == "0" and second.stdout.strip() == "1"
  assert len(list(tmp_path.glob("fesmj_act_dyn_*.py"))) == 1


def _tracking_pair(**kwargs):
  from fesmj.tracking import run_tracking
  return [run_tracking(fast=fast, **kwargs) for fast in (False, True)]


@pytest.mark.parametrize("backend", ["mujoco", "analytic"])
@pytest.mark.parametrize("scenario, overrides, integrator", [
    ("steps", {}, None),
    ("onoff", {"stim.mode": "pulse_train", "stim.recruitment": "smoothstep"}, None),
    ("steps", {"ctrl.period_s": "1e-3", "ctrl.max_rate_per_s": "40"}, "Euler"),
    ("steps", {}, "implicitfast")])
def test_compiled_closed_loop_is_bit_identical_to_the_python_loop(scenario, overrides,
                                                                  integrator, backend):
  python, fast = _tracking_pair(scenario=scenario, duration_s=4.5, overrides=overrides,
                                integrator=integrator, backend=backend)
  for name in ("time_s", "angle_rad", "velocity_rad_s", "force_n", "stiffness_n_per_m",
               "current_ma", "alpha", "chemical_input_per_s", "pulse_width_us"):
    assert np.array_equal(getattr(python.sim, name), getattr(fast.sim, name)), name
  assert np.array_equal(python.sliding, fast.sliding)
  assert np.array_equal(python.control, fast.control)
  assert python.metrics["hold_rms_error_deg"] == fast.metrics["hold_rms_error_deg"]


def test_compiled_loop_only_where_it_applies():
  import controllers
  from fesmj.loop import fast as fastloop
  stim = fesmj.StimulationParams()
  hosm = controllers.make_controller("hosm", stim=stim)
  assert fastloop.supports(hosm, "mujoco", None)
  assert fastloop.supports(hosm, "analytic", None)
  assert not fastloop.supports(hosm, "bullet", None)
  assert not fastloop.supports(hosm, "mujoco", lambda t: 0.0)
  assert not fastloop.supports(controllers.make_controller("pid", stim=stim), "mujoco", None)
  levant = controllers.make_controller("hosm", {"differentiator": "levant"}, stim=stim)
  assert not fastloop.supports(levant, "mujoco", None)


@pytest.mark.parametrize("step_s", [0.0213, 0.0934, 0.1382, 0.2011])
def test_compiled_twin_stops_at_the_joint_range_like_the_python_twin(paper_plant, stim, step_s):
  # Aggressive gains throw the twin out of its range some 0.16 s after a step at step_s; the
  # step counts of these exits (1832, 2552, 3000, 3630) include ones where n h + h and
  # (n + 1) h differ in the last bit (2552, 3630): both loops must report (n + 1) h.
  import controllers
  from fesmj.scenarios.references import StepReference
  errors = []
  for path in ("plain", "compiled"):
    ctrl = controllers.make_controller("hosm", {"max_rate_per_s": 200, "xi_q": 0.6,
                                                "xi_h": 0.6}, stim=stim)
    loop = ClosedLoop(ctrl, StepReference(holds=((step_s, 3.0, 130.0),)))
    with pytest.raises(fesmj.JointRangeExceeded) as info:
      fesmj.simulate(paper_plant, stim, loop, duration_s=1.0, backend="analytic",
                     acceleration=path)
    errors.append(info.value)
  h = paper_plant.timestep_s
  steps = round(errors[0].time_s / h)
  assert errors[0].time_s == errors[1].time_s == steps * h
  assert 0.1 < errors[0].time_s - step_s < 0.3
  assert errors[0].state == errors[1].state and str(errors[0]) == str(errors[1])
  assert np.array_equal(errors[0].partial.angle_rad, errors[1].partial.angle_rad)
  assert not paper_plant.params.range_rad[0] <= errors[0].state["theta"] <= (
      paper_plant.params.range_rad[1])


def test_compiled_loop_stops_with_time_state_and_partial_result(tmp_path, monkeypatch):
  # A 0.1 g shank with a 1e-2 s step: RK4 is unstable (natural frequency ~1000 rad/s) and the
  # state blows up; both loops must stop at the same time with the same state and partial run.
  monkeypatch.chdir(tmp_path)  # MuJoCo logs its warning to MUJOCO_LOG.TXT here
  from fesmj.tracking import run_tracking
  errors = []
  for fast in (False, True):
    with pytest.raises(fesmj.SimulationDiverged) as info:
      run_tracking("steps", fast=fast, duration_s=3.0, timestep_s=1e-2,
                   overrides={"ctrl.period_s": "1e-2", "body.mass_kg": "1e-4",
                              "body.inertia_kgm2": "1e-6"})
    errors.append(info.value)
  python, fast = errors
  assert python.time_s == fast.time_s == pytest.approx(1.12)
  assert python.state == fast.state
  assert np.array_equal(python.partial.angle_rad, fast.partial.angle_rad)


@pytest.mark.parametrize("backend", ["mujoco", "analytic"])
def test_compiled_loop_records_every_nth_step_like_the_python_loop(backend):
  # A duration that is not a whole number of recording strides, on the gait reference.
  python, fast = _tracking_pair(scenario="gait", duration_s=3.3333, record_every=7,
                                backend=backend, overrides={"ctrl.max_rate_per_s": "40"})
  assert python.sim.time_s.shape == fast.sim.time_s.shape
  assert np.array_equal(python.sim.time_s, fast.sim.time_s)
  assert np.array_equal(python.sim.angle_rad, fast.sim.angle_rad)
  assert np.array_equal(python.control, fast.control)


def test_compiled_twin_follows_euler_without_implicit_damping():
  # The third twin method (fesmj.loop.simulate.TwinMethod.EULER_EXPLICIT_DAMPING): eulerdamp off.
  import controllers
  from fesmj.loop import fast as fastloop
  from fesmj.scenarios.references import StepReference
  from fesmj.loop.simulate import KneeState, TwinMethod
  stim = fesmj.StimulationParams()
  plain_plant = fesmj.load_plant("paper", integrator="Euler")
  plant = fesmj.load_plant("paper", integrator="Euler")
  plant.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
  assert TwinMethod.for_plant(plant) is TwinMethod.EULER_EXPLICIT_DAMPING
  assert TwinMethod.for_plant(plain_plant) is TwinMethod.EULER_IMPLICIT_DAMPING
  reference = StepReference(holds=((0.2, 3.0, 120.0),))

  def fast(p):
    from fesmj.loop.delivery import make_pipeline
    from fesmj.sensors import SensorParams
    pipe = make_pipeline(p.params, stim, SensorParams(), timestep_s=p.timestep_s, n_steps=15000,
                         control_period_steps=1, seed=0)
    return fastloop.run_compiled(p, stim, controllers.make_controller("hosm", stim=stim), reference,
                             backend="analytic", duration_s=1.5, pipe=pipe,
                             record_every=1, initial=KneeState())[0]
  loop = ClosedLoop(controllers.make_controller("hosm", stim=stim), reference)
  python = fesmj.simulate(plant, stim, loop, duration_s=1.5, backend="analytic")
  explicit = fast(plant)
  _assert_identical(python, explicit)
  assert not np.array_equal(explicit.angle_rad, fast(plain_plant).angle_rad)  # the flag matters


def test_a_word_that_equals_one_instances_pointer_by_chance_is_passed_over():
  # find_words takes an offset only where every instance holds its own target: the first
  # instance's decoy at word 1 is skipped for the true field at word 3.
  import ctypes

  from fesmj.plant.compiled import find_words
  first = (ctypes.c_uint64 * 6)(0, 777, 0, 777, 0, 0)
  second = (ctypes.c_uint64 * 6)(0, 5, 0, 888, 0, 0)
  a, b = ctypes.addressof(first), ctypes.addressof(second)
  assert find_words(a, {"field": 777}) == {"field": 8}  # alone, the decoy wins
  assert find_words(a, {"field": 777}, ((b, {"field": 888}),)) == {"field": 24}
