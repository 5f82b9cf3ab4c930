"""Variable projection for one force-area regression of eq. 18-20 (seed 000 sec. 6).

The method (variable projection after Golub & Pereyra 1973 with Kaufman's
Jacobian, the lifted linear start, the cvxpy QP that keeps the drag bracket
non-negative over the validity box, exact cutting planes) is described in
:mod:`coefpack.pipeline.stages.foils`, which composes it. Reference:
"VPP-driven sail and foil trim optimization for the Nacra 17 foiling
catamaran" (seed 000), eq. 17-20.

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

U_REF_MPS = 10.0       # eq. 18-20: (U / 10 m/s)
FLY_REF_MM = 1000.0    # eq. 18-20: fly / 1000 mm
INPUTS = ("u_mps", "leeway_deg", "pitch_deg", "fly_mm")

# Exponents (leeway, pitch) of the bracket terms, and their names.
LINEAR_TERMS = ((0, 0), (1, 0), (0, 1))
DRAG_TERMS = ((0, 0), (1, 0), (0, 1), (2, 0), (0, 2), (1, 1))


@dataclass(frozen=True)
class Quantity:
    key: str            # "al_m2"
    column: str         # "lift_n"
    equation: int
    bracket: tuple      # coefficient names, one per term
    terms: tuple        # (leeway power, pitch power) per term
    fly_name: str
    speed_name: str
    nonnegative: bool   # drag: bracket >= 0 over the validity box


QUANTITIES = (
    Quantity("al_m2", "lift_n", 18, ("AL0", "dAL_dLW", "dAL_dpitch"), LINEAR_TERMS,
              "l_f", "l_u", False),
    Quantity("as_m2", "side_n", 19, ("AS0", "dAS_dLW", "dAS_dpitch"), LINEAR_TERMS,
              "s_f", "s_u", False),
    Quantity("ad_m2", "drag_n", 20,
              ("AD0", "dAD_dLW", "dAD_dpitch", "d2AD_dLW2", "d2AD_dpitch2", "d2AD_dLWdpitch"),
              DRAG_TERMS, "d_f", "d_u", True),
)

TERM_UNITS = {(0, 0): "m^2", (1, 0): "m^2/deg", (0, 1): "m^2/deg", (2, 0): "m^2/deg^2",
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
class Fit:
    beta: np.ndarray
    f: float
    e: float
    residual: np.ndarray
    f_active: bool
    active_points: np.ndarray  # (k, 2) box points where the drag bracket is held at 0
    nfev: int = 0              # outer (variable-projection) evaluations of the last solve


class NotConverged(RuntimeError):
    """The outer iteration stopped without meeting its tolerances."""


class Problem:
    """Data and bounds of one force-area regression (eq. 18, 19 or 20)."""

    def __init__(self, y, X, fly_mm, u_mps, quantity: Quantity, box_lw, box_pitch, fly_range):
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
    def solve(self, idx=slice(None), theta0=None, points=None) -> Fit:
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
        return Fit(beta, f, e, y - self.predict(beta, f, e, idx), f_active, active, int(sol.nfev))

    @staticmethod
    def _interior(lo, hi):
        span = (hi - lo) if math.isfinite(hi - lo) else 1.0
        eps = 1e-9 * max(1.0, span)
        return (lo + eps if math.isfinite(lo) else -np.inf, hi - eps if math.isfinite(hi) else np.inf)

    def fit(self, idx=slice(None), theta0=None) -> Fit:
        """Unconstrained VP fit; adds the drag non-negativity QP only if it is violated."""
        fit = self.solve(idx, theta0)
        if not self.q.nonnegative:
            return fit
        qmin, where = quadratic_box_min(fit.beta, self.box_lw, self.box_pitch)
        if qmin >= -1e-9 * bracket_scale(fit.beta, self.box_lw, self.box_pitch):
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
            if qmin >= -1e-7 * bracket_scale(fit.beta, self.box_lw, self.box_pitch):
                break
        if fit.active_points.size == 0 and qmin <= 1e-6 * bracket_scale(fit.beta, self.box_lw,
                                                                         self.box_pitch):
            # The minimum sits between grid points, on the last cutting plane.
            fit.active_points = np.atleast_2d(where)
        return fit


def bracket_scale(beta, box_lw, box_pitch) -> float:
    corners = np.array([(a, b) for a in box_lw for b in box_pitch])
    terms = DRAG_TERMS if beta.size == 6 else LINEAR_TERMS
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
