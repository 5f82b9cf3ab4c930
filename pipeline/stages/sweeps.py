"""Sweeps to response surfaces (issue 5; seed 001 sec. 6.2 and 7.1).

A ``[[sweep]]`` of ``campaign.toml`` names a CSV file of panel/BEM or CFD runs
over trim controls (``awa_deg``, ``m_tv``, ``m_hr`` ...) and the force and
moment coefficients they produced. :func:`fit_sweep` turns it into one
``surface/<sweep>`` model document that :class:`ResponseSurface` of
``pipeline/pack/models/surface.py`` evaluates with numpy alone:

1. **Validation.** Declared columns present, finite and numeric; every input
   varies; the inputs span all their dimensions; repeated input points agree
   (identical repeats are merged, conflicting ones are a :class:`DataError`
   naming both lines).
2. **Moments to the VPP origin** (:func:`transfer_moments`): the file's
   moments are about ``moment_point_m``, the pack reports them about
   ``vpp_origin_m``.
3. **Candidates, scored by cross-validation** on one fold assignment shared
   by all of them: leave one design out when the sweep names ``groups``
   (:func:`group_folds`), row-wise k-fold when it says ``independent = true``
   (:func:`fold_assignment`):

   * ``spline`` -- interpolating tensor-product splines on a full grid
     (:class:`TensorSplineSurface`; the seeds' "sequential splines"),
   * ``rbf:<kernel>`` -- radial-basis interpolation (:class:`RBFSurface`,
     SciPy ``RBFInterpolator``) for partial grids and scattered points,
   * ``rbf:cubic+polynomial:<degree>`` -- a selected polynomial trend plus an
     RBF interpolant of its residuals (:class:`TrendRBFSurface`): generalizes
     like the regression on smooth data and still reproduces every point,
   * ``polynomial:<degree>`` -- polynomial response surfaces with term
     selection (:class:`PolynomialSurface`, scikit-learn) for noisy data,
   * ``gp:matern52``, ``varying:<degree>``, ``mean:varying:<degree>+gp:matern52``
     -- smoothing surfaces with a noise model for measured data
     (``sweep_smoothers``).

4. **Choice per output** (:func:`choose`): the lowest CV RMSE, except that a
   regression which does not reproduce the points must beat the best
   interpolant by :data:`REGRESSION_MARGIN` and by more than
   :data:`REGRESSION_MIN_GAIN` of the output's standard deviation, because
   the contract asks panel surfaces to reproduce their points. ``model`` in
   ``campaign.toml`` forces a family. Every candidate's CV error and the
   reason for the choice go to the QA document. A chosen surface whose
   predictions leave the data's range by orders of magnitude inside its
   validity region fails the gate (``sweep_qa.gate``) and the next is chosen.
5. **Prediction std** of every output (``std`` of the document): the
   smoother's own, or the held-out RMSE for interpolants.

The three estimators follow scikit-learn's conventions: hyper-parameters and
what they need to know about the whole data set (grid stations, input box)
in the constructor, ``fit(X, Y) -> self``, ``predict(X) -> (n, m)``, fitted
state in trailing-underscore attributes, plus ``to_parts(outputs)`` giving the
portable stored form (a list of reader parts whose values add). ``X`` is ``(n, n_inputs)`` in the inputs' units, ``Y``
``(n, n_outputs)``.

Everything is deterministic: points are sorted before anything else (row
order of the file does not matter), folds come from a fixed seed, and no
estimator draws random numbers.

References
----------
* seed 001: Hamburg University of Technology, panMARE group (the seed's text names no authors),
    "AC75 Aerodynamic Performance Prediction via BEM", c. 2024.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from threadpoolctl import threadpool_limits

from coefpack.units import unit_symbol

from .. import errors, records
from ..taskpool import default_workers
from ..pack.models import surface as surface_reader
# The stage's parts, re-exported: callers and tests use ``sweeps.<name>``.
from .sweep_estimators import (POLYNOMIAL_DEGREES, RBF_KERNELS, SPLINE_MAX_DEGREE, TREND_KERNEL,  # noqa: F401
                               Grid, PolynomialSurface, RBFSurface, TensorSplineSurface, TrendRBFSurface)
from .sweep_inputs import DUPLICATE_RTOL, merge_duplicates, validated_arrays, validity_region  # noqa: F401
from .sweep_moments import MOMENT_CONVENTION, transfer_moments  # noqa: F401
from . import sweep_qa
from .sweep_smoothers import MeanSurface
from .sweep_selection import (DEFAULT_FOLDS, EXACT_RTOL, FAMILIES, GATE_SPAN_FACTOR,  # noqa: F401
                              SMOOTHING_FAMILIES,
                              REGRESSION_MARGIN, REGRESSION_MIN_GAIN, Candidate, Choice, candidates,
                              choose, cross_validate, fold_assignment, group_folds, heldout_jobs, preload)

#: Reader self-check: numpy evaluation vs the fitted SciPy/scikit-learn model.
READER_RTOL = 1e-10
#: ... for GPs: on nearly noise-free data the kernel matrix is ill-conditioned
#: and the weights large, so sums of ~1e3 terms cancel (measured 3e-10).
READER_RTOL_GP = 1e-8


# --------------------------------------------------------------------------- #
# The stage
# --------------------------------------------------------------------------- #
def fit_sweep(table: records.Table, config: records.SweepConfig, *, seed: int = 0,
              folds: int = DEFAULT_FOLDS, workers: int | None = None) -> records.StageOutput:
    """Fit the response surfaces of one ``[[sweep]]``.

    Parameters
    ----------
    table : records.Table
        The sweep's validated CSV (ingest), columns in canonical units.
    config : records.SweepConfig
        The ``[[sweep]]`` section: inputs, outputs, ``moment_point_m`` and
        ``vpp_origin_m`` (m, boat axes), ``reference_area_m2``,
        ``reference_length_m`` (m) and an optional forced ``model`` family.
    seed : int
        Seed of the cross-validation fold assignment.
    folds : int
        Number of cross-validation folds (fewer when there are fewer points).
    workers : int, optional
        Processes the candidates' cross-validation and a grouped sweep's QA
        baselines are spread over (:func:`_heldout`); default the cores this
        process may use. The document does not depend on it.

    Returns
    -------
    records.StageOutput
        ``models["surface/<name>"]``: the document :class:`ResponseSurface`
        reads; ``qa["surface/<name>"]``: grid, moment transfer, every
        candidate's CV errors, the choice and its reason, residuals at the
        points.

    Raises
    ------
    errors.DataError
        Missing or non-numeric declared columns, an input that never varies,
        repeated input points with different outputs.
    errors.FitError
        Bad sweep declaration, too few points, inputs that do not vary
        independently, moments that cannot be transferred, a forced family
        that does not apply.
    """
    # Single-threaded BLAS: the systems here are small (a few thousand rows),
    # where OpenBLAS threads gain little, and on a loaded 2-core machine their
    # spin-waiting made the demo fit 20x slower (233 s against 12 s). One
    # thread also fixes the summation order, so the pack is byte-identical
    # whatever the machine's core count.
    with threadpool_limits(limits=1, user_api="blas"):
        return _fit_sweep(table, config, seed, folds, default_workers() if workers is None else workers)


def _cv_plan(X: np.ndarray, config: records.SweepConfig, inputs: Sequence[str], folds: int, seed: int,
             model: str):
    """Folds the candidates are scored on, and what they mean (for the documents).

    ``groups`` in the sweep: leave one design out (``sweep_selection.group_folds``);
    ``independent = true``: row-wise k-fold. One of the two must be said:
    random row folds put a design's other points into training and measure
    interpolation along it, not prediction for a new design.
    """
    unknown = [g for g in config.groups if g not in inputs]
    if unknown:
        raise errors.FitError(model, f"groups {unknown} are not inputs of the sweep ({list(inputs)})")
    if config.groups and config.independent:
        raise errors.FitError(model, "a sweep is either grouped by design (groups) or of independent "
                              "points (independent = true), not both")
    if config.groups:
        cols = [inputs.index(g) for g in config.groups]
        fold, labels = group_folds(X, cols)
        if int(labels.max()) + 1 < 3:
            raise errors.FitError(model, f"groups {list(config.groups)} define {int(labels.max()) + 1} "
                                  f"design(s); leave-one-design-out needs at least 3")
        return fold, labels, cols, {"kind": "leave-one-group-out" if fold.max() == labels.max() else
                                    "group-k-fold", "groups": list(config.groups),
                                    "designs": int(labels.max()) + 1}
    if not config.independent:
        raise errors.FitError(model, "say how the points relate: 'groups = [...]' naming the inputs that "
                              "define one design or run (cross-validation leaves one out), or "
                              "'independent = true' for independent points (row-wise folds)")
    k = int(min(folds, X.shape[0]))
    return fold_assignment(X, k, seed), None, [], {"kind": "k-fold", "independent": True}


def _heldout(cands, X, Y, fold, outputs, workers: int, *, baselines: bool):
    """The candidates' held-out predictions (``sweep_selection.heldout_jobs``) and, for a grouped sweep,
    the QA baselines' record on the same folds (``sweep_qa.baseline_jobs``): one batch of jobs over
    up to ``workers`` processes (``taskpool.run_all``), the dearest first, so that the baselines'
    fits (GPs: 13 s of the DSYHS series' 27 s when they ran after the choice, one at a time) share
    the workers with the candidates' instead of following them. Same bits for any ``workers``."""
    from ..taskpool import run_all, usable

    chunks = usable(workers)
    jobs, merge = heldout_jobs(cands, X, Y, fold, chunks=chunks)
    qa_jobs, record = sweep_qa.baseline_jobs(X, Y, fold, chunks=chunks) if baselines else ([], None)
    preload(cands)
    if baselines:
        import sklearn.ensemble  # noqa: F401  (the baselines' libraries, inherited by the workers)
        import sklearn.gaussian_process  # noqa: F401
    results = run_all(jobs + qa_jobs, workers)
    return merge(results[:len(jobs)]), record(results[len(jobs):], outputs) if baselines else None


def _score(cands, predictions: dict, Y, outputs, heldout: dict) -> dict:
    """Every candidate's held-out RMSE, largest error and RMSE over the spread, per output.

    ``predictions`` are the candidates' held-out predictions (:func:`_heldout`);
    ``heldout`` receives, per smoothing candidate, its held-out predictions and
    standard deviations (the band's coverage on held-out designs goes to QA).
    Means last, from their members' held-out predictions.
    """
    scores = {o: {} for o in outputs}
    predictions = dict(predictions)
    for c in sorted(cands, key=lambda c: c.family == "mean"):
        got = predictions.get(c.name)
        if c.members and all(not isinstance(predictions.get(m), (str, type(None))) for m in c.members):
            got = tuple(sum(predictions[m][i] for m in c.members) / len(c.members) for i in (0, 1))
            predictions[c.name] = got
        elif c.members:
            got = f"a member of {c.name} could not be cross-validated"
        if isinstance(got, str):
            for o in outputs:
                scores[o][c.name] = {"family": c.family, "cv_rmse": None, "failed": got}
            continue
        if c.members or c.family in SMOOTHING_FAMILIES:
            heldout[c.name] = got
            got = got[0]
        with np.errstate(all="ignore"):
            err = got - Y
            ok = np.all(np.isfinite(err), axis=0)
        for j, o in enumerate(outputs):
            if not ok[j]:
                scores[o][c.name] = {"family": c.family, "cv_rmse": None, "failed": "non-finite predictions"}
                continue
            rmse = float(np.sqrt(np.mean(err[:, j] ** 2)))
            sd = float(Y[:, j].std())
            scores[o][c.name] = {"family": c.family, "cv_rmse": rmse,
                                 "cv_max_abs": float(np.abs(err[:, j]).max()),
                                 "cv_nrmse": rmse / sd if sd > 0 else 0.0}
    return scores


class _Fits:
    """Full-data fits of candidates, cached per (candidate, output columns)."""

    def __init__(self, cands, X, Y):
        self.cands, self.X, self.Y, self.cache = cands, X, Y, {}

    def __call__(self, name, cols):
        key = (name, tuple(cols))
        if key not in self.cache:
            cand = next(c for c in self.cands if c.name == name)
            if cand.members:  # the members' own full fits, no refit
                self.cache[key] = MeanSurface([self(m, cols) for m in cand.members])
            else:
                self.cache[key] = cand.make().fit(self.X, self.Y[:, list(cols)])
        return self.cache[key]

    def exact_of(self, j):
        def check(name):
            res = np.abs(self(name, [j]).predict(self.X)[:, 0] - self.Y[:, j])
            return bool(res.max() <= EXACT_RTOL * max(np.abs(self.Y[:, j]).max(), 1e-300))
        return check


def _shared(choices) -> dict:
    """Candidate name -> output columns that chose it (they share one final fit and part)."""
    groups: dict[str, list[int]] = {}
    for j, ch in enumerate(choices):
        groups.setdefault(ch.candidate, []).append(j)
    return groups


def _choose_gated(outputs, scores, cands, n_folds, forced, fits, sample, Y, model) -> list:
    """The choice per output whose final fit passes the gate; failed candidates are recorded and skipped.

    The gate evaluates the shared final fits (the ones the pack stores), so
    it costs one evaluation per chosen candidate, no extra fit.
    """
    excluded = {o: set() for o in outputs}
    while True:
        choices = []
        for j, o in enumerate(outputs):
            order = [c for c in cands if c.name not in excluded[o]]
            try:
                ch = choose(o, scores[o], order, n_folds, forced, fits.exact_of(j), float(Y[:, j].std()))
            except ValueError:
                fails = "; ".join(f"{c}: {r.get('failed') or r.get('gate', {}).get('finding')}"
                                  for c, r in scores[o].items())
                raise errors.FitError(model, f"no response surface could be fitted to {o} ({fails})") from None
            ch.scores = scores[o]
            choices.append(ch)
        failed = False
        for name, cols in _shared(choices).items():
            with np.errstate(all="ignore"):
                pred = fits(name, cols).predict(sample)
            for i, j in enumerate(cols):
                record = sweep_qa.gate(pred[:, i], Y[:, j])
                if record["passed"]:
                    choices[j].gate = record
                    continue
                record["finding"] = (f"predictions {record['prediction_range']} on {record['points']} points "
                                     f"of the validity region leave the data's range {record['data_range']} "
                                     f"by more than {GATE_SPAN_FACTOR:g} spans: a failed fit")
                scores[outputs[j]][name]["gate"] = record
                excluded[outputs[j]].add(name)
                failed = True
        if not failed:
            return choices


def _std_docs(choices, fits, outputs) -> dict:
    """Per output: the chosen model's std form, or its held-out RMSE for interpolants."""
    std = {}
    for name, cols in _shared(choices).items():
        est = fits(name, cols)
        if hasattr(est, "to_std"):
            std.update(est.to_std([outputs[j] for j in cols]))
            continue
        for j in cols:
            std[outputs[j]] = {"form": "constant", "value": float(choices[j].scores[name]["cv_rmse"]),
                               "source": "held-out RMSE of the surface's cross-validation"}
    return {o: std[o] for o in outputs}


def _fit_sweep(table: records.Table, config: records.SweepConfig, seed: int, folds: int,
               workers: int) -> records.StageOutput:
    model = f"surface/{config.name}"
    inputs, outputs = tuple(config.inputs), tuple(config.outputs)
    X, Y, lines = validated_arrays(table, config, model)
    n_rows = X.shape[0]
    X, Y, lines, merged = merge_duplicates(X, Y, lines, table, outputs)
    n, d = X.shape
    if n < d + 3:
        raise errors.FitError(model, f"{n} distinct points cannot determine a surface over {d} "
                              f"inputs (need at least {d + 3})")
    moved, moment_record = transfer_moments({o: Y[:, j] for j, o in enumerate(outputs)},
                                            config.moment_point_m, config.vpp_origin_m,
                                            config.reference_length_m, model=model)
    Y = np.column_stack([moved[o] for o in outputs])
    moment_record["reference_area_m2"] = config.reference_area_m2
    grid = Grid.of(X)
    fold, labels, group_cols, cv_record = _cv_plan(X, config, inputs, folds, seed, model)
    validity = validity_region(X, grid, inputs, model, grouped=bool(group_cols))
    k = int(fold.max()) + 1
    cands, skipped = candidates(X, grid, fold, config.model, group_cols)
    if not cands:
        why = "; ".join(f"{c}: {r}" for c, r in skipped.items() if c.split(":")[0] == config.model)
        raise errors.FitError(model, f"model = '{config.model}' cannot be fitted to this sweep ({why})")
    heldout: dict = {}
    predictions, baseline_record = _heldout(cands, X, Y, fold, outputs, workers, baselines=bool(group_cols))
    scores = _score(cands, predictions, Y, outputs, heldout)
    fits, sample = _Fits(cands, X, Y), sweep_qa.gate_points(validity, seed=seed)
    choices = _choose_gated(outputs, scores, cands, k, config.model, fits, sample, Y, model)
    doc, fitted_values = _document(config, table, inputs, outputs, validity, moment_record, choices,
                                   cands, fits, k, seed, cv_record)
    reader_diff, residual = _reader_check(doc, X, Y, fitted_values, choices, fits, model)
    qa = _qa_document(model, table, n_rows, n, merged, grid, moment_record, k, seed, skipped, choices,
                      residual, reader_diff, Y, lines, cv_record)
    if group_cols:
        qa["grouped"] = sweep_qa.grouped_qa(X, Y, fold, labels, group_cols, choices, cands, lines, table,
                                            inputs, outputs, seed, heldout, baseline_record, workers)
    notes = [f"{model}: {ch.output} -> {ch.candidate}" for ch in choices]
    if merged:
        notes.append(f"{model}: {len(merged)} identical repeated run(s) merged")
    if moment_record["transferred"]:
        notes.append(f"{model}: moments {moment_record['transferred']} moved from "
                     f"{moment_record['source_point_m']} to {moment_record['about_m']} m")
    for finding in qa.get("grouped", {}).get("identical_designs", []):
        notes.append(f"{model}: {finding['finding']}")
    return records.StageOutput(models={model: doc}, qa={model: qa}, notes=tuple(notes))


def _document(config, table, inputs, outputs, validity, moment_record, choices, cands, fits, k, seed,
              cv_record):
    # Final fits: outputs that chose the same candidate share one part (one
    # knot set, one RBF system, one polynomial term table).
    groups = _shared(choices)
    parts, fitted_values = [], np.empty_like(fits.Y)
    for name in [c.name for c in cands if c.name in groups]:
        cols = groups[name]
        est = fits(name, cols)
        parts.extend(est.to_parts([outputs[j] for j in cols]))
        fitted_values[:, cols] = est.predict(fits.X)
    doc = {
        "kind": "surface",
        "form_version": surface_reader.FORM_VERSION,
        "name": config.name,
        "source": table.path,
        "inputs": list(inputs),
        "outputs": list(outputs),
        "units": {c: unit_symbol(c) for c in inputs + outputs},
        "validity": validity.to_dict(),
        "moments": moment_record,
        "parts": parts,
        "std": _std_docs(choices, fits, outputs),
        "fit": {"folds": k, "seed": int(seed), "forced_family": config.model,
                "cross_validation": cv_record,
                "selection": {ch.output: ch.candidate for ch in choices},
                "regression_margin": REGRESSION_MARGIN, "regression_min_gain": REGRESSION_MIN_GAIN,
                "spline_max_degree": SPLINE_MAX_DEGREE, "gate_span_factor": GATE_SPAN_FACTOR,
                "rbf_kernels": list(RBF_KERNELS), "polynomial_degrees": list(POLYNOMIAL_DEGREES)},
    }
    return doc, fitted_values


def _reader_check(doc, X, Y, fitted_values, choices, fits, model):
    """The numpy reader must give what the fitted SciPy / scikit-learn models give, std included."""
    reader = surface_reader.ResponseSurface.from_dict(doc)
    read = reader.evaluate(X)
    scale = np.maximum(np.abs(Y).max(axis=0), 1e-300)
    reader_diff = np.abs(read - fitted_values).max(axis=0)
    rtol = np.array([READER_RTOL_GP if ch.family in ("gp", "mean") else READER_RTOL for ch in choices])
    if np.any(reader_diff > rtol * np.maximum(np.abs(fitted_values).max(axis=0), scale)):
        raise RuntimeError(f"{model}: numpy reader disagrees with the fitted model by {reader_diff.max():g}")
    std = reader.predict_std(X)
    for name, cols in _shared(choices).items():
        est = fits(name, cols)
        if not hasattr(est, "predict_std"):
            continue
        # Compared as variances on the output's variance: a GP's variance
        # a + noise - |L^-1 k|^2 cancels where the noise is tiny, so the std
        # itself differs by ~sqrt(rounding) there.
        want = est.predict_std(X)
        for i, j in enumerate(cols):
            diff = np.abs(std[:, j] ** 2 - want[:, i] ** 2).max()
            if diff > 1e-8 * max(float(Y[:, j].var()), float(want[:, i].max()) ** 2):
                raise RuntimeError(f"{model}: numpy reader's variance of {choices[j].output} disagrees "
                                   f"with the fit by {diff:g}")
    return reader_diff, read - Y


def _qa_document(model, table, n_rows, n, merged, grid, moment_record, k, seed, skipped, choices,
                 residual, reader_diff, Y, lines, cv_record):
    scale = np.maximum(np.abs(Y).max(axis=0), 1e-300)
    return {
        "model": model, "file": table.path, "rows": int(n_rows), "points": int(n),
        "merged_duplicates": merged, "grid": grid.to_dict(), "moments": moment_record,
        "cross_validation": {"folds": k, "seed": int(seed), "metric": "RMSE of held-out predictions",
                             "not_applicable": skipped, **cv_record},
        "outputs": {ch.output: {
            "chosen": ch.candidate, "family": ch.family, "reason": ch.reason,
            "candidates": ch.scores, "gate": ch.gate,
            "max_abs_residual": float(np.abs(residual[:, j]).max()),
            "max_rel_residual": float(np.abs(residual[:, j]).max() / scale[j]),
            "reader_max_abs_diff": float(reader_diff[j]),
        } for j, ch in enumerate(choices)},
        "residuals": {"lines": lines.tolist(),
                      **{ch.output: residual[:, j].tolist() for j, ch in enumerate(choices)}},
    }
