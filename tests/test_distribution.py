"""The bare install (``pip install coefpack``: numpy only) reads and verifies packs.

A fresh venv per test run is too slow for ``make test`` on a shared machine, so
the bare install is simulated: a subprocess whose import system refuses every
library of the extras (``[build]``, ``[vpp]``, ``[report]``, ``[dask]``), as if
they were not installed. ``verify`` and ``show`` must work on the committed demo
release; a command that needs an extra must say which in one line, status 1.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from conftest import run_blocked

ROOT = Path(__file__).resolve().parents[1]
RELEASE = ROOT / "fits" / "releases" / "nacra17-demo" / "1.0.0"
EXTRA_LIBRARIES = ("scipy", "pandas", "pyarrow", "sklearn", "cvxpy", "trimesh", "jsonschema", "matplotlib",
                   "tqdm", "threadpoolctl", "dask", "distributed", "argcomplete", "greenlet")

COMMAND = """
from coefpack.pipeline.cli import main
status = main(sys.argv[1:])
loaded = sorted({m.split(".")[0] for m in sys.modules} & set(%r))
print("LOADED", ",".join(loaded), file=sys.stderr)
sys.exit(status)
""" % (EXTRA_LIBRARIES,)


def bare(*args):
    """``coefpack ARGS`` in an interpreter where no library of the extras can be imported."""
    code = f"import sys; sys.argv[1:] = {list(args)!r}\n" + COMMAND
    return run_blocked(code, set(EXTRA_LIBRARIES))


def test_pyproject_base_dependencies_are_numpy_only_and_extras_cover_the_locks():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert [d.split(">")[0] for d in project["dependencies"]] == ["numpy"]
    extras = project["optional-dependencies"]
    assert set(extras) == {"build", "vpp", "report", "dask", "all"}
    assert extras["all"] == ["coefpack[build,vpp,report,dask]"]
    named = {d.split(">")[0].split("[")[0].lower() for deps in extras.values() for d in deps}
    locked = {line.split("==")[0].lower() for line in (ROOT / "requirements.lock").read_text().splitlines()
              if "==" in line}
    # every library the code imports at its top is in some extra, and pinned in the runtime lock
    for library in ("scipy", "pandas", "pyarrow", "scikit-learn", "cvxpy", "trimesh", "jsonschema", "matplotlib",
                    "tqdm", "threadpoolctl", "argcomplete", "greenlet"):
        assert library in named and library in locked, library


def test_verify_works_with_numpy_only_and_says_what_it_skipped():
    done = bare("verify", str(RELEASE))
    assert done.returncode == 0, done.stderr
    assert f"{RELEASE}: verified" in done.stdout
    assert "JSON Schemas not checked: jsonschema is not installed" in done.stdout
    assert "table contents not checked: " in done.stdout  # pandas or pyarrow, whichever the reader meets first
    assert "6 models load" in done.stdout
    assert "LOADED \n" in done.stderr or done.stderr.rstrip().endswith("LOADED")


def test_verify_refuses_a_changed_pack_with_numpy_only(tmp_path):
    pack = tmp_path / "pack"
    subprocess.run(["cp", "-r", str(RELEASE), str(pack)], check=True)
    doc = pack / "models" / "hull.json"
    doc.write_text(doc.read_text().replace("1", "2", 1))
    done = bare("verify", str(pack))
    assert done.returncode == 1
    assert done.stderr.splitlines()[0] == f"error: {pack}: 'models/hull.json' does not match its SHA-256 in the manifest (changed)"


def test_show_works_with_numpy_only():
    done = bare("show", "--json", str(RELEASE))
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["campaign"] == "nacra17-demo" and summary["version"] == "1.0.0"
    assert len(summary["models"]) == 6


def test_a_command_whose_extra_is_missing_names_it_in_one_line(tmp_path):
    # --no-cache: a build whose pack the cache holds restores it with numpy alone (tests/test_uptodate.py)
    done = bare("build", str(ROOT / "raw_data" / "nacra17-demo"), "--out", str(tmp_path / "p"), "--no-cache")
    assert done.returncode == 1
    first, *rest = done.stderr.splitlines()
    assert first.startswith("error: coefpack build needs ") and first.endswith("pip install 'coefpack[build]'")
    assert rest[0].startswith("LOADED")  # one line, then the blocker's own report: no traceback
    assert not (tmp_path / "p").exists()


def test_archive_works_with_numpy_only(tmp_path):
    out = tmp_path / "a.zip"
    done = bare("archive", str(RELEASE), str(out))
    assert done.returncode == 0, done.stderr
    full = subprocess.run([sys.executable, "-m", "coefpack.pipeline.cli", "archive", str(RELEASE),
                           str(tmp_path / "b.zip")], capture_output=True, text=True)
    assert full.returncode == 0, full.stderr
    assert out.read_bytes() == (tmp_path / "b.zip").read_bytes()   # the same deterministic archive


def lock_pins(name: str) -> dict[str, str]:
    """``{package: sha256}`` of a lock file; every pin must carry exactly one hash."""
    text = (ROOT / name).read_text().replace("\\\n", " ")
    pins = {}
    for line in text.splitlines():
        if not line.strip() or line.startswith(("#", "-r ")):
            continue
        pin, *hashes = line.split()
        assert "==" in pin and len(hashes) == 1 and re.fullmatch(r"--hash=sha256:[0-9a-f]{64}", hashes[0]), line
        pins[pin.split("==")[0].lower()] = hashes[0]
    return pins


def test_locks_pin_every_package_with_its_hash_and_make_installs_with_require_hashes():
    runtime, dev = lock_pins("requirements.lock"), lock_pins("requirements-dev.lock")
    assert len(runtime) > 30 and "hypothesis" in dev and not set(runtime) & set(dev)
    lock_pins("requirements-bench.lock")
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for extra, deps in extras.items():  # `make venv` installs [all] from the locks: each library is there
        for dep in deps:
            name = re.split(r"[<>=\[]", dep)[0].lower()
            assert name == "coefpack" or name in runtime or name in dev, (extra, dep)
    makefile = (ROOT / "Makefile").read_text()
    assert "--require-hashes -r requirements-dev.lock" in makefile and "-e '.[all]'" in makefile


GENERATED = ["fits/nacra17-demo/manifest.json", "fits/.cache/ab/cd.json", "fits/reports/nacra17-demo/report.html",
             "demo.zip", "vpp-out/polar.csv", "build/lib/coefpack/__init__.py", "dist/coefpack-0.1.0.whl",
             ".hypothesis/examples/x", "bench/results.tmp", "coefpack.egg-info/PKG-INFO"]


@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="not a git checkout")
def test_what_the_make_targets_and_commands_generate_is_ignored_and_releases_are_not():
    # make fits, make report, coefpack archive at the root, coefpack vpp, pip install . (build/), make fuzz
    done = subprocess.run(["git", "check-ignore", "--no-index", *GENERATED], cwd=ROOT, capture_output=True, text=True)
    assert sorted(done.stdout.split()) == sorted(GENERATED)
    kept = ["fits/releases/nacra17-demo/1.0.0/pack.json", "bench/results/some-machine-2c.json"]
    done = subprocess.run(["git", "check-ignore", "--no-index", *kept], cwd=ROOT, capture_output=True, text=True)
    assert done.stdout == ""  # releases and per-machine benchmark results (named by machine) are committed
