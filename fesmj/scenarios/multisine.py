"""A slow multisine about the knee's rest: the reference of a tracking test without steps.

theta_d(t) = rest + w(t) A (1/K) sum_k sin(2 pi f_k (t - t_0) + phi_k), with K components, a
quintic blend w from 0 to 1 over ``blend_s`` from t_0 = ``rest_s`` (so the reference starts at
rest with zero velocity, as every run does), and |theta_d - rest| <= A by construction (each
component weighs 1/K). The frequencies are slow beside the knee's own dynamics (the muscle's
70-100 ms time constants, the knee's period of about 0.5 s): what such a reference tests is
whether a constant model error leaves a constant tracking error [choice, the robust-control
issue's "slow multisine"], not the loop's bandwidth.

Defaults [choice]: A = 30 deg, so that on the paper's knee (rest 90 deg) it spans 60-120 deg and
on ``physio`` (rest about 72 deg) about 42-102 deg, inside both knees' reachable ranges
(:mod:`fesmj.reach`); frequencies 0.05, 0.13 and 0.21 Hz (periods 20, 7.7 and 4.8 s, no two in
a ratio of small integers, so the sum does not repeat within the run); phases 0, 2 and 4 rad;
a 30 s run, evaluated from the end of the blend.

Evaluated in plain Python (math.sin, math.fsum), so that it is the same to the last bit on every
computer. Angles in deg at the boundary of :meth:`MultisineReference.angle_deg`, rad and rad/s
from ``__call__`` (the :class:`fesmj.scenarios.references.Reference` protocol).

May use: :mod:`fesmj.scenarios`.
"""

from __future__ import annotations

import dataclasses
import math

from fesmj.errors import InputError
from fesmj.scenarios.references import smoothstep5

__all__ = ["MultisineReference"]


@dataclasses.dataclass(frozen=True)
class MultisineReference:
  """The multisine of the module docstring.

  Attributes:
    rest_deg: the knee's rest (deg), the multisine's centre.
    amplitude_deg: A (deg), the largest distance from the rest.
    frequencies_hz, phases_rad: the components (Hz, rad), as many of each.
    rest_s, blend_s: hold at rest (s), then blend in (s).
    duration_s: the run's length (s).
  """

  rest_deg: float = 90.0
  amplitude_deg: float = 30.0
  frequencies_hz: tuple[float, ...] = (0.05, 0.13, 0.21)
  phases_rad: tuple[float, ...] = (0.0, 2.0, 4.0)
  rest_s: float = 0.5
  blend_s: float = 2.0
  duration_s: float = 30.0

  def __post_init__(self):
    if not (math.isfinite(self.amplitude_deg) and self.amplitude_deg > 0):
      raise InputError("scenario.amplitude_deg", self.amplitude_deg, "a finite angle > 0 deg")
    if len(self.frequencies_hz) != len(self.phases_rad) or not self.frequencies_hz:
      raise InputError("MultisineReference.phases_rad", self.phases_rad,
                       f"one phase per frequency ({len(self.frequencies_hz)})")

  @property
  def evaluation_start_s(self) -> float:
    """The end of the blend: the reference is the whole multisine from here (s)."""
    return self.rest_s + self.blend_s

  def _sum(self, time_s: float) -> tuple[float, float]:
    """(the components' mean, its time derivative 1/s) at ``time_s``."""
    tau = time_s - self.rest_s
    n = len(self.frequencies_hz)
    angles = [2.0 * math.pi * f * tau + p for f, p in zip(self.frequencies_hz, self.phases_rad)]
    value = math.fsum(math.sin(a) for a in angles) / n
    rate = math.fsum(2.0 * math.pi * f * math.cos(a)
                     for f, a in zip(self.frequencies_hz, angles)) / n
    return value, rate

  def angle_deg(self, time_s: float) -> float:
    return math.degrees(self(time_s)[0])

  def __call__(self, time_s: float) -> tuple[float, float]:
    w, dw = smoothstep5((time_s - self.rest_s) / self.blend_s)
    value, rate = self._sum(time_s)
    a = self.amplitude_deg
    angle = self.rest_deg + w * a * value
    velocity = (dw / self.blend_s) * a * value + w * a * rate
    return math.radians(angle), math.radians(velocity)
