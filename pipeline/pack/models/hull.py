"""Reader of the hull resistance surface (seed 000 sec. 7, Fig. 15). numpy only.

The document (written by :func:`coefpack.pipeline.stages.hull.fit_hull`)
stores a bicubic :class:`numerics.TensorBSpline` ``q(u, w)`` of the log drag
area ``q = ln(R / (0.5 rho_water u^2))`` over ``(u_mps, w = ln buoyancy_m3)``;
this reader undoes that normalization::

    R(u, V) = 0.5 * rho_water * u**2 * exp(q(u, ln V))                 [N]

The surface (an interpolant or a smoothing fit, ``fit["method"]``) is
non-decreasing in buoyancy and increasing in speed everywhere in the grid
(sufficient conditions on the coefficients).
Gradients are analytic (the VPP optimizer uses them)::

    dR/du = R (2 / u + dq/du),     dR/dV = R (dq/dw) / V

Documents with a ``std`` object also give the standard deviation of the
prediction: ``std.spline`` has the surface's knots and one output per column
of a factor ``F`` of the coefficient covariance (``Cov c = F F^T``), so

    std q(u, w) = ||F(u, w)||,     std R = R std q                      [N]

(first-order propagation through the exponential). Beyond the grid (only
with ``extrapolate=True``) the std of the nearest grid point is returned.
``noise_std_rel`` is the estimated relative noise of one measured case.

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
"""

from __future__ import annotations

from typing import Mapping, NamedTuple

import numpy as np

from .. import numerics
from . import FAMILY

KIND = "hull"
SUPPORTED_VERSION = 1
INPUTS = ("u_mps", "buoyancy_m3")
_NORMALIZATIONS = ("log-drag-area", "drag-area")


class ResistanceGradient(NamedTuple):
    """Resistance and its partial derivatives at the evaluation points."""

    resistance_n: np.ndarray
    dr_du_n_per_mps: np.ndarray
    dr_dbuoyancy_n_per_m3: np.ndarray


def _knot_box(spline: numerics.TensorBSpline) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper end of each input's knot vector."""
    return np.array([k[0] for k in spline.knots]), np.array([k[-1] for k in spline.knots])


class HullModel:
    """Hull resistance ``R(u, V)`` from the stored response surface.

    Build with :meth:`from_dict`. Attributes: ``name``, ``validity``
    (:class:`numerics.Validity` over ``u_mps, buoyancy_m3``), ``grid`` (the
    CFD speeds and buoyancies), ``fit`` (reproduction error and shape checks),
    ``units``.
    """

    def __init__(self, doc: Mapping):
        FAMILY[KIND].check_header(doc)
        norm = doc["normalization"]
        self.normalization = str(norm.get("kind"))
        if self.normalization not in _NORMALIZATIONS:
            raise ValueError(f"hull: unknown normalization {self.normalization!r} (this reader knows "
                             f"{', '.join(map(repr, _NORMALIZATIONS))}); update coefpack")
        # "drag-area" (packs built before the log form): spline(u, V**b) = R / q.
        self.buoyancy_exponent = float(norm.get("buoyancy_exponent", 1.0))
        self.name: str = str(doc.get("name", "hull"))
        self.validity = numerics.Validity.from_dict(doc["validity"])
        self.units: dict = dict(doc["units"])
        self.rho_water_kgm3 = float(norm["rho_water_kgm3"])
        self.spline = numerics.TensorBSpline.from_dict(doc["spline"])
        self.grid: dict = {k: list(v) for k, v in doc["grid"].items()}
        self.fit: dict = dict(doc.get("fit", {}))
        std = doc.get("std")
        self.std_spline = numerics.TensorBSpline.from_dict(std["spline"]) if std else None
        # The grid's corners, formed once rather than per call: where the surface stops and
        # extrapolation continues it linearly.
        self._grid_box = _knot_box(self.spline)
        self._std_box = _knot_box(self.std_spline) if self.std_spline is not None else None
        self.noise_std_rel = float(std["noise_std_ln"]) if std else None

    @classmethod
    def from_dict(cls, doc: Mapping) -> "HullModel":
        """Load a model document (the parsed JSON)."""
        return cls(doc)

    def _evaluate(self, u_mps, buoyancy_m3, extrapolate, gradient):
        pts, shape = numerics.broadcast_inputs(INPUTS, (u_mps, buoyancy_m3))
        mask = self.validity.check(pts, extrapolate, "hull")
        u, V = pts[:, 0], pts[:, 1]
        if np.any(V <= 0):
            # Only reachable with extrapolate=True: ln V has no value there, and
            # a hull that carries nothing is out of the water (no CFD can say).
            raise numerics.OutOfRangeError("hull: buoyancy_m3 must be positive, even when "
                                           "extrapolating (the surface is over ln V)")
        q_dyn = 0.5 * self.rho_water_kgm3 * u * u
        if self.normalization == "log-drag-area":
            w, dw_dV = np.log(V), 1.0 / V
        else:
            w, dw_dV = V ** self.buoyancy_exponent, self.buoyancy_exponent * V ** (self.buoyancy_exponent - 1.0)
        xy = np.column_stack([u, w])
        # Beyond the grid (only with extrapolate=True) the cubic's end polynomials run away
        # (3e114 N at 4x the top speed); continue the normalized quantity linearly from the
        # nearest grid point instead: a power law in V, an exponential trend in u.
        lo, hi = self._grid_box
        inside = np.minimum(np.maximum(xy, lo), hi)
        beyond = np.any(inside != xy)
        if not gradient and not beyond:
            Q = self.spline.evaluate(xy)[:, 0]
            return (q_dyn * self._drag_area(Q),), shape, mask
        q, J = self.spline.evaluate(inside, gradient=True)
        if beyond:
            delta = xy - inside
            q = q + np.einsum("nk,nk->n", J[:, 0, :], delta)[:, None]
            if gradient:
                # The continuation's own slope: along an input inside the grid the tangent plane moves
                # with the point, which adds the mixed partial times the other input's step beyond.
                mixed = self.spline.mixed_partial(inside, 0, 1)[:, 0]
                J = J.copy()
                J[:, 0, 0] += np.where(delta[:, 0] == 0.0, mixed * delta[:, 1], 0.0)
                J[:, 0, 1] += np.where(delta[:, 1] == 0.0, mixed * delta[:, 0], 0.0)
        if not gradient:
            return (q_dyn * self._drag_area(q[:, 0]),), shape, mask
        Q = self._drag_area(q[:, 0])
        R = q_dyn * Q
        # dQ/dq: Q for the log form, 1 for the plain drag area.
        dQ = Q if self.normalization == "log-drag-area" else np.ones_like(Q)
        dR_du = self.rho_water_kgm3 * u * Q + q_dyn * dQ * J[:, 0, 0]
        dR_dV = q_dyn * dQ * J[:, 0, 1] * dw_dV
        return (R, dR_du, dR_dV), shape, mask

    def _drag_area(self, q: np.ndarray) -> np.ndarray:
        return np.exp(q) if self.normalization == "log-drag-area" else q

    def _std_ln(self, u_mps, buoyancy_m3) -> np.ndarray:
        if self.std_spline is None:
            raise ValueError("hull: this pack's hull document carries no std (built before the "
                             "prediction std); rebuild the pack")
        pts, shape = numerics.broadcast_inputs(INPUTS, (u_mps, buoyancy_m3))
        xy = np.column_stack([pts[:, 0], np.log(np.maximum(pts[:, 1], 1e-300))])
        lo, hi = self._std_box
        F = self.std_spline.evaluate(np.minimum(np.maximum(xy, lo), hi))
        return np.sqrt(np.einsum("nr,nr->n", F, F)).reshape(shape)

    def resistance_n(self, u_mps, buoyancy_m3, *, extrapolate: bool = False, with_std: bool = False):
        """Resistance of one hull, N.

        Parameters
        ----------
        u_mps : array_like
            Boat speed, m/s.
        buoyancy_m3 : array_like
            Buoyancy (displaced volume) carried by the hull, m^3.
        extrapolate : bool
            Outside the CFD grid raise :class:`numerics.OutOfRangeError`
            (default) or continue the normalized resistance linearly from the
            nearest grid point and mark the points.

        Returns
        -------
        ndarray or numerics.FlaggedArray
            In the broadcast shape of the inputs; a FlaggedArray (with
            ``.extrapolated``) when ``extrapolate=True``. With ``with_std=True``
            a pair ``(resistance, std)``: the std (N) of the fitted surface
            (not of a new measurement, which adds ``noise_std_rel * R``).
        """
        (R,), shape, mask = self._evaluate(u_mps, buoyancy_m3, extrapolate, False)
        R = R.reshape(shape)
        if with_std:
            std = R * self._std_ln(u_mps, buoyancy_m3)
            if extrapolate:
                return numerics.FlaggedArray(R, mask.reshape(shape)), numerics.FlaggedArray(std, mask.reshape(shape))
            return R, std
        return numerics.FlaggedArray(R, mask.reshape(shape)) if extrapolate else R

    def resistance_gradient(self, u_mps, buoyancy_m3, *, extrapolate: bool = False) -> ResistanceGradient:
        """Resistance (N) and its analytic derivatives dR/du (N per m/s) and dR/dV (N per m^3).

        Same inputs and validity handling as :meth:`resistance_n`; the arrays
        are FlaggedArrays when ``extrapolate=True``.
        """
        parts, shape, mask = self._evaluate(u_mps, buoyancy_m3, extrapolate, True)
        parts = [p.reshape(shape) for p in parts]
        if extrapolate:
            parts = [numerics.FlaggedArray(p, mask.reshape(shape)) for p in parts]
        return ResistanceGradient(*parts)
