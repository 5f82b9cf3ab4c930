"""Hull resistance surface (seed 000 sec. 7, Fig. 15): reproduction, shape, accuracy, refusals."""

import json

import numpy as np
import pandas as pd
import pytest

from coefpack.pipeline import errors, records
from coefpack.pipeline.ingest import ingest
from coefpack.pipeline.pack import numerics
from coefpack.pipeline.pack.models.hull import HullModel
from coefpack.pipeline.stages import hull, hull_fit, hull_qa
from coefpack.synthetic import nacra17 as n17

from conftest import DEMO

BOAT = records.BoatConfig(E_m=2.5, P_m=8.7, I_m=6.6, J_m=1.8, geometric_span_m=9.86, rho_water_kgm3=1000.0)
CFG = records.HullConfig("cfd/hull.csv")
DEMO_U = np.arange(1.0, 11.0)                       # the demo's CFD matrix
DEMO_V = np.array([0.05, 0.1, 0.15, 0.2, 0.27, 0.34])
SEED_U, SEED_V = np.array([3.0, 6.0, 9.0]), np.array([0.1, 0.2, 0.34])   # seed 000 sec. 7


def grid_table(u_levels, v_levels, resistance=n17.hull_resistance):
    g = np.array([(a, b) for a in u_levels for b in v_levels], float)
    frame = pd.DataFrame({"case_id": [f"h{i:03d}" for i in range(len(g))], "u_mps": g[:, 0],
                          "buoyancy_m3": g[:, 1], "resistance_n": resistance(g[:, 0], g[:, 1])})
    return records.Table("cfd/hull.csv", frame, np.arange(len(g)) + 2, "hull")


def reader(out) -> HullModel:
    """The model as a VPP sees it: through JSON and the numpy-only reader."""
    return HullModel.from_dict(json.loads(json.dumps(out.models["hull"], allow_nan=False)))


@pytest.fixture(scope="module")
def demo():
    campaign = ingest(DEMO)
    out = hull.fit_hull(campaign.hull, campaign.config.hull, campaign.config.boat)
    return campaign.hull.frame, out, reader(out)


def dense(u_levels, v_levels, n_u=181, n_v=59):
    return np.meshgrid(np.linspace(u_levels[0], u_levels[-1], n_u),
                       np.linspace(v_levels[0], v_levels[-1], n_v), indexing="ij")


def test_demo_smooths_the_cfd_noise_it_was_generated_with(demo):
    # The demo's CFD carries 1 % multiplicative noise (truth/hull.json): the grouped CV picks a
    # smoothing fit, whose noise estimate must land near 1 % and whose fitted values at the cases
    # lie closer to the generator's truth than the noisy cases do.
    frame, out, model = demo
    u, v = frame["u_mps"].to_numpy(), frame["buoyancy_m3"].to_numpy()
    truth = n17.hull_resistance(u, v)
    fitted = model.resistance_n(u, v)
    data_err = np.sqrt(np.mean((frame["resistance_n"].to_numpy() / truth - 1) ** 2))
    fit_err = np.sqrt(np.mean((fitted / truth - 1) ** 2))
    assert fit_err < 0.95 * data_err     # an interpolant would give exactly data_err
    fit = out.models["hull"]["fit"]
    assert fit["method"] == "smoothing"
    assert 0.6 * 0.01 < fit["noise_std_rel"] < 1.5 * 0.01
    qa = out.qa["hull"]["cases"]
    assert np.allclose(qa["resistance_fit_n"], fitted, rtol=1e-12, atol=0)


def test_demo_monotone_in_buoyancy_on_dense_grid(demo):
    _, _, model = demo
    U, V = dense(DEMO_U, DEMO_V, 271, 291)
    R = model.resistance_n(U, V)
    assert np.all(np.diff(R, axis=1) > 0)
    g = model.resistance_gradient(U, V)
    assert np.all(g.dr_dbuoyancy_n_per_m3 > 0)
    # No spurious wiggles in speed either: resistance rises with speed everywhere.
    assert np.all(np.diff(R, axis=0) > 0)


def test_between_points_against_generator_truth(demo):
    # Bound: noise-free CFD on the demo matrix -> within 3 % of the generator's
    # resistance everywhere between the points (measured 2.85 %, at 1.45 m/s
    # where friction gives way to wave resistance); with the demo's 1 % CFD
    # noise the error stays below the largest noise of the data plus that 3 %.
    _, _, model = demo
    U, V = dense(DEMO_U, DEMO_V)
    truth = n17.hull_resistance(U, V)
    exact = reader(hull.fit_hull(grid_table(DEMO_U, DEMO_V), CFG, BOAT))
    assert np.max(np.abs(exact.resistance_n(U, V) / truth - 1.0)) < 0.03
    frame = demo[0]
    noise = np.max(np.abs(frame["resistance_n"] / n17.hull_resistance(frame["u_mps"], frame["buoyancy_m3"]) - 1))
    assert np.max(np.abs(model.resistance_n(U, V) / truth - 1.0)) < noise + 0.03


def test_coarse_seed_grid_spans_the_wave_hump():
    # Seed 000's 3 x 3 matrix brackets the hump (3.59 m/s) with 3, 6 and 9 m/s:
    # interpolating ln(R/q) over ln V keeps the error within 4 % (measured
    # 3.3 %) where a spline of R itself is 7.6 % off.
    U, V = dense(SEED_U, SEED_V)
    model = reader(hull.fit_hull(grid_table(SEED_U, SEED_V), CFG, BOAT))
    err = np.abs(model.resistance_n(U, V) / n17.hull_resistance(U, V) - 1.0)
    assert err.max() < 0.04
    assert np.all(np.diff(model.resistance_n(U, V), axis=1) > 0)


def test_qa_holds_points_and_surface_on_a_grid(demo):
    frame, out, model = demo
    qa = out.qa["hull"]
    json.dumps(qa, allow_nan=False)
    assert qa["cases"]["case_id"] == list(frame["case_id"])
    s = qa["surface"]
    gu, gv, R = np.array(s["u_mps"]), np.array(s["buoyancy_m3"]), np.array(s["resistance_n"])
    assert R.shape == (gu.size, gv.size)
    assert set(DEMO_U) <= set(np.round(gu, 12)) and set(DEMO_V) <= set(np.round(gv, 12))
    assert np.allclose(R, model.resistance_n(gu[:, None], gv[None, :]), rtol=1e-12)
    i, j = list(np.round(gu, 12)).index(6.0), list(np.round(gv, 12)).index(0.2)
    row = frame[(frame["u_mps"] == 6.0) & (frame["buoyancy_m3"] == 0.2)]["resistance_n"].item()
    assert R[i, j] == pytest.approx(row, rel=0.03)   # within 3x the demo's 1 % CFD noise
    # Leaving 3 m/s out, 2 and 4 m/s cannot predict the hump's rise: the grouped CV says so.
    cv = qa["cross_validation"]
    ref = {r["u_mps"]: r["max_rel_error"] for r in cv["leave_one_speed_out"]["levels"]}
    assert set(ref) == set(DEMO_U)
    assert ref[3.0] > ref[7.0]
    assert {r["buoyancy_m3"] for r in cv["leave_one_load_out"]["levels"]} == set(DEMO_V)
    assert [r["interior"] for r in cv["leave_one_load_out"]["levels"]] == [False] + [True] * 4 + [False]


def test_speed_refinement_warns_when_the_hump_falls_between_speeds():
    out = hull.fit_hull(grid_table([1.0, 2.0, 4.5, 7.0, 10.0], DEMO_V), CFG, BOAT)
    assert out.qa["hull"]["fit"]["loso_interior_max_rel_error"] > hull_qa.REFINE_WARN
    assert any("wave hump" in n for n in out.notes)


def test_monotone_constraint_keeps_resistance_rising_between_points():
    # Nearly flat in buoyancy at the middle speed, steep at the others: the
    # least-energy interpolant would dip between the data; the constrained one must not.
    def resistance(u, v):
        base = n17.hull_resistance(u, v)
        flat = n17.hull_resistance(u, 0.34) * (1.0 + 0.01 * (v - 0.34))
        return np.where(u == 5.0, flat, np.where(u == 9.0, base * (1 + 2.0 * (v - 0.1) ** 2 * u), base))

    table = grid_table([3.0, 5.0, 9.0], [0.1, 0.2, 0.34], resistance)
    U, V = dense([3.0, 9.0], [0.1, 0.34], 81, 241)
    # The stage's choice (three speeds leave the CV little to go on) stays monotone either way.
    model = reader(hull.fit_hull(table, CFG, BOAT))
    R = model.resistance_n(U, V)
    assert np.all(np.diff(R, axis=1) >= -1e-9 * R[:, 1:]) and np.all(np.diff(R, axis=0) > 0)
    # The interpolant itself: the constraints must be active and the points still met.
    f = table.frame
    u, v = f["u_mps"].to_numpy(), f["buoyancy_m3"].to_numpy()
    y = hull.log_drag_area(f["resistance_n"].to_numpy(), u, BOAT.rho_water_kgm3)
    fitter = hull_fit.HullSpline(u_levels=np.array([3.0, 5.0, 9.0]), w_levels=np.log([0.1, 0.2, 0.34]))
    B = fitter.design(u, np.log(v))
    free = np.linalg.lstsq(np.block([[2 * fitter.energy(1.0), B.T], [B, np.zeros((9, 9))]]),
                           np.concatenate([np.zeros(B.shape[1]), y]), rcond=None)[0][:B.shape[1]]
    assert np.min(fitter.G @ free - fitter.h) < 0          # unconstrained, it dips
    fit = fitter.fit(B=B, y=y, cells=np.arange(9), penalty=hull_fit.Penalty(1.0, 0.0, 0.0))
    assert fit.n_active > 0 and fit.interpolant
    assert np.max(np.abs(B @ fit.coef - y)) < 1e-6
    assert np.min(fitter.G @ fit.coef - fitter.h) > -1e-7


def test_gradient_matches_finite_differences(demo):
    _, _, model = demo
    u = np.array([1.3, 3.6, 5.0, 7.7, 9.9])
    v = np.array([0.06, 0.12, 0.2, 0.3, 0.33])
    g = model.resistance_gradient(u, v)
    h_u, h_v = 1e-6, 1e-8
    fd_u = (model.resistance_n(u + h_u, v) - model.resistance_n(u - h_u, v)) / (2 * h_u)
    fd_v = (model.resistance_n(u, v + h_v) - model.resistance_n(u, v - h_v)) / (2 * h_v)
    assert np.allclose(g.dr_du_n_per_mps, fd_u, rtol=1e-5)
    assert np.allclose(g.dr_dbuoyancy_n_per_m3, fd_v, rtol=1e-5)
    assert np.allclose(g.resistance_n, model.resistance_n(u, v), rtol=1e-14)


def test_outside_the_matrix_is_refused_or_marked(demo):
    _, _, model = demo
    with pytest.raises(numerics.OutOfRangeError, match=r"hull: 2 point\(s\) outside"):
        model.resistance_n([5.0, 11.0, 5.0], [0.2, 0.2, 0.4])
    r = model.resistance_n([5.0, 11.0, 5.0], [0.2, 0.2, 0.4], extrapolate=True)
    assert list(r.extrapolated) == [False, True, True]
    assert np.all(np.isfinite(r))
    with pytest.raises(numerics.OutOfRangeError, match="buoyancy_m3 must be positive"):
        model.resistance_n(5.0, 0.0, extrapolate=True)
    with pytest.raises(ValueError, match="finite"):
        model.resistance_n(np.nan, 0.2)


@pytest.mark.parametrize("u_levels, v_levels, drop, match", [
    ([4.0], DEMO_V, None, r"^hull: .* 1 speed\(s\) and 6 buoyancy value\(s\)"),
    (DEMO_U, [0.2], None, r"^hull: .* 10 speed\(s\) and 1 buoyancy value\(s\)"),
    (DEMO_U, DEMO_V, 13, r"^hull: .* not a full speed x buoyancy grid .*missing \(u=3 m/s, V=0.1 m\^3\)"),
])
def test_matrices_that_cannot_make_a_surface(u_levels, v_levels, drop, match):
    table = grid_table(u_levels, v_levels)
    if drop is not None:
        frame = table.frame.drop(index=drop).reset_index(drop=True)
        table = records.Table(table.path, frame, np.delete(table.lines, drop), "hull")
    with pytest.raises(errors.FitError, match=match) as info:
        hull.fit_hull(table, CFG, BOAT)
    assert info.value.model == "hull"


def test_bad_values_are_refused_with_line_and_column():
    table = grid_table([3.0, 6.0], [0.1, 0.2])
    frame = table.frame.copy()
    frame.loc[2, "resistance_n"] = 0.0
    with pytest.raises(errors.DataError, match="line 4, column 'resistance_n'.*positive"):
        hull.fit_hull(records.Table(table.path, frame, table.lines, "hull"), CFG, BOAT)
    frame = table.frame.copy()
    frame.loc[1, "u_mps"] = -3.0
    with pytest.raises(errors.DataError, match="line 3, column 'u_mps'.*positive"):
        hull.fit_hull(records.Table(table.path, frame, table.lines, "hull"), CFG, BOAT)
    frame = table.frame.copy()
    frame.loc[3, "resistance_n"] = frame.loc[2, "resistance_n"] * 0.9   # falls with buoyancy: kept, named
    out = hull.fit_hull(records.Table(table.path, frame, table.lines, "hull"), CFG, BOAT)
    assert out.qa["hull"]["non_monotone"][0]["heavier"]["case_id"] == "h003"
    assert {o["case_id"] for o in out.qa["hull"]["outliers"]} <= {"h002", "h003"}
    assert out.qa["hull"]["n_cases"] == 4


def test_reader_still_evaluates_packs_of_the_plain_drag_area_form():
    # Packs built before the log form store spline(u, V**(2/3)) = R / q; they must keep loading.
    R = n17.hull_resistance(SEED_U[:, None], SEED_V[None, :])
    q = 0.5 * BOAT.rho_water_kgm3 * SEED_U[:, None] ** 2
    fitter = hull_fit.HullSpline(u_levels=SEED_U, w_levels=SEED_V ** (2 / 3))
    uu, ww = np.repeat(SEED_U, 3), np.tile(SEED_V ** (2 / 3), 3)
    coef = fitter.fit(B=fitter.design(uu, ww), y=(R / q).ravel(), cells=np.arange(9),
                      penalty=hull_fit.Penalty(1.0, 0.0, 0.0)).coef
    spline = numerics.TensorBSpline((fitter.tu, fitter.tw), (3, 3), coef.reshape(*fitter.shape, 1))
    doc = {"kind": "hull", "name": "hull", "version": 1, "units": {},
           "validity": numerics.Validity(("u_mps", "buoyancy_m3"), [3.0, 0.1], [9.0, 0.34]).to_dict(),
           "normalization": {"kind": "drag-area", "rho_water_kgm3": BOAT.rho_water_kgm3,
                             "buoyancy_exponent": 2 / 3},
           "spline": spline.to_dict(), "grid": {"u_mps": SEED_U.tolist(), "buoyancy_m3": SEED_V.tolist()}}
    model = HullModel.from_dict(doc)
    assert np.allclose(model.resistance_n(SEED_U[:, None], SEED_V[None, :]), R, rtol=1e-9)
    g = model.resistance_gradient(5.5, 0.22)
    h = 1e-6
    fd_u = (model.resistance_n(5.5 + h, 0.22) - model.resistance_n(5.5 - h, 0.22)) / (2 * h)
    fd_v = (model.resistance_n(5.5, 0.22 + h) - model.resistance_n(5.5, 0.22 - h)) / (2 * h)
    assert g.dr_du_n_per_mps == pytest.approx(fd_u, rel=1e-5)
    assert g.dr_dbuoyancy_n_per_m3 == pytest.approx(fd_v, rel=1e-5)
    doc["normalization"]["kind"] = "cubic-of-something"
    with pytest.raises(ValueError, match="unknown normalization 'cubic-of-something'"):
        HullModel.from_dict(doc)


def test_extrapolation_continues_the_normalized_resistance_linearly():
    # Far beyond the grid the cubic's end polynomials ran away (3e114 N at 40 m/s); the reader now
    # continues ln(R/q) linearly from the nearest grid point: finite, marked, with matching gradients.
    from coefpack import load_pack
    from conftest import ROOT

    hull = load_pack(ROOT / "fits" / "releases" / "nacra17-demo" / "1.0.0").hull()
    lo, hi = hull.validity.lower, hull.validity.upper
    u_top, v_top = hi
    r = hull.resistance_n([u_top, 1.5 * u_top, 4 * u_top], v_top, extrapolate=True)
    assert r.extrapolated.tolist() == [False, True, True] and np.all(np.isfinite(r))
    assert r[1] < 10 * r[0] and r[2] < 1e3 * r[0]
    v = hull.resistance_n(0.5 * (lo[0] + hi[0]), [v_top, 2 * v_top, 4 * v_top], extrapolate=True)
    assert np.all(np.diff(v) > 0)  # still rising with buoyancy beyond the data
    g = hull.resistance_gradient(1.5 * u_top, 2 * v_top, extrapolate=True)
    h = 1e-6
    fd_u = (hull.resistance_n(1.5 * u_top + h, 2 * v_top, extrapolate=True)
            - hull.resistance_n(1.5 * u_top - h, 2 * v_top, extrapolate=True)) / (2 * h)
    fd_v = (hull.resistance_n(1.5 * u_top, 2 * v_top + h, extrapolate=True)
            - hull.resistance_n(1.5 * u_top, 2 * v_top - h, extrapolate=True)) / (2 * h)
    np.testing.assert_allclose([g.dr_du_n_per_mps, g.dr_dbuoyancy_n_per_m3], [fd_u, fd_v], rtol=1e-5)
    # One input beyond the grid, the other inside: the continuation's tangent plane moves with the
    # inside input, so its slope there holds the mixed partial (the VPP's exact Jacobians need it).
    for u, v in ((0.5 * (lo[0] + hi[0]), 2.5 * v_top), (1.3 * u_top, 0.5 * (lo[1] + hi[1]))):
        g = hull.resistance_gradient(u, v, extrapolate=True)
        fd_u = (hull.resistance_n(u + h, v, extrapolate=True) - hull.resistance_n(u - h, v, extrapolate=True)) / (2 * h)
        fd_v = (hull.resistance_n(u, v + h, extrapolate=True) - hull.resistance_n(u, v - h, extrapolate=True)) / (2 * h)
        np.testing.assert_allclose([g.dr_du_n_per_mps, g.dr_dbuoyancy_n_per_m3], [fd_u, fd_v], rtol=1e-5)
