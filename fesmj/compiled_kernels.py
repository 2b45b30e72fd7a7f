"""numba-compiled kernels of fesmj's pure functions (imported only when numba is installed).

``contractile_rates_jit`` is :func:`fesmj.muscle.contractile_rates` itself, compiled with
``numba.njit`` (no fast-math: the same IEEE operations in the same order, so the same results
to the last bit) and cached on disk.
"""

import numba

from fesmj.muscle import contractile_rates

contractile_rates_jit = numba.njit(cache=True)(contractile_rates)
