"""The hull test through the cell tree (pipeline/pack/hullcells.py) answers exactly as the plain facet test.

The truth is the rule of docs/pack-format.md ("Validity"), written out here:
outside when any ``s_i < -1e-9`` or ``s_i > 1 + 1e-9``, or any facet has
``a · s + b > 1e-7``, for Qhull's facets of random point sets in 2, 3 and 5
dimensions. The points probe every branch: on facets, 1e-12 either side of
the 1e-7 tolerance, across facets, at the box tolerance, outside the box and
at random.
"""

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from coefpack.pipeline.pack import hullcells, numerics

FACET_TOLERANCE = 1e-7
BOX_TOLERANCE = 1e-9


def plain_outside(s, eq):
    """docs/pack-format.md's rule, point by point and facet by facet."""
    box = np.any((s < -BOX_TOLERANCE) | (s > 1 + BOX_TOLERANCE), axis=1)
    return box | np.any(s @ eq[:, :-1].T + eq[:, -1] > FACET_TOLERANCE, axis=1)


def hull_case(d, n, seed):
    """Validity of ``n`` random points in ``d`` inputs (units unlike, so the scaling matters)."""
    rng = np.random.default_rng(seed)
    lower, upper = np.arange(1.0, d + 1), np.arange(1.0, d + 1) * 10
    X = lower + rng.random((n, d)) ** 1.5 * (upper - lower)  # denser near the lower corner
    s = (X - X.min(axis=0)) / np.ptp(X, axis=0)
    hull = ConvexHull(s)
    return numerics.Validity(tuple(f"x{i}" for i in range(d)), X.min(axis=0), X.max(axis=0),
                             hull.equations), hull, s


def probe_points(hull, s, rng, n_random):
    """Scaled points on, near and across the facets, at and beyond the box edges, and uniform ones."""
    eq = hull.equations
    centroids = s[hull.simplices].mean(axis=1)  # on each facet
    offsets = np.array([-1e-3, -1e-7, 0.0, FACET_TOLERANCE - 1e-12, FACET_TOLERANCE + 1e-12, 2e-7, 1e-3])
    near = (centroids[:, None, :] + offsets[None, :, None] * eq[:, None, :-1]).reshape(-1, s.shape[1])
    box_edges = np.clip(rng.random((2000, s.shape[1])), 0, 1)
    axis = rng.integers(0, s.shape[1], size=box_edges.shape[0])
    box_edges[np.arange(axis.size), axis] = rng.choice([-2e-9, -0.5e-9, 0.0, 1.0, 1 + 0.5e-9, 1 + 2e-9],
                                                       size=axis.size)
    return np.vstack([s, centroids, near, box_edges, rng.random((n_random, s.shape[1])),
                      -0.1 + 1.2 * rng.random((n_random // 4, s.shape[1]))])


@pytest.mark.parametrize("d, n", [(2, 300), (3, 400), (5, 500)])
def test_cell_tree_answers_as_the_plain_test(d, n, monkeypatch):
    validity, hull, s = hull_case(d, n, seed=d)
    rng = np.random.default_rng(100 + d)
    pts = probe_points(hull, s, rng, n_random=40_000)
    truth = plain_outside(pts, hull.equations)
    in_box = ~np.any((pts < -BOX_TOLERANCE) | (pts > 1 + BOX_TOLERANCE), axis=1)
    with monkeypatch.context() as m:  # small leaves and a small root: deep trees, every kind of node
        m.setattr(hullcells, "LEAF_FACETS", 0)
        m.setattr(hullcells, "MAX_DEPTH", 5)
        m.setattr(hullcells, "ROOT_CELLS", 2 ** d)
        deep = hullcells.HullCells(normals=hull.equations[:, :-1], offsets=hull.equations[:, -1],
                                   tolerance=FACET_TOLERANCE, box_tolerance=BOX_TOLERANCE)
    assert set(np.unique(deep.status)) == {hullcells.INSIDE, hullcells.OUTSIDE, hullcells.MIXED, hullcells.SPLIT}
    assert deep.status.size > 2 ** d * 2 ** d  # split at least twice below the root
    np.testing.assert_array_equal(deep.outside(pts[in_box]), truth[in_box])
    # Through Validity, in the inputs' own units, with the tree of the default shape (built whatever
    # the facet count: a 2-D hull has too few for the default threshold).
    monkeypatch.setattr(numerics, "CELL_TREE_MIN_WORK", 0)
    X = validity.lower + pts * (validity.upper - validity.lower)
    np.testing.assert_array_equal(validity.outside(X), truth)
    assert validity.__dict__.get("_tree") is not None
    X[:3, 0] = [np.nan, np.inf, -np.inf]  # outside() (not check()) takes them: the plain test's answer
    with np.errstate(invalid="ignore"):
        want = plain_outside((X - validity.lower) / (validity.upper - validity.lower), hull.equations)
    np.testing.assert_array_equal(validity.outside(X), want)
    # Both sides of the tolerance were probed, and both answers occur among the near-facet points.
    assert 0.05 < truth.mean() < 0.95


def test_small_calls_test_every_facet_and_agree():
    validity, hull, s = hull_case(5, 300, seed=7)
    rng = np.random.default_rng(8)
    pts = probe_points(hull, s, rng, n_random=200)
    X = validity.lower + pts * (validity.upper - validity.lower)
    for chunk in np.array_split(np.arange(pts.shape[0]), 400):  # ~30 points a call: below the tree
        np.testing.assert_array_equal(validity.outside(X[chunk]), plain_outside(pts[chunk], hull.equations))
    assert validity.__dict__.get("_tree") is None


def test_check_refuses_the_same_points_with_the_tree():
    validity, hull, s = hull_case(3, 200, seed=11)
    inside = s[hull.vertices[:1]] * 0.5 + 0.5 * s.mean(axis=0)  # between a vertex and the centroid
    X = validity.lower + np.repeat(inside, 50_000, axis=0) * (validity.upper - validity.lower)
    assert not validity.check(X, extrapolate=False, model="m").any()
    X[123] = validity.lower + (s.mean(axis=0) + 2.0 * (s[hull.vertices[0]] - s.mean(axis=0))) * (
        validity.upper - validity.lower)  # beyond a vertex: inside the box only if the hull is not
    truth = plain_outside((X - validity.lower) / (validity.upper - validity.lower), hull.equations)
    assert truth[123] and truth.sum() == 1  # a vertex is extreme: twice as far out is outside the hull
    with pytest.raises(numerics.OutOfRangeError, match="1 point"):
        validity.check(X, extrapolate=False, model="m")
    np.testing.assert_array_equal(validity.check(X, extrapolate=True, model="m"), truth)
