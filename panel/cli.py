"""``coefpack panel``: ad-hoc vortex-lattice runs on a sail plan (sections CSV or mesh);
``coefpack sweep``: a lattice sweep over a trim grid into a sweep file (:mod:`coefpack.panel.sweep`).

    coefpack panel raw_data/nacra17-demo/geometry/sailplan.csv --awa-deg 25
    coefpack panel sailplan.stl --awa-deg 20 --cl 1.2 --twist-deg 10 --json --export-mesh rig.ply

Prints the lift coefficient, the Trefftz-plane induced drag coefficient, the
centre-of-effort height, the span efficiency, each surface's share of the lift
and the apparent wind angle actually used (with ``--cl`` it is solved for,
``--awa-deg`` being the start). The image plane defaults to the campaign's
``[sailplan] mirror_z_m`` when the file sits in a campaign folder
(``<campaign>/geometry/...`` next to ``campaign.toml``; no key there means no
image), else to the contract's water plane ``z = 0``; ``--wake``, ``--forces`` and
``--lattice`` default to that ``[sailplan]``'s ``wake``, ``forces`` and ``lattice``, else
``onset``, ``all`` and ``ring``.
"""

from __future__ import annotations

import argparse
import json
import tomllib
from pathlib import Path

from coefpack.cli_args import finite_float, positive_int
from coefpack.errors import DataError

DEFAULT_MIRROR_Z_M = 0.0  # docs/raw-data.md: z is measured up from the water plane


def add_parser(subparsers) -> None:
    """Register ``coefpack panel`` and ``coefpack sweep`` (called by coefpack.pipeline.cli)."""
    add_sweep_parser(subparsers)
    p = subparsers.add_parser("panel", help="vortex-lattice run on a sail plan (sections CSV or mesh)")
    p.add_argument("sections_file", type=Path, help="geometry/sailplan.csv or a .stl/.obj/.ply mesh")
    p.add_argument("--awa-deg", type=finite_float(0.0, 180.0), required=True,
                   help="apparent wind angle (deg); with --cl the starting guess")
    p.add_argument("--cl", type=finite_float(), dest="cl_target", help="solve the onset angle for this lift coefficient")
    p.add_argument("--twist-deg", type=finite_float(), default=0.0,
                   help="twist every surface linearly, 0 at the foot to this much less incidence at the head")
    _lattice_arguments(p, "trailing legs along the onset flow (default) or aft along the body axis (AVL, "
                          "AeroSandbox)")
    p.add_argument("--json", action="store_true", help="print the result as JSON (with the loading)")
    p.add_argument("--export-mesh", type=Path, metavar="FILE",
                   help="write the lattice and its wake as a mesh (.ply, .stl, .obj, .glb)")


def _lattice_arguments(p, wake_help: str) -> None:
    """Image plane, lattice size and conventions: the same for ``panel`` and ``sweep``."""
    mirror = p.add_mutually_exclusive_group()
    mirror.add_argument("--mirror-z-m", type=finite_float(), help="height (m) of the image plane")
    mirror.add_argument("--no-mirror", action="store_true", help="no image plane")
    p.add_argument("--n-chord", type=positive_int, default=10, help="panels chordwise per surface (10)")
    p.add_argument("--n-span", type=positive_int, default=40, help="panels spanwise per surface (40)")
    p.add_argument("--wake", choices=("onset", "body"), help=wake_help + "; default the campaign's [sailplan] wake")
    p.add_argument("--forces", choices=("all", "spanwise"),
                   help="book the forces of all bound filaments (default) or of the spanwise ones only "
                        "(AVL, AeroSandbox); default the campaign's [sailplan] forces")
    p.add_argument("--lattice", choices=("ring", "horseshoe", "planar"),
                   help="vortex rings on the surface (default), a horseshoe per panel with legs straight from "
                        "its quarter chord (AeroSandbox), or horseshoes on flat chord lines with twist and camber "
                        "in the normals (AVL); default the campaign's [sailplan] lattice")


def _mirror_z_m(args):
    """The image plane of a run: none, the option's, or the campaign's (module docstring)."""
    if args.no_mirror:
        return None
    return args.mirror_z_m if args.mirror_z_m is not None else campaign_mirror_z_m(args.sections_file)


def _grid(text: str):
    from .sweep import parse_grid

    try:
        return parse_grid(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_sweep_parser(subparsers) -> None:
    """Register ``coefpack sweep`` (docs/panel.md, panel/sweep.py)."""
    p = subparsers.add_parser("sweep", help="vortex-lattice sweep over a trim grid into a [[sweep]] file")
    p.add_argument("sections_file", type=Path, help="geometry/sailplan.csv or a .stl/.obj/.ply mesh")
    p.add_argument("--grid", type=_grid, nargs="+", required=True, metavar="NAME=lo:hi:n",
                   help="awa_deg (onsets, one factorization per geometry) and twist_deg (geometries)")
    p.add_argument("--out", type=Path, required=True, help="sweep file to write or resume (bem/NAME.csv)")
    _lattice_arguments(p, "legs frozen along the middle onset of the grid (default) or along the body axis")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=positive_int, help="local worker processes (default: one per core)")
    where.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler, e.g. tcp://host:8786")
    p.set_defaults(func=run_sweep)


def run_sweep(args) -> int:
    """``coefpack sweep``: data errors propagate as CoefpackError (exit 1, one line)."""
    import hashlib
    import sys

    from .sweep import SweepSpec, run_sweep as sweep

    if not args.sections_file.is_file():
        raise DataError(str(args.sections_file), "no such file")
    grid = dict(args.grid)
    if len(grid) != len(args.grid):
        raise DataError("--grid", "a control is given twice")
    if "awa_deg" not in grid:
        raise DataError("--grid", "awa_deg is required (the onsets of every geometry)")
    bad = [v for v in grid["awa_deg"] if not 0.0 <= v <= 180.0]
    if bad:
        raise DataError("--grid", f"awa_deg must lie in [0, 180], not {bad[0]:g}")
    mirror_z_m = _mirror_z_m(args)
    spec = SweepSpec(sections_file=str(args.sections_file),
                     sections_sha256=hashlib.sha256(args.sections_file.read_bytes()).hexdigest(),
                     awa_deg=grid["awa_deg"],
                     twist_deg=grid.get("twist_deg", (0.0,)), mirror_z_m=mirror_z_m, n_chord=args.n_chord,
                     n_span=args.n_span, **_conventions(args))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    client = None
    if args.scheduler:
        from distributed import Client

        client = Client(args.scheduler)
    try:
        summary = sweep(spec, args.out, executor=client.get_executor() if client else None,
                        workers=args.workers, progress=sys.stderr.isatty())
    finally:
        if client is not None:
            client.close()
    print(f"wrote {args.out} ({summary['cases']} cases: {summary['computed']} computed, "
          f"{summary['resumed']} resumed)")
    return 0


def campaign_sailplan(sections_file: Path) -> dict | None:
    """The ``[sailplan]`` table of the campaign ``sections_file`` sits in (``{}`` if it has
    none), or None when the file is not in a campaign folder (module docstring)."""
    toml = Path(sections_file).resolve().parent.parent / "campaign.toml"
    if not toml.is_file():
        return None
    try:
        data = tomllib.loads(toml.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise DataError(str(toml), f"cannot read the campaign file: {exc}") from None
    return data.get("sailplan", {})


def campaign_mirror_z_m(sections_file: Path):
    """The image-plane height for ``sections_file`` (see the module docstring); None for no image."""
    sailplan = campaign_sailplan(sections_file)
    if sailplan is None:
        return DEFAULT_MIRROR_Z_M
    value = sailplan.get("mirror_z_m")
    return None if value is None else float(value)


def _conventions(args) -> dict:
    """``wake`` and ``forces``: the options', else the campaign's ``[sailplan]``, else the solver's."""
    sailplan = campaign_sailplan(args.sections_file) or {}
    out = {}
    for key, default, allowed in (("wake", "onset", ("onset", "body")), ("forces", "all", ("all", "spanwise")),
                                  ("lattice", "ring", ("ring", "horseshoe", "planar"))):
        value = getattr(args, key) or sailplan.get(key, default)
        if value not in allowed:
            raise DataError(str(Path(args.sections_file).resolve().parent.parent / "campaign.toml"),
                            f"[sailplan] {key} = {value!r}: expected one of {', '.join(allowed)}")
        out[key] = value
    return out


def _format(result, awa_start_deg: float, mirror_z_m, twist_deg: float, conventions: str) -> str:
    lines = [
        f"awa_deg            {result.awa_deg:.4f}" + ("" if result.awa_deg == awa_start_deg
                                                     else f"   (solved; start {awa_start_deg:g})"),
        f"cl                 {result.cl:.5f}",
        f"cdi                {result.cdi:.6f}",
        f"z_ce_m             {result.z_ce_m:.4f}",
        f"span_efficiency    {result.span_efficiency:.4f}",
        f"effective_span_m   {result.effective_span_m:.4f}",
    ]
    lines += [f"lift_share[{name}]".ljust(19) + f"{share:.4f}" for name, share in result.lift_share.items()]
    lines.append(f"panels {result.n_panels}, twist {twist_deg:g} deg, image plane "
                 + ("none" if mirror_z_m is None else f"z = {mirror_z_m:g} m") + f", {conventions}")
    return "\n".join(lines)


# Largest lattice (panels) a one-shot run solves through numpy's inverse instead of scipy's LU:
# it spares the 0.2-0.4 s import of scipy.linalg, and up to here the inverse's three times
# the LU's flops cost less than that (docs/panel.md "Factorizations").
INVERSE_MAX_PANELS = 2500


def _factorization(args, sections) -> str:
    """``"inverse"`` for one onset on a lattice of up to ``INVERSE_MAX_PANELS`` panels; a trim
    (``--cl``: several solves, and scipy.optimize's root finder anyway) takes the LU."""
    n_panels = args.n_chord * args.n_span * len(sections.surfaces)
    return "inverse" if args.cl_target is None and n_panels <= INVERSE_MAX_PANELS else "lu"


def run(args) -> int:
    """Run one case; data errors propagate as CoefpackError (exit 1, one line)."""
    from . import forces, geometry, mesh
    from .solver import OnsetFlow

    if not args.sections_file.is_file():
        raise DataError(str(args.sections_file), "no such file")
    sections = mesh.read_sections(args.sections_file)
    if args.twist_deg:
        sections = geometry.twisted(sections, args.twist_deg)
    mirror_z_m = _mirror_z_m(args)
    conventions = _conventions(args)
    case = forces.run_case(sections, OnsetFlow(awa_deg=args.awa_deg), mirror_z_m=mirror_z_m,
                           n_chord=args.n_chord, n_span=args.n_span, cl_target=args.cl_target,
                           factorization=_factorization(args, sections), **conventions)
    result = case.result
    if args.export_mesh is not None:
        mesh.export_mesh(case.solver.lattice, args.export_mesh, case.solver.leg_dir)
    if args.json:
        out = {"sections_file": str(args.sections_file), "twist_deg": args.twist_deg,
               "mirror_z_m": mirror_z_m, "n_chord": args.n_chord, "n_span": args.n_span,
               "cl_target": args.cl_target, "awa_start_deg": args.awa_deg,
               **conventions,
               "factorizations": case.factorizations, **result.to_dict()}
        print(json.dumps(out, indent=1, sort_keys=True))
    else:
        print(_format(result, args.awa_deg, mirror_z_m, args.twist_deg,
                      f"wake {conventions['wake']}, forces {conventions['forces']}, "
                      f"lattice {conventions['lattice']}"))
    return 0
