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

Uncertainties come from the Jacobian ``J`` of the full model at the optimum
and the residual variance ``s^2 = RSS / (n - p)``: ``cov = s^2 (J^T J)^-1``,
95 % intervals with Student's t on ``n - p`` degrees of freedom. When a bound
is active the coefficient is flagged ``bound_active`` and its interval is
truncated to the feasible side (the linearized interval is then only
indicative). Studentized residuals are external (deleted) ones from the
Jacobian's hat matrix; cross validation is a seeded 10-fold refit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .. import errors, records
from ..pack import numerics

U_REF_MPS = 10.0       # eq. 18-20: (U / 10 m/s)
FLY_REF_MM = 1000.0    # eq. 18-20: fly / 1000 mm
CV_FOLDS = 10
CV_SEED = 20240417     # fixed: the pack must be byte-reproducible
OUTLIER_T = 3.0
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
        X, y, fly, lnu = self.X[idx], self.y[idx], self.fly[idx], self.lnu[idx]
        p = X.shape[1]
        best = (math.inf, 0.0, 0.0)
        # Exponents of force areas with speed are O(1); a scan of +-4 in steps
        # of 0.25 brackets every physically plausible value, and the VP
        # iteration then refines it (the scan is a start, not a tuning).
        for e in np.arange(-4.0, 4.0001, 0.25):
            s = np.exp(e * lnu)[:, None]
            A = np.hstack([s * X, -s * fly[:, None] * X])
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
        M = self.factor(f, e, idx)[:, None] * self.X[idx]
        beta, *_ = np.linalg.lstsq(M, self.y[idx], rcond=None)
        return beta, M

    def inner_qp(self, f, e, idx, points):
        """Bracket coefficients with the drag bracket >= 0 at ``points`` (cvxpy QP)."""
        import cvxpy as cp

        M = self.factor(f, e, idx)[:, None] * self.X[idx]
        y = self.y[idx]
        # Scale columns and data so the solver sees O(1) numbers (force areas
        # are 1e-3 m^2 and LW^2 terms 1e1 deg^2).
        cs = np.linalg.norm(M, axis=0)
        cs[cs == 0] = 1.0
        ys = max(float(np.linalg.norm(y)), 1e-300)
        Q, R = np.linalg.qr(M / cs)
        c = Q.T @ (y / ys)
        C = design_matrix(points[:, 0], points[:, 1], self.q.terms) / cs
        C = C / np.linalg.norm(C, axis=1, keepdims=True)
        z = cp.Variable(M.shape[1])
        prob = cp.Problem(cp.Minimize(cp.sum_squares(R @ z - c)), [C @ z >= 0])
        try:
            prob.solve(solver=cp.CLARABEL)
        except cp.SolverError:
            prob.solve(solver=cp.OSQP, eps_abs=1e-10, eps_rel=1e-10, max_iter=200000)
        if z.value is None:
            raise RuntimeError(f"constrained drag fit failed: {prob.status}")
        return np.asarray(z.value) * ys / cs, M

    # -- the outer (variable-projection) iteration --------------------------- #
    def solve(self, idx=slice(None), theta0=None, points=None) -> _Fit:
        from scipy.optimize import least_squares

        if theta0 is None:
            theta0 = self.start(idx)
        f_lo, f_hi = self.f_lower, self.f_upper
        f0 = float(np.clip(theta0[0], *self._interior(f_lo, f_hi)))
        x0 = np.array([f0, float(theta0[1])])
        lower, upper = np.array([f_lo, -np.inf]), np.array([f_hi, np.inf])
        y = self.y[idx]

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
                return y - self.predict(beta, th[0], th[1], idx)

            def jac(th):
                # Kaufman's approximation: -P_perp (dM/dtheta) beta.
                beta, Q = inner(th)
                D = self.jacobian(beta, th[0], th[1], idx)[:, -2:]
                return -(D - Q @ (Q.T @ D))

            sol = least_squares(resid, x0, jac=jac, bounds=(lower, upper), method="trf",
                                x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=500)
        else:
            def resid(th):
                beta, _ = self.inner_qp(th[0], th[1], idx, points)
                return y - self.predict(beta, th[0], th[1], idx)

            sol = least_squares(resid, x0, jac="2-point", bounds=(lower, upper), method="trf",
                                x_scale="jac", xtol=1e-10, ftol=1e-12, gtol=1e-10, max_nfev=300)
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
        return _Fit(beta, f, e, y - self.predict(beta, f, e, idx), f_active, active)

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
    J = prob.jacobian(fit.beta, fit.f, fit.e)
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
    rss = float(fit.residual @ fit.residual)
    dof = n - p
    s2 = rss / dof
    cov = s2 * (Vt.T / sv ** 2) @ Vt / np.outer(scale, scale)
    hat = np.sum(U ** 2, axis=1)
    return cov, hat, s2, dof


def _studentized(residual, hat, s2, dof) -> np.ndarray:
    one_h = np.clip(1.0 - hat, 1e-12, None)
    r = residual / np.sqrt(max(s2, 1e-300) * one_h)
    if dof <= 1:
        return r
    # External (deleted-case) studentization: the suspect case does not
    # inflate the variance it is judged against.
    inside = np.clip(dof - r * r, 1e-12, None)
    return r * np.sqrt((dof - 1) / inside)


def _cross_validate(prob: _Problem, fit: _Fit, n: int):
    """Seeded k-fold CV (k = min(10, n)): RMSE of held-out predictions, m^2."""
    k = min(CV_FOLDS, n)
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


# --------------------------------------------------------------------------- #
# The stage
# --------------------------------------------------------------------------- #
def force_areas(frame: pd.DataFrame, rho_water_kgm3: float) -> dict:
    """Force areas ``A = F / (0.5 rho u^2)`` of eq. 17, m^2, keyed ``al_m2, ad_m2, as_m2``."""
    q = 0.5 * float(rho_water_kgm3) * frame["u_mps"].to_numpy(float) ** 2
    return {qt.key: frame[qt.column].to_numpy(float) / q for qt in QUANTITIES}


def fit_foil(table: records.Table, config: records.FoilConfig, boat: records.BoatConfig,
             exclusions: tuple = ()) -> records.StageOutput:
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
        design).
    """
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
    validity = numerics.Validity(INPUTS, box[:, 0], box[:, 1])
    areas = force_areas(frame, boat.rho_water_kgm3)
    case_ids = [str(c) for c in frame["case_id"]]
    lines = [int(x) for x in np.asarray(table.lines)]
    n = len(frame)

    coefficients, quantities, outliers, qa_cases, notes = {}, {}, [], {}, []
    for qt in QUANTITIES:
        X = design_matrix(lw, pt, qt.terms)
        prob = _Problem(areas[qt.key], X, fly, u, qt, tuple(box[1]), tuple(box[2]), tuple(box[3]))
        names = list(qt.bracket) + [qt.fly_name, qt.speed_name]
        fit = prob.fit()
        cov, hat, s2, dof = _uncertainty(model, prob, fit, names)
        stud = _studentized(fit.residual, hat, s2, dof)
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
        cv_rmse, k, cv_note = _cross_validate(prob, fit, n)
        if cv_note:
            notes.append(f"{model}: {qt.key} cross validation skipped: {cv_note}")
        stats = {"n_cases": n, "n_coefficients": len(names), "dof": int(dof),
                 "r2": float(1.0 - rss / tss) if tss > 0 else 0.0,
                 "rmse_m2": float(math.sqrt(rss / n)), "residual_std_m2": float(math.sqrt(s2)),
                 "max_abs_error_m2": float(np.max(np.abs(fit.residual))),
                 "cv_rmse_m2": cv_rmse, "cv_folds": int(k), "t975": tq}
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
                             "residual_m2": float(fit.residual[i])})
        qa_cases[qt.key] = y.tolist()
        qa_cases[qt.key + "_fit"] = (y - fit.residual).tolist()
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
        "validity": validity.to_dict(), "coefficients": coefficients,
        "fit": {k: v["fit"] for k, v in quantities.items()},
        "constraints": {k: v["constraints"] for k, v in quantities.items()},
        "outliers": outliers, "outlier_threshold": OUTLIER_T,
        "exclusions": [{"path": e.path, "line": int(e.line), "case_id": str(e.case_id),
                        "reason": str(e.reason)} for e in exclusions],
        "cases": {"case_id": case_ids, "line": lines, **{c: frame[c].astype(float).tolist()
                                                        for c in INPUTS}, **qa_cases},
        "notes": notes,
    }
    return records.StageOutput(models={model: doc}, qa={model: qa}, notes=tuple(notes))
