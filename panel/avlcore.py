"""AVL 3.32's finite vortex core between surfaces, for the planar lattice (issue 18 item 2).

AVL (M. Drela and H. Youngren, "AVL 3.32 User Primer", 2017; read in ``src/aic.f``,
``VVOR`` and ``VORVELC``) evaluates a horseshoe's influence on a control point, and
on a bound leg's midpoint for the Kutta–Joukowski forces, with a core radius

* ``rcore = max(VRCORE chord, 2 VRCORE w)``, ``VRCORE = 0.25`` (``avl.f``), ``chord``
  the chord of the vortex's strip and ``w`` its bound leg's length across the body
  axis, when the point lies on *another* component (surface) than the vortex;
* ``0.0001 w`` on its own surface (a regularization only, not reproduced: it moves
  nothing at the lattices used here);

the image vortex taking its real vortex's core, and none in the Trefftz plane
(``atpforc.f`` sets ``RCORE = 0``). Its regularized kernel (``VORVELC``, per unit
circulation, ``A = a - p``, ``B = b - p``, ``L = b - a``, ``d`` the legs' direction):

* bound leg ``a -> b``: ``(A x B) [(B.B - A.B) / sqrt(B.B + rc^2) + (A.A - A.B) /
  sqrt(A.A + rc^2)] / (4 pi (|A x B|^2 + |L|^2 rc^2))``;
* leg from infinity into ``a``: ``(d x A) (1 - A.d / |A|) / (4 pi (|A|^2 - (A.d)^2 + rc^2))``;
* leg from ``b`` to infinity: ``-(d x B) (1 - B.d / |B|) / (4 pi (|B|^2 - (B.d)^2 + rc^2))``.

With ``rc = 0`` these are the Biot–Savart laws of :mod:`.influence`. The solver
replaces the cross-surface blocks of its influence matrix and of the bound legs'
velocities by the cored ones (:func:`cored_blocks`); the uncored kernels stay the
optimized ones.
"""

from __future__ import annotations

import numpy as np

FOUR_PI = 4.0 * np.pi

# AVL's VRCORE (avl.f: "vortex core radius / vortex span"): core over chord, half of it over width.
VRCORE = 0.25

# Points per block of the (points x horseshoes x 3) temporaries.
BLOCK_POINTS = 128


def core_radii_m(*, chord_m, a_m, b_m, axis=(1.0, 0.0, 0.0)) -> np.ndarray:
    """AVL's core radius (m) of each horseshoe (``aic.f``): ``max(VRCORE chord, 2 VRCORE w)``,
    ``w`` the bound leg ``a -> b`` projected across the body ``axis`` (AVL's ``DSYZ``)."""
    axis = np.asarray(axis, dtype=float)
    leg = np.asarray(b_m, dtype=float) - np.asarray(a_m, dtype=float)
    across = leg - np.outer(leg @ axis, axis)
    return np.maximum(VRCORE * np.asarray(chord_m, dtype=float), 2.0 * VRCORE * np.linalg.norm(across, axis=1))


def horseshoe_velocity(points_m, *, a_m, b_m, d_a, d_b, rcore_m) -> np.ndarray:
    """Velocity (m/s) per unit circulation at ``points_m`` (m, 3) of horseshoes ``a -> b`` with
    legs along unit ``d_a``, ``d_b`` (h, 3) from their ends and core radii ``rcore_m`` (h,):
    AVL's ``VORVELC`` (legs along x there), (3, m, h).

    A point on a filament with ``rcore_m = 0`` gets nothing from that filament (AVL's
    ``AMAG*BMAG .NE. 0`` guard, extended to points on the line)."""
    A = a_m[None] - points_m[:, None]
    B = b_m[None] - points_m[:, None]
    rc2 = np.asarray(rcore_m, dtype=float)[None] ** 2
    asq, bsq, adb = (A * A).sum(-1), (B * B).sum(-1), (A * B).sum(-1)
    axb = np.cross(A, B)
    den = (axb * axb).sum(-1) + (asq + bsq - 2.0 * adb) * rc2
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((bsq - adb) / np.sqrt(bsq + rc2) + (asq - adb) / np.sqrt(asq + rc2)) / den
        v = axb * np.where(den > 0, t, 0.0)[..., None]
        for r, rsq, d, sign in ((A, asq, d_a, 1.0), (B, bsq, d_b, -1.0)):
            rd = (r * d[None]).sum(-1)
            mag = np.sqrt(rsq)
            den = rsq - rd * rd + rc2
            t = sign * (1.0 - rd / mag) / den
            v += np.cross(d[None], r) * np.where((den > 0) & (mag > 0), t, 0.0)[..., None]
    return np.moveaxis(v, -1, 0) / FOUR_PI


def cored_blocks(points_m, *, point_surface, lattice, legs_dir, mirror_z_m):
    """AVL's cored velocity (m/s) per unit horseshoe circulation between surfaces: for each
    surface ``s``, ``(rows, cols, block)``, ``rows`` the points on ``s`` (``point_surface``,
    (m,) surface index), ``cols`` the horseshoes of the other surfaces and ``block``
    (3, len(rows), len(cols)) their velocity there with the cores, images included.

    These blocks replace the solver's uncored ones (equal to ``K(0)``); the surface's own
    horseshoes keep the uncored kernel. ``legs_dir`` are the legs' directions at
    ``lattice.legs_m`` (the quarter-chord nodes); ``mirror_z_m`` the image plane's height or None."""
    points_m = np.asarray(points_m, dtype=float)
    point_surface = np.asarray(point_surface)
    a, b = lattice.seg_a_m, lattice.seg_b_m
    surface = lattice.strip_surface[lattice.seg_strip]
    rc = core_radii_m(chord_m=lattice.strip_chord_m[lattice.seg_strip], a_m=a, b_m=b)
    # Horseshoe (s, i, j) leaves nodes (s, i, j) and (s, i, j + 1) of the (nc, ns + 1) node rows.
    nc, ns = lattice.n_chord, lattice.n_span
    h = np.arange(len(a))
    node_a = (h // (nc * ns)) * nc * (ns + 1) + (h % (nc * ns)) // ns * (ns + 1) + h % ns
    d_a, d_b = legs_dir[node_a], legs_dir[node_a + 1]
    images = [(a, b, d_a, d_b, 1.0)]
    if mirror_z_m is not None:
        flip = np.array([1.0, 1.0, -1.0])
        shift = np.array([0.0, 0.0, 2.0 * mirror_z_m])
        images.append((shift + a * flip, shift + b * flip, d_a * flip, d_b * flip, -1.0))
    out = []
    for s in range(len(lattice.names)):
        rows, cols = np.flatnonzero(point_surface == s), np.flatnonzero(surface != s)
        block = np.zeros((3, len(rows), len(cols)))
        for start in range(0, len(rows), BLOCK_POINTS):
            sl = slice(start, start + BLOCK_POINTS)
            for aa, bb, da, db, sign in images:
                block[:, sl] += sign * horseshoe_velocity(points_m[rows[sl]], a_m=aa[cols], b_m=bb[cols],
                                                          d_a=da[cols], d_b=db[cols], rcore_m=rc[cols])
        out.append((rows, cols, block))
    return out
