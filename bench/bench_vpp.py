"""Benchmark of the compact VPP (vpp/) on the demo pack.

``run()`` builds the Nacra 17 demo campaign into a temporary folder (set
``COEFPACK_VPP_BENCH_PACK`` to a built pack to skip that), then times

* ``one_point``: one optimized point (TWS 12 kts, TWA 60 deg, the boat file's
  multistart), median of 3;
* ``polar``: a polar of 8 TWS x 13 TWA (5-19 kts, 30-150 deg) with the boat
  file's Sobol multistart, over a ``ProcessPoolExecutor`` on every core
  (goal: under 60 s on a 2-core machine);

and reports the points that were feasible, converged and limited by a model's
validity range, the CPU seconds of the polar (this process and the pool's
workers: on a busy machine wall time overstates the cost) and the load average. Run it with ``python bench/bench_vpp.py``; nothing is written
outside the temporary folder.
"""

from __future__ import annotations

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


def run() -> dict:
    from coefpack.vpp.boat import default_boat_path, load_boat
    from coefpack.vpp.models import models_from_pack
    from coefpack.vpp.polar import polar
    from coefpack.vpp.solve import Condition, solve

    boat = load_boat(default_boat_path())
    with tempfile.TemporaryDirectory() as tmp:
        pack = _pack(Path(tmp))
        models = models_from_pack(pack, boat)
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            point = solve(models, boat, Condition(12.0, "upwind", twa_deg=60.0))
            times.append(time.perf_counter() - t0)
        t0, cpu0 = time.perf_counter(), _cpu_s()
        recs = polar(models, boat, TWS_KTS, TWA_DEG)
        polar_s, polar_cpu_s = time.perf_counter() - t0, _cpu_s() - cpu0
    return {
        "one_point_s": round(statistics.median(times), 3),
        "one_point_u_kts": round(point["u_kts"], 3),
        "one_point_feasible": point["feasible"],
        "polar_points": len(recs),
        "polar_s": round(polar_s, 2),
        "polar_cpu_s": round(polar_cpu_s, 2),
        "polar_workers": os.cpu_count(),
        "polar_starts_per_point": boat.solver_starts,
        "polar_feasible": sum(r["feasible"] for r in recs),
        "polar_converged": sum(r["converged"] for r in recs),
        "polar_at_validity_bound": sum(bool(r["limited_by"]) for r in recs),
        "twist_free": not any(r["twist_fixed"] for r in recs),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=1))
