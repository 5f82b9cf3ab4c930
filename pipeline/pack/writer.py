"""Writing packs: assemble every file in memory, then put them on disk durably and atomically.

Nothing touches the target until the whole pack exists, has been verified and
is on disk (every file and folder fsynced) in a hidden sibling folder
``.NAME.new-*``. The replace then runs under a lock per output path (an
``fcntl.flock`` on the sibling ``.NAME.lock``), so two writers of one path
take turns:

* where Linux offers it, ``renameat2(RENAME_EXCHANGE)`` swaps the new folder
  and the old one in one step: a reader sees the complete old pack or the
  complete new one, never nothing;
* elsewhere two renames (target -> ``.NAME.old-*``, new -> target); a process
  killed between them leaves no pack at the target for a moment, and the next
  write to that path (or :func:`recover`) renames the old pack back first.

Leftovers of killed runs (``.NAME.new-*``, ``.NAME.old-*``) are removed by the
next write to the same path. Files are created ``0666`` and folders ``0777``
less the user's umask (``0644``/``0755`` with the usual ``022``), not the
private modes of ``mkstemp``/``mkdtemp``. docs/reproducibility.md says what
was measured.
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import os
import shutil
import tempfile
import time
import zipfile
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path

from coefpack.units import UNITS, split_unit

from ..errors import CoefpackError
from .format import (FORMAT_VERSION, MANIFEST, METADATA, UNRELEASED_VERSION, canonical_json, model_file, qa_file,
                     sha256_hex, work_prefix)

LOCK_WAIT_S = 60.0   # a second writer waits this long for the first, then refuses
_RENAME_EXCHANGE = 2  # linux/fs.h
_AT_FDCWD = -100


def manifest_for(files: dict[str, bytes]) -> bytes:
    from .tables import content_sha256, read_parquet  # here: installing a pack needs no pyarrow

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
    from . import conformance
    from .tables import parquet_bytes

    files: dict[str, bytes] = {}
    for entry, doc in models.values():
        files[entry["file"]] = canonical_json(doc)
    for path, doc in conformance.vector_files(models).items():  # what another reader tests itself against
        files[path] = canonical_json(doc)
    for entry, doc in qa.values():
        files[entry["file"]] = canonical_json(doc)
    for path, frame in tables.items():
        files[path] = parquet_bytes(frame)
    files[METADATA] = canonical_json(metadata)
    files[MANIFEST] = manifest_for(files)
    return files


def _input_tables(campaign) -> tuple[dict, list]:
    """The validated input tables (path in the pack -> DataFrame with ``source_line``) and their index."""
    named = [(f"windtunnel-{Path(t.path).stem}", t) for t in campaign.windtunnel]
    named += [(f"foil-{name}", t) for name, t in campaign.foils.items()]
    named += [("hull", campaign.hull)] if campaign.hull is not None else []
    named += [(f"sweep-{name}", t) for name, t in campaign.sweeps.items()]
    tables, index = {}, []
    for name, table in named:
        frame = table.frame.copy()
        frame.insert(0, "source_line", table.lines.astype("int64"))
        path = f"tables/{name}.parquet"
        tables[path] = frame
        index.append({"name": name, "file": path, "source": table.path, "rows": int(len(frame))})
    return tables, index


def pack_files(*, campaign, outputs: dict, missing: list, gates: list, provenance: dict) -> dict[str, bytes]:
    """Every file of a pack from a build: the layout of ``pack.json`` lives here.

    Parameters
    ----------
    campaign : records.Campaign
        The validated campaign (configuration, input tables, exclusions).
    outputs : dict
        Stage label -> :class:`~coefpack.pipeline.records.StageOutput`.
    missing : list of dict
        ``{"stage", "reason"}`` of every stage that did not run.
    gates : list of dict
        QA gate verdicts (``pipeline/qa.py``).
    provenance : dict
        Raw-file hashes, code hash, package versions, platform, settings.
    """
    cfg = campaign.config
    models, qa = {}, {}
    for out in outputs.values():
        for key, doc in out.models.items():
            entry = {"key": key, "kind": doc["kind"], "name": doc.get("name", key), "file": model_file(key),
                     "validity": doc.get("validity")}
            models[key] = (entry, doc)
        for key, doc in out.qa.items():
            qa[key] = ({"key": key, "file": qa_file(key)}, doc)
    tables, table_index = _input_tables(campaign)
    units = {}
    for frame in tables.values():
        for column in frame.columns:
            _, suffix = split_unit(column)
            if suffix in UNITS:
                units[column] = UNITS[suffix].symbol
    for _, doc in models.values():
        units.update(doc.get("units", {}))
    metadata = {
        "format_version": FORMAT_VERSION,
        "pack_version": UNRELEASED_VERSION,
        "campaign": {"name": cfg.name, "title": cfg.title, "synthetic": cfg.synthetic},
        "boat": cfg.boat.to_pack_dict(),
        "units": dict(sorted(units.items())),
        "models": [models[k][0] for k in sorted(models)],
        "qa": [qa[k][0] for k in sorted(qa)],
        "tables": sorted(table_index, key=lambda t: t["name"]),
        "missing": sorted(missing, key=lambda m: m["stage"]),
        "exclusions": [asdict(e) for e in campaign.exclusions],
        "gates": gates,
        "notes": sorted(n for out in outputs.values() for n in out.notes),
        "provenance": provenance,
    }
    return assemble(metadata, models, qa, tables)


def write_folder(files: dict[str, bytes], folder: Path) -> None:
    """Write ``files`` below ``folder`` with the umask's modes, each file and folder fsynced."""
    folders = {folder}
    for path, data in sorted(files.items()):
        target = folder / path
        target.parent.mkdir(parents=True, exist_ok=True)
        folders.update(p for p in target.parents if p == folder or folder in p.parents)
        fd = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, file_mode())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    for d in sorted(folders, key=lambda p: -len(p.parts)):  # deepest first: each holds its entries
        os.chmod(d, folder_mode())
        fsync_folder(d)


def fsync_folder(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def output_lock(target: Path, wait_s: float = LOCK_WAIT_S):
    """Hold the lock of output path ``target`` (``flock`` on the sibling ``.NAME.lock``).

    A second writer polls for ``wait_s`` seconds, then refuses with one line. The holder removes
    the lock file before releasing it, so a waiter that locked the removed file checks that its
    file is still the one at the path and otherwise starts again on the new one.
    """
    lock_path = target.parent / f".{target.name}.lock"
    deadline = time.monotonic() + wait_s
    while True:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, file_mode())
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            if time.monotonic() >= deadline:
                raise CoefpackError(f"{target}: another coefpack process is writing it (lock {lock_path} "
                                    f"held for {wait_s:g} s); try again when it is done") from None
            time.sleep(0.05)
            continue
        try:
            current = os.stat(lock_path).st_ino
        except FileNotFoundError:
            current = None
        if current == os.fstat(fd).st_ino:
            break
        os.close(fd)  # we locked a file its holder had just removed
    try:
        yield
    finally:
        os.unlink(lock_path)
        os.close(fd)  # closing releases the flock


def _siblings(target: Path, tag: str) -> list[Path]:
    prefix = work_prefix(target.name, tag)
    return sorted((p for p in target.parent.iterdir() if p.name.startswith(prefix)),
                  key=lambda p: p.stat().st_mtime_ns)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def recover(target: Path) -> None:
    """Undo a replace killed between its two renames, and remove the leftovers of killed runs.

    Call with the lock held. When ``target`` is missing, the newest ``.NAME.old-*`` is the last
    complete pack that was there (it got its name by a rename of the target) and is renamed back.
    """
    target = Path(target)
    olds = _siblings(target, "old")
    if olds and not (target.exists() or target.is_symlink()):
        os.rename(olds.pop(), target)
        fsync_folder(target.parent)
    for leftover in olds + _siblings(target, "new"):
        _remove(leftover)


def _libc_renameat2():
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


_renameat2 = _libc_renameat2()


def exchange(a: Path, b: Path) -> bool:
    """Swap ``a`` and ``b`` in one step (Linux ``renameat2(RENAME_EXCHANGE)``); False where unsupported."""
    if _renameat2 is None:
        return False
    if _renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP):
        return False  # kernel or file system without exchange: the caller renames twice
    raise OSError(err, os.strerror(err), str(b))


def install(staging: Path, target: Path) -> None:
    """Put the finished ``staging`` (file or folder) at ``target``; call with the lock held."""
    if not (target.exists() or target.is_symlink()):
        os.rename(staging, target)
    elif exchange(staging, target):
        _remove(staging)  # now the old one
    else:
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
        os.rmdir(old)
        os.rename(target, old)
        os.rename(staging, target)
        fsync_folder(target.parent)
        _remove(old)
    fsync_folder(target.parent)


def write_atomic(files: dict[str, bytes], target: str | Path, verify=None, lock_wait_s: float = LOCK_WAIT_S) -> None:
    """Replace the folder ``target`` by one holding ``files``, all or nothing, durably.

    ``verify(folder)`` is called on the finished temporary copy before it
    replaces the target (the reader's own check, so a pack that would not load
    is never installed). The caller has checked the target (``coefpack.pipeline.outputs``).
    A second writer of the same path waits ``lock_wait_s`` seconds for the lock, then refuses.
    """
    _replace(Path(target), lambda staging: write_folder(files, staging), verify, lock_wait_s, folder=True)


def write_file_atomic(data: bytes, target: str | Path, verify=None, lock_wait_s: float = LOCK_WAIT_S) -> None:
    """Replace the file ``target`` by ``data``, all or nothing, durably (the lock and leftovers as folders)."""
    def write(staging: Path) -> None:
        with open(staging, "wb") as f:
            f.write(data)
            f.flush()
            os.fchmod(f.fileno(), file_mode())
            os.fsync(f.fileno())
    _replace(Path(target), write, verify, lock_wait_s, folder=False)


def _replace(target: Path, write, verify, lock_wait_s: float, *, folder: bool) -> None:
    """Under the lock: recover, ``write(staging)`` beside the target, ``verify(staging)``, install."""
    with output_lock(target, wait_s=lock_wait_s):
        recover(target)
        prefix = f".{target.name}.new-"
        if folder:
            staging = Path(tempfile.mkdtemp(prefix=prefix, dir=target.parent))
        else:
            fd, name = tempfile.mkstemp(prefix=prefix, dir=target.parent)
            os.close(fd)
            staging = Path(name)
        try:
            write(staging)
            if verify is not None:
                verify(staging)
            install(staging, target)
        except BaseException:
            _remove(staging)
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


# Files and folders get the modes the user's umask allows (0644 and 0755 under 022), as
# every other tool's output does, never the 0600 of mkstemp.
def umask() -> int:
    """The process's file-creation mask (read without changing it for more than an instant)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def file_mode() -> int:
    """Mode of a new file of a pack under the process's umask."""
    return 0o666 & ~umask()


def folder_mode() -> int:
    """Mode of a new folder of a pack under the process's umask."""
    return 0o777 & ~umask()
