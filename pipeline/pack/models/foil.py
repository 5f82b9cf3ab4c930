"""Reader of foil force-area models (seed 000 eq. 18-20). numpy only.

A foil model document (``models/foil-<name>.json``, written by
:func:`coefpack.pipeline.stages.foils.fit_foil`) holds the regression
coefficients of eq. 18-20 with their uncertainties. This reader evaluates::

    A = bracket(LW, pitch) * (1 - f fly / fly_ref) * (u / u_ref)**e     [m^2]

for the lift, drag and spanwise force areas, where ``bracket`` is the sum of
``coefficient * LW**a * pitch**b`` over the document's bracket terms. The
force itself is ``F = 0.5 * rho_water * u**2 * A`` (eq. 17), N.

Physical meaning for the VPP: the areas are in the foil's drag-lift-span
(DLS) axes. For the semi-L daggerboards and T-rudders of a foiling catamaran,
``al_m2`` (L) is the horizontal side force of the vertical part (driven mostly
by leeway), ``as_m2`` (S) the spanwise force, which for these foils is the
vertical lift of the horizontal tip (driven mostly by pitch), and ``ad_m2`` the
drag. The quadratic drag coefficients multiply ``LW**2``, ``pitch**2`` and
``LW*pitch`` directly, as written in eq. 20.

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

KIND = "foil"
SUPPORTED_VERSION = 1
_KEYS = ("al_m2", "ad_m2", "as_m2")


def _extrapolated_mask(values) -> np.ndarray:
    """The ``.extrapolated`` mask of a FlaggedArray, all False for a plain array."""
    mask = getattr(values, "extrapolated", None)
    return np.zeros(np.shape(values), dtype=bool) if mask is None else mask


class ForceAreas(NamedTuple):
    """Lift, drag and spanwise force areas, m^2, in the foil's DLS axes.

    Unpacks as ``al, ad, as_ = foil.force_areas(...)``. With
    ``extrapolate=True`` each array is a :class:`numerics.FlaggedArray`;
    ``.extrapolated`` is the boolean mask of points outside the validity
    range (all False when every point was inside).
    """

    al_m2: np.ndarray
    ad_m2: np.ndarray
    as_m2: np.ndarray

    @property
    def extrapolated(self) -> np.ndarray:
        return _extrapolated_mask(self.al_m2)


class ForceAreaGradient(NamedTuple):
    """Partial derivatives of one force area, m^2 per unit of each input."""

    d_du_m2_per_mps: np.ndarray
    d_dleeway_m2_per_deg: np.ndarray
    d_dpitch_m2_per_deg: np.ndarray
    d_dfly_m2_per_mm: np.ndarray


class ForceAreasWithStd(NamedTuple):
    """Force areas and their standard deviations from the regression's parameter covariance, m^2.

    The standard deviation is that of the fitted mean (the regression's
    uncertainty, first-order delta method), not of a new CFD run: it shrinks
    as cases are added, which is what a design of new runs is judged by.
    """

    al_m2: np.ndarray
    ad_m2: np.ndarray
    as_m2: np.ndarray
    al_m2_std: np.ndarray
    ad_m2_std: np.ndarray
    as_m2_std: np.ndarray

    @property
    def extrapolated(self) -> np.ndarray:
        return _extrapolated_mask(self.al_m2)


class _Term(NamedTuple):
    bracket: np.ndarray    # coefficient per term
    lw_pow: np.ndarray
    pitch_pow: np.ndarray
    f: float
    e: float


class FoilModel:
    """Force areas of one foil from its regression coefficients (eq. 18-20).

    Build with :meth:`from_dict`. Attributes: ``name``, ``validity``
    (:class:`numerics.Validity` over ``u_mps, leeway_deg, pitch_deg,
    fly_mm``: the data's box, cut to their convex hull unless the CFD matrix
    is a full factorial), ``coefficients`` (name -> ``{estimate, stderr, ci95_low,
    ci95_high, bound_active, unit, quantity}``), ``fit`` (per force area: R²,
    RMSE, CV error ... as fitted), ``units``.
    """

    def __init__(self, doc: Mapping):
        FAMILY[KIND].check_header(doc)
        self.name: str = str(doc["name"])
        self.validity = numerics.Validity.from_dict(doc["validity"])
        self.units: dict = dict(doc["units"])
        ref = doc["reference"]
        self.u_ref_mps = float(ref["u_ref_mps"])
        self.fly_ref_mm = float(ref["fly_ref_mm"])
        self.rho_water_kgm3 = float(ref["rho_water_kgm3"])
        self.coefficients: dict = {k: dict(v) for k, v in doc["coefficients"].items()}
        self.fit: dict = {k: dict(q["fit"]) for k, q in doc["quantities"].items()}
        # Parameter covariance of each force area's regression (bracket terms, fly factor, speed
        # exponent; the stage's s^2 (J^T W J)^-1): what with_std and covariance() propagate.
        self._covariance = {k: (tuple(q["covariance_order"]), np.asarray(q["covariance"], dtype=float))
                            for k, q in doc["quantities"].items()}
        self._terms = {}
        for key in _KEYS:
            q = doc["quantities"][key]
            est = lambda n: float(self.coefficients[n]["estimate"])  # noqa: E731
            self._terms[key] = _Term(
                np.array([est(t["coefficient"]) for t in q["bracket"]]),
                np.array([int(t["leeway_power"]) for t in q["bracket"]]),
                np.array([int(t["pitch_power"]) for t in q["bracket"]]),
                est(q["fly_coefficient"]), est(q["speed_exponent"]))
        # Highest power of LW or pitch in any bracket, formed once (the powers are built per call).
        self._top_power = max(int(max(t.lw_pow.max(), t.pitch_pow.max())) for t in self._terms.values())

    @classmethod
    def from_dict(cls, doc: Mapping) -> "FoilModel":
        """Load a model document (the parsed JSON)."""
        return cls(doc)

    @property
    def model(self) -> str:
        return f"foil/{self.name}"

    def _points(self, u_mps, leeway_deg, pitch_deg, fly_mm, extrapolate):
        pts, shape = numerics.broadcast_inputs(self.validity.names, (u_mps, leeway_deg, pitch_deg, fly_mm))
        mask = self.validity.check(pts, extrapolate, self.model)
        if np.any(pts[:, 0] <= 0):
            # Only reachable with extrapolate=True: (u / u_ref)**e has no value
            # there, and a NaN would pass silently into the VPP.
            raise numerics.OutOfRangeError(f"{self.model}: u_mps must be positive, even when extrapolating")
        return pts, shape, mask

    def _parts(self, pts):
        """Per-point pieces shared by the three areas: powers of LW and pitch, fly, ln(u / u_ref)."""
        u, lw, pt, fly = pts.T
        # Powers by multiplication (eq. 18-20 need at most squares): ``**``
        # with an integer array would call pow() per element and term.
        lw_p, pt_p = [np.ones_like(lw)], [np.ones_like(pt)]
        for _ in range(self._top_power):
            lw_p.append(lw_p[-1] * lw)
            pt_p.append(pt_p[-1] * pt)
        return lw_p, pt_p, fly, np.log(u / self.u_ref_mps)

    def _area(self, key, parts):
        t = self._terms[key]
        lw_p, pt_p, fly, log_u = parts
        bracket = np.zeros_like(fly)
        for c, a, b in zip(t.bracket, t.lw_pow, t.pitch_pow):
            bracket += c * lw_p[a] * pt_p[b]
        return bracket, 1.0 - t.f * fly / self.fly_ref_mm, np.exp(t.e * log_u)

    def force_areas(self, u_mps, leeway_deg, pitch_deg, fly_mm, *, extrapolate: bool = False,
                    with_std: bool = False) -> ForceAreas | ForceAreasWithStd:
        """Lift, drag and spanwise force areas (eq. 18-20), m^2.

        Parameters
        ----------
        u_mps : array_like
            Flow speed, m/s.
        leeway_deg, pitch_deg : array_like
            Leeway and pitch (rake) angles, deg.
        fly_mm : array_like
            Fly height of the origin above the water plane, mm.
        extrapolate : bool
            Outside the validity range raise :class:`numerics.OutOfRangeError`
            (default) or evaluate and mark the points.
        with_std : bool
            Also return the standard deviation of each area from the
            regression's parameter covariance (:meth:`covariance`).

        Returns
        -------
        ForceAreas or ForceAreasWithStd
            ``(al_m2, ad_m2, as_m2)`` (and ``al_m2_std, ad_m2_std, as_m2_std``)
            in the broadcast shape of the inputs; FlaggedArrays with
            ``extrapolated`` when ``extrapolate=True``.
        """
        pts, shape, mask = self._points(u_mps, leeway_deg, pitch_deg, fly_mm, extrapolate)
        parts = self._parts(pts)
        values, stds = [], []
        for key in _KEYS:
            b, ff, sp = self._area(key, parts)
            values.append(b * ff * sp)
            if with_std:
                J = self._parameter_jacobian(key, parts)
                cov = self._covariance[key][1]
                stds.append(np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", J, cov, J), 0.0)))
        out = [(numerics.FlaggedArray(v.reshape(shape), mask.reshape(shape)) if extrapolate else v.reshape(shape))
               for v in values + stds]
        return ForceAreasWithStd(*out) if with_std else ForceAreas(*out)

    def covariance(self, quantity: str) -> tuple[tuple[str, ...], np.ndarray]:
        """Parameter names and covariance matrix of one force area's regression (eq. 18, 19 or 20).

        The order is the bracket coefficients, then the fly factor and the
        speed exponent (``coefficients[name]["stderr"]`` is the square root
        of the diagonal). Parameters of one force area are correlated; the
        three areas were fitted separately and are independent of each other.
        """
        if quantity not in _KEYS:
            raise KeyError(f"{self.model}: unknown force area {quantity!r}; one of {', '.join(_KEYS)}")
        names, cov = self._covariance[quantity]
        return names, cov.copy()

    def _parameter_jacobian(self, key: str, parts) -> np.ndarray:
        """d area / d (bracket coefficients..., f, e) per point, in the covariance's order."""
        t = self._terms[key]
        lw_p, pt_p, fly, log_u = parts
        b, ff, sp = self._area(key, parts)
        cols = [lw_p[a] * pt_p[c] * ff * sp for a, c in zip(t.lw_pow, t.pitch_pow)]
        cols += [-fly / self.fly_ref_mm * sp * b, log_u * b * ff * sp]
        return np.stack(cols, axis=-1)

    def parameter_jacobian(self, quantity: str, u_mps, leeway_deg, pitch_deg, fly_mm, *,
                           extrapolate: bool = False) -> np.ndarray:
        """d area / d parameter, shape ``(n_points, n_parameters)`` in :meth:`covariance`'s order.

        What a design of new runs needs: a run at these inputs adds
        ``J^T J / sigma^2`` to the regression's information.
        """
        if quantity not in _KEYS:
            raise KeyError(f"{self.model}: unknown force area {quantity!r}; one of {', '.join(_KEYS)}")
        pts, _, _ = self._points(u_mps, leeway_deg, pitch_deg, fly_mm, extrapolate)
        return self._parameter_jacobian(quantity, self._parts(pts))

    def gradient(self, quantity: str, u_mps, leeway_deg, pitch_deg, fly_mm, *,
                 extrapolate: bool = False) -> ForceAreaGradient:
        """Analytic partial derivatives of one force area (``"al_m2"``, ``"ad_m2"`` or ``"as_m2"``).

        Same inputs and validity handling as :meth:`force_areas`; the arrays
        are FlaggedArrays when ``extrapolate=True``.
        """
        return self.gradients(u_mps, leeway_deg, pitch_deg, fly_mm, extrapolate=extrapolate, only=(quantity,))[0]

    def gradients(self, u_mps, leeway_deg, pitch_deg, fly_mm, *, extrapolate: bool = False,
                  only: tuple = _KEYS) -> tuple:
        """:meth:`gradient` of every force area in ``only`` (all three by default), in that order; the
        inputs checked and their powers formed once."""
        for quantity in only:
            if quantity not in _KEYS:
                raise KeyError(f"{self.model}: unknown force area {quantity!r}; one of {', '.join(_KEYS)}")
        pts, shape, mask = self._points(u_mps, leeway_deg, pitch_deg, fly_mm, extrapolate)
        parts = self._parts(pts)
        return tuple(self._gradient(q, pts, parts, shape, mask if extrapolate else None) for q in only)

    def _gradient(self, quantity, pts, parts, shape, mask) -> ForceAreaGradient:
        t = self._terms[quantity]
        b, ff, sp = self._area(quantity, parts)
        lw_p, pt_p = parts[0], parts[1]
        dlw, dpt = np.zeros_like(b), np.zeros_like(b)
        for c, i, j in zip(t.bracket, t.lw_pow, t.pitch_pow):
            if i:
                dlw += c * i * lw_p[i - 1] * pt_p[j]
            if j:
                dpt += c * j * lw_p[i] * pt_p[j - 1]
        du = b * ff * sp * t.e / pts[:, 0]
        dfly = -b * t.f / self.fly_ref_mm * sp
        grads = [g.reshape(shape) for g in (du, dlw * ff * sp, dpt * ff * sp, dfly)]
        if mask is not None:
            grads = [numerics.FlaggedArray(g, mask.reshape(shape)) for g in grads]
        return ForceAreaGradient(*grads)
