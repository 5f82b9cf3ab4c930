"""Benchmark of the sweep stage at seed 001's size (sec. 6.2): 2,250 points, 6 outputs.

``run()`` fits and evaluates two generated sweeps over five inputs
(``awa_deg, m_tv, m_hr, j_tv, j_hr``) with six outputs (``cfx .. cmz``):

* ``grid``: a full grid of 6 x 5 x 5 x 5 x 3 = 2,250 stations,
* ``scattered``: 2,250 quasi-random points (a scrambled Sobol' set, fixed seed),

and reports the fit time, the chosen candidates, the time to build the reader
and the evaluation throughput (points per second) of ``predict`` and
``jacobian`` on 100,000 points inside the data's hull. A third case fits the
demo campaign's sweep (``raw_data/nacra17-demo/bem/sails.csv``, 2,500 points,
moments moved from the panel-code origin) through ingest, and adds every
output's chosen candidate with its CV RMSE, the best CV RMSE of each family,
and the largest error against the generator's function at 20,000 random
points (relative to the output's range): the figures of docs/sweeps.md. Run
it with ``python bench/bench_sweeps.py``; nothing is written.
"""

from __future__ import annotations

import itertools
import json
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from coefpack.pipeline import records
from coefpack.pipeline.ingest import ingest
from coefpack.pipeline.pack.models.surface import ResponseSurface
from coefpack.pipeline.stages.sweeps import fit_sweep

INPUTS = ("awa_deg", "m_tv", "m_hr", "j_tv", "j_hr")
OUTPUTS = ("cfx", "cfy", "cfz", "cmx", "cmy", "cmz")
LOWER = np.array([9.0, -1.0, 0.0, -1.0, 0.0])
UPPER = np.array([24.0, 1.0, 1.0, 1.0, 1.0])
N_EVAL = 100_000


def panel_like(X: np.ndarray) -> np.ndarray:
    """Smooth, panel-code-like coefficients: lift linear in the trims, drag parabolic in lift."""
    awa = np.radians(X[:, 0])
    m_tv, m_hr, j_tv, j_hr = X[:, 1:].T
    cl = 1.1 + 0.25 * m_tv + 0.12 * m_hr + 0.10 * j_tv + 0.05 * j_hr
    cd = 0.03 + 0.08 * cl ** 2 + 0.01 * m_hr * j_hr
    cfx = cl * np.sin(awa) - cd * np.cos(awa)
    cfy = cl * np.cos(awa) + cd * np.sin(awa)
    cfz = -0.02 * cl * (1 + 0.3 * j_tv)
    z_ce = 4.0 + 0.4 * m_hr - 0.2 * j_hr
    return np.column_stack([cfx, cfy, cfz, -z_ce * cfy / 4.1, z_ce * cfx / 4.1, 0.3 * cfy - 0.1 * cfx])


def grid_points() -> np.ndarray:
    axes = [np.linspace(LOWER[i], UPPER[i], n) for i, n in enumerate((6, 5, 5, 5, 3))]
    return np.array(list(itertools.product(*axes)))


def scattered_points(n: int = 2250) -> np.ndarray:
    from scipy.stats import qmc
    with warnings.catch_warnings():  # seed 001's 2,250 is no power of 2; balance is not needed here
        warnings.simplefilter("ignore", UserWarning)
        u = qmc.Sobol(len(INPUTS), scramble=True, seed=1).random(n)
    return LOWER + u * (UPPER - LOWER)


DEMO = Path(__file__).resolve().parents[1] / "raw_data" / "nacra17-demo"


def _case(X: np.ndarray, name: str, table=None, config=None) -> tuple[dict, object]:
    """Figures of one fit and its ``StageOutput``; ``table``/``config`` default to ``panel_like(X)``."""
    if table is None:
        Y = panel_like(X)
        frame = pd.DataFrame(np.column_stack([X, Y]), columns=INPUTS + OUTPUTS)
        table = records.Table(f"bem/{name}.csv", frame, np.arange(len(frame)) + 2, "sweep")
        config = records.SweepConfig(name, f"bem/{name}.csv", INPUTS, OUTPUTS,
                                     moment_point_m=(0.0, 0.0, 0.0), vpp_origin_m=(0.5, 0.0, -0.2),
                                     reference_area_m2=16.8, reference_length_m=4.1, independent=True)
    t0 = time.perf_counter()
    out = fit_sweep(table, config, seed=0)
    t_fit = time.perf_counter() - t0
    doc = out.models[f"surface/{name}"]
    t0 = time.perf_counter()
    surf = ResponseSurface.from_dict(doc)
    t_load = time.perf_counter() - t0
    # Evaluation points: random convex combinations of data points lie in the hull.
    rng = np.random.default_rng(2)
    pick = rng.integers(0, X.shape[0], size=(N_EVAL, 3))
    w = rng.dirichlet(np.ones(3), size=N_EVAL)
    P = np.einsum("nk,nkd->nd", w, X[pick])
    kwargs = {c: P[:, i] for i, c in enumerate(INPUTS)}
    t0 = time.perf_counter()
    surf.predict(**kwargs)
    t_pred = time.perf_counter() - t0
    t0 = time.perf_counter()
    surf.jacobian(**kwargs)
    t_jac = time.perf_counter() - t0
    qa = out.qa[f"surface/{name}"]
    return {
        "points": int(X.shape[0]), "outputs": len(OUTPUTS), "grid": qa["grid"]["kind"],
        "fit_s": round(t_fit, 3), "load_s": round(t_load, 4),
        "chosen": {o: v["chosen"] for o, v in qa["outputs"].items()},
        "max_rel_residual": max(v["max_rel_residual"] for v in qa["outputs"].values()),
        "document_bytes": len(json.dumps(doc, sort_keys=True)),
        "predict_points_per_s": round(N_EVAL / t_pred),
        "jacobian_points_per_s": round(N_EVAL / t_jac),
    }, out


def _demo() -> dict:
    from coefpack.synthetic import ac75

    campaign = ingest(DEMO)
    config = campaign.config.sweeps[0]
    table = campaign.sweeps[config.name]
    X = table.frame[list(INPUTS)].to_numpy(dtype=float)
    figures, out = _case(X, config.name, table, config)
    qa = out.qa[f"surface/{config.name}"]
    surf = ResponseSurface.from_dict(out.models[f"surface/{config.name}"])
    P = surf.validity.lower + np.random.default_rng(3).random((20_000, len(INPUTS))) * (
        surf.validity.upper - surf.validity.lower)
    cf, cm = ac75.coefficients_about(ac75.VPP_ORIGIN_M, *P.T)
    truth = np.column_stack([cf, cm])
    err = np.abs(surf.evaluate(P) - truth).max(axis=0) / np.ptp(truth, axis=0)
    per_output = {}
    for j, (o, v) in enumerate(qa["outputs"].items()):
        cands = v["candidates"]
        best = {}
        for name, sc in cands.items():
            f = sc["family"]
            if sc.get("cv_rmse") is not None and (f not in best or sc["cv_rmse"] < best[f][1]):
                best[f] = (name, sc["cv_rmse"])
        per_output[o] = {"chosen": v["chosen"], "cv_rmse_chosen": cands[v["chosen"]]["cv_rmse"],
                         "best_per_family": {f: {"candidate": n, "cv_rmse": r} for f, (n, r) in best.items()},
                         "max_rel_residual_at_points": v["max_rel_residual"],
                         "max_err_vs_generator_rel_range": float(err[j])}
    figures["outputs_detail"] = per_output
    return figures


def run() -> dict:
    """Fit and evaluate both 2,250-point sweeps and the demo sweep; return the measurements."""
    return {"grid": _case(grid_points(), "bench-grid")[0],
            "scattered": _case(scattered_points(), "bench-scattered")[0],
            "demo": _demo()}


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
