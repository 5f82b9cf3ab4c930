"""Design criteria: how much a set of new runs shrinks a fitted model's uncertainty.

Every design here is the augmentation of an existing fit. A fitted model with
parameter covariance ``C = L L^T`` gains from a new run at ``x`` (noise
``sigma(x)``) the information ``h h^T``, ``h = J(x) / sigma(x)`` with ``J`` the
derivative of the prediction by the parameters. In whitened coordinates
``z = L^T h`` the covariance after runs with weights ``w`` is
``L M(w)^-1 L^T``, ``M(w) = I + sum_i w_i z_i z_i^T``, affine in ``w``. Two
criteria over it, both concave in the relaxation ``0 <= w <= 1, sum w = N``
(Boyd & Vandenberghe, "Convex Optimization", 2004, sec. 7.5: experiment
design), each a class of :data:`CRITERIA`:

* ``D`` (:class:`DCriterion`): ``sum_q log det M_q(w) / p_q``, the volume of the
  confidence ellipsoid of the coefficients, per quantity ``q`` weighed as a
  D-efficiency;
* ``A`` (:class:`ACriterion`): the variance of chosen linear functions of the
  parameters, ``tr(R_q M_q(w)^-1 R_q^T)`` with ``R_q = G_q L_q`` (``G_q`` their
  gradients: curve values at the angles the VPP uses, a slope, a VMG), as a
  fraction of its value before, averaged over ``q``: an A/c/I-optimal design,
  convex through cvxpy's ``matrix_frac``.

The relaxation is solved with cvxpy; its ``N`` largest weights are rounded to
a selection and improved by Fedorov exchanges on the exact criterion (Fedorov,
"Theory of Optimal Experiments", 1972). Baselines in the same units: ``N``
random candidates (mean over seeded draws) and ``N`` space-filling candidates
(greedy maximin over the candidates, the grid a planner would draw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import CoefpackError

RANDOM_DRAWS = 50      # random baselines averaged over this many seeded draws
RANDOM_SEED = 20261218
EXCHANGE_PASSES = 4


def _moment(z: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``M(w) = I + Z^T diag(w) Z``: the whitened information after the new runs."""
    return np.eye(z.shape[1]) + z.T @ (weights[:, None] * z)


def _indicator(n: int, selected) -> np.ndarray:
    w = np.zeros(n)
    w[np.asarray(selected, dtype=int)] = 1.0
    return w


@dataclass(frozen=True)
class DCriterion:
    """Whitened information of every candidate, per quantity: ``z`` rows of ``L^T J / sigma``."""

    quantities: tuple[str, ...]
    z: tuple[np.ndarray, ...]          # one (n_candidates, p_q) array per quantity
    label = "D: 1 - (det C_after / det C_before)^(1/p), per quantity and overall"

    @property
    def n_candidates(self) -> int:
        return self.z[0].shape[0]

    def criterion(self, weights: np.ndarray) -> float:
        """``Phi(w)``: the sum over quantities of ``log det(I + Z^T diag(w) Z) / p``."""
        return float(sum(np.linalg.slogdet(_moment(z, weights))[1] / z.shape[1] for z in self.z))

    def relaxation(self, w):
        """``Phi`` as a concave cvxpy expression of the weight variable ``w``."""
        import cvxpy as cp

        terms = []
        for z in self.z:
            m = np.eye(z.shape[1]) + z.T @ cp.multiply(w[:, None], z)
            terms.append(cp.log_det((m + m.T) / 2) / z.shape[1])
        return cp.sum(terms)

    def reduction(self, selected: np.ndarray) -> dict:
        """Predicted D-reduction ``1 - (det C_after / det C_before)^(1/p)`` per quantity and overall."""
        w = _indicator(self.n_candidates, selected)
        per, logdets, dims = {}, 0.0, 0
        for name, z in zip(self.quantities, self.z):
            logdet = np.linalg.slogdet(_moment(z, w))[1]
            per[name] = 1.0 - math.exp(-logdet / z.shape[1])
            logdets, dims = logdets + logdet, dims + z.shape[1]
        return {"overall": 1.0 - math.exp(-logdets / dims), "per_quantity": per}


@dataclass(frozen=True)
class ACriterion:
    """Variance of chosen functions of the parameters: ``tr(R M(w)^-1 R^T)`` per quantity.

    ``z`` as in :class:`DCriterion`; ``r`` holds per quantity the whitened
    gradients ``R = G L`` of the functions whose variance counts (rows), so
    that their summed variance before the new runs is ``|R|_F^2``. Averaged
    over the quantities as fractions left, or with ``pooled`` summed first
    (one target whose variance the quantities share: a VMG's, from the three
    force areas of a foil).
    """

    quantities: tuple[str, ...]
    z: tuple[np.ndarray, ...]
    r: tuple[np.ndarray, ...]          # one (n_functions, p_q) array per quantity
    pooled: bool = False

    @property
    def label(self) -> str:
        return ("A: 1 - var_after / var_before of the targets' summed variance (per quantity: its own share)"
                if self.pooled else
                "A: 1 - var_after / var_before of the target functions, per quantity; overall: their mean")

    @property
    def n_candidates(self) -> int:
        return self.z[0].shape[0]

    def variances(self, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per quantity the target variance before and after the runs: ``|R|_F^2`` and ``tr(R M^-1 R^T)``."""
        before = np.array([float(np.sum(r * r)) for r in self.r])
        after = np.array([float(np.sum(r.T * np.linalg.solve(_moment(z, weights), r.T)))
                          for z, r in zip(self.z, self.r)])
        return before, after

    def _left(self, weights: np.ndarray) -> tuple[np.ndarray, float]:
        before, after = self.variances(weights)
        per = np.where(before > 0, after / np.where(before > 0, before, 1.0), 1.0)
        overall = float(after.sum() / before.sum()) if self.pooled else float(np.mean(per))
        return per, overall

    def criterion(self, weights: np.ndarray) -> float:
        """Minus the fraction of the target variance left: larger is better, as for :class:`DCriterion`."""
        return -self._left(weights)[1]

    def relaxation(self, w):
        """The criterion as a concave cvxpy expression (``matrix_frac`` is jointly convex)."""
        import cvxpy as cp

        before = [float(np.sum(r * r)) for r in self.r]
        terms = []
        for z, r, b in zip(self.z, self.r, before):
            m = np.eye(z.shape[1]) + z.T @ cp.multiply(w[:, None], z)
            frac = cp.matrix_frac(r.T, (m + m.T) / 2)
            terms.append(frac / sum(before) if self.pooled else frac / (b * len(self.z)))
        return -cp.sum(terms)

    def reduction(self, selected: np.ndarray) -> dict:
        """Predicted variance reduction ``1 - var_after / var_before`` per quantity and overall."""
        per, overall = self._left(_indicator(self.n_candidates, selected))
        return {"overall": 1.0 - overall, "per_quantity": {q: 1.0 - float(v) for q, v in zip(self.quantities, per)}}


CRITERIA = {"D": DCriterion, "A": ACriterion}


def relaxed_weights(info, runs: int) -> np.ndarray:
    """The concave relaxation ``max Phi(w), 0 <= w <= 1, sum w = runs`` solved with cvxpy."""
    import cvxpy as cp

    w = cp.Variable(info.n_candidates)
    problem = cp.Problem(cp.Maximize(info.relaxation(w)), [w >= 0, w <= 1, cp.sum(w) == runs])
    try:
        problem.solve(solver=cp.CLARABEL)
    except cp.SolverError:
        problem.solve(solver=cp.SCS, eps=1e-9, max_iters=200000)
    if w.value is None:
        raise CoefpackError(f"design: the relaxation did not solve ({problem.status})")
    return np.clip(np.asarray(w.value, dtype=float), 0.0, 1.0)


def exchange(info, selected: np.ndarray) -> np.ndarray:
    """Fedorov exchanges on the exact criterion until no single swap improves it."""
    n = info.n_candidates
    chosen = list(int(i) for i in selected)
    weights = _indicator(n, chosen)
    best = info.criterion(weights)
    for _ in range(EXCHANGE_PASSES):
        improved = False
        for slot in range(len(chosen)):
            for cand in range(n):
                if weights[cand]:
                    continue
                trial = weights.copy()
                trial[chosen[slot]], trial[cand] = 0.0, 1.0
                value = info.criterion(trial)
                if value > best + 1e-12:
                    weights, best, chosen[slot], improved = trial, value, cand, True
        if not improved:
            break
    return np.array(sorted(chosen), dtype=int)


def optimal(info, runs: int) -> tuple[np.ndarray, float]:
    """Selected candidate indices and the relaxation's bound on the criterion."""
    w = relaxed_weights(info, runs)
    start = np.sort(np.argsort(-w, kind="stable")[:runs])
    return exchange(info, start), info.criterion(w)


def nearest_squared(points: np.ndarray, others: np.ndarray, *, chunk: int = 1024) -> np.ndarray:
    """Squared distance from each of ``points`` to the nearest of ``others``, ``others`` taken in chunks
    (a sweep may hold tens of thousands of run points)."""
    out = np.full(points.shape[0], np.inf)
    for s in range(0, others.shape[0], chunk):
        block = others[s:s + chunk]
        out = np.minimum(out, np.min(np.sum((points[:, None, :] - block[None, :, :]) ** 2, axis=2), axis=1))
    return out


def maximin(candidates_scaled: np.ndarray, runs: int, *, existing_scaled: np.ndarray | None = None) -> np.ndarray:
    """Greedy maximin (farthest point) selection from the box centre: a space-filling grid.

    With ``existing_scaled`` (the runs already made) the first point is the
    candidate farthest from them: a space-filling augmentation.
    """
    if existing_scaled is not None and len(existing_scaled):
        chosen = []
        dist = nearest_squared(candidates_scaled, existing_scaled)
    else:
        first = int(np.argmin(np.sum((candidates_scaled - 0.5) ** 2, axis=1)))
        chosen = [first]
        dist = np.sum((candidates_scaled - candidates_scaled[first]) ** 2, axis=1)
    while len(chosen) < runs:
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.sum((candidates_scaled - candidates_scaled[nxt]) ** 2, axis=1))
    return np.array(sorted(chosen), dtype=int)


def random_reduction(info, runs: int) -> tuple[float, float]:
    """Mean and standard deviation of the overall reduction of ``runs`` random candidates."""
    rng = np.random.default_rng(RANDOM_SEED)
    n = info.n_candidates
    values = [info.reduction(rng.choice(n, size=runs, replace=False))["overall"] for _ in range(RANDOM_DRAWS)]
    return float(np.mean(values)), float(np.std(values, ddof=1))


def checked_candidates(candidates, *, validity, inputs: tuple[str, ...], model: str) -> np.ndarray:
    """User candidates as floats, refused in one line at the first one outside ``validity``."""
    candidates = np.asarray(candidates, dtype=float)
    outside = validity.outside(candidates)
    if outside.any():
        row = candidates[int(np.flatnonzero(outside)[0])]
        raise CoefpackError(f"design: candidate {dict(zip(inputs, map(float, row)))} lies outside "
                            f"the validity range of {model}")
    return candidates


def check_runs(runs: int, n_candidates: int) -> None:
    if runs < 1 or runs > n_candidates:
        raise CoefpackError(f"design: --runs {runs} must lie between 1 and the {n_candidates} "
                            f"candidate cases inside the validity range that were not run yet")


@dataclass(frozen=True)
class Design:
    """A design of new runs and the predicted reductions of it and of its baselines."""

    model: str
    inputs: tuple[str, ...]            # the candidates' columns
    candidates: np.ndarray
    selected: np.ndarray
    designed: dict
    relaxation_bound: float
    random_mean: float
    random_std: float
    grid: dict
    criterion: str

    def cases(self) -> np.ndarray:
        return self.candidates[self.selected]

    def summary(self) -> dict:
        return {"model": self.model, "runs": int(self.selected.size), "candidates": int(self.candidates.shape[0]),
                "designed": self.designed, "random_mean": self.random_mean, "random_std": self.random_std,
                "random_draws": RANDOM_DRAWS, "grid": self.grid, "relaxation_bound": self.relaxation_bound,
                "criterion": self.criterion,
                "cases": [dict(zip(self.inputs, map(float, row))) for row in self.cases()]}


def augment(*, model: str, info, candidates: np.ndarray, scaled: np.ndarray, inputs: tuple[str, ...],
            runs: int, existing_scaled: np.ndarray | None = None) -> Design:
    """The optimal design of ``runs`` among ``candidates`` and its random and maximin baselines."""
    check_runs(runs, candidates.shape[0])
    selected, bound = optimal(info, runs)
    mean, std = random_reduction(info, runs)
    return Design(model=model, inputs=inputs, candidates=candidates, selected=selected,
                  designed=info.reduction(selected), relaxation_bound=bound, random_mean=mean, random_std=std,
                  grid=info.reduction(maximin(scaled, runs, existing_scaled=existing_scaled)), criterion=info.label)
