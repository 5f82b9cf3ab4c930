"""The reported point of one optimized condition: variables, derived quantities, residuals, limits.

Split from :mod:`coefpack.vpp.solve` (which re-exports :func:`record`) to keep modules small.
"""

from __future__ import annotations

import math

import numpy as np

from coefpack.units import UNITS

from .boat import RESIDUALS, STATE_NAMES, TWA

KNOT_MPS = UNITS["kts"].to_si  # the one unit table (coefpack/units.py)

#: Immersed volume (m³) below which a point is reported as flying: a hull that touches the
#: water by round-off (7.9e-29 m³ at one optimum of the bench polar) is not sailing on it.
#: 1 cm³ is about 3e-6 of a Nacra 17's displacement.
FLYING_VOLUME_M3 = 1e-6


def _limits(problem, z) -> str:
    """Model validity bounds active at ``z`` (bounds the boat file does not also impose)."""
    out = []
    zz = np.asarray(z, float)
    for i, name in enumerate(problem.free):
        if name == TWA:
            continue
        lo, hi = problem.bounds[name]
        blo, bhi = problem.boat.bounds[name]
        if zz[i] >= 1.0 - 1e-6 and hi < bhi:
            out.append(f"model validity {name} <= {hi:g}")
        if zz[i] <= 1e-6 and lo > blo:
            out.append(f"model validity {name} >= {lo:g}")
    out_z = problem.evaluate_rows(np.atleast_2d(z))
    # A hull's speed limit binds only on a hull in the water, by the threshold that names the mode.
    wet = {side: float(out_z[f"buoyancy_{side}_m3"][0]) > FLYING_VOLUME_M3 for side in ("lee", "wind")}
    for label, g in problem.inequalities(out_z, problem.states(np.atleast_2d(z))):
        if label and g[0] <= 1e-6 and ("while wet" not in label or wet["lee" if "(lee)" in label else "wind"]):
            out.append(label)
    return "; ".join(dict.fromkeys(out))


def record(problem, z, *, feasible: bool, converged: bool, starts: int, n_ok: int,
           message: str) -> dict:
    """The reported point: condition, variables, derived quantities and residuals (floats)."""
    x = problem.states(z)
    out = problem.evaluate_rows(np.atleast_2d(z))
    c = problem.cond
    rec = {"tws_kts": float(c.tws_kts), "objective": "vmg" if problem.vmg else "speed",
           "direction": int(c.direction) if problem.vmg else 0, "side": problem.side,
           "sail_set": c.sail_set}
    for n in STATE_NAMES:
        rec[n] = float(x[n][0])
    u = rec["u_mps"]
    rec["u_kts"] = u / KNOT_MPS
    rec["vmg_mps"] = float(out["vmg_mps"][0])
    rec["vmg_kts"] = rec["vmg_mps"] / KNOT_MPS
    rec["speed_ratio"] = u / (float(c.tws_kts) * KNOT_MPS) if c.tws_kts > 0 else math.nan
    for k in ("awa_deg", "aws_mps", "buoyancy_m3", "buoyancy_lee_m3", "buoyancy_wind_m3", "hull_resistance_n",
              "heeling_moment_nm", "righting_moment_max_nm", "fly_board_lee_mm", "fly_board_wind_mm",
              "fly_rudder_lee_mm", "fly_rudder_wind_mm") + RESIDUALS:
        rec[k] = float(out[k][0])
    rec["flying"] = bool(rec["buoyancy_m3"] <= FLYING_VOLUME_M3)
    rec["mode"] = "flying" if rec["flying"] else "displacement"
    # The twist that acts (held at 0 where the pack's rates do not hold), and whether it could act here.
    rec["twist_deg"] = float(out["twist_applied_deg"][0])
    sail = problem.models.sail(c.sail_set)
    rec["twist_applies"] = bool(problem.bounds["twist_deg"][1] > 0 and sail.applied_twist(
        out["awa_deg"], x["flat"], np.minimum(1.0, problem.bounds["twist_deg"][1]))[0] > 0)
    rec["yaw_balance"] = bool(problem.boat.yaw_balance)
    rec["twist_fixed"] = bool(problem.bounds["twist_deg"] == (0.0, 0.0)
                              and not problem.models.sail(c.sail_set).twist_available)
    rec["feasible"] = bool(feasible)
    rec["converged"] = bool(converged)
    rec["max_residual_fraction"] = problem.violation(z)
    rec["tolerance"] = problem.boat.tolerance
    rec["starts"] = int(starts)
    rec["starts_converged"] = int(n_ok)
    rec["evaluations"] = int(problem.evaluations_total)   # model calls of the condition's local solves
    rec["limited_by"] = _limits(problem, z) if feasible else ""
    rec["message"] = message if not feasible else ""
    return rec
