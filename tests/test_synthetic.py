"""The synthetic demo campaign: reproducible, true to its stated truth, and
within the raw-data contract (docs/raw-data.md)."""

from __future__ import annotations

import json
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from coefpack.synthetic import ac75, generate
from coefpack.synthetic import nacra17 as n17
from coefpack.synthetic.write import REGEN

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGN = ROOT / "raw_data" / "nacra17-demo"
UNIT_SUFFIXES = ("_deg", "_rad", "_mps", "_kts", "_m", "_mm", "_m2", "_m3", "_n", "_nm", "_kgm3")
DIMENSIONLESS = {"cl", "cd", "cs", "md", "ml", "ms", "flat", "m_tv", "m_hr", "j_tv", "j_hr",
                 "cfx", "cfy", "cfz", "cmx", "cmy", "cmz", "camber"}
TEXT_COLUMNS = {"case_id", "point_id", "sail_set", "surface", "converged"}


def csv(rel: str) -> pd.DataFrame:
    return pd.read_csv(CAMPAIGN / rel, comment="#")


def truth(name: str) -> dict:
    return json.loads((CAMPAIGN / "truth" / f"{name}.json").read_text())


@pytest.fixture(scope="module")
def config() -> dict:
    with open(CAMPAIGN / "campaign.toml", "rb") as f:
        return tomllib.load(f)


# --------------------------------------------------------------------------- #
# reproducibility
# --------------------------------------------------------------------------- #
def test_regeneration_is_byte_identical(tmp_path):
    written = generate(tmp_path / "demo")
    fresh = {p.relative_to(tmp_path / "demo").as_posix(): p.read_bytes() for p in written}
    committed = {p.relative_to(CAMPAIGN).as_posix(): p.read_bytes()
                 for p in sorted(CAMPAIGN.rglob("*")) if p.is_file()}
    assert sorted(fresh) == sorted(committed), "file lists differ: regenerate with " + REGEN
    changed = [name for name in fresh if fresh[name] != committed[name]]
    assert not changed, f"{changed} differ from the generator: regenerate with {REGEN}"


def test_csv_files_say_they_are_synthetic():
    for path in sorted(CAMPAIGN.rglob("*.csv")):
        first = path.read_text(encoding="utf-8").splitlines()[0]
        assert first.startswith("#") and "SYNTHETIC" in first and REGEN in first, path


# --------------------------------------------------------------------------- #
# campaign.toml: the contract's example shape
# --------------------------------------------------------------------------- #
def test_campaign_toml_shape(config):
    assert set(config) == {"campaign", "boat", "windtunnel", "foil", "hull", "sailplan", "sweep", "qa"}
    assert config["qa"] == {"min_r2": 0.98, "max_outliers": 3,
                            "gate": [{"model": "aero", "figure": "drag_polar/fit", "min_r2": 0.985}]}
    assert config["campaign"] == {"name": "nacra17-demo", "title": "Nacra 17 demonstration campaign",
                                  "synthetic": True}
    assert config["boat"] == {"E_m": 2.5, "P_m": 8.7, "I_m": 6.6, "J_m": 1.8, "geometric_span_m": 9.86,
                              "rho_air_kgm3": 1.25, "rho_water_kgm3": 1000.0}
    wt = config["windtunnel"]
    assert set(wt) == {"files", "model_scale", "linear_awa_deg"}
    assert wt["model_scale"] == 5.6 and wt["linear_awa_deg"] == [10.0, 25.0]
    assert [f["name"] for f in config["foil"]] == ["daggerboard", "rudder"]
    assert all(set(f) == {"name", "file"} for f in config["foil"])
    assert set(config["hull"]) == {"file"}
    assert config["sailplan"] == {"file": "geometry/sailplan.csv", "twist_deg": [0.0, 20.0], "mirror_z_m": 0.0,
                                  "sail_set": [{"name": "upwind", "surfaces": ["main", "jib"]}]}
    (sw,) = config["sweep"]
    assert set(sw) == {"name", "file", "inputs", "outputs", "moment_point_m", "vpp_origin_m",
                       "reference_area_m2", "reference_length_m", "independent"}
    assert sw["inputs"] == ["awa_deg", "m_tv", "m_hr", "j_tv", "j_hr"]
    assert sw["outputs"] == ["cfx", "cfy", "cfz", "cmx", "cmy", "cmz"]
    assert sw["moment_point_m"] != sw["vpp_origin_m"]
    assert re.fullmatch(r"[a-z0-9][a-z0-9-]*", config["campaign"]["name"])


def test_every_named_path_exists_inside_the_campaign(config):
    paths = [*config["windtunnel"]["files"], *(f["file"] for f in config["foil"]), config["hull"]["file"],
             config["sailplan"]["file"], *(s["file"] for s in config["sweep"])]
    for rel in paths:
        assert not rel.startswith("/") and ".." not in Path(rel).parts
        full = (CAMPAIGN / rel).resolve()
        assert full.is_file() and CAMPAIGN.resolve() in full.parents
    assert (CAMPAIGN / "geometry" / "sailplan.stl").is_file()


# --------------------------------------------------------------------------- #
# CSV files within the contract
# --------------------------------------------------------------------------- #
ALL_CSV = ["windtunnel/upwind.csv", "windtunnel/downwind.csv", "cfd/daggerboard.csv", "cfd/rudder.csv",
           "cfd/hull.csv", "geometry/sailplan.csv", "bem/sails.csv"]


@pytest.mark.parametrize("rel", ALL_CSV)
def test_columns_have_units_and_values_are_finite(rel):
    df = csv(rel)
    assert len(df) > 0
    for col in df.columns:
        if col in TEXT_COLUMNS:
            assert df[col].notna().all(), (rel, col)
            continue
        assert col in DIMENSIONLESS or col.endswith(UNIT_SUFFIXES), (rel, col)
        values = df[col].to_numpy(dtype=float)
        assert np.isfinite(values).all(), (rel, col)
    if "case_id" in df:
        assert df["case_id"].is_unique, rel


def test_windtunnel_sets():
    up, dn = csv("windtunnel/upwind.csv"), csv("windtunnel/downwind.csv")
    assert {"awa_deg", "aws_mps", "fd_n", "fl_n", "fs_n", "md_nm", "ml_nm", "ms_nm"} <= set(up.columns)
    assert {"awa_deg", "cl", "cd", "cs", "md", "ml", "ms"} <= set(dn.columns)
    assert not {"cl", "cd"} & set(up.columns) and not {"fl_n", "fd_n"} & set(dn.columns)
    for df in (up, dn):
        assert len(df) >= 60
        assert df.groupby("awa_deg").size().min() >= 4  # repeated trims at every AWA
        assert df["point_id"].is_unique
    linear = up["awa_deg"].between(10.0, 25.0)
    assert linear.sum() >= 30 and up.loc[linear, "awa_deg"].nunique() >= 6
    assert not dn["awa_deg"].between(10.0, 25.0).any()
    assert dn["awa_deg"].min() >= 40 and dn["awa_deg"].max() <= 150
    assert up["aws_mps"].between(6.0, 8.0).all() and up["rho_kgm3"].between(1.2, 1.25).all()


@pytest.mark.parametrize("foil", ["daggerboard", "rudder"])
def test_foil_matrices(foil):
    df = csv(f"cfd/{foil}.csv")
    assert {"case_id", "u_mps", "leeway_deg", "pitch_deg", "fly_mm", "lift_n", "drag_n", "side_n",
            "heel_deg", "converged"} <= set(df.columns)
    assert len(df) >= 200
    assert set(df["converged"].astype(str).str.lower()) == {"true", "false"}
    n_bad = (df["converged"].astype(str).str.lower() == "false").sum()
    assert 2 <= n_bad <= 3
    assert df["u_mps"].between(2, 12).all() and df["leeway_deg"].between(0, 4).all()
    assert df["fly_mm"].between(-300, 800).all()
    pmax = 6 if foil == "daggerboard" else 4
    assert df["pitch_deg"].between(-2 if foil == "daggerboard" else 0, pmax).all()
    for col in ("u_mps", "leeway_deg", "pitch_deg", "fly_mm"):
        assert df[col].nunique() >= 5
    # not collinear: the design matrix of eq. 18 has full rank, pitch and leeway independent
    x = df[["u_mps", "leeway_deg", "pitch_deg", "fly_mm"]].to_numpy(float)
    assert abs(np.corrcoef(x.T)[1, 2]) < 0.2
    assert np.linalg.matrix_rank(np.column_stack([np.ones(len(x)), x])) == 5


def test_hull_matrix_is_a_full_grid():
    df = csv("cfd/hull.csv")
    assert df["u_mps"].nunique() >= 5 and df["buoyancy_m3"].nunique() >= 4
    assert len(df) == df["u_mps"].nunique() * df["buoyancy_m3"].nunique()
    assert not df.duplicated(["u_mps", "buoyancy_m3"]).any()
    assert df["u_mps"].min() <= 1 and df["u_mps"].max() >= 10
    assert df["buoyancy_m3"].min() <= 0.05 and df["buoyancy_m3"].max() >= 0.34
    table = df.pivot(index="u_mps", columns="buoyancy_m3", values="resistance_n").to_numpy()
    assert (np.diff(table, axis=1) > 0).all(), "resistance must increase with buoyancy"
    assert (np.diff(table, axis=0) > 0).all(), "resistance must increase with speed"


def test_sweep_is_a_full_grid(config):
    sw = config["sweep"][0]
    df = csv(sw["file"])
    assert list(df.columns) == ["case_id", *sw["inputs"], *sw["outputs"]]
    levels = [df[c].nunique() for c in sw["inputs"]]
    assert min(levels) >= 4 and len(df) == math.prod(levels) <= 3000
    assert not df.duplicated(sw["inputs"]).any()


# --------------------------------------------------------------------------- #
# the truth satisfies its stated relations
# --------------------------------------------------------------------------- #
def test_aero_truth_relations(config):
    t = truth("aero")
    b = config["boat"]
    a_ref = 0.5 * (b["E_m"] * b["P_m"] + b["I_m"] * b["J_m"])
    assert t["A_ref_m2"] == pytest.approx(a_ref, rel=1e-9)
    assert t["S_G_m"] == b["geometric_span_m"]
    assert t["S_E_m"] == pytest.approx(t["S_E_over_S_G"] * t["S_G_m"], rel=1e-9)
    assert t["S_E_over_S_G"] == pytest.approx(0.72, abs=0.005)
    assert t["CE"] == pytest.approx(a_ref / (math.pi * t["S_E_m"] ** 2), rel=1e-9)  # eq. 7
    assert math.sqrt(a_ref / (math.pi * t["CE"])) == pytest.approx(t["S_E_m"], rel=1e-9)  # eq. 6
    up = {k: np.asarray(v) for k, v in t["upwind"].items() if isinstance(v, list)}
    lin = (up["awa_deg"] >= 10) & (up["awa_deg"] <= 25)
    slope = np.diff(up["cl"][lin]) / np.diff(up["awa_deg"][lin])
    assert np.allclose(slope, t["cl_slope_per_deg"], rtol=1e-6)  # linear range is linear
    assert np.allclose(up["cd"], up["cd0"] + t["CE"] * up["cl"] ** 2, rtol=1e-8, atol=1e-9)
    assert 25 < t["upwind"]["awa_cl_max_deg"] < 45 and up["cl"][-1] < t["upwind"]["cl_max"]  # peaks, falls off
    assert (t["upwind"]["vce"] == pytest.approx(np.clip(t["upwind"]["vce"], 0.4, 0.45)))
    # md = cl z_ce / sqrt(A) up to the small cs term
    md_cl = up["md"] / up["cl"] * math.sqrt(a_ref)
    assert np.allclose(md_cl, up["z_ce_m"], rtol=0.01)
    cs_over_cl = np.asarray(t["upwind"]["cs"]) / up["cl"]
    assert (cs_over_cl[lin] < 0.05).all()


def test_foil_truth_relations():
    t = truth("foils")
    assert 5.0 <= t["takeoff_speed_mps"] <= 6.5
    assert t["mass_total_kg"] == pytest.approx(264.0)
    for foil in ("daggerboard", "rudder"):
        d = t[foil]
        s = {k: np.asarray(v) for k, v in d["samples"].items() if isinstance(v, list)}
        al, ad, as_ = n17.foil_force_areas_eq(d["eq_18_20"], s["u_mps"], s["leeway_deg"], s["pitch_deg"],
                                              s["fly_mm"])
        assert np.allclose(al, s["AL_eq_m2"], rtol=1e-8) and np.allclose(as_, s["AS_eq_m2"], rtol=1e-8)
        assert np.allclose(ad, s["AD_eq_m2"], rtol=1e-8)
        # model-form error is present but small (a few per cent of the force areas)
        err = np.abs(s["AS_m2"] - s["AS_eq_m2"]) / np.abs(s["AS_eq_m2"]).mean()
        assert 0 < err.max() < 0.15
        p = d["eq_18_20"]
        assert p["dAL_dLW"] > 5 * abs(p["dAL_dpitch"]) and p["dAS_dpitch"] > 2 * p["dAS_dLW"]
        assert p["l_f"] > 0 and p["s_f"] > 0 and p["d_f"] > 0  # higher fly, less force
    assert t["rudder"]["eq_18_20"]["dAS_dpitch"] < t["daggerboard"]["eq_18_20"]["dAS_dpitch"]
    assert 0.2 <= t["daggerboard"]["planform_area_m2"] <= 0.25
    assert t["rudder"]["planform_area_m2"] < t["daggerboard"]["planform_area_m2"]


def test_hull_truth_relations():
    t = truth("hull")
    g, L = t["g_mps2"], t["params"]["lwl_m"]
    assert L == 5.25 and t["hump"]["froude"] == pytest.approx(0.5)
    assert t["hump"]["u_mps"] == pytest.approx(0.5 * math.sqrt(g * L), rel=1e-9)
    s = t["samples"]
    u, wave = np.asarray(s["u_mps"]), np.asarray(s["wave_n"])
    peak_u = u[np.argmax(wave, axis=0)]
    assert np.allclose(peak_u, t["hump"]["u_mps"], atol=0.1)
    rf = np.asarray(s["friction_n"])
    v = np.asarray(s["buoyancy_m3"])
    re = u[:, None] * L / t["nu_m2s"]
    cf = 0.075 / (np.log10(re) - 2) ** 2  # ITTC-57
    s_wet = t["params"]["wetted_area_coeff"] * np.sqrt(v[None, :] * L)
    expect = t["params"]["form_factor"] * 0.5 * t["rho_water_kgm3"] * u[:, None] ** 2 * s_wet * cf
    assert np.allclose(rf, expect, rtol=1e-8)
    total = np.asarray(s["resistance_n"])
    assert np.allclose(total, rf + wave + np.asarray(s["spray_n"]), rtol=1e-8)
    assert (np.diff(total, axis=1) > 0).all()


def test_sweep_truth_and_moment_transfer(config):
    t = truth("sweep")
    sw = config["sweep"][0]
    assert t["moment_point_m"] == sw["moment_point_m"] and t["vpp_origin_m"] == sw["vpp_origin_m"]
    assert t["reference_area_m2"] == sw["reference_area_m2"]
    df = csv(sw["file"]).set_index(sw["inputs"])
    smp = t["samples_about_vpp_origin"]
    pts, cf, cm_o = (np.asarray(smp[k]) for k in ("points", "cf", "cm"))
    rows = df.loc[[tuple(p) for p in pts]]
    assert np.allclose(rows[["cfx", "cfy", "cfz"]].to_numpy(), cf, rtol=1e-5, atol=1e-6)
    # moments about the file's point, transferred to the VPP origin: cm_o = cm_p + ((p - o)/L) x cf
    cm_p = rows[["cmx", "cmy", "cmz"]].to_numpy()
    d = (np.asarray(sw["moment_point_m"]) - np.asarray(sw["vpp_origin_m"])) / sw["reference_length_m"]
    assert np.allclose(cm_p + np.cross(np.broadcast_to(d, cf.shape), cf), cm_o, rtol=1e-5, atol=1e-5)
    assert not np.allclose(cm_p, cm_o, atol=0.05)  # the transfer matters
    # AC75 magnitudes of seed 001 Table 7 near AWA 12
    near = pts[:, 0] == 12.0
    assert 0.03 < cf[near, 0].mean() < 0.12 and 0.4 < cf[near, 1].mean() < 0.7
    assert -8 < cm_o[near, 0].mean() < -4
    # the file is the noise-free model, to the written precision
    g = ac75.grid_points()
    cf_all, cm_all = ac75.coefficients_about(sw["moment_point_m"], *g.T)
    data = csv(sw["file"])
    assert np.allclose(data[["cfx", "cfy", "cfz"]].to_numpy(), cf_all, rtol=1e-5, atol=1e-7)
    assert np.allclose(data[["cmx", "cmy", "cmz"]].to_numpy(), cm_all, rtol=1e-5, atol=1e-6)


# --------------------------------------------------------------------------- #
# the data determine the truth (no fit is exact, but all are close)
# --------------------------------------------------------------------------- #
def test_effective_span_is_recoverable(config):
    t = truth("aero")
    up = csv("windtunnel/upwind.csv")
    a_m = t["A_ref_m2"] / config["windtunnel"]["model_scale"] ** 2
    q = 0.5 * up["rho_kgm3"] * up["aws_mps"] ** 2
    cl, cd = up["fl_n"] / (q * a_m), up["fd_n"] / (q * a_m)
    lin = up["awa_deg"].between(*config["windtunnel"]["linear_awa_deg"])
    slope, _ = np.polyfit(cl[lin] ** 2, cd[lin], 1)
    resid = cd[lin] - np.polyval(np.polyfit(cl[lin] ** 2, cd[lin], 1), cl[lin] ** 2)
    assert resid.std() > 1e-3  # noisy, not exact
    s_e = math.sqrt(t["A_ref_m2"] / (math.pi * slope))
    assert s_e == pytest.approx(t["S_E_m"], rel=0.03)
    vce = (up["md_nm"] / up["fl_n"]) * config["windtunnel"]["model_scale"] / t["S_G_m"]
    assert 0.4 <= vce.mean() <= 0.45
    assert (np.abs(up["fs_n"]) < 0.05 * up["fl_n"]).mean() > 0.9
    cl_noise = cl.groupby(up["awa_deg"]).std().mean()
    assert 0.02 < cl_noise < 0.06


@pytest.mark.parametrize("foil", ["daggerboard", "rudder"])
def test_foil_linear_terms_are_recoverable(foil):
    p = truth("foils")[foil]["eq_18_20"]
    df = csv(f"cfd/{foil}.csv")
    df = df[df["converged"].astype(str).str.lower() == "true"]
    q = 0.5 * 1000.0 * df["u_mps"] ** 2
    # at fixed exponents, eq. 18/19 are linear in (A0, dA/dLW, dA/dpitch) times the fly factor
    for area, keys in (("lift_n", ("AL0", "dAL_dLW", "dAL_dpitch", "l_f", "l_u")),
                       ("side_n", ("AS0", "dAS_dLW", "dAS_dpitch", "s_f", "s_u"))):
        y = df[area] / q / (df["u_mps"] / 10) ** p[keys[4]]
        f = df["fly_mm"] / 1000
        x = np.column_stack([np.ones(len(df)), df["leeway_deg"], df["pitch_deg"]])
        x = np.column_stack([x, -x * f.to_numpy()[:, None]])
        coef, *_ = np.linalg.lstsq(x, y, rcond=None)
        main = keys[1] if area == "lift_n" else keys[2]
        j = 1 if area == "lift_n" else 2
        assert coef[j] == pytest.approx(p[main], rel=0.1)
        assert not np.allclose(x @ coef, y, rtol=1e-3)


# --------------------------------------------------------------------------- #
# sail plan
# --------------------------------------------------------------------------- #
def test_sailplan_sections():
    df = csv("geometry/sailplan.csv")
    assert set(df["surface"]) == {"main", "jib"}
    main, jib = df[df.surface == "main"], df[df.surface == "jib"]
    assert len(main) >= 4 and len(jib) >= 4
    for s in (main, jib):
        assert (np.diff(s["z_le_m"]) > 0).all()  # foot to head
        assert (s["y_te_m"] > s["y_le_m"]).all()  # sheeted to port
        sheet = np.degrees(np.arctan2(s["y_te_m"] - s["y_le_m"], s["x_le_m"] - s["x_te_m"]))
        eta = (s["z_le_m"] - s["z_le_m"].iloc[0]) / (s["z_le_m"].iloc[-1] - s["z_le_m"].iloc[0])
        k, c = np.polyfit(eta, sheet, 1)
        assert k > 0 and np.allclose(sheet, k * eta + c, atol=1e-3)  # linear twist
    assert main["z_le_m"].max() == pytest.approx(n17.S_G_M)  # headboard at S_G
    chord = np.hypot(main["x_te_m"] - main["x_le_m"], main["y_te_m"] - main["y_le_m"])
    assert chord.iloc[-1] > 0.3 * chord.iloc[0]  # big headboard
    assert jib["z_le_m"].min() > n17.DECK_Z_M + 0.2  # jib foot above the deck
    # jib clear of the main and its wake: ahead of the mast in x, off the main's plane in y
    assert jib["x_te_m"].min() > main["x_le_m"].max() + 0.05
    assert jib["y_te_m"].min() > 0.03
    area = truth("sailplan")["total_area_m2"]
    assert 18.0 < area < 22.0  # seed 000 Table 1: 20.1 m^2 upwind


def test_stl_is_the_same_sail_plan():
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.load(CAMPAIGN / "geometry" / "sailplan.stl")
    assert len(mesh.faces) == truth("sailplan")["stl_triangles"]
    df = csv("geometry/sailplan.csv")
    verts = np.asarray(mesh.vertices)
    for cols in (["x_le_m", "y_le_m", "z_le_m"], ["x_te_m", "y_te_m", "z_te_m"]):
        for p in df[cols].to_numpy():
            assert np.min(np.linalg.norm(verts - p, axis=1)) < 1e-5
    assert mesh.bounds[1][2] == pytest.approx(n17.S_G_M) and mesh.bounds[0][2] == pytest.approx(n17.JIB_TACK_Z_M)
    seg = trimesh.intersections.mesh_plane(mesh, [0, 0, 1], [0, 0, 5.0]).reshape(-1, 3)
    assert seg[:, 0].min() < -1.5 and seg[:, 0].max() > 0.5  # both sails cut


# --------------------------------------------------------------------------- #
# the pipeline's own ingest accepts the campaign (when it is importable)
# --------------------------------------------------------------------------- #
def test_ingest_accepts_the_demo_campaign():
    ingest = pytest.importorskip("coefpack.pipeline.ingest")
    campaign = ingest.ingest(CAMPAIGN)
    assert len(campaign.windtunnel) == 2
    assert set(campaign.foils) == {"daggerboard", "rudder"}
    assert len(campaign.exclusions) == 5
