"""Which implementation of the Biot-Savart kernels a lattice uses: numpy's or numba's.

Both give the same bits (tests/test_panel_fastpaths.py): ``influence.py`` holds
the numpy kernels, the reference; ``fused.py`` their numba twins, imported only
here and only where they pay (docs/panel.md, "Kernels").
"""

from __future__ import annotations

import sys
from typing import Callable, NamedTuple

from . import influence


# Which implementation of the kernels a lattice of n panels uses: the last row, among those of
# whether numba's start-up is already paid in this process, whose threshold n reaches. Both
# give the same bits (panel/fused.py). The start-up (import ~0.3 s CPU, loading the cached
# machine code on the first call ~0.4 s CPU, measured in bench/bench_panel.py "numba") is paid
# once per process: a cold case of 3,000 panels saves about that much, and once it is paid
# the compiled kernels are faster from a few hundred panels on (docs/panel.md "Kernels").
NUMBA_MIN_PANELS_FRESH = 3000
NUMBA_MIN_PANELS_LOADED = 800
KERNELS = (  # (smallest lattice in panels, numba's start-up already paid, kernel)
    (0, False, "numpy"),
    (NUMBA_MIN_PANELS_FRESH, False, "numba"),
    (0, True, "numpy"),
    (NUMBA_MIN_PANELS_LOADED, True, "numba"),
)


# Cache-sized blocks (influence.rows_per_product) per block of points a kernel takes. The numpy
# kernels make about twenty passes over a block and want it in cache; numba's take each point in
# one loop, and at one cache-sized block per call their fixed cost per call (dispatch, the
# Python around it) was a third of the lattice's assembly and forces (2,000 panels, 2 threads:
# 44 and 38 ms against 26 and 29 ms at 8 blocks, bench/bench_panel.py's lattice, 2026-12-18).
# Their BLAS products still run one cache-sized block at a time, so the bits do not move.
NUMBA_BLOCKS_PER_CALL = 8


class Kernel(NamedTuple):
    """One implementation of the kernels: ``influence.factors`` and ``add_ring_normal_influence``,
    and how many cache-sized blocks of points each call takes (:data:`NUMBA_BLOCKS_PER_CALL`)."""

    name: str
    factors: Callable
    add_ring_normal_influence: Callable
    blocks_per_call: int = 1


def kernel_for(n_panels: int, name: str | None = None) -> Kernel:
    """The :class:`Kernel` for a lattice of ``n_panels`` (``KERNELS``), or the one named
    ``"numpy"`` / ``"numba"``; numba is imported here, on first use (``kernel_for(0, "numba")``
    pays its start-up ahead, in a process about to solve many lattices). Without numba
    installed the numpy kernel (the same bits) is used."""
    if name is None:
        paid = "coefpack.panel.fused" in sys.modules
        name = [kernel for threshold, loaded, kernel in KERNELS if loaded == paid and n_panels >= threshold][-1]
    if name not in ("numpy", "numba"):
        raise ValueError(f"kernel must be one of 'numpy', 'numba' or None, not {name!r}")
    if name == "numba":
        try:
            from . import fused
        except ImportError:
            name = "numpy"
        else:
            return Kernel("numba", fused.factors, fused.add_ring_normal_influence, NUMBA_BLOCKS_PER_CALL)
    return Kernel("numpy", influence.factors, influence.add_ring_normal_influence)
