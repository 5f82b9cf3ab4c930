"""The demo build, whole process, from clean / with every stage cached / with nothing changed (issue 19 item 2).

    .venv/bin/python bench/bench_build.py                  # quick: 1 clean build each, 3 cached, 5 no-op
    .venv/bin/python bench/bench_build.py --repeats 5      # the full measurement
    .venv/bin/python bench/bench_build.py --before none    # this tree only

Each figure is a whole ``coefpack build`` process (start-up and imports
included), timed from outside: wall by a monotonic clock around the child,
CPU (user + system) and peak memory from ``os.wait4`` (the peak is the
largest single process among the build and the workers it waited for, not
their sum). "now" is this tree's interpreter; "before" is
the checkout named by ``COEFPACK_BENCH_BEFORE`` (bench/table.py; unset: none), its runs alternating with
"now"'s in the same call so that a drift in the machine's load moves both.
The no-op anchor is make's own no-op (``make -q fits``: make reads the
Makefile and stats the files, runs nothing).

* clean: fresh output and cache folders, ``--no-cache``;
* clean_real: the same for the real DSYHS campaign (``raw_data/dsyhs``: 252 tank
  points of 18 hulls, a sweep of GP and smoothing fits), no goal of its own;
* cached: the cache of a finished build, the pack removed: the build record
  has its pack's files (``pipeline/uptodate.py``), so the pack is restored;
* assembled: the same with those files pruned from the cache: every stage from
  the cache, the pack assembled and written again (what "cached" was before
  the record kept its pack);
* no-op: nothing changed: the build record says the pack is up to date.

``run()`` also checks that this tree's clean pack has the numbers of the
committed release within the reproducibility tolerance
(``pipeline/reproducibility.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGN = ROOT / "raw_data" / "nacra17-demo"
#: The real-data campaign timed beside the demo: the DSYHS hull series, whose sweep is GP fits.
REAL_CAMPAIGN = ROOT / "raw_data" / "dsyhs"
sys.path.insert(0, str(Path(__file__).resolve().parent))
from table import before_python, newest_release  # noqa: E402  (bench/table.py)

RELEASE = newest_release("nacra17-demo")
#: The "before" checkout's interpreter ($COEFPACK_BENCH_BEFORE, bench/table.py), or None.
BEFORE = Path(before_python()) if before_python() else None
GOALS = {"clean": 5.0, "clean_real": None, "cached": 0.3, "assembled": None, "noop": 0.3}


def timed(argv: list[str], *, cwd: Path = ROOT) -> dict:
    """Wall, CPU (s) and peak RSS (MiB) of one process run to its end; raises if it fails."""
    start = time.perf_counter()
    child = subprocess.Popen(argv, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    stderr = child.stderr.read()
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    child.returncode = os.waitstatus_to_exitcode(status)
    return {"wall": wall, "cpu": usage.ru_utime + usage.ru_stime, "peak_mib": usage.ru_maxrss / 1024,
            "status": child.returncode, "stderr": stderr.decode(errors="replace")[-500:]}


def spread(values: list[float], digits: int = 3) -> dict:
    return {"min": round(min(values), digits), "median": round(statistics.median(values), digits),
            "max": round(max(values), digits), "repeats": len(values)}


class Tree:
    """One interpreter's ``coefpack build`` of the demo into its own scratch folders."""

    def __init__(self, python: Path, scratch: Path):
        self.python, self.scratch = str(python), scratch
        self.out, self.cache = scratch / "pack", scratch / "cache"

    def build(self, *extra: str, campaign: Path = CAMPAIGN) -> dict:
        got = timed([self.python, "-m", "coefpack.pipeline.cli", "-q", "build", str(campaign), "--out",
                     str(self.out), *extra])
        if got["status"] != 0:
            raise RuntimeError(f"{self.python}: build failed: {got['stderr']}")
        return got

    def clean(self, campaign: Path = CAMPAIGN) -> dict:
        shutil.rmtree(self.scratch, ignore_errors=True)
        self.scratch.mkdir(parents=True)
        return self.build("--no-cache", campaign=campaign)

    def clean_real(self) -> dict:
        """:meth:`clean` of the real-data campaign (:data:`REAL_CAMPAIGN`)."""
        return self.clean(REAL_CAMPAIGN)

    def cached(self) -> dict:
        if not self.cache.is_dir():
            self.build("--cache", str(self.cache))  # fills the cache (not timed)
        shutil.rmtree(self.out, ignore_errors=True)
        return self.build("--cache", str(self.cache))

    def assembled(self) -> dict:
        if not self.cache.is_dir():
            self.build("--cache", str(self.cache))
        shutil.rmtree(self.out, ignore_errors=True)
        shutil.rmtree(self.cache / "blobs", ignore_errors=True)  # absent in trees older than the blobs
        return self.build("--cache", str(self.cache))

    def noop(self) -> dict:
        if not self.out.is_dir():
            self.build("--cache", str(self.cache))
        return self.build("--cache", str(self.cache))


def _alternate(trees: dict, action: str, repeats: int) -> dict:
    """``{"now": [...], "before": [...]}`` of ``repeats`` runs each, now and before in turn."""
    runs = {name: [] for name in trees}
    for _ in range(repeats):
        for name, tree in trees.items():
            runs[name].append(getattr(tree, action)())
    return runs


def _make_noop(repeats: int) -> list[float]:
    return [timed(["make", "-q", "fits"])["wall"] for _ in range(repeats)]


def _row(row: str, unit: str, runs: dict, key: str, goal: float | None, load, anchor=None) -> dict:
    now = spread([r[key] for r in runs["now"]])
    before = spread([r[key] for r in runs["before"]]) if runs.get("before") else None
    return {"row": row, "unit": unit, "now": now, "anchor": anchor, "before": before,
            "goal": f"≤ {goal:g} {unit}" if goal is not None else None,
            "met": None if goal is None else now["median"] <= goal, "load_average": load}


def _release_check(pack: Path) -> dict:
    from coefpack.pipeline.reproducibility import compare_packs

    def files(folder):
        return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}
    found = compare_packs(files(RELEASE), files(pack))
    return {"release": RELEASE.relative_to(ROOT).as_posix(), "differences_beyond_tolerance": len(found.differences),
            "largest_relative_change": found.largest_relative}


def run(repeats: int | None = None, before: Path | None = BEFORE, full: bool = False) -> dict:
    """The clean, cached and no-op demo builds, now against before, and the ``issue19`` rows."""
    clean_n = repeats or (5 if full else 1)
    quick_n = max(clean_n, 3 if not full else 7)
    with tempfile.TemporaryDirectory(prefix="bench-build-") as tmp:
        trees = {"now": Tree(Path(sys.executable), Path(tmp) / "now")}
        if before is not None and Path(before).exists():
            trees["before"] = Tree(Path(before), Path(tmp) / "before")
        rows, out = [], {}
        for action, label, n in (("clean", "demo build from clean, all stages", clean_n),
                                 ("clean_real", "DSYHS build from clean (real tank data, 18 hulls)",
                                  3 if full else 1),
                                 ("cached", "build with every stage cached, pack removed (restored)", quick_n),
                                 ("assembled", "build with every stage cached, pack assembled and written", quick_n),
                                 ("noop", "build with nothing changed (no-op)", quick_n)):
            load = [round(x, 2) for x in os.getloadavg()]
            runs = _alternate(trees, action, n)
            anchor = None
            if action not in ("clean", "clean_real"):
                anchor = {"name": "make -q fits (make's own no-op)", **spread(_make_noop(n), 4)}
            rows.append(_row(label, "s", runs, "wall", GOALS[action], load, anchor))
            out[action] = {name: {"wall_s": spread([r["wall"] for r in rs]), "cpu_s": spread([r["cpu"] for r in rs]),
                                  "peak_mib": spread([r["peak_mib"] for r in rs], 1)} for name, rs in runs.items()}
            if action == "clean":
                rows.append(_row("demo build from clean, peak RSS (largest process)", "MiB", runs, "peak_mib",
                                 None, load))
                out["clean_pack_vs_release"] = _release_check(trees["now"].out)
    out["issue19"] = rows
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, help="clean builds per tree (default 1; cached and no-op: 3 or more)")
    parser.add_argument("--full", action="store_true", help="5 clean builds, 7 cached and no-op builds per tree")
    parser.add_argument("--before", default=str(BEFORE) if BEFORE else "none",
                        help="an older tree's interpreter, or 'none' (default: $COEFPACK_BENCH_BEFORE's)")
    args = parser.parse_args()
    before = None if args.before == "none" else Path(args.before)
    print(json.dumps(run(args.repeats, before, args.full), indent=1))


if __name__ == "__main__":
    main()
