"""Outputs: what fesmj writes, and how.

Atomic files, the one CSV and JSON encoders and the versions a result was produced with
(:mod:`fesmj.outputs.files`); output folders checked, locked, cleared of an earlier result and
written (:mod:`fesmj.outputs.folder`); a run's folder (:mod:`fesmj.outputs.run_files`); the one
progress bar (:mod:`fesmj.outputs.progress`).

May use: :mod:`fesmj.errors`, :mod:`fesmj.records`, :mod:`fesmj.loop.results`, numpy, matplotlib.
"""
