"""Vectorized Biot–Savart kernels for a structured vortex-ring lattice (Katz & Plotkin sec. 10.4, 12.3).

A *system* is one surface's grid of ring corners ``q`` (``(nc+1, ns+1, 3)``,
row 0 on the leading-edge quarter chord, the last row on the trailing edge)
with a semi-infinite leg from every trailing-edge node along ``d``
(``(ns+1, 3)``), or the image of such a grid. Its filaments are

* spanwise ``q[i, j] -> q[i, j+1]`` for ``i < nc`` (the rings' bound legs),
* chordwise ``q[i, k] -> q[i+1, k]``,
* legs from ``q[nc, k]`` to infinity along ``d[k]``.

Ring ``(i, j)`` is ``S[i, j] - S[i+1, j] + C[i, j+1] - C[i, j]``; the last row
has no spanwise filament on the trailing edge, its ring closes through the legs
``L[j+1] - L[j]`` instead (the steady wake carries the trailing-edge
circulation to infinity). The horseshoe legs therefore run on the surface to
the trailing edge and only then along the free stream.

Every kernel works on all (point, filament) pairs of a block of points at once:
``r = p - q`` and ``|r|`` are formed once per *node* and shared by the up to
four filaments meeting there, so no Python loop over panels or pairs exists.
Callers feed cache-sized blocks of points (:func:`blocks`).

A finite filament ``a -> b`` induces, per unit circulation (right-hand rule),
``(r1 x r2) (|r1| + |r2|) / (4 pi (|r1||r2| (|r1||r2| + r1.r2) + core^2 |b-a|^2))``
with ``r1 = p - a`` and ``r2 = p - b`` (the K&P formula rewritten without the
angle cosines); a semi-infinite one from ``a`` along unit ``d``
``(d x r) / (4 pi (|r| (|r| - d.r) + core^2))``. The core terms only matter for
points lying on a filament or its extension (a bound-filament midpoint seeing
its own filament), where they make the velocity vanish instead of 0/0.
"""

from __future__ import annotations

import numpy as np

FOUR_PI = 4.0 * np.pi

# Entries (points x nodes) per block: ~1e5 doubles = 0.8 MB per temporary stays in cache.
BLOCK_ENTRIES = 1 << 17


def blocks(n_points: int, n_nodes: int):
    """Yield ``slice`` objects that split ``n_points`` into cache-sized blocks."""
    step = max(1, BLOCK_ENTRIES // max(1, n_nodes))
    for start in range(0, n_points, step):
        yield slice(start, min(n_points, start + step))


def _finite(r1, n1, r2, n2, len2, core2):
    """Unit-circulation velocity of finite filaments from node arrays (see module doc).

    In-place arithmetic: each product makes one temporary, the rest reuses it
    (a third less memory traffic than the plain expression).
    """
    ax, ay, az = r1
    bx, by, bz = r2
    cx = ay * bz
    cx -= az * by
    cy = az * bx
    cy -= ax * bz
    cz = ax * by
    cz -= ay * bx
    nn = n1 * n2
    den = ax * bx
    den += ay * by
    den += az * bz
    den += nn
    den *= nn
    den += core2 * len2
    den *= FOUR_PI
    f = n1 + n2
    f /= den
    cx *= f
    cy *= f
    cz *= f
    return cx, cy, cz


def system_velocity(points_m, q_m, d, core_m):
    """Velocity (m/s) induced at ``points_m`` by every filament of one system, unit circulation.

    Parameters
    ----------
    points_m : (m, 3) array
        Field points (m).
    q_m : (nc+1, ns+1, 3) array
        Ring corners (m).
    d : (ns+1, 3) array
        Unit directions of the legs from the trailing-edge nodes ``q_m[-1]``.
    core_m : float
        Regularization radius (m).

    Returns
    -------
    s, c, l : tuples of three arrays
        x, y, z components for the spanwise ``(m, nc, ns)``, chordwise
        ``(m, nc, ns+1)`` filaments and legs ``(m, ns+1)`` (1/m).
    """
    r = [points_m[:, k, None, None] - q_m[None, :, :, k] for k in range(3)]
    n = np.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    core2 = core_m * core_m
    ds = np.diff(q_m[:-1], axis=1)
    dc = np.diff(q_m, axis=0)
    a = tuple(x[:, :-1, :-1] for x in r)
    b = tuple(x[:, :-1, 1:] for x in r)
    s = _finite(a, n[:, :-1, :-1], b, n[:, :-1, 1:], np.einsum("ijk,ijk->ij", ds, ds), core2)
    a = tuple(x[:, :-1] for x in r)
    b = tuple(x[:, 1:] for x in r)
    c = _finite(a, n[:, :-1], b, n[:, 1:], np.einsum("ijk,ijk->ij", dc, dc), core2)
    rx, ry, rz = (x[:, -1] for x in r)
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    nl = n[:, -1]
    f = 1.0 / (FOUR_PI * (nl * (nl - (dx * rx + dy * ry + dz * rz)) + core2))
    leg = ((dy * rz - dz * ry) * f, (dz * rx - dx * rz) * f, (dx * ry - dy * rx) * f)
    return s, c, leg


def _rings(ws, wc, wl, out=None, sign=1.0):
    """Ring influence (m, nc * ns) from filament influences of one component (see module doc).

    With ``out`` (an ``(m, nc * ns)`` view) the result times ``sign`` is added to it in place.
    """
    m, nc, ns = ws.shape
    ring = ws.copy()
    ring[:, :-1] -= ws[:, 1:]
    ring += wc[:, :, 1:]
    ring -= wc[:, :, :-1]
    ring[:, -1] += wl[:, 1:]
    ring[:, -1] -= wl[:, :-1]
    ring = ring.reshape(m, nc * ns)
    if out is None:
        return ring
    if sign > 0:
        out += ring
    else:
        out -= ring
    return out


def ring_normal_influence(points_m, normals, q_m, d, core_m) -> np.ndarray:
    """Normal velocity at ``points_m`` induced by each ring of one system, unit circulation.

    Returns an ``(m, nc * ns)`` array, rings numbered ``i * ns + j``.
    """
    s, c, leg = system_velocity(points_m, q_m, d, core_m)
    nrm = [normals[:, k, None, None] for k in range(3)]

    def dot(v, n):
        out = v[0] * n[0]
        out += v[1] * n[1]
        out += v[2] * n[2]
        return out

    return _rings(dot(s, nrm), dot(c, nrm), dot(leg, [x[:, 0] for x in nrm]))


def add_ring_velocity_influence(out, points_m, q_m, d, core_m, sign=1.0) -> None:
    """Add ``sign`` times the velocity at ``points_m`` per unit circulation of each ring of one
    system to ``out`` (a ``(3, m, nc * ns)`` view, component first so that each component's
    rows are contiguous), in place."""
    s, c, leg = system_velocity(points_m, q_m, d, core_m)
    for k in range(3):
        _rings(s[k], c[k], leg[k], out=out[k], sign=sign)


def filament_strengths(gamma_ring):
    """Spanwise, chordwise and leg circulations from ring circulations ``(nc, ns, k)``.

    Returns ``(nc, ns, k)``, ``(nc, ns+1, k)`` and ``(ns+1, k)`` arrays; a
    filament carries the difference of the two rings it separates.
    """
    g = gamma_ring
    s = g.copy()
    s[1:] -= g[:-1]
    c = np.zeros((g.shape[0], g.shape[1] + 1) + g.shape[2:])
    c[:, 1:] += g
    c[:, :-1] -= g
    leg = c[-1].copy()
    return s, c, leg


def system_induced_velocity(points_m, q_m, d, core_m, strengths) -> np.ndarray:
    """Velocity (m/s) at ``points_m`` induced by one system with filament circulations ``strengths``.

    ``strengths`` is the output of :func:`filament_strengths`; returns ``(m, 3, k)``.
    """
    s, c, leg = system_velocity(points_m, q_m, d, core_m)
    gs, gc, gl = (x.reshape(-1, x.shape[-1]) for x in strengths)
    m = len(points_m)
    return np.stack([s[k].reshape(m, -1) @ gs + c[k].reshape(m, -1) @ gc + leg[k] @ gl
                     for k in range(3)], axis=1)


def mirror(points_m, z_m):
    """Reflect points (m) in the horizontal plane ``z = z_m``."""
    out = np.array(points_m, dtype=float, copy=True)
    out[..., 2] = 2.0 * z_m - out[..., 2]
    return out


def mirror_direction(d):
    """Reflect direction vectors in a horizontal plane."""
    out = np.array(d, dtype=float, copy=True)
    out[..., 2] = -out[..., 2]
    return out


def ray_triangle(origin, direction, a, b, c, t_max=np.inf, eps=1e-12, t_min=1e-9):
    """Möller–Trumbore for every (ray, triangle) pair.

    Returns ``(t, hit)``, both (rays, triangles): the distance along each ray
    and whether it meets the triangle with ``0 < t < t_max``.
    """
    e1 = (b - a)[None]
    e2 = (c - a)[None]
    dvec = direction[:, None, :]
    pvec = np.cross(dvec, e2)
    det = np.einsum("rtc,rtc->rt", e1 * np.ones_like(pvec), pvec)
    ok = np.abs(det) > eps * np.linalg.norm(e1, axis=2) * np.linalg.norm(e2, axis=2)
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tvec = origin[:, None, :] - a[None]
    u = np.einsum("rtc,rtc->rt", tvec, pvec) * inv
    qvec = np.cross(tvec, e1)
    v = np.einsum("rtc,rtc->rt", dvec * np.ones_like(qvec), qvec) * inv
    t = np.einsum("rtc,rtc->rt", e2 * np.ones_like(qvec), qvec) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > t_min) & (t < t_max)
    return t, hit
