"""Checks of the twist stage's trimmed cases: the rates at other lifts, the effective span, the wake clearance.

Each reuses the factorizations the sweep of :mod:`coefpack.pipeline.stages.twist`
already made (new right-hand sides only). The rates are those of seed 000
(University of Applied Sciences Kiel, "VPP-Driven Sail and Foil Trim
Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024, eq. 9-10);
the effective span is eq. 6-7 applied to the lattice.
"""

from __future__ import annotations

import numpy as np

from coefpack.pipeline.errors import FitError
from coefpack.pipeline.stages.twist_lines import MODEL, polynomial_fit
from coefpack.pipeline.stages.twist_qa import wake_directions

SPAN_CL_FACTORS = (0.8, 0.9, 1.0, 1.1, 1.2)  # cl / cl_ref of the slope-based effective span


def trim_error(exc, cl_ref: float, twist: float) -> FitError:
    return FitError(MODEL, f"the sail plan cannot be trimmed to cl_ref = {cl_ref:g} (on A_ref) at "
                    f"twist {twist:g} deg: {exc}")


def wake_clearance_deg(point: TwistPoint, step_deg: float = 0.25, max_deg: float = 5.0) -> float | None:
    """How far (deg) the onset of a trimmed case may close before a wake runs along another sail.

    The wake check of :func:`coefpack.panel.solver.check_wakes` is repeated
    with the legs turned towards the bow in ``step_deg`` steps; the result is
    the last clear angle below the trimmed one (``None``: clear for all of
    ``max_deg``, or a single surface). A small value means ``cl_ref`` sits
    just above the range where this sail plan is ill-posed for a lattice.
    """
    from coefpack.panel.solver import IllPosedWakeError, check_wakes

    lattice, flow = point.case.solver.lattice, point.case.flow
    if len(lattice.names) < 2:
        return None
    clear = 0.0
    for delta in np.arange(step_deg, max_deg + 1e-9, step_deg):
        try:
            check_wakes(lattice, flow.rotated(-delta).direction(lattice.te_m))
        except IllPosedWakeError:
            return float(clear)
        clear = float(delta)
    return None


def cl_sensitivity(first: TwistPoint, last: TwistPoint, *, cl_ref: float, d_cl: float,
                   reference_area_m2: float, geometric_span_m: float) -> list[dict]:
    """Secant rates between the two ends of the range at ``cl_ref - d_cl``, ``cl_ref``, ``cl_ref + d_cl``.

    Re-trimming a solved twist to another lift only changes the right-hand
    side, so this reuses the two end cases' factorizations (their legs stay
    along the ``cl_ref`` onset, a few degrees off).

    Parameters
    ----------
    first, last : TwistPoint
        Trimmed cases at the start and the end of the twist range.
    """
    from coefpack.panel import forces

    levels = (cl_ref - d_cl, cl_ref, cl_ref + d_cl)
    ends = []   # per end of the range: results at each level
    for point in (first, last):
        case = point.case
        cl_of = forces.lift_curve(case.solver, case.flow, reference_area_m2)
        row = []
        for cl in levels:
            if cl == cl_ref:
                row.append(case.result)
                continue
            try:
                delta = forces.solve_delta_for_cl(cl_of, cl)
            except FitError as exc:
                raise trim_error(exc, cl, point.twist_deg) from exc
            row.append(forces.evaluate(case.solver, case.flow.rotated(delta),
                                       reference_area_m2=reference_area_m2))
        ends.append(row)
    span_deg = last.twist_deg - first.twist_deg
    out = []
    for k, cl in enumerate(levels):
        r0, r1 = ends[0][k], ends[1][k]
        cdi = [float(r0.cdi), float(r1.cdi)]
        vce = [float(r0.z_ce_m / geometric_span_m), float(r1.z_ce_m / geometric_span_m)]
        out.append({"cl": float(cl), "awa_deg": [float(r0.awa_deg), float(r1.awa_deg)], "cdi": cdi, "vce": vce,
                    "dcd_dtwist_per_deg": (cdi[1] - cdi[0]) / span_deg,
                    "dvce_dtwist_per_deg": (vce[1] - vce[0]) / span_deg})
    return out


def effective_span(case, *, cl_ref: float, reference_area_m2: float, geometric_span_m: float) -> dict:
    """The solver's inviscid effective span of the rig, two ways.

    * Point value at ``cl_ref``: ``S_E = sqrt(L^2 / (pi q D_i))`` with the
      Trefftz-plane induced drag (the definition of eq. 6-7 applied to one
      case, ``cdi = cl^2 A_ref / (pi S_E^2)``).
    * Slope value, as the wind tunnel measures it (eq. 6): the line of ``cdi``
      over ``cl^2`` for lifts ``SPAN_CL_FACTORS * cl_ref`` of the same
      geometry, ``S_E = sqrt(A_ref / (pi dcdi/dcl^2))``. Each lift is a new
      right-hand side on the case's factorization (legs along the ``cl_ref``
      onset).

    The wind-tunnel ``S_E`` also carries the profile drag that grows with
    ``cl^2`` and the hull's interference, so the lattice value is an upper
    bound for it.
    """
    from coefpack.panel import forces

    solver, flow = case.solver, case.flow
    cl_of = forces.lift_curve(solver, flow, reference_area_m2)
    q = 0.5 * flow.rho_kgm3 * case.result.aws_mps ** 2   # at the reference height (twisted onset)
    cl, cdi = [], []
    for f in SPAN_CL_FACTORS:
        delta = forces.solve_delta_for_cl(cl_of, f * cl_ref)
        trimmed = flow.rotated(delta)
        d, _ = wake_directions(case.result.awa_deg + delta)
        gamma = solver.circulation(trimmed)
        cl.append(cl_of(delta))
        cdi.append(forces.trefftz_drag_n(solver, gamma, d, flow.rho_kgm3) / (q * reference_area_m2))
    line = polynomial_fit(np.square(cl), cdi, 1)
    slope = float(line["coef"][1])
    s_e_slope = float(np.sqrt(reference_area_m2 / (np.pi * slope))) if slope > 0.0 else None
    r = case.result
    return {
        "at_cl_ref": {"S_E_m": float(r.effective_span_m),
                      "S_E_over_S_G": float(r.effective_span_m / geometric_span_m),
                      "span_efficiency": float(r.span_efficiency),
                      "CE": float(r.cdi / r.cl ** 2)},
        "from_slope": {"cl": [float(v) for v in cl], "cdi": [float(v) for v in cdi],
                       "dcdi_dcl2": slope, "r2": float(line["r2"]), "S_E_m": s_e_slope,
                       "S_E_over_S_G": None if s_e_slope is None else s_e_slope / geometric_span_m},
        "definition": "S_E = sqrt(L^2 / (pi q D_i)) = sqrt(A_ref cl^2 / (pi cdi)) (seed 000 eq. 6-7 on one "
                      "case); from_slope: S_E = sqrt(A_ref / (pi dcdi/dcl^2)) as in the wind tunnel",
        "span_efficiency_definition": "e = L_sys^2 / (pi q D_sys b_sys^2) of the sail plan with its image "
                                      "(b_sys = 2 (z_top - mirror_z_m))",
    }
