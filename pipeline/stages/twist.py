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
from coefpack.pipeline.stages.twist_lines import (MODEL, joint_slope_covariance, line_summary,  # noqa: F401
                                                 loo_outliers, polynomial_fit)
from coefpack.pipeline.stages.twist_checks import (SPAN_CL_FACTORS, cl_sensitivity, effective_span,  # noqa: F401
                                                  trim_error, wake_clearance_deg)
from coefpack.pipeline.stages.twist_qa import lattice_summary, loading, onset_summary, point_row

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


def rates_correlation(cov) -> float:
    """Correlation of the two rates from their joint covariance (0 when either variance is 0)."""
    d = float(cov[0, 0] * cov[1, 1])
    return float(cov[0, 1] / np.sqrt(d)) if d > 0.0 else 0.0


def twist_grid(twist_deg, n_twist: int = N_TWIST) -> np.ndarray:
    """``n_twist`` evenly spaced twists (deg) over ``twist_deg = (lo, hi)``."""
    lo, hi = (float(v) for v in twist_deg)
    if not hi > lo:
        raise FitError(MODEL, f"twist_deg = [{lo:g}, {hi:g}] has no spread: the rates need a range "
                       "of twist (lo < hi)")
    if n_twist < 4:
        raise FitError(MODEL, f"n_twist = {n_twist}: the line and its curvature check need at least 4 twists")
    return np.linspace(lo, hi, n_twist)


def onset_at(onset, awa_ref_deg: float, rho_kgm3: float, lattice):
    """The onset whose angle at the lattice's reference height is ``awa_ref_deg``: uniform without a
    profile, else the profile ``onset`` (an ``OnsetFlow`` varying with height) turned as a whole."""
    from coefpack.panel.solver import OnsetFlow

    if onset is None:
        return OnsetFlow(awa_deg=float(awa_ref_deg), rho_kgm3=rho_kgm3)
    _, awa, _ = onset.reference(float(max(g[..., 2].max() for g in lattice.grid_m)))
    return onset.rotated(float(awa_ref_deg) - awa)


def onset_profile(config: SailplanConfig, rho_kgm3: float):
    """The twisted onset of ``[sailplan.onset]`` (:func:`coefpack.panel.onset.twisted_onset`), or ``None``."""
    if config.onset is None:
        return None
    from coefpack.panel.onset import twisted_onset

    o = config.onset
    return twisted_onset(profile=o.profile, tws_ref_mps=o.tws_mps, z_ref_m=o.z_ref_m, shape=o.shape,
                         twa_deg=o.twa_deg, boat_speed_mps=o.boat_speed_mps, rho_kgm3=rho_kgm3)


def _first_guess_deg(lattice, cl_ref, reference_area_m2, mirror_z_m, rho_kgm3, twist_deg: float,
                     onset=None) -> float:
    """Onset angle (deg) that trims ``lattice`` to ``cl_ref``, legs along the starting onset.

    Only a starting value: the wake check is left to the solver whose numbers
    are kept (a start in the range where the jib wake grazes the main would
    otherwise refuse a sail plan that trims well clear of it).
    """
    from coefpack.panel import forces
    from coefpack.panel.solver import Solver

    flow = onset_at(onset, AWA_START_DEG, rho_kgm3, lattice)
    # Horseshoes take body-axis legs only (panel.wake.check_straight_legs); a start needs no more.
    solver = Solver(lattice, flow, mirror_z_m, check_wake=False, wake="body" if lattice.horseshoe else "onset")
    try:
        delta = forces.solve_delta_for_cl(forces.lift_curve(solver, flow, reference_area_m2), cl_ref)
    except FitError as exc:
        raise trim_error(exc, cl_ref, twist_deg) from exc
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
                n_span: int = N_SPAN, conventions: dict | None = None, onset=None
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
    onset : coefpack.panel.solver.OnsetFlow, optional
        A profile varying with height (:func:`onset_profile`), turned as a whole by the trim;
        default a uniform onset.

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
    from coefpack.panel.solver import IllPosedWakeError

    grid = np.asarray(twist_deg, dtype=float)
    cases, awa, n_fact = [], [], 0
    for k, t in enumerate(grid):
        lattice = geometry.build_lattice(geometry.twisted(sections, float(t)), n_chord, n_span,
                                         kind=(conventions or {}).get("lattice", "ring"))
        if k == 0:
            guess = _first_guess_deg(lattice, cl_ref, reference_area_m2, mirror_z_m, rho_kgm3, float(t), onset)
            n_fact += 1
        elif k == 1:
            guess = awa[0] + (t - grid[0]) * lift_weighted_twist_fraction(cases[0].case, sections)
        else:
            # The trim angle is smooth in twist: a linear extrapolation usually lands within the
            # wake tolerance, so no second factorization is needed to re-align the legs.
            guess = awa[-1] + (awa[-1] - awa[-2]) * (t - grid[k - 1]) / (grid[k - 1] - grid[k - 2])
        try:
            case = forces.run_case(lattice, onset_at(onset, guess, rho_kgm3, lattice),
                                   mirror_z_m=mirror_z_m, cl_target=cl_ref,
                                   reference_area_m2=reference_area_m2, **(conventions or {}))
        except IllPosedWakeError as exc:
            raise DataError(exc.path, f"twist stage, twist {t:g} deg trimmed to cl_ref = {cl_ref:g}: "
                            f"{exc.reason}", line=exc.line, column=exc.column) from exc
        except FitError as exc:
            raise trim_error(exc, cl_ref, float(t)) from exc
        r = case.result
        for key in ("cl", "cdi", "z_ce_m", "effective_span_m"):
            if not np.isfinite(getattr(r, key)):
                raise FitError(MODEL, f"the lattice gave a non-finite {key} at twist {t:g} deg "
                               f"(awa {r.awa_deg:.3f} deg)")
        cases.append(TwistPoint(float(t), case))
        awa.append(r.awa_deg)
        n_fact += case.factorizations
    return cases, n_fact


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
    # One BLAS thread, as in every stage: the same bits on any core count, and no idle OpenBLAS
    # thread spinning on the core the stage beside it in a build needs (the lattice's solves,
    # before they ran on one thread too, spun 1.0-2.0 s of CPU in this 1.4 s stage). SciPy
    # first: threadpoolctl limits only the BLAS libraries loaded when it is entered, and SciPy's
    # own OpenBLAS comes with scipy.linalg.
    import scipy.linalg  # noqa: F401
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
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
                                                  "lattice": config.lattice},
                                     onset=onset_profile(config, boat.rho_air_kgm3))
        rows = [point_row(p, s_g) for p in points]
        cd_fit = line_summary(grid, [r["cdi"] for r in rows], "cd")
        vce_fit = line_summary(grid, [r["vce"] for r in rows], "vce")
        rates_cov = joint_slope_covariance(grid, [[r["cdi"] for r in rows], [r["vce"] for r in rows]])
        sensitivity = cl_sensitivity(points[0], points[-1], cl_ref=cl_ref, d_cl=CL_SENSITIVITY,
                                     reference_area_m2=a_ref, geometric_span_m=s_g)
        span = effective_span(points[0].case, cl_ref=cl_ref, reference_area_m2=a_ref, geometric_span_m=s_g)
        rates = TwistRates(
            dcd_dtwist_per_deg=cd_fit["dcd_dtwist_per_deg"], dvce_dtwist_per_deg=vce_fit["dvce_dtwist_per_deg"],
            dcd_dtwist_stderr=cd_fit["stderr_per_deg"], dvce_dtwist_stderr=vce_fit["stderr_per_deg"],
            cl_ref=float(cl_ref), awa_deg=rows[0]["awa_deg"], r2_cd=cd_fit["r2"], r2_vce=vce_fit["r2"],
            twist_range_deg=(float(grid[0]), float(grid[-1])), sail_set=sail_set,
            surfaces=tuple(s.name for s in sections.surfaces),
            cl_range=(float(cl_ref) - CL_SENSITIVITY, float(cl_ref) + CL_SENSITIVITY),
            dcd_dvce_dtwist_covariance=float(rates_cov[0, 1]))
        qa = _qa_document(rates, rates_cov, config=config, boat=boat, grid=grid, points=points, rows=rows,
                          sections=sections, fits={"cd": cd_fit, "vce": vce_fit}, sensitivity=sensitivity,
                          span=span, n_fact=n_fact)
        return rates, qa


def _qa_document(rates: TwistRates, rates_cov, *, config: SailplanConfig, boat: BoatConfig, grid, points, rows,
                 sections, fits: dict, sensitivity: dict, span: dict, n_fact: int) -> dict:
    """The twist stage's JSON-able QA document (:func:`fit_twist_rates`)."""
    s_g, a_ref = float(boat.geometric_span_m), float(boat.reference_area_m2)
    return {
        "model": MODEL,
        "method": "vortex-lattice (coefpack.panel): every surface twisted linearly in incidence from its foot "
                  "(0) to its head (twist deg less) about its luff; onset re-trimmed to cl_ref at each twist; "
                  "least-squares lines of the Trefftz-plane cdi and of vce = z_ce / S_G over twist",
        "rates": {"dcd_dtwist_per_deg": rates.dcd_dtwist_per_deg, "dcd_dtwist_stderr": rates.dcd_dtwist_stderr,
                  "dvce_dtwist_per_deg": rates.dvce_dtwist_per_deg,
                  "dvce_dtwist_stderr": rates.dvce_dtwist_stderr,
                  "dcd_dvce_dtwist_covariance": rates.dcd_dvce_dtwist_covariance,
                  "correlation": rates_correlation(rates_cov)},
        "published_nacra17": dict(PUBLISHED_NACRA17),
        "ratio_to_published": {
            "dcd_dtwist": rates.dcd_dtwist_per_deg / PUBLISHED_NACRA17["dcd_dtwist_per_deg"],
            "dvce_dtwist": rates.dvce_dtwist_per_deg / PUBLISHED_NACRA17["dvce_dtwist_per_deg"]},
        "sail_set": rates.sail_set,
        "cl_range": list(rates.cl_range),
        "cl_ref": float(rates.cl_ref),
        "cl_ref_reason": "fully powered upwind trim, where the crew depowers by twisting: the top of the "
                         "wind-tunnel upwind lift curve, end of the linear range (seed 000 sec. 4.3, 10-25 deg "
                         "AWA) to the lift peak; on A_ref, the normalization of the wind-tunnel coefficients "
                         "the rates are added to. dvce/dtwist scales about as 1/cl_ref: see cl_sensitivity",
        "reference_area_m2": a_ref, "geometric_span_m": s_g,
        "mirror_z_m": None if config.mirror_z_m is None else float(config.mirror_z_m),
        "onset": onset_summary(config.onset, points[0], boat.rho_air_kgm3),
        "twist_range_deg": [float(grid[0]), float(grid[-1])],
        "twisted_surfaces": [s.name for s in sections.surfaces],
        "points": rows,
        "fits": fits,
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
