"""Partition-of-unity RBF interpolants: the surfaces of sweeps too large for one global system.

A global RBF interpolant of ``n`` points solves one dense ``n x n`` system
(``n^3 / 3`` flops, ``8 n^2`` bytes: 20,000 points are 3.2 GB per matrix),
and 5-fold cross-validation solves five more of ``0.8 n``. Above
:data:`GLOBAL_RBF_MAX_POINTS` the stage therefore fits local interpolants on
overlapping cells of a regular grid and blends them with a smooth partition
of unity (H. Wendland, "Fast evaluation of radial basis functions: methods
based on partition of unity", Approximation Theory X, 2002; "Scattered Data
Approximation", Cambridge 2005, sec. 15.4). Each cell holds about
:data:`POINTS_PER_CELL` points, so a fit costs ``O(n)`` solves of bounded
size and an evaluation a few hundred kernel terms, whatever ``n``. Every
point is reproduced exactly (the weights of a point come only from patches
whose data contain it). The stored form and the weights are those of the
reader, ``pipeline/pack/models/surface_local.py``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from ..pack.models import surface_local
from .sweep_estimators import fitted_trend
from .sweep_rbf import SharedRBF

if TYPE_CHECKING:
    from .sweep_estimators import PolynomialSurface

#: Above this many points the global RBF candidates are skipped and the
#: partition-of-unity ones apply instead. The demo's 2,500-point sweep stays
#: global; beyond, the global fold systems grow as n^3 (before issue 19 the
#: stage took 9 s at 2,000 scattered points and 161 s at 5,000 on a loaded
#: 2-core machine).
GLOBAL_RBF_MAX_POINTS = 3_000
#: Target number of points per cell (the local systems are larger by the
#: overlaps, 470-480 points at 2,500 points over 5 inputs): a few hundred
#: points keep the local form within the tested tolerance of the global
#: interpolant (tests/test_sweeps_scale.py) at a bounded cost per cell.
POINTS_PER_CELL = 250
#: Half-width of a cell's blending zone, in cell widths (0 < overlap < 0.5).
OVERLAP = 0.15
#: Fewest points a local interpolant is fitted to (the cell's nearest ones
#: are added when its support holds fewer): its linear tail needs d + 1, and
#: a few dozen keep the local fit from degrading at thinly covered cells.
MIN_POINTS_PER_PATCH = 40


def cell_counts(n_points: int, n_inputs: int, per_cell: int = POINTS_PER_CELL) -> tuple:
    """Cells per input: as even as possible, their product at most ``n_points / per_cell``.

    Grown one input at a time (the one with fewest cells, the first on ties),
    so the counts depend on ``n_points`` and ``n_inputs`` only.
    """
    budget = max(1, n_points // per_cell)
    counts = [1] * n_inputs
    while True:
        i = int(np.argmin(counts))
        if np.prod(counts) // counts[i] * (counts[i] + 1) > budget:
            return tuple(counts)
        counts[i] += 1


class PartitionRBFSurface:
    """A selected polynomial trend plus partition-of-unity RBF interpolants of its residuals.

    The large-sweep counterpart of ``TrendRBFSurface`` (``degree >= 2``) and
    of ``RBFSurface`` (``degree = None``: the local linear tails only).
    Inputs are scaled to the box ``[lower, upper]``; cells and overlap are
    fixed in the constructor, so every cross-validation fold blends alike.

    Parameters
    ----------
    degree : int or None
        Degree of the :class:`PolynomialSurface` trend, or None for no trend.
    kernel : str
        SciPy kernel of the local interpolants (polyharmonic, linear tail).
    lower, upper : array_like
        The data's box.
    cells : sequence of int
        Cells per input (:func:`cell_counts`).
    max_exponents : array_like of int, optional
    trend : PolynomialSurface, optional
        A trend already fitted to the same points (cross-validation shares it).
    overlap : float
    min_points : int
    cache : dict, optional
        Shared by the candidates of one sweep: local factorizations by point set
        (``sweep_rbf.SharedRBF``).
    """

    family = "rbf"

    def __init__(self, degree: int | None, kernel: str, lower, upper, cells: Sequence[int], max_exponents=None,
                 trend: "PolynomialSurface | None" = None, overlap: float = OVERLAP,
                 min_points: int = MIN_POINTS_PER_PATCH, cache: dict | None = None):
        self.degree = degree
        self.kernel = kernel
        self.lower = lower
        self.upper = upper
        self.cells = cells
        self.max_exponents = max_exponents
        self.trend = trend
        self.overlap = overlap
        self.min_points = min_points
        self.cache = cache

    def fit(self, X: np.ndarray, Y: np.ndarray) -> "PartitionRBFSurface":
        X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
        lo, hi = np.asarray(self.lower, float), np.asarray(self.upper, float)
        self.offset_, self.scale_ = lo, np.where(hi > lo, hi - lo, 1.0)
        self.cells_ = np.asarray(self.cells, dtype=np.int64)
        self.trend_ = None
        if self.degree is not None:
            self.trend_ = fitted_trend(self.trend, degree=self.degree, lower=lo, upper=hi,
                                       max_exponents=self.max_exponents, X=X, Y=Y)
        R = Y - self.trend_.predict(X) if self.trend_ is not None else Y
        U = (X - self.offset_) / self.scale_
        self.patches_ = []
        for cell in np.ndindex(*self.cells_):
            rows = self._rows(U, np.asarray(cell))
            self.patches_.append((np.asarray(cell), SharedRBF(U[rows], R[rows], self.kernel, self.cache)))
        return self

    def _rows(self, U: np.ndarray, cell: np.ndarray) -> np.ndarray:
        """Points in the cell's support, or the ``min_points`` nearest its centre when fewer."""
        s_lo, s_hi = surface_local.support(cell, self.cells_, self.overlap)
        inside = np.all((U >= s_lo) & (U <= s_hi), axis=1)
        if inside.sum() >= self.min_points:
            return np.flatnonzero(inside)
        # Chebyshev distance in cell half-widths: every point of the support
        # is nearer than any point outside it, so the support stays included.
        centre = (cell + 0.5) / self.cells_
        dist = np.max(np.abs(U - centre) * (2.0 * self.cells_), axis=1)
        dist = np.where(inside, -1.0, dist)
        return np.sort(np.argsort(dist, kind="stable")[:min(self.min_points, U.shape[0])])

    def predict(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        U = (X - self.offset_) / self.scale_
        phis = [surface_local.axis_weights(U[:, i], int(c), self.overlap)[0] for i, c in enumerate(self.cells_)]
        out = np.zeros((X.shape[0], self.patches_[0][1].coeffs.shape[1]))
        for cell, it in self.patches_:
            w = np.prod([phis[i][:, c] for i, c in enumerate(cell)], axis=0)
            rows = np.flatnonzero(w > 0)
            if rows.size:
                out[rows] += w[rows, None] * it(U[rows])
        return out + (self.trend_.predict(X) if self.trend_ is not None else 0.0)

    def to_parts(self, outputs: Sequence[str]) -> list:
        patches = [{"cell": cell.tolist(), **it.to_dict()} for cell, it in self.patches_]
        part = {"form": "pu_rbf", "outputs": list(outputs), "kernel": self.kernel, "epsilon": 1.0,
                "input_offset": self.offset_.tolist(), "input_scale": self.scale_.tolist(),
                "cells": self.cells_.tolist(), "overlap": float(self.overlap), "patches": patches}
        return (self.trend_.to_parts(outputs) if self.trend_ is not None else []) + [part]
