"""The peers' horseshoe lattices: AeroSandbox's ``VortexLatticeMethod`` and AVL's construction
(issue 18 item 1), as alternatives to the vortex rings of :mod:`coefpack.panel.lattice`.

Every panel of the cambered, twisted surface carries one horseshoe vortex:

* the bound leg on the panel's quarter chord, from its left to its right side
  (``0.75 front + 0.25 back`` corners);
* two semi-infinite trailing legs that leave the bound leg's ends and run
  *straight* along one direction (the body axis aft, or the onset: the
  solver's ``wake`` convention) over the panels behind, instead of following
  the surface to the trailing edge as the rings' chordwise filaments do;
* the collocation point at the panel's three-quarter chord, half-way across
  the panel (the mean of its two sides' three-quarter points);
* the normal from the cross product of the cambered panel's diagonals;
* forces by Kutta–Joukowski on the bound legs only.

That is ``aerosandbox/aerodynamics/aero_3D/vortex_lattice_method.py`` of
AeroSandbox 4.2.10 (P. D. Sharpe, "AeroSandbox: a differentiable framework
for aircraft design optimization", MIT thesis, 2021, sec. 6.2) with
``align_trailing_vortices_with_wind=False``, and the classical horseshoe
lattice (J. Katz and A. Plotkin, "Low-Speed Aerodynamics", 2nd ed., 2001,
sec. 12.2).

``planar=True`` (``kind="planar"``) is M. Drela and H. Youngren's AVL 3.32
instead (``src/amake.f``): the same horseshoes, legs along x, but on flat chord
lines along the body axis (``RV = RLE + XVR*CHORD``), the sections' twist and
camber entering the normals only (``ANG = AINC - atan(SLOPEC)``, ``ENC = EC x EB``).
AVL also gives vortices of *another* surface a core of radius
``max(0.25 chord, 0.5 strip width)`` (``src/aic.f``, ``VRCORE = 0.25``), which
smooths the interaction of two sails close together; the solver applies it on this lattice
(:mod:`coefpack.panel.avlcore`).
All three constructions coincide on flat, untwisted surfaces.

On a flat, untwisted surface with legs along the chord the horseshoe legs
pass exactly through the downstream panels' bound-leg ends, and the lattice is
the ring lattice: both give the same circulations up to their collocation
placement. On a twisted or cambered sail the legs leave the surface, which
moves cl by 2–3 % (docs/panel.md).
"""

from __future__ import annotations

import numpy as np

from .lattice import Incidence, Lattice, cosine_spacing, surface_grid

# AVL's chord lines run along its x, aft: coefpack's -x.
BODY_AFT = np.array([-1.0, 0.0, 0.0])


def horseshoe_collocation(grid_m) -> np.ndarray:
    """Collocation points (nc, ns, 3): the mean of each panel's two sides' three-quarter points
    on the cambered grid (AeroSandbox's ``0.5 (0.25 FL + 0.75 BL) + 0.5 (0.25 FR + 0.75 BR)``)."""
    p34 = grid_m[:-1] + 0.75 * (grid_m[1:] - grid_m[:-1])
    return 0.5 * (p34[:, :-1] + p34[:, 1:])


def diagonal_normals(grid_m) -> np.ndarray:
    """Unit normals (nc, ns, 3) of the cambered panels from their diagonals, oriented like the
    ring lattice's (the sign of a normal cancels out of the boundary condition anyway)."""
    d1 = grid_m[1:, 1:] - grid_m[:-1, :-1]
    d2 = grid_m[1:, :-1] - grid_m[:-1, 1:]
    n = np.cross(d2, d1)
    return n / np.linalg.norm(n, axis=2, keepdims=True)


def build_horseshoe_lattice(sections, n_chord: int, n_span: int, interpolation: str = "linear",
                            planar: bool = False) -> Lattice:
    """A :class:`coefpack.panel.lattice.Lattice` of ``kind="horseshoe"`` (see the module doc),
    or with ``planar`` of ``kind="planar"``: AVL's construction, the same horseshoes on flat
    chord lines along the body axis (``-x``, each section's chord length, no twist, no camber),
    twist and camber only in the normals (:func:`planar_normals`).

    The bound filaments (``seg_*``) are the bound legs, one per panel (strength
    its horseshoe's, booked to its strip); ``legs_m`` are the quarter-chord nodes
    every trailing leg starts from, ``legs_incidence`` their strengths (the
    difference of the two horseshoes of a row meeting there). ``te_m`` and the
    ``te_*`` fields describe the trailing edge as for rings (the wake checks and
    the mesh export use them), ``leg_incidence`` the circulation shed at each
    trailing-edge station, summed over the rows.
    """
    xi, eta = cosine_spacing(n_chord), cosine_spacing(n_span)
    per, n_node = n_chord * n_span, n_chord * (n_span + 1)
    parts = {k: [] for k in ("grid", "coll", "normal", "area", "a", "b", "strip", "te", "nodes",
                             "mid", "width", "chord", "te_nodes", "te_panel", "surface")}
    incidence, node_rows, node_cols, node_vals = {}, [], [], []
    for si, surf in enumerate(sections.surfaces):
        one, incidence[surf.name] = _surface_horseshoes(surf, xi, eta, interpolation, planar)
        for key, value in one.items():
            parts[key].append(value)
        parts["strip"].append(np.tile(si * n_span + np.arange(n_span), n_chord))
        # Leg at node (i, k) carries gamma(i, k-1) - gamma(i, k) (filament_strengths).
        pid = si * per + np.arange(per).reshape(n_chord, n_span)
        nid = si * n_node + np.arange(n_node).reshape(n_chord, n_span + 1)
        node_rows += [nid[:, 1:].ravel(), nid[:, :-1].ravel()]
        node_cols += [pid.ravel(), pid.ravel()]
        node_vals += [np.ones(per), -np.ones(per)]
        k = si * (n_span + 1) + np.arange(n_span + 1)
        parts["te_nodes"].append(np.column_stack([k[:-1], k[1:]]))
        parts["te_panel"].append(pid[-1])
        parts["surface"].append(np.full(n_span, si))
    n = per * len(sections.surfaces)
    cat = {k: np.concatenate(v) for k, v in parts.items() if k != "grid"}
    node_rows, node_cols, node_vals = (np.concatenate(v) for v in (node_rows, node_cols, node_vals))
    legs_inc = Incidence(node_vals, node_rows, node_cols, (len(cat["nodes"]), n))
    # Shed at trailing-edge station k of a surface: the sum over the rows of its nodes' legs.
    station = (np.arange(len(cat["nodes"])) // n_node) * (n_span + 1) + np.arange(len(cat["nodes"])) % (n_span + 1)
    shed = Incidence(node_vals, station[node_rows], node_cols, (len(cat["te"]), n))
    return Lattice(
        names=tuple(s.name for s in sections.surfaces), n_chord=n_chord, n_span=n_span,
        grid_m=tuple(parts["grid"]), collocation_m=cat["coll"], normal=cat["normal"],
        panel_area_m2=cat["area"], seg_a_m=cat["a"], seg_b_m=cat["b"],
        seg_incidence=Incidence.identity(n), seg_spanwise=np.ones(n, bool),
        seg_strip=cat["strip"], seg_strip2=cat["strip"], te_m=cat["te"],
        leg_incidence=shed, te_strip_nodes=cat["te_nodes"],
        te_panel=cat["te_panel"], strip_surface=cat["surface"], strip_mid_m=cat["mid"],
        strip_width_m=cat["width"], strip_chord_m=cat["chord"], station_incidence=incidence,
        path=sections.path, section_lines=tuple(s.lines for s in sections.surfaces),
        kind="planar" if planar else "horseshoe", legs_m=cat["nodes"], legs_incidence=legs_inc,
    )


def _surface_horseshoes(surf, xi, eta, interpolation: str, planar: bool):
    """One surface's horseshoe geometry (arrays keyed as :func:`build_horseshoe_lattice`
    collects them) and its ``station_incidence`` entry."""
    grid, flat, le, chord_vec, camber, n_c = surface_grid(surf, xi, eta, interpolation)
    norm_c = np.linalg.norm(chord_vec, axis=1)
    if planar:
        grid = flat = le[None] + xi[:, None, None] * norm_c[None, :, None] * BODY_AFT
    qc = le + 0.25 * chord_vec
    q = grid[:-1] + 0.25 * (grid[1:] - grid[:-1])                       # (nc, ns+1, 3) bound-leg ends
    if planar:
        # Chords are horizontal: the unit chord direction is z x n_c, also at a pointed tip.
        bound = np.diff(q, axis=1)
        nrm = planar_normals(np.cross([0.0, 0.0, 1.0], n_c), n_c, camber, xi, np.full(len(eta) - 1, 0.5),
                             bound / np.linalg.norm(bound, axis=2, keepdims=True))
    else:
        nrm = diagonal_normals(grid)
    fd1, fd2 = flat[1:, 1:] - flat[:-1, :-1], flat[1:, :-1] - flat[:-1, 1:]
    out = {"grid": grid, "coll": horseshoe_collocation(grid).reshape(-1, 3), "normal": nrm.reshape(-1, 3),
           "area": (0.5 * np.linalg.norm(np.cross(fd2, fd1), axis=2)).reshape(-1),
           "a": q[:, :-1].reshape(-1, 3), "b": q[:, 1:].reshape(-1, 3), "nodes": q.reshape(-1, 3),
           "mid": 0.5 * (qc[1:] + qc[:-1]), "width": np.linalg.norm(np.diff(qc, axis=0), axis=1),
           "chord": 0.5 * (norm_c[1:] + norm_c[:-1]), "te": grid[-1]}
    return out, {"eta": eta, "le_m": le, "chord_vec_m": chord_vec}



def planar_normals(u, n_c, camber, xi, span_fraction, bound_dir) -> np.ndarray:
    """AVL's normals (nc, ns, 3) on a planar lattice: the section's own chord direction ``u``
    (twisted) turned by the camber-line slope ``atan(4 f (1 - 2 xi))`` at the collocation
    point's chord fraction towards the camber side ``n_c``, crossed with the bound leg
    (``amake.f``: ``ANG = AINC - atan(SLOPEC)``, ``ENC = EC x EB``)."""
    f = span_fraction[:, None]
    uc = u[:-1] + f * (u[1:] - u[:-1])
    uc /= np.linalg.norm(uc, axis=1, keepdims=True)
    side = n_c[:-1] + f * (n_c[1:] - n_c[:-1])
    side -= np.einsum("jc,jc->j", side, uc)[:, None] * uc
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    cam = camber[:-1] + span_fraction * (camber[1:] - camber[:-1])
    xi_cp = xi[:-1] + 0.75 * np.diff(xi)
    theta = np.arctan(4.0 * cam[None, :] * (1.0 - 2.0 * xi_cp[:, None]))            # (nc, ns)
    tangent = np.cos(theta)[..., None] * uc[None] + np.sin(theta)[..., None] * side[None]
    n = np.cross(tangent, bound_dir)
    return n / np.linalg.norm(n, axis=2, keepdims=True)
