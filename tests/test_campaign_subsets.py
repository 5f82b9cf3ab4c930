"""Campaigns of any subset of stages (issue 12 item 1): each builds a pack of just its models,
and the pack and its report say which models it lacks and why."""

from __future__ import annotations


import numpy as np
import pytest

from coefpack import load_pack
from coefpack.pipeline.build import build_campaign
from coefpack.pipeline.report.report import build_report

from conftest import DEMO, write_campaign

HEAD = '[campaign]\nname = "subset"\ntitle = "One stage only"\nsynthetic = true\n'
REASONS = {"aero": "no [windtunnel] in campaign.toml", "foil": "no [[foil]] in campaign.toml",
           "hull": "no [hull] in campaign.toml", "surface": "no [[sweep]] in campaign.toml",
           "twist": "no [sailplan] in campaign.toml"}


def sweep_csv() -> str:
    # A full 5 x 4 grid of an exact quadratic: any surface the stage keeps reproduces it at the nodes.
    rows = ["case_id,awa_deg,m_tv,cfx"]
    for i, awa in enumerate(range(10, 60, 10)):
        for j, m in enumerate((0.0, 0.3, 0.6, 1.0)):
            rows.append(f"s{i}{j},{awa},{m},{0.1 + 0.01 * awa + 0.2 * m * m:.6f}")
    return "\n".join(rows) + "\n"


def build(tmp_path, toml: str, files: dict):
    root = write_campaign(tmp_path / "raw", HEAD + toml, files)
    out, result = build_campaign(root, out_dir=tmp_path / "pack", cache_dir=tmp_path / "cache")
    pack = load_pack(out)
    page, summary = build_report(pack)
    return pack, result, page, summary


def check_lacks(result, page, summary, present: set) -> None:
    lacking = {m["stage"]: m["reason"] for m in result.missing}
    assert lacking == {k: v for k, v in REASONS.items() if k not in present}
    assert set(summary["missing"]) == set(lacking)
    for reason in lacking.values():
        assert reason in page


def test_only_a_sweep(tmp_path):
    toml = ('[[sweep]]\nname = "polars"\nfile = "bem/polars.csv"\ninputs = ["awa_deg", "m_tv"]\n'
            'outputs = ["cfx"]\nreference_area_m2 = 16.8\nreference_length_m = 4.1\n'
            'independent = true\n')  # a deterministic solver's points: row-wise folds ask the right question
    pack, result, page, summary = build(tmp_path, toml, {"bem/polars.csv": sweep_csv()})
    assert list(pack.models) == ["surface/polars"]
    assert "rho_water_kgm3" in pack.boat and "reference_area_m2" not in pack.boat
    check_lacks(result, page, summary, {"surface"})
    got = pack.surface("polars").predict(awa_deg=30.0, m_tv=0.6)["cfx"]
    assert float(np.asarray(got)) == pytest.approx(0.1 + 0.3 + 0.2 * 0.36, rel=1e-3)


def test_only_a_wind_tunnel_with_its_boat(tmp_path):
    text = (DEMO / "campaign.toml").read_text()
    boat = text[text.index("[boat]"):text.index("[windtunnel]")]
    tunnel = text[text.index("[windtunnel]"):text.index("[[foil]]")]
    files = {f"windtunnel/{n}": (DEMO / "windtunnel" / n).read_text() for n in ("upwind.csv", "downwind.csv")}
    pack, result, page, summary = build(tmp_path, boat + tunnel, files)
    assert sorted(pack.models) == ["aero/downwind", "aero/upwind"]
    assert pack.boat["reference_area_m2"] == pytest.approx(0.5 * (2.5 * 8.7 + 6.6 * 1.8))
    check_lacks(result, page, summary, {"aero"})
    cl = pack.aero("upwind").coefficients([20.0])["cl"]
    assert np.all(np.isfinite(cl)) and np.all(np.asarray(cl) > 0)


def test_only_a_hull_without_a_boat(tmp_path):
    files = {"cfd/hull.csv": (DEMO / "cfd" / "hull.csv").read_text()}
    pack, result, page, summary = build(tmp_path, '[hull]\nfile = "cfd/hull.csv"\n', files)
    assert list(pack.models) == ["hull"]
    check_lacks(result, page, summary, {"hull"})
    assert pack.hull().resistance_n(5.0, 0.2) > 0
