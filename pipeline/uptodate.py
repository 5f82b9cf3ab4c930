"""Whether a pack is already the build of its inputs: the no-op ``coefpack build``.

After a build with a cache, the cache keeps a *build record* under the build's
fingerprint: the digests of the code that builds (``cache.code_sha256``), of
``campaign.toml``, of the installed fitting libraries and of what sets the
last bits of the numbers (CPU model, OpenBLAS core type), together with the
digest of every raw file the build read and of the pack it wrote. The next
``coefpack build`` with the same fingerprint checks the raw files (size and
times first, content when they differ: ``digests.FileDigests``) and the pack
on disk (its manifest and every file it lists, hashed in full). When all
agree, the pack is the one a rebuild would write, so nothing is ingested,
fitted or written.

The record's pack is kept too, as one blob per file (``blobs/<sha256>.blob``,
named by its content's digest and pruned with the cache's entries). When the
fingerprint and the raw files agree but the pack at the target is gone or
differs (a removed ``fits/<campaign>``, another ``--out``), the pack is
restored from its blobs: every blob's digest checked as it is read, written by
the writer's own durable, atomic replace and checked again there, so the
target ends up with the bytes the full build would write, without ingesting or
fitting anything.

This module imports no fitting library: the no-op build has to cost about
as much as looking at the files.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import platform
from dataclasses import asdict
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from .cache import StageCache, code_sha256, configured_max_bytes, is_cache_folder, prune, use_digests
from .digests import FileDigests
from .pack.format import MANIFEST, WORK_TAGS, canonical_json, work_prefix
from .reproducibility import cpu_model

log = logging.getLogger("coefpack.cache")

#: Libraries whose versions a pack records (and whose change rebuilds it).
PACKAGES = ("numpy", "scipy", "pandas", "pyarrow", "scikit-learn", "cvxpy", "trimesh", "jsonschema")
RECORD_STAGE = "build"
BLOB_FOLDER = "blobs"   # the recorded packs' files, by digest (see the module docstring)
CAMPAIGN_FILE = "campaign.toml"


def package_versions() -> dict[str, str]:
    """Installed version of each of :data:`PACKAGES` (``"not installed"`` when absent)."""
    out = {}
    for name in PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def fingerprint(*, campaign_dir: Path, digests: FileDigests, stages) -> str:
    """Digest of everything but the raw data files that decides a build's bytes."""
    doc = {
        "code": code_sha256("coefpack.pipeline.build"),
        "campaign_toml": digests.sha256(Path(campaign_dir) / CAMPAIGN_FILE),
        "packages": package_versions(),
        "python": platform.python_version(),
        # The BLAS kernels follow the CPU unless forced (docs/reproducibility.md).
        "cpu": [platform.machine(), cpu_model(), os.environ.get("OPENBLAS_CORETYPE", "")],
        "stages": sorted(stages),
    }
    return hashlib.sha256(canonical_json(doc)).hexdigest()


def _pack_matches(folder: Path, manifest_sha256: str) -> bool:
    """Whether ``folder`` holds exactly the pack whose manifest has this digest, every file intact,
    and no killed run left the writer's work folders beside it (a full build recovers them)."""
    try:
        prefixes = tuple(work_prefix(folder.name, tag) for tag in WORK_TAGS)
        if any(p.name.startswith(prefixes) for p in folder.parent.iterdir()):
            return False
    except OSError:
        return False
    return _files_match(folder, manifest_sha256)


def _files_match(folder: Path, manifest_sha256: str) -> bool:
    """Whether ``folder`` holds exactly the files of the manifest with this digest, each intact."""
    try:
        data = (folder / MANIFEST).read_bytes()
        if hashlib.sha256(data).hexdigest() != manifest_sha256:
            return False
        listed = {f["path"]: f["sha256"] for f in json.loads(data)["files"]}
        present = {p.relative_to(folder).as_posix() for p in folder.rglob("*") if not p.is_dir()}
        if present != set(listed) | {MANIFEST}:
            return False
        return all(hashlib.sha256((folder / rel).read_bytes()).hexdigest() == sha for rel, sha in listed.items())
    except (OSError, ValueError, KeyError, TypeError):
        return False


def open_digests(cache_dir) -> FileDigests:
    """The cache folder's file digests, also used from now on to hash this process's code.

    The memo is kept only in a folder the cache itself made (its ``CACHEDIR.TAG``): a
    ``--cache`` pointed anywhere else is refused by the build, and must find nothing written.
    """
    kept = cache_dir is not None and is_cache_folder(Path(cache_dir))
    digests = FileDigests(cache_dir if kept else None)
    use_digests(digests)
    return digests


def find_record(*, campaign_dir, cache_dir, out_dir=None, stages) -> tuple[Path, dict, bool] | None:
    """``(pack folder, build record, current)`` when the cache holds the record of this build, else None.

    ``current`` says whether the pack at ``out_dir`` is already the build's
    output; if not, :func:`restore_pack` can put it there. ``out_dir=None``
    means the build's default, ``fits/<campaign name>``.
    """
    if cache_dir is None or not is_cache_folder(Path(cache_dir)):
        return None
    campaign_dir = Path(campaign_dir)
    digests = open_digests(cache_dir)
    try:
        key = fingerprint(campaign_dir=campaign_dir, digests=digests, stages=stages)
        record = StageCache(cache_dir).get(RECORD_STAGE, key)
        if record is None:
            return None
        if any(digests.sha256(campaign_dir / rel) != sha for rel, sha in record["raw_files"].items()):
            return None
    except OSError:  # a raw file gone or unreadable: the full build names it properly
        return None
    finally:
        digests.save()
    out = Path("fits") / record["campaign"] if out_dir is None else Path(out_dir)
    return out, record, _pack_matches(out, record["manifest_sha256"])


def restore_pack(*, out: Path, record: dict, cache_dir) -> bool:
    """Write the pack of ``record`` at ``out`` from its blobs; False (nothing written) when one is
    missing or not what its name says. The caller has checked the target (``pipeline/outputs.py``)."""
    from .pack.writer import write_atomic  # the durable replace; it imports no fitting library

    blobs = Path(cache_dir) / BLOB_FOLDER
    manifest_sha256 = record["manifest_sha256"]
    manifest = _read_blob(blobs, manifest_sha256)
    try:
        listed = {f["path"]: f["sha256"] for f in json.loads(manifest)["files"]} if manifest else None
    except (ValueError, KeyError, TypeError):
        listed = None
    if not listed:
        return False
    files = {MANIFEST: manifest}
    for rel, sha in listed.items():
        if (data := _read_blob(blobs, sha)) is None:
            return False
        files[rel] = data
    write_atomic(files, out, verify=lambda staging: _check_restored(staging, manifest_sha256))
    return True


def _check_restored(folder: Path, manifest_sha256: str) -> None:
    if not _files_match(folder, manifest_sha256):   # a disk that did not keep what was written
        raise OSError(f"{folder}: the restored pack does not read back as written")


def _holds(path: Path, data: bytes) -> bool:
    try:
        return path.read_bytes() == data
    except OSError:
        return False


def _read_blob(folder: Path, sha256: str) -> bytes | None:
    """The blob of this digest, or None when absent, unreadable or not what its name says."""
    path = folder / f"{sha256}.blob"
    try:
        data = path.read_bytes()
        os.utime(path)   # least recently used, as the cache's entries
    except OSError:
        return None
    return data if hashlib.sha256(data).hexdigest() == sha256 else None


def _keep_blobs(cache_dir, out: Path, files: dict[str, bytes]) -> None:
    """Keep every file of the pack just written at ``out`` (``files``: its bytes, manifest included)
    in the cache's blobs, then hold the cache to its size cap."""
    folder = Path(cache_dir) / BLOB_FOLDER
    try:
        folder.mkdir(exist_ok=True)
        for data in files.values():
            path = folder / f"{hashlib.sha256(data).hexdigest()}.blob"
            if not _holds(path, data):   # absent, or rotted since it was kept
                tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
                tmp.write_bytes(data)
                os.replace(tmp, path)   # whole or absent, never a truncated blob
        prune(cache_dir, max_bytes=configured_max_bytes())
    except OSError as exc:  # a full or read-only cache: no restore later
        log.warning("%s: the pack is not kept in the cache (%s); a removed pack will be rebuilt", out, exc)


def save_record(*, campaign_dir, cache_dir, out: Path, stages, result) -> None:
    """Remember that ``out`` is the build of ``campaign_dir`` (``result``: the ``BuildResult`` written)."""
    if cache_dir is None:
        return
    digests = open_digests(cache_dir)
    key = fingerprint(campaign_dir=Path(campaign_dir), digests=digests, stages=stages)
    record = {
        "campaign": result.campaign.config.name,
        "raw_files": result.campaign.raw_sha256,
        "manifest_sha256": hashlib.sha256((Path(out) / MANIFEST).read_bytes()).hexdigest(),
        "outputs": len(result.outputs),
        "gates": result.gates,
        "missing": result.missing,
        "exclusions": [asdict(m) for m in result.campaign.exclusions],
    }
    StageCache(cache_dir).put(RECORD_STAGE, key, record)
    if is_cache_folder(Path(cache_dir)):
        _keep_blobs(cache_dir, Path(out), result.files)
    digests.save()
