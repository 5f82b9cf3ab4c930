"""Designs for sweeps (issue 14 item 4): ``coefpack design PACK --model surface/<sweep>``.

On the real, noisy DSYHS tank series (``raw_data/dsyhs``: a mean of a
varying-coefficient model and a GP) and on copies of it whose surface is
forced to a polynomial or a GP, the predictions are checked against
independent truth: the reader's ``with_std`` variances, the least-squares
covariance refitted on the augmented design, and the GP posterior recomputed
from scratch with the new points in its training set.
"""

from __future__ import annotations

import io
import json
import shutil

import numpy as np
import pandas as pd
import pytest

from coefpack import load_pack
from coefpack.pipeline.design.criteria import maximin
from coefpack.pipeline.design.surface import (RELAXATION_MAX_PARAMETERS, TARGET_LOG2, TARGET_SEED, GPPosterior,
                                              IntegratedVariance, LinearPosterior, box_points, design_surface,
                                              linear_criterion, members, surface_candidates, sweep_inputs)
from coefpack.pipeline.pack.models.surface_smooth import monomials

from conftest import ROOT, run_cli

RUNS = 8
DEMO_1_1 = ROOT / "fits" / "releases" / "nacra17-demo" / "1.1.0"   # surface/bem-sails: an RBF, std constant
DEMO_1_0 = ROOT / "fits" / "releases" / "nacra17-demo" / "1.0.0"   # built before surfaces stored a std


@pytest.fixture(scope="module")
def packs(tmp_path_factory):
    """dsyhs built as it is (std ``mean``) and forced to ``polynomial``, ``varying``, ``gp`` (``model = ...``)."""
    tmp = tmp_path_factory.mktemp("dsyhs")
    out = {"dirs": {}}
    for form in ("mean", "polynomial", "varying", "gp"):
        raw = tmp / f"raw-{form}"
        shutil.copytree(ROOT / "raw_data" / "dsyhs", raw)
        if form != "mean":
            toml = raw / "campaign.toml"
            toml.write_text(toml.read_text().replace("\ngroups = ", f'\nmodel = "{form}"\ngroups = ', 1))
        r = run_cli("build", str(raw), "--out", str(tmp / form))
        assert r.returncode == 0, r.stderr
        out[form], out["dirs"][form] = load_pack(tmp / form), tmp / form
        assert out[form].document("surface/rr")["std"]["rr_per_weight_x1000"]["form"] == form
    return out


def _targets(pack):
    return box_points(pack.surface("rr").validity, log2=7, seed=5)


@pytest.mark.parametrize("form", ["polynomial", "gp"])
def test_posterior_variance_is_the_readers_std_without_the_noise(packs, form):
    pack = packs[form]
    doc = pack.document("surface/rr")["std"]["rr_per_weight_x1000"]
    (_, post), = members(doc, 6)
    t = _targets(pack)
    cov = post.covariance_between(t, t)
    std = pack.surface("rr").predict(**dict(zip(pack.surface("rr").inputs, t.T)), with_std=True)
    truth = std["rr_per_weight_x1000_std"] ** 2 - post.noise(t)
    assert np.allclose(np.diag(cov), truth, rtol=1e-10, atol=1e-10 * float(np.max(truth)))
    assert np.allclose(cov, cov.T, rtol=1e-10, atol=1e-10 * float(np.max(truth)))


def test_linear_prediction_equals_the_refit_covariance_on_the_augmented_design(packs):
    """Polynomial: the stored C is s^2 (F^T F)^-1 of the sweep's table; the A-criterion's target variance
    after the designed runs equals that of s^2 (F_aug^T F_aug)^-1, the refit with the rows added."""
    pack = packs["polynomial"]
    doc = pack.document("surface/rr")["std"]["rr_per_weight_x1000"]
    post = LinearPosterior(doc, 6)
    x = sweep_inputs(pack, name="rr", inputs=pack.surface("rr").inputs)
    f = monomials((x - np.asarray(doc["input_offset"])) / np.asarray(doc["input_scale"]),
                  np.asarray(doc["exponents"]))
    s2 = doc["noise_variance"]
    assert np.allclose(post.covariance, s2 * np.linalg.pinv(f.T @ f), rtol=1e-8, atol=1e-14)
    design = design_surface(pack, name="rr", runs=RUNS)
    f_aug = np.vstack([f, post.features(design.cases())])
    refit = s2 * np.linalg.pinv(f_aug.T @ f_aug)
    t = post.features(box_points(pack.surface("rr").validity, log2=TARGET_LOG2, seed=TARGET_SEED))
    before = np.mean(np.einsum("ni,ij,nj->n", t, post.covariance, t))
    after = np.mean(np.einsum("ni,ij,nj->n", t, refit, t))
    assert design.designed["overall"] == pytest.approx(1.0 - after / before, rel=1e-8)
    assert design.designed["overall"] > design.random_mean and design.designed["overall"] > design.grid["overall"]


def test_a_criterion_and_the_rank_one_updates_agree_for_a_linear_member(packs):
    """The varying member of dsyhs: criteria.py's A-criterion and the greedy's Bayesian-linear updates are
    the same algebra, so their reductions agree for any selection."""
    pack = packs["mean"]
    doc = pack.document("surface/rr")["std"]["rr_per_weight_x1000"]
    varying = next(m for m in doc["members"] if m["form"] == "varying")
    cands, _ = surface_candidates(pack, name="rr")
    cands, t = cands[:96], _targets(pack)
    post = LinearPosterior(varying, 6)
    a = linear_criterion(quantities=["rr"], posteriors=[post], candidates=cands, targets=t)
    iv = IntegratedVariance(quantities=["rr"], member_lists=[[(1.0, post)]], candidates=cands, targets=t)
    picks, left = iv.greedy(5)
    assert a.reduction(picks)["overall"] == pytest.approx(iv.reduction(picks)["overall"], rel=1e-9)
    assert left[0] == pytest.approx(iv.after(picks)[0], rel=1e-9)


def test_a_varying_surface_too_large_for_the_relaxation_takes_the_greedy(packs):
    """294 parameters: the greedy's figure is the A-criterion's for the same points, and beats the baselines."""
    pack = packs["varying"]
    doc = pack.document("surface/rr")["std"]["rr_per_weight_x1000"]
    post = LinearPosterior(doc, 6)
    assert post.covariance.shape[0] > RELAXATION_MAX_PARAMETERS
    design = design_surface(pack, name="rr", runs=RUNS)
    assert design.criterion.startswith("I (integrated variance)")
    t = box_points(pack.surface("rr").validity, log2=TARGET_LOG2, seed=TARGET_SEED)
    a = linear_criterion(quantities=["rr"], posteriors=[post], candidates=design.candidates, targets=t)
    assert a.reduction(design.selected)["overall"] == pytest.approx(design.designed["overall"], rel=1e-9)
    assert design.designed["overall"] > design.random_mean and design.designed["overall"] > design.grid["overall"]


def test_greedy_update_equals_the_gp_posterior_recomputed_with_the_new_points(packs):
    pack = packs["gp"]
    doc = pack.document("surface/rr")["std"]["rr_per_weight_x1000"]
    post = GPPosterior(doc, 6)
    k = post.k
    chol = np.linalg.inv(post.l_inv)
    stored_k = chol @ chol.T                                     # K = L L^T from the stored L^-1
    centres = k.centers * k.scale + k.offset                     # back to the inputs' units
    prior = k.amplitude * post.correlation(centres, centres)
    nugget = np.diag(stored_k) - np.diag(prior)                  # the noise (and the fitter's 1e-10 jitter)
    assert np.allclose(stored_k, prior + np.diag(nugget), rtol=0, atol=1e-9 * k.amplitude)
    assert np.allclose(nugget, k.noise, rtol=1e-4)
    train_k = prior + np.diag(nugget)                            # from scratch: the kernel at the centres
    cands, _ = surface_candidates(pack, name="rr")
    t = _targets(pack)
    iv = IntegratedVariance(quantities=["rr"], member_lists=[[(1.0, post)]], candidates=cands, targets=t)
    picks, left = iv.greedy(RUNS)
    new = cands[picks]
    cross = k.amplitude * post.correlation(centres, new)
    aug = np.block([[train_k, cross],
                    [cross.T, k.amplitude * post.correlation(new, new) + k.noise * np.eye(RUNS)]])
    kt = k.amplitude * post.correlation(np.vstack([centres, new]), t)
    scratch = k.y_scale ** 2 * (k.amplitude - np.sum(kt * np.linalg.solve(aug, kt), axis=0))
    assert left[0] == pytest.approx(np.mean(scratch), rel=1e-8)
    assert iv.after(picks)[0] == pytest.approx(np.mean(scratch), rel=1e-8)


def test_dsyhs_design_beats_random_and_maximin_and_is_written_in_the_bem_contract(packs, tmp_path):
    pack = packs["mean"]
    out = tmp_path / "next.csv"
    r = run_cli("design", str(packs["dirs"]["mean"]), "--model", "surface/rr", "--runs", str(RUNS),
                "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["designed"]["overall"] > summary["random_mean"] + 2 * summary["random_std"]
    assert summary["designed"]["overall"] > summary["grid"]["overall"]
    surface = pack.surface("rr")
    frame = pd.read_csv(io.StringIO(out.read_text()), comment="#")
    assert list(frame.columns) == ["case_id", *surface.inputs, *surface.outputs]   # the bem/ file of the sweep
    assert len(frame) == RUNS and frame["rr_per_weight_x1000"].isna().all() and frame["case_id"].is_unique
    cases = frame[list(surface.inputs)].to_numpy(float)
    assert not surface.validity.outside(cases).any()
    run = sweep_inputs(pack, name="rr", inputs=surface.inputs)
    assert np.min(np.abs(cases[:, None, :] - run[None, :, :]).max(axis=2)) > 1e-6
    assert np.allclose(cases, design_surface(pack, name="rr", runs=RUNS).cases(), rtol=1e-11)


def test_interpolant_sweep_gets_a_maximin_augmentation_with_the_reason(tmp_path):
    out = tmp_path / "bem.csv"
    r = run_cli("design", str(DEMO_1_1), "--model", "surface/bem-sails", "--runs", "6", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "interpolant: no variance model; space-filling" in r.stdout
    pack = load_pack(DEMO_1_1)
    surface = pack.surface("bem-sails")
    cands, run = surface_candidates(pack, name="bem-sails")
    v = surface.validity
    frame = pd.read_csv(out, comment="#")
    assert list(frame.columns) == ["case_id", *surface.inputs, *surface.outputs]
    cases = frame[list(surface.inputs)].to_numpy(float)
    # maximin augmentation: the first case is the candidate farthest from every run point
    gap = np.min(np.sum((v.scale(cands)[:, None, :] - v.scale(run)[None, :, :]) ** 2, axis=2), axis=1)
    assert np.isclose(cases[:, None, :], cands[int(np.argmax(gap))]).all(axis=2).any()
    chosen = maximin(v.scale(cands), 6, existing_scaled=v.scale(run))
    assert np.allclose(np.sort(cases, axis=0), np.sort(cands[chosen], axis=0), rtol=1e-11)


@pytest.mark.parametrize("pack, extra, words", [
    (DEMO_1_0, ("--runs", "4"), "stores no prediction std"),
    (DEMO_1_1, ("--runs", "0"), "--runs 0 must lie between 1 and the 512"),
    (DEMO_1_1, ("--runs", "100000"), "--runs 100000 must lie between 1"),
    (DEMO_1_1, ("--runs", "2", "--candidates", "CANDS"), "lies outside the validity range of surface/bem-sails"),
    (DEMO_1_1, ("--runs", "2", "--candidates", "MISSING"), "missing column(s) m_hr"),
])
def test_sweep_design_refuses_in_one_line(tmp_path, pack, extra, words):
    cands = tmp_path / "cands.csv"
    cands.write_text("awa_deg,m_tv,m_hr,j_tv,j_hr\n400,0.1,0.1,0.1,0.1\n")
    (tmp_path / "missing.csv").write_text("awa_deg,m_tv\n20,0.1\n")
    extra = [str(cands) if a == "CANDS" else str(tmp_path / "missing.csv") if a == "MISSING" else a for a in extra]
    out = tmp_path / "x.csv"
    r = run_cli("design", str(pack), "--model", "surface/bem-sails", *extra, "--out", str(out))
    assert r.returncode == 1 and words in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Traceback" not in r.stderr and not out.exists()
