"""Candidates, cross-validation folds and the choice per output (docs/sweeps.md).

Split from :mod:`sweeps`: which estimators apply to a sweep, one fold
assignment shared by all of them, their held-out predictions, and the rule
that picks one per output.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from .sweep_estimators import (POLYNOMIAL_DEGREES, RBF_KERNELS, TREND_KERNEL, Grid, PolynomialSurface,
                               RBFSurface, TensorSplineSurface, TrendRBFSurface)
from .sweep_local import GLOBAL_RBF_MAX_POINTS, PartitionRBFSurface, cell_counts
from .sweep_smoothers import (GP_MAX_POINTS, VARYING_DEGREES, GPSurface, MeanSurface,  # noqa: F401
                              VaryingCoefficientSurface, design_key)

#: Model families a ``[[sweep]]`` may force with ``model = "..."``.
FAMILIES = ("spline", "rbf", "polynomial", "varying", "gp", "mean")
#: Families with a noise model, whose estimators have ``predict_std``.
SMOOTHING_FAMILIES = ("varying", "gp", "mean")
DEFAULT_FOLDS = 5
#: With more designs than this, grouped CV uses GroupKFold(DEFAULT_FOLDS)
#: instead of leaving one design out at a time.
MAX_LEAVE_ONE_GROUP_OUT = 40
#: Above this many nodes of a full grid the ``spline`` candidate is skipped:
#: its cross-validation fills each fold's held-out nodes by a dense solve
#: whose roughness matrix has (inputs x nodes) rows per held-out node (9.1 GB
#: for one fold at 18,000 nodes); the demo's 2,500-node grid keeps it.
SPLINE_MAX_NODES = 4_000
#: Gate on the chosen surface: on a dense sample of the validity region no
#: prediction may leave the data's output range widened by this many times
#: its span (a surface that does is a failed fit, seen on a hull series as
#: predictions of 76,000 where the data lie between 0 and 62).
GATE_SPAN_FACTOR = 10.0
GATE_SAMPLES = 4096
#: A regression that does not reproduce the points is chosen over the best
#: interpolant only if its CV RMSE is below this fraction of the interpolant's.
#: On noise an interpolant's held-out error is about sqrt(1 + sum w_j**2) ~
#: 1.2-1.5 times the noise, a regression's about 1.0-1.05 times, so the ratio
#: is ~0.85 with a scatter of ~0.05 between data sets of 100-200 points (at
#: 0.9, one output in eight of such noisy sweeps kept an interpolant). On
#: smooth data the two are close and the absolute test below decides.
REGRESSION_MARGIN = 0.95
#: ... and only if the CV RMSE it gains over the interpolant exceeds this
#: fraction of the output's standard deviation. Below that the data are
#: effectively exact (panel-code output, printed to ~6 digits): smoothing
#: cannot help a VPP, and the contract's "reproduce the points" wins. Without
#: it a degree-4 polynomial whose bias is 1e-6 of the spread beat the
#: interpolants of the demo's noise-free cmy and cmz by a hair (2.50e-6 vs
#: 2.79e-6) and left 1e-5 relative residuals at the points.
REGRESSION_MIN_GAIN = 1e-4
#: A fit "reproduces the points" when every residual is within this fraction
#: of the output's largest magnitude.
EXACT_RTOL = 1e-9
#: ``Candidate.share`` of the trend kernel's RBFs and the polynomials whose fold fits their trends reuse.
TREND_SHARE = "trend"


def fold_assignment(X: np.ndarray, folds: int, seed: int = 0) -> np.ndarray:
    """Fold index of every point, balanced, independent of the row order.

    Points are ranked lexicographically by their inputs and the ranks are
    dealt to folds by a permutation from ``numpy.random.default_rng(seed)``,
    so the same set of points always gets the same folds. Used only for a
    sweep whose campaign says ``independent = true`` (``sweeps._cv_plan``);
    rows of one hull, run or series go through :func:`group_folds`, and a
    sweep that says neither is refused.
    """
    n = X.shape[0]
    order = np.lexsort(X.T[::-1])
    fold = np.empty(n, dtype=np.int64)
    fold[order] = np.random.default_rng(seed).permutation(n) % folds
    return fold


def group_folds(X: np.ndarray, group_columns: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Fold index of every point when points come grouped by design, and the group labels.

    A design is one combination of the values of ``group_columns``.
    scikit-learn ``LeaveOneGroupOut`` holds out one design per fold
    (``GroupKFold`` with :data:`DEFAULT_FOLDS` folds beyond
    :data:`MAX_LEAVE_ONE_GROUP_OUT` designs), so cross-validation asks what
    the surface will be asked: a design it has not seen.
    """
    from sklearn.model_selection import GroupKFold, LeaveOneGroupOut

    labels = design_key(X, group_columns)
    n_groups = int(labels.max()) + 1
    splitter = LeaveOneGroupOut() if n_groups <= MAX_LEAVE_ONE_GROUP_OUT else GroupKFold(DEFAULT_FOLDS)
    fold = np.empty(X.shape[0], dtype=np.int64)
    for f, (_, test) in enumerate(splitter.split(X, groups=labels)):
        fold[test] = f
    return fold, labels


@dataclass(frozen=True)
class Candidate:
    """One candidate model: ``name`` like ``rbf:cubic``, a family and a factory."""

    name: str
    family: str
    make: object  # (**shared) -> estimator
    exact: bool   # interpolates by construction
    #: Name of the polynomial candidate whose fit this one's trend is (its fold
    #: fits are passed as ``make(trend=...)`` instead of being refitted).
    trend: str | None = None
    #: Candidates this one is the equal-weight mean of (``MeanSurface``): its
    #: held-out predictions are the mean of theirs, its full fit theirs.
    members: tuple = ()
    #: Candidates of one ``share`` label reuse one another's work in
    #: cross-validation (one factorization cache, a trend's polynomial fold
    #: fits), so :func:`heldout_jobs` makes them one job per run of folds;
    #: empty: the candidate's own name.
    share: str = ""


@dataclass
class Choice:
    """The choice for one output."""

    output: str
    candidate: str
    family: str
    reason: str
    scores: dict = field(default_factory=dict)
    gate: dict = field(default_factory=dict)  # sweep_qa.gate record of the chosen fit


def candidates(X: np.ndarray, grid: Grid, folds: np.ndarray, family: str | None = None,
               group_columns: Sequence[int] = ()):
    """The candidates that apply to these points, and why the others do not.

    ``group_columns`` are the inputs that define a design (``groups`` of the
    sweep); with exactly one other input the varying-coefficient surfaces apply.
    Returns ``(list of Candidate, dict name -> reason not applicable)``.
    """
    n_train = X.shape[0] - int(np.bincount(folds).max())
    skipped, out = {}, []
    if grid.kind == "full" and grid.n_nodes > SPLINE_MAX_NODES:
        skipped["spline"] = (f"more than {SPLINE_MAX_NODES} grid nodes: the held-out nodes of a fold are "
                             f"filled by a dense least-roughness solve ({grid.n_nodes} x "
                             f"{grid.n_nodes // DEFAULT_FOLDS} unknowns per fold)")
    elif grid.kind == "full":
        axes = grid.axes
        out.append(Candidate("spline", "spline", lambda: TensorSplineSurface(axes=axes), True))
    else:
        skipped["spline"] = (f"inputs are not a full grid ({grid.n_present} of the {grid.n_nodes} "
                             f"station combinations present)")
    _interpolant_and_regression_candidates(X, grid, n_train, out, skipped)
    _smoothing_candidates(X, grid, group_columns, out, skipped)
    # Family order on ties: spline, rbf, polynomial, varying, gp.
    rank = {f: i for i, f in enumerate(FAMILIES)}
    out.sort(key=lambda c: rank[c.family])
    if family is not None:
        out = [c for c in out if c.family == family]
    return out, skipped


def _interpolant_and_regression_candidates(X, grid, n_train, out, skipped) -> None:
    """Append the RBF (global up to :data:`GLOBAL_RBF_MAX_POINTS`, partition of unity beyond),
    polynomial and trend candidates that apply, or say why not."""
    n, d = X.shape
    lo, hi = X.min(axis=0), X.max(axis=0)
    global_rbf = n <= GLOBAL_RBF_MAX_POINTS
    too_many = (f"more than {GLOBAL_RBF_MAX_POINTS} points: one dense system per fold ({n}^3 / 3 flops, "
                f"{8e-9 * n * n:.2g} GB); the partition-of-unity pu-rbf candidates apply instead")
    # One factorization cache for the candidates of the trend kernel (global
    # or local): on one fold they differ only in the values they interpolate.
    cells, cache = cell_counts(n, d), {}
    if not global_rbf:
        out.append(Candidate(f"pu-rbf:{TREND_KERNEL}", "rbf",
                             lambda: PartitionRBFSurface(None, TREND_KERNEL, lo, hi, cells, cache=cache), True,
                             share=TREND_SHARE))
    for kernel in RBF_KERNELS:
        tail = math.comb(d + (2 if kernel == "quintic" else 1), d)
        if not global_rbf:
            skipped[f"rbf:{kernel}"] = too_many
            continue
        if n_train < tail + 1:
            skipped[f"rbf:{kernel}"] = f"needs more than {tail} points per training fold"
            continue
        shared = cache if kernel == TREND_KERNEL else None  # only the trend kernel has several users
        out.append(Candidate(f"rbf:{kernel}", "rbf",
                             lambda k=kernel, c=shared: RBFSurface(k, input_offset=lo, input_scale=hi - lo,
                                                                   cache=c), True,
                             share=TREND_SHARE if kernel == TREND_KERNEL else ""))
    max_exp = [a.size - 1 for a in grid.axes]
    previous = -1
    for degree in POLYNOMIAL_DEGREES:
        terms = PolynomialSurface.term_exponents(d, degree, max_exp).shape[0]
        if terms == previous:
            continue  # the stations allow no new term at this degree
        previous = terms
        if 2 * (terms + 1) > n_train:
            skipped[f"polynomial:{degree}"] = (f"{terms + 1} terms need at least {2 * (terms + 1)} "
                                               f"points per training fold")
            continue
        out.append(Candidate(f"polynomial:{degree}", "polynomial",
                             lambda g=degree: PolynomialSurface(g, (lo + hi) / 2, (hi - lo) / 2, max_exp),
                             False, share=TREND_SHARE))
        if degree >= 2 and not global_rbf:
            skipped[f"rbf:{TREND_KERNEL}+polynomial:{degree}"] = too_many
            out.append(Candidate(f"pu-rbf:{TREND_KERNEL}+polynomial:{degree}", "rbf",
                                 lambda g=degree, trend=None: PartitionRBFSurface(g, TREND_KERNEL, lo, hi, cells,
                                                                                  max_exp, trend, cache=cache),
                                 True, trend=f"polynomial:{degree}", share=TREND_SHARE))
        elif degree >= 2:  # a linear trend is what the RBF tails already have
            out.append(Candidate(f"rbf:{TREND_KERNEL}+polynomial:{degree}", "rbf",
                                 lambda g=degree, trend=None: TrendRBFSurface(g, TREND_KERNEL, lo, hi,
                                                                              max_exp, trend, cache),
                                 True, trend=f"polynomial:{degree}", share=TREND_SHARE))


def _smoothing_candidates(X, grid, group_columns, out, skipped) -> None:
    """Append the GP and varying-coefficient candidates that apply, or say why not."""
    n, d = X.shape
    lo, hi = X.min(axis=0), X.max(axis=0)
    if n <= GP_MAX_POINTS:
        out.append(Candidate("gp:matern52", "gp", lambda: GPSurface(lo, hi - lo), False))
    else:
        skipped["gp:matern52"] = f"more than {GP_MAX_POINTS} points"
    within = [i for i in range(d) if i not in set(group_columns)]
    why = None
    if not group_columns:
        why = "the sweep names no groups"
    elif len(within) != 1:
        why = f"needs exactly one input outside the groups ({len(within)} here)"
    elif grid.axes[within[0]].size < 4:
        why = "needs at least 4 stations of the input outside the groups"
    for degree in VARYING_DEGREES:
        if why is not None:
            skipped[f"varying:{degree}"] = why
            continue
        stations = grid.axes[within[0]]
        out.append(Candidate(f"varying:{degree}", "varying",
                             lambda g=degree: VaryingCoefficientSurface(within[0], g, lo, hi, stations), False))
        if n <= GP_MAX_POINTS:
            members = (f"varying:{degree}", "gp:matern52")
            out.append(Candidate(f"mean:{members[0]}+{members[1]}", "mean", None, False, members=members))


def cross_validate(candidate: Candidate, X: np.ndarray, Y: np.ndarray, folds: np.ndarray,
                   fold_fits: dict | None = None, with_std: bool = False, only=None):
    """Held-out predictions of ``candidate`` for every point, shape ``(n, m)``.

    ``fold_fits``, when given, maps ``(candidate name, fold)`` to the
    estimator fitted without that fold; polynomial fits are stored there and a
    trend candidate (``candidate.trend``) reuses them instead of refitting.
    With ``with_std`` (estimators with ``predict_std`` only) also the held-out
    prediction standard deviations: ``(pred, std)``. ``only`` (fold indices)
    computes those folds alone; the other rows are NaN.
    """
    pred = np.full_like(Y, np.nan)
    std = np.full_like(Y, np.nan) if with_std else None
    for f in range(int(folds.max()) + 1) if only is None else only:
        test = folds == f
        shared = None if fold_fits is None or candidate.trend is None else \
            fold_fits.get((candidate.trend, f))
        est = (candidate.make(trend=shared) if shared is not None else candidate.make()).fit(X[~test], Y[~test])
        if fold_fits is not None and candidate.family == "polynomial":
            fold_fits[(candidate.name, f)] = est
        pred[test] = est.predict(X[test])
        if with_std:
            std[test] = est.predict_std(X[test])
    return (pred, std) if with_std else pred


#: Which candidates' cross-validation starts first (``taskpool.run_all``): the dearest families, so
#: that the cheap ones fill in behind them (a GP fold fit optimizes its kernel: 0.5 s on the
#: 18-hull DSYHS series, against milliseconds for an RBF).
COST_RANK = {"gp": 0, "varying": 1}


def fold_chunks(folds: np.ndarray, chunks: int) -> list:
    """The fold indices cut into ``chunks`` runs of consecutive folds (at most one per fold)."""
    k = int(folds.max()) + 1
    return [[int(f) for f in part] for part in np.array_split(np.arange(k), max(1, min(int(chunks), k)))]


def heldout_jobs(cands: Sequence[Candidate], X: np.ndarray, Y: np.ndarray, folds: np.ndarray, *,
                 chunks: int = 1):
    """Held-out predictions of every candidate but the means, by :func:`cross_validate`, as
    ``(rank, compute)`` jobs for ``taskpool.run_all``, and the function that assembles their
    results: ``name -> pred`` (``(pred, std)`` for the smoothing families), or ``name -> message``
    (a ``str``) when its fits failed (a singular system, too few points).

    Candidates of one ``share`` are one job per run of folds (:func:`fold_chunks`), the
    polynomials first (the trends reuse their fold fits, the RBFs one LU per fold), the dearest
    families first (:data:`COST_RANK`). Every fold is computed as in a single loop, with the BLAS
    threads the caller set (one, in :func:`sweeps.fit_sweep`), so the predictions are the same
    bits for any ``chunks`` and any number of workers.
    """
    groups: dict[str, list] = {}
    for c in sorted((c for c in cands if not c.members), key=lambda c: c.family != "polynomial"):
        groups.setdefault(c.share or c.name, []).append(c)

    def cost(group) -> int:
        return min(COST_RANK.get(c.family, len(COST_RANK)) for c in group)
    ordered = sorted(groups.values(), key=lambda g: (cost(g), -len(g)))
    parts = fold_chunks(folds, chunks)
    jobs = [((cost(group), i), lambda g=group, p=part: _heldout_group(g, X, Y, folds, p))
            for i, group in enumerate(ordered) for part in parts]

    def merge(results) -> dict:
        return {c.name: _joined([piece[c.name] for piece in pieces], parts, folds)
                for group, pieces in zip(ordered, per_item(results, parts)) for c in group}
    return jobs, merge


def per_item(results: list, parts: list) -> list:
    """The results of jobs made item by item, one per run of folds of ``parts``, as one list of
    pieces per item."""
    return [results[i:i + len(parts)] for i in range(0, len(results), len(parts))]


def joined_rows(pieces: list, parts: list, folds: np.ndarray) -> np.ndarray:
    """One array from the arrays of runs of folds ``parts``: each piece gives the rows of its folds."""
    whole = pieces[0].copy()
    for piece, part in zip(pieces[1:], parts[1:]):
        rows = np.isin(folds, part)
        whole[rows] = piece[rows]
    return whole


def _joined(pieces: list, parts: list, folds: np.ndarray):
    """One candidate's held-out predictions (or ``(pred, std)``) from those of its runs of folds; the
    first failure wins: the one a single loop over the folds would have met."""
    failed = next((p for p in pieces if isinstance(p, str)), None)
    if failed is not None:
        return failed
    if not isinstance(pieces[0], tuple):
        return joined_rows(pieces, parts, folds)
    return tuple(joined_rows([p[i] for p in pieces], parts, folds) for i in range(len(pieces[0])))


def preload(cands: Sequence[Candidate]) -> None:
    """Import the candidates' scikit-learn modules here, before workers are forked: inherited, instead of
    imported once per worker and again for the final fits (0.6 s of CPU each)."""
    if any(c.family == "polynomial" for c in cands):
        import sklearn.linear_model  # noqa: F401
        import sklearn.preprocessing  # noqa: F401
    if any(c.family == "gp" for c in cands):
        import sklearn.gaussian_process  # noqa: F401


def _heldout_group(group: Sequence[Candidate], X, Y, folds, only=None) -> dict:
    fold_fits: dict = {}
    out: dict = {}
    for c in group:
        try:
            with np.errstate(all="ignore"):
                out[c.name] = cross_validate(c, X, Y, folds, fold_fits, with_std=c.family in SMOOTHING_FAMILIES,
                                             only=only)
        except (np.linalg.LinAlgError, ValueError) as exc:
            out[c.name] = str(exc)
    return out


def choose(output: str, scores: Mapping[str, dict], order: Sequence[Candidate], n_folds: int,
           forced: str | None, exact_of, spread: float = math.inf) -> Choice:
    """Pick the candidate for one output from its CV scores.

    ``exact_of(name)`` tells whether a regression candidate reproduces the
    points when fitted to all of them (called only when it matters).
    ``spread`` is the output's standard deviation over the points (its unit):
    a regression replaces the best interpolant only when its CV RMSE is below
    :data:`REGRESSION_MARGIN` times the interpolant's *and* lower by more than
    :data:`REGRESSION_MIN_GAIN` times ``spread``.
    """
    ranked = sorted((c for c in order if scores[c.name].get("cv_rmse") is not None),
                    key=lambda c: scores[c.name]["cv_rmse"])  # stable: ties keep family order
    if not ranked:
        raise ValueError("no candidate could be cross-validated")
    best = ranked[0]
    rmse = scores[best.name]["cv_rmse"]
    cv = f"{n_folds}-fold CV RMSE"
    if forced is not None:
        return Choice(output, best.name, best.family,
                      f"family forced by campaign.toml (model = '{forced}'); {best.name} has its "
                      f"lowest {cv} ({rmse:.3g})")
    if best.exact:
        return Choice(output, best.name, best.family,
                      f"{best.name} has the lowest {cv} ({rmse:.3g}) and reproduces every point")
    if exact_of(best.name):
        return Choice(output, best.name, best.family,
                      f"{best.name} has the lowest {cv} ({rmse:.3g}) and reproduces every point "
                      f"to {EXACT_RTOL:g} relative")
    interp = next((c for c in ranked if c.exact), None)
    if interp is None:
        return Choice(output, best.name, best.family,
                      f"{best.name} has the lowest {cv} ({rmse:.3g}); no interpolant applies")
    irmse = scores[interp.name]["cv_rmse"]
    material = irmse - rmse > REGRESSION_MIN_GAIN * spread
    if rmse < REGRESSION_MARGIN * irmse and material:
        return Choice(output, best.name, best.family,
                      f"regression {best.name} has the lowest {cv} ({rmse:.3g}), "
                      f"{100 * (1 - rmse / irmse):.0f}% below the best interpolant {interp.name} "
                      f"({irmse:.3g}): held-out points are predicted better by smoothing than by "
                      f"passing through every point, i.e. the points scatter (noise)")
    why = (f"is not more than {100 * (1 - REGRESSION_MARGIN):.0f}% better" if material or
           rmse >= REGRESSION_MARGIN * irmse else
           f"gains only {irmse - rmse:.3g}, less than {REGRESSION_MIN_GAIN:g} of the output's "
           f"standard deviation ({spread:.3g}): the points are effectively exact")
    return Choice(output, interp.name, interp.family,
                  f"interpolant {interp.name} kept ({cv} {irmse:.3g}): regression {best.name} "
                  f"({rmse:.3g}) {why}, and the contract asks the surface to reproduce the points")
