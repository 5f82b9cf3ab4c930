"""Lattice convergence: observed order and Richardson extrapolation (issue 18 item 2).

On sails the lattice converges at about first order (the foot gap to the image,
the twist and the camber make the loading less smooth than a wing's), so the
value on an ``n_chord x n_span`` lattice still carries a few tenths of a percent
of discretization error. Three lattices refined by the same ratio in both
directions give the observed order ``p`` and the extrapolated value
(L. F. Richardson and J. A. Gaunt, "The deferred approach to the limit",
Phil. Trans. R. Soc. A 226, 1927; P. J. Roache, "Quantification of uncertainty
in computational fluid dynamics", Annu. Rev. Fluid Mech. 29, 1997, eq. 1-3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coefpack.errors import FitError

# Orders outside this range mean the three values are not in the asymptotic range.
ORDER_RANGE = (0.5, 4.0)
# A last step below this fraction of the value is converged: it is kept, not extrapolated
# (rounding-level wiggles have no order).
CONVERGED_REL = 1e-3


@dataclass(frozen=True)
class Extrapolation:
    """Richardson extrapolation of one quantity over three lattices."""

    value: float       # extrapolated to zero panel size
    order: float       # observed order of convergence
    finest: float      # value on the finest lattice
    error_estimate: float   # |value - finest|, the finest lattice's discretization error


def richardson(coarse: float, medium: float, fine: float, *, ratio: float = 2.0,
               quantity: str = "value") -> Extrapolation:
    """Extrapolate three values on lattices refined by ``ratio`` (Roache 1997, eq. 1-3).

    A last step below ``CONVERGED_REL`` of the value returns the finest value
    (order NaN, its step as the error estimate).

    Raises
    ------
    FitError
        The differences do not shrink monotonically at an order within ``ORDER_RANGE``:
        the lattices are not fine enough to extrapolate.
    """
    d1, d2 = medium - coarse, fine - medium
    if abs(d2) <= CONVERGED_REL * abs(fine):
        return Extrapolation(float(fine), float("nan"), float(fine), float(abs(d2)))
    if d1 == 0.0 or d2 / d1 <= 0.0:
        raise FitError("panel/convergence", f"{quantity}: {coarse:.6g}, {medium:.6g}, {fine:.6g} do not "
                       "converge monotonically; refine the lattices further before extrapolating")
    order = float(np.log(d1 / d2) / np.log(ratio))
    if not ORDER_RANGE[0] <= order <= ORDER_RANGE[1]:
        raise FitError("panel/convergence", f"{quantity}: observed order {order:.2f} outside "
                       f"{ORDER_RANGE}; the lattices are not in the asymptotic range")
    value = fine + d2 / (ratio ** order - 1.0)
    return Extrapolation(float(value), order, float(fine), float(abs(value - fine)))


def extrapolated_case(sections, flow, *, levels=((4, 10), (8, 20), (16, 40)),
                      quantities=("cl", "cdi", "z_ce_m", "awa_deg"), **run_case_kw) -> dict:
    """:func:`coefpack.panel.forces.run_case` on three lattices (each ``(n_chord, n_span)``
    twice the last) and the Richardson extrapolation of each of ``quantities``."""
    from .forces import run_case

    if len(levels) != 3:
        raise ValueError("three lattices are needed")
    results = [run_case(sections, flow, n_chord=nc, n_span=ns, **run_case_kw).result for nc, ns in levels]
    ratio = levels[1][1] / levels[0][1]
    return {q: richardson(*(float(getattr(r, q)) for r in results), ratio=ratio, quantity=q)
            for q in quantities}
