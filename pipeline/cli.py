# PYTHON_ARGCOMPLETE_OK  (argcomplete looks for this marker near the top of the entry point's module)
"""coefpack: raw yacht-performance data to versioned, checksummed coefficient packs.

Exit status: 0 success, 1 bad data or a failed check (the message names the
file, line and column, no traceback), 2 wrong usage; ``coefpack diff`` also
exits 3 when the two packs differ (0 means the same).
"""

from __future__ import annotations

import argparse
import gc
import importlib
import json
import logging
import sys
import warnings
from dataclasses import asdict
from pathlib import Path

from coefpack.cli_args import finite_float  # noqa: F401  (re-exported: older plugins import it from here)

from .errors import CoefpackError

log = logging.getLogger("coefpack")

# Subcommands that live beside their subject (panel/, vpp/, the report) register
# themselves through add_parser(subparsers); run(args) -> int does the work.
PLUGINS = ("coefpack.panel.cli", "coefpack.vpp.cli", "coefpack.pipeline.report.cli", "coefpack.pipeline.design.cli")

# The bare install (numpy) reads packs; every other command needs an extra
# (pyproject.toml). A library missing at run time is named with the extra to install.
EXTRA_OF_COMMAND = {"build": "build", "sweep": "build", "panel": "build", "design": "build",
                    "vpp": "vpp", "report": "report", "release": "report", "diff": "report"}


def _build(args) -> int:
    if not args.no_cache:
        from .outputs import check_cache_dir, check_target
        from .stages import STAGE_NAMES
        from .uptodate import find_record, restore_pack

        check_cache_dir(args.cache)
        found = find_record(campaign_dir=args.campaign_dir, cache_dir=args.cache, out_dir=args.out,
                            stages=STAGE_NAMES)
        if found is not None:
            out, record, current = found
            # The guard's verdict holds for a pack left in place too.
            check_target(out, "pack", make_parents=args.out is None)
            if current or restore_pack(out=out, record=record, cache_dir=args.cache):
                _log_build(record["gates"], record["exclusions"], record["missing"])
                print(f"{out} is up to date ({record['outputs']} stages; nothing fitted or written)" if current
                      else f"built {out} ({record['outputs']} stages, the pack restored from the cache: "
                           "nothing fitted)")
                return 0
    from .build import build_campaign, keep_freed_memory

    keep_freed_memory()
    out, result = build_campaign(args.campaign_dir, out_dir=args.out, cache_dir=None if args.no_cache else args.cache,
                                 progress=not args.quiet and sys.stderr.isatty())
    _log_build(result.gates, [asdict(m) for m in result.campaign.exclusions], result.missing)
    print(f"built {out} ({len(result.outputs)} stages ({len(result.cache_hits)} from cache))")
    return 0


def _log_build(gates, exclusions, missing) -> None:
    for gate in gates:
        if gate["status"] == "failed":
            log.warning("QA gate (warn): %s", gate["message"])
    for m in exclusions:
        log.info("excluded %s line %d case %s: %s", m["path"], m["line"], m["case_id"], m["reason"])
    for m in missing:
        log.info("skipped %s: %s", m["stage"], m["reason"])


def _verify(args) -> int:
    from .pack.verify import verify_folder

    checked = verify_folder(args.pack)
    if args.json:
        print(json.dumps({"pack": str(args.pack), "verified": True, "checked": checked}, indent=1))
        return 0
    if not args.quiet:
        for line in checked:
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


def _cache_prune(args) -> int:
    from .cache import configured_max_bytes, prune

    max_bytes = configured_max_bytes() if args.max_mb is None else int(args.max_mb * 2**20)
    done = prune(args.cache, max_bytes=max_bytes)
    print(f"{args.cache}: removed {done.removed} files ({done.removed_bytes / 2**20:.1f} MB), "
          f"kept {done.kept} entries ({done.kept_bytes / 2**20:.1f} MB)")
    return 0


class _Parser(argparse.ArgumentParser):
    """Every (sub)command's parser: a usage error is one line, not argparse's usage block."""

    def error(self, message):  # usage errors: status 2, one line, no traceback
        command = self.prog.removeprefix("coefpack").strip()
        hint = f" (see 'coefpack {command} -h')" if command else " (see 'coefpack -h')"
        print(f"coefpack: error: {command + ': ' if command else ''}{message}{hint}", file=sys.stderr)
        raise SystemExit(2)


def _add_verbosity(parser: argparse.ArgumentParser, *, default) -> None:
    # On the top-level parser and on every subcommand, so `coefpack -q build` and
    # `coefpack build -q` both work; a subcommand's SUPPRESS default keeps the top-level value.
    verbosity = parser.add_mutually_exclusive_group()
    verbosity.add_argument("-q", "--quiet", action="store_true", default=default,
                           help="only errors and each command's one-line result")
    verbosity.add_argument("-v", "--verbose", action="store_true", default=default,
                           help="stage timings and details")


class _VersionAction(argparse.Action):
    """``--version``, the installed version looked up only when asked (importlib.metadata is slow to import)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        import coefpack

        print(f"coefpack {coefpack.__version__}")
        parser.exit()


def make_parser() -> argparse.ArgumentParser:
    from .cache import DEFAULT_MAX_BYTES

    parser = _Parser(prog="coefpack", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action=_VersionAction, help="print the version and exit")
    _add_verbosity(parser, default=False)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("build", help="build a campaign folder into a pack")
    p.add_argument("campaign_dir", type=Path, help="campaign folder (holds campaign.toml)")
    p.add_argument("--out", type=Path, help="pack folder to write (default fits/<campaign>/)")
    p.add_argument("--cache", type=Path, default=Path("fits/.cache"), help="stage cache (default fits/.cache)")
    p.add_argument("--no-cache", action="store_true", help="run every stage")
    p.set_defaults(func=_build)

    p = sub.add_parser("verify", help="verify a pack: manifest, schemas, models, conformance vectors")
    p.add_argument("pack", type=Path, help="pack folder or archive (.zip)")
    p.add_argument("--json", action="store_true", help="print what was checked as JSON")
    p.set_defaults(func=_verify)

    p = sub.add_parser("show", help="summarize a pack")
    p.add_argument("pack", type=Path, help="pack folder or archive (.zip)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=_show)

    p = sub.add_parser("archive", help="write a pack folder as one deterministic .zip file")
    p.add_argument("pack", type=Path, help="pack folder to archive")
    p.add_argument("out", type=Path, help="archive to write (.zip)")
    p.set_defaults(func=_archive)

    p = sub.add_parser("cache", help="manage the stage cache")
    cache_sub = p.add_subparsers(dest="cache_command", required=True, parser_class=_Parser,
                                 help="what to do with the cache")
    p = cache_sub.add_parser("prune", help="remove least recently used entries beyond a size cap")
    p.add_argument("--cache", type=Path, default=Path("fits/.cache"), help="stage cache (default fits/.cache)")
    p.add_argument("--max-mb", type=finite_float(0.0, 1e9),
                   help=f"size cap in MiB (default $COEFPACK_CACHE_MAX_MB, else {DEFAULT_MAX_BYTES / 2**20:g}; "
                        "0 empties the cache)")
    p.set_defaults(func=_cache_prune)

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
    _add_verbosity_everywhere(sub)
    return parser


def _add_verbosity_everywhere(sub) -> None:
    for command in sub.choices.values():
        _add_verbosity(command, default=argparse.SUPPRESS)
        for action in command._actions:  # nested subcommands (`coefpack cache prune -q`)
            if isinstance(action, argparse._SubParsersAction):
                _add_verbosity_everywhere(action)


def _missing_extra(command: str, exc: ModuleNotFoundError) -> str | None:
    """One line naming the extra to install, when ``exc`` is a third-party library missing."""
    library = (exc.name or "").split(".")[0]
    if not library or library == "coefpack" or command not in EXTRA_OF_COMMAND:
        return None
    extra = EXTRA_OF_COMMAND[command]
    return f"coefpack {command} needs {library}, which is not installed: pip install 'coefpack[{extra}]'"


def _complete(parser) -> None:
    """Shell completion (argcomplete, in ``[build]``): ``eval "$(register-python-argcomplete coefpack)"``.

    Does nothing unless the shell asked for completions (argcomplete's own ``_ARGCOMPLETE``
    variable: the import alone costs every command importlib.metadata), and nothing without argcomplete.
    """
    import os

    if "_ARGCOMPLETE" not in os.environ:
        return
    try:
        import argcomplete
    except ModuleNotFoundError:
        return
    argcomplete.autocomplete(parser)


def main(argv=None) -> int:
    parser = make_parser()
    _complete(parser)
    args = parser.parse_args(argv)
    level = logging.ERROR if args.quiet else logging.DEBUG if args.verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s: %(message)s", stream=sys.stderr)
    if args.verbose:
        logging.getLogger("coefpack").setLevel(logging.DEBUG)
    with warnings.catch_warnings():
        # A numeric warning (numpy's "divide by zero" ...) is one log line, silenced by -q; its
        # default form is two lines with source code, which would bury the one-line error.
        warnings.showwarning = _log_warning
        status = _run(args)
    # A failed command leaves its traceback's frames in reference cycles; freed only by the
    # interpreter's last collection, after pyarrow's thread pool is gone, they abort the
    # process (status 134, "terminate called without an active exception", apache/arrow#34314).
    gc.collect()
    return status


def _run(args) -> int:
    try:
        return int(args.func(args) or 0)
    except CoefpackError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # read-only target, permission denied, disk full ...: the path and the reason
        print(f"error: {_os_error_line(exc, getattr(args, 'out', None))}", file=sys.stderr)
        return 1
    except ModuleNotFoundError as exc:  # a command whose extra is not installed
        message = _missing_extra(args.command, exc)
        if message is None:
            raise
        print(f"error: {message}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted; nothing was installed", file=sys.stderr)
        return 130


def _log_warning(message, category, filename, lineno, file=None, line=None) -> None:
    log.warning("%s: %s (%s:%d)", category.__name__, message, Path(filename).name, lineno)


def _os_error_line(exc: OSError, out) -> str:
    """One line naming the path: the error's own, else the command's output (a full disk has none)."""
    paths = [str(f) for f in (exc.filename, exc.filename2) if f is not None] or ([f"writing {out}"] if out else [])
    return f"{' -> '.join(paths) + ': ' if paths else ''}{exc.strerror or exc}"


if __name__ == "__main__":
    sys.exit(main())
