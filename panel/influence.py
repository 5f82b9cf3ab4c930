"""Vectorized Biot–Savart kernels for straight vortex filaments (Katz & Plotkin sec. 10.4).

Every function here evaluates *all* (point, filament) pairs of a block at once
with numpy broadcasting; callers feed blocks of points (see :func:`blocks`) so
that the temporaries stay in cache and never exceed a few megabytes. There is
no Python loop over panel pairs anywhere in the package.

Conventions
-----------
A finite filament runs from ``a`` to ``b`` (m); a semi-infinite one starts at
``a`` and runs to infinity along the unit vector ``d``. Circulation is positive
by the right-hand rule about the filament direction. All kernels return the
velocity (m/s) induced by unit circulation (1 m^2/s).

The singular line is regularized with a core of radius ``core_m``: the factor
``h^2 / (h^2 + core_m^2)`` (``h`` the distance to the line) makes the velocity
vanish smoothly on the filament itself and on its extension, which is what a
point lying on a segment (a bound-vortex midpoint evaluating its own segment)
must see. ``core_m`` is far below any panel dimension, so nowhere else does it
change a result.
"""

from __future__ import annotations

import numpy as np

FOUR_PI = 4.0 * np.pi

# Points per block: 64 points x ~4000 filaments x 8 B = 2 MB per temporary,
# small enough for cache, large enough that numpy call overhead is negligible.
BLOCK_ENTRIES = 1 << 18


def blocks(n_points: int, n_filaments: int):
    """Yield ``slice`` objects that split ``n_points`` into cache-sized blocks."""
    step = max(1, BLOCK_ENTRIES // max(1, n_filaments))
    for start in range(0, n_points, step):
        yield slice(start, min(n_points, start + step))


def segment_velocity(points_m, a_m, b_m, core_m):
    """Velocity induced at ``points_m`` by unit-strength finite filaments ``a_m -> b_m``.

    Parameters
    ----------
    points_m : (m, 3) array
        Field points (m).
    a_m, b_m : (s, 3) arrays
        Start and end points of the filaments (m).
    core_m : float
        Regularization radius (m).

    Returns
    -------
    tuple of three (m, s) arrays
        x, y and z components of the induced velocity per unit circulation (1/m).
    """
    px, py, pz = (points_m[:, k, None] for k in range(3))
    r1x, r1y, r1z = px - a_m[:, 0], py - a_m[:, 1], pz - a_m[:, 2]
    r2x, r2y, r2z = px - b_m[:, 0], py - b_m[:, 1], pz - b_m[:, 2]
    cx = r1y * r2z - r1z * r2y
    cy = r1z * r2x - r1x * r2z
    cz = r1x * r2y - r1y * r2x
    cross2 = cx * cx + cy * cy + cz * cz
    n1 = np.sqrt(r1x * r1x + r1y * r1y + r1z * r1z)
    n2 = np.sqrt(r2x * r2x + r2y * r2y + r2z * r2z)
    r0 = b_m - a_m
    len2 = np.einsum("ij,ij->i", r0, r0)
    # K&P eq. 10.115: (r1 x r2)/|r1 x r2|^2 * r0.(r1/|r1| - r2/|r2|); |r1 x r2|^2 = h^2 |r0|^2,
    # so adding core^2 |r0|^2 to the denominator is the h^2/(h^2+core^2) regularization.
    tiny = 1e-300
    proj = (r0[:, 0] * r1x + r0[:, 1] * r1y + r0[:, 2] * r1z) / np.maximum(n1, tiny)
    proj -= (r0[:, 0] * r2x + r0[:, 1] * r2y + r0[:, 2] * r2z) / np.maximum(n2, tiny)
    proj /= FOUR_PI * (cross2 + core_m * core_m * len2)
    return cx * proj, cy * proj, cz * proj


def semi_infinite_velocity(points_m, a_m, d, core_m):
    """Velocity induced by unit-strength semi-infinite filaments from ``a_m`` along unit ``d``.

    ``v = (d x r1) (|r1| + d.r1) / (4 pi |r1| h^2)`` with ``r1 = p - a`` and
    ``h`` the distance from the line (the K&P finite-segment formula with the
    far end taken to infinity).

    Parameters
    ----------
    points_m : (m, 3) array
        Field points (m).
    a_m : (s, 3) array
        Start points (m).
    d : (s, 3) array
        Unit directions of the filaments.
    core_m : float
        Regularization radius (m).

    Returns
    -------
    tuple of three (m, s) arrays
        Velocity components per unit circulation (1/m).
    """
    px, py, pz = (points_m[:, k, None] for k in range(3))
    rx, ry, rz = px - a_m[:, 0], py - a_m[:, 1], pz - a_m[:, 2]
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    cx = dy * rz - dz * ry
    cy = dz * rx - dx * rz
    cz = dx * ry - dy * rx
    n1 = np.sqrt(rx * rx + ry * ry + rz * rz)
    along = dx * rx + dy * ry + dz * rz
    h2 = cx * cx + cy * cy + cz * cz
    f = (n1 + along) / (FOUR_PI * np.maximum(n1, 1e-300) * (h2 + core_m * core_m))
    return cx * f, cy * f, cz * f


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
