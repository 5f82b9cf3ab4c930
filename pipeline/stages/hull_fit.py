"""The hull surface estimator: a shape-constrained penalized bicubic spline (seed 000 sec. 7).

The surface is ``q(u, w)``, the log drag area ``q = ln(R / (0.5 rho u^2))``
over speed ``u`` (m/s) and ``w = ln V`` (``docs/foils-hull.md`` says why this
normalization). It is a tensor cubic B-spline with a *simple* knot at every
data level (C2 everywhere) whose coefficients ``c`` minimize

    ||B c - y||^2 + lam * c^T P(a) c                                      (1)

``P(a)`` is the thin-plate bending energy ``iint a q_uu^2 + 2 q_uw^2 +
q_ww^2 / a`` on the unit-scaled box, ``a`` its aspect: the wave hump bends
the surface in speed while buoyancy enters through power laws, so the data
choose how much more a curvature in one direction costs than in the other
(``a`` is a stretch of the ``w`` axis by ``a^(-1/2)``; Wahba, G., "Spline Models for Observational Data",
SIAM 1990, eq. 2.4.2 in two dimensions; Eilers, P. H. C. and Marx, B. D.,
"Flexible smoothing with B-splines and penalties", Statistical Science 11,
1996, for penalized B-splines). ``lam = 0`` is the limit: the least-energy
*interpolant* of the data (cell means where cases repeat). Its null space is
``a + b u + c w``, so heavy smoothing tends to a power law in speed and
buoyancy rather than to a constant.

Shape constraints from physics, as sufficient linear conditions on ``c``
(B-spline bases are non-negative and sum to one, so a bound on the
coefficients of a derivative bounds the derivative everywhere in the box):

* resistance > 0: automatic (``R = 0.5 rho u^2 exp(q)``);
* increasing in buoyancy: ``c[k, l+1] >= c[k, l]`` (``dq/dw >= 0``);
* increasing in speed: ``dR/du = R (2/u + dq/du) > 0`` holds when
  ``dq/du >= -2/u``; on the support ``[a, b]`` of a basis function of
  ``dq/du`` ``-2/b`` bounds ``-2/u`` from above, so its coefficient is held
  ``>= -2/b`` (on refined knots, :func:`shape_constraints`).

When the unconstrained solution of (1) already meets them no constraint is
used; otherwise the quadratic programme is solved with cvxpy (Clarabel).

Prediction uncertainty is the Bayesian posterior of the spline (Wahba, G.,
"Bayesian 'confidence intervals' for the cross-validated smoothing spline",
J. R. Statist. Soc. B 45, 1983, eq. 1.5): ``Cov c = s2 (B^T B + lam P)^-1``
with the noise variance ``s2``; for the interpolant, the limit with the
process scale ``tau2 = c^T P c / (n - 3)`` (the REML scale of the partially
improper prior, Wahba 1990 sec. 4.8):
``Cov c = tau2 Z (Z^T P Z)^-1 Z^T`` with ``Z`` spanning the coefficients the
data do not fix. Both ignore the shape constraints (they can only narrow the
band), so the stated std is conservative where a constraint is active.

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

DEGREE = 3
# Penalty weights tried by the cross-validation, relative to trace(B^T B) / trace(P(a));
# 0 is the interpolant. Aspects a of the energy: speed curvature costs a times buoyancy's.
RELATIVE_LAMBDAS = (0.0,) + tuple(float(x) for x in np.logspace(-4, 2.5, 14))
ASPECTS = (1.0 / 16.0, 0.25, 1.0, 4.0)
MIN_RESIDUAL_DOF, MIN_RESIDUAL_FRACTION = 2.0, 0.1   # smoothing fits keep this much to estimate noise
_FEAS_TOL = 1e-9


class InfeasibleError(ValueError):
    """No spline of this kind meets the data and the shape constraints together."""


def cubic_knots(levels: np.ndarray) -> np.ndarray:
    """Clamped cubic knot vector with a simple knot at every interior level (C2)."""
    levels = np.asarray(levels, dtype=float)
    return np.concatenate([np.repeat(levels[0], DEGREE + 1), levels[1:-1], np.repeat(levels[-1], DEGREE + 1)])


def basis(knots: np.ndarray, x: np.ndarray, nu: int = 0) -> np.ndarray:
    """Values (``nu``-th derivative) of every basis function at ``x``, shape (len(x), n_basis)."""
    from scipy.interpolate import BSpline

    n = knots.size - DEGREE - 1
    x = np.clip(np.asarray(x, dtype=float), knots[0], knots[-1])
    return np.nan_to_num(BSpline(knots, np.eye(n), DEGREE, extrapolate=False).derivative(nu)(x)
                         if nu else BSpline(knots, np.eye(n), DEGREE, extrapolate=False)(x))


def gram(knots: np.ndarray, nu: int) -> np.ndarray:
    """``int N_a^(nu) N_b^(nu) dx`` over the knot range, exact by Gauss-Legendre."""
    xg, wg = np.polynomial.legendre.leggauss(DEGREE + 1)
    breaks = np.unique(knots)
    n = knots.size - DEGREE - 1
    G = np.zeros((n, n))
    for a, b in zip(breaks[:-1], breaks[1:]):
        B = basis(knots, 0.5 * (b - a) * xg + 0.5 * (a + b), nu)
        G += (B * (0.5 * (b - a) * wg)[:, None]).T @ B
    return G


def bending_energy(tu: np.ndarray, tw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The three terms ``(E_uu, 2 E_uw, E_ww)`` of the thin-plate energy on the unit-scaled box."""
    # Scaling each axis to [0, 1] makes the balance of speed and buoyancy curvature unit-free.
    lu, lw = float(tu[-1] - tu[0]), float(tw[-1] - tw[0])
    Gu = [gram(tu, k) for k in (0, 1, 2)]
    Gw = [gram(tw, k) for k in (0, 1, 2)]
    terms = (np.kron(Gu[2] * lu ** 3, Gw[0] / lw), 2.0 * np.kron(Gu[1] * lu, Gw[1] * lw),
             np.kron(Gu[0] / lu, Gw[2] * lw ** 3))
    return tuple(0.5 * (t + t.T) for t in terms)


def refine(knots: np.ndarray, *, degree: int, parts: int) -> tuple[np.ndarray, np.ndarray]:
    """Knots with ``parts - 1`` knots inserted in every interval and the map ``T`` of the
    coefficients (refined = ``T @`` original; exact: the refined space contains the original)."""
    from scipy.interpolate import BSpline

    breaks = np.unique(knots)
    t = np.arange(1, parts) / parts
    inner = (breaks[:-1, None] + np.diff(breaks)[:, None] * t[None, :]).ravel()
    fine = np.sort(np.concatenate([knots, inner]))
    x = np.sort(np.concatenate([breaks, (breaks[:-1, None] + np.diff(breaks)[:, None]
                                         * (np.arange(1, 4 * parts) / (4 * parts))[None, :]).ravel()]))

    def design(k):
        return np.nan_to_num(BSpline(k, np.eye(k.size - degree - 1), degree, extrapolate=False)(x))

    T = np.linalg.lstsq(design(fine), design(knots), rcond=None)[0]
    # T is banded (B-splines are local); rounding leaves 1e-17 elsewhere, which would make the
    # constraint matrix dense and the QP an order of magnitude slower.
    T[np.abs(T) < 1e-12 * np.max(np.abs(T))] = 0.0
    return fine, T


def shape_constraints(tu: np.ndarray, tw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(G, h)`` with ``G c >= h`` sufficient for dq/dw >= 0 and dq/du >= -2/u (module doc).

    The speed condition holds the coefficients of ``dq/du`` on refined knots
    (about 24 intervals in speed, 6 in buoyancy): the bound ``-2/b`` at the
    right end ``b`` of a support is then close to ``-2/u`` everywhere on it,
    so the sufficient condition costs little of the physically allowed fall
    of the drag area past a wave hump.
    """
    nu_, nw_ = tu.size - DEGREE - 1, tw.size - DEGREE - 1
    idx = np.arange(nu_ * nw_).reshape(nu_, nw_)
    rows = []
    for k in range(nu_):
        for l in range(nw_ - 1):
            r = np.zeros(nu_ * nw_)
            r[idx[k, l + 1]], r[idx[k, l]] = 1.0, -1.0
            rows.append(r)
    G_w = np.array(rows)
    # d/du maps the cubic coefficients in u to those of a quadratic spline on tu[1:-1].
    D = np.zeros((nu_ - 1, nu_))
    for k in range(nu_ - 1):
        scale = DEGREE / (tu[k + DEGREE + 1] - tu[k + 1])
        D[k, k + 1], D[k, k] = scale, -scale
    n_u, n_w = np.unique(tu).size - 1, np.unique(tw).size - 1
    su, Tu = refine(tu[1:-1], degree=DEGREE - 1, parts=max(2, -(-24 // n_u)))
    _, Tw = refine(tw, degree=DEGREE, parts=max(1, -(-6 // n_w)))
    G_u = np.kron(Tu @ D, Tw)
    # -2/u is largest at the right end of each refined support: the bound must hold there.
    right = su[DEGREE:DEGREE + Tu.shape[0]]
    h_u = np.repeat(-2.0 / right, Tw.shape[0])
    return np.vstack([G_w, G_u]), np.concatenate([np.zeros(G_w.shape[0]), h_u])


class Penalty(NamedTuple):
    """One candidate of (1): aspect ``a`` and absolute weight ``lam`` (0: interpolant)."""

    aspect: float
    lam: float
    lam_relative: float


@dataclass
class SplineFit:
    """One fitted surface: coefficients (flat), whether constraints were active, its smoother."""

    coef: np.ndarray
    n_active: int
    edf: float                 # trace of the hat matrix (n for the interpolant)
    rss: float
    cov_unit: np.ndarray       # Cov c / s2 (smoothing) or Cov c / tau2 (interpolant)
    scale2: float              # s2 or tau2: variance scale of cov_unit
    interpolant: bool


class HullSpline:
    """Shape-constrained penalized tensor spline on fixed knots (one interface for every fold).

    Parameters
    ----------
    u_levels, w_levels : ndarray
        Speed (m/s) and ``ln V`` levels of the whole data set; the knots stay
        the same when a fold leaves a level out, so a held-out level is
        predicted by the penalty's continuation, as the surface would be asked.
    """

    def __init__(self, *, u_levels: np.ndarray, w_levels: np.ndarray):
        self.tu, self.tw = cubic_knots(u_levels), cubic_knots(w_levels)
        self.shape = (self.tu.size - DEGREE - 1, self.tw.size - DEGREE - 1)
        self.energy_terms = bending_energy(self.tu, self.tw)
        self.G, self.h = shape_constraints(self.tu, self.tw)
        self._problems: dict = {}

    def energy(self, aspect: float) -> np.ndarray:
        """``P(a)`` of (1)."""
        e_uu, e_uw, e_ww = self.energy_terms
        return aspect * e_uu + e_uw + e_ww / aspect

    def penalties(self, B: np.ndarray) -> list:
        """Candidate :class:`Penalty` s (aspects x relative weights), weights scaled to ``B``.

        A smoothing candidate must leave ``max(2, n / 10)`` residual degrees of
        freedom on the whole data (``n - edf``; at most half of the ``n - 3``
        the penalty's null space leaves, for tiny grids): a near-interpolant has no
        noise estimate and no band, and is neither of the two things to choose
        between. The interpolant itself (``lam = 0``) is always a candidate.
        """
        n = B.shape[0]
        min_dof = min(max(MIN_RESIDUAL_DOF, MIN_RESIDUAL_FRACTION * n), 0.5 * (n - 3))
        BtB = B.T @ B
        out = []
        for a in ASPECTS:
            P = self.energy(a)
            scale = float(np.trace(BtB) / np.trace(P))
            for r in RELATIVE_LAMBDAS:
                if r > 0.0:
                    edf = float(np.trace(np.linalg.solve(BtB + r * scale * P, BtB)))
                    if n - edf < min_dof:
                        continue
                out.append(Penalty(a, r * scale, r))
        return out

    def design(self, u: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Rows ``kron(N(u_i), M(w_i))``, shape (n, n_coef)."""
        Bu, Bw = basis(self.tu, u), basis(self.tw, w)
        return np.einsum("ik,il->ikl", Bu, Bw).reshape(len(u), -1)

    def fit(self, *, B: np.ndarray, y: np.ndarray, cells: np.ndarray, penalty: Penalty) -> SplineFit:
        """Fit (1) with ``penalty`` (lam 0: interpolant of the cell means); raises InfeasibleError."""
        P = self.energy(penalty.aspect)
        if penalty.lam == 0.0:
            return self._interpolant(B, y, cells, P, penalty.aspect)
        A = B.T @ B + penalty.lam * P
        c = np.linalg.solve(A, B.T @ y)
        n_active = 0
        if np.min(self.G @ c - self.h) < -_FEAS_TOL:
            c, n_active = self._qp(B, y, penalty, P)
        Ainv = np.linalg.inv(A)
        edf = float(np.einsum("ij,ji->", B @ Ainv, B.T))
        r = B @ c - y
        # Residual noise estimate (Wahba 1983 eq. 3.2); the caller may replace it by replicates.
        s2 = float(r @ r) / max(B.shape[0] - edf, 1.0)
        return SplineFit(c, n_active, edf, float(r @ r), 0.5 * (Ainv + Ainv.T), s2, False)

    def _interpolant(self, B, y, cells, P, aspect):
        _, first, inverse = np.unique(cells, return_index=True, return_inverse=True)
        Bc = B[first]
        yc = np.bincount(inverse, weights=y) / np.bincount(inverse)
        n, m = P.shape[0], Bc.shape[0]
        K = np.block([[2.0 * P, Bc.T], [Bc, np.zeros((m, m))]])
        c = np.linalg.lstsq(K, np.concatenate([np.zeros(n), yc]), rcond=None)[0][:n]
        n_active = 0
        if np.min(self.G @ c - self.h) < -_FEAS_TOL:
            c, n_active = self._qp(Bc, yc, Penalty(aspect, 0.0, 0.0), P)
        # Coefficient directions the data do not fix: null space of Bc.
        _, s, vt = np.linalg.svd(Bc)
        Z = vt[int(np.sum(s > 1e-10 * s[0])):].T
        cov = Z @ np.linalg.solve(Z.T @ P @ Z, Z.T)
        tau2 = float(c @ P @ c) / max(m - 3, 1)
        r = B @ c - y
        return SplineFit(c, n_active, float(m), float(r @ r), 0.5 * (cov + cov.T), tau2, True)

    def _qp(self, B, y, penalty, P):
        """Solve (1) under ``G c >= h`` (lam = 0: least energy through the data) with cvxpy."""
        import cvxpy as cp

        # One compiled problem per data set, the penalty a parameter: the grouped CV
        # re-solves each fold for every penalty, and compiling dominates a solve.
        interpolate = penalty.lam == 0.0
        key = (hashlib.sha256(B.tobytes() + y.tobytes()).hexdigest(), penalty.aspect, interpolate)
        if key not in self._problems:
            ys = max(float(np.max(np.abs(y))), 1.0)
            x, weight = cp.Variable(P.shape[0]), cp.Parameter(nonneg=True)
            # P is PSD by construction; psd_wrap skips cvxpy's eigenvalue check.
            energy = cp.quad_form(x, cp.psd_wrap(P))
            cons = [self.G @ x >= self.h / ys]
            if interpolate:
                prob = cp.Problem(cp.Minimize(energy), cons + [B @ x == y / ys])
            else:
                prob = cp.Problem(cp.Minimize(cp.sum_squares(B @ x - y / ys) + weight * energy), cons)
            self._problems[key] = (prob, x, weight, ys)
        prob, x, weight, ys = self._problems[key]
        weight.value = penalty.lam
        prob.solve(solver=cp.CLARABEL)
        if x.value is None or prob.status not in ("optimal", "optimal_inaccurate"):
            raise InfeasibleError(f"no spline meets the data and the shape constraints ({prob.status})")
        c = np.asarray(x.value, dtype=float) * ys
        slack = self.G @ c - self.h
        return c, int(np.sum(slack <= 1e-7 * max(1.0, float(np.max(np.abs(self.h))))))

    def predict(self, fit: SplineFit, B: np.ndarray, *, noise_var: float):
        """Mean and std of a new measurement of ``q`` at design rows ``B`` (noise variance ``noise_var``)."""
        var = coefficient_scale(fit, noise_var) * np.einsum("ij,jk,ik->i", B, fit.cov_unit, B)
        return B @ fit.coef, np.sqrt(np.maximum(var, 0.0) + noise_var)


def coefficient_scale(fit: SplineFit, noise_var: float) -> float:
    """The factor of ``fit.cov_unit`` in ``Cov c``: the noise variance (smoothing), tau2 (interpolant)."""
    return fit.scale2 if fit.interpolant else noise_var


def replicate_variance(cells: np.ndarray, y: np.ndarray) -> tuple[float, int]:
    """Pooled within-cell variance of ``y`` over repeated cases and its degrees of freedom."""
    _, inverse, counts = np.unique(cells, return_inverse=True, return_counts=True)
    dof = int(y.size - counts.size)
    if dof <= 0:
        return 0.0, 0
    means = np.bincount(inverse, weights=y) / counts
    return float(np.sum((y - means[inverse]) ** 2) / dof), dof


def noise_variance(fit: SplineFit, cells: np.ndarray, y: np.ndarray) -> float:
    """Variance of one measurement of ``q``: replicates when they give 2+ dof, else the residuals."""
    s2_rep, dof = replicate_variance(cells, y)
    if dof >= 2:
        return s2_rep
    return 0.0 if fit.interpolant else fit.scale2


@dataclass
class Selection:
    """Outcome of :func:`select_penalty`."""

    penalties: list           # every Penalty tried
    scores: list              # CV mean squared error of q per penalty (inf: infeasible)
    index: int                # chosen entry
    folds: dict               # scheme -> list of fold records at the chosen lambda


def grouped_folds(groups: dict) -> list:
    """``(scheme, level, interior, held-out mask)`` for leave-one-level-out of every scheme.

    A fold is kept only when its training cases still hold two levels of every
    grouping: with one speed left the surface's trend in speed is unknown.
    """
    out = []
    for scheme, g in groups.items():
        n = int(g.max()) + 1
        for level in range(n):
            out_mask = g == level
            if all(np.unique(h[~out_mask]).size >= 2 for h in groups.values()):
                out.append((scheme, level, 0 < level < n - 1, out_mask))
    return out


def gcv_score(fit: SplineFit, n: int) -> float:
    """Generalized cross-validation ``n RSS / (n - edf)^2`` (Craven, P. and Wahba, G., "Smoothing
    noisy data with spline functions", Numer. Math. 31, 1979, eq. 1.7); inf for an interpolant."""
    return float("inf") if fit.interpolant or n - fit.edf < 0.5 else n * fit.rss / (n - fit.edf) ** 2


def select_penalty(model: HullSpline, *, B: np.ndarray, y: np.ndarray, cells: np.ndarray,
                   groups: dict) -> Selection:
    """Choose the penalty of (1) by grouped cross-validation, the way the surface is asked.

    Every level of every grouping (``groups``: scheme name -> level index per
    case, e.g. leave-one-speed-out and leave-one-load-out) is left out in
    turn and predicted from the rest. The score of a penalty is the mean over
    schemes of the mean squared held-out error of ``q`` at *interior* levels:
    the reader refuses points beyond the data, so end levels (extrapolation)
    are reported but do not choose. With no interior level every level counts;
    with no fold at all (two speeds and two loads) GCV chooses.
    """
    penalties = model.penalties(B)
    folds = grouped_folds(groups)
    if not folds:
        return _select_by_gcv(model, penalties, B=B, y=y, cells=cells)
    score_all = not any(interior for _, _, interior, _ in folds)
    per_lambda = []
    for penalty in penalties:
        records = []
        for scheme, level, interior, out in folds:
            train = ~out
            try:
                fit = model.fit(B=B[train], y=y[train], cells=cells[train], penalty=penalty)
            except InfeasibleError:
                records = None
                break
            mean, std = model.predict(fit, B[out], noise_var=noise_variance(fit, cells[train], y[train]))
            records.append({"scheme": scheme, "level": level, "interior": interior, "mask": out,
                            "q_pred": mean, "q_std": std})
        per_lambda.append(records)
    scores = []
    for records in per_lambda:
        if records is None:
            scores.append(float("inf"))
            continue
        by_scheme: dict = {}
        for rec in records:
            if score_all or rec["interior"]:
                by_scheme.setdefault(rec["scheme"], []).append((rec["q_pred"] - y[rec["mask"]]) ** 2)
        scores.append(float(np.mean([np.mean(np.concatenate(v)) for v in by_scheme.values()])))
    if not np.isfinite(np.min(scores)):
        raise InfeasibleError("no penalty gives a spline that meets the shape constraints in every fold")
    index = int(np.argmin(scores))
    chosen: dict = {}
    for rec in per_lambda[index]:
        chosen.setdefault(rec["scheme"], []).append(rec)
    return Selection(penalties, scores, index, chosen)


def _select_by_gcv(model: HullSpline, penalties: list, *, B, y, cells) -> Selection:
    scores = []
    for penalty in penalties:
        try:
            scores.append(gcv_score(model.fit(B=B, y=y, cells=cells, penalty=penalty), y.size))
        except InfeasibleError:
            scores.append(float("inf"))
    if not np.isfinite(np.min(scores)):
        raise InfeasibleError("no penalty gives a spline that meets the shape constraints")
    return Selection(penalties, scores, int(np.argmin(scores)), {})
