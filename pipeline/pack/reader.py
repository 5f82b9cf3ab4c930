"""The public pack reader: ``from coefpack import load_pack``.

Needs numpy only (and pyarrow for :meth:`Pack.table`, which the models never
use). Loading verifies the manifest: a pack with a changed, missing or extra
file does not load.

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
"""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path, PurePosixPath
from typing import Mapping

from ..errors import CoefpackError, ModelMissingError, PackError
from .format import (FORMAT_VERSION, MANIFEST, MAX_JSON_BYTES, MAX_MEMBER_BYTES, MAX_PACK_BYTES, METADATA,
                     load_json, sha256_hex)

SUPPORTED_MAJOR = int(FORMAT_VERSION.split(".")[0])


def read_files(path: Path) -> dict[str, bytes]:
    """Every file of a pack folder or ``.zip`` archive by its path inside the pack, not verified."""
    if path.is_dir():
        return _read_folder(path)
    if path.is_file() and zipfile.is_zipfile(path):
        try:
            return _read_zip(path)
        except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError, ValueError) as exc:
            raise PackError(f"{path}: corrupt archive ({exc})") from None
    if not path.exists():
        raise PackError(f"{path}: no such pack (expected a pack folder or a .zip archive)")
    raise PackError(f"{path}: not a pack folder or a .zip archive")


def _read_folder(path: Path) -> dict[str, bytes]:
    before = _identity(path)
    files, total, listed = {}, 0, _folder_listing(path)
    try:
        for p in sorted(path.rglob("*")):
            name = p.relative_to(path).as_posix()
            if p.is_symlink():
                raise PackError(f"{path}: '{name}' is a link; packs hold plain files")
            if p.is_file():
                if listed is not None and name != MANIFEST and name not in listed:
                    raise PackError(f"{path}: '{name}' is not in the manifest (extra file); not read")
                total += _check_size(path, name, p.stat().st_size, total)
                files[name] = p.read_bytes()
    except FileNotFoundError as exc:
        # A rebuild replaced the folder while we listed it: the reader sees the old pack,
        # the new one, or this error, never half of each.
        raise PackError(f"{path}: '{exc.filename}' vanished while the pack was read (replaced by a "
                        "rebuild?); load it again") from None
    except OSError as exc:
        raise PackError(f"{path}: cannot read '{exc.filename}': {exc.strerror}") from None
    if _identity(path) != before:
        # The writer swaps a whole new folder in (pack/writer.py) and then deletes the old one, which a
        # listing begun before the swap may still be reading: its files then seem to be missing.
        raise PackError(f"{path}: replaced while the pack was read (by a rebuild?); load it again")
    return files


def _identity(path: Path) -> tuple[int, int]:
    """The folder at ``path`` (device and inode): a replace puts another one there."""
    try:
        st = path.stat()
    except FileNotFoundError:
        raise PackError(f"{path}: replaced while the pack was read (by a rebuild?); load it again") from None
    return st.st_dev, st.st_ino


def _folder_listing(path: Path) -> set[str] | None:
    """Files the folder's manifest lists, or None when it has no readable one (verify_files says why)."""
    manifest = path / MANIFEST
    try:
        if manifest.stat().st_size > MAX_JSON_BYTES:
            return None
        return set(_listed_sizes(load_json(manifest.read_bytes(), f"{path}: {MANIFEST}"), str(manifest)))
    except (OSError, PackError):
        return None


def _check_size(where: Path, name: str, size: int, total: int) -> int:
    """Refuse a file, before reading it, that no pack holds; return its size."""
    if size > MAX_MEMBER_BYTES:
        raise PackError(f"{where}: '{name}' is {size} bytes, above the {MAX_MEMBER_BYTES} a pack file may take")
    if total + size > MAX_PACK_BYTES:
        raise PackError(f"{where}: more than {MAX_PACK_BYTES} bytes in all, above what a pack may take")
    return size


def _read_zip(path: Path) -> dict[str, bytes]:
    """Members of an archive, each checked against the manifest before it is inflated.

    An unlisted member, or one whose size differs from the manifest's, is
    refused from the archive's directory alone; a listed member is inflated
    with a cap at its listed size, so a lying header cannot inflate more.
    """
    with zipfile.ZipFile(path) as zf:
        infos = {}
        for info in zf.infolist():
            if info.is_dir():
                continue
            name = PurePosixPath(info.filename)
            if name.is_absolute() or ".." in name.parts:
                raise PackError(f"{path}: archive member '{info.filename}' leaves the pack")
            if name.as_posix() in infos:
                raise PackError(f"{path}: archive member '{info.filename}' appears twice")
            infos[name.as_posix()] = info
        if MANIFEST not in infos:
            raise PackError(f"{path}: no {MANIFEST}")
        manifest = _inflate(zf, infos[MANIFEST], MAX_JSON_BYTES, path)
        sizes = _listed_sizes(load_json(manifest, f"{path}: {MANIFEST}"), f"{path}: {MANIFEST}")
        total = len(manifest)
        for name, info in sorted(infos.items()):  # every member checked before any is inflated
            if name == MANIFEST:
                continue
            if name not in sizes:
                raise PackError(f"{path}: '{name}' is not in the manifest (extra file); not inflated")
            if info.file_size != sizes[name]:
                raise PackError(f"{path}: '{name}' is {info.file_size} bytes in the archive, "
                                f"{sizes[name]} in the manifest (changed); not inflated")
            total += _check_size(path, name, sizes[name], total)
        return {MANIFEST: manifest} | {name: _inflate(zf, info, sizes[name], path)
                                       for name, info in sorted(infos.items()) if name != MANIFEST}


def _listed_sizes(manifest, where: str) -> dict[str, int]:
    try:
        sizes = {str(e["path"]): int(e["bytes"]) for e in manifest["files"]}
    except (KeyError, TypeError, ValueError):
        raise PackError(f"{where} is not a valid manifest") from None
    return sizes


def _inflate(zf: zipfile.ZipFile, info: zipfile.ZipInfo, limit: int, where: Path) -> bytes:
    with zf.open(info) as fh:
        data = fh.read(limit + 1)  # reading to the end is what checks the CRC
    if len(data) > limit:
        raise PackError(f"{where}: archive member '{info.filename}' inflates beyond {limit} bytes")
    return data


def verify_files(files: Mapping[str, bytes], where: str) -> list[str]:
    """Problems with the manifest of ``files``; empty when the pack is intact."""
    if MANIFEST not in files:
        return [f"{where}: no {MANIFEST}"]
    try:
        manifest = load_json(files[MANIFEST], f"{where}: {MANIFEST}")
        entries = {e["path"]: e for e in manifest["files"]}
        hashes = {name: str(e["sha256"]) for name, e in entries.items()}
    except PackError as exc:
        return [str(exc)]
    except (KeyError, TypeError):
        return [f"{where}: {MANIFEST} is not a valid manifest"]
    problems = []
    for name in sorted(set(entries) - set(files)):
        problems.append(f"{where}: '{name}' is listed in the manifest but missing")
    for name in sorted(set(files) - set(entries) - {MANIFEST}):
        problems.append(f"{where}: '{name}' is not in the manifest (extra file)")
    for name in sorted(set(entries) & set(files)):
        if sha256_hex(files[name]) != hashes[name]:
            problems.append(f"{where}: '{name}' does not match its SHA-256 in the manifest (changed)")
    return problems


def read_table(data: bytes, where: str):
    """A pack's Parquet table as a pyarrow Table; a corrupt one is a :class:`PackError`."""
    import pyarrow as pa

    from .tables import read_parquet

    try:
        return read_parquet(data)
    except (pa.ArrowException, OSError, ValueError) as exc:  # ArrowInvalid is both a ValueError and Arrow's
        raise PackError(f"{where}: not a readable Parquet table ({exc})") from None


class Pack:
    """A verified coefficient pack.

    Attributes
    ----------
    campaign, title : str
    version : str
        The pack's SemVer version (``0.0.0-unreleased`` for a build).
    format_version : str
    synthetic : bool
        True when the raw data were generated, not measured.
    sha256 : str
        SHA-256 of ``manifest.json``, which covers every file.
    boat : dict
        Rig dimensions and densities (SI) from ``campaign.toml``.
    missing : dict
        Stage -> reason, for every model family the build did not produce.
    """

    def __init__(self, files: Mapping[str, bytes], where: str):
        self._files = dict(files)
        self._where = where
        self.meta = load_json(files[METADATA], f"{where}: {METADATA}")
        self.format_version = self.meta["format_version"]
        self.version = self.meta["pack_version"]
        self.campaign = self.meta["campaign"]["name"]
        self.title = self.meta["campaign"]["title"]
        self.synthetic = bool(self.meta["campaign"]["synthetic"])
        self.boat = dict(self.meta["boat"])
        self.units = dict(self.meta["units"])
        self.provenance = self.meta["provenance"]
        self.missing = {m["stage"]: m["reason"] for m in self.meta["missing"]}
        self.sha256 = sha256_hex(files[MANIFEST])
        self._index = {m["key"]: m for m in self.meta["models"]}
        self._cache: dict[str, object] = {}

    @property
    def files(self) -> Mapping[str, bytes]:
        """Every file of the pack by its path inside it (read-only): what a release or a comparison copies."""
        from types import MappingProxyType

        return MappingProxyType(self._files)

    def __repr__(self) -> str:
        return (f"Pack({self.campaign!r}, version={self.version!r}, models={len(self._index)}, "
                f"sha256={self.sha256[:12]}...)")

    # -- generic access ------------------------------------------------------
    @property
    def models(self) -> list[str]:
        """Keys of every model in the pack (``aero/upwind``, ``foil/rudder``, ``hull`` ...)."""
        return sorted(self._index)

    def entry(self, key: str) -> dict:
        """The ``pack.json`` index entry of model ``key`` (``kind``, ``name``, ``file``, ``validity``)."""
        if key not in self._index:
            self.document(key)  # raises ModelMissingError with the reason
        return dict(self._index[key])

    def document(self, key: str) -> dict:
        """The JSON document of model ``key``."""
        if key not in self._index:
            family = key.split("/")[0]
            reason = self.missing.get(family)
            have = ", ".join(k for k in self.models if k.split("/")[0] == family) or "none"
            why = f" ({reason})" if reason else ""
            raise ModelMissingError(f"{self.campaign} pack has no model '{key}'{why}; "
                                    f"{family} models in this pack: {have}")
        return self._json(self._index[key]["file"])

    def qa(self, key: str) -> dict:
        """A QA document by key (what the report draws)."""
        entries = {q["key"]: q for q in self.meta["qa"]}
        if key not in entries:
            raise ModelMissingError(f"{self.campaign} pack has no QA document '{key}'")
        return self._json(entries[key]["file"])

    def _json(self, name) -> dict:
        if name not in self._files:
            raise PackError(f"{self._where}: {METADATA} names '{name}', which the pack does not hold")
        return load_json(self._files[name], f"{self._where}: {name}")

    @property
    def qa_keys(self) -> list[str]:
        return sorted(q["key"] for q in self.meta["qa"])

    def table(self, name: str):
        """A validated input table as a pyarrow Table (needs pyarrow)."""
        entries = {t["name"]: t for t in self.meta["tables"]}
        if name not in entries:
            raise ModelMissingError(f"{self.campaign} pack has no table '{name}'; "
                                    f"tables: {', '.join(sorted(entries))}")
        return read_table(self._files[entries[name]["file"]], f"{self._where}: {entries[name]['file']}")

    def model(self, key: str):
        """The reader object of model ``key``, from its family's row in ``models.FAMILIES`` (cached).

        The one place a document becomes a reader object: a bad document is a :class:`PackError`.
        """
        from .models import family_of

        if key not in self._cache:
            factory = family_of(key).reader_class().from_dict
            doc = self.document(key)
            try:
                self._cache[key] = factory(doc)
            except CoefpackError:
                raise
            except (ValueError, KeyError, TypeError, IndexError, AttributeError, RecursionError) as exc:
                what = f"{type(exc).__name__}: {exc}" if isinstance(exc, (KeyError, IndexError)) else str(exc)
                raise PackError(f"{self._where}: model '{key}' is not a valid document ({what})") from None
        return self._cache[key]

    # -- the reader contract ----------------------------------------------------
    def aero(self, sail_set: str):
        """Smoothed sail coefficients and the depowering model of one sail set."""
        return self.model(f"aero/{sail_set}")

    def foil(self, name: str):
        """Force-area regression of one foil (seed 000 eq. 18-20)."""
        return self.model(f"foil/{name}")

    def hull(self):
        """Hull resistance surface over speed and buoyancy."""
        return self.model("hull")

    def surface(self, name: str):
        """Response surface of one sweep."""
        return self.model(f"surface/{name}")


def load_pack(path: str | Path) -> Pack:
    """Open a pack folder or ``.zip`` archive and verify it.

    Raises
    ------
    PackError
        When a file is changed, missing or extra, or the format's major version
        is not one this reader knows.
    """
    path = Path(path)
    files = read_files(path)
    problems = verify_files(files, str(path))
    if problems:
        raise PackError("; ".join(problems[:5]) + (f" (+{len(problems) - 5} more)" if len(problems) > 5 else ""))
    if METADATA not in files:
        raise PackError(f"{path}: {METADATA} is missing")
    meta = load_json(files[METADATA], f"{path}: {METADATA}")
    try:
        version = str(meta["format_version"])
    except (KeyError, TypeError):
        raise PackError(f"{path}: {METADATA} has no format_version") from None
    major = version.split(".")[0]
    if not major.isdigit() or int(major) != SUPPORTED_MAJOR:
        raise PackError(f"{path}: pack format version {version} is not supported by this reader "
                        f"(it reads format {SUPPORTED_MAJOR}.x); use a coefpack that knows format {major}")
    try:
        return Pack(files, str(path))
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise PackError(f"{path}: {METADATA} is not a valid pack description ({type(exc).__name__}: {exc})") from None
