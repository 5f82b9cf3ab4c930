"""QA gates of campaign.toml ``[qa]``: which statistic each gate holds, and what a failure does."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from coefpack.pipeline.qa import apply_gates
from coefpack.pipeline.records import StageOutput

from conftest import CAMPAIGN_TOML, DEMO, run_cli, tree_digest, write_campaign

OUTPUTS = {
    "foil/rudder": StageOutput(qa={"foil/rudder": {
        "fit": {"al_m2": {"r2": 0.999, "outliers": [{"case_id": "ru-1"}]},
                "ad_m2": {"r2": 0.95, "outliers": []}}}}),
    "hull": StageOutput(qa={"hull": {"fit": {"r2": 0.97}}}),
}


def verdicts(qa: dict) -> dict:
    out = apply_gates(SimpleNamespace(qa=qa), OUTPUTS)
    return {(v["model"], v["figure"], v["gate"]): (v["status"], v["limit"], v["on_fail"]) for v in out}


def test_global_gates_hold_every_statistic():
    v = verdicts({"min_r2": 0.96, "max_outliers": 0})
    assert v[("foil/rudder", "fit/al_m2/r2", "min_r2")] == ("passed", 0.96, "error")
    assert v[("foil/rudder", "fit/ad_m2/r2", "min_r2")] == ("failed", 0.96, "error")
    assert v[("foil/rudder", "fit/al_m2/outliers", "max_outliers")] == ("failed", 0, "error")
    assert v[("hull", "fit/r2", "min_r2")] == ("passed", 0.96, "error")


def test_a_gate_narrows_to_a_family_a_model_and_a_figure():
    v = verdicts({"min_r2": 0.9, "gate": [
        {"model": "foil", "min_r2": 0.99, "on_fail": "warn"},            # every foil
        {"model": "foil/rudder", "figure": "fit/ad_m2", "min_r2": 0.94},  # one figure of one fit
    ]})
    assert v[("foil/rudder", "fit/al_m2/r2", "min_r2")] == ("passed", 0.99, "warn")
    assert v[("foil/rudder", "fit/ad_m2/r2", "min_r2")] == ("passed", 0.94, "warn")
    assert v[("hull", "fit/r2", "min_r2")] == ("passed", 0.9, "error")
    # 'fit/a' is not a path prefix of 'fit/al_m2': figures match whole path segments
    v = verdicts({"gate": [{"model": "foil/rudder", "figure": "fit/a", "min_r2": 0.999}]})
    assert not any(key[0] == "foil/rudder" for key in v)


def test_a_failed_error_gate_fails_the_build_naming_fit_and_figure(tmp_path):
    toml = CAMPAIGN_TOML.split("[windtunnel]")[0] + '[[foil]]\nname = "rudder"\nfile = "cfd/rudder.csv"\n'
    files = {"cfd/rudder.csv": (DEMO / "cfd" / "rudder.csv").read_text()}
    bad = write_campaign(tmp_path / "bad", toml=toml + "\n[qa]\nmin_r2 = 1.5\n", files=files)
    (tmp_path / "fits").mkdir()  # the output guard makes no folders for a path it is given
    result = run_cli("build", str(bad), "--out", str(tmp_path / "fits" / "bad"), "--no-cache")
    assert result.returncode == 1 and "Traceback" not in result.stderr  # 1.5 is no R²: refused by the schema
    assert "campaign.toml" in result.stderr and "min_r2" in result.stderr
    gate = '\n[qa]\nmin_r2 = 0.9\n\n[[qa.gate]]\nmodel = "foil/rudder"\nfigure = "fit/al_m2"\nmin_r2 = 0.99999\n'
    strict = write_campaign(tmp_path / "strict", toml=toml + gate, files=files)
    before = tree_digest(tmp_path / "fits")
    result = run_cli("build", str(strict), "--out", str(tmp_path / "fits" / "strict"), "--no-cache")
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert "QA gate failed: foil/rudder: fit/al_m2/r2 = 0.99" in result.stderr and "min_r2 = 0.99999" in result.stderr
    assert "ad_m2" not in result.stderr  # the other figures pass the global 0.9
    assert tree_digest(tmp_path / "fits") == before
    warn = write_campaign(tmp_path / "warn", toml=toml + gate + 'on_fail = "warn"\n', files=files)
    result = run_cli("build", str(warn), "--out", str(tmp_path / "fits" / "warn"), "--no-cache")
    assert result.returncode == 0 and "fit/al_m2/r2" in result.stderr
    from coefpack import load_pack
    gates = load_pack(tmp_path / "fits" / "warn").meta["gates"]
    assert [(g["figure"], g["status"], g["on_fail"]) for g in gates if g["status"] == "failed"] == \
        [("fit/al_m2/r2", "failed", "warn")]
