"""Kill, race and disk-full cases (issue 16) for ``make faults``: Linux, no privileges needed.

Skipped unless ``COEFPACK_FAULTS=1`` (they start many interpreters). Truth:
whatever happens to a build, every cache entry left behind is valid (its
checksum holds) and the next build from that cache is byte for byte the pack
a build without any cache makes; a full disk is one line, exit 1, and the
previous build untouched.
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from coefpack.pipeline.build import build_campaign
from coefpack.pipeline.cache import _read_entry

from conftest import tree_digest
from faultkit import demo_subset, hull_campaign

pytestmark = pytest.mark.skipif(os.environ.get("COEFPACK_FAULTS") != "1" or not sys.platform.startswith("linux"),
                                reason="fault injection: run with make faults (COEFPACK_FAULTS=1, Linux)")


def cli(*args: str, limit_file_bytes: int | None = None) -> subprocess.Popen:
    def limits():
        if limit_file_bytes is not None:  # 'disk full' for this process only: writes fail with EFBIG
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit_file_bytes, limit_file_bytes))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.Popen([sys.executable, "-m", "coefpack.pipeline.cli", "-q", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=limits)


def assert_cache_valid(cache: Path) -> int:
    entries = list(cache.glob("*/*.json"))
    for path in entries:
        _read_entry(path, key=path.stem, max_bytes=2**30)  # raises if any entry is bad
    return len(entries)


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """Hull, one foil and one wind-tunnel file: three stages, a few seconds, real data."""
    root = tmp_path_factory.mktemp("faults")
    camp = demo_subset(root / "c", sections=("[hull]", "[[foil]]"))
    clean, _ = build_campaign(camp, out_dir=root / "clean", cache_dir=None)
    return camp, tree_digest(clean)


@pytest.mark.parametrize("delay_s", [0.3, 0.8, 1.3, 1.8, 2.4, 3.0, 4.0])
def test_sigkill_at_any_moment_leaves_only_valid_cache_entries(tmp_path, campaign, delay_s):
    camp, clean = campaign
    cache = tmp_path / "cache"
    proc = cli("build", str(camp), "--out", str(tmp_path / "killed"), "--cache", str(cache))
    time.sleep(delay_s)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    if cache.exists():
        assert_cache_valid(cache)
    out, _ = build_campaign(camp, out_dir=tmp_path / "after", cache_dir=cache)
    assert tree_digest(out) == clean


def test_two_builds_racing_on_one_cache(tmp_path, campaign):
    camp, clean = campaign
    cache = tmp_path / "cache"
    procs = [cli("build", str(camp), "--out", str(tmp_path / f"out{i}"), "--cache", str(cache)) for i in range(2)]
    for p in procs:
        _, err = p.communicate()
        assert p.returncode == 0, err
    assert tree_digest(tmp_path / "out0") == clean == tree_digest(tmp_path / "out1")
    assert_cache_valid(cache)  # every entry intact, the build records (pipeline/uptodate.py) too
    stages = sorted(p.parent.name for p in cache.glob("*/*.json") if p.parent.name != "build")
    assert stages == ["foil-daggerboard", "foil-rudder", "hull"]  # written twice, one entry each


def test_prune_racing_a_build(tmp_path, campaign):
    camp, clean = campaign
    cache = tmp_path / "cache"
    build_campaign(camp, out_dir=tmp_path / "warm", cache_dir=cache)
    build = cli("build", str(camp), "--out", str(tmp_path / "out"), "--cache", str(cache))
    pruners = [cli("cache", "prune", "--cache", str(cache), "--max-mb", "0") for _ in range(4)]
    for p in [build] + pruners:
        _, err = p.communicate()
        assert p.returncode == 0, err
    assert tree_digest(tmp_path / "out") == clean


def test_disk_full_while_writing_is_one_line_and_the_last_pack_stays(tmp_path):
    camp = hull_campaign(tmp_path / "hull-only")
    out = tmp_path / "fits" / "pack"
    out.parent.mkdir()  # the output guard makes no folders for a path given
    build_campaign(camp, out_dir=out, cache_dir=None)
    (camp / "cfd" / "hull.csv").write_text((camp / "cfd" / "hull.csv").read_text().replace(",", ", "))
    before, around = tree_digest(out), sorted(os.listdir(out.parent))
    proc = cli("build", str(camp), "--out", str(out), "--cache", str(tmp_path / "cache"),
               limit_file_bytes=20_000)  # the pack's hull QA document alone is ~180 kB
    _, err = proc.communicate()
    lines = err.strip().splitlines()
    assert proc.returncode == 1 and len(lines) == 1 and "File too large" in lines[0], err
    assert str(out) in lines[0] and "Traceback" not in err
    assert tree_digest(out) == before and sorted(os.listdir(out.parent)) == around


REPLACER = """
import sys
from pathlib import Path
from coefpack.pipeline.pack.writer import write_atomic
from coefpack.pipeline.pack.reader import read_files
packs = [read_files(Path(p)) for p in sys.argv[2:4]]
for i in range(int(sys.argv[4])):
    write_atomic(packs[i % 2], Path(sys.argv[1]))
"""


def test_loads_during_rebuilds_see_old_new_or_a_pack_error(tmp_path, campaign):
    from coefpack import load_pack
    from coefpack.pipeline.errors import PackError

    camp, _ = campaign
    a, _ = build_campaign(hull_campaign(tmp_path / "h"), out_dir=tmp_path / "a", cache_dir=None)
    b, _ = build_campaign(camp, out_dir=tmp_path / "b", cache_dir=None)
    target = tmp_path / "live"
    build_campaign(camp, out_dir=target, cache_dir=None)
    known = {load_pack(a).sha256, load_pack(b).sha256}
    proc = subprocess.Popen([sys.executable, "-c", REPLACER, str(target), str(a), str(b), "300"])
    seen = {"pack": 0, "error": 0}
    while proc.poll() is None:
        try:
            assert load_pack(target).sha256 in known
            seen["pack"] += 1
        except PackError:
            seen["error"] += 1
    assert proc.returncode == 0 and seen["pack"] > 0
