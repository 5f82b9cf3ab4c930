"""Benchmark of the compact VPP (vpp/) on the demo pack: this tree against main's, alternated in one run.

``run()`` times, each in a fresh Python process so that both trees start alike,

* ``one_point``: one optimized point (TWS 12 kts, TWA 60 deg, the boat file's
  8-start multistart), the anchor of the polar row;
* ``polar``: the 8 TWS x 13 TWA polar (5-19 kts, 30-150 deg) with the boat
  file's multistart and warm starts on 2 workers (a ``ProcessPoolExecutor``):
  ``now`` with this tree's interpreter, ``before`` with
  the checkout named by ``COEFPACK_BENCH_BEFORE`` (bench/table.py; unset: none), alternated over the repeats so
  that both see the same load (goal: 5 s on a quiet 2-core machine);
* ``polar_exact``: the same polar of this tree with exact Jacobians (the boat
  file's ``[solver] jacobian = "analytic"``, :mod:`coefpack.vpp.jets`), in the
  same rounds, and how far its optima are from the forward differences';

and reports min/median/max wall seconds, CPU seconds (the process and its
pool's workers), the local solves and model evaluations, the force-model calls
of ``now`` (:mod:`coefpack.vpp.lockstep` stacks the solves' evaluations into
fewer calls), the feasible points, how far the two polars are apart (speeds,
feasible set, sail set and mode), the load average, and the ``issue19`` row
for ``make bench``. Both trees read one pack: ``COEFPACK_VPP_BENCH_PACK``, else
this tree's newest ``fits/releases/nacra17-demo`` release, else the demo
campaign built into a temporary folder. ``python bench/bench_vpp.py`` is the
quick mode (one polar of each); ``--full`` runs three. Nothing is written
outside the temporary folder.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from table import before_checkout, newest_release, row, summary  # noqa: E402  (bench/table.py)
WORKERS = 2
GOAL_S = 5.0
REPEATS_FULL = 3

# Run by each tree's interpreter in that tree: only the public VPP API both trees have.
_MEASURE = r"""
import json, resource, sys, time
import numpy as np
from coefpack import load_pack
from coefpack.vpp import physics
from coefpack.vpp.boat import default_boat_path, load_boat
from coefpack.vpp.models import models_from_pack
from coefpack.vpp.polar import best_per_condition, check_tws, run_conditions, speed_conditions
from coefpack.vpp.solve import Condition, solve

args = json.loads(sys.argv[1])
boat = load_boat(default_boat_path())
if args.get("jacobian"):
    boat = boat.with_changes(solver_jacobian=args["jacobian"])
models = models_from_pack(load_pack(args["pack"]), boat)
calls = [0]
evaluate = physics.evaluate
def counted(*a, **k):
    calls[0] += 1
    return evaluate(*a, **k)
physics.evaluate = counted   # counts the calls of this process (workers=1 for the count)

def cpu():
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime

t0, c0 = time.perf_counter(), cpu()
if args["what"] == "point":
    rec = solve(models, boat, Condition(12.0, "upwind", twa_deg=60.0))
    raw = recs = [rec]
else:
    tws = [float(t) for t in range(5, 20, 2)]
    twa = [float(a) for a in np.linspace(30.0, 150.0, 13)]
    check_tws(models, boat, tws)
    raw = run_conditions(models, boat, speed_conditions(boat, tws, twa), workers=args["workers"])
    recs = best_per_condition(raw)
out = {"wall_s": time.perf_counter() - t0, "cpu_s": cpu() - c0, "local_solves": sum(r["starts"] for r in raw),
       "model_evaluations": sum(r["evaluations"] for r in raw), "model_calls_in_process": calls[0],
       "points": [{k: r[k] for k in ("tws_kts", "twa_deg", "feasible", "u_kts", "sail_set", "mode", "buoyancy_m3")}
                  for r in recs]}
print(json.dumps(out))
"""


def _pack(tmp: Path) -> Path:
    given = os.environ.get("COEFPACK_VPP_BENCH_PACK")
    if given:
        return Path(given).resolve()
    try:
        return newest_release("nacra17-demo")
    except (FileNotFoundError, ValueError):   # no release committed: build the demo here
        from coefpack.pipeline.build import build_campaign

        build_campaign(ROOT / "raw_data" / "nacra17-demo", out_dir=tmp / "pack", cache_dir=tmp / "cache",
                       progress=False)
        return tmp / "pack"


def _trees() -> dict:
    """``{"now": (python, tree), "before": (python, tree)}``; ``before`` only when that tree's interpreter exists."""
    trees = {"now": (sys.executable, ROOT)}
    before = before_checkout()
    if before:
        trees["before"] = (str(before / ".venv" / "bin" / "python"), before)
    return trees


def _measure(python: str, tree: Path, what: str, pack: Path, workers: int = WORKERS, jacobian: str | None = None) -> dict:
    args = {"what": what, "pack": str(pack), "workers": workers, "jacobian": jacobian}
    proc = subprocess.run([python, "-c", _MEASURE, json.dumps(args)],
                          cwd=tree, capture_output=True, text=True, check=False,
                          env={**os.environ, "PYTHONHASHSEED": "0"})
    if proc.returncode != 0:
        raise RuntimeError(f"bench_vpp: {python} in {tree} failed: {proc.stderr.strip().splitlines()[-1:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _spread(values) -> dict:
    """:func:`table.summary` rounded to the millisecond."""
    return {k: round(v, 3) if k != "repeats" else v for k, v in summary(values).items()}


def _compare(before: list, now: list) -> dict:
    """How far two polars are apart: speeds of points feasible in both, the feasible set, sail set and mode."""
    both = [(b, n) for b, n in zip(before, now) if b["feasible"] and n["feasible"]]
    gaps = [abs(b["u_kts"] - n["u_kts"]) for b, n in both]
    choice = [{"tws_kts": b["tws_kts"], "twa_deg": b["twa_deg"], "before": f"{b['sail_set']}/{b['mode']}",
               "now": f"{n['sail_set']}/{n['mode']}", "buoyancy_m3": [b["buoyancy_m3"], n["buoyancy_m3"]]}
              for b, n in both if (b["sail_set"], b["mode"]) != (n["sail_set"], n["mode"])]
    return {"max_speed_gap_kts": round(max(gaps), 6) if gaps else 0.0,
            "max_speed_gap_fraction": round(max((g / b["u_kts"] for g, (b, _) in zip(gaps, both)), default=0.0), 6),
            "feasible_only_in_one": sum(b["feasible"] != n["feasible"] for b, n in zip(before, now)),
            "feasible": [sum(r["feasible"] for r in before), sum(r["feasible"] for r in now)],
            "points": len(now), "sail_set_or_mode_differs": choice}


def run(repeats: int = 1) -> dict:
    """Quick mode by default (one polar of each tree); ``repeats`` polars of each, alternated."""
    trees = _trees()
    with tempfile.TemporaryDirectory() as tmp:
        pack = _pack(Path(tmp))
        load = list(os.getloadavg())
        point = {name: [] for name in trees}
        polar = {name: [] for name in trees}
        exact = []
        for _ in range(max(1, repeats)):
            for name, (python, tree) in trees.items():   # now, before, now, before ...
                point[name].append(_measure(python, tree, "point", pack))
                polar[name].append(_measure(python, tree, "polar", pack))
            exact.append(_measure(sys.executable, ROOT, "polar", pack, jacobian="analytic"))
        calls = _measure(sys.executable, ROOT, "polar", pack, workers=1)  # the force-model calls, one process
    out = {"pack": str(pack), "workers": WORKERS, "load_average_start": [round(x, 2) for x in load],
           "load_average_end": [round(x, 2) for x in os.getloadavg()]}
    for name in trees:
        last = polar[name][-1]
        out[f"polar_{name}"] = {"wall_s": _spread([r["wall_s"] for r in polar[name]]),
                                "cpu_s": _spread([r["cpu_s"] for r in polar[name]]),
                                "local_solves": last["local_solves"], "model_evaluations": last["model_evaluations"],
                                "feasible": sum(p["feasible"] for p in last["points"]), "points": len(last["points"])}
        out[f"one_point_{name}"] = {"wall_s": _spread([r["wall_s"] for r in point[name]]),
                                    "u_kts": round(point[name][-1]["points"][0]["u_kts"], 4)}
    out["polar_now"]["model_calls_one_process"] = calls["model_calls_in_process"]
    out["polar_exact"] = {"wall_s": _spread([r["wall_s"] for r in exact]), "cpu_s": _spread([r["cpu_s"] for r in exact]),
                          "local_solves": exact[-1]["local_solves"], "model_evaluations": exact[-1]["model_evaluations"],
                          "vs_forward_differences": _compare(polar["now"][-1]["points"], exact[-1]["points"])}
    if "before" in trees:
        out["polar_now_vs_before"] = _compare(polar["before"][-1]["points"], polar["now"][-1]["points"])
    now = out["polar_now"]["wall_s"]
    out["issue19"] = [row("VPP polar 8 TWS x 13 TWA, 8 starts, 2 workers", unit="s", now=now,
                          anchor=out["one_point_now"]["wall_s"],
                          anchor_name="one point (12 kts, TWA 60, 8 starts), now",
                          before=out["polar_before"]["wall_s"] if "before" in trees else None,
                          goal=f"<= {GOAL_S:g} s (quiet machine)", met=now["median"] <= GOAL_S,
                          load_average=out["load_average_start"]),
                      row("VPP polar, exact Jacobians (jacobian = \"analytic\")", unit="s",
                          now=out["polar_exact"]["wall_s"], anchor=now,
                          anchor_name="the same polar with forward differences (the default), now",
                          goal=f"<= {GOAL_S:g} s (quiet machine)", met=out["polar_exact"]["wall_s"]["median"] <= GOAL_S,
                          load_average=out["load_average_start"])]
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help=f"{REPEATS_FULL} polars of each tree (default: one)")
    ap.add_argument("--repeats", type=int, default=None, help="polars of each tree (overrides --full)")
    a = ap.parse_args()
    print(json.dumps(run(repeats=a.repeats or (REPEATS_FULL if a.full else 1)), indent=1))
