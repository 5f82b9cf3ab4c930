"""Interpolating and regression estimators of a sweep's response surfaces (docs/sweeps.md).

Split from :mod:`sweeps`. Every estimator follows scikit-learn's
conventions: hyper-parameters and what it must know about the whole data set
(grid stations, input box) in the constructor, ``fit(X, Y) -> self``,
``predict(X) -> (n, m)``, fitted state in trailing-underscore attributes, and
``to_parts(outputs)`` giving the portable stored form the numpy reader
(``pipeline/pack/models/surface.py``) evaluates. ``X`` is ``(n, n_inputs)``
in the inputs' units, ``Y`` ``(n, n_outputs)``. No estimator draws random
numbers.

References
----------
* seed 001: Hamburg University of Technology, panMARE group (the seed's text names no authors),
    "AC75 Aerodynamic Performance Prediction via BEM", c. 2024.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.interpolate import BSpline, NdBSpline, make_interp_spline

from ..pack import numerics
from .sweep_rbf import SharedRBF

#: RBF kernels tried. Polyharmonic kernels only: they need no shape parameter
#: (epsilon = 1 is exact, not a tuning choice) and are conditionally positive
#: definite, so the interpolation system is solvable for distinct points.
RBF_KERNELS = ("thin_plate_spline", "cubic", "quintic")
#: Kernel of the RBF that interpolates a polynomial trend's residuals
#: (:class:`TrendRBFSurface`): C2, scale-free, with a linear tail.
TREND_KERNEL = "cubic"
#: Polynomial degrees tried (fewer when the data cannot support the terms).
POLYNOMIAL_DEGREES = (1, 2, 3, 4)
#: Highest spline degree per input; fewer stations lower it (3 stations: the
#: parabola the seed asks for, seed 001 sec. 6.2).
SPLINE_MAX_DEGREE = 3


def unit_box(X: np.ndarray, input_offset=None, input_scale=None) -> tuple[np.ndarray, np.ndarray]:
    """``(offset, scale)`` mapping ``X`` to the unit box, ``u = (x - offset) / scale``.

    Given values win (cross-validation passes the whole data set's box, so
    every fold scales alike); an input that does not vary gets scale 1.
    """
    lo, hi = X.min(axis=0), X.max(axis=0)
    offset = lo if input_offset is None else np.asarray(input_offset, float)
    scale = np.where(hi > lo, hi - lo, 1.0) if input_scale is None else np.asarray(input_scale, float)
    return offset, scale


@dataclass(frozen=True)
class Grid:
    """The stations of each input and how much of their tensor grid the data fill.

    ``kind`` is ``"full"`` (every combination present), ``"partial"`` (at
    least 5 % of the combinations) or ``"scattered"``.
    """

    axes: tuple
    n_present: int

    @property
    def n_nodes(self) -> int:
        return int(np.prod([a.size for a in self.axes], dtype=float))

    @property
    def kind(self) -> str:
        if self.n_present == self.n_nodes:
            return "full"
        return "partial" if self.n_present >= 0.05 * self.n_nodes else "scattered"

    @classmethod
    def of(cls, X: np.ndarray) -> "Grid":
        return cls(tuple(np.unique(X[:, i]) for i in range(X.shape[1])), X.shape[0])

    def to_dict(self) -> dict:
        return {"kind": self.kind, "nodes_present": self.n_present, "nodes_total": self.n_nodes,
                "stations": [a.tolist() for a in self.axes]}


# --------------------------------------------------------------------------- #
# Estimators
# --------------------------------------------------------------------------- #
class TensorSplineSurface:
    """Interpolating tensor-product B-spline on a full grid ("sequential splines").

    The interpolant is built one input at a time: along each axis SciPy's
    ``make_interp_spline`` (not-a-knot, degree ``min(max_degree, stations - 1)``)
    is applied to the coefficients of the previous axes, which solves the
    tensor collocation system exactly. It reproduces every grid point.

    When some grid nodes are absent (cross-validation folds hold points
    out), the values there are chosen to minimise the roughness of the
    B-spline coefficients (sum over inputs of squared second differences,
    a P-spline penalty); the spline still passes through every given point.

    Parameters
    ----------
    axes : sequence of 1-D arrays, optional
        Stations of each input, in its unit. Default: the unique values of
        ``X`` at :meth:`fit`, which must then fill the whole grid.
    max_degree : int
    """

    family = "spline"

    def __init__(self, axes: Sequence[np.ndarray] | None = None, max_degree: int = SPLINE_MAX_DEGREE):
        self.axes = axes
        self.max_degree = max_degree

    def fit(self, X: np.ndarray, Y: np.ndarray) -> "TensorSplineSurface":
        X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
        axes = tuple(np.asarray(a, dtype=float) for a in self.axes) if self.axes is not None \
            else Grid.of(X).axes
        shape = tuple(a.size for a in axes)
        if min(shape) < 2:
            raise ValueError("a tensor spline needs at least 2 stations per input")
        idx = []
        for i, a in enumerate(axes):
            j = np.clip(np.searchsorted(a, X[:, i]), 0, a.size - 1)
            if not np.array_equal(a[j], X[:, i]):
                raise ValueError(f"input {i}: points off the grid stations")
            idx.append(j)
        m = Y.shape[1]
        values = np.zeros(shape + (m,))
        present = np.zeros(shape, dtype=bool)
        values[tuple(idx)] = Y
        present[tuple(idx)] = True
        degrees = tuple(min(self.max_degree, n - 1) for n in shape)
        knots = tuple(make_interp_spline(a, np.zeros(a.size), k=k).t for a, k in zip(axes, degrees))
        if not present.all():
            if self.axes is None:
                raise ValueError("the points do not fill the grid of their stations")
            values = self._complete(values, present, axes, knots, degrees)
        coef = values
        for i, (a, k) in enumerate(zip(axes, degrees)):
            coef = np.moveaxis(make_interp_spline(a, coef, k=k, axis=i).c, 0, i)
        self.axes_, self.degrees_, self.knots_, self.coefficients_ = axes, degrees, knots, coef
        self.n_filled_ = int((~present).sum())
        self.spline_ = NdBSpline(knots, coef, degrees)
        return self

    @staticmethod
    def _complete(values, present, axes, knots, degrees):
        """Fill absent nodes so that the coefficient roughness is least.

        The roughness of the coefficients ``c = (B_1^-1 x ... x B_d^-1) v`` of
        the node values ``v`` is ``|R v|^2`` with ``R`` stacking, per input
        ``i``, the second (and a faint first) differences along ``i``: each
        block is a Kronecker product of one small matrix per input, so ``R^T R``
        is a sum of Kronecker products of the small ``A^T A``
        (:func:`roughness_gram_terms`). Its absent-absent block is then a sum
        of elementwise products of those matrices gathered at the absent nodes'
        stations, and the right-hand side ``R^T R v`` a few products along
        axes: no dense ``(rows x absent)`` matrix (5.9 GB of work for one fold
        of the demo's 2,500 nodes otherwise).
        """
        shape = present.shape
        terms = roughness_gram_terms(axes, knots, degrees)
        missing = np.flatnonzero(~present.ravel())
        at = np.unravel_index(missing, shape)
        ata = np.zeros((missing.size, missing.size))
        rhs = np.zeros((present.size, values.shape[-1]))
        known = np.where(present[..., None], values, 0.0)
        for weight, mats in terms:
            block = np.full((missing.size, missing.size), weight)
            applied = known
            for i, mat in enumerate(mats):
                block *= mat[np.ix_(at[i], at[i])]
                applied = np.moveaxis(np.tensordot(mat, applied, axes=(1, i)), 0, i)
            ata += block
            rhs += weight * applied.reshape(rhs.shape)
        ata[np.diag_indices_from(ata)] += 1e-12 * max(np.trace(ata) / missing.size, 1e-300)
        fill = -np.linalg.solve(ata, rhs[missing])
        out = values.reshape(-1, values.shape[-1]).copy()
        out[missing] = fill
        return out.reshape(values.shape)

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Values of the fitted SciPy ``NdBSpline`` at ``X``, shape ``(n, m)``."""
        return np.asarray(self.spline_(np.asarray(X, dtype=float)))

    def to_parts(self, outputs: Sequence[str]) -> list:
        spline = numerics.TensorBSpline(self.knots_, self.degrees_, self.coefficients_)
        return [{"form": "tensor_spline", "outputs": list(outputs), "spline": spline.to_dict()}]


def roughness_gram_terms(axes, knots, degrees) -> list:
    """``R^T R`` of :meth:`TensorSplineSurface._complete` as ``[(weight, [M_1, ..., M_d]), ...]``.

    ``R^T R = sum weight * (M_1 x ... x M_d)`` (Kronecker products in the
    nodes' C order). Per input ``i`` with 3 or more stations one term has
    ``M_i = (D2 B_i^-1)^T (D2 B_i^-1)`` (second differences of the
    coefficients along ``i``), and one term per input, of weight ``1e-6``,
    has ``M_i = (D1 B_i^-1)^T (D1 B_i^-1)``: a faint first difference that
    only breaks ties where the second differences leave a node free
    (2-station inputs); every other factor is ``B_j^-T B_j^-1``.
    ``B_i`` is the collocation matrix of input ``i``'s B-spline basis at its
    stations (Eilers and Marx 1996, "Flexible smoothing with B-splines and
    penalties", Statist. Sci. 11(2), the P-spline penalty on coefficients).
    """
    inv = [np.linalg.inv(BSpline.design_matrix(a, t, k).toarray()) for a, t, k in zip(axes, knots, degrees)]
    gram = [b.T @ b for b in inv]
    terms = []
    for i, b in enumerate(inv):
        n = b.shape[0]
        for order, weight in ((2, 1.0), (1, 1e-6)):
            if order == 2 and n < 3:
                continue
            diff = np.diff(np.eye(n), order, axis=0) @ b
            terms.append((weight, [diff.T @ diff if j == i else g for j, g in enumerate(gram)]))
    return terms


class RBFSurface:
    """Polyharmonic radial-basis interpolant in unit-box coordinates (SciPy ``RBFInterpolator``'s system).

    Inputs are scaled by the data's box, ``u = (x - input_offset) /
    input_scale``, so that degrees and dimensionless trim controls weigh
    alike in the distances. No smoothing: it reproduces every point. The
    system is solved by ``sweep_rbf.SharedRBF``: one LU factorization per
    point set and kernel, shared through ``cache`` by the candidates that
    interpolate other values at the same points (cross-validation folds).

    Parameters
    ----------
    kernel : str
        ``thin_plate_spline``, ``cubic`` or ``quintic`` (``sweep_rbf.KERNELS``).
    input_offset, input_scale : array_like, optional
        The box; default the box of ``X`` at :meth:`fit`. Cross-validation
        passes the whole data set's box so that every fold scales alike.
    cache : dict, optional
        Factorizations by point set, shared between estimators.
    """

    family = "rbf"

    def __init__(self, kernel: str = "thin_plate_spline", input_offset=None, input_scale=None,
                 cache: dict | None = None):
        self.kernel = kernel
        self.input_offset = input_offset
        self.input_scale = input_scale
        self.cache = cache

    def fit(self, X: np.ndarray, Y: np.ndarray) -> "RBFSurface":
        X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
        self.offset_, self.scale_ = unit_box(X, self.input_offset, self.input_scale)
        self.solver_ = SharedRBF((X - self.offset_) / self.scale_, Y, self.kernel, self.cache)
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        return self.solver_((np.asarray(X, dtype=float) - self.offset_) / self.scale_)

    def to_parts(self, outputs: Sequence[str]) -> list:
        return [{"form": "rbf", "outputs": list(outputs), "kernel": self.kernel, "epsilon": 1.0,
                 "input_offset": self.offset_.tolist(), "input_scale": self.scale_.tolist(),
                 **self.solver_.to_dict()}]


class PolynomialSurface:
    """Polynomial response surface with term selection, one term set per output.

    Inputs are mapped to ``[-1, 1]`` over the data's box. All monomials up to
    ``degree`` are formed (scikit-learn ``PolynomialFeatures``), except powers
    an input's stations cannot identify (``max_exponents``: with 3 stations
    ``x**3`` is a combination of ``1, x, x**2``). Terms are selected by
    ``LassoLarsIC`` (BIC) on standardized features, then refitted by ordinary
    least squares (numpy ``lstsq``) on the selected terms, so the
    coefficients are unshrunk.

    Parameters
    ----------
    degree : int
    input_offset, input_scale : array_like, optional
        Centre and half-width of the box; default from ``X``.
    max_exponents : array_like of int, optional
        Highest power of each input; default ``stations - 1`` of ``X``.
    """

    family = "polynomial"

    def __init__(self, degree: int = 2, input_offset=None, input_scale=None, max_exponents=None):
        self.degree = degree
        self.input_offset = input_offset
        self.input_scale = input_scale
        self.max_exponents = max_exponents

    @staticmethod
    def term_exponents(n_inputs: int, degree: int, max_exponents=None) -> np.ndarray:
        """Exponents of the non-constant candidate terms, scikit-learn's order."""
        from sklearn.preprocessing import PolynomialFeatures
        powers = PolynomialFeatures(degree, include_bias=False).fit(np.zeros((1, n_inputs))).powers_
        if max_exponents is not None:
            powers = powers[np.all(powers <= np.asarray(max_exponents)[None, :], axis=1)]
        return powers

    def fit(self, X: np.ndarray, Y: np.ndarray) -> "PolynomialSurface":
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.linear_model import LassoLarsIC
        from sklearn.preprocessing import PolynomialFeatures

        X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
        n, d = X.shape
        lo, hi = X.min(axis=0), X.max(axis=0)
        self.offset_ = (lo + hi) / 2 if self.input_offset is None else np.asarray(self.input_offset, float)
        self.scale_ = np.where(hi > lo, (hi - lo) / 2, 1.0) if self.input_scale is None \
            else np.asarray(self.input_scale, float)
        max_exp = self.max_exponents if self.max_exponents is not None else \
            [np.unique(X[:, i]).size - 1 for i in range(d)]
        self.features_ = PolynomialFeatures(self.degree, include_bias=False).fit(np.zeros((1, d)))
        self.keep_ = np.all(self.features_.powers_ <= np.asarray(max_exp)[None, :], axis=1)
        F = self._features(X)
        if F.shape[1] + 2 > n:
            raise ValueError(f"degree {self.degree}: {F.shape[1] + 1} terms need more than {n} points")
        mu, sd = F.mean(axis=0), F.std(axis=0)
        sd = np.where(sd > 0, sd, 1.0)
        Z = (F - mu) / sd
        # BIC needs the noise variance; the full model's residual variance is
        # the usual estimate (one least-squares solve for every output). A
        # floor keeps it positive on exact data, where BIC then keeps every
        # term that lowers the residual measurably.
        design = np.column_stack([np.ones(n), Z])
        resid = Y - design @ np.linalg.lstsq(design, Y, rcond=None)[0]
        dof = max(n - design.shape[1], 1)
        floor = (1e-12 * np.maximum(np.abs(Y).max(axis=0), 1e-300)) ** 2
        sigma2 = np.maximum(np.einsum("nm,nm->m", resid, resid) / dof, floor)
        ones_f = np.column_stack([np.ones(n), F])
        self.selected_ = []
        # coef_[0] is the constant, coef_[1 + t] multiplies feature t; terms an
        # output did not select stay exactly 0.
        self.coef_ = np.zeros((1 + F.shape[1], Y.shape[1]))
        for j in range(Y.shape[1]):
            y = Y[:, j]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                lars = LassoLarsIC(criterion="bic", noise_variance=float(sigma2[j])).fit(Z, y)
            sel = np.flatnonzero(lars.coef_ != 0)
            # Ordinary least squares on the selected terms: unshrunk coefficients.
            cols = np.r_[0, 1 + sel]
            self.coef_[cols, j] = np.linalg.lstsq(ones_f[:, cols], y, rcond=None)[0]
            self.selected_.append(sel)
        self.covariance_, self.noise_variance_ = self._covariances(ones_f, Y)
        return self

    def _covariances(self, ones_f: np.ndarray, Y: np.ndarray):
        """Per output: least-squares covariance ``s^2 (F^T F)^-1`` of the selected terms and ``s^2``.

        ``s^2`` is the residual variance over ``n - terms`` degrees of freedom
        (selection by BIC is not accounted for: the band is conditional on the
        selected terms).
        """
        n = ones_f.shape[0]
        covs, noise = [], []
        for j, sel in enumerate(self.selected_):
            cols = np.r_[0, 1 + sel]
            F = ones_f[:, cols]
            res = Y[:, j] - F @ self.coef_[cols, j]
            s2 = float(res @ res) / max(n - cols.size, 1)
            covs.append(s2 * np.linalg.pinv(F.T @ F))
            noise.append(s2)
        return covs, noise

    def to_std(self, outputs: Sequence[str]) -> dict:
        powers = self.features_.powers_[self.keep_]
        d = powers.shape[1]
        out = {}
        for o, sel, cov, s2 in zip(outputs, self.selected_, self.covariance_, self.noise_variance_):
            exponents = np.vstack([np.zeros((1, d), dtype=np.int64), powers[sel]])
            out[o] = {"form": "polynomial", "input_offset": self.offset_.tolist(),
                      "input_scale": self.scale_.tolist(), "exponents": exponents.astype(int).tolist(),
                      "covariance": cov.tolist(), "noise_variance": s2}
        return out

    def _features(self, X: np.ndarray) -> np.ndarray:
        u = (np.asarray(X, dtype=float) - self.offset_) / self.scale_
        return self.features_.transform(u)[:, self.keep_]

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Predictions of the fitted polynomials, shape ``(n, m)``."""
        F = self._features(X)
        return self.coef_[0] + F @ self.coef_[1:]

    def to_parts(self, outputs: Sequence[str]) -> list:
        powers = self.features_.powers_[self.keep_]
        d = powers.shape[1]
        used = sorted(set().union(*[set(s.tolist()) for s in self.selected_]))
        # Row 0 is the constant; then every term any output selected, in
        # scikit-learn's order; a term an output did not select has coefficient 0.
        exponents = np.vstack([np.zeros((1, d), dtype=np.int64), powers[used]])
        coef = self.coef_[np.r_[0, 1 + np.asarray(used, dtype=np.int64)]]
        return [{"form": "polynomial", "outputs": list(outputs), "input_offset": self.offset_.tolist(),
                 "input_scale": self.scale_.tolist(), "exponents": exponents.astype(int).tolist(),
                 "coefficients": coef.tolist(),
                 "terms_selected": {o: int(s.size) + 1 for o, s in zip(outputs, self.selected_)}}]


class TrendRBFSurface:
    """A selected polynomial trend plus an RBF interpolant of its residuals.

    The regression carries the smooth global shape (what a low-order
    polynomial predicts well away from the points), the RBF makes the sum
    pass through every point. On smooth panel data it therefore generalizes
    like the regression and still reproduces the points, which the contract
    asks for; on noisy data it interpolates the noise like any interpolant,
    and cross-validation says so. Stored as two parts (``polynomial`` and
    ``rbf``) listing the same outputs, whose values add.

    Parameters
    ----------
    degree : int
        Degree of the :class:`PolynomialSurface` trend.
    kernel : str
        Kernel of the :class:`RBFSurface` of the residuals.
    lower, upper : array_like, optional
        The data's box (default from ``X``).
    max_exponents : array_like of int, optional
    trend : PolynomialSurface, optional
        A trend already fitted to the same ``X, Y`` with the same settings
        (cross-validation shares the fold fits of ``polynomial:<degree>``);
        default: fit one.
    cache : dict, optional
        Factorizations shared with the other RBF candidates (:class:`RBFSurface`).
    """

    family = "rbf"

    def __init__(self, degree: int = 2, kernel: str = "cubic", lower=None, upper=None, max_exponents=None,
                 trend: "PolynomialSurface | None" = None, cache: dict | None = None):
        self.degree = degree
        self.kernel = kernel
        self.lower = lower
        self.upper = upper
        self.max_exponents = max_exponents
        self.trend = trend
        self.cache = cache

    def fit(self, X: np.ndarray, Y: np.ndarray) -> "TrendRBFSurface":
        X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
        lo = X.min(axis=0) if self.lower is None else np.asarray(self.lower, float)
        hi = X.max(axis=0) if self.upper is None else np.asarray(self.upper, float)
        self.trend_ = fitted_trend(self.trend, degree=self.degree, lower=lo, upper=hi,
                                   max_exponents=self.max_exponents, X=X, Y=Y)
        self.rbf_ = RBFSurface(self.kernel, lo, hi - lo, self.cache).fit(X, Y - self.trend_.predict(X))
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        return self.trend_.predict(X) + self.rbf_.predict(X)

    def to_parts(self, outputs: Sequence[str]) -> list:
        return self.trend_.to_parts(outputs) + self.rbf_.to_parts(outputs)


def fitted_trend(trend: "PolynomialSurface | None", *, degree: int, lower, upper, max_exponents,
                 X: np.ndarray, Y: np.ndarray) -> PolynomialSurface:
    """The polynomial trend under an RBF of the residuals: ``trend`` when cross-validation already
    fitted it to these points, else a :class:`PolynomialSurface` of ``degree`` scaled to the box."""
    if trend is not None:
        return trend
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    return PolynomialSurface(degree, (lower + upper) / 2, (upper - lower) / 2, max_exponents).fit(X, Y)
