"""Stage-cache integrity (issue 16): checksummed entries, size limits, LRU pruning.

Truth: a build from a rotted cache must equal, byte for byte, a build with no
cache at all (the demo's real hull CFD matrix is refitted, not read back).
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import time
from pathlib import Path

import pytest

from coefpack.pipeline import cache as cache_mod
from coefpack.pipeline.build import build_campaign
from coefpack.pipeline.cache import StageCache, prune
from coefpack.pipeline.errors import CoefpackError

from conftest import run_cli, tree_digest
from faultkit import hull_campaign


def _edit_one_digit(path: Path) -> None:
    """Change one digit of a number inside the entry's document (not its checksum)."""
    text = path.read_text(encoding="utf-8")
    body = text.index('"doc"')
    match = re.compile(r"\d\.(\d)").search(text, body)
    i = match.start(1)
    text = text[:i] + ("1" if text[i] != "1" else "2") + text[i + 1:]
    path.write_text(text, encoding="utf-8")


def test_edited_hull_entry_is_refitted_and_the_pack_equals_a_clean_build(tmp_path, caplog):
    campaign = hull_campaign(tmp_path / "hull-only")
    clean, _ = build_campaign(campaign, out_dir=tmp_path / "clean", cache_dir=None)
    cache = tmp_path / "cache"
    build_campaign(campaign, out_dir=tmp_path / "first", cache_dir=cache)
    (entry,) = (cache / "hull").glob("*.json")
    _edit_one_digit(entry)
    edited = entry.read_bytes()

    with caplog.at_level(logging.WARNING, logger="coefpack.cache"):
        out, result = build_campaign(campaign, out_dir=tmp_path / "again", cache_dir=cache)
    assert "hull" not in result.cache_hits  # refitted, not read back
    assert "does not match its SHA-256" in caplog.text
    assert tree_digest(out) == tree_digest(clean)
    assert entry.read_bytes() != edited  # replaced by the refit
    _, result = build_campaign(campaign, out_dir=tmp_path / "third", cache_dir=cache)
    assert result.cache_hits == ["hull"]  # and the replacement is good


@pytest.mark.parametrize("damage", ["truncate", "old-format", "other-key", "not-json"])
def test_bad_entries_are_misses_never_used(tmp_path, damage):
    cache = StageCache(tmp_path)
    key, other = "a" * 64, "b" * 64
    cache.put("hull", key, {"x": [1.0, 2.5]})
    path = tmp_path / "hull" / f"{key}.json"
    if damage == "truncate":
        path.write_bytes(path.read_bytes()[:-10])
    elif damage == "old-format":  # a pre-checksum entry: the bare document
        path.write_text(json.dumps({"x": [1.0, 2.5]}))
    elif damage == "other-key":  # a valid entry copied under another key's name
        shutil.copy(path, tmp_path / "hull" / f"{other}.json")
        key = other
    else:
        path.write_bytes(b"\x00\xff")
    assert cache.get("hull", key) is None
    assert cache.rejected == ["hull"] and cache.hits == []


def test_roundtrip_hit_is_bit_identical(tmp_path):
    cache = StageCache(tmp_path)
    doc = {"c": [0.1, 1e-300, -2.5e17], "n": "x"}
    cache.put("aero", "c" * 64, doc)
    assert cache.get("aero", "c" * 64) == doc and cache.hits == ["aero"]


def test_oversize_entry_is_not_cached_and_the_reason_logged(tmp_path, caplog):
    cache = StageCache(tmp_path, max_entry_bytes=1000)
    with caplog.at_level(logging.WARNING, logger="coefpack.cache"):
        cache.put("hull", "d" * 64, {"x": list(range(1000))})
    assert not (tmp_path / "hull" / f"{'d' * 64}.json").exists()
    assert "not cached" in caplog.text
    cache.put("hull", "e" * 64, {"x": 1})
    assert cache.get("hull", "e" * 64) == {"x": 1}
    # An oversize entry already on disk (written under a larger limit) is not even read.
    small = StageCache(tmp_path, max_entry_bytes=10)
    assert small.get("hull", "e" * 64) is None and small.rejected == ["hull"]


def _entry(cache: StageCache, stage: str, key: str, age_s: float, now: float) -> Path:
    cache.put(stage, key, {"payload": "x" * 1000})
    path = cache.folder / stage / f"{key}.json"
    os.utime(path, (now - age_s, now - age_s))
    return path


def test_prune_removes_least_recently_used_and_nothing_foreign(tmp_path):
    cache = StageCache(tmp_path)
    now = time.time() - 60  # the hit below touches at the real clock, later than every entry
    old = _entry(cache, "hull", "1" * 64, 300, now)
    mid = _entry(cache, "aero", "2" * 64, 200, now)
    new = _entry(cache, "hull", "3" * 64, 100, now)
    size = old.stat().st_size
    foreign = [tmp_path / "notes.txt", tmp_path / "hull" / "README.json", tmp_path / "hull" / "fresh.tmp"]
    for f in foreign:
        f.write_text("not an entry")
    stale = tmp_path / "aero" / "killed.tmp"
    stale.write_text("half an entry")
    os.utime(stale, (now - 2 * cache_mod.STALE_TMP_SECONDS,) * 2)
    os.utime(foreign[2], (now - 10, now - 10))

    done = prune(tmp_path, max_bytes=2 * size, now=now)
    assert not old.exists() and mid.exists() and new.exists()
    assert not stale.exists() and all(f.exists() for f in foreign)
    assert (done.kept, done.removed) == (2, 2) and done.kept_bytes == 2 * size

    assert StageCache(tmp_path).get("aero", "2" * 64) is not None  # a hit makes it the newest
    os.utime(new, (now, now))
    prune(tmp_path, max_bytes=size, now=now + 1)
    assert mid.exists() and not new.exists()


def test_put_keeps_the_cache_under_its_cap(tmp_path):
    cache = StageCache(tmp_path, max_bytes=3000)
    for i in range(5):
        cache.put("hull", f"{i:064x}", {"payload": "x" * 1000})
    entries = sorted((tmp_path / "hull").glob("*.json"))
    assert sum(p.stat().st_size for p in entries) <= 3000
    assert f"{4:064x}.json" in [p.name for p in entries]  # the one just written stays


def test_prune_refuses_a_folder_the_cache_did_not_make(tmp_path):
    precious = tmp_path / "hull" / ("f" * 64 + ".json")
    precious.parent.mkdir()
    precious.write_text("{}")
    with pytest.raises(CoefpackError, match="not a coefpack cache folder"):
        prune(tmp_path, max_bytes=0)
    result = run_cli("cache", "prune", "--cache", str(tmp_path), "--max-mb", "0")
    assert result.returncode == 1 and precious.exists()
    assert len(result.stderr.strip().splitlines()) == 1 and str(tmp_path) in result.stderr


def test_cli_cache_prune_empties_to_zero(tmp_path):
    cache = StageCache(tmp_path / "c")
    cache.put("hull", "a" * 64, {"x": 1})
    result = run_cli("cache", "prune", "--cache", str(tmp_path / "c"), "--max-mb", "0")
    assert result.returncode == 0, result.stderr
    assert "removed 1 files" in result.stdout
    assert not list((tmp_path / "c" / "hull").glob("*.json"))
    assert cache_mod.is_cache_folder(tmp_path / "c")


def test_an_unwritable_cache_costs_a_refit_never_the_build(tmp_path, caplog):
    campaign = hull_campaign(tmp_path / "hull-only")
    clean, _ = build_campaign(campaign, out_dir=tmp_path / "clean", cache_dir=None)
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "hull").write_text("a file where the hull entries' folder should be")
    with caplog.at_level(logging.WARNING, logger="coefpack.cache"):
        out, result = build_campaign(campaign, out_dir=tmp_path / "out", cache_dir=cache)
    assert "hull: not cached" in caplog.text and result.cache_hits == []
    assert tree_digest(out) == tree_digest(clean)


def test_cap_from_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv(cache_mod.MAX_MB_VARIABLE, "0.002")  # 2097 bytes: two entries of ~0.9 kB
    cache = StageCache(tmp_path)
    assert cache.max_bytes == int(0.002 * 2**20)
    for i in range(4):
        cache.put("hull", f"{i:064x}", {"payload": "x" * 700})
    assert len(list((tmp_path / "hull").glob("*.json"))) == 2
    for bad in ("lots", "nan", "-1"):
        monkeypatch.setenv(cache_mod.MAX_MB_VARIABLE, bad)
        with pytest.raises(CoefpackError, match="COEFPACK_CACHE_MAX_MB"):
            StageCache(tmp_path)
