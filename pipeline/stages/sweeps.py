"""Sweeps to response surfaces (issue 5; seed 001 sec. 6.2 and 7.1).

A ``[[sweep]]`` of ``campaign.toml`` names a CSV file of panel/BEM or CFD runs
over trim controls (``awa_deg``, ``m_tv``, ``m_hr`` ...) and the force and
moment coefficients they produced. :func:`fit_sweep` turns it into one
``surface/<sweep>`` model document that :class:`ResponseSurface` of
``pipeline/pack/models/surface.py`` evaluates with numpy alone:

1. **Validation.** Declared columns present, finite and numeric; every input
   varies; the inputs span all their dimensions; repeated input points agree
   (identical repeats are merged, conflicting ones are a :class:`DataError`
   naming both lines).
2. **Moments to the VPP origin** (:func:`transfer_moments`): the file's
   moments are about ``moment_point_m``, the pack reports them about
   ``vpp_origin_m``.
3. **Candidates, scored by k-fold cross-validation** on one fold assignment
   shared by all of them (:func:`fold_assignment`):

   * ``spline`` -- interpolating tensor-product splines on a full grid
     (:class:`TensorSplineSurface`; the seeds' "sequential splines"),
   * ``rbf:<kernel>`` -- radial-basis interpolation (:class:`RBFSurface`,
     SciPy ``RBFInterpolator``) for partial grids and scattered points,
   * ``rbf:cubic+polynomial:<degree>`` -- a selected polynomial trend plus an
     RBF interpolant of its residuals (:class:`TrendRBFSurface`): generalizes
     like the regression on smooth data and still reproduces every point,
   * ``polynomial:<degree>`` -- polynomial response surfaces with term
     selection (:class:`PolynomialSurface`, scikit-learn) for noisy data.

4. **Choice per output** (:func:`choose`): the lowest CV RMSE, except that a
   regression which does not reproduce the points must beat the best
   interpolant by :data:`REGRESSION_MARGIN` and by more than
   :data:`REGRESSION_MIN_GAIN` of the output's standard deviation, because
   the contract asks panel surfaces to reproduce their points. ``model`` in
   ``campaign.toml`` forces a family. Every candidate's CV error and the
   reason for the choice go to the QA document.

The three estimators follow scikit-learn's conventions: hyper-parameters and
what they need to know about the whole data set (grid stations, input box)
in the constructor, ``fit(X, Y) -> self``, ``predict(X) -> (n, m)``, fitted
state in trailing-underscore attributes, plus ``to_parts(outputs)`` giving the
portable stored form (a list of reader parts whose values add). ``X`` is ``(n, n_inputs)`` in the inputs' units, ``Y``
``(n, n_outputs)``.

Everything is deterministic: points are sorted before anything else (row
order of the file does not matter), folds come from a fixed seed, and no
estimator draws random numbers.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
from scipy.interpolate import BSpline, NdBSpline, RBFInterpolator, make_interp_spline
from scipy.spatial import ConvexHull, QhullError
from threadpoolctl import threadpool_limits

from .. import errors, records
from ..pack import numerics
from ..pack.models import surface as surface_reader

# --------------------------------------------------------------------------- #
# Settings (recorded in every document's "fit" block)
# --------------------------------------------------------------------------- #
#: Model families a ``[[sweep]]`` may force with ``model = "..."``.
FAMILIES = ("spline", "rbf", "polynomial")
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
DEFAULT_FOLDS = 5
#: A regression that does not reproduce the points is chosen over the best
#: interpolant only if its CV RMSE is below this fraction of the interpolant's.
#: On noise an interpolant's held-out error is about sqrt(1 + sum w_j**2) ~
#: 1.2-1.5 times the noise, a regression's about 1.0-1.05 times, so the ratio
#: is ~0.85 with a scatter of ~0.05 between data sets of 100-200 points (at
#: 0.9, one output in eight of such noisy sweeps kept an interpolant). On
#: smooth data the two are close and the absolute test below decides.
REGRESSION_MARGIN = 0.95
#: ... and only if the CV RMSE it gains over the interpolant exceeds this
#: fraction of the output's standard deviation. Below that the data are
#: effectively exact (panel-code output, printed to ~6 digits): smoothing
#: cannot help a VPP, and the contract's "reproduce the points" wins. Without
#: it a degree-4 polynomial whose bias is 1e-6 of the spread beat the
#: interpolants of the demo's noise-free cmy and cmz by a hair (2.50e-6 vs
#: 2.79e-6) and left 1e-5 relative residuals at the points.
REGRESSION_MIN_GAIN = 1e-4
#: A fit "reproduces the points" when every residual is within this fraction
#: of the output's largest magnitude.
EXACT_RTOL = 1e-9
#: Relative tolerance under which repeated input points count as the same run.
DUPLICATE_RTOL = 1e-12
#: Reader self-check: numpy evaluation vs the fitted SciPy/scikit-learn model.
READER_RTOL = 1e-10

# Output names whose moments are transferred, in (x, y, z) order.
_FORCES = {"coefficient": ("cfx", "cfy", "cfz"), "dimensional": ("fx_n", "fy_n", "fz_n")}
_MOMENTS = {"coefficient": ("cmx", "cmy", "cmz"), "dimensional": ("mx_nm", "my_nm", "mz_nm")}
# Unit of a column from its suffix (docs/raw-data.md); no suffix: dimensionless.
_UNITS = {"_deg": "deg", "_rad": "rad", "_mps": "m/s", "_kts": "kn", "_mm": "mm", "_m2": "m^2",
          "_m3": "m^3", "_nm": "N m", "_n": "N", "_kgm3": "kg/m^3", "_m": "m"}

MOMENT_CONVENTION = (
    "Boat axes: x forward along the centreline, y to port, z up (right-handed, "
    "docs/raw-data.md). A moment about point P is sum (r - P) x F; moving the "
    "reference point from r_old (moment_point_m) to r_new (vpp_origin_m) gives "
    "M_new = M_old + (r_old - r_new) x F. In coefficient form (cm = M / (q A L), "
    "cf = F / (q A)) the lever is divided by reference_length_m: "
    "cm_new = cm_old + ((r_old - r_new) / L) x cf. Positive cmx heels to "
    "starboard, so a side force to port above the origin gives cmx < 0.")


def _unit(name: str) -> str:
    for suffix in sorted(_UNITS, key=len, reverse=True):
        if name.endswith(suffix):
            return _UNITS[suffix]
    return "1"


def _float(x) -> float:
    return float(x)


# --------------------------------------------------------------------------- #
# Moments
# --------------------------------------------------------------------------- #
def transfer_moments(values: Mapping[str, np.ndarray], moment_point_m: Sequence[float],
                     vpp_origin_m: Sequence[float], reference_length_m: float | None = None,
                     *, model: str = "surface") -> tuple[dict, dict]:
    """Move moment outputs from ``moment_point_m`` to ``vpp_origin_m``.

    ``M_new = M_old + (r_old - r_new) x F`` in boat axes (x forward, y to
    port, z up, metres). Coefficients ``cmx, cmy, cmz`` use the forces
    ``cfx, cfy, cfz`` and the lever divided by ``reference_length_m`` (both
    are normalized by the same ``q A``, the moments also by ``L``);
    dimensional ``mx_nm, my_nm, mz_nm`` use ``fx_n, fy_n, fz_n`` and the
    lever in metres. Other names pass through unchanged.

    Parameters
    ----------
    values : mapping of str to ndarray
        Output columns.
    moment_point_m, vpp_origin_m : 3 floats, m
        Point the moments are about in the file, and point wanted.
    reference_length_m : float, optional, m
        Needed when moment coefficients must move.
    model : str
        Model key for error messages.

    Returns
    -------
    values : dict
        Copy with moved moments.
    record : dict
        What was done (for the model and QA documents).

    Raises
    ------
    errors.FitError
        A moment must move but a force it needs or the reference length is missing.
    """
    r_old = np.asarray(moment_point_m, dtype=float)
    r_new = np.asarray(vpp_origin_m, dtype=float)
    lever = r_old - r_new
    out = {k: np.array(v, dtype=float) for k, v in values.items()}
    record = {"about_m": r_new.tolist(), "source_point_m": r_old.tolist(),
              "reference_length_m": reference_length_m, "transferred": [],
              "convention": MOMENT_CONVENTION}
    if not np.any(lever):
        return out, record
    for form in ("coefficient", "dimensional"):
        moments = [(i, m) for i, m in enumerate(_MOMENTS[form]) if m in values]
        if not moments:
            continue
        if form == "coefficient":
            if reference_length_m is None or not reference_length_m > 0:
                raise errors.FitError(model, f"moment coefficients {[m for _, m in moments]} must move "
                                      f"from moment_point_m {r_old.tolist()} to vpp_origin_m "
                                      f"{r_new.tolist()}, which needs a positive reference_length_m")
            a = lever / reference_length_m
        else:
            a = lever
        forces = _FORCES[form]
        for i, m in moments:
            j, k = (i + 1) % 3, (i + 2) % 3
            # (a x F)_i = a_j F_k - a_k F_j: a force is needed only where its lever is not zero.
            need = [forces[k]] if a[j] else []
            need += [forces[j]] if a[k] else []
            missing = [f for f in need if f not in values]
            if missing:
                raise errors.FitError(model, f"{m} must move from moment_point_m {r_old.tolist()} to "
                                      f"vpp_origin_m {r_new.tolist()}, which needs the output(s) "
                                      f"{missing}; declare them in the sweep's outputs")
            delta = np.zeros_like(out[m])
            if a[j]:
                delta = delta + a[j] * np.asarray(values[forces[k]], dtype=float)
            if a[k]:
                delta = delta - a[k] * np.asarray(values[forces[j]], dtype=float)
            out[m] = np.asarray(values[m], dtype=float) + delta
            record["transferred"].append(m)
    return out, record


# --------------------------------------------------------------------------- #
# Folds and grids
# --------------------------------------------------------------------------- #
def fold_assignment(X: np.ndarray, folds: int, seed: int = 0) -> np.ndarray:
    """Fold index of every point, balanced, independent of the row order.

    Points are ranked lexicographically by their inputs and the ranks are
    dealt to folds by a permutation from ``numpy.random.default_rng(seed)``,
    so the same set of points always gets the same folds.
    """
    n = X.shape[0]
    order = np.lexsort(X.T[::-1])
    fold = np.empty(n, dtype=np.int64)
    fold[order] = np.random.default_rng(seed).permutation(n) % folds
    return fold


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
        """Fill absent nodes so that the coefficient roughness is least."""
        shape = present.shape
        inv = [np.linalg.inv(BSpline.design_matrix(a, t, k).toarray())
               for a, t, k in zip(axes, knots, degrees)]
        diff2 = [np.diff(np.eye(n), 2, axis=0) for n in shape]
        diff1 = [np.diff(np.eye(n), 1, axis=0) for n in shape]

        def along(mat, arr, i):
            return np.moveaxis(np.tensordot(mat, arr, axes=(1, i)), 0, i)

        def roughness(v):  # v: shape + (q,) -> stacked penalty rows (rows, q)
            c = v
            for i, b in enumerate(inv):
                c = along(b, c, i)
            rows = []
            for i, n in enumerate(shape):
                if n >= 3:
                    rows.append(along(diff2[i], c, i).reshape(-1, v.shape[-1]))
                # A faint first-difference term only breaks ties where the
                # second differences leave a node free (2-station inputs).
                rows.append(1e-3 * along(diff1[i], c, i).reshape(-1, v.shape[-1]))
            return np.concatenate(rows, axis=0)

        missing = np.flatnonzero(~present.ravel())
        unit = np.zeros((present.size, missing.size))
        unit[missing, np.arange(missing.size)] = 1.0
        a = roughness(unit.reshape(shape + (missing.size,)))
        b = roughness(np.where(present[..., None], values, 0.0))
        ata = a.T @ a
        ata[np.diag_indices_from(ata)] += 1e-12 * max(np.trace(ata) / missing.size, 1e-300)
        fill = -np.linalg.solve(ata, a.T @ b)
        out = values.reshape(-1, values.shape[-1]).copy()
        out[missing] = fill
        return out.reshape(values.shape)

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Values of the fitted SciPy ``NdBSpline`` at ``X``, shape ``(n, m)``."""
        return np.asarray(self.spline_(np.asarray(X, dtype=float)))

    def to_parts(self, outputs: Sequence[str]) -> list:
        spline = numerics.TensorBSpline(self.knots_, self.degrees_, self.coefficients_)
        return [{"form": "tensor_spline", "outputs": list(outputs), "spline": spline.to_dict()}]


class RBFSurface:
    """Radial-basis interpolant (SciPy ``RBFInterpolator``) in unit-box coordinates.

    Inputs are scaled by the data's box, ``u = (x - input_offset) /
    input_scale``, so that degrees and dimensionless trim controls weigh
    alike in the distances. No smoothing: it reproduces every point.

    Parameters
    ----------
    kernel : str
        A SciPy kernel name; polyharmonic by default.
    input_offset, input_scale : array_like, optional
        The box; default the box of ``X`` at :meth:`fit`. Cross-validation
        passes the whole data set's box so that every fold scales alike.
    epsilon : float
        Shape parameter (irrelevant for polyharmonic kernels).
    """

    family = "rbf"

    def __init__(self, kernel: str = "thin_plate_spline", input_offset=None, input_scale=None,
                 epsilon: float = 1.0):
        self.kernel = kernel
        self.input_offset = input_offset
        self.input_scale = input_scale
        self.epsilon = epsilon

    def fit(self, X: np.ndarray, Y: np.ndarray) -> "RBFSurface":
        X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
        lo, hi = X.min(axis=0), X.max(axis=0)
        self.offset_ = lo if self.input_offset is None else np.asarray(self.input_offset, float)
        self.scale_ = np.where(hi > lo, hi - lo, 1.0) if self.input_scale is None \
            else np.asarray(self.input_scale, float)
        self.interpolator_ = RBFInterpolator((X - self.offset_) / self.scale_, Y,
                                             kernel=self.kernel, epsilon=self.epsilon)
        for attr in ("_coeffs", "_shift", "_scale", "powers", "y"):
            if not hasattr(self.interpolator_, attr):  # a SciPy change, not a data problem
                raise RuntimeError(f"scipy RBFInterpolator has no {attr!r}; update sweeps.RBFSurface")
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        return self.interpolator_((np.asarray(X, dtype=float) - self.offset_) / self.scale_)

    def to_parts(self, outputs: Sequence[str]) -> list:
        it = self.interpolator_
        n = it.y.shape[0]
        return [{"form": "rbf", "outputs": list(outputs), "kernel": it.kernel,
                "epsilon": _float(it.epsilon), "input_offset": self.offset_.tolist(),
                "input_scale": self.scale_.tolist(), "centers": it.y.tolist(),
                "weights": it._coeffs[:n].tolist(), "tail_exponents": np.asarray(it.powers).tolist(),
                "tail_shift": np.asarray(it._shift).tolist(), "tail_scale": np.asarray(it._scale).tolist(),
                "tail_coefficients": it._coeffs[n:].tolist()}]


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
        return self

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
    """

    family = "rbf"

    def __init__(self, degree: int = 2, kernel: str = "cubic", lower=None, upper=None, max_exponents=None,
                 trend: "PolynomialSurface | None" = None):
        self.degree = degree
        self.kernel = kernel
        self.lower = lower
        self.upper = upper
        self.max_exponents = max_exponents
        self.trend = trend

    def fit(self, X: np.ndarray, Y: np.ndarray) -> "TrendRBFSurface":
        X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
        lo = X.min(axis=0) if self.lower is None else np.asarray(self.lower, float)
        hi = X.max(axis=0) if self.upper is None else np.asarray(self.upper, float)
        self.trend_ = self.trend if self.trend is not None else \
            PolynomialSurface(self.degree, (lo + hi) / 2, (hi - lo) / 2, self.max_exponents).fit(X, Y)
        self.rbf_ = RBFSurface(self.kernel, lo, hi - lo).fit(X, Y - self.trend_.predict(X))
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        return self.trend_.predict(X) + self.rbf_.predict(X)

    def to_parts(self, outputs: Sequence[str]) -> list:
        return self.trend_.to_parts(outputs) + self.rbf_.to_parts(outputs)


# --------------------------------------------------------------------------- #
# Candidates, cross-validation, choice
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class Candidate:
    """One candidate model: ``name`` like ``rbf:cubic``, a family and a factory."""

    name: str
    family: str
    make: object  # (**shared) -> estimator
    exact: bool   # interpolates by construction
    #: Name of the polynomial candidate whose fit this one's trend is (its fold
    #: fits are passed as ``make(trend=...)`` instead of being refitted).
    trend: str | None = None


@dataclass
class Choice:
    """The choice for one output."""

    output: str
    candidate: str
    family: str
    reason: str
    scores: dict = field(default_factory=dict)


def candidates(X: np.ndarray, grid: Grid, folds: np.ndarray, family: str | None = None):
    """The candidates that apply to these points, and why the others do not.

    Returns ``(list of Candidate, dict name -> reason not applicable)``.
    """
    n, d = X.shape
    n_train = n - int(np.bincount(folds).max())
    lo, hi = X.min(axis=0), X.max(axis=0)
    skipped, out = {}, []
    if grid.kind == "full":
        axes = grid.axes
        out.append(Candidate("spline", "spline", lambda: TensorSplineSurface(axes=axes), True))
    else:
        skipped["spline"] = (f"inputs are not a full grid ({grid.n_present} of the {grid.n_nodes} "
                             f"station combinations present)")
    for kernel in RBF_KERNELS:
        tail = math.comb(d + (2 if kernel == "quintic" else 1), d)
        if n_train < tail + 1:
            skipped[f"rbf:{kernel}"] = f"needs more than {tail} points per training fold"
            continue
        out.append(Candidate(f"rbf:{kernel}", "rbf",
                             lambda k=kernel: RBFSurface(k, input_offset=lo, input_scale=hi - lo), True))
    max_exp = [a.size - 1 for a in grid.axes]
    previous = -1
    for degree in POLYNOMIAL_DEGREES:
        terms = PolynomialSurface.term_exponents(d, degree, max_exp).shape[0]
        if terms == previous:
            continue  # the stations allow no new term at this degree
        previous = terms
        if 2 * (terms + 1) > n_train:
            skipped[f"polynomial:{degree}"] = (f"{terms + 1} terms need at least {2 * (terms + 1)} "
                                               f"points per training fold")
            continue
        out.append(Candidate(f"polynomial:{degree}", "polynomial",
                             lambda g=degree: PolynomialSurface(g, (lo + hi) / 2, (hi - lo) / 2, max_exp),
                             False))
        if degree >= 2:  # a linear trend is what the RBF tails already have
            out.append(Candidate(f"rbf:{TREND_KERNEL}+polynomial:{degree}", "rbf",
                                 lambda g=degree, trend=None: TrendRBFSurface(g, TREND_KERNEL, lo, hi,
                                                                              max_exp, trend),
                                 True, trend=f"polynomial:{degree}"))
    # Family order on ties: spline, rbf, polynomial.
    rank = {f: i for i, f in enumerate(FAMILIES)}
    out.sort(key=lambda c: rank[c.family])
    if family is not None:
        out = [c for c in out if c.family == family]
    return out, skipped


def cross_validate(candidate: Candidate, X: np.ndarray, Y: np.ndarray, folds: np.ndarray,
                   fold_fits: dict | None = None) -> np.ndarray:
    """Held-out predictions of ``candidate`` for every point, shape ``(n, m)``.

    ``fold_fits``, when given, maps ``(candidate name, fold)`` to the
    estimator fitted without that fold; polynomial fits are stored there and a
    trend candidate (``candidate.trend``) reuses them instead of refitting.
    """
    pred = np.empty_like(Y)
    for f in range(int(folds.max()) + 1):
        test = folds == f
        shared = None if fold_fits is None or candidate.trend is None else \
            fold_fits.get((candidate.trend, f))
        est = (candidate.make(trend=shared) if shared is not None else candidate.make()).fit(X[~test], Y[~test])
        if fold_fits is not None and candidate.family == "polynomial":
            fold_fits[(candidate.name, f)] = est
        pred[test] = est.predict(X[test])
    return pred


def choose(output: str, scores: Mapping[str, dict], order: Sequence[Candidate], n_folds: int,
           forced: str | None, exact_of, spread: float = math.inf) -> Choice:
    """Pick the candidate for one output from its CV scores.

    ``exact_of(name)`` tells whether a regression candidate reproduces the
    points when fitted to all of them (called only when it matters).
    ``spread`` is the output's standard deviation over the points (its unit):
    a regression replaces the best interpolant only when its CV RMSE is below
    :data:`REGRESSION_MARGIN` times the interpolant's *and* lower by more than
    :data:`REGRESSION_MIN_GAIN` times ``spread``.
    """
    ranked = sorted((c for c in order if scores[c.name].get("cv_rmse") is not None),
                    key=lambda c: scores[c.name]["cv_rmse"])  # stable: ties keep family order
    if not ranked:
        raise ValueError("no candidate could be cross-validated")
    best = ranked[0]
    rmse = scores[best.name]["cv_rmse"]
    cv = f"{n_folds}-fold CV RMSE"
    if forced is not None:
        return Choice(output, best.name, best.family,
                      f"family forced by campaign.toml (model = '{forced}'); {best.name} has its "
                      f"lowest {cv} ({rmse:.3g})")
    if best.exact:
        return Choice(output, best.name, best.family,
                      f"{best.name} has the lowest {cv} ({rmse:.3g}) and reproduces every point")
    if exact_of(best.name):
        return Choice(output, best.name, best.family,
                      f"{best.name} has the lowest {cv} ({rmse:.3g}) and reproduces every point "
                      f"to {EXACT_RTOL:g} relative")
    interp = next((c for c in ranked if c.exact), None)
    if interp is None:
        return Choice(output, best.name, best.family,
                      f"{best.name} has the lowest {cv} ({rmse:.3g}); no interpolant applies")
    irmse = scores[interp.name]["cv_rmse"]
    material = irmse - rmse > REGRESSION_MIN_GAIN * spread
    if rmse < REGRESSION_MARGIN * irmse and material:
        return Choice(output, best.name, best.family,
                      f"regression {best.name} has the lowest {cv} ({rmse:.3g}), "
                      f"{100 * (1 - rmse / irmse):.0f}% below the best interpolant {interp.name} "
                      f"({irmse:.3g}): held-out points are predicted better by smoothing than by "
                      f"passing through every point, i.e. the points scatter (noise)")
    why = (f"is not more than {100 * (1 - REGRESSION_MARGIN):.0f}% better" if material or
           rmse >= REGRESSION_MARGIN * irmse else
           f"gains only {irmse - rmse:.3g}, less than {REGRESSION_MIN_GAIN:g} of the output's "
           f"standard deviation ({spread:.3g}): the points are effectively exact")
    return Choice(output, interp.name, interp.family,
                  f"interpolant {interp.name} kept ({cv} {irmse:.3g}): regression {best.name} "
                  f"({rmse:.3g}) {why}, and the contract asks the surface to reproduce the points")


# --------------------------------------------------------------------------- #
# Validation
# --------------------------------------------------------------------------- #
def _validated_arrays(table: records.Table, config: records.SweepConfig, model: str):
    inputs, outputs = list(config.inputs), list(config.outputs)
    if not inputs or not outputs:
        raise errors.FitError(model, "a sweep needs at least one input and one output")
    for kind, names in (("inputs", inputs), ("outputs", outputs)):
        dup = sorted({x for x in names if names.count(x) > 1})
        if dup:
            raise errors.FitError(model, f"{kind} name {dup} more than once")
    both = sorted(set(inputs) & set(outputs))
    if both:
        raise errors.FitError(model, f"{both} declared both as input and as output")
    if config.model is not None and config.model not in FAMILIES:
        raise errors.FitError(model, f"model = {config.model!r} is not one of {list(FAMILIES)}")
    frame = table.frame
    missing = [c for c in inputs + outputs if c not in frame.columns]
    if missing:
        raise errors.DataError(table.path, f"declared column(s) {missing} of sweep '{config.name}' "
                               f"are not in the file (columns: {list(frame.columns)})",
                               column=missing[0])
    arrays = {}
    for c in inputs + outputs:
        col = pd.to_numeric(frame[c], errors="coerce").to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(col))
        if bad.size:
            raise errors.DataError(table.path, f"{frame[c].iloc[bad[0]]!r} is not a finite number "
                                   f"({bad.size} such row(s))", line=table.line_of(bad[0]), column=c)
        arrays[c] = col
    X = np.column_stack([arrays[c] for c in inputs])
    Y = np.column_stack([arrays[c] for c in outputs])
    lines = np.asarray(table.lines, dtype=np.int64)
    if X.shape[0] == 0:
        raise errors.DataError(table.path, "the sweep file has no rows")
    for i, c in enumerate(inputs):
        if np.all(X[:, i] == X[0, i]):
            raise errors.DataError(table.path, f"input '{c}' never varies (all {X.shape[0]} rows, lines "
                                   f"{lines.min()}-{lines.max()}, have {X[0, i]:g}); a surface "
                                   f"cannot depend on it: drop it from the sweep's inputs", column=c)
    return X, Y, lines


def _merge_duplicates(X, Y, lines, table, outputs):
    """Sort points, merge identical repeats, refuse conflicting ones."""
    order = np.lexsort(np.column_stack([X, lines]).T[::-1])  # inputs, then file order
    X, Y, lines = X[order], Y[order], lines[order]
    same = np.r_[False, np.all(X[1:] == X[:-1], axis=1)]
    keep = ~same
    merged = []
    first = np.maximum.accumulate(np.where(keep, np.arange(X.shape[0]), 0))
    for r in np.flatnonzero(same):
        f = first[r]
        close = np.abs(Y[r] - Y[f]) <= DUPLICATE_RTOL * np.maximum(np.abs(Y[r]), np.abs(Y[f]))
        if not close.all():
            j = int(np.flatnonzero(~close)[0])
            raise errors.DataError(table.path, f"same inputs as line {lines[f]} but {outputs[j]} = "
                                   f"{float(Y[r, j])!r} there is {float(Y[f, j])!r}; a sweep point must have one "
                                   f"result (remove or correct one of the runs)",
                                   line=int(lines[r]), column=outputs[j])
        merged.append([int(lines[f]), int(lines[r])])
    return X[keep], Y[keep], lines[keep], merged


def _validity(X: np.ndarray, grid: Grid, names: Sequence[str], model: str) -> numerics.Validity:
    box = numerics.Validity(tuple(names), X.min(axis=0), X.max(axis=0))
    n, d = X.shape
    s = box.scale(X)
    # Points on a hyperplane cannot determine a surface across it.
    sv = np.linalg.svd(s - s.mean(axis=0), compute_uv=False)
    if d > 1 and sv[-1] <= 1e-9 * sv[0]:
        raise errors.FitError(model, f"the inputs {list(names)} do not vary independently: the "
                              f"points lie on a hyperplane of the input space (e.g. one input is a "
                              f"fixed combination of the others)")
    if grid.kind == "full" or d == 1:
        return box  # the hull is the box
    try:
        hull = ConvexHull(s)
    except QhullError as exc:  # pragma: no cover - the SVD test catches flat sets first
        raise errors.FitError(model, f"convex hull of the inputs failed: {exc}") from None
    # Qhull triangulates facets; coplanar pieces repeat one plane. Rounding
    # before np.unique makes the duplicates identical and the order sorted.
    eq = np.unique(np.round(hull.equations, 12), axis=0)
    return numerics.Validity(tuple(names), box.lower, box.upper, eq)


# --------------------------------------------------------------------------- #
# The stage
# --------------------------------------------------------------------------- #
def fit_sweep(table: records.Table, config: records.SweepConfig, *, seed: int = 0,
              folds: int = DEFAULT_FOLDS) -> records.StageOutput:
    """Fit the response surfaces of one ``[[sweep]]``.

    Parameters
    ----------
    table : records.Table
        The sweep's validated CSV (ingest), columns in canonical units.
    config : records.SweepConfig
        The ``[[sweep]]`` section: inputs, outputs, ``moment_point_m`` and
        ``vpp_origin_m`` (m, boat axes), ``reference_area_m2``,
        ``reference_length_m`` (m) and an optional forced ``model`` family.
    seed : int
        Seed of the cross-validation fold assignment.
    folds : int
        Number of cross-validation folds (fewer when there are fewer points).

    Returns
    -------
    records.StageOutput
        ``models["surface/<name>"]``: the document :class:`ResponseSurface`
        reads; ``qa["surface/<name>"]``: grid, moment transfer, every
        candidate's CV errors, the choice and its reason, residuals at the
        points.

    Raises
    ------
    errors.DataError
        Missing or non-numeric declared columns, an input that never varies,
        repeated input points with different outputs.
    errors.FitError
        Bad sweep declaration, too few points, inputs that do not vary
        independently, moments that cannot be transferred, a forced family
        that does not apply.
    """
    # Single-threaded BLAS: the systems here are small (a few thousand rows),
    # where OpenBLAS threads gain little, and on a loaded 2-core machine their
    # spin-waiting made the demo fit 20x slower (233 s against 12 s). One
    # thread also fixes the summation order, so the pack is byte-identical
    # whatever the machine's core count.
    with threadpool_limits(limits=1, user_api="blas"):
        return _fit_sweep(table, config, seed, folds)


def _fit_sweep(table: records.Table, config: records.SweepConfig, seed: int, folds: int) -> records.StageOutput:
    model = f"surface/{config.name}"
    inputs, outputs = tuple(config.inputs), tuple(config.outputs)
    X, Y, lines = _validated_arrays(table, config, model)
    n_rows = X.shape[0]
    X, Y, lines, merged = _merge_duplicates(X, Y, lines, table, outputs)
    n, d = X.shape
    if n < d + 3:
        raise errors.FitError(model, f"{n} distinct points cannot determine a surface over {d} "
                              f"inputs (need at least {d + 3})")
    moved, moment_record = transfer_moments({o: Y[:, j] for j, o in enumerate(outputs)},
                                            config.moment_point_m, config.vpp_origin_m,
                                            config.reference_length_m, model=model)
    Y = np.column_stack([moved[o] for o in outputs])
    moment_record["reference_area_m2"] = config.reference_area_m2
    grid = Grid.of(X)
    validity = _validity(X, grid, inputs, model)

    k = int(min(folds, n))
    fold = fold_assignment(X, k, seed)
    cands, skipped = candidates(X, grid, fold, config.model)
    if not cands:
        why = "; ".join(f"{c}: {r}" for c, r in skipped.items() if c.split(":")[0] == config.model)
        raise errors.FitError(model, f"model = '{config.model}' cannot be fitted to this sweep ({why})")

    scores = {o: {} for o in outputs}
    fold_fits: dict = {}
    # Polynomials first, so that the trend candidates reuse their fold fits.
    for c in sorted(cands, key=lambda c: c.family != "polynomial"):
        try:
            with np.errstate(all="ignore"):
                pred = cross_validate(c, X, Y, fold, fold_fits)
            err = pred - Y
            ok = np.all(np.isfinite(err), axis=0)
        except (np.linalg.LinAlgError, ValueError) as exc:
            for o in outputs:
                scores[o][c.name] = {"family": c.family, "cv_rmse": None, "failed": str(exc)}
            continue
        for j, o in enumerate(outputs):
            if not ok[j]:
                scores[o][c.name] = {"family": c.family, "cv_rmse": None, "failed": "non-finite predictions"}
                continue
            rmse = float(np.sqrt(np.mean(err[:, j] ** 2)))
            sd = float(Y[:, j].std())
            scores[o][c.name] = {"family": c.family, "cv_rmse": rmse,
                                 "cv_max_abs": float(np.abs(err[:, j]).max()),
                                 "cv_nrmse": rmse / sd if sd > 0 else 0.0}

    full_fits = {}

    def fitted(name, cols):
        key = (name, tuple(cols))
        if key not in full_fits:
            cand = next(c for c in cands if c.name == name)
            full_fits[key] = cand.make().fit(X, Y[:, cols])
        return full_fits[key]

    def exact_of(j):
        def check(name):
            est = fitted(name, [j])
            res = np.abs(est.predict(X)[:, 0] - Y[:, j])
            return bool(res.max() <= EXACT_RTOL * max(np.abs(Y[:, j]).max(), 1e-300))
        return check

    choices = []
    for j, o in enumerate(outputs):
        try:
            ch = choose(o, scores[o], cands, k, config.model, exact_of(j), float(Y[:, j].std()))
        except ValueError:
            fails = "; ".join(f"{c}: {s.get('failed')}" for c, s in scores[o].items())
            raise errors.FitError(model, f"no response surface could be fitted to {o} ({fails})") from None
        ch.scores = scores[o]
        choices.append(ch)

    # Final fits: outputs that chose the same candidate share one part (one
    # knot set, one RBF system, one polynomial term table).
    groups: dict[str, list[int]] = {}
    for j, ch in enumerate(choices):
        groups.setdefault(ch.candidate, []).append(j)
    parts, fitted_values = [], np.empty_like(Y)
    for name in [c.name for c in cands if c.name in groups]:
        cols = groups[name]
        est = fitted(name, cols)
        parts.extend(est.to_parts([outputs[j] for j in cols]))
        fitted_values[:, cols] = est.predict(X)

    doc = {
        "kind": "surface",
        "form_version": surface_reader.FORM_VERSION,
        "name": config.name,
        "source": table.path,
        "inputs": list(inputs),
        "outputs": list(outputs),
        "units": {c: _unit(c) for c in inputs + outputs},
        "validity": validity.to_dict(),
        "moments": moment_record,
        "parts": parts,
        "fit": {"folds": k, "seed": int(seed), "forced_family": config.model,
                "selection": {ch.output: ch.candidate for ch in choices},
                "regression_margin": REGRESSION_MARGIN, "regression_min_gain": REGRESSION_MIN_GAIN,
                "spline_max_degree": SPLINE_MAX_DEGREE,
                "rbf_kernels": list(RBF_KERNELS), "polynomial_degrees": list(POLYNOMIAL_DEGREES)},
    }

    # The reader must give what the fitted SciPy / scikit-learn models give.
    reader = surface_reader.ResponseSurface.from_dict(doc)
    read = reader.evaluate(X)
    scale = np.maximum(np.abs(Y).max(axis=0), 1e-300)
    reader_diff = np.abs(read - fitted_values).max(axis=0)
    if np.any(reader_diff > READER_RTOL * np.maximum(np.abs(fitted_values).max(axis=0), scale)):
        raise RuntimeError(f"{model}: numpy reader disagrees with the fitted model by {reader_diff.max():g}")
    residual = read - Y

    qa = {
        "model": model, "file": table.path, "rows": int(n_rows), "points": int(n),
        "merged_duplicates": merged, "grid": grid.to_dict(), "moments": moment_record,
        "cross_validation": {"folds": k, "seed": int(seed), "metric": "RMSE of held-out predictions",
                             "not_applicable": skipped},
        "outputs": {ch.output: {
            "chosen": ch.candidate, "family": ch.family, "reason": ch.reason,
            "candidates": ch.scores,
            "max_abs_residual": float(np.abs(residual[:, j]).max()),
            "max_rel_residual": float(np.abs(residual[:, j]).max() / scale[j]),
            "reader_max_abs_diff": float(reader_diff[j]),
        } for j, ch in enumerate(choices)},
        "residuals": {"lines": lines.tolist(),
                      **{o: residual[:, j].tolist() for j, o in enumerate(outputs)}},
    }
    notes = [f"{model}: {ch.output} -> {ch.candidate}" for ch in choices]
    if merged:
        notes.append(f"{model}: {len(merged)} identical repeated run(s) merged")
    if moment_record["transferred"]:
        notes.append(f"{model}: moments {moment_record['transferred']} moved from "
                     f"{moment_record['source_point_m']} to {moment_record['about_m']} m")
    return records.StageOutput(models={model: doc}, qa={model: qa}, notes=tuple(notes))
