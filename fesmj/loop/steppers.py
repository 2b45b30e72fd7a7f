"""One physics step of either backend: MuJoCo's own integrator on the MJCF, or the twin's kernel
(:mod:`fesmj.twin.kernel`) with the same method (:class:`TwinMethod`). State in the twin's
layout (:data:`fesmj.layouts.STATE_NAMES`).

May use: mujoco, :mod:`fesmj.twin`, :mod:`fesmj.layouts`, :mod:`fesmj.plant`,
:mod:`fesmj.loop.results`.
"""

from __future__ import annotations

import enum
from typing import Sequence

import mujoco

from fesmj.errors import InputError
from fesmj.layouts import pack_plant
from fesmj.loop.results import KneeState
from fesmj.plant.model import Plant
from fesmj.twin import kernel as twin_kernel

__all__ = ["TwinMethod"]


class MujocoStepper:
  """Steps the compiled MJCF with MuJoCo's own integrator; state in the analytic layout."""

  def __init__(self, plant: Plant, initial: KneeState):
    self.plant = plant
    m = plant.model
    self.d = mujoco.MjData(m)
    d = self.d
    mujoco.mj_resetDataKeyframe(m, d, m.key("rest").id)
    self._where = [(int(a), int(b)) for a, b in plant.state_addresses()]
    arrays = (d.act, d.qpos, d.qvel)
    for (source, index), value in zip(self._where, initial.as_vector()):
      arrays[source][index] = value
    self._iq, self._ih = plant.actuator_ids
    self._steps = 0
    self._h = m.opt.timestep

  def state(self) -> list[float]:
    """The state in :data:`fesmj.layouts.STATE_NAMES` order, read where it lives in mjData
    (:meth:`fesmj.plant.model.Plant.state_addresses`)."""
    arrays = (self.d.act, self.d.qpos, self.d.qvel)
    return [float(arrays[source][index]) for source, index in self._where]

  def step(self, u: Sequence[float]) -> bool:
    d = self.d
    d.userdata[self._iq], d.ctrl[self._iq], d.userdata[self._ih], d.ctrl[self._ih] = u
    mujoco.mj_step(self.plant.model, d)
    self._steps += 1
    # MuJoCo resets mjData (time back to 0) when it meets a bad state; catch that here.
    return abs(d.time - self._steps * self._h) < 0.5 * self._h

  def warnings(self) -> dict[str, int]:
    return {mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(self.d.warning)
            if w.number}


class TwinMethod(enum.Enum):
  """The twin's fixed step, after the plant's MuJoCo integrator (:mod:`fesmj.twin.kernel`)."""

  RK4 = "rk4"                      # MuJoCo's RK4 tableau
  EULER_IMPLICIT_DAMPING = "euler"  # Euler with eulerdamp (default), implicit, implicitfast
  EULER_EXPLICIT_DAMPING = "euler_explicit_damping"  # Euler with eulerdamp disabled

  @classmethod
  def for_plant(cls, plant: Plant) -> "TwinMethod":
    if plant.integrator == "RK4":
      return cls.RK4
    if plant.integrator not in ("Euler", "implicit", "implicitfast"):
      raise InputError("integrator", plant.integrator, "RK4, Euler, implicit or implicitfast")
    if plant.euler_damping_implicit or plant.integrator != "Euler":
      return cls.EULER_IMPLICIT_DAMPING
    return cls.EULER_EXPLICIT_DAMPING


class TwinStepper:
  """Fixed steps of :mod:`fesmj.twin.kernel` with the plant's MuJoCo integrator: RK4 (the
  same tableau) or MuJoCo's semi-implicit Euler (Euler, implicit, implicitfast)."""

  def __init__(self, plant: Plant, initial: KneeState):
    self.packed = pack_plant(plant.params)
    self.h = plant.timestep_s
    self.x = tuple(initial.as_vector())
    self.method = TwinMethod.for_plant(plant)

  def state(self) -> list[float]:
    return list(self.x)

  def step(self, u: Sequence[float]) -> bool:
    if self.method is TwinMethod.RK4:
      self.x = twin_kernel.rk4_step(self.x, u[0], u[1], u[2], u[3], self.h, self.packed)
    else:
      self.x = twin_kernel.semi_implicit_euler_step(
          self.x, u[0], u[1], u[2], u[3], self.h, self.packed,
          self.method is TwinMethod.EULER_IMPLICIT_DAMPING)
    return True

  def warnings(self) -> dict[str, int]:
    return {}
