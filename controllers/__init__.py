"""Controllers for the fesmj knee (HOSM with co-contraction and baselines: later work).

A controller will get its parameters at construction, offer ``reset()``, and map
(time, measured angle and velocity, reference) to a :class:`fesmj.StimulationCommand`; it never
touches MuJoCo data (STYLE.md principle 6). The simulation loop in :mod:`fesmj.simulate`
already samples a command source at an integer number of physics steps and holds it.
"""
