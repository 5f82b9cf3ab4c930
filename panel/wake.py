"""Checks that a lattice and its prescribed wake can be solved: no surface below its image,
legs that run aft, no wake along or through another surface, a well-conditioned system.

A linear vortex lattice with a prescribed straight wake (Katz & Plotkin sec. 12.3)
cannot represent a wake running over a sail or along another one; these checks
refuse such cases with the reason, instead of returning numbers.
"""

from __future__ import annotations

import numpy as np

from coefpack.errors import DataError

from . import influence
from .lattice import Lattice


class IllPosedWakeError(DataError):
    """A wake that runs along (or through) another surface: a linear vortex lattice cannot
    represent it, so no numbers are returned."""


# A healthy lattice's condition number grows like n_span^2 on the cosine spacing (demo rig on
# the image plane: 9e2 at 10 x 40, 6e4 at 5 x 400 per sail); a spurious near-singular mode (the
# saw-tooth of issue 18: 1.6e8 at 5 x 200 with the collocation on the cambered surface) lies
# orders of magnitude above.
MAX_CONDITION = 1e7


class IllConditionedLatticeError(DataError):
    """A lattice whose linear system is (nearly) singular: no accurate numbers can be had."""


def check_conditioning(lattice: Lattice, *, singular: bool, rcond) -> None:
    """Refuse a factorized system that is ``singular`` (a zero pivot) or whose condition number
    (``1 / rcond()``, LAPACK ``gecon``'s estimate or the inverse's exact one, one norm of
    ``A^T``) exceeds ``MAX_CONDITION``, naming the likely cause."""
    if singular:
        raise IllPosedWakeError(lattice.path, "the vortex-lattice system is singular: two "
                                "surfaces or a surface and its wake coincide")
    rcond = rcond()
    if rcond * MAX_CONDITION >= 1.0:
        return
    aspect = lattice.panel_aspect_ratio()
    raise IllConditionedLatticeError(
        lattice.path, f"the vortex-lattice system is ill-conditioned (condition number about "
        f"{1.0 / rcond:.2g}, limit {MAX_CONDITION:.0e}) on {lattice.n_chord} x {lattice.n_span} "
        f"panels per surface, panels up to {aspect:.3g} times longer than wide: the lattice "
        "cannot resolve the loading accurately; use fewer spanwise or more chordwise panels, or "
        "move the surfaces apart")


def check_straight_legs(lattice: Lattice, wake: str) -> None:
    """Refuse horseshoes whose straight legs run along the onset (AeroSandbox's
    ``align_trailing_vortices_with_wind=True``) on the ``horseshoe`` and ``planar`` lattices.

    Such legs leave every quarter chord at the local incidence, so they pass the
    collocation points behind, on their own strip, at the chordwise distance times the
    incidence's sine: 30 (a flat sail at 8 deg) to 78 (the demo main at awa 25 deg) strip
    widths off the legs' plane at 16 x 40, against none for body-axis legs on the planar
    lattice. A strip's trailing pair then hardly sets its own downstream normal velocity,
    the chordwise rows decouple and their legs shed large opposite strengths: against AVL
    cl +15 to +32 % and cdi +31 to +268 % on every reference sail, span efficiency 0.14 on
    a flat sail at 4 x 40 (0.59 with body-axis legs), no convergence with the lattice. Every
    lifting sail has incidence, so the combination is refused whatever the geometry."""
    if lattice.horseshoe and wake == "onset":
        raise IllPosedWakeError(
            lattice.path, f"the {lattice.kind} lattice cannot take wake 'onset': its straight legs "
            "would leave each quarter chord along the onset and pass the panels behind tens of strip "
            "widths off the surface (cl +15-32 %, cdi up to 3.7x against AVL); use wake 'body', or "
            "the ring lattice, whose legs follow the sail to its trailing edge")


def check_above_image(lattice: Lattice, mirror_z_m: float) -> None:
    """Refuse a surface reaching below the image plane: it would overlap its own image (a
    foot 1 mm below the water gave cl 1.62 instead of 1.30, one 0.5 m below z_ce = -62 m)."""
    tol = 1e-9 * lattice.reference_length_m
    for si, grid in enumerate(lattice.grid_m):
        low = float(grid[..., 2].min())
        if low < mirror_z_m - tol:
            raise DataError(lattice.path, f"surface '{lattice.names[si]}' reaches z = {low:.4g} m, below "
                            f"the image plane z = {mirror_z_m:g} m: a surface must lie above its mirror "
                            "image (raise the foot, or lower the image plane)", line=_te_line(lattice, si))


def check_wake_geometry(lattice: Lattice, leg_dir: np.ndarray) -> None:
    """Every wake check: legs running aft (:func:`check_legs_run_aft`), no wake along or
    through another surface (:func:`check_wakes`)."""
    check_legs_run_aft(lattice, leg_dir)
    with influence.one_blas_thread():
        check_wakes(lattice, leg_dir)


# Largest angle (deg) between a trailing leg and its strip's chord (leading to trailing
# edge) before the wake is refused: beyond 90 deg the legs run forward, back over the sail.
MAX_LEG_ANGLE_DEG = 90.0


def check_legs_run_aft(lattice: Lattice, leg_dir: np.ndarray) -> None:
    """Refuse legs that leave a trailing edge forwards, back over their own sail (onsets
    from abaft the beam with the wake along the onset: ``awa`` past about 90 deg less the
    sail's incidence). A lattice with a prescribed wake cannot represent that flow (it
    printed cl 4.1 at awa 150 deg); the limit is stated in the message."""
    n_te = lattice.n_span + 1
    for si, grid in enumerate(lattice.grid_m):
        chord = grid[-1] - grid[0]
        chord /= np.maximum(np.linalg.norm(chord, axis=1, keepdims=True), 1e-300)
        cos = np.einsum("kc,kc->k", chord, leg_dir[si * n_te:(si + 1) * n_te])
        angle = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
        k = int(np.argmax(angle))
        if angle[k] > MAX_LEG_ANGLE_DEG:
            raise IllPosedWakeError(
                lattice.path, f"the wake of '{lattice.names[si]}' would leave its trailing edge "
                f"{angle[k]:.1f} deg off the chord at z = {grid[-1, k, 2]:.3g} m, running forward over "
                f"the sail; a prescribed-wake lattice needs it within {MAX_LEG_ANGLE_DEG:g} deg "
                "(onset from ahead of the trailing edges; downwind the flow separates and a lattice "
                "does not apply)", line=_te_line(lattice, si))


# --------------------------------------------------------------------------- #
# Wake checks
# --------------------------------------------------------------------------- #
def check_wakes(lattice: Lattice, leg_dir: np.ndarray, tolerance: float = 0.25) -> None:
    """Refuse a wake that lies in, or passes through, another surface.

    A vortex lattice with a prescribed wake cannot represent a jib wake lying
    in the main's plane: the trailing legs would run through the main's
    collocation points (unbounded induced velocity, a singular or meaningless
    system). The wake sheet of each strip (the ribbon between its two legs)
    is tested against every collocation point of the other surfaces: a point
    closer to the sheet than ``tolerance`` times its own panel's chordwise
    length is "in the wake". A leg that crosses another surface is refused too.

    Raises
    ------
    IllPosedWakeError
    """
    names = lattice.names
    n_surf = len(names)
    if n_surf < 2:
        return
    per = lattice.n_chord * lattice.n_span
    for sa in range(n_surf):
        strips = np.flatnonzero(lattice.strip_surface == sa)
        nodes = lattice.te_strip_nodes[strips]
        o = lattice.te_m[nodes[:, 0]]
        e1 = lattice.te_m[nodes[:, 1]] - o
        e2 = 0.5 * (leg_dir[nodes[:, 0]] + leg_dir[nodes[:, 1]])
        nrm = np.cross(e1, e2)
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        for sb in range(n_surf):
            if sb == sa:
                continue
            grid = lattice.grid_m[sb]
            pts = lattice.collocation_m[sb * per:(sb + 1) * per]
            dx = np.linalg.norm(grid[1:, :-1] - grid[:-1, :-1], axis=2)
            h = tolerance * (0.5 * (dx + np.linalg.norm(grid[1:, 1:] - grid[:-1, 1:], axis=2)))
            h = h.reshape(-1)
            # r = p - o for every (point, strip); its dot products with the strip vectors are
            # matrix products (p.v - o.v), the in-plane part r - gam nrm never formed.
            gam = pts @ nrm.T - np.einsum("sc,sc->s", o, nrm)
            # Solve inplane = alpha e1 + beta e2 (2x2 normal equations per strip).
            g11 = np.einsum("sc,sc->s", e1, e1)
            g12 = np.einsum("sc,sc->s", e1, e2)
            g22 = np.einsum("sc,sc->s", e2, e2)
            det = g11 * g22 - g12 * g12
            p1 = pts @ e1.T - np.einsum("sc,sc->s", o, e1) - gam * np.einsum("sc,sc->s", nrm, e1)
            p2 = pts @ e2.T - np.einsum("sc,sc->s", o, e2) - gam * np.einsum("sc,sc->s", nrm, e2)
            alpha = (g22 * p1 - g12 * p2) / det
            beta = (g11 * p2 - g12 * p1) / det
            hit = (np.abs(gam) < h[:, None]) & (alpha >= 0.0) & (alpha <= 1.0) & (beta > 0.0)
            if hit.any():
                m, k = np.argwhere(hit)[0]
                raise IllPosedWakeError(
                    lattice.path,
                    f"the wake of '{names[sa]}' lies in the plane of '{names[sb]}' (it passes "
                    f"{abs(gam[m, k]):.3g} m from a collocation point at z = {pts[m, 2]:.3g} m): "
                    "a vortex lattice with a prescribed wake cannot represent a wake running "
                    "along another sail; move the surfaces apart or change the onset angle",
                    line=_te_line(lattice, sa))
            crossed = _legs_cross(o, lattice.te_m[nodes[:, 1]], e2, grid)
            if crossed is not None:
                raise IllPosedWakeError(
                    lattice.path,
                    f"the wake of '{names[sa]}' passes through '{names[sb]}' near z = "
                    f"{crossed:.3g} m: a prescribed straight wake cannot cross another sail",
                    line=_te_line(lattice, sa))


def _te_line(lattice: Lattice, surface_index: int):
    lines = lattice.section_lines[surface_index] if lattice.section_lines else ()
    return lines[0] if lines else None


def _legs_cross(o, o2, d, grid):
    """Height (m) where a strip-centre wake ray from the trailing edge crosses ``grid``, or None."""
    start = 0.5 * (o + o2)
    tri_a = np.concatenate([grid[:-1, :-1].reshape(-1, 3), grid[1:, 1:].reshape(-1, 3)])
    tri_b = np.concatenate([grid[1:, :-1].reshape(-1, 3), grid[:-1, 1:].reshape(-1, 3)])
    tri_c = np.concatenate([grid[1:, 1:].reshape(-1, 3), grid[:-1, :-1].reshape(-1, 3)])
    t, hit = influence.ray_triangle(start, d, tri_a, tri_b, tri_c)
    if not hit.any():
        return None
    r, k = np.argwhere(hit)[0]
    return float(start[r, 2] + t[r, k] * d[r, 2])
