"""SHA-256 of files, computed once: size and times first, content only when they differ.

A cached build (``coefpack build`` with nothing changed) must cost little more
than a look at the files, so the digests of raw files and of the project's
source are remembered with the file's ``stat`` (size, mtime, ctime, inode) in
``<cache>/digests.json``. A remembered digest is used only when the file's
stat is unchanged *and* the file was already older than
:data:`RACY_SECONDS` when it was hashed: a file written in the same clock tick
as its hashing could change again without its mtime moving (git's "racy
clean" problem, Documentation/technical/racy-git.txt), so such a file is
hashed again every time until it has aged.

The memo is a speed-up only: a missing, unreadable or foreign ``digests.json``
is ignored, and every value in it is recomputed from the file when in doubt.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import time
from pathlib import Path

MEMO_FILE = "digests.json"
MEMO_VERSION = 1
#: A file modified less than this before it was hashed is hashed again on the next use.
RACY_SECONDS = 2.0
#: A memo larger than this is a runaway; it is dropped, not read.
MAX_MEMO_BYTES = 16 * 2**20


def _stat_key(st: os.stat_result) -> list:
    return [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino]


class FileDigests:
    """Remembered SHA-256 digests (and derived facts such as a module's imports) of files.

    Parameters
    ----------
    folder : path or None
        Where ``digests.json`` is kept (the stage cache folder); ``None`` keeps
        the memo in this process only.
    """

    def __init__(self, folder: str | Path | None = None):
        self.folder = Path(folder) if folder is not None else None
        self._memo: dict[str, dict] = {}
        self._dirty = False
        if self.folder is not None:
            self._memo = _read_memo(self.folder / MEMO_FILE)

    def _entry(self, path: Path) -> tuple[dict, bytes | None]:
        """The memo entry of ``path``, refreshed (and the bytes returned) when the file may have changed."""
        key = str(Path(path).resolve())
        st = os.stat(key)
        entry = self._memo.get(key)
        if (entry is not None and entry.get("stat") == _stat_key(st)
                and st.st_mtime_ns < entry.get("hashed_ns", 0) - RACY_SECONDS * 1e9):
            return entry, None
        data = Path(key).read_bytes()
        entry = {"stat": _stat_key(st), "hashed_ns": time.time_ns(), "sha256": hashlib.sha256(data).hexdigest()}
        self._memo[key] = entry
        self._dirty = True
        return entry, data

    def sha256(self, path: str | Path) -> str:
        """Hex SHA-256 of the file's bytes."""
        return self._entry(Path(path))[0]["sha256"]

    def derived(self, path: str | Path, name: str, compute):
        """``compute(bytes)`` for the file's current content, remembered under ``name`` (a JSON value)."""
        entry, data = self._entry(Path(path))
        if name in entry:
            return entry[name]
        if data is None:
            data = Path(path).read_bytes()
        entry[name] = compute(data)
        self._dirty = True
        return entry[name]

    def save(self) -> None:
        """Write the memo back (atomically; a concurrent build's memo may win, which costs only rehashing)."""
        if self.folder is None or not self._dirty or not self.folder.is_dir():
            return
        doc = json.dumps({"version": MEMO_VERSION, "files": self._memo}, sort_keys=True).encode()
        tmp = None
        try:
            fd, tmp = tempfile.mkstemp(dir=self.folder, prefix=".digests-", suffix=".tmp")
            with os.fdopen(fd, "wb") as fh:
                fh.write(doc)
            os.replace(tmp, self.folder / MEMO_FILE)
            self._dirty = False
        except OSError:  # a read-only cache still builds; the memo is a speed-up only
            if tmp is not None:
                Path(tmp).unlink(missing_ok=True)


def _read_memo(path: Path) -> dict:
    try:
        if path.stat().st_size > MAX_MEMO_BYTES:
            return {}
        doc = json.loads(path.read_bytes())
    except (OSError, ValueError):
        return {}
    if not isinstance(doc, dict) or doc.get("version") != MEMO_VERSION or not isinstance(doc.get("files"), dict):
        return {}
    return {k: v for k, v in doc["files"].items() if isinstance(v, dict)}
