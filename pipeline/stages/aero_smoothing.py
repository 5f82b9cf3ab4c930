"""Robust cubic smoothing spline of one sail coefficient over AWA (seed 000 sec. 4.2).

Part of the aero stage (:mod:`coefpack.pipeline.stages.aero`); docs/aero.md sec. 2.

Smoothing (sec. 4.2)
    A cubic smoothing spline: cubic B-splines with a knot at every distinct
    measured angle (at their quantiles beyond ``MAX_SEGMENTS`` intervals),
    penalized by the integrated squared curvature ``int f''(AWA)**2 dAWA``
    (exact, :func:`curvature_penalty`), so straight lines cost nothing and
    uneven angle spacing is handled (equally spaced knots with a difference
    penalty let the curve sag between the sparse post-stall angles). The
    penalty weight is chosen by REML (:func:`reml_fit`; GCV undersmoothed now
    and then). Robustness: iteratively reweighted least squares with Huber
    weights (c = 1.345 robust standard deviations, the scale ``1.4826 MAD``),
    then the stated rejection rule: a point whose leverage-standardized
    residual exceeds ``OUTLIER_Z = 4`` robust standard deviations is flagged
    (reported with file and line) and left out; the remaining points get a
    plain least-squares fit. ``cd >= 0``: when the unconstrained curve dips
    below zero on a 0.25 deg grid, the fit is redone by cvxpy with every
    B-spline coefficient ``>= 0``, which keeps the whole curve non-negative
    (B-splines are non-negative and sum to one); otherwise the unconstrained
    fit is the solution.
    No other shape constraint is imposed: lift, moments and their curvature
    change sign over the AWA range of real rigs.

``cs`` (sec. 4.2)
    The measured spanwise force is not trusted; ``cs`` is the mean of the
    reference-trim points with its standard error ``std / sqrt(n)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from coefpack.pipeline import errors
from coefpack.pipeline.pack import numerics
from coefpack.pipeline.stages.covariance import covariance_factor

DEGREE = 3               # cubic B-splines: C2 curves, continuous curvature for the VPP optimizer
NULL_DIM = 2             # the curvature penalty leaves straight lines unpenalized
MAX_SEGMENTS = 30        # knot intervals at most (knots at the distinct angles up to this)
HUBER_C = 1.345          # 95 % efficiency at the normal distribution
OUTLIER_Z = 4.0          # rejection rule; 3.5 flagged 0.37 honest points per curve (trim scatter
                         # is heteroscedastic, one scale for all angles), 4.0 flags 0.1 and still
                         # caught every 8-sigma point in a 150-fit Monte Carlo (docs/aero.md)
MIN_ANGLES = 4           # distinct AWA values needed to smooth a curve
LOG10_LAMBDA = np.arange(-6.0, 8.0001, 0.1)  # REML search grid, relative to tr(B'WB)/tr(P)
GRID_STEP_DEG = 0.25     # QA curves and the cd > 0 constraint grid
SMOOTHED = ("cl", "cd", "ml", "md", "ms")            # smoothed over AWA (cs is a mean, sec. 4.2)
COEFFICIENTS = ("cl", "cd", "cs", "ml", "md", "ms")


def spline_knots(x, degree: int = 3, max_segments: int = 30) -> np.ndarray:
    """Clamped knot vector for smoothing over ``x`` (AWA, deg).

    A knot at every distinct value of ``x`` (a cubic smoothing spline), or at
    ``max_segments + 1`` quantiles of them when there are more; the end knots
    repeated ``degree + 1`` times.
    """
    u = np.unique(np.asarray(x, float))
    if u.size - 1 > max_segments:
        u = np.unique(np.quantile(u, np.linspace(0.0, 1.0, max_segments + 1)))
    return np.concatenate([np.full(degree, u[0]), u, np.full(degree, u[-1])])


def derivative_matrix(knots: np.ndarray, degree: int) -> np.ndarray:
    """Matrix ``D`` with ``D c`` the coefficients of ``f'`` (degree ``degree - 1`` on ``knots[1:-1]``).

    ``f = sum c_i B_i`` on the clamped ``knots``; de Boor's derivative formula
    ``(c_{i+1} - c_i) degree / (t_{i+degree+1} - t_{i+1})``, shape ``(n - 1, n)``.
    """
    n = knots.size - degree - 1
    h = knots[degree + 1:degree + n] - knots[1:n]
    d = np.divide(degree, h, out=np.zeros_like(h), where=h > 0)
    m = np.zeros((n - 1, n))
    i = np.arange(n - 1)
    m[i, i], m[i, i + 1] = -d, d
    return m


def curvature_penalty(knots: np.ndarray, degree: int) -> np.ndarray:
    """Exact ``P`` with ``c' P c = integral of f''(x)**2 dx`` for a cubic spline on ``knots``.

    ``f''`` is piecewise linear: its coefficients are ``D2 c`` (two
    :func:`derivative_matrix` steps) in the hat-function basis on
    ``knots[2:-2]``, whose Gram matrix is tridiagonal (``h/3`` and ``h/6``
    per interval of length ``h``), so ``P = D2' G D2``. Units: 1/deg**3 for
    ``x`` in degrees (absorbed by the penalty weight).
    """
    d2 = derivative_matrix(knots[1:-1], degree - 1) @ derivative_matrix(knots, degree)
    t = knots[2:-2]          # knots of the piecewise-linear second derivative
    k = degree - 2
    if k != 1:
        raise ValueError("curvature_penalty is written for cubic splines")
    n = t.size - 2
    g = np.zeros((n, n))
    j = np.arange(n)
    g[j, j] = (t[j + 2] - t[j]) / 3.0
    j = np.arange(n - 1)
    g[j, j + 1] = g[j + 1, j] = (t[j + 2] - t[j + 1]) / 6.0
    return d2.T @ g @ d2


def design_matrix(x: np.ndarray, knots: np.ndarray, degree: int) -> np.ndarray:
    """Dense B-spline basis matrix, shape ``(len(x), n_basis)``.

    Built with :mod:`numerics` (the reader's own basis), so the pack evaluates
    exactly the curve that was fitted.
    """
    x = np.asarray(x, float)
    n_basis = knots.size - degree - 1
    span = numerics.find_span(x, knots, degree)
    local = numerics.local_basis(x, knots, degree, span)
    b = np.zeros((x.size, n_basis))
    cols = span[:, None] - degree + np.arange(degree + 1)[None, :]
    np.put_along_axis(b, cols, local, axis=1)
    return b


def leverages(b: np.ndarray, inverse: np.ndarray):
    """``(B M^-1, diag(B M^-1 B'))`` for basis rows ``b`` (n, p) and ``inverse`` = ``M^-1`` (p, p), symmetric.

    The diagonal of the hat matrix ``B (B'WB + lam P)^-1 B'`` row by row: O(n p**2)
    time and O(n p) memory, never the (n, n) matrix itself.
    """
    u = b @ inverse
    return u, np.einsum("ij,ij->i", u, b)


@dataclass(frozen=True)
class Downdate:
    """Leave-one-out downdates of a linear smoother at ``m`` points, in O(m p) memory.

    With point ``i`` left out, the fit at point ``j`` becomes
    ``fitted[j] - step[i] * g[j, i]``, ``g[j, i] = b_j' u_i``, where ``u_i`` (row
    ``i`` of ``inverse_times_basis``) is ``(B'WB + lam P)^-1 b_i`` and ``b_j`` is
    nonzero only in the ``DEGREE + 1`` columns from ``first[j]`` on, with values
    ``local[j]`` (the B-spline basis is banded). ``leverage[i] = g[i, i]``.
    Only these are stored; :func:`coefpack.pipeline.stages.aero_span` sums over
    ``j`` per knot interval, so no (m, m) array is ever formed.
    """

    fitted: np.ndarray
    step: np.ndarray
    leverage: np.ndarray
    first: np.ndarray
    local: np.ndarray
    inverse_times_basis: np.ndarray


@dataclass(frozen=True)
class SmoothFit:
    """A smoothed coefficient curve and its diagnostics.

    Attributes
    ----------
    spline : numerics.TensorBSpline
        1-D spline over ``awa_deg`` with one output.
    fitted : ndarray
        Smoothed value at each input point.
    residuals : ndarray
        ``value - fitted`` at each input point.
    z : ndarray
        Leverage-corrected residual over its robust standard deviation.
    outlier : ndarray of bool
        Points beyond ``OUTLIER_Z``, left out of the final fit.
    residual_std : float
        Standard deviation of the residuals of the points kept,
        ``sqrt(RSS / (n_kept - edf))``.
    robust_std : float
        ``1.4826 MAD`` of the leverage-corrected residuals (all angles).
    lam : float
        Penalty weight chosen by REML (in the units of ``B'WB``).
    edf : float
        Effective degrees of freedom (trace of the hat matrix).
    reml : float
        The restricted-likelihood criterion at ``lam`` (lower is better).
    constrained : bool
        Whether the lower bound was active (solved with cvxpy).
    """

    spline: numerics.TensorBSpline
    fitted: np.ndarray
    residuals: np.ndarray
    z: np.ndarray
    outlier: np.ndarray
    residual_std: float
    robust_std: float
    lam: float
    edf: float
    reml: float
    iterations: int
    constrained: bool = False
    lower_bound: float | None = None
    #: Bayesian posterior covariance of the spline coefficients, ``sigma^2 (B'WB + lam P)^-1``
    #: (Wahba 1983, JRSS B 45 "Bayesian confidence intervals for the cross-validated smoothing
    #: spline"; Wood 2006, *Generalized Additive Models*, sec. 4.8), sigma = residual_std.
    posterior_covariance: np.ndarray | None = field(default=None, repr=False)
    #: ``(B'WB + lam P)^-1`` at the final fit, (p, p): with the banded basis rows it gives every
    #: leverage and leave-one-out quantity without the (n, n) hat matrix (:meth:`downdate`).
    penalized_inverse: np.ndarray | None = field(default=None, repr=False)
    awa_deg: np.ndarray | None = field(default=None, repr=False)  # the points' angles, deg

    def __call__(self, awa_deg) -> np.ndarray:
        a = np.asarray(awa_deg, float)
        return self.spline.evaluate(a.reshape(-1, 1))[:, 0].reshape(a.shape)

    def downdate(self, rows) -> "Downdate":
        """The leave-one-out downdate of each of ``rows``, in O(len(rows) p) memory.

        At the chosen penalty weight and outlier set, leaving point ``i`` out of
        the linear smoother moves the fit at point ``j`` by ``g_ji s_i`` with
        ``g_ji = b_j' (B'WB + lam P)^-1 b_i`` and ``s_i = r_i / (1 - h_ii)``, the
        leverage ``h_ii = g_ii`` (the standard rank-one downdate; Hastie &
        Tibshirani 1990, *Generalized Additive Models*, sec. 3.8). Rows already
        rejected (weight 0) have ``s_i = 0``. See :class:`Downdate`.
        """
        rows = np.asarray(rows, dtype=np.int64)
        knots = self.spline.knots[0]
        x = self.awa_deg[rows]
        first = numerics.find_span(x, knots, DEGREE) - DEGREE
        local = numerics.local_basis(x, knots, DEGREE, first + DEGREE)
        u, h = leverages(design_matrix(x, knots, DEGREE), self.penalized_inverse)
        step = np.where(~self.outlier[rows], self.residuals[rows] / np.clip(1.0 - h, 1e-9, None), 0.0)
        return Downdate(self.fitted[rows], step, h, first, local, u)

    def leave_one_out(self, rows) -> np.ndarray:
        """Fitted values at every point with each of ``rows`` left out, shape ``(len(rows), n)``.

        ``f_-i = f - g[:, i] s_i`` (:meth:`downdate`), formed for the rows asked
        for only: O(len(rows) n) memory, for checks on a few points.
        """
        rows = np.asarray(rows, dtype=np.int64)
        d = self.downdate(rows)
        b = design_matrix(self.awa_deg, self.spline.knots[0], DEGREE)
        return self.fitted[None, :] - (b @ d.inverse_times_basis.T * d.step[None, :]).T

    def posterior_factor(self) -> np.ndarray:
        """Factor ``F`` with ``F F^T`` = :attr:`posterior_covariance`: its symmetric square root.

        The one factor that is unique, so the stored numbers do not depend on
        the eigensolver's choices of sign or basis (``stages/covariance.py``).
        """
        return covariance_factor(self.posterior_covariance)

    def summary(self) -> dict:
        kept = ~self.outlier
        n = float(kept.sum())
        # GCV score at the REML choice, n RSS / (n - edf)**2: a leave-one-out estimate of the
        # squared prediction error (the report shows its root as the curve's CV error).
        gcv = n * float(np.sum(self.residuals[kept] ** 2)) / max(n - self.edf, 1.0) ** 2
        return {"lambda": float(self.lam), "edf": float(self.edf), "reml": float(self.reml), "gcv": gcv,
                "residual_std": float(self.residual_std), "robust_std": float(self.robust_std),
                "n_outliers": int(self.outlier.sum()), "irls_iterations": int(self.iterations),
                "constraint_active": bool(self.constrained),
                "lower_bound": None if self.lower_bound is None else float(self.lower_bound)}


def reml_fit(b: np.ndarray, y: np.ndarray, w: np.ndarray, pen: np.ndarray):
    """Weighted penalized least squares with the penalty weight chosen by REML.

    Minimizes over ``LOG10_LAMBDA`` the restricted (marginal) likelihood
    criterion of the spline seen as a mixed model (Wood 2011, JRSS B 73,
    profiled over the noise variance)::

        (n - m0) log(RSS_w + lam c'Pc) + log|B'WB + lam P| - (p - m0) log(lam)

    with ``m0 = NULL_DIM = 2`` (straight lines are not penalized). REML is
    preferred to GCV because the GCV criterion is flat near interpolation and
    now and then undersmooths (Reiss & Ogden 2009): on generated campaigns
    with repeated trims at few angles it chose interpolating curves that
    wiggled between the angles. All penalty weights of the grid are solved in
    one batched call.

    Returns
    -------
    tuple
        ``(criterion, lam, coefficients, inverse of B'WB + lam P, edf)``.
    """
    bw = b * w[:, None]
    bwb = b.T @ bw
    bwy = bw.T @ y
    p = bwb.shape[0]
    n = float(np.count_nonzero(w > 0))
    lam = np.trace(bwb) / max(np.trace(pen), 1e-300) * 10.0 ** LOG10_LAMBDA
    # All grid values at once. B'WB alone is singular (two more basis functions than
    # distinct angles), B'WB + lam P is not for lam > 0; the ridge only guards round-off.
    ridge = 1e-12 * np.trace(bwb) / p * np.eye(p)
    m = bwb[None] + lam[:, None, None] * pen[None] + ridge[None]
    inv = np.linalg.inv(m)
    c = inv @ bwy
    edf = np.einsum("kij,ji->k", inv, bwb)
    dev = float(np.sum(w * y * y)) - c @ bwy             # RSS_w + lam c'Pc at the optimum c
    logdet = np.linalg.slogdet(m)[1]
    crit = (n - NULL_DIM) * np.log(np.maximum(dev, 1e-300)) + logdet - (p - NULL_DIM) * np.log(lam)
    crit = np.where(n - edf > 1.0, crit, np.inf)       # interpolating fits leave no residual dof
    if not np.isfinite(crit).any():
        raise ValueError("no penalty weight leaves degrees of freedom for the residuals")
    i = int(np.argmin(crit))
    return float(crit[i]), float(lam[i]), c[i], inv[i], float(edf[i])


def smooth_coefficient(awa_deg, values, *, lower_bound: float | None = None,
                       n_segments: int | None = None, name: str = "coefficient",
                       model: str = "aero") -> SmoothFit:
    """Robust penalized cubic-spline smoothing of one coefficient over AWA.

    A cubic B-spline with a knot at every distinct measured angle, penalized
    by its integrated squared curvature (a cubic smoothing spline), the
    penalty weight chosen by REML (:func:`reml_fit`). Robustness: Huber IRLS
    on residuals standardized by their leverage and their robust scale
    (``1.4826 MAD``), then points beyond ``OUTLIER_Z`` are rejected and
    the rest get a plain least-squares fit (re-checked until stable).

    Parameters
    ----------
    awa_deg : array_like
        Apparent wind angle of each point, deg. Repeated angles are repeated trims.
    values : array_like
        The coefficient at each point (dimensionless).
    lower_bound : float, optional
        Shape constraint ``curve >= lower_bound`` (``0`` for ``cd``): when the
        unconstrained curve breaks it on a ``GRID_STEP_DEG`` grid, refitted by
        cvxpy with every spline coefficient ``>= lower_bound``.
    n_segments : int, optional
        At most this many knot intervals (default ``MAX_SEGMENTS``); with more
        distinct angles the knots go to their quantiles.
    name, model : str
        For error messages.

    Returns
    -------
    SmoothFit

    Raises
    ------
    errors.FitError
        Fewer than ``MIN_ANGLES`` distinct angles, non-finite values, or too
        few points left after outlier rejection.
    """
    x = np.asarray(awa_deg, float)
    y = np.asarray(values, float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError("awa_deg and values must be 1-D arrays of one length")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise errors.FitError(model, f"{name}: non-finite values")
    n_angles = np.unique(x).size
    if n_angles < MIN_ANGLES:
        raise errors.FitError(model, f"{name}: {n_angles} distinct apparent wind angle(s); "
                                     f"a curve needs at least {MIN_ANGLES}")
    lo, hi = float(x.min()), float(x.max())
    knots = spline_knots(x, DEGREE, n_segments or MAX_SEGMENTS)
    b = design_matrix(x, knots, DEGREE)
    pen = curvature_penalty(knots, DEGREE)
    diagnostics = _Diagnostics(b, y, max(float(np.max(np.abs(y))), 1e-12))
    z, it = _huber_irls(b, y, pen, diagnostics)
    w, outlier, (crit, lam, c, inv, edf), (fitted, r, z, sigma) = _reject_outliers(
        b, y, pen, diagnostics, z, name=name, model=model)
    constrained = False
    if lower_bound is not None:
        grid = np.arange(lo, hi + 0.5 * GRID_STEP_DEG, GRID_STEP_DEG)
        grid[-1] = min(grid[-1], hi)
        bg = design_matrix(grid, knots, DEGREE)
        if np.min(bg @ c) < lower_bound:
            c = _constrained_solve(b, y, w, pen, lam, lower_bound, c)
            constrained = True
            fitted, r, z, sigma = diagnostics(w, c, inv)
    kept = ~outlier
    dof = max(float(kept.sum()) - edf, 1.0)
    residual_std = math.sqrt(float(np.sum(r[kept] ** 2)) / dof)
    spline = numerics.TensorBSpline((knots,), (DEGREE,), c.reshape(-1, 1))
    return SmoothFit(spline, fitted, r, z, outlier, residual_std, sigma, float(lam), float(edf),
                     float(crit), it, constrained, lower_bound, residual_std ** 2 * inv, inv, x)


class _Diagnostics:
    """Fitted values, residuals, standardized residuals and robust scale of a weighted fit."""

    def __init__(self, b, y, y_scale: float):
        self.b, self.y, self.y_scale = b, y, y_scale

    def __call__(self, w, c, inv):
        fitted = self.b @ c
        r = self.y - fitted
        # Leverage: of the point's own weight when kept, of a new point when rejected.
        h0 = leverages(self.b, inv)[1]
        denom = np.where(w > 0, np.sqrt(np.clip(1.0 - w * h0, 0.05, None)), np.sqrt(1.0 + h0))
        rs = r / denom
        kept = w > 0
        mad = float(np.median(np.abs(rs[kept] - np.median(rs[kept]))))
        sigma = max(1.4826 * mad, 1e-9 * self.y_scale)
        return fitted, r, rs / sigma, sigma


def _huber_irls(b, y, pen, diagnostics):
    """Huber IRLS to a robust fit: ``(standardized residuals, iterations)``."""
    w = np.ones_like(y)
    it = 0
    for it in range(1, 51):
        _, _, c, inv, _ = reml_fit(b, y, w, pen)
        _, _, z, _ = diagnostics(w, c, inv)
        w_new = np.minimum(1.0, HUBER_C / np.maximum(np.abs(z), 1e-300))
        if np.max(np.abs(w_new - w)) < 1e-4:
            break
        w = w_new
    return z, it


def _reject_outliers(b, y, pen, diagnostics, z, *, name: str, model: str):
    """The rejection rule, then least squares on the points kept, re-checked until stable:
    ``(weights, outlier mask, reml_fit's result, diagnostics' result)``."""
    outlier = np.abs(z) > OUTLIER_Z
    for _ in range(10):
        w = np.where(outlier, 0.0, 1.0)
        if np.count_nonzero(w) < MIN_ANGLES + 2:
            raise errors.FitError(model, f"{name}: too few points left after outlier rejection")
        fit = reml_fit(b, y, w, pen)
        diag = diagnostics(w, fit[2], fit[3])
        new = np.abs(diag[2]) > OUTLIER_Z
        if np.array_equal(new, outlier):
            break
        outlier = new | outlier  # monotone: a rejected point is not re-admitted, so this ends
    return w, outlier, fit, diag


def _constrained_solve(b, y, w, pen, lam, lower_bound, c0):
    """The penalized least squares with every B-spline coefficient ``>= lower_bound``, by cvxpy (a QP).

    B-splines are non-negative and sum to one, so coefficients above the bound
    keep the whole curve above it, between grid points too (a bound on grid
    values alone left dips of 1e-6 between them).
    """
    import cvxpy as cp  # fitting side only; the reader never imports this module

    sw = np.sqrt(w)
    # Penalty as a square root so the objective is a sum of squares (well scaled for the solver).
    ev, vec = np.linalg.eigh(pen)
    r_pen = np.sqrt(np.clip(ev, 0.0, None))[:, None] * vec.T   # r_pen' r_pen = pen
    coef = cp.Variable(b.shape[1])
    objective = cp.sum_squares(cp.multiply(sw, y - b @ coef)) + lam * cp.sum_squares(r_pen @ coef)
    problem = cp.Problem(cp.Minimize(objective), [coef >= lower_bound])
    coef.value = c0
    problem.solve(solver=cp.CLARABEL)
    if coef.value is None or problem.status not in ("optimal", "optimal_inaccurate"):
        raise errors.FitError("aero", f"constrained smoothing failed ({problem.status})")
    c = np.asarray(coef.value, float)
    # Interior-point solutions sit a hair inside or outside the bound; clamp to it.
    return np.maximum(c, lower_bound)
