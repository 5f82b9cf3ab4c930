"""``coefpack report``, ``coefpack release`` and ``coefpack diff``.

Exit status: 0 success (``diff``: the packs are the same), 3 ``diff``: the
packs differ, 1 an error (bad pack, refused release; one line, no
traceback), 2 wrong usage.
"""

from __future__ import annotations

import json
from pathlib import Path

SAME, CHANGED = 0, 3


def _report(args) -> int:
    from .report import write_report

    out = write_report(args.pack, args.out)
    print(f"report {out / 'report.html'} and {out / 'qa.json'}")
    return 0


def _release(args) -> int:
    from .release import release

    target = release(args.build, args.version, args.releases, tolerance=_tolerance(args),
                     campaign_dir=args.campaign_dir, cache_dir=None if args.no_cache else args.cache)
    print(f"released {target}")
    return 0


def _tolerance(args):
    from ..reproducibility import Tolerance

    return Tolerance(rtol=args.rtol, atol=args.atol)


def _add_tolerance(p) -> None:
    """``--rtol``/``--atol``: numbers closer than ``atol + rtol * max(|a|, |b|)`` are numerical noise."""
    from coefpack.cli_args import finite_float

    from ..reproducibility import ATOL, RTOL

    p.add_argument("--rtol", type=finite_float(0.0, 1.0), default=RTOL,
                   help=f"relative tolerance for numerical noise (default {RTOL:g}, docs/reproducibility.md)")
    p.add_argument("--atol", type=finite_float(0.0, 1e300), default=ATOL,
                   help=f"absolute tolerance, SI units (default {ATOL:g})")


def _tws_kts(text: str) -> float:
    """One wind speed of ``--tws-kts``: lists are space-separated on every command (as ``vpp``)."""
    import argparse

    from coefpack.cli_args import finite_float

    if "," in text:
        raise argparse.ArgumentTypeError(f"lists are space-separated (--tws-kts 8 12 16), not '{text}'")
    return finite_float(0.0, 100.0, lo_open=True)(text)


def vmg_change(pack_a, pack_b, boat_path: Path, tws_kts):
    """The VMG change between two packs, from the VPP's ``diff.vmg_change`` hook (the pipeline never imports
    the VPP: its CLI plugin registers the hook, coefpack/hooks.py)."""
    from coefpack.hooks import hook

    return hook("diff.vmg_change", needed_for="--boat")(pack_a, pack_b, boat_path, tws_kts)


def _diff(args) -> int:
    from coefpack import load_pack

    from ..pack.writer import write_atomic
    from ..pack.format import canonical_json
    from ..outputs import check_target
    from .diff import diff_html, diff_packs, text_summary

    if args.out is not None:
        check_target(args.out, "diff")
    pa, pb = load_pack(args.a), load_pack(args.b)
    d = diff_packs(pa, pb, str(args.a), str(args.b), tolerance=_tolerance(args))
    vmg = vmg_change(pa, pb, args.boat, args.tws_kts) if args.boat is not None else None
    doc = d.to_dict()
    if vmg is not None:
        doc["vmg_change"] = _jsonable(vmg)
    if args.out is not None:
        write_atomic({"diff.html": diff_html(d, pa, pb, doc.get("vmg_change")).encode("utf-8"),
                      "diff.json": canonical_json(doc)}, args.out)
    if args.json:
        print(json.dumps(doc, indent=1, sort_keys=True))
    else:
        print(text_summary(d))
        if vmg is not None:
            print(_vmg_text(doc["vmg_change"]))
        if args.out is not None:
            print(f"diff report {Path(args.out) / 'diff.html'}")
    return SAME if d.status == "same" else CHANGED


def _vmg_text(rows) -> str:
    """One line per TWS and direction when the rows have the documented keys; JSON otherwise."""
    keys = {"tws_kts", "direction", "vmg_a_kts", "vmg_b_kts", "change_kts"}
    if not (isinstance(rows, list) and rows and all(isinstance(r, dict) and keys <= set(r) for r in rows)):
        return "vmg change: " + json.dumps(rows, sort_keys=True)
    lines = []
    for r in rows:
        if r["change_kts"] is None:
            lines.append(f"  vmg {r['tws_kts']:g} kts {r['direction']}: not feasible in one of the packs")
        else:
            lines.append(f"  vmg {r['tws_kts']:g} kts {r['direction']}: {r['vmg_a_kts']:.3f} -> {r['vmg_b_kts']:.3f} "
                         f"kts ({r['change_kts']:+.4f} kts)" + _verdict_text(r))
    return "\n".join(lines)


def _verdict_text(r: dict) -> str:
    """``, outside/within the 95 % band (SD of the change x kts)`` when the row has a band verdict."""
    if r.get("outside_bands") is None:
        return ""
    where = "OUTSIDE" if r["outside_bands"] else "within"
    return f", {where} the 95 % band (SD of the change {r['band_sd_kts']:.3f} kts, docs/uncertainty.md)"


def _jsonable(value):
    """Numbers, arrays, mappings and dataclasses of the VPP's answer as plain JSON."""
    import dataclasses

    import numpy as np

    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = dataclasses.asdict(value)
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and value != value:
        return None
    return value


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("report", help="QA report of a build or pack: report.html and qa.json")
    p.add_argument("pack", type=Path, help="build folder or pack archive (.zip)")
    p.add_argument("--out", type=Path, help="folder to write (default fits/reports/<campaign>/)")
    p.set_defaults(func=_report)

    p = subparsers.add_parser("release", help="release a verified build as an immutable version")
    p.add_argument("build", type=Path, help="build folder (fits/<campaign>)")
    p.add_argument("--version", required=True, help="X.Y.Z, above the campaign's last release")
    p.add_argument("--releases", type=Path, default=Path("fits/releases"),
                   help="releases folder (default fits/releases)")
    p.add_argument("--campaign-dir", type=Path,
                   help="raw-data folder the build must be rebuilt from (default raw_data/<campaign>)")
    p.add_argument("--cache", type=Path, default=Path("fits/.cache"),
                   help="stage cache for the check's rebuild (default fits/.cache)")
    p.add_argument("--no-cache", action="store_true", help="refit every stage for the check")
    _add_tolerance(p)
    p.set_defaults(func=_release)

    p = subparsers.add_parser("diff", help="what changed between two packs (exit 0 same, 3 changed)")
    p.add_argument("a", type=Path, help="old pack (folder or .zip)")
    p.add_argument("b", type=Path, help="new pack (folder or .zip)")
    p.add_argument("--out", type=Path, help="write diff.html (curves overlaid) and diff.json here")
    p.add_argument("--json", action="store_true", help="print the diff as JSON")
    p.add_argument("--boat", type=Path, help="boat file: also report the VMG change (coefpack.vpp.compare)")
    p.add_argument("--tws-kts", type=_tws_kts, nargs="+", default=[8.0, 12.0, 16.0], metavar="TWS",
                   help="true wind speeds for --boat, kts, space-separated (default 8 12 16)")
    _add_tolerance(p)
    p.set_defaults(func=_diff)


def run(args) -> int:
    """Run the subcommand ``args`` was parsed for."""
    return int(args.func(args) or 0)
