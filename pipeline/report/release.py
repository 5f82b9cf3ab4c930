"""Releases: an immutable, versioned copy of a verified build.

``release(build, "1.2.0")`` writes ``<releases>/<campaign>/1.2.0/``: the
build's files with ``pack_version`` set in ``pack.json``, a ``CHANGELOG.md``
generated from the diff against the previous release of the campaign, and a
new manifest listing both. Nothing already under ``<releases>`` is touched:
the changelog lives inside the new release, and a version that exists or is
not above the last one is refused. The release is staged in a hidden sibling
folder, verified, and installed by one rename.

Same build, same previous releases: the same bytes (the changelog holds no
date; it names the previous release by version and SHA-256).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

from ..errors import CoefpackError
from ..pack.format import MANIFEST, METADATA, SEMVER, canonical_json, parse_semver
from ..pack.writer import fsync_folder, manifest_for, write_folder
from .provenance import check_provenance

CHANGELOG = "CHANGELOG.md"


def releases_of(releases_dir, campaign: str) -> list[str]:
    """Released versions of ``campaign`` under ``releases_dir``, oldest first."""
    folder = Path(releases_dir) / campaign
    if not folder.is_dir():
        return []
    versions = [p.name for p in folder.iterdir() if p.is_dir() and SEMVER.match(p.name) and "-" not in p.name]
    return sorted(versions, key=parse_semver)


def check_version(version: str, existing: list[str]) -> None:
    """Refuse a version that is not X.Y.Z, exists already, or is not above the last release."""
    if not SEMVER.match(version) or "-" in version:
        raise CoefpackError(f"version '{version}' is not X.Y.Z (a release has no pre-release suffix)")
    if version in existing:
        raise CoefpackError(f"version {version} is already released; releases are never overwritten")
    if existing and parse_semver(version) <= parse_semver(existing[-1]):
        raise CoefpackError(f"version {version} is not above the last release {existing[-1]}")


def check_build(build) -> "object":
    """Verify the build (manifest, schemas, models) and its QA gates; return the loaded pack."""
    from coefpack import load_pack

    from ..pack.verify import verify_folder
    from .report import gate_status

    verify_folder(build)
    pack = load_pack(build)
    failed = [g for g in pack.meta.get("gates", []) if gate_status(g) == "failed"]
    if failed:
        raise CoefpackError(f"{build}: {len(failed)} QA gate(s) failed: " + "; ".join(g["message"] for g in failed))
    if CHANGELOG in pack.files:
        raise CoefpackError(f"{build}: already holds a {CHANGELOG}; release a build, not a release")
    return pack


def changelog(pack, version: str, previous=None, previous_version: str | None = None, tolerance=None) -> str:
    """The ``CHANGELOG.md`` of a release: its diff against the previous release.

    Numbers within ``tolerance`` (default: the reproducibility policy's) are not changes.
    """
    from ..reproducibility import POLICY
    from .diff import diff_packs

    lines = [f"# {pack.campaign} {version}", ""]
    lines.append(f"{pack.title}{' (SYNTHETIC data)' if pack.synthetic else ''}; "
                 f"built by coefpack {pack.provenance.get('code_version')} "
                 f"(code sha256 {pack.provenance.get('code_sha256')}).")
    lines.append("")
    if previous is None:
        lines += ["First release of this campaign.", "", "## Models", ""]
        lines += [f"- {k}" for k in pack.models]
        if pack.missing:
            lines += ["", "## Missing", ""] + [f"- {s}: {r}" for s, r in sorted(pack.missing.items())]
        return "\n".join(lines) + "\n"
    d = diff_packs(previous, pack, previous_version, version, tolerance=tolerance or POLICY)
    lines.append(f"Changes since {previous_version} (manifest sha256 {previous.sha256}): **{d.verdict}**.")
    lines.append("")
    for title, keys in (("Added models", d.added), ("Removed models", d.removed), ("Changed models", d.changed)):
        if keys:
            lines += [f"## {title}", ""] + [f"- {k}" for k in keys] + [""]
    if d.coefficients:
        lines += ["## Coefficients", "", "| model | coefficient | before | after | change | in stderr |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for c in d.coefficients:
            lines.append(f"| {c.model} | {c.name} | {_g(c.a)} | {_g(c.b)} | {_g(c.delta)} | "
                         f"{'' if c.sigmas is None else f'{c.sigmas:+.2f}'} |")
        lines.append("")
    moved = [s for s in d.surfaces if s.max_abs_change > 0]
    if moved:
        lines += ["## Surfaces", "", "| model | output | max change | over |", "| --- | --- | --- | --- |"]
        for s in moved:
            over = "" if s.in_scale is None else f"{s.in_scale:.3g} x {s.scale_name}"
            lines.append(f"| {s.model} | {s.output} | {s.max_abs_change:.4g} | {over} |")
        lines.append("")
    if d.raw_files_changed:
        lines += ["## Raw files changed", ""] + [f"- {f}" for f in d.raw_files_changed] + [""]
    lines += [f"- note: {n}" for n in d.notes]
    return "\n".join(lines).rstrip("\n") + "\n"


def _g(v) -> str:
    return "—" if v is None else f"{v:.6g}"


def release_files(pack, version: str, log: str) -> dict[str, bytes]:
    """The files of the release: the build's, ``pack_version`` set, the changelog, a new manifest."""
    files = {k: v for k, v in pack.files.items() if k != MANIFEST}
    meta = json.loads(files[METADATA])
    meta["pack_version"] = version
    files[METADATA] = canonical_json(meta)
    files[CHANGELOG] = log.encode("utf-8")
    files[MANIFEST] = manifest_for(files)
    return files


def release(build, version: str, releases_dir="fits/releases", tolerance=None, *, campaign_dir=None,
            cache_dir=None) -> Path:
    """Release the build folder ``build`` as ``version``; return the new release folder.

    ``campaign_dir`` (default ``raw_data/<campaign>``) is the raw-data folder
    the build must come from: :func:`provenance.check_provenance` checks its
    raw files, this checkout's code, and a rebuild (through ``cache_dir``)
    against the build before anything is written.

    Raises
    ------
    CoefpackError
        The build fails verification or a QA gate, is not what ``campaign_dir``
        and this code build today, or the version exists, is not X.Y.Z, or is
        not above the last release of the campaign.
    """
    from coefpack import load_pack

    from ..pack.verify import verify_folder

    from ..outputs import check_releases_dir

    check_releases_dir(releases_dir)
    build = Path(build)
    if not build.is_dir():
        raise CoefpackError(f"{build}: not a build folder")
    pack = check_build(build)
    root = Path(releases_dir) / pack.campaign
    existing = releases_of(releases_dir, pack.campaign)
    check_version(version, existing)
    check_provenance(pack, campaign_dir=Path("raw_data") / pack.campaign if campaign_dir is None else campaign_dir,
                     cache_dir=cache_dir)
    previous = load_pack(root / existing[-1]) if existing else None
    files = release_files(pack, version, changelog(pack, version, previous, existing[-1] if existing else None,
                                                   tolerance=tolerance))
    target = root / version
    root.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{version}.new-", dir=root))
    try:
        write_folder(files, staging)  # fsynced, modes from the umask
        verify_folder(staging)
        if target.exists():  # appeared meanwhile: still never overwrite
            raise CoefpackError(f"{target}: exists; releases are never overwritten")
        os.rename(staging, target)
        fsync_folder(root)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return target
