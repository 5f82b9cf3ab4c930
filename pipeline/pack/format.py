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
from itertools import accumulate
from typing import Any

from ..errors import PackError
from . import canonical

FORMAT_VERSION = "1.0"
MANIFEST = "manifest.json"
METADATA = "pack.json"
UNRELEASED_VERSION = "0.0.0-unreleased"
#: Limits of what a reader accepts, far above any real pack (the demo's largest
#: file is 0.9 MB, its deepest document nests 8 levels) and far below what would
#: exhaust memory or the interpreter's stack.
MAX_JSON_BYTES = 64 * 2**20
MAX_JSON_DEPTH = 64
MAX_MEMBER_BYTES = 512 * 2**20   # one file of a pack (a Parquet table may be large)
MAX_PACK_BYTES = 2 * 2**30       # all files of a pack together
SEMVER = re.compile(r"^(0|[1-9]\d*)\.(0|[1-9]\d*)\.(0|[1-9]\d*)(-[0-9A-Za-z.-]+)?$")


def canonical_json(doc: Any) -> bytes:
    """Deterministic JSON: sorted keys, no NaN or infinity, trailing newline.

    Floats are written with ``repr`` (shortest round-trip), so a value read
    back is bit-identical to the value written. The text is
    ``json.dumps(doc, sort_keys=True, indent=1, allow_nan=False, ensure_ascii=False)``,
    written by :func:`.canonical.dumps` (the same text, 1.7-2 times faster).
    """
    return (canonical.dumps(doc) + "\n").encode("utf-8")


_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"')
_NOT_BRACKET = re.compile(rb"[^\[\]{}]+")
_DEPTH_STEP = {ord("["): 1, ord("{"): 1, ord("]"): -1, ord("}"): -1}


def json_depth(data: bytes) -> int:
    """Deepest nesting of arrays and objects in a JSON text (brackets inside strings ignored)."""
    brackets = _NOT_BRACKET.sub(b"", _JSON_STRING.sub(b'""', data))
    return max(accumulate(_DEPTH_STEP[b] for b in brackets), default=0)


def _refuse_constant(name: str):
    raise ValueError(f"{name} is not a JSON number (packs hold finite numbers only)")


def load_json(data: bytes, where: str, *, max_bytes: int = MAX_JSON_BYTES, max_depth: int = MAX_JSON_DEPTH) -> Any:
    """Parse a pack's JSON document within size and nesting limits.

    The depth is measured before parsing, so a hostile document nested 100 000
    deep is refused without recursing into it; ``NaN`` and ``Infinity``, which
    Python's parser would accept, are refused as well.

    Raises
    ------
    PackError
        Naming ``where`` and what is wrong.
    """
    if len(data) > max_bytes:
        raise PackError(f"{where}: {len(data)} bytes, above the {max_bytes} a JSON document may take")
    depth = json_depth(data)
    if depth > max_depth:
        raise PackError(f"{where}: JSON nested {depth} levels deep, above the {max_depth} allowed")
    try:
        return json.loads(data, parse_constant=_refuse_constant)
    except (ValueError, RecursionError) as exc:  # UnicodeDecodeError is a ValueError
        raise PackError(f"{where}: not valid JSON ({exc})") from None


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


#: Tags of the writer's work folders beside a pack: ``.NAME.new-*`` (being written) and
#: ``.NAME.old-*`` (the replaced pack); any left over is the trace of a killed run.
WORK_TAGS = ("new", "old")


def work_prefix(name: str, tag: str) -> str:
    """Name prefix of the writer's ``tag`` folders beside the pack folder ``name``."""
    return f".{name}.{tag}-"
