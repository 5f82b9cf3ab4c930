"""Reader of the partition-of-unity RBF part of a surface (``pu_rbf``, numpy only).

A sweep too large for one global radial-basis system (docs/sweeps.md,
"Sweeps that scale") is stored as local RBF interpolants blended by a
smooth partition of unity (H. Wendland, "Fast evaluation of radial basis
functions: methods based on partition of unity", in Approximation Theory X,
2002; H. Wendland, "Scattered Data Approximation", Cambridge 2005, sec. 15.4):

    s(x) = sum_p W_p(u) s_p(u),      u = (x - input_offset) / input_scale,

with ``s_p`` an ``rbf`` interpolant (same parametrisation as the ``rbf``
part of ``surface.py``) of the points in patch ``p``'s support. The patches
are the cells of a regular grid of ``cells[i]`` intervals per scaled input,
widened by ``overlap`` cell widths on every side. The weights are tensor
products ``W_p(u) = prod_i phi_{p_i}(u_i)`` of 1-D functions that sum to one
exactly:

    phi_j(t) = S_j(t) - S_{j+1}(t),   S_0 = 1,  S_c = 0,
    S_k(t) = q((t - k/c + delta) / (2 delta)),   delta = overlap / c,

``q(s) = 6 s^5 - 15 s^4 + 10 s^3`` on ``[0, 1]`` (0 below, 1 above), the C2
"smoothstep". ``phi_j`` is one inside cell ``j`` away from its boundaries,
zero outside the cell widened by ``delta``, and C2; the blend is therefore
C2 wherever the local interpolants are, and it reproduces every point each
local interpolant reproduces (a point gets weight only from patches whose
support, hence whose data, contain it). Evaluating a point costs the local
interpolants of the one to ``2^d`` patches whose support contains it
instead of one kernel term per data point.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .surface_rbf import RBFPart  # the local interpolants are rbf parts (one implementation)

#: Keys of a patch document that complete it to an ``rbf`` part document.
PATCH_KEYS = ("centers", "weights", "tail_exponents", "tail_shift", "tail_scale", "tail_coefficients")


def smoothstep(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``q(s) = 6 s^5 - 15 s^4 + 10 s^3`` clipped to ``[0, 1]``, and ``dq/ds``."""
    s = np.clip(s, 0.0, 1.0)
    s2 = s * s
    return s2 * s * (10.0 + s * (6.0 * s - 15.0)), 30.0 * s2 * (1.0 - s) ** 2


def axis_weights(t: np.ndarray, cells: int, overlap: float) -> tuple[np.ndarray, np.ndarray]:
    """The 1-D partition of unity ``phi_j(t)``, ``j = 0 .. cells-1``, and ``d phi_j / dt``: each ``(n, cells)``.

    ``t`` is a scaled input (the data's range is ``[0, 1]``); the rows sum to
    one for every ``t`` (outside ``[0, 1]`` the edge cells carry the weight).
    """
    t = np.asarray(t, dtype=float)
    delta = overlap / cells
    steps = np.ones((t.size, cells + 1))  # S_0 .. S_c
    dsteps = np.zeros((t.size, cells + 1))
    steps[:, cells] = 0.0
    for k in range(1, cells):
        q, dq = smoothstep((t - k / cells + delta) / (2.0 * delta))
        steps[:, k], dsteps[:, k] = q, dq / (2.0 * delta)
    return steps[:, :-1] - steps[:, 1:], dsteps[:, :-1] - dsteps[:, 1:]


def support(cell: np.ndarray, cells: np.ndarray, overlap: float) -> tuple[np.ndarray, np.ndarray]:
    """Scaled lower and upper corners of a patch's support (edge cells open outward)."""
    cells = np.asarray(cells, dtype=float)
    delta = overlap / cells
    lo = np.where(cell == 0, -np.inf, cell / cells - delta)
    hi = np.where(cell == cells - 1, np.inf, (cell + 1) / cells + delta)
    return lo, hi


class PURBFPart:
    """``pu_rbf`` part: local ``rbf`` interpolants blended by the partition of unity above."""

    form = "pu_rbf"

    def __init__(self, doc: Mapping, n_inputs: int):

        self.offset = np.asarray(doc["input_offset"], dtype=float)
        self.scale = np.asarray(doc["input_scale"], dtype=float)
        self.cells = np.asarray(doc["cells"], dtype=np.int64)
        self.overlap = float(doc["overlap"])
        if self.cells.size != n_inputs or np.any(self.cells < 1) or not 0.0 < self.overlap < 0.5:
            raise ValueError("surface: pu_rbf part needs one cell count >= 1 per input and 0 < overlap < 0.5")
        self.patches = []
        for pdoc in doc["patches"]:
            cell = np.asarray(pdoc["cell"], dtype=np.int64)
            local = {"outputs": doc["outputs"], "kernel": doc["kernel"], "epsilon": doc["epsilon"],
                     "input_offset": self.offset.tolist(), "input_scale": self.scale.tolist(),
                     **{k: pdoc[k] for k in PATCH_KEYS}}
            self.patches.append((cell, RBFPart(local, n_inputs)))
        if len(self.patches) != int(np.prod(self.cells)):
            raise ValueError("surface: pu_rbf part needs one patch per cell")

    def evaluate(self, points: np.ndarray, gradient: bool):
        n, d = points.shape
        m = self.patches[0][1].weights.shape[1]
        u = (points - self.offset) / self.scale
        phis = [axis_weights(u[:, i], int(self.cells[i]), self.overlap) for i in range(d)]
        values = np.zeros((n, m))
        jac = np.zeros((n, m, d)) if gradient else None
        for cell, part in self.patches:
            w = np.ones(n)
            for i in range(d):
                w = w * phis[i][0][:, cell[i]]
            rows = np.flatnonzero(w > 0)
            if rows.size == 0:
                continue
            v, g = part.evaluate(points[rows], gradient)
            values[rows] += w[rows, None] * v
            if gradient:
                jac[rows] += w[rows, None, None] * g
                for i in range(d):  # product rule: s_p dW_p / dx_i
                    dw = phis[i][1][rows, cell[i]] / self.scale[i]
                    for k in range(d):
                        if k != i:
                            dw = dw * phis[k][0][rows, cell[k]]
                    jac[rows, :, i] += dw[:, None] * v
        return values, jac


PARTS = {PURBFPart.form: PURBFPart}
