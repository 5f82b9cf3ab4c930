"""Hull resistance response surface from measured or computed data (seed 000 sec. 7, Fig. 15).

A tow-tank or CFD matrix of one hull is a grid of speeds ``u`` (m/s) by
buoyancies ``V`` (m^3), a case per combination or several (repeated runs);
runs within 1 % of a factor's range of each other are one level of it.
The VPP needs ``R(u, V)`` between the points. The surface is fitted not to
``R`` but to a well-behaved normalized quantity on a displacement-based axis:

* output: ``q = ln(R / (0.5 rho_water u^2))``, the logarithm of the drag area
  (m^2). Dividing by the dynamic pressure takes out the ``u^2`` growth; the
  logarithm turns the power laws in buoyancy (friction ~ wetted area
  ~ ``V^(1/2)``, wave resistance ~ ``V^(4/3)``) and the multiplicative hump
  into sums that a cubic follows without overshoot, and a relative error of
  the data into an additive one (tank and CFD errors scale with the force);
* buoyancy axis: ``w = ln V``, on which both power laws are straight lines.

The estimator (:mod:`.hull_fit`) is a C2 bicubic spline with a penalty on
its bending energy and the shape constraints physics gives (resistance > 0,
increasing in speed, increasing in buoyancy). The penalty, from the exact
interpolant (noise-free CFD) to heavy smoothing (scattered tank data), is
chosen by cross-validation grouped the way the surface is asked: every
speed left out and predicted from the others, and every load. A case that
breaks monotonicity in buoyancy is kept, fitted as noise and named in the QA
document (:mod:`.hull_qa`) by its case_id; it is never a refusal.

The model document carries the spline of ``q`` and a factor ``F`` of its
coefficient covariance (``Cov c = F F^T``, stored as a spline with one
output per column of ``F``), so the numpy-only reader returns a prediction
std: ``std q(x) = ||F(x)||`` and ``std R = R std q``.

Non-grid input (a missing combination) is refused with a message that lists
the missing (speed, buoyancy) pairs: silently filling a hole would invent
measurements.

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
"""

from __future__ import annotations

import numpy as np
from threadpoolctl import threadpool_limits

from .. import errors, records
from ..pack import numerics
from . import hull_fit, hull_qa
from .covariance import covariance_factor

MODEL = "hull"
REQUIRED = ("case_id", "u_mps", "buoyancy_m3", "resistance_n")
LEVEL_TOL = 0.01   # values within 1 % of the factor's range are one level of the matrix


def levels_of(values: np.ndarray) -> np.ndarray:
    """The levels of a designed factor: values closer than ``LEVEL_TOL`` of their range are one level.

    A tank's carriage speed and a loading's displacement scatter a little from
    run to run around their nominal value; such runs are one speed (one load)
    of the matrix. A level is the median of its values (exact for repeats of
    one value), the end levels the data's extremes (the surface's knots and
    validity must cover every case).
    """
    v = np.sort(np.asarray(values, dtype=float))
    gap = LEVEL_TOL * max(float(np.ptp(v)), 1e-300)
    clusters = np.split(v, np.flatnonzero(np.diff(v) > gap) + 1)
    levels = np.array([float(np.median(c)) for c in clusters])
    levels[0], levels[-1] = v[0], v[-1]
    return levels


def level_index(values: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """Index of the nearest level of every value."""
    idx = np.clip(np.searchsorted(levels, values), 0, levels.size - 1)
    left = np.clip(idx - 1, 0, levels.size - 1)
    return np.where(np.abs(levels[left] - values) < np.abs(levels[idx] - values), left, idx)


def log_drag_area(resistance_n: np.ndarray, u_mps: np.ndarray, rho_water_kgm3: float) -> np.ndarray:
    """``q = ln(R / (0.5 rho u^2))``, the fitted quantity, ln(m^2) (broadcasting)."""
    return np.log(np.asarray(resistance_n, float) / (0.5 * rho_water_kgm3 * np.asarray(u_mps, float) ** 2))


def fit_hull(table: records.Table, config: records.HullConfig, boat: records.BoatConfig) -> records.StageOutput:
    """Fit the hull resistance surface ``R(u, V)`` (seed 000 sec. 7).

    Parameters
    ----------
    table : records.Table
        ``cfd/hull.csv`` in canonical columns: ``case_id``, ``u_mps`` (m/s),
        ``buoyancy_m3`` (m^3), ``resistance_n`` (N); optional ``sinkage_m``,
        ``trim_deg`` (reported, not modelled). A full speed x buoyancy grid,
        one or more cases per combination.
    config : records.HullConfig
    boat : records.BoatConfig
        ``rho_water_kgm3`` (kg/m^3) for the normalization.

    Returns
    -------
    records.StageOutput
        ``models["hull"]`` for :class:`coefpack.pipeline.pack.models.hull.HullModel`
        and ``qa["hull"]``.

    Raises
    ------
    errors.DataError
        Missing column, non-positive speed, buoyancy or resistance.
    errors.FitError
        Not a full grid, fewer than two speeds or buoyancies, or no surface
        meets the shape constraints.
    """
    # The linear algebra is small (at most a few hundred unknowns): BLAS
    # threads only contend for the cores, and one thread gives the same bits
    # whatever the core count.
    with threadpool_limits(limits=1, user_api="blas"):
        return _fit_hull(table, boat)


def _validated(table: records.Table) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    frame, path = table.frame, table.path
    missing = [c for c in REQUIRED if c not in frame.columns]
    if missing:
        raise errors.DataError(path, f"missing column(s) {', '.join(missing)} for the hull surface",
                               column=missing[0])
    u, V, R = (frame[c].to_numpy(float) for c in ("u_mps", "buoyancy_m3", "resistance_n"))
    for col, vals, what in (("u_mps", u, "speed"), ("buoyancy_m3", V, "buoyancy")):
        bad = np.flatnonzero(~(vals > 0))
        if bad.size:
            raise errors.DataError(path, f"{what} must be positive (got {vals[bad[0]]:g}; {bad.size} "
                                   f"such row(s))", line=table.line_of(int(bad[0])), column=col)
    bad = np.flatnonzero(~(R > 0))
    if bad.size:
        # The surface is of ln(R / q): a hull in the water always has drag.
        raise errors.DataError(path, f"resistance must be positive (got {R[bad[0]]:g} N)",
                               line=table.line_of(int(bad[0])), column="resistance_n")
    return u, V, R


def _grid(table: records.Table, u: np.ndarray, V: np.ndarray):
    """Levels, the level index of every case, and a refusal of holes in the grid."""
    path = table.path
    ul, vl = levels_of(u), levels_of(V)
    if ul.size < 2 or vl.size < 2:
        raise errors.FitError(MODEL, f"{path} has {ul.size} speed(s) and {vl.size} buoyancy value(s); "
                              f"the surface needs at least two of each")
    iu, iv = level_index(u, ul), level_index(V, vl)
    filled = np.zeros((ul.size, vl.size), dtype=bool)
    filled[iu, iv] = True
    holes = [(ul[i], vl[j]) for i, j in zip(*np.nonzero(~filled))]
    if holes:
        shown = ", ".join(f"(u={a:g} m/s, V={b:g} m^3)" for a, b in holes[:8])
        raise errors.FitError(MODEL, f"{path} is not a full speed x buoyancy grid ({ul.size} speeds x "
                              f"{vl.size} buoyancies, {u.size} cases); missing {shown}"
                              f"{' ...' if len(holes) > 8 else ''}. The tensor-spline surface needs "
                              f"every combination; run the missing cases")
    return ul, vl, iu, iv


def _fit_hull(table: records.Table, boat: records.BoatConfig) -> records.StageOutput:
    u, V, R = _validated(table)
    ul, vl, iu, iv = _grid(table, u, V)
    rho = float(boat.rho_water_kgm3)
    y = log_drag_area(R, u, rho)
    w = np.log(V)
    cells = iu * vl.size + iv
    model = hull_fit.HullSpline(u_levels=ul, w_levels=np.log(vl))
    B = model.design(u, w)
    try:
        sel = hull_fit.select_penalty(model, B=B, y=y, cells=cells,
                                      groups={"leave_one_speed_out": iu, "leave_one_load_out": iv})
        fit = model.fit(B=B, y=y, cells=cells, penalty=sel.penalties[sel.index])
    except hull_fit.InfeasibleError as exc:
        raise errors.FitError(MODEL, f"{table.path}: {exc}") from None
    noise_var = hull_fit.noise_variance(fit, cells, y)
    factor = covariance_factor(hull_fit.coefficient_scale(fit, noise_var) * fit.cov_unit)
    spline = numerics.TensorBSpline((model.tu, model.tw), (hull_fit.DEGREE,) * 2,
                                    fit.coef.reshape(*model.shape, 1))
    std_spline = numerics.TensorBSpline((model.tu, model.tw), (hull_fit.DEGREE,) * 2,
                                        factor.reshape(*model.shape, factor.shape[1]))
    validity = numerics.Validity(("u_mps", "buoyancy_m3"), [ul[0], vl[0]], [ul[-1], vl[-1]])
    doc = {
        "kind": "hull", "name": "hull", "version": 1,
        "units": {"u_mps": "m/s", "buoyancy_m3": "m^3", "resistance_n": "N"},
        "validity": validity.to_dict(),
        "normalization": {
            "kind": "log-drag-area",
            "description": ("spline(u_mps, ln(buoyancy_m3)) = ln(resistance_n / "
                            "(0.5 * rho_water_kgm3 * u_mps**2))"),
            "rho_water_kgm3": rho,
        },
        "spline_inputs": ["u_mps", "ln(buoyancy_m3)"],
        "spline_units": {"inputs": ["m/s", "ln(m^3)"], "output": "ln(m^2)"},
        "spline": spline.to_dict(),
        "std": {"kind": "coefficient-covariance-factor",
                "description": ("std of the spline value = sqrt(sum of squares of the outputs of "
                                "std.spline); std of resistance_n = resistance_n * that"),
                "spline": std_spline.to_dict(),
                "noise_std_ln": float(np.sqrt(noise_var))},
        "grid": {"u_mps": ul.tolist(), "buoyancy_m3": vl.tolist()},
    }
    qa, fit_summary, notes = hull_qa.build_qa(table=table, doc=doc, selection=sel, fit=fit, y=y,
                                              levels=(ul, vl), index=(iu, iv), noise_var=noise_var)
    doc["fit"] = fit_summary
    return records.StageOutput(models={MODEL: doc}, qa={MODEL: qa}, notes=tuple(notes))
