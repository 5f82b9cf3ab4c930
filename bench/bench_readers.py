"""Per-call cost of the pack readers at the VPP's call shapes (issue 19 item 6).

The VPP's force model (vpp/models.py, vpp/physics.py) calls each reader once
per state batch: a state plus its forward-difference rows, about 14 points
(``aero.sailed``), stacked for the two foils of a kind and the two hulls
(28 points for ``force_areas`` and ``resistance_n``), always with
``extrapolate=True``. This bench times those calls, and single scalar calls,
on a built pack: min/median/max microseconds per call over ``--repeats``
rounds of ``--number`` calls each, plus the load average.

    python bench/bench_readers.py [--pack DIR] [--repeats N] [--number N]

The readers timed are those of the interpreter's installed coefpack: run the
script with another checkout's ``.venv/bin/python`` (the tree before a change)
to time that one on the same calls ("coefpack" in the output says which).
Nothing is written.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import timeit
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACK = ROOT / "fits" / "releases" / "nacra17-demo" / "1.1.0"


def _points(validity, n, *, seed=19):
    """``n`` deterministic points inside the validity box's middle half (the VPP's optimum region)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    lo, hi = validity.lower, validity.upper
    return lo + (hi - lo) * (0.25 + 0.5 * rng.random((n, lo.size)))


def calls(pack) -> dict:
    """Name -> zero-argument callable, one per reader call shape of the VPP."""
    import numpy as np

    aero, dagger, hull = pack.aero("upwind"), pack.foil("daggerboard"), pack.hull()
    awa = _points(aero.validity, 14)[:, 0]
    flat = np.linspace(0.7, 1.0, 14)
    twist = np.zeros(14)
    tv = aero.twist_validity
    awa_tw = np.linspace(*tv["awa_deg"], 14)            # where the twist rates hold
    twisted = np.linspace(*tv["twist_deg"], 14)
    f = _points(dagger.validity, 28).T
    h = _points(hull.validity, 28).T
    return {
        "aero.sailed, 14 points": lambda: aero.sailed(awa, flat, twist, extrapolate=True),
        "aero.sailed, 14 points, twisted": lambda: aero.sailed(awa_tw, flat, twisted, extrapolate=True),
        "aero.sailed, scalar": lambda: aero.sailed(float(awa[0]), 1.0, 0.0, extrapolate=True),
        "foil.force_areas, 28 points": lambda: dagger.force_areas(*f, extrapolate=True),
        "foil.force_areas, scalar": lambda: dagger.force_areas(*(float(x[0]) for x in f), extrapolate=True),
        "hull.resistance_n, 28 points": lambda: hull.resistance_n(*h, extrapolate=True),
        "hull.resistance_n, scalar": lambda: hull.resistance_n(*(float(x[0]) for x in h), extrapolate=True),
    }


def run(*, pack_dir: Path = PACK, repeats: int = 5, number: int = 200) -> dict:
    from coefpack import load_pack

    pack = load_pack(pack_dir)
    out = {}
    for name, fn in calls(pack).items():
        fn()
        per_call = [t / number * 1e6 for t in timeit.repeat(fn, number=number, repeat=repeats)]
        out[name] = {"min_us": round(min(per_call), 1), "median_us": round(statistics.median(per_call), 1),
                     "max_us": round(max(per_call), 1)}
    import coefpack

    return {"coefpack": str(Path(coefpack.__file__).parents[1]), "pack": str(pack_dir),
            "load_average": [round(x, 2) for x in os.getloadavg()], "calls": out}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pack", type=Path, default=PACK)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--number", type=int, default=200)
    args = parser.parse_args()
    print(json.dumps(run(pack_dir=args.pack.resolve(), repeats=args.repeats, number=args.number), indent=2))


if __name__ == "__main__":
    main()
