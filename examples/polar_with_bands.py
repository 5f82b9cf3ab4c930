"""How sure is this target speed? A small polar with uncertainty bands from the pack.

    python examples/polar_with_bands.py fits/nacra17-demo

Sails the pack with the demo boat file at one wind speed and two angles, then
asks :func:`coefpack.vpp.bands.polar_bands` for the standard deviation of each
boat speed, linearized (re-solved optimum along each covariance direction) and
by Monte Carlo over packs sampled from the stored covariances, and which
models' data the uncertainty comes from (docs/uncertainty.md). The same as
``coefpack vpp PACK --boat B --tws-kts 10 --twa-deg 60 100 --bands``.
"""

from __future__ import annotations

import sys

from coefpack import load_pack
from coefpack.vpp.bands import polar_bands
from coefpack.vpp.boat import default_boat_path, load_boat
from coefpack.vpp.models import models_from_pack
from coefpack.vpp.polar import polar


def main(pack_path: str) -> None:
    pack = load_pack(pack_path)
    boat = load_boat(default_boat_path())
    records = polar(models_from_pack(pack, boat), boat, [10.0], [60.0, 100.0], workers=1, starts=4)
    banded = polar_bands(pack, boat, records, samples=4, seed=0, workers=1)
    for r in banded:
        if r["u_kts_std"] != r["u_kts_std"]:  # NaN: an infeasible point has no band
            print(f"TWS {r['tws_kts']:g} TWA {r['twa_deg']:g}: no feasible equilibrium")
            continue
        shares = {k.removeprefix("u_var_share_"): v for k, v in r.items() if k.startswith("u_var_share_")}
        top = max(sorted(shares), key=shares.get)
        print(f"TWS {r['tws_kts']:g} kts, TWA {r['twa_deg']:g}: {r['u_kts']:.2f} +- {r['u_kts_std']:.2f} kts "
              f"(Monte Carlo {r['u_kts_std_mc']:.2f}), {100 * shares[top]:.0f} % of the variance from the {top}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "fits/nacra17-demo")
