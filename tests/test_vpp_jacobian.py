"""Exact Jacobians of the VPP (issue 19 item 6): forward-mode derivatives through the readers' gradients.

The truth is the plain force model differenced centrally (step 1e-6 in the
state's units, truncation error ~1e-10 of the derivatives' scale), on the
committed demo release, which holds twist rates (the module fixture of
tests/test_vpp.py has none), at random states of both tacks, both regimes
and a VMG condition; and the forward-difference solver's polar.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT

from coefpack import load_pack
from coefpack.vpp import jets as J
from coefpack.vpp import physics
from coefpack.vpp.boat import STATE_NAMES, default_boat_path, load_boat
from coefpack.vpp.models import Halfspaces, models_from_pack
from coefpack.vpp.polar import best_per_condition, run_conditions, speed_conditions
from coefpack.vpp.solve import Condition, Problem, stacked_vectors

RELEASE = ROOT / "fits" / "releases" / "nacra17-demo" / "1.3.6"
CONDITIONS = (Condition(12.0, "upwind", twa_deg=60.0), Condition(14.0, "downwind", twa_deg=130.0, side=-1),
              Condition(6.0, "upwind", twa_range_deg=(30.0, 60.0), mode="displacement"),
              Condition(16.0, "upwind", twa_deg=45.0, side=-1, mode="flying"))
OUTPUTS = ("res_fx_n", "res_fy_n", "res_fz_n", "res_mx_nm", "res_my_nm", "res_mz_nm", "awa_deg", "aws_mps",
           "vmg_mps", "twist_applied_deg", "buoyancy_lee_m3", "buoyancy_wind_m3", "fly_rudder_wind_mm",
           "lift_board_lee_n", "heeling_moment_nm")


@pytest.fixture(scope="module")
def release():
    pack = load_pack(RELEASE)
    boat = load_boat(default_boat_path())
    return boat, models_from_pack(pack, boat)


def _central(models, boat, p, x, name, key, h=1e-6):
    step = lambda s: physics.evaluate(models, boat, p.cond.sail_set, p.tws_mps, p.side,  # noqa: E731
                                      {**x, name: x[name] + s})[key]
    return (step(h) - step(-h)) / (2 * h)


def test_the_force_models_derivatives_are_its_central_differences(release):
    boat, models = release
    assert models.tangents and models.sail("upwind").twist_available
    rng = np.random.default_rng(5)
    for cond in CONDITIONS:
        p = Problem(models, boat, cond)
        x = p.states(0.15 + 0.7 * rng.random((6, len(p.free))))
        x["twist_deg"] = np.abs(x["twist_deg"]) + 1.0     # twist acting on some rows
        plain = physics.evaluate(models, boat, cond.sail_set, p.tws_mps, p.side, x)
        out = physics.evaluate(models, boat, cond.sail_set, p.tws_mps, p.side, physics.seeded(x))
        for key in OUTPUTS:
            np.testing.assert_array_equal(J.value(out[key]), plain[key])      # the values bit for bit
            # an output that depends on no state variable (twist without rates) stays an array
            d = out[key].d if J.is_jet(out[key]) else np.zeros(np.shape(plain[key]) + (len(STATE_NAMES),))
            scale = np.max(np.abs(d)) + 1e-12
            for i, name in enumerate(STATE_NAMES):
                np.testing.assert_allclose(d[:, i], _central(models, boat, p, x, name, key),
                                           rtol=0, atol=2e-7 * scale, err_msg=f"{cond} d {key} / d {name}")


def test_the_problems_exact_jacobians_are_its_forward_differences_to_their_error(release):
    boat, models = release
    rng = np.random.default_rng(11)
    for cond in CONDITIONS:
        exact = Problem(models, boat.with_changes(solver_jacobian="analytic"), cond)
        diff = Problem(models, boat, cond)
        assert exact.analytic and not diff.analytic
        for z in 0.2 + 0.6 * rng.random((3, len(exact.free))):
            a, b = exact._at(z), diff._at(z)
            for va, vb in zip(a[:3], b[:3]):
                np.testing.assert_array_equal(va, vb)                   # the same values
            for ja, jb in zip(a[3:], b[3:]):
                # forward differences of step 1e-7 in z: error ~ 1e-7 times the curvature
                np.testing.assert_allclose(ja, jb, rtol=0, atol=2e-4 * (np.max(np.abs(ja)) + 1e-9))


def test_a_stacked_rows_derivatives_are_the_row_alone_bit_for_bit(release):
    boat, models = release
    problems = [Problem(models, boat, c) for c in CONDITIONS if c.side == 1]
    rng = np.random.default_rng(2)
    rows = [rng.random((k, len(p.free))) for p, k in zip(problems, (3, 1, 4))]
    xs = [p.states(r) for p, r in zip(problems, rows)]
    x = physics.seeded({k: np.concatenate([xi[k] for xi in xs]) for k in xs[0]})
    sets = [p.cond.sail_set for p, r in zip(problems, rows) for _ in r]
    tws = np.concatenate([np.full(len(r), p.tws_mps) for p, r in zip(problems, rows)])
    stacked = stacked_vectors(problems, [len(r) for r in rows], physics.evaluate(models, boat, sets, tws, 1, x), x)
    for p, r, vec in zip(problems, rows, stacked):
        for i in range(len(r)):
            xi = physics.seeded(p.states(r[i:i + 1]))
            alone = p.scaled_vectors(physics.evaluate(models, boat, p.cond.sail_set, p.tws_mps, 1, xi), xi)
            for a, b in zip(alone, vec):
                np.testing.assert_array_equal(a.d, b.d[i:i + 1])


def test_the_aero_readers_gradient_is_its_central_differences():
    aero = load_pack(RELEASE).aero("upwind")
    lo, hi = aero.twist_validity["awa_deg"]
    t_lo, t_hi = aero.twist_validity["twist_deg"]
    awa = np.linspace(lo + 1.0, hi - 1.0, 7)
    flat, twist = np.linspace(0.3, 0.95, 7), np.linspace(max(t_lo, 0.0) + 0.1, t_hi - 0.1, 7)
    g = aero.sailed_gradient(awa, flat, twist)
    h = 1e-6
    for j, (name, arg) in enumerate((("awa_deg", 0), ("flat", 1), ("twist_deg", 2))):
        up, down = [list((awa, flat, twist)) for _ in range(2)]
        up[arg], down[arg] = up[arg] + h, down[arg] - h
        for key in ("cl", "cd", "cs", "ml", "md", "ms", "vce"):
            fd = (aero.sailed(*up)[key] - aero.sailed(*down)[key]) / (up[arg] - down[arg])
            np.testing.assert_allclose(g[key][j], fd, rtol=1e-6, atol=1e-8, err_msg=f"d {key} / d {name}")
    # twist derivatives hold at zero twist (the rates), and the refusals are sailed()'s
    g0 = aero.sailed_gradient(awa, 1.0, 0.0)
    np.testing.assert_allclose(g0["cd"][2], aero.dcd_dtwist_per_deg)
    with pytest.raises(Exception, match="flat must lie in"):
        aero.sailed_gradient(awa, 1.5, 0.0)


def test_the_foil_readers_gradients_at_once_are_each_gradient():
    foil = load_pack(RELEASE).foil("daggerboard")
    lo, hi = np.asarray(foil.validity.lower), np.asarray(foil.validity.upper)
    pts = lo + (hi - lo) * np.random.default_rng(4).random((9, 4))
    together = foil.gradients(*pts.T)
    for q, g in zip(("al_m2", "ad_m2", "as_m2"), together):
        for a, b in zip(g, foil.gradient(q, *pts.T)):
            np.testing.assert_array_equal(a, b)
    for call in (lambda: foil.gradient("lift", *pts.T), lambda: foil.gradients(*pts.T, only=("al_m2", "lift"))):
        with pytest.raises(KeyError, match="unknown force area 'lift'"):
            call()


def test_the_hull_margin_derivative_is_its_central_differences():
    rng = np.random.default_rng(8)
    hs = Halfspaces(rng.random(4), 1.0 + rng.random(4), rng.standard_normal((9, 4)), rng.standard_normal(9))
    x = rng.random((5, 4)) * 2.0
    m = hs.margin(J.stack(J.seeds(list(x.T)), -1))
    np.testing.assert_array_equal(m.v, hs.margin(x))
    for j in range(4):
        e = np.zeros(4)
        e[j] = 1e-7
        np.testing.assert_allclose(m.d[:, j], (hs.margin(x + e) - hs.margin(x - e)) / 2e-7, rtol=1e-6, atol=1e-8)


def test_jets_differentiate_a_composite_of_every_operation():
    rng = np.random.default_rng(1)
    a, b, c = (rng.random(6) + 0.5 for _ in range(3))

    def f(a, b, c):
        v = J.stack([J.sin(a) * b, J.cos(b) / c, J.hypot(a, c) - 2.0 * J.arctan2(b, a)], -1)
        w = J.stack([c ** 1.5, J.exp(-a), J.log(b) + J.degrees(J.radians(c))], -1)
        m = physics._matrix({(0, 0): a, (0, 1): b, (1, 1): 1.0, (1, 2): c, (2, 0): -a * b, (2, 2): J.sin(c)})
        u = J.cross(v, w) / J.norm(w) + J.matvec(m, v) - J.matvec_t(J.matmul(m, m), w)
        r = J.dot(u, v) + J.apply_const(u, np.array([1.0, -2.0, 0.5]))
        return J.where(J.value(a) > 1.0, r, J.maximum(r - 3.0, 0.0)) + J.concatenate([r[:3], 1.0 / r[3:]])

    out = f(*J.seeds([a, b, c]))
    np.testing.assert_array_equal(out.v, f(a, b, c))
    for i in range(3):
        e = [np.zeros(6)] * 3
        e[i] = np.full(6, 1e-6)
        fd = (f(*(x + s for x, s in zip((a, b, c), e))) - f(*(x - s for x, s in zip((a, b, c), e)))) / 2e-6
        np.testing.assert_allclose(out.d[:, i], fd, rtol=1e-6, atol=1e-8)


def test_a_polar_with_exact_jacobians_has_the_optima_of_forward_differences(release, monkeypatch):
    boat, models = release
    conds = speed_conditions(boat, [7.0, 13.0], [45.0, 90.0, 140.0])
    seeded, calls = physics.seeded, []
    monkeypatch.setattr(physics, "seeded", lambda x: calls.append(1) or seeded(x))
    runs, seeded_calls = {}, {}
    for j in ("differences", "analytic"):
        calls.clear()
        runs[j] = best_per_condition(run_conditions(models, boat.with_changes(solver_jacobian=j), conds, workers=1))
        seeded_calls[j] = len(calls)
    assert seeded_calls["differences"] == 0 < seeded_calls["analytic"]    # each polar took its own path
    exact, diff = runs["analytic"], runs["differences"]
    assert [(r["tws_kts"], r["twa_deg"], r["feasible"]) for r in exact] == [
        (r["tws_kts"], r["twa_deg"], r["feasible"]) for r in diff]
    ok = [i for i, r in enumerate(diff) if r["feasible"]]
    assert ok
    np.testing.assert_allclose([exact[i]["u_kts"] for i in ok], [diff[i]["u_kts"] for i in ok], rtol=1e-3)
    for r in exact:
        if r["feasible"]:
            assert r["max_residual_fraction"] <= boat.tolerance
