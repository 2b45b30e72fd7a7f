"""A controller and a reference as the loop's command source.

:class:`ClosedLoop` turns a controller object (anything with the :class:`controllers.Controller`
call signature and a ``signals`` attribute) and a reference into the command source of
:func:`fesmj.loop.simulate.simulate`, and logs the controller's signals at every sample; the
loop holds each command for the control period on either backend. Controllers are passed in,
never looked up by name here.

Each call's wall time, and its measurement-to-command part, are kept
(:attr:`ClosedLoop.call_s`, :attr:`ClosedLoop.compute_s`) for the run's computation figures
(:func:`computation_metrics`); nothing the loop simulates reads them.

May use: numpy.
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["ClosedLoop", "held_signals", "computation_metrics", "MEASURED_METRICS"]


class ClosedLoop:
  """A command source for :func:`fesmj.loop.simulate.simulate`: controller + reference.

  Every call samples the reference at the call's time, calls the controller with the measured
  angle and velocity, and logs (t, Theta_d, dTheta_d, s, u). ``signals_at`` returns the logged
  values held (zero-order) at given times, as the loop holds the command.
  """

  def __init__(self, controller, reference):
    self.controller = controller
    self.reference = reference
    self._log: list[tuple[float, float, float, float, float]] = []
    #: the controller's computation budget (s), which the loop simulates
    #: (:func:`fesmj.loop.simulate.simulate`): a :class:`controllers.Controller`'s
    #: ``budget_s``; an object without one (a replayed sequence) computes nothing per sample.
    self.budget_s = float(getattr(controller, "budget_s", 0.0))
    #: the wall time (s) from each measurement to its command (the controller's
    #: ``last_feedback_s`` where it declares one, else its whole call), measured beside the
    #: simulation and never read by it (the loop simulates the controller's declared budget
    #: instead); empty when a compiled loop ran the law (:meth:`set_log`).
    self.compute_s: list[float] = []
    #: the wall time (s) of each whole call, a preparation for the next sample included.
    self.call_s: list[float] = []

  def __call__(self, time_s: float, angle_rad: float, velocity_rad_s: float):
    ref_angle, ref_rate = self.reference(time_s)
    started = time.perf_counter()
    command = self.controller(time_s, angle_rad, velocity_rad_s, ref_angle, ref_rate)
    whole = time.perf_counter() - started
    # A law that prepares its next step after sending this command says how long the
    # measurement-to-command part took; else the whole call is that part.
    feedback = getattr(self.controller, "last_feedback_s", None)
    self.compute_s.append(whole if feedback is None else float(feedback))
    self.call_s.append(whole)
    sig = self.controller.signals
    self._log.append((time_s, ref_angle, ref_rate, sig.s, sig.u))
    return command

  def set_log(self, log: np.ndarray) -> None:
    """Replaces the sample log with one a compiled loop kept, an (n, 5) array of (t, ref, ref
    rate, s, u) (:func:`fesmj.loop.fast.run_compiled`)."""
    self._log = np.asarray(log, dtype=float).reshape(-1, 5)

  def signals_at(self, time_s: np.ndarray) -> dict[str, np.ndarray]:
    """(N,) arrays ``s`` (rad/s) and ``u`` (-) held from the last sample at or before each time."""
    return held_signals(np.array(self._log, dtype=float).reshape(-1, 5), time_s)


def held_signals(log: np.ndarray, time_s: np.ndarray) -> dict[str, np.ndarray]:
  """``s`` and ``u`` of a (n, 5) sample log (t, ref, ref rate, s, u), zero-order held at
  ``time_s``."""
  if not len(log):
    nan = np.full(len(time_s), np.nan)
    return dict(s=nan, u=nan)
  idx = np.clip(np.searchsorted(log[:, 0], time_s + 1e-12, side="right") - 1, 0, len(log) - 1)
  return dict(s=log[idx, 3], u=log[idx, 4])


#: The keys of :func:`computation_metrics` that are measured on this machine, not simulated:
#: they differ from run to run (as ``wall_s`` does); every other metric of a run does not.
MEASURED_METRICS = ("computation_median_s", "computation_p99_s", "computation_max_s",
                    "over_budget_samples", "computation_whole_p99_s", "computation_whole_max_s")


def computation_metrics(compute_s, budget_s: float, call_s=None) -> dict:
  """The measured computation per sample against the budget the loop simulated: the median,
  99th percentile (numpy's linear interpolation) and maximum wall time (s) from each
  measurement to its command, and how many exceeded ``budget_s``; the 99th percentile and
  maximum of the whole calls ``call_s`` (default ``compute_s``: a preparation for the next
  sample included, which must fit the sampling period); the times None when none were measured
  (a compiled loop ran the law). Measured on this machine beside the simulation: they say
  whether a device could run the law within its budget, and never change the result."""
  t = np.asarray(compute_s, dtype=float)
  whole = t if call_s is None else np.asarray(call_s, dtype=float)
  measured = bool(t.size)
  return dict(computation_budget_s=float(budget_s),
              computation_median_s=float(np.median(t)) if measured else None,
              computation_p99_s=float(np.percentile(t, 99.0)) if measured else None,
              computation_max_s=float(t.max()) if measured else None,
              computation_samples=int(t.size),
              over_budget_samples=int(np.sum(t > budget_s)) if measured else None,
              computation_whole_p99_s=(float(np.percentile(whole, 99.0)) if measured
                                       else None),
              computation_whole_max_s=float(whole.max()) if measured else None)
