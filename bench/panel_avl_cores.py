"""AVL's vortex cores between surfaces on the planar lattice: accuracy and cost, with and without.

    .venv/bin/python bench/panel_avl_cores.py

For the twin-sail cases of ``tests/data/panel_sail_avl_reference.json`` (main + jib on the
image plane, AVL 3.32), the planar lattice with the body-axis wake on AVL's finest lattice
(16 x 40 per sail, fixed angle) is run with AVL's cores (:mod:`coefpack.panel.avlcore`) and
without them (the cross-surface blocks left uncored), in the same process: printed are the
differences from AVL in cl, cdi and z_ce and the best of three wall times of ``run_case``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from panel_sail_compare import sail_sections, trapezoid_area_m2  # noqa: E402

from coefpack.panel import avlcore, forces  # noqa: E402
from coefpack.panel.solver import OnsetFlow  # noqa: E402

REPEATS = 3


def run(case: dict):
    sections, finest = sail_sections(case), case["runs"][-1]
    start = time.perf_counter()
    r = forces.run_case(sections, OnsetFlow(awa_deg=case["alpha_deg"]), mirror_z_m=0.0, n_chord=finest["n_chord"],
                        n_span=finest["n_span"], lattice="planar", wake="body", forces="spanwise",
                        reference_area_m2=trapezoid_area_m2(sections)).result
    return time.perf_counter() - start, r, finest["at_alpha"]


def main() -> None:
    ref = json.loads((ROOT / "tests" / "data" / "panel_sail_avl_reference.json").read_text(encoding="utf-8"))
    cored = avlcore.cored_blocks
    for case in (c for c in ref["cases"] if c["name"].startswith("main_jib")):
        for label, blocks in (("without cores", lambda *a, **k: []), ("AVL's cores", cored)):
            avlcore.cored_blocks = blocks
            runs = [run(case) for _ in range(REPEATS)]
            _, r, avl = runs[0]
            print(f"{case['name']:32s} {label:13s} cl {100 * (r.cl / avl['cl'] - 1):+.3f}% "
                  f"cdi {100 * (r.cdi / avl['cdi'] - 1):+.3f}% zce {r.z_ce_m - avl['z_ce_m']:+.4f} m | "
                  f"best of {REPEATS}: {min(t for t, _, _ in runs):.2f} s", flush=True)
    avlcore.cored_blocks = cored


if __name__ == "__main__":
    main()
