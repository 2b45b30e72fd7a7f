"""Shared fixtures. The autouse fixture fails any test that leaves a MuJoCo callback installed
(MuJoCo's callbacks are process-global; STYLE.md principle 9)."""

# fesmj first: it chooses MUJOCO_GL (EGL, headless) before anything imports mujoco.
import fesmj  # noqa: I001

import mujoco
import pytest

from fesmj.callbacks import installed_callbacks


@pytest.fixture(autouse=True)
def no_leaked_mujoco_callbacks():
  before = installed_callbacks()
  yield
  after = installed_callbacks()
  leaked = {name: fn for name, fn in after.items() if fn is not before[name]}
  for name in leaked:  # restore first, so one leak does not fail every later test
    getattr(mujoco, f"set_{name}")(before[name])
  assert not leaked, f"test left MuJoCo callbacks installed: {sorted(leaked)}"


@pytest.fixture(scope="session")
def paper_plant():
  return fesmj.load_plant("paper")


@pytest.fixture(scope="session")
def stim():
  return fesmj.StimulationParams()


pytest_plugins = ["pytester"]
