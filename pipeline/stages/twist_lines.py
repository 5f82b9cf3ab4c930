"""Least-squares lines of the twist stage: the rates are slopes, with standard errors and outliers.

Seed 000 (University of Applied Sciences Kiel, "VPP-Driven Sail and Foil Trim
Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024, eq. 9-10)
models the twist corrections as lines in twist; this module fits them (``numpy.linalg.lstsq``) and says
how far the relation is from a line (quadratic fit, leave-one-out outliers).
"""

from __future__ import annotations

import numpy as np

from coefpack.pipeline.errors import FitError

MODEL = "twist"


# --------------------------------------------------------------------------- #
# Least squares
# --------------------------------------------------------------------------- #
def polynomial_fit(x, y, degree: int) -> dict:
    """Least-squares polynomial ``y = sum_k c_k x**k`` with standard errors.

    Parameters
    ----------
    x, y : array_like
        Abscissae (here twist, deg) and values.
    degree : int
        1 for the rate (a line), 2 for the curvature check.

    Returns
    -------
    dict
        ``coef`` and ``stderr`` (ascending powers; units of ``y`` per unit of
        ``x**k``; ``cov = s^2 (X^T X)^-1`` with ``s^2 = RSS / (n - degree - 1)``),
        ``residuals`` (``y - fit``), ``r2`` and ``rms``. For a deterministic
        computation the residuals are lack of fit, not noise, and the standard
        errors say how well a polynomial of this degree describes the points.

    Raises
    ------
    FitError
        Fewer than ``degree + 2`` points.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    dof = len(x) - degree - 1
    if dof < 1:
        raise FitError(MODEL, f"a degree-{degree} fit needs at least {degree + 2} points, got {len(x)}")
    X = np.vander(x, degree + 1, increasing=True)
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    residuals = y - X @ coef
    rss = float(residuals @ residuals)
    cov = rss / dof * np.linalg.inv(X.T @ X)
    tss = float(np.sum((y - y.mean()) ** 2))
    return {"coef": coef, "stderr": np.sqrt(np.diag(cov)), "residuals": residuals,
            "r2": 1.0 - rss / tss if tss > 0.0 else 1.0, "rms": float(np.sqrt(rss / len(x)))}


def joint_slope_covariance(x, ys) -> np.ndarray:
    """Joint covariance of the slopes of several least-squares lines fitted over the same abscissae.

    The lines ``y_k = a_k + b_k x`` share the design ``X = [1, x]``, so the
    coefficient vectors are those of one multivariate regression, whose
    covariance is ``Sigma (x) (X^T X)^-1`` with ``Sigma`` the covariance of the
    residuals of the ``k`` quantities at one point, estimated without bias by
    ``R^T R / (n - 2)`` (``R`` the residuals, one column per line; e.g.
    K. V. Mardia, J. T. Kent and J. M. Bibby, "Multivariate Analysis", 1979, ch. 6). For the
    slopes::

        cov(b_i, b_j) = (r_i . r_j) / (n - 2) / sum (x - mean x)^2

    Its diagonal is :func:`polynomial_fit`'s ``stderr[1]**2``. The twist
    stage's two rates come from the same lattice runs, so their misfits at
    each twist are correlated, and this is their joint covariance.

    Parameters
    ----------
    x : array_like
        Abscissae (n,), here twist (deg).
    ys : sequence of array_like
        The ``k`` quantities (each (n,)) the lines are fitted to.

    Returns
    -------
    numpy.ndarray
        ``(k, k)`` covariance of the slopes (units of ``y_i y_j`` per unit of ``x**2``).
    """
    x = np.asarray(x, dtype=float)
    y = np.column_stack([np.asarray(v, dtype=float) for v in ys])
    if len(x) < 3:
        raise FitError(MODEL, f"a joint line fit needs at least 3 points, got {len(x)}")
    X = np.vander(x, 2, increasing=True)
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ coef
    return (r.T @ r) / (len(x) - 2) / float(np.sum((x - x.mean()) ** 2))


def loo_outliers(x, y, degree: int = 2, threshold: float = 5.0) -> list[int]:
    """Points that a degree-``degree`` fit to all the *other* points does not predict.

    A sweep of a smooth computation lies on a smooth curve; a point off it
    flags a solver hiccup (a trim on the wrong branch, a wake grazing another
    sail). Point ``i`` is an outlier when its leave-one-out prediction error
    exceeds ``threshold`` times the RMS residual of that same fit without it
    (a deleted residual: an outlier cannot mask itself), floored at 1e-3 of
    the spread of ``y`` so that round-off on an almost exact curve is not flagged.

    Returns
    -------
    list of int
        Indices of the outlying points.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = len(x)
    if n < degree + 3:
        return []
    floor = max(1e-3 * float(np.ptp(y)), 1e-300)
    out = []
    for i in range(n):
        keep = np.arange(n) != i
        c = np.polyfit(x[keep], y[keep], degree)
        rms = float(np.sqrt(np.mean((y[keep] - np.polyval(c, x[keep])) ** 2)))
        if abs(y[i] - np.polyval(c, x[i])) > threshold * max(rms, floor):
            out.append(i)
    return out


def line_summary(twist_deg, values, name: str) -> dict:
    """Linear rate, its standard error, R², residuals, curvature and outliers of one quantity.

    Parameters
    ----------
    twist_deg : array_like
        Twist values (deg).
    values : array_like
        ``cdi`` or ``vce`` at each twist.
    name : str
        Quantity name, for the keys (``"cd"``, ``"vce"``).
    """
    t = np.asarray(twist_deg, dtype=float)
    y = np.asarray(values, dtype=float)
    line = polynomial_fit(t, y, 1)
    quad = polynomial_fit(t, y, 2)
    rate = float(line["coef"][1])
    change = abs(rate) * float(t[-1] - t[0])
    ends = quad["coef"][1] + 2.0 * quad["coef"][2] * t[[0, -1]]
    max_dev = float(np.max(np.abs(line["residuals"])))
    return {
        f"d{name}_dtwist_per_deg": rate,
        "stderr_per_deg": float(line["stderr"][1]),
        "intercept": float(line["coef"][0]),
        "r2": float(line["r2"]),
        "residuals": [float(v) for v in line["residuals"]],
        "rms_residual": line["rms"],
        "quadratic": {
            "coef": [float(v) for v in quad["coef"]],
            "stderr": [float(v) for v in quad["stderr"]],
            "curvature_per_deg2": float(quad["coef"][2]),
            "r2": float(quad["r2"]),
            "rate_at_range_start_per_deg": float(ends[0]),
            "rate_at_range_end_per_deg": float(ends[1]),
        },
        # How far the line misses the points, as a fraction of the change it predicts over the range.
        "max_deviation_from_line": max_dev,
        "nonlinearity": max_dev / change if change > 0.0 else float(max_dev > 0.0),
        "outliers": [{"twist_deg": float(t[i]), "value": float(y[i])} for i in loo_outliers(t, y)],
    }
