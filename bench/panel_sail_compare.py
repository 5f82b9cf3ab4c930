"""coefpack against the AeroSandbox sail references under each convention (docs/panel.md table).

    .venv/bin/python bench/panel_sail_compare.py       (reads tests/data/panel_sail_reference.json)

For every case of the reference file and every (wake, forces) pair, coefpack is run on the
reference's three lattices and Richardson-extrapolated like AeroSandbox; printed are the
differences in cl, cdi, z_ce at the fixed angle and in the trimmed angle (cl 1), cdi, z_ce,
and the finest lattice's cl difference (unextrapolated).
"""

from __future__ import annotations

import itertools
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from asb_reference import richardson  # noqa: E402  (the reference's own extrapolation, for like with like)
from asb_sail_reference import LEVELS, sail_sections  # noqa: E402

from coefpack.panel import forces  # noqa: E402
from coefpack.panel.solver import OnsetFlow  # noqa: E402


def main() -> None:
    ref = json.loads((ROOT / "tests" / "data" / "panel_sail_reference.json").read_text(encoding="utf-8"))
    for case in ref["cases"]:
        sections = sail_sections(case)
        x = case["extrapolated"]
        for wake, booking in itertools.product(("body", "onset"), ("spanwise", "all")):
            fixed, trim = [], []
            for nc, ns in LEVELS:
                kw = dict(mirror_z_m=0.0, n_chord=nc, n_span=ns, wake=wake, forces=booking)
                r = forces.run_case(sections, OnsetFlow(awa_deg=case["alpha_deg"]), **kw).result
                t = forces.run_case(sections, OnsetFlow(awa_deg=case["alpha_deg"]), cl_target=ref["cl_target"],
                                    **kw).result
                fixed.append((r.cl, r.cdi, r.z_ce_m))
                trim.append((t.awa_deg, t.cdi, t.z_ce_m))
            e = [richardson([f[k] for f in fixed])["value"] for k in range(3)]
            et = [richardson([f[k] for f in trim])["value"] for k in range(3)]
            a, tr = x["at_alpha"], x["trimmed"]
            print(f"{case['name']:32s} {wake:5s} {booking:8s} "
                  f"cl {100 * (e[0] / a['cl']['value'] - 1):+.2f}% cdi {100 * (e[1] / a['cdi']['value'] - 1):+.2f}% "
                  f"zce {e[2] - a['z_ce_m']['value']:+.4f} m | alpha {et[0] - tr['alpha_deg']['value']:+.3f} deg "
                  f"cdi {100 * (et[1] / tr['cdi']['value'] - 1):+.2f}% zce {et[2] - tr['z_ce_m']['value']:+.4f} m | "
                  f"finest cl {100 * (fixed[-1][0] / a['cl']['value'] - 1):+.2f}%", flush=True)


if __name__ == "__main__":
    main()
