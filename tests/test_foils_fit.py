"""Foil force-area regressions (seed 000 eq. 17-20): recovery, statistics, bounds, QA flags."""

import itertools
import json

import numpy as np
import pandas as pd
import pytest

from coefpack.pipeline import errors, ingest, records
from coefpack.pipeline.pack import numerics
from coefpack.pipeline.pack.models.foil import FoilModel
from coefpack.pipeline.stages import foil_regression, foils

from coefpack.synthetic import nacra17 as n17
from conftest import DEMO

BOAT = records.BoatConfig(E_m=2.5, P_m=8.7, I_m=6.6, J_m=1.8, geometric_span_m=9.86, rho_water_kgm3=1025.0)
CFG = records.FoilConfig("daggerboard", "cfd/daggerboard.csv")

# A semi-L daggerboard: L (side force of the vertical part) driven by leeway,
# S (vertical lift of the tip) driven by pitch.
TRUTH = {"AL0": 0.004, "dAL_dLW": 0.012, "dAL_dpitch": 0.001, "l_f": 0.6, "l_u": -0.1,
         "AS0": 0.008, "dAS_dLW": 0.0005, "dAS_dpitch": 0.006, "s_f": 0.35, "s_u": 0.08,
         "AD0": 0.0025, "dAD_dLW": 0.0001, "dAD_dpitch": 0.00005, "d2AD_dLW2": 0.0002,
         "d2AD_dpitch2": 0.00012, "d2AD_dLWdpitch": 0.00003, "d_f": 0.45, "d_u": -0.2}
NOISE = {"al_m2": 2e-4, "ad_m2": 5e-5, "as_m2": 2e-4}


def truth_areas(t, u, lw, pt, fly):
    s, fm = np.asarray(u) / 10.0, np.asarray(fly) / 1000.0
    al = (t["AL0"] + t["dAL_dLW"] * lw + t["dAL_dpitch"] * pt) * (1 - t["l_f"] * fm) * s ** t["l_u"]
    as_ = (t["AS0"] + t["dAS_dLW"] * lw + t["dAS_dpitch"] * pt) * (1 - t["s_f"] * fm) * s ** t["s_u"]
    ad = (t["AD0"] + t["dAD_dLW"] * lw + t["dAD_dpitch"] * pt + t["d2AD_dLW2"] * lw ** 2
          + t["d2AD_dpitch2"] * pt ** 2 + t["d2AD_dLWdpitch"] * lw * pt) * (1 - t["d_f"] * fm) * s ** t["d_u"]
    return {"al_m2": al, "ad_m2": ad, "as_m2": as_}


def make_table(seed=0, u=(4, 6, 8, 10, 12), lw=(0, 1.5, 3, 4.5), pt=(-2, 0, 2, 4), fly=(0, 200, 400, 600),
               truth=TRUTH, noise=NOISE, rho=BOAT.rho_water_kgm3):
    rng = np.random.default_rng(seed)
    g = np.array(list(itertools.product(u, lw, pt, fly)), float)
    areas = truth_areas(truth, *g.T)
    q = 0.5 * rho * g[:, 0] ** 2
    cols = {k: (areas[k] + noise[k] * rng.standard_normal(len(g))) * q for k in areas}
    frame = pd.DataFrame({"case_id": [f"c{i:04d}" for i in range(len(g))], "u_mps": g[:, 0],
                          "leeway_deg": g[:, 1], "pitch_deg": g[:, 2], "fly_mm": g[:, 3],
                          "lift_n": cols["al_m2"], "drag_n": cols["ad_m2"], "side_n": cols["as_m2"]})
    # Lines as ingest reports them: header on line 1, a comment line on 2.
    return records.Table("cfd/daggerboard.csv", frame, np.arange(len(g)) + 3, "foil")


@pytest.fixture(scope="module")
def fitted():
    table = make_table(0)
    out = foils.fit_foil(table, CFG, BOAT)
    return table, out


def test_documents_are_plain_json_and_keyed(fitted):
    _, out = fitted
    assert set(out.models) == {"foil/daggerboard"} and set(out.qa) == {"foil/daggerboard"}
    doc = out.models["foil/daggerboard"]
    text = json.dumps(doc, allow_nan=False, sort_keys=True)
    json.dumps(out.qa["foil/daggerboard"], allow_nan=False)
    assert json.loads(text) == doc
    assert doc["kind"] == "foil" and doc["name"] == "daggerboard"
    assert set(doc["coefficients"]) == set(TRUTH)
    for c in doc["coefficients"].values():
        assert {"estimate", "stderr", "ci95_low", "ci95_high", "bound_active"} <= set(c)
        assert c["ci95_low"] < c["estimate"] < c["ci95_high"] and c["stderr"] > 0


def test_recovers_coefficients_within_their_intervals(fitted):
    _, out = fitted
    coef = out.models["foil/daggerboard"]["coefficients"]
    for name, true in TRUTH.items():
        c = coef[name]
        # 4 standard errors: one draw, 18 coefficients; the coverage test does the 95 % claim.
        assert abs(c["estimate"] - true) < 4 * c["stderr"], (name, c, true)
        assert not c["bound_active"]


def test_evaluated_force_areas_match_truth_within_noise(fitted):
    _, out = fitted
    model = FoilModel.from_dict(json.loads(json.dumps(out.models["foil/daggerboard"])))
    u, lw, pt, fly = np.meshgrid(np.linspace(4, 12, 9), np.linspace(0, 4.5, 7), np.linspace(-2, 4, 7),
                                 np.linspace(0, 600, 5), indexing="ij")
    fa = model.force_areas(u, lw, pt, fly)
    true = truth_areas(TRUTH, u, lw, pt, fly)
    for key, got in zip(("al_m2", "ad_m2", "as_m2"), fa):
        assert got.shape == u.shape
        # Fitted mean error is ~ noise * sqrt(p/n) ~ 0.13 noise; the noise itself bounds it.
        assert np.max(np.abs(got - true[key])) < NOISE[key], key
        assert np.sqrt(np.mean((got - true[key]) ** 2)) < 0.3 * NOISE[key], key


def test_fit_statistics(fitted):
    _, out = fitted
    doc = out.models["foil/daggerboard"]
    for key, q in doc["quantities"].items():
        st = q["fit"]
        assert st["n_cases"] == 320 and st["dof"] == 320 - st["n_coefficients"]
        assert 0.99 < st["r2"] <= 1.0
        assert st["rmse_m2"] == pytest.approx(NOISE[key], rel=0.15)
        assert st["cv_rmse_m2"] == pytest.approx(NOISE[key], rel=0.2)
        assert st["cv_rmse_m2"] >= st["rmse_m2"]   # held-out error cannot beat the in-sample one here
        assert st["max_abs_error_m2"] > st["rmse_m2"]
        assert np.array(q["covariance"]).shape == (st["n_coefficients"],) * 2
    val = doc["validity"]
    assert val["inputs"] == ["u_mps", "leeway_deg", "pitch_deg", "fly_mm"]
    assert val["lower"] == [4, 0, -2, 0] and val["upper"] == [12, 4.5, 4, 600]


def test_crashed_case_is_flagged_with_case_id_and_line():
    table = make_table(1)
    frame = table.frame.copy()
    frame.loc[57, "lift_n"] *= 1.8      # a crashed run: 80 % too much side force
    out = foils.fit_foil(records.Table(table.path, frame, table.lines, "foil"), CFG, BOAT)
    flagged = [o for o in out.qa["foil/daggerboard"]["outliers"] if o["quantity"] == "al_m2"]
    assert any(o["case_id"] == "c0057" and o["line"] == 60 and abs(o["studentized_residual"]) > 3
               for o in flagged), flagged
    assert any("c0057 (line 60" in n for n in out.notes)


def test_exclusions_are_reported():
    ex = (records.Exclusion("cfd/daggerboard.csv", 12, "c9999", "not converged"),)
    out = foils.fit_foil(make_table(2), CFG, BOAT, exclusions=ex)
    assert out.qa["foil/daggerboard"]["exclusions"] == [
        {"path": "cfd/daggerboard.csv", "line": 12, "case_id": "c9999", "reason": "not converged"}]


@pytest.mark.parametrize("changes", [
    {"l_u": 1.8, "s_u": -2.5, "d_u": 2.9},                 # strong speed dependence
    {"l_f": -0.4, "s_f": 1.2, "d_f": -0.8},                # force rising with fly height, steep loss
    {"AL0": -0.01, "dAL_dLW": 0.02, "AS0": 0.0, "dAS_dLW": -0.002},
])
def test_converges_without_hand_tuned_starts(changes):
    truth = dict(TRUTH, **changes)
    out = foils.fit_foil(make_table(3, truth=truth), CFG, BOAT)
    coef = out.models["foil/daggerboard"]["coefficients"]
    for name, true in truth.items():
        assert abs(coef[name]["estimate"] - true) < 5 * coef[name]["stderr"], (name, coef[name], true)


def test_fly_factor_bound_is_imposed_and_reported():
    # The lift disappears exactly at the highest fly height (l_f = 1000/800):
    # noise pushes the free estimate past the bound half the time; this seed does.
    truth = dict(TRUTH, l_f=1.25 * 1.01)
    table = make_table(4, fly=(0, 200, 400, 600, 800), truth=truth)
    out = foils.fit_foil(table, CFG, BOAT)
    doc = out.models["foil/daggerboard"]
    c = doc["coefficients"]["l_f"]
    assert c["bound_active"] and c["estimate"] == pytest.approx(1.25)
    assert c["ci95_high"] <= 1.25
    cons = [k for k in doc["quantities"]["al_m2"]["constraints"] if k["kind"] == "fly-factor-nonnegative"]
    assert cons[0]["active"] and cons[0]["upper"] == pytest.approx(1.25)
    assert any("l_f is held at its bound" in n for n in out.notes)
    model = FoilModel.from_dict(doc)
    al = model.force_areas(10.0, 3.0, 0.0, np.linspace(0, 800, 50)).al_m2
    assert np.all(al >= -1e-12)


def test_drag_nonnegativity_is_imposed_and_reported():
    # True drag bracket dips below zero in the low-leeway, high-pitch corner:
    # the free quadratic would go negative there, the constrained one must not.
    truth = dict(TRUTH, AD0=0.0002, dAD_dLW=0.0002, dAD_dpitch=-0.0002, d2AD_dLW2=0.0001,
                 d2AD_dpitch2=0.00002, d2AD_dLWdpitch=0.0)
    table = make_table(5, truth=truth)
    out = foils.fit_foil(table, CFG, BOAT)
    doc = out.models["foil/daggerboard"]
    cons = [k for k in doc["quantities"]["ad_m2"]["constraints"] if k["kind"] == "drag-bracket-nonnegative"]
    assert cons and all(k["active"] for k in cons)
    assert doc["coefficients"]["AD0"]["bound_active"]
    beta = [doc["coefficients"][n]["estimate"] for n in foils.QUANTITIES[2].bracket]
    qmin, _ = foil_regression.quadratic_box_min(np.array(beta), (0.0, 4.5), (-2.0, 4.0))
    assert qmin > -1e-9
    model = FoilModel.from_dict(doc)
    lw, pt = np.meshgrid(np.linspace(0, 4.5, 46), np.linspace(-2, 4, 61))
    assert np.all(model.force_areas(8.0, lw, pt, 300.0).ad_m2 >= -1e-12)
    assert any("drag non-negativity is active" in n for n in out.notes)
    # Unconstrained drag data of the default truth leaves the constraint off.
    assert not any(k["active"] for k in foils.fit_foil(make_table(5), CFG, BOAT)
                   .models["foil/daggerboard"]["quantities"]["ad_m2"]["constraints"])


def test_quadratic_box_min_is_exact():
    rng = np.random.default_rng(7)
    lw, pt = np.meshgrid(np.linspace(-1, 3, 401), np.linspace(-2, 5, 401))
    for _ in range(30):
        beta = rng.normal(size=6)
        X = foil_regression.design_matrix(lw.ravel(), pt.ravel(), foils.QUANTITIES[2].terms)
        brute = float(np.min(X @ beta))
        exact, where = foil_regression.quadratic_box_min(beta, (-1.0, 3.0), (-2.0, 5.0))
        assert exact <= brute + 1e-12
        assert exact == pytest.approx(brute, abs=1e-3 * max(1.0, abs(brute)))
        assert -1 <= where[0] <= 3 and -2 <= where[1] <= 5


def test_same_input_same_document():
    a = foils.fit_foil(make_table(6), CFG, BOAT)
    b = foils.fit_foil(make_table(6), CFG, BOAT)
    assert json.dumps(a.models, sort_keys=True) == json.dumps(b.models, sort_keys=True)
    assert json.dumps(a.qa, sort_keys=True) == json.dumps(b.qa, sort_keys=True)


# --------------------------------------------------------------------------- #
# Bad matrices: clear FitError / DataError naming the model, never a silent fit
# --------------------------------------------------------------------------- #
def _tie_pitch_to_leeway(frame):
    frame = frame.copy()
    frame["pitch_deg"] = 2.0 * frame["leeway_deg"] - 2.0
    return frame


@pytest.mark.parametrize("kwargs, edit, match", [
    ({"u": (6, 8), "lw": (0, 3), "pt": (0, 2), "fly": (0,)}, None, r"8 converged case\(s\) for the 8 coefficients"),
    ({"u": (8,)}, None, r"every case is at one speed \(8 m/s\).*l_u, s_u, d_u"),
    ({"fly": (300,)}, None, r"every case is at one fly height \(300 mm\).*l_f, s_f, d_f"),
    ({"lw": (2.0,)}, None, r"every case is at one leeway angle \(2 deg\)"),
    ({"pt": (0, 3)}, None, r"pitch angle takes only 2 values.*quadratic pitch term"),
    ({}, _tie_pitch_to_leeway, r"pitch and leeway were varied together"),
])
def test_matrices_that_cannot_determine_the_model(kwargs, edit, match):
    table = make_table(8, **kwargs)
    if edit is not None:
        table = records.Table(table.path, edit(table.frame), table.lines, "foil")
    with pytest.raises(errors.FitError, match=r"^foil/daggerboard: .*" + match) as info:
        foils.fit_foil(table, CFG, BOAT)
    assert info.value.model == "foil/daggerboard"


@pytest.mark.parametrize("speed", [0.0, -4.0])
def test_non_positive_speed_is_a_data_error(speed):
    table = make_table(9)
    frame = table.frame.copy()
    frame.loc[17, "u_mps"] = speed
    with pytest.raises(errors.DataError, match=r"cfd/daggerboard.csv, line 20, column 'u_mps'.*c0017"):
        foils.fit_foil(records.Table(table.path, frame, table.lines, "foil"), CFG, BOAT)


# --------------------------------------------------------------------------- #
# Unconverged CFD cases: excluded by ingest, listed with their reason
# --------------------------------------------------------------------------- #
def test_unconverged_cases_are_excluded_and_listed():
    table = make_table(10)
    frame = table.frame.copy()
    frame["converged"] = "true"
    junk = [5, 77, 250]
    frame.loc[junk, ["lift_n", "drag_n", "side_n"]] *= np.array([40.0, -3.0, 0.01])   # a crashed solver's numbers
    frame.loc[junk, "converged"] = "false"
    text = "# foil export\n" + frame.to_csv(index=False, lineterminator="\n")
    clean, excluded = ingest.read_foil("cfd/daggerboard.csv", text.encode())
    assert len(clean.frame) == len(frame) - 3
    out = foils.fit_foil(clean, CFG, BOAT, exclusions=tuple(excluded))
    qa = out.qa["foil/daggerboard"]
    # Header on line 2 (after the comment): case i sits on line i + 3.
    assert qa["exclusions"] == [{"path": "cfd/daggerboard.csv", "line": i + 3, "case_id": f"c{i:04d}",
                                 "reason": "converged = false"} for i in junk]
    assert not {f"c{i:04d}" for i in junk} & set(qa["cases"]["case_id"])
    # The junk never reached the fit: same coefficients as without those rows.
    ref = foils.fit_foil(records.Table(table.path, table.frame.drop(index=junk).reset_index(drop=True),
                                       np.delete(table.lines, junk), "foil"), CFG, BOAT, cv_folds=0)
    for name, c in out.models["foil/daggerboard"]["coefficients"].items():
        assert c["estimate"] == pytest.approx(ref.models["foil/daggerboard"]["coefficients"][name]["estimate"],
                                              rel=1e-9, abs=1e-15)


def test_outliers_carry_their_reason_and_residual_data():
    table = make_table(1)
    frame = table.frame.copy()
    frame.loc[200, "drag_n"] *= 1.5
    out = foils.fit_foil(records.Table(table.path, frame, table.lines, "foil"), CFG, BOAT, cv_folds=0)
    qa = out.qa["foil/daggerboard"]
    hit = [o for o in qa["outliers"] if o["case_id"] == "c0200" and o["quantity"] == "ad_m2"]
    assert hit and "studentized residual" in hit[0]["reason"] and "beyond +-3" in hit[0]["reason"]
    cases = qa["cases"]
    for key in ("al_m2", "ad_m2", "as_m2"):
        measured, fitted, resid = (np.array(cases[key + s]) for s in ("", "_fit", "_residual"))
        assert np.allclose(measured - fitted, resid, rtol=0, atol=1e-15)
    assert len(cases["u_mps"]) == len(cases["ad_m2_residual"]) == 320


# --------------------------------------------------------------------------- #
# Validity: the data's hull; outside it refused or marked
# --------------------------------------------------------------------------- #
def test_validity_is_the_hull_of_the_data():
    table = make_table(11)
    # No case at high speed AND high fly height: that corner of the box is unsupported.
    keep = ~((table.frame["u_mps"] >= 10) & (table.frame["fly_mm"] >= 400))
    part = records.Table(table.path, table.frame[keep].reset_index(drop=True), table.lines[keep.to_numpy()], "foil")
    out = foils.fit_foil(part, CFG, BOAT, cv_folds=0)
    model = FoilModel.from_dict(json.loads(json.dumps(out.models["foil/daggerboard"])))
    assert out.qa["foil/daggerboard"]["validity_hull_volume_fraction"] < 0.99
    inside = model.force_areas(8.0, 2.0, 1.0, 300.0)
    assert np.isfinite(inside.al_m2)
    with pytest.raises(numerics.OutOfRangeError, match=r"foil/daggerboard: 1 point\(s\) outside .*convex hull"):
        model.force_areas([8.0, 12.0], 2.0, 1.0, [300.0, 600.0])       # inside the box, outside the hull
    with pytest.raises(numerics.OutOfRangeError):
        model.force_areas(13.0, 2.0, 1.0, 0.0)                          # outside the box
    marked = model.force_areas([8.0, 12.0, 13.0], 2.0, 1.0, [300.0, 600.0, 0.0], extrapolate=True)
    assert list(marked.extrapolated) == [False, True, True]
    assert list(marked.ad_m2.extrapolated) == [False, True, True]
    with pytest.raises(numerics.OutOfRangeError, match="u_mps must be positive"):
        model.force_areas(0.0, 2.0, 1.0, 300.0, extrapolate=True)
    # A full factorial's hull is its box: no half-spaces stored.
    full = foils.fit_foil(table, CFG, BOAT, cv_folds=0)
    assert "hull_equations" not in full.models["foil/daggerboard"]["validity"]
    assert full.qa["foil/daggerboard"]["validity_hull_volume_fraction"] == 1.0


def test_force_area_gradient_matches_finite_differences(fitted):
    _, out = fitted
    model = FoilModel.from_dict(out.models["foil/daggerboard"])
    x = [np.array([5.0, 9.0, 11.0]), np.array([0.5, 2.0, 4.0]), np.array([-1.0, 1.5, 3.5]),
         np.array([50.0, 300.0, 550.0])]
    steps = (1e-5, 1e-6, 1e-6, 1e-3)
    for key in ("al_m2", "ad_m2", "as_m2"):
        g = model.gradient(key, *x)
        for j, (h, got) in enumerate(zip(steps, g)):
            hi = [v + h * (i == j) for i, v in enumerate(x)]
            lo = [v - h * (i == j) for i, v in enumerate(x)]
            fd = (getattr(model.force_areas(*hi), key) - getattr(model.force_areas(*lo), key)) / (2 * h)
            assert np.allclose(got, fd, rtol=1e-5, atol=1e-12), (key, j)


# --------------------------------------------------------------------------- #
# The demo campaign: converges unaided, as close to the truth as eq. 18-20 allow
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("name", ["daggerboard", "rudder"])
def test_demo_fit_is_as_close_to_the_truth_as_the_equations_allow(name):
    campaign = ingest.ingest(DEMO)
    cfg = next(f for f in campaign.config.foils if f.name == name)
    out = foils.fit_foil(campaign.foils[name], cfg, campaign.config.boat, cv_folds=0)
    doc = out.models[f"foil/{name}"]
    f = campaign.foils[name].frame
    cases = (f["u_mps"], f["leeway_deg"], f["pitch_deg"], f["fly_mm"])
    # The generator's CFD truth has terms eq. 18-20 lack (heel coupling,
    # LW*pitch, pitch^2, fly^2) on top of which the data carry 1.5 % noise.
    # Eq. 18-20 with the generator's own coefficients miss the truth by the
    # model-form error; the least-squares fit must do at least as well,
    # i.e. the noise must not pull it further from the truth.
    truth = n17.foil_force_areas_true(n17.FOIL_PARAMS[name], n17.FOIL_FORM[name], *cases, f["heel_deg"])
    eq_form = n17.foil_force_areas_eq(n17.FOIL_PARAMS[name], *cases)
    fitted = FoilModel.from_dict(doc).force_areas(*cases)
    for key, got, true, best in zip(("al_m2", "ad_m2", "as_m2"), fitted, truth, eq_form):
        rms = lambda a: float(np.sqrt(np.mean(np.square(a))))  # noqa: E731
        assert rms(got - true) < rms(best - true), key
        assert doc["quantities"][key]["fit"]["r2"] > 0.99
    for c in doc["coefficients"].values():
        assert not c["bound_active"]
    # CFD-like (multiplicative) noise is detected and weighted for.
    assert doc["quantities"]["ad_m2"]["fit"]["error_model"]["kind"] == "relative"


def test_residual_trends_reveal_a_missing_term(fitted):
    # A pitch^2 term eq. 19 cannot represent, of 2.5 noise sigma at the ends:
    # the residuals per pitch level must show it; eq.-form data must not.
    table = make_table(12)
    frame = table.frame.copy()
    q = 0.5 * BOAT.rho_water_kgm3 * frame["u_mps"] ** 2
    frame["side_n"] += 5e-5 * (frame["pitch_deg"] - 1.0) ** 2 * q
    out = foils.fit_foil(records.Table(table.path, frame, table.lines, "foil"), CFG, BOAT, cv_folds=0)
    rows = out.qa["foil/daggerboard"]["residuals_by_input"]["as_m2"]["pitch_deg"]
    assert [r["level"] for r in rows] == [-2, 0, 2, 4] and sum(r["n"] for r in rows) == 320
    assert max(abs(r["t"]) for r in rows) > foils.TREND_T
    assert any("as_m2 residuals trend with pitch_deg" in n for n in out.notes)
    _, clean = fitted
    assert not any("residuals trend" in n for n in clean.notes)
    for per_input in clean.qa["foil/daggerboard"]["residuals_by_input"].values():
        for rows in per_input.values():
            assert all(abs(r["t"]) < foils.TREND_T for r in rows)
