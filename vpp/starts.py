"""Where a condition's local solves start: the regime-stratified Sobol multistart and warm starts.

Split from :mod:`coefpack.vpp.solve` (which re-exports these names) to keep modules small.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.stats import qmc


@lru_cache(maxsize=64)
def sobol_points(*, n_dims: int, m: int, seed: int) -> np.ndarray:
    """The first ``2**m`` points of the scrambled Sobol sequence of ``seed`` in ``n_dims`` dimensions
    (read only). Kept per process: every condition of a polar with the same free variables asks for
    the same points, and making them anew (``qmc.Sobol`` reads its direction numbers from a
    compressed file and scrambles them) took 3.5 s of a profiled 8 x 13 polar's 272 conditions."""
    out = qmc.Sobol(d=n_dims, scramble=True, seed=seed).random_base2(m=m)
    out.flags.writeable = False
    return out


def start_points(problem, starts: int, seed: int) -> np.ndarray:
    """Regime-stratified Sobol starts in scaled variables, ``(starts, n_free)``.

    A scrambled Sobol sequence fills the unit box; even-numbered starts are
    then placed in the displacement regime (fly height between its lower bound
    and the hull touching the water, boat speed 0.4-1.2 TWS) and odd-numbered
    ones in the flying regime (fly height above, 0.8-2.2 TWS). Without this,
    most starts of a box that is mostly "flying" end in the flying regime's
    near-feasible local minimum in light air, where only the displacement
    regime has an equilibrium.

    A condition of one mode (:data:`MODES`) keeps that mode's half of the
    starts, so a point solved once per mode costs what one solve over both did.
    """
    mode = problem.cond.mode
    starts = max(starts, 2) if mode else starts
    z = sobol_points(n_dims=len(problem.free), m=max(0, math.ceil(math.log2(max(starts, 1)))), seed=seed)[:starts].copy()
    tws = problem.tws_mps
    for name, wet, dry in (("fly_m", (None, 0.0), (0.0, None)), ("u_mps", (0.4 * tws, 1.2 * tws),
                                                                 (0.8 * tws, 2.2 * tws))):
        if name not in problem.free:
            continue
        i = problem.free.index(name)
        lo, span = problem.lo[i], problem.span[i]
        for rows, (a, b) in ((slice(0, None, 2), wet), (slice(1, None, 2), dry)):
            a = lo if a is None else min(max(a, lo), lo + span)
            b = lo + span if b is None else min(max(b, lo), lo + span)
            z[rows, i] = ((a + z[rows, i] * (b - a)) - lo) / span
    z = np.clip(z, 0.0, 1.0)
    return z if mode is None else z[0::2] if mode == "displacement" else z[1::2]


#: Sobol starts that still follow a warm start whose local solve ended feasible (the rest are skipped).
WARM_SOBOL_STARTS = 1


def scaled(problem, variables) -> np.ndarray:
    """``z`` of physical ``variables`` (a record or mapping with every free name), clipped to the unit box."""
    x = np.array([float(variables[n]) for n in problem.free])
    return np.clip((x - problem.lo) / problem.span, 0.0, 1.0)
