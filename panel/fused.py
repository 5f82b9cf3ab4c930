"""The scalar factors of :mod:`.influence` compiled with numba: one loop per point, the same bits.

:func:`coefpack.panel.influence.factors` (numpy, the reference) forms the node
distances, the finite filaments' ``2 pi F`` and the legs' factors in about
twenty elementwise passes over a (points x nodes) block; here each point's row
is done in one loop that keeps its distances in a small buffer. Every value
goes through the same IEEE operations in the same order as the numpy kernel
(no ``fastmath``, so no reassociation and no fused multiply-adds), hence the
same bits: ``tests/test_panel_fastpaths.py`` compares the two on ring, horseshoe
and planar lattices, twin sails and the image plane. The matrix products that
follow (BLAS) are shared by both kernels.

numba is imported with this module only, and this module only by
:func:`coefpack.panel.kernels.kernel_for` for lattices at or above the size
where the import and the loading of the cached machine code pay
(``kernels.KERNELS``). Compiled code is cached (``cache=True``): next to this
module when its ``__pycache__`` is writable, else in numba's user cache
(``NUMBA_CACHE_DIR`` or ``~/.cache/numba``); a stale or missing cache only
costs a compile (1-4 s, docs/panel.md), never a different result.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from . import influence
from .influence import ON_FILAMENT, System, zero_on_filament_needed

_JIT = {"nogil": True, "cache": True, "fastmath": False, "error_model": "numpy"}
# Helpers inlined into their callers at numba's level: a call per row costs 20-40 % here.
_INLINE = {**_JIT, "inline": "always"}


# The loops read the nodes' coordinates as three planes (qx, qy, qz) and their helpers are
# inlined, so LLVM vectorizes them (1.7x on the bench's block); vector sqrt and division round
# as the scalar ones do, so the bits stay numpy's.
@numba.njit(**_INLINE)
def _distances(px, py, pz, qx, qy, qz, n):
    """``|p - q[i, j]|`` into ``n`` (``influence._node_distances``'s order of sums)."""
    for i in range(qx.shape[0]):
        for j in range(qx.shape[1]):
            s = px - qx[i, j]
            s = s * s
            t = py - qy[i, j]
            s = s + t * t
            t = pz - qz[i, j]
            s = s + t * t
            n[i, j] = math.sqrt(s)


@numba.njit(**_INLINE)
def _filament_row(n1, n2, length2, reg2, lim, zero_on, out):
    """``2 pi F`` along one row of filaments as ``influence._factor`` forms it
    (``t = ((n1 + n2)^2 - |b-a|^2) n1 n2``, zero where ``t < lim = ON_FILAMENT reg2``)."""
    for j in range(out.shape[0]):
        f = n1[j] + n2[j]
        t = (f * f - length2[j]) * (n1[j] * n2[j])
        r = f / (t + reg2[j])
        out[j] = 0.0 if (zero_on and t < lim[j]) else r


@numba.njit(**_INLINE)
def _leg_row(px, py, pz, qx, qy, qz, d, nl, core2, out):
    """``1 / (|r| (|r| - d.r) + core^2)`` of the legs from one row of nodes."""
    for k in range(out.shape[0]):
        dr = (px - qx[k]) * d[k, 0]
        dr = dr + (py - qy[k]) * d[k, 1]
        dr = dr + (pz - qz[k]) * d[k, 2]
        out[k] = 1.0 / ((nl[k] - dr) * nl[k] + core2)


@numba.njit(**_JIT)
def _ring_factors(p, qx, qy, qz, d, reg2_s, reg2_c, lim_s, lim_c, len2_s, len2_c, core2, zero_on,
                  f_s, f_c, f_l):
    """``influence.factors`` of a ring system (spanwise, chordwise filaments, legs)."""
    nr, nk = qx.shape[0], qx.shape[1]
    n = np.empty((nr, nk))
    for a in range(p.shape[0]):
        _distances(p[a, 0], p[a, 1], p[a, 2], qx, qy, qz, n)
        for i in range(nr - 1):
            _filament_row(n[i, :-1], n[i, 1:], len2_s[i], reg2_s[i], lim_s[i], zero_on, f_s[a, i])
            _filament_row(n[i], n[i + 1], len2_c[i], reg2_c[i], lim_c[i], zero_on, f_c[a, i])
        _leg_row(p[a, 0], p[a, 1], p[a, 2], qx[nr - 1], qy[nr - 1], qz[nr - 1], d, n[nr - 1], core2, f_l[a])


@numba.njit(**_JIT)
def _horseshoe_factors(p, qx, qy, qz, d, reg2_s, lim_s, len2_s, core2, zero_on, f_s, f_l):
    """:func:`_ring_factors` of a horseshoe system: bound legs on every row, a leg from every node."""
    nr, nk = qx.shape[0], qx.shape[1]
    n = np.empty((nr, nk))
    for a in range(p.shape[0]):
        _distances(p[a, 0], p[a, 1], p[a, 2], qx, qy, qz, n)
        for i in range(nr):
            _filament_row(n[i, :-1], n[i, 1:], len2_s[i], reg2_s[i], lim_s[i], zero_on, f_s[a, i])
            _leg_row(p[a, 0], p[a, 1], p[a, 2], qx[i], qy[i], qz[i], d[i * nk:(i + 1) * nk], n[i], core2,
                     f_l[a, i * nk:(i + 1) * nk])


@numba.njit(**_JIT)
def _ring_normal(p, qx, qy, qz, d, reg2_s, reg2_c, len2_s, len2_c, core2, c_s, c_c, c_l, sign, out):
    """Ring normal influences into ``out``: the factors times the normals' products, then
    ``influence._rings``'s sums, element by element in its order (``a - b`` is ``a + (-b)`` in
    IEEE arithmetic, so the sign is exact)."""
    nr, nk = qx.shape[0], qx.shape[1]
    nc, ns = nr - 1, nk - 1
    n = np.empty((nr, nk))
    ws, wc, wl = np.empty((nc, ns)), np.empty((nc, nk)), np.empty(nk)
    for a in range(p.shape[0]):
        _distances(p[a, 0], p[a, 1], p[a, 2], qx, qy, qz, n)
        for i in range(nc):
            _filament_row(n[i, :-1], n[i, 1:], len2_s[i], reg2_s[i], reg2_s[i], False, ws[i])
            _filament_row(n[i], n[i + 1], len2_c[i], reg2_c[i], reg2_c[i], False, wc[i])
            for j in range(ns):
                ws[i, j] = sign * (ws[i, j] * c_s[a, i * ns + j])
            for j in range(nk):
                wc[i, j] = sign * (wc[i, j] * c_c[a, i * nk + j])
        _leg_row(p[a, 0], p[a, 1], p[a, 2], qx[nc], qy[nc], qz[nc], d, n[nc], core2, wl)
        for k in range(nk):
            wl[k] = sign * (wl[k] * c_l[a, k])
        for i in range(nc):
            for j in range(ns):
                o = out[a, i * ns + j] + ws[i, j]
                if i < nc - 1:
                    o = o - ws[i + 1, j]
                o = o + wc[i, j + 1]
                o = o - wc[i, j]
                if i == nc - 1:
                    o = o + wl[j + 1]
                    o = o - wl[j]
                out[a, i * ns + j] = o


def _planes(q):
    """The nodes' x, y and z as three contiguous ``(rows, nodes)`` planes."""
    return (np.ascontiguousarray(q[..., 0]), np.ascontiguousarray(q[..., 1]),
            np.ascontiguousarray(q[..., 2]))


def _derived(system: System, core_m: float) -> dict:
    """The per-system arrays of the kernels' arguments (the node planes, the regularized squared
    lengths and their on-filament limits), made on a system's first block and kept in
    ``system.memo``: per block they were a dozen small numpy calls holding the GIL, while the
    blocks run on threads."""
    key = ("fused", float(core_m))
    got = system.memo.get(key)
    if got is None:
        c2 = 2.0 * core_m * core_m
        reg2_s = c2 * np.maximum(system.len2_s, 1e-300)
        reg2_c = c2 * np.maximum(system.len2_c, 1e-300)
        got = {"planes": _planes(system.q_m), "reg2_s": reg2_s, "reg2_c": reg2_c,
               "lim_s": ON_FILAMENT * reg2_s, "lim_c": ON_FILAMENT * reg2_c}
        system.memo[key] = got
    return got


def add_ring_normal_influence(out, points_m, normals, system: System, core_m, *, rows: int | None = None) -> None:
    """:func:`coefpack.panel.influence.add_ring_normal_influence` with the factors, their products
    with the normals' matrix products and the ring sums in one compiled loop: the same bits."""
    if system.horseshoe:
        influence.add_ring_normal_influence(out, points_m, normals, system, core_m, kernel=factors, rows=rows)
        return
    p = np.ascontiguousarray(points_m, dtype=float)
    c = influence.normal_products(p, normals, system, rows=rows)
    k = _derived(system, core_m)
    _ring_normal(p, *k["planes"], system.d, k["reg2_s"], k["reg2_c"], system.len2_s, system.len2_c,
                 core_m * core_m, c[0], c[1], c[2], system.sign, out)


def factors(points_m, system: System, core_m: float, zero_on_filament: bool):
    """:func:`coefpack.panel.influence.factors`, compiled: the same arrays, bit for bit."""
    p = np.ascontiguousarray(points_m, dtype=float)
    q, m = system.q_m, len(p)
    zero_on = zero_on_filament and zero_on_filament_needed(p, system, core_m)
    k = _derived(system, core_m)
    core2 = core_m * core_m
    if system.horseshoe:
        f_s, f_l = np.empty((m, q.shape[0], q.shape[1] - 1)), np.empty((m, q.shape[0] * q.shape[1]))
        _horseshoe_factors(p, *k["planes"], system.d, k["reg2_s"], k["lim_s"], system.len2_s, core2,
                           zero_on, f_s, f_l)
        return f_s, np.zeros((m, q.shape[0], 0)), f_l
    f_s = np.empty((m, q.shape[0] - 1, q.shape[1] - 1))
    f_c, f_l = np.empty((m, q.shape[0] - 1, q.shape[1])), np.empty((m, q.shape[1]))
    _ring_factors(p, *k["planes"], system.d, k["reg2_s"], k["reg2_c"], k["lim_s"], k["lim_c"],
                  system.len2_s, system.len2_c, core2, zero_on, f_s, f_c, f_l)
    return f_s, f_c, f_l
