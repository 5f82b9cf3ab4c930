"""Effective span and induced-drag factor from the drag polar (seed 000 sec. 4.3, eq. 6-8).

Part of the aero stage (:mod:`coefpack.pipeline.stages.aero`); docs/aero.md sec. 3.

Effective span (sec. 4.3, eq. 6-8)
    A straight line ``cd = cd0 + k cl**2`` over the points inside
    ``linear_awa_deg``. Scatter in the measured ``cl`` is of two kinds. Balance
    noise in ``cl`` alone is an error in the regressor: it attenuates the
    ordinary least-squares slope by ``var(x) / (var(x) + var(noise))``
    (1.5 % on the demo's noise level, overstating ``S_E`` by 0.8 %). Trim
    variation moves the point along its polar, the drag follows, and OLS on
    the measured ``cl**2`` is then right. The estimator used holds in both
    cases (a control function, the regression form of two-stage least
    squares with AWA as the instrument)::

        cd = cd0 + k cl_s**2 + k_t (cl**2 - cl_s**2)

    with ``cl_s`` the smoothed lift at the measured angle (AWA is set by the
    tunnel, not by the trimmer). ``k`` comes from the AWA-driven variation of
    the lift only; ``k_t`` absorbs the drag's response to the trim scatter,
    and ``trim_share = k_t / k`` says which kind of scatter the data hold
    (1: trim, 0: balance noise). Deming regression would need the ratio of
    the noise variances, which is not known and differs between the cases.
    The standard error of ``k`` is the delete-one jackknife of the whole
    estimator (smoother and line). Then ``S_E = sqrt(A_ref / (pi k))``
    (eq. 6), ``CE = A_ref / (pi S_E**2) = k`` (eq. 7), ``S_E / S_G`` (eq. 8);
    their errors by first-order propagation, ``se(S_E) = S_E se(k) / (2 k)``.
    Linearity is reported as the slope of ``cl`` over AWA in the range and
    its R**2, next to the R**2 of the drag line. A set with fewer than
    ``MIN_SPAN_POINTS`` points (or fewer than three distinct angles) in the
    range uses the span of the set with the most points there (seed 000
    applies one ``S_E`` to all angles), and the model document names it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from coefpack.pipeline import errors
from coefpack.pipeline.pack.sample import block_diagonal

MIN_SPAN_POINTS = 5      # points in linear_awa_deg needed for an own effective-span fit
MAX_SPAN_REL_STDERR = 0.5  # slope of cd over cl**2 with a larger relative error is not a measurement


@dataclass(frozen=True)
class SpanFit:
    """Straight line ``cd = intercept + slope cl**2`` in the linear range, and eq. 6-8.

    ``trim_share`` is the coefficient of the control term (see
    :func:`fit_effective_span`) over the slope: near 1 when the scatter in
    ``cl`` is trim variation that the drag follows along its polar, near 0
    when it is balance noise in ``cl`` alone. ``ols_measured_slope`` is the
    naive slope of ``cd`` on the measured ``cl**2``, kept for comparison.
    """

    slope: float
    slope_stderr: float
    intercept: float
    intercept_stderr: float
    r2: float
    n_points: int
    cl2_range: tuple
    effective_span_m: float
    effective_span_stderr_m: float
    ce: float
    ce_stderr: float
    span_ratio: float
    span_ratio_stderr: float
    cl_slope_per_deg: float
    cl_slope_stderr_per_deg: float
    cl_r2: float
    trim_share: float
    trim_share_stderr: float
    ols_measured_slope: float
    residual_std: float
    slope_stderr_ols: float
    used: np.ndarray = field(repr=False, default=None)  # mask over the points given

    def to_dict(self) -> dict:
        return {k: (list(map(float, v)) if isinstance(v, tuple) else
                    int(v) if k == "n_points" else float(v))
                for k, v in self.__dict__.items() if k != "used"}


def _ols(x: np.ndarray, y: np.ndarray):
    """OLS ``y = x @ beta``: ``(beta, covariance, r2, residual std)``; ``x`` holds a constant column."""
    n, p = x.shape
    beta, *_ = np.linalg.lstsq(x, y, rcond=None)
    res = y - x @ beta
    s2 = float(res @ res) / max(n - p, 1)
    cov = s2 * np.linalg.pinv(x.T @ x)
    syy = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(res @ res) / syy if syy > 0 else 0.0
    return beta, cov, r2, math.sqrt(s2)


def _line(x: np.ndarray, y: np.ndarray):
    """OLS ``y = a + b x``: ``(b, se_b, a, se_a, r2)``."""
    beta, cov, r2, _ = _ols(np.column_stack([np.ones_like(x), x]), y)
    return float(beta[1]), math.sqrt(cov[1, 1]), float(beta[0]), math.sqrt(cov[0, 0]), r2


def span_points(awa_deg, linear_awa_deg) -> np.ndarray:
    """Mask of the points inside ``linear_awa_deg`` (bounds included)."""
    a = np.asarray(awa_deg, float)
    lo, hi = sorted(map(float, linear_awa_deg))
    return (a >= lo) & (a <= hi)


def has_span_points(awa_deg, linear_awa_deg) -> bool:
    """Whether a set has enough points in the linear range for its own span fit."""
    a = np.asarray(awa_deg, float)[span_points(awa_deg, linear_awa_deg)]
    return a.size >= MIN_SPAN_POINTS and np.unique(a).size >= 3


CHUNK_ROWS = 4096          # deleted points per block of the jackknife sums (bounds its memory)


def _times(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise product of polynomials in ``t`` given by coefficient rows ``(m, k)`` and ``(m, l)``."""
    out = np.zeros((a.shape[0], a.shape[1] + b.shape[1] - 1))
    for i in range(a.shape[1]):
        out[:, i:i + b.shape[1]] += a[:, i:i + 1] * b
    return out


def _outer_rows(p: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise outer product of ``p`` (m, r) and ``v`` (m, q), flattened to (m, r q): one more power."""
    return (p[:, :, None] * v[:, None, :]).reshape(v.shape[0], -1)


def _moment_sums(loo, coef: np.ndarray) -> np.ndarray:
    """``M[i, c, k] = sum_j coef[j, c, k] g_ji**k`` for every deleted point ``i``, shape ``(m, C, K)``.

    ``g_ji = b_j' u_i`` (:class:`~coefpack.pipeline.stages.aero_smoothing.Downdate`).
    ``b_j`` lives on the ``q = DEGREE + 1`` basis functions of ``j``'s knot interval,
    so over the points ``j`` of one interval ``sum_j a_j (b_j' u)**k`` is the
    ``k``-fold outer power of ``u``'s ``q`` entries there against
    ``sum_j a_j b_j^(x k)``: per deleted point, q**k terms per interval instead
    of one per point. Intervals with fewer points than that are summed directly.
    """
    m, n_col, n_pow = loo.inverse_times_basis.shape[0], coef.shape[1], coef.shape[2]
    q = loo.local.shape[1]
    out = np.zeros((m, n_col, n_pow))
    out[:, :, 0] = coef[:, :, 0].sum(axis=0)
    for start in np.unique(loo.first):
        j = np.flatnonzero(loo.first == start)
        local = loo.local[j]
        # powers summed per interval where it holds more points than q**k terms (small k)
        tensor_k = [k for k in range(1, n_pow) if j.size > q ** k]
        tensors, power = {}, np.ones((j.size, 1))
        for k in tensor_k:
            power = _outer_rows(power, local)
            tensors[k] = power.T @ coef[j, :, k]                              # (q**k, C)
        u = loo.inverse_times_basis[:, start:start + q]
        for lo in range(0, m, CHUNK_ROWS):
            w = u[lo:lo + CHUNK_ROWS]
            w_power, g, g_power = np.ones((w.shape[0], 1)), None, None
            for k in range(1, n_pow):
                if k in tensors:
                    w_power = _outer_rows(w_power, w)
                    out[lo:lo + CHUNK_ROWS, :, k] += w_power @ tensors[k]
                else:
                    g = w @ local.T if g is None else g
                    g_power = g ** k if g_power is None else g_power * g   # direct from this k on
                    out[lo:lo + CHUNK_ROWS, :, k] += g_power @ coef[j, :, k]
    return out


def _jackknife_slopes(loo, cl2_measured: np.ndarray, y: np.ndarray, control: bool) -> np.ndarray:
    """Slope of each delete-one fit of the line, the smoother downdated too, in O(m p) memory.

    With point ``i`` out, the regressor at ``j`` is ``x_ij = (f_j - t_ij)**2`` and the
    control term ``v_ij = cl2_j - x_ij = d_j + 2 f_j t_ij - t_ij**2`` (``d_j = cl2_j - f_j**2``),
    with ``t_ij = s_i g_ji`` (:class:`~coefpack.pipeline.stages.aero_smoothing.Downdate`).
    Every entry of the normal equations over ``j != i`` is a polynomial of degree <= 4 in
    ``t_ij`` with coefficients depending on ``j`` only: summed by :func:`_moment_sums`,
    weighted by ``s_i**k``, less the term of ``j = i`` itself. Equal to solving each
    delete-one least-squares problem on the explicit (m, m) arrays (a test checks it).
    """
    f, s = loo.fitted, loo.step
    one = np.ones_like(f)
    cols = [np.column_stack([one]), np.column_stack([f * f, -2.0 * f, one])]
    if control:
        cols.append(np.column_stack([cl2_measured - f * f, 2.0 * f, -one]))
    resp = np.column_stack([y])
    pairs = [(a, b) for a in range(len(cols)) for b in range(a, len(cols))]
    polys = [_times(cols[a], cols[b]) for a, b in pairs] + [_times(c, resp) for c in cols]
    coef = np.stack([np.column_stack([p, np.zeros((p.shape[0], 5 - p.shape[1]))]) for p in polys], axis=1)
    powers = s[:, None] ** np.arange(5)[None, :]                         # s_i**k
    own = powers * loo.leverage[:, None] ** np.arange(5)[None, :]        # t_ii**k
    sums = np.einsum("ick,ik->ic", _moment_sums(loo, coef), powers) - np.einsum("ick,ik->ic", coef, own)
    n = len(cols)
    xtx = np.zeros((f.size, n, n))
    for c, (a, b) in enumerate(pairs):
        xtx[:, a, b] = xtx[:, b, a] = sums[:, c]
    xty = sums[:, len(pairs):]
    return np.linalg.solve(xtx, xty[..., None])[:, 1, 0]


def fit_effective_span(awa_deg, cl, cl_smoothed, cd, *, linear_awa_deg, reference_area_m2: float,
                       geometric_span_m: float, model: str = "aero", cl_downdate=None) -> SpanFit:
    """Effective span from the drag over lift-squared line (seed 000 eq. 6-8).

    Parameters
    ----------
    awa_deg : array_like
        Angles of the (outlier-free, reference-trim) points, deg.
    cl : array_like
        Measured lift coefficients: the control term ``cl**2 - cl_s**2`` and
        the linearity check ``dcl/dAWA``.
    cl_smoothed : array_like
        Smoothed lift ``cl_s`` at the same angles: the regressor of the slope
        (see the module docstring: balance noise in the measured ``cl`` would
        attenuate it).
    cd : array_like
        Measured drag coefficients: the response.
    linear_awa_deg : (float, float)
        AWA range of linear lift, deg.
    reference_area_m2, geometric_span_m : float
        ``A_ref`` (m^2) and ``S_G`` (m), full scale.
    cl_downdate : aero_smoothing.Downdate, optional
        The smoother's leave-one-out downdate at the points inside the range, in
        their order (:meth:`SmoothFit.downdate`). With it the slope's standard
        error is the delete-one jackknife of the whole estimator (smoother and
        line), which also holds when the scatter is balance noise in ``cl``
        (then the OLS error ignores the error of the smoothed regressor and is
        25 % too small); without it, the OLS error.

    Returns
    -------
    SpanFit

    Raises
    ------
    errors.FitError
        Too few points in the range, no spread in ``cl**2``, a non-positive
        slope, or a slope not determined to ``MAX_SPAN_REL_STDERR``.
    """
    a = np.asarray(awa_deg, float)
    inside = span_points(a, linear_awa_deg)
    lo, hi = sorted(map(float, linear_awa_deg))
    if not has_span_points(a, linear_awa_deg):
        raise errors.FitError(model, f"effective span: {int(inside.sum())} point(s) at "
                                     f"{np.unique(a[inside]).size} angle(s) in linear_awa_deg "
                                     f"[{lo:g}, {hi:g}]; at least {MIN_SPAN_POINTS} points at 3 angles needed")
    x = np.asarray(cl_smoothed, float)[inside] ** 2
    v = np.asarray(cl, float)[inside] ** 2 - x
    y = np.asarray(cd, float)[inside]
    spread = float(np.ptp(x))
    if spread <= 1e-6 * max(1.0, float(np.max(np.abs(x)))):
        raise errors.FitError(model, f"effective span: no spread in cl**2 over linear_awa_deg "
                                     f"[{lo:g}, {hi:g}] (cl**2 = {x.mean():.4g} throughout): "
                                     f"the slope of cd over cl**2 is undetermined")
    # Control function: the drag's response to the trim scatter in cl (v) is estimated
    # alongside, so the slope comes from the AWA-driven variation of cl alone (x) and the
    # residual is only the balance noise of cd. Without scatter in cl there is nothing to control.
    control = float(np.ptp(v)) > 1e-9 * max(1.0, float(np.max(x)))
    design = np.column_stack([np.ones_like(x), x, v] if control else [np.ones_like(x), x])
    beta, cov, r2, res_std = _ols(design, y)
    slope, se_k = float(beta[1]), math.sqrt(cov[1, 1])
    se_ols = se_k
    icpt, se_a = float(beta[0]), math.sqrt(cov[0, 0])
    share = float(beta[2]) / slope if control and slope > 0 else 0.0
    share_se = math.sqrt(cov[2, 2]) / abs(slope) if control and slope != 0 else 0.0
    naive, *_ = _line(np.asarray(cl, float)[inside] ** 2, y)
    if cl_downdate is not None:
        jack = _jackknife_slopes(cl_downdate, np.asarray(cl, float)[inside] ** 2, y, control)
        m = jack.size
        se_k = math.sqrt((m - 1) / m * float(np.sum((jack - jack.mean()) ** 2)))
    if slope <= 0:
        raise errors.FitError(model, f"effective span: the slope of cd over cl**2 in linear_awa_deg "
                                     f"[{lo:g}, {hi:g}] is {slope:.4g} <= 0 (drag must grow with lift); "
                                     f"check the drag sign and the range")
    if se_k > MAX_SPAN_REL_STDERR * slope:
        raise errors.FitError(model, f"effective span: slope of cd over cl**2 = {slope:.4g} +- {se_k:.2g} "
                                     f"is not determined (relative error above {MAX_SPAN_REL_STDERR:g}); "
                                     f"too little spread in cl**2 over [{lo:g}, {hi:g}]")
    span = math.sqrt(reference_area_m2 / (math.pi * slope))      # eq. 6
    span_se = span * se_k / (2.0 * slope)                          # d S_E / d k = -S_E / (2 k)
    ce = reference_area_m2 / (math.pi * span ** 2)                 # eq. 7 (= slope)
    cls, cls_se, _, _, cl_r2 = _line(a[inside], np.asarray(cl, float)[inside])
    return SpanFit(slope, se_k, icpt, se_a, r2, int(inside.sum()), (float(x.min()), float(x.max())),
                   span, span_se, ce, se_k, span / geometric_span_m, span_se / geometric_span_m,
                   cls, cls_se, cl_r2, share, share_se, float(naive), res_std, se_ols, inside)


def span_covariance(span: SpanFit) -> np.ndarray:
    """Joint covariance of ``(S_E, CE)`` (m, 1), rank one: both are functions of the one slope ``k``.

    ``CE = k`` and ``S_E = sqrt(A_ref / (pi k))`` (eq. 6-7), so by first-order
    propagation ``C = se(k)^2 g g^T`` with ``g = (-S_E / (2 k), 1)``: the
    correlation is -1 (a steeper drag line is a shorter span and a larger
    induced-drag factor at once). Sampling them independently would be wrong.
    """
    g = np.array([-span.effective_span_m / (2.0 * span.slope), 1.0])
    return span.slope_stderr ** 2 * np.outer(g, g)


def uncertainty_document(span: SpanFit, curve_factors: dict, cs_stderr: float, twist: dict) -> dict:
    """The ``uncertainty`` object of an aero model document (read by ``AeroModel.covariance``).

    * ``parameters``: names and the covariance of ``S_E, CE`` (:func:`span_covariance`),
      the twist rates and ``cs``. The twist rates are two line fits of the same lattice
      runs (docs/twist.md): their block is their joint covariance (standard errors and
      ``dcd_dvce_dtwist_covariance``); ``cs`` is a mean of the tunnel points;
    * ``curves``: per smoothed curve the factor ``F`` of its coefficients' posterior
      covariance (``C = F F^T``, :meth:`SmoothFit.posterior_factor`), rows in the
      order of the spline's coefficients. The five curves were smoothed separately
      and are taken as independent.
    """
    names = ["effective_span_m", "ce"]
    blocks = [span_covariance(span)]
    if twist.get("available"):
        names += ["dcd_dtwist_per_deg", "dvce_dtwist_per_deg"]
        # joint: both rates are line fits of the same lattice runs (twist_lines.joint_slope_covariance)
        c12 = float(twist.get("dcd_dvce_dtwist_covariance", 0.0))
        blocks.append(np.array([[twist["dcd_dtwist_stderr"] ** 2, c12], [c12, twist["dvce_dtwist_stderr"] ** 2]]))
    names.append("cs")
    blocks.append(np.array([[cs_stderr ** 2]]))
    cov = block_diagonal(blocks)
    return {"parameters": {"names": names, "covariance": cov.tolist()},
            "curves": {c: {"factor": np.asarray(f, float).tolist(), "rank": int(np.shape(f)[1])}
                       for c, f in sorted(curve_factors.items())},
            "method": "S_E and CE: jackknife standard error of the drag-line slope, propagated (rank one); "
                      "curves: Bayesian posterior of the penalized spline (Wahba 1983), cd's bound ignored"}
