"""The pack readers' per-call fast paths (issue 19 item 6) give the numbers of the general algorithms.

Truths: The NURBS Book's algorithm A2.2 (Piegl & Tiller, 2nd ed., 1997) written
out one point and one basis function at a time in plain Python floats, with its
own knot-interval rule (``test_pack_format.basis``; the same products and sums,
so bit for bit), the partition of unity of a B-spline basis, separate evaluations of
each curve, and each point evaluated on its own against the batched call.
"""

from __future__ import annotations

import numpy as np
import pytest

from coefpack import load_pack
from coefpack.pipeline.pack import numerics

from conftest import ROOT
from test_pack_format import basis as a22   # algorithm A2.2 for one point, as the format page gives it

RELEASE = ROOT / "fits" / "releases" / "nacra17-demo" / "1.1.0"


@pytest.mark.parametrize("degree", [0, 1, 2, 3, 4])
def test_local_basis_is_algorithm_a22_bit_for_bit(degree):
    rng = np.random.default_rng(degree)
    knots = np.r_[np.zeros(degree), np.sort(rng.random(9)), np.ones(degree)]
    x = np.r_[rng.random(40) * 1.4 - 0.2, knots[degree:-degree or None], 0.5]  # inside, beyond, on knots
    span = numerics.find_span(x, knots, degree)
    got = numerics.local_basis(x, knots, degree, span)
    spans, want = zip(*(a22(float(xi), knots.tolist(), degree) for xi in x))
    assert list(spans) == span.tolist()
    want = np.array(want)
    assert got.shape == (x.size, degree + 1)
    assert np.array_equal(got, want)
    inside = (x >= knots[0]) & (x <= knots[-1])
    assert np.allclose(got[inside].sum(axis=1), 1.0, rtol=0, atol=1e-14)  # partition of unity


def test_find_span_clamps_to_the_interior_intervals():
    knots = np.array([0.0, 0.0, 0.0, 0.0, 0.3, 0.7, 1.0, 1.0, 1.0, 1.0])
    span = numerics.find_span(np.array([-5.0, 0.0, 0.29, 0.3, 0.99, 1.0, 7.0]), knots, 3)
    assert span.tolist() == [3, 3, 3, 4, 5, 5, 5]


def _aero():
    return load_pack(RELEASE).aero("upwind")


def test_shared_basis_evaluation_equals_separate_calls_bit_for_bit():
    aero = _aero()
    curves = list(aero._curves.values())
    awa = np.linspace(aero.validity.lower[0] - 20.0, aero.validity.upper[0] + 20.0, 57)[:, None]
    shared = numerics.evaluate_shared(curves, awa)
    for spline, values in zip(curves, shared):
        assert np.array_equal(values, spline.evaluate(awa))
    for spline, (values, jac) in zip(curves, numerics.evaluate_shared(curves, awa, gradient=True)):
        expected = spline.evaluate(awa, gradient=True)
        assert np.array_equal(values, expected[0]) and np.array_equal(jac, expected[1])
    other = numerics.TensorBSpline((np.r_[0.0, 0.0, 1.0, 1.0],), (1,), np.ones((2, 1)))
    with pytest.raises(ValueError, match="do not share"):
        numerics.evaluate_shared([curves[0], other], awa)


def test_mixed_partial_is_the_central_difference_of_the_gradient():
    rng = np.random.default_rng(6)
    knots = (np.r_[0.0, 0.0, 0.0, 0.0, 0.4, 1.0, 1.0, 1.0, 1.0], np.r_[0.0, 0.0, 0.0, 0.3, 0.7, 1.0, 1.0, 1.0],
             np.r_[0.0, 0.0, 1.0, 1.0])
    spline = numerics.TensorBSpline(knots, (3, 2, 1), rng.standard_normal((5, 5, 2, 2)))
    pts, h = rng.random((8, 3)), 1e-6
    for i, j in ((0, 1), (1, 0), (0, 2), (2, 1)):
        e = np.zeros(3)
        e[j] = h
        fd = (spline.evaluate(pts + e, gradient=True)[1][:, :, i]
              - spline.evaluate(pts - e, gradient=True)[1][:, :, i]) / (2 * h)
        np.testing.assert_allclose(spline.mixed_partial(pts, i, j), fd, rtol=1e-6, atol=1e-7)
    with pytest.raises(ValueError, match="must differ"):
        spline.mixed_partial(pts, 1, 1)


@pytest.mark.parametrize("with_std", [False, True])
def test_sailed_batch_equals_each_point_alone(with_std):
    aero = _aero()
    lo, hi = aero.validity.lower[0], aero.validity.upper[0]
    rng = np.random.default_rng(7)
    awa = np.r_[lo + (hi - lo) * rng.random(10), lo - 3.0, hi + 4.0]   # two points outside the data
    flat = np.r_[rng.random(10), 1.0, 1.2]                              # and one flat outside [0, 1]
    batch = aero.sailed(awa, flat, 0.0, extrapolate=True, with_std=with_std)
    assert batch.extrapolated.tolist() == [False] * 10 + [True, True]
    for i in range(awa.size):
        one = aero.sailed(float(awa[i]), float(flat[i]), 0.0, extrapolate=True, with_std=with_std)
        assert set(one) == set(batch)
        for key in batch:
            assert np.array_equal(np.asarray(one[key]).ravel(), np.asarray(batch[key])[i:i + 1]), key
        assert bool(one.extrapolated) == batch.extrapolated[i]
    with pytest.raises(numerics.OutOfRangeError, match="outside the validity range"):
        aero.sailed(awa, flat, 0.0)


def test_twisted_sailed_batch_equals_each_point_alone_and_the_twist_range_is_a_copy():
    aero = _aero()
    tv = aero.twist_validity
    tv["twist_deg"] = (0.0, 0.0)                       # the caller's copy, not the reader's
    tv = aero.twist_validity
    lo, hi = tv["awa_deg"]
    awa = np.linspace(lo - 5.0, hi, 9)             # the first two below the rates' AWA, inside the data's
    assert aero.validity.lower[0] < lo - 5.0
    twist = np.linspace(tv["twist_deg"][0] + 1.0, tv["twist_deg"][1], 9)
    batch = aero.sailed(awa, 0.9, twist, extrapolate=True)
    assert batch.extrapolated.tolist() == (awa < lo).tolist() and batch.extrapolated[0]
    for i in range(awa.size):
        one = aero.sailed(float(awa[i]), 0.9, float(twist[i]), extrapolate=True)
        for key in batch:
            assert np.array_equal(np.asarray(one[key]).ravel(), batch[key][i:i + 1]), key
    with pytest.raises(numerics.OutOfRangeError, match="non-zero twist needs awa_deg"):
        aero.sailed(awa, 0.9, twist)


def test_same_shape_and_broadcast_inputs_agree_and_name_a_non_finite_input():
    pts, shape = numerics.broadcast_inputs(("a", "b"), (np.arange(3.0), np.full(3, 2.0)))
    pts_b, shape_b = numerics.broadcast_inputs(("a", "b"), (np.arange(3.0), 2.0))
    assert shape == shape_b == (3,) and np.array_equal(pts, pts_b) and pts.flags.c_contiguous
    for values in ((np.arange(3.0), np.array([1.0, np.nan, 2.0])), (np.arange(3.0), np.inf)):
        with pytest.raises(numerics.OutOfRangeError, match=r"^b: inputs must be finite numbers, not (nan|inf)"):
            numerics.broadcast_inputs(("a", "b"), values)


def test_foil_and_hull_batches_equal_each_point_alone_with_masks():
    pack = load_pack(RELEASE)
    rng = np.random.default_rng(11)
    for model, call in ((pack.foil("daggerboard"), "force_areas"), (pack.hull(), "resistance_n")):
        lo, hi = model.validity.lower, model.validity.upper
        pts = lo + (hi - lo) * (rng.random((12, lo.size)) * 1.2 - 0.1)   # some points past the box
        pts[:, 0] = np.maximum(pts[:, 0], 0.5 * lo[0] + 1e-3)            # positive speeds
        if call == "resistance_n":
            pts[:, 1] = np.maximum(pts[:, 1], 0.5 * lo[1])               # positive buoyancy
        batch = getattr(model, call)(*pts.T, extrapolate=True)
        arrays = batch if isinstance(batch, tuple) else (batch,)
        mask = model.validity.outside(pts)
        assert mask.any() and not mask.all()
        for i in range(pts.shape[0]):
            one = getattr(model, call)(*pts[i], extrapolate=True)
            for a, b in zip(one if isinstance(one, tuple) else (one,), arrays):
                assert np.array_equal(np.ravel(a), b[i:i + 1])
                assert bool(a.extrapolated) == bool(b.extrapolated[i]) == bool(mask[i])
