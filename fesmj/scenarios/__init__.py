"""Scenarios: what a run is asked to do.

Open-loop stimulation patterns for comparing MuJoCo with the twin
(:mod:`fesmj.scenarios.open_loop`), closed-loop tracking scenarios
(:mod:`fesmj.scenarios.closed_loop`) and the reference trajectories they track: the paper's
steps, Winter's gait, any CSV (:mod:`fesmj.scenarios.references`).

May use: :mod:`fesmj.errors`, :mod:`fesmj.stimulator`, numpy, scipy.
"""
