"""When each stimulation value reaches each muscle: the exact loop's timing as segments.

The optimiser's decision is one pair of currents per control instant (one per pulse of a
device, one per ``ctrl.period_s`` of the ideal stimulator). :func:`loop_segments` follows the
loop of :mod:`fesmj.loop.delivery` step by step, with the same arithmetic (pulse onsets
floor(m h f + 1e-9), the command latency, the electromechanical delays, the pulse train's
active window timed from the pulse's onset), and cuts the run into segments over which each
muscle is driven by one command (or by none) with its chemical input on or off throughout.
Within a segment the optimiser holds the inputs, as the exact loop does at every physics step.

May use: :mod:`fesmj.loop.delivery`, numpy.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["Segment", "LoopTiming", "loop_segments", "pulse_driven_timing", "cut_segments",
           "split_segments"]


@dataclasses.dataclass(frozen=True)
class Segment:
  """Physics steps [start, start + steps) over which muscle i is driven by command
  ``command[i]`` (an index of the control instants; -1: no input, u_ch = -U_r, alpha = 0).
  ``release[i]``: a pulse-driven muscle's release R_i if a pulse reaches it in this segment
  (one step long), else 0 (:func:`fesmj.loop.delivery.pulse_release`)."""

  start: int
  steps: int
  command: tuple[int, int]
  release: tuple[float, float] = (0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class LoopTiming:
  """The loop's timing, in physics steps of ``timestep_s`` (as :func:`fesmj.loop.delivery.
  make_pipeline` rounds them).

  Attributes:
    timestep_s: the physics step h (s).
    device: a stimulator device (pulses at its onsets) rather than the ideal stimulator.
    on_pulses: the controller samples at the pulse onsets (else every ``control_steps``).
    control_steps: the control period in steps (ignored with ``on_pulses``).
    frequency_hz: the pulse rate f (Hz).
    latency_steps, emd_steps: the command latency and each muscle's electromechanical delay.
    pulse_train: u_ch = +U_c only for ``pulse_active_s`` after each pulse.
    pulse_active_s: that window (s).
    pulsed: per muscle, a pulse-driven activation (``activation.model`` ding2003): its input
      is each pulse's release in the step the pulse reaches it, its recruitment held between.
    release_time_s, r0: per muscle, tau_c (s) and R0 of its facilitation
      R_i = 1 + (R0 - 1) exp(-(t_i - t_(i-1)) / tau_c), every pulse of the schedule taken as
      delivered (the optimiser decides whether its current is above 0).
  """

  timestep_s: float
  device: bool
  on_pulses: bool
  control_steps: int
  frequency_hz: float
  latency_steps: int
  emd_steps: tuple[int, int]
  pulse_train: bool
  pulse_active_s: float
  pulsed: tuple[bool, bool] = (False, False)
  release_time_s: tuple[float, float] = (0.02, 0.02)
  r0: tuple[float, float] = (1.0, 1.0)


def pulse_driven_timing(plant_params) -> dict:
  """The :class:`LoopTiming` fields of the muscles' activations (``pulsed``,
  ``release_time_s``, ``r0``) from the plant's parameters."""
  muscles = (plant_params.quadriceps.activation, plant_params.hamstrings.activation)
  return dict(pulsed=tuple(a.pulse_driven for a in muscles),
              release_time_s=tuple(float(a.release_time_s) for a in muscles),
              r0=tuple(float(a.r0) for a in muscles))


def _onsets(m: np.ndarray, h: float, f: float) -> np.ndarray:
  """:func:`fesmj.loop.delivery.pulse_onset` of each step m >= 0 (vectorised, same arithmetic)."""
  idx = np.floor(m * h * f + 1e-9)
  new = np.ones(len(m), dtype=bool)
  new[1:] = idx[1:] > np.floor((m[1:] - 1) * h * f + 1e-9)
  return new


def loop_segments(timing: LoopTiming, n_steps: int) -> tuple[list[Segment], np.ndarray]:
  """The segments of a run of ``n_steps`` physics steps, and the control instants (steps)."""
  h, f = timing.timestep_s, timing.frequency_hz
  n = np.arange(n_steps)
  instant = _onsets(n, h, f) if timing.on_pulses else (n % timing.control_steps == 0)
  instants = np.flatnonzero(instant)
  command = np.cumsum(instant) - 1
  m = n - timing.latency_steps
  delivered = np.full(n_steps, -1)
  onset = np.full(n_steps, -1)
  if timing.device:
    ok = m >= 0
    pulse = np.zeros(n_steps, dtype=bool)
    pulse[ok] = _onsets(m[ok], h, f)
    last = np.maximum.accumulate(np.where(pulse, n, -1))
    delivered = np.where(last >= 0, command[np.maximum(last - timing.latency_steps, 0)], -1)
    onset = last
  else:
    delivered = np.where(m >= 0, command[np.maximum(m, 0)], -1)
  columns, releases = [], []
  for i, emd in enumerate(timing.emd_steps):
    e = n - emd
    ok = e >= 0
    idx = np.where(ok, delivered[np.maximum(e, 0)], -1)
    release = np.zeros(n_steps)
    if timing.pulsed[i]:
      # The step a pulse reaches the muscle (a device's onset, the ideal stimulator's clock);
      # the recruitment is held between pulses, as the delivery stage holds it.
      if timing.device:
        arrives = ok & (onset[np.maximum(e, 0)] == e)
      else:
        arrives = np.zeros(n_steps, dtype=bool)
        arrives[ok] = _onsets(e[ok], h, f)
      arrives &= idx >= 0
      steps = np.flatnonzero(arrives)
      gaps = np.diff(steps) * h
      release[steps] = np.concatenate(
          [[1.0], 1.0 + (timing.r0[i] - 1.0) * np.exp(-gaps / timing.release_time_s[i])]
      )[:len(steps)]
      columns.append(np.where(ok, idx, -1))
      releases.append(release)
      continue
    releases.append(release)
    if timing.device:
      active = ~(timing.pulse_train
                 & ((e - onset[np.maximum(e, 0)]) * h >= timing.pulse_active_s))
    elif timing.pulse_train:
      t = e * h
      active = (t - np.floor(t * f) * (1.0 / f)) < timing.pulse_active_s
    else:
      active = np.ones(n_steps, dtype=bool)
    columns.append(np.where(ok & active, idx, -1))
  key = np.stack(columns, axis=1)
  pulse = np.stack(releases, axis=1)
  change = np.ones(n_steps, dtype=bool)
  change[1:] = np.any(key[1:] != key[:-1], axis=1) | np.any(pulse[1:] != pulse[:-1], axis=1)
  # A pulse's step is a segment of its own (its release is an impulse over that one step).
  change[1:] |= np.any(pulse[:-1] != 0.0, axis=1)
  starts = np.flatnonzero(change)
  ends = np.append(starts[1:], n_steps)
  segments = [Segment(int(a), int(b - a), (int(key[a, 0]), int(key[a, 1])),
                      (float(pulse[a, 0]), float(pulse[a, 1])))
              for a, b in zip(starts, ends)]
  return segments, instants


def cut_segments(segments: list[Segment], at: int) -> list[Segment]:
  """The segments from step ``at`` on, split there, counted from ``at``."""
  out = []
  for s in segments:
    end = s.start + s.steps
    if end <= at:
      continue
    start = max(s.start, at)
    out.append(dataclasses.replace(s, start=start - at, steps=end - start))
  return out


def split_segments(segments: list[Segment], at: int) -> list[Segment]:
  """The segments with a boundary at step ``at``."""
  out = []
  for s in segments:
    if s.start < at < s.start + s.steps:
      out += [dataclasses.replace(s, steps=at - s.start),
              dataclasses.replace(s, start=at, steps=s.start + s.steps - at)]
    else:
      out.append(s)
  return out
