"""Benchmark of the aero stage (seed 000 sec. 4) on the demo campaign.

``run()`` ingests ``raw_data/nacra17-demo`` once (timed separately and NOT
part of the stage figure), then times the whole aero stage,
:func:`coefpack.pipeline.stages.aero.fit_aero`: reduction of both wind-tunnel
files, robust REML smoothing of five coefficients per sail set, ``cs``, the
effective-span fit with its jackknife, ``vce`` and the model and QA
documents. The twist rates are passed as missing (they are the vortex-lattice
stage's cost, not this one's). Also timed: one smoothing of the upwind lift
and the reader's ``sailed()`` throughput. Wall-clock medians; run it with
``python bench/bench_aero.py``; nothing is written.

``python bench/bench_aero.py --accuracy N`` instead prints the accuracy
figures of docs/aero.md sec. 8 (not part of ``make bench``): campaigns
generated with root seeds 1..N (the test suite's generator and truth), the
RMS error of every smoothed curve over its noise SD at the measured angles
and on a uniform grid, and the errors of ``S_E`` and ``CE``.

``python bench/bench_aero.py --scaling [--factors 10 100 200 760] [--baseline-python PY]``
times the stage on the demo's tunnel runs replicated ``R`` times (131 R
points) with fresh noise: replicate ``k`` is the demo's generator run with
root seed ``k`` (the same angles, repeats and noise model, new draws). Each
size runs in a child process (``--child R``) that reports the stage's time
and the process's peak RSS; the exponents are the log-log slopes between
the smallest and the largest size and between the two largest. With
``--baseline-python`` (another tree's interpreter, e.g.
``../main/.venv/bin/python``) the same children also run against that
tree, up to ``--baseline-max-factor``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from table import median_seconds, peak_rss_mib  # noqa: E402  (bench/table.py: the shared timer)

from coefpack.pipeline.ingest import ingest
from coefpack.pipeline.pack.models.aero import AeroModel
from coefpack.pipeline.stages import aero

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "raw_data" / "nacra17-demo"
REPEAT = 7
N_EVAL = 100_000


def run() -> dict:
    start = time.perf_counter()
    campaign = ingest(DEMO)
    ingest_s = time.perf_counter() - start
    cfg = campaign.config
    tables = campaign.windtunnel

    out = aero.fit_aero(tables, cfg.boat, cfg.windtunnel, None)
    stage_s = median_seconds(lambda: aero.fit_aero(tables, cfg.boat, cfg.windtunnel, None), REPEAT)
    up = aero.reduce_forces(tables[0], cfg.boat, cfg.windtunnel.model_scale)
    smooth_s = median_seconds(lambda: aero.smooth_coefficient(up["awa_deg"], up["cl"]), REPEAT)

    model = AeroModel.from_dict(json.loads(json.dumps(out.models["aero/upwind"])))
    rng = np.random.default_rng(0)
    awa = rng.uniform(model.validity.lower[0], model.validity.upper[0], N_EVAL)
    flat = rng.uniform(0.5, 1.0, N_EVAL)
    sailed_s = median_seconds(lambda: model.sailed(awa, flat, 0.0), 5)

    span = out.models["aero/upwind"]["effective_span"]
    return {
        "campaign": cfg.name,
        "what": "fit_aero on the demo's wind-tunnel tables (ingest excluded, twist rates missing)",
        "points": int(sum(len(t.frame) for t in tables)),
        "sail_sets": sorted(k.split("/", 1)[1] for k in out.models),
        "aero_stage_s": round(stage_s, 4),
        "ingest_whole_campaign_s_excluded": round(ingest_s, 4),
        "smooth_one_curve_s": round(smooth_s, 4),
        "sailed_points_per_s": round(N_EVAL / sailed_s),
        "effective_span_m": round(span["effective_span_m"], 4),
        "repeats": REPEAT,
    }


def replicated_tables(factor: int) -> tuple:
    """The demo's two tunnel tables with their runs replicated ``factor`` times, fresh noise each time.

    Replicate ``k`` (1-based) draws every stream of the demo's generator from root seed ``k``
    (``coefpack.synthetic.write``: the same angles and repeats, new noise); rows are numbered on.
    """
    import pandas as pd

    from coefpack.pipeline import records
    from coefpack.synthetic import nacra17 as n17
    from coefpack.synthetic import write

    saved, parts = n17.SEED, {"upwind": [], "downwind": []}
    try:
        for k in range(1, factor + 1):
            n17.SEED = k
            up, dn = write.upwind_points(), write.downwind_points()
            a_m = n17.A_REF_M2 / n17.MODEL_SCALE ** 2
            q = 0.5 * up["rho"] * up["aws"] ** 2
            parts["upwind"].append(pd.DataFrame(
                {"sail_set": "upwind", "awa_deg": up["awa"], "aws_mps": up["aws"], "rho_kgm3": up["rho"],
                 **{f"f{c[1]}_n": up[c] * q * a_m for c in ("cd", "cl", "cs")},
                 **{f"{c}_nm": up[c] * q * a_m ** 1.5 for c in ("md", "ml", "ms")}}))
            parts["downwind"].append(pd.DataFrame(
                {"sail_set": "downwind", "awa_deg": dn["awa"], **{c: dn[c] for c in aero.COEFFICIENTS}}))
    finally:
        n17.SEED = saved
    kinds = {"upwind": "windtunnel-forces", "downwind": "windtunnel-coefficients"}
    out = []
    for s, frames in parts.items():
        frame = pd.concat(frames, ignore_index=True)
        out.append(records.Table(f"windtunnel/{s}.csv", frame, np.arange(2, len(frame) + 2), kinds[s]))
    return tuple(out)


def scaling_child(factor: int) -> dict:
    """One size of :func:`scaling`, in this (fresh) process: stage time and peak RSS."""
    tables = replicated_tables(factor)
    cfg = ingest(DEMO).config
    rss_before = peak_rss_mib()
    start = time.perf_counter()
    out = aero.fit_aero(tables, cfg.boat, cfg.windtunnel, None)
    seconds = time.perf_counter() - start
    span = out.models["aero/upwind"]["effective_span"]
    return {"factor": factor, "points": int(sum(len(t.frame) for t in tables)), "stage_s": round(seconds, 3),
            "peak_rss_mb": round(peak_rss_mib(), 1),
            "rss_before_stage_mb": round(rss_before, 1), "effective_span_m": span["effective_span_m"],
            "ce": span["ce"], "ce_stderr": span["ce_stderr"]}


def _exponent(rows: list, key: str):
    """Log-log slopes of ``key`` over the points: smallest to largest size, and between the two largest.

    The second is the growth once fixed costs (imports, the REML grid) no longer dominate.
    """
    if len(rows) < 2:
        return None
    def slope(a, b):
        return round(float(np.log(b[key] / a[key]) / np.log(b["points"] / a["points"])), 2)
    return {"smallest_to_largest": slope(rows[0], rows[-1]), "two_largest": slope(rows[-2], rows[-1])}


def scaling(factors, *, baseline_python: str | None, baseline_max_factor: int) -> dict:
    """Time and peak RSS of the stage per size, each in a child process, and the exponents."""
    def child(python, factor):
        done = subprocess.run([python, __file__, "--child", str(factor)], capture_output=True, text=True)
        if done.returncode != 0:
            return {"factor": factor, "failed": done.stderr.strip().splitlines()[-1:]}
        return json.loads(done.stdout)

    result = {"replicates": "demo generator (coefpack.synthetic) with root seeds 1..R: fresh noise",
              "python": sys.executable}
    trees = [("this_tree", sys.executable, max(factors))]
    if baseline_python:
        trees.append(("baseline", baseline_python, baseline_max_factor))
    for name, python, limit in trees:
        rows = []
        for factor in factors:
            if factor <= limit:
                rows.append(child(python, factor))
                print(json.dumps({name: rows[-1]}), file=sys.stderr, flush=True)
        ok = [r for r in rows if "failed" not in r]
        # Memory above the process's footprint before the stage (imports and data), so the
        # exponent is the stage's own growth.
        for r in ok:
            r["stage_rss_mb"] = round(max(r["peak_rss_mb"] - r["rss_before_stage_mb"], 0.1), 1)
        result[name] = {"python": python, "sizes": rows, "time_exponent": _exponent(ok, "stage_s"),
                        "stage_memory_exponent": _exponent(ok, "stage_rss_mb")}
    return result


def accuracy(n_seeds: int) -> dict:
    """Accuracy over generated campaigns with root seeds ``1..n_seeds`` (see the module docstring)."""
    sys.path.insert(0, str(ROOT / "tests"))
    from test_aero import SETS, fitted, model, truth
    from coefpack.synthetic import nacra17 as n17

    ratios = {f"{s}/{c}": {"points": [], "grid": []} for s in SETS for c in aero.SMOOTHED}
    span_err, ce_err, span_z, ce_z = [], [], [], []
    for seed in range(1, n_seeds + 1):
        out = fitted(seed)
        for s in SETS:
            pts = out.qa[f"aero/{s}"]["points"]
            awa = np.asarray(pts["awa_deg"])
            grid = np.linspace(awa.min(), awa.max(), 400)
            m = model(seed, s)
            at_pts, at_grid, t_pts, t_grid = m.coefficients(awa), m.coefficients(grid), truth(s, awa), truth(s, grid)
            for c in aero.SMOOTHED:
                sd = np.std(np.asarray(pts[c]) - t_pts[c])
                ratios[f"{s}/{c}"]["points"].append(np.sqrt(np.mean((at_pts[c] - t_pts[c]) ** 2)) / sd)
                ratios[f"{s}/{c}"]["grid"].append(np.sqrt(np.mean((at_grid[c] - t_grid[c]) ** 2)) / sd)
        up = model(seed, "upwind")
        span_err.append(up.effective_span_m / n17.S_E_TRUE_M - 1.0)
        ce_err.append(up.ce / n17.CE_TRUE - 1.0)
        # error over the stated standard error: the coverage of the pack's intervals
        span_z.append((up.effective_span_m - n17.S_E_TRUE_M) / up.effective_span_stderr_m)
        ce_z.append((up.ce - n17.CE_TRUE) / up.ce_stderr)
    summary = {}
    for key, r in ratios.items():
        summary[key] = {where: {"mean": round(float(np.mean(v)), 3), "max": round(float(np.max(v)), 3),
                                "fraction_above_half": round(float(np.mean(np.asarray(v) > 0.5)), 3)}
                        for where, v in r.items()}
    every = {where: float(np.mean(np.all([np.asarray(r[where]) <= 0.5 for r in ratios.values()], axis=0)))
             for where in ("points", "grid")}
    cd_goal = {where: float(np.mean(np.asarray(ratios["upwind/cd"][where]) <= 0.3)) for where in ("points", "grid")}
    return {"seeds": n_seeds, "rms_over_noise_sd": summary, "fraction_of_seeds_every_curve_within_half": every,
            "fraction_of_seeds_upwind_cd_within_0.3": cd_goal,
            "S_E": _error_summary(span_err, span_z, goal=0.01),
            "CE": _error_summary(ce_err, ce_z, goal=0.02)}


def _error_summary(rel_err, z, *, goal: float) -> dict:
    """Distribution of relative errors, the share within ``goal``, and the coverage of the stated intervals."""
    e, z = np.asarray(rel_err), np.abs(np.asarray(z))
    q = np.quantile(np.abs(e), [0.5, 0.9, 1.0])
    return {"mean_error": round(float(e.mean()), 4), "sd": round(float(e.std(ddof=1)), 4),
            "abs_error_median_p90_max": [round(float(v), 4) for v in q],
            f"fraction_within_{goal:.0%}": round(float(np.mean(np.abs(e) <= goal)), 3),
            "coverage_1se": round(float(np.mean(z <= 1.0)), 3), "coverage_95pct": round(float(np.mean(z <= 1.96)), 3),
            "rms_error_over_stated_se": round(float(np.sqrt(np.mean(z ** 2))), 3)}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--accuracy", type=int, metavar="N", help="accuracy over N generated campaigns instead")
    parser.add_argument("--scaling", action="store_true", help="time and peak RSS over replicated campaigns")
    parser.add_argument("--factors", type=int, nargs="+", default=[10, 100, 200, 760])
    parser.add_argument("--baseline-python", help="also run the sizes with this interpreter (another tree)")
    parser.add_argument("--baseline-max-factor", type=int, default=200)
    parser.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(scaling_child(args.child)))
    elif args.scaling:
        print(json.dumps(scaling(args.factors, baseline_python=args.baseline_python,
                                 baseline_max_factor=args.baseline_max_factor), indent=1))
    else:
        print(json.dumps(accuracy(args.accuracy) if args.accuracy else run(), indent=1))
