"""Identifiability, uncertainty and residual diagnostics of the foil regressions.

Used by :mod:`coefpack.pipeline.stages.foils` (seed 000 eq. 17-20); the
statistics are described in that module's docstring: Jacobian covariance with
Student's t intervals, Koenker's studentized Breusch-Pagan test (Koenker 1981,
"A note on studentizing a test for heteroscedasticity", J. Econometrics 17),
external studentized residuals, seeded k-fold cross validation, residual
trends per input level.

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from .. import errors
from ..pack import numerics
from .foil_regression import DRAG_TERMS, INPUTS, QUANTITIES, Fit, Problem, design_matrix

CV_SEED = 20240417     # fixed: the pack must be byte-reproducible
WEIGHT_FLOOR = 0.05    # absolute error floor: this fraction of the relative error of the largest area
TREND_BINS = 8         # inputs with more distinct values are binned by quantiles


def distinct_levels(values: np.ndarray) -> np.ndarray:
    """Distinct values, merged within 1e-9 of the range (CSV rounding)."""
    v = np.sort(np.asarray(values, dtype=float))
    tol = 1e-9 * max(1.0, float(np.ptp(v)) if v.size else 1.0)
    return v[np.concatenate([[True], np.diff(v) > tol])] if v.size else v


def check_identifiable(model: str, frame: pd.DataFrame, n_coef_max: int) -> None:
    n = len(frame)
    if n <= n_coef_max:
        raise errors.FitError(model, f"{n} converged case(s) for the {n_coef_max} coefficients of the "
                              f"drag regression (eq. 20); more cases than coefficients are needed "
                              f"to fit them and estimate their uncertainty")
    u = distinct_levels(frame["u_mps"])
    if u.size < 2:
        raise errors.FitError(model, f"every case is at one speed ({u[0]:g} m/s): the speed exponents "
                              f"l_u, s_u, d_u of eq. 18-20 cannot be determined; run at least two speeds")
    fly = distinct_levels(frame["fly_mm"])
    if fly.size < 2:
        raise errors.FitError(model, f"every case is at one fly height ({fly[0]:g} mm): the fly-height "
                              f"factors l_f, s_f, d_f of eq. 18-20 cannot be determined; run at least "
                              f"two fly heights")
    for col, what in (("leeway_deg", "leeway"), ("pitch_deg", "pitch")):
        lv = distinct_levels(frame[col])
        if lv.size < 2:
            raise errors.FitError(model, f"every case is at one {what} angle ({lv[0]:g} deg): the "
                                  f"{what} derivatives of eq. 18-20 cannot be determined")
        if lv.size < 3:
            raise errors.FitError(model, f"the {what} angle takes only {lv.size} values "
                                  f"({', '.join(f'{v:g}' for v in lv)} deg): the quadratic {what} "
                                  f"term of the drag regression (eq. 20) needs at least three")
    lw, pt = frame["leeway_deg"].to_numpy(float), frame["pitch_deg"].to_numpy(float)
    r = np.corrcoef(lw, pt)[0, 1]
    if abs(r) > 0.999:
        raise errors.FitError(model, f"pitch and leeway were varied together (correlation {r:+.4f}): "
                              f"their effects cannot be separated, so dA_dLW and dA_dpitch of "
                              f"eq. 18-20 are not determined; vary them independently")
    # Full rank of the drag bracket (the linear brackets are sub-designs of it).
    X = design_matrix(lw, pt, DRAG_TERMS)
    Xs = (X - X.mean(axis=0) * np.r_[0, np.ones(5)]) / np.maximum(np.abs(X).max(axis=0), 1e-300)
    sv = np.linalg.svd(Xs, compute_uv=True, full_matrices=False)
    if sv[1][-1] < 1e-8 * sv[1][0]:
        null = sv[2][-1]
        names = [QUANTITIES[2].bracket[i] for i in np.flatnonzero(np.abs(null) > 0.2)]
        raise errors.FitError(model, f"the leeway/pitch design cannot separate the drag terms "
                              f"{', '.join(names)} of eq. 20 (rank-deficient design); add cases "
                              f"that vary leeway and pitch independently")


def data_hull(points: np.ndarray, box: np.ndarray) -> tuple[numerics.Validity, float]:
    """Validity range of a foil fit: the box of the data, cut to their convex hull.

    Parameters
    ----------
    points : ndarray, shape (n, 4)
        ``u_mps, leeway_deg, pitch_deg, fly_mm`` of the fitted cases.
    box : ndarray, shape (4, 2)
        Lower and upper value of each input.

    Returns
    -------
    (numerics.Validity, float)
        The validity range and the fraction of the box's volume inside it
        (1.0 for a full factorial design, whose hull is the box).
    """
    from scipy.spatial import ConvexHull, QhullError

    box_only = numerics.Validity(INPUTS, box[:, 0], box[:, 1])
    levels = [distinct_levels(points[:, j]).size for j in range(points.shape[1])]
    distinct = np.unique(np.round(box_only.scale(points), 9), axis=0).shape[0]
    if distinct == math.prod(levels):
        return box_only, 1.0
    try:
        hull = ConvexHull(box_only.scale(points))
    except QhullError:
        # Flat data are refused before this by the identifiability checks;
        # should Qhull still fail, the box is the safe (wider) range.
        return box_only, 1.0
    # Qhull splits facets into simplices; round before np.unique so the
    # repeated planes merge and the order is stable (byte-reproducible packs).
    eq = np.unique(np.round(hull.equations, 12), axis=0)
    return numerics.Validity(INPUTS, box[:, 0], box[:, 1], eq), float(hull.volume)


# --------------------------------------------------------------------------- #
# Statistics
# --------------------------------------------------------------------------- #
def t975(dof: int) -> float:
    from scipy.stats import t

    return float(t.ppf(0.975, dof))


def finite_or_none(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def uncertainty(model, prob: Problem, fit: Fit, names):
    """Covariance, hat diagonal, residual variance from the full Jacobian."""
    J = prob.sw[:, None] * prob.jacobian(fit.beta, fit.f, fit.e)
    n, p = J.shape
    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    Js = J / scale
    U, sv, Vt = np.linalg.svd(Js, full_matrices=False)
    if sv[-1] < 1e-10 * sv[0]:
        weak = [names[i] for i in np.flatnonzero(np.abs(Vt[-1]) > 0.3)]
        raise errors.FitError(model, f"the data do not determine {', '.join(weak)} of eq. "
                              f"{prob.q.equation} (Jacobian condition {sv[0] / max(sv[-1], 1e-300):.2g}); "
                              f"the cases vary too little in the corresponding inputs")
    wr = prob.sw * fit.residual
    rss = float(wr @ wr)
    dof = n - p
    s2 = rss / dof
    cov = s2 * (Vt.T / sv ** 2) @ Vt / np.outer(scale, scale)
    hat = np.sum(U ** 2, axis=1)
    return cov, hat, s2, dof


def heteroscedasticity_test(residual: np.ndarray, fitted: np.ndarray) -> tuple[float, float]:
    """Koenker's studentized Breusch-Pagan test of variance growing with the fitted area.

    Regresses the squared residuals on ``[1, fitted**2]``; ``LM = n R^2`` is
    chi-squared with one degree of freedom when the variance is constant.

    Parameters
    ----------
    residual, fitted : ndarray, shape (n,)
        Residuals and fitted values of a force area, m^2.

    Returns
    -------
    (float, float)
        The statistic ``LM`` and its p-value.
    """
    from scipy.stats import chi2

    e2, z = residual ** 2, fitted ** 2
    if np.ptp(z) == 0 or np.ptp(e2) == 0:
        return 0.0, 1.0
    r = float(np.corrcoef(e2, z)[0, 1])
    lm = residual.size * r * r
    # Only variance *growing* with the area argues for relative errors.
    return lm, float(chi2.sf(lm, 1)) if r > 0 else 1.0


def variance_weights(residual: np.ndarray, fitted: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Square roots of the weights of the error model ``var = a^2 + (b * fitted)^2``.

    ``a^2`` and ``b^2`` are the non-negative least-squares fit of the squared
    residuals on ``[1, fitted^2]`` (the Breusch-Pagan auxiliary regression):
    ``b`` is the relative (CFD-like) error and ``a`` an absolute part (e.g.
    model-form error that does not scale with the force). ``a`` is floored at
    ``WEIGHT_FLOOR`` of the largest relative error so that cases with an area
    near zero do not take all the weight.

    Returns
    -------
    (ndarray, float, float)
        ``1 / sqrt(var)`` per case (1/m^2), ``a`` (m^2) and ``b`` (1).
    """
    from scipy.optimize import nnls

    z = fitted ** 2
    scale = max(float(np.max(z)), 1e-300)
    (a2, b2), _ = nnls(np.column_stack([np.ones_like(z), z / scale]), residual ** 2)
    b2 /= scale
    a2 = max(a2, b2 * (WEIGHT_FLOOR * float(np.max(np.abs(fitted)))) ** 2, 1e-300)
    return 1.0 / np.sqrt(a2 + b2 * z), math.sqrt(a2), math.sqrt(b2)


def studentized(residual, hat, s2, dof) -> np.ndarray:
    one_h = np.clip(1.0 - hat, 1e-12, None)
    r = residual / np.sqrt(max(s2, 1e-300) * one_h)
    if dof <= 1:
        return r
    # External (deleted-case) studentization: the suspect case does not
    # inflate the variance it is judged against.
    inside = np.clip(dof - r * r, 1e-12, None)
    return r * np.sqrt((dof - 1) / inside)


def cross_validate(prob: Problem, fit: Fit, n: int, folds: int):
    """Seeded k-fold CV (k = min(folds, n)): RMSE of held-out predictions, m^2.

    Every fold is refitted with the same method and bounds as the full fit;
    ``folds = 0`` skips the check (returns ``None``).
    """
    if folds <= 0:
        return None, 0, None
    k = min(folds, n)
    order = np.random.default_rng(CV_SEED).permutation(n)
    fold = np.empty(n, dtype=int)
    fold[order] = np.arange(n) % k
    pred = np.empty(n)
    for j in range(k):
        train, test = np.flatnonzero(fold != j), np.flatnonzero(fold == j)
        try:
            sub = prob.fit(train, theta0=(fit.f, fit.e))
        except (np.linalg.LinAlgError, RuntimeError, ValueError) as exc:
            return None, k, f"fold {j} could not be fitted: {exc}"
        pred[test] = prob.predict(sub.beta, sub.f, sub.e, test)
    err = prob.y - pred
    return float(np.sqrt(np.mean(err ** 2))), k, None


def residual_trends(residual: np.ndarray, frame: pd.DataFrame, sigma: float,
                    sw: np.ndarray | None = None) -> dict:
    """Residuals summarized per input level: what a residual-versus-input plot shows.

    Parameters
    ----------
    residual : ndarray, shape (n,)
        Measured minus fitted force area, m^2.
    frame : DataFrame
        The cases, with the columns of ``INPUTS``.
    sigma : float
        Residual standard deviation of the (weighted) fit.
    sw : ndarray, shape (n,), optional
        Square roots of the case weights (default 1); ``t`` is formed from
        the weighted residuals ``sw * residual``, in which ``sigma`` is given.

    Returns
    -------
    dict
        Per input a list of ``{level, n, mean_residual_m2, rms_residual_m2,
        t}`` over its distinct values (or ``TREND_BINS`` quantile bins, then
        ``level`` is the bin's mean), where ``t`` is the mean weighted
        residual divided by ``sigma / sqrt(n)``. A large ``|t|`` at one level
        is a systematic misfit there (model form), not noise.
    """
    out = {}
    for inp in INPUTS:
        x = frame[inp].to_numpy(float)
        distinct = distinct_levels(x)
        if distinct.size <= TREND_BINS:
            group = np.abs(x[:, None] - distinct[None, :]).argmin(axis=1)
        else:
            edges = np.quantile(x, np.linspace(0, 1, TREND_BINS + 1)[1:-1])
            group = np.searchsorted(edges, x, side="right")
        n = np.bincount(group)
        keep = np.flatnonzero(n)
        mean = np.bincount(group, residual)[keep] / n[keep]
        rms = np.sqrt(np.bincount(group, residual ** 2)[keep] / n[keep])
        level = np.bincount(group, x)[keep] / n[keep]
        wmean = np.bincount(group, residual * (1.0 if sw is None else sw))[keep] / n[keep]
        t = wmean / (max(sigma, 1e-300) / np.sqrt(n[keep]))
        out[inp] = [{"level": float(a), "n": int(b), "mean_residual_m2": float(c), "rms_residual_m2": float(d),
                     "t": float(e)} for a, b, c, d, e in zip(level, n[keep], mean, rms, t)]
    return out
