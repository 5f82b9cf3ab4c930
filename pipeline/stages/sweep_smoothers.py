"""Smoothing estimators with a prediction standard deviation (docs/sweeps.md).

Two families for sweeps whose points scatter (measured data):

* :class:`GPSurface` -- Gaussian-process regression with a fitted noise
  term (scikit-learn ``GaussianProcessRegressor``, an anisotropic Matérn 5/2
  kernel plus ``WhiteKernel``; C. E. Rasmussen, C. K. I. Williams, "Gaussian
  Processes for Machine Learning", MIT Press 2006, eq. 2.25-2.26 and 4.17).
* :class:`VaryingCoefficientSurface` -- for rows grouped by design with one
  within-design variable ``t`` (the Froude number of a hull series): a
  polynomial in the design inputs whose coefficients are cubic B-splines in
  ``t``, ``y = sum_k B_k(t) sum_j c_kj m_j(u)``, fitted by ridge regression
  per station of ``t``, noise variance per station. It is the form of the
  published DSYHS regressions, one polynomial in the hull parameters per
  Froude number with coefficients that vary smoothly with it (J. Gerritsma,
  R. Onnink, A. Versluis, "Geometry, resistance and stability of the Delft
  Systematic Yacht Hull Series", Int. Shipbuilding Progress 28, 1981; J. A.
  Keuning, U. B. Sonnenberg, "Approximation of the hydrodynamic forces on a
  sailing yacht based on the Delft Systematic Yacht Hull Series", 1998,
  eq. 3), with T. Hastie, R. Tibshirani, "Varying-coefficient models",
  JRSS B 55 (1993) as the statistical model and P. H. C. Eilers, B. D. Marx,
  "Flexible smoothing with B-splines and penalties", Stat. Sci. 11 (1996)
  for the difference penalty.

Both follow the estimators' interface of :mod:`sweep_estimators` and add
``to_std(outputs)``: the stored form from which the numpy reader evaluates the
prediction standard deviation of a new measurement (model uncertainty plus
noise).
"""

from __future__ import annotations

import warnings
from typing import Sequence

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline

from ..pack import numerics
from .sweep_estimators import unit_box

#: Largest sweep the GP is tried on: its fit is O(n^3) per optimizer step and
#: its stored inverse Cholesky factor n^2 numbers (2,500 points: 50 MB).
GP_MAX_POINTS = 800
#: Ridge penalties (non-constant design terms, inputs mapped to [-1, 1]) tried
#: per station; chosen by leave-one-design-out CV inside
#: :meth:`VaryingCoefficientSurface.fit`.
VARYING_RIDGE = (1e-3, 1e-2, 1e-1, 1.0, 10.0)
#: Degrees of the design polynomial tried.
VARYING_DEGREES = (1, 2)


def matern52(r: np.ndarray) -> np.ndarray:
    """Matérn 5/2 correlation ``(1 + sqrt5 r + 5 r^2 / 3) exp(-sqrt5 r)`` (Rasmussen & Williams eq. 4.17)."""
    s = np.sqrt(5.0) * r
    return (1.0 + s + s * s / 3.0) * np.exp(-s)


class GPSurface:
    """Gaussian-process regression with a fitted white-noise term, one GP per output.

    Inputs are scaled to the data's box, ``u = (x - offset) / scale``; the
    kernel is ``a * Matern52(|u - u'| / l) + noise * delta`` with one length
    scale per input (anisotropic), hyper-parameters by maximum marginal
    likelihood from the initial guess (L-BFGS-B, no random restarts, so the
    fit is deterministic). Outputs are normalized (``normalize_y``).

    Parameters
    ----------
    input_offset, input_scale : array_like, optional
        The box; default from ``X``.
    """

    family = "gp"

    def __init__(self, input_offset=None, input_scale=None):
        self.input_offset = input_offset
        self.input_scale = input_scale

    def fit(self, X: np.ndarray, Y: np.ndarray) -> "GPSurface":
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

        X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
        self.offset_, self.scale_ = unit_box(X, self.input_offset, self.input_scale)
        U = (X - self.offset_) / self.scale_
        d = X.shape[1]
        self.models_ = []
        for j in range(Y.shape[1]):
            kernel = (ConstantKernel(1.0, (1e-3, 1e3)) * Matern(np.ones(d), (1e-2, 1e3), nu=2.5)
                      + WhiteKernel(1e-2, (1e-10, 1e1)))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                gp = GaussianProcessRegressor(kernel, normalize_y=True, random_state=0).fit(U, Y[:, j])
            self.models_.append(gp)
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        U = (np.asarray(X, dtype=float) - self.offset_) / self.scale_
        return np.column_stack([gp.predict(U) for gp in self.models_])

    def predict_std(self, X: np.ndarray) -> np.ndarray:
        """Predictive standard deviation of a new observation (noise included), ``(n, m)``."""
        U = (np.asarray(X, dtype=float) - self.offset_) / self.scale_
        return np.column_stack([gp.predict(U, return_std=True)[1] for gp in self.models_])

    def _stored(self, gp) -> dict:
        k = gp.kernel_
        return {"amplitude": float(k.k1.k1.constant_value),
                "length_scale": np.atleast_1d(k.k1.k2.length_scale).astype(float).tolist(),
                "noise": float(k.k2.noise_level),
                "y_mean": float(np.atleast_1d(gp._y_train_mean)[0]),
                "y_scale": float(np.atleast_1d(gp._y_train_std)[0])}

    def to_parts(self, outputs: Sequence[str]) -> list:
        parts = []
        for o, gp in zip(outputs, self.models_):
            parts.append({"form": "gp", "outputs": [o], "kernel": "matern52",
                          "input_offset": self.offset_.tolist(), "input_scale": self.scale_.tolist(),
                          "centers": gp.X_train_.tolist(), "weights": np.asarray(gp.alpha_).ravel().tolist(),
                          **self._stored(gp)})
        return parts

    def to_std(self, outputs: Sequence[str]) -> dict:
        """Per output: the GP's predictive variance, ``y_scale^2 (a + noise - |L^-1 k(x)|^2)``."""
        out = {}
        for o, gp in zip(outputs, self.models_):
            l_inv = np.linalg.inv(gp.L_)  # lower triangular; the reader needs matrix products only
            out[o] = {"form": "gp", "kernel": "matern52", "input_offset": self.offset_.tolist(),
                      "input_scale": self.scale_.tolist(), "centers": gp.X_train_.tolist(),
                      "cholesky_inverse": l_inv.tolist(), **self._stored(gp)}
        return out


def design_key(X: np.ndarray, group_columns: Sequence[int]) -> np.ndarray:
    """Group label of every row: the rank of its design (the values of ``group_columns``)."""
    _, labels = np.unique(X[:, list(group_columns)], axis=0, return_inverse=True)
    return labels.ravel()


class VaryingCoefficientSurface:
    """Polynomial in the design inputs with coefficients smooth in the within-design input.

    ``y(x) = sum_k B_k(t) sum_j c_kj m_j(u)``: ``t = x[index]``, ``B_k`` the
    interpolating cubic B-spline basis on the stations of ``t`` (not-a-knot),
    ``m_j`` the monomials up to ``degree`` of the design inputs mapped to
    ``[-1, 1]``. At each station of ``t`` the design polynomial is fitted by
    ridge regression (non-constant terms penalized, the ridge of least
    leave-one-design-out error over all stations from :data:`VARYING_RIDGE`): the
    published series regressions, one polynomial per Froude number. The
    coefficient curves ``c_j(t)`` are the not-a-knot cubic interpolants of
    the stations' coefficients, a linear map ``Q`` (B-spline coefficients =
    ``Q`` @ station values), so the surface is C2 in ``t``.

    Prediction variance of a new observation: ``a(x)^T C a(x) + s^2(t)``,
    ``a = B(t) (x) m(u)``, ``C = sum_s (Q e_s)(Q e_s)^T (x) C_s`` with ``C_s =
    s_s^2 (F_s^T F_s + ridge R)^-1`` (the ridge read as a Gaussian prior) and
    ``s_s^2`` the station's residual variance over ``n_s - trace(H_s)``,
    interpolated log-linearly between stations.

    Parameters
    ----------
    index : int
        Column of the within-design input ``t``.
    degree : int
        Degree of the design polynomial.
    lower, upper : array_like, optional
        The data's box (default from ``X``).
    stations : array_like, optional
        Stations of ``t`` (default the unique values of ``X[:, index]``).
    """

    family = "varying"

    def __init__(self, index: int, degree: int = 1, lower=None, upper=None, stations=None):
        self.index = index
        self.degree = degree
        self.lower = lower
        self.upper = upper
        self.stations = stations

    # -------------------------------------------------------------- design
    def _terms(self, d: int) -> np.ndarray:
        from sklearn.preprocessing import PolynomialFeatures
        powers = PolynomialFeatures(self.degree).fit(np.zeros((1, d - 1))).powers_
        return np.insert(powers, self.index, 0, axis=1)  # t enters through B_k only

    def _design(self, X: np.ndarray) -> np.ndarray:
        """Rows ``a(x) = B(t) (x) m(u)``, basis-major (the reader's order)."""
        t = np.clip(X[:, self.index], self.knots_[0], self.knots_[-1])
        basis = BSpline.design_matrix(t, self.knots_, 3).toarray()
        mono = self._monomials(X)
        return (basis[:, :, None] * mono[:, None, :]).reshape(X.shape[0], -1)

    def _ridge(self, F, y, station_of, groups) -> float:
        """The ridge of least leave-one-design-out squared error, summed over all stations.

        One ridge for the whole output: chosen per station from 17-18 designs
        the choice scattered (held-out RMSE 0.85 against 0.72 on the DSYHS).
        """
        R = np.diag((self.exponents_.sum(axis=1) > 0).astype(float))
        err = np.zeros(len(VARYING_RIDGE))
        for s in range(self.stations_.size):
            rows = station_of == s
            Fs, ys, gs = F[rows], y[rows], groups[rows]
            for g in np.unique(gs):
                test = gs == g
                G, b = Fs[~test].T @ Fs[~test], Fs[~test].T @ ys[~test]
                for r, ridge in enumerate(VARYING_RIDGE):
                    err[r] += float(np.sum((Fs[test] @ np.linalg.solve(G + ridge * R, b) - ys[test]) ** 2))
        return VARYING_RIDGE[int(np.argmin(err))]  # first of equals: a fixed order

    def _station_fit(self, F: np.ndarray, y: np.ndarray, ridge: float):
        """Ridge fit of one station: coefficients, their covariance and the noise variance.

        The noise variance is the residual sum of squares over ``n -
        trace(H)``; the covariance ``s^2 (F^T F + ridge R)^-1`` reads the
        ridge as a Gaussian prior.
        """
        R = np.diag((self.exponents_.sum(axis=1) > 0).astype(float))
        M_inv = np.linalg.inv(F.T @ F + ridge * R)
        c = M_inv @ (F.T @ y)
        edf = float(np.trace(F @ M_inv @ F.T))
        res = y - F @ c
        s2 = max(float(res @ res) / max(y.size - edf, 1.0), 1e-24 * max(float(np.abs(y).max()), 1e-300) ** 2)
        return c, s2 * M_inv, s2

    def fit(self, X: np.ndarray, Y: np.ndarray) -> "VaryingCoefficientSurface":
        X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
        n, d = X.shape
        lo = X.min(axis=0) if self.lower is None else np.asarray(self.lower, float)
        hi = X.max(axis=0) if self.upper is None else np.asarray(self.upper, float)
        self.offset_, self.half_ = (lo + hi) / 2, np.where(hi > lo, (hi - lo) / 2, 1.0)
        self.stations_ = np.unique(X[:, self.index]) if self.stations is None \
            else np.asarray(self.stations, float)
        S = self.stations_.size
        if S < 4:
            raise ValueError("a varying-coefficient surface needs at least 4 stations of its index input")
        station_of = np.searchsorted(self.stations_, X[:, self.index])
        if np.any(station_of >= S) or not np.array_equal(self.stations_[np.minimum(station_of, S - 1)],
                                                          X[:, self.index]):
            raise ValueError("points off the stations of the index input")
        self.exponents_ = self._terms(d)
        T = self.exponents_.shape[0]
        F = self._monomials(X)
        groups = design_key(X, [i for i in range(d) if i != self.index])
        # Coefficient curves: the cubic interpolant (not-a-knot) of the
        # stations' coefficients, a linear map Q from station values to
        # B-spline coefficients; covariances follow through the same map.
        spline = make_interp_spline(self.stations_, np.eye(S), k=3)
        self.knots_, Q = spline.t, spline.c  # (S basis, S stations)
        m = Y.shape[1]
        self.coef_ = np.empty((S * T, m))
        self.noise_variance_ = np.empty((S, m))
        self.covariance_, self.penalties_ = [], []
        for j in range(m):
            ridge = self._ridge(F, Y[:, j], station_of, groups)
            station_coef, station_cov = np.empty((S, T)), np.empty((S, T, T))
            for s in range(S):
                rows = station_of == s
                station_coef[s], station_cov[s], self.noise_variance_[s, j] = \
                    self._station_fit(F[rows], Y[rows, j], ridge)
            self.coef_[:, j] = (Q @ station_coef).ravel()
            # Cov(b_k, b_l) = sum_s Q_ks Q_ls Cov_s (stations are independent fits).
            cov = np.einsum("ks,ls,sab->kalb", Q, Q, station_cov).reshape(S * T, S * T)
            self.covariance_.append(cov)
            self.penalties_.append(ridge)
        return self

    def _monomials(self, X: np.ndarray) -> np.ndarray:
        u = (X - self.offset_) / self.half_
        mono = np.ones((X.shape[0], self.exponents_.shape[0]))
        for i in range(X.shape[1]):
            if i != self.index:
                mono = mono * u[:, i, None] ** self.exponents_[None, :, i]
        return mono

    def predict(self, X: np.ndarray) -> np.ndarray:
        return self._design(np.asarray(X, dtype=float)) @ self.coef_

    def predict_std(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        A = self._design(X)
        t = np.clip(X[:, self.index], self.stations_[0], self.stations_[-1])
        out = np.empty((X.shape[0], self.coef_.shape[1]))
        for j, cov in enumerate(self.covariance_):
            noise = np.exp(np.interp(t, self.stations_, np.log(self.noise_variance_[:, j])))
            out[:, j] = np.sqrt(np.einsum("ij,jk,ik->i", A, cov, A) + noise)
        return out

    def _spline(self, values: np.ndarray) -> dict:
        """A 1-D TensorBSpline over t whose coefficients are ``values`` (basis, ...)."""
        return numerics.TensorBSpline((self.knots_,), (3,), values).to_dict()

    def to_parts(self, outputs: Sequence[str]) -> list:
        nb, nt = self.knots_.size - 4, self.exponents_.shape[0]
        coef = self.coef_.reshape(nb, nt * len(outputs))  # basis, (term, output) in C order
        return [{"form": "varying", "outputs": list(outputs), "index": int(self.index),
                 "input_offset": self.offset_.tolist(), "input_scale": self.half_.tolist(),
                 "exponents": self.exponents_.astype(int).tolist(), "spline": self._spline(coef),
                 "ridge": {o: float(r) for o, r in zip(outputs, self.penalties_)}}]

    def to_std(self, outputs: Sequence[str]) -> dict:
        nb = self.knots_.size - 4
        return {o: {"form": "varying", "index": int(self.index), "input_offset": self.offset_.tolist(),
                    "input_scale": self.half_.tolist(), "exponents": self.exponents_.astype(int).tolist(),
                    "basis": self._spline(np.eye(nb)), "covariance": self.covariance_[j].tolist(),
                    "noise_stations": self.stations_.tolist(),
                    "noise_variance": self.noise_variance_[:, j].tolist()}
                for j, o in enumerate(outputs)}


class MeanSurface:
    """Equal-weight mean of fitted smoothing surfaces (a two-model ensemble).

    The members' errors on new designs are only partly correlated (a
    varying-coefficient regression and a GP err in different places), so
    their mean predicts better than either. Its standard deviation is stored
    as the mean of the members' standard deviations: by Minkowski's
    inequality ``sd((e1 + e2) / 2) <= (sd(e1) + sd(e2)) / 2`` for any
    correlation, so the band is conservative, never too narrow.

    Parameters
    ----------
    members : sequence of fitted estimators with ``predict_std``, ``to_parts`` and ``to_std``.
    """

    family = "mean"

    def __init__(self, members: Sequence):
        self.members = list(members)

    def fit(self, X: np.ndarray, Y: np.ndarray) -> "MeanSurface":
        for m in self.members:
            m.fit(X, Y)
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        return sum(m.predict(X) for m in self.members) / len(self.members)

    def predict_std(self, X: np.ndarray) -> np.ndarray:
        return sum(m.predict_std(X) for m in self.members) / len(self.members)

    def to_parts(self, outputs: Sequence[str]) -> list:
        w = 1.0 / len(self.members)
        return [dict(p, weight=w) for m in self.members for p in m.to_parts(outputs)]

    def to_std(self, outputs: Sequence[str]) -> dict:
        docs = [m.to_std(outputs) for m in self.members]
        return {o: {"form": "mean", "members": [d[o] for d in docs]} for o in outputs}
