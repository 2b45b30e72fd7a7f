"""What docs/paper.md says about the paper's steps and gait beyond the controller table.

    python scripts/steps_study.py [--data FILE]

On the MuJoCo knee (paper preset, 1e-4 s RK4), with fesmj.tracking.run_tracking:

- the steps with the paper's HOSM: when s first reaches zero after each step, and the limit
  cycle on each hold after a step (its amplitude, sqrt(2) times the RMS error about the mean,
  and the frequency of its spectrum's peak, over the hold's last fesmj.metrics.HOLD_WINDOW_S);
- co-contraction xi = xi_q = xi_h of 0.2 (the default) to 0.5: settle time of every step, RMS
  error of every hold, and the largest antagonist current (min(I_q, I_h): the allocation gives
  the antagonist xi times the agonist's current) against the recruitment threshold;
- the analytic twin against MuJoCo on the steps (max and RMS knee-angle difference), and the
  same with controllers.base.SIGN_ZERO set to 0 (no numerical zero in sign: why it exists) on
  the Python loop, which reads it at every call;
- the gait: the signed current the inverse model (controllers.feedforward) asks along one stride
  of the reference (u_ff / u_nom I_max, quadriceps positive), its largest change within
  SWING_WINDOW_S, against the V_M = 1/s slew of the paper's HOSM.

Writes FILE (default docs/data/steps_study.json); ``python scripts/docs_pages.py --write``
renders the pages from it. About half a minute.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parent))  # _docs_data
from _docs_data import DATA, machine, write_data

#: Co-contraction levels studied [choice]: from the default (0.2) to past the geometric bound.
XIS = (0.2, 0.3, 0.4, 0.45, 0.5)
SWING_WINDOW_S = 0.2              # window of the gait's current swing [choice]: a stride's phases


def _limit_cycle(e: np.ndarray, dt_s: float) -> tuple[float, float]:
  """(amplitude deg, frequency Hz) of an oscillation: sqrt(2) times its RMS about the mean (a
  sinusoid's amplitude), and the peak of its Hann-windowed spectrum, zero-padded 16-fold."""
  x = e - e.mean()
  n = 16 * len(x)
  spectrum = np.abs(np.fft.rfft(x * np.hanning(len(x)), n=n))
  return float(math.sqrt(2.0) * x.std()), float(np.fft.rfftfreq(n, dt_s)[spectrum.argmax()])


def steps_details(run) -> dict:
  from fesmj.metrics import HOLD_WINDOW_S
  t = run.sim.time_s
  s = run.sliding
  err = run.error_deg
  steps = run.metrics["step_times_s"]
  reach = []
  for k, t_step in enumerate(steps):
    end = steps[k + 1] if k + 1 < len(steps) else t[-1]
    idx = np.flatnonzero((t > t_step) & (t < end))
    first = np.sign(s[idx[0]])
    crossed = idx[np.sign(s[idx]) != first]
    reach.append(float(t[crossed[0]] - t_step) if len(crossed) else None)
  # The holds after each step (before the first the knee rests at its reference): each ends
  # just before the next step, the last at the run's end.
  holds = []
  for end in steps[1:] + [float(t[-1]) + 1.0]:
    window = (t > min(end, float(t[-1])) - HOLD_WINDOW_S) & (t < end)
    amplitude, frequency = _limit_cycle(err[window], float(t[1] - t[0]))
    holds.append(dict(reference_deg=float(np.degrees(run.ref_angle_rad[window][-1])),
                      amplitude_deg=amplitude, frequency_hz=frequency))
  return dict(s_reaches_zero_after_step_s=reach, holds=holds)


def co_contraction() -> list[dict]:
  from fesmj.errors import SimulationError
  from fesmj.tracking import run_tracking
  rows = []
  for xi in XIS:
    try:
      run = run_tracking("steps", overrides={"ctrl.xi_q": xi, "ctrl.xi_h": xi}, record_every=10)
    except SimulationError as err:
      rows.append(dict(xi=xi, failed=str(err)))
      continue
    m = run.metrics
    current = run.sim.current_ma
    rows.append(dict(xi=xi, settle_time_s=m["settle_time_s"],
                     hold_rms_error_deg=m["hold_rms_error_deg"], rms_error_deg=m["rms_error_deg"],
                     max_antagonist_current_ma=float(current.min(axis=1).max()),
                     max_current_ma=m["max_current_ma"]))
  return rows


def backend_agreement() -> dict:
  import controllers.base
  from fesmj.tracking import run_tracking

  def difference(mj, tw):
    d = mj.sim.angle_deg - tw.sim.angle_deg
    return dict(max_abs_deg=float(np.abs(d).max()), rms_deg=float(np.sqrt(np.mean(d ** 2))))
  out = dict(sign_zero=controllers.base.SIGN_ZERO)
  out["with_sign_zero"] = difference(run_tracking("steps", record_every=10),
                                     run_tracking("steps", backend="analytic", record_every=10))
  saved = controllers.base.SIGN_ZERO
  controllers.base.SIGN_ZERO = 0.0
  try:
    out["without_sign_zero"] = difference(
        run_tracking("steps", record_every=10, fast=False),
        run_tracking("steps", backend="analytic", record_every=10, fast=False))
  finally:
    controllers.base.SIGN_ZERO = saved
  return out


def gait_demand() -> dict:
  import fesmj
  from controllers.feedforward import InverseModelFeedforward
  from fesmj.scenarios.closed_loop import get_scenario
  scen = get_scenario("gait")
  ref = scen.reference
  stim = fesmj.StimulationParams()
  ff = InverseModelFeedforward(ref, fesmj.load_plant("paper").params, stim, u_nom=1.0)
  lead = ff.params.feedforward_lead_s
  start = ref.gait_start_s + ref.stride_s  # one whole stride past the first, as the metrics
  dt = 1e-3
  t = np.arange(start, start + ref.stride_s, dt)
  current = np.array([ff(x - lead) for x in t]) * stim.max_current_ma  # signed, mA
  w = round(SWING_WINDOW_S / dt)
  swing = max(float(current[i:i + w + 1].max() - current[i:i + w + 1].min())
              for i in range(len(t) - w))
  slew = 1.0 * stim.max_current_ma  # V_M = 1 /s moves u by 1 per second: I_max per second
  return dict(stride_s=ref.stride_s, window_s=SWING_WINDOW_S,
              max_quadriceps_current_ma=float(current.max()),
              max_hamstrings_current_ma=float(-current.min()),
              largest_swing_in_window_ma=swing, hosm_paper_slew_ma_per_s=slew,
              hosm_paper_swing_in_window_ma=slew * SWING_WINDOW_S)


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--data", default=str(DATA / "steps_study.json"),
                      help="JSON file (default docs/data/steps_study.json)")
  args = parser.parse_args(argv)
  started = machine()
  from fesmj.tracking import run_tracking
  results = dict(steps_hosm=steps_details(run_tracking("steps", record_every=10)),
                 co_contraction=co_contraction(), backend_agreement=backend_agreement(),
                 gait_demand=gait_demand())
  write_data(args.data, results, started=started)
  return 0


if __name__ == "__main__":
  sys.exit(main())
