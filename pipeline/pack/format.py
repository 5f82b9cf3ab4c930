"""Pack format version 1: file names, canonical JSON and the manifest.

Shared by the writer and the reader; standard library only.

A pack is a folder (or a ``.zip`` archive of it)::

    pack.json          metadata, provenance, index of models and QA documents
    manifest.json      every other file with its SHA-256 and size
    models/*.json      one document per fitted model (numbers only)
    qa/*.json          what the QA report draws
    tables/*.parquet   the validated input tables in canonical units

The pack's own identity, ``pack.sha256``, is the SHA-256 of ``manifest.json``:
it covers every byte of every file.
"""

from __future__ import annotations

import hashlib
import json
import re
from typing import Any

FORMAT_VERSION = "1.0"
MANIFEST = "manifest.json"
METADATA = "pack.json"
UNRELEASED_VERSION = "0.0.0-unreleased"
SEMVER = re.compile(r"^(0|[1-9]\d*)\.(0|[1-9]\d*)\.(0|[1-9]\d*)(-[0-9A-Za-z.-]+)?$")


def canonical_json(doc: Any) -> bytes:
    """Deterministic JSON: sorted keys, no NaN or infinity, trailing newline.

    Floats are written with ``repr`` (shortest round-trip), so a value read
    back is bit-identical to the value written.
    """
    return (json.dumps(doc, sort_keys=True, indent=1, allow_nan=False, ensure_ascii=False)
            + "\n").encode("utf-8")


def sha256_hex(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def model_file(key: str) -> str:
    """``"aero/upwind"`` -> ``"models/aero-upwind.json"``."""
    return f"models/{key.replace('/', '-')}.json"


def qa_file(key: str) -> str:
    return f"qa/{key.replace('/', '-')}.json"


def parse_semver(version: str) -> tuple[int, int, int]:
    match = SEMVER.match(version)
    if not match:
        raise ValueError(f"'{version}' is not a SemVer version X.Y.Z")
    return int(match.group(1)), int(match.group(2)), int(match.group(3))
