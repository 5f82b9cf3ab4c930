"""The real DSYHS campaign (raw_data/dsyhs/): tank data of 18 hull forms that no generator made.

Truth is the measured data itself: every figure checked here is recomputed in
the test from the committed CSV and the held-out predictions of the QA
document (leave-one-hull-out), not read back as a number the stage printed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from coefpack import load_pack

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGN = ROOT / "raw_data" / "dsyhs"
OUT = "rr_per_weight_x1000"
HULL = ["lcb_pct", "cp", "l_disp", "b_t", "l_b"]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    from coefpack.pipeline.build import build_campaign
    root = tmp_path_factory.mktemp("dsyhs")
    out, _ = build_campaign(CAMPAIGN, out_dir=root / "dsyhs", cache_dir=root / "cache")
    qa = json.loads((Path(out) / "qa" / "surface-rr.json").read_text())
    return Path(out), qa


@pytest.fixture(scope="module")
def data():
    return pd.read_csv(CAMPAIGN / "tank" / "dsyhs.csv")


def _heldout(qa, data):
    """Held-out predictions and stds in the file's row order, and the measured values."""
    e = qa["grouped"]["errors"][OUT]
    lines = np.asarray(qa["residuals"]["lines"])
    order = np.argsort(lines)  # file lines 2.. in file order
    p = np.asarray(e["heldout_prediction"])[order]
    s = np.asarray(e["heldout_std"])[order]
    return p, s, data[OUT].to_numpy()


def test_committed_campaign_builds_a_real_pack(built, data):
    out, qa = built
    pack = load_pack(out)
    assert pack.meta["campaign"]["synthetic"] is False
    surf = pack.surface("rr")
    assert surf.inputs == ("lcb_pct", "cp", "l_disp", "b_t", "l_b", "fn")
    row = data.iloc[100]
    ev = surf.predict(**{c: row[c] for c in surf.inputs}, with_std=True)
    assert abs(float(ev[OUT]) - row[OUT]) < 3 * float(ev[OUT + "_std"])
    # A new hull form of the series inside the parameter ranges (outside the 18 hulls' hull).
    new = dict(lcb_pct=-4.0, cp=0.55, l_disp=4.5, b_t=3.5, l_b=3.3, fn=0.36)
    ev = surf.predict(**new, with_std=True)
    assert 0 < float(ev[OUT]) < 62 and float(ev[OUT + "_std"]) > 0
    assert qa["cross_validation"]["kind"] == "leave-one-group-out"
    assert qa["cross_validation"]["designs"] == 18


def test_leave_one_hull_out_beats_both_baselines(built, data):
    _, qa = built
    p, _, y = _heldout(qa, data)
    rmse = float(np.sqrt(np.mean((p - y) ** 2)))
    assert rmse == pytest.approx(qa["grouped"]["errors"][OUT]["grouped_cv_rmse"], rel=1e-9)
    base = qa["grouped"]["baselines"]
    assert rmse < base["gradient_boosting"][OUT]["cv_rmse"]
    assert rmse < base["gp_raw"][OUT]["cv_rmse"]
    assert rmse < 1.0  # the rbf:quintic gave 38,000 on unseen hulls


def test_95_percent_bands_cover_left_out_hulls(built, data):
    _, qa = built
    p, s, y = _heldout(qa, data)
    inside = np.abs(y - p) <= 1.96 * s
    assert 0.88 <= inside.mean() <= 0.995, inside.mean()
    # and not by being vacuous: the band's median half-width is below the data's spread / 10
    assert np.median(1.96 * s) < np.std(y) / 10


def test_identical_hulls_are_named(built, data):
    _, qa = built
    found = qa["grouped"]["identical_designs"]
    assert len(found) == 1
    hulls = sorted({c.split("-")[0] for ids in found[0]["case_ids"] for c in ids})
    assert hulls == ["h04", "h05"]
    # independently: h04 and h05 have different parameters and the same column
    h = data.assign(hull=data.case_id.str[:3])
    a, b = h[h.hull == "h04"], h[h.hull == "h05"]
    assert not np.array_equal(a[HULL].iloc[0], b[HULL].iloc[0])
    assert np.array_equal(a[OUT].to_numpy(), b[OUT].to_numpy())


def test_gate_guards_the_validity_box(built):
    out, qa = built
    surf = load_pack(out).surface("rr")
    lo, hi = surf.validity.lower, surf.validity.upper
    P = lo + np.random.default_rng(0).random((5000, lo.size)) * (hi - lo)
    v = surf.evaluate(P)[:, 0]
    assert qa["outputs"][OUT]["gate"]["passed"]
    assert v.min() > -62 * 10 and v.max() < 62 * 11
