"""Polyharmonic RBF interpolation systems solved once per point set (docs/sweeps.md, "Sweeps that scale").

An interpolant ``s(u) = sum_j w_j phi(|u - c_j|) + sum_k a_k prod_i ((u_i -
shift_i) / scale_i) ** e_ki`` of the values ``R`` at the points ``U`` solves

    [ K   P ] [w]   [R]
    [ P^T 0 ] [a] = [0],     K_ij = phi(|u_i - u_j|),  P_jk = monomial k at u_j,

SciPy ``RBFInterpolator``'s system and parametrisation (``epsilon = 1``,
``shift``/``scale`` the centre and half-width of the points' box, monomials in
``combinations_with_replacement`` order), so the stored part is the one the
reader's ``rbf`` form evaluates. The LU factorization of the matrix depends on
the points and the kernel only: cross-validation candidates that differ in
their right-hand side alone (the cubic RBF of the values and the cubic RBFs of
the residuals of the degree-2, -3 and -4 trends, on the same training fold)
share it through ``cache``. Why per fold and not the closed form of Rippa
(1999, "An algorithm for selecting a good value for the parameter c in radial
basis function interpolation", Adv. Comput. Math. 11) generalised to k folds
by the diagonal blocks of the inverse: those blocks need ``A^-1`` applied to
all ``n`` unit vectors, ``2 n^3`` flops after the ``2/3 n^3`` of the LU, while
five LUs of ``0.8 n`` points cost ``1.7 n^3`` -- the closed form pays only
for leave-one-out.
"""

from __future__ import annotations

import hashlib
from itertools import combinations_with_replacement

import numpy as np
from scipy.linalg import lu_factor, lu_solve
from scipy.spatial.distance import cdist


# The kernels overwrite their argument (a distance matrix made for them): each n^2
# temporary is a fresh mapping the kernel page-faults in (30 ms per 50 MB here),
# so the factorizations and evaluations make one matrix where they made two to
# four. In place the ufuncs give the same bits.
def _thin_plate(r: np.ndarray) -> np.ndarray:
    square = r * r
    np.log(r, out=r, where=r > 0)  # zero distances stay 0: r^2 log r -> 0
    r *= square                    # (r * r) * log(r), the product of the same two factors
    return r


def _cubic(r: np.ndarray) -> np.ndarray:
    return np.power(r, 3, out=r)


def _quintic(r: np.ndarray) -> np.ndarray:
    return np.negative(np.power(r, 5, out=r), out=r)


#: kernel -> (phi, degree of the polynomial tail): SciPy's defaults for the polyharmonic kernels.
#: ``phi(r)`` overwrites ``r``.
KERNELS = {"thin_plate_spline": (_thin_plate, 1), "cubic": (_cubic, 1), "quintic": (_quintic, 2)}
#: Rows of the kernel matrix made per pass (1 MB at 2,000 points). ``cdist`` works pair by pair
#: and ``phi`` element by element, so the entries are the same bits whatever the blocks.
KERNEL_BLOCK_ROWS = 64


def _kernel_rows(phi, U: np.ndarray, centers: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``phi(cdist(U, centers))`` into ``out`` (a new array by default), :data:`KERNEL_BLOCK_ROWS`
    rows at a time: each block's distances and kernel stay in cache, one pass over ``out`` instead
    of three over memory."""
    out = np.empty((U.shape[0], centers.shape[0])) if out is None else out
    for s in range(0, U.shape[0], KERNEL_BLOCK_ROWS):
        out[s:s + KERNEL_BLOCK_ROWS] = phi(cdist(U[s:s + KERNEL_BLOCK_ROWS], centers))
    return out


def monomial_powers(n_inputs: int, degree: int) -> np.ndarray:
    """Exponents of all monomials up to ``degree``, SciPy ``RBFInterpolator``'s order."""
    rows = []
    for deg in range(degree + 1):
        for combo in combinations_with_replacement(range(n_inputs), deg):
            row = np.zeros(n_inputs, dtype=np.int64)
            for i in combo:
                row[i] += 1
            rows.append(row)
    return np.array(rows, dtype=np.int64).reshape(-1, n_inputs)


class SharedRBF:
    """The interpolant of ``R`` (points x outputs) at ``U`` (points x inputs, scaled).

    ``cache`` (a dict) maps ``(kernel, points)`` to the LU factorization, so a
    second call with the same points solves only. Raises
    ``numpy.linalg.LinAlgError`` for a singular system (coincident points, a
    tail the points cannot determine).
    """

    def __init__(self, U: np.ndarray, R: np.ndarray, kernel: str, cache: dict | None = None):
        self.centers, self.kernel = np.ascontiguousarray(U, dtype=float), kernel
        phi, degree = KERNELS[kernel]
        self.powers = monomial_powers(U.shape[1], degree)
        key = (kernel, U.shape, hashlib.sha256(self.centers.tobytes()).hexdigest())
        entry = cache.get(key) if cache is not None else None
        if entry is None:
            entry = self._factor(phi)
            if cache is not None:
                cache[key] = entry
        factors, self.shift, self.scale = entry
        p = U.shape[0]
        rhs = np.zeros((p + self.powers.shape[0], R.shape[1]))
        rhs[:p] = R
        self.coeffs = lu_solve(factors, rhs, check_finite=False)

    def _factor(self, phi):
        U, p, t = self.centers, self.centers.shape[0], self.powers.shape[0]
        lo, hi = U.min(axis=0), U.max(axis=0)
        shift, scale = (hi + lo) / 2, (hi - lo) / 2
        scale = np.where(scale == 0.0, 1.0, scale)
        # The matrix is symmetric, so it is built in Fortran order and LAPACK factors it where
        # it lies: a C-ordered matrix is first copied by f2py (at 2,000 points a fresh 32 MB:
        # 0.03 s of a fold's 0.19 s in a build, 0.09 s where the kernel compacts huge pages for
        # it). The kernel block is made in cache-sized column blocks: one pass over the matrix
        # instead of three.
        lhs = np.zeros((p + t, p + t), order="F")
        _kernel_rows(phi, U, U, out=lhs[:p, :p].T)
        lhs[:p, p:] = self._tail(U, shift, scale)
        lhs[p:, :p] = lhs[:p, p:].T
        lu, piv = lu_factor(lhs, overwrite_a=True, check_finite=False)
        if not np.all(np.isfinite(lu)) or np.min(np.abs(np.diag(lu))) == 0.0:
            raise np.linalg.LinAlgError(f"singular {self.kernel} RBF system of {p} points")
        return (lu, piv), shift, scale

    def _tail(self, U, shift, scale):
        V = (U - shift) / scale
        return np.prod(V[:, None, :] ** self.powers[None, :, :], axis=2)

    def __call__(self, U: np.ndarray, chunk: int = 4096) -> np.ndarray:
        phi = KERNELS[self.kernel][0]
        p = self.centers.shape[0]
        out = np.empty((U.shape[0], self.coeffs.shape[1]))
        for s in range(0, U.shape[0], chunk):  # bounded (chunk, centres) work arrays
            u = U[s:s + chunk]
            # One product per chunk, as before the kernel rows were made in blocks: the last bits
            # of a BLAS product may depend on its row count.
            out[s:s + chunk] = (_kernel_rows(phi, u, self.centers) @ self.coeffs[:p]
                                + self._tail(u, self.shift, self.scale) @ self.coeffs[p:])
        return out

    def to_dict(self) -> dict:
        """The fields of the reader's ``rbf`` form that depend on the fit."""
        p = self.centers.shape[0]
        return {"centers": self.centers.tolist(), "weights": self.coeffs[:p].tolist(),
                "tail_exponents": self.powers.tolist(), "tail_shift": self.shift.tolist(),
                "tail_scale": self.scale.tolist(), "tail_coefficients": self.coeffs[p:].tolist()}
