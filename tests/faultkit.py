"""Helpers of the fault-injection tests (issue 16): small real campaigns and re-sealed packs."""

from __future__ import annotations

import shutil
from pathlib import Path

from conftest import DEMO


def demo_subset(root: Path, *, sections: tuple[str, ...]) -> Path:
    """A copy of the demo campaign with only the named ``campaign.toml`` sections after ``[boat]``.

    ``sections`` are header lines as written in the demo (``"[hull]"``, ``"[[foil]]"`` ...);
    the data files are the demo's real ones, so every fit is a real fit.
    """
    text = (DEMO / "campaign.toml").read_text(encoding="utf-8")
    head, _, rest = text.partition("\n[windtunnel]")
    blocks, current = [], None
    for line in ("[windtunnel]" + rest).splitlines():
        if line.startswith("["):
            current = [line]
            blocks.append(current)
        elif current is not None:
            current.append(line)
    kept = [b for b in blocks if b[0].split("#")[0].strip() in sections]
    root.mkdir(parents=True)
    for folder in ("cfd", "windtunnel", "geometry"):
        shutil.copytree(DEMO / folder, root / folder)
    (root / "campaign.toml").write_text(head + "\n" + "\n".join("\n".join(b) for b in kept) + "\n",
                                        encoding="utf-8")
    return root


def hull_campaign(root: Path) -> Path:
    """The demo's hull CFD matrix alone: one real fit in about a second."""
    return demo_subset(root, sections=("[hull]",))


def pack_files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def reseal(files: dict[str, bytes]) -> dict[str, bytes]:
    """Recompute the manifest: what a tamperer who knows the format would do."""
    from coefpack.pipeline.pack.writer import manifest_for

    body = {k: v for k, v in files.items() if k != "manifest.json"}
    return {**body, "manifest.json": manifest_for(body)}


def write_files(folder: Path, files: dict[str, bytes]) -> Path:
    for name, data in files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    return folder


#: One section per fuzzed file: each campaign has one stage, so one example costs about a second.
ONE_FILE = {
    "cfd/hull.csv": '[hull]\nfile = "cfd/hull.csv"\n',
    "cfd/daggerboard.csv": '[[foil]]\nname = "daggerboard"\nfile = "cfd/daggerboard.csv"\n',
    "windtunnel/upwind.csv": ('[windtunnel]\nfiles = ["windtunnel/upwind.csv"]\nmodel_scale = 5.6\n'
                              'linear_awa_deg = [10.0, 25.0]\n'),
}


def one_file_campaign(root: Path, rel: str) -> Path:
    """The demo's ``[campaign]`` and ``[boat]`` with one data file of the demo (real data, one fit)."""
    head = (DEMO / "campaign.toml").read_text(encoding="utf-8").split("\n[windtunnel]")[0]
    (root / rel).parent.mkdir(parents=True)
    shutil.copy(DEMO / rel, root / rel)
    (root / "campaign.toml").write_text(head + "\n" + ONE_FILE[rel], encoding="utf-8")
    return root
