"""The demo rig under each lattice convention (docs/panel.md, issue 18 items 1 and 7).

    .venv/bin/python bench/panel_conventions.py

Prints cl, cdi, z_ce and the lift shares at awa 25 deg (10 x 40 per sail, image plane
z = 0) of the demo rig and of its main alone, and the twist stage's rates (dcd/dtwist, dvce/dtwist at cl_ref) under every
combination of ``lattice``, ``wake`` and ``forces`` (a horseshoe lattice has bound legs
only, so its two bookings coincide and one is run); a combination the lattice refuses
prints why.
"""

from __future__ import annotations

import itertools
from dataclasses import replace
from pathlib import Path

from coefpack.errors import CoefpackError
from coefpack.panel import forces, geometry
from coefpack.panel.solver import OnsetFlow
from coefpack.pipeline.ingest import ingest
from coefpack.pipeline.stages.twist import fit_twist_rates

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGN = ROOT / "raw_data" / "nacra17-demo"


def main() -> None:
    demo = geometry.read_sections_csv(CAMPAIGN / "geometry" / "sailplan.csv")
    campaign = ingest(CAMPAIGN)
    # The demo rig, and its main alone: the body-axis wake of the demo jib runs along the main.
    for rig, surfaces in (("main+jib", None), ("main", ("main",))):
        sections = demo if surfaces is None else geometry.Sections(demo.path, tuple(demo.surface(n) for n in surfaces))
        for lattice, wake, booking in itertools.product(("ring", "horseshoe", "planar"), ("onset", "body"), ("all", "spanwise")):
            if lattice != "ring" and booking == "all":
                continue
            label = f"{rig:8s} lattice {lattice:9s} wake {wake:5s} forces {booking:8s}"
            try:
                r = forces.run_case(sections, OnsetFlow(awa_deg=25.0), mirror_z_m=0.0, wake=wake, forces=booking,
                                    lattice=lattice).result
                config = replace(campaign.config.sailplan, wake=wake, forces=booking, lattice=lattice)
                rates, _ = fit_twist_rates(campaign.sailplan, campaign.config.boat, config, surfaces=surfaces)
            except CoefpackError as exc:
                print(f"{label} refused: {exc}")
                continue
            share = r.lift_share.get("jib", float("nan"))
            print(f"{label} cl {r.cl:.5f} cdi {r.cdi:.6f} z_ce {r.z_ce_m:.4f} m jib share {share:.4f} | "
                  f"cl_ref {rates.cl_ref:.4g} awa {rates.awa_deg:.3f} dcd/dT {rates.dcd_dtwist_per_deg:.4e} "
                  f"dvce/dT {rates.dvce_dtwist_per_deg:.4e}", flush=True)


if __name__ == "__main__":
    main()
