"""Onset flow, assembly of the influence matrix, LU factorization and circulation solves.

The influence matrix depends on the lattice, the image plane and the
directions of the trailing legs only. Changing the onset flow (speed, angle,
its variation with height) or rotating the whole rig about a vertical axis
changes only the right-hand side, so :class:`Solver` factorizes once
(``scipy.linalg.lu_factor``) and back-substitutes for every new onset. The
trailing legs follow the free stream of the onset the solver was built for
(``wake_flow``); :func:`coefpack.panel.forces.trim_to_cl` re-aligns them when a
trim moves the onset angle.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp

from coefpack.pipeline.errors import DataError

from . import influence
from .geometry import Lattice


class IllPosedWakeError(DataError):
    """A wake that runs along (or through) another surface: a linear vortex lattice cannot
    represent it, so no numbers are returned."""


@dataclass(frozen=True)
class OnsetFlow:
    """Apparent wind seen by the rig, possibly varying with height (twisted flow).

    The direction at height ``z`` is ``(-cos awa, sin awa, 0)`` (docs/raw-data.md:
    awa from the bow, wind from starboard), the speed ``aws_mps(z)``.

    Parameters
    ----------
    awa_deg : float or callable
        Apparent wind angle (deg), or a function of height ``z`` (m, array) to
        angle (deg), e.g. from seed 000 eq. 14.
    aws_mps : float or callable
        Apparent wind speed (m/s), or a function of height (m) to speed.
    offset_deg : float
        Added to ``awa_deg`` at every height (a trim rotates the whole profile).
    rho_kgm3 : float
        Air density (kg/m^3).
    z_ref_m : float, optional
        Height (m) whose speed and angle define the coefficients and the lift
        direction. Default: the top of the lattice (the wind tunnel measures
        its reference speed at mast-top height, seed 000 sec. 4.5).
    """

    awa_deg: float | Callable = 0.0
    aws_mps: float | Callable = 1.0
    offset_deg: float = 0.0
    rho_kgm3: float = 1.25
    z_ref_m: float | None = None

    @property
    def uniform(self) -> bool:
        return not (callable(self.awa_deg) or callable(self.aws_mps))

    def awa_deg_at(self, z_m) -> np.ndarray:
        z_m = np.asarray(z_m, dtype=float)
        base = self.awa_deg(z_m) if callable(self.awa_deg) else np.full(z_m.shape, float(self.awa_deg))
        return np.asarray(base, dtype=float) + self.offset_deg

    def aws_mps_at(self, z_m) -> np.ndarray:
        z_m = np.asarray(z_m, dtype=float)
        v = self.aws_mps(z_m) if callable(self.aws_mps) else np.full(z_m.shape, float(self.aws_mps))
        return np.asarray(v, dtype=float)

    def velocity(self, points_m) -> np.ndarray:
        """Onset velocity (m/s) at ``points_m`` (..., 3)."""
        z = np.asarray(points_m)[..., 2]
        a = np.radians(self.awa_deg_at(z))
        v = self.aws_mps_at(z)
        return np.stack([-np.cos(a) * v, np.sin(a) * v, np.zeros_like(a)], axis=-1)

    def direction(self, points_m) -> np.ndarray:
        """Unit onset direction at ``points_m``."""
        z = np.asarray(points_m)[..., 2]
        a = np.radians(self.awa_deg_at(z))
        return np.stack([-np.cos(a), np.sin(a), np.zeros_like(a)], axis=-1)

    def rotated(self, delta_deg: float) -> "OnsetFlow":
        """The same profile with every angle increased by ``delta_deg``."""
        return replace(self, offset_deg=self.offset_deg + float(delta_deg))

    def reference(self, z_top_m: float):
        """``(z_ref_m, awa_ref_deg, aws_ref_mps)`` used for coefficients."""
        z = float(z_top_m if self.z_ref_m is None else self.z_ref_m)
        return z, float(self.awa_deg_at(z)), float(self.aws_mps_at(z))


def _workers() -> int:
    # numpy releases the GIL inside ufuncs, so threads over point blocks scale on the 2+ cores.
    return max(1, min(4, os.cpu_count() or 1))


class Solver:
    """Vortex-ring lattice with its image system and factorized influence matrix.

    Parameters
    ----------
    lattice : Lattice
        From :func:`coefpack.panel.geometry.build_lattice`.
    wake_flow : OnsetFlow
        The trailing legs start at the trailing-edge nodes and run along this
        flow's local direction at each node.
    mirror_z_m : float, optional
        Height (m) of the image plane (water surface, foot endplate); None for
        no image.
    check_wake : bool
        Refuse wakes that lie on or pass through another surface
        (:class:`IllPosedWakeError`).

    Attributes
    ----------
    lu : tuple
        ``scipy.linalg.lu_factor`` of the influence matrix, reused by every solve.
    """

    def __init__(self, lattice: Lattice, wake_flow: OnsetFlow, mirror_z_m: float | None = None,
                 *, check_wake: bool = True):
        self.lattice = lattice
        self.mirror_z_m = None if mirror_z_m is None else float(mirror_z_m)
        self.wake_flow = wake_flow
        self.leg_dir = wake_flow.direction(lattice.te_m)
        # Far below any panel size: only regularizes points lying on a filament.
        self.core_m = 1e-7 * lattice.reference_length_m
        self._filaments()
        if check_wake:
            check_wakes(lattice, self.leg_dir)
        self.aic = self.normal_influence(lattice.collocation_m, lattice.normal)
        self.lu = la.lu_factor(self.aic, check_finite=False)
        diag = np.abs(np.diag(self.lu[0]))
        if not np.all(np.isfinite(diag)) or diag.min() <= 1e-12 * diag.max():
            raise IllPosedWakeError(lattice.path, "the vortex-lattice system is singular: two "
                                    "surfaces or a surface and its wake coincide")

    # ------------------------------------------------------------------ #
    def _filaments(self):
        lat = self.lattice
        a, b, s = lat.seg_a_m, lat.seg_b_m, lat.seg_incidence
        o, d, g = lat.te_m, self.leg_dir, lat.leg_incidence
        if self.mirror_z_m is not None:
            # Image of a filament: mirrored geometry, opposite circulation.
            zm = self.mirror_z_m
            a = np.concatenate([a, influence.mirror(lat.seg_a_m, zm)])
            b = np.concatenate([b, influence.mirror(lat.seg_b_m, zm)])
            s = sp.vstack([s, -lat.seg_incidence]).tocsr()
            o = np.concatenate([o, influence.mirror(lat.te_m, zm)])
            d = np.concatenate([d, influence.mirror_direction(self.leg_dir)])
            g = sp.vstack([g, -lat.leg_incidence]).tocsr()
        self._seg_a, self._seg_b, self._seg_inc = a, b, s
        self._leg_o, self._leg_d, self._leg_inc = o, d, g
        self._seg_inc_t = s.T.tocsr()
        self._leg_inc_t = g.T.tocsr()

    def _map_blocks(self, fn, n_points: int):
        n_fil = len(self._seg_a) + len(self._leg_o)
        chunks = list(influence.blocks(n_points, n_fil))
        with ThreadPoolExecutor(max_workers=_workers()) as pool:
            return list(pool.map(fn, chunks))

    def normal_influence(self, points_m, normals) -> np.ndarray:
        """Normal velocity (m/s) at ``points_m`` per unit ring circulation: (m, n) matrix."""
        def block(sl):
            p, nrm = points_m[sl], normals[sl]
            vx, vy, vz = influence.segment_velocity(p, self._seg_a, self._seg_b, self.core_m)
            w = vx * nrm[:, 0:1] + vy * nrm[:, 1:2] + vz * nrm[:, 2:3]
            out = (self._seg_inc_t @ w.T).T
            vx, vy, vz = influence.semi_infinite_velocity(p, self._leg_o, self._leg_d, self.core_m)
            w = vx * nrm[:, 0:1] + vy * nrm[:, 1:2] + vz * nrm[:, 2:3]
            out += (self._leg_inc_t @ w.T).T
            return out

        return np.concatenate(self._map_blocks(block, len(points_m)), axis=0)

    def induced_velocity(self, points_m, gamma) -> np.ndarray:
        """Velocity (m/s) induced at ``points_m`` by ring circulations ``gamma`` (n,) or (n, k).

        Returns (m, 3) or (m, 3, k). The images are included.
        """
        gamma = np.asarray(gamma, dtype=float)
        g2 = gamma.reshape(len(gamma), -1)
        seg_g = self._seg_inc @ g2
        leg_g = self._leg_inc @ g2

        def block(sl):
            p = points_m[sl]
            vs = influence.segment_velocity(p, self._seg_a, self._seg_b, self.core_m)
            vl = influence.semi_infinite_velocity(p, self._leg_o, self._leg_d, self.core_m)
            return np.stack([vs[c] @ seg_g + vl[c] @ leg_g for c in range(3)], axis=1)

        out = np.concatenate(self._map_blocks(block, len(points_m)), axis=0)
        return out[..., 0] if gamma.ndim == 1 else out

    def circulation(self, flow: OnsetFlow | np.ndarray) -> np.ndarray:
        """Ring circulations (m^2/s) that cancel the normal onset velocity at every collocation point.

        ``flow`` is an :class:`OnsetFlow` or onset velocities (n, 3) / (n, 3, k)
        at the collocation points. Only back-substitution: the factorization is reused.
        """
        lat = self.lattice
        v = flow.velocity(lat.collocation_m) if isinstance(flow, OnsetFlow) else np.asarray(flow)
        rhs = -np.einsum("nc,nc...->n...", lat.normal, v)
        return la.lu_solve(self.lu, rhs, check_finite=False)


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
    nc, ns = lattice.n_chord, lattice.n_span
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
            r = pts[:, None, :] - o[None]                        # (m, strips, 3)
            gam = np.einsum("msc,sc->ms", r, nrm)
            inplane = r - gam[..., None] * nrm[None]
            # Solve inplane = alpha e1 + beta e2 (2x2 normal equations per strip).
            g11 = np.einsum("sc,sc->s", e1, e1)
            g12 = np.einsum("sc,sc->s", e1, e2)
            g22 = np.einsum("sc,sc->s", e2, e2)
            det = g11 * g22 - g12 * g12
            p1 = np.einsum("msc,sc->ms", inplane, e1)
            p2 = np.einsum("msc,sc->ms", inplane, e2)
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
    del nc, ns


def _te_line(lattice: Lattice, surface_index: int):
    lines = lattice.section_lines[surface_index] if lattice.section_lines else ()
    return lines[0] if lines else None


def _legs_cross(o, o2, d, grid):
    """Height (m) where a strip-centre wake ray from the trailing edge crosses ``grid``, or None."""
    start = 0.5 * (o + o2)
    tri_a = np.concatenate([grid[:-1, :-1].reshape(-1, 3), grid[1:, 1:].reshape(-1, 3)])
    tri_b = np.concatenate([grid[1:, :-1].reshape(-1, 3), grid[:-1, 1:].reshape(-1, 3)])
    tri_c = np.concatenate([grid[1:, 1:].reshape(-1, 3), grid[:-1, :-1].reshape(-1, 3)])
    t, hit = ray_triangle(start, d, tri_a, tri_b, tri_c)
    if not hit.any():
        return None
    r, k = np.argwhere(hit)[0]
    return float(start[r, 2] + t[r, k] * d[r, 2])


def ray_triangle(origin, direction, a, b, c, t_max=np.inf, eps=1e-12):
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
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9) & (t < t_max)
    return t, hit
