"""The raw-data contract: every rule, every error, and nothing written on failure."""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from coefpack import load_pack
from coefpack.pipeline.build import build_campaign
from coefpack.pipeline.errors import DataError
from coefpack.pipeline.ingest import ingest

from conftest import CAMPAIGN_TOML, FILES, ROOT, run_cli, tree_digest, write_campaign

BOAT_ONLY = CAMPAIGN_TOML.split("[windtunnel]")[0]


def test_valid_campaign_converts_units_to_canonical(mini_campaign):
    c = ingest(mini_campaign)
    foil = c.foils["daggerboard"].frame
    # u_kts -> u_mps, leeway_rad -> leeway_deg, fly_m -> fly_mm (the contract's canonical units)
    np.testing.assert_allclose(foil["u_mps"], [10 * 1852 / 3600, 12 * 1852 / 3600])
    np.testing.assert_allclose(foil["leeway_deg"], [2.0, 3.0], rtol=1e-12)
    np.testing.assert_allclose(foil["fly_mm"], [100.0, 200.0])
    # the unconverged case is excluded and reported with its line
    assert [(e.case_id, e.line, e.reason) for e in c.exclusions] == [("c3", 4, "converged = false")]
    assert c.foils["daggerboard"].lines.tolist() == [2, 3]
    wt = c.windtunnel[0]
    assert wt.kind == "windtunnel-forces"
    assert wt.frame["sail_set"].tolist() == ["upwind"] * 3          # default: the file's stem
    assert wt.frame["rho_kgm3"].tolist() == [1.25] * 3              # default: rho_air_kgm3
    assert wt.lines.tolist() == [3, 4, 5]                           # comment and header counted
    assert set(c.raw_sha256) == {"campaign.toml", *FILES}
    assert c.config.boat.reference_area_m2 == pytest.approx(0.5 * (2.5 * 8.7 + 6.6 * 1.8))


def test_extra_columns_are_kept_and_comments_skipped(tmp_path):
    files = dict(FILES)
    files["cfd/hull.csv"] = "# a comment\ncase_id,u_mps,buoyancy_m3,resistance_n,solver\n# mid comment\nh1,3,0.1,60,foam\n"
    c = ingest(write_campaign(tmp_path / "c", files=files))
    assert c.hull.frame["solver"].tolist() == ["foam"]
    assert c.hull.lines.tolist() == [4]


def _break(tmp_path, rel: str, text: str, toml: str = CAMPAIGN_TOML) -> Path:
    files = dict(FILES)
    files[rel] = text
    return write_campaign(tmp_path / "broken", toml=toml, files=files)


HULL_HEAD = "case_id,u_mps,buoyancy_m3,resistance_n\n"
FOIL_HEAD = "case_id,u_mps,leeway_deg,pitch_deg,fly_mm,lift_n,drag_n,side_n\n"

CSV_ERRORS = [
    ("missing column", "cfd/hull.csv", "case_id,u_mps,resistance_n\nh1,3,60\n", 1, None, "buoyancy_m3"),
    ("NaN", "cfd/hull.csv", HULL_HEAD + "h1,3,0.1,60\nh2,3,NaN,60\n", 3, "buoyancy_m3", "NaN"),
    ("empty cell", "cfd/hull.csv", HULL_HEAD + "h1,3,,60\n", 2, "buoyancy_m3", "empty cell"),
    ("infinite", "cfd/hull.csv", HULL_HEAD + "h1,3,0.1,inf\n", 2, "resistance_n", "infinite"),
    ("text in a number", "cfd/hull.csv", HULL_HEAD + "h1,3,0.1,sixty\n", 2, "resistance_n", "'sixty' is not a number"),
    ("unknown unit suffix", "cfd/daggerboard.csv",
     "case_id,u_knots,leeway_deg,pitch_deg,fly_mm,lift_n,drag_n,side_n\nc1,10,2,2,100,1,1,1\n", 1, "u_knots",
     "unknown unit suffix '_knots'"),
    ("duplicate case_id", "cfd/daggerboard.csv", FOIL_HEAD + "c1,5,2,2,100,1,1,1\nc2,5,2,3,100,1,1,1\nc1,6,2,2,100,1,1,1\n",
     4, "case_id", "duplicate case_id 'c1' (first on line 2)"),
    ("empty file", "cfd/hull.csv", "", None, None, "empty"),
    ("header only", "cfd/hull.csv", "# only a header\n" + HULL_HEAD, 2, None, "no data rows"),
    ("cell count", "cfd/hull.csv", HULL_HEAD + "h1,3,0.1\n", 2, None, "3 cells, the header has 4"),
    ("zero speed", "cfd/hull.csv", HULL_HEAD + "h1,0,0.1,60\n", 2, "u_mps", "must be positive"),
    ("negative speed", "cfd/daggerboard.csv", FOIL_HEAD + "c1,-5,2,2,100,1,1,1\n", 2, "u_mps", "must be positive"),
    ("bad boolean", "cfd/daggerboard.csv", FOIL_HEAD.strip() + ",converged\nc1,5,2,2,100,1,1,1,yes\n", 2, "converged",
     "'yes' is not true or false"),
    ("all unconverged", "cfd/daggerboard.csv", FOIL_HEAD.strip() + ",converged\nc1,5,2,2,100,1,1,1,false\n", None, None,
     "every case is marked converged = false"),
    ("neither wind-tunnel form", "windtunnel/upwind.csv", "awa_deg,cl,cd\n10,1,0.1\n", 1, None, "lacks cs, md, ml, ms"),
    ("duplicate header", "cfd/hull.csv", "case_id,u_mps,u_mps,buoyancy_m3,resistance_n\nh1,1,1,1,1\n", 1, "u_mps",
     "column appears twice"),
    ("sweep output missing", "bem/sails.csv", "awa_deg,m_tv,cfx\n20,0,0.3\n", 1, None, "'cmx' is missing"),
    ("awa beyond 180", "windtunnel/upwind.csv", FILES["windtunnel/upwind.csv"].replace("p3,20,", "p3,200,"), 5,
     "awa_deg", "200 is outside [0, 180]"),
    ("negative awa", "windtunnel/upwind.csv", FILES["windtunnel/upwind.csv"].replace("p2,15,", "p2,-15,"), 4,
     "awa_deg", "-15 is outside [0, 180]"),
    ("awa in a sweep", "bem/sails.csv", "awa_deg,m_tv,cfx,cmx\n20,0,0.3,0.5\n-20,1,0.35,0.55\n", 3, "awa_deg",
     "outside [0, 180]"),
    ("water density for air", "windtunnel/upwind.csv",
     FILES["windtunnel/upwind.csv"].replace("point_id,awa_deg,aws_mps,", "point_id,awa_deg,rho_kgm3,aws_mps,")
     .replace("p1,10,", "p1,10,1.2,").replace("p2,15,", "p2,15,1000,").replace("p3,20,", "p3,20,1.2,"), 4,
     "rho_kgm3", "1000 is outside [0.5, 2] (air density in kg/m^3)"),
]


@pytest.mark.parametrize("label,rel,text,line,column,message", CSV_ERRORS, ids=[c[0] for c in CSV_ERRORS])
def test_csv_errors_name_file_line_and_column(tmp_path, label, rel, text, line, column, message):
    root = _break(tmp_path, rel, text)
    with pytest.raises(DataError) as info:
        ingest(root)
    err = info.value
    assert err.path.endswith(rel)
    assert err.line == line
    assert err.column == column
    assert message in str(err)


TOML_ERRORS = [
    ("unknown top key", CAMPAIGN_TOML + "\n[extras]\nfoo = 1\n", "unknown key 'extras'", CAMPAIGN_TOML.count("\n") + 2),
    ("unknown nested key", CAMPAIGN_TOML.replace("model_scale = 5.6", "model_scale = 5.6\nmodel_scael = 5.6"),
     "unknown key 'model_scael' in [windtunnel]", 18),
    ("typo in boat", CAMPAIGN_TOML.replace("E_m = 2.5", "E_mm = 2.5"), "unknown key 'E_mm' in [boat]", 7),
    ("wrong type", CAMPAIGN_TOML.replace("model_scale = 5.6", 'model_scale = "big"'), "'windtunnel.model_scale'", 17),
    ("bad name", CAMPAIGN_TOML.replace('name = "mini"', 'name = "Mini Campaign"'), "'campaign.name'", 2),
    ("missing section", CAMPAIGN_TOML.replace("[boat]", "[boot]"), "unknown key 'boot'", 6),
    ("reversed range", CAMPAIGN_TOML.replace("[10.0, 25.0]", "[25.0, 10.0]"), "lower bound must be below", 18),
    ("syntax", CAMPAIGN_TOML.replace('title = "Minimal', 'title = Minimal'), "TOML syntax error", 3),
    ("dotdot path", CAMPAIGN_TOML.replace('"cfd/hull.csv"', '"../hull.csv"'), "'..' would leave", 25),
    ("absolute path", CAMPAIGN_TOML.replace('"cfd/hull.csv"', '"/etc/passwd"'), "must be relative", 25),
    ("missing file", CAMPAIGN_TOML.replace('"cfd/hull.csv"', '"cfd/hul.csv"'), "no such file", 25),
    ("duplicate foil", CAMPAIGN_TOML.replace("[hull]", '[[foil]]\nname = "daggerboard"\nfile = "cfd/hull.csv"\n\n[hull]'),
     "two [[foil]] sections are named 'daggerboard'", 24),
]


@pytest.mark.parametrize("label,toml,message,line", TOML_ERRORS, ids=[c[0] for c in TOML_ERRORS])
def test_campaign_toml_errors(tmp_path, label, toml, message, line):
    root = write_campaign(tmp_path / "c", toml=toml)
    with pytest.raises(DataError) as info:
        ingest(root)
    assert info.value.path.endswith("campaign.toml")
    assert message in str(info.value)
    assert info.value.line == line


def test_symlink_out_of_the_campaign_is_refused(tmp_path):
    outside = tmp_path / "elsewhere.csv"
    outside.write_text(FILES["cfd/hull.csv"])
    root = write_campaign(tmp_path / "c")
    (root / "cfd" / "hull.csv").unlink()
    os.symlink(outside, root / "cfd" / "hull.csv")
    with pytest.raises(DataError, match="links outside the campaign folder"):
        ingest(root)


def test_absent_section_skips_the_stage(tmp_path):
    c = ingest(write_campaign(tmp_path / "c", toml=BOAT_ONLY, files={}))
    assert c.windtunnel == () and c.foils == {} and c.hull is None and c.sailplan is None and c.sweeps == {}


@pytest.mark.parametrize("label,rel,text", [
    ("nan", "cfd/hull.csv", HULL_HEAD + "h1,3,nan,60\n"),
    ("dup", "cfd/daggerboard.csv", FOIL_HEAD + "c1,5,2,2,100,1,1,1\nc1,6,2,2,100,1,1,1\n"),
    ("toml", "campaign.toml", CAMPAIGN_TOML + "typo = 1\n"),
])
def test_cli_failed_build_exits_1_without_traceback_and_keeps_last_good_pack(tmp_path, label, rel, text):
    good = write_campaign(tmp_path / "good", toml=BOAT_ONLY, files={})
    out = tmp_path / "fits" / "mini"
    out.parent.mkdir()  # the output guard makes no folders for a path it is given
    ok = run_cli("build", str(good), "--out", str(out), "--no-cache")
    assert ok.returncode == 0, ok.stderr
    before = tree_digest(tmp_path / "fits")
    assert "manifest.json" in before.get("mini/manifest.json", "") or before

    broken = tmp_path / "broken"
    write_campaign(broken)
    (broken / rel).write_text(text)
    bad = run_cli("build", str(broken), "--out", str(out), "--no-cache")
    assert bad.returncode == 1
    assert "Traceback" not in bad.stderr
    assert Path(rel).name in bad.stderr and "line" in bad.stderr
    assert tree_digest(tmp_path / "fits") == before  # nothing written, nothing lost


def test_cli_usage_error_exits_2():
    result = run_cli("build")
    assert result.returncode == 2
    assert "Traceback" not in result.stderr


def test_bad_sail_plan_geometry_names_the_line(tmp_path, mini_campaign):
    # Geometry errors are found by the solver, after ingest: the line must survive the hand-over.
    from coefpack.pipeline.stages.twist import fit_twist_rates

    files = dict(FILES)
    files["geometry/sailplan.csv"] = (
        "surface,x_le_m,y_le_m,z_le_m,x_te_m,y_te_m,z_te_m\n"
        "main,0,0,1.0,-2.5,0.3,1.0\nmain,0,0,5.0,0,0,5.0\nmain,0,0,9.0,-1.0,0.2,9.0\n")
    root = write_campaign(tmp_path / "bad", files=files)
    c = ingest(root)
    assert c.sailplan.lines == (2, 3, 4)
    with pytest.raises(DataError, match=r"geometry/sailplan.csv, line 3: .*zero chord"):
        fit_twist_rates(c.sailplan, c.config.boat, c.config.sailplan)
    (tmp_path / "fits").mkdir()  # the output guard makes no folders for a path it is given
    before = tree_digest(tmp_path / "fits")
    result = run_cli("build", str(root), "--out", str(tmp_path / "fits" / "bad"), "--no-cache")
    assert result.returncode == 1 and "line 3" in result.stderr and "Traceback" not in result.stderr
    assert tree_digest(tmp_path / "fits") == before


def test_campaign_of_one_stage_needs_no_boat(tmp_path):
    """Issue 12 item 1: a hull-only campaign builds a pack of the hull alone; the rig is whole or absent."""
    demo = ROOT / "raw_data" / "nacra17-demo"
    folder = tmp_path / "hull-only"
    (folder / "cfd").mkdir(parents=True)
    shutil.copy(demo / "cfd" / "hull.csv", folder / "cfd" / "hull.csv")
    head = '[campaign]\nname = "hull-only"\ntitle = "Hull only"\nsynthetic = true\n\n'
    (folder / "campaign.toml").write_text(head + '[hull]\nfile = "cfd/hull.csv"\n')
    c = ingest(folder)
    assert not c.config.boat.has_rig and c.config.boat.reference_area_m2 is None
    assert c.config.boat.rho_water_kgm3 == 1000.0
    out, result = build_campaign(folder, out_dir=tmp_path / "pack")
    pack = load_pack(out)
    assert pack.models == ["hull"] and "reference_area_m2" not in pack.boat
    assert set(pack.missing) >= {"aero", "twist", "foil", "surface"}

    (folder / "campaign.toml").write_text(head + '[boat]\nE_m = 2.5\n\n[hull]\nfile = "cfd/hull.csv"\n')
    with pytest.raises(DataError, match=r"line 6.*\[boat\] gives E_m but not P_m"):
        ingest(folder)
    (folder / "campaign.toml").write_text(head + '[windtunnel]\nfiles = ["cfd/hull.csv"]\nmodel_scale = 1.0\n'
                                          'linear_awa_deg = [10.0, 25.0]\n')
    with pytest.raises(DataError, match=r"line 6.*\[windtunnel\] needs the rig in \[boat\]"):
        ingest(folder)
