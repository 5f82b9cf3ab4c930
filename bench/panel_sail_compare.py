"""coefpack against the AeroSandbox and AVL sail references under each convention (docs/panel.md table).

    .venv/bin/python bench/panel_sail_compare.py [--reference asb|avl] [--lattice ring horseshoe]

Reads ``tests/data/panel_sail_reference.json`` (AeroSandbox, ``bench/asb_sail_reference.py``)
or ``tests/data/panel_sail_avl_reference.json`` (AVL 3.32, ``bench/avl_sail_reference.py``).
For every case and every (lattice, wake, forces) combination, coefpack is run on the
reference's three lattices, on the reference's area (the sails' trapezoids), and
Richardson-extrapolated by the reference's own rule; printed are the differences in cl,
cdi, z_ce at the fixed angle and in the trimmed angle (cl 1), cdi, z_ce. A combination the
lattice refuses prints why.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from asb_reference import richardson  # noqa: E402  (the reference's own extrapolation, for like with like)
from asb_sail_reference import sail_sections  # noqa: E402

from coefpack.errors import CoefpackError  # noqa: E402
from coefpack.panel import forces  # noqa: E402
from coefpack.panel.solver import OnsetFlow  # noqa: E402

REFERENCES = {"asb": "panel_sail_reference.json", "avl": "panel_sail_avl_reference.json"}


def trapezoid_area_m2(sections) -> float:
    """The references' area: chord times height of each surface's trapezoids."""
    return float(sum(0.5 * np.sum((s.chord_m[1:] + s.chord_m[:-1]) * np.diff(s.le_m[:, 2]))
                     for s in sections.surfaces))


def compare(case: dict, cl_target: float, **conventions) -> dict:
    """Extrapolated differences of coefpack under ``conventions`` from one reference case."""
    sections = sail_sections(case)
    fixed, trim = [], []
    for run in case["runs"]:
        kw = dict(mirror_z_m=0.0, n_chord=run["n_chord"], n_span=run["n_span"],
                  reference_area_m2=trapezoid_area_m2(sections), **conventions)
        r = forces.run_case(sections, OnsetFlow(awa_deg=case["alpha_deg"]), **kw).result
        t = forces.run_case(sections, OnsetFlow(awa_deg=case["alpha_deg"]), cl_target=cl_target, **kw).result
        fixed.append((r.cl, r.cdi, r.z_ce_m))
        trim.append((t.awa_deg, t.cdi, t.z_ce_m))
    e = [richardson([f[k] for f in fixed])["value"] for k in range(3)]
    et = [richardson([f[k] for f in trim])["value"] for k in range(3)]
    a, tr = case["extrapolated"]["at_alpha"], case["extrapolated"]["trimmed"]
    return {"cl_rel": e[0] / a["cl"]["value"] - 1, "cdi_rel": e[1] / a["cdi"]["value"] - 1,
            "z_ce_m": e[2] - a["z_ce_m"]["value"], "trim_alpha_deg": et[0] - tr["alpha_deg"]["value"],
            "trim_cdi_rel": et[1] / tr["cdi"]["value"] - 1, "trim_z_ce_m": et[2] - tr["z_ce_m"]["value"]}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", choices=sorted(REFERENCES), default="asb")
    parser.add_argument("--lattice", nargs="+", choices=("ring", "horseshoe", "planar"),
                        default=["ring", "horseshoe", "planar"])
    args = parser.parse_args(argv)
    ref = json.loads((ROOT / "tests" / "data" / REFERENCES[args.reference]).read_text(encoding="utf-8"))
    for case in ref["cases"]:
        for lattice, wake, booking in itertools.product(args.lattice, ("body", "onset"), ("spanwise", "all")):
            if lattice != "ring" and booking == "all":
                continue        # a horseshoe lattice has bound legs only: both bookings coincide
            label = f"{case['name']:32s} {lattice:9s} {wake:5s} {booking:8s}"
            try:
                d = compare(case, ref["cl_target"], lattice=lattice, wake=wake, forces=booking)
            except CoefpackError as exc:
                print(f"{label} refused: {str(exc)[:120]}", flush=True)
                continue
            print(f"{label} cl {100 * d['cl_rel']:+.2f}% cdi {100 * d['cdi_rel']:+.2f}% zce {d['z_ce_m']:+.4f} m | "
                  f"alpha {d['trim_alpha_deg']:+.3f} deg cdi {100 * d['trim_cdi_rel']:+.2f}% "
                  f"zce {d['trim_z_ce_m']:+.4f} m", flush=True)


if __name__ == "__main__":
    main()
