"""The hull stage on real tow-tank-like data with scatter (tests/data/hull-dsyhs, published DSYHS tank data).

Truth here is the measurements themselves (held out), the one documented
non-monotone row of the fixture's README, and invariants of the linear
smoother (the hat matrix's trace, replicate variance).
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from coefpack import load_pack
from coefpack.pipeline import records
from coefpack.pipeline.build import build_campaign
from coefpack.pipeline.ingest import read_hull
from coefpack.pipeline.pack.models.hull import HullModel
from coefpack.pipeline.report.report import build_report
from coefpack.pipeline.stages import hull

from conftest import ROOT

FIXTURE = ROOT / "tests" / "data" / "hull-dsyhs"
ODD = "h17-02"                       # the one altered row (README.md of the fixture)
CFG, BOAT = records.HullConfig("cfd/hull.csv"), records.BoatConfig()
Z95 = 1.959963984540054


def table() -> records.Table:
    return read_hull("cfd/hull.csv", (FIXTURE / "cfd" / "hull.csv").read_bytes())


def subset(t: records.Table, keep: np.ndarray) -> records.Table:
    return records.Table(t.path, t.frame[keep].reset_index(drop=True), t.lines[keep], "hull")


def model_of(out) -> HullModel:
    return HullModel.from_dict(json.loads(json.dumps(out.models["hull"], allow_nan=False)))


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("hull-dsyhs")
    out, result = build_campaign(FIXTURE, out_dir=root / "pack", cache_dir=root / "cache")
    return load_pack(out), result


def test_hull_only_campaign_builds_a_pack_of_just_the_hull(built):
    pack, result = built
    assert list(pack.models) == ["hull"]
    assert {m["stage"]: m["reason"] for m in result.missing} == {
        "aero": "no [windtunnel] in campaign.toml", "foil": "no [[foil]] in campaign.toml",
        "surface": "no [[sweep]] in campaign.toml", "twist": "no [sailplan] in campaign.toml"}
    assert pack.boat == {"rho_air_kgm3": 1.25, "rho_water_kgm3": 1000.0}      # no rig was given
    page, summary = build_report(pack)
    assert set(summary["missing"]) == {"aero", "foil", "surface", "twist"}
    assert "no [windtunnel] in campaign.toml" in page and "no [[sweep]] in campaign.toml" in page


def test_every_case_is_kept_and_the_non_monotone_one_is_named(built):
    pack, _ = built
    qa = pack.qa("hull")
    frame = table().frame
    assert qa["cases"]["case_id"] == list(frame["case_id"]) and qa["n_cases"] == 21
    assert [o["case_id"] for o in qa["outliers"]] == [ODD]
    assert "monotonicity" in qa["outliers"][0]["reason"] and qa["outliers"][0]["line"] == 11
    (pair,) = qa["non_monotone"]
    assert (pair["lighter"]["case_id"], pair["heavier"]["case_id"], pair["odd_case_id"]) == ("h21-02", ODD, ODD)
    assert ODD in pack.hull().fit["odd_case_ids"]
    page, _ = build_report(pack)
    assert ODD in page and "falls with buoyancy" in page


def test_leaving_out_a_speed_predicts_it_within_10_percent():
    # Independent of the stage's own CV: the speed's rows are removed from the file, the stage is
    # run on the rest, and the pack reader predicts the removed measurements.
    t = table()
    u = t.frame["u_mps"].to_numpy()
    levels = np.unique(u)
    errors = {}
    for level in levels[1:-1]:
        keep = u != level
        model = model_of(hull.fit_hull(subset(t, keep), CFG, BOAT))
        held = t.frame[~keep]
        pred = model.resistance_n(held["u_mps"].to_numpy(), held["buoyancy_m3"].to_numpy())
        errors[float(level)] = float(np.max(np.abs(pred / held["resistance_n"].to_numpy() - 1)))
    assert max(errors.values()) < 0.10, errors
    # The QA document reports the same question, per left-out speed, within the same bound.
    out = hull.fit_hull(t, CFG, BOAT)
    loso = out.qa["hull"]["cross_validation"]["leave_one_speed_out"]
    assert [r["u_mps"] for r in loso["levels"]] == levels.tolist()
    assert 0 < loso["interior_max_rel_error"] < 0.10
    assert out.qa["hull"]["cross_validation"]["leave_one_load_out"]["interior_max_rel_error"] > 0


def test_resistance_positive_and_increasing_on_the_validity_box(built):
    pack, _ = built
    model = pack.hull()
    lo, hi = model.validity.lower, model.validity.upper
    U, V = np.meshgrid(np.linspace(lo[0], hi[0], 301), np.linspace(lo[1], hi[1], 91), indexing="ij")
    R = model.resistance_n(U, V)
    assert np.all(R > 0)
    assert np.all(np.diff(R, axis=0) > 0)
    assert np.all(np.diff(R, axis=1) >= -1e-9 * R[:, 1:])
    g = model.resistance_gradient(U, V)
    assert np.all(g.dr_du_n_per_mps > 0) and np.all(g.dr_dbuoyancy_n_per_m3 >= -1e-9 * R)


def test_std_bands_cover_held_out_points_at_about_the_nominal_rate(built):
    # Each interior speed left out of the file; the refitted pack's 95 % band of a new measurement
    # (surface std and the estimated noise) must hold about 95 % of the removed measurements.
    t = table()
    f = t.frame
    u = f["u_mps"].to_numpy()
    inside, rel_band = [], []
    for level in np.unique(u)[1:-1]:
        keep = u != level
        model = model_of(hull.fit_hull(subset(t, keep), CFG, BOAT))
        held = f[~keep]
        R, sd = model.resistance_n(held["u_mps"].to_numpy(), held["buoyancy_m3"].to_numpy(), with_std=True)
        band = np.sqrt(sd ** 2 + (model.noise_std_rel * R) ** 2)
        inside.extend(np.abs(held["resistance_n"].to_numpy() - R) <= Z95 * band)
        rel_band.extend(band / R)
    assert len(inside) == 15
    assert np.mean(inside) >= 0.8, np.mean(inside)
    assert np.median(rel_band) < 0.10          # and the band is not made wide to cover
    # The stage's own grouped CV (speeds and loads) reports its coverage beside the errors.
    cv = built[0].qa("hull")["cross_validation"]
    assert all(0.8 <= cv[s]["coverage_95"] <= 1.0 for s in ("leave_one_speed_out", "leave_one_load_out"))


def test_stored_std_is_the_smoother_posterior(built):
    # Wahba (1983): at the data, var q_i = s2 h_ii, so the summed variances over s2 are the trace
    # of the hat matrix, the effective dof the stage reports.
    pack, _ = built
    model = pack.hull()
    f = table().frame
    R, sd = model.resistance_n(f["u_mps"].to_numpy(), f["buoyancy_m3"].to_numpy(), with_std=True)
    fit = model.fit
    assert fit["method"] == "smoothing" and fit["noise_source"] == "residuals"
    assert np.sum((sd / R) ** 2) / model.noise_std_rel ** 2 == pytest.approx(fit["effective_dof"], rel=1e-6)
    assert np.all(sd / R < model.noise_std_rel)      # h_ii < 1


def test_noise_from_replicate_runs():
    # Every case run twice, at exp(+d) and exp(-d) of the measurement: the pooled within-pair
    # variance of ln R is 2 d^2 exactly, and the stage must take the noise from it.
    t = table()
    d = 0.02
    f = t.frame
    up, down = f.copy(), f.copy()
    up["resistance_n"] *= np.exp(d)
    down["resistance_n"] *= np.exp(-d)
    both = pd.concat([up, down], ignore_index=True)
    rep = records.Table(t.path, both, np.concatenate([t.lines, t.lines + 100]), "hull")
    out = hull.fit_hull(rep, CFG, BOAT)
    fit = out.models["hull"]["fit"]
    assert fit["noise_source"] == "replicates"
    assert fit["noise_std_rel"] == pytest.approx(np.sqrt(2) * d, rel=1e-9)
    assert out.qa["hull"]["n_cases"] == 42
    # The stored std is scaled by that noise: summed over the cases, var / s2 is the hat trace.
    R, sd = model_of(out).resistance_n(both["u_mps"].to_numpy(), both["buoyancy_m3"].to_numpy(), with_std=True)
    assert np.sum((sd / R) ** 2) / fit["noise_std_rel"] ** 2 == pytest.approx(fit["effective_dof"], rel=1e-6)


def test_a_pack_without_std_says_so():
    old = load_pack(ROOT / "fits" / "releases" / "nacra17-demo" / "1.0.0").hull()
    with pytest.raises(ValueError, match="carries no std"):
        old.resistance_n(4.0, 0.2, with_std=True)


def test_carriage_speeds_that_scatter_around_their_nominal_value_are_one_speed():
    # Each run's speed off its nominal value by -0.4, 0 or +0.4 % (a carriage never holds it exactly):
    # still 7 speeds x 3 loads, every case kept, the odd one named, held-out speeds within 10 %.
    t = table()
    f = t.frame.copy()
    f["u_mps"] = f["u_mps"] * (1.0 + 0.004 * (np.arange(len(f)) % 3 - 1))
    out = hull.fit_hull(records.Table(t.path, f, t.lines, "hull"), CFG, BOAT)
    doc, qa = out.models["hull"], out.qa["hull"]
    assert len(doc["grid"]["u_mps"]) == 7 and len(doc["grid"]["buoyancy_m3"]) == 3
    assert doc["validity"]["lower"][0] == f["u_mps"].min() and doc["validity"]["upper"][0] == f["u_mps"].max()
    assert qa["n_cases"] == 21 and [o["case_id"] for o in qa["outliers"]] == [ODD]
    assert qa["cross_validation"]["leave_one_speed_out"]["interior_max_rel_error"] < 0.10
    model = model_of(out)
    assert np.allclose(model.resistance_n(f["u_mps"].to_numpy(), f["buoyancy_m3"].to_numpy()),
                       qa["cases"]["resistance_fit_n"], rtol=1e-12)


def test_std_outside_the_box_is_marked_and_that_of_the_nearest_grid_point(built):
    model = built[0].hull()
    hi = model.validity.upper
    with pytest.raises(Exception, match="outside"):
        model.resistance_n(1.2 * hi[0], hi[1], with_std=True)
    R, sd = model.resistance_n([hi[0], 1.2 * hi[0]], hi[1], extrapolate=True, with_std=True)
    assert sd.extrapolated.tolist() == [False, True] and R.extrapolated.tolist() == [False, True]
    assert sd[1] / R[1] == pytest.approx(sd[0] / R[0], rel=1e-12)
