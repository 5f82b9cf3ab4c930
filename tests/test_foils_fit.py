"""Foil force-area regressions (seed 000 eq. 17-20): recovery, statistics, bounds, QA flags."""

import itertools
import json

import numpy as np
import pandas as pd
import pytest

from coefpack.pipeline import records
from coefpack.pipeline.pack.models.foil import FoilModel
from coefpack.pipeline.stages import foils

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
    qmin, _ = foils.quadratic_box_min(np.array(beta), (0.0, 4.5), (-2.0, 4.0))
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
        X = foils.design_matrix(lw.ravel(), pt.ravel(), foils.QUANTITIES[2].terms)
        brute = float(np.min(X @ beta))
        exact, where = foils.quadratic_box_min(beta, (-1.0, 3.0), (-2.0, 5.0))
        assert exact <= brute + 1e-12
        assert exact == pytest.approx(brute, abs=1e-3 * max(1.0, abs(brute)))
        assert -1 <= where[0] <= 3 and -2 <= where[1] <= 5


def test_same_input_same_document():
    a = foils.fit_foil(make_table(6), CFG, BOAT)
    b = foils.fit_foil(make_table(6), CFG, BOAT)
    assert json.dumps(a.models, sort_keys=True) == json.dumps(b.models, sort_keys=True)
    assert json.dumps(a.qa, sort_keys=True) == json.dumps(b.qa, sort_keys=True)
