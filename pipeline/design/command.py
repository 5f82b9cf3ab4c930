"""`coefpack design`: the family table, the run, and the case file in the raw-data contract (docs/raw-data.md)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import CoefpackError
from .aero import AERO_INPUTS, design_aero
from .criteria import RANDOM_DRAWS, Design
from .foil import FOIL_INPUTS, FOIL_OUTPUTS, design_foil
from .surface import design_surface
from .vmg import design_foil_for_vmg

TUNNEL_MEASURED = ("aws_mps", "rho_kgm3", "fd_n", "fl_n", "fs_n", "md_nm", "ml_nm", "ms_nm")


@dataclass(frozen=True)
class Family:
    """How ``coefpack design`` designs for one model family and writes its cases."""

    design: Callable          # (pack, name, runs, candidates) -> Design
    inputs: tuple[str, ...]   # candidate columns (``--candidates``)
    fixed: Callable           # name -> {column: value} written on every case
    outputs: tuple[str, ...]  # contract columns left empty
    what: str                 # the runs' kind, for the note
    id_column: str            # the contract's name of a run's identifier


FAMILIES = {
    "foil": Family(lambda pack, name, runs, cands: design_foil(pack, name=name, runs=runs, candidates=cands),
                   FOIL_INPUTS, lambda name: {}, FOIL_OUTPUTS, "CFD runs", "case_id"),
    "aero": Family(lambda pack, name, runs, cands: design_aero(pack, sail_set=name, runs=runs, candidates=cands),
                   AERO_INPUTS, lambda name: {"sail_set": name}, TUNNEL_MEASURED,
                   "tunnel points at the reference trim (flat 1, twist 0), speed and density as measured", "point_id"),
    # a sweep's inputs and outputs are its own (the surface document's): empty here, read from the pack
    "surface": Family(lambda pack, name, runs, cands: design_surface(pack, name=name, runs=runs, candidates=cands),
                      (), lambda name: {}, (), "sweep points (bem/ file)", "case_id"),
}


def write_cases_csv(design: Design, *, family: Family, name: str, note: str,
                    outputs: tuple[str, ...] | None = None) -> bytes:
    """The designed cases in the family's raw-data contract (docs/raw-data.md), outputs empty.

    ``outputs`` overrides the family's output columns (a sweep's are its own).
    """
    fixed, outputs = family.fixed(name), tuple(outputs or family.outputs)
    lines = [f"# {note}", f"# {family.what}: {', '.join(outputs)} to be filled by the runs",
             ",".join((family.id_column, *fixed, *design.inputs, *outputs))]
    for i, row in enumerate(design.cases(), start=1):
        lines.append(",".join([f"design-{i:04d}", *map(str, fixed.values())] + [f"{v:.12g}" for v in row]
                              + [""] * len(outputs)))
    return ("\n".join(lines) + "\n").encode()


def run_design(args) -> int:
    import json

    from ..pack.reader import load_pack

    family_name, _, name = args.model.partition("/")
    if family_name not in FAMILIES or not name:
        raise CoefpackError(f"design: --model {args.model}: one of foil/<name>, aero/<sail set> "
                            "or surface/<sweep>")
    family = FAMILIES[family_name]
    if args.target == "vmg" and (family_name != "foil" or args.boat is None):
        raise CoefpackError("design: --for vmg designs foil/<name> models and needs --boat B.toml")
    from ..outputs import check_target

    check_target(args.out, "cases")  # before any work; never a file that exists, never in fits/releases/
    pack = load_pack(args.pack)
    if args.model not in pack.models:
        raise CoefpackError(f"design: {args.pack} holds no model {args.model} (it has {', '.join(pack.models)})")
    columns = family.inputs or tuple(pack.document(args.model)["inputs"])
    candidates = _read_candidates(args.candidates, columns) if args.candidates else None
    vmg = None
    if args.target == "vmg":
        design, vmg = design_foil_for_vmg(pack, name=name, runs=args.runs, boat=args.boat, tws_kts=args.tws_kts,
                                          candidates=candidates)
    else:
        design = family.design(pack, name, args.runs, candidates)
    note = (f"{args.runs} designed runs for {args.model} of {pack.campaign} {pack.version} "
            f"(manifest sha256 {pack.sha256[:16]}), coefpack design")
    outputs = family.outputs or tuple(pack.document(args.model)["outputs"])
    _write_new(args.out, write_cases_csv(design, family=family, name=name, note=note, outputs=outputs))
    summary = design.summary() | ({"for": "vmg", **vmg} if vmg else {"for": "coefficients"})
    if args.json:
        print(json.dumps(summary, indent=1, sort_keys=True))
        return 0
    print(f"wrote {args.out}: {args.runs} cases from {summary['candidates']} candidates")
    print(f"predicted reduction ({design.criterion}):")
    print(f"  designed {design.designed['overall']:.2%}  "
          + "  ".join(f"{k} {v:.2%}" for k, v in design.designed["per_quantity"].items()))
    print(f"  random   {design.random_mean:.2%} +- {design.random_std:.2%} ({RANDOM_DRAWS} draws)")
    print(f"  grid     {design.grid['overall']:.2%} (space-filling maximin)")
    if vmg:
        print(f"VMG optima weighed ({len(vmg['optima'])}), their SD from {args.model} before the runs (kts): "
              + ", ".join(f"TWS {o['tws_kts']:g} {'up' if o['direction'] > 0 else 'down'} {sd:.3f}"
                          for o, sd in zip(vmg["optima"], vmg["vmg_sd_before_kts"])))
    return 0


def _read_candidates(path: Path, columns: tuple[str, ...]) -> np.ndarray:
    import pandas as pd

    from ..errors import DataError

    try:
        frame = pd.read_csv(path, comment="#")
    except (OSError, ValueError) as exc:
        raise DataError(str(path), f"cannot read candidates: {exc}") from None
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise DataError(str(path), f"missing column(s) {', '.join(missing)}", line=1, column=missing[0])
    values = frame[list(columns)].to_numpy(float)
    bad = np.argwhere(~np.isfinite(values))
    if bad.size:
        row, col = bad[0]
        raise DataError(str(path), "not a finite number", line=int(row) + 2, column=columns[col])
    return values


def _write_new(path: Path, data: bytes) -> None:
    """Create ``path`` exclusively (never replacing a file), written in full or not at all."""
    import os

    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        path.unlink(missing_ok=True)
        raise
