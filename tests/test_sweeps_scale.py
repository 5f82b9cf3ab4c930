"""Sweeps that scale (issue 19 items 3 and 5): the partition-of-unity RBF form.

Truth: the AC75 sweep function of the generator, the exact global
interpolant (``TrendRBFSurface``) the local form approximates, the identity
``sum_p W_p = 1`` of a partition of unity, and central finite differences.
Sizes stay small (a few hundred points over three inputs): the global
threshold is lowered for the stage-level test instead of fitting thousands of
points.
"""

from __future__ import annotations

import numpy as np
import pytest

from coefpack.pipeline.pack.models import surface_local
from coefpack.pipeline.stages import sweep_local, sweep_selection, sweeps

from test_sweeps import INPUTS, OUTPUTS, ac75_slice, fit, inside_box, predict, reader_of, scattered

LOWER, UPPER = np.array([9.0, 0.0, 0.0]), np.array([18.0, 1.0, 1.0])


def _pu(X, Y, degree=3, cells=(2, 2, 2)):
    return sweep_local.PartitionRBFSurface(degree, "cubic", X.min(axis=0), X.max(axis=0), cells).fit(X, Y)


@pytest.mark.parametrize("cells", [1, 2, 3, 5])
def test_axis_weights_are_a_smooth_partition_of_unity(cells):
    t = np.linspace(-0.2, 1.2, 2801)
    phi, dphi = surface_local.axis_weights(t, cells, 0.15)
    assert np.allclose(phi.sum(axis=1), 1.0, rtol=0, atol=1e-14)
    assert phi.min() >= 0.0
    # Derivative: central differences of the values.
    h = 1e-6
    fd = (surface_local.axis_weights(t + h, cells, 0.15)[0] - surface_local.axis_weights(t - h, cells, 0.15)[0]) / (2 * h)
    assert np.abs(fd - dphi).max() <= 1e-6 * max(1.0, np.abs(dphi).max())
    # Each weight vanishes outside its cell widened by overlap / cells.
    for j in range(cells):
        lo, hi = surface_local.support(np.array([j]), np.array([cells]), 0.15)
        assert np.all(phi[(t < lo[0]) | (t > hi[0]), j] == 0.0)


def test_cell_counts_stay_within_the_budget_and_balanced():
    for n, d in [(500, 5), (20_000, 5), (9_000, 3), (100, 2)]:
        counts = sweep_local.cell_counts(n, d, per_cell=250)
        assert int(np.prod(counts)) <= max(1, n // 250)
        assert max(counts) - min(counts) <= 1
        grown = sorted(counts)
        grown[0] += 1  # one more cell would exceed the budget
        assert int(np.prod(grown)) > max(1, n // 250)


@pytest.fixture(scope="module")
def pu_fit():
    X = scattered(400, seed=3)
    Y = ac75_slice(X)
    return X, Y, _pu(X, Y)


def test_partition_of_unity_surface_reproduces_every_point(pu_fit):
    X, Y, est = pu_fit
    rel = np.abs(est.predict(X) - Y).max(axis=0) / np.abs(Y).max(axis=0)
    assert rel.max() <= 1e-9, dict(zip(OUTPUTS, rel))


def test_numpy_reader_equals_the_fitted_partition_of_unity(pu_fit):
    X, Y, est = pu_fit
    surf = reader_of(est, X)
    assert surf.families == {o: "polynomial+pu_rbf" for o in OUTPUTS}
    P = np.vstack([X, inside_box(surf, 500, seed=1)])
    fitted = est.predict(P)  # SciPy RBFInterpolator per patch, blended
    diff = np.abs(surf.evaluate(P) - fitted).max(axis=0) / np.abs(fitted).max(axis=0)
    assert diff.max() <= 1e-12, dict(zip(OUTPUTS, diff))


def test_partition_of_unity_gradient_matches_central_differences(pu_fit):
    X, Y, est = pu_fit
    surf = reader_of(est, X)
    P = inside_box(surf, 200, seed=5)
    _, jac = surf.evaluate(P, gradient=True)
    span = np.ptp(Y, axis=0)
    for i in range(len(INPUTS)):
        h = 1e-6 * (UPPER[i] - LOWER[i])
        e = np.zeros(len(INPUTS))
        e[i] = h
        fd = (surf.evaluate(P + e) - surf.evaluate(P - e)) / (2 * h)
        # Tolerance: 1e-6 of each output's change across the box, as for the other forms.
        err = np.abs(fd - jac[:, :, i]).max(axis=0) * (UPPER[i] - LOWER[i]) / span
        assert err.max() <= 1e-6, (INPUTS[i], dict(zip(OUTPUTS, err)))


def test_partition_of_unity_is_close_to_the_exact_global_interpolant(pu_fit):
    """The stated tolerance of the local form (docs/sweeps.md): within 2e-3 of each output's
    range of the global interpolant on the same points, and no worse against the truth."""
    X, Y, est = pu_fit
    exact = sweeps.TrendRBFSurface(3, "cubic", X.min(axis=0), X.max(axis=0)).fit(X, Y)
    P = inside_box(reader_of(est, X), 4000, seed=11)
    span = np.ptp(Y, axis=0)
    local, glob, truth = est.predict(P), exact.predict(P), ac75_slice(P)
    assert (np.abs(local - glob).max(axis=0) / span).max() <= 2e-3
    err_local = np.sqrt(np.mean((local - truth) ** 2, axis=0))
    err_global = np.sqrt(np.mean((glob - truth) ** 2, axis=0))
    assert np.all(err_local <= 1.5 * err_global + 1e-12 * span), (err_local, err_global)


def test_a_sparse_cell_takes_its_nearest_points():
    """A cell whose support holds fewer than min_points points is fitted to its nearest ones and
    still reproduces every point of its support."""
    X = scattered(300, seed=4)
    X = X[~((X[:, 0] > 15.5) & (X[:, 1] > 0.6))]  # a corner cell nearly empty
    Y = ac75_slice(X)
    est = sweep_local.PartitionRBFSurface(None, "cubic", LOWER, UPPER, (3, 2, 1), min_points=40).fit(X, Y)
    assert min(it.centers.shape[0] for _, it in est.patches_) >= 40
    assert np.abs(est.predict(X) - Y).max() <= 1e-9 * np.abs(Y).max()


def test_large_sweep_skips_the_global_rbf_and_chooses_a_local_interpolant(monkeypatch):
    monkeypatch.setattr(sweep_selection, "GLOBAL_RBF_MAX_POINTS", 200)
    monkeypatch.setattr(sweep_selection, "cell_counts", lambda n, d: (2, 2, 1))
    monkeypatch.setattr(sweep_selection, "GP_MAX_POINTS", 100)  # the GP's 30 fits are not under test
    X = scattered(320, seed=9)
    Y = ac75_slice(X)
    doc, qa, surf = fit(X, Y)
    skipped = qa["cross_validation"]["not_applicable"]
    for name in ("rbf:cubic", "rbf:thin_plate_spline", "rbf:quintic", "rbf:cubic+polynomial:2"):
        assert "more than 200 points" in skipped[name]
    chosen = {v["chosen"] for v in qa["outputs"].values()}
    assert all(c.startswith("pu-rbf:") for c in chosen), chosen
    rel = np.abs(predict(surf, X) - Y).max(axis=0) / np.abs(Y).max(axis=0)
    assert rel.max() <= 1e-9
    P = inside_box(surf, 2000, seed=2)
    P = P[~surf.validity.outside(P)]
    err = np.abs(surf.evaluate(P) - ac75_slice(P)).max(axis=0) / np.ptp(Y, axis=0)
    assert err.max() <= 2e-3, dict(zip(OUTPUTS, err))
    # The document follows the published schema, which requires the pu_rbf fields.
    import json
    from pathlib import Path

    import jsonschema

    schema = json.loads((Path(sweeps.__file__).parents[1] / "pack" / "schema" / "surface-v1.schema.json").read_text())
    validator = jsonschema.validators.validator_for(schema)(schema)
    doc = json.loads(json.dumps(doc))
    assert list(validator.iter_errors(doc)) == []
    pu = next(p for p in doc["parts"] if p["form"] == "pu_rbf")
    del pu["patches"][0]["weights"]
    assert list(validator.iter_errors(doc)) != []


def test_shared_factorization_cv_equals_brute_force_refits():
    """Cross-validation through the stage's candidates (one LU per fold and kernel, shared by the
    cubic RBF and the trend candidates) equals refitting SciPy RBFInterpolator on every fold."""
    from scipy.interpolate import RBFInterpolator

    X = scattered(150, seed=3)
    Y = ac75_slice(X)
    grid = sweeps.Grid.of(X)
    fold = sweep_selection.fold_assignment(X, 5, 0)
    cands = {c.name: c for c in sweep_selection.candidates(X, grid, fold)[0]}
    lo, hi = X.min(axis=0), X.max(axis=0)
    fold_fits: dict = {}
    for name in ("polynomial:3", "rbf:cubic+polynomial:3"):  # the stage's order: polynomials first
        sweep_selection.cross_validate(cands[name], X, Y, fold, fold_fits)
    for name in ("rbf:thin_plate_spline", "rbf:cubic", "rbf:quintic", "rbf:cubic+polynomial:3"):
        shared = sweep_selection.cross_validate(cands[name], X, Y, fold, fold_fits)
        brute = np.empty_like(Y)
        for f in range(5):
            test = fold == f
            trend = 0.0 if "+" not in name else \
                sweeps.PolynomialSurface(3, (lo + hi) / 2, (hi - lo) / 2, [a.size - 1 for a in grid.axes])
            if trend != 0.0:
                trend.fit(X[~test], Y[~test])
            resid = Y[~test] - (trend.predict(X[~test]) if trend != 0.0 else 0.0)
            it = RBFInterpolator((X[~test] - lo) / (hi - lo), resid, kernel=name.split(":")[1].split("+")[0])
            brute[test] = it((X[test] - lo) / (hi - lo)) + (trend.predict(X[test]) if trend != 0.0 else 0.0)
        rel = np.abs(shared - brute).max() / np.abs(Y).max()
        assert rel <= 1e-8, (name, rel)


def test_one_factorization_per_fold_serves_every_cubic_candidate():
    X = scattered(150, seed=3)
    Y = ac75_slice(X)
    fold = sweep_selection.fold_assignment(X, 5, 0)
    cache: dict = {}
    for make in (lambda: sweeps.RBFSurface("cubic", cache=cache),
                 lambda: sweeps.TrendRBFSurface(2, "cubic", cache=cache),
                 lambda: sweeps.TrendRBFSurface(3, "cubic", cache=cache)):
        # Fixed box: every estimator scales the fold's points alike, as the stage's candidates do.
        est = make()
        if isinstance(est, sweeps.RBFSurface):
            est.input_offset, est.input_scale = X.min(axis=0), np.ptp(X, axis=0)
        else:
            est.lower, est.upper = X.min(axis=0), X.max(axis=0)
        sweep_selection.cross_validate(sweep_selection.Candidate("c", "rbf", lambda e=est: e, True), X, Y, fold)
    assert len(cache) == 5


def test_large_full_grid_skips_the_spline_with_its_reason(monkeypatch):
    from test_sweeps import full_grid

    X = full_grid()  # 4 x 5 x 5 = 100 nodes
    fold = sweep_selection.fold_assignment(X, 5, 0)
    names = [c.name for c in sweep_selection.candidates(X, sweeps.Grid.of(X), fold)[0]]
    assert "spline" in names
    monkeypatch.setattr(sweep_selection, "SPLINE_MAX_NODES", 99)
    cands, skipped = sweep_selection.candidates(X, sweeps.Grid.of(X), fold)
    assert "spline" not in [c.name for c in cands]
    assert skipped["spline"].startswith("more than 99 grid nodes")


@pytest.mark.parametrize("rows", [1, 7, 10_000])
def test_the_rbf_system_is_the_same_bits_in_fortran_order_and_any_kernel_blocks(monkeypatch, rows):
    """The system is built in Fortran order from kernel rows made in blocks (sweep_rbf._factor): its
    weights and predictions are those of the plain C-ordered matrix ``phi(cdist(U, U))`` that f2py
    copies, bit for bit, for blocks of one row, a few rows and all rows."""
    from scipy.linalg import lu_factor, lu_solve
    from scipy.spatial.distance import cdist

    from coefpack.pipeline.stages import sweep_rbf

    X = scattered(150, seed=3)
    U, Y = (X - X.min(axis=0)) / np.ptp(X, axis=0), ac75_slice(X)
    for kernel, (phi, _) in sweep_rbf.KERNELS.items():
        plain = sweep_rbf.SharedRBF(U, Y, kernel)
        P = plain._tail(U, plain.shift, plain.scale)
        lhs = np.block([[phi(cdist(U, U)), P], [P.T, np.zeros((P.shape[1], P.shape[1]))]])
        rhs = np.vstack([Y, np.zeros((P.shape[1], Y.shape[1]))])
        assert np.array_equal(plain.coeffs, lu_solve(lu_factor(lhs), rhs)), kernel
        monkeypatch.setattr(sweep_rbf, "KERNEL_BLOCK_ROWS", rows)
        blocked = sweep_rbf.SharedRBF(U, Y, kernel)
        monkeypatch.undo()
        assert np.array_equal(blocked.coeffs, plain.coeffs), kernel
        V = U[::3] * 0.97 + 0.01
        assert np.array_equal(blocked(V), (phi(cdist(V, U)) @ plain.coeffs[:len(U)]
                                           + plain._tail(V, plain.shift, plain.scale) @ plain.coeffs[len(U):]))
