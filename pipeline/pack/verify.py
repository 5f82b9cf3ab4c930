"""Full verification of a pack: manifest, JSON Schemas, table contents, every model loads.

The reader (``load_pack``) checks the manifest on every load; ``verify`` goes
further and is what ``coefpack verify`` and every build run before a pack is
installed.
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from pathlib import Path

import jsonschema

from ..errors import PackError
from .format import MANIFEST, METADATA, load_json
from .reader import load_pack, read_table
from .tables import content_sha256


@lru_cache(maxsize=None)
def schema(name: str) -> dict:
    text = resources.files("coefpack.pipeline.pack").joinpath(f"schema/{name}").read_text()
    return json.loads(text)


def verify_folder(path) -> list[str]:
    """Verify a pack and return what was checked; raise :class:`PackError` on the first failure."""
    pack = load_pack(path)  # manifest: every file present, unchanged, none extra
    files = pack.files
    checked = [f"manifest: {len(files) - 1} files match their SHA-256"]
    for name, doc_name in ((METADATA, "pack-v1.schema.json"), (MANIFEST, "manifest-v1.schema.json")):
        doc = load_json(files[name], f"{path}: {name}")
        errors = sorted(jsonschema.Draft202012Validator(schema(doc_name)).iter_errors(doc),
                        key=lambda e: list(map(str, e.absolute_path)))
        if errors:
            where = "/".join(map(str, errors[0].absolute_path)) or "top level"
            raise PackError(f"{path}: {name} does not match its schema at {where}: {errors[0].message}")
    checked.append("pack.json and manifest.json match their JSON Schemas")
    for entry in load_json(files[MANIFEST], f"{path}: {MANIFEST}")["files"]:
        if "content_sha256" not in entry:
            continue
        if content_sha256(read_table(files[entry["path"]], f"{path}: {entry['path']}")) != entry["content_sha256"]:
            raise PackError(f"{path}: table contents of '{entry['path']}' do not match the manifest")
    checked.append("table contents match their content hashes")
    for key in pack.models:
        try:
            pack.model(key)  # through the family table (pipeline/pack/models/__init__.py)
        except Exception as exc:  # a model that does not load is a broken pack, whatever the cause
            raise PackError(f"{path}: model '{key}' does not load: {exc}") from None
    checked.append(f"{len(pack.models)} models load")
    return checked

