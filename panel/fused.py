"""The scalar factors of :mod:`.influence` compiled with numba: one loop per point, the same bits.

:func:`coefpack.panel.influence._factors` (numpy, the reference) forms the node
distances, the finite filaments' ``2 pi F`` and the legs' factors in about
twenty elementwise passes over a (points x nodes) block; here each point's row
is done in one loop that keeps its distances in a small buffer. Every value
goes through the same IEEE operations in the same order as the numpy kernel
(no ``fastmath``, so no reassociation and no fused multiply-adds), hence the
same bits: ``tests/test_panel_fused.py`` compares the two on ring, horseshoe
and planar lattices, twin sails and the image plane. The matrix products that
follow (BLAS) are shared by both kernels.

numba is imported with this module only, and this module only by
:func:`coefpack.panel.influence.factor_kernel` for lattices at or above the size
where the import and the loading of the cached machine code pay
(``influence.KERNELS``). Compiled code is cached (``cache=True``): next to this
module when its ``__pycache__`` is writable, else in numba's user cache
(``NUMBA_CACHE_DIR`` or ``~/.cache/numba``); a stale or missing cache only
costs a compile (1-3 s), never a different result.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from . import influence
from .influence import ON_FILAMENT, System, zero_on_filament_needed

_JIT = {"nogil": True, "cache": True, "fastmath": False, "error_model": "numpy"}


@numba.njit(**_JIT)
def _filament(n1, n2, length2, reg2, zero_on):
    """``2 pi F`` of one finite filament: ``influence._factor``'s operations, in its order."""
    f = n1 + n2
    t = f * f
    t = t - length2
    t = t * (n1 * n2)
    if zero_on and t < ON_FILAMENT * reg2:
        return 0.0
    return f / (t + reg2)


@numba.njit(**_JIT)
def _distances(p, a, q, n):
    """``|p[a] - q[i, j]|`` into ``n`` (``influence._node_distances``'s order of sums)."""
    for i in range(q.shape[0]):
        for j in range(q.shape[1]):
            s = p[a, 0] - q[i, j, 0]
            s = s * s
            t = p[a, 1] - q[i, j, 1]
            s = s + t * t
            t = p[a, 2] - q[i, j, 2]
            s = s + t * t
            n[i, j] = math.sqrt(s)


@numba.njit(**_JIT)
def _leg(p, a, q, d, nl, core2):
    """``1 / (|r| (|r| - d.r) + core^2)`` of the leg from node ``q`` along ``d``."""
    dr = (p[a, 0] - q[0]) * d[0]
    dr = dr + (p[a, 1] - q[1]) * d[1]
    dr = dr + (p[a, 2] - q[2]) * d[2]
    return 1.0 / ((nl - dr) * nl + core2)


@numba.njit(**_JIT)
def _ring_factors(p, q, d, reg2_s, reg2_c, len2_s, len2_c, core2, zero_on, f_s, f_c, f_l):
    nr, nk = q.shape[0], q.shape[1]
    n = np.empty((nr, nk))
    for a in range(p.shape[0]):
        _distances(p, a, q, n)
        for i in range(nr - 1):
            for j in range(nk - 1):
                f_s[a, i, j] = _filament(n[i, j], n[i, j + 1], len2_s[i, j], reg2_s[i, j], zero_on)
            for j in range(nk):
                f_c[a, i, j] = _filament(n[i, j], n[i + 1, j], len2_c[i, j], reg2_c[i, j], zero_on)
        for k in range(nk):
            f_l[a, k] = _leg(p, a, q[nr - 1, k], d[k], n[nr - 1, k], core2)


@numba.njit(**_JIT)
def _horseshoe_factors(p, q, d, reg2_s, len2_s, core2, zero_on, f_s, f_l):
    nr, nk = q.shape[0], q.shape[1]
    n = np.empty((nr, nk))
    for a in range(p.shape[0]):
        _distances(p, a, q, n)
        for i in range(nr):
            for j in range(nk - 1):
                f_s[a, i, j] = _filament(n[i, j], n[i, j + 1], len2_s[i, j], reg2_s[i, j], zero_on)
            for k in range(nk):
                f_l[a, i * nk + k] = _leg(p, a, q[i, k], d[i * nk + k], n[i, k], core2)


@numba.njit(**_JIT)
def _ring_normal(p, q, d, reg2_s, reg2_c, len2_s, len2_c, core2, c_s, c_c, c_l, sign, out):
    """Ring normal influences into ``out``: ``influence._rings``'s sums, element by element in
    its order (``a - b`` is ``a + (-b)`` in IEEE arithmetic, so the sign is exact)."""
    nr, nk = q.shape[0], q.shape[1]
    nc, ns = nr - 1, nk - 1
    n = np.empty((nr, nk))
    ws, wc, wl = np.empty((nc, ns)), np.empty((nc, nk)), np.empty(nk)
    for a in range(p.shape[0]):
        _distances(p, a, q, n)
        for i in range(nc):
            for j in range(ns):
                ws[i, j] = sign * (_filament(n[i, j], n[i, j + 1], len2_s[i, j], reg2_s[i, j], False)
                                   * c_s[a, i * ns + j])
            for j in range(nk):
                wc[i, j] = sign * (_filament(n[i, j], n[i + 1, j], len2_c[i, j], reg2_c[i, j], False)
                                   * c_c[a, i * nk + j])
        for k in range(nk):
            wl[k] = sign * (_leg(p, a, q[nc, k], d[k], n[nc, k], core2) * c_l[a, k])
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


def add_ring_normal_influence(out, points_m, normals, system: System, core_m) -> None:
    """:func:`coefpack.panel.influence.add_ring_normal_influence` with the factors, their products
    with the normals' matrix products and the ring sums in one compiled loop: the same bits."""
    if system.horseshoe:
        influence.add_ring_normal_influence(out, points_m, normals, system, core_m, kernel=factors)
        return
    p = np.ascontiguousarray(points_m, dtype=float)
    c = influence.normal_products(p, normals, system)
    c2 = 2.0 * core_m * core_m
    _ring_normal(p, system.q_m, system.d, c2 * np.maximum(system.len2_s, 1e-300),
                 c2 * np.maximum(system.len2_c, 1e-300), system.len2_s, system.len2_c,
                 core_m * core_m, c[0], c[1], c[2], system.sign, out)


def factors(points_m, system: System, core_m: float, zero_on_filament: bool):
    """:func:`coefpack.panel.influence._factors`, compiled: the same arrays, bit for bit."""
    p = np.ascontiguousarray(points_m, dtype=float)
    q, m = system.q_m, len(p)
    c2 = 2.0 * core_m * core_m
    zero_on = zero_on_filament and zero_on_filament_needed(p, system, core_m)
    reg2_s = c2 * np.maximum(system.len2_s, 1e-300)
    core2 = core_m * core_m
    if system.horseshoe:
        f_s, f_l = np.empty((m, q.shape[0], q.shape[1] - 1)), np.empty((m, q.shape[0] * q.shape[1]))
        _horseshoe_factors(p, q, system.d, reg2_s, system.len2_s, core2, zero_on, f_s, f_l)
        return f_s, np.zeros((m, q.shape[0], 0)), f_l
    f_s = np.empty((m, q.shape[0] - 1, q.shape[1] - 1))
    f_c, f_l = np.empty((m, q.shape[0] - 1, q.shape[1])), np.empty((m, q.shape[1]))
    reg2_c = c2 * np.maximum(system.len2_c, 1e-300)
    _ring_factors(p, q, system.d, reg2_s, reg2_c, system.len2_s, system.len2_c, core2, zero_on,
                  f_s, f_c, f_l)
    return f_s, f_c, f_l
