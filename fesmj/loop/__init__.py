"""The simulation loop: one :func:`fesmj.loop.simulate.simulate` for either backend.

Records crossing the loop's boundary (:mod:`fesmj.loop.results`), one step of each backend
(:mod:`fesmj.loop.steppers`), the adaptive reference (:mod:`fesmj.loop.adaptive`), a
controller and a reference as a command source (:mod:`fesmj.loop.closed_loop`), and the
compiled closed loop (:mod:`fesmj.loop.fast`, :mod:`fesmj.loop.fast_kernel`). A sensor or a
stimulator device (what the controller measures, what the muscles receive) sits between the
command source and the stepper here. The loop takes controller objects and never imports
:mod:`controllers`.

May use: :mod:`fesmj.plant`, :mod:`fesmj.stimulator`, :mod:`fesmj.twin`, :mod:`fesmj.layouts`,
:mod:`fesmj.jit`, mujoco, numpy, numba, scipy.
"""
