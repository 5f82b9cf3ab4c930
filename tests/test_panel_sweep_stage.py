"""``[[panel_sweep]]`` as a campaign stage (issue 18 item 5): the build runs the lattice over the trim
grid and the sweeps stage fits it into a surface that reproduces the lattice between the grid's nodes."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from coefpack import load_pack
from coefpack.panel import forces, geometry
from coefpack.panel.solver import OnsetFlow, Solver
from coefpack.pipeline.build import build_campaign
from coefpack.pipeline.campaign import load_campaign_config
from coefpack.pipeline.cli import main
from coefpack.pipeline.errors import DataError

from conftest import tree_digest

FIXTURE = Path(__file__).resolve().parent / "data" / "panel-sweep-wing"
N_CHORD, N_SPAN = 4, 12                # the fixture's lattice
WAKE_AWA_DEG = 21.0                    # the middle of its awa_deg grid, 12..30: the sweep's frozen legs


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("panel-sweep")
    raw = tmp / "raw"
    shutil.copytree(FIXTURE, raw)
    before = tree_digest(raw)
    out, result = build_campaign(raw, out_dir=tmp / "pack", cache_dir=tmp / "cache")
    assert tree_digest(raw) == before          # nothing written into the campaign (raw_data/ is the user's)
    return raw, tmp, out, result


def lattice_truth(awa_deg: float, twist_deg: float):
    """The lattice solved directly at one trim, as the sweep solves it (legs frozen per geometry)."""
    sections = geometry.read_sections_csv(FIXTURE / "geometry" / "sailplan.csv")
    area = float(geometry.build_lattice(sections, N_CHORD, N_SPAN).surface_area_m2().sum())
    lat = geometry.build_lattice(geometry.twisted(sections, twist_deg), N_CHORD, N_SPAN)
    solver = Solver(lat, OnsetFlow(awa_deg=WAKE_AWA_DEG), 0.0)
    return forces.evaluate(solver, OnsetFlow(awa_deg=awa_deg), reference_area_m2=area)


def test_the_surface_reproduces_the_lattice_at_held_out_trims(built):
    """Trims between every node of the 7 x 4 grid (none of them was solved for the surface)."""
    _, _, out, _ = built
    surface = load_pack(out).surface("main-lattice")
    for awa, twist in ((14.5, 2.5), (21.0, 7.5), (27.5, 12.5), (16.0, 11.0)):
        truth = lattice_truth(awa, twist)
        got = surface.predict(awa_deg=awa, twist_deg=twist)
        assert float(got["cl"]) == pytest.approx(truth.cl, rel=1e-4)
        assert float(got["cdi"]) == pytest.approx(truth.cdi, rel=2e-3)
        assert float(got["z_ce_m"]) == pytest.approx(truth.z_ce_m, abs=5e-3)
        lift = np.array([np.sin(np.radians(awa)), np.cos(np.radians(awa))])
        cf = np.array([float(got["cfx"]), float(got["cfy"])])
        assert cf @ lift == pytest.approx(truth.cl, rel=1e-3)   # the force surfaces agree with the lift's


def test_the_pack_holds_the_generated_table_and_the_cv_figures(built, tmp_path):
    raw, _, out, result = built
    pack = load_pack(out)
    assert list(pack.models) == ["surface/main-lattice"]
    table = pack.qa("panel-sweep/main-lattice")
    assert table["factorizations"] == 4 and len(table["rows"]) == 28
    qa = pack.qa("surface/main-lattice")
    assert qa["cross_validation"]["kind"] == "leave-one-group-out"        # one lattice (twist) held out
    assert qa["cross_validation"]["groups"] == ["twist_deg"]
    assert "panel_sweep" not in pack.missing and "surface" not in pack.missing
    # the rows are what `coefpack sweep` writes for the same grid, value for value
    csv = tmp_path / "lattice.csv"
    assert main(["sweep", str(raw / "geometry" / "sailplan.csv"), "--grid", "awa_deg=12:30:7",
                 "twist_deg=0:15:4", "--n-chord", "4", "--n-span", "12", "--mirror-z-m", "0",
                 "--out", str(csv), "--workers", "1"]) == 0
    lines = [ln.split(",") for ln in csv.read_text().splitlines() if not ln.startswith(("#", "case_id"))]
    written = np.array([[float(v) for v in ln[1:]] for ln in lines])
    np.testing.assert_array_equal(written, np.array(table["rows"]))


def test_a_second_build_is_cached_and_byte_identical(built):
    raw, tmp, out, _ = built
    again, result = build_campaign(raw, out_dir=tmp / "pack2", cache_dir=tmp / "cache")
    assert {"panel_sweep", "surface/main-lattice"} <= set(result.cache_hits)
    assert tree_digest(again) == tree_digest(out)


@pytest.mark.parametrize("change, words", [
    (('grid = ["awa_deg=12:30:7", "twist_deg=0:15:4"]', 'grid = ["awa_deg=12:30:7", "twist_deg=5:5:1"]'),
     "at least 2 values each"),
    (('grid = ["awa_deg=12:30:7", "twist_deg=0:15:4"]', 'grid = ["awa_deg=12:30:7", "heel_deg=0:15:4"]'),
     "NAME one of awa_deg, twist_deg"),
    (('[sailplan]\nfile = "geometry/sailplan.csv"\ntwist_deg = [0.0, 20.0]\nmirror_z_m = 0.0\n', ''),
     "needs a \\[sailplan\\]"),
])
def test_bad_panel_sweeps_are_one_line_errors(tmp_path, change, words):
    raw = tmp_path / "raw"
    shutil.copytree(FIXTURE, raw)
    toml = raw / "campaign.toml"
    text = toml.read_text()
    assert change[0] in text
    toml.write_text(text.replace(change[0], change[1]))
    with pytest.raises(DataError, match=words) as exc:
        load_campaign_config(raw)
    assert "campaign.toml" in str(exc.value) and "\n" not in str(exc.value)


def test_the_sweep_runs_on_the_sailplans_lattice(tmp_path):
    """A [sailplan] on the peers' horseshoes sweeps horseshoes: its rows are that lattice's, not rings'."""
    from coefpack.pipeline.ingest import ingest
    from coefpack.pipeline.stages.panel_sweep import run_panel_sweep, sweep_spec

    raw = tmp_path / "raw"
    shutil.copytree(FIXTURE, raw)
    toml = raw / "campaign.toml"
    toml.write_text(toml.read_text().replace('mirror_z_m = 0.0\n', 'mirror_z_m = 0.0\nlattice = "horseshoe"\n'
                                             'wake = "body"\n', 1).replace("n_span = 12", "n_span = 6"))
    campaign = ingest(raw)
    config = campaign.config.panel_sweeps[0]
    assert sweep_spec(campaign, config).lattice == "horseshoe"
    doc = run_panel_sweep(campaign, config)
    row = dict(zip(doc["columns"], doc["rows"][0]))
    sections = geometry.read_sections_csv(raw / "geometry" / "sailplan.csv")
    flow = OnsetFlow(awa_deg=row["awa_deg"])
    for kind, same in (("horseshoe", True), ("ring", False)):
        lattice = geometry.build_lattice(geometry.twisted(sections, row["twist_deg"]), 4, 6, kind=kind)
        case = forces.evaluate(Solver(lattice, flow, 0.0, wake="body"), flow,
                               reference_area_m2=doc["reference_area_m2"])
        assert (row["cl"] == pytest.approx(case.cl, rel=1e-9)) is same, kind
