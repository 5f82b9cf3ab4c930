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

import json
import zipfile
from pathlib import Path, PurePosixPath
from typing import Mapping

from ..errors import ModelMissingError, PackError
from .format import FORMAT_VERSION, MANIFEST, METADATA, sha256_hex

SUPPORTED_MAJOR = int(FORMAT_VERSION.split(".")[0])


def read_files(path: Path) -> dict[str, bytes]:
    """Every file of a pack folder or ``.zip`` archive by its path inside the pack, not verified."""
    if path.is_dir():
        files = {}
        for p in sorted(path.rglob("*")):
            if p.is_symlink():
                raise PackError(f"{path}: '{p.relative_to(path).as_posix()}' is a link; packs hold plain files")
            if p.is_file():
                files[p.relative_to(path).as_posix()] = p.read_bytes()
        return files
    if path.is_file() and zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as zf:
            files = {}
            for info in zf.infolist():
                if info.is_dir():
                    continue
                name = PurePosixPath(info.filename)
                if name.is_absolute() or ".." in name.parts:
                    raise PackError(f"{path}: archive member '{info.filename}' leaves the pack")
                files[name.as_posix()] = zf.read(info)
            return files
    if not path.exists():
        raise PackError(f"{path}: no such pack (expected a pack folder or a .zip archive)")
    raise PackError(f"{path}: not a pack folder or a .zip archive")


def verify_files(files: Mapping[str, bytes], where: str) -> list[str]:
    """Problems with the manifest of ``files``; empty when the pack is intact."""
    if MANIFEST not in files:
        return [f"{where}: no {MANIFEST}"]
    try:
        manifest = json.loads(files[MANIFEST])
        entries = {e["path"]: e for e in manifest["files"]}
    except (ValueError, KeyError, TypeError):
        return [f"{where}: {MANIFEST} is not a valid manifest"]
    problems = []
    for name in sorted(set(entries) - set(files)):
        problems.append(f"{where}: '{name}' is listed in the manifest but missing")
    for name in sorted(set(files) - set(entries) - {MANIFEST}):
        problems.append(f"{where}: '{name}' is not in the manifest (extra file)")
    for name in sorted(set(entries) & set(files)):
        if sha256_hex(files[name]) != entries[name]["sha256"]:
            problems.append(f"{where}: '{name}' does not match its SHA-256 in the manifest (changed)")
    return problems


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
        self.meta = json.loads(files[METADATA])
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

    def __repr__(self) -> str:
        return (f"Pack({self.campaign!r}, version={self.version!r}, models={len(self._index)}, "
                f"sha256={self.sha256[:12]}...)")

    # -- generic access ------------------------------------------------------
    @property
    def models(self) -> list[str]:
        """Keys of every model in the pack (``aero/upwind``, ``foil/rudder``, ``hull`` ...)."""
        return sorted(self._index)

    @property
    def files(self) -> dict[str, bytes]:
        """Every file of the pack by its path inside it (a copy, so the loaded pack stays as verified)."""
        return dict(self._files)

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
        return json.loads(self._files[self._index[key]["file"]])

    def qa(self, key: str) -> dict:
        """A QA document by key (what the report draws)."""
        entries = {q["key"]: q for q in self.meta["qa"]}
        if key not in entries:
            raise ModelMissingError(f"{self.campaign} pack has no QA document '{key}'")
        return json.loads(self._files[entries[key]["file"]])

    @property
    def qa_keys(self) -> list[str]:
        return sorted(q["key"] for q in self.meta["qa"])

    def table(self, name: str):
        """A validated input table as a pyarrow Table (needs pyarrow)."""
        entries = {t["name"]: t for t in self.meta["tables"]}
        if name not in entries:
            raise ModelMissingError(f"{self.campaign} pack has no table '{name}'; "
                                    f"tables: {', '.join(sorted(entries))}")
        from .tables import read_parquet

        return read_parquet(self._files[entries[name]["file"]])

    def model(self, key: str):
        """The reader object of model ``key``, from its family's row in ``models.FAMILIES`` (cached)."""
        from .models import family_of

        if key not in self._cache:
            self._cache[key] = family_of(key).reader_class().from_dict(self.document(key))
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
    try:
        meta = json.loads(files[METADATA])
        version = str(meta["format_version"])
    except (KeyError, ValueError):
        raise PackError(f"{path}: {METADATA} is missing or not valid JSON") from None
    major = version.split(".")[0]
    if not major.isdigit() or int(major) != SUPPORTED_MAJOR:
        raise PackError(f"{path}: pack format version {version} is not supported by this reader "
                        f"(it reads format {SUPPORTED_MAJOR}.x); use a coefpack that knows format {major}")
    return Pack(files, str(path))
