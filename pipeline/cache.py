"""Content-addressed cache of stage outputs.

A stage's output is stored under a key made from the content of its inputs,
its settings and the source code it runs (the stage module and every module of
this project it imports, found by reading their import statements), so a
change reruns exactly the stages that depend on it. Entries are pure JSON.
"""

from __future__ import annotations

import ast
import hashlib
import json
import os
import tempfile
from functools import lru_cache
from importlib.util import find_spec
from pathlib import Path

from .pack.format import canonical_json


def _module_file(name: str) -> Path | None:
    try:
        spec = find_spec(name)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    return Path(spec.origin)


def _imports(module: str, path: Path) -> set[str]:
    """Project modules imported by ``module`` (absolute or relative imports)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            found.add(prefix)
            found.update(f"{prefix}.{a.name}" for a in node.names)
    return {m for m in found if m.startswith("coefpack")}


@lru_cache(maxsize=None)
def code_sha256(module: str) -> str:
    """SHA-256 over the source of ``module`` and every project module it imports."""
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
        h.update(name.encode() + b"\x00" + seen[name].read_bytes() + b"\x00")
    return h.hexdigest()


def stage_key(stage: str, module: str, inputs: dict, settings: dict) -> str:
    doc = {"stage": stage, "code": code_sha256(module), "inputs": inputs, "settings": settings}
    return hashlib.sha256(canonical_json(doc)).hexdigest()


class StageCache:
    """JSON files under ``folder/<stage>/<key>.json``; ``folder=None`` disables caching."""

    def __init__(self, folder: str | Path | None):
        self.folder = Path(folder) if folder is not None else None
        self.hits: list[str] = []
        self.misses: list[str] = []

    def get(self, stage: str, key: str):
        if self.folder is None:
            return None
        path = self.folder / stage / f"{key}.json"
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            self.misses.append(stage)
            return None
        self.hits.append(stage)
        return doc

    def put(self, stage: str, key: str, doc) -> None:
        if self.folder is None:
            return
        folder = self.folder / stage
        folder.mkdir(parents=True, exist_ok=True)
        # Write-then-rename: a crash never leaves a truncated entry behind.
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
        with os.fdopen(fd, "wb") as fh:
            fh.write(canonical_json(doc))
        os.replace(tmp, folder / f"{key}.json")
