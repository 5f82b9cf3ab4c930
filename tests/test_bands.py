"""Uncertainty from pack to polar (issue 14 items 1-3, 5): covariances in the pack, sampled packs, bands.

Truths: the across-the-function coverage of a smoothing spline's Bayesian
bands (Nychka 1988) on a known curve; the analytic propagation of the drag
line's slope to ``S_E`` and ``CE``; Monte Carlo over the stored covariances
for the reader's delta method; and, for the polar, two methods (re-solved
finite differences, sampled packs) that must agree within the sampling error.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from coefpack import load_pack
from coefpack.pipeline.build import build_campaign
from coefpack.pipeline.pack import numerics
from coefpack.pipeline.pack.sample import SampledPack, perturbed_pack, sample_packs, uncertain_models
from coefpack.pipeline.stages.aero_smoothing import design_matrix, smooth_coefficient
from coefpack.pipeline.stages.aero_span import fit_effective_span, span_covariance

from test_report import copy_demo


@pytest.fixture(scope="module")
def pack_dir(tmp_path_factory):
    """The demo's twist, aero, foil and hull models (no sweeps: the VPP does not read them)."""
    tmp = tmp_path_factory.mktemp("bands")
    raw = copy_demo(tmp / "raw")
    out, _ = build_campaign(raw, out_dir=tmp / "pack", stages=("twist", "aero", "foils", "hull"))
    return out


@pytest.fixture(scope="module")
def pack(pack_dir):
    return load_pack(pack_dir)


# --------------------------------------------------------------------------- #
# 1. covariances in the pack
# --------------------------------------------------------------------------- #
def test_smoothing_posterior_bands_cover_a_known_curve_at_the_nominal_rate():
    # Bayesian bands of a smoothing spline cover the truth at about their nominal rate on
    # average over the function (Nychka 1988, JASA 83 "Bayesian confidence intervals for
    # smoothing splines"), not at every point: the check is the average over angles and draws.
    truth = lambda a: 1.6 * np.sin(np.radians(a) * 1.3) + 0.002 * a  # noqa: E731
    angles = np.repeat(np.arange(20.0, 161.0, 10.0), 2)
    grid = np.linspace(20.0, 160.0, 57)
    hits, n = 0, 0
    for seed in range(40):
        y = truth(angles) + np.random.default_rng(seed).normal(0.0, 0.03, angles.size)
        fit = smooth_coefficient(angles, y)
        f = fit.posterior_factor()
        np.testing.assert_allclose(f @ f.T, fit.posterior_covariance, atol=1e-12 * np.abs(f @ f.T).max())
        b = design_matrix(grid, fit.spline.knots[0], 3)
        sd = np.linalg.norm(b @ f, axis=1)
        hits += int(np.sum(np.abs(fit(grid) - truth(grid)) <= 1.96 * sd))
        n += grid.size
    assert 0.90 <= hits / n <= 0.99, hits / n


def test_span_and_ce_covariance_is_the_slopes_propagated_with_correlation_minus_one():
    rng = np.random.default_rng(3)
    awa = np.repeat(np.arange(20.0, 41.0, 4.0), 3)
    cl = 0.05 * awa
    cd = 0.02 + 0.08 * cl ** 2 + rng.normal(0, 0.002, awa.size)
    fit = fit_effective_span(awa, cl, cl, cd, linear_awa_deg=(20.0, 40.0), reference_area_m2=20.0,
                             geometric_span_m=9.0)
    cov = span_covariance(fit)
    k, se = fit.slope, fit.slope_stderr
    assert cov[1, 1] == pytest.approx(se ** 2, rel=1e-12)
    assert cov[0, 1] / math.sqrt(cov[0, 0] * cov[1, 1]) == pytest.approx(-1.0, abs=1e-12)
    # S_E = sqrt(A / (pi k)) of draws of the slope: the propagated SD to first order
    draws = np.sqrt(20.0 / (math.pi * rng.normal(k, se, 200_000)))
    assert math.sqrt(cov[0, 0]) == pytest.approx(draws.std(), rel=0.02)


def test_aero_reader_std_matches_monte_carlo_over_the_stored_covariances(pack):
    """``with_std`` (delta method) against the SD of 600 aero documents drawn by the sampler."""
    aero = pack.aero("upwind")
    names, cov = aero.covariance()
    assert names[:2] == ("effective_span_m", "ce") and cov[0, 1] < 0
    v = aero.twist_validity
    awa = np.linspace(max(v["awa_deg"][0], aero.validity.lower[0]), v["awa_deg"][1], 4)
    flat, twist = 0.6, 0.5 * v["twist_deg"][1]
    nominal = aero.sailed(awa, flat, twist, with_std=True)
    draws = [p.aero("upwind").sailed(awa, flat, twist)
             for p in sample_packs(pack, samples=600, seed=11, keys=["aero/upwind"])]
    for k in ("cl", "cd", "md", "ml", "vce"):
        values = np.array([d[k] for d in draws])
        # SD of an SD estimate from 600 draws is 2.9 %; 12 % is four of those
        np.testing.assert_allclose(values.std(axis=0, ddof=1), nominal[f"{k}_std"], rtol=0.12, err_msg=k)
        np.testing.assert_allclose(values.mean(axis=0), nominal[k], atol=4 * nominal[f"{k}_std"].max() / 24)
    plain = aero.coefficients(awa, with_std=True)
    assert np.all(plain["cl_std"] > 0) and np.array_equal(plain["cl"], aero.coefficients(awa)["cl"])


def test_sampler_is_seeded_and_leaves_the_base_pack_untouched(pack):
    before = pack.document("foil/rudder")
    a = sample_packs(pack, samples=2, seed=5)
    b = sample_packs(pack, samples=2, seed=5)
    assert a[0].document("foil/rudder") == b[0].document("foil/rudder")
    assert a[0].document("foil/rudder") != a[1].document("foil/rudder")
    assert pack.document("foil/rudder") == before
    assert set(uncertain_models(pack)) >= {"aero/upwind", "aero/downwind", "foil/daggerboard", "foil/rudder"}


def test_foil_draws_reproduce_the_readers_force_area_std(pack):
    foil = pack.foil("daggerboard")
    lo, hi = foil.validity.lower, foil.validity.upper
    x = [np.full(3, v) for v in 0.5 * (lo + hi)]
    x[0] = np.linspace(lo[0] * 1.1, hi[0] * 0.9, 3)
    nominal = foil.force_areas(*x, with_std=True)
    areas = np.array([p.foil("daggerboard").force_areas(*x).ad_m2
                      for p in sample_packs(pack, samples=600, seed=2, keys=["foil/daggerboard"])])
    np.testing.assert_allclose(areas.std(axis=0, ddof=1), nominal.ad_m2_std, rtol=0.12)


def test_a_step_along_one_direction_moves_that_model_only(pack):
    views = uncertain_models(pack, ["foil/rudder"])
    z = np.zeros(views["foil/rudder"].factor.shape[1])
    z[0] = 1.0
    moved = perturbed_pack(pack, {"foil/rudder": z}, views)
    assert moved.perturbed == ("foil/rudder",)
    assert moved.document("foil/daggerboard") == pack.document("foil/daggerboard")
    assert moved.document("foil/rudder") != pack.document("foil/rudder")
    assert isinstance(moved.aero("upwind").validity, numerics.Validity)


# --------------------------------------------------------------------------- #
# 2-3. polar bands
# --------------------------------------------------------------------------- #
@pytest.fixture(scope="module")
def vpp_points(pack):
    from coefpack.vpp.bands import condition_of
    from coefpack.vpp.boat import default_boat_path, load_boat
    from coefpack.vpp.models import models_from_pack
    from coefpack.vpp.polar import polar

    boat = load_boat(default_boat_path())
    recs = polar(models_from_pack(pack, boat), boat, [10.0], [90.0, 140.0], vmg=True, workers=2, starts=4)
    recs = [r for r in recs if r["feasible"] and (r["objective"] == "speed" or r["direction"] == 1)]
    assert len(recs) == 3
    return boat, recs, [(condition_of(r, boat), r) for r in recs]


def test_linearized_and_monte_carlo_bands_agree_within_the_sampling_error(pack, vpp_points):
    from coefpack.vpp.bands import linear_bands, monte_carlo_bands

    boat, recs, points = vpp_points
    k = 80
    lin = linear_bands(pack, boat, points, method="SLSQP", workers=2)
    mc = monte_carlo_bands(pack, boat, points, samples=k, seed=3, method="SLSQP", workers=2)
    rel = 3.0 / math.sqrt(2 * (k - 1))       # three standard errors of a sample SD
    for r, a, b in zip(recs, lin, mc):
        assert b["band_samples"] == k
        # the speed points' objective is u; the VMG optimum's is VMG (its u_kts is checked in docs only)
        q = "u_kts" if r["objective"] == "speed" else "vmg_kts"
        assert a[f"{q}_std"] > 0.01
        assert abs(a[f"{q}_std"] - b[f"{q}_std_mc"]) <= rel * b[f"{q}_std_mc"], (r["twa_deg"], a, b)
        shares = [a[f"u_var_share_{g}"] for g in ("foils", "sails", "hull")]
        assert sum(shares) == pytest.approx(1.0, abs=1e-12) and min(shares) >= 0.0


def test_cli_bands_write_columns_and_refuse_one_sample(pack_dir, tmp_path, capsys):
    import pyarrow.parquet as pq

    from coefpack.pipeline.cli import main
    from coefpack.vpp.boat import default_boat_path

    args = ["vpp", str(pack_dir), "--boat", str(default_boat_path()), "--tws-kts", "10", "--twa-deg", "90",
            "--starts", "2", "--workers", "1", "--bands"]
    assert main(args + ["--band-samples", "1", "--out", str(tmp_path / "bad")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--band-samples" in err[0] and not (tmp_path / "bad").exists()
    assert main(args + ["--band-samples", "3", "--out", str(tmp_path / "ok")]) == 0
    t = pq.read_table(tmp_path / "ok" / "polar.parquet").to_pylist()
    for col in ("u_kts_std", "vmg_kts_std", "u_kts_std_mc", "vmg_kts_std_mc", "u_var_share_sails", "band_samples"):
        assert col in t[0], col
    assert 0.0 < t[0]["u_kts_std"] < 1.0 and t[0]["band_samples"] == 3
    assert (tmp_path / "ok" / "polar.png").stat().st_size > 0
    assert "SD u/VMG" in capsys.readouterr().out


def test_band_verdict_is_the_two_sided_95_percent_test_of_the_difference():
    from coefpack.vpp.compare import band_verdict

    v = band_verdict(0.5, 0.15, 0.2)             # SD of B - A = 0.25; 0.5 > 1.96 x 0.25
    assert v["band_sd_kts"] == pytest.approx(0.25) and v["outside_bands"] is True
    assert band_verdict(0.48, 0.15, 0.2)["outside_bands"] is False
    assert band_verdict(None, 0.15, 0.2)["outside_bands"] is None
    assert band_verdict(0.1, math.nan, 0.2)["outside_bands"] is None


def test_diff_boat_calls_a_large_sail_change_outside_the_bands_and_no_change_within(pack):
    from coefpack.vpp.boat import default_boat_path, load_boat
    from coefpack.vpp.compare import vmg_change

    boat = load_boat(default_boat_path())
    # the upwind set's lift curve 10 % higher everywhere: about 12 of its posterior SD
    doc = pack.document("aero/upwind")
    doc["curves"]["cl"]["coefficients"] = [1.1 * c for c in doc["curves"]["cl"]["coefficients"]]
    lifted = SampledPack(pack, {"aero/upwind": doc})
    rows = {r["direction"]: r for r in vmg_change(pack, lifted, boat, [10.0], bands=True, workers=2, starts=4)}
    up, down = rows["upwind"], rows["downwind"]
    assert up["change_kts"] > 0 and up["outside_bands"] is True, up
    assert up["band_sd_kts"] == pytest.approx(math.hypot(up["vmg_a_std_kts"], up["vmg_b_std_kts"]))
    # downwind sails the other set: nothing moved, so the change is far inside its band
    assert down["outside_bands"] is False and abs(down["change_kts"]) < 0.1 * down["band_sd_kts"], down


# --------------------------------------------------------------------------- #
# 5. coverage of the generator's truth (bench/bench_bands.py has the figures)
# --------------------------------------------------------------------------- #
def test_foil_bands_cover_a_correctly_specified_truth_at_the_nominal_rate():
    """Data from eq. 18-20 alone (no model-form terms) with the demo's CFD noise, refitted 6 times:
    the 95 % bands of the fitted mean hold the truth at about 95 % of (draw, case, area) and
    ``|z|`` averages 0.80, its value for a right normal band. (With the demo's model-form terms
    the coverage is far lower, and docs/uncertainty.md says so.)"""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "bench" / "bench_bands.py"
    spec = importlib.util.spec_from_file_location("bench_bands", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    res = bench.foil_coverage("rudder", seeds=6, model_form=False)
    coverage = np.mean([r["coverage"] for r in res.values()])
    assert 0.90 <= coverage <= 0.99, res
    assert 0.70 <= np.mean([r["mean_abs_z"] for r in res.values()]) <= 0.90, res


def test_hull_draws_reproduce_the_readers_resistance_std(pack):
    hull = pack.hull()
    u = np.array([2.0, 3.0, 4.0])
    v = np.full(3, 0.1)
    r, sd = hull.resistance_n(u, v, with_std=True)
    draws = np.array([p.hull().resistance_n(u, v) for p in sample_packs(pack, samples=600, seed=4, keys=["hull"])])
    # R = q exp(s): the draws' SD is the delta method's to first order in SD(s) (a few %)
    np.testing.assert_allclose(draws.std(axis=0, ddof=1), sd, rtol=0.12)


def test_local_directions_carry_the_whole_variance_at_the_points():
    from coefpack.pipeline.pack.sample import local_directions

    rows = np.random.default_rng(0).normal(size=(3, 40))
    dirs = np.array(local_directions(rows))
    assert dirs.shape == (3, 40)
    np.testing.assert_allclose(dirs @ dirs.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose((rows @ dirs.T) @ (rows @ dirs.T).T, rows @ rows.T, atol=1e-10)


def test_bands_on_a_dask_cluster_are_the_local_ones_byte_for_byte(pack_dir, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    from coefpack.pipeline.cli import main
    from coefpack.vpp.boat import default_boat_path

    args = ["vpp", str(pack_dir), "--boat", str(default_boat_path()), "--tws-kts", "10", "--twa-deg", "140",
            "--starts", "2", "--bands", "--band-samples", "2"]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        assert main(args + ["--out", str(tmp_path / "dask"), "--scheduler", cluster.scheduler_address]) == 0
    assert main(args + ["--out", str(tmp_path / "local"), "--workers", "2"]) == 0
    local = (tmp_path / "local" / "polar.csv").read_bytes()
    assert (tmp_path / "dask" / "polar.csv").read_bytes() == local and b"u_kts_std_mc" in local
