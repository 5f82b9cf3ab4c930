"""``coefpack panel``: output, trims, image-plane default, exit codes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from coefpack.panel import forces, geometry
from coefpack.panel.solver import OnsetFlow
from coefpack.pipeline.cli import main

DEMO = Path(__file__).resolve().parents[1] / "raw_data" / "nacra17-demo"
CSV = DEMO / "geometry" / "sailplan.csv"
SMALL = ["--n-chord", "3", "--n-span", "8"]


def run_json(capsys, *argv):
    assert main(["panel", *argv, *SMALL, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_prints_the_figures(capsys):
    assert main(["panel", str(CSV), "--awa-deg", "25", *SMALL]) == 0
    out = capsys.readouterr().out
    for key in ("awa_deg", "cl ", "cdi", "z_ce_m", "span_efficiency", "lift_share[main]", "lift_share[jib]"):
        assert key in out


def test_json_matches_the_library(capsys):
    out = run_json(capsys, str(CSV), "--awa-deg", "25")
    ref = forces.run_case(geometry.read_sections_csv(CSV), OnsetFlow(awa_deg=25.0), mirror_z_m=0.0,
                          n_chord=3, n_span=8).result
    assert out["cl"] == pytest.approx(ref.cl, rel=1e-12)
    assert out["cdi"] == pytest.approx(ref.cdi, rel=1e-12)
    assert out["awa_deg"] == 25.0 and out["mirror_z_m"] == 0.0
    assert sum(out["lift_share"].values()) == pytest.approx(1.0)


def test_cl_target_solves_the_onset_angle(capsys):
    out = run_json(capsys, str(CSV), "--awa-deg", "25", "--cl", "1.6")
    assert out["cl"] == pytest.approx(1.6, abs=2e-3)
    assert out["awa_deg"] != 25.0
    # The solved angle reproduces the target when run directly.
    again = run_json(capsys, str(CSV), "--awa-deg", str(out["awa_deg"]))
    assert again["cl"] == pytest.approx(1.6, abs=2e-3)


def test_twist_lowers_the_centre_of_effort(capsys):
    flat = run_json(capsys, str(CSV), "--awa-deg", "25", "--cl", "1.5")
    twisted = run_json(capsys, str(CSV), "--awa-deg", "25", "--cl", "1.5", "--twist-deg", "10")
    assert twisted["z_ce_m"] < flat["z_ce_m"] - 0.1
    assert twisted["cdi"] > flat["cdi"]


def test_image_plane_options(capsys, tmp_path):
    default = run_json(capsys, str(CSV), "--awa-deg", "25")
    none = run_json(capsys, str(CSV), "--awa-deg", "25", "--no-mirror")
    raised = run_json(capsys, str(CSV), "--awa-deg", "25", "--mirror-z-m", "0.5")
    assert none["mirror_z_m"] is None and raised["mirror_z_m"] == 0.5
    # The endplate raises the lift; a plane closer to the foot raises it more.
    assert none["cl"] < default["cl"] < raised["cl"]
    # Outside a campaign folder the contract's water plane z = 0 is the default.
    loose = tmp_path / "sailplan.csv"
    shutil.copy(CSV, loose)
    assert run_json(capsys, str(loose), "--awa-deg", "25")["mirror_z_m"] == 0.0
    # A campaign without [sailplan] mirror_z_m means no image.
    camp = tmp_path / "camp"
    (camp / "geometry").mkdir(parents=True)
    shutil.copy(CSV, camp / "geometry" / "sailplan.csv")
    (camp / "campaign.toml").write_text("[sailplan]\nfile = 'geometry/sailplan.csv'\n", encoding="utf-8")
    assert run_json(capsys, str(camp / "geometry" / "sailplan.csv"), "--awa-deg", "25")["mirror_z_m"] is None


def test_mesh_input_and_export(capsys, tmp_path):
    target = tmp_path / "rig.obj"
    out = run_json(capsys, str(DEMO / "geometry" / "sailplan.stl"), "--awa-deg", "25",
                   "--export-mesh", str(target))
    assert target.stat().st_size > 0
    csv = run_json(capsys, str(CSV), "--awa-deg", "25")
    assert out["cl"] == pytest.approx(csv["cl"], rel=1e-3)


@pytest.mark.parametrize("argv, message", [
    (["missing.csv", "--awa-deg", "25"], "no such file"),
    (["{bad}", "--awa-deg", "25"], "ordered foot to head"),
    ([str(CSV), "--awa-deg", "25", "--cl", "40"], "no onset angle"),
    ([str(CSV), "--awa-deg", "10"], "wake of 'jib' lies in the plane of 'main'"),
    ([str(CSV), "--awa-deg", "150"], "running forward over the sail"),
    (["{below}", "--awa-deg", "25"], "below the image plane z = 0 m"),
])
def test_bad_input_exits_1_with_one_line(capsys, tmp_path, argv, message):
    bad = tmp_path / "bad.csv"
    bad.write_text("surface,x_le_m,y_le_m,z_le_m,x_te_m,y_te_m,z_te_m\nmain,0,0,5,-2,0,5\nmain,0,0,1,-1,0,1\n",
                   encoding="utf-8")
    below = tmp_path / "below.csv"
    below.write_text("surface,x_le_m,y_le_m,z_le_m,x_te_m,y_te_m,z_te_m\nmain,0,0,-0.001,-2,0,-0.001\n"
                     "main,0,0,5,-1,0,5\n", encoding="utf-8")
    argv = [{"{bad}": str(bad), "{below}": str(below)}.get(a, a) for a in argv]
    assert main(["panel", *argv, *SMALL]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_usage_error_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["panel", str(CSV), "--awa-deg", "25", "--no-mirror", "--mirror-z-m", "1"])
    assert exc.value.code == 2


@pytest.mark.parametrize("argv,message", [
    (["--awa-deg", "nan"], "--awa-deg: must be finite, not nan"),
    (["--awa-deg", "400"], "--awa-deg: must lie in [0, 180], not 400"),
    (["--awa-deg", "25", "--cl", "inf"], "--cl: must be finite, not inf"),
    (["--awa-deg", "25", "--twist-deg", "nan"], "--twist-deg: must be finite, not nan"),
])
def test_non_finite_or_out_of_range_arguments_are_usage_errors(capsys, argv, message):
    with pytest.raises(SystemExit) as exit_info:
        main(["panel", str(CSV), *argv])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and message in err and "Traceback" not in err


def _main_only(tmp_path) -> Path:
    """The demo sail plan without its jib (whose body-axis legs would run in the main's lee)."""
    main_only = tmp_path / "main.csv"
    main_only.write_text("".join(ln for ln in CSV.read_text(encoding="utf-8").splitlines(keepends=True)
                                 if not ln.startswith("jib")), encoding="utf-8")
    return main_only


def test_conventions_from_the_options_or_the_campaign(capsys, tmp_path):
    main_only = _main_only(tmp_path)
    default = run_json(capsys, str(main_only), "--awa-deg", "25")
    peers = run_json(capsys, str(main_only), "--awa-deg", "25", "--wake", "body", "--forces", "spanwise")
    assert (default["wake"], default["forces"], peers["wake"], peers["forces"]) == ("onset", "all", "body", "spanwise")
    lib = forces.run_case(geometry.read_sections_csv(main_only), OnsetFlow(awa_deg=25.0), mirror_z_m=0.0,
                          n_chord=3, n_span=8, wake="body", forces="spanwise").result
    assert peers["cl"] == pytest.approx(lib.cl, rel=1e-12) and peers["cl"] != default["cl"]
    camp = tmp_path / "camp"
    (camp / "geometry").mkdir(parents=True)
    shutil.copy(main_only, camp / "geometry" / "sailplan.csv")
    (camp / "campaign.toml").write_text("[sailplan]\nmirror_z_m = 0.0\nwake = 'body'\nforces = 'spanwise'\n",
                                        encoding="utf-8")
    from_campaign = run_json(capsys, str(camp / "geometry" / "sailplan.csv"), "--awa-deg", "25")
    assert from_campaign["cl"] == peers["cl"] and from_campaign["wake"] == "body"


def test_lattice_from_the_option_or_the_campaign(capsys, tmp_path):
    main_csv = _main_only(tmp_path)          # horseshoes take the body-axis wake only
    default = run_json(capsys, str(main_csv), "--awa-deg", "25")
    horseshoe = run_json(capsys, str(main_csv), "--awa-deg", "25", "--lattice", "horseshoe", "--wake", "body")
    assert (default["lattice"], horseshoe["lattice"]) == ("ring", "horseshoe")
    lib = forces.run_case(geometry.read_sections_csv(main_csv), OnsetFlow(awa_deg=25.0), mirror_z_m=0.0,
                          n_chord=3, n_span=8, lattice="horseshoe", wake="body").result
    assert horseshoe["cl"] == pytest.approx(lib.cl, rel=1e-12) and horseshoe["cl"] != default["cl"]
    camp = tmp_path / "camp"
    (camp / "geometry").mkdir(parents=True)
    shutil.copy(main_csv, camp / "geometry" / "sailplan.csv")
    (camp / "campaign.toml").write_text("[sailplan]\nmirror_z_m = 0.0\nlattice = 'horseshoe'\nwake = 'body'\n",
                                        encoding="utf-8")
    assert run_json(capsys, str(camp / "geometry" / "sailplan.csv"), "--awa-deg", "25")["cl"] == horseshoe["cl"]
    (camp / "campaign.toml").write_text("[sailplan]\nlattice = 'vortex'\n", encoding="utf-8")
    assert main(["panel", str(camp / "geometry" / "sailplan.csv"), "--awa-deg", "25", *SMALL]) == 1
    assert "[sailplan] lattice = 'vortex': expected one of ring, horseshoe, planar" in capsys.readouterr().err


def test_straight_horseshoe_legs_along_the_onset_are_refused_in_one_line(capsys):
    for lattice in ("horseshoe", "planar"):
        assert main(["panel", str(CSV), "--awa-deg", "25", "--lattice", lattice, "--wake", "onset", *SMALL]) == 1
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "Traceback" not in err
        assert f"the {lattice} lattice cannot take wake 'onset'" in err and "use wake 'body'" in err
