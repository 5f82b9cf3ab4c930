"""The ``rbf`` part of a surface (numpy only): SciPy ``RBFInterpolator``'s kernels and polynomial tail.

``phi(eps |u - c|)`` summed over the centres ``c`` with the stored weights,
plus a polynomial tail in ``(u - tail_shift) / tail_scale``, ``u = (x -
input_offset) / input_scale`` (the parametrisation of
``scipy.interpolate.RBFInterpolator``). Both the global ``rbf`` part of
:mod:`.surface` and the local interpolants of :mod:`.surface_local` are
this class, so the two forms share one implementation.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

# Work arrays per evaluation chunk are bounded to about this many floats (the polynomial part's
# terms, the tensor part's gathers and cells: surface.py, surface_tensor.py), whatever the number of
# points; the RBF part's own chunks are bounded by CACHE_FLOATS below.
WORK_FLOATS = 1 << 21
#: Floats of one (points, centres) array of an RBF chunk: 1 MiB, so that the distance passes stay in
#: cache (measured on the 2,250-centre bench surface with the differences: 58-point chunks 2.5 times
#: the speed of 233-point ones for values, 1.5 times for the Jacobian; with the squared distances of
#: one product, chunks of 13 to 209 points are within 20 %: docs/sweeps.md, "Evaluation speed").
CACHE_FLOATS = 1 << 17


# --------------------------------------------------------------------------- #
# Kernels: phi(r) and g(r) = phi'(r) / r, with r already multiplied by epsilon.
# g is what the gradient needs: d phi(eps |u - c|) / du = eps**2 g(r) (u - c).
# Where phi'(r) / r is singular at r = 0 (linear, thin plate) the factor
# (u - c) is zero, so g(0) is set to 0 (the one-sided limit of the product).
# --------------------------------------------------------------------------- #
def _safe_log(r: np.ndarray) -> np.ndarray:
    return np.log(np.where(r > 0, r, 1.0))


_KERNELS = {
    "linear": (lambda r: -r,
               lambda r: -np.divide(1.0, r, out=np.zeros_like(r), where=r > 0)),
    "thin_plate_spline": (lambda r: np.where(r > 0, r * r * _safe_log(r), 0.0),
                          lambda r: np.where(r > 0, 2.0 * _safe_log(r) + 1.0, 0.0)),
    "cubic": (lambda r: r ** 3, lambda r: 3.0 * r),
    "quintic": (lambda r: -r ** 5, lambda r: -5.0 * r ** 3),
    "multiquadric": (lambda r: -np.sqrt(r * r + 1.0), lambda r: -1.0 / np.sqrt(r * r + 1.0)),
    "inverse_multiquadric": (lambda r: 1.0 / np.sqrt(r * r + 1.0),
                             lambda r: -(r * r + 1.0) ** -1.5),
    "inverse_quadratic": (lambda r: 1.0 / (r * r + 1.0), lambda r: -2.0 / (r * r + 1.0) ** 2),
    "gaussian": (lambda r: np.exp(-r * r), lambda r: -2.0 * np.exp(-r * r)),
}

# --------------------------------------------------------------------------- #
# The same kernels as functions of s = r**2 and its root r = sqrt(s) (formed once per chunk, and
# only for the kernels that use it), for the distances from one matrix product:
# |a - c|^2 = |a|^2 + |c|^2 - 2 a.c (RBFPart._squared_distances). Its rounding is
# ~1e-16 (|a|^2 + |c|^2) in s, so s can be ~1e-16 where r = 0: harmless for every kernel smooth
# in s at 0 (r**3 errs by 1e-24), not for linear's -r (1e-8), which keeps the differences.
# --------------------------------------------------------------------------- #
def _tps_phi(s, _):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(s > 0, 0.5 * s * np.log(s), 0.0)


def _tps_g(s, _):
    with np.errstate(divide="ignore"):
        return np.where(s > 0, np.log(s) + 1.0, 0.0)


_KERNELS_OF_SQUARES = {  # name: (phi(s, r), g(s, r), whether they use r)
    "thin_plate_spline": (_tps_phi, _tps_g, False),
    "cubic": (lambda s, r: s * r, lambda s, r: 3.0 * r, True),
    "quintic": (lambda s, r: -(s * s) * r, lambda s, r: -5.0 * s * r, True),
    "multiquadric": (lambda s, _: -np.sqrt(s + 1.0), lambda s, _: -1.0 / np.sqrt(s + 1.0), False),
    "inverse_multiquadric": (lambda s, _: 1.0 / np.sqrt(s + 1.0), lambda s, _: -(s + 1.0) ** -1.5, False),
    "inverse_quadratic": (lambda s, _: 1.0 / (s + 1.0), lambda s, _: -2.0 / (s + 1.0) ** 2, False),
    "gaussian": (lambda s, _: np.exp(-s), lambda s, _: -2.0 * np.exp(-s), False),
}


def monomials(u: np.ndarray, exponents: np.ndarray, gradient: bool):
    """Monomials ``prod_i u_i ** e_ki`` at ``u`` (n, d): values (n, T), derivatives (n, T, d).

    Powers are built by repeated multiplication from a table of ``u ** p`` so
    that the derivative ``e u ** (e - 1)`` needs no negative powers at u = 0.
    """
    n, d = u.shape
    t = exponents.shape[0]
    top = int(exponents.max()) if exponents.size else 0
    powers = np.ones((top + 1, n, d))
    for p in range(1, top + 1):
        powers[p] = powers[p - 1] * u
    # factors[i] : (n, T) = u_i ** e_ki
    factors = [powers[exponents[:, i], :, i].T for i in range(d)]
    values = np.ones((n, t))
    for f in factors:
        values = values * f
    if not gradient:
        return values, None
    deriv = np.empty((n, t, d))
    for j in range(d):
        e = exponents[:, j]
        dj = e[None, :] * powers[np.maximum(e - 1, 0), :, j].T  # e = 0 gives 0
        prod = dj
        for i in range(d):
            if i != j:
                prod = prod * factors[i]
        deriv[:, :, j] = prod
    return values, deriv



class RBFPart:
    form = "rbf"

    def __init__(self, doc: Mapping, n_inputs: int):
        self.kernel = str(doc["kernel"])
        if self.kernel not in _KERNELS:
            raise ValueError(f"surface: unknown RBF kernel {self.kernel!r}")
        self.phi, self.g = _KERNELS[self.kernel]
        self.epsilon = float(doc["epsilon"])
        self.offset = np.asarray(doc["input_offset"], dtype=float)
        self.scale = np.asarray(doc["input_scale"], dtype=float)
        self.centers = np.asarray(doc["centers"], dtype=float).reshape(-1, n_inputs)
        m = len(doc["outputs"])
        self.weights = np.asarray(doc["weights"], dtype=float).reshape(self.centers.shape[0], m)
        self.tail_exponents = np.asarray(doc["tail_exponents"], dtype=np.int64).reshape(-1, n_inputs)
        self.tail_shift = np.asarray(doc["tail_shift"], dtype=float)
        self.tail_scale = np.asarray(doc["tail_scale"], dtype=float)
        self.tail_coefficients = np.asarray(doc["tail_coefficients"], dtype=float).reshape(
            self.tail_exponents.shape[0], m)
        # Distances are taken between eps * u and eps * c, as SciPy does, so the
        # two evaluations agree to rounding.
        self.centers_eps = self.centers * self.epsilon
        # For the gradient: sum_c g (eps u - eps c) w = eps u (G @ W) - G @ (eps c * W).
        self.centers_weights = (self.centers_eps[:, :, None] * self.weights[:, None, :]).reshape(
            self.centers.shape[0], -1)
        # Work arrays are (chunk, centres), a few of them at a time, sized to stay in cache.
        self.chunk = max(1, CACHE_FLOATS // self.centers.shape[0])
        # Squared distances as one product [a, |a|^2, 1] @ [-2 c; 1; |c|^2]^T (a = eps u), instead of
        # 3 d passes over the (chunk, centres) arrays: for the kernels smooth in r**2 at 0.
        squares = _KERNELS_OF_SQUARES.get(self.kernel)
        self.phi_s, self.g_s, self.root = squares if squares else (None, None, False)
        c = self.centers_eps
        self._gram = (np.vstack([-2.0 * c.T, np.ones((1, c.shape[0])), np.einsum("cd,cd->c", c, c)[None, :]])
                      if squares else None)

    def _distances(self, u_eps: np.ndarray) -> np.ndarray:
        """``|eps u - eps c|`` for every point and centre, shape (points, centres).

        Summed one input at a time over 2-D arrays, in input order, as SciPy
        sums its squared differences: no (points, centres, inputs) temporary.
        """
        r2 = np.zeros((u_eps.shape[0], self.centers_eps.shape[0]))
        t = np.empty_like(r2)  # one buffer for every input's squared differences
        for k in range(u_eps.shape[1]):
            np.subtract(u_eps[:, k, None], self.centers_eps[None, :, k], out=t)
            t *= t
            r2 += t
        return np.sqrt(r2, out=r2)

    def _squared_distances(self, u_eps: np.ndarray) -> np.ndarray:
        """``|eps u - eps c|^2`` from one matrix product (``_gram``), clipped at 0, (points, centres)."""
        a = np.empty((u_eps.shape[0], u_eps.shape[1] + 2))
        a[:, :-2] = u_eps
        a[:, -2] = np.einsum("nd,nd->n", u_eps, u_eps)
        a[:, -1] = 1.0
        s = a @ self._gram
        return np.maximum(s, 0.0, out=s)

    def evaluate(self, points: np.ndarray, gradient: bool):
        n, d = points.shape
        m = self.weights.shape[1]
        values = np.empty((n, m))
        jac = np.empty((n, m, d)) if gradient else None
        for s in range(0, n, self.chunk):
            sl = slice(s, min(s + self.chunk, n))
            u = (points[sl] - self.offset) / self.scale
            u_eps = u * self.epsilon
            if self._gram is None:
                r = self._distances(u_eps)
                phi, g = self.phi(r), (lambda: self.g(r))
            else:
                sq = self._squared_distances(u_eps)
                r = np.sqrt(sq) if self.root else None
                phi, g = self.phi_s(sq, r), (lambda: self.g_s(sq, r))
            uh = (u - self.tail_shift) / self.tail_scale
            mono, dmono = monomials(uh, self.tail_exponents, gradient)
            values[sl] = phi @ self.weights + mono @ self.tail_coefficients
            if gradient:
                # d/du of the kernel sum, then chain rule through u = (x - offset) / scale.
                gk = g()  # (chunk, centres)
                gw = gk @ self.weights  # (chunk, m)
                gcw = (gk @ self.centers_weights).reshape(-1, d, m)
                du = self.epsilon * (u_eps[:, None, :] * gw[:, :, None] - gcw.transpose(0, 2, 1))
                du += np.einsum("ctd,tm->cmd", dmono / self.tail_scale, self.tail_coefficients)
                jac[sl] = du / self.scale
        return values, jac
