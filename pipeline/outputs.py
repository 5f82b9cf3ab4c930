"""The output guard: a command replaces only what it recognises as its own earlier output.

Every writing command (``build``, ``report``, ``archive``, ``release``,
``diff --out``, ``vpp --out``) calls :func:`check_target` with its output
*kind* before any work starts. A kind (:data:`KINDS`) says how its output is
recognised on disk; a target is accepted when it does not exist yet (and its
parent folder does) or when it is recognisably output of that kind. Anything
else -- a file of another kind, a user's folder, ``fits/`` itself, a campaign
folder, a release -- is refused with one line naming the path and why, and
nothing is touched.

Nothing but ``release`` writes under a ``fits/releases/`` folder, and
``release`` only adds new version folders there (pipeline/report/release.py).
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from .errors import CoefpackError
from .pack.format import MANIFEST, METADATA, UNRELEASED_VERSION

CAMPAIGN_FILE = "campaign.toml"


class OutputRefused(CoefpackError):
    """A command's output path is not one it may write: the message names the path and why."""

    def __init__(self, path, reason: str):
        self.path = Path(path)
        super().__init__(f"{path}: refused as output: {reason}")


def _files_below(folder: Path) -> set[str] | None:
    """Relative paths of every file below ``folder``; None when it holds a link or something not a file."""
    out = set()
    for p in folder.rglob("*"):
        if p.is_symlink() or not (p.is_file() or p.is_dir()):
            return None
        if p.is_file():
            out.add(p.relative_to(folder).as_posix())
    return out


def _read_json(path: Path):
    try:
        return json.loads(path.read_bytes())
    except (OSError, ValueError):
        return None


def is_pack_folder(folder: Path) -> bool:
    """A build's pack folder: ``pack.json`` of an unreleased pack, a manifest, and no file the manifest lacks.

    A damaged build (a file changed or missing) is still recognised, so a rebuild repairs it; a folder
    with files of its own beside a pack, or a release, is not.
    """
    meta, manifest = _read_json(folder / METADATA), _read_json(folder / MANIFEST)
    if not isinstance(meta, dict) or meta.get("pack_version") != UNRELEASED_VERSION:
        return False
    try:
        listed = {e["path"] for e in manifest["files"]} | {MANIFEST}
    except (TypeError, KeyError):
        return False
    present = _files_below(folder)
    return present is not None and present <= listed


def _only_files(names: frozenset[str]) -> Callable[[Path], bool]:
    """Recogniser of a folder that holds some of ``names`` and nothing else (at least one of them)."""
    def recognise(folder: Path) -> bool:
        present = _files_below(folder)
        return bool(present) and present <= names and not any(p.is_dir() for p in folder.iterdir())
    return recognise


def is_pack_archive(path: Path) -> bool:
    """A ``.zip`` file holding a pack (its ``manifest.json`` and ``pack.json`` at the top)."""
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
    except (OSError, zipfile.BadZipFile, ValueError):
        return False
    return {MANIFEST, METADATA} <= names


@dataclass(frozen=True)
class OutputKind:
    """One kind of output: what it is called, whether it is a file, and how an earlier one is recognised."""

    name: str
    noun: str          # what the command writes, in a sentence: "a report"
    description: str
    is_file: bool
    recognise: Callable[[Path], bool]


KINDS = {k.name: k for k in (
    OutputKind("pack", "a pack", "a pack folder built by 'coefpack build'", False, is_pack_folder),
    OutputKind("report", "a report", "a report folder (report.html, qa.json)", False,
               _only_files(frozenset({"report.html", "qa.json"}))),
    OutputKind("diff", "a diff", "a diff folder (diff.html, diff.json)", False,
               _only_files(frozenset({"diff.html", "diff.json"}))),
    OutputKind("polar", "a polar", "a polar folder written by 'coefpack vpp'", False,
               _only_files(frozenset({"polar.parquet", "polar.csv", "polar.png", "vmg.parquet", "vmg.csv",
                                      "vmg.png", "trim.png"}))),
    OutputKind("archive", "an archive", "a pack archive (.zip)", True, is_pack_archive),
    # The next runs to pay for (coefpack design): sent to a CFD team, so never replaced once written.
    OutputKind("cases", "a case list", "a new CSV of designed cases (never replaced)", True, lambda path: False),
)}


def in_releases(path: Path) -> bool:
    """True for a ``fits/releases`` folder and everything below it."""
    parts = path.resolve().parts
    return any(a == "fits" and b == "releases" for a, b in zip(parts, parts[1:]))


def _protected_reason(path: Path) -> str | None:
    """Why ``path`` (existing or not) may never be an output of a command other than ``release``."""
    if in_releases(path):
        return "it is in a releases folder; releases are immutable and only 'coefpack release' adds to them"
    for folder in (path, *path.parents):
        if (folder / CAMPAIGN_FILE).is_file():
            return "it is a campaign folder or inside one (raw data are never written)"
        if folder != path and (folder / MANIFEST).is_file() and (folder / METADATA).is_file():
            return f"it is inside the pack {folder} (a pack holds only the files its manifest lists)"
    if path.is_dir() and (path.name == "fits" or (path / "releases").is_dir()):
        return "it is a fits folder (builds, reports and releases live below it); give a folder below it"
    return None


def _existing_reason(path: Path, kind: OutputKind) -> str | None:
    """Why an existing ``path`` may not be replaced by output of ``kind``; None when it may."""
    if path.is_symlink():
        return "it is a symbolic link; give the real path"
    if kind.is_file and path.is_dir():
        return f"it is a folder; {kind.description} is a file"
    if not kind.is_file and not path.is_dir():
        return f"it is a file, not {kind.description}"
    if path.is_dir() and not any(path.iterdir()):
        return None  # an empty folder: nothing to lose
    if kind.name != "pack" and ((path / MANIFEST).exists() or (path / METADATA).exists()):
        return f"it holds a pack; {kind.noun} cannot go into (or replace) a pack folder"
    if not kind.recognise(path):
        if kind.name == "pack" and (_read_json(path / METADATA) or {}).get("pack_version") not in (
                None, UNRELEASED_VERSION):
            return "it holds a released pack; releases are never overwritten"
        return f"it is not {kind.description}, so it is not this command's to replace"
    return None


def check_target(path, kind: str, *, make_parents: bool = False) -> Path:
    """Refuse ``path`` as output of ``kind`` unless it is absent or an earlier output of that kind.

    Parameters
    ----------
    path : path-like
        Where the command will write.
    kind : str
        A key of :data:`KINDS`.
    make_parents : bool
        Create missing parent folders (for a command's default path under ``fits/``); a path the
        user gave must have an existing parent folder.

    Raises
    ------
    OutputRefused
        With the path and the reason; nothing has been written.
    """
    path, spec = Path(path), KINDS[kind]
    reason = _protected_reason(path)
    if reason is None and (path.exists() or path.is_symlink()):
        reason = _existing_reason(path, spec)
    if reason is None:
        reason = _parent_reason(path.parent, make_parents=make_parents)
    if reason is not None:
        raise OutputRefused(path, reason)
    if make_parents:
        path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _parent_reason(parent: Path, *, make_parents: bool) -> str | None:
    probe = parent
    while make_parents and not probe.exists() and probe != probe.parent:
        probe = probe.parent  # the first existing ancestor is where folders would be made
    if not probe.exists():
        return f"its folder {parent} does not exist (no folders are made for a path you give)"
    if not probe.is_dir():
        return f"{probe} is not a folder"
    if not os.access(probe, os.W_OK | os.X_OK):
        return f"its folder {probe} is not writable"
    return None


def check_cache_dir(path) -> Path:
    """Refuse a stage-cache folder in a releases folder, a campaign, a pack, or one that is a file."""
    path = Path(path)
    reason = _protected_reason(path)
    if reason is None and (path.is_symlink() or (path.exists() and not path.is_dir())):
        reason = "a stage cache must be a folder"
    if reason is not None:
        raise OutputRefused(path, reason)
    return path


def check_releases_dir(path) -> Path:
    """Refuse a releases folder that is a file, a pack, inside a campaign, or whose parent is missing."""
    path = Path(path)
    if path.is_symlink() or (path.exists() and not path.is_dir()):
        raise OutputRefused(path, "a releases folder must be a folder")
    for folder in (path, *path.parents):
        if (folder / CAMPAIGN_FILE).is_file() or (folder / MANIFEST).exists():
            raise OutputRefused(path, f"{folder} is a campaign or a pack folder, not a place for releases")
    reason = None if path.is_dir() else _parent_reason(path.parent, make_parents=False)
    if path.is_dir() and not os.access(path, os.W_OK | os.X_OK):
        reason = "it is not writable"
    if reason is not None:
        raise OutputRefused(path, reason)
    return path
