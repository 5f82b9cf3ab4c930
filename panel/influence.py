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
the trailing edge and only then along the free stream. Each filament is
evaluated once, shared by the two rings it separates (``_rings`` scatters).

A finite filament ``a -> b`` induces, per unit circulation (right-hand rule),
``(r1 x r2) F`` with ``F = (|r1| + |r2|) / (4 pi (|r1||r2| (|r1||r2| + r1.r2) + core^2 |b-a|^2))``,
``r1 = p - a`` and ``r2 = p - b`` (the K&P formula rewritten without the angle
cosines); a semi-infinite one from ``a`` along unit ``d``
``(d x r) / (4 pi (|r| (|r| - d.r) + core^2))``. The core term only matters for
points lying on a filament or its extension.

Operation count, which sets the speed of a numpy kernel (each elementwise pass
over the (points x filaments) block costs about the same):

* ``|r|`` is formed once per *node* (nine passes) and shared by the up to
  four filaments meeting there;
* ``|r1||r2| + r1.r2 = ((|r1| + |r2|)^2 - |b-a|^2) / 2`` (law of cosines)
  needs no components, so ``F = (|r1| + |r2|) / (2 pi (|r1||r2| ((|r1| +
  |r2|)^2 - |b-a|^2) + 2 core^2 |b-a|^2))``, seven passes; the ``1 / (2 pi)``
  is folded into the per-filament vectors below;
* with ``p' = p - o``, ``a' = a - o`` about a common origin ``o``,
  ``r1 x r2 = p' x (a - b) + a' x b'``: the cross product splits into a part
  of the point and a part of the filament, so every contraction with it
  (a normal, a circulation) is a small matrix product (BLAS) instead of
  elementwise passes. For the induced velocity with known circulations
  ``g``: ``v(p) = p' x sum_f g_f F_f (a-b)_f + sum_f g_f F_f (a' x b')_f``.
  Rounding grows by about ``|p'| / |r|`` (1e-13 relative here) except for a
  point *on* a filament, where ``F`` is of order ``1 / core^2`` and the exact
  cross product is zero: such pairs (``|r1||r2| + r1.r2`` below
  ``ON_FILAMENT core^2 |b-a|^2 / (|r1||r2|)``, i.e. closer than about a
  tenth of the core radius) are set to exactly zero, the limit the core
  regularization stands for (the direct formula leaves rounding noise of
  ~1e-5 per unit circulation there).

A *horseshoe system* (``horseshoe=True``, :func:`make_horseshoe_system`) is
AeroSandbox's and AVL's lattice instead: ``q`` (``(nc, ns+1, 3)``) holds the
panels' quarter-chord nodes only, every row has its spanwise bound legs, there
are no chordwise filaments, and a semi-infinite leg leaves *every* node along
``d`` (``(nc*(ns+1), 3)``). Horseshoe ``(i, j)`` is ``S[i, j] + L[i, j+1] - L[i, j]``:
its legs run straight from its own quarter chord, over the panels behind it.

Callers feed cache-sized blocks of points (:func:`blocks`).
"""

from __future__ import annotations

import functools
import sys
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from threadpoolctl import ThreadpoolController

FOUR_PI = 4.0 * np.pi

# Entries (points x nodes) per block: ~1e5 doubles = 0.8 MB per temporary stays in cache.
BLOCK_ENTRIES = 1 << 17

# Pairs with |r1||r2|(|r1||r2| + r1.r2) < ON_FILAMENT core^2 |b-a|^2 are points on the filament.
ON_FILAMENT = 1e-2


def one_blas_thread():
    """Context in which BLAS runs on one thread.

    The products here are small (a few columns deep) or run on this module's own
    threads; a threaded OpenBLAS wakes and synchronizes its threads for each,
    which on a loaded 2-core machine stalls for whole scheduler slices (measured:
    15-50 ms instead of 0.07 ms for a (100 x 3) @ (3 x 2000) product).
    """
    return _blas_controller("scipy.linalg" in sys.modules).limit(limits=1, user_api="blas")


@lru_cache(maxsize=2)
def _blas_controller(scipy_loaded: bool) -> ThreadpoolController:
    # Finding the loaded BLAS libraries takes ~1 ms per look-up (8 per cold case), so one look-up
    # serves the process -- one before scipy.linalg (and its own BLAS) is imported, one after:
    # a one-shot run solves through numpy and never imports scipy (factorization.InverseFactors).
    del scipy_loaded
    return ThreadpoolController()


def rows_per_product(n_nodes: int) -> int:
    """Points of one cache-sized block against ``n_nodes`` nodes: the rows of every BLAS product
    here, whatever block a kernel takes (a product's last bits may depend on its row count)."""
    return max(1, BLOCK_ENTRIES // max(1, n_nodes))


def blocks(n_points: int, n_nodes: int, *, per_block: int = 1):
    """Yield ``slice`` objects that split ``n_points`` into blocks of ``per_block`` cache-sized
    blocks (:func:`rows_per_product` points each)."""
    step = rows_per_product(n_nodes) * max(1, int(per_block))
    for start in range(0, n_points, step):
        yield slice(start, min(n_points, start + step))


def _dot_rows(a, b, rows: int | None):
    """``np.dot(a, b)`` of 2-D ``a`` in row blocks of ``rows``: the same BLAS calls, so the same bits,
    as when ``a`` itself was a block of that many rows. ``np.dot``, not ``@``: the same call and
    bits, but it releases the GIL, which numpy's matmul does not for one small product, and the
    blocks run on threads (``Solver._map_blocks``)."""
    if rows is None or len(a) <= rows:
        return np.dot(a, b)
    out = np.empty((len(a), b.shape[1]))
    for start in range(0, len(a), rows):
        np.dot(a[start:start + rows], b, out=out[start:start + rows])
    return out


@dataclass(frozen=True, eq=False)
class System:
    """One structured filament system and the per-filament data its kernels reuse.

    Attributes
    ----------
    q_m : (nc+1, ns+1, 3) array
        Ring corners (m).
    d : (ns+1, 3) array
        Unit leg directions from ``q_m[-1]``.
    sign : float
        +1 for a surface, -1 for its image (opposite circulation).
    offset : int
        Index of the system's first ring in the lattice.
    origin_m : (3,) array
        Common origin ``o`` of the split cross product (m).
    tan_s, mom_s : (nc*ns, 3) arrays
        ``(a - b) / (2 pi)`` (m) and ``(a - o) x (b - o) / (2 pi)`` (m^2) of the
        spanwise filaments (the kernel's constant folded in, see the module doc).
    tan_c, mom_c : (nc*(ns+1), 3) arrays
        The same for the chordwise filaments.
    tan_l, mom_l : (ns+1, 3) arrays
        ``-d / (4 pi)`` and ``(a - o) x d / (4 pi)`` of the legs from ``a = q_m[-1]``
        (``d x r = p' x (-d) + a' x d``).
    len2_s, len2_c : (nc, ns) and (nc, ns+1) arrays
        Squared filament lengths (m^2).
    """

    q_m: np.ndarray
    d: np.ndarray
    sign: float
    offset: int
    origin_m: np.ndarray
    tan_s: np.ndarray
    mom_s: np.ndarray
    tan_c: np.ndarray
    mom_c: np.ndarray
    tan_l: np.ndarray
    mom_l: np.ndarray
    len2_s: np.ndarray
    len2_c: np.ndarray
    horseshoe: bool = False
    bounds_m: np.ndarray | None = None      # (2, 3): the nodes' bounding box (m), lower and upper

    def __post_init__(self):
        # Taken once: the on-filament test asks for it per block (a reduction over two
        # strided axes, 60 us each time against 5 us for the comparison).
        if self.bounds_m is None:
            object.__setattr__(self, "bounds_m", np.stack([self.q_m.min(axis=(0, 1)), self.q_m.max(axis=(0, 1))]))

    @property
    def n_nodes(self) -> int:
        return self.q_m.shape[0] * self.q_m.shape[1]

    @functools.cached_property
    def normal_weights(self) -> tuple:
        """``[tan, mom]^T`` of each filament family, ``(6, filaments)``: the right operands of
        :func:`normal_products`, formed once per system instead of once per block."""
        return tuple(np.hstack([tan, mom]).T for tan, mom in _split(self))

    @functools.cached_property
    def memo(self) -> dict:
        """Per-system arrays a kernel derives once (panel/fused.py), keyed by the kernel."""
        return {}

    @property
    def n_rings(self) -> int:
        return (self.q_m.shape[0] - (0 if self.horseshoe else 1)) * (self.q_m.shape[1] - 1)


def make_system(q_m, d, sign: float, offset: int, origin_m) -> System:
    """A :class:`System` from ring corners ``q_m`` (m) and unit leg directions ``d``."""
    q_m = np.ascontiguousarray(q_m, dtype=float)
    origin_m = np.asarray(origin_m, dtype=float)
    qo = q_m - origin_m

    def parts(a, b, ao, bo):
        t = (a - b).reshape(-1, 3) / (2.0 * np.pi)
        mom = np.cross(ao, bo).reshape(-1, 3) / (2.0 * np.pi)
        return t, mom, np.einsum("ijk,ijk->ij", a - b, a - b)

    tan_s, mom_s, len2_s = parts(q_m[:-1, :-1], q_m[:-1, 1:], qo[:-1, :-1], qo[:-1, 1:])
    tan_c, mom_c, len2_c = parts(q_m[:-1], q_m[1:], qo[:-1], qo[1:])
    d = np.ascontiguousarray(d, dtype=float)
    return System(q_m=q_m, d=d, sign=float(sign), offset=int(offset), origin_m=origin_m,
                  tan_s=tan_s, mom_s=mom_s, tan_c=tan_c, mom_c=mom_c, tan_l=-d / FOUR_PI,
                  mom_l=np.cross(qo[-1], d) / FOUR_PI, len2_s=len2_s, len2_c=len2_c)


def make_horseshoe_system(q_m, d, sign: float, offset: int, origin_m) -> System:
    """A horseshoe :class:`System` (see the module doc) from the quarter-chord nodes ``q_m``
    (``(nc, ns+1, 3)``, m) and the unit leg direction at every node ``d`` (``(nc*(ns+1), 3)``)."""
    q_m = np.ascontiguousarray(q_m, dtype=float)
    origin_m = np.asarray(origin_m, dtype=float)
    qo = q_m - origin_m
    a, b = q_m[:, :-1], q_m[:, 1:]
    len2_s = np.einsum("ijk,ijk->ij", a - b, a - b)
    d = np.ascontiguousarray(np.reshape(d, (-1, 3)), dtype=float)
    empty = np.zeros((0, 3))
    return System(q_m=q_m, d=d, sign=float(sign), offset=int(offset), origin_m=origin_m,
                  tan_s=(a - b).reshape(-1, 3) / (2.0 * np.pi),
                  mom_s=np.cross(qo[:, :-1], qo[:, 1:]).reshape(-1, 3) / (2.0 * np.pi),
                  tan_c=empty, mom_c=empty, tan_l=-d / FOUR_PI,
                  mom_l=np.cross(qo.reshape(-1, 3), d) / FOUR_PI, len2_s=len2_s,
                  len2_c=np.zeros((q_m.shape[0], 0)), horseshoe=True)


def _node_distances(points_m, q_m):
    """``|p - q|`` (m) for every (point, node) pair, ``(m, nc+1, ns+1)``."""
    s = points_m[:, 0, None, None] - q_m[None, :, :, 0]
    s *= s
    t = points_m[:, 1, None, None] - q_m[None, :, :, 1]
    t *= t
    s += t
    np.subtract(points_m[:, 2, None, None], q_m[None, :, :, 2], out=t)
    t *= t
    s += t
    return np.sqrt(s, out=s)


def _factor(n1, n2, len2, reg2, zero_on_filament):
    """``2 pi F`` of finite filaments (1/m^2, see module doc) from ``|r1|``, ``|r2|``,
    ``|b-a|^2`` and ``reg2 = 2 core^2 |b-a|^2``."""
    nn = n1 * n2
    f = n1 + n2
    t = f * f
    t -= len2
    t *= nn
    on = np.less(t, ON_FILAMENT * reg2) if zero_on_filament else None
    t += reg2
    f /= t
    if on is not None:
        np.putmask(f, on, 0.0)
    return f


def zero_on_filament_needed(points_m, system: System, core_m: float) -> bool:
    """Whether any point lies within a core radius of the system's bounding box (only such
    a point can lie on one of its filaments)."""
    lo, hi = system.bounds_m[0] - core_m, system.bounds_m[1] + core_m
    return bool(np.any(np.all((points_m >= lo) & (points_m <= hi), axis=1)))


def factors(points_m, system: System, core_m: float, zero_on_filament: bool):
    """Scalar factors of the spanwise ``(m, nc, ns)`` and chordwise ``(m, nc, ns+1)``
    filaments (``2 pi F``) and of the legs ``(m, ns+1)`` (``1 / (|r| (|r| - d.r) + core^2)``).

    A leg's ``d.r`` is formed from components (few legs), which keeps ``|r| - d.r``
    free of cancellation; its ``|r|`` is the trailing-edge row of the node distances.
    """
    n = _node_distances(points_m, system.q_m)
    c2 = 2.0 * core_m * core_m
    zero_on_filament = zero_on_filament and zero_on_filament_needed(points_m, system, core_m)
    # The floor keeps a filament of zero length (the nodes of a pointed tip) at F = 0 for a
    # point on its node, instead of 0 / 0; its vectors are zero, so it adds nothing anyway.
    if system.horseshoe:
        # Bound legs on every row, no chordwise filaments, a leg from every node.
        f_s = _factor(n[:, :, :-1], n[:, :, 1:], system.len2_s,
                      c2 * np.maximum(system.len2_s, 1e-300), zero_on_filament)
        f_c = np.zeros((len(points_m), system.q_m.shape[0], 0))
        q, d, nl = system.q_m.reshape(-1, 3), system.d, n.reshape(len(points_m), -1)
    else:
        f_s = _factor(n[:, :-1, :-1], n[:, :-1, 1:], system.len2_s,
                      c2 * np.maximum(system.len2_s, 1e-300), zero_on_filament)
        f_c = _factor(n[:, :-1], n[:, 1:], system.len2_c, c2 * np.maximum(system.len2_c, 1e-300),
                      zero_on_filament)
        q, d, nl = system.q_m[-1], system.d, n[:, -1]
    dr = points_m[:, 0, None] - q[None, :, 0]
    dr *= d[:, 0]
    t = points_m[:, 1, None] - q[None, :, 1]
    t *= d[:, 1]
    dr += t
    np.subtract(points_m[:, 2, None], q[None, :, 2], out=t)
    t *= d[:, 2]
    dr += t
    np.subtract(nl, dr, out=t)
    t *= nl
    t += core_m * core_m
    return f_s, f_c, np.reciprocal(t, out=t)


def _split(system: System):
    """``(tan, mom)`` pairs of the spanwise, chordwise filaments and legs."""
    return ((system.tan_s, system.mom_s), (system.tan_c, system.mom_c),
            (system.tan_l, system.mom_l))


def _rings(ws, wc, wl, out=None, sign=1.0, horseshoe=False):
    """Ring influence (m, nc * ns) from filament influences of one component (see module doc).

    Each filament enters the two rings it separates. With ``out`` (an
    ``(m, nc * ns)`` view, e.g. one surface's columns of a larger matrix) the
    result times ``sign`` is added to it in place, without a temporary. With
    ``horseshoe`` the panels are horseshoes: bound leg plus the legs of its two nodes.
    """
    m, nc, ns = ws.shape
    if out is None:
        out = np.zeros((m, nc * ns))
    o = out.view()
    o.shape = (m, nc, ns)                      # a view: raises rather than copy
    add, sub = (np.add, np.subtract) if sign > 0 else (np.subtract, np.add)
    add(o, ws, out=o)
    if horseshoe:
        wl = wl.reshape(m, nc, ns + 1)
        add(o, wl[:, :, 1:], out=o)
        sub(o, wl[:, :, :-1], out=o)
        return out
    sub(o[:, :-1], ws[:, 1:], out=o[:, :-1])
    add(o, wc[:, :, 1:], out=o)
    sub(o, wc[:, :, :-1], out=o)
    add(o[:, -1], wl[:, 1:], out=o[:, -1])
    sub(o[:, -1], wl[:, :-1], out=o[:, -1])
    return out


def add_ring_normal_influence(out, points_m, normals, system: System, core_m, *, kernel=factors,
                              rows: int | None = None) -> None:
    """Add the normal velocity at ``points_m`` per unit circulation of each ring of one
    system, times ``system.sign``, to ``out`` (an ``(m, nc * ns)`` view), in place.

    Rings are numbered ``i * ns + j``. The triple product
    ``n.(r1 x r2) = (a-b).(n x p') + n.(a' x b')`` (legs alike) is one matrix
    product per filament family (in blocks of ``rows`` points, :func:`_dot_rows`).
    """
    factors = kernel(points_m, system, core_m, False)
    for f, c in zip(factors, normal_products(points_m, normals, system, rows=rows)):
        f *= c.reshape(f.shape)
    _rings(*factors, out=out, sign=system.sign, horseshoe=system.horseshoe)


def normal_products(points_m, normals, system: System, *, rows: int | None = None):
    """``n.(p' x t + w)`` of every (point, filament) pair, ``(m, filaments)`` per family: the
    spanwise, chordwise filaments and the legs (one matrix product each, BLAS, in blocks of
    ``rows`` points)."""
    nrm = np.hstack([np.cross(normals, points_m - system.origin_m), normals])   # (m, 6)
    return [_dot_rows(nrm, weights, rows) for weights in system.normal_weights]


# Component k of r1 x r2 = p' x t + w is [p'_i, -p'_j, 1] . [t_j, t_i, w_k] with (k, i, j) cyclic.
_CYCLIC = ((0, 1, 2), (1, 2, 0), (2, 0, 1))


def add_ring_velocity_influence(out, points_m, system: System, core_m, *, kernel=factors,
                                rows: int | None = None) -> None:
    """Add the velocity at ``points_m`` per unit circulation of each ring of one system, times
    ``system.sign``, to ``out`` (a ``(3, m, nc * ns)`` view, component first so that each
    component's rows are contiguous), in place. Points on a filament get none from it.
    The matrix products run in blocks of ``rows`` points (:func:`_dot_rows`)."""
    m = len(points_m)
    factors = kernel(points_m, system, core_m, True)
    p = points_m - system.origin_m
    for k, i, j in _CYCLIC:
        pk = np.column_stack([p[:, i], -p[:, j], np.ones(m)])
        w = []
        for f, (tan, mom) in zip(factors, _split(system)):
            c = _dot_rows(pk, np.column_stack([tan[:, j], tan[:, i], mom[:, k]]).T, rows).reshape(f.shape)
            c *= f
            w.append(c)
        _rings(*w, out=out[k], sign=system.sign, horseshoe=system.horseshoe)


def filament_strengths(gamma_ring, horseshoe: bool = False):
    """Spanwise, chordwise and leg circulations from ring circulations ``(nc, ns, k)``.

    Returns ``(nc, ns, k)``, ``(nc, ns+1, k)`` and ``(ns+1, k)`` arrays; a
    filament carries the difference of the two rings it separates. With
    ``horseshoe`` (horseshoe circulations): ``(nc, ns, k)``, ``(nc, 0, k)`` and
    ``(nc, ns+1, k)``, each bound leg its own horseshoe's, each node's leg the
    difference of its row's two horseshoes.
    """
    g = gamma_ring
    if horseshoe:
        leg = np.zeros((g.shape[0], g.shape[1] + 1) + g.shape[2:])
        leg[:, 1:] += g
        leg[:, :-1] -= g
        return g.copy(), np.zeros((g.shape[0], 0) + g.shape[2:]), leg
    s = g.copy()
    s[1:] -= g[:-1]
    c = np.zeros((g.shape[0], g.shape[1] + 1) + g.shape[2:])
    c[:, 1:] += g
    c[:, :-1] -= g
    leg = c[-1].copy()
    return s, c, leg


def weighted_filaments(system: System, strengths):
    """``[g tan, g mom]`` of the spanwise and chordwise filaments and of the legs,
    ``(filaments, 6k)`` each, for circulations ``strengths`` (m^2/s) from
    :func:`filament_strengths`."""
    out = []
    for (tan, mom), g in zip(_split(system), strengths):
        g = g.reshape(len(tan), 1, g.shape[-1])
        out.append(np.concatenate([tan[:, :, None] * g, mom[:, :, None] * g], axis=1)
                   .reshape(len(tan), 6 * g.shape[-1]))
    return out


def system_induced_sums(points_m, system: System, core_m, weighted, *, kernel=factors,
                        rows: int | None = None) -> np.ndarray:
    """Sums giving the velocity (m/s) at ``points_m`` induced by one system.

    Returns ``W`` ``(m, 2, 3, k)``: ``sum_f g_f F_f tan_f`` and
    ``sum_f g_f F_f mom_f`` over all filaments and legs, from ``weighted``
    (:func:`weighted_filaments`); the velocity is ``p' x W[:, 0] + W[:, 1]``,
    summed over systems sharing the origin first. Points on a filament get
    none from it. The matrix products run in blocks of ``rows`` points (:func:`_dot_rows`).
    """
    m = len(points_m)
    w = 0.0
    for f, wf in zip(kernel(points_m, system, core_m, True), weighted):
        w = w + _dot_rows(f.reshape(m, -1), wf, rows)
    return w.reshape(m, 2, 3, -1)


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

    Each Möller–Trumbore quantity is a scalar triple product of ray vectors
    (``O``, ``D``) and triangle vectors (``a``, ``e1 = b - a``, ``e2 = c - a``):
    ``det = D.(e2 x e1)``, ``u det = e2.(O x D) - D.(e2 x a)``,
    ``v det = -e1.(O x D) - D.(a x e1)``, ``t det = O.(e1 x e2) - e2.(a x e1)``,
    so the (ray, triangle) tables are matrix products (coordinates taken about
    the triangles' centroid to keep the two terms of each small).
    """
    with one_blas_thread():
        return _ray_triangle(origin, direction, a, b, c, t_max, eps, t_min)


def _ray_triangle(origin, direction, a, b, c, t_max, eps, t_min):
    e1 = b - a
    e2 = c - a
    centre = a.mean(axis=0)
    o = origin - centre
    a = a - centre
    d = direction
    od = np.cross(o, d)
    det = d @ np.cross(e2, e1).T
    ok = np.abs(det) > eps * (np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1))[None]
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    a_e1 = np.cross(a, e1)
    u = (od @ e2.T - d @ np.cross(e2, a).T) * inv
    v = (-(od @ e1.T) - d @ a_e1.T) * inv
    t = (o @ np.cross(e1, e2).T - np.einsum("tc,tc->t", e2, a_e1)[None]) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > t_min) & (t < t_max)
    return t, hit
