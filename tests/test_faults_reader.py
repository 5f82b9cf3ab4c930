"""Hostile packs and inputs for the reader (issue 16): limits, corrupt archives, bad documents, NaN.

Truth: every hostile pack must give a :class:`PackError` (and ``coefpack verify``
one line, exit 1); every non-finite or absurd evaluation an
:class:`OutOfRangeError`; and the intact pack must still load and evaluate.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from coefpack import load_pack
from coefpack.pipeline.build import build_campaign
from coefpack.pipeline.errors import ModelMissingError, PackError
from coefpack.pipeline.pack import format as fmt
from coefpack.pipeline.pack import numerics
from coefpack.pipeline.pack.format import canonical_json
from coefpack.pipeline.pack.numerics import OutOfRangeError, Validity
from coefpack.pipeline.pack.writer import archive_bytes

from conftest import run_cli
from faultkit import demo_subset, pack_files, reseal, write_files


@pytest.fixture(scope="module")
def pack_dir(tmp_path_factory) -> Path:
    """A real pack of every family but the sweeps (those cost a minute): aero, one foil, hull."""
    root = tmp_path_factory.mktemp("reader")
    campaign = demo_subset(root / "campaign", sections=("[windtunnel]", "[[foil]]", "[hull]", "[sailplan]"))
    out, _ = build_campaign(campaign, out_dir=root / "pack", cache_dir=None)
    return out


@pytest.fixture
def files(pack_dir) -> dict[str, bytes]:
    return pack_files(pack_dir)


def assert_refused(path: Path, match: str) -> None:
    with pytest.raises(PackError, match=match):
        load_pack(path)
    result = run_cli("verify", str(path))
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 1 and len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert str(path) in lines[0]


def zip_of(entries: list[tuple[str, bytes]]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in entries:
            zf.writestr(name, data)
    return buffer.getvalue()


# -- archives ------------------------------------------------------------------------------
def test_unlisted_member_is_refused_without_inflating(tmp_path, files, monkeypatch):
    bomb = b"\0" * (32 * 2**20)  # 32 MiB of zeros deflate to 32 kB
    archive = tmp_path / "bomb.zip"
    archive.write_bytes(zip_of(sorted(files.items()) + [("models/zz-extra.json", bomb)]))
    opened = []
    real_open = zipfile.ZipFile.open
    monkeypatch.setattr(zipfile.ZipFile, "open",
                        lambda self, name, *a, **k: opened.append(getattr(name, "filename", name))
                        or real_open(self, name, *a, **k))
    with pytest.raises(PackError, match="'models/zz-extra.json' is not in the manifest .extra file.; not inflated"):
        load_pack(archive)
    assert opened == ["manifest.json"]  # refused from the directory alone
    monkeypatch.undo()
    assert_refused(archive, "not in the manifest")


def test_member_larger_than_listed_is_refused_without_inflating(tmp_path, files):
    grown = dict(files)
    grown["qa/hull.json"] = files["qa/hull.json"] + b" " * 10  # manifest not updated
    archive = tmp_path / "grown.zip"
    archive.write_bytes(zip_of(sorted(grown.items())))
    assert_refused(archive, r"'qa/hull.json' is \d+ bytes in the archive, \d+ in the manifest .changed.; not inflated")


def test_oversize_listed_member_is_refused(tmp_path, files, monkeypatch):
    monkeypatch.setattr("coefpack.pipeline.pack.reader.MAX_MEMBER_BYTES", 1000)
    archive = tmp_path / "p.zip"
    archive.write_bytes(archive_bytes(files))
    for pack in (archive, write_files(tmp_path / "folder", files)):
        with pytest.raises(PackError, match="above the 1000 a pack file may take"):
            load_pack(pack)


def _member_offsets(data: bytes) -> list[tuple[str, int, int]]:
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        out = []
        for info in zf.infolist():
            name_len = int.from_bytes(data[info.header_offset + 26:info.header_offset + 28], "little")
            extra_len = int.from_bytes(data[info.header_offset + 28:info.header_offset + 30], "little")
            start = info.header_offset + 30 + name_len + extra_len
            out.append((info.filename, start, info.compress_size))
        return out


def test_a_flipped_byte_in_any_member_is_a_pack_error(tmp_path, files):
    data = archive_bytes(files)
    for name, start, size in _member_offsets(data):
        bad = bytearray(data)
        bad[start + size // 2] ^= 0x5A
        archive = tmp_path / f"{name.replace('/', '-')}.zip"
        archive.write_bytes(bytes(bad))
        with pytest.raises(PackError):  # BadZipFile (CRC), zlib.error or a manifest mismatch
            load_pack(archive)
    result = run_cli("verify", str(archive))
    assert result.returncode == 1 and len(result.stderr.strip().splitlines()) == 1


def test_a_lying_size_header_is_caught(tmp_path, files):
    """Both size fields of a member claim the manifest's size; its deflate stream holds more."""
    target = "qa/hull.json"
    honest = len(files[target])
    data = bytearray(archive_bytes({**files, target: files[target] + b" " * 100}))
    with zipfile.ZipFile(io.BytesIO(bytes(data))) as zf:
        local = zf.getinfo(target).header_offset
    central = bytes(data).rfind(target.encode()) - 46
    for field in (local + 22, central + 24):  # uncompressed size: local header, central directory
        assert int.from_bytes(data[field:field + 4], "little") == honest + 100
        data[field:field + 4] = honest.to_bytes(4, "little")
    archive = tmp_path / "lying.zip"
    archive.write_bytes(bytes(data))
    assert_refused(archive, "corrupt archive|inflates beyond")


# -- JSON limits ------------------------------------------------------------------------------
@pytest.mark.parametrize("victim", ["pack.json", "manifest.json", "models/hull.json"])
@pytest.mark.parametrize("form", ["folder", "zip"])
def test_deeply_nested_json_is_a_pack_error_not_recursion(tmp_path, files, victim, form):
    tampered = {**files, victim: b"[" * 100_000 + b"]" * 100_000}
    tampered = tampered if victim == "manifest.json" else reseal(tampered)
    pack = write_files(tmp_path / "deep", tampered)
    if form == "zip":
        pack = tmp_path / "deep.zip"
        pack.write_bytes(archive_bytes(tampered))
    with pytest.raises(PackError, match="nested 100000 levels deep"):
        load_pack(pack).hull()  # the model document is read only when asked for
    result = run_cli("verify", str(pack))
    assert result.returncode == 1 and "nested 100000 levels deep" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_json_size_cap(tmp_path, files, monkeypatch):
    monkeypatch.setattr(fmt, "MAX_JSON_BYTES", 100)
    folder = write_files(tmp_path / "p", files)
    with pytest.raises(PackError, match="bytes, above the 100 a JSON document may take"):
        fmt.load_json(files["pack.json"], "pack.json", max_bytes=fmt.MAX_JSON_BYTES)
    assert load_pack(folder).hull()  # the reader's own default is what applies to packs


def test_nan_in_a_model_document_is_refused(tmp_path, files):
    doc = json.loads(files["models/hull.json"])
    text = canonical_json(doc).decode().replace('"lower": [\n', '"lower": [\n  NaN,\n', 1)
    folder = write_files(tmp_path / "nan", reseal({**files, "models/hull.json": text.encode()}))
    with pytest.raises(PackError, match="NaN is not a JSON number"):
        load_pack(folder).hull()


# -- bad documents through the API -------------------------------------------------------------
REPLACEMENTS = [None, "x", [], {}, -1, 1e300, [[[]]], {"a": 1}]
FAMILIES = {"models/hull.json": lambda p: p.hull(),
            "models/foil-daggerboard.json": lambda p: p.foil("daggerboard"),
            "models/aero-upwind.json": lambda p: p.aero("upwind")}


def broken_versions(doc: dict, key: str):
    """``doc`` without ``key``, then with ``key`` set to each of ``REPLACEMENTS``."""
    yield {k: v for k, v in doc.items() if k != key}
    for value in REPLACEMENTS:
        yield {**doc, key: value}


@pytest.mark.parametrize("member", sorted(FAMILIES))
def test_every_broken_key_of_a_model_document_is_a_pack_error(tmp_path, files, member):
    doc = json.loads(files[member])
    tried = broken = 0
    for key in sorted(doc):
        for bad in broken_versions(doc, key):
            tried += 1
            pack = load_pack(write_files(tmp_path / str(tried), reseal({**files, member: canonical_json(bad)})))
            try:
                FAMILIES[member](pack)
            except PackError as exc:
                assert f"model '{member[7:-5].replace('-', '/', 1)}'" in str(exc) or "kind" in str(exc), exc
                broken += 1
    assert broken > len(doc)  # most edits break the document; none escaped as another exception


@pytest.mark.parametrize("key", ["models", "campaign", "boat", "missing", "format_version"])
def test_broken_pack_json_is_a_pack_error(tmp_path, files, key):
    refused = 0
    for i, bad in enumerate(broken_versions(json.loads(files["pack.json"]), key)):
        folder = write_files(tmp_path / str(i), reseal({**files, "pack.json": canonical_json(bad)}))
        try:
            load_pack(folder).hull()
        except (PackError, ModelMissingError):  # an emptied model index is a pack without a hull
            refused += 1
    assert refused >= 1  # the deletion at least; and nothing but a CoefpackError escaped


# -- evaluations ---------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 1e308, -1e308])
@pytest.mark.parametrize("extrapolate", [False, True])
def test_non_finite_or_absurd_inputs_raise_out_of_range(pack_dir, bad, extrapolate):
    pack = load_pack(pack_dir)
    calls = [
        lambda v: pack.hull().resistance_n(v, 0.2, extrapolate=extrapolate),
        lambda v: pack.hull().resistance_n(5.0, v, extrapolate=extrapolate),
        lambda v: pack.hull().resistance_gradient(v, 0.2, extrapolate=extrapolate),
        lambda v: pack.foil("daggerboard").force_areas(u_mps=v, leeway_deg=2.0, pitch_deg=3.0, fly_mm=300.0,
                                                       extrapolate=extrapolate),
        lambda v: pack.foil("daggerboard").force_areas(u_mps=6.0, leeway_deg=2.0, pitch_deg=3.0, fly_mm=v,
                                                       extrapolate=extrapolate),
        lambda v: pack.aero("upwind").coefficients([20.0, v], extrapolate=extrapolate),
        lambda v: pack.aero("upwind").sailed(v, flat=0.8, twist_deg=5.0, extrapolate=extrapolate),
    ]
    for call in calls:
        with pytest.raises(OutOfRangeError):
            call(bad)


def test_extrapolation_within_the_limit_still_evaluates(pack_dir):
    hull = load_pack(pack_dir).hull()
    lo, hi = hull.validity.lower[0], hull.validity.upper[0]
    r = hull.resistance_n([hi + 2 * (hi - lo)], 0.2, extrapolate=True)
    assert np.all(np.isfinite(r)) and r.extrapolated.all()
    with pytest.raises(OutOfRangeError, match="100 widths"):
        hull.resistance_n([hi + 101 * (hi - lo)], 0.2, extrapolate=True)


def test_validity_check_refuses_nan_that_compares_inside():
    box = Validity(("a", "b"), [0.0, 0.0], [1.0, 2.0])
    assert not box.outside(np.array([[np.nan, 1.0]])).any()  # why check() must look first
    with pytest.raises(OutOfRangeError, match=r"a=nan is not a finite number"):
        box.check(np.array([[0.5, 1.0], [np.nan, 1.0]]), extrapolate=True, model="m")
    mask = box.check(np.array([[0.5, 1.0], [1.5, 1.0], [-100.0, 201.9]]), extrapolate=True, model="m")
    assert mask.tolist() == [False, True, True]
    with pytest.raises(OutOfRangeError, match="b=203"):
        box.check(np.array([[0.5, 203.0]]), extrapolate=True, model="m")
    assert numerics.MAX_EXTRAPOLATION == 100.0


def test_a_file_vanishing_mid_read_is_a_pack_error(pack_dir, monkeypatch):
    """What a reader sees when a rebuild swaps the folder between listing and reading it."""
    real = Path.read_bytes

    def vanish(self):
        if self.name == "hull.json" and self.parent.name == "models":
            raise FileNotFoundError(2, "No such file or directory", str(self))
        return real(self)

    monkeypatch.setattr(Path, "read_bytes", vanish)
    with pytest.raises(PackError, match="vanished while the pack was read"):
        load_pack(pack_dir)


def test_a_corrupt_table_resealed_is_a_pack_error(tmp_path, files):
    tampered = {**files, "tables/hull.parquet": files["tables/hull.parquet"][:-40] + b"\0" * 40}
    body = {k: v for k, v in tampered.items() if k != "manifest.json"}
    manifest = json.loads(files["manifest.json"])
    for e in manifest["files"]:  # a tamperer's manifest: right SHA-256 and size, old content hash
        if e["path"] in body:
            e["sha256"], e["bytes"] = fmt.sha256_hex(body[e["path"]]), len(body[e["path"]])
    folder = write_files(tmp_path / "t", {**body, "manifest.json": canonical_json(manifest)})
    with pytest.raises(PackError, match="tables/hull.parquet: not a readable Parquet table"):
        load_pack(folder).table("hull")
    result = run_cli("verify", str(folder))
    assert result.returncode == 1 and "not a readable Parquet table" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_an_unlisted_file_in_a_folder_is_refused_unread(tmp_path, files, monkeypatch):
    folder = write_files(tmp_path / "p", {**files, "tables/zz-huge.parquet": b"\0" * 4096})
    read = []
    real = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda self: read.append(self.name) or real(self))
    with pytest.raises(PackError, match="'tables/zz-huge.parquet' is not in the manifest .extra file.; not read"):
        load_pack(folder)
    assert "zz-huge.parquet" not in read
