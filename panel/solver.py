"""Onset flow, assembly of the influence matrix, LU factorization and circulation solves.

The influence matrix depends on the lattice, the image plane and the
directions of the trailing legs only. Changing the onset flow (speed, angle,
its variation with height) or rotating the whole rig about a vertical axis
changes only the right-hand side, so :class:`Solver` factorizes once
(``scipy.linalg.lu_factor``) and back-substitutes for every new onset. The
trailing legs follow the free stream of the onset the solver was built for
(``wake_flow``); :func:`coefpack.panel.forces.run_case` re-aligns them when a
trim moves the onset angle (:func:`coefpack.panel.forces.trim_to_cl` trims on one
factorization, legs kept).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from coefpack.errors import CoefpackError

from . import avlcore, influence, kernels
from .factorization import FACTORIZATIONS, InverseFactors, LUFactors, factorize  # noqa: F401
from .lattice import Lattice
from .wake import (IllConditionedLatticeError, IllPosedWakeError, check_above_image,  # noqa: F401
                   check_conditioning, check_legs_run_aft, check_straight_legs, check_wake_geometry,
                   check_wakes)

class OnsetError(CoefpackError, ValueError):
    """An onset flow no lattice can be solved in: a non-finite angle, speed or density, a
    speed or density that is not positive."""


def _check_onset(awa_deg, aws_mps, where: str) -> None:
    awa, aws = np.asarray(awa_deg, dtype=float), np.asarray(aws_mps, dtype=float)
    if not np.all(np.isfinite(awa)):
        raise OnsetError(f"onset flow{where}: the apparent wind angle must be finite, not {awa.ravel()[0]:g}"
                         if awa.size == 1 else f"onset flow{where}: non-finite apparent wind angle")
    if not (np.all(np.isfinite(aws)) and np.all(aws > 0.0)):
        bad = aws[~(np.isfinite(aws) & (aws > 0.0))].ravel()[0]
        raise OnsetError(f"onset flow{where}: the apparent wind speed must be finite and above 0 m/s, "
                         f"not {bad:g}")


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

    def __post_init__(self):
        _check_onset(0.0 if callable(self.awa_deg) else self.awa_deg,
                     1.0 if callable(self.aws_mps) else self.aws_mps, "")
        for name in ("offset_deg", "rho_kgm3") + (() if self.z_ref_m is None else ("z_ref_m",)):
            value = float(getattr(self, name))
            if not np.isfinite(value) or (name == "rho_kgm3" and value <= 0.0):
                raise OnsetError(f"onset flow: {name} must be finite{' and above 0' if name == 'rho_kgm3' else ''}, "
                                 f"not {value:g}")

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
        """Onset velocity (m/s) at ``points_m`` (..., 3); a profile that gives a non-finite
        angle or a speed not above zero anywhere raises :class:`OnsetError`."""
        z = np.asarray(points_m)[..., 2]
        a, v = self.awa_deg_at(z), self.aws_mps_at(z)
        if not self.uniform:
            _check_onset(a, v, " profile")
        a = np.radians(a)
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


# Where the semi-infinite trailing legs run from the trailing-edge nodes (issue 18 item 1).
# "onset": along the local onset flow (a free wake aligned with the stream, our default);
# "body": along the boat's -x axis, aft (AVL 3.32 and AeroSandbox's VortexLatticeMethod with
# align_trailing_vortices_with_wind=False: the legs follow the geometry, not the wind).
BODY_AFT = np.array([-1.0, 0.0, 0.0])
WAKE_CONVENTIONS = {
    "onset": lambda flow, te_m: flow.direction(te_m),
    "body": lambda flow, te_m: np.tile(BODY_AFT, (len(te_m), 1)),
}
# Which bound filaments' Kutta-Joukowski forces are booked into lift, z_ce, loading and the
# per-surface shares. "all": spanwise and chordwise (Katz & Plotkin sec. 12.3, our default);
# "spanwise": the rings' spanwise (bound) legs only, as AVL and AeroSandbox book them.
FORCE_CONVENTIONS = {
    "all": lambda lattice: np.ones(len(lattice.seg_spanwise)),
    "spanwise": lambda lattice: lattice.seg_spanwise.astype(float),
}


def leg_directions(lattice: Lattice, flow: OnsetFlow, wake: str, te_dir: np.ndarray) -> np.ndarray:
    """Unit direction of every semi-infinite leg, at ``lattice.legs_m``: ``te_dir`` itself for a
    ring lattice (its legs start at the trailing edge), the wake convention at every
    quarter-chord node for horseshoes."""
    if not lattice.horseshoe:
        return te_dir
    return convention(WAKE_CONVENTIONS, wake, "wake")(flow, lattice.legs_m)


def convention(table: dict, name: str, what: str):
    """Look ``name`` up in a convention table; a ValueError names the choices."""
    if name not in table:
        raise ValueError(f"{what} must be one of {sorted(table)}, not {name!r}")
    return table[name]


# Bound-velocity calls per solver evaluated directly before the influence matrix is kept.
DIRECT_BOUND_CALLS = 2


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
    wake : {"onset", "body"}
        Legs along ``wake_flow``'s local direction, or along the body axis aft
        (``WAKE_CONVENTIONS``; the peers' convention is "body"). ``leg_dir`` holds
        them at the trailing-edge nodes (wake checks, mesh export), ``legs_dir`` at
        every leg's start (``lattice.legs_m``: the same nodes for a ring lattice,
        every quarter-chord node for horseshoes, ``lattice.kind``).
    forces : {"all", "spanwise"}
        Filaments whose forces :func:`coefpack.panel.forces.evaluate` books
        (``FORCE_CONVENTIONS``; the peers' convention is "spanwise").
    kernel : {None, "numpy", "numba"}
        Implementation of the Biot-Savart factors: by the lattice's size
        (``kernels.KERNELS``, None) or the one named. Both give the same bits.
    factorization : {"lu", "inverse"}
        scipy's LU, reused over onsets, or numpy's inverse for a one-shot run
        (``FACTORIZATIONS``; the two agree to ~1e-13).

    Attributes
    ----------
    factors : LUFactors or InverseFactors
        The factorized influence matrix (``factorization``), reused by every solve.
        The LU is of the *transposed* matrix: the C-ordered matrix is, read in
        Fortran order, its own transpose, so LAPACK factorizes it in place without
        a copy; :attr:`aic` re-assembles the matrix when asked for.
    """

    def __init__(self, lattice: Lattice, wake_flow: OnsetFlow, mirror_z_m: float | None = None,
                 *, check_wake: bool = True, wake: str = "onset", forces: str = "all",
                 kernel: str | None = None, factorization: str = "lu"):
        self.lattice = lattice
        self.kernel = kernels.kernel_for(lattice.n_panels, kernel)
        self.mirror_z_m = None if mirror_z_m is None else float(mirror_z_m)
        self.wake_flow = wake_flow
        self.wake, self.forces = wake, forces
        convention(WAKE_CONVENTIONS, wake, "wake")
        check_straight_legs(lattice, wake)
        self.leg_dir = convention(WAKE_CONVENTIONS, wake, "wake")(wake_flow, lattice.te_m)
        self.legs_dir = leg_directions(lattice, wake_flow, wake, self.leg_dir)
        self.force_weight = convention(FORCE_CONVENTIONS, forces, "forces")(lattice)
        # Far below any panel size: only regularizes points lying on a filament.
        self.core_m = 1e-7 * lattice.reference_length_m
        self._filaments()
        self._bound_influence = None
        self._bound_calls = 0
        if self.mirror_z_m is not None:
            check_above_image(lattice, self.mirror_z_m)
        # AVL's finite cores between surfaces (panel/avlcore.py) belong to its planar lattice.
        self._cored = lattice.kind == "planar" and len(lattice.names) > 1
        self._core_aic = self._core_bound = None
        # ||A||_inf = ||A^T||_1 (the LU is of A^T), taken block by block as the matrix is filled;
        # a cored matrix's after its cores.
        if self._cored:
            aic = self._with_cores(self.normal_influence(lattice.collocation_m, lattice.normal))
            norm = float(np.abs(aic).sum(axis=1).max())
        else:
            aic, norm = self.normal_influence(lattice.collocation_m, lattice.normal, with_norm=True)
        make = convention(FACTORIZATIONS, factorization, "factorization")
        self.factors = self._factorize_while(lambda: make(aic), (lambda: check_wake_geometry(
            lattice, self.leg_dir)) if check_wake else None)
        check_conditioning(lattice, singular=self.factors.singular(),
                           rcond=lambda: self.factors.rcond(norm))

    @staticmethod
    def _factorize_while(factorize, check):
        """:func:`factorize` ``aic``, running ``check`` (the wake checks) meanwhile on a thread: the
        one-thread LU releases the GIL and leaves the second core idle. The check's error is raised
        once the LU is done (its numbers are then discarded). The outer one-thread context spans
        both, so no BLAS call of either runs on more threads."""
        if check is None:
            return factorize()
        with influence.one_blas_thread(), ThreadPoolExecutor(max_workers=1) as pool:
            pending = pool.submit(check)
            factors = factorize()
            pending.result()
        return factors

    @property
    def aic(self) -> np.ndarray:
        """Influence matrix (n, n): normal velocity at each collocation point per unit ring
        circulation. Re-assembled on each access (the factorization overwrote its storage)."""
        aic = self.normal_influence(self.lattice.collocation_m, self.lattice.normal)
        return self._with_cores(aic) if self._cored else aic

    def _cored_blocks(self, points_m):
        """AVL's cored cross-surface blocks at points of the lattice's own panels (one per panel)."""
        lat = self.lattice
        return avlcore.cored_blocks(points_m, point_surface=lat.strip_surface[lat.seg_strip], lattice=lat,
                                    legs_dir=self.legs_dir, mirror_z_m=self.mirror_z_m)

    def _with_cores(self, aic) -> np.ndarray:
        """``aic`` with its cross-surface blocks replaced by AVL's cored ones, in place."""
        if self._core_aic is None:
            normal = self.lattice.normal
            self._core_aic = [(r, c, np.einsum("kmn,mk->mn", b, normal[r]))
                              for r, c, b in self._cored_blocks(self.lattice.collocation_m)]
        for rows, cols, block in self._core_aic:
            aic[np.ix_(rows, cols)] = block
        return aic

    # ------------------------------------------------------------------ #
    def _filaments(self):
        """One structured filament system per surface, and one per image (opposite circulation).

        All systems share one origin (the centroid of the ring corners), so the
        point parts of the split cross products (see :mod:`.influence`) add up
        over systems before the single cross product with ``p'``.
        """
        lat = self.lattice
        per = lat.n_chord * lat.n_span
        systems = []
        n_te = lat.n_span + 1
        origin = np.concatenate([q.reshape(-1, 3) for q in lat.ring_grid_m]).mean(axis=0)
        self._origin_m = origin
        make = influence.make_horseshoe_system if lat.horseshoe else influence.make_system
        if lat.horseshoe:
            n_te = lat.n_chord * (lat.n_span + 1)
        for si, q in enumerate(lat.ring_grid_m):
            q = q[:-1] if lat.horseshoe else q          # horseshoes: the quarter-chord nodes only
            d = self.legs_dir[si * n_te:(si + 1) * n_te]
            systems.append(make(q, d, 1.0, si * per, origin))
            if self.mirror_z_m is not None:
                systems.append(make(influence.mirror(q, self.mirror_z_m),
                                    influence.mirror_direction(d), -1.0, si * per, origin))
        self._systems = systems
        self._n_nodes = sum(s.n_nodes for s in systems)
        # The rows of every BLAS product, whichever block a kernel takes (influence._dot_rows).
        self._rows = influence.rows_per_product(self._n_nodes)

    def _map_blocks(self, fn, n_points: int):
        """``fn`` over point blocks (``kernel.blocks_per_call`` cache-sized ones each), on threads,
        each BLAS call single-threaded (the small products inside a block do not gain from BLAS
        threads; nested they would oversubscribe the cores)."""
        chunks = list(influence.blocks(n_points, self._n_nodes, per_block=self.kernel.blocks_per_call))
        with influence.one_blas_thread():
            if len(chunks) == 1:
                return [fn(chunks[0])]
            with ThreadPoolExecutor(max_workers=_workers()) as pool:
                return list(pool.map(fn, chunks))

    def _fill(self, points_m, lead, add, finish=None):
        """Matrix ``lead + (m, n)`` filled block by block in place: ``add(out_block, points, sl, system)``;
        with ``finish``, also the list of ``finish(out_block)`` (taken while the block is in cache).

        Writing into one preallocated array spares a concatenation (a copy of the
        whole matrix, ~0.2 GB for the bound-filament velocities of 2000 panels).
        """
        points_m = np.asarray(points_m, dtype=float)
        out = np.zeros(lead + (len(points_m), self.lattice.n_panels))

        def block(sl):
            for system in self._systems:
                add(out[..., sl, :], points_m[sl], sl, system)
            return None if finish is None else finish(out[..., sl, :])

        done = self._map_blocks(block, len(points_m))
        return out if finish is None else (out, done)

    def normal_influence(self, points_m, normals, *, with_norm: bool = False):
        """Normal velocity (m/s) at ``points_m`` per unit ring circulation: (m, n) matrix; with
        ``with_norm`` also its infinity norm (largest absolute row sum, block by block)."""
        normals = np.asarray(normals, dtype=float)
        per = self.lattice.n_chord * self.lattice.n_span

        def add(out, p, sl, system):
            off = system.offset
            self.kernel.add_ring_normal_influence(out[:, off:off + per], p, normals[sl], system,
                                                  self.core_m, rows=self._rows)

        if not with_norm:
            return self._fill(points_m, (), add)
        out, norms = self._fill(points_m, (), add, finish=lambda b: float(np.abs(b).sum(axis=1).max()))
        return out, max(norms)

    def velocity_influence(self, points_m) -> np.ndarray:
        """Velocity (m/s) at ``points_m`` per unit ring circulation, images included: (3, m, n),
        component first."""
        per = self.lattice.n_chord * self.lattice.n_span

        def add(out, p, sl, system):
            off = system.offset
            influence.add_ring_velocity_influence(out[:, :, off:off + per], p, system, self.core_m,
                                                  kernel=self.kernel.factors, rows=self._rows)

        return self._fill(points_m, (3,), add)

    def bound_velocity(self, gamma) -> np.ndarray:
        """Induced velocity (m/s) at the midpoints of the bound filaments, (s, 3) or (s, 3, k).

        The first ``DIRECT_BOUND_CALLS`` calls evaluate Biot-Savart directly with
        the circulations known. From the next on (a sweep of onsets on the same
        lattice) the influence matrix of these points (``(3, s, n)``, ~0.2 GB at
        2000 panels) is built once and kept, so every further onset costs one
        matrix product. Building it costs about four direct calls, and a trim
        (:func:`coefpack.panel.forces.trim_to_cl`, each wake iteration of
        :func:`coefpack.panel.forces.run_case`) makes two calls per lattice, so
        only longer sweeps build it.
        """
        gamma = np.asarray(gamma, dtype=float)
        lat = self.lattice
        mid = 0.5 * (lat.seg_a_m + lat.seg_b_m)
        self._bound_calls += 1
        if self._cored:
            return self._cored_bound_velocity(mid, gamma)
        if self._bound_influence is None and self._bound_calls <= DIRECT_BOUND_CALLS:
            return self.induced_velocity(mid, gamma)
        if self._bound_influence is None:
            self._bound_influence = self.velocity_influence(mid)
        m = self._bound_influence
        v = (m.reshape(-1, m.shape[2]) @ gamma).reshape((3, m.shape[1]) + gamma.shape[1:])
        return np.moveaxis(v, 0, 1)

    def _cored_bound_velocity(self, mid, gamma) -> np.ndarray:
        """:meth:`bound_velocity` with AVL's cores: the influence matrix, its cross-surface blocks
        cored, built once and kept."""
        if self._core_bound is None:
            self._core_bound = self.velocity_influence(mid)
            for rows, cols, block in self._cored_blocks(mid):
                self._core_bound[:, rows[:, None], cols[None, :]] = block
        m = self._core_bound
        v = (m.reshape(-1, m.shape[2]) @ gamma).reshape((3, m.shape[1]) + gamma.shape[1:])
        return np.moveaxis(v, 0, 1)

    def induced_velocity(self, points_m, gamma) -> np.ndarray:
        """Velocity (m/s) induced at ``points_m`` by ring circulations ``gamma`` (n,) or (n, k).

        Returns (m, 3) or (m, 3, k). The images are included; a point lying on a
        filament gets no velocity from that filament.
        """
        lat = self.lattice
        gamma = np.asarray(gamma, dtype=float)
        g2 = gamma.reshape(len(gamma), -1)
        per = lat.n_chord * lat.n_span
        points_m = np.asarray(points_m, dtype=float)
        weighted = []
        for system in self._systems:
            off = system.offset
            g = system.sign * g2[off:off + per].reshape(lat.n_chord, lat.n_span, -1)
            weighted.append(influence.weighted_filaments(system, influence.filament_strengths(g, system.horseshoe)))

        def block(sl):
            p = points_m[sl]
            w = 0.0
            for system, wf in zip(self._systems, weighted):
                w = w + influence.system_induced_sums(p, system, self.core_m, wf, kernel=self.kernel.factors,
                                                      rows=self._rows)
            return np.cross((p - self._origin_m)[:, :, None], w[:, 0], axis=1) + w[:, 1]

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
        return self.factors.solve(rhs)
