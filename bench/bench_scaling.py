"""The issue-19 rows of the stages' growth: the sweeps stage at 20,000 scattered points and the
aero stage at 100,000 tunnel points, each size fitted in a fresh child process.

The measurements are ``bench_sweeps.scaling`` and ``bench_aero.scaling`` (run those
scripts alone for every size and field); this area turns them into table rows:
time, peak RSS and the growth exponent ``t ~ n^p`` over 2,000-20,000 points. With a
"before" checkout (``$COEFPACK_BENCH_BEFORE``, bench/table.py) its children run
too, alternating size by size.
``--quick`` fits 2,000 and 20,000 sweep points only (the exponent from two sizes).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from table import before_python, row  # noqa: E402

SWEEP_GOAL_S, SWEEP_GOAL_MIB, SWEEP_GOAL_EXPONENT = 60.0, 4096.0, 1.5
AERO_GOAL_S, AERO_GOAL_MIB, AERO_FACTOR = 30.0, 1024.0, 760  # 760 x the demo's 131 points: 99,560


def _module(name: str):
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _largest(sizes: list, key: str):
    done = [r for r in sizes if r.get(key) is not None]
    return done[-1] if done else None


def sweep_rows(*, quick: bool, before_python: str | None) -> tuple[dict, list]:
    sizes = (2_000, 20_000) if quick else (2_000, 5_000, 10_000, 20_000)
    figures = _module("bench_sweeps").scaling(sizes=sizes, timeout=300.0, baseline=before_python)
    now, before = figures["after"], figures.get("before")
    big, big_before = _largest(now["sizes"], "fit_s"), before and _largest(before["sizes"], "fit_s")
    at = lambda r, key: [r[key]] if r and r["points"] == 20_000 else None  # noqa: E731
    name = "sweeps stage, 20,000 scattered points × 6 outputs"
    rows = [row(f"{name}: fit", unit="s", now=at(big, "fit_s") or [float("nan")], before=at(big_before, "fit_s"),
                goal=f"≤ {SWEEP_GOAL_S:g} s", met=bool(at(big, "fit_s")) and big["fit_s"] <= SWEEP_GOAL_S),
            row(f"{name}: peak RSS", unit="MiB", now=at(big, "peak_rss_mb") or [float("nan")],
                before=at(big_before, "peak_rss_mb"), goal=f"≤ {SWEEP_GOAL_MIB:g} MiB",
                met=bool(at(big, "peak_rss_mb")) and big["peak_rss_mb"] <= SWEEP_GOAL_MIB)]
    p, p_before = now["exponent_2000_20000"], before and before["exponent_2000_20000"]
    rows.append(row(f"sweeps stage, growth exponent p of t ~ n^p over {sizes[0]:,}–{sizes[-1]:,} points",
                    unit="p", now=[p if p is not None else float("nan")],
                    before=[p_before] if p_before is not None else None, goal=f"≤ {SWEEP_GOAL_EXPONENT:g}",
                    met=p is not None and p <= SWEEP_GOAL_EXPONENT))
    return figures, rows


def aero_rows(*, before_python: str | None) -> tuple[dict, list]:
    figures = _module("bench_aero").scaling([AERO_FACTOR], baseline_python=before_python,
                                            baseline_max_factor=AERO_FACTOR)
    now, before = figures["this_tree"]["sizes"][-1], figures.get("baseline", {}).get("sizes", [None])[-1]
    ok = "failed" not in now
    name = f"aero stage, {now.get('points', AERO_FACTOR * 131):,} tunnel points"
    pick = lambda r, key: [r[key]] if r and key in r else None  # noqa: E731
    rows = [row(f"{name}: stage time", unit="s", now=pick(now, "stage_s") or [float("nan")],
                before=pick(before, "stage_s"), goal=f"≤ {AERO_GOAL_S:g} s", met=ok and now["stage_s"] <= AERO_GOAL_S),
            row(f"{name}: peak RSS of the process", unit="MiB", now=pick(now, "peak_rss_mb") or [float("nan")],
                before=pick(before, "peak_rss_mb"), goal=f"≤ {AERO_GOAL_MIB:g} MiB",
                met=ok and now["peak_rss_mb"] <= AERO_GOAL_MIB)]
    return figures, rows


def run(*, quick: bool = False) -> dict:
    before = before_python()
    sweeps, rows = sweep_rows(quick=quick, before_python=before)
    aero, more = aero_rows(before_python=before)
    return {"sweeps": sweeps, "aero": aero, "issue19": rows + more}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    print(json.dumps(run(quick=args.quick), indent=1))
