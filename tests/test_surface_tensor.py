"""The cell-by-cell tensor-spline evaluation (pipeline/pack/models/surface_tensor.py) against independent truth.

* a polynomial of degree <= 3 per input (<= stations - 1) is reproduced to
  round-off by the stage's interpolating spline, values and Jacobian;
* SciPy's ``RegularGridInterpolator(method="cubic")`` (not-a-knot, its
  collocation system solved directly) and ``NdBSpline`` evaluate the same
  interpolant;
* the term-by-term evaluation of ``numerics.TensorBSpline`` agrees to 1e-13
  of each output's magnitude, inside, on knots and beyond the ends.
"""

import itertools

import numpy as np
import pytest
from scipy.interpolate import NdBSpline, RegularGridInterpolator
from scipy.sparse.linalg import spsolve

from coefpack.pipeline.pack import numerics
from coefpack.pipeline.pack.models import surface_tensor
from coefpack.pipeline.pack.models.surface_tensor import CellContraction
from coefpack.pipeline.stages.sweep_estimators import TensorSplineSurface


def grid(stations, lower, upper):
    axes = [np.linspace(lo, hi, n) for n, lo, hi in zip(stations, lower, upper)]
    return axes, np.array(list(itertools.product(*axes)))


def poly(X, powers):
    """Two outputs: prod x_i^p_i plus a linear term, and a sum of cubes, with their Jacobians."""
    d = X.shape[1]
    p = np.asarray(powers)
    v1 = np.prod(X ** p, axis=1) + X @ np.arange(1.0, d + 1)
    v2 = np.sum(X ** np.minimum(p, 3), axis=1) - 0.5
    j1 = np.stack([p[i] * X[:, i] ** max(p[i] - 1, 0) * np.prod(np.delete(X, i, 1) ** np.delete(p, i), axis=1)
                   + (i + 1) for i in range(d)], axis=1)
    j2 = np.stack([np.minimum(p, 3)[i] * X[:, i] ** max(min(p[i], 3) - 1, 0) for i in range(d)], axis=1)
    return np.column_stack([v1, v2]), np.stack([j1, j2], axis=1)


@pytest.mark.parametrize("stations", [(5, 7), (4, 6, 3), (4, 5, 4, 4, 3)])
def test_polynomials_of_the_spline_degree_are_reproduced(stations):
    lower, upper = -np.arange(1.0, len(stations) + 1), np.arange(2.0, len(stations) + 2)
    axes, X = grid(stations, lower, upper)
    powers = [min(3, n - 1) for n in stations]
    fit = TensorSplineSurface().fit(X, poly(X, powers)[0])
    cells = CellContraction(numerics.TensorBSpline(fit.knots_, fit.degrees_, fit.coefficients_))
    P = lower + np.random.default_rng(1).random((3000, len(stations))) * (upper - lower)
    want, want_jac = poly(P, powers)
    values, jac = cells.evaluate(P, gradient=True)
    scale = np.abs(want).max(axis=0)
    assert np.abs(values - want).max(axis=0).max() <= 1e-12 * scale.max()
    np.testing.assert_allclose(jac, want_jac, rtol=0, atol=1e-11 * np.abs(want_jac).max())
    only, none = cells.evaluate(P, gradient=False)
    assert none is None
    np.testing.assert_array_equal(only, values)  # the value channel does not depend on the Jacobian's


@pytest.mark.parametrize("stations", [(6, 5), (4, 7, 5)])
def test_equals_scipy_regular_grid_cubic(stations):
    lower, upper = np.zeros(len(stations)), np.arange(1.0, len(stations) + 1) * 3
    axes, X = grid(stations, lower, upper)
    rng = np.random.default_rng(2)
    Y = rng.normal(size=(X.shape[0], 3))
    fit = TensorSplineSurface().fit(X, Y)
    cells = CellContraction(numerics.TensorBSpline(fit.knots_, fit.degrees_, fit.coefficients_))
    P = lower + rng.random((2000, len(stations))) * (upper - lower)
    values, _ = cells.evaluate(P, gradient=False)
    # A direct sparse solve of the collocation system (SciPy's default is an iterative one, to ~1e-5).
    rgi = RegularGridInterpolator(axes, Y.reshape(tuple(stations) + (3,)), method="cubic", solver=spsolve)
    np.testing.assert_allclose(values, rgi(P), rtol=0, atol=1e-12 * np.abs(Y).max())


def random_spline(degrees, stations, m, seed):
    rng = np.random.default_rng(seed)
    knots = []
    for k, n in zip(degrees, stations):
        inner = np.sort(rng.random(n - k - 1)) * 4.0 - 1.0
        knots.append(np.r_[[-1.0] * (k + 1), inner, [3.0] * (k + 1)])
    coef = rng.normal(size=tuple(stations) + (m,))
    return numerics.TensorBSpline(tuple(knots), tuple(degrees), coef)


@pytest.mark.parametrize("degrees, stations", [((3, 3, 3, 3, 2), (7, 6, 5, 6, 4)), ((1,) * 5, (4, 5, 3, 4, 5)),
                                               ((3, 1, 2), (9, 4, 6)), ((3,), (12,))])
def test_agrees_with_term_by_term_and_scipy_ndbspline(degrees, stations, monkeypatch):
    monkeypatch.setattr(surface_tensor, "POINTS_PER_CELL", 1)  # the cell path whatever the cell count
    monkeypatch.setattr(surface_tensor, "TERMS_MIN", 0)
    spline = random_spline(degrees, stations, m=6, seed=len(stations))
    rng = np.random.default_rng(3)
    d = len(degrees)
    P = -1.0 + 4.0 * rng.random((4000, d))
    P[:300] = -1.5 + 5.0 * rng.random((300, d))        # beyond both ends: the end pieces continue
    P[300:600, 0] = rng.choice(spline.knots[0], size=300)  # exactly on knots
    values, jac = CellContraction(spline).evaluate(P, gradient=True)
    ref, ref_jac = spline.evaluate(P, gradient=True)
    scale = np.abs(ref).max(axis=0)
    assert (np.abs(values - ref).max(axis=0) <= 1e-13 * scale).all()
    jscale = np.abs(ref_jac).max(axis=0)
    assert (np.abs(jac - ref_jac).max(axis=0) <= 1e-13 * jscale).all()
    inside = np.all((P >= -1.0) & (P <= 3.0), axis=1)
    sci = NdBSpline(spline.knots, spline.coefficients, spline.degrees, extrapolate=True)(P[inside])
    assert (np.abs(values[inside] - sci).max(axis=0) <= 1e-13 * scale).all()


@pytest.mark.parametrize("n_points, stations", [(63, (6, 5, 7)),      # fewer than CELL_MIN_POINTS
                                                (500, (30, 30, 30))])  # fewer than 16 points a cell
def test_calls_the_cells_cannot_speed_up_are_the_term_by_term_evaluation_bit_for_bit(n_points, stations):
    spline = random_spline((3, 2, 3), stations, m=2, seed=9)
    P = np.random.default_rng(4).random((n_points, 3)) * 2
    values, jac = CellContraction(spline).evaluate(P, gradient=True)
    ref, ref_jac = spline.evaluate(P, gradient=True)
    np.testing.assert_array_equal(values, ref)
    np.testing.assert_array_equal(jac, ref_jac)
    # ... and the cell path, forced, gives the same numbers to rounding.
    cells = CellContraction(spline)
    with pytest.MonkeyPatch.context() as m:
        m.setattr(surface_tensor, "POINTS_PER_CELL", 1)
        m.setattr(surface_tensor, "CELL_MIN_POINTS", 1)
        forced, _ = cells.evaluate(P, gradient=False)
    assert np.abs(forced - ref).max() <= 1e-13 * np.abs(ref).max()


@pytest.mark.parametrize("where", ["term by term", "one cell"])
def test_a_call_makes_no_work_array_much_above_its_bound(where):
    """5-D cubic, 6 outputs: 1,024 terms a point, so 4,000 points gathered at once are 25 M floats
    (values) to 150 M (Jacobian). Within ``work_floats`` (2^21 floats, 16 MiB) the peak stays small,
    and the numbers are the same as one whole evaluation's to rounding."""
    import tracemalloc

    stations = (8,) * 5 if where == "term by term" else (4,) * 5   # 3,125 cells, or 1 cell of all points
    spline = random_spline((3,) * 5, stations, m=6, seed=2)
    P = np.random.default_rng(5).random((4000, 5)) * (3.0 if where == "term by term" else 1.0)
    cells = CellContraction(spline)
    tracemalloc.start()
    values, jac = cells.evaluate(P, gradient=True, work_floats=1 << 21)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    out = values.nbytes + jac.nbytes
    assert peak - out < 8 * (1 << 21) * 4, f"{peak / 2**20:.0f} MiB at peak"
    ref, ref_jac = spline.evaluate(P[:500], gradient=True)
    assert np.abs(values[:500] - ref).max() <= 1e-13 * np.abs(ref).max()
    assert np.abs(jac[:500] - ref_jac).max() <= 1e-13 * np.abs(ref_jac).max()
