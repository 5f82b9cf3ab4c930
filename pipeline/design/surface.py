"""Designs for sweeps: the next sweep points that most reduce a response surface's prediction uncertainty.

``coefpack design PACK --model surface/rr --runs 8`` picks, among quasi-random
candidate points inside the surface's validity box (for grouped sweeps the
per-input box: the group columns are inputs like the others) that were not
run yet (the sweep's input table in the pack), the ``N`` points whose runs
most shrink the *integrated* variance of the surface's prediction over the
validity region, ``(1 / T) sum_t var(t)`` over a fixed quasi-random set of
``T`` target points in the box (an I-/A-optimal design). How the variance
is represented follows the surface's stored std form
(``pipeline/pack/models/surface_smooth.py``):

``polynomial``, ``varying``
    Linear in their parameters: the features ``f(x)`` and the coefficient
    covariance ``C`` are in the document, a new run at ``x`` adds the
    information ``f f^T / sigma^2(x)``. The candidates' rows enter
    :class:`~.criteria.ACriterion` exactly as a foil's do (``z = L^T f /
    sigma``, ``C = L L^T``; targets ``R^T R = L^T F_t^T F_t L / T``): the
    cvxpy relaxation, rounding and Fedorov exchanges of :mod:`.criteria`.
    Beyond ``RELAXATION_MAX_PARAMETERS`` parameters (a varying surface has
    hundreds) the relaxation does not fit in memory: the greedy below, whose
    rank-one update is the same exact algebra for a linear model.
``gp``
    The posterior covariance between candidates and targets from the stored
    Matérn 5/2 kernel, ``k(a, b) - k_a^T K^-1 k_b`` (``K^-1`` from the stored
    ``cholesky_inverse``), and sequential greedy selection: the candidate
    that most reduces the summed posterior variance at the targets,
    ``sum_t cov(t, c)^2 / (var(c) + noise)``, then the rank-one posterior
    update, exact for a GP (Sacks, Welch, Mitchell & Wynn, "Design and
    analysis of computer experiments", Statist. Sci. 4, 1989; Gramacy,
    "Surrogates", 2020, ch. 6: IMSE and ALM designs).
``mean``
    The design for the mean of the members (e.g. dsyhs: varying + gp): the
    criterion is the sum of the members' integrated variances with their
    weights ``1 / members``; a linear member enters the greedy as the kernel
    ``f(a)^T C f(b)`` with its own noise (the same rank-one update is exact
    for it: Bayesian linear regression is a GP with that kernel).
``constant``
    Interpolants (RBF, splines) carry no variance model: a space-filling
    (maximin) augmentation of the run points, its figure the reduction of
    the mean distance from a target to the nearest run point (box scaled to
    ``[0, 1]``; the largest such distance, the fill distance, hardly moves
    with a few runs in 5 or 6 dimensions).

Several outputs count as the mean of their fractions of variance left
(outputs whose std is ``constant`` do not enter when others carry a
variance). Beside the design: ``N`` random candidates (mean over seeded
draws) and ``N`` maximin candidates, in the same units.
"""

from __future__ import annotations

import numpy as np

from ..errors import CoefpackError
from ..pack.models.surface_smooth import GPKernel, VaryingBasis, matern52, monomials
from ..stages.covariance import covariance_factor
from .criteria import (ACriterion, Design, augment, check_runs, checked_candidates, maximin, nearest_squared,
                       random_reduction)

CANDIDATE_LOG2 = 9     # 512 quasi-random candidates in the box ...
TARGET_LOG2 = 10       # ... and 1024 targets over which the variance is integrated
CANDIDATE_SEED, TARGET_SEED = 1, 2
LINEAR = ("polynomial", "varying")
# cvxpy's matrix_frac relaxation grows as candidates x parameters^2 (a varying surface of 294 parameters
# asks for 240 GB): beyond this many parameters a linear surface takes the greedy, the same exact algebra.
RELAXATION_MAX_PARAMETERS = 64
SPACE_FILLING = ("interpolant: no variance model; space-filling (maximin): 1 - mean distance after / before "
                 "from a target to the nearest run (box scaled to [0, 1])")


# --------------------------------------------------------------------------- #
# The posterior of one std document: covariance of the mean, noise of a new run
# --------------------------------------------------------------------------- #
class LinearPosterior:
    """A surface linear in its parameters: ``cov(a, b) = f(a)^T C f(b)``, noise ``sigma^2(x)``."""

    def __init__(self, doc: dict, n_inputs: int):
        self.form = doc["form"]
        if self.form == "polynomial":
            self.offset = np.asarray(doc["input_offset"], float)
            self.scale = np.asarray(doc["input_scale"], float)
            self.exponents = np.asarray(doc["exponents"], np.int64).reshape(-1, n_inputs)
            self.noise_variance = float(doc["noise_variance"])
        else:
            self.basis = VaryingBasis(doc, n_inputs, "basis")
            self.stations = np.asarray(doc["noise_stations"], float)
            self.log_noise = np.log(np.asarray(doc["noise_variance"], float))
        p = int(round(np.sqrt(len(np.ravel(doc["covariance"])))))
        self.covariance = np.asarray(doc["covariance"], float).reshape(p, p)

    def features(self, points: np.ndarray) -> np.ndarray:
        """``f(x)``: monomials (polynomial) or the B-spline basis times the monomials, basis-major (varying)."""
        if self.form == "polynomial":
            return monomials((points - self.offset) / self.scale, self.exponents)
        basis, _, mono, _ = self.basis.parts(points, False)
        return (basis[:, :, None] * mono[:, None, :]).reshape(points.shape[0], -1)

    def noise(self, points: np.ndarray) -> np.ndarray:
        if self.form == "polynomial":
            return np.full(points.shape[0], self.noise_variance)
        return np.exp(np.interp(points[:, self.basis.index], self.stations, self.log_noise))

    def covariance_between(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return self.features(a) @ self.covariance @ self.features(b).T


class GPPosterior:
    """The stored GP: ``cov(a, b) = y_scale^2 (amp k(a, b) - k_a^T K^-1 k_b)``, noise ``y_scale^2 noise``."""

    def __init__(self, doc: dict, n_inputs: int):
        self.k = GPKernel(doc, n_inputs)
        n = self.k.centers.shape[0]
        self.l_inv = np.asarray(doc["cholesky_inverse"], float).reshape(n, n)

    def correlation(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Matérn 5/2 correlation between two point sets (inputs in their units)."""
        k = self.k
        ua = (a - k.offset) / k.scale / k.length
        ub = (b - k.offset) / k.scale / k.length
        d = ua[:, None, :] - ub[None, :, :]
        return matern52(np.sqrt(np.einsum("abd,abd->ab", d, d)))

    def whitened(self, points: np.ndarray) -> np.ndarray:
        r, _ = self.k.distances(points)
        return (self.k.amplitude * matern52(r)) @ self.l_inv.T

    def noise(self, points: np.ndarray) -> np.ndarray:
        return np.full(points.shape[0], self.k.y_scale ** 2 * self.k.noise)

    def covariance_between(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        prior = self.k.amplitude * self.correlation(a, b)
        return self.k.y_scale ** 2 * (prior - self.whitened(a) @ self.whitened(b).T)


def members(doc: dict, n_inputs: int) -> list[tuple[float, object]]:
    """``(weight, posterior)`` of each member of one output's std document (one, unless ``mean``)."""
    form = doc["form"]
    if form == "mean":
        parts = [members(m, n_inputs) for m in doc["members"]]
        return [(w / len(parts), p) for part in parts for w, p in part]
    if form in LINEAR:
        return [(1.0, LinearPosterior(doc, n_inputs))]
    if form == "gp":
        return [(1.0, GPPosterior(doc, n_inputs))]
    raise CoefpackError(f"design: std form {form!r} has no variance model to design for")


def _variance(posterior, points: np.ndarray) -> np.ndarray:
    """The diagonal of ``covariance_between(points, points)``, row by row (no ``(T, T)`` matrix)."""
    if isinstance(posterior, LinearPosterior):
        f = posterior.features(points)
        return np.einsum("ni,ij,nj->n", f, posterior.covariance, f)
    w = posterior.whitened(points)
    return posterior.k.y_scale ** 2 * (posterior.k.amplitude - np.einsum("pc,pc->p", w, w))


# --------------------------------------------------------------------------- #
# Integrated variance over the targets: exact for any selection, greedy design
# --------------------------------------------------------------------------- #
class IntegratedVariance:
    """Per output and member: candidate-target and candidate-candidate posterior covariances.

    ``terms[o]`` lists ``(weight, S_ct, S_cc, noise_c)`` of output ``o``'s
    members; ``before[o]`` is ``sum_m w_m mean_t var_m(t)``. Adding the runs
    ``S`` leaves ``var_m(t) - s_St^T (S_SS + N_S)^-1 s_St`` at each target
    (the GP posterior with the new points conditioned on).
    """

    label = ("I (integrated variance): 1 - mean_t var_after(t) / mean_t var_before(t), per output; "
             "a mean surface: its members' variances with their weights; overall: the outputs' mean")

    def __init__(self, *, quantities, member_lists, candidates: np.ndarray, targets: np.ndarray):
        self.quantities = tuple(quantities)
        self.n_candidates = candidates.shape[0]
        self.n_targets = targets.shape[0]
        self.terms, before = [], []
        for mems in member_lists:
            self.terms.append([(w, p.covariance_between(candidates, targets),
                                p.covariance_between(candidates, candidates), p.noise(candidates)) for w, p in mems])
            before.append(sum(w * float(np.mean(_variance(p, targets))) for w, p in mems))
        self.before = np.array(before)

    def after(self, selected) -> np.ndarray:
        """Per output the weighted mean target variance once the runs ``selected`` are in (block formula)."""
        s = np.asarray(selected, dtype=int)
        out = []
        for terms, b in zip(self.terms, self.before):
            cut = 0.0
            for w, s_ct, s_cc, noise in terms:
                block = s_cc[np.ix_(s, s)] + np.diag(noise[s])
                rows = s_ct[s]
                cut += w * float(np.sum(rows * np.linalg.solve(block, rows))) / self.n_targets
            out.append(b - cut)
        return np.array(out)

    def reduction(self, selected) -> dict:
        per = 1.0 - self.after(selected) / self.before
        return {"overall": float(np.mean(per)), "per_quantity": dict(zip(self.quantities, map(float, per)))}

    def greedy(self, runs: int) -> tuple[np.ndarray, np.ndarray]:
        """Sequential selection of the candidate with the largest cut, rank-one posterior update after each.

        Returns the picks in their order and, per output, the weighted mean
        target variance left as the updates track it (what :meth:`after` gives).
        """
        state = [[(w, s_ct.copy(), s_cc.copy(), noise) for w, s_ct, s_cc, noise in terms] for terms in self.terms]
        left = self.before.copy()
        chosen: list[int] = []
        for _ in range(runs):
            gain = np.zeros(self.n_candidates)
            for terms, b in zip(state, self.before):
                for w, s_ct, s_cc, noise in terms:
                    gain += w * np.sum(s_ct * s_ct, axis=1) / (np.diag(s_cc) + noise) / (b * len(state))
            gain[chosen] = -np.inf
            j = int(np.argmax(gain))
            chosen.append(j)
            for o, terms in enumerate(state):
                for w, s_ct, s_cc, noise in terms:
                    d = s_cc[j, j] + noise[j]
                    g, row = s_cc[:, j].copy(), s_ct[j].copy()
                    left[o] -= w * float(row @ row) / d / self.n_targets
                    s_ct -= np.outer(g, row) / d
                    s_cc -= np.outer(g, g) / d
        return np.array(chosen, dtype=int), left


def linear_criterion(*, quantities, posteriors, candidates: np.ndarray, targets: np.ndarray) -> ACriterion:
    """The A-criterion of linear surfaces: ``z = L f(c) / sigma(c)``, ``R^T R = L F_t^T F_t L / T``."""
    zs, rs = [], []
    for p in posteriors:
        root = covariance_factor(p.covariance)  # symmetric: L = L^T, L L = C
        zs.append(p.features(candidates) @ root / np.sqrt(p.noise(candidates))[:, None])
        ft = p.features(targets) @ root
        rs.append(covariance_factor(ft.T @ ft / targets.shape[0]))
    return ACriterion(tuple(quantities), tuple(zs), tuple(rs))


# --------------------------------------------------------------------------- #
# Candidates and targets: quasi-random points in the validity box, not yet run
# --------------------------------------------------------------------------- #
def box_points(validity, *, log2: int, seed: int) -> np.ndarray:
    """``2**log2`` scrambled Sobol points in the validity box, those outside the validity region dropped."""
    from scipy.stats import qmc

    unit = qmc.Sobol(len(validity.names), scramble=True, seed=seed).random_base2(log2)
    points = validity.lower + unit * (validity.upper - validity.lower)
    return points[~validity.outside(points)]


def _not_run(validity, points: np.ndarray, existing: np.ndarray) -> np.ndarray:
    """``points`` without those within 1e-9 (box scaled to [0, 1]) of a run point."""
    return points[np.sqrt(nearest_squared(validity.scale(points), validity.scale(existing))) > 1e-9]


def sweep_inputs(pack, *, name: str, inputs) -> np.ndarray:
    """The run points of the sweep: its input columns of the pack's validated table ``sweep-<name>``."""
    table = pack.table(f"sweep-{name}")
    return np.column_stack([np.asarray(table.column(c).to_numpy(), float) for c in inputs])


def surface_candidates(pack, *, name: str, candidates: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The candidates (default: Sobol points in the box) inside the validity region and not run, and the runs."""
    surface = pack.surface(name)
    existing = sweep_inputs(pack, name=name, inputs=surface.inputs)
    if candidates is None:
        candidates = box_points(surface.validity, log2=CANDIDATE_LOG2, seed=CANDIDATE_SEED)
    else:
        candidates = checked_candidates(candidates, validity=surface.validity, inputs=surface.inputs,
                                        model=f"surface/{name}")
    return _not_run(surface.validity, candidates, existing), existing


# --------------------------------------------------------------------------- #
# Interpolants: space-filling augmentation
# --------------------------------------------------------------------------- #
class FillDistance:
    """Mean distance from a target to the nearest run point (box scaled to [0, 1]): an interpolant's figure."""

    quantities = ("mean_distance",)
    label = SPACE_FILLING

    def __init__(self, *, candidates_scaled: np.ndarray, existing_scaled: np.ndarray, targets_scaled: np.ndarray):
        self.n_candidates = candidates_scaled.shape[0]
        diff = targets_scaled[:, None, :] - candidates_scaled[None, :, :]  # targets x candidates: both bounded
        self.to_candidates = np.sqrt(np.einsum("tcd,tcd->tc", diff, diff))
        self.to_existing = np.sqrt(nearest_squared(targets_scaled, existing_scaled))
        self.before = float(np.mean(self.to_existing))

    def reduction(self, selected) -> dict:
        nearest = np.minimum(self.to_existing, np.min(self.to_candidates[:, np.asarray(selected, int)], axis=1))
        cut = 1.0 - float(np.mean(nearest)) / self.before if np.isfinite(self.before) else 1.0
        return {"overall": cut, "per_quantity": {"mean_distance": cut}}


# --------------------------------------------------------------------------- #
# The design of one surface
# --------------------------------------------------------------------------- #
def design_surface(pack, *, name: str, runs: int, candidates: np.ndarray | None = None) -> Design:
    """The ``runs`` sweep points that most reduce the integrated variance of ``surface/<name>`` (module doc)."""
    model = f"surface/{name}"
    surface, stds = pack.surface(name), pack.document(model).get("std", {})
    missing = [o for o in surface.outputs if o not in stds]
    if missing:
        raise CoefpackError(f"design: {model} stores no prediction std for {', '.join(missing)} "
                            "(built by an older coefpack): rebuild the pack")
    cands, existing = surface_candidates(pack, name=name, candidates=candidates)
    check_runs(runs, cands.shape[0])
    validity, d = surface.validity, len(surface.inputs)
    targets = box_points(validity, log2=TARGET_LOG2, seed=TARGET_SEED)
    scaled, existing_scaled = validity.scale(cands), validity.scale(existing)
    varied = [o for o in surface.outputs if stds[o]["form"] != "constant"]
    if not varied:
        info = FillDistance(candidates_scaled=scaled, existing_scaled=existing_scaled,
                            targets_scaled=validity.scale(targets))
        selected = maximin(scaled, runs, existing_scaled=existing_scaled)
        mean, std = random_reduction(info, runs)
        designed = info.reduction(selected)
        return Design(model=model, inputs=surface.inputs, candidates=cands, selected=selected, designed=designed,
                      relaxation_bound=None, random_mean=mean, random_std=std, grid=designed, criterion=info.label)
    if all(stds[o]["form"] in LINEAR for o in varied):
        linear = [LinearPosterior(stds[o], d) for o in varied]
        if max(p.covariance.shape[0] for p in linear) <= RELAXATION_MAX_PARAMETERS:
            info = linear_criterion(quantities=varied, posteriors=linear, candidates=cands, targets=targets)
            return augment(model=model, info=info, candidates=cands, scaled=scaled, inputs=surface.inputs,
                           runs=runs, existing_scaled=existing_scaled)
    info = IntegratedVariance(quantities=varied, member_lists=[members(stds[o], d) for o in varied],
                              candidates=cands, targets=targets)
    selected, _ = info.greedy(runs)  # in the order picked: the first run is worth most
    mean, std = random_reduction(info, runs)
    return Design(model=model, inputs=surface.inputs, candidates=cands, selected=selected,
                  designed=info.reduction(selected), relaxation_bound=None, random_mean=mean, random_std=std,
                  grid=info.reduction(maximin(scaled, runs, existing_scaled=existing_scaled)),
                  criterion=info.label)
