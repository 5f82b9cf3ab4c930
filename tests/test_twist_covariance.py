"""The joint covariance of the twist stage's two rates (issue 14): from the line fits, into the aero
document, out of the reader's ``covariance()`` and drawn jointly by the pack sampler."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from coefpack.pipeline import records
from coefpack.pipeline.pack.models.aero import AeroModel
from coefpack.pipeline.pack.sample import FAMILIES
from coefpack.pipeline.stages import aero, twist
from coefpack.pipeline.stages.twist_lines import joint_slope_covariance, polynomial_fit

TWIST_DEG = np.linspace(0.0, 20.0, 9)          # the stage's grid
SIGMA = np.array([[1.0e-8, 1.4e-8], [1.4e-8, 4.0e-8]])   # per-point misfit covariance, correlation 0.7


def _draws(rng, n: int) -> np.ndarray:
    """``n`` replicates of the two quantities on the grid: lines plus correlated misfits, (n, 2, 9)."""
    lines = np.array([1e-2 + 1.7e-3 * TWIST_DEG, 0.49 - 2.1e-3 * TWIST_DEG])
    noise = rng.standard_normal((n, TWIST_DEG.size, 2)) @ np.linalg.cholesky(SIGMA).T
    return lines[None] + np.swapaxes(noise, 1, 2)


def test_joint_slope_covariance_matches_a_brute_force_monte_carlo_of_the_line_fits():
    """Truth: lines with misfits of known covariance SIGMA at every twist. The slopes' covariance is
    SIGMA / Sxx (multivariate regression with one design); the empirical covariance of 20,000 pairs
    of fitted slopes must agree, and the estimator, averaged over 2,000 replicates, must be unbiased."""
    rng = np.random.default_rng(20261218)
    sxx = float(np.sum((TWIST_DEG - TWIST_DEG.mean()) ** 2))
    truth = SIGMA / sxx
    y = _draws(rng, 20_000)
    c = (TWIST_DEG - TWIST_DEG.mean()) / sxx
    slopes = y @ c                                                   # (n, 2): least-squares slopes
    empirical = np.cov(slopes.T)
    # relative MC error of a covariance from 20,000 pairs: ~1.2 % off-diagonal, 1 % diagonal
    np.testing.assert_allclose(empirical, truth, rtol=0.05)
    estimates = np.array([joint_slope_covariance(TWIST_DEG, y[k]) for k in range(2000)])
    # one estimate has 7 degrees of freedom (relative SD ~0.7 off-diagonal); the mean of 2,000: ~1.5 %
    np.testing.assert_allclose(estimates.mean(axis=0), truth, rtol=0.06)
    # its diagonal is the standard error of each separate line fit
    one = y[0]
    for k in range(2):
        assert estimates[0][k, k] == pytest.approx(polynomial_fit(TWIST_DEG, one[k], 1)["stderr"][1] ** 2,
                                                   rel=1e-10)


def test_the_stage_stores_the_covariance_of_its_own_lines():
    z, c = np.array([0.0, 10.0]), np.array([1.5, 0.5])
    frame = pd.DataFrame({"surface": "wing", "x_le_m": 0.25 * c, "y_le_m": 0.0, "z_le_m": z,
                          "x_te_m": -0.75 * c, "y_te_m": 0.0, "z_te_m": z})
    boat = records.BoatConfig(E_m=20.0, P_m=1.0, I_m=0.0, J_m=0.0, geometric_span_m=10.0)
    config = records.SailplanConfig(file="<wing>", twist_deg=(0.0, 16.0), mirror_z_m=0.0)
    rates, qa = twist.fit_twist_rates(records.Sailplan("<wing>", frame), boat, config, cl_ref=0.6, n_twist=5,
                                      n_chord=4, n_span=16)
    points = qa["points"]
    cov = joint_slope_covariance([p["twist_deg"] for p in points],
                                 [[p["cdi"] for p in points], [p["vce"] for p in points]])
    assert rates.dcd_dvce_dtwist_covariance == cov[0, 1] != 0.0
    assert cov[0, 0] == pytest.approx(rates.dcd_dtwist_stderr ** 2, rel=1e-10)
    assert qa["rates"]["correlation"] == pytest.approx(cov[0, 1] / np.sqrt(cov[0, 0] * cov[1, 1]), rel=1e-12)
    assert -1.0 <= qa["rates"]["correlation"] <= 1.0


def _aero_document(rates) -> dict:
    from test_aero import BOAT, CONFIG, tables

    rates = {"upwind": replace(rates, sail_set="upwind", cl_range=(0.0, 3.0))}
    out = aero.fit_aero(tables(1), BOAT, CONFIG, rates)
    return json.loads(json.dumps(out.models["aero/upwind"]))          # as a pack stores it


def test_reader_covariance_and_sampler_draw_the_rates_jointly():
    se_cd, se_vce, rho = 4e-5, 6e-6, -0.8
    rates = records.TwistRates(dcd_dtwist_per_deg=1.7e-3, dvce_dtwist_per_deg=-2.1e-3, dcd_dtwist_stderr=se_cd,
                               dvce_dtwist_stderr=se_vce, cl_ref=1.5, awa_deg=17.0, r2_cd=0.99, r2_vce=0.99,
                               twist_range_deg=(0.0, 20.0), dcd_dvce_dtwist_covariance=rho * se_cd * se_vce)
    doc = _aero_document(rates)
    names, cov = AeroModel.from_dict(doc).covariance()
    i, j = names.index("dcd_dtwist_per_deg"), names.index("dvce_dtwist_per_deg")
    np.testing.assert_allclose(cov[np.ix_([i, j], [i, j])],
                               [[se_cd ** 2, rho * se_cd * se_vce], [rho * se_cd * se_vce, se_vce ** 2]], rtol=1e-12)
    view = FAMILIES["aero"](doc)                      # what sample_packs draws each aero document with
    rng = np.random.default_rng(5)
    drawn = []
    for _ in range(4000):
        d = view.apply(doc, view.factor @ rng.standard_normal(view.factor.shape[1]))
        drawn.append([d["twist"]["dcd_dtwist_per_deg"], d["twist"]["dvce_dtwist_per_deg"]])
    drawn = np.array(drawn)
    r = np.corrcoef(drawn.T)[0, 1]
    assert r == pytest.approx(rho, abs=0.03)          # SD of r from 4,000 draws at -0.8: 0.006
    np.testing.assert_allclose(drawn.std(axis=0, ddof=1), [se_cd, se_vce], rtol=0.05)
