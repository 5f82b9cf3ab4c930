"""Forces from a solved lattice: Kutta–Joukowski, Trefftz-plane induced drag, loading, centre of effort.

Conventions (docs/raw-data.md): with ``awa`` the apparent wind angle at the
reference height, the flow direction is ``d = (-cos awa, sin awa, 0)`` and the
lift direction ``l = (sin awa, cos awa, 0)`` (to leeward and forward); induced
drag is the force along ``d``; the centre of effort height ``z_ce_m`` is the
moment of the lift about the flow-direction axis through the origin divided
by the lift, which for a horizontal ``l`` and ``d`` is the lift-weighted mean
height ``sum(z F.l) / sum(F.l)``. Coefficients are normalized by
``0.5 rho AWS_ref^2 A`` with ``A`` the sum of the surfaces' planform areas
unless a reference area is given.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coefpack.errors import FitError

from .geometry import Lattice, Sections, build_lattice, span_collocation_fraction
from .solver import BODY_AFT, OnsetFlow, Solver, check_wake_geometry

Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Result:
    """One solved case. Forces in N, lengths in m, coefficients on ``reference_area_m2``."""

    awa_deg: float
    aws_mps: float
    cl: float
    cdi: float
    cdi_nearfield: float
    lift_n: float
    induced_drag_n: float
    z_ce_m: float
    span_efficiency: float
    effective_span_m: float
    reference_area_m2: float
    lift_share: dict
    force_n: np.ndarray
    loading: dict = field(repr=False)
    gamma: np.ndarray = field(repr=False)
    n_panels: int = 0

    def to_dict(self, loading: bool = True) -> dict:
        """JSON-able summary (SI, names carry units)."""
        out = {
            "awa_deg": self.awa_deg, "aws_mps": self.aws_mps, "cl": self.cl, "cdi": self.cdi,
            "cdi_nearfield": self.cdi_nearfield, "lift_n": self.lift_n,
            "induced_drag_n": self.induced_drag_n, "z_ce_m": self.z_ce_m,
            "span_efficiency": self.span_efficiency, "effective_span_m": self.effective_span_m,
            "reference_area_m2": self.reference_area_m2,
            "lift_share": {k: float(v) for k, v in self.lift_share.items()},
            "force_n": [float(v) for v in self.force_n], "n_panels": self.n_panels,
        }
        if loading:
            out["loading"] = {name: {k: [float(x) for x in v] for k, v in d.items()}
                              for name, d in self.loading.items()}
        return {k: (float(v) if isinstance(v, (np.floating, float)) else v) for k, v in out.items()}


def _directions(awa_deg: float):
    a = np.radians(awa_deg)
    return np.array([-np.cos(a), np.sin(a), 0.0]), np.array([np.sin(a), np.cos(a), 0.0])


def _span_m(solver: Solver) -> float:
    """Geometric span of the system including images (m): the z extent, doubled to the plane."""
    pts = np.concatenate([g.reshape(-1, 3) for g in solver.lattice.grid_m])
    if solver.mirror_z_m is None:
        return float(pts[:, 2].max() - pts[:, 2].min())
    return 2.0 * float(pts[:, 2].max() - solver.mirror_z_m)


def segment_forces(solver: Solver, gamma, flow: OnsetFlow) -> np.ndarray:
    """Kutta–Joukowski force (N) on every bound filament: ``rho g (V_onset + v_induced) x l``.

    Filaments the solver's ``forces`` convention does not book get zero
    (``solver.force_weight``).

    The local velocity includes the induced velocity of every other filament
    and image (a filament's own is zero by the core regularization), as in
    Katz & Plotkin sec. 12.3; this resolves the force on the interacting sails.
    """
    lat = solver.lattice
    mid = 0.5 * (lat.seg_a_m + lat.seg_b_m)
    vel = flow.velocity(mid) + solver.bound_velocity(gamma)
    g = (lat.seg_incidence @ gamma) * solver.force_weight
    return flow.rho_kgm3 * g[:, None] * np.cross(vel, lat.seg_b_m - lat.seg_a_m)


def _traces(points_m, leg_dir, d) -> np.ndarray:
    """Where the legs from ``points_m`` along ``leg_dir`` cut the plane through the origin
    normal to ``d`` (m); a leg within 60 deg of the plane is projected along ``d`` instead."""
    along = leg_dir @ d
    steep = along >= 0.5
    direction = np.where(steep[:, None], leg_dir, d)
    return points_m - ((points_m @ d) / np.where(steep, along, 1.0))[:, None] * direction


def trefftz_drag_n(solver: Solver, gamma, d, rho_kgm3: float) -> float:
    """Induced drag (N) in the Trefftz plane normal to ``d``.

    The trailing legs cut the plane in 2-D point vortices (their images
    included); with ``w`` the velocity they induce at the middle of each strip's
    wake trace, ``D = -rho/2 sum Gamma_strip (w . (d x s)) |s|`` with ``s`` the
    trace of the strip's trailing edge. The traces are where the legs cut the
    plane through the origin normal to ``d``, followed along each leg (along
    ``d`` itself for a leg within 60 deg of the plane); for legs along ``d``
    (uniform onset) that is the projection along ``d``. The 2-D point-vortex
    field ignores the remaining skew of legs not normal to the plane (twisted
    flow). A body-axis wake (``solver.wake == "body"``) is cut by the plane
    normal to its legs, and the drag is the force along them (AVL's and
    AeroSandbox's Trefftz plane ``x = const``).
    """
    if solver.wake == "body":
        d = BODY_AFT
    lat = solver.lattice
    legs = lat.legs_incidence @ gamma
    p = _traces(lat.legs_m, solver.legs_dir, d)
    pts, strengths = p, legs
    if solver.mirror_z_m is not None:
        img = lat.legs_m.copy()
        img[:, 2] = 2.0 * solver.mirror_z_m - img[:, 2]
        pi = _traces(img, solver.legs_dir * [1.0, 1.0, -1.0], d)
        pts, strengths = np.concatenate([p, pi]), np.concatenate([legs, -legs])
    # Ring lattice: evaluate where the collocation points sit spanwise (cosine mid-angle of the
    # strip): on the cosine lattice that is where the discrete downwash is consistent with the
    # strip circulations, so the quadrature of Gamma w converges like 1/n^2. Horseshoes: one
    # element per panel, at its middle like its collocation point (lattice.trace_elements).
    pairs, panel, f, _ = lat.trace_elements()
    total = 0.0
    # Blocks of elements: a horseshoe lattice has one per panel and a leg per node, and the
    # (elements x legs x 3) table of 2,000 panels would take 0.2 GB at once.
    for start in range(0, len(panel), 512):
        sl = slice(start, start + 512)
        n0, n1 = pairs[sl, 0], pairs[sl, 1]
        mid = p[n0] + f[sl, None] * (p[n1] - p[n0])
        r = mid[:, None, :] - pts[None]
        r2 = np.einsum("msc,msc->ms", r, r)
        # A line vortex along +d of strength G induces G/(2 pi) (d x r)/|r|^2 in the plane.
        w = np.einsum("ms,msc->mc", strengths[None] / (2.0 * np.pi * r2), np.cross(d, r))
        total += np.sum(gamma[panel[sl]] * np.einsum("mc,mc->m", w, np.cross(d, p[n1] - p[n0])))
    return float(-0.5 * rho_kgm3 * total)


def evaluate(solver: Solver, flow: OnsetFlow, gamma=None, reference_area_m2: float | None = None
             ) -> Result:
    """Solve (unless ``gamma`` is given) and reduce to coefficients, loading and centre of effort."""
    lat = solver.lattice
    if gamma is None:
        gamma = solver.circulation(flow)
    z_top = float(max(g[..., 2].max() for g in lat.grid_m))
    _, awa_ref, aws_ref = flow.reference(z_top)
    d, l = _directions(awa_ref)
    areas = lat.surface_area_m2()
    area = float(areas.sum() if reference_area_m2 is None else reference_area_m2)
    q = 0.5 * flow.rho_kgm3 * aws_ref ** 2
    f_seg = segment_forces(solver, gamma, flow)
    lift_seg = f_seg @ l
    force = f_seg.sum(axis=0)
    lift = float(lift_seg.sum())
    z_mid = 0.5 * (lat.seg_a_m[:, 2] + lat.seg_b_m[:, 2])
    z_ce = float(np.sum(z_mid * lift_seg) / lift) if lift != 0.0 else float("nan")
    drag = trefftz_drag_n(solver, gamma, d, flow.rho_kgm3)
    n_strips = len(lat.strip_surface)
    # Spanwise filaments book to their strip; chordwise ones half to each neighbour.
    w1 = np.where(lat.seg_spanwise, 1.0, 0.5)
    f_strip = np.zeros((n_strips, 3))
    np.add.at(f_strip, lat.seg_strip, w1[:, None] * f_seg)
    np.add.at(f_strip, lat.seg_strip2, np.where(lat.seg_spanwise, 0.0, 0.5)[:, None] * f_seg)
    lift_strip = f_strip @ l
    loading, share = {}, {}
    for si, name in enumerate(lat.names):
        m = lat.strip_surface == si
        lpl = lift_strip[m] / lat.strip_width_m[m]
        loading[name] = {
            "z_m": lat.strip_mid_m[m, 2], "lift_per_length_npm": lpl,
            "cl_c_m": lpl / q, "cl_local": lpl / (q * lat.strip_chord_m[m]),
            "gamma_m2ps": lat.strip_circulation(gamma)[m],
        }
        share[name] = float(lift_strip[m].sum() / lift) if lift != 0.0 else float("nan")
    b = _span_m(solver)
    factor = 2.0 if solver.mirror_z_m is not None else 1.0  # the image doubles L and D
    e = factor * lift ** 2 / (np.pi * q * drag * b ** 2) if drag > 0 else float("nan")
    s_e = float(np.sqrt(lift ** 2 / (np.pi * q * drag))) if drag > 0 else float("nan")
    return Result(
        awa_deg=awa_ref, aws_mps=aws_ref, cl=lift / (q * area), cdi=drag / (q * area),
        cdi_nearfield=float(force @ d) / (q * area), lift_n=lift, induced_drag_n=drag,
        z_ce_m=z_ce, span_efficiency=float(e), effective_span_m=s_e, reference_area_m2=area,
        lift_share=share, force_n=force, loading=loading, gamma=gamma, n_panels=lat.n_panels,
    )


# --------------------------------------------------------------------------- #
# Trim to a lift coefficient
# --------------------------------------------------------------------------- #
def lift_curve(solver: Solver, flow: OnsetFlow, reference_area_m2: float | None = None):
    """``cl(delta_deg)`` for the onset rotated by ``delta_deg``, from two solves only.

    Rotating every onset vector by ``delta`` about the vertical,
    ``V(delta) = cos(delta) V + sin(delta) (V x z)``, so circulations and
    induced velocities are the same combination of two solutions and the
    Kutta–Joukowski force a quadratic form in ``(cos, sin)``. The factorization
    is reused for both right-hand sides.
    """
    lat = solver.lattice
    mid = 0.5 * (lat.seg_a_m + lat.seg_b_m)
    v_a = flow.velocity(lat.collocation_m)
    rhs = np.stack([v_a, np.cross(v_a, Z)], axis=-1)
    gam = solver.circulation(rhs)                                    # (n, 2)
    u_a = flow.velocity(mid)
    u = np.stack([u_a, np.cross(u_a, Z)], axis=-1)
    w = u + solver.bound_velocity(gam)                               # (s, 3, 2)
    g = (lat.seg_incidence @ gam) * solver.force_weight[:, None]     # (s, 2)
    dl = lat.seg_b_m - lat.seg_a_m
    # f[i][j] = sum rho g_i (W_j x dl)
    f = np.array([[flow.rho_kgm3 * np.sum(g[:, i, None] * np.cross(w[:, :, j], dl), axis=0)
                   for j in range(2)] for i in range(2)])
    z_top = float(max(gr[..., 2].max() for gr in lat.grid_m))
    _, awa_ref, aws_ref = flow.reference(z_top)
    area = float(lat.surface_area_m2().sum() if reference_area_m2 is None else reference_area_m2)
    q = 0.5 * flow.rho_kgm3 * aws_ref ** 2
    _, l0 = _directions(awa_ref)
    l1 = np.cross(l0, Z)

    def cl(delta_deg):
        c, s = np.cos(np.radians(delta_deg)), np.sin(np.radians(delta_deg))
        force = c * c * f[0, 0] + c * s * (f[0, 1] + f[1, 0]) + s * s * f[1, 1]
        return float(force @ (c * l0 + s * l1)) / (q * area)

    return cl


def solve_delta_for_cl(cl_of_delta, cl_target: float, step_deg: float = 1.0, admissible=None) -> float:
    """Rotation ``delta_deg`` (deg) nearest zero with ``cl(delta) = cl_target``.

    ``cl(delta)`` is scanned over the whole circle (where ``admissible(delta)``
    holds, when given), so a root is found from any start; a target out of
    reach raises :class:`FitError` with the range of cl the lattice reaches.
    """
    if not np.isfinite(cl_target):
        raise FitError("panel/trim", f"the target lift coefficient must be finite, not {cl_target:g}")
    grid = np.arange(-180.0, 180.0 + 1e-9, step_deg)
    ok = np.ones(len(grid), bool) if admissible is None else np.array([bool(admissible(x)) for x in grid])
    vals = np.array([cl_of_delta(x) for x in grid]) - cl_target
    sign = np.flatnonzero((np.sign(vals[:-1]) != np.sign(vals[1:])) & ok[:-1] & ok[1:])
    if sign.size == 0:
        v = np.where(ok, vals, np.nan)
        lo, hi = int(np.nanargmin(v)), int(np.nanargmax(v))
        raise FitError("panel/trim", f"no onset angle gives cl = {cl_target:g}: this lattice reaches cl "
                       f"{vals[lo] + cl_target:.4g} .. {vals[hi] + cl_target:.4g} (at {grid[lo]:+.0f} and "
                       f"{grid[hi]:+.0f} deg from the start" + (", onsets from ahead of the trailing edges"
                                                                 if admissible is not None else "") + ")")
    k = sign[np.argmin(np.abs(grid[sign] + 0.5 * step_deg))]
    from scipy.optimize import brentq  # here: scipy.optimize costs ~1 s to import, most runs never trim

    return float(brentq(lambda x: cl_of_delta(x) - cl_target, grid[k], grid[k + 1], xtol=1e-10))


def onset_from_ahead(lattice: Lattice, flow: OnsetFlow):
    """``delta -> bool``: the onset rotated by ``delta`` meets every strip within 90 deg of its
    chord (leading to trailing edge), the range where legs along it run aft
    (:func:`coefpack.panel.solver.check_legs_run_aft`)."""
    chords = np.concatenate([(g[-1] - g[0])[:-1] + (g[-1] - g[0])[1:] for g in lattice.grid_m])
    z = np.concatenate([0.5 * (g[-1, :-1, 2] + g[-1, 1:, 2]) for g in lattice.grid_m])

    def admissible(delta_deg: float) -> bool:
        d = flow.rotated(delta_deg).direction(np.column_stack([np.zeros_like(z), np.zeros_like(z), z]))
        return bool(np.all(np.einsum("kc,kc->k", chords, d) > 0.0))

    return admissible


def trim_to_cl(solver: Solver, flow: OnsetFlow, cl_target: float,
               reference_area_m2: float | None = None):
    """Rotate ``flow`` so that ``cl == cl_target`` on this solver's factorization (legs kept).

    Returns ``(delta_deg, Result)``; :func:`run_case` with ``cl_target`` also
    re-aligns the legs with the trimmed onset.
    """
    delta = solve_delta_for_cl(lift_curve(solver, flow, reference_area_m2), cl_target)
    return delta, evaluate(solver, flow.rotated(delta), reference_area_m2=reference_area_m2)


@dataclass(frozen=True)
class Case:
    """A solved case and the solver it was solved with (for reuse and export)."""

    result: Result
    solver: Solver
    flow: OnsetFlow
    factorizations: int


def run_case(sections: Sections | Lattice, flow: OnsetFlow, *, mirror_z_m: float | None = None,
             n_chord: int = 10, n_span: int = 40, cl_target: float | None = None,
             reference_area_m2: float | None = None, wake_tolerance_deg: float = 0.01,
             max_wake_iterations: int = 6, interpolation: str = "linear", wake: str = "onset",
             forces: str = "all", lattice: str | None = None, factorization: str = "lu") -> Case:
    """Build, solve and reduce one case; with ``cl_target``, trim the onset angle to it.

    With ``wake="onset"`` the trailing legs follow the free stream of the onset
    being solved. A trim changes the onset angle, so after each trim (done on
    the reused factorization) the lattice is re-built with legs along the
    trimmed onset until the angle moves by less than ``wake_tolerance_deg``.
    With ``wake="body"`` the legs run aft whatever the onset: one factorization.
    ``forces`` chooses the filaments whose forces are booked (see
    :class:`coefpack.panel.solver.Solver`). ``lattice`` is the lattice's kind,
    ``"ring"`` (default), AeroSandbox's ``"horseshoe"`` or AVL's ``"planar"``
    (:mod:`coefpack.panel.horseshoe`);
    a lattice already built must be of that kind. ``factorization`` is the solver's
    (:data:`coefpack.panel.factorization.FACTORIZATIONS`): ``"inverse"`` spares a one-shot
    run scipy's import.
    """
    if isinstance(sections, Lattice):
        if lattice is not None and lattice != sections.kind:
            raise ValueError(f"run_case: lattice={lattice!r}, but a {sections.kind} lattice was given")
        lattice = sections
    else:
        lattice = build_lattice(sections, n_chord, n_span, interpolation, kind=lattice or "ring")
    if cl_target is not None and not np.isfinite(cl_target):
        raise FitError("panel/trim", f"the target lift coefficient must be finite, not {cl_target:g}")
    wake_flow = flow
    n_fact = 0
    history = []      # (leg offset, trim rotation from it) of each pass, deg
    for k in range(max_wake_iterations):
        # A trim's first pass only guesses the wake: its legs are checked once they follow the
        # trimmed onset (a start abaft the beam would otherwise refuse a rig that trims well).
        guess = k == 0 and cl_target is not None and wake == "onset"
        solver = Solver(lattice, wake_flow, mirror_z_m, wake=wake, forces=forces, check_wake=not guess,
                        factorization=factorization)
        n_fact += 1
        if cl_target is None:
            break
        delta = solve_delta_for_cl(lift_curve(solver, wake_flow, reference_area_m2), cl_target,
                                   admissible=onset_from_ahead(lattice, wake_flow))
        if abs(delta) < wake_tolerance_deg or wake == "body":
            wake_flow = wake_flow.rotated(delta)
            if guess:
                check_wake_geometry(lattice, solver.leg_dir)
            break
        history.append((wake_flow.offset_deg, delta))
        wake_flow = wake_flow.rotated(_wake_step_deg(history))
    else:
        raise FitError("panel/trim", f"the wake direction did not settle while trimming to cl = {cl_target:g}: "
                       f"after {max_wake_iterations} passes re-aligning the legs still turns the trimmed "
                       f"onset by {history[-1][1]:.3g} deg (tolerance {wake_tolerance_deg:g}); near the "
                       "lattice's largest cl the trim angle is very sensitive to the wake, so aim lower")
    result = evaluate(solver, wake_flow, reference_area_m2=reference_area_m2)
    return Case(result=result, solver=solver, flow=wake_flow, factorizations=n_fact)


def _wake_step_deg(history) -> float:
    """Next rotation of the legs: the trim's own rotation, or, from the second pass on, the
    secant step on ``delta(offset) = 0`` when it is no longer than twice the trim's. Where
    ``delta`` falls slowly with the offset (high cl, the trim barely moved by the legs) the
    plain fixed-point step crawls and the secant converges in a few passes."""
    offset, delta = history[-1]
    if len(history) < 2:
        return delta
    offset0, delta0 = history[-2]
    if delta == delta0:
        return delta
    secant = -delta * (offset - offset0) / (delta - delta0)
    return secant if abs(secant) <= 2.0 * abs(delta) else delta
