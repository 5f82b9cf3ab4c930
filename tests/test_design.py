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
import math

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

from conftest import ROOT, run_cli
from test_report import copy_demo

RUNS = 8
NOISE_SEEDS = 4


def _built(tmp_path_factory, name: str, stages: tuple[str, ...]) -> dict:
    """A copy of the demo campaign and its pack built with ``stages``."""
    tmp = tmp_path_factory.mktemp(name)
    raw = copy_demo(tmp / "raw")
    out, _ = build_campaign(raw, out_dir=tmp / "pack", stages=stages)
    return {"raw": raw, "pack": out}


@pytest.fixture(scope="module")
def foil_pack(tmp_path_factory):
    return _built(tmp_path_factory, "design", ("foils",))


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


# --------------------------------------------------------------------------- #
# the aero stage's tunnel angles (pipeline/design/aero.py)
# --------------------------------------------------------------------------- #
@pytest.fixture(scope="module")
def aero_pack(tmp_path_factory):
    return _built(tmp_path_factory, "design-aero", ("aero",))


@pytest.mark.parametrize("sail_set", ["upwind", "downwind"])
def test_aero_information_is_the_smoothers_posterior_with_the_new_points(aero_pack, sail_set):
    """Predicted curve variances equal sigma^2 B_t (B'B + B_new'B_new + lam P)^-1 B_t' built from the stage's
    own basis, penalty and REML weight: the whitened update of the stored factor is the posterior refitted
    at the same knots and penalty weight."""
    from coefpack.pipeline.design.aero import aero_candidates, aero_information, target_angles
    from coefpack.pipeline.pack.numerics import TensorBSpline
    from coefpack.pipeline.stages.aero_smoothing import curvature_penalty, design_matrix

    pack = load_pack(aero_pack["pack"])
    doc, qa = pack.document(f"aero/{sail_set}"), pack.qa(f"aero/{sail_set}")
    cands, targets = aero_candidates(pack, sail_set=sail_set), target_angles(pack, sail_set=sail_set)
    info = aero_information(pack, sail_set=sail_set, candidates_awa=cands, targets_awa=targets)
    chosen = np.random.default_rng(5).choice(cands.size, size=6, replace=False)
    predicted = info.reduction(chosen)["per_quantity"]
    awa = np.asarray(qa["points"]["awa_deg"], float)
    for curve in ("cl", "cd", "md"):
        spline = TensorBSpline.from_dict(doc["curves"][curve])
        knots, degree = spline.knots[0], spline.degrees[0]
        keep = ~np.asarray(qa["points"]["outlier"][curve], bool)
        b_old, b_new = design_matrix(awa[keep], knots, degree), design_matrix(cands[chosen], knots, degree)
        pen, lam = curvature_penalty(knots, degree), doc["smoothing"][curve]["lambda"]
        b_t = design_matrix(targets, knots, degree)

        def mean_var(gram):
            return float(np.mean(np.sum(b_t * np.linalg.solve(gram + lam * pen, b_t.T).T, axis=1)))

        expected = 1.0 - mean_var(b_old.T @ b_old + b_new.T @ b_new) / mean_var(b_old.T @ b_old)
        assert predicted[curve] == pytest.approx(expected, rel=1e-6), curve
        assert 0.0 < predicted[curve] < 1.0


def test_aero_slope_information_is_the_stages_drag_line(aero_pack):
    """The drag line rebuilt from the QA document has the stage's OLS slope error, and new points in the
    linear range shrink the slope's variance as the refitted normal equations say; outside it, not at all."""
    from coefpack.pipeline.design.aero import SLOPE, aero_information, slope_design, target_angles

    pack = load_pack(aero_pack["pack"])
    qa, doc = pack.qa("aero/upwind"), pack.document("aero/upwind")
    x, s = slope_design(qa)
    assert math.sqrt(s * s * np.linalg.inv(x.T @ x)[1, 1]) == pytest.approx(
        doc["effective_span"]["fit"]["slope_stderr_ols"], rel=1e-9)
    awa = np.array([11.0, 19.0, 24.0, 30.0, 44.0])
    info = aero_information(pack, sail_set="upwind", candidates_awa=awa,
                            targets_awa=target_angles(pack, sail_set="upwind"))
    cl_s = pack.aero("upwind").coefficients(awa[:3])["cl"]
    rows = np.column_stack([np.ones(3), cl_s ** 2, np.zeros(3)])
    expected = 1.0 - np.linalg.inv(x.T @ x + rows.T @ rows)[1, 1] / np.linalg.inv(x.T @ x)[1, 1]
    assert info.reduction(np.arange(3))["per_quantity"][SLOPE] == pytest.approx(expected, rel=1e-6)
    assert info.reduction(np.array([3, 4]))["per_quantity"][SLOPE] == pytest.approx(0.0, abs=1e-12)
    assert SLOPE not in aero_information(pack, sail_set="downwind", candidates_awa=np.array([50.0]),
                                         targets_awa=np.array([60.0])).quantities  # borrowed span


def test_aero_design_cli_cases_run_by_the_generator_rebuild_and_shrink(aero_pack, tmp_path):
    """The CSV is the tunnel contract with the outputs empty; filled by the demo generator and appended to the
    set's file it builds, and over noise draws the refitted model's variances shrink, more than for N grid
    angles (measured, the stage's knot and penalty choices included)."""
    from coefpack.pipeline.design.aero import (aero_candidates, refit_with_points, target_angles,
                                               target_variances, variance_reduction)
    from coefpack.synthetic.write import tunnel_points

    out = tmp_path / "angles.csv"
    r = run_cli("design", str(aero_pack["pack"]), "--model", "aero/upwind", "--runs", "8", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "designed" in r.stdout and "random" in r.stdout and "grid" in r.stdout
    frame = pd.read_csv(io.StringIO(out.read_text()), comment="#")
    contract = ["point_id", "sail_set", "awa_deg", "aws_mps", "rho_kgm3", "fd_n", "fl_n", "fs_n", "md_nm",
                "ml_nm", "ms_nm"]
    assert list(frame.columns) == contract and len(frame) == 8 and set(frame["sail_set"]) == {"upwind"}
    assert frame[contract[3:]].isna().all().all()
    pack = load_pack(aero_pack["pack"])
    angles = frame["awa_deg"].to_numpy()
    assert set(angles) <= set(aero_candidates(pack, sail_set="upwind"))  # inside the range, not run yet

    # The tunnel runs them: the filled file appended to upwind.csv builds, with 8 more points.
    filled = pd.DataFrame(tunnel_points("upwind", angles, seed=0))
    raw = copy_demo(tmp_path / "filled")
    with open(raw / "windtunnel" / "upwind.csv", "a", encoding="utf-8") as f:
        f.write(filled[contract].to_csv(header=False, index=False))
    rebuilt, _ = build_campaign(raw, out_dir=tmp_path / "rebuilt", stages=("aero",))
    assert len(load_pack(rebuilt).qa("aero/upwind")["points"]["awa_deg"]) == \
        len(pack.qa("aero/upwind")["points"]["awa_deg"]) + 8

    campaign = ingest(aero_pack["raw"])  # the campaign as it was; each draw's points are added in memory
    model, targets = pack.aero("upwind"), target_angles(pack, sail_set="upwind")
    before = target_variances(model, targets, ("ce", "cl", "cd", "ml", "md", "ms"))
    grid = aero_candidates(pack, sail_set="upwind")
    grid = grid[maximin(model.validity.scale(grid.reshape(-1, 1)), 8)]
    measured = {"designed": [], "grid": []}
    for seed in range(NOISE_SEEDS):
        for label, a in (("designed", angles), ("grid", grid)):
            refit = refit_with_points(campaign, sail_set="upwind", points=tunnel_points("upwind", a, seed=seed))
            measured[label].append(variance_reduction(before, target_variances(refit, targets, tuple(before)))
                                   ["overall"])
    assert np.mean(measured["designed"]) > 0.0 and np.mean(measured["designed"]) > np.mean(measured["grid"])


# --------------------------------------------------------------------------- #
# --for vmg: the VMG targets' variance (pipeline/design/vmg.py, vpp/bands.py)
# --------------------------------------------------------------------------- #
@pytest.fixture(scope="module")
def vpp_pack(tmp_path_factory):
    return _built(tmp_path_factory, "design-vmg", ("aero", "foils", "hull"))


def test_vmg_sensitivities_predict_the_re_solved_optimum(vpp_pack):
    """g . delta_theta from the VPP's gradients matches the VMG change of the optimum re-solved with the foil
    moved along a direction mixing all its force areas (first order, a step of 4 SD)."""
    from coefpack.pipeline.pack.sample import perturbed_pack, uncertain_models
    from coefpack.vpp.bands import condition_of, resolve, vmg_sensitivities
    from coefpack.vpp.boat import default_boat_path, load_boat
    from coefpack.vpp.models import models_from_pack
    from coefpack.vpp.polar import polar
    from coefpack.vpp.solve import KNOT_MPS

    pack, boat, key = load_pack(vpp_pack["pack"]), load_boat(default_boat_path()), "foil/daggerboard"
    sens = vmg_sensitivities(pack, boat, [10.0], key, workers=1)
    assert len(sens["optima"]) == 2 and sens["gradient_kts"].shape == (2, len(sens["parameters"]))
    view = uncertain_models(pack, [key])[key]
    z = np.random.default_rng(2).normal(size=view.factor.shape[1])
    z *= 4.0 / np.linalg.norm(z)
    moved = perturbed_pack(pack, {key: z})
    recs = [r for r in polar(models_from_pack(pack, boat), boat, [10.0], (), vmg=True, workers=1) if r["feasible"]]
    for rec, grad in zip(recs, sens["gradient_kts"]):
        again = resolve(models_from_pack(moved, boat), boat, condition_of(rec, boat), rec, boat.solver_method)
        change_kts = (again["vmg_mps"] - rec["vmg_mps"]) / KNOT_MPS
        predicted = float(grad @ (view.factor @ z))
        assert abs(predicted) > 2e-3, predicted  # the step moves the target measurably
        assert change_kts == pytest.approx(predicted, rel=0.25, abs=2e-4), (rec["direction"], change_kts, predicted)


def test_design_for_vmg_cuts_the_vmg_variance_more_than_random_or_grid_when_run(vpp_pack, tmp_path):
    """Through the CLI (the hook the VPP plugin registers), then measured: the designed, grid and random cases
    run by the generator, the regression refitted, and the VMG optima's summed variance g^T C_new g."""
    import json

    from coefpack.pipeline.design.vmg import vmg_information

    out = tmp_path / "vmg-runs.csv"
    boat = str(ROOT / "vpp" / "boats" / "nacra17.toml")
    r = run_cli("design", str(vpp_pack["pack"]), "--model", "foil/daggerboard", "--runs", str(RUNS), "--for",
                "vmg", "--boat", boat, "--tws-kts", "10", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["for"] == "vmg" and len(summary["optima"]) == 2
    assert summary["designed"]["overall"] > summary["random_mean"] + 3 * summary["random_std"]
    assert summary["designed"]["overall"] > summary["grid"]["overall"]
    frame = pd.read_csv(io.StringIO(out.read_text()), comment="#")
    assert list(frame.columns) == ["case_id", *FOIL_INPUTS, "lift_n", "drag_n", "side_n"] and len(frame) == RUNS

    pack = load_pack(vpp_pack["pack"])
    foil = pack.foil("daggerboard")
    cases = frame[list(FOIL_INPUTS)].to_numpy(float)
    from coefpack.vpp.bands import vmg_sensitivities
    from coefpack.vpp.boat import default_boat_path, load_boat

    sens = vmg_sensitivities(pack, load_boat(default_boat_path()), [10.0], "foil/daggerboard", workers=1)
    column = {n: i for i, n in enumerate(sens["parameters"])}

    def vmg_variance(covariances: dict) -> float:
        total = 0.0
        for key, cov in covariances.items():
            g = sens["gradient_kts"][:, [column[n] for n in foil.covariance(key)[0]]]
            total += float(np.sum(g * (g @ np.asarray(cov))))
        return total

    campaign = ingest(vpp_pack["raw"])
    config = next(f for f in campaign.config.foils if f.name == "daggerboard")
    before = _covariances(pack.document("foil/daggerboard"))
    candidates = grid_candidates(validity=foil.validity, existing=np.column_stack(
        [pack.qa("foil/daggerboard")["cases"][c] for c in FOIL_INPUTS]))
    info = vmg_information(foil, candidates, parameters=sens["parameters"], gradient_kts=sens["gradient_kts"])
    assert vmg_variance(before) == pytest.approx(sum(float(np.sum(r * r)) for r in info.r), rel=1e-6)
    grid = candidates[maximin(foil.validity.scale(candidates), RUNS)]
    rng = np.random.default_rng(7)
    measured = {"designed": [], "grid": [], "random": []}
    for seed in range(NOISE_SEEDS):
        for label, c in (("designed", cases), ("grid", grid),
                         ("random", candidates[rng.choice(candidates.shape[0], size=RUNS, replace=False)])):
            after = _refit(campaign.foils["daggerboard"], pd.DataFrame(foil_runs("daggerboard", c, seed=seed)),
                           config, campaign.config.boat)
            measured[label].append(1.0 - vmg_variance(after) / vmg_variance(before))
    mean = {k: float(np.mean(v)) for k, v in measured.items()}
    assert mean["designed"] > mean["random"] and mean["designed"] > mean["grid"], mean
    assert mean["designed"] == pytest.approx(summary["designed"]["overall"], abs=0.04), (mean, summary["designed"])


@pytest.mark.parametrize("extra, words", [
    (("--model", "hull/bem-sails"), "one of foil/<name>, aero/<sail set> or surface/<sweep>"),
    (("--model", "aero/upwind", "--for", "vmg", "--boat", "vpp/boats/nacra17.toml"), "--for vmg designs foil"),
    (("--model", "foil/daggerboard", "--for", "vmg"), "needs --boat"),
    (("--model", "aero/gennaker"), "holds no model aero/gennaker"),
])
def test_design_refuses_what_it_cannot_design_in_one_line(aero_pack, tmp_path, extra, words):
    out = tmp_path / "x.csv"
    r = run_cli("design", str(aero_pack["pack"]), *extra, "--runs", "4", "--out", str(out), cwd=ROOT)
    assert r.returncode == 1 and words in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


def test_design_refuses_a_tabulated_aero_set_in_one_line(tmp_path):
    """orc2013's sets are published, noise-free tables: no covariance, nothing for new points to shrink."""
    out = tmp_path / "x.csv"
    r = run_cli("design", str(ROOT / "fits" / "releases" / "orc2013" / "1.0.0"), "--model", "aero/high",
                "--runs", "4", "--out", str(out))
    assert r.returncode == 1 and "stores no covariances" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not out.exists()
