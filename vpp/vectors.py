"""The scaled objective, equality and inequality vectors of the VPP's nonlinear program.

Split from :mod:`coefpack.vpp.solve` (which re-exports :func:`stacked_vectors`):
the validity margins of every model input (:func:`margins`) and the vectors of
problems whose rows are stacked in one force-model call (vpp/lockstep.py).
Every operation takes arrays or :class:`~coefpack.vpp.jets.Jet` s, so the
exact Jacobians come out of the same lines.
"""

from __future__ import annotations

import numpy as np

from . import jets as J
from .modes import MODES

FOIL_KEYS = ("board_lee", "board_wind", "rudder_lee", "rudder_wind")


def margins(problem, out, x, awa_lo, awa_hi) -> list:
    """The validity margins of :meth:`coefpack.vpp.solve.Problem.inequalities` (no mode constraints); the AWA bounds may be
    one per row (:func:`stacked_vectors`)."""
    board, rudder = problem.models.daggerboard, problem.models.rudder
    g = [(out["awa_deg"] - awa_lo) / 10.0, (awa_hi - out["awa_deg"]) / 10.0]
    for key in FOIL_KEYS:
        lo, hi = (board if key.startswith("board") else rudder).ranges["fly_mm"]
        f = out[f"fly_{key}_mm"]
        g += [(f - lo) / 100.0, (hi - f) / 100.0]
    for key in FOIL_KEYS:
        hs = getattr(board if key.startswith("board") else rudder, "halfspaces", None)
        if hs is not None:  # inside the data's convex hull (10 = 1 per tenth of the box)
            pts = J.stack([x["u_mps"], out[f"leeway_{key}_deg"], x[f"pitch_{key}_deg"], out[f"fly_{key}_mm"]], -1)
            g.append(10.0 * hs.margin(pts))
    lw_r = out["leeway_rudder_lee_deg"]
    g += [problem.rudder_lw_hi - lw_r, lw_r - problem.rudder_lw_lo]
    v_hi, u_hi = problem.hull_v_hi, problem.hull_u_hi
    for side in ("lee", "wind"):
        vol = out[f"buoyancy_{side}_m3"]
        g += [(v_hi - vol) / v_hi, vol / v_hi * (u_hi - x["u_mps"])]
    return g


def stacked_vectors(problems, counts, out, x) -> list:
    """:meth:`Problem.scaled_vectors` of problems of one boat and models whose rows (``counts`` of each)
    are stacked in ``out`` and ``x``: the shared margins formed once for all rows (vpp/lockstep.py)."""
    p0 = problems[0]
    awa = np.repeat(np.array([p.awa_range for p in problems], float), counts, axis=0)
    common = J.stack(margins(p0, out, x, awa[:, 0], awa[:, 1]), -1)
    eq = J.stack([out[k] / p0.mg for k in p0.residuals], -1)
    modes = {m: J.stack([g for _, g in MODES[m](out)], -1) for m in {p.cond.mode for p in problems} if m}
    res, start = [], 0
    for p, count in zip(problems, counts):
        part = slice(start, start + count)
        start = part.stop
        obj = -p.cond.direction * out["vmg_mps"][part] if p.vmg else -x["u_mps"][part]
        ineq = J.concatenate([common[part], modes[p.cond.mode][part]], axis=1) if p.cond.mode else common[part]
        res.append((obj, eq[part], ineq))
    return res
