"""Rebuild cfd/hull.csv of this fixture from the published DSYHS table (see README.md).

Run from the repository root:  .venv/bin/python tests/data/hull-dsyhs/make_hull_csv.py
"""

from pathlib import Path

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
SOURCE = HERE.parents[2] / ".." / "shared" / "data" / "real" / "dsyhs.csv"
HULLS = ("h21", "h17", "h22")          # Cp 0.600, L/disp^(1/3) 5.10, 4.78, 4.34: light, middle, heavy
FROUDE = (0.15, 0.20, 0.25, 0.30, 0.35, 0.40, 0.45)
LENGTH_M = 2.0                         # stated model waterline length
RHO_KGM3, NU_M2PS, G_MPS2 = 1000.0, 1.139e-6, 9.81   # fresh water at 15 C
ALTERED = ("h17-02", 0.98)             # the one introduced row (README): measured value -> 0.98 N


def main() -> None:
    d = pd.read_csv(SOURCE)
    rows = []
    for hull in HULLS:
        s = d[d["case_id"].str.startswith(hull + "-")]
        volume_m3 = (LENGTH_M / float(s["l_disp"].iloc[0])) ** 3
        # Keuning & Sonnenberg (1998) canoe-body wetted area with midship coefficient 0.65.
        area_m2 = (1.97 + 0.171 * float(s["b_t"].iloc[0])) * np.sqrt(volume_m3 * LENGTH_M)
        for fn in FROUDE:
            r = s[np.isclose(s["fn"], fn)].iloc[0]
            u = fn * np.sqrt(G_MPS2 * LENGTH_M)
            cf = 0.075 / (np.log10(u * LENGTH_M / NU_M2PS) - 2.0) ** 2          # ITTC 1957
            rr = float(r["rr_per_weight_x1000"]) / 1000.0 * RHO_KGM3 * G_MPS2 * volume_m3
            total = rr + 0.5 * RHO_KGM3 * u * u * area_m2 * cf
            if r["case_id"] == ALTERED[0]:
                total = ALTERED[1]
            rows.append(f"{r['case_id']},{u:.4f},{volume_m3:.6f},{total:.4f}")
    head = ("# Tow-tank-like hull matrix from the Delft Systematic Yacht Hull Series (README.md beside this file)\n"
            "# total resistance R = (Rr/W) rho g V + ITTC-57 friction, model length 2.0 m; h17-02 altered (README)\n"
            "case_id,u_mps,buoyancy_m3,resistance_n\n")
    (HERE / "cfd" / "hull.csv").write_text(head + "\n".join(rows) + "\n")


if __name__ == "__main__":
    main()
