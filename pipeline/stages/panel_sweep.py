"""Panel sweeps as a campaign stage (issue 18 item 5): the lattice over a trim grid, fitted like a ``[[sweep]]``.

Seed 001 (Hamburg University of Technology, panMARE group, "AC75 Aerodynamic
Performance Prediction via BEM", c. 2024, sec. 6-7) ran its panel code over a
grid of trim controls and fitted response surfaces to the results. A
campaign's ``[[panel_sweep]]`` does the same inside ``coefpack build``:

1. this stage runs :func:`coefpack.panel.sweep.solve_geometry` (the function
   behind ``coefpack sweep``) on the ``[sailplan]``'s sections at every
   ``twist_deg`` of the grid, one lattice and one LU factorization per
   geometry and a back-substitution per ``awa_deg``; the rows are what
   ``coefpack sweep ... --out bem/NAME.csv`` writes, value for value;
2. the sweeps stage (which ``needs`` this one) fits them into
   ``surface/<name>`` with its cross-validation figures, exactly as it fits a
   ``[[sweep]]`` file with the same columns (:func:`sweep_config`,
   :func:`sweep_table`), the folds grouped by geometry (leave one twist out).

The generated table is never written into the campaign folder
(``raw_data/`` is the user's, and a build reads it only): it lives in the
stage cache and in the pack, as the QA document ``panel-sweep/<name>``
(every row, the lattice settings, the reference area), so the surface's data
stay inspectable and the build stays a pure function of the campaign.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict

import numpy as np

from coefpack.pipeline.errors import DataError
from coefpack.pipeline.records import Campaign, PanelSweepConfig, SweepConfig, Table

INPUTS = ("awa_deg", "twist_deg")
L_REF_M = 1.0      # the sweep file's moment reference length (coefpack.panel.sweep)


def sweep_spec(campaign: Campaign, config: PanelSweepConfig):
    """The :class:`coefpack.panel.sweep.SweepSpec` of one ``[[panel_sweep]]`` (its numbers' settings):
    the ``[sailplan]``'s lattice kind, and its wake and booking unless the sweep names its own."""
    from coefpack.panel.sweep import SweepSpec

    sailplan = campaign.config.sailplan
    return SweepSpec(sections_file=sailplan.file, sections_sha256=campaign.raw_sha256[sailplan.file],
                     awa_deg=tuple(config.awa_deg), twist_deg=tuple(config.twist_deg),
                     mirror_z_m=sailplan.mirror_z_m, n_chord=config.n_chord, n_span=config.n_span,
                     wake=config.wake, forces=config.forces, lattice=sailplan.lattice)


def run_panel_sweep(campaign: Campaign, config: PanelSweepConfig) -> dict:
    """Every row of one panel sweep and its settings: the JSON document this stage caches and packs.

    Raises
    ------
    DataError
        Bad sail-plan geometry, or an onset of the grid the lattice cannot solve (a wake running
        along another sail, an onset from abaft a trailing edge), named against ``campaign.toml``.
    """
    from coefpack.panel.solver import IllPosedWakeError
    from coefpack.panel.sweep import OUTPUTS, reference_area_m2, solve_geometry
    from coefpack.pipeline.stages.twist import load_sections

    spec = sweep_spec(campaign, config)
    sections = load_sections(campaign.sailplan)
    rows = []
    for twist in spec.twist_deg:
        try:
            rows += solve_geometry(sections, spec, twist)
        except IllPosedWakeError as exc:
            raise DataError("campaign.toml", f"[[panel_sweep]] '{config.name}': {exc.reason}") from exc
    columns = INPUTS + OUTPUTS
    return {"name": config.name, "spec": json.loads(json.dumps(asdict(spec))),
            "reference_area_m2": reference_area_m2(sections, spec), "reference_length_m": L_REF_M,
            "columns": list(columns), "rows": [[float(r[c]) for c in columns] for r in rows],
            "factorizations": len(spec.twist_deg),
            "method": "coefpack.panel vortex lattice over the trim grid (coefpack.panel.sweep.solve_geometry: "
                      "one LU per twist, a back-substitution per onset); cf on q A_ref, cm about the origin "
                      "on q A_ref L_ref (L_ref = 1 m), boat axes"}


def run_panel_sweeps(campaign: Campaign) -> dict:
    """The stage's one task: every ``[[panel_sweep]]`` of the campaign, by name."""
    return {"tables": {c.name: run_panel_sweep(campaign, c) for c in campaign.config.panel_sweeps}}


def table_sha256(table_doc: dict) -> str:
    """Content hash of a generated table (the cache key of the surface fitted to it)."""
    return hashlib.sha256(json.dumps(table_doc, sort_keys=True).encode()).hexdigest()


def sweep_config(config: PanelSweepConfig, table_doc: dict) -> SweepConfig:
    """The ``[[sweep]]`` this panel sweep is: inputs ``awa_deg, twist_deg``, its outputs, the lattice's
    ``A_ref`` and ``L_ref``, moments about the origin, folds grouped by geometry (``twist_deg``)."""
    return SweepConfig(name=config.name, file=f"panel_sweep/{config.name}", inputs=INPUTS,
                       outputs=tuple(config.outputs), reference_area_m2=float(table_doc["reference_area_m2"]),
                       reference_length_m=float(table_doc["reference_length_m"]), model=config.model,
                       groups=("twist_deg",))


def sweep_table(config: PanelSweepConfig, table_doc: dict) -> Table:
    """The generated rows as the sweeps stage reads a sweep file: a :class:`records.Table` of the
    inputs and outputs, its ``lines`` the row numbers the CSV of ``coefpack sweep`` would give them
    (header lines 1-3)."""
    import pandas as pd

    values = np.asarray(table_doc["rows"], dtype=float)
    columns = table_doc["columns"]
    keep = INPUTS + tuple(config.outputs)
    frame = pd.DataFrame({"case_id": [f"sw-{k + 1:05d}" for k in range(len(values))],
                          **{c: values[:, columns.index(c)] for c in keep}})
    return Table(f"panel_sweep/{config.name}", frame, np.arange(len(values), dtype=np.int64) + 4, "sweep")
