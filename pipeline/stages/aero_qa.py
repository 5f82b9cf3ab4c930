"""QA document of a smoothed aero sail set: the points, curves and drag polar the report draws (docs/aero.md sec. 6).

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
"""

from __future__ import annotations

import numpy as np

from coefpack.pipeline.stages.aero_smoothing import COEFFICIENTS, SMOOTHED
from coefpack.pipeline.stages.aero_span import span_points


def jsonable(a) -> list:
    return [float(v) for v in np.asarray(a, float).ravel()]


def qa_document(*, sail_set: str, points, smoothers: dict, span, span_source_sail_set: str, awa_grid_deg,
                curves: dict, vce_curve, cs: dict, profile_cd, depowered_points, linear_awa_deg) -> dict:
    """The QA document of one smoothed sail set (docs/aero.md sec. 6: seed 000 Fig. 5-7).

    ``points`` are the set's reference-trim rows (``file``, ``line``, ``awa_deg`` and the
    coefficients), ``smoothers`` the fitted smoothing spline of each smoothed coefficient,
    ``span`` the effective-span fit (eq. 6-8) from ``span_source_sail_set``; ``curves``,
    ``vce_curve`` and ``profile_cd`` are evaluated on ``awa_grid_deg``; ``depowered_points``
    are the rows left out of the fits; ``linear_awa_deg`` is the AWA range of eq. 6.
    """
    s, p, smooth, src, grid, linear = sail_set, points, smoothers, span_source_sail_set, awa_grid_deg, linear_awa_deg
    vce, profile, depowered = vce_curve, profile_cd, depowered_points
    outliers = []
    for c in SMOOTHED:
        f = smooth[c]
        for i in np.flatnonzero(f.outlier):
            outliers.append({"coefficient": c, "file": str(p["file"][i]), "line": int(p["line"][i]),
                             "awa_deg": float(p["awa_deg"][i]), "value": float(p[c][i]),
                             "fitted": float(f.fitted[i]), "residual": float(f.residuals[i]),
                             "z": float(f.z[i])})
    outliers.sort(key=lambda o: (o["file"], o["line"], o["coefficient"]))
    cl_s = smooth["cl"].fitted
    return {
        "kind": "aero-qa",
        "sail_set": s,
        "points": {"file": [str(v) for v in p["file"]], "line": [int(v) for v in p["line"]],
                   "awa_deg": jsonable(p["awa_deg"]),
                   **{c: jsonable(p[c]) for c in COEFFICIENTS},
                   "outlier": {c: [bool(v) for v in smooth[c].outlier] for c in SMOOTHED}},
        "curves": {"awa_deg": jsonable(grid), **{c: jsonable(curves[c]) for c in SMOOTHED},
                   "cs": [cs["value"]] * grid.size, "vce": jsonable(vce),
                   "profile_cd": jsonable(profile)},
        "residual_std": {c: float(smooth[c].residual_std) for c in SMOOTHED},
        "robust_std": {c: float(smooth[c].robust_std) for c in SMOOTHED},
        "cs": cs,
        "outliers": outliers,
        "drag_polar": {
            "linear_awa_deg": list(linear),
            "source_sail_set": src,
            "cl2_measured": jsonable(p["cl"].to_numpy() ** 2),
            "cl2_smoothed": jsonable(cl_s ** 2),
            "cd": jsonable(p["cd"]),
            "in_linear_range": [bool(v) for v in span_points(p["awa_deg"], linear)],
            "line": {"slope": span.slope, "intercept": span.intercept, "cl2_range": list(span.cl2_range)},
            "fit": span.to_dict(),
            # Gated like every "r2": a range that is not linear in AWA is not the range of eq. 6.
            "linearity": {"cl_slope_per_deg": span.cl_slope_per_deg,
                          "cl_slope_stderr_per_deg": span.cl_slope_stderr_per_deg, "r2": span.cl_r2},
        },
        "depowered_points": {"file": [str(v) for v in depowered["file"]],
                             "line": [int(v) for v in depowered["line"]],
                             "awa_deg": jsonable(depowered["awa_deg"]),
                             "flat": jsonable(depowered["flat"]),
                             "twist_deg": jsonable(depowered["twist_deg"]),
                             **{c: jsonable(depowered[c]) for c in COEFFICIENTS},
                             "note": "not the reference trim (flat = 1, twist = 0): left out of the fits"},
    }
