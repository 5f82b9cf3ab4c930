"""Noise-free coefficient tables (pipeline/stages/aero_table.py) and the real ORC 2013 campaign.

Truth: the table values themselves, SciPy's PCHIP and cubic Hermite splines
(independent of the B-spline storage), the demo generator's cross-product
moments, and an exactly quadratic drag polar.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.interpolate import CubicHermiteSpline, PchipInterpolator

from coefpack import load_pack
from coefpack.pipeline.build import build_campaign
from coefpack.pipeline.errors import DataError, FitError
from coefpack.pipeline.ingest import ingest
from coefpack.pipeline.pack.verify import verify_folder
from coefpack.pipeline.stages import aero, aero_table
from coefpack.synthetic import nacra17 as n17

ORC = Path(__file__).resolve().parents[1] / "raw_data" / "orc2013"
BOAT = """[boat]
E_m = 3.0
P_m = 10.0
I_m = 9.0
J_m = 3.0
geometric_span_m = 12.0
"""


def campaign(tmp_path, csv: str, windtunnel: str = "", sails: str = "") -> Path:
    (tmp_path / "windtunnel").mkdir(parents=True, exist_ok=True)
    (tmp_path / "windtunnel" / "t.csv").write_text(csv)
    (tmp_path / "campaign.toml").write_text(
        '[campaign]\nname = "t"\ntitle = "t"\nsynthetic = true\n\n' + BOAT +
        '\n[windtunnel]\nfiles = ["windtunnel/t.csv"]\nmodel_scale = 1.0\nlinear_awa_deg = [5.0, 25.0]\n'
        + windtunnel + "\n" + sails)
    return tmp_path


def fit(root: Path):
    c = ingest(root)
    out = aero.fit_aero(c.windtunnel, c.config.boat, c.config.windtunnel, None)
    from coefpack.pipeline.pack.models.aero import AeroModel
    return {k.split("/")[1]: AeroModel.from_dict(v) for k, v in out.models.items()}, out, c


def csv_of(frame: pd.DataFrame) -> str:
    return frame.to_csv(index=False, float_format="%.17g")


# --------------------------------------------------------------------------- #
# Storage and interpolation
# --------------------------------------------------------------------------- #
def test_hermite_storage_is_the_cubic_hermite_spline_exactly():
    rng = np.random.default_rng(4)
    x = np.cumsum(rng.uniform(0.5, 7.0, 12))
    y, d = rng.normal(size=12), rng.normal(size=12)
    spline = aero_table.hermite_bspline(x, aero_table.Jet(y, d))
    dense = np.linspace(x[0], x[-1], 2001)
    np.testing.assert_allclose(aero_table._evaluate(spline, dense), CubicHermiteSpline(x, y, d)(dense),
                               rtol=0, atol=1e-12)


TABLE = pd.DataFrame({"awa_deg": [0, 7, 9, 12, 28, 60, 90, 120, 150],
                      "cl": [0.05, 0.948, 1.138, 1.25, 1.427, 1.269, 1.125, 0.838, 0.296],
                      "cd": [0.034, 0.017, 0.015, 0.015, 0.026, 0.113, 0.383, 0.969, 1.316]})


def test_a_combined_table_is_reproduced_and_never_overshoots(tmp_path):
    t = TABLE.assign(sail_set="one")
    models, out, _ = fit(campaign(tmp_path, csv_of(t), "noise_free = true\neffective_span_m = 9.0\n",
                                  '[[windtunnel.sail]]\nname = "one"\narea_m2 = 28.5\nz_ce_m = 4.5\nx_ce_m = -0.5\n'))
    m = models["one"]
    got = m.coefficients(t["awa_deg"].to_numpy(float))
    np.testing.assert_allclose(got["cl"], t["cl"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got["cd"], t["cd"], rtol=0, atol=1e-12)
    # shape-preserving: between two table points the curve stays between their values (PCHIP)
    for c in ("cl", "cd"):
        v = t[c].to_numpy()
        for i in range(len(t) - 1):
            a = np.linspace(t["awa_deg"][i], t["awa_deg"][i + 1], 201)
            y = m.coefficients(a)[c]
            assert np.all(y >= min(v[i], v[i + 1]) - 1e-12) and np.all(y <= max(v[i], v[i + 1]) + 1e-12), (c, i)
        np.testing.assert_allclose(m.coefficients(np.arange(0.0, 150.0, 0.7))[c],
                                   PchipInterpolator(t["awa_deg"], v)(np.arange(0.0, 150.0, 0.7)), atol=1e-12)
    assert out.qa["aero/one"]["outliers"] == []
    assert m._doc["effective_span"]["source"].startswith("campaign")


def test_moments_from_the_centre_of_effort_are_the_cross_product():
    """md, ml, ms from z_ce, x_ce against the demo generator's r x c (synthetic/nacra17.py), cs = 0."""
    a = np.array([10.0, 30.0, 60.0, 90.0, 130.0])
    cl, cd = np.array([0.8, 1.4, 1.2, 0.9, 0.5]), np.array([0.05, 0.12, 0.4, 0.7, 1.0])
    sails = [aero_table.SailTable("s", pd.DataFrame({"awa_deg": a, "cl": cl, "cd": cd}), 1.0, 4.2, -0.7)]
    jet_cl = aero_table.pchip_jet(a, cl, a)
    m, how = aero_table.set_moments(sails, a, jet_cl, ce=0.0, profile=False, reference_area_m2=20.0, model="t")
    md, ml, ms = n17.sail_moment_coefficients(a, cd, cl, 0.0, 4.2, -0.7, a_ref=20.0)
    np.testing.assert_allclose(m["md"].v, md, atol=1e-14)
    np.testing.assert_allclose(m["ml"].v, ml, atol=1e-14)
    np.testing.assert_allclose(m["ms"].v, ms, atol=1e-14)
    # the slopes are the derivatives of those functions (central differences of the exact pieces)
    h = 1e-5
    up = n17.sail_moment_coefficients(a + h, PchipInterpolator(a, cd)(a + h), PchipInterpolator(a, cl)(a + h),
                                      0.0, 4.2, -0.7, a_ref=20.0)
    lo = n17.sail_moment_coefficients(a - h, PchipInterpolator(a, cd)(a - h), PchipInterpolator(a, cl)(a - h),
                                      0.0, 4.2, -0.7, a_ref=20.0)
    inner = slice(1, -1)  # PCHIP's ends have one-sided pieces only
    for k, name in enumerate(("md", "ml", "ms")):
        np.testing.assert_allclose(m[name].d[inner], ((up[k] - lo[k]) / (2 * h))[inner], rtol=1e-5, atol=1e-7)  # C1 at the knots: O(h) differences


def test_the_span_comes_from_the_tables_own_polar_when_it_has_the_points(tmp_path):
    k, cd0 = 0.07, 0.012
    a = np.array([4.0, 6.0, 9.0, 12.0, 16.0, 20.0, 25.0, 35.0, 50.0])
    cl = np.array([0.3, 0.45, 0.68, 0.9, 1.1, 1.25, 1.35, 1.4, 1.3])
    t = pd.DataFrame({"sail_set": "up", "awa_deg": a, "cl": cl, "cd": cd0 + k * cl ** 2,
                      "cs": 0.01, "md": cl * 0.4, "ml": -0.03 * cl, "ms": 0.002})
    models, _, c = fit(campaign(tmp_path, csv_of(t), "noise_free = true\n"))
    m = models["up"]
    assert m.ce == pytest.approx(k, rel=1e-10)
    assert m.effective_span_m == pytest.approx(math.sqrt(c.config.boat.reference_area_m2 / (math.pi * k)), rel=1e-10)
    assert m._doc["effective_span"]["source"].startswith("table drag polar")
    np.testing.assert_allclose(m.coefficients(a)["md"], t["md"], atol=1e-12)   # tabulated moments kept


@pytest.mark.parametrize("csv, windtunnel, match, error", [
    ("awa_deg,cl,cd\n5,0.5,0.02\n5,0.6,0.03\n20,1.2,0.05\n", "noise_free = true\neffective_span_m = 9.0\n",
     r"two values at AWA 5 deg", DataError),
    ("awa_deg,cl,cd\n5,0.5,0.02\n20,1.2,0.05\n", "", "noise_free = true", DataError),
    ("sail,awa_deg,cl,cd\nmain,5,0.5,0.02\nmain,20,1.2,0.05\n", "noise_free = true\neffective_span_m = 9.0\n",
     r"sail 'main' .* no \[\[windtunnel.sail\]\]", DataError),
    ("awa_deg,cl,cd\n5,0.5,0.02\n20,1.2,0.05\n", 'noise_free = true\ndrag_in_table = "profile"\n',
     "give \\[windtunnel\\] effective_span_m", FitError),
])
def test_bad_tables_are_refused_with_a_reason(tmp_path, csv, windtunnel, match, error):
    with pytest.raises(error, match=match) as exc:
        fit(campaign(tmp_path, csv, windtunnel))
    if error is DataError and "two values" in match:
        assert exc.value.line == 3 and exc.value.column == "awa_deg"


# --------------------------------------------------------------------------- #
# The real campaign: raw_data/orc2013
# --------------------------------------------------------------------------- #
@pytest.fixture(scope="module")
def orc(tmp_path_factory):
    out, result = build_campaign(ORC, out_dir=tmp_path_factory.mktemp("orc") / "pack")
    return out, load_pack(out), ingest(ORC)


def test_orc_pack_verifies_and_is_real(orc):
    out, pack, c = orc
    checked = verify_folder(out)   # raises PackError on any failure
    assert any("models load" in line for line in checked)
    assert c.config.synthetic is False
    assert (ORC / "SOURCE.md").is_file()
    assert sorted(m.split("/")[1] for m in pack.models if m.startswith("aero/")) == ["high", "low"]


def test_orc_every_table_value_is_reproduced(orc):
    """At every table angle of each sail: pack = that sail's value x its area share + the other's PCHIP."""
    _, pack, c = orc
    raw = pd.read_csv(ORC / "windtunnel" / "orc2013-sails.csv", comment="#")
    area = c.config.boat.reference_area_m2
    share = {s.name: s.area_m2 / area for s in c.config.windtunnel.sails}
    checked = 0
    for sail_set in ("high", "low"):
        m = pack.aero(sail_set)
        lo, hi = m.validity.lower[0], m.validity.upper[0]
        rows = raw[raw["sail_set"] == sail_set]
        pchip = {(s, col): PchipInterpolator(g["awa_deg"], g[col]) for s, g in rows.groupby("sail")
                 for col in ("cl", "cd")}
        for _, r in rows.iterrows():
            if not lo <= r["awa_deg"] <= hi:
                continue
            got = m.coefficients(float(r["awa_deg"]))
            other = next(s for s in share if s != r["sail"])
            for col in ("cl", "cd"):
                value = float(got[col]) - (m.ce * float(got["cl"]) ** 2 if col == "cd" else 0.0)  # profile table
                own = (value - share[other] * float(pchip[(other, col)](r["awa_deg"]))) / share[r["sail"]]
                assert own == pytest.approx(r[col], abs=1e-12), (sail_set, r["sail"], r["awa_deg"], col)
                checked += 1
    assert checked >= 60


def test_orc_curves_do_not_overshoot_between_table_points(orc):
    """The combined lift between consecutive table angles stays within the sum of each sail's bracket."""
    _, pack, c = orc
    raw = pd.read_csv(ORC / "windtunnel" / "orc2013-sails.csv", comment="#")
    area = c.config.boat.reference_area_m2
    share = {s.name: s.area_m2 / area for s in c.config.windtunnel.sails}
    for sail_set in ("high", "low"):
        m = pack.aero(sail_set)
        rows = raw[raw["sail_set"] == sail_set]
        angles = np.unique(rows["awa_deg"])
        angles = angles[(angles >= m.validity.lower[0]) & (angles <= m.validity.upper[0])]
        for a0, a1 in zip(angles[:-1], angles[1:]):
            # no sail has a table point inside (a0, a1): each sail's PCHIP is monotone there
            lo = hi = 0.0
            for s, g in rows.groupby("sail"):
                ends = PchipInterpolator(g["awa_deg"], g["cl"])([a0, a1])
                lo, hi = lo + share[s] * ends.min(), hi + share[s] * ends.max()
            y = m.coefficients(np.linspace(a0, a1, 101))["cl"]
            assert np.all(y >= lo - 1e-12) and np.all(y <= hi + 1e-12), (sail_set, a0, a1)


def test_campaign_keys_of_sails_and_sail_sets_are_checked(tmp_path):
    """Two sails of one name, an unknown key, and two sail sets of one name: errors naming campaign.toml."""
    from coefpack.pipeline.campaign import load_campaign_config

    sail = '[[windtunnel.sail]]\nname = "main"\narea_m2 = 10.0\n'
    root = campaign(tmp_path / "a", "awa_deg,cl,cd\n5,0.5,0.02\n20,1.2,0.05\n", "noise_free = true\n", sail + sail)
    with pytest.raises(DataError, match=r"two \[\[windtunnel.sail\]\] sections are named 'main'") as exc:
        load_campaign_config(root)
    assert exc.value.path.endswith("campaign.toml") and exc.value.line is not None
    root = campaign(tmp_path / "b", "awa_deg,cl,cd\n5,0.5,0.02\n", "", sail.replace("area_m2", "area_m3"))
    with pytest.raises(DataError, match="area_m3"):
        load_campaign_config(root)
    twice = '\n[sailplan]\nfile = "geometry/s.csv"\ntwist_deg = [0.0, 10.0]\n' + \
        '[[sailplan.sail_set]]\nname = "up"\nsurfaces = ["main"]\n' * 2
    root = campaign(tmp_path / "c", "awa_deg,cl,cd\n5,0.5,0.02\n", "", twice)
    (root / "geometry").mkdir()
    (root / "geometry" / "s.csv").write_text("surface,x_le_m,y_le_m,z_le_m,x_te_m,y_te_m,z_te_m\n")
    with pytest.raises(DataError, match=r"two \[\[sailplan.sail_set\]\] sections are named 'up'"):
        load_campaign_config(root)
