"""Content-addressed cache of stage outputs.

A stage's output is stored under a key made from the content of its inputs,
its settings and the source code it runs (the stage module and every module of
this project it imports, found by reading their import statements), so a
change reruns exactly the stages that depend on it. Entries are pure JSON; the
build records also keep their packs' files as blobs (``pipeline/uptodate.py``).

Every entry carries the SHA-256 of its content and its own key, both checked on
read: a rotted or hand-edited entry is refitted and replaced, never used. An
entry larger than :data:`MAX_ENTRY_BYTES` is not cached at all, and the folder
is kept under a size cap by removing the least recently used entries
(:func:`prune`, ``coefpack cache prune``). The folder is marked with a
``CACHEDIR.TAG`` (https://bford.info/cachedir/), and pruning touches only
folders that carry it and only files named like entries: it never removes
what a cache did not write.
"""

from __future__ import annotations

import ast
import hashlib
import json
import logging
import os
import re
import tempfile
import time
from dataclasses import dataclass
from functools import lru_cache
from importlib.util import find_spec
from pathlib import Path

from .digests import FileDigests
from .errors import CoefpackError
from .pack.format import canonical_json

log = logging.getLogger("coefpack.cache")

#: Largest entry written or read. The demo's largest entry (a five-input sweep
#: with its QA) is about 1.3 MB; an entry 50 times that means a runaway input
#: (a 200 MB CSV once left a 1.4 GB entry), and caching it would only fill the disk.
MAX_ENTRY_BYTES = 64 * 2**20
#: Default size cap of the whole cache folder, kept by least-recently-used pruning;
#: a build takes ``COEFPACK_CACHE_MAX_MB`` from the environment when it is set.
DEFAULT_MAX_BYTES = 512 * 2**20
MAX_MB_VARIABLE = "COEFPACK_CACHE_MAX_MB"
CACHEDIR_TAG = "CACHEDIR.TAG"
TAG_SIGNATURE = "Signature: 8a477f597d28d172789f06886806bc55"  # fixed by the cachedir spec
#: Files pruning may remove: entries, and the blobs of the packs the build records keep (pipeline/uptodate.py).
ENTRY_NAME = re.compile(r"^[0-9a-f]{64}\.(json|blob)$")
#: A temporary file older than this is the leftover of a killed write, not one in progress.
STALE_TMP_SECONDS = 3600.0


@lru_cache(maxsize=None)
def _locate(name: str) -> tuple[str | None, tuple[str, ...]]:
    """(source file, package folders) of module ``name``, found without executing any project module.

    ``importlib.util.find_spec`` imports a submodule's parents, and the stage
    packages' parents pull in the fitting libraries: a cached build would pay
    seconds to hash code it never runs. So only the top-level packages
    (``coefpack``, ``coefpack.pipeline`` ...: the editable install's mapping)
    go through ``find_spec``; below them modules are looked up in their
    parent's folders as the path finder would.
    """
    parent, _, last = name.rpartition(".")
    if parent.count(".") == 0:
        try:
            spec = find_spec(name)
        except (ImportError, ValueError):
            return None, ()
        if spec is None:
            return None, ()
        origin = spec.origin if spec.origin and spec.origin.endswith(".py") else None
        return origin, tuple(spec.submodule_search_locations or ())
    _, folders = _locate(parent)
    for folder in folders:
        package = Path(folder) / last
        if (package / "__init__.py").is_file():
            return str(package / "__init__.py"), (str(package),)
        if (Path(folder) / f"{last}.py").is_file():
            return str(Path(folder) / f"{last}.py"), ()
    return None, ()


def _module_file(name: str) -> Path | None:
    origin = _locate(name)[0]
    return Path(origin) if origin else None


def _imported_names(source: bytes) -> list:
    """Every module name an import statement of ``source`` may refer to, as written (levels kept)."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update((0, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            prefix = node.module or ""
            found.add((node.level, prefix))
            found.update((node.level, f"{prefix}.{a.name}" if prefix else a.name) for a in node.names)
    return sorted(found)


def _imports(module: str, path: Path, digests: FileDigests | None = None) -> set[str]:
    """Project modules imported by ``module`` (absolute or relative imports)."""
    names = (digests or DIGESTS).derived(path, "imports", _imported_names)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for level, name in names:
        if level:
            base = package.split(".")
            base = base[: len(base) - level + 1]
            name = ".".join(base + ([name] if name else []))
        found.add(name)
    return {m for m in found if m.startswith("coefpack")}


#: Digests of the project's source, shared by every code hash of this process; a build
#: points it at its cache folder (``use_digests``) so the next build skips unchanged files.
DIGESTS = FileDigests()


def use_digests(digests: FileDigests) -> None:
    """Hash code through ``digests`` from now on (the build's memo, kept in its cache folder)."""
    global DIGESTS
    DIGESTS = digests
    code_sha256.cache_clear()


@lru_cache(maxsize=None)
def code_sha256(module: str) -> str:
    """SHA-256 over the names and source digests of ``module`` and every project module it imports."""
    seen: dict[str, Path] = {}
    todo = [module]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        path = _module_file(name)
        if path is None:
            continue
        seen[name] = path
        todo.extend(_imports(name, path))
    h = hashlib.sha256()
    for name in sorted(seen):
        h.update(name.encode() + b"\x00" + DIGESTS.sha256(seen[name]).encode() + b"\x00")
    return h.hexdigest()


def stage_key(stage: str, module: str, inputs: dict, settings: dict) -> str:
    doc = {"stage": stage, "code": code_sha256(module), "inputs": inputs, "settings": settings}
    return hashlib.sha256(canonical_json(doc)).hexdigest()


class StageCache:
    """Checksummed JSON entries under ``folder/<stage>/<key>.json``; ``folder=None`` disables caching.

    Parameters
    ----------
    folder : path or None
    max_bytes : int, optional
        Size cap of the folder: after each write the least recently used
        entries beyond it are removed. Default ``COEFPACK_CACHE_MAX_MB``
        (MiB) if set, else :data:`DEFAULT_MAX_BYTES`.
    max_entry_bytes : int
        An entry larger than this is neither written nor read.
    """

    def __init__(self, folder: str | Path | None, *, max_bytes: int | None = None,
                 max_entry_bytes: int = MAX_ENTRY_BYTES):
        self.folder = Path(folder) if folder is not None else None
        self.max_bytes = configured_max_bytes() if max_bytes is None else int(max_bytes)
        self.max_entry_bytes = int(max_entry_bytes)
        self.hits: list[str] = []
        self.misses: list[str] = []
        self.rejected: list[str] = []   # entries found bad on read (refitted)

    def get(self, stage: str, key: str):
        """The cached document, or None when absent or bad (a bad entry is logged and refitted)."""
        if self.folder is None:
            return None
        path = self.folder / stage / f"{key}.json"
        try:
            doc = _read_entry(path, key=key, max_bytes=self.max_entry_bytes)
        except FileNotFoundError:
            self.misses.append(stage)
            return None
        except (OSError, _BadEntry) as exc:
            log.warning("cache entry %s is not usable (%s); refitting %s", path, exc, stage)
            self.rejected.append(stage)
            self.misses.append(stage)
            return None
        _touch(path)  # least recently *used*, not written
        self.hits.append(stage)
        return doc

    def put(self, stage: str, key: str, doc) -> None:
        if self.folder is None:
            return
        content = canonical_json(doc)
        data = canonical_json({"key": key, "content_sha256": hashlib.sha256(content).hexdigest(), "doc": doc})
        if len(data) > self.max_entry_bytes:
            log.warning("%s: not cached: the entry would be %.1f MB, above the %.1f MB an entry may take",
                        stage, len(data) / 2**20, self.max_entry_bytes / 2**20)
            return
        try:
            self._write(stage, key, data)
        except OSError as exc:  # a full or read-only cache costs a refit next time, never the build
            log.warning("%s: not cached: %s", stage, exc)

    def _write(self, stage: str, key: str, data: bytes) -> None:
        folder = self.folder / stage
        folder.mkdir(parents=True, exist_ok=True)
        _write_tag(self.folder)
        # Write-then-rename: a crash never leaves a truncated entry behind.
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            os.replace(tmp, folder / f"{key}.json")
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        if is_cache_folder(self.folder):  # its tag removed under us: skip pruning rather than fail the build
            prune(self.folder, max_bytes=self.max_bytes)


def configured_max_bytes() -> int:
    """The cache's size cap: ``COEFPACK_CACHE_MAX_MB`` (MiB) when set, else the default."""
    text = os.environ.get(MAX_MB_VARIABLE)
    if text is None:
        return DEFAULT_MAX_BYTES
    try:
        mb = float(text)
    except ValueError:
        mb = float("nan")
    if not 0 <= mb <= 1e9:  # also refuses nan and inf
        raise CoefpackError(f"{MAX_MB_VARIABLE}={text!r}: expected a size in MiB between 0 and 1e9")
    return int(mb * 2**20)


class _BadEntry(Exception):
    """A cache entry that fails its checks (internal: the caller refits)."""


def _read_entry(path: Path, *, key: str, max_bytes: int):
    size = path.stat().st_size
    if size > max_bytes:
        raise _BadEntry(f"{size} bytes, above the {max_bytes} an entry may take")
    try:
        entry = json.loads(path.read_bytes())
        doc, stored, stored_key = entry["doc"], entry["content_sha256"], entry["key"]
    except (ValueError, KeyError, TypeError, RecursionError):
        raise _BadEntry("not a checksummed cache entry") from None
    if stored_key != key:
        raise _BadEntry(f"it holds key {str(stored_key)[:12]}..., not its file name's")
    try:
        actual = hashlib.sha256(canonical_json(doc)).hexdigest()
    except (ValueError, RecursionError):
        raise _BadEntry("content is not canonical JSON") from None
    if actual != stored:
        raise _BadEntry("content does not match its SHA-256")
    return doc


def _touch(path: Path) -> None:
    try:
        os.utime(path)
    except OSError:  # a read-only cache still serves hits; it just ages by write time
        pass


def _write_tag(folder: Path) -> None:
    tag = folder / CACHEDIR_TAG
    if not tag.exists():
        tag.write_text(f"{TAG_SIGNATURE}\n# coefpack stage cache: safe to delete; "
                       "'coefpack cache prune' keeps it small.\n", encoding="utf-8")


def is_cache_folder(folder: Path) -> bool:
    try:
        return (folder / CACHEDIR_TAG).read_text(encoding="utf-8").startswith(TAG_SIGNATURE)
    except (OSError, UnicodeDecodeError):
        return False


@dataclass(frozen=True)
class PruneResult:
    kept: int
    kept_bytes: int
    removed: int
    removed_bytes: int


def prune(folder: str | Path, *, max_bytes: int, now: float | None = None) -> PruneResult:
    """Remove least recently used entries of a cache folder until it holds at most ``max_bytes``.

    Only files named like entries (``<stage>/<64 hex>.json``) and temporary
    files of killed writes (``<stage>/*.tmp`` older than an hour) are removed,
    and only in a folder marked with the cache's ``CACHEDIR.TAG``.

    Raises
    ------
    CoefpackError
        When ``folder`` is not a coefpack cache folder.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise CoefpackError(f"{folder}: no such cache folder; nothing removed")
    if not is_cache_folder(folder):
        raise CoefpackError(f"{folder}: not a coefpack cache folder (no {CACHEDIR_TAG} written by "
                            "coefpack); nothing removed")
    now = time.time() if now is None else now
    entries, removed, removed_bytes = [], 0, 0
    for stage in sorted(p for p in folder.iterdir() if p.is_dir() and not p.is_symlink()):
        for path in sorted(stage.iterdir()):
            try:
                st = path.lstat()
            except FileNotFoundError:  # removed by a concurrent prune
                continue
            if not path.is_file() or path.is_symlink():
                continue
            if ENTRY_NAME.match(path.name):
                entries.append((st.st_mtime, path.as_posix(), st.st_size, path))
            elif path.suffix == ".tmp" and now - st.st_mtime > STALE_TMP_SECONDS:
                path.unlink(missing_ok=True)
                removed, removed_bytes = removed + 1, removed_bytes + st.st_size
    # Newest use first; the path breaks ties so the result never depends on listing order.
    entries.sort(key=lambda e: (-e[0], e[1]))
    kept = kept_bytes = 0
    for _, _, size, path in entries:
        if kept_bytes + size <= max_bytes:
            kept, kept_bytes = kept + 1, kept_bytes + size
        else:
            path.unlink(missing_ok=True)
            removed, removed_bytes = removed + 1, removed_bytes + size
    return PruneResult(kept, kept_bytes, removed, removed_bytes)
