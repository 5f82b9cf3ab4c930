"""Sail aerodynamics: balance forces to smoothed 6-DOF coefficients, effective span, depowering.

Seed 000 sec. 4 (eq. 3-16) implemented as pure functions; :func:`fit_aero` is
the stage entry point and returns one model document and one QA document per
sail set (keys ``"aero/<sail_set>"``). The reader side is
:class:`coefpack.pipeline.pack.models.aero.AeroModel` (numpy only).

Reduction (eq. 3-5)
    ``c = F / (q A_m)`` and ``m = M / (q A_m**1.5)`` with ``q = 0.5 rho AWS**2``
    (``rho`` per row) and the model-scale reference area
    ``A_m = A_ref / model_scale**2``, ``A_ref = 0.5 (E P + I J)``. Coefficients
    are scale-free, so the full-scale model uses them as they are.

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

Centre of effort (eq. 10, 15)
    In the DLS axes of the contract the moment about the D (flow) axis through
    the balance origin is produced by the horizontal force perpendicular to
    the flow, the lift ``F_L``, acting at the height ``z_ce`` of its centre of
    effort: ``M_D = z_ce F_L`` (``F_D`` and ``F_S`` are parallel to, or pass
    through, the axes that would pair them with a height: ``F_D`` gives
    ``M_L``, ``F_S`` gives no moment about the D axis from a point on the S
    axis). This is also the contract's definition of ``z_ce_m`` for the
    vortex-lattice stage (moment of the lift about the flow-direction axis
    over the lift), so the twist rate ``dvce/dtwist`` and ``vce_wt`` are the same
    quantity. With eq. 3-4, ``z_ce = (md / cl) sqrt(A_ref)`` (scale-free), and
    normalized by the geometric span as eq. 10 states::

        vce_wt(AWA) = md(AWA) / cl(AWA) * sqrt(A_ref) / S_G

    evaluated from the two smoothed curves, so that ``md = cl vce S_G /
    sqrt(A_ref)`` holds exactly. The sign convention this implies is the one of
    eq. 15-16 (moment = force times height, positive for lift above the
    origin); data with a negative centre of effort are refused.

Depowering (eq. 11-13)
    Eq. 12 as printed, ``cd + CE cl**2 flat**2 + ...``, adds the induced drag to
    a wind-tunnel drag that already contains it (seed 000 calls the measured
    drag ``c_D0`` in sec. 4.2; the Hazen form it comes from, seed 002 eq. 19,
    adds ``CE flat**2 cl**2`` to the *parasitic* drag). The induced part scales
    with the square of the lift actually carried, ``flat cl``. Writing the
    tunnel drag as ``cd_wt = cd_p + CE cl**2`` (eq. 1 with eq. 7) and keeping
    the profile part ``cd_p``::

        cd_sailed = cd_p + CE (flat cl)**2 + dcd/dtwist twist
                  = cd_wt - CE cl**2 (1 - flat**2) + dcd/dtwist twist

    so ``flat = 1, twist = 0`` returns ``cd_wt`` exactly, and the drag removed
    by flattening is ``CE cl**2 (1 - flat**2)``. Lift, ``cs`` and the three
    moments scale with ``flat`` (eq. 11, 13 and the text after them), which
    leaves ``vce`` unchanged by ``flat``; twist lowers it by eq. 10. The
    moment shift of the lowered centre of effort (eq. 15-16) is applied by
    the VPP in the boat axes with the lever ``S_G dvce/dtwist twist``: the paper
    writes ``S_E`` there but defines it as "the distance from the main headboard
    to the water surface", which is ``S_G``, the length ``vce`` is normalized
    by; the effective span would under-correct by ``1 - S_E/S_G`` (28 %).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from coefpack.pipeline import errors, records
from coefpack.pipeline.pack import numerics

# --------------------------------------------------------------------------- #
# Settings (recorded in every model document)
# --------------------------------------------------------------------------- #
DEGREE = 3               # cubic B-splines: C2 curves, continuous curvature for the VPP optimizer
NULL_DIM = 2             # the curvature penalty leaves straight lines unpenalized
MAX_SEGMENTS = 30        # knot intervals at most (knots at the distinct angles up to this)
HUBER_C = 1.345          # 95 % efficiency at the normal distribution
OUTLIER_Z = 4.0          # rejection rule; 3.5 flagged 0.37 honest points per curve (trim scatter
                         # is heteroscedastic, one scale for all angles), 4.0 flags 0.1 and still
                         # caught every 8-sigma point in a 150-fit Monte Carlo (docs/aero.md)
MIN_ANGLES = 4           # distinct AWA values needed to smooth a curve
MIN_SPAN_POINTS = 5      # points in linear_awa_deg needed for an own effective-span fit
MAX_SPAN_REL_STDERR = 0.5  # slope of cd over cl**2 with a larger relative error is not a measurement
LOG10_LAMBDA = np.arange(-6.0, 8.0001, 0.1)  # REML search grid, relative to tr(B'WB)/tr(P)
GRID_STEP_DEG = 0.25     # QA curves and the cd > 0 constraint grid
SMOOTHED = ("cl", "cd", "ml", "md", "ms")
COEFFICIENTS = ("cl", "cd", "cs", "ml", "md", "ms")
FORCE_COLUMNS = ("awa_deg", "aws_mps", "fd_n", "fl_n", "fs_n", "md_nm", "ml_nm", "ms_nm")

_UNITS = {
    "awa_deg": "deg", "cl": "1", "cd": "1", "cs": "1", "ml": "1", "md": "1", "ms": "1",
    "vce": "1 (height of the centre of effort over geometric_span_m)",
    "z_ce_m": "m", "dz_ce_m": "m", "flat": "1", "twist_deg": "deg",
    "effective_span_m": "m", "ce": "1", "span_ratio": "1",
    "reference_area_m2": "m^2", "geometric_span_m": "m",
    "dcd_dtwist_per_deg": "1/deg", "dvce_dtwist_per_deg": "1/deg",
}


# --------------------------------------------------------------------------- #
# Reduction (eq. 3-5)
# --------------------------------------------------------------------------- #
def force_coefficients(fd_n, fl_n, fs_n, md_nm, ml_nm, ms_nm, aws_mps, rho_kgm3,
                       reference_area_m2: float, model_scale: float) -> dict:
    """Balance forces and moments at model scale to coefficients (seed 000 eq. 3-5).

    Parameters
    ----------
    fd_n, fl_n, fs_n : array_like
        Drag, lift and spanwise force in the DLS axes, N (model scale).
    md_nm, ml_nm, ms_nm : array_like
        Moments about the D, L and S axes through the balance origin, N m.
    aws_mps : array_like
        Tunnel reference speed, m/s.
    rho_kgm3 : array_like
        Air density of each point, kg/m^3.
    reference_area_m2 : float
        Full-scale ``A_ref = 0.5 (E P + I J)``, m^2.
    model_scale : float
        Full-scale length over model length.

    Returns
    -------
    dict
        ``cl, cd, cs, ml, md, ms`` as float arrays (dimensionless).
    """
    area_m = reference_area_m2 / model_scale ** 2          # model-scale A_ref
    q = 0.5 * np.asarray(rho_kgm3, float) * np.asarray(aws_mps, float) ** 2
    force = q * area_m
    moment = q * area_m ** 1.5
    return {
        "cd": np.asarray(fd_n, float) / force,
        "cl": np.asarray(fl_n, float) / force,
        "cs": np.asarray(fs_n, float) / force,
        "md": np.asarray(md_nm, float) / moment,
        "ml": np.asarray(ml_nm, float) / moment,
        "ms": np.asarray(ms_nm, float) / moment,
    }


def reduce_forces(table: records.Table, boat: records.BoatConfig, model_scale: float) -> pd.DataFrame:
    """One wind-tunnel table to a frame of coefficients, one row per point.

    Force tables (``kind == "windtunnel-forces"``) go through
    :func:`force_coefficients` with each row's ``rho_kgm3`` (``boat.rho_air_kgm3``
    where the column is absent); coefficient tables pass through.

    Returns
    -------
    pandas.DataFrame
        Columns ``sail_set, awa_deg, cl, cd, cs, ml, md, ms, flat, twist_deg,
        file, line``; ``flat`` is 1 and ``twist_deg`` 0 where the file has no
        such column (the reference trim: sheeted for maximum drive).

    Raises
    ------
    errors.DataError
        Non-positive speed or density, or a table of unknown kind.
    """
    f = table.frame
    n = len(f)
    lines = np.asarray(table.lines, dtype=np.int64) if table.lines is not None else np.arange(2, n + 2)
    if table.kind == "windtunnel-forces":
        for col in FORCE_COLUMNS:
            if col not in f.columns:
                raise errors.DataError(table.path, f"force table without column '{col}'", column=col)
        rho = (f["rho_kgm3"].to_numpy(float) if "rho_kgm3" in f.columns
               else np.full(n, boat.rho_air_kgm3))
        rho = np.where(np.isfinite(rho), rho, boat.rho_air_kgm3)
        for col, values in (("aws_mps", f["aws_mps"].to_numpy(float)), ("rho_kgm3", rho)):
            bad = np.flatnonzero(~(values > 0))
            if bad.size:
                raise errors.DataError(table.path, f"must be positive, got {values[bad[0]]:g}",
                                       line=int(lines[bad[0]]), column=col)
        coef = force_coefficients(f["fd_n"], f["fl_n"], f["fs_n"], f["md_nm"], f["ml_nm"], f["ms_nm"],
                                  f["aws_mps"], rho, boat.reference_area_m2, model_scale)
    elif table.kind == "windtunnel-coefficients":
        for col in ("awa_deg",) + COEFFICIENTS:
            if col not in f.columns:
                raise errors.DataError(table.path, f"coefficient table without column '{col}'", column=col)
        coef = {c: f[c].to_numpy(float) for c in COEFFICIENTS}
    else:
        raise errors.DataError(table.path, f"not a wind-tunnel table (kind '{table.kind}')")
    sail_set = (f["sail_set"].astype(str).to_numpy() if "sail_set" in f.columns
                else np.full(n, table.path.rsplit("/", 1)[-1].rsplit(".", 1)[0]))
    out = pd.DataFrame({"sail_set": sail_set, "awa_deg": f["awa_deg"].to_numpy(float)})
    for c in COEFFICIENTS:
        out[c] = np.asarray(coef[c], float)
    out["flat"] = f["flat"].to_numpy(float) if "flat" in f.columns else 1.0
    out["twist_deg"] = f["twist_deg"].to_numpy(float) if "twist_deg" in f.columns else 0.0
    out["flat"] = out["flat"].fillna(1.0)
    out["twist_deg"] = out["twist_deg"].fillna(0.0)
    out["file"] = table.path
    out["line"] = lines
    return out


# --------------------------------------------------------------------------- #
# Smoothing (sec. 4.2)
# --------------------------------------------------------------------------- #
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
    hat_columns: np.ndarray | None = field(default=None, repr=False)  # B (B'WB + lam P)^-1 B', (n, n)

    def __call__(self, awa_deg) -> np.ndarray:
        a = np.asarray(awa_deg, float)
        return self.spline.evaluate(a.reshape(-1, 1))[:, 0].reshape(a.shape)

    def leave_one_out(self, rows) -> np.ndarray:
        """Fitted values at every point with each of ``rows`` left out, shape ``(len(rows), n)``.

        At the chosen penalty weight and outlier set (the standard rank-one
        downdate of a linear smoother): ``f_-i = f - G[:, i] r_i / (1 - G_ii)``
        with ``G = B (B'WB + lam P)^-1 B'``. Rows already rejected return the fit.
        """
        rows = np.asarray(rows, dtype=np.int64)
        g = self.hat_columns
        kept = ~self.outlier[rows]
        gii = g[rows, rows]
        step = np.where(kept, self.residuals[rows] / np.clip(1.0 - gii, 1e-9, None), 0.0)
        return self.fitted[None, :] - (g[:, rows] * step[None, :]).T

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
    y_scale = max(float(np.max(np.abs(y))), 1e-12)

    def diagnostics(w, c, inv):
        fitted = b @ c
        r = y - fitted
        # Leverage: of the point's own weight when kept, of a new point when rejected.
        h0 = np.einsum("ij,jk,ik->i", b, inv, b)
        denom = np.where(w > 0, np.sqrt(np.clip(1.0 - w * h0, 0.05, None)), np.sqrt(1.0 + h0))
        rs = r / denom
        kept = w > 0
        mad = float(np.median(np.abs(rs[kept] - np.median(rs[kept]))))
        sigma = max(1.4826 * mad, 1e-9 * y_scale)
        return fitted, r, rs / sigma, sigma

    # 1) Huber IRLS to a robust fit.
    w = np.ones_like(y)
    it = 0
    for it in range(1, 51):
        crit, lam, c, inv, edf = reml_fit(b, y, w, pen)
        _, _, z, _ = diagnostics(w, c, inv)
        w_new = np.minimum(1.0, HUBER_C / np.maximum(np.abs(z), 1e-300))
        if np.max(np.abs(w_new - w)) < 1e-4:
            break
        w = w_new
    # 2) Rejection rule, then least squares on the points kept (re-checked until stable).
    outlier = np.abs(z) > OUTLIER_Z
    for _ in range(10):
        w = np.where(outlier, 0.0, 1.0)
        if np.count_nonzero(w) < MIN_ANGLES + 2:
            raise errors.FitError(model, f"{name}: too few points left after outlier rejection")
        crit, lam, c, inv, edf = reml_fit(b, y, w, pen)
        fitted, r, z, sigma = diagnostics(w, c, inv)
        new = np.abs(z) > OUTLIER_Z
        if np.array_equal(new, outlier):
            break
        outlier = new | outlier  # monotone: a rejected point is not re-admitted, so this ends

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
    hat = b @ inv @ b.T
    return SmoothFit(spline, fitted, r, z, outlier, residual_std, sigma, float(lam), float(edf),
                     float(crit), it, constrained, lower_bound, hat)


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


# --------------------------------------------------------------------------- #
# Effective span (sec. 4.3)
# --------------------------------------------------------------------------- #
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


def _jackknife_slopes(x_loo: np.ndarray, v_loo: np.ndarray, y: np.ndarray, control: bool) -> np.ndarray:
    """Slope of each delete-one fit: row ``i`` of ``x_loo``/``v_loo`` is the regressor with point ``i`` out."""
    m = x_loo.shape[0]
    keep = 1.0 - np.eye(m)                                   # weight 0 for the deleted point
    cols = [np.ones_like(x_loo), x_loo] + ([v_loo] if control else [])
    xs = np.stack(cols, axis=-1)                             # (m, m, k)
    xtx = np.einsum("ij,ijk,ijl->ikl", keep, xs, xs)
    xty = np.einsum("ij,ijk,j->ik", keep, xs, y)
    return np.linalg.solve(xtx, xty[..., None])[:, 1, 0]


def fit_effective_span(awa_deg, cl, cl_smoothed, cd, *, linear_awa_deg, reference_area_m2: float,
                       geometric_span_m: float, model: str = "aero", cl_loo=None) -> SpanFit:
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
    cl_loo : ndarray, optional
        Smoothed lift at every point given with each point inside the range
        left out in turn, shape ``(n_inside, n)`` (:meth:`SmoothFit.leave_one_out`).
        With it the slope's standard error is the delete-one jackknife of the
        whole estimator (smoother and line), which also holds when the scatter
        is balance noise in ``cl`` (then the OLS error ignores the error of the
        smoothed regressor and is 25 % too small); without it, the OLS error.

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
    if cl_loo is not None:
        loo = np.asarray(cl_loo, float)[:, inside]
        x_loo = loo ** 2
        v_loo = np.asarray(cl, float)[inside][None, :] ** 2 - x_loo
        jack = _jackknife_slopes(x_loo, v_loo, y, control)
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


# --------------------------------------------------------------------------- #
# Centre of effort (eq. 10)
# --------------------------------------------------------------------------- #
def vce_scale(reference_area_m2: float, geometric_span_m: float) -> float:
    """Factor ``sqrt(A_ref) / S_G`` with ``vce = scale * md / cl`` (see the module docstring)."""
    return math.sqrt(reference_area_m2) / geometric_span_m


def fit_vce(cl: SmoothFit, md: SmoothFit, awa_range, *, reference_area_m2: float,
            geometric_span_m: float, model: str = "aero") -> dict:
    """``vce_wt(AWA) = md / cl * sqrt(A_ref) / S_G`` from the smoothed curves, checked.

    Parameters
    ----------
    cl, md : SmoothFit
        Smoothed lift and heeling-moment (about the D axis) coefficients.
    awa_range : (float, float)
        Range the curves are valid over, deg.
    reference_area_m2, geometric_span_m : float
        ``A_ref`` (m^2) and ``S_G`` (m).

    Returns
    -------
    dict
        ``scale`` (``sqrt(A_ref)/S_G``), ``awa_deg`` grid and ``vce`` on it.

    Raises
    ------
    errors.FitError
        Where the smoothed lift is not positive (the ratio has no meaning) or
        the centre of effort comes out below the balance origin (the moment
        sign convention disagrees with eq. 15-16 / the contract's ``z_ce``).
    """
    lo, hi = awa_range
    grid = np.arange(lo, hi + 0.5 * GRID_STEP_DEG, GRID_STEP_DEG)
    grid[-1] = min(grid[-1], hi)
    clg, mdg = cl(grid), md(grid)
    if np.min(clg) <= 0:
        a = grid[int(np.argmin(clg))]
        raise errors.FitError(model, f"vce = md/cl is undefined: the smoothed lift is {np.min(clg):.3g} "
                                     f"<= 0 at AWA {a:g} deg")
    scale = vce_scale(reference_area_m2, geometric_span_m)
    vce = scale * mdg / clg
    if np.median(vce) <= 0:
        raise errors.FitError(model, f"the centre of effort md/cl*sqrt(A_ref)/S_G is negative "
                                     f"(median {np.median(vce):.3g}): md must be the moment of the lift "
                                     f"about the D axis taken positive for lift above the balance origin "
                                     f"(seed 000 eq. 15-16); the data use the opposite sign")
    return {"scale": scale, "awa_deg": grid, "vce": vce}


# --------------------------------------------------------------------------- #
# Depowering (eq. 11-13), shared with the reader
# --------------------------------------------------------------------------- #
def depower(coef: dict, ce: float, flat, twist_deg, dcd_dtwist_per_deg: float = 0.0,
            dvce_dtwist_per_deg: float = 0.0) -> dict:
    """Sailed coefficients from wind-tunnel ones (eq. 11-13 as derived in the module docstring).

    The reader implements the same formulas (numpy only); this copy serves QA.
    """
    flat = np.asarray(flat, float)
    twist = np.asarray(twist_deg, float)
    out = {k: coef[k] * flat for k in ("cl", "cs", "ml", "md", "ms")}
    out["cd"] = coef["cd"] - ce * coef["cl"] ** 2 * (1.0 - flat ** 2) + dcd_dtwist_per_deg * twist
    out["vce"] = coef["vce"] + dvce_dtwist_per_deg * twist
    return out


# --------------------------------------------------------------------------- #
# The stage
# --------------------------------------------------------------------------- #
def _jsonable(a) -> list:
    return [float(v) for v in np.asarray(a, float).ravel()]


DEFAULT_TWIST_MISSING = ("the vortex-lattice stage did not run or gave no twist rates "
                         "(no [sailplan] section in campaign.toml, or its fit failed)")


def fit_aero(tables: tuple[records.Table, ...], boat: records.BoatConfig,
             config: records.WindtunnelConfig, twist: records.TwistRates | None,
             twist_missing_reason: str | None = None) -> records.StageOutput:
    """The aero stage: wind-tunnel tables to one model and one QA document per sail set.

    Parameters
    ----------
    tables : tuple of records.Table
        Wind-tunnel tables (kinds ``windtunnel-forces`` / ``windtunnel-coefficients``);
        a file may hold several sail sets and a set may span several files.
    boat : records.BoatConfig
        Rig dimensions (``A_ref``, ``S_G``) and default air density.
    config : records.WindtunnelConfig
        ``model_scale`` and ``linear_awa_deg``.
    twist : records.TwistRates or None
        Twist rates from the vortex-lattice stage (eq. 9-10); ``None`` stores
        them as missing, with ``twist_missing_reason``.
    twist_missing_reason : str, optional
        Why the rates are missing (stored in the pack, raised by the reader).

    Returns
    -------
    records.StageOutput
        ``models`` and ``qa`` keyed ``"aero/<sail_set>"``.

    Raises
    ------
    errors.FitError
        A set that cannot be smoothed, no set with enough points for the
        effective span, or an ill-posed span fit (see :func:`fit_effective_span`).
    errors.DataError
        Bad rows (see :func:`reduce_forces`).
    """
    frames = [reduce_forces(t, boat, config.model_scale) for t in tables if len(t.frame)]
    if not frames:
        raise errors.FitError("aero", "no wind-tunnel points")
    pts = pd.concat(frames, ignore_index=True)
    area, s_g = boat.reference_area_m2, boat.geometric_span_m
    reference = (pts["flat"].to_numpy() == 1.0) & (pts["twist_deg"].to_numpy() == 0.0)
    sets = sorted(pts["sail_set"].unique())
    notes = []

    fits = {}
    for s in sets:
        model = f"aero/{s}"
        sel = (pts["sail_set"].to_numpy() == s) & reference
        p = pts[sel].reset_index(drop=True)
        if len(p) == 0:
            raise errors.FitError(model, "no point at the reference trim (flat = 1, twist = 0)")
        a = p["awa_deg"].to_numpy()
        smooth = {c: smooth_coefficient(a, p[c].to_numpy(), lower_bound=0.0 if c == "cd" else None,
                                        name=c, model=model) for c in SMOOTHED}
        fits[s] = (p, smooth)

    # Effective span: own fit where the set has the points, else the set with most of them.
    spans, own = {}, {}
    for s in sets:
        p, smooth = fits[s]
        clean = ~(smooth["cl"].outlier | smooth["cd"].outlier)
        a = p["awa_deg"].to_numpy()[clean]
        if has_span_points(a, config.linear_awa_deg):
            own[s] = int(span_points(a, config.linear_awa_deg).sum())
            rows = np.flatnonzero(clean)[span_points(a, config.linear_awa_deg)]
            spans[s] = fit_effective_span(a, p["cl"].to_numpy()[clean], smooth["cl"](a),
                                          p["cd"].to_numpy()[clean], linear_awa_deg=config.linear_awa_deg,
                                          reference_area_m2=area, geometric_span_m=s_g, model=f"aero/{s}",
                                          cl_loo=smooth["cl"].leave_one_out(rows)[:, clean])
    lo, hi = sorted(map(float, config.linear_awa_deg))
    if not own:
        counts = ", ".join(f"{s}: {int(span_points(fits[s][0]['awa_deg'], config.linear_awa_deg).sum())}"
                           for s in sets)
        raise errors.FitError("aero", f"effective span: no sail set has at least {MIN_SPAN_POINTS} points "
                                      f"at 3 angles in linear_awa_deg [{lo:g}, {hi:g}] ({counts})")
    donor = sorted(own, key=lambda s: (-own[s], s))[0]

    models, qa = {}, {}
    for s in sets:
        key = f"aero/{s}"
        p, smooth = fits[s]
        src = s if s in spans else donor
        span = spans[src]
        if src != s:
            notes.append(f"{key}: fewer than {MIN_SPAN_POINTS} points in linear_awa_deg "
                         f"[{lo:g}, {hi:g}]; uses the effective span of sail set '{src}'")
        a = p["awa_deg"].to_numpy()
        rng = (float(a.min()), float(a.max()))
        vce = fit_vce(smooth["cl"], smooth["md"], rng, reference_area_m2=area, geometric_span_m=s_g,
                      model=key)
        cs_values = p["cs"].to_numpy()
        cs = {"value": float(cs_values.mean()),
              "stderr": float(cs_values.std(ddof=1) / math.sqrt(cs_values.size)) if cs_values.size > 1 else 0.0,
              "n_points": int(cs_values.size)}
        grid = vce["awa_deg"]
        curves = {c: smooth[c](grid) for c in SMOOTHED}
        # Drag left when the induced part is removed: negative means CE overstates the
        # induced drag at that angle (flattening there would remove more drag than there is).
        profile = curves["cd"] - span.ce * curves["cl"] ** 2
        validity = numerics.Validity(("awa_deg",), [rng[0]], [rng[1]])
        doc = {
            "kind": "aero",
            "name": s,
            "sail_set": s,
            "units": dict(sorted(_UNITS.items())),
            "validity": validity.to_dict(),
            "curves": {c: smooth[c].spline.to_dict() for c in SMOOTHED},
            "cs": cs,
            "vce": {"definition": "vce = scale * md / cl", "scale": vce["scale"]},
            "reference_area_m2": float(area),
            "geometric_span_m": float(s_g),
            "model_scale": float(config.model_scale),
            "effective_span": {
                "effective_span_m": span.effective_span_m,
                "effective_span_stderr_m": span.effective_span_stderr_m,
                "ce": span.ce, "ce_stderr": span.ce_stderr,
                "span_ratio": span.span_ratio, "span_ratio_stderr": span.span_ratio_stderr,
                "source_sail_set": src,
                "linear_awa_deg": [lo, hi],
                "fit": span.to_dict(),
            },
            "twist": _twist_doc(twist, twist_missing_reason),
            "settings": {"degree": DEGREE, "knots": "every distinct AWA (quantiles above max_segments)",
                         "penalty": "integral of the squared second derivative",
                         "max_segments": MAX_SEGMENTS, "smoothing_parameter": "REML",
                         "robust_loss": f"Huber c={HUBER_C}",
                         "outlier_rule": f"|standardized residual| > {OUTLIER_Z} robust std: rejected",
                         "constraints": {"cd": ">= 0"},
                         "span_estimator": "cd = cd0 + k cl_s**2 + k_t (cl**2 - cl_s**2), cl_s smoothed "
                                           "(AWA as instrument); jackknife standard error",
                         "min_span_points": MIN_SPAN_POINTS},
            "smoothing": {c: smooth[c].summary() for c in SMOOTHED},
            "depowering": {
                "cl": "cl * flat", "cs": "cs * flat", "ml": "ml * flat", "md": "md * flat",
                "ms": "ms * flat",
                "cd": "cd - ce * cl**2 * (1 - flat**2) + dcd_dtwist_per_deg * twist_deg",
                "vce": "vce + dvce_dtwist_per_deg * twist_deg",
                "dz_ce_m": "geometric_span_m * dvce_dtwist_per_deg * twist_deg (eq. 15-16 lever)",
            },
        }
        models[key] = doc
        qa[key] = _qa_doc(s, p, smooth, span, src, grid, curves, vce["vce"], cs, profile,
                          pts[(pts["sail_set"].to_numpy() == s) & ~reference], (lo, hi))
        if np.min(profile) < 0:
            notes.append(f"{key}: cd - CE cl**2 is negative (min {np.min(profile):.3g}) somewhere in "
                         f"[{rng[0]:g}, {rng[1]:g}] deg: full flattening would remove more drag than measured")
    return records.StageOutput(models=models, qa=qa, notes=tuple(notes))


def _twist_doc(twist: records.TwistRates | None, reason: str | None) -> dict:
    if twist is None:
        return {"available": False, "missing_reason": reason or DEFAULT_TWIST_MISSING}
    return {"available": True,
            "dcd_dtwist_per_deg": float(twist.dcd_dtwist_per_deg),
            "dvce_dtwist_per_deg": float(twist.dvce_dtwist_per_deg),
            "dcd_dtwist_stderr": float(twist.dcd_dtwist_stderr),
            "dvce_dtwist_stderr": float(twist.dvce_dtwist_stderr),
            "cl_ref": float(twist.cl_ref), "awa_deg": float(twist.awa_deg),
            "r2_cd": float(twist.r2_cd), "r2_vce": float(twist.r2_vce),
            "twist_range_deg": [float(t) for t in twist.twist_range_deg]}


def _qa_doc(s, p, smooth, span, src, grid, curves, vce, cs, profile, depowered, linear) -> dict:
    outliers = []
    for c in SMOOTHED:
        f = smooth[c]
        for i in np.flatnonzero(f.outlier):
            outliers.append({"coefficient": c, "file": str(p["file"][i]), "line": int(p["line"][i]),
                             "awa_deg": float(p["awa_deg"][i]), "value": float(p[c][i]),
                             "fitted": float(f.fitted[i]), "residual": float(f.residuals[i]),
                             "z": float(f.z[i])})
    outliers.sort(key=lambda o: (o["file"], o["line"], o["coefficient"]))
    cl_s = smooth["cl"].fitted
    return {
        "kind": "aero-qa",
        "sail_set": s,
        "points": {"file": [str(v) for v in p["file"]], "line": [int(v) for v in p["line"]],
                   "awa_deg": _jsonable(p["awa_deg"]),
                   **{c: _jsonable(p[c]) for c in COEFFICIENTS},
                   "outlier": {c: [bool(v) for v in smooth[c].outlier] for c in SMOOTHED}},
        "curves": {"awa_deg": _jsonable(grid), **{c: _jsonable(curves[c]) for c in SMOOTHED},
                   "cs": [cs["value"]] * grid.size, "vce": _jsonable(vce),
                   "profile_cd": _jsonable(profile)},
        "residual_std": {c: float(smooth[c].residual_std) for c in SMOOTHED},
        "robust_std": {c: float(smooth[c].robust_std) for c in SMOOTHED},
        "cs": cs,
        "outliers": outliers,
        "drag_polar": {
            "linear_awa_deg": list(linear),
            "source_sail_set": src,
            "cl2_measured": _jsonable(p["cl"].to_numpy() ** 2),
            "cl2_smoothed": _jsonable(cl_s ** 2),
            "cd": _jsonable(p["cd"]),
            "in_linear_range": [bool(v) for v in span_points(p["awa_deg"], linear)],
            "line": {"slope": span.slope, "intercept": span.intercept, "cl2_range": list(span.cl2_range)},
            "fit": span.to_dict(),
            # Gated like every "r2": a range that is not linear in AWA is not the range of eq. 6.
            "linearity": {"cl_slope_per_deg": span.cl_slope_per_deg,
                          "cl_slope_stderr_per_deg": span.cl_slope_stderr_per_deg, "r2": span.cl_r2},
        },
        "depowered_points": {"file": [str(v) for v in depowered["file"]],
                             "line": [int(v) for v in depowered["line"]],
                             "awa_deg": _jsonable(depowered["awa_deg"]),
                             "flat": _jsonable(depowered["flat"]),
                             "twist_deg": _jsonable(depowered["twist_deg"]),
                             **{c: _jsonable(depowered[c]) for c in COEFFICIENTS},
                             "note": "not the reference trim (flat = 1, twist = 0): left out of the fits"},
    }
