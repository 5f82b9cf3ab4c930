"""Pack format v1: reproducible, checked, self-describing, readable with numpy alone."""

from __future__ import annotations

import json
import re
import shutil
import tomllib
from pathlib import Path

import pytest

from coefpack import load_pack
from coefpack.pipeline.build import build_campaign
from coefpack.pipeline.errors import PackError
from coefpack.pipeline.pack.format import canonical_json, sha256_hex
from coefpack.pipeline.pack.verify import verify_folder
from coefpack.pipeline.pack.writer import archive_bytes, manifest_for

from conftest import CAMPAIGN_TOML, DEMO, ROOT, run_blocked, run_cli, tree_digest, write_campaign

BOAT_AND_TABLES = CAMPAIGN_TOML.split("[windtunnel]")[0]


@pytest.fixture
def small_pack(tmp_path) -> Path:
    """A pack with metadata and provenance but no fitted models (stage-independent)."""
    root = write_campaign(tmp_path / "raw" / "mini", toml=BOAT_AND_TABLES, files={})
    (tmp_path / "fits").mkdir()  # the output guard makes no folders for a path it is given
    out, _ = build_campaign(root, out_dir=tmp_path / "fits" / "mini")
    return out


def test_rebuild_is_byte_identical(tmp_path, mini_campaign):
    a, _ = build_campaign(mini_campaign, out_dir=tmp_path / "a", stages=())
    b, _ = build_campaign(mini_campaign, out_dir=tmp_path / "b", stages=())
    assert tree_digest(a) == tree_digest(b)
    assert load_pack(a).missing["aero"] == "not selected for this build"


def test_pack_metadata_is_self_describing(small_pack):
    pack = load_pack(small_pack)
    assert pack.campaign == "mini" and pack.synthetic is True
    assert pack.format_version == "1.0" and pack.version == "0.0.0-unreleased"
    assert pack.sha256 == sha256_hex((small_pack / "manifest.json").read_bytes())
    prov = pack.provenance
    assert set(prov["raw_files"]) == {"campaign.toml"}
    assert re.fullmatch(r"[0-9a-f]{64}", prov["code_sha256"])
    assert prov["packages"]["numpy"] and prov["packages"]["pyarrow"]
    assert pack.boat["reference_area_m2"] == pytest.approx(0.5 * (2.5 * 8.7 + 6.6 * 1.8))
    # absent sections are absent, and the pack says why
    assert pack.missing["aero"] == "no [windtunnel] in campaign.toml"
    with pytest.raises(KeyError, match=r"no model 'aero/upwind' \(no \[windtunnel\] in campaign.toml\)"):
        pack.aero("upwind")


def test_full_tables_are_hashed_by_content(tmp_path, mini_campaign):
    out, _ = build_campaign(mini_campaign, out_dir=tmp_path / "p", stages=())
    manifest = json.loads((out / "manifest.json").read_text())
    parquet = [e for e in manifest["files"] if e["path"].endswith(".parquet")]
    assert {e["path"] for e in parquet} >= {"tables/foil-daggerboard.parquet", "tables/hull.parquet"}
    assert all("content_sha256" in e for e in parquet)
    table = load_pack(out).table("hull").to_pydict()
    assert table["source_line"] == [2, 3, 4, 5]
    assert table["resistance_n"] == [60.0, 110.0, 150.0, 260.0]


@pytest.mark.parametrize("tamper", ["change", "add", "remove"])
def test_tampered_pack_fails_verify_and_does_not_load(small_pack, tamper):
    if tamper == "change":
        data = bytearray((small_pack / "pack.json").read_bytes())
        data[10] ^= 0x01
        (small_pack / "pack.json").write_bytes(bytes(data))
        expected = "does not match its SHA-256"
    elif tamper == "add":
        (small_pack / "models").mkdir(exist_ok=True)
        (small_pack / "models" / "extra.json").write_text("{}")
        expected = "not in the manifest"
    else:
        (small_pack / "pack.json").unlink()
        expected = "missing"
    with pytest.raises(PackError, match=expected):
        load_pack(small_pack)
    result = run_cli("verify", str(small_pack))
    assert result.returncode == 1 and expected in result.stderr and "Traceback" not in result.stderr


def test_unknown_major_format_is_refused(small_pack):
    meta = json.loads((small_pack / "pack.json").read_text())
    meta["format_version"] = "2.0"
    files = {p.relative_to(small_pack).as_posix(): p.read_bytes() for p in small_pack.rglob("*") if p.is_file()}
    files["pack.json"] = canonical_json(meta)
    del files["manifest.json"]
    files["manifest.json"] = manifest_for(files)
    for name, data in files.items():
        (small_pack / name).write_bytes(data)
    with pytest.raises(PackError, match=r"format version 2.0 is not supported by this reader \(it reads format 1.x\)"):
        load_pack(small_pack)


def test_archive_loads_like_the_folder(tmp_path, small_pack):
    files = {p.relative_to(small_pack).as_posix(): p.read_bytes() for p in small_pack.rglob("*") if p.is_file()}
    archive = tmp_path / "mini.zip"
    archive.write_bytes(archive_bytes(files))
    assert archive_bytes(files) == archive.read_bytes()  # deterministic
    a, b = load_pack(small_pack), load_pack(archive)
    assert a.sha256 == b.sha256 and a.meta == b.meta
    # the command writes the same bytes, and refuses a damaged pack without writing anything
    result = run_cli("archive", str(small_pack), str(tmp_path / "cli.zip"))
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "cli.zip").read_bytes() == archive.read_bytes()
    (small_pack / "pack.json").write_bytes((small_pack / "pack.json").read_bytes() + b" ")
    result = run_cli("archive", str(small_pack), str(tmp_path / "bad.zip"))
    assert result.returncode == 1 and "pack.json" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "bad.zip").exists() and sorted(p.name for p in tmp_path.iterdir()) == \
        sorted(["cli.zip", "fits", "mini.zip", "raw"])


def test_verify_checks_schemas(small_pack):
    lines = verify_folder(small_pack)
    assert any("JSON Schemas" in line for line in lines)
    result = run_cli("show", str(small_pack), "--json")
    assert result.returncode == 0
    assert json.loads(result.stdout)["campaign"] == "mini"


def test_reader_needs_numpy_only(small_pack):
    code = (f"from coefpack import load_pack\n"
            f"p = load_pack({str(small_pack)!r})\n"
            f"import sys\n"
            f"assert not any(m.split('.')[0] in ('scipy', 'sklearn', 'cvxpy', 'trimesh', 'pandas') "
            f"for m in sys.modules), sorted(sys.modules)\n"
            f"print(p.campaign)")
    result = run_blocked(code, {"scipy", "sklearn", "cvxpy", "trimesh", "pandas", "pyarrow", "jsonschema"})
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "mini"


@pytest.mark.parametrize("where", ["repository root", "elsewhere"])
def test_holoviz_panel_and_coefpack_panel_coexist(tmp_path, where):
    # From the repository root, the working directory on sys.path would let our
    # panel/ folder shadow HoloViz Panel; coefpack/_shadow.py hands over.
    code = ("import panel, coefpack.panel, coefpack.panel.solver\n"
            "assert 'site-packages' in panel.__file__, panel.__file__\n"
            "assert hasattr(panel, 'extension') and hasattr(panel, 'Row')  # HoloViz Panel's API\n"
            "assert coefpack.panel.__file__.endswith('panel/__init__.py')\n"
            "import panel as again; assert again is panel\n"
            "print('ok')")
    result = run_blocked(code, set(), cwd=ROOT if where == "repository root" else tmp_path)
    assert result.returncode == 0, result.stderr


def test_every_package_folder_is_listed_in_pyproject():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    mapping = config["package-dir"]
    found = set()
    for package, folder in mapping.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join((package,) + rel))
    assert found == listed, f"not listed: {sorted(found - listed)}; listed but absent: {sorted(listed - found)}"


def test_interrupted_install_leaves_previous_pack(tmp_path, small_pack, monkeypatch):
    from coefpack.pipeline.pack import writer

    before = tree_digest(small_pack)

    def fail(folder):
        raise PackError("verification failed on purpose")

    with pytest.raises(PackError):
        writer.write_atomic({"pack.json": b"{}"}, small_pack, verify=fail)
    assert tree_digest(small_pack) == before
    assert not [p for p in small_pack.parent.iterdir() if p.name.startswith(".")]  # no staging left


def test_a_build_never_replaces_a_release(tmp_path, mini_campaign):
    from coefpack.pipeline.report.release import release

    build, _ = build_campaign(mini_campaign, out_dir=tmp_path / "b", stages=())
    released = release(build, "1.0.0", releases_dir=tmp_path / "rel", campaign_dir=mini_campaign)
    before = tree_digest(tmp_path / "rel")
    for target in (released, tmp_path / "fits" / "releases" / "mini" / "2.0.0"):
        result = run_cli("build", str(mini_campaign), "--out", str(target), "--no-cache")
        assert result.returncode == 1 and "release" in result.stderr and "Traceback" not in result.stderr
    assert tree_digest(tmp_path / "rel") == before and not (tmp_path / "fits").exists()

