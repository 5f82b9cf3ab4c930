"""Writing packs: assemble every file in memory, then put them on disk atomically.

Nothing touches the target until the whole pack exists and has been verified
in a temporary sibling folder; the old pack is replaced by two renames, so at
every instant the target is either the complete old pack or the complete new
one, and a failed or interrupted build leaves the previous one intact.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import zipfile
from pathlib import Path

from .format import MANIFEST, METADATA, canonical_json, sha256_hex
from .tables import content_sha256, parquet_bytes, read_parquet


def manifest_for(files: dict[str, bytes]) -> bytes:
    entries = []
    for path in sorted(files):
        entry = {"path": path, "sha256": sha256_hex(files[path]), "bytes": len(files[path])}
        if path.endswith(".parquet"):
            entry["content_sha256"] = content_sha256(read_parquet(files[path]))
        entries.append(entry)
    return canonical_json({"files": entries})


def assemble(metadata: dict, models: dict, qa: dict, tables: dict) -> dict[str, bytes]:
    """All files of a pack, keyed by their path inside it (manifest included).

    Parameters
    ----------
    metadata : dict
        The content of ``pack.json``, without the file index (added here).
    models, qa : dict
        Key -> JSON document, written to the file given by ``entry["file"]``;
        ``models`` values are ``(index_entry, document)`` pairs.
    tables : dict
        File path inside the pack -> DataFrame.
    """
    files: dict[str, bytes] = {}
    for entry, doc in models.values():
        files[entry["file"]] = canonical_json(doc)
    for entry, doc in qa.values():
        files[entry["file"]] = canonical_json(doc)
    for path, frame in tables.items():
        files[path] = parquet_bytes(frame)
    files[METADATA] = canonical_json(metadata)
    files[MANIFEST] = manifest_for(files)
    return files


def write_folder(files: dict[str, bytes], folder: Path) -> None:
    for path, data in sorted(files.items()):
        target = folder / path
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)


def write_atomic(files: dict[str, bytes], target: str | Path, verify=None) -> None:
    """Replace ``target`` by a pack of ``files``, all or nothing.

    ``verify(folder)`` is called on the finished temporary copy before it
    replaces the target (the reader's own check, so a pack that would not load
    is never installed).
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.new-", dir=target.parent))
    try:
        write_folder(files, staging)
        if verify is not None:
            verify(staging)
        old = None
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
            os.rmdir(old)
            os.replace(target, old)
        os.replace(staging, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


# Fixed metadata so that the same files give the same archive bytes.
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def archive_bytes(files: dict[str, bytes]) -> bytes:
    """A deterministic ``.zip`` of the pack (sorted names, fixed dates and modes)."""
    import io

    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zf:
        for path in sorted(files):
            info = zipfile.ZipInfo(path, date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            info.create_system = 3
            zf.writestr(info, files[path], compresslevel=9)
    return buffer.getvalue()
