"""The demo sweep's chosen surface against the generator's truth, at the grid and between it.

    .venv/bin/python bench/sweep_truth.py            # the newest nacra17-demo release

``raw_data/nacra17-demo/bem/sails.csv`` is the AC75 generator's noise-free model
(``synthetic/ac75.py``) on a full 4 x 5^4 grid, written with six significant
digits. The campaign declares its rows independent (one panel-code run per trim,
nothing shared between runs), so the sweeps stage cross-validates with row-wise
folds. This script asks how good that estimate is. For every output it prints:

* ``rounding_rmse``: the file against the truth at the grid nodes (the data's own error;
  the chosen interpolants reproduce the file there);
* ``offgrid_rmse``: the pack's surface against the truth at ``N_POINTS`` uniform random
  points of the grid's box (what a VPP asks);
* ``cv_rmse``: the chosen candidate's cross-validated RMSE from the pack's QA document;
* ``offgrid_over_cv``: how far the CV figure is below the error between the nodes.

A script to run alone (no ``run()``: ``make bench`` skips it); it writes nothing.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from table import newest_release  # noqa: E402  (bench/table.py)

from coefpack import load_pack  # noqa: E402
from coefpack.synthetic import ac75  # noqa: E402

N_POINTS = 20_000
SEED = 1
MODEL = "surface/bem-sails"


def truth(points: np.ndarray, about_m) -> np.ndarray:
    """The generator's six coefficients (moments about ``about_m``) at ``points``, ``(n, 6)``."""
    cf, cm = ac75.coefficients_about(about_m, *points.T)
    return np.hstack([cf, cm])


def main() -> None:
    release = newest_release("nacra17-demo")
    qa = json.loads((release / "qa" / "surface-bem-sails.json").read_text())
    surface = load_pack(release).model(MODEL)
    about = qa["moments"]["about_m"]
    import pandas as pd

    rows = pd.read_csv(Path(__file__).resolve().parents[1] / "raw_data" / "nacra17-demo" / "bem" / "sails.csv",
                       comment="#")
    nodes = rows[list(ac75.INPUTS)].to_numpy(float)
    at_nodes = truth(nodes, about)
    filed = np.asarray(ac75.transfer_moments(rows[["cmx", "cmy", "cmz"]].to_numpy(float),
                                             rows[["cfx", "cfy", "cfz"]].to_numpy(float),
                                             ac75.MOMENT_POINT_M, about))
    lo, hi = nodes.min(axis=0), nodes.max(axis=0)
    points = lo + np.random.default_rng(SEED).random((N_POINTS, nodes.shape[1])) * (hi - lo)
    predicted = surface.predict(**dict(zip(ac75.INPUTS, points.T)))
    expected = truth(points, about)
    out = {"release": str(release), "points": N_POINTS, "seed": SEED, "outputs": {}}
    for i, name in enumerate(ac75.OUTPUTS):
        data = rows[name].to_numpy(float) if i < 3 else filed[:, i - 3]
        chosen = qa["outputs"][name]["chosen"]
        cv = qa["outputs"][name]["candidates"][chosen]["cv_rmse"]
        off = float(np.sqrt(np.mean((np.asarray(predicted[name]) - expected[:, i]) ** 2)))
        out["outputs"][name] = {"chosen": chosen, "rounding_rmse": float(np.sqrt(np.mean((data - at_nodes[:, i]) ** 2))),
                                "offgrid_rmse": off, "cv_rmse": cv, "offgrid_over_cv": off / cv if cv > 0 else None}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
