"""Full verification of a pack: manifest, JSON Schemas, table contents, every model loads.

The reader (``load_pack``) checks the manifest on every load; ``verify`` goes
further and is what ``coefpack verify`` and every build run before a pack is
installed.

It needs numpy only: JSON Schemas are checked when jsonschema is importable and
table contents when pyarrow is (the lines returned say when they were not).
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from pathlib import Path

from ..errors import PackError
from .format import MANIFEST, METADATA, load_json
from .reader import load_pack

try:  # the bare install (numpy only) still verifies the manifest and loads every model
    import jsonschema
except ModuleNotFoundError:
    jsonschema = None


@lru_cache(maxsize=None)
def schema(name: str) -> dict:
    text = resources.files("coefpack.pipeline.pack").joinpath(f"schema/{name}").read_text()
    return json.loads(text)


def verify_folder(path) -> list[str]:
    """Verify a pack and return what was checked; raise :class:`PackError` on the first failure."""
    pack = load_pack(path)  # manifest: every file present, unchanged, none extra
    files = pack.files
    checked = [f"manifest: {len(files) - 1} files match their SHA-256",
               _check_schemas(path, files), _check_tables(path, files)]
    for key in pack.models:
        try:
            pack.model(key)  # through the family table (pipeline/pack/models/__init__.py)
        except Exception as exc:  # a model that does not load is a broken pack, whatever the cause
            raise PackError(f"{path}: model '{key}' does not load: {exc}") from None
    checked.append(f"{len(pack.models)} models load")
    checked.append(_check_conformance(path, pack))
    return checked


def _check_schemas(path, files) -> str:
    if jsonschema is None:
        return "JSON Schemas not checked: jsonschema is not installed (pip install 'coefpack[build]')"
    for name, doc_name in ((METADATA, "pack-v1.schema.json"), (MANIFEST, "manifest-v1.schema.json")):
        _check_document(path, name, load_json(files[name], f"{path}: {name}"), doc_name)
    documents = _model_documents(files)
    for name, family in documents:
        _check_document(path, name, load_json(files[name], f"{path}: {name}"), f"{family}-v1.schema.json")
    return f"pack.json, manifest.json and {len(documents)} model and conformance documents match their JSON Schemas"


def _model_documents(files) -> list[tuple[str, str]]:
    """(file, schema family) of every model document and conformance file."""
    meta = load_json(files[METADATA], f"{METADATA}")
    out = [(m["file"], m["kind"]) for m in meta["models"]]
    return out + [(name, "conformance") for name in sorted(files) if name.startswith("conformance/")]


def _check_document(path, name: str, doc, schema_name: str) -> None:
    errors = sorted(jsonschema.Draft202012Validator(schema(schema_name)).iter_errors(doc),
                    key=lambda e: list(map(str, e.absolute_path)))
    if errors:
        where = "/".join(map(str, errors[0].absolute_path)) or "top level"
        raise PackError(f"{path}: {name} does not match its schema at {where}: {errors[0].message}")


def _check_tables(path, files) -> str:
    try:
        from .reader import read_table
        from .tables import content_sha256
    except ModuleNotFoundError as exc:
        return f"table contents not checked: {exc.name} is not installed (pip install 'coefpack[build]')"
    for entry in load_json(files[MANIFEST], f"{path}: {MANIFEST}")["files"]:
        if "content_sha256" not in entry:
            continue
        if content_sha256(read_table(files[entry["path"]], f"{path}: {entry['path']}")) != entry["content_sha256"]:
            raise PackError(f"{path}: table contents of '{entry['path']}' do not match the manifest")
    return "table contents match their content hashes"


def _check_conformance(path, pack) -> str:
    from .conformance import FOLDER, check

    if not any(name.startswith(f"{FOLDER}/") for name in pack.files):
        return "no conformance vectors (a pack written before they were added)"
    try:
        n = check(pack)
    except ValueError as exc:
        raise PackError(f"{path}: conformance vectors: {exc}") from None
    return f"conformance vectors: {n} points of {len(pack.models)} models match the reference reader"
