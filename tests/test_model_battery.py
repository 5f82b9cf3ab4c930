"""One battery, run the same way over every reader model of a demo build.

In the spirit of scikit-learn's ``check_estimator``: each model family of the
pack reader contract (``pack.aero(...).coefficients`` and ``.sailed``,
``pack.foil(...).force_areas``, ``pack.hull().resistance_n``,
``pack.surface(...).predict``) is wrapped in a :class:`Case` that only uses
the public reader API, and every check runs over every case:

* broadcasting of scalar, 1-D, 2-D and mixed-shape inputs,
* points outside the validity range raise ``numerics.OutOfRangeError``;
  ``extrapolate=True`` marks exactly the outside points,
* NaN and infinite inputs are refused with an error naming the input,
* gradients, where a model offers them, match central finite differences,
* evaluation is deterministic (bit for bit), and a model rebuilt from its
  JSON document, or from a fresh ``load_pack``, gives identical values.

The demo campaign is built once per session (the shared ``demo_build``
fixture of ``conftest.py``). ``sailed`` is exercised at ``twist_deg = 0``:
it checks ``awa_deg`` and ``flat`` against their ranges but not the twist,
so twist has no outside to test. Inside points are drawn in each model's validity box and
kept where the model's own hull test accepts them; outside points are built
beyond the box, which is outside whatever hull the model keeps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import pytest

from coefpack import load_pack
from coefpack.pipeline.pack import numerics
from coefpack.synthetic import ac75

@pytest.fixture(scope="session")
def demo_pack_dir(demo_build):
    """The session's demo build (``conftest.demo_build``: every stage, empty cache)."""
    return demo_build


@pytest.fixture(scope="session")
def demo_pack(demo_pack_dir):
    return load_pack(demo_pack_dir)


# --------------------------------------------------------------------------- #
# Cases: the public API of each model family behind one calling convention
# --------------------------------------------------------------------------- #
def _mask(result, shape):
    mask = getattr(result, "extrapolated", None)
    return np.zeros(shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)


@dataclass(frozen=True)
class Case:
    """One evaluation method of one model in the pack.

    ``call(model, inputs, extrapolate)`` returns ``(outputs, mask)``: a dict of
    output name -> ndarray and the ``extrapolated`` mask. ``gradient(model,
    inputs)`` (optional) returns ``{(output, input): ndarray}``.
    """

    key: str
    method: str
    get: Callable
    inputs: Callable          # model -> tuple of input names
    box: Callable             # model -> (lower, upper) over the inputs
    call: Callable
    gradient: Callable | None = None

    @property
    def id(self) -> str:
        return f"{self.key}.{self.method}"


def _validity_box(m):
    return np.asarray(m.validity.lower, float), np.asarray(m.validity.upper, float)


def _aero_coefficients(m, x, extrapolate):
    ev = m.coefficients(x["awa_deg"], extrapolate=extrapolate)
    return {k: np.asarray(v) for k, v in ev.items()}, _mask(ev, np.shape(x["awa_deg"]))


def _aero_sailed(m, x, extrapolate):
    ev = m.sailed(x["awa_deg"], x["flat"], 0.0, extrapolate=extrapolate)
    shape = np.broadcast_shapes(np.shape(x["awa_deg"]), np.shape(x["flat"]))
    return {k: np.asarray(v) for k, v in ev.items()}, _mask(ev, shape)


def _sailed_box(m):
    lo, hi = _validity_box(m)
    return np.r_[lo, 0.0], np.r_[hi, 1.0]


FOIL_INPUTS = ("u_mps", "leeway_deg", "pitch_deg", "fly_mm")


def _foil_call(m, x, extrapolate):
    fa = m.force_areas(*(x[n] for n in FOIL_INPUTS), extrapolate=extrapolate)
    shape = np.broadcast_shapes(*(np.shape(x[n]) for n in FOIL_INPUTS))
    return {k: np.asarray(v) for k, v in fa._asdict().items()}, _mask(fa, shape)


def _foil_gradient(m, x):
    out = {}
    for q in ("al_m2", "ad_m2", "as_m2"):
        g = m.gradient(q, *(x[n] for n in FOIL_INPUTS))
        for n, v in zip(FOIL_INPUTS, g):
            out[(q, n)] = np.asarray(v)
    return out


HULL_INPUTS = ("u_mps", "buoyancy_m3")


def _hull_call(m, x, extrapolate):
    r = m.resistance_n(x["u_mps"], x["buoyancy_m3"], extrapolate=extrapolate)
    shape = np.broadcast_shapes(np.shape(x["u_mps"]), np.shape(x["buoyancy_m3"]))
    return {"resistance_n": np.asarray(r)}, _mask(r, shape)


def _hull_gradient(m, x):
    g = m.resistance_gradient(x["u_mps"], x["buoyancy_m3"])
    return {("resistance_n", "u_mps"): np.asarray(g[1]), ("resistance_n", "buoyancy_m3"): np.asarray(g[2])}


def _surface_call(m, x, extrapolate):
    ev = m.predict(**x, extrapolate=extrapolate)
    shape = np.broadcast_shapes(*(np.shape(v) for v in x.values()))
    return {k: np.asarray(v) for k, v in ev.items()}, _mask(ev, shape)


def _surface_gradient(m, x):
    g = m.gradient(**x)
    return {(o, i): np.asarray(v) for o, d in g.items() for i, v in d.items()}


CASES = [
    *[Case(f"aero/{s}", "coefficients", lambda p, s=s: p.aero(s), lambda m: ("awa_deg",), _validity_box,
           _aero_coefficients) for s in ("upwind", "downwind")],
    Case("aero/upwind", "sailed", lambda p: p.aero("upwind"), lambda m: ("awa_deg", "flat"), _sailed_box,
         _aero_sailed),
    *[Case(f"foil/{f}", "force_areas", lambda p, f=f: p.foil(f), lambda m: FOIL_INPUTS, _validity_box,
           _foil_call, _foil_gradient) for f in ("daggerboard", "rudder")],
    Case("hull", "resistance_n", lambda p: p.hull(), lambda m: HULL_INPUTS, _validity_box, _hull_call,
         _hull_gradient),
    Case("surface/bem-sails", "predict", lambda p: p.surface("bem-sails"), lambda m: tuple(m.inputs),
         _validity_box, _surface_call, _surface_gradient),
]
IDS = [c.id for c in CASES]


def inside_points(case: Case, m, n: int = 24, seed: int = 0) -> np.ndarray:
    """``n`` points inside the model's validity range, shape (n, d)."""
    lo, hi = case.box(m)
    names = case.inputs(m)
    rng = np.random.default_rng(seed)
    # Shrunk by 2 % per side so that finite-difference steps stay inside too.
    P = lo + (0.02 + 0.96 * rng.random((40 * n, lo.size))) * (hi - lo)
    validity = m.validity
    k = len(validity.names)
    if tuple(validity.names) == tuple(names[:k]):
        P = P[~validity.outside(P[:, :k])]
    assert P.shape[0] >= n, f"{case.id}: too few random points inside the hull"
    return P[:n]


def outside_points(case: Case, m) -> tuple[np.ndarray, np.ndarray]:
    """Points beyond the validity box on one input each (and one inside point first).

    Returns ``(points, outside)``; below the lower bound only where that stays
    positive for a positive quantity (speeds, volumes).
    """
    lo, hi = case.box(m)
    base = inside_points(case, m, n=1, seed=1)[0]
    rows, out = [base], [False]
    for i in range(lo.size):
        span = hi[i] - lo[i]
        for v in (hi[i] + 0.1 * span, lo[i] - 0.1 * span):
            if v <= 0 < lo[i]:
                continue
            p = base.copy()
            p[i] = v
            rows.append(p)
            out.append(True)
    return np.array(rows), np.array(out)


def as_inputs(case, m, P, shape=None) -> dict:
    names = case.inputs(m)
    return {n: (P[:, i] if shape is None else P[:, i].reshape(shape)) for i, n in enumerate(names)}


@pytest.fixture(params=CASES, ids=IDS)
def case(request, demo_pack):
    return request.param, request.param.get(demo_pack)


# Only the models that offer a gradient: a test generated for the others could only skip.
GRADIENT_CASES = [c for c in CASES if c.gradient is not None]


@pytest.fixture(params=GRADIENT_CASES, ids=[c.id for c in GRADIENT_CASES])
def gradient_case(request, demo_pack):
    return request.param, request.param.get(demo_pack)


# --------------------------------------------------------------------------- #
# The battery
# --------------------------------------------------------------------------- #
def test_inside_points_evaluate_to_finite_unmarked_values(case):
    c, m = case
    P = inside_points(c, m)
    values, mask = c.call(m, as_inputs(c, m, P), False)
    assert values and all(v.shape == (P.shape[0],) and np.all(np.isfinite(v)) for v in values.values())
    _, mask = c.call(m, as_inputs(c, m, P), True)
    assert mask.shape == (P.shape[0],) and not mask.any()


def test_broadcasting_scalar_1d_2d_and_mixed_shapes(case):
    c, m = case
    P = inside_points(c, m, n=12)
    flat, _ = c.call(m, as_inputs(c, m, P), False)
    # scalars -> 0-d results equal to the element of the 1-D evaluation
    scalar, smask = c.call(m, {n: float(v[0]) for n, v in as_inputs(c, m, P).items()}, False)
    for k, v in scalar.items():
        assert v.shape == () and smask.shape == ()
        np.testing.assert_allclose(v, flat[k][0], rtol=1e-13, atol=0)
    # 2-D arrays of one shape -> that shape
    grid, gmask = c.call(m, as_inputs(c, m, P, shape=(3, 4)), False)
    for k, v in grid.items():
        assert v.shape == (3, 4) and gmask.shape == (3, 4)
        np.testing.assert_allclose(v, flat[k].reshape(3, 4), rtol=1e-13, atol=0)
    # mixed shapes broadcast against each other: (3, 1) with (4,) -> (3, 4)
    # (a one-input model keeps its (3, 1) column)
    names = c.inputs(m)
    mixed = {n: (P[:3, i].reshape(3, 1) if i == 0 else P[3:7, i]) for i, n in enumerate(names)}
    shape = (3, 4) if len(names) > 1 else (3, 1)
    got, mmask = c.call(m, mixed, True)
    arrays = np.broadcast_arrays(*(mixed[n] for n in names))
    Q = np.column_stack([a.ravel() for a in arrays])
    want, wmask = c.call(m, as_inputs(c, m, Q), True)
    assert mmask.shape == shape and np.array_equal(mmask.ravel(), wmask)
    for k, v in got.items():
        assert v.shape == shape
        np.testing.assert_allclose(v.ravel(), want[k], rtol=1e-13, atol=0)


def test_out_of_range_raises_and_extrapolate_marks_exactly_the_outside_points(case):
    c, m = case
    P, outside = outside_points(c, m)
    assert outside.sum() >= 2
    for j in np.flatnonzero(outside):
        with pytest.raises(numerics.OutOfRangeError, match="extrapolate=True"):
            c.call(m, as_inputs(c, m, P[j:j + 1]), False)
    values, mask = c.call(m, as_inputs(c, m, P), True)
    assert np.array_equal(mask, outside)
    assert all(np.all(np.isfinite(v)) for v in values.values())
    # the inside point's value does not depend on what else was evaluated with it
    alone, _ = c.call(m, as_inputs(c, m, P[:1]), False)
    for k, v in alone.items():
        np.testing.assert_allclose(values[k][:1], v, rtol=1e-13, atol=0)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_inputs_are_refused_naming_the_input(case, bad):
    c, m = case
    P = inside_points(c, m, n=4)
    for i, name in enumerate(c.inputs(m)):
        Q = P.copy()
        Q[2, i] = bad
        for extrapolate in (False, True):
            with pytest.raises(ValueError, match=name):
                c.call(m, as_inputs(c, m, Q), extrapolate)


def test_gradients_match_central_differences(gradient_case):
    c, m = gradient_case
    P = inside_points(c, m, n=16, seed=3)
    names = c.inputs(m)
    grad = c.gradient(m, as_inputs(c, m, P))
    lo, hi = c.box(m)
    span = hi - lo
    base, _ = c.call(m, as_inputs(c, m, P), False)
    for i, name in enumerate(names):
        h = 1e-6 * span[i]
        up, dn = P.copy(), P.copy()
        up[:, i] += h
        dn[:, i] -= h
        vu, _ = c.call(m, as_inputs(c, m, up), True)
        vd, _ = c.call(m, as_inputs(c, m, dn), True)
        for out in base:
            fd = (vu[out] - vd[out]) / (2 * h)
            g = grad[(out, name)]
            # compare changes across the box, relative to the output's largest
            scale = max(np.abs(grad[(out, n)] * span[j]).max() for j, n in enumerate(names))
            err = np.abs(g - fd).max() * span[i] / max(scale, 1e-300)
            assert err <= 1e-6, (c.id, out, name, err)


def test_evaluation_is_deterministic_and_survives_reload(case, demo_pack_dir):
    c, m = case
    P = inside_points(c, m, seed=4)
    first, _ = c.call(m, as_inputs(c, m, P), False)
    again, _ = c.call(m, as_inputs(c, m, P), False)
    rebuilt = type(m).from_dict(load_pack(demo_pack_dir).document(c.key))  # JSON -> model
    reloaded = c.get(load_pack(demo_pack_dir))                              # fresh pack
    for other in (again, c.call(rebuilt, as_inputs(c, m, P), False)[0],
                  c.call(reloaded, as_inputs(c, m, P), False)[0]):
        assert set(other) == set(first)
        for k in first:
            assert np.array_equal(other[k], first[k]), (c.id, k)
    if hasattr(m, "to_dict"):
        copy = type(m).from_dict(m.to_dict())
        for k, v in c.call(copy, as_inputs(c, m, P), False)[0].items():
            assert np.array_equal(v, first[k])


# --------------------------------------------------------------------------- #
# The demo sweep against its generator
# --------------------------------------------------------------------------- #
def test_demo_surface_reproduces_its_sweep_and_the_generator(demo_pack):
    """The pack's bem-sails surface passes through every CSV point (moved to the VPP
    origin here, independently) and is within 1e-4 of each output's range of the
    generator's function at off-grid points (measured: 2.1e-5)."""
    surf = demo_pack.surface("bem-sails")
    table = demo_pack.table("sweep-bem-sails").to_pydict()
    X = np.column_stack([table[n] for n in ac75.INPUTS])
    Y = np.column_stack([table[n] for n in ac75.OUTPUTS])
    lever = (np.asarray(ac75.MOMENT_POINT_M) - np.asarray(ac75.VPP_ORIGIN_M)) / ac75.REFERENCE_LENGTH_M
    Y[:, 3:] += np.cross(np.broadcast_to(lever, Y[:, :3].shape), Y[:, :3])
    got = surf.predict(**{n: X[:, i] for i, n in enumerate(ac75.INPUTS)})
    for j, o in enumerate(ac75.OUTPUTS):
        assert np.abs(got[o] - Y[:, j]).max() <= 1e-9 * np.abs(Y[:, j]).max(), o
    P = surf.validity.lower + np.random.default_rng(6).random((4000, 5)) * (surf.validity.upper
                                                                              - surf.validity.lower)
    cf, cm = ac75.coefficients_about(ac75.VPP_ORIGIN_M, *P.T)
    truth = np.column_stack([cf, cm])
    pred = surf.predict(**{n: P[:, i] for i, n in enumerate(ac75.INPUTS)})
    for j, o in enumerate(ac75.OUTPUTS):
        assert np.abs(pred[o] - truth[:, j]).max() <= 1e-4 * np.ptp(Y[:, j]), o
