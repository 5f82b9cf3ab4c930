"""Benchmark of the foil regressions (seed 000 eq. 17-20) and the hull surface (sec. 7).

``run()`` reports, as wall-clock medians of ``REPEAT`` runs:

* the time to fit each foil of the demo campaign (with the 10-fold cross
  validation the build runs, and without it) and the hull surface;
* the time to fit a generated 1,000-case foil matrix (10 speeds x 5 leeway
  x 5 pitch x 4 fly heights, eq. 18-20 with 3 % noise, fixed seed);
* the evaluation throughput (points per second) of ``foil.force_areas``,
  ``foil.gradient``, ``hull.resistance_n`` and ``hull.resistance_gradient``
  on 100,000 points (readers built from the JSON documents, numpy only);
* the hull surface's largest relative error against the generator's
  resistance between the CFD points, for the demo's noise-free 10 x 6 matrix
  and seed 000's 3 x 3 matrix (accuracy, not speed: the figures quoted in
  ``docs/foils-hull.md``), and for each demo foil how many of the 18 true
  coefficients their 95 % intervals cover, with R² and the error
  model per force area (the demo truth has terms eq. 18-20 lack, so intervals
  that cover only the noise miss several of them; see the doc).

Run it with ``python bench/bench_foils.py``; nothing is written.
"""

from __future__ import annotations

import itertools
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np
import pandas as pd

from coefpack.pipeline import records
from coefpack.pipeline.ingest import ingest
from coefpack.pipeline.pack.models.foil import FoilModel
from coefpack.pipeline.pack.models.hull import HullModel
from coefpack.pipeline.stages import foils, hull
from coefpack.synthetic import nacra17 as n17

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "raw_data" / "nacra17-demo"
REPEAT = 3
N_EVAL = 100_000
SEED = 20240417


def _median_time(fn, repeat: int = REPEAT) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def large_foil_table(seed: int = SEED) -> records.Table:
    """1,000 cases of eq. 18-20 (the demo daggerboard's coefficients) with 3 % noise."""
    rng = np.random.default_rng(seed)
    g = np.array(list(itertools.product(np.linspace(2, 12, 10), np.linspace(0, 4, 5),
                                        np.linspace(-2, 6, 5), np.linspace(-300, 800, 4))), float)
    al, ad, as_ = n17.foil_force_areas_eq(n17.FOIL_PARAMS["daggerboard"], *g.T)
    q = 0.5 * n17.RHO_WATER * g[:, 0] ** 2
    noisy = [a * (1 + 0.03 * rng.standard_normal(len(g))) * q for a in (al, ad, as_)]
    frame = pd.DataFrame({"case_id": [f"c{i:04d}" for i in range(len(g))], "u_mps": g[:, 0],
                          "leeway_deg": g[:, 1], "pitch_deg": g[:, 2], "fly_mm": g[:, 3],
                          "lift_n": noisy[0], "drag_n": noisy[1], "side_n": noisy[2]})
    return records.Table("cfd/large.csv", frame, np.arange(len(g)) + 2, "foil")


def _throughput(fn, n: int) -> float:
    return n / _median_time(fn)


def _hull_truth_error(u_levels, v_levels) -> float:
    g = np.array([(a, b) for a in u_levels for b in v_levels], float)
    frame = pd.DataFrame({"case_id": [f"h{i}" for i in range(len(g))], "u_mps": g[:, 0],
                          "buoyancy_m3": g[:, 1], "resistance_n": n17.hull_resistance(g[:, 0], g[:, 1])})
    table = records.Table("cfd/hull.csv", frame, np.arange(len(g)) + 2, "hull")
    boat = records.BoatConfig(2.5, 8.7, 6.6, 1.8, 9.86, rho_water_kgm3=n17.RHO_WATER)
    model = HullModel.from_dict(hull.fit_hull(table, records.HullConfig("cfd/hull.csv"), boat).models["hull"])
    U, V = np.meshgrid(np.linspace(u_levels[0], u_levels[-1], 181),
                       np.linspace(v_levels[0], v_levels[-1], 59), indexing="ij")
    return float(np.max(np.abs(model.resistance_n(U, V) / n17.hull_resistance(U, V) - 1.0)))


def _fit_times(campaign) -> dict:
    boat = campaign.config.boat
    fit_s = {}
    for cfg in campaign.config.foils:
        table = campaign.foils[cfg.name]
        fit_s[f"{cfg.name}_{len(table.frame)}_cases_s"] = _median_time(lambda: foils.fit_foil(table, cfg, boat))
        fit_s[f"{cfg.name}_no_cv_s"] = _median_time(lambda: foils.fit_foil(table, cfg, boat, cv_folds=0))
    fit_s["hull_s"] = _median_time(lambda: hull.fit_hull(campaign.hull, campaign.config.hull, boat))
    large = large_foil_table()
    cfg = records.FoilConfig("large", "cfd/large.csv")
    fit_s["foil_1000_cases_s"] = _median_time(lambda: foils.fit_foil(large, cfg, boat))
    fit_s["foil_1000_cases_no_cv_s"] = _median_time(lambda: foils.fit_foil(large, cfg, boat, cv_folds=0))
    return {k: round(v, 4) for k, v in fit_s.items()}


def run() -> dict:
    campaign = ingest(DEMO)
    boat = campaign.config.boat
    out: dict = {"repeat": REPEAT, "load_average_1min": round(os.getloadavg()[0], 2)}

    # The stages run BLAS on one thread themselves (their problems are small).
    out["fit"] = _fit_times(campaign)
    docs = {cfg.name: foils.fit_foil(campaign.foils[cfg.name], cfg, boat, cv_folds=0).models[f"foil/{cfg.name}"]
            for cfg in campaign.config.foils}

    rng = np.random.default_rng(SEED)
    foil = FoilModel.from_dict(json.loads(json.dumps(docs["daggerboard"])))
    lo, hi = foil.validity.lower, foil.validity.upper
    x = [lo[j] + (hi[j] - lo[j]) * rng.random(N_EVAL) for j in range(4)]
    # extrapolate=True: random box points are partly outside the data's hull;
    # the validity test runs either way, so the cost is the same.
    hm = HullModel.from_dict(json.loads(json.dumps(hull.fit_hull(campaign.hull, campaign.config.hull,
                                                                 boat).models["hull"])))
    hl, hh = hm.validity.lower, hm.validity.upper
    u = hl[0] + (hh[0] - hl[0]) * rng.random(N_EVAL)
    v = hl[1] + (hh[1] - hl[1]) * rng.random(N_EVAL)
    out["eval_points_per_s"] = {
        "foil_force_areas": round(_throughput(lambda: foil.force_areas(*x, extrapolate=True), N_EVAL)),
        "foil_gradient_one_area": round(_throughput(lambda: foil.gradient("as_m2", *x, extrapolate=True), N_EVAL)),
        "hull_resistance_n": round(_throughput(lambda: hm.resistance_n(u, v), N_EVAL)),
        "hull_resistance_gradient": round(_throughput(lambda: hm.resistance_gradient(u, v), N_EVAL)),
    }
    out["eval_points"] = N_EVAL
    out["hull_between_points_max_rel_error_vs_truth"] = {
        "demo_10x6_noise_free": round(_hull_truth_error(np.arange(1.0, 11.0), [0.05, 0.1, 0.15, 0.2, 0.27, 0.34]), 5),
        "seed000_3x3_noise_free": round(_hull_truth_error([3.0, 6.0, 9.0], [0.1, 0.2, 0.34]), 5),
    }
    truth = json.loads((DEMO / "truth" / "foils.json").read_text())
    out["demo_fit"] = {}
    for name, doc in docs.items():
        coef, true = doc["coefficients"], truth[name]["eq_18_20"]
        out["demo_fit"][name] = {
            "truth_covered_by_ci95": sum(coef[k]["ci95_low"] <= v <= coef[k]["ci95_high"] for k, v in true.items()),
            "n_coefficients": len(true),
            **{key: {"r2": round(q["fit"]["r2"], 5), "error_model": q["fit"]["error_model"]["kind"]}
               for key, q in doc["quantities"].items()},
        }
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
