"""Ingest: a campaign folder to validated tables in canonical units.

Implements the raw-data contract (docs/raw-data.md): every file named in
``campaign.toml`` is read once, hashed (SHA-256 of its bytes, for provenance)
and validated; the first error stops the build with file, line and column.
"""

from __future__ import annotations

import hashlib
from pathlib import Path, PurePosixPath

import numpy as np
import pandas as pd

from .campaign import load_campaign_config, CAMPAIGN_FILE
from .csvfile import Columns, read_csv
from .errors import DataError
from .records import Campaign, Exclusion, Sailplan, Table

WT_FORCES = ("awa_deg", "aws_mps", "fd_n", "fl_n", "fs_n", "md_nm", "ml_nm", "ms_nm")
WT_COEFFICIENTS = ("awa_deg", "cl", "cd", "cs", "md", "ml", "ms")
WT_OPTIONAL = ("twist_deg", "flat")
WT_TABLE = ("awa_deg", "cl", "cd")               # published tables: moments, cs and a sail column optional
WT_TABLE_OPTIONAL = ("cs", "md", "ml", "ms")
FOIL_REQUIRED = ("u_mps", "leeway_deg", "pitch_deg", "fly_mm", "lift_n", "drag_n", "side_n")
FOIL_OPTIONAL = ("heel_deg",)
HULL_REQUIRED = ("u_mps", "buoyancy_m3", "resistance_n")
HULL_OPTIONAL = ("sinkage_m", "trim_deg")
SECTION_COLUMNS = ("x_le_m", "y_le_m", "z_le_m", "x_te_m", "y_te_m", "z_te_m")
#: Largest raw file read (CSV or sail-plan mesh), checked before reading it: the
#: demo's largest is 0.2 MB; a 200 MB file once took 18 minutes and 10 GB of
#: memory before a QA gate refused it. Larger data sets are split or thinned.
MAX_FILE_BYTES = 32 * 2**20


def _frame(columns: dict[str, np.ndarray]) -> pd.DataFrame:
    return pd.DataFrame({k: v for k, v in columns.items()})


def _numeric_block(cols: Columns, names, required: bool) -> dict[str, np.ndarray]:
    out = {}
    for name in names:
        values = cols.numeric(name, required=required)
        if values is not None:
            out[name] = values
    return out


def _used(cols: Columns, names) -> set[str]:
    return {cols.find(n, required=False) for n in names} - {None}


def read_windtunnel(path: str, data: bytes, rho_air_kgm3: float, noise_free: bool = False) -> Table:
    """A wind-tunnel file, in the forces form or the coefficients form (or, ``noise_free``, the table form)."""
    cols = Columns(read_csv(path, data))
    has_forces = all(cols.has(n) for n in WT_FORCES)
    has_coefs = all(cols.has(n) for n in WT_COEFFICIENTS)
    if noise_free and not has_forces and all(cols.has(n) for n in WT_TABLE):
        return _read_table_form(path, cols)
    if not (has_forces or has_coefs):
        missing_f = [n for n in WT_FORCES if not cols.has(n)]
        missing_c = [n for n in WT_COEFFICIENTS if not cols.has(n)]
        form, missing = (("forces", missing_f) if len(missing_f) <= len(missing_c) else
                         ("coefficients", missing_c))
        table = ("; a published table of awa_deg, cl, cd is read with [windtunnel] noise_free = true"
                 if form == "coefficients" and all(cols.has(n) for n in WT_TABLE) else "")
        raise DataError(path, f"neither the forces nor the coefficients form: the {form} form lacks "
                        f"{', '.join(missing)}{table}", line=cols.raw.header_line)
    names = WT_FORCES if has_forces else WT_COEFFICIENTS
    values = _numeric_block(cols, names, required=True)
    values.update(_numeric_block(cols, WT_OPTIONAL, required=False))
    used = _used(cols, names + WT_OPTIONAL) | {"sail_set", "point_id", "rho_kgm3"}
    # One tack, measured from the bow: a typo here would silently widen the range the VPP trusts.
    cols.require_range("awa_deg", values["awa_deg"], 0.0, 180.0, "apparent wind angle from the bow")
    if has_forces:
        cols.require_positive("aws_mps", values["aws_mps"])
        rho = cols.numeric("rho_kgm3", required=False)
        if rho is None:
            rho = np.full(len(cols.raw.rows), float(rho_air_kgm3))
        else:
            cols.require_range("rho_kgm3", rho, 0.5, 2.0, "air density in kg/m^3")
        values["rho_kgm3"] = rho
    n = len(cols.raw.rows)
    sail_set = cols.text("sail_set") if "sail_set" in cols.raw.header else np.full(n, PurePosixPath(path).stem, dtype=object)
    empty = sail_set == ""
    if empty.any():
        row = int(np.flatnonzero(empty)[0])
        raise DataError(path, "empty sail_set", line=int(cols.raw.lines[row]), column="sail_set")
    frame = {"sail_set": sail_set}
    point_id = cols.identifiers("point_id", required=False)
    if point_id is not None:
        frame["point_id"] = point_id
    frame.update(values)
    frame.update(cols.extra(used))
    kind = "windtunnel-forces" if has_forces else "windtunnel-coefficients"
    return Table(path, _frame(frame), cols.raw.lines, kind)


def _read_table_form(path: str, cols: Columns) -> Table:
    """A published coefficient table (``awa_deg, cl, cd``; ``sail`` per sail, moments optional)."""
    values = _numeric_block(cols, WT_TABLE, required=True)
    values.update(_numeric_block(cols, WT_TABLE_OPTIONAL, required=False))
    cols.require_range("awa_deg", values["awa_deg"], 0.0, 180.0, "apparent wind angle from the bow")
    n = len(cols.raw.rows)
    frame = {"sail_set": cols.text("sail_set") if "sail_set" in cols.raw.header
             else np.full(n, PurePosixPath(path).stem, dtype=object)}
    for name in ("sail_set", "sail"):
        if name in cols.raw.header:
            text = cols.text(name)
            empty = np.flatnonzero(text == "")
            if empty.size:
                raise DataError(path, f"empty {name}", line=int(cols.raw.lines[empty[0]]), column=name)
            frame[name] = text
    frame.update(values)
    used = _used(cols, WT_TABLE + WT_TABLE_OPTIONAL) | {"sail_set", "sail"}
    frame.update(cols.extra(used))
    return Table(path, _frame(frame), cols.raw.lines, "windtunnel-table")


def read_foil(path: str, data: bytes) -> tuple[Table, list[Exclusion]]:
    """A foil CFD matrix; unconverged cases are dropped and returned as exclusions."""
    cols = Columns(read_csv(path, data))
    case_id = cols.identifiers("case_id", required=True)
    values = _numeric_block(cols, FOIL_REQUIRED, required=True)
    values.update(_numeric_block(cols, FOIL_OPTIONAL, required=False))
    cols.require_positive("u_mps", values["u_mps"])
    converged = cols.boolean("converged")
    used = _used(cols, FOIL_REQUIRED + FOIL_OPTIONAL) | {"case_id", "converged"}
    frame = _frame({"case_id": case_id, **values, **cols.extra(used)})
    keep = np.ones(len(frame), bool) if converged is None else converged
    exclusions = [Exclusion(path, int(cols.raw.lines[i]), str(case_id[i]), "converged = false")
                  for i in np.flatnonzero(~keep)]
    if not keep.any():
        raise DataError(path, "every case is marked converged = false; nothing to fit")
    return Table(path, frame[keep].reset_index(drop=True), cols.raw.lines[keep], "foil"), exclusions


def read_hull(path: str, data: bytes) -> Table:
    cols = Columns(read_csv(path, data))
    case_id = cols.identifiers("case_id", required=True)
    values = _numeric_block(cols, HULL_REQUIRED, required=True)
    values.update(_numeric_block(cols, HULL_OPTIONAL, required=False))
    for name in HULL_REQUIRED:
        cols.require_positive(name, values[name])
    used = _used(cols, HULL_REQUIRED + HULL_OPTIONAL) | {"case_id"}
    return Table(path, _frame({"case_id": case_id, **values, **cols.extra(used)}), cols.raw.lines, "hull")


def read_sections(path: str, data: bytes) -> Table:
    cols = Columns(read_csv(path, data))
    if "surface" not in cols.raw.header:
        raise DataError(path, "required column 'surface' is missing", line=cols.raw.header_line)
    surface = cols.text("surface")
    if (surface == "").any():
        row = int(np.flatnonzero(surface == "")[0])
        raise DataError(path, "empty surface name", line=int(cols.raw.lines[row]), column="surface")
    values = _numeric_block(cols, SECTION_COLUMNS, required=True)
    values.update(_numeric_block(cols, ("camber",), required=False))
    used = _used(cols, SECTION_COLUMNS + ("camber",)) | {"surface"}
    return Table(path, _frame({"surface": surface, **values, **cols.extra(used)}), cols.raw.lines, "sailplan")


def read_sweep(path: str, data: bytes, inputs, outputs) -> Table:
    cols = Columns(read_csv(path, data))
    values = _numeric_block(cols, tuple(inputs) + tuple(outputs), required=True)
    if "awa_deg" in values:
        cols.require_range("awa_deg", values["awa_deg"], 0.0, 180.0, "apparent wind angle from the bow")
    case_id = cols.identifiers("case_id", required=False)
    used = _used(cols, tuple(inputs) + tuple(outputs)) | {"case_id"}
    frame = ({"case_id": case_id} if case_id is not None else {}) | values | cols.extra(used)
    return Table(path, _frame(frame), cols.raw.lines, "sweep")


def ingest(root: str | Path) -> Campaign:
    """Validate a whole campaign folder.

    Raises
    ------
    DataError
        The first problem found, with file, line and column.
    """
    root = Path(root)
    config = load_campaign_config(root)
    hashes: dict[str, str] = {}

    def load(rel: str) -> tuple[str, bytes]:
        size = (root / rel).stat().st_size
        if size > MAX_FILE_BYTES:
            raise DataError(str(root / rel), f"{size / 2**20:.1f} MB; a raw file may hold at most "
                            f"{MAX_FILE_BYTES / 2**20:g} MB (split it into several files or thin the matrix)")
        data = (root / rel).read_bytes()
        hashes[rel] = hashlib.sha256(data).hexdigest()
        return str(root / rel), data

    hashes[CAMPAIGN_FILE] = hashlib.sha256((root / CAMPAIGN_FILE).read_bytes()).hexdigest()

    windtunnel = ()
    if config.windtunnel is not None:
        windtunnel = tuple(_relabel(read_windtunnel(*load(f), config.boat.rho_air_kgm3,
                                                    noise_free=config.windtunnel.noise_free), f)
                           for f in config.windtunnel.files)

    foils, exclusions = {}, []
    for foil in config.foils:
        table, excluded = read_foil(*load(foil.file))
        foils[foil.name] = _relabel(table, foil.file)
        exclusions += [Exclusion(foil.file, e.line, e.case_id, e.reason) for e in excluded]

    hull = _relabel(read_hull(*load(config.hull.file)), config.hull.file) if config.hull else None

    sailplan = None
    if config.sailplan is not None:
        rel = config.sailplan.file
        full, data = load(rel)
        if PurePosixPath(rel).suffix.lower() == ".csv":
            table = _relabel(read_sections(full, data), rel)
            sailplan = Sailplan(rel, table.frame, lines=tuple(int(n) for n in table.lines))
        else:
            sailplan = Sailplan(rel, None, mesh_path=str(Path(full).resolve()))

    sweeps = {s.name: _relabel(read_sweep(*load(s.file), s.inputs, s.outputs), s.file) for s in config.sweeps}

    return Campaign(root=str(root), config=config, windtunnel=windtunnel, foils=foils, hull=hull,
                    sailplan=sailplan, sweeps=sweeps, exclusions=tuple(exclusions),
                    raw_sha256=dict(sorted(hashes.items())))


def _relabel(table: Table, rel: str) -> Table:
    """Name tables by their path relative to the campaign folder (stable in packs)."""
    return Table(rel, table.frame, table.lines, table.kind)
