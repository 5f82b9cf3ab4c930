"""Coverage of the 95 % intervals of the foil regressions (seed 000 eq. 18-20).

Many seeded repetitions of data generated from eq. 18-20 with known
coefficients and Gaussian noise: each coefficient's interval must cover the
truth in about 95 % of them, within a binomial tolerance, and so must all
intervals pooled (a much tighter check on the common variance estimate).
Twice: with additive noise (constant variance, ordinary least squares) and
with CFD-like multiplicative noise, where the fit must detect the growing
variance and switch to the relative error model (weighted least squares);
on the demo daggerboard design ordinary least squares gave 78-99 %
per coefficient instead of 95 %.
"""

import itertools
import math

import numpy as np
import pandas as pd

from coefpack.pipeline import records
from coefpack.pipeline.stages import foils

BOAT = records.BoatConfig(E_m=2.5, P_m=8.7, I_m=6.6, J_m=1.8, geometric_span_m=9.86)
CFG = records.FoilConfig("rudder", "cfd/rudder.csv")
# A T-rudder: the pitch (rake) drives the vertical lift of the T (S).
TRUTH = {"AL0": 0.001, "dAL_dLW": 0.006, "dAL_dpitch": 0.0004, "l_f": 0.8, "l_u": 0.15,
         "AS0": 0.002, "dAS_dLW": 0.0002, "dAS_dpitch": 0.004, "s_f": 0.5, "s_u": -0.12,
         "AD0": 0.0012, "dAD_dLW": 0.00008, "dAD_dpitch": -0.00004, "d2AD_dLW2": 0.00012,
         "d2AD_dpitch2": 0.00009, "d2AD_dLWdpitch": 0.00002, "d_f": 0.3, "d_u": -0.25}
NOISE = {"lift_n": 1.5e-4, "drag_n": 4e-5, "side_n": 1.5e-4}   # m^2, ~3-5 % of the areas
REL_NOISE = 0.03                                                   # multiplicative, CFD-like
REPS = 200
REPS_RELATIVE = 120


def _table(rng, relative=False):
    g = np.array(list(itertools.product((4, 7, 10, 13), (0, 2, 4), (-2, 1, 4), (0, 250, 500))), float)
    u, lw, pt, fly = g.T
    s, fm = u / 10.0, fly / 1000.0
    t = TRUTH
    areas = {
        "lift_n": (t["AL0"] + t["dAL_dLW"] * lw + t["dAL_dpitch"] * pt) * (1 - t["l_f"] * fm) * s ** t["l_u"],
        "side_n": (t["AS0"] + t["dAS_dLW"] * lw + t["dAS_dpitch"] * pt) * (1 - t["s_f"] * fm) * s ** t["s_u"],
        "drag_n": (t["AD0"] + t["dAD_dLW"] * lw + t["dAD_dpitch"] * pt + t["d2AD_dLW2"] * lw ** 2
                   + t["d2AD_dpitch2"] * pt ** 2 + t["d2AD_dLWdpitch"] * lw * pt)
        * (1 - t["d_f"] * fm) * s ** t["d_u"],
    }
    q = 0.5 * BOAT.rho_water_kgm3 * u ** 2
    frame = pd.DataFrame({"case_id": [f"r{i}" for i in range(len(g))], "u_mps": u, "leeway_deg": lw,
                          "pitch_deg": pt, "fly_mm": fly,
                          **{k: (a * (1 + REL_NOISE * rng.standard_normal(len(g))) if relative
                                 else a + NOISE[k] * rng.standard_normal(len(g))) * q for k, a in areas.items()}})
    return records.Table("cfd/rudder.csv", frame, np.arange(len(g)) + 2, "foil")


def _coverage(relative: bool, reps: int):
    rng = np.random.default_rng(12345 + relative)
    hits = {k: 0 for k in TRUTH}
    models = []
    for _ in range(reps):
        # Cross validation does not change the intervals; skipped for speed.
        doc = foils.fit_foil(_table(rng, relative), CFG, BOAT, cv_folds=0).models["foil/rudder"]
        models += [q["fit"]["error_model"]["kind"] for q in doc["quantities"].values()]
        for name, true in TRUTH.items():
            c = doc["coefficients"][name]
            assert not c["bound_active"]
            hits[name] += c["ci95_low"] <= true <= c["ci95_high"]
    return hits, models


def _assert_95(hits, reps):
    # Per coefficient: Binomial(reps, 0.95); 4 sigma either side (over 18
    # coefficients a false alarm is < 0.2 %); a broken interval (e.g. without
    # the t quantile, or from the wrong variance) falls far outside.
    sd = math.sqrt(reps * 0.95 * 0.05)
    low, high = reps * 0.95 - 4 * sd, reps * 0.95 + 4 * sd
    bad = {k: v for k, v in hits.items() if not low <= v <= high}
    assert not bad, (bad, (low, high))
    # Pooled (not independent across coefficients of one fit, so 5 sigma).
    n = reps * len(TRUTH)
    pooled = sum(hits.values())
    sd_pool = math.sqrt(n * 0.95 * 0.05)
    assert abs(pooled - 0.95 * n) < 5 * sd_pool, pooled / n


def test_interval_coverage_is_95_percent():
    hits, models = _coverage(False, REPS)
    _assert_95(hits, REPS)
    # Constant variance: the switch to relative errors (test at p < 1e-3) stays off.
    assert models.count("relative") <= 0.01 * len(models)


def test_interval_coverage_is_95_percent_with_multiplicative_noise():
    hits, models = _coverage(True, REPS_RELATIVE)
    _assert_95(hits, REPS_RELATIVE)
    # Detected in most fits (measured 91 %): the drag area varies only ~3x
    # over this matrix, so the test has less power there (~83 %) than for
    # lift and side areas (~96 %); undetected, the variance is near constant.
    assert models.count("relative") >= 0.85 * len(models)
