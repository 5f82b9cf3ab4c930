"""Foil force-area regressions (seed 000 sec. 6, eq. 17-20).

The CFD forces of one foil (daggerboard, rudder ...) are normalized into force
areas (eq. 17)::

    A = F / (0.5 * rho_water * u**2)                                  [m^2]

and each force area is fitted by least squares in exactly the form of
eq. 18-20::

    AL = (AL0 + dAL_dLW LW + dAL_dpitch pitch)
         * (1 - l_f fly/1000 mm) * (u / 10 m/s)**l_u                   (18)
    AS = (AS0 + dAS_dLW LW + dAS_dpitch pitch)
         * (1 - s_f fly/1000 mm) * (u / 10 m/s)**s_u                   (19)
    AD = (AD0 + dAD_dLW LW + dAD_dpitch pitch + d2AD_dLW2 LW**2
          + d2AD_dpitch2 pitch**2 + d2AD_dLWdpitch LW pitch)
         * (1 - d_f fly/1000 mm) * (u / 10 m/s)**d_u                   (20)

with LW (leeway) and pitch in degrees and fly in mm. The OCR of the seed
renders ``l_f`` as "I_f"; it is the lift's fly-height factor, the counterpart
of ``s_f`` and ``d_f``. The quadratic drag coefficients are the regression
coefficients *as written in eq. 20*: they multiply ``LW**2``, ``pitch**2`` and
``LW*pitch`` directly, so ``d2AD_dLW2`` is half the mathematical second
derivative of AD.

Physical meaning for the VPP: forces are in the foil's drag-lift-span (DLS)
axes. For the semi-L daggerboards and T-rudders of a foiling catamaran, ``L``
is the horizontal side force of the vertical part of the foil (driven mostly by
leeway), ``S`` the spanwise force, which for these foils is the vertical lift
of the horizontal tip (driven mostly by pitch), and ``D`` the drag along the
flow. The fly-height factor models the loss of immersed span as the boat rises;
the speed exponent collects the remaining Reynolds/Froude dependence.

Method
------
For given fly and speed parameters ``theta = (f, e)`` the bracket is linear, so
the fit uses *variable projection* (Golub & Pereyra 1973; Kaufman's Jacobian):
the bracket coefficients are eliminated by linear least squares and only the
two nonlinear parameters are iterated (scipy ``least_squares``). The start
needs no hand tuning: for a fixed speed exponent the model is exactly linear
in ``beta`` and ``gamma = f * beta`` (the fly factor multiplied out), so a
1-D scan of the speed exponent over that lifted linear fit gives the start.

Physical bounds, imposed only where the data would break them:

* the fly factor ``1 - f fly/1000`` must stay non-negative over the validity
  range (a foil cannot make *negative* force for flying higher): a bound on
  ``f``;
* the drag bracket must stay non-negative over the validity box in
  (leeway, pitch): linear inequalities on the drag coefficients at a grid of
  points, tightened by exact cutting planes (the exact minimum of a quadratic
  on a rectangle), solved as a QP with cvxpy inside the projection.

Error model. CFD errors tend to scale with the force (mesh and convergence
errors are relative), and ordinary least squares then gives intervals that
cover the truth 78-99 % of the time instead of 95 %. After the ordinary fit,
Koenker's Breusch-Pagan test asks whether the squared residuals grow with the
fitted area; at p < 1e-3 the fit switches to weighted least squares with the
variance ``a^2 + (b A)^2`` (``a^2, b^2`` by non-negative least squares of the
squared residuals on ``[1, A^2]``; ``a`` floored at 5 % of the largest area's
error; two reweighting passes). The QA document says which model was used and
why (``error_model``).

Uncertainties come from the (weighted) Jacobian ``J`` of the full model at the
optimum and the residual variance ``s^2 = RSS_w / (n - p)``:
``cov = s^2 (J^T J)^-1``, 95 % intervals with Student's t on ``n - p`` degrees
of freedom. When a bound is active the coefficient is flagged ``bound_active``
and its interval is truncated to the feasible side (the linearized interval is
then only indicative). Studentized residuals are external (deleted) ones from
the Jacobian's hat matrix, in the weighted norm; cross validation is a seeded
10-fold refit with the same method, bounds and weights (its RMSE in m^2).
The residuals are also summarized per level of every input: a level whose
mean residual is more than 4 standard errors from zero is flagged as a
model-form misfit (a term eq. 18-20 do not have). An outer iteration that does
not converge is a FitError, never a silently accepted iterate.

Validity range: the box of the data in ``(u, LW, pitch, fly)``, cut to the
data's convex hull unless the cases form a full factorial (then the hull is the
box); the fraction of the box inside the hull is reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from threadpoolctl import threadpool_limits

from .. import errors, records
from ..pack import numerics

U_REF_MPS = 10.0       # eq. 18-20: (U / 10 m/s)
FLY_REF_MM = 1000.0    # eq. 18-20: fly / 1000 mm
CV_FOLDS = 10
CV_SEED = 20240417     # fixed: the pack must be byte-reproducible
OUTLIER_T = 3.0
HETERO_P = 1e-3       # Koenker-Breusch-Pagan p below which the relative error model is used
IRLS_PASSES = 2
WEIGHT_FLOOR = 0.05    # absolute error floor: this fraction of the relative error of the largest area
TREND_T = 4.0          # |mean residual| / its standard error at one input level: a model-form flag
TREND_BINS = 8         # inputs with more distinct values are binned by quantiles
INPUTS = ("u_mps", "leeway_deg", "pitch_deg", "fly_mm")
REQUIRED = ("case_id",) + INPUTS + ("lift_n", "drag_n", "side_n")

# Exponents (leeway, pitch) of the bracket terms, and their names.
_LINEAR_TERMS = ((0, 0), (1, 0), (0, 1))
_DRAG_TERMS = ((0, 0), (1, 0), (0, 1), (2, 0), (0, 2), (1, 1))


@dataclass(frozen=True)
class _Quantity:
    key: str            # "al_m2"
    column: str         # "lift_n"
    equation: int
    bracket: tuple      # coefficient names, one per term
    terms: tuple        # (leeway power, pitch power) per term
    fly_name: str
    speed_name: str
    nonnegative: bool   # drag: bracket >= 0 over the validity box


QUANTITIES = (
    _Quantity("al_m2", "lift_n", 18, ("AL0", "dAL_dLW", "dAL_dpitch"), _LINEAR_TERMS,
              "l_f", "l_u", False),
    _Quantity("as_m2", "side_n", 19, ("AS0", "dAS_dLW", "dAS_dpitch"), _LINEAR_TERMS,
              "s_f", "s_u", False),
    _Quantity("ad_m2", "drag_n", 20,
              ("AD0", "dAD_dLW", "dAD_dpitch", "d2AD_dLW2", "d2AD_dpitch2", "d2AD_dLWdpitch"),
              _DRAG_TERMS, "d_f", "d_u", True),
)

_TERM_UNITS = {(0, 0): "m^2", (1, 0): "m^2/deg", (0, 1): "m^2/deg", (2, 0): "m^2/deg^2",
               (0, 2): "m^2/deg^2", (1, 1): "m^2/deg^2"}


def design_matrix(leeway_deg: np.ndarray, pitch_deg: np.ndarray, terms) -> np.ndarray:
    """Bracket design matrix, one column ``LW**a * pitch**b`` per term ``(a, b)``."""
    lw = np.asarray(leeway_deg, dtype=float)
    pt = np.asarray(pitch_deg, dtype=float)
    return np.stack([lw ** a * pt ** b for a, b in terms], axis=-1)


# --------------------------------------------------------------------------- #
# One force area: variable projection with optional bounds
# --------------------------------------------------------------------------- #
@dataclass
class _Fit:
    beta: np.ndarray
    f: float
    e: float
    residual: np.ndarray
    f_active: bool
    active_points: np.ndarray  # (k, 2) box points where the drag bracket is held at 0
    nfev: int = 0              # outer (variable-projection) evaluations of the last solve


class NotConverged(RuntimeError):
    """The outer iteration stopped without meeting its tolerances."""


class _Problem:
    """Data and bounds of one force-area regression (eq. 18, 19 or 20)."""

    def __init__(self, y, X, fly_mm, u_mps, quantity: _Quantity, box_lw, box_pitch, fly_range):
        self.y = np.asarray(y, dtype=float)
        self.X = np.asarray(X, dtype=float)
        self.fly = np.asarray(fly_mm, dtype=float) / FLY_REF_MM
        self.lnu = np.log(np.asarray(u_mps, dtype=float) / U_REF_MPS)
        self.q = quantity
        self.box_lw = box_lw
        self.box_pitch = box_pitch
        # 1 - f fly >= 0 on [fly_lo, fly_hi] (in units of 1000 mm): bounds on f.
        lo, hi = fly_range[0] / FLY_REF_MM, fly_range[1] / FLY_REF_MM
        self.f_upper = 1.0 / hi if hi > 0 else math.inf
        self.f_lower = 1.0 / lo if lo < 0 else -math.inf
        # Square roots of the case weights: all 1 (absolute error model) or
        # 1 / sigma_i of the variance model (set by fit_foil).
        self.sw = np.ones_like(self.y)
        self._qp_cache = {}

    # -- the model ---------------------------------------------------------- #
    def factor(self, f: float, e: float, idx=slice(None)) -> np.ndarray:
        return (1.0 - f * self.fly[idx]) * np.exp(e * self.lnu[idx])

    def predict(self, beta, f, e, idx=slice(None)) -> np.ndarray:
        return self.factor(f, e, idx) * (self.X[idx] @ beta)

    def jacobian(self, beta, f, e, idx=slice(None)) -> np.ndarray:
        """d prediction / d (beta..., f, e), shape (n, p + 2)."""
        speed = np.exp(e * self.lnu[idx])
        g = (1.0 - f * self.fly[idx]) * speed
        xb = self.X[idx] @ beta
        return np.column_stack([g[:, None] * self.X[idx], -self.fly[idx] * speed * xb,
                                self.lnu[idx] * g * xb])

    # -- the start: lifted linear fit over a scan of the speed exponent ------- #
    def start(self, idx) -> tuple[float, float]:
        X, y, fly, lnu, sw = self.X[idx], self.y[idx], self.fly[idx], self.lnu[idx], self.sw[idx]
        p = X.shape[1]
        y = sw * y
        best = (math.inf, 0.0, 0.0)
        # Exponents of force areas with speed are O(1); a scan of +-4 in steps
        # of 0.25 brackets every physically plausible value, and the VP
        # iteration then refines it (the scan is a start, not a tuning).
        for e in np.arange(-4.0, 4.0001, 0.25):
            s = np.exp(e * lnu)[:, None]
            A = sw[:, None] * np.hstack([s * X, -s * fly[:, None] * X])
            coef, *_ = np.linalg.lstsq(A, y, rcond=None)
            rss = float(np.sum((y - A @ coef) ** 2))
            if rss < best[0]:
                beta, gamma = coef[:p], coef[p:]
                bb = float(beta @ beta)
                f0 = float(beta @ gamma) / bb if bb > 0 else 0.0
                best = (rss, f0, float(e))
        return best[1], best[2]

    # -- inner problems ------------------------------------------------------ #
    def inner_lstsq(self, f, e, idx):
        """Bracket coefficients for fixed ``(f, e)`` and the weighted matrix they solve."""
        sw = self.sw[idx]
        M = (sw * self.factor(f, e, idx))[:, None] * self.X[idx]
        beta, *_ = np.linalg.lstsq(M, sw * self.y[idx], rcond=None)
        return beta, M

    def inner_qp(self, f, e, idx, points):
        """Bracket coefficients with the drag bracket >= 0 at ``points`` (cvxpy QP)."""
        import cvxpy as cp

        sw = self.sw[idx]
        M = (sw * self.factor(f, e, idx))[:, None] * self.X[idx]
        y = sw * self.y[idx]
        # Scale columns and data so the solver sees O(1) numbers (force areas
        # are 1e-3 m^2 and LW^2 terms 1e1 deg^2).
        cs = np.linalg.norm(M, axis=0)
        cs[cs == 0] = 1.0
        ys = max(float(np.linalg.norm(y)), 1e-300)
        Q, R = np.linalg.qr(M / cs)
        c = Q.T @ (y / ys)
        C = design_matrix(points[:, 0], points[:, 1], self.q.terms) / cs
        C = C / np.linalg.norm(C, axis=1, keepdims=True)
        prob, (z, Rp, cp_, Cp) = self._qp(M.shape[1], C.shape[0])
        Rp.value, cp_.value, Cp.value = R, c, C
        try:
            prob.solve(solver=cp.CLARABEL)
        except cp.SolverError:
            prob.solve(solver=cp.OSQP, eps_abs=1e-10, eps_rel=1e-10, max_iter=200000)
        if z.value is None:
            raise RuntimeError(f"constrained drag fit failed: {prob.status}")
        return np.asarray(z.value) * ys / cs, M

    def _qp(self, p: int, k: int):
        """The QP ``min |R z - c|^2, C z >= 0`` as a parametrized cvxpy problem.

        Built once per problem size and re-solved with new numbers: the outer
        iteration solves it dozens of times, and compiling it each time would
        cost ten times the solve (cvxpy's DPP caches the canonicalization).
        """
        import cvxpy as cp

        key = (p, k)
        if key not in self._qp_cache:
            z = cp.Variable(p)
            R, c, C = cp.Parameter((p, p)), cp.Parameter(p), cp.Parameter((k, p))
            prob = cp.Problem(cp.Minimize(cp.sum_squares(R @ z - c)), [C @ z >= 0])
            self._qp_cache[key] = (prob, (z, R, c, C))
        return self._qp_cache[key]

    # -- the outer (variable-projection) iteration --------------------------- #
    def solve(self, idx=slice(None), theta0=None, points=None) -> _Fit:
        from scipy.optimize import least_squares

        if theta0 is None:
            theta0 = self.start(idx)
        f_lo, f_hi = self.f_lower, self.f_upper
        f0 = float(np.clip(theta0[0], *self._interior(f_lo, f_hi)))
        x0 = np.array([f0, float(theta0[1])])
        lower, upper = np.array([f_lo, -np.inf]), np.array([f_hi, np.inf])
        y, sw = self.y[idx], self.sw[idx]

        if points is None:
            cache = {}

            def inner(th):
                key = (float(th[0]), float(th[1]))
                if key not in cache:
                    cache.clear()
                    beta, M = self.inner_lstsq(th[0], th[1], idx)
                    Q, _ = np.linalg.qr(M)
                    cache[key] = (beta, Q)
                return cache[key]

            def resid(th):
                beta, _ = inner(th)
                return sw * (y - self.predict(beta, th[0], th[1], idx))

            def jac(th):
                # Kaufman's approximation: -P_perp (dM/dtheta) beta.
                beta, Q = inner(th)
                D = sw[:, None] * self.jacobian(beta, th[0], th[1], idx)[:, -2:]
                return -(D - Q @ (Q.T @ D))

            sol = least_squares(resid, x0, jac=jac, bounds=(lower, upper), method="trf",
                                x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=500)
        else:
            def resid(th):
                beta, _ = self.inner_qp(th[0], th[1], idx, points)
                return sw * (y - self.predict(beta, th[0], th[1], idx))

            sol = least_squares(resid, x0, jac="2-point", bounds=(lower, upper), method="trf",
                                x_scale="jac", xtol=1e-10, ftol=1e-12, gtol=1e-10, max_nfev=300)
        if sol.status <= 0:
            # status 0: evaluation budget used up; a silently accepted iterate
            # would give coefficients and intervals that mean nothing.
            raise NotConverged(f"{self.q.key}: variable projection did not converge after "
                               f"{sol.nfev} evaluations ({sol.message})")
        f, e = float(sol.x[0]), float(sol.x[1])
        # TRF stays strictly inside the bounds; snap to a bound it has reached.
        f_active = False
        for b in (f_lo, f_hi):
            if math.isfinite(b) and abs(f - b) <= 1e-7 * max(1.0, abs(b)):
                f, f_active = b, True
        if points is None:
            beta, _ = self.inner_lstsq(f, e, idx)
            active = np.empty((0, 2))
        else:
            beta, _ = self.inner_qp(f, e, idx, points)
            q = design_matrix(points[:, 0], points[:, 1], self.q.terms) @ beta
            scale = max(float(np.max(np.abs(q))), 1e-300)
            active = points[q <= 1e-6 * scale]
        return _Fit(beta, f, e, y - self.predict(beta, f, e, idx), f_active, active, int(sol.nfev))

    @staticmethod
    def _interior(lo, hi):
        span = (hi - lo) if math.isfinite(hi - lo) else 1.0
        eps = 1e-9 * max(1.0, span)
        return (lo + eps if math.isfinite(lo) else -np.inf, hi - eps if math.isfinite(hi) else np.inf)

    def fit(self, idx=slice(None), theta0=None) -> _Fit:
        """Unconstrained VP fit; adds the drag non-negativity QP only if it is violated."""
        fit = self.solve(idx, theta0)
        if not self.q.nonnegative:
            return fit
        qmin, where = quadratic_box_min(fit.beta, self.box_lw, self.box_pitch)
        if qmin >= -1e-9 * _bracket_scale(fit.beta, self.box_lw, self.box_pitch):
            return fit
        lw = np.linspace(*self.box_lw, 7)
        pt = np.linspace(*self.box_pitch, 7)
        points = np.array([(a, b) for a in lw for b in pt])
        theta = (fit.f, fit.e)
        for _ in range(8):  # cutting planes: add the exact minimizer until none is negative
            points = np.vstack([points, where])
            fit = self.solve(idx, theta, points)
            theta = (fit.f, fit.e)
            qmin, where = quadratic_box_min(fit.beta, self.box_lw, self.box_pitch)
            if qmin >= -1e-7 * _bracket_scale(fit.beta, self.box_lw, self.box_pitch):
                break
        if fit.active_points.size == 0 and qmin <= 1e-6 * _bracket_scale(fit.beta, self.box_lw,
                                                                         self.box_pitch):
            # The minimum sits between grid points, on the last cutting plane.
            fit.active_points = np.atleast_2d(where)
        return fit


def _bracket_scale(beta, box_lw, box_pitch) -> float:
    corners = np.array([(a, b) for a in box_lw for b in box_pitch])
    terms = _DRAG_TERMS if beta.size == 6 else _LINEAR_TERMS
    return max(float(np.max(np.abs(design_matrix(corners[:, 0], corners[:, 1], terms) @ beta))), 1e-300)


def quadratic_box_min(beta, box_lw, box_pitch) -> tuple[float, np.ndarray]:
    """Exact minimum of the drag bracket of eq. 20 over a (leeway, pitch) rectangle.

    Parameters
    ----------
    beta : ndarray, shape (6,)
        ``AD0, dAD_dLW, dAD_dpitch, d2AD_dLW2, d2AD_dpitch2, d2AD_dLWdpitch``.
    box_lw, box_pitch : (float, float)
        The rectangle, deg.

    Returns
    -------
    (float, ndarray)
        The minimum (m^2) and the point ``(leeway_deg, pitch_deg)`` where it is.
    """
    c0, c1, c2, c3, c4, c5 = (float(v) for v in beta)
    (x0, x1), (y0, y1) = box_lw, box_pitch
    cands = [(x, y) for x in (x0, x1) for y in (y0, y1)]
    # Stationary points of the edges (1-D quadratics) and of the interior.
    for y in (y0, y1):
        if c3 > 0:
            cands.append((-(c1 + c5 * y) / (2 * c3), y))
    for x in (x0, x1):
        if c4 > 0:
            cands.append((x, -(c2 + c5 * x) / (2 * c4)))
    det = 4 * c3 * c4 - c5 * c5
    if det > 0 and c3 > 0:
        cands.append(((-2 * c4 * c1 + c5 * c2) / det, (-2 * c3 * c2 + c5 * c1) / det))
    best, point = math.inf, np.array([x0, y0])
    for x, y in cands:
        if x0 - 1e-12 <= x <= x1 + 1e-12 and y0 - 1e-12 <= y <= y1 + 1e-12:
            x, y = min(max(x, x0), x1), min(max(y, y0), y1)
            v = c0 + c1 * x + c2 * y + c3 * x * x + c4 * y * y + c5 * x * y
            if v < best:
                best, point = v, np.array([x, y])
    return best, point


# --------------------------------------------------------------------------- #
# Identifiability
# --------------------------------------------------------------------------- #
def _levels(values: np.ndarray) -> np.ndarray:
    """Distinct values, merged within 1e-9 of the range (CSV rounding)."""
    v = np.sort(np.asarray(values, dtype=float))
    tol = 1e-9 * max(1.0, float(np.ptp(v)) if v.size else 1.0)
    return v[np.concatenate([[True], np.diff(v) > tol])] if v.size else v


def _check_identifiable(model: str, frame: pd.DataFrame, n_coef_max: int) -> None:
    n = len(frame)
    if n <= n_coef_max:
        raise errors.FitError(model, f"{n} converged case(s) for the {n_coef_max} coefficients of the "
                              f"drag regression (eq. 20); more cases than coefficients are needed "
                              f"to fit them and estimate their uncertainty")
    u = _levels(frame["u_mps"])
    if u.size < 2:
        raise errors.FitError(model, f"every case is at one speed ({u[0]:g} m/s): the speed exponents "
                              f"l_u, s_u, d_u of eq. 18-20 cannot be determined; run at least two speeds")
    fly = _levels(frame["fly_mm"])
    if fly.size < 2:
        raise errors.FitError(model, f"every case is at one fly height ({fly[0]:g} mm): the fly-height "
                              f"factors l_f, s_f, d_f of eq. 18-20 cannot be determined; run at least "
                              f"two fly heights")
    for col, what in (("leeway_deg", "leeway"), ("pitch_deg", "pitch")):
        lv = _levels(frame[col])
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
    X = design_matrix(lw, pt, _DRAG_TERMS)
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
    levels = [_levels(points[:, j]).size for j in range(points.shape[1])]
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
def _t975(dof: int) -> float:
    from scipy.stats import t

    return float(t.ppf(0.975, dof))


def _finite(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _uncertainty(model, prob: _Problem, fit: _Fit, names):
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


def _studentized(residual, hat, s2, dof) -> np.ndarray:
    one_h = np.clip(1.0 - hat, 1e-12, None)
    r = residual / np.sqrt(max(s2, 1e-300) * one_h)
    if dof <= 1:
        return r
    # External (deleted-case) studentization: the suspect case does not
    # inflate the variance it is judged against.
    inside = np.clip(dof - r * r, 1e-12, None)
    return r * np.sqrt((dof - 1) / inside)


def _cross_validate(prob: _Problem, fit: _Fit, n: int, folds: int):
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
        levels = _levels(x)
        if levels.size <= TREND_BINS:
            group = np.abs(x[:, None] - levels[None, :]).argmin(axis=1)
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


# --------------------------------------------------------------------------- #
# The stage
# --------------------------------------------------------------------------- #
def force_areas(frame: pd.DataFrame, rho_water_kgm3: float) -> dict:
    """Force areas ``A = F / (0.5 rho u^2)`` of eq. 17, m^2, keyed ``al_m2, ad_m2, as_m2``."""
    q = 0.5 * float(rho_water_kgm3) * frame["u_mps"].to_numpy(float) ** 2
    return {qt.key: frame[qt.column].to_numpy(float) / q for qt in QUANTITIES}


def fit_foil(table: records.Table, config: records.FoilConfig, boat: records.BoatConfig,
             exclusions: tuple = (), *, cv_folds: int = CV_FOLDS) -> records.StageOutput:
    """Fit the force-area regressions of one foil (seed 000 eq. 17-20).

    Parameters
    ----------
    table : records.Table
        The foil's CFD matrix in canonical columns: ``case_id``, ``u_mps``
        (m/s), ``leeway_deg``, ``pitch_deg`` (deg), ``fly_mm`` (mm), ``lift_n``,
        ``drag_n``, ``side_n`` (N, foil DLS axes); optional ``heel_deg``.
        Unconverged cases are already removed.
    config : records.FoilConfig
        The foil's name and file.
    boat : records.BoatConfig
        ``rho_water_kgm3`` (kg/m^3) forms the force areas (eq. 17).
    exclusions : tuple of records.Exclusion
        Cases ingest left out (e.g. unconverged), reported in the QA document.
    cv_folds : int
        Folds of the cross validation (0 skips it; the coefficients do not
        depend on it).

    Returns
    -------
    records.StageOutput
        ``models["foil/<name>"]`` for :class:`coefpack.pipeline.pack.models.foil.FoilModel`
        and ``qa["foil/<name>"]`` for the report.

    Raises
    ------
    errors.DataError
        A required column is missing or a speed is not positive (file, line, column).
    errors.FitError
        The matrix cannot determine the coefficients (too few cases, a single
        speed or fly height, pitch and leeway varied together, a rank-deficient
        design), or the iteration does not converge.
    """
    # The linear algebra is small (at most a few hundred unknowns): BLAS
    # threads only contend for the cores (up to ten times slower on a busy
    # machine), and one thread gives the same bits whatever the core count.
    with threadpool_limits(limits=1, user_api="blas"):
        return _fit_foil(table, config, boat, exclusions, cv_folds)


def _fit_foil(table: records.Table, config: records.FoilConfig, boat: records.BoatConfig,
              exclusions: tuple, cv_folds: int) -> records.StageOutput:
    model = f"foil/{config.name}"
    frame = table.frame.reset_index(drop=True)
    missing = [c for c in REQUIRED if c not in frame.columns]
    if missing:
        raise errors.DataError(table.path, f"missing column(s) {', '.join(missing)} for the foil "
                               f"regression", column=missing[0])
    u = frame["u_mps"].to_numpy(float)
    bad = np.flatnonzero(~(u > 0))
    if bad.size:
        row = int(bad[0])
        raise errors.DataError(table.path, f"speed must be positive (got {u[row]:g} m/s, case "
                               f"'{frame['case_id'].iloc[row]}'; {bad.size} such row(s)): force "
                               f"areas divide by u^2 and eq. 18-20 raise u to a power",
                               line=table.line_of(row), column="u_mps")
    _check_identifiable(model, frame, len(_DRAG_TERMS) + 2)

    lw = frame["leeway_deg"].to_numpy(float)
    pt = frame["pitch_deg"].to_numpy(float)
    fly = frame["fly_mm"].to_numpy(float)
    box = np.array([[frame[c].min(), frame[c].max()] for c in INPUTS], dtype=float)
    validity, hull_fraction = data_hull(frame[list(INPUTS)].to_numpy(float), box)
    areas = force_areas(frame, boat.rho_water_kgm3)
    case_ids = [str(c) for c in frame["case_id"]]
    lines = [int(x) for x in np.asarray(table.lines)]
    n = len(frame)

    coefficients, quantities, outliers, qa_cases, trends, notes = {}, {}, [], {}, {}, []
    for qt in QUANTITIES:
        X = design_matrix(lw, pt, qt.terms)
        prob = _Problem(areas[qt.key], X, fly, u, qt, tuple(box[1]), tuple(box[2]), tuple(box[3]))
        names = list(qt.bracket) + [qt.fly_name, qt.speed_name]
        try:
            fit = prob.fit()
            lm, p_value = heteroscedasticity_test(fit.residual, prob.y - fit.residual)
            relative = p_value < HETERO_P
            var_a = var_b = None
            # Variance growing with the area: weighted least squares, weights
            # from the residuals of the fit before (two reweighting passes).
            for _ in range(IRLS_PASSES if relative else 0):
                prob.sw, var_a, var_b = variance_weights(fit.residual, prob.y - fit.residual)
                fit = prob.fit(theta0=(fit.f, fit.e))
        except NotConverged as exc:
            raise errors.FitError(model, f"{exc}; the data do not pin the fly-height factor and "
                                  f"speed exponent of eq. {qt.equation}") from None
        cov, hat, s2, dof = _uncertainty(model, prob, fit, names)
        stud = _studentized(prob.sw * fit.residual, hat, s2, dof)
        tq = _t975(dof)
        est = np.concatenate([fit.beta, [fit.f, fit.e]])
        se = np.sqrt(np.clip(np.diag(cov), 0.0, None))

        active_terms = np.zeros(len(qt.bracket), dtype=bool)
        constraints = []
        for pnt in fit.active_points:
            row = design_matrix(pnt[:1], pnt[1:], qt.terms)[0]
            active_terms |= np.abs(row) > 0
            constraints.append({"kind": "drag-bracket-nonnegative", "active": True,
                                "leeway_deg": float(pnt[0]), "pitch_deg": float(pnt[1])})
        f_bounds = (prob.f_lower, prob.f_upper)
        constraints.append({"kind": "fly-factor-nonnegative", "active": bool(fit.f_active),
                            "coefficient": qt.fly_name,
                            "lower": _finite(f_bounds[0]), "upper": _finite(f_bounds[1])})
        if qt.nonnegative and not fit.active_points.size:
            constraints.append({"kind": "drag-bracket-nonnegative", "active": False})

        for i, name in enumerate(names):
            lo, hi = est[i] - tq * se[i], est[i] + tq * se[i]
            active = bool(active_terms[i]) if i < len(qt.bracket) else (
                bool(fit.f_active) if name == qt.fly_name else False)
            if name == qt.fly_name and fit.f_active:
                # Truncate the linearized interval to the feasible side of the bound.
                lo, hi = max(lo, f_bounds[0]), min(hi, f_bounds[1])
            unit = _TERM_UNITS[qt.terms[i]] if i < len(qt.bracket) else "1"
            coefficients[name] = {"estimate": float(est[i]), "stderr": float(se[i]),
                                  "ci95_low": float(lo), "ci95_high": float(hi),
                                  "bound_active": active, "unit": unit, "quantity": qt.key}
        if fit.f_active:
            notes.append(f"{model}: {qt.fly_name} is held at its bound {fit.f:g} (fly factor "
                         f"1 - {qt.fly_name} fly/1000 = 0 at a validity edge)")
        if fit.active_points.size:
            notes.append(f"{model}: drag non-negativity is active at (leeway, pitch) = "
                         + "; ".join(f"({a:g}, {b:g}) deg" for a, b in fit.active_points))

        y = areas[qt.key]
        rss = float(fit.residual @ fit.residual)
        tss = float(np.sum((y - y.mean()) ** 2))
        cv_rmse, k, cv_note = _cross_validate(prob, fit, n, cv_folds)
        if cv_note:
            notes.append(f"{model}: {qt.key} cross validation skipped: {cv_note}")
        stats = {"n_cases": n, "n_coefficients": len(names), "dof": int(dof),
                 "r2": float(1.0 - rss / tss) if tss > 0 else 0.0,
                 "rmse_m2": float(math.sqrt(rss / n)), "residual_std_m2": float(math.sqrt(rss / dof)),
                 "max_abs_error_m2": float(np.max(np.abs(fit.residual))),
                 "cv_rmse_m2": cv_rmse, "cv_folds": int(k), "t975": tq,
                 "error_model": {
                     "kind": "relative" if relative else "absolute",
                     "variance": ("a^2 + (b * area)^2, scaled by residual_scale^2" if relative
                                  else "constant, residual_scale^2"),
                     "a_m2": var_a, "b": var_b, "residual_scale": float(math.sqrt(s2)),
                     "breusch_pagan_lm": float(lm), "breusch_pagan_p": float(p_value),
                     "switch_below_p": HETERO_P},
                 "optimizer": {"method": "variable projection (scipy least_squares, trf)",
                               "converged": True, "evaluations": fit.nfev}}
        quantities[qt.key] = {
            "equation": qt.equation, "force_column": qt.column,
            "bracket": [{"coefficient": nm, "leeway_power": a, "pitch_power": b}
                        for nm, (a, b) in zip(qt.bracket, qt.terms)],
            "fly_coefficient": qt.fly_name, "speed_exponent": qt.speed_name,
            "covariance_order": names, "covariance": cov.tolist(),
            "fit": stats, "constraints": constraints,
        }
        for i in np.flatnonzero(np.abs(stud) > OUTLIER_T):
            outliers.append({"case_id": case_ids[i], "line": lines[i], "quantity": qt.key,
                             "studentized_residual": float(stud[i]),
                             "residual_m2": float(fit.residual[i]),
                             "reason": f"externally studentized residual {stud[i]:+.2f} of "
                                       f"{qt.key} beyond +-{OUTLIER_T:g} (measured "
                                       f"{y[i]:.6g} m^2, fitted {y[i] - fit.residual[i]:.6g} m^2)"})
        qa_cases[qt.key] = y.tolist()
        qa_cases[qt.key + "_fit"] = (y - fit.residual).tolist()
        qa_cases[qt.key + "_residual"] = fit.residual.tolist()
        trends[qt.key] = residual_trends(fit.residual, frame, math.sqrt(s2), prob.sw)
        for inp, rows in trends[qt.key].items():
            worst = max(rows, key=lambda r: abs(r["t"]))
            if abs(worst["t"]) > TREND_T:
                notes.append(f"{model}: {qt.key} residuals trend with {inp}: mean "
                             f"{worst['mean_residual_m2']:+.3g} m^2 over the {worst['n']} cases at "
                             f"{inp} = {worst['level']:g} ({worst['t']:+.1f} standard errors); "
                             f"eq. {qt.equation} may miss a term in {inp}")
        qa_cases[qt.key + "_studentized"] = stud.tolist()

    if outliers:
        notes.append(f"{model}: {len(outliers)} studentized residual(s) beyond {OUTLIER_T:g}: "
                     + ", ".join(f"{o['case_id']} (line {o['line']}, {o['quantity']})"
                                 for o in outliers[:10]) + (" ..." if len(outliers) > 10 else ""))
    if "heel_deg" in frame.columns and _levels(frame["heel_deg"]).size > 1:
        notes.append(f"{model}: heel_deg varies in {table.path} but is not an input of "
                     f"eq. 18-20; its effect is left in the residuals")

    units = {"u_mps": "m/s", "leeway_deg": "deg", "pitch_deg": "deg", "fly_mm": "mm",
             "al_m2": "m^2", "ad_m2": "m^2", "as_m2": "m^2"}
    doc = {
        "kind": "foil", "name": config.name, "form": "seed000-eq18-20", "version": 1,
        "units": units, "validity": validity.to_dict(),
        "reference": {"u_ref_mps": U_REF_MPS, "fly_ref_mm": FLY_REF_MM,
                      "rho_water_kgm3": float(boat.rho_water_kgm3)},
        "axes": ("foil DLS axes: al_m2 = L (for semi-L daggerboards and T-rudders the horizontal "
                 "side force of the vertical part, mostly leeway-driven), as_m2 = S (the spanwise "
                 "force: the vertical lift of the horizontal tip, mostly pitch-driven), ad_m2 = D; "
                 "force = 0.5 rho_water u^2 A"),
        "quantities": quantities, "coefficients": coefficients,
    }
    qa = {
        "kind": "foil-qa", "name": config.name, "path": table.path, "n_cases": n,
        "validity": validity.to_dict(), "validity_hull_volume_fraction": hull_fraction,
        "coefficients": coefficients,
        "fit": {k: v["fit"] for k, v in quantities.items()},
        "constraints": {k: v["constraints"] for k, v in quantities.items()},
        "outliers": outliers, "outlier_threshold": OUTLIER_T,
        "residuals_by_input": trends, "trend_threshold_t": TREND_T,
        "exclusions": [{"path": e.path, "line": int(e.line), "case_id": str(e.case_id),
                        "reason": str(e.reason)} for e in exclusions],
        "cases": {"case_id": case_ids, "line": lines, **{c: frame[c].astype(float).tolist()
                                                        for c in INPUTS}, **qa_cases},
        "notes": notes,
    }
    return records.StageOutput(models={model: doc}, qa={model: qa}, notes=tuple(notes))
