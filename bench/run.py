"""Run every benchmark and record the figures with a description of the machine.

    python bench/run.py          (what `make bench` does)

The figures belong to the machine that made them, so they are written to
``bench/results/<machine>.json`` (the CPU model, BLAS kernel and core count
in the name), never to one file that reads as if it held for every machine.

Each ``bench/bench_<area>.py`` has ``run() -> dict`` of JSON-able figures
(the build's own: ``bench/bench_build.py``). Areas that measure a row of issue
19's table return it under ``"issue19"`` (``bench/table.py``): min / median /
max over repeats, its anchor and, with ``--before DIR`` (an older checkout
with its own ``.venv``), the older code's figure, all timed in the same run.
The rows are written beside the results as ``bench/results/<machine>.md``,
the table docs/benchmarks.md shows. ``--quick`` takes fewer repeats and sizes.
Compare figures only between runs on the same machine.
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import json
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from table import BEFORE_ENV, markdown  # noqa: E402  (bench/table.py, beside this script)


def machine() -> dict:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gib = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem_gib = round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    blas = []
    try:
        from threadpoolctl import threadpool_info

        import numpy  # noqa: F401  (loads the BLAS that threadpoolctl reports)

        blas = [{k: i.get(k) for k in ("internal_api", "version", "num_threads", "architecture")}
                for i in threadpool_info()]
    except ImportError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "memory_gib": mem_gib, "os": platform.platform(),
            "python": platform.python_version(), "blas": blas,
            "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE"),
            # What else the shared machine was doing when the figures were taken (1, 5, 15 min).
            "load_average": [round(x, 2) for x in os.getloadavg()]}


def machine_slug(desc: dict) -> str:
    """A file name that says which machine: CPU model, BLAS kernel, cores (``intel-xeon-processor-skylakex-2c``)."""
    import re

    kernel = next((b.get("architecture") for b in desc.get("blas", []) if b.get("architecture")), "")
    words = re.sub(r"\(r\)|\(tm\)|cpu|@.*$", " ", f"{desc['cpu']} {kernel}".lower())
    return "-".join(re.findall(r"[a-z0-9.]+", words)) + f"-{desc['cores']}c"


def _call(run, *, quick: bool) -> dict:
    """An area's ``run()`` in quick or full mode, by the option its signature takes
    (``full``, ``quick``, or ``repeats``: 3 for a full run). The "before" checkout
    reaches every area through ``$COEFPACK_BENCH_BEFORE`` (bench/table.py)."""
    params = inspect.signature(run).parameters
    if "full" in params:
        return run(full=not quick)
    if "quick" in params:
        return run(quick=quick)
    if "repeats" in params and not quick:
        return run(repeats=3)
    return run()


def issue19_rows(results: dict) -> list:
    """Every area's table rows, in the order of the areas."""
    return [r for area in results.values() if isinstance(area, dict) for r in area.get("issue19", [])]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="results file (default bench/results/<machine>.json)")
    parser.add_argument("--only", nargs="*", help="run only these areas (build, panel, aero, ...)")
    parser.add_argument("--quick", action="store_true", help="fewer repeats and sizes (a few minutes)")
    parser.add_argument("--before", type=Path, help="an older checkout with its own .venv, timed in the same "
                        "run as the 'before' column (default $COEFPACK_BENCH_BEFORE; unset: no such column)")
    args = parser.parse_args()
    if args.before is not None:
        os.environ[BEFORE_ENV] = str(args.before.resolve())

    results = {"machine": machine(), "results": {}}
    if args.out is None:
        args.out = ROOT / "bench" / "results" / f"{machine_slug(results['machine'])}.json"
        args.out.parent.mkdir(exist_ok=True)
    areas = {}
    for path in sorted((ROOT / "bench").glob("bench_*.py")):
        area = path.stem.removeprefix("bench_")
        if args.only and area not in args.only:
            continue  # not even imported: an area's imports can be slow or need the bench lock
        spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        if not hasattr(module, "run"):
            print(f"bench {area}: skipped, {path.name} has no run() (a script to run alone)", flush=True)
            continue
        areas[area] = module.run
    for area, run in areas.items():
        if args.only and area not in args.only:
            continue
        print(f"bench {area} ...", flush=True)
        start = time.perf_counter()
        results["results"][area] = _call(run, quick=args.quick)
        print(f"  {time.perf_counter() - start:.1f} s: {json.dumps(results['results'][area])[:300]}", flush=True)
    results["machine"]["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    if args.only and args.out.exists():  # keep the other areas' last figures
        previous = json.loads(args.out.read_text())
        previous["results"].update(results["results"])
        previous["machine"] = results["machine"]
        results = previous
    results["issue19"] = issue19_rows(results["results"])
    args.out.write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    table = args.out.with_suffix(".md")
    table.write_text(markdown(results["issue19"], results["machine"]))
    print(f"wrote {args.out} and {table}")


if __name__ == "__main__":
    main()
