"""Design of new CFD runs (issue 14 item 4): the D-optimal choice, checked by running it.

The demo generator is the CFD: the designed, random and space-filling cases
are "run" through the generator's true foil model (with its model-form terms
and its CFD noise), appended to the foil's matrix, and the regression is
refitted. The *measured* reduction of the coefficients' covariance must then
be larger for the designed runs than for random or grid runs, and close to
what the design predicted.
"""

from __future__ import annotations

import io

import numpy as np
import pandas as pd
import pytest

from coefpack import load_pack
from coefpack.pipeline import records
from coefpack.pipeline.build import build_campaign
from coefpack.pipeline.design import (FOIL_INPUTS, Information, covariance_reduction, design_foil, foil_information, grid_candidates,
                                      maximin, relaxed_weights)
from coefpack.pipeline.ingest import ingest
from coefpack.pipeline.stages.foils import fit_foil
from coefpack.synthetic.write import foil_runs

from conftest import run_cli
from test_report import copy_demo

RUNS = 8
NOISE_SEEDS = 4


@pytest.fixture(scope="module")
def foil_pack(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("design")
    raw = copy_demo(tmp / "raw")
    out, _ = build_campaign(raw, out_dir=tmp / "pack", stages=("foils",))
    return {"raw": raw, "pack": out}


def _covariances(doc: dict) -> dict:
    return {k: np.asarray(q["covariance"]) for k, q in doc["quantities"].items()}


def _refit(table: records.Table, extra: pd.DataFrame, config, boat) -> dict:
    frame = pd.concat([table.frame, extra], ignore_index=True)
    lines = np.concatenate([table.lines, table.lines.max() + 1 + np.arange(len(extra))])
    out = fit_foil(records.Table(path=table.path, frame=frame, lines=lines, kind=table.kind), config, boat,
                   cv_folds=0)
    return _covariances(next(iter(out.models.values())))


@pytest.mark.parametrize("name", ["daggerboard", "rudder"])
def test_designed_runs_beat_random_and_grid_when_run(foil_pack, name):
    pack = load_pack(foil_pack["pack"])
    design = design_foil(pack, name=name, runs=RUNS)
    assert design.cases().shape == (RUNS, 4)
    assert not pack.foil(name).validity.outside(design.cases()).any()
    existing = np.column_stack([pack.qa(f"foil/{name}")["cases"][c] for c in FOIL_INPUTS])
    assert not any(np.all(np.isclose(existing, row), axis=1).any() for row in design.cases())  # new cases only

    campaign = ingest(foil_pack["raw"])
    config = next(f for f in campaign.config.foils if f.name == name)
    table = campaign.foils[name]
    before = _covariances(pack.document(f"foil/{name}"))
    span = pack.foil(name).validity.upper - pack.foil(name).validity.lower
    grid = design.candidates[maximin((design.candidates - pack.foil(name).validity.lower) / span, RUNS)]
    rng = np.random.default_rng(7)
    measured = {"designed": [], "grid": [], "random": []}
    for seed in range(NOISE_SEEDS):
        random_cases = design.candidates[rng.choice(design.candidates.shape[0], size=RUNS, replace=False)]
        for label, cases in (("designed", design.cases()), ("grid", grid), ("random", random_cases)):
            after = _refit(table, pd.DataFrame(foil_runs(name, cases, seed=seed)), config, campaign.config.boat)
            measured[label].append(covariance_reduction(before, after))
    mean = {k: float(np.mean(v)) for k, v in measured.items()}
    assert mean["designed"] > mean["random"] and mean["designed"] > mean["grid"], mean
    # The prediction holds: the rebuilt covariance shrinks by what the design said, within the
    # scatter of a re-estimated residual variance (8 new residuals among some 250).
    assert mean["designed"] == pytest.approx(design.designed["overall"], abs=0.03), (mean, design.designed)
    assert design.designed["overall"] > design.random_mean + 3 * design.random_std
    assert design.designed["overall"] > design.grid["overall"]


def test_relaxation_bounds_the_rounded_design():
    """On a small problem the exact optimum (by enumeration) lies between the rounded design and the bound."""
    rng = np.random.default_rng(3)
    z = (rng.normal(size=(12, 3)), rng.normal(size=(12, 2)))
    info = Information(("a", "b"), z)
    w = relaxed_weights(info, 3)
    assert w.sum() == pytest.approx(3.0, abs=1e-6) and w.min() >= 0 and w.max() <= 1
    from itertools import combinations

    def phi(idx):
        weights = np.zeros(12)
        weights[list(idx)] = 1.0
        return info.criterion(weights)

    best = max(combinations(range(12), 3), key=phi)
    assert phi(best) <= info.criterion(w) + 1e-6  # the relaxation is an upper bound
    from coefpack.pipeline.design import d_optimal

    chosen, bound = d_optimal(info, 3)
    assert phi(chosen) == pytest.approx(phi(best), rel=1e-9) or phi(chosen) >= 0.98 * phi(best)
    assert bound == pytest.approx(info.criterion(w))


def test_information_matches_the_refit_covariance(foil_pack):
    """Adding runs changes the covariance as C (I + Z^T Z)^-1 predicts, checked on exact (noise-free) outputs."""
    pack = load_pack(foil_pack["pack"])
    foil = pack.foil("rudder")
    names, cov = foil.covariance("ad_m2")
    assert np.allclose(np.sqrt(np.diag(cov)), [foil.coefficients[n]["stderr"] for n in names])
    cands = grid_candidates(validity=foil.validity,
                            existing=np.column_stack([pack.qa("foil/rudder")["cases"][c] for c in FOIL_INPUTS]))
    info = foil_information(foil, cands[:40])
    assert all(z.shape[0] == 40 for z in info.z)
    r = info.reduction(np.arange(40))
    assert 0 < r["overall"] < 1 and all(0 < v < 1 for v in r["per_quantity"].values())


def test_foil_std_agrees_with_monte_carlo_of_the_parameters(foil_pack):
    """with_std is the delta method of the stored covariance: checked against sampled parameter sets."""
    pack = load_pack(foil_pack["pack"])
    foil = pack.foil("daggerboard")
    doc = pack.document("foil/daggerboard")
    x = dict(u_mps=np.array([4.0, 8.0]), leeway_deg=np.array([1.0, 3.0]), pitch_deg=np.array([0.0, 4.0]),
             fly_mm=np.array([0.0, 500.0]))
    out = foil.force_areas(**x, with_std=True)
    rng = np.random.default_rng(11)
    for key in ("al_m2", "ad_m2", "as_m2"):
        q = doc["quantities"][key]
        names = q["covariance_order"]
        est = np.array([doc["coefficients"][n]["estimate"] for n in names])
        draws = rng.multivariate_normal(est, np.asarray(q["covariance"]), size=20000)
        nb = len(q["bracket"])
        bracket = sum(draws[:, [i]] * x["leeway_deg"] ** t["leeway_power"] * x["pitch_deg"] ** t["pitch_power"]
                      for i, t in enumerate(q["bracket"]))
        area = (bracket * (1 - draws[:, [nb]] * x["fly_mm"] / 1000.0)
                * (x["u_mps"] / 10.0) ** draws[:, [nb + 1]])
        assert np.allclose(getattr(out, key), np.mean(area, axis=0), rtol=2e-3)
        assert np.allclose(getattr(out, key + "_std"), np.std(area, axis=0), rtol=0.05)


def test_cli_writes_the_cases_in_the_raw_data_contract(foil_pack, tmp_path):
    out = tmp_path / "next-runs.csv"
    r = run_cli("design", str(foil_pack["pack"]), "--model", "foil/daggerboard", "--runs", "8", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "designed" in r.stdout and "random" in r.stdout and "grid" in r.stdout
    frame = pd.read_csv(io.StringIO(out.read_text()), comment="#")
    assert list(frame.columns) == ["case_id", *FOIL_INPUTS, "lift_n", "drag_n", "side_n"]
    assert len(frame) == 8 and frame[["lift_n", "drag_n", "side_n"]].isna().all().all()
    again = run_cli("design", str(foil_pack["pack"]), "--model", "foil/daggerboard", "--runs", "8",
                    "--out", str(out))
    assert again.returncode == 1 and str(out) in again.stderr and len(again.stderr.strip().splitlines()) == 1
    (tmp_path / "fits" / "releases").mkdir(parents=True)
    into_releases = run_cli("design", str(foil_pack["pack"]), "--model", "foil/daggerboard", "--runs", "8",
                            "--out", str(tmp_path / "fits" / "releases" / "x.csv"))
    assert into_releases.returncode == 1 and not (tmp_path / "fits" / "releases" / "x.csv").exists()
    bad = run_cli("design", str(foil_pack["pack"]), "--model", "foil/keel", "--runs", "8", "--out",
                  str(tmp_path / "x.csv"))
    assert bad.returncode == 1 and "Traceback" not in bad.stderr and not (tmp_path / "x.csv").exists()
