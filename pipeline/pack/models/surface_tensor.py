"""The ``tensor_spline`` part of a surface, evaluated cell by cell and axis by axis (numpy only).

A tensor-product B-spline of degrees ``k_i`` over ``d`` inputs is, on each
cell of its knot grid, a polynomial whose value at ``x`` is the contraction

    s(x) = sum_{r_1..r_d} B_1[r_1](x_1) ... B_d[r_d](x_d) C[j_1 + r_1, ..., j_d + r_d, :]

of the ``(k_1 + 1) ... (k_d + 1)`` local coefficients ``C`` with the non-zero
basis values of each input (C. de Boor, "A Practical Guide to Splines",
Springer 2001, ch. XVII; the basis by The NURBS Book's A2.2, ``numerics``).
Done term by term (``numerics.TensorBSpline``) a point gathers all
``prod (k_i + 1) · m`` coefficients and multiplies them by as many products
of ``d`` basis values. Here the points are sorted by cell and each cell's
coefficient block is contracted one input at a time, each input by one
small ``(1 x (k_i + 1)) @ ((k_i + 1) x rest)`` product per point (numpy's
stacked ``matmul``), which divides the work by ``k_i + 1``; the Jacobian
carries ``d`` more channels that take the basis derivative on their own
input. A cell's block is read once for all its points (nothing is gathered
per point), and a point costs about ``2 m prod (k_i + 1)`` flops (1.2e4 for
a 5-D cubic spline with 6 outputs, 3.8e2 multilinear).

The document is ``numerics.TensorBSpline.to_dict()`` (docs/pack-format.md,
"Tensor-product B-splines"): this is a faster evaluation of the same
formula. The sums are grouped differently from the term-by-term evaluation,
so results agree with it to rounding (on the 2,250-point bench grid 3e-15 of
each output's largest magnitude for values, 1e-14 for the Jacobian; tested
at 1e-13), not bit for bit.
"""

from __future__ import annotations

import numpy as np

from .. import numerics
from .surface_rbf import WORK_FLOATS

#: A call goes term by term (``numerics.TensorBSpline``) below this many points (the VPP's ~14),
#: below this many points per occupied cell (a cell costs ~20 numpy calls), or when a point has at
#: most this many terms (multilinear in 3 inputs: gathering 8 terms is cheaper than sorting). Measured
#: by ``bench/surface_eval.py``'s ``tensor_forms`` (5-D multilinear on 3,125 cells, 6 points a cell:
#: term by term 2x faster; 5-D cubic on 243 cells: cell by cell 20x faster).
CELL_MIN_POINTS = 64
POINTS_PER_CELL = 16
TERMS_MIN = 8


class CellContraction:
    """Values and Jacobian of a :class:`numerics.TensorBSpline`, contracted cell by cell."""

    def __init__(self, spline: numerics.TensorBSpline):
        self.spline = spline
        self.widths = tuple(k + 1 for k in spline.degrees)
        # Cells of the knot grid: the intervals between distinct interior knots, indexed by their
        # first basis function j = span - k (0 .. n_i - k_i - 1 on axis i).
        self.cells = tuple(int(n - k) for n, k in zip(spline.coefficients.shape[:-1], spline.degrees))

    def evaluate(self, points: np.ndarray, gradient: bool, *, work_floats: int = WORK_FLOATS):
        """Values ``(n, m)`` and, with ``gradient``, the Jacobian ``(n, m, d)`` at ``points`` ``(n, d)``;
        no work array is much larger than ``work_floats`` floats, whatever the points."""
        spline = self.spline
        n, d, m = points.shape[0], spline.n_inputs, spline.n_outputs
        terms = int(np.prod(self.widths))
        # Term by term gathers (points, terms, m) per channel: blocks of points bound it.
        by_terms = max(1, work_floats // (terms * m * (1 + d * gradient)))
        if n < CELL_MIN_POINTS or terms <= TERMS_MIN:   # decided before the cells are looked up
            return self._term_by_term(points, gradient, by_terms)
        spans = [numerics.find_span(points[:, i], spline.knots[i], spline.degrees[i]) for i in range(d)]
        first = [s - k for s, k in zip(spans, spline.degrees)]
        cell = np.ravel_multi_index(tuple(first), self.cells)
        order = np.argsort(cell, kind="stable")
        cuts = np.flatnonzero(np.diff(cell[order])) + 1
        if n < POINTS_PER_CELL * (cuts.size + 1):
            return self._term_by_term(points, gradient, by_terms)
        bases, derivs = [], []
        for i in range(d):
            x, t, k = points[:, i], spline.knots[i], spline.degrees[i]
            bases.append(numerics.local_basis(x, t, k, spans[i]))
            if gradient:
                derivs.append(numerics.local_basis_derivative(x, t, k, spans[i]))
        values = np.empty((n, m))
        jac = np.empty((n, m, d)) if gradient else None
        # A cell's first product makes (2 p, terms / w_0 * m) floats (values and derivatives of input 0).
        per_cell = max(1, work_floats // (2 * (terms // self.widths[0]) * m))
        for rows in (part for cell_rows in np.split(order, cuts)
                     for part in np.split(cell_rows, range(per_cell, cell_rows.size, per_cell))):
            r0 = rows[0]
            block = spline.coefficients[tuple(slice(f[r0], f[r0] + w) for f, w in zip(first, self.widths))]
            out = self._contract(block, [b[rows] for b in bases], [g[rows] for g in derivs] if gradient else None)
            values[rows] = out[0]
            if gradient:
                jac[rows] = np.moveaxis(out[1:], 0, -1)
        return values, jac

    def _term_by_term(self, points: np.ndarray, gradient: bool, chunk: int):
        """``numerics.TensorBSpline.evaluate`` in blocks of ``chunk`` points."""
        n, m = points.shape[0], self.spline.n_outputs
        values = np.empty((n, m))
        jac = np.empty((n, m, points.shape[1])) if gradient else None
        for s in range(0, n, chunk):
            sl = slice(s, min(s + chunk, n))
            if gradient:
                values[sl], jac[sl] = self.spline.evaluate(points[sl], gradient=True)
            else:
                values[sl] = self.spline.evaluate(points[sl])
        return values, jac

    def _contract(self, block: np.ndarray, bases: list, derivs: list | None) -> np.ndarray:
        """Channels ``(1 + d, p, m)`` (value, then d/dx_i; only the value without ``derivs``) of one cell.

        Channel 0 takes every input's basis values; channel ``1 + i`` takes the basis derivative on
        input ``i`` and the values elsewhere, so the d derivatives share every contraction before
        their own axis.
        """
        p = bases[0].shape[0]
        w0 = bases[0] if derivs is None else np.concatenate([bases[0], derivs[0]])
        # A stack of small products, not one large one: numpy's BLAS would split a large product over
        # threads, which on a busy machine costs ten times the arithmetic (measured).
        flat = block.reshape(self.widths[0], -1)
        chans = np.matmul(w0[:, None, :], np.broadcast_to(flat, (w0.shape[0],) + flat.shape))
        chans = chans.reshape(-1, p, flat.shape[1])
        for i in range(1, len(bases)):
            # (channels, p, w_i, rest): one (1 x w_i) @ (w_i x rest) product per point and channel.
            chans = chans.reshape(chans.shape[0], p, self.widths[i], -1)
            if derivs is None:
                chans = np.matmul(bases[i][None, :, None, :], chans)[:, :, 0]
                continue
            nxt = np.empty((chans.shape[0] + 1, p, chans.shape[-1]))
            # Every channel so far takes the values of input i (the value channel exactly as without the
            # Jacobian); d/dx_i, the value channel with the derivative, is appended: input order.
            nxt[:-1] = np.matmul(bases[i][None, :, None, :], chans)[:, :, 0]
            nxt[-1] = np.matmul(derivs[i][:, None, :], chans[0])[:, 0]
            chans = nxt
        return chans
