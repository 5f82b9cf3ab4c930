"""Twist rates of the sail plan from the vortex-lattice solver (seed 000 sec. 4.4, eq. 9-10).

The crew twists the sails to lower the centre of effort; the price is induced
drag from a less favourable spanwise loading. Seed 000 models both as linear
corrections of the wind-tunnel values::

    cd  = cd_wt  + dcd/dtwist  * twist                                  (9)
    vce = vce_wt + dvce/dtwist * twist                                  (10)

with ``vce = z_ce / S_G`` (``S_G`` = ``boat.geometric_span_m``, headboard to
water plane). The rates come from a lifting-surface computation on the
campaign's own sail plan:

1. Every surface is twisted linearly in incidence from its foot (0) to its
   head (``twist`` degrees less), rotated about its luff through each
   section's leading edge (:func:`coefpack.panel.geometry.twisted`, the same
   twist as ``coefpack panel --twist-deg``), at ``n_twist`` evenly spaced
   values over ``sailplan.twist_deg``.
2. At each twist the onset angle is re-trimmed so the lift coefficient stays at
   ``cl_ref``: twist is an independent control, the loss of lift belongs to
   ``flat`` (eq. 11). Coefficients are on ``A_ref`` of eq. 5
   (``boat.reference_area_m2``), the normalization of the wind-tunnel
   coefficients the rates are added to; ``cl_ref`` is therefore a wind-tunnel
   lift coefficient (see :data:`CL_REF` for the choice).
3. ``cdi`` (Trefftz plane) and ``vce`` are fitted by least-squares lines in
   ``twist_deg``; the slopes and their standard errors are the rates. The
   quadratic fit and the rate at each end of the range show how far the
   relation is from linear (at fixed lift, linear theory gives a ``vce``
   exactly linear and a ``cdi`` quadratic in twist).

Reuse: twisting changes the geometry, so every twist has its own lattice and
influence matrix (one LU factorization). Within a twist the trim only rotates
the onset, i.e. changes the right-hand side: :func:`coefpack.panel.forces.run_case`
trims on the factorization it has and re-factorizes only to re-align the
trailing legs with the trimmed onset. Starting each twist from the onset angle
extrapolated from the previous trims keeps that re-alignment to about one
extra factorization. The sensitivity of the rates to ``cl_ref`` and the
slope-based effective span are further right-hand sides on factorizations
already made.

The water plane ``mirror_z_m`` is the image plane of the lattice (the foot
endplate); heights are from the contract's origin (z up from the water plane).

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from coefpack.pipeline.errors import DataError, FitError
from coefpack.pipeline.records import BoatConfig, Sailplan, SailplanConfig, TwistRates
from coefpack.pipeline.stages.twist_lines import MODEL, line_summary, loo_outliers, polynomial_fit  # noqa: F401
from coefpack.pipeline.stages.twist_qa import lattice_summary, loading, point_row, wake_directions

#: Reference lift coefficient (on ``A_ref``) at which the rates are computed.
#: The rates are used by the VPP when the crew depowers upwind: the sails are
#: then fully powered, trimmed for maximum drive at the top of the tunnel's
#: upwind lift curve, where the linear range (seed 000 sec. 4.3: 10-25 deg
#: AWA) ends and the lift peaks (demo truth: 1.35 at 25 deg, 1.56 at 30 deg),
#: hence 1.5. Matching the lift *coefficient*, not the AWA, is what matters:
#: induced drag and centre of effort follow the lift actually carried, and the
#: inviscid lattice reaches a given lift at a smaller onset angle than the real
#: rig (demo: 17 deg), in attached flow. ``dvce/dtwist`` scales roughly as
#: ``1 / cl_ref``; the QA document gives both rates at ``cl_ref -+
#: CL_SENSITIVITY``. Much lower values put the demo's trimmed onset where the
#: jib's wake grazes the main, which the lattice refuses (docs/twist.md).
CL_REF = 1.5
CL_SENSITIVITY = 0.2
N_TWIST = 9                 # twist values over the range (a line, its curvature and residuals)
N_CHORD, N_SPAN = 8, 30     # panels per surface, cosine spaced: demo rates within 1 % of 12 x 45
AWA_START_DEG = 20.0        # first guess of the trim: an upwind onset angle
SPAN_CL_FACTORS = (0.8, 0.9, 1.0, 1.1, 1.2)  # cl / cl_ref of the slope-based effective span


PUBLISHED_NACRA17 = {
    "dcd_dtwist_per_deg": 8.62e-4,
    "dvce_dtwist_per_deg": -2.42e-3,
    "source": "seed 000 sec. 4.4 (Nacra 17 rig, lifting-surface method of Graf 2014); for comparison only",
}


# --------------------------------------------------------------------------- #
# The sweep
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class TwistPoint:
    """One twist of the sweep: the added twist (deg) and its case trimmed to ``cl_ref``."""

    twist_deg: float
    case: object  # coefpack.panel.forces.Case (solver and trimmed onset kept for reuse)


def load_sections(sailplan: Sailplan):
    """The sail plan as :class:`coefpack.panel.geometry.Sections` (raises ``DataError``)."""
    from coefpack.panel import geometry

    if sailplan.sections is None:
        from coefpack.panel.mesh import sections_from_mesh

        if sailplan.mesh_path is None:
            raise DataError(sailplan.path, "the sail plan has neither sections nor a mesh")
        # Sliced into horizontal sections, one surface per connected body (panel/mesh.py); later
        # errors name the campaign's file, not the absolute path.
        return replace(sections_from_mesh(sailplan.mesh_path), path=sailplan.path)
    return geometry.sections_from_frame(sailplan.sections, sailplan.path, lines=sailplan.lines)


def twist_grid(twist_deg, n_twist: int = N_TWIST) -> np.ndarray:
    """``n_twist`` evenly spaced twists (deg) over ``twist_deg = (lo, hi)``."""
    lo, hi = (float(v) for v in twist_deg)
    if not hi > lo:
        raise FitError(MODEL, f"twist_deg = [{lo:g}, {hi:g}] has no spread: the rates need a range "
                       "of twist (lo < hi)")
    if n_twist < 4:
        raise FitError(MODEL, f"n_twist = {n_twist}: the line and its curvature check need at least 4 twists")
    return np.linspace(lo, hi, n_twist)


def _trim_error(exc, cl_ref: float, twist: float) -> FitError:
    return FitError(MODEL, f"the sail plan cannot be trimmed to cl_ref = {cl_ref:g} (on A_ref) at "
                    f"twist {twist:g} deg: {exc}")


def _first_guess_deg(lattice, cl_ref, reference_area_m2, mirror_z_m, rho_kgm3, twist_deg: float) -> float:
    """Onset angle (deg) that trims ``lattice`` to ``cl_ref``, legs along the starting onset.

    Only a starting value: the wake check is left to the solver whose numbers
    are kept (a start in the range where the jib wake grazes the main would
    otherwise refuse a sail plan that trims well clear of it).
    """
    from coefpack.panel import forces
    from coefpack.panel.solver import OnsetFlow, Solver

    flow = OnsetFlow(awa_deg=AWA_START_DEG, rho_kgm3=rho_kgm3)
    solver = Solver(lattice, flow, mirror_z_m, check_wake=False)
    try:
        delta = forces.solve_delta_for_cl(forces.lift_curve(solver, flow, reference_area_m2), cl_ref)
    except FitError as exc:
        raise _trim_error(exc, cl_ref, twist_deg) from exc
    return AWA_START_DEG + delta


def lift_weighted_twist_fraction(case, sections) -> float:
    """Lift-weighted mean of the strips' twist fraction (0 at a foot, 1 at a head).

    Holding the lift while twisting by ``dt`` needs the onset to turn by about
    ``dt`` times this fraction (the lift-weighted incidence is what is held):
    the starting value of the second trim, one factorization saved.
    """
    from coefpack.panel import geometry

    lat = case.solver.lattice
    num = den = 0.0
    for i, surf in enumerate(sections.surfaces):
        m = lat.strip_surface == i
        lift = case.result.loading[surf.name]["lift_per_length_npm"] * lat.strip_width_m[m]
        eta = np.interp(lat.strip_mid_m[m, 2], surf.le_m[:, 2], geometry.twist_fraction(surf))
        num += float(np.sum(lift * eta))
        den += float(np.sum(lift))
    return num / den if den != 0.0 else 0.5


def twist_sweep(sections, twist_deg, *, cl_ref: float, reference_area_m2: float,
                mirror_z_m: float | None, rho_kgm3: float, n_chord: int = N_CHORD,
                n_span: int = N_SPAN, conventions: dict | None = None
                ) -> tuple[list[TwistPoint], int]:
    """Twist, trim to ``cl_ref`` and solve at every twist of ``twist_deg``.

    Parameters
    ----------
    sections : coefpack.panel.geometry.Sections
        The sail plan as given (its own built-in twist is the zero of the sweep).
    twist_deg : array_like
        Added twists (deg), increasing.
    cl_ref : float
        Lift coefficient held at every twist, on ``reference_area_m2``.
    reference_area_m2 : float
        Normalizing area (m^2).
    mirror_z_m : float or None
        Image plane height (m).
    rho_kgm3 : float
        Air density (kg/m^3); coefficients do not depend on it.
    n_chord, n_span : int
        Panels per surface.
    conventions : dict, optional
        The lattice's ``wake`` and ``forces`` conventions (:class:`coefpack.panel.solver.Solver`,
        docs/panel.md); default the solver's.

    Returns
    -------
    (list of TwistPoint, int)
        One trimmed case per twist, and the number of LU factorizations made.

    Raises
    ------
    FitError
        ``cl_ref`` out of reach at some twist (model ``twist``).
    DataError
        Bad geometry, or a wake running along another sail at the trimmed angle.
    """
    from coefpack.panel import forces, geometry
    from coefpack.panel.solver import IllPosedWakeError, OnsetFlow

    grid = np.asarray(twist_deg, dtype=float)
    cases, awa, n_fact = [], [], 0
    for k, t in enumerate(grid):
        lattice = geometry.build_lattice(geometry.twisted(sections, float(t)), n_chord, n_span,
                                         kind=(conventions or {}).get("lattice", "ring"))
        if k == 0:
            guess = _first_guess_deg(lattice, cl_ref, reference_area_m2, mirror_z_m, rho_kgm3, float(t))
            n_fact += 1
        elif k == 1:
            guess = awa[0] + (t - grid[0]) * lift_weighted_twist_fraction(cases[0].case, sections)
        else:
            # The trim angle is smooth in twist: a linear extrapolation usually lands within the
            # wake tolerance, so no second factorization is needed to re-align the legs.
            guess = awa[-1] + (awa[-1] - awa[-2]) * (t - grid[k - 1]) / (grid[k - 1] - grid[k - 2])
        try:
            case = forces.run_case(lattice, OnsetFlow(awa_deg=float(guess), rho_kgm3=rho_kgm3),
                                   mirror_z_m=mirror_z_m, cl_target=cl_ref,
                                   reference_area_m2=reference_area_m2, **(conventions or {}))
        except IllPosedWakeError as exc:
            raise DataError(exc.path, f"twist stage, twist {t:g} deg trimmed to cl_ref = {cl_ref:g}: "
                            f"{exc.reason}", line=exc.line, column=exc.column) from exc
        except FitError as exc:
            raise _trim_error(exc, cl_ref, float(t)) from exc
        r = case.result
        for key in ("cl", "cdi", "z_ce_m", "effective_span_m"):
            if not np.isfinite(getattr(r, key)):
                raise FitError(MODEL, f"the lattice gave a non-finite {key} at twist {t:g} deg "
                               f"(awa {r.awa_deg:.3f} deg)")
        cases.append(TwistPoint(float(t), case))
        awa.append(r.awa_deg)
        n_fact += case.factorizations
    return cases, n_fact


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
                raise _trim_error(exc, cl, point.twist_deg) from exc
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
    _, _, aws = flow.reference(0.0)
    q = 0.5 * flow.rho_kgm3 * aws ** 2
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


# --------------------------------------------------------------------------- #
# Stage
# --------------------------------------------------------------------------- #
def select_surfaces(sections, surfaces, *, sail_set: str = ""):
    """The sail plan reduced to the named ``surfaces`` (a sail set's own sails), in the plan's order.

    Raises
    ------
    DataError
        A name that is not a surface of the sail plan (named against ``campaign.toml``).
    """
    names = [s.name for s in sections.surfaces]
    unknown = [n for n in surfaces if n not in names]
    if unknown:
        raise DataError("campaign.toml", f"[[sailplan.sail_set]] '{sail_set}' names surface(s) "
                        f"{', '.join(unknown)} that {sections.path} does not hold (it has {', '.join(names)})")
    return replace(sections, surfaces=tuple(s for s in sections.surfaces if s.name in surfaces))


def fit_sail_set_rates(sailplan: Sailplan, boat: BoatConfig, config: SailplanConfig, **options
                       ) -> tuple[dict, dict]:
    """Twist rates of every ``[[sailplan.sail_set]]``, each from that set's own sails at its own ``cl_ref``.

    Returns
    -------
    (dict, dict)
        Sail set name to :class:`records.TwistRates`, and to its QA document.
        Empty when the campaign names no sail set.
    """
    rates, qa = {}, {}
    for sail_set in config.sail_sets:
        rates[sail_set.name], qa[sail_set.name] = fit_twist_rates(
            sailplan, boat, config, cl_ref=CL_REF if sail_set.cl_ref is None else float(sail_set.cl_ref),
            surfaces=sail_set.surfaces, sail_set=sail_set.name, **options)
    return rates, qa


def fit_twist_rates(sailplan: Sailplan, boat: BoatConfig, config: SailplanConfig, *,
                    cl_ref: float = CL_REF, n_twist: int = N_TWIST, n_chord: int = N_CHORD,
                    n_span: int = N_SPAN, surfaces=None, sail_set: str = "") -> tuple[TwistRates, dict]:
    """``dcd/dtwist`` and ``dvce/dtwist`` (per degree) of the campaign's sail plan (eq. 9-10).

    Parameters
    ----------
    sailplan : records.Sailplan
        Sections of the sail plan (contract axes, full scale).
    boat : records.BoatConfig
        ``A_ref`` (eq. 5) normalizes the coefficients, ``geometric_span_m``
        (``S_G``, m) normalizes the centre of effort, ``rho_air_kgm3`` the air.
    config : records.SailplanConfig
        ``twist_deg = (lo, hi)`` the added-twist range (deg), ``mirror_z_m``
        the image plane (m; ``None`` for none).
    cl_ref : float
        Lift coefficient on ``A_ref`` held at every twist (:data:`CL_REF`).
    n_twist : int
        Number of twists over the range.
    n_chord, n_span : int
        Panels per surface.
    surfaces : sequence of str, optional
        The surfaces in the lattice (a sail set's own sails); default all.
    sail_set : str
        The sail set the rates are for (stored with them).

    Returns
    -------
    (records.TwistRates, dict)
        The rates with their standard errors, and the JSON-able QA document.

    Raises
    ------
    FitError
        Model ``twist``: the sail plan cannot be trimmed to ``cl_ref``, the
        twist range is empty, or the lattice gives non-finite results.
    DataError
        Bad sail-plan geometry (from ``coefpack.panel``), or a wake running
        along another sail at the trimmed onset angle.
    """
    s_g = float(boat.geometric_span_m)
    a_ref = float(boat.reference_area_m2)
    grid = twist_grid(config.twist_deg, n_twist)
    sections = load_sections(sailplan)
    if surfaces is not None:
        sections = select_surfaces(sections, surfaces, sail_set=sail_set)
    points, n_fact = twist_sweep(sections, grid, cl_ref=cl_ref, reference_area_m2=a_ref,
                                 mirror_z_m=config.mirror_z_m, rho_kgm3=boat.rho_air_kgm3,
                                 n_chord=n_chord, n_span=n_span,
                                 conventions={"wake": config.wake, "forces": config.forces,
                                              "lattice": config.lattice})
    rows = [point_row(p, s_g) for p in points]
    cd_fit = line_summary(grid, [r["cdi"] for r in rows], "cd")
    vce_fit = line_summary(grid, [r["vce"] for r in rows], "vce")
    sensitivity = cl_sensitivity(points[0], points[-1], cl_ref=cl_ref, d_cl=CL_SENSITIVITY,
                                 reference_area_m2=a_ref, geometric_span_m=s_g)
    span = effective_span(points[0].case, cl_ref=cl_ref, reference_area_m2=a_ref, geometric_span_m=s_g)
    rates = TwistRates(
        dcd_dtwist_per_deg=cd_fit["dcd_dtwist_per_deg"], dvce_dtwist_per_deg=vce_fit["dvce_dtwist_per_deg"],
        dcd_dtwist_stderr=cd_fit["stderr_per_deg"], dvce_dtwist_stderr=vce_fit["stderr_per_deg"],
        cl_ref=float(cl_ref), awa_deg=rows[0]["awa_deg"], r2_cd=cd_fit["r2"], r2_vce=vce_fit["r2"],
        twist_range_deg=(float(grid[0]), float(grid[-1])), sail_set=sail_set,
        surfaces=tuple(s.name for s in sections.surfaces),
        cl_range=(float(cl_ref) - CL_SENSITIVITY, float(cl_ref) + CL_SENSITIVITY))
    qa = {
        "model": MODEL,
        "method": "vortex-lattice (coefpack.panel): every surface twisted linearly in incidence from its foot "
                  "(0) to its head (twist deg less) about its luff; onset re-trimmed to cl_ref at each twist; "
                  "least-squares lines of the Trefftz-plane cdi and of vce = z_ce / S_G over twist",
        "rates": {"dcd_dtwist_per_deg": rates.dcd_dtwist_per_deg, "dcd_dtwist_stderr": rates.dcd_dtwist_stderr,
                  "dvce_dtwist_per_deg": rates.dvce_dtwist_per_deg,
                  "dvce_dtwist_stderr": rates.dvce_dtwist_stderr},
        "published_nacra17": dict(PUBLISHED_NACRA17),
        "ratio_to_published": {
            "dcd_dtwist": rates.dcd_dtwist_per_deg / PUBLISHED_NACRA17["dcd_dtwist_per_deg"],
            "dvce_dtwist": rates.dvce_dtwist_per_deg / PUBLISHED_NACRA17["dvce_dtwist_per_deg"]},
        "sail_set": sail_set,
        "cl_range": list(rates.cl_range),
        "cl_ref": float(cl_ref),
        "cl_ref_reason": "fully powered upwind trim, where the crew depowers by twisting: the top of the "
                         "wind-tunnel upwind lift curve, end of the linear range (seed 000 sec. 4.3, 10-25 deg "
                         "AWA) to the lift peak; on A_ref, the normalization of the wind-tunnel coefficients "
                         "the rates are added to. dvce/dtwist scales about as 1/cl_ref: see cl_sensitivity",
        "reference_area_m2": a_ref, "geometric_span_m": s_g,
        "mirror_z_m": None if config.mirror_z_m is None else float(config.mirror_z_m),
        "onset": {"kind": "uniform (no gradient: the rates are increments on the twisted-flow tunnel data)",
                  "rho_kgm3": float(boat.rho_air_kgm3), "aws_mps": 1.0},
        "twist_range_deg": [float(grid[0]), float(grid[-1])],
        "twisted_surfaces": [s.name for s in sections.surfaces],
        "points": rows,
        "fits": {"cd": cd_fit, "vce": vce_fit},
        "cl_sensitivity": sensitivity,
        "effective_span": span,
        "loading": [loading(points[0]), loading(points[-1])],
        "lattice": lattice_summary(points, sections),
        "wake_clearance_deg": {
            "at_range_start": wake_clearance_deg(points[0]), "at_range_end": wake_clearance_deg(points[-1]),
            "meaning": "how many degrees the trimmed onset may close before a wake would run along another "
                       "sail (the lattice then refuses the case); null: clear for 5 deg or one surface"},
        "solves": {"twists": len(points), "factorizations": int(n_fact),
                   "note": "one LU per lattice build; trims, the cl sensitivity and the slope-based span are "
                           "right-hand sides on those factorizations"},
        "conventions": "cdi = D_i / (q A_ref) in the Trefftz plane; vce = z_ce_m / S_G with z_ce_m the moment "
                       "of the lift about the flow axis through the origin (z = 0, the water plane) over the "
                       "lift; twist positive = less incidence at the head",
    }
    return rates, qa
