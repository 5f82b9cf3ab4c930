"""Regenerate the lock files from the direct requirements below.

pip resolves each set for a fresh environment (``--dry-run --ignore-installed
--report``) without installing anything; shared packages must resolve to the
same versions in every set, or this script stops. Every pin carries the SHA-256
of the file pip resolved (the report's ``download_info.archive_info.hashes``),
so ``pip install --require-hashes -r requirements-dev.lock`` (``make venv``)
installs exactly those files or nothing.
"""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

RUNTIME = ["numpy==2.4.6", "scipy==1.17.1", "pandas==3.1.2", "pyarrow==26.0.1", "scikit-learn==1.9.1",
           "cvxpy==1.9.3", "trimesh==5.2.4", "jsonschema==4.26.0", "matplotlib==3.11.2", "tqdm==4.70.1",
           "argcomplete==3.9.1", "greenlet==3.5.6",
           "numba==0.68.1"]
DEV = ["pytest==9.2.0", "dask[distributed]==2026.11.0", "panel==1.9.4", "hypothesis==6.170.15"]
BENCH = ["aerosandbox==4.2.10"]
LOCKS = ("requirements.lock", "requirements-dev.lock", "requirements-bench.lock")
HEAD = ("# Exact versions for Python 3.11 on Linux x86_64, resolved for a fresh environment.\n"
        "# Regenerate with `make lock` after changing a version; commit the result.\n")


def current_pins(direct: list[str]) -> list[str]:
    """``name==version`` of every package the lock files pin now, except the direct requirements.

    Passed to pip as constraints: regenerating (to add a package or a hash) keeps every
    transitive pin where it is -- a solver library that moves moves the fits' numbers.
    To move one on purpose, delete its lines from the lock files first.
    """
    names = {r.split("==")[0].split("[")[0].lower() for r in direct}
    pins = set()
    for path in LOCKS:
        if Path(path).exists():
            for line in Path(path).read_text().splitlines():
                pin = line.split(" ")[0]
                if "==" in pin and pin.split("==")[0].lower() not in names:
                    pins.add(pin)
    return sorted(pins)


def resolve(requirements: list[str]) -> dict[str, tuple[str, str]]:
    """``{name: (version, sha256)}`` of the fresh-environment resolution of ``requirements``."""
    with tempfile.TemporaryDirectory() as tmp:
        report, constraints = Path(tmp) / "report.json", Path(tmp) / "constraints.txt"
        constraints.write_text("".join(f"{pin}\n" for pin in current_pins(RUNTIME + DEV + BENCH)))
        subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--dry-run", "--ignore-installed",
                        "-c", str(constraints), "--report", str(report), *requirements], check=True)
        doc = json.loads(report.read_text())
    return {i["metadata"]["name"]: (i["metadata"]["version"], _sha256(i)) for i in doc["install"]}


def _sha256(item: dict) -> str:
    hashes = item["download_info"].get("archive_info", {}).get("hashes", {})
    if "sha256" not in hashes:  # a VCS or local-folder requirement has no file to pin
        sys.exit(f"{item['metadata']['name']}: pip's report gives no sha256 for {item['download_info']['url']}")
    return hashes["sha256"]


def write(path: str, pins: dict[str, tuple[str, str]], comment: str) -> None:
    lines = [HEAD, comment] + [f"{k}=={pins[k][0]} \\\n    --hash=sha256:{pins[k][1]}\n"
                               for k in sorted(pins, key=str.lower)]
    Path(path).write_text("".join(lines))


def main() -> None:
    runtime = resolve(RUNTIME)
    dev, bench = resolve(RUNTIME + DEV), resolve(RUNTIME + BENCH)
    for name, other in (("dev", dev), ("bench", bench)):
        clash = {k for k in runtime if other[k][0] != runtime[k][0]}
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
