"""Moments of a sweep moved to the VPP origin (seed 001 sec. 6.2; docs/sweeps.md).

Split from :mod:`sweeps`: the rigid-body transfer ``M_new = M_old + (r_old -
r_new) x F`` applied to the data before any surface is fitted, and the unit
of a column from its name's suffix (docs/raw-data.md).

References
----------
* seed 001: Hamburg University of Technology, panMARE group (the seed's text names no authors),
    "AC75 Aerodynamic Performance Prediction via BEM", c. 2024.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from .. import errors

# Output names whose moments are transferred, in (x, y, z) order.
_FORCES = {"coefficient": ("cfx", "cfy", "cfz"), "dimensional": ("fx_n", "fy_n", "fz_n")}
_MOMENTS = {"coefficient": ("cmx", "cmy", "cmz"), "dimensional": ("mx_nm", "my_nm", "mz_nm")}
# Unit of a column from its suffix (docs/raw-data.md); no suffix: dimensionless.
MOMENT_CONVENTION = (
    "Boat axes: x forward along the centreline, y to port, z up (right-handed, "
    "docs/raw-data.md). A moment about point P is sum (r - P) x F; moving the "
    "reference point from r_old (moment_point_m) to r_new (vpp_origin_m) gives "
    "M_new = M_old + (r_old - r_new) x F. In coefficient form (cm = M / (q A L), "
    "cf = F / (q A)) the lever is divided by reference_length_m: "
    "cm_new = cm_old + ((r_old - r_new) / L) x cf. Positive cmx heels to "
    "starboard, so a side force to port above the origin gives cmx < 0.")


def transfer_moments(values: Mapping[str, np.ndarray], moment_point_m: Sequence[float],
                     vpp_origin_m: Sequence[float], reference_length_m: float | None = None,
                     *, model: str = "surface") -> tuple[dict, dict]:
    """Move moment outputs from ``moment_point_m`` to ``vpp_origin_m``.

    ``M_new = M_old + (r_old - r_new) x F`` in boat axes (x forward, y to
    port, z up, metres). Coefficients ``cmx, cmy, cmz`` use the forces
    ``cfx, cfy, cfz`` and the lever divided by ``reference_length_m`` (both
    are normalized by the same ``q A``, the moments also by ``L``);
    dimensional ``mx_nm, my_nm, mz_nm`` use ``fx_n, fy_n, fz_n`` and the
    lever in metres. Other names pass through unchanged.

    Parameters
    ----------
    values : mapping of str to ndarray
        Output columns.
    moment_point_m, vpp_origin_m : 3 floats, m
        Point the moments are about in the file, and point wanted.
    reference_length_m : float, optional, m
        Needed when moment coefficients must move.
    model : str
        Model key for error messages.

    Returns
    -------
    values : dict
        Copy with moved moments.
    record : dict
        What was done (for the model and QA documents).

    Raises
    ------
    errors.FitError
        A moment must move but a force it needs or the reference length is missing.
    """
    r_old = np.asarray(moment_point_m, dtype=float)
    r_new = np.asarray(vpp_origin_m, dtype=float)
    lever = r_old - r_new
    out = {k: np.array(v, dtype=float) for k, v in values.items()}
    record = {"about_m": r_new.tolist(), "source_point_m": r_old.tolist(),
              "reference_length_m": reference_length_m, "transferred": [],
              "convention": MOMENT_CONVENTION}
    if not np.any(lever):
        return out, record
    for form in ("coefficient", "dimensional"):
        moments = [(i, m) for i, m in enumerate(_MOMENTS[form]) if m in values]
        if not moments:
            continue
        if form == "coefficient":
            if reference_length_m is None or not reference_length_m > 0:
                raise errors.FitError(model, f"moment coefficients {[m for _, m in moments]} must move "
                                      f"from moment_point_m {r_old.tolist()} to vpp_origin_m "
                                      f"{r_new.tolist()}, which needs a positive reference_length_m")
            a = lever / reference_length_m
        else:
            a = lever
        forces = _FORCES[form]
        for i, m in moments:
            j, k = (i + 1) % 3, (i + 2) % 3
            # (a x F)_i = a_j F_k - a_k F_j: a force is needed only where its lever is not zero.
            need = [forces[k]] if a[j] else []
            need += [forces[j]] if a[k] else []
            missing = [f for f in need if f not in values]
            if missing:
                raise errors.FitError(model, f"{m} must move from moment_point_m {r_old.tolist()} to "
                                      f"vpp_origin_m {r_new.tolist()}, which needs the output(s) "
                                      f"{missing}; declare them in the sweep's outputs")
            delta = np.zeros_like(out[m])
            if a[j]:
                delta = delta + a[j] * np.asarray(values[forces[k]], dtype=float)
            if a[k]:
                delta = delta - a[k] * np.asarray(values[forces[j]], dtype=float)
            out[m] = np.asarray(values[m], dtype=float) + delta
            record["transferred"].append(m)
    return out, record
