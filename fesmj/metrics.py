"""Metrics of a run and the bars they are held to, in one place.

Tracking (:func:`tracking_metrics`), all angles in degrees: the error is e = Theta - Theta_d at
every recorded step; ``rms_error_deg`` and ``max_abs_error_deg`` over the scenario's evaluation
window (steps: the whole run; gait: from the end of the first full stride, so that the entry
transient is not counted); per reference step, ``settle_time_s`` is the time from the jump until
|e| stays within :data:`SETTLE_BAND_DEG` up to the next jump (None if it never does); per hold,
``hold_rms_error_deg`` is the RMS error over its last :data:`HOLD_WINDOW_S`; ``charge_mc`` is the
delivered charge per muscle, the integral of I PW f over the run (mC), a fatigue proxy.

The step bar (issue 3): every step settles within :data:`BAR_SETTLE_S` and every hold's RMS
error is at most :data:`BAR_HOLD_RMS_DEG`.

May use: numpy.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["tracking_metrics", "SETTLE_BAND_DEG", "HOLD_WINDOW_S", "BAR_SETTLE_S",
           "BAR_HOLD_RMS_DEG"]

#: |e| band (deg) that counts as settled [issue 3's bar].
SETTLE_BAND_DEG = 2.0
#: length (s) of the end of each hold over which the hold error is measured [issue 3's bar].
HOLD_WINDOW_S = 1.5
#: The step-scenario bar of issue 3: settle within 1.5 s, hold RMS <= 1 deg.
BAR_SETTLE_S = 1.5
BAR_HOLD_RMS_DEG = 1.0


def tracking_metrics(time_s: np.ndarray, angle_deg: np.ndarray, ref_deg: np.ndarray,
                     current_ma: np.ndarray, pulse_width_us: np.ndarray, *,
                     step_times_s: list[float], frequency_hz: float,
                     evaluation_start_s: float = 0.0) -> dict[str, Any]:
  """The run's metrics (module docstring), from (N,) arrays and (N, 2) currents.

  Row n holds the state at time_s[n] and the command held from then on, so integrals over the
  commands use the step to the next row.
  """
  e = angle_deg - ref_deg
  window = time_s >= evaluation_start_s
  if not window.any():  # a run that ends before its evaluation start: the whole run, said so
    evaluation_start_s, window = 0.0, np.ones_like(window)
  ew = e[window]
  bounds = [0.0] + list(step_times_s) + [float(time_s[-1])]
  settle: list[float | None] = []
  hold_rms: list[float] = []
  for k in range(len(bounds) - 1):
    t0, t1 = bounds[k], bounds[k + 1]
    seg = (time_s >= t0) & (time_s < t1) if k < len(bounds) - 2 else (time_s >= t0)
    if k > 0:  # a reference step starts this hold
      out = np.flatnonzero(np.abs(e[seg]) > SETTLE_BAND_DEG)
      ts = time_s[seg]
      if not out.size:
        settle.append(0.0)
      elif out[-1] == len(ts) - 1:
        settle.append(None)
      else:
        settle.append(float(ts[out[-1] + 1] - t0))
    if step_times_s:
      tail = seg & (time_s >= t1 - HOLD_WINDOW_S)
      hold_rms.append(float(np.sqrt(np.mean(e[tail] ** 2))))
  dt = np.diff(time_s)
  charge_nc_per_s = current_ma[:-1] * pulse_width_us[:-1, None] * frequency_hz  # mA us Hz
  charge_mc = (charge_nc_per_s * dt[:, None]).sum(axis=0) * 1e-6
  both = (current_ma[:-1, 0] > 0) & (current_ma[:-1, 1] > 0)
  return dict(
      rms_error_deg=float(np.sqrt(np.mean(ew ** 2))),
      max_abs_error_deg=float(np.abs(ew).max()),
      evaluation_start_s=evaluation_start_s,
      settle_time_s=settle,
      hold_rms_error_deg=hold_rms,
      step_times_s=list(step_times_s),
      max_current_ma=dict(quadriceps=float(current_ma[:, 0].max()),
                          hamstrings=float(current_ma[:, 1].max())),
      charge_mc=dict(quadriceps=float(charge_mc[0]), hamstrings=float(charge_mc[1])),
      co_stimulation_s=float(dt[both].sum()),
  )
