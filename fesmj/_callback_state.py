"""MuJoCo's process-global callbacks: what is installed, and suspending them around a compile."""

from __future__ import annotations

import contextlib
from typing import Iterator

import mujoco

#: Every process-global MuJoCo callback.
CALLBACK_NAMES = ("mjcb_passive", "mjcb_control", "mjcb_contactfilter", "mjcb_sensor",
                  "mjcb_time", "mjcb_act_dyn", "mjcb_act_gain", "mjcb_act_bias")


def installed_callbacks() -> dict[str, object]:
  """The currently installed global MuJoCo callbacks, by name (None where unset)."""
  return {name: getattr(mujoco, f"get_{name}")() for name in CALLBACK_NAMES}


@contextlib.contextmanager
def callbacks_suspended() -> Iterator[None]:
  """Uninstalls every MuJoCo callback for the block and reinstalls them after, also on errors.

  Compiling a model while Python callbacks are installed can fail (MuJoCo issues #1014 and
  #1376: the compiler evaluates the model, and the callbacks meet a model they do not know).
  """
  saved = installed_callbacks()
  try:
    for name in CALLBACK_NAMES:
      getattr(mujoco, f"set_{name}")(None)
    yield
  finally:
    for name, fn in saved.items():
      getattr(mujoco, f"set_{name}")(fn)
