"""Read a pack the way a VPP's inner loop does: vectorized, inside the validity range, with bands.

    python examples/vpp_inner_loop.py fits/nacra17-demo

For one apparent wind angle it asks the pack for the upwind sails'
coefficients, the daggerboard's force areas over a sweep of boat speeds, and
the hull resistance, the three calls a VPP makes at every iteration, and
prints the drive a reference wind would give against the hull and board drag.
Needs numpy only (plus coefpack's reader).
"""

from __future__ import annotations

import sys

import numpy as np

from coefpack import load_pack
from coefpack.pipeline.pack.numerics import OutOfRangeError


def main(pack_path: str) -> None:
    pack = load_pack(pack_path)
    print(f"{pack.campaign} {pack.version}{' (SYNTHETIC data)' if pack.synthetic else ''}, models: "
          + ", ".join(pack.models))
    aero, board, hull = pack.aero("upwind"), pack.foil("daggerboard"), pack.hull()

    awa_deg = 25.0
    c = aero.coefficients([awa_deg])
    print(f"upwind set at AWA {awa_deg:g} deg: cl {c['cl'][0]:.3f}, cd {c['cd'][0]:.4f}, vce {c['vce'][0]:.3f}")

    # Boat speeds inside both the board's and the hull's validity ranges: a VPP clips its
    # search to them instead of trusting an extrapolation.
    lo = max(board.validity.lower[0], hull.validity.lower[0])
    hi = min(board.validity.upper[0], hull.validity.upper[0])
    u_mps = np.linspace(lo, hi, 6)
    areas = board.force_areas(u_mps, 2.0, 3.0, 0.0, with_std=True)
    buoyancy_m3 = np.full_like(u_mps, 0.5 * (hull.validity.lower[1] + hull.validity.upper[1]))
    resistance_n = hull.resistance_n(u_mps, buoyancy_m3)
    q_water = 0.5 * board.rho_water_kgm3 * u_mps ** 2
    print(f"{'u_mps':>6s} {'board drag N':>13s} {'+-':>6s} {'hull R N':>9s}")
    for u, ad, sd, r, q in zip(u_mps, areas.ad_m2, areas.ad_m2_std, resistance_n, q_water):
        print(f"{u:6.2f} {q * ad:13.1f} {q * sd:6.1f} {r:9.1f}")

    try:
        hull.resistance_n(2.0 * hull.validity.upper[0], buoyancy_m3[0])
    except OutOfRangeError as exc:  # outside the data the pack refuses, unless asked to extrapolate
        print(f"refused as expected: {str(exc).split(';')[0]}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "fits/nacra17-demo")
