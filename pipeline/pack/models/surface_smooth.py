"""Reader of the smoothing parts of a surface and of every surface's prediction std (numpy only).

Part forms (values add like the other parts of ``surface.py``):

``gp``
    Gaussian-process posterior mean ``y_mean + y_scale * sum_j w_j a k(r_j)``,
    ``r_j = |(u - c_j) / l|`` in the scaled coordinates ``u = (x -
    input_offset) / input_scale``, ``k`` the Matérn 5/2 correlation
    ``(1 + sqrt5 r + 5 r^2 / 3) exp(-sqrt5 r)`` (Rasmussen & Williams,
    "Gaussian Processes for Machine Learning", 2006, eq. 2.25 and 4.17).
``varying``
    ``sum_t c_t(x_index) prod_{i != index} u_i ** e_ti`` with ``u = (x -
    input_offset) / input_scale`` and the coefficient curves ``c_t`` a 1-D
    :class:`numerics.TensorBSpline` over the index input (Hastie &
    Tibshirani, "Varying-coefficient models", 1993).

Standard-deviation forms (``std[output]`` of the document), the standard
deviation of a new observation at ``x``:

``constant``
    ``value``: the held-out RMSE of the surface's cross-validation (used for
    interpolants, which carry no noise model).
``polynomial``
    ``sqrt(f(u)^T C f(u) + noise_variance)``, ``f`` the monomials
    ``exponents`` of ``u = (x - input_offset) / input_scale``, ``C`` the
    least-squares coefficient covariance ``sigma^2 (F^T F)^-1``.
``varying``
    ``sqrt(a(x)^T C a(x) + sigma^2(x_index))``, ``a = B(x_index) (x) m(u)``
    (the B-spline basis ``basis`` times the monomials, basis-major),
    ``sigma^2`` interpolated linearly in its logarithm between
    ``noise_stations`` (``noise_variance``).
``gp``
    ``y_scale * sqrt(a + noise - |L^-1 k(x)|^2)``, ``L^-1`` the stored
    ``cholesky_inverse`` of the training kernel matrix (noise included),
    ``k(x)_j = a k(r_j)``.
``mean``
    The mean of the ``members``' standard deviations (the std of an
    equal-weight mean of models whose parts carry ``weight = 1 / members``;
    by Minkowski's inequality an upper bound whatever the members' error
    correlation).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .. import numerics

_SQRT5 = np.sqrt(5.0)
# Rows of points per chunk, so that (rows, centres) work arrays stay small.
_WORK_FLOATS = 1 << 21


def _matern52(r: np.ndarray) -> np.ndarray:
    s = _SQRT5 * r
    return (1.0 + s + s * s / 3.0) * np.exp(-s)


def _matern52_g(r: np.ndarray) -> np.ndarray:
    """``k'(r) / r``: finite at r = 0, where the gradient factor (u - c) vanishes too."""
    return -(5.0 / 3.0) * (1.0 + _SQRT5 * r) * np.exp(-_SQRT5 * r)


def _monomials(u: np.ndarray, exponents: np.ndarray) -> np.ndarray:
    out = np.ones((u.shape[0], exponents.shape[0]))
    for i in range(u.shape[1]):
        if exponents[:, i].any():
            out = out * u[:, i, None] ** exponents[None, :, i]
    return out


def _monomial_derivatives(u: np.ndarray, exponents: np.ndarray) -> np.ndarray:
    """(n, T, d): d/du_j of every monomial (e = 0 gives 0, no negative powers)."""
    n, d = u.shape
    out = np.empty((n, exponents.shape[0], d))
    for j in range(d):
        e = exponents[:, j]
        lower = exponents.copy()
        lower[:, j] = np.maximum(e - 1, 0)
        out[:, :, j] = e[None, :] * _monomials(u, lower)
    return out


class _GPKernel:
    """What the GP part and the GP std share: scaling, centres, Matérn 5/2 correlations."""

    def __init__(self, doc: Mapping, n_inputs: int):
        if doc.get("kernel") != "matern52":
            raise ValueError(f"surface: unknown GP kernel {doc.get('kernel')!r}")
        self.offset = np.asarray(doc["input_offset"], dtype=float)
        self.scale = np.asarray(doc["input_scale"], dtype=float)
        self.length = np.asarray(doc["length_scale"], dtype=float) * np.ones(n_inputs)
        self.centers = np.asarray(doc["centers"], dtype=float).reshape(-1, n_inputs)
        self.amplitude = float(doc["amplitude"])
        self.noise = float(doc["noise"])
        self.y_mean, self.y_scale = float(doc["y_mean"]), float(doc["y_scale"])
        self.chunk = max(1, _WORK_FLOATS // (4 * self.centers.shape[0]))

    def distances(self, points: np.ndarray):
        """``(u - c) / l`` summed to r, shape (points, centres), and the scaled differences."""
        u = (points - self.offset) / self.scale / self.length
        c = self.centers / self.length
        diff = u[:, None, :] - c[None, :, :]
        return np.sqrt(np.einsum("pcd,pcd->pc", diff, diff)), diff


class _GPPart:
    form = "gp"

    def __init__(self, doc: Mapping, n_inputs: int):
        if len(doc["outputs"]) != 1:
            raise ValueError("surface: a gp part covers one output")
        self.k = _GPKernel(doc, n_inputs)
        self.weights = np.asarray(doc["weights"], dtype=float).reshape(-1)

    def evaluate(self, points: np.ndarray, gradient: bool):
        k = self.k
        n, d = points.shape
        values = np.empty((n, 1))
        jac = np.empty((n, 1, d)) if gradient else None
        for s in range(0, n, k.chunk):
            sl = slice(s, min(s + k.chunk, n))
            r, diff = k.distances(points[sl])
            values[sl, 0] = k.y_mean + k.y_scale * k.amplitude * (_matern52(r) @ self.weights)
            if gradient:
                g = _matern52_g(r) * self.weights[None, :]  # (p, c)
                du = np.einsum("pc,pcd->pd", g, diff) / k.length  # d/du of sum w k(r)
                jac[sl, 0] = k.y_scale * k.amplitude * du / k.scale
        return values, jac


class _VaryingBasis:
    """The coefficient-curve spline over the index input and the design monomials."""

    def __init__(self, doc: Mapping, n_inputs: int, spline_key: str):
        self.index = int(doc["index"])
        self.offset = np.asarray(doc["input_offset"], dtype=float)
        self.scale = np.asarray(doc["input_scale"], dtype=float)
        self.exponents = np.asarray(doc["exponents"], dtype=np.int64).reshape(-1, n_inputs)
        self.spline = numerics.TensorBSpline.from_dict(doc[spline_key])

    def parts(self, points: np.ndarray, gradient: bool):
        u = (points - self.offset) / self.scale
        t = points[:, self.index:self.index + 1]
        if gradient:
            curves, dcurves = self.spline.evaluate(t, gradient=True)
            return curves, dcurves[:, :, 0], _monomials(u, self.exponents), \
                _monomial_derivatives(u, self.exponents)
        return self.spline.evaluate(t), None, _monomials(u, self.exponents), None


class _VaryingPart:
    form = "varying"

    def __init__(self, doc: Mapping, n_inputs: int):
        self.b = _VaryingBasis(doc, n_inputs, "spline")
        self.m = len(doc["outputs"])
        self.n_terms = self.b.exponents.shape[0]

    def evaluate(self, points: np.ndarray, gradient: bool):
        n, d = points.shape
        curves, dcurves, mono, dmono = self.b.parts(points, gradient)
        c = curves.reshape(n, self.n_terms, self.m)
        values = np.einsum("ntm,nt->nm", c, mono)
        if not gradient:
            return values, None
        jac = np.einsum("ntm,ntd->nmd", c, dmono) / self.b.scale
        jac[:, :, self.b.index] = np.einsum("ntm,nt->nm", dcurves.reshape(n, self.n_terms, self.m), mono)
        return values, jac


PARTS = {cls.form: cls for cls in (_GPPart, _VaryingPart)}


# --------------------------------------------------------------------------- #
# Standard deviations: std(points (n, d)) -> (n,)
# --------------------------------------------------------------------------- #
class _ConstantStd:
    def __init__(self, doc: Mapping, n_inputs: int):
        self.value = float(doc["value"])

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return np.full(points.shape[0], self.value)


class _PolynomialStd:
    def __init__(self, doc: Mapping, n_inputs: int):
        self.offset = np.asarray(doc["input_offset"], dtype=float)
        self.scale = np.asarray(doc["input_scale"], dtype=float)
        self.exponents = np.asarray(doc["exponents"], dtype=np.int64).reshape(-1, n_inputs)
        t = self.exponents.shape[0]
        self.covariance = np.asarray(doc["covariance"], dtype=float).reshape(t, t)
        self.noise_variance = float(doc["noise_variance"])

    def __call__(self, points: np.ndarray) -> np.ndarray:
        f = _monomials((points - self.offset) / self.scale, self.exponents)
        var = np.einsum("ni,ij,nj->n", f, self.covariance, f) + self.noise_variance
        return np.sqrt(np.maximum(var, 0.0))


class _VaryingStd:
    def __init__(self, doc: Mapping, n_inputs: int):
        self.b = _VaryingBasis(doc, n_inputs, "basis")
        k = self.b.spline.n_outputs * self.b.exponents.shape[0]
        self.covariance = np.asarray(doc["covariance"], dtype=float).reshape(k, k)
        self.stations = np.asarray(doc["noise_stations"], dtype=float)
        self.log_noise = np.log(np.asarray(doc["noise_variance"], dtype=float))

    def __call__(self, points: np.ndarray) -> np.ndarray:
        basis, _, mono, _ = self.b.parts(points, False)
        a = (basis[:, :, None] * mono[:, None, :]).reshape(points.shape[0], -1)
        t = points[:, self.b.index]
        noise = np.exp(np.interp(t, self.stations, self.log_noise))
        return np.sqrt(np.maximum(np.einsum("ni,ij,nj->n", a, self.covariance, a) + noise, 0.0))


class _GPStd:
    def __init__(self, doc: Mapping, n_inputs: int):
        self.k = _GPKernel(doc, n_inputs)
        n = self.k.centers.shape[0]
        self.l_inv = np.asarray(doc["cholesky_inverse"], dtype=float).reshape(n, n)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        k = self.k
        out = np.empty(points.shape[0])
        for s in range(0, points.shape[0], k.chunk):
            sl = slice(s, min(s + k.chunk, points.shape[0]))
            r, _ = k.distances(points[sl])
            v = (k.amplitude * _matern52(r)) @ self.l_inv.T
            var = k.amplitude + k.noise - np.einsum("pc,pc->p", v, v)
            out[sl] = k.y_scale * np.sqrt(np.maximum(var, 0.0))
        return out


class _MeanStd:
    def __init__(self, doc: Mapping, n_inputs: int):
        self.members = [std_evaluator(m, n_inputs) for m in doc["members"]]

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return sum(m(points) for m in self.members) / len(self.members)


STDS = {"constant": _ConstantStd, "polynomial": _PolynomialStd, "varying": _VaryingStd, "gp": _GPStd,
        "mean": _MeanStd}


def std_evaluator(doc: Mapping, n_inputs: int):
    """The callable ``points (n, d) -> std (n,)`` of one output's ``std`` document."""
    form = doc.get("form")
    if form not in STDS:
        raise ValueError(f"surface: unknown std form {form!r}")
    return STDS[form](doc, n_inputs)


# The design of sweeps (pipeline/design/surface.py) builds posterior covariances from the same pieces.
GPKernel, VaryingBasis, matern52, monomials = _GPKernel, _VaryingBasis, _matern52, _monomials
