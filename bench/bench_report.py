"""Benchmark of ``coefpack report``: the QA report of the newest demo release, whole process.

``run()`` times ``coefpack report fits/releases/nacra17-demo/<newest>`` into a
temporary folder (wall, CPU and peak RSS of the process), alternated with the
same command of an older tree (``before_python``: that tree's venv interpreter)
when given. ``python bench/bench_report.py [--before PYTHON]`` prints the JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from table import paired, row  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
GOAL_S = 10.0


def newest_release(campaign: str = "nacra17-demo") -> Path:
    versions = [p for p in (ROOT / "fits" / "releases" / campaign).iterdir() if (p / "manifest.json").exists()]
    return max(versions, key=lambda p: tuple(int(x) for x in p.name.split(".")))


def run(*, quick: bool = False, before_python: str | None = None) -> dict:
    pack = newest_release()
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
    parser.add_argument("--before", help="interpreter of an older tree, alternated with this one")
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    print(json.dumps(run(quick=args.quick, before_python=args.before), indent=1))
