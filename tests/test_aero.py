"""The aero stage (seed 000 sec. 4, eq. 3-16) against generated wind-tunnel data with known truth.

Fresh campaigns come from the demo's own generator (``coefpack.synthetic``)
with other root seeds: the same rig, angles and noise model as
``raw_data/nacra17-demo``, new noise. The truth is the generator's noise-free
curves. "Noise SD" of a coefficient is the standard deviation of the measured
values about the truth at the measured angles (trim scatter and balance noise
together, as the smoother sees them).
"""

from __future__ import annotations

import json
import math
import tempfile
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from coefpack.pipeline import errors, ingest, qa, records
from coefpack.pipeline.pack import numerics
from coefpack.pipeline.pack.models.aero import AeroModel
from coefpack.pipeline.stages import aero
from coefpack.synthetic import nacra17 as n17
from coefpack.synthetic import write

from conftest import run_blocked

SEEDS = (1, 2, 3)
BOAT = records.BoatConfig(n17.E_M, n17.P_M, n17.I_M, n17.J_M, n17.S_G_M, n17.RHO_AIR)
CONFIG = records.WindtunnelConfig(("windtunnel/upwind.csv", "windtunnel/downwind.csv"),
                                  n17.MODEL_SCALE, n17.LINEAR_AWA_DEG)
SETS = ("upwind", "downwind")


# --------------------------------------------------------------------------- #
# Generated data and its truth
# --------------------------------------------------------------------------- #
def truth(sail_set: str, awa_deg) -> dict:
    """Noise-free coefficients of the generator at ``awa_deg``."""
    a = np.asarray(awa_deg, float)
    if sail_set == "upwind":
        cl, cd, vce, x_ce = n17.upwind_cl(a), n17.upwind_cd(a), n17.upwind_vce(a), n17.UPWIND["x_ce_m"]
        cs = n17.upwind_cs(cl)
    else:
        cl, cd, vce, x_ce = n17.downwind_cl(a), n17.downwind_cd(a), n17.downwind_vce(a), n17.DOWNWIND["x_ce_m"]
        cs = n17.downwind_cs(cl)
    md, ml, ms = n17.sail_moment_coefficients(a, cd, cl, cs, vce * n17.S_G_M, x_ce)
    return {"cl": cl, "cd": cd, "cs": cs, "md": md, "ml": ml, "ms": ms, "vce": vce}


@lru_cache(maxsize=None)
def raw_files(seed: int) -> dict:
    """The two wind-tunnel CSV files (bytes) of a campaign generated with root seed ``seed``."""
    saved = n17.SEED
    n17.SEED = seed  # the generator draws every stream from this root seed
    try:
        with tempfile.TemporaryDirectory() as tmp:
            write.write_windtunnel(Path(tmp))
            return {s: (Path(tmp) / "windtunnel" / f"{s}.csv").read_bytes() for s in SETS}
    finally:
        n17.SEED = saved


def tables(seed: int) -> tuple:
    files = raw_files(seed)
    return tuple(ingest.read_windtunnel(f"windtunnel/{s}.csv", files[s], n17.RHO_AIR) for s in SETS)


@lru_cache(maxsize=None)
def fitted(seed: int) -> records.StageOutput:
    return aero.fit_aero(tables(seed), BOAT, CONFIG, None)


def model(seed: int, sail_set: str, twist=None) -> AeroModel:
    # Rates are per sail set; a wide lift range lets them hold over the whole upwind AWA range.
    rates = None if twist is None else {sail_set: replace(twist, sail_set=sail_set, cl_range=(0.0, 3.0))}
    out = fitted(seed) if twist is None else aero.fit_aero(tables(seed), BOAT, CONFIG, rates)
    # Through JSON, as a pack stores it.
    return AeroModel.from_dict(json.loads(json.dumps(out.models[f"aero/{sail_set}"])))


def coefficient_table(awa, cl, cd, *, path="windtunnel/test.csv", sail_set="test", cs=None, md=None,
                      ml=None, ms=None) -> records.Table:
    """A coefficients-form table; moments default to lift at 45 % of S_G (a valid vce)."""
    awa, cl, cd = (np.asarray(v, float) for v in (awa, cl, cd))
    lever = 0.45 * n17.S_G_M / math.sqrt(BOAT.reference_area_m2)
    frame = pd.DataFrame({"sail_set": sail_set, "awa_deg": awa, "cl": cl, "cd": cd,
                          "cs": np.full_like(awa, 0.01) if cs is None else cs,
                          "md": cl * lever if md is None else md,
                          "ml": -cd * lever if ml is None else ml,
                          "ms": 0.1 * cl if ms is None else ms})
    return records.Table(path, frame, np.arange(2, awa.size + 2), "windtunnel-coefficients")


# --------------------------------------------------------------------------- #
# Reduction (eq. 3-5)
# --------------------------------------------------------------------------- #
def test_force_reduction_matches_hand_computation():
    # A_ref = 0.5 (2.5 * 8.7 + 6.6 * 1.8) = 16.815 m^2; at 1:5.6, A_m = 16.815 / 31.36 = 0.5361926 m^2.
    # q = 0.5 * 1.2 * 7.0**2 = 29.4 Pa; q A_m = 494.361 / 31.36 = 15.7640625 N;
    # q A_m**1.5 = 15.7640625 * 0.7322517 = 11.5432621 N m.
    assert BOAT.reference_area_m2 == pytest.approx(16.815, rel=1e-12)
    c = aero.force_coefficients(fd_n=[2.0], fl_n=[10.0], fs_n=[0.1], md_nm=[5.0], ml_nm=[-1.0], ms_nm=[0.5],
                                aws_mps=[7.0], rho_kgm3=[1.2], reference_area_m2=16.815, model_scale=5.6)
    expected = {"cl": 10.0 / 15.7640625, "cd": 2.0 / 15.7640625, "cs": 0.1 / 15.7640625,
                "md": 5.0 / 11.5432621, "ml": -1.0 / 11.5432621, "ms": 0.5 / 11.5432621}
    for k, v in expected.items():
        assert c[k][0] == pytest.approx(v, rel=1e-7), k
    assert c["cl"][0] == pytest.approx(0.634354247, rel=1e-8)
    assert c["md"][0] == pytest.approx(0.433153120, rel=1e-8)


def test_forces_form_and_coefficients_form_agree():
    """The generator's balance forces reduce to the coefficients it started from; coefficients pass through."""
    saved = n17.SEED
    n17.SEED = 1
    try:
        points = write.upwind_points()   # the coefficients behind the force file of seed 1
    finally:
        n17.SEED = saved
    forces = aero.reduce_forces(tables(1)[0], BOAT, n17.MODEL_SCALE)
    for c in aero.COEFFICIENTS:
        # The CSV holds 6 significant digits of force, speed and density.
        np.testing.assert_allclose(forces[c], points[c], rtol=3e-5, atol=1e-6, err_msg=c)
    as_coefficients = coefficient_table(forces["awa_deg"], forces["cl"], forces["cd"], cs=forces["cs"],
                                        md=forces["md"], ml=forces["ml"], ms=forces["ms"])
    passed = aero.reduce_forces(as_coefficients, BOAT, n17.MODEL_SCALE)
    for c in aero.COEFFICIENTS:
        assert np.array_equal(passed[c].to_numpy(), forces[c].to_numpy()), c
    assert list(forces["line"][:3]) == [4, 5, 6]  # file lines kept for the QA report (2 comment lines)


def test_reduction_refuses_non_positive_speed():
    frame = pd.DataFrame({"awa_deg": [10.0, 12.0], "aws_mps": [7.0, 0.0], "fd_n": [1.0, 1.0],
                          "fl_n": [5.0, 5.0], "fs_n": [0.0, 0.0], "md_nm": [1.0, 1.0],
                          "ml_nm": [0.0, 0.0], "ms_nm": [0.0, 0.0]})
    table = records.Table("windtunnel/bad.csv", frame, np.array([3, 4]), "windtunnel-forces")
    with pytest.raises(errors.DataError, match=r"windtunnel/bad.csv, line 4, column 'aws_mps'"):
        aero.reduce_forces(table, BOAT, 5.6)


# --------------------------------------------------------------------------- #
# Smoothing (sec. 4.2)
# --------------------------------------------------------------------------- #
def test_curvature_penalty_is_the_integral_of_the_squared_second_derivative():
    from scipy.integrate import quad
    from scipy.interpolate import BSpline

    angles = np.array([8.0, 10, 12, 14, 16, 18, 20, 22, 25, 28, 32, 36, 40, 45])
    knots = aero.spline_knots(np.repeat(angles, 3))
    assert np.array_equal(np.unique(knots), angles)  # a knot at every distinct angle
    coef = np.random.default_rng(0).normal(size=knots.size - 4)
    second = BSpline(knots, coef, 3).derivative(2)
    exact = sum(quad(lambda u: second(u) ** 2, a, b)[0] for a, b in zip(angles[:-1], angles[1:]))
    assert coef @ aero.curvature_penalty(knots, 3) @ coef == pytest.approx(exact, rel=1e-10)


@pytest.mark.parametrize("seed", SEEDS)
def test_smoothed_curves_are_within_half_the_noise(seed):
    out = fitted(seed)
    for s in SETS:
        pts = out.qa[f"aero/{s}"]["points"]
        awa = np.asarray(pts["awa_deg"])
        m = model(seed, s)
        smooth, true = m.coefficients(awa), truth(s, awa)
        for c in aero.SMOOTHED:
            noise_sd = float(np.std(np.asarray(pts[c]) - true[c]))
            rms = float(np.sqrt(np.mean((smooth[c] - true[c]) ** 2)))
            assert rms <= 0.5 * noise_sd, f"{s} {c}: RMS {rms:.4g} > half the noise SD {noise_sd:.4g}"
        # The real shape is kept: the upwind lift peak (35 deg in the truth) and the fall-off after it.
        if s == "upwind":
            g = np.linspace(8.0, 45.0, 149)
            cl = m.coefficients(g)["cl"]
            assert 31.0 <= g[np.argmax(cl)] <= 39.0
            assert cl.max() == pytest.approx(truth(s, g)["cl"].max(), abs=0.04)
            assert cl[-1] < cl.max() - 0.03


def test_a_gross_outlier_is_rejected_reported_and_moves_no_value_by_more_than_the_noise():
    t = tables(2)
    clean = fitted(2)
    p = aero.reduce_forces(t[0], BOAT, n17.MODEL_SCALE)
    true = truth("upwind", p["awa_deg"])
    grid = np.linspace(8.0, 45.0, 297)
    i = 17  # awa 14 deg, inside the linear range
    for c in aero.SMOOTHED:
        noise_sd = float(np.std(p[c] - true[c]))
        values = p[c].to_numpy().copy()
        values[i] += 10.0 * noise_sd
        base = aero.smooth_coefficient(p["awa_deg"], p[c], lower_bound=0.0 if c == "cd" else None)
        hit = aero.smooth_coefficient(p["awa_deg"], values, lower_bound=0.0 if c == "cd" else None)
        assert hit.outlier[i], c
        assert np.max(np.abs(hit(grid) - base(grid))) <= noise_sd, c
    # Through the stage: the QA document names file, line and coefficient.
    frame = t[0].frame.copy()
    frame.loc[i, "fd_n"] *= 1.6
    bad = records.Table(t[0].path, frame, t[0].lines, t[0].kind)
    out = aero.fit_aero((bad, t[1]), BOAT, CONFIG, None)
    reported = [o for o in out.qa["aero/upwind"]["outliers"] if o["coefficient"] == "cd"]
    assert [(o["file"], o["line"]) for o in reported] == [("windtunnel/upwind.csv", int(t[0].lines[i]))]
    # The span fit leaves it out and stays put.
    assert (out.models["aero/upwind"]["effective_span"]["effective_span_m"] ==
            pytest.approx(clean.models["aero/upwind"]["effective_span"]["effective_span_m"], rel=0.01))


def test_drag_stays_positive_where_the_constraint_is_active():
    rng = np.random.default_rng(5)
    awa = np.repeat(np.arange(0.0, 41.0, 2.0), 3)
    cd_true = np.clip(0.03 - 0.0015 * awa, 0.0, None) + 0.0004 * np.clip(awa - 30.0, 0.0, None) ** 2
    cd = cd_true + rng.normal(0.0, 0.006, awa.size)
    free = aero.smooth_coefficient(awa, cd)
    fit = aero.smooth_coefficient(awa, cd, lower_bound=0.0)
    grid = np.linspace(0.0, 40.0, 401)
    assert free(grid).min() < 0.0 and not free.constrained  # the data do pull the curve below zero
    assert fit.constrained and fit(grid).min() >= 0.0
    assert np.all(fit.spline.coefficients >= 0.0)  # hence >= 0 everywhere, not only on the grid
    # Where the bound is far away the constrained curve stays with the data.
    assert np.max(np.abs(fit(grid[grid > 34]) - free(grid[grid > 34]))) < 0.006


def test_too_few_angles_is_a_fit_error():
    with pytest.raises(errors.FitError, match="3 distinct apparent wind angle"):
        aero.smooth_coefficient([10.0, 10.0, 20.0, 30.0], [0.5, 0.6, 1.0, 1.4], name="cl", model="aero/x")


def test_leave_one_out_equals_a_refit_without_the_point():
    p = aero.reduce_forces(tables(3)[0], BOAT, n17.MODEL_SCALE)
    awa, cl = p["awa_deg"].to_numpy(), p["cl"].to_numpy()
    fit = aero.smooth_coefficient(awa, cl)
    knots = fit.spline.knots[0]
    b, pen = aero.design_matrix(awa, knots, 3), aero.curvature_penalty(knots, 3)
    loo = fit.leave_one_out([5, 30])
    for row, i in enumerate([5, 30]):
        keep = np.arange(awa.size) != i
        m = b[keep].T @ b[keep] + fit.lam * pen
        refit = b @ np.linalg.solve(m, b[keep].T @ cl[keep])
        np.testing.assert_allclose(loo[row], refit, atol=1e-5)


# --------------------------------------------------------------------------- #
# cs, effective span, vce
# --------------------------------------------------------------------------- #
def test_cs_is_the_average_with_its_standard_error():
    out = fitted(1)
    for s in SETS:
        cs = np.asarray(out.qa[f"aero/{s}"]["points"]["cs"])
        doc = out.models[f"aero/{s}"]["cs"]
        assert doc["value"] == pytest.approx(cs.mean(), rel=1e-12)
        assert doc["stderr"] == pytest.approx(cs.std(ddof=1) / math.sqrt(cs.size), rel=1e-12)
        true_mean = truth(s, out.qa[f"aero/{s}"]["points"]["awa_deg"])["cs"].mean()
        assert abs(doc["value"] - true_mean) < 3.0 * doc["stderr"]
        m = model(1, s)
        assert np.all(m.coefficients([m.validity.lower[0], m.validity.upper[0]])["cs"] == doc["value"])


@pytest.mark.parametrize("seed", SEEDS)
def test_effective_span_and_induced_drag_factor_against_truth(seed):
    m = model(seed, "upwind")
    assert m.effective_span_m == pytest.approx(n17.S_E_TRUE_M, rel=0.02)
    assert m.ce == pytest.approx(n17.CE_TRUE, rel=0.03)
    assert m.span_ratio == pytest.approx(m.effective_span_m / n17.S_G_M, rel=1e-12)
    assert m.span_ratio_stderr == pytest.approx(m.effective_span_stderr_m / n17.S_G_M, rel=1e-12)
    assert m.ce == pytest.approx(BOAT.reference_area_m2 / (math.pi * m.effective_span_m ** 2), rel=1e-12)
    # Error propagation: se(S_E) = S_E se(CE) / (2 CE); the truth lies within 3.5 standard errors.
    assert m.effective_span_stderr_m == pytest.approx(m.effective_span_m * m.ce_stderr / (2 * m.ce), rel=1e-12)
    assert abs(m.ce - n17.CE_TRUE) < 3.5 * m.ce_stderr
    fit = fitted(seed).models["aero/upwind"]["effective_span"]["fit"]
    assert fit["cl_slope_per_deg"] == pytest.approx(n17.UPWIND["cl_slope_per_deg"], abs=3 * fit["cl_slope_stderr_per_deg"])
    assert fit["r2"] > 0.95 and fit["cl_r2"] > 0.95
    assert fit["trim_share"] == pytest.approx(1.0, abs=0.45)  # the generator's scatter is trim: drag follows lift


def test_demo_campaign_effective_span_against_its_truth_file():
    from conftest import DEMO

    true = json.loads((DEMO / "truth" / "aero.json").read_text())
    campaign = ingest.ingest(DEMO)
    out = aero.fit_aero(campaign.windtunnel, campaign.config.boat, campaign.config.windtunnel, None)
    span = out.models["aero/upwind"]["effective_span"]
    assert span["effective_span_m"] == pytest.approx(true["S_E_m"], rel=0.02)
    assert span["ce"] == pytest.approx(true["CE"], rel=0.03)
    assert span["span_ratio"] == pytest.approx(true["S_E_over_S_G"], rel=0.02)
    assert abs(span["effective_span_m"] - true["S_E_m"]) < 2.0 * span["effective_span_stderr_m"]
    assert out.models["aero/downwind"]["effective_span"]["source_sail_set"] == "upwind"


def _span_estimates(seed: int, kind: str):
    """``(control-function slope, its stderr, naive OLS slope)`` on one upwind set of the given noise kind."""
    saved = n17.SEED
    n17.SEED = seed
    try:
        up = write.upwind_points()
    finally:
        n17.SEED = saved
    awa, cl, cd = up["awa"], up["cl"], up["cd"]
    if kind == "balance":  # the lift is mis-measured; the drag belongs to the true lift
        rng = np.random.default_rng([seed, 7])
        cl = n17.upwind_cl(awa) + rng.normal(0.0, write.NOISE["upwind"]["cl_trim"], awa.size)
        cd = n17.upwind_cd(awa) + rng.normal(0.0, write.NOISE["upwind"]["cd_meas"], awa.size)
    smooth = aero.smooth_coefficient(awa, cl)
    rows = np.flatnonzero(aero.span_points(awa, n17.LINEAR_AWA_DEG))
    span = aero.fit_effective_span(awa, cl, smooth(awa), cd, linear_awa_deg=n17.LINEAR_AWA_DEG,
                                   reference_area_m2=n17.A_REF_M2, geometric_span_m=n17.S_G_M,
                                   cl_downdate=smooth.downdate(rows))
    return span.slope, span.slope_stderr, span.ols_measured_slope, span.trim_share


@pytest.mark.parametrize("kind", ["trim", "balance"])
def test_span_estimator_is_unbiased_whatever_the_scatter_in_lift(kind):
    """OLS on the measured cl**2 is attenuated by balance noise in cl; the control-function slope is not."""
    est = np.array([_span_estimates(seed, kind) for seed in range(100, 130)])
    slope, stderr, naive, share = est.T
    rel = slope / n17.CE_TRUE - 1.0
    assert abs(rel.mean()) < 0.012                       # unbiased (30 seeds: 2 SE of the mean)
    attenuation = np.mean(naive / slope - 1.0)           # paired: the same noise in both estimates
    if kind == "balance":
        assert attenuation < -0.008                      # the errors-in-variables pitfall is real here ...
        assert abs(share.mean()) < 0.3
    else:
        assert abs(attenuation) < 0.003                  # ... and absent when the drag follows the lift
        assert abs(share.mean() - 1.0) < 0.3
    # The jackknife standard error matches the scatter of the estimates (within 35 %).
    assert 0.65 < stderr.mean() / slope.std(ddof=1) < 1.35


def test_a_set_without_points_in_the_linear_range_borrows_the_span_and_says_so():
    out = fitted(1)
    up, down = model(1, "upwind"), model(1, "downwind")
    assert down.span_source == "upwind" and up.span_source == "upwind"
    assert out.models["aero/downwind"]["effective_span"]["source_sail_set"] == "upwind"
    assert (down.effective_span_m, down.ce, down.span_ratio) == (up.effective_span_m, up.ce, up.span_ratio)
    assert any(n.startswith("aero/downwind:") and "'upwind'" in n for n in out.notes)
    assert out.qa["aero/downwind"]["drag_polar"]["source_sail_set"] == "upwind"


def test_vce_is_the_height_of_the_lift_over_the_geometric_span():
    for s in SETS:
        m = model(1, s)
        g = np.linspace(m.validity.lower[0], m.validity.upper[0], 50)
        vce = m.coefficients(g)["vce"]
        assert np.sqrt(np.mean((vce - truth(s, g)["vce"]) ** 2)) < 0.01   # truth: 0.38-0.45 of S_G
        c = m.coefficients(g)
        np.testing.assert_allclose(c["md"], c["cl"] * vce * n17.S_G_M / math.sqrt(n17.A_REF_M2), rtol=1e-12)


# --------------------------------------------------------------------------- #
# Bad inputs
# --------------------------------------------------------------------------- #
def _set(awa, cl, cd, **kw):
    return aero.fit_aero((coefficient_table(awa, cl, cd, **kw),), BOAT, CONFIG, None)


def test_no_set_with_enough_points_in_the_linear_range_is_an_error():
    awa = np.array([30.0, 30, 40, 40, 50, 50, 60, 60, 8, 26])
    cl = 0.02 * awa
    with pytest.raises(errors.FitError, match=r"no sail set has at least 5 points at 3 angles in "
                                              r"linear_awa_deg \[10, 25\] \(test: 0\)"):
        _set(awa, cl, 0.05 + 0.1 * cl ** 2)


def test_a_linear_range_without_spread_in_lift_is_an_error():
    awa = np.repeat(np.arange(8.0, 33.0, 3.0), 3)
    cl = np.full(awa.size, 1.1)
    with pytest.raises(errors.FitError, match=r"aero/test: effective span: no spread in cl\*\*2"):
        _set(awa, cl, 0.05 + 0.004 * awa)


def test_a_negative_slope_is_an_error():
    awa = np.repeat(np.arange(8.0, 33.0, 3.0), 3)
    cl = 0.06 * (awa - 2.0)
    with pytest.raises(errors.FitError, match=r"slope of cd over cl\*\*2 .* is -0.05 <= 0"):
        _set(awa, cl, 0.3 - 0.05 * cl ** 2)


def test_lift_that_is_not_positive_has_no_centre_of_effort():
    awa = np.repeat(np.arange(-10.0, 30.0, 3.0), 3)
    cl = 0.06 * awa
    with pytest.raises(errors.FitError, match=r"vce = md/cl is undefined"):
        _set(awa, cl, 0.05 + 0.1 * cl ** 2)


# --------------------------------------------------------------------------- #
# Depowering and twist in the pack (eq. 9-16)
# --------------------------------------------------------------------------- #
def test_sailed_at_full_power_and_no_twist_is_exactly_the_wind_tunnel_curve():
    for s in SETS:
        m = model(1, s)
        g = np.linspace(m.validity.lower[0], m.validity.upper[0], 101)
        tunnel, sailed = m.coefficients(g), m.sailed(g, 1.0, 0.0)
        for k in aero.COEFFICIENTS + ("vce",):
            assert np.array_equal(sailed[k], tunnel[k]), (s, k)
        assert np.array_equal(sailed["dz_ce_m"], np.zeros_like(g))


def test_flat_scales_lift_and_moments_and_the_induced_drag_with_its_square():
    m = model(1, "upwind")
    g = np.linspace(8.0, 45.0, 38)
    wt = m.coefficients(g)
    profile = wt["cd"] - m.ce * wt["cl"] ** 2
    for flat in (0.0, 0.3, 0.75):
        out = m.sailed(g, flat, 0.0)
        for k in ("cl", "cs", "ml", "md", "ms"):
            np.testing.assert_allclose(out[k], flat * wt[k], rtol=1e-13, atol=1e-15, err_msg=k)
        np.testing.assert_allclose(out["cd"] - profile, m.ce * (flat * wt["cl"]) ** 2, rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(out["vce"], wt["vce"], rtol=1e-13)
    half = m.sailed(g, 0.5, 0.0)["cd"] - profile
    np.testing.assert_allclose(half, 0.25 * (wt["cd"] - profile), rtol=1e-9)
    with pytest.raises(Exception, match=r"flat must lie in \[0, 1\]"):
        m.sailed(20.0, 1.2, 0.0)


def test_missing_twist_rates_are_stated_and_twist_is_refused():
    doc = fitted(1).models["aero/upwind"]["twist"]
    assert doc["available"] is False and "vortex-lattice" in doc["missing_reason"]
    assert set(doc) == {"available", "missing_reason"}  # no placeholder number
    m = model(1, "upwind")
    assert not m.has_twist_rates
    with pytest.raises(errors.ModelMissingError, match=r"aero/upwind: dcd_dtwist_per_deg is not in this pack"):
        m.sailed(20.0, 0.9, 3.0)
    with pytest.raises(errors.ModelMissingError, match="dvce_dtwist_per_deg"):
        m.dvce_dtwist_per_deg
    assert m.sailed([20.0, 30.0], 0.9, 0.0)["cl"].shape == (2,)   # twist = 0 needs no rates


def test_twist_rates_are_applied_linearly():
    rates = records.TwistRates(dcd_dtwist_per_deg=8.62e-4, dvce_dtwist_per_deg=-2.42e-3,
                               dcd_dtwist_stderr=1e-5, dvce_dtwist_stderr=2e-5, cl_ref=1.3, awa_deg=20.0,
                               r2_cd=0.999, r2_vce=0.998, twist_range_deg=(0.0, 20.0))
    m = model(1, "upwind", twist=rates)
    assert m.has_twist_rates and m.dcd_dtwist_per_deg == 8.62e-4 and m.dvce_dtwist_per_deg == -2.42e-3
    g = np.array([12.0, 20.0, 33.0])
    base = m.sailed(g, 0.8, 0.0)
    for twist in (2.0, 5.0, 10.0):
        out = m.sailed(g, 0.8, twist)
        np.testing.assert_allclose(out["cd"] - base["cd"], 8.62e-4 * twist, rtol=1e-10)
        np.testing.assert_allclose(out["vce"] - base["vce"], -2.42e-3 * twist, rtol=1e-10)
        np.testing.assert_allclose(out["dz_ce_m"], n17.S_G_M * -2.42e-3 * twist, rtol=1e-12)
        for k in ("cl", "cs", "ms"):  # md and ml move with the centre of effort (next test)
            assert np.array_equal(out[k], base[k]), k
    # The rates do not change the fitted curves.
    assert np.array_equal(m.coefficients(g)["cd"], model(1, "upwind").coefficients(g)["cd"])


def test_the_reader_evaluates_with_numpy_only(tmp_path):
    path = tmp_path / "aero-upwind.json"
    path.write_text(json.dumps(fitted(1).models["aero/upwind"]))
    code = (f"import json\n"
            f"from coefpack.pipeline.pack.models.aero import AeroModel\n"
            f"m = AeroModel.from_dict(json.load(open({str(path)!r})))\n"
            f"print(float(m.sailed(20.0, 0.8, 0.0)['cd']))")
    result = run_blocked(code, {"scipy", "sklearn", "cvxpy", "trimesh", "pandas", "pyarrow", "jsonschema"})
    assert result.returncode == 0, result.stderr
    assert float(result.stdout) == pytest.approx(float(model(1, "upwind").sailed(20.0, 0.8, 0.0)["cd"]), rel=1e-15)


# --------------------------------------------------------------------------- #
# QA data for the report (seed 000 Fig. 5-7) and reproducibility
# --------------------------------------------------------------------------- #
def test_qa_document_holds_figures_5_to_7():
    out = fitted(1)
    for s in SETS:
        doc, m = out.qa[f"aero/{s}"], model(1, s)
        pts, curves, polar = doc["points"], doc["curves"], doc["drag_polar"]
        n = len(pts["awa_deg"])
        assert n == len(pts["file"]) == len(pts["line"]) and all(len(pts[c]) == n for c in aero.COEFFICIENTS)
        g = np.asarray(curves["awa_deg"])
        assert g[0] == m.validity.lower[0] and g[-1] == m.validity.upper[0] and g.size > 100
        for c in aero.SMOOTHED + ("vce",):
            np.testing.assert_allclose(curves[c], m.coefficients(g)[c], rtol=1e-12, err_msg=c)
            assert doc["residual_std"][c] > 0 if c != "vce" else True
        assert len(polar["cl2_measured"]) == len(polar["cd"]) == len(polar["in_linear_range"]) == n
        assert polar["line"]["slope"] == pytest.approx(m.ce, rel=1e-12)
        lo, hi = polar["line"]["cl2_range"]
        assert 0 < lo < hi
        assert isinstance(doc["outliers"], list)
        r2, outlier_lists = qa.fit_statistics(doc)
        names = {where for where, _ in r2}
        assert {"drag_polar/fit/r2", "drag_polar/linearity/r2"} <= names
        assert ("outliers", len(doc["outliers"])) in outlier_lists
    # Residual SD of each coefficient is the scatter about the truth (the fit neither chases nor flattens it).
    doc = out.qa["aero/upwind"]
    true = truth("upwind", doc["points"]["awa_deg"])
    for c in aero.SMOOTHED:
        sd = np.std(np.asarray(doc["points"][c]) - true[c])
        assert doc["residual_std"][c] == pytest.approx(sd, rel=0.25), c


def test_the_stage_is_deterministic():
    a = aero.fit_aero(tables(3), BOAT, CONFIG, None)
    b = aero.fit_aero(tables(3), BOAT, CONFIG, None)
    dump = lambda o: json.dumps({"m": o.models, "q": o.qa, "n": o.notes}, sort_keys=True, allow_nan=False)
    assert dump(a) == dump(b)


def test_sailed_refuses_twist_outside_the_fitted_range():
    rates = records.TwistRates(dcd_dtwist_per_deg=1e-3, dvce_dtwist_per_deg=-2e-3, dcd_dtwist_stderr=1e-5,
                               dvce_dtwist_stderr=2e-5, cl_ref=1.5, awa_deg=17.0, r2_cd=0.99, r2_vce=0.99,
                               twist_range_deg=(0.0, 20.0))
    m = model(1, "upwind", twist=rates)
    inside = m.sailed(20.0, 1.0, 20.0)
    assert inside["cd"] == pytest.approx(m.coefficients(20.0)["cd"] + 20.0 * 1e-3, rel=1e-12)
    with pytest.raises(numerics.OutOfRangeError, match=r"a non-zero twist needs twist_deg in \[0, 20\]"):
        m.sailed(20.0, 1.0, 25.0)
    marked = m.sailed(20.0, 1.0, [10.0, 25.0], extrapolate=True)
    assert marked.extrapolated.tolist() == [False, True]


def test_twist_moment_corrections_move_the_force_up_the_mast():
    # eq. 15-16: twisting lowers the centre of effort by dz; the moments must equal the
    # untwisted ones plus dz S x F, computed here in 3-D with the contract's sail axes.
    rates = records.TwistRates(dcd_dtwist_per_deg=1.5e-3, dvce_dtwist_per_deg=-2e-3, dcd_dtwist_stderr=1e-5,
                               dvce_dtwist_stderr=2e-5, cl_ref=1.5, awa_deg=17.0, r2_cd=0.99, r2_vce=0.99,
                               twist_range_deg=(0.0, 20.0))
    m = model(1, "upwind", twist=rates)
    awa = np.array([15.0, 22.0, 35.0])
    flat, tw = 0.8, 12.0
    plain, twisted = m.sailed(awa, flat, 0.0), m.sailed(awa, flat, tw)
    a = np.radians(awa)
    d = np.stack([-np.cos(a), np.sin(a), 0 * a], -1)   # docs/raw-data.md: drag along the apparent wind
    l = np.stack([np.sin(a), np.cos(a), 0 * a], -1)    # lift to leeward and forward
    s = np.array([0.0, 0.0, 1.0])                      # up the mast
    root_a = np.sqrt(m.reference_area_m2)

    def vec(c, prefix):
        return c[prefix + "d"][:, None] * d + c[prefix + "l"][:, None] * l + c[prefix + "s"][:, None] * s

    dz = m.geometric_span_m * rates.dvce_dtwist_per_deg * tw
    expected = vec(plain, "m") + dz / root_a * np.cross(s, vec(twisted, "c"))
    np.testing.assert_allclose(vec(twisted, "m"), expected, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(twisted["dz_ce_m"], dz)
    # md / cl moves exactly as vce does
    np.testing.assert_allclose((twisted["md"] - plain["md"]) / twisted["cl"] * root_a / m.geometric_span_m,
                               twisted["vce"] - plain["vce"], rtol=1e-12)


def test_twist_awa_range_is_where_the_lift_is_in_band_and_never_past_the_beam():
    """Analytic lift curves: the range is the band crossing of cl(AWA), cut at 90 deg."""
    grid = np.arange(0.0, 150.0001, 0.25)
    rising = grid / 20.0                                    # cl = 1.3 at 26 deg, 1.7 at 34 deg
    assert aero.twist_awa_range(grid, rising, (1.3, 1.7)) == (26.0, 34.0)
    flat_top = np.full_like(grid, 1.5)                     # in band everywhere: capped at the beam
    assert aero.twist_awa_range(grid, flat_top, (1.3, 1.7)) == (0.0, 90.0)
    # two separate crossings (rise and fall of a peak): the run nearest the band centre
    peak = 2.0 - np.abs(grid - 60.0) / 20.0                # 1.5 at 50 and 70 deg
    lo, hi = aero.twist_awa_range(grid, peak, (1.45, 1.55))
    assert (lo, hi) == (49.0, 51.0)
    assert aero.twist_awa_range(grid, np.zeros_like(grid), (1.3, 1.7)) is None


def test_the_depowering_strings_are_what_the_reader_computes():
    """Issue 17: each ``depowering`` expression of the pack, evaluated, equals ``sailed()``."""
    rates = records.TwistRates(dcd_dtwist_per_deg=1.2e-3, dvce_dtwist_per_deg=-2.1e-3, dcd_dtwist_stderr=1e-5,
                               dvce_dtwist_stderr=2e-5, cl_ref=1.5, awa_deg=17.0, r2_cd=0.99, r2_vce=0.99,
                               twist_range_deg=(0.0, 20.0))
    m = model(1, "upwind", twist=rates)
    awa, flat, tw = np.array([12.0, 25.0, 40.0]), 0.7, 8.0
    env = dict(m.coefficients(awa), flat=flat, twist_deg=tw, ce=m.ce, sqrt=np.sqrt,
               dcd_dtwist_per_deg=m.dcd_dtwist_per_deg, dvce_dtwist_per_deg=m.dvce_dtwist_per_deg,
               geometric_span_m=m.geometric_span_m, reference_area_m2=m.reference_area_m2)
    strings = m._doc["depowering"]
    got = m.sailed(awa, flat, tw)
    env.update(cl_sailed=got["cl"], cd_sailed=got["cd"], dz_ce_m=got["dz_ce_m"])
    keys = [k for k in strings if k != "note"]
    assert set(keys) == set(aero.SMOOTHED) | {"cs", "vce", "dz_ce_m"}
    for k in keys:
        np.testing.assert_allclose(eval(strings[k], {}, env), got[k], rtol=1e-13, atol=1e-15, err_msg=k)
