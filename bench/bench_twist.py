"""Benchmark of the twist-rate stage: the whole sweep on the demo sail plan.

    python bench/run.py --only twist

Times :func:`coefpack.pipeline.stages.twist.fit_twist_rates` on
``raw_data/nacra17-demo`` (main and jib, the stage's default lattice): the
trimmed sweep over ``twist_deg``, the ``cl_ref`` sensitivity, the effective
span and the QA document. Wall-clock median of a few runs after ingest; the
figures include the number of LU factorizations (one per lattice build plus
the wake re-alignments) and the panel count.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REPEAT = 3


def run() -> dict:
    from coefpack.pipeline.ingest import ingest
    from coefpack.pipeline.stages.twist import fit_twist_rates

    campaign = ingest(ROOT / "raw_data" / "nacra17-demo")
    cfg = campaign.config
    times, cpu = [], []
    for _ in range(REPEAT):
        start, start_cpu = time.perf_counter(), time.process_time()
        rates, qa = fit_twist_rates(campaign.sailplan, cfg.boat, cfg.sailplan)
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    solves = qa["solves"]
    return {
        "twist_sweep_s": round(statistics.median(times), 3),
        "twist_sweep_cpu_s": round(statistics.median(cpu), 3),
        "twists": solves["twists"],
        "factorizations": solves["factorizations"],
        "panels": qa["lattice"]["n_panels"],
        "n_chord": qa["lattice"]["n_chord"],
        "n_span": qa["lattice"]["n_span"],
        "seconds_per_twist": round(statistics.median(times) / solves["twists"], 3),
        "dcd_dtwist_per_deg": rates.dcd_dtwist_per_deg,
        "dvce_dtwist_per_deg": rates.dvce_dtwist_per_deg,
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=1))
