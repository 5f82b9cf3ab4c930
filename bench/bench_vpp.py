"""Benchmark of the compact VPP (vpp/) on the demo pack, with and without issue 19's speed-ups in one run.

``run()`` builds the Nacra 17 demo campaign into a temporary folder (set
``COEFPACK_VPP_BENCH_PACK`` to a built pack to skip that), then times

* ``one_point``: one optimized point (TWS 12 kts, TWA 60 deg, the boat file's
  multistart), min/median/max of 3, before and after, and ``evaluation_ms``:
  one force-model call at its optimum, with one row and with the
  forward-difference rows;
* ``polar``: a polar of 8 TWS x 13 TWA (5-19 kts, 30-150 deg) with the boat
  file's Sobol multistart on 2 workers (a ``ProcessPoolExecutor``) and warm
  starts along TWA and TWS (:mod:`coefpack.vpp.warm`), ``before`` without the
  speed-ups of issue 19 item 6 (``speedups=False``: the solver on main) and
  ``after`` with them (:mod:`coefpack.vpp.feasibility`), alternated over the
  repeats so that both see the same load (goal: 5 s on a quiet 2-core machine);

and reports min/median/max wall seconds, the CPU seconds of each polar (this
process and the pool's workers: on a busy machine wall time overstates the
cost), the local solves and model evaluations run, the points that were feasible, how
far the two polars' speeds are apart, and the load average. Run it with
``python bench/bench_vpp.py [--repeats N]``; nothing is written outside the
temporary folder.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TWS_KTS = tuple(float(t) for t in range(5, 20, 2))          # 8 wind speeds
TWA_DEG = tuple(float(a) for a in np.linspace(30.0, 150.0, 13))
WORKERS = 2


def _pack(tmp: Path):
    from coefpack import load_pack

    given = os.environ.get("COEFPACK_VPP_BENCH_PACK")
    if given:
        return load_pack(given)
    from coefpack.pipeline.build import build_campaign

    out = tmp / "pack"
    build_campaign(ROOT / "raw_data" / "nacra17-demo", out_dir=out, cache_dir=tmp / "cache", progress=False)
    return load_pack(out)


def _cpu_s() -> float:
    """CPU seconds of this process and its finished children (the pool's workers)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _spread(values) -> dict:
    return {"min": round(min(values), 3), "median": round(statistics.median(values), 3),
            "max": round(max(values), 3)}


def _polar_once(models, boat, speedups: bool):
    from coefpack.vpp.polar import best_per_condition, check_tws, run_conditions, speed_conditions

    t0, cpu0 = time.perf_counter(), _cpu_s()
    check_tws(models, boat, TWS_KTS)
    raw = run_conditions(models, boat, speed_conditions(boat, TWS_KTS, TWA_DEG), workers=WORKERS,
                         speedups=speedups)
    return time.perf_counter() - t0, _cpu_s() - cpu0, raw, best_per_condition(raw)


def _speed_gap(before, after) -> dict:
    """Largest difference of the best speeds of the two polars, kts and fraction, and the points that differ."""
    a = np.array([r["u_kts"] if r["feasible"] else np.nan for r in before])
    b = np.array([r["u_kts"] if r["feasible"] else np.nan for r in after])
    both = np.isfinite(a) & np.isfinite(b)
    d = np.abs(a - b)[both]
    over = both & (np.abs(a - b) > 1e-3 * np.abs(a))
    return {"max_kts": round(float(d.max()), 6) if d.size else 0.0,
            "max_fraction": round(float((d / a[both]).max()), 6) if d.size else 0.0,
            "over_0.1_percent": [{"tws_kts": before[i]["tws_kts"], "twa_deg": before[i]["twa_deg"],
                                  "before_kts": round(a[i], 4), "after_kts": round(b[i], 4)}
                                 for i in np.flatnonzero(over)],
            "feasible_only_in_one": int(np.sum(np.isfinite(a) != np.isfinite(b)))}


def _evaluation_ms(models, boat, cond, point) -> dict:
    """ms per force-model call at the optimum ``point``: one row, and the point with its forward-difference
    perturbations (what the solver evaluates), min/median/max of 5 blocks of 100 calls. Their ratio bounds
    what analytic Jacobians could save per evaluation."""
    from coefpack.vpp.solve import Problem, scaled

    problem = Problem(models, boat, cond)
    z = scaled(problem, point)
    out = {}
    for name, rows in (("one_row", z[None, :]), ("with_fd_rows", np.vstack([z, z + problem.STEP * np.eye(z.size)]))):
        blocks = []
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(100):
                problem.evaluate_rows(rows)
            blocks.append((time.perf_counter() - t0) * 10.0)
        out[name] = _spread(blocks)
    return out


def run(repeats: int = 1) -> dict:
    from coefpack.vpp.boat import default_boat_path, load_boat
    from coefpack.vpp.models import models_from_pack
    from coefpack.vpp.solve import Condition, solve

    boat = load_boat(default_boat_path())
    with tempfile.TemporaryDirectory() as tmp:
        models = models_from_pack(_pack(Path(tmp)), boat)
        times = {"before": [], "after": []}
        for _ in range(3):
            for name in times:
                t0 = time.perf_counter()
                point = solve(models, boat, Condition(12.0, "upwind", twa_deg=60.0), speedups=name == "after")
                times[name].append(time.perf_counter() - t0)
        evaluation_ms = _evaluation_ms(models, boat, Condition(12.0, "upwind", twa_deg=60.0), point)
        runs = {"before": [], "after": []}
        for _ in range(max(1, repeats)):
            for name in runs:
                runs[name].append(_polar_once(models, boat, name == "after"))
    out = {"one_point_s": {k: _spread(v) for k, v in times.items()}, "one_point_u_kts": round(point["u_kts"], 3),
           "one_point_feasible": point["feasible"], "evaluation_ms": evaluation_ms, "polar_workers": WORKERS,
           "polar_starts_per_point": boat.solver_starts, "polar_repeats": max(1, repeats)}
    for name, rs in runs.items():
        _, _, raw, recs = rs[-1]
        out[f"polar_{name}"] = {
            "wall_s": _spread([r[0] for r in rs]), "cpu_s": _spread([r[1] for r in rs]),
            "points": len(recs), "conditions": len(raw), "local_solves": sum(r["starts"] for r in raw),
            "model_evaluations": sum(r["evaluations"] for r in raw),
            "model_evaluations_of_infeasible_conditions": sum(r["evaluations"] for r in raw if not r["feasible"]),
            "local_solves_of_infeasible_conditions": sum(r["starts"] for r in raw if not r["feasible"]),
            "feasible": sum(r["feasible"] for r in recs), "converged": sum(r["converged"] for r in recs),
            "at_validity_bound": sum(bool(r["limited_by"]) for r in recs)}
    out["twist_free"] = not any(r["twist_fixed"] for r in runs["after"][-1][3])
    out["polar_after_vs_before_speed"] = _speed_gap(runs["before"][-1][3], runs["after"][-1][3])
    out["load_average_1min"] = round(os.getloadavg()[0], 2)
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=1, help="polars of each kind (default 1)")
    print(json.dumps(run(repeats=ap.parse_args().repeats), indent=1))
