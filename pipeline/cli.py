"""The ``coefpack`` command.

Exit status: 0 success, 1 bad data or a failed check (the message names the
file, line and column, no traceback), 2 wrong usage; ``coefpack diff`` also
exits 3 when the two packs differ (0 means the same).
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import sys
from pathlib import Path

from coefpack.cli_args import finite_float  # noqa: F401  (re-exported: older plugins import it from here)

from .errors import CoefpackError

log = logging.getLogger("coefpack")

# Subcommands that live beside their subject (panel/, vpp/, the report) register
# themselves through add_parser(subparsers); run(args) -> int does the work.
PLUGINS = ("coefpack.panel.cli", "coefpack.vpp.cli", "coefpack.pipeline.report.cli", "coefpack.pipeline.design")


def _build(args) -> int:
    from .build import build_campaign

    out, result = build_campaign(args.campaign_dir, out_dir=args.out, cache_dir=None if args.no_cache else args.cache,
                                 progress=not args.quiet and sys.stderr.isatty())
    stats = f"{len(result.outputs)} stages ({len(result.cache_hits)} from cache)"
    for gate in result.gates:
        if gate["status"] == "failed":
            log.warning("QA gate (warn): %s", gate["message"])
    for m in result.campaign.exclusions:
        log.info("excluded %s line %d case %s: %s", m.path, m.line, m.case_id, m.reason)
    for m in result.missing:
        log.info("skipped %s: %s", m["stage"], m["reason"])
    print(f"built {out} ({stats})")
    return 0


def _verify(args) -> int:
    from .pack.verify import verify_folder

    for line in verify_folder(args.pack):
        print(f"ok  {line}")
    print(f"{args.pack}: verified")
    return 0


def _show(args) -> int:
    from .pack.reader import load_pack

    pack = load_pack(args.pack)
    summary = {
        "campaign": pack.campaign, "title": pack.title, "version": pack.version,
        "format_version": pack.format_version, "synthetic": pack.synthetic, "sha256": pack.sha256,
        "models": {k: pack.entry(k)["validity"] for k in pack.models},
        "missing": pack.missing,
        "exclusions": pack.meta["exclusions"],
        "provenance": pack.provenance,
    }
    if args.json:
        print(json.dumps(summary, indent=1, sort_keys=True))
        return 0
    print(f"{pack.title} ({pack.campaign}) version {pack.version}, format {pack.format_version}"
          f"{', SYNTHETIC data' if pack.synthetic else ''}")
    print(f"sha256 {pack.sha256}")
    print("models:")
    for key in pack.models:
        validity = pack.entry(key)["validity"] or {}
        ranges = ", ".join(f"{n} {lo:g}..{hi:g}" for n, lo, hi in
                           zip(validity.get("inputs", []), validity.get("lower", []), validity.get("upper", [])))
        print(f"  {key:28s} {ranges}")
    for stage, reason in sorted(pack.missing.items()):
        print(f"  (no {stage}: {reason})")
    if pack.meta["exclusions"]:
        print("excluded cases:")
        for e in pack.meta["exclusions"]:
            print(f"  {e['path']} line {e['line']} {e['case_id']}: {e['reason']}")
    return 0


def _archive(args) -> int:
    from .outputs import check_target
    from .pack.reader import load_pack, read_files
    from .pack.writer import archive_bytes, write_file_atomic

    check_target(args.out, "archive")
    load_pack(args.pack)  # verifies the manifest: only an intact pack is archived
    data = archive_bytes(read_files(args.pack))
    write_file_atomic(data, args.out, verify=load_pack)
    print(f"wrote {args.out} ({len(data)} bytes)")
    return 0


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # usage errors: status 2, one line, no traceback
        self.print_usage(sys.stderr)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def make_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="coefpack", description=__doc__.splitlines()[0])
    verbosity = parser.add_mutually_exclusive_group()
    verbosity.add_argument("-q", "--quiet", action="store_true", help="only errors")
    verbosity.add_argument("-v", "--verbose", action="store_true", help="stage timings and details")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("build", help="build a campaign folder into a pack")
    p.add_argument("campaign_dir", type=Path)
    p.add_argument("--out", type=Path, help="pack folder to write (default fits/<campaign>/)")
    p.add_argument("--cache", type=Path, default=Path("fits/.cache"), help="stage cache (default fits/.cache)")
    p.add_argument("--no-cache", action="store_true", help="run every stage")
    p.set_defaults(func=_build)

    p = sub.add_parser("verify", help="verify a pack: manifest, schemas, models")
    p.add_argument("pack", type=Path)
    p.set_defaults(func=_verify)

    p = sub.add_parser("show", help="summarize a pack")
    p.add_argument("pack", type=Path)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_show)

    p = sub.add_parser("archive", help="write a pack folder as one deterministic .zip file")
    p.add_argument("pack", type=Path)
    p.add_argument("out", type=Path, help="archive to write (.zip)")
    p.set_defaults(func=_archive)

    for name in PLUGINS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and name.startswith(exc.name):
                continue  # that part of coefpack is not in this version
            raise
        before = set(sub.choices)
        module.add_parser(sub)
        for command in set(sub.choices) - before:
            if sub.choices[command].get_default("func") is None:
                sub.choices[command].set_defaults(func=module.run)
    return parser


def main(argv=None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    level = logging.ERROR if args.quiet else logging.DEBUG if args.verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s: %(message)s", stream=sys.stderr)
    if args.verbose:
        logging.getLogger("coefpack").setLevel(logging.DEBUG)
    try:
        return int(args.func(args) or 0)
    except CoefpackError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # unreadable input, full disk ...: the file and the reason, not a traceback
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted; nothing was installed", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
