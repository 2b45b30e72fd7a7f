"""Optimal control of the knee loop: the solver library that ``fesmj optimal`` (the physical
limit, :mod:`fesmj.physical_limit`) and the NMPC build on. It imports nothing above the loop.

* :mod:`fesmj.optimal.symbolic`: the twin's right-hand side in CasADi, non-smooth parts smoothed.
* :mod:`fesmj.optimal.schedule`: when each command reaches each muscle (the exact loop's timing).
* :mod:`fesmj.optimal.problem`: the direct multiple-shooting problem, solved by IPOPT (its
  records, the muscle drive and a solve's result: :mod:`fesmj.optimal.records`).
* :mod:`fesmj.optimal.rti`: one real-time iteration of it (a condensed Gauss-Newton step, the
  NMPC's per-pulse scheme).

CasADi is a core dependency (``nmpc``, which builds on this package, is the clinical gait's
default controller); importing this package without it fails with the ImportError of ``casadi``.

May use: :mod:`fesmj.optimal.symbolic`, :mod:`fesmj.optimal.schedule`, :mod:`fesmj.optimal.records`,
:mod:`fesmj.optimal.problem`, :mod:`fesmj.optimal.rti`.
"""

from fesmj.optimal.symbolic import Smoothing
from fesmj.optimal.problem import MuscleDrive, ShootingProblem, Solution
from fesmj.optimal.rti import GaussNewtonStep
from fesmj.optimal.schedule import (LoopTiming, Segment, cut_segments, loop_segments,
                                    pulse_driven_timing, split_segments)

__all__ = ["Smoothing", "MuscleDrive", "ShootingProblem", "Solution", "LoopTiming", "Segment",
           "loop_segments", "pulse_driven_timing", "GaussNewtonStep", "cut_segments",
           "split_segments"]
