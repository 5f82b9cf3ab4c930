"""Regenerate the lock files from the direct requirements below.

pip resolves each set for a fresh environment (``--dry-run --ignore-installed
--report``) without installing anything; shared packages must resolve to the
same versions in every set, or this script stops.
"""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

RUNTIME = ["numpy==2.4.6", "scipy==1.17.1", "pandas==3.1.2", "pyarrow==26.0.1", "scikit-learn==1.9.1",
           "cvxpy==1.9.3", "trimesh==5.2.4", "jsonschema==4.26.0", "matplotlib==3.11.2", "tqdm==4.70.1"]
DEV = ["pytest==9.2.0", "dask[distributed]==2026.11.0", "panel==1.9.4", "hypothesis==6.170.15"]
BENCH = ["aerosandbox==4.2.10"]
HEAD = ("# Exact versions for Python 3.11 on Linux x86_64, resolved for a fresh environment.\n"
        "# Regenerate with `make lock` after changing a version; commit the result.\n")


def resolve(requirements: list[str]) -> dict[str, str]:
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "report.json"
        subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--dry-run", "--ignore-installed",
                        "--report", str(report), *requirements], check=True)
        doc = json.loads(report.read_text())
    return {i["metadata"]["name"]: i["metadata"]["version"] for i in doc["install"]}


def write(path: str, pins: dict[str, str], comment: str) -> None:
    lines = [HEAD, comment] + [f"{k}=={pins[k]}\n" for k in sorted(pins, key=str.lower)]
    Path(path).write_text("".join(lines))


def main() -> None:
    runtime = resolve(RUNTIME)
    dev, bench = resolve(RUNTIME + DEV), resolve(RUNTIME + BENCH)
    for name, other in (("dev", dev), ("bench", bench)):
        clash = {k for k in runtime if other[k] != runtime[k]}
        if clash:
            sys.exit(f"the {name} set moves runtime packages: {sorted(clash)}; pin them in RUNTIME")
    write("requirements.lock", runtime, "# Runtime: what `coefpack build` and the reader need.\n")
    write("requirements-dev.lock", {k: v for k, v in dev.items() if k not in runtime},
          "# Tests and distributed sweeps, on top of requirements.lock (HoloViz panel: the coexistence test).\n"
          "-r requirements.lock\n")
    write("requirements-bench.lock", {k: v for k, v in bench.items() if k not in runtime},
          "# Benchmark-only extras (AeroSandbox, the reference VLM), on top of requirements.lock.\n"
          "-r requirements.lock\n")


if __name__ == "__main__":
    main()
