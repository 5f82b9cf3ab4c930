"""The no-op build (pipeline/uptodate.py) and the stat-first digests (pipeline/digests.py).

Truths checked: a second ``coefpack build`` with nothing changed writes nothing
and needs no fitting library; a removed or edited pack is restored from the
cache's blobs byte for byte, also without fitting, and a damaged or pruned blob
makes a full build instead; any change a rebuild would see (a raw byte, a
pack file, a file added to the pack, the campaign file) is seen; a remembered
digest is used only for a file whose stat is unchanged and that had aged
before it was hashed; the import walk finds the modules ``importlib`` finds.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import time
from importlib.util import find_spec
from pathlib import Path

import pytest

from conftest import CAMPAIGN_TOML, DEMO, run_blocked, run_cli, tree_digest
from coefpack.pipeline import cache, digests

# The shared campaign's [campaign] and [boat] with the demo's daggerboard as the only stage.
FOIL_ONLY = CAMPAIGN_TOML[:CAMPAIGN_TOML.index("[windtunnel]")].replace('name = "mini"', 'name = "foil-only"') + """
[[foil]]
name = "daggerboard"
file = "cfd/daggerboard.csv"
"""


@pytest.fixture
def built(tmp_path):
    """A one-stage campaign built once with a cache: (campaign folder, pack folder, cache folder)."""
    raw = tmp_path / "raw"
    (raw / "cfd").mkdir(parents=True)
    (raw / "campaign.toml").write_text(FOIL_ONLY, encoding="utf-8")
    shutil.copy(DEMO / "cfd" / "daggerboard.csv", raw / "cfd" / "daggerboard.csv")
    out, store = tmp_path / "pack", tmp_path / "cache"
    done = run_cli("build", str(raw), "--out", str(out), "--cache", str(store))
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"built {out}")
    return raw, out, store


def _age(path: Path, seconds: float = 60.0) -> None:
    """Make a file look written ``seconds`` ago (so its digest may be remembered)."""
    past = time.time() - seconds
    os.utime(path, (past, past))


def test_second_build_writes_nothing(built):
    raw, out, store = built
    before = tree_digest(out), {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    done = run_cli("build", str(raw), "--out", str(out), "--cache", str(store))
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"{out} is up to date (1 stages; nothing fitted or written)"
    assert (tree_digest(out), {p: p.stat().st_mtime_ns for p in out.rglob("*")}) == before


def test_up_to_date_needs_no_fitting_library(built):
    raw, out, store = built
    code = ("import sys; from coefpack.pipeline.cli import main; "
            f"sys.exit(main(['build', {str(raw)!r}, '--out', {str(out)!r}, '--cache', {str(store)!r}]))")
    done = run_blocked(code, {"pandas", "scipy", "sklearn", "cvxpy", "pyarrow", "jsonschema", "trimesh"})
    assert done.returncode == 0, done.stderr
    assert "is up to date" in done.stdout


@pytest.mark.parametrize("change", ["raw byte", "campaign file", "pack file", "file added to pack", "pack removed"])
def test_any_change_rebuilds(built, change):
    raw, out, store = built
    csv = raw / "cfd" / "daggerboard.csv"
    if change == "raw byte":  # same size, same mtime: only the content (and ctime) differ
        st = csv.stat()
        data = bytearray(csv.read_bytes())
        i = data.rindex(b"1")
        data[i:i + 1] = b"2"
        csv.write_bytes(bytes(data))
        os.utime(csv, ns=(st.st_atime_ns, st.st_mtime_ns))
    elif change == "campaign file":
        with (raw / "campaign.toml").open("a", encoding="utf-8") as fh:
            fh.write("# a comment changes the bytes the pack records\n")
    elif change == "pack file":
        model = out / "models" / "foil-daggerboard.json"
        model.write_bytes(model.read_bytes().replace(b"1", b"2", 1))
    elif change == "file added to pack":
        (out / "models" / "extra.json").write_text("{}", encoding="utf-8")
    else:
        shutil.rmtree(out)
    done = run_cli("build", str(raw), "--out", str(out), "--cache", str(store))
    if change == "file added to pack":  # not the build's own output any more: the guard refuses
        assert done.returncode == 1 and "\n" not in done.stderr.strip()
        return
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"built {out}")


def test_a_removed_pack_is_restored_from_the_cache_byte_for_byte_without_fitting(built):
    raw, out, store = built
    before = tree_digest(out)
    shutil.rmtree(out)
    code = ("import sys; from coefpack.pipeline.cli import main; "
            f"sys.exit(main(['build', {str(raw)!r}, '--out', {str(out)!r}, '--cache', {str(store)!r}]))")
    done = run_blocked(code, {"pandas", "scipy", "sklearn", "cvxpy", "pyarrow", "jsonschema", "trimesh"})
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"built {out}") and "restored from the cache" in done.stdout
    assert tree_digest(out) == before
    again = run_cli("build", str(raw), "--out", str(out), "--cache", str(store))
    assert "is up to date" in again.stdout, again.stderr


def test_an_edited_pack_is_put_back_as_built(built):
    raw, out, store = built
    before = tree_digest(out)
    model = out / "models" / "foil-daggerboard.json"
    model.write_bytes(model.read_bytes().replace(b"1", b"2", 1))
    done = run_cli("build", str(raw), "--out", str(out), "--cache", str(store))
    assert done.returncode == 0 and "restored from the cache" in done.stdout, done.stderr
    assert tree_digest(out) == before


@pytest.mark.parametrize("damage", ["blob rotted", "blob pruned", "manifest blob pruned"])
def test_a_damaged_or_pruned_blob_makes_a_full_build_of_the_same_pack(built, damage):
    raw, out, store = built
    before = tree_digest(out)
    manifest_blob = store / "blobs" / f"{before['manifest.json']}.blob"
    model_blob = store / "blobs" / f"{before['models/foil-daggerboard.json']}.blob"
    if damage == "blob rotted":
        model_blob.write_bytes(model_blob.read_bytes().replace(b"1", b"2", 1))
    else:
        (manifest_blob if damage == "manifest blob pruned" else model_blob).unlink()
    shutil.rmtree(out)
    done = run_cli("build", str(raw), "--out", str(out), "--cache", str(store))
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"built {out}") and "restored" not in done.stdout
    assert tree_digest(out) == before
    assert hashlib.sha256(model_blob.read_bytes()).hexdigest() == model_blob.stem  # kept again, intact


def test_pruning_keeps_the_cache_under_its_cap_blobs_included(built):
    raw, out, store = built
    assert any((store / "blobs").iterdir())
    result = cache.prune(store, max_bytes=0)
    assert result.kept == 0 and not list((store / "blobs").iterdir())
    shutil.rmtree(out)
    done = run_cli("build", str(raw), "--out", str(out), "--cache", str(store))
    assert done.returncode == 0 and "restored" not in done.stdout, done.stderr


def test_no_cache_always_builds(built):
    raw, out, _ = built
    done = run_cli("build", str(raw), "--out", str(out), "--no-cache")
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"built {out}")


def test_digest_remembered_only_for_aged_unchanged_files(tmp_path, monkeypatch):
    folder, path = tmp_path / "memo", tmp_path / "data.csv"
    folder.mkdir()
    path.write_bytes(b"a,b\n1,2\n")
    reads = []
    real = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda self: reads.append(self.name) or real(self))

    def digest():
        memo = digests.FileDigests(folder)
        value = memo.sha256(path)
        memo.save()
        return value

    first = digest()
    digest()
    assert reads.count("data.csv") == 2  # written just now: racy, hashed again
    _age(path)
    digest()
    reads.clear()
    assert digest() == first and "data.csv" not in reads  # aged and unchanged: remembered
    st = path.stat()
    path.write_bytes(b"a,b\n1,3\n")  # same size, and the old mtime put back
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert digest() != first and "data.csv" in reads


def test_foreign_memo_is_ignored(tmp_path):
    (tmp_path / digests.MEMO_FILE).write_text('{"version": 99, "files": {"x": 1}}', encoding="utf-8")
    path = tmp_path / "f.txt"
    path.write_bytes(b"x")
    assert digests.FileDigests(tmp_path).sha256(path) == \
        "2d711642b726b04401627ca9fbac32f5c8530fb1903cc4db02258717921a4881"


def test_module_walk_agrees_with_importlib():
    """Every module the code hash reaches is where importlib would load it from."""
    seen, todo = {}, ["coefpack.pipeline.build", "coefpack.pipeline.stages.sweeps"]
    while todo:
        name = todo.pop()
        if name in seen or (path := cache._module_file(name)) is None:
            continue
        seen[name] = path
        todo.extend(cache._imports(name, path))
    assert len(seen) > 40
    for name, path in seen.items():
        assert Path(find_spec(name).origin).resolve() == path.resolve(), name
    assert cache._module_file("coefpack.pipeline.pack.models.surface.ResponseSurface") is None


def test_code_hash_executes_no_project_module():
    code = ("import sys; from coefpack.pipeline.cache import code_sha256; code_sha256('coefpack.pipeline.build'); "
            "ran = sorted(m for m in sys.modules if m.startswith('coefpack.pipeline.')); print(ran)")
    done = run_blocked(code, {"pandas", "scipy", "numpy"})
    assert done.returncode == 0, done.stderr
    assert "coefpack.pipeline.stages" not in done.stdout and "coefpack.pipeline.ingest" not in done.stdout


def test_a_killed_runs_leftovers_make_a_full_build(built):
    """The writer's work folders beside the pack are its to recover: the no-op leaves them to a build."""
    raw, out, store = built
    leftover = out.parent / f".{out.name}.old-killed"
    shutil.copytree(out, leftover)
    done = run_cli("build", str(raw), "--out", str(out), "--cache", str(store))
    assert done.returncode == 0 and done.stdout.startswith(f"built {out}"), done.stderr
    assert not leftover.exists()
