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

This module imports no fitting library: the no-op build has to cost about
as much as looking at the files.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
from dataclasses import asdict
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from .cache import StageCache, code_sha256, is_cache_folder, use_digests
from .digests import FileDigests
from .pack.format import MANIFEST, WORK_TAGS, canonical_json, work_prefix
from .reproducibility import cpu_model

#: Libraries whose versions a pack records (and whose change rebuilds it).
PACKAGES = ("numpy", "scipy", "pandas", "pyarrow", "scikit-learn", "cvxpy", "trimesh", "jsonschema")
RECORD_STAGE = "build"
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


def find_record(*, campaign_dir, cache_dir, out_dir=None, stages) -> tuple[Path, dict] | None:
    """``(pack folder, build record)`` when the pack at ``out_dir`` is already this build's output, else None.

    ``out_dir=None`` means the build's default, ``fits/<campaign name>``.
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
    return (out, record) if _pack_matches(out, record["manifest_sha256"]) else None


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
    digests.save()
