"""Benchmark of ``coefpack report``: the QA report of the newest demo release, whole process.

``run()`` times ``coefpack report fits/releases/nacra17-demo/<newest>`` into a
temporary folder (wall, CPU and peak RSS of the process), alternated with the
same command of the "before" checkout (``$COEFPACK_BENCH_BEFORE``, bench/table.py)
when set. ``python bench/bench_report.py [--quick]`` prints the JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from table import before_python as before_tree_python, newest_release, paired, row  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
GOAL_S = 10.0


def run(*, quick: bool = False) -> dict:
    pack, before_python = newest_release(), before_tree_python()
    with tempfile.TemporaryDirectory() as tmp:
        def command(python: str, name: str) -> list:
            return [python, "-m", "coefpack.pipeline.cli", "-q", "report", str(pack), "--out", f"{tmp}/{name}"]

        commands = {"now": command(sys.executable, "now")}
        if before_python:
            commands["before"] = command(before_python, "before")
        figures = paired(commands, repeats=3 if quick else 5)
    now = figures["now"]
    return {"pack": str(pack.relative_to(ROOT)), **figures,
            "issue19": [row("`coefpack report` of the demo release, whole process", unit="s",
                            now=now["wall_s"], before=figures.get("before", {}).get("wall_s"),
                            goal=f"≤ {GOAL_S:g} s", met=now["wall_s"]["median"] <= GOAL_S)]}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    print(json.dumps(run(quick=args.quick), indent=1))
