"""Identification: fit fesmj's knee and muscles to recordings (``fesmj identify``), and make
recordings of a known knee (``fesmj record``).

* :mod:`fesmj.identify.recording`: the recording CSV, read and checked.
* :mod:`fesmj.identify.replay`: what the model predicts a recording measured (its delivered
  stimulation replayed on the MuJoCo model or the twin; isometric knees on the muscle law).
* :mod:`fesmj.identify.fit`: bounded least squares, 95 % intervals, correlations,
  identifiability.
* :mod:`fesmj.identify.intervals`: the covariance, the 95 % quantile, and whether the model
  explains the recordings (the residual against the noise their headers state).
* :mod:`fesmj.identify.protocols`: recordings of protocols simulated by fesmj, with noise.
* :mod:`fesmj.identify.report`: :func:`identify` and the preset file, figure and report it
  writes.

May use: :mod:`fesmj.identify`.
"""

from fesmj.identify.fit import Estimate, FitResult, fit
from fesmj.identify.recording import Recording, read_recording
from fesmj.identify.report import Identification, identify

__all__ = ["Estimate", "FitResult", "fit", "Recording", "read_recording", "Identification",
           "identify"]
