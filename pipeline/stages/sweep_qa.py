"""Quality checks of a sweep's surfaces beyond the candidates' CV (docs/sweeps.md).

* :func:`gate` -- a surface whose predictions leave the data's output range
  by orders of magnitude on a dense sample of its validity region is a failed
  fit (seen on a hull series: 76,000 where the data lie in 0-62).
* :func:`baselines` -- plain models run on the same folds, so the report
  shows what the chosen surface gains over them: scikit-learn
  ``GradientBoostingRegressor`` and ``GaussianProcessRegressor`` (RBF + white
  noise) on the raw columns.
* :func:`identical_groups` -- designs whose output columns are identical
  point for point: a data-quality finding (two different hulls cannot give
  the same resistance to two decimals at 14 speeds), listed, not refused.
"""

from __future__ import annotations

import warnings
from typing import Sequence

import numpy as np

from ..pack import numerics
from .sweep_selection import (DEFAULT_FOLDS, GATE_SAMPLES, GATE_SPAN_FACTOR, cross_validate, fold_assignment,
                              fold_chunks, joined_rows, per_item)


def gate_points(validity: numerics.Validity, *, seed: int = 0) -> np.ndarray:
    """A dense, seeded uniform sample of the validity region (box, cut by the hull if any)."""
    rng = np.random.default_rng(seed)
    pts = validity.lower + rng.random((GATE_SAMPLES, validity.lower.size)) * (validity.upper - validity.lower)
    return pts[~validity.outside(pts)]


def gate(predictions: np.ndarray, y: np.ndarray) -> dict:
    """Whether ``predictions`` on the gate sample stay within the widened data range of ``y``.

    The allowed range is ``[min - f span, max + f span]`` with ``f =``
    :data:`GATE_SPAN_FACTOR` and ``span = max - min`` of the data.
    """
    lo, hi = float(y.min()), float(y.max())
    span = max(hi - lo, 1e-300)
    low, high = lo - GATE_SPAN_FACTOR * span, hi + GATE_SPAN_FACTOR * span
    finite = bool(np.all(np.isfinite(predictions)))
    p_lo = float(np.min(predictions)) if finite else float("nan")
    p_hi = float(np.max(predictions)) if finite else float("nan")
    passed = finite and p_lo >= low and p_hi <= high
    return {"passed": passed, "points": int(predictions.size), "prediction_range": [p_lo, p_hi],
            "data_range": [lo, hi], "allowed_range": [low, high]}


def _gradient_boosting(n_inputs: int):
    from sklearn.ensemble import GradientBoostingRegressor
    return GradientBoostingRegressor(random_state=0)


def _gp_raw(n_inputs: int):
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
    return GaussianProcessRegressor(ConstantKernel() * RBF(np.ones(n_inputs)) + WhiteKernel(),
                                    normalize_y=True, random_state=0)


#: name -> (description, factory of a single-output scikit-learn regressor)
BASELINES = {
    "gradient_boosting": ("scikit-learn GradientBoostingRegressor(random_state=0), raw columns",
                          _gradient_boosting),
    "gp_raw": ("scikit-learn GaussianProcessRegressor, ConstantKernel * RBF (one length scale per "
               "input, default bounds) + WhiteKernel, normalize_y, raw columns", _gp_raw),
}


#: Which baseline's fits start first (``taskpool.run_all``; the candidates' ranks are
#: ``sweep_selection.COST_RANK``): the GP optimizes its kernel on every fold.
BASELINE_COST = {"gp_raw": 0, "gradient_boosting": 1}


def baselines(X: np.ndarray, Y: np.ndarray, folds: np.ndarray, outputs: Sequence[str]) -> dict:
    """Held-out RMSE and largest error of each baseline on ``folds``, per output."""
    jobs, record = baseline_jobs(X, Y, folds)
    return record([compute() for _, compute in jobs], outputs)


def baseline_jobs(X: np.ndarray, Y: np.ndarray, folds: np.ndarray, *, chunks: int = 1):
    """:func:`baselines` as ``(rank, compute)`` jobs for ``taskpool.run_all``, one per baseline and run
    of folds (``sweep_selection.fold_chunks``), and the function that makes the record of their
    results: ``record(results, outputs)``. Every fold is fitted as in a single loop."""
    parts = fold_chunks(folds, chunks)
    jobs = [((BASELINE_COST[name], i), lambda name=name, part=part: _predictions(name, X, Y, folds, part))
            for i, name in enumerate(BASELINES) for part in parts]

    def record(results, outputs) -> dict:
        out = {}
        for (name, (what, _)), pieces in zip(BASELINES.items(), per_item(results, parts)):
            pred = joined_rows(pieces, parts, folds)
            err = pred - Y
            out[name] = {"model": what, **{o: {"cv_rmse": float(np.sqrt(np.mean(err[:, j] ** 2))),
                                              "cv_max_abs": float(np.abs(err[:, j]).max())}
                                           for j, o in enumerate(outputs)}}
        return out
    return jobs, record


def _predictions(name: str, X, Y, folds, only) -> np.ndarray:
    """Held-out predictions of baseline ``name`` on the folds ``only`` (NaN elsewhere)."""
    from sklearn.exceptions import ConvergenceWarning

    make = BASELINES[name][1]
    pred = np.full_like(Y, np.nan)
    for f in only:
        test = folds == f
        for j in range(Y.shape[1]):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                pred[test, j] = make(X.shape[1]).fit(X[~test], Y[~test, j]).predict(X[test])
    return pred


def identical_groups(X: np.ndarray, Y: np.ndarray, labels: np.ndarray, lines: np.ndarray,
                     case_ids: Sequence[str] | None, group_names: Sequence[str],
                     group_columns: Sequence[int]) -> list:
    """Designs with different inputs whose outputs are identical at every point of the design.

    Rows of a design are compared in the order of their other inputs; designs
    with different numbers of rows are never identical.
    """
    order = {}
    for g in range(int(labels.max()) + 1):
        rows = np.flatnonzero(labels == g)
        rows = rows[np.lexsort(X[rows].T[::-1])]
        order[g] = rows
    found = []
    keys = {}
    for g, rows in order.items():
        keys.setdefault((rows.size, Y[rows].tobytes()), []).append(g)
    for same in keys.values():
        if len(same) < 2:
            continue
        found.append({
            "designs": [{name: float(X[order[g][0], c]) for name, c in zip(group_names, group_columns)}
                        for g in same],
            "lines": [[int(lines[r]) for r in order[g]] for g in same],
            "case_ids": [[str(case_ids[r]) for r in order[g]] for g in same] if case_ids is not None else None,
            "finding": (f"{len(same)} designs with different {list(group_names)} have identical outputs at "
                        f"all {order[same[0]].size} points: likely one design's results copied to "
                        f"another; kept and fitted as given"),
        })
    return found


def grouped_qa(X, Y, fold, labels, group_cols, choices, cands, lines, table, inputs, outputs, seed,
               heldout, baseline_record: dict | None = None, workers: int = 1) -> dict:
    """Row-wise CV of the chosen surfaces beside the grouped one, baselines, identical designs.

    ``baseline_record``: :func:`baselines`' record when the caller has it (``sweeps`` computes it in one
    batch with the candidates' cross-validation); the row-wise cross-validations run in up to
    ``workers`` processes, one job per output and run of folds.
    """
    from ..taskpool import run_all, usable

    rowwise = fold_assignment(X, DEFAULT_FOLDS, seed)
    by_name = {c.name: c for c in cands}
    parts = fold_chunks(rowwise, usable(workers))

    def rowwise_pred(j, part):
        members = [by_name[m] for m in by_name[choices[j].candidate].members] or [by_name[choices[j].candidate]]
        return sum(cross_validate(m, X, Y[:, [j]], rowwise, only=part) for m in members) / len(members)
    results = run_all([((0, j), lambda j=j, part=part: rowwise_pred(j, part))
                       for j in range(len(choices)) for part in parts], workers)
    row_rmse = {}
    for j, (ch, pieces) in enumerate(zip(choices, per_item(results, parts))):
        pred = joined_rows(pieces, parts, rowwise)
        row_rmse[ch.output] = {"chosen": ch.candidate,
                               "grouped_cv_rmse": ch.scores[ch.candidate]["cv_rmse"],
                               "rowwise_cv_rmse": float(np.sqrt(np.mean((pred[:, 0] - Y[:, j]) ** 2)))}
        if ch.candidate in heldout:
            p, s = heldout[ch.candidate][0][:, j], heldout[ch.candidate][1][:, j]
            inside = np.abs(Y[:, j] - p) <= 1.959964 * s
            row_rmse[ch.output].update({"heldout_prediction": p.tolist(), "heldout_std": s.tolist(),
                                        "heldout_coverage_95": float(inside.mean())})
    frame = table.frame
    order = np.argsort(np.asarray(table.lines))  # table rows by line, to map lines to case ids
    case_ids = None
    if "case_id" in frame.columns:
        by_line = dict(zip(np.asarray(table.lines)[order], frame["case_id"].to_numpy()[order]))
        case_ids = [by_line[int(line)] for line in lines]
    return {"rowwise_folds": DEFAULT_FOLDS, "errors": row_rmse,
            "baselines": baselines(X, Y, fold, outputs) if baseline_record is None else baseline_record,
            "identical_designs": identical_groups(X, Y, labels, lines, case_ids,
                                                  [inputs[c] for c in group_cols], group_cols)}
