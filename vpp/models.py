"""What the VPP consumes: three small protocols and their adapters to a pack.

The equilibrium (:mod:`coefpack.vpp.physics`) only sees these protocols, so a
test can hand it simple analytic models (tests/test_vpp.py) and a
real run hands it a pack read through the public reader::

    from coefpack import load_pack
    models = models_from_pack(load_pack("fits/nacra17-demo"), boat)

Protocols (all arrays broadcast; ``extrapolate=False`` raises
:class:`~coefpack.pipeline.pack.numerics.OutOfRangeError` outside the model's
validity range, ``True`` evaluates there):

* :class:`SailModel` -- force and moment of one sail set, **starboard tack**
  (wind from starboard, sails sheeted to port) in body axes (x forward, y to
  port, z up the mast), moment about the rig origin, N and N m.
* :class:`FoilModel` -- lift (horizontal side force, positive resisting
  leeway), drag and spanwise (vertical, positive up) force of one foil in its
  drag-lift-span axes, N.
* :class:`HullModel` -- resistance of the hull carrying a buoyancy, N.

Each model has ``name`` (the pack model it stands for, e.g.
``"foil/rudder"``) and ``ranges``: input name -> ``(lower, upper)`` of its
validity box, which the optimizer uses as bounds and constraints. A model
whose ``tangents`` attribute is true also takes :class:`~coefpack.vpp.jets.Jet`
inputs and returns Jets (the adapters below: through the readers' analytic
gradients), so that the solver's Jacobians can be exact (``[solver] jacobian =
"analytic"``); models without it get forward differences.

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Protocol, runtime_checkable

import numpy as np

from . import jets as J
from .boat import Boat
from .halfspaces import FOIL_INPUTS, Halfspaces, halfspaces_of  # noqa: F401  (re-exported)
from coefpack.pipeline.errors import CoefpackError
from coefpack.pipeline.pack.numerics import Evaluation, OutOfRangeError

from .errors import BoatFileError, ModelNeededError


@runtime_checkable
class SailModel(Protocol):
    name: str
    ranges: Mapping[str, tuple]          # at least "awa_deg"
    twist_available: bool

    def applied_twist(self, awa_deg, flat, twist_deg):
        """``(n,)`` twist that acts, deg: the requested one where the set's twist rates hold, else 0."""

    def wrench(self, awa_deg, aws_mps, flat, twist_deg, *, extrapolate: bool = False):
        """``(F, M)``, each shape ``(n, 3)``: starboard-tack body axes, M about the rig origin."""


@runtime_checkable
class FoilModel(Protocol):
    name: str
    ranges: Mapping[str, tuple]          # u_mps, leeway_deg, pitch_deg, fly_mm

    def forces(self, u_mps, leeway_deg, pitch_deg, fly_mm, *, extrapolate: bool = False):
        """``(lift_n, drag_n, side_n)`` in the foil's DLS axes."""


@runtime_checkable
class HullModel(Protocol):
    name: str
    ranges: Mapping[str, tuple]          # u_mps, buoyancy_m3

    def resistance(self, u_mps, buoyancy_m3, *, extrapolate: bool = False):
        """Resistance of one hull, N (zero at zero buoyancy: the hull is out of the water)."""


@dataclass(frozen=True)
class Models:
    """Everything the equilibrium evaluates: sail sets by name, the two foil kinds, the hull."""

    sails: Mapping[str, SailModel]
    daggerboard: FoilModel
    rudder: FoilModel
    hull: HullModel
    source: str = "<models>"
    notes: tuple = ()          # what the VPP could not use from the source (printed by the CLI)

    @property
    def tangents(self) -> bool:
        """Whether every model gives analytic derivatives: takes :class:`~coefpack.vpp.jets.Jet`
        inputs (its ``tangents`` attribute is true), so the equilibrium's Jacobians can be exact
        (:func:`coefpack.vpp.physics.evaluate` of :func:`~coefpack.vpp.physics.seeded` states)."""
        return all(getattr(m, "tangents", False)
                   for m in (*self.sails.values(), self.daggerboard, self.rudder, self.hull))

    def sail(self, name: str) -> SailModel:
        try:
            return self.sails[name]
        except KeyError:
            raise ModelNeededError(f"aero/{name}", f"no such sail set in {self.source} "
                                   f"(have: {', '.join(sorted(self.sails)) or 'none'})") from None


# --------------------------------------------------------------------------- #
# Shared helpers
# --------------------------------------------------------------------------- #
def dls_axes(awa_deg):
    """Unit drag, lift, span axes of the sails (raw-data contract), each ``(n, 3)``.

    ``D = (-cos awa, sin awa, 0)`` along the apparent wind, ``L = (sin awa,
    cos awa, 0)`` to leeward and forward, ``S = (0, 0, 1)`` up the mast.
    """
    a = J.radians(awa_deg.ravel() if J.is_jet(awa_deg) else np.asarray(awa_deg, dtype=float).ravel())
    z = np.zeros(np.shape(J.value(a)))
    return (J.stack([-J.cos(a), J.sin(a), z], -1), J.stack([J.sin(a), J.cos(a), z], -1),
            np.stack([z, z, z + 1.0], -1))


def ranges_of(validity) -> dict:
    """``{name: (lower, upper)}`` of a reader's ``numerics.Validity`` box."""
    return {str(n): (float(lo), float(hi)) for n, lo, hi in zip(validity.names, validity.lower, validity.upper)}


def twist_rates(aero):
    """``(dcd_dtwist_per_deg, dvce_dtwist_per_deg, why_missing)`` of an aero reader.

    The rates (seed 000 eq. 9-10) come from the vortex-lattice stage; a pack
    built without it raises (``ModelMissingError``, a ``KeyError``) or reports
    ``has_twist_rates = False``. Missing rates give ``(0, 0, reason)`` and the
    VPP fixes twist at 0; rates that appear in a later pack are used as they are.
    """
    if getattr(aero, "has_twist_rates", True) is False:
        return 0.0, 0.0, f"{getattr(aero, 'name', 'aero')}: the pack has no twist rates (eq. 9-10)"
    try:
        rates = float(aero.dcd_dtwist_per_deg), float(aero.dvce_dtwist_per_deg)
    except (KeyError, LookupError, AttributeError, TypeError, ValueError, CoefpackError) as exc:
        return 0.0, 0.0, str(exc) or type(exc).__name__
    if not all(math.isfinite(r) for r in rates):
        return 0.0, 0.0, f"{getattr(aero, 'name', 'aero')}: twist rates are not finite"
    return rates[0], rates[1], None


def _flat(x):
    return np.asarray(x, dtype=float).ravel()


# --------------------------------------------------------------------------- #
# Adapters from the public pack reader
# --------------------------------------------------------------------------- #
class PackSails:
    """A pack's ``aero`` model as a :class:`SailModel` (seed 000 eq. 3-5, 11-16).

    Forces ``q A (cd D + cl L + cs S)`` and moments ``q A^1.5 (md D + ml L + ms S)``
    with ``q = 0.5 rho_air AWS^2``. The reader's ``sailed`` already holds the
    lowering of the centre of effort by twist (eq. 15-16, the moment
    ``dz_ce (S x F)`` with ``dz_ce = S_G dvce/dtwist twist``), so the moments
    are taken as they are (docs/aero.md). Where twist acts:
    :meth:`applied_twist`.
    """

    def __init__(self, aero, rho_air_kgm3: float, reference_area_m2: float, geometric_span_m: float):
        self.aero = aero
        self.name = getattr(aero, "name", f"aero/{getattr(aero, 'sail_set', '?')}")
        self.rho = float(rho_air_kgm3)
        self.a_ref = float(reference_area_m2)
        self.s_g = float(geometric_span_m)
        self.ranges = {"awa_deg": ranges_of(aero.validity)["awa_deg"], "flat": (0.0, 1.0)}
        self.dcd_dtwist_per_deg, self.dvce_dtwist_per_deg, self.twist_missing = twist_rates(aero)
        self.twist_available = self.twist_missing is None
        self.effective_span_m = float(aero.effective_span_m)
        self.ce = float(aero.ce)
        self._memo = None
        self._twist_awa_range, self._twist_range = self._twist_limits(aero)

    #: Width of the ramp (deg of AWA) over which twist fades in at the ends of the AWA range where it acts.
    TWIST_RAMP_DEG = 1.0

    #: Takes :class:`~coefpack.vpp.jets.Jet` inputs: analytic derivatives (:attr:`Models.tangents`).
    tangents = True

    def applied_twist(self, awa_deg, flat, twist_deg):
        """:meth:`_applied_twist`; for Jet inputs a Jet, the derivative of the acting twist.

        Where a row's twist acts it is ``clip(twist) ramp_lo(awa) ramp_hi(awa)``,
        whose derivative is taken piece by piece; a refused row has twist 0.
        """
        if not (J.is_jet(awa_deg) or J.is_jet(twist_deg)):
            return self._applied_twist(awa_deg, flat, twist_deg)
        awa, tw = (J.value(v).ravel() for v in (awa_deg, twist_deg))
        applied, refused = self._applied_twist(awa, J.value(flat), tw, refusals=True)
        if not self.twist_available:
            return applied
        lo, hi = self._twist_awa_range
        t_lo, t_hi = self._twist_range
        ramp = self.TWIST_RAMP_DEG
        r_lo, r_hi = (awa - lo) / ramp, (hi - awa) / ramp
        f_lo, f_hi = np.clip(r_lo, 0.0, 1.0), np.clip(r_hi, 0.0, 1.0)
        # At a kink the slope on the side a forward step in the variable goes to (the optimizer's
        # bounds often sit there: twist 0, the end of a ramp).
        acts = ~refused
        d_tw = acts * ((tw >= t_lo) & (tw < t_hi)) * f_lo * f_hi
        slope_lo = ((r_lo >= 0.0) & (r_lo < 1.0)) / ramp
        slope_hi = ((r_hi > 0.0) & (r_hi <= 1.0)) / ramp
        d_awa = acts * np.clip(tw, t_lo, t_hi) * (slope_lo * f_hi - f_lo * slope_hi)
        return J.chain(applied, (d_awa, d_tw), (awa_deg, twist_deg))

    def _applied_twist(self, awa_deg, flat, twist_deg, *, refusals: bool = False):
        """The twist that acts, deg (seed 000 eq. 9-10, issue 13): the requested one where the rates hold.

        Twist acts only (a) inside the AWA range where the pack's reader holds the
        set's twist rates (``twist_validity``, when the reader has it) and
        clipped to their twist range, and (b) where the drag increment
        ``dcd/dtwist twist`` along the apparent wind ``D`` resists: a drag
        increment never becomes drive (above AWA 90 deg the ``D`` axis points
        forward). Twist fades in linearly over :attr:`TWIST_RAMP_DEG` inside those
        AWA limits, so the optimizer sees no step where a limit is crossed.
        (c) A row that the reader still flags as extrapolated with this twist
        but not without it (a reader without ``twist_validity``) has twist
        held at 0.
        """
        awa, fl, tw = (_flat(v) for v in np.broadcast_arrays(awa_deg, flat, twist_deg))
        none = np.zeros(awa.shape, bool)
        if not self.twist_available or not np.any(tw != 0.0):
            return (np.zeros(awa.shape), none) if refusals else np.zeros(awa.shape)
        lo, hi = self._twist_awa_range
        ramp = self.TWIST_RAMP_DEG
        tw = np.clip(tw, *self._twist_range) * np.clip((awa - lo) / ramp, 0.0, 1.0) * np.clip((hi - awa) / ramp, 0.0, 1.0)
        if not np.any(tw != 0.0):
            return (tw, none) if refusals else tw
        c = self._sailed(awa, fl, tw)
        a_lo, a_hi = self.ranges["awa_deg"]
        # What the reader flags without twist: the AWA box and flat outside [0, 1].
        plain = (awa < a_lo) | (awa > a_hi) | (fl < 0.0) | (fl > 1.0)
        refused = (tw != 0.0) & np.asarray(c.extrapolated, bool).ravel() & ~plain
        if refused.any():
            tw = np.where(refused, 0.0, tw)
        else:
            self._memo = (awa, fl, tw, c)   # evaluated at the twist that acts: wrench() reuses it
        return (tw, refused) if refusals else tw

    def _twist_limits(self, aero):
        """``(awa range, twist range)`` where twist may act: the reader's ``twist_validity`` cut to the
        AWA where the rate's drag increment resists (``dcd cos AWA >= 0``)."""
        v = getattr(aero, "twist_validity", None) if self.twist_available else None
        awa = tuple(v["awa_deg"]) if v else (-np.inf, np.inf)
        twist = tuple(v["twist_deg"]) if v else (-np.inf, np.inf)
        resists = (-90.0, 90.0) if self.dcd_dtwist_per_deg >= 0 else (90.0, 270.0)
        return (max(awa[0], resists[0]), min(awa[1], resists[1])), twist

    def _sailed(self, awa, flat, twist):
        """``sailed(..., extrapolate=True)``; a reader that refuses a whole batch is asked row by row,
        and a row it refuses has twist held at 0 (flagged)."""
        try:
            return self.aero.sailed(awa, flat, twist, extrapolate=True)
        except (OutOfRangeError, CoefpackError):
            rows = []
            for i in range(awa.size):
                try:
                    rows.append(self.aero.sailed(awa[i:i + 1], flat[i:i + 1], twist[i:i + 1], extrapolate=True))
                except (OutOfRangeError, CoefpackError):
                    rows.append(self.aero.sailed(awa[i:i + 1], flat[i:i + 1], 0.0 * twist[i:i + 1],
                                                 extrapolate=True))
                    rows[-1].extrapolated = np.ones(1, bool)
            keys = rows[0].keys()
            return Evaluation({k: np.concatenate([np.ravel(r[k]) for r in rows]) for k in keys},
                              np.concatenate([np.ravel(r.extrapolated) for r in rows]))

    def wrench(self, awa_deg, aws_mps, flat, twist_deg, *, extrapolate: bool = False):
        """``(F, M)`` (:class:`SailModel`); Jets for Jet inputs, through the reader's ``sailed_gradient``."""
        inputs = [v if J.is_jet(v) else np.asarray(v, float) for v in (awa_deg, aws_mps, flat, twist_deg)]
        shape = np.broadcast_shapes(*(np.shape(J.value(v)) for v in inputs))
        awa_j, aws_j, fl_j, tw_j = (v.ravel() if J.is_jet(v) else np.broadcast_to(v, shape).ravel() for v in inputs)
        awa, aws, fl, tw = (J.value(v) for v in (awa_j, aws_j, fl_j, tw_j))
        if not self.twist_available:
            tw = tw_j = np.zeros_like(tw)
        memo = self._memo
        if (extrapolate and memo is not None and memo[0].shape == awa.shape and np.array_equal(memo[0], awa)
                and np.array_equal(memo[1], fl) and np.array_equal(memo[2], tw)):
            c = memo[3]      # applied_twist() just evaluated these very inputs
        else:
            c = self.aero.sailed(awa, fl, tw, extrapolate=extrapolate)
        grads = self.aero.sailed_gradient(awa, fl, tw, extrapolate=extrapolate) if any(
            J.is_jet(v) for v in (awa_j, fl_j, tw_j)) else None
        d, l_, s = dls_axes(awa_j)
        q = 0.5 * self.rho * aws_j**2

        def col(k):
            v = np.asarray(c[k], dtype=float).ravel()
            return (v if grads is None else J.chain(v, grads[k], (awa_j, fl_j, tw_j)))[:, None]
        force = (q * self.a_ref)[:, None] * (col("cd") * d + col("cl") * l_ + col("cs") * s)
        # The reader's moments already hold eq. 15-16, the lowering of the centre of effort by twist
        # (pipeline/pack/models/aero.py); adding dz_ce_m x F here again would count it twice.
        moment = (q * self.a_ref**1.5)[:, None] * (col("md") * d + col("ml") * l_ + col("ms") * s)
        return force, moment


class PackFoil:
    """A pack's foil model as a :class:`FoilModel`: ``F = 0.5 rho u^2 A`` (eq. 17)."""

    def __init__(self, foil, rho_water_kgm3: float, name: str | None = None):
        self.foil = foil
        self.name = name or getattr(foil, "model", None) or f"foil/{getattr(foil, 'name', '?')}"
        self.rho = float(rho_water_kgm3)
        self.ranges = ranges_of(foil.validity)
        missing = {"u_mps", "leeway_deg", "pitch_deg", "fly_mm"} - set(self.ranges)
        if missing:
            raise ModelNeededError(self.name, f"validity range lacks {', '.join(sorted(missing))}; "
                                   f"cannot serve the VPP")
        self.halfspaces = halfspaces_of(foil.validity, FOIL_INPUTS)

    #: Takes :class:`~coefpack.vpp.jets.Jet` inputs: analytic derivatives (:attr:`Models.tangents`).
    tangents = True

    def forces(self, u_mps, leeway_deg, pitch_deg, fly_mm, *, extrapolate: bool = False):
        """``(lift, drag, side)`` (:class:`FoilModel`); Jets for Jet inputs, through the reader's ``gradients``."""
        inputs = (u_mps, leeway_deg, pitch_deg, fly_mm)
        u, lw, pt, fly = (_flat(v) for v in np.broadcast_arrays(*(J.value(v) for v in inputs)))
        areas = [np.asarray(a, float).ravel() for a in self.foil.force_areas(u, lw, pt, fly, extrapolate=extrapolate)]
        if any(J.is_jet(v) for v in inputs):
            grads = self.foil.gradients(u, lw, pt, fly, extrapolate=extrapolate)
            areas = [J.chain(a, [np.asarray(g, float).ravel() for g in grad], inputs) for a, grad in zip(areas, grads)]
            u = u_mps
        q = 0.5 * self.rho * u**2
        return tuple(q * a for a in areas)


class PackHull:
    """A pack's hull model as a :class:`HullModel`.

    Below the smallest buoyancy of the CFD matrix ``V_lo`` the hull is leaving
    the water; there ``R(u, V) = R(u, V_lo) V / V_lo`` (zero when the boat
    flies, ``V = 0``), a documented bridge, not an extrapolation of the
    surface. Negative extrapolated resistances are clipped at zero.
    """

    def __init__(self, hull):
        self.hull = hull
        self.name = "hull"
        self.ranges = ranges_of(hull.validity)
        if "buoyancy_m3" not in self.ranges or "u_mps" not in self.ranges:
            raise ModelNeededError("hull", "validity range lacks u_mps or buoyancy_m3")
        self.v_lo = max(self.ranges["buoyancy_m3"][0], 0.0)

    #: Takes :class:`~coefpack.vpp.jets.Jet` inputs: analytic derivatives (:attr:`Models.tangents`).
    tangents = True

    def resistance(self, u_mps, buoyancy_m3, *, extrapolate: bool = False):
        """Resistance of one hull, N (:class:`HullModel`); a Jet for Jet inputs, through the reader's
        ``resistance_gradient`` (the bridge below ``V_lo`` and the clip at zero differentiated as written)."""
        if J.is_jet(u_mps) or J.is_jet(buoyancy_m3):
            return self._resistance_jet(u_mps, buoyancy_m3, extrapolate)
        u, v = (_flat(x) for x in np.broadcast_arrays(u_mps, buoyancy_m3))
        out = np.zeros_like(u)
        wet = v > 0
        if not wet.any():
            return out
        uw, vw = u[wet], v[wet]
        low = vw < self.v_lo
        v_eval = np.where(low, self.v_lo, vw)
        r = np.asarray(self.hull.resistance_n(uw, v_eval, extrapolate=extrapolate), float).ravel()
        if self.v_lo > 0:
            r = np.where(low, r * vw / self.v_lo, r)
        out[wet] = np.maximum(r, 0.0)
        return out

    def _resistance_jet(self, u_mps, buoyancy_m3, extrapolate):
        u, v = (_flat(x) for x in np.broadcast_arrays(J.value(u_mps), J.value(buoyancy_m3)))
        out = self.resistance(u, v, extrapolate=extrapolate)
        d_u, d_v = np.zeros_like(u), np.zeros_like(u)
        wet = v > 0
        if wet.any():
            uw, vw = u[wet], v[wet]
            low = vw < self.v_lo
            g = self.hull.resistance_gradient(uw, np.where(low, self.v_lo, vw), extrapolate=extrapolate)
            r, dr_du, dr_dv = (np.asarray(a, float).ravel() for a in g)
            if self.v_lo > 0:    # the bridge R(u, V_lo) V / V_lo
                dr_du, dr_dv = np.where(low, dr_du * vw / self.v_lo, dr_du), np.where(low, r / self.v_lo, dr_dv)
            on = out[wet] > 0.0
            d_u[wet], d_v[wet] = dr_du * on, dr_dv * on
        return J.chain(out, (d_u, d_v), (u_mps, buoyancy_m3))


def _pack_models_list(pack) -> str:
    try:
        names = pack.models() if callable(getattr(pack, "models", None)) else getattr(pack, "models", None)
    except Exception:  # noqa: BLE001 - only used to word an error message
        names = None
    return ", ".join(map(str, names)) if names else "unknown"


def _get(pack, key: str, getter, why: str):
    try:
        return getter()
    except (KeyError, LookupError) as exc:
        raise ModelNeededError(key, f"the pack has no such model, which the VPP needs {why} "
                               f"(models in the pack: {_pack_models_list(pack)}). Reader said: {exc}") from None


def _dimension(pack_value, boat_value, boat: Boat, key: str, model: str) -> float:
    if pack_value is None and boat_value is None:
        raise BoatFileError(boat.path, key, f"{model} does not carry it; give it in the boat file")
    if pack_value is None:
        return float(boat_value)
    if boat_value is not None and abs(boat_value - pack_value) > 0.01 * abs(pack_value):
        raise BoatFileError(boat.path, key, f"{boat_value:g} disagrees with the pack's {model} "
                            f"({pack_value:g}) by more than 1 %")
    return float(pack_value)


def models_from_pack(pack, boat: Boat) -> Models:
    """Wrap a loaded pack's models for the boat: every sail set of ``[sails]``,
    the daggerboard and rudder models of ``[foils]`` and the hull.

    Raises :class:`ModelNeededError` naming the first model the pack lacks.
    """
    sails, notes = {}, []
    for name in boat.sails:
        aero = _get(pack, f"aero/{name}", lambda n=name: pack.aero(n),
                    f"for [sails.{name}] of {boat.path}")
        a_ref = _dimension(getattr(aero, "reference_area_m2", None), boat.reference_area_m2, boat,
                           "rig.reference_area_m2", f"aero/{name}")
        s_g = _dimension(getattr(aero, "geometric_span_m", None), boat.geometric_span_m, boat,
                         "rig.geometric_span_m", f"aero/{name}")
        model = PackSails(aero, boat.rho_air_kgm3, a_ref, s_g)
        # eq. 7 ties CE, S_E and A_ref together: a second check of A_ref.
        a_from_span = model.ce * math.pi * model.effective_span_m**2
        if abs(a_from_span - a_ref) > 0.02 * a_ref:
            notes.append(f"aero/{name}: CE pi S_E^2 = {a_from_span:.3g} m^2 differs from A_ref = "
                         f"{a_ref:.3g} m^2 (seed 000 eq. 7)")
        if not model.twist_available:
            notes.append(f"aero/{name}: no twist rates in the pack ({model.twist_missing}); "
                         f"twist fixed at 0 deg for this sail set")
        sails[name] = model
    foils = {}
    for role in ("daggerboard", "rudder"):
        f = getattr(boat, role)
        key = f"foil/{f.model}"
        reader = _get(pack, key, lambda m=f.model: pack.foil(m), f"for [foils.{role}] of {boat.path}")
        foils[role] = PackFoil(reader, boat.rho_water_kgm3, key)
    hull = PackHull(_get(pack, "hull", pack.hull, "for the hull resistance"))
    where = getattr(pack, "campaign", None) or str(pack)
    return Models(sails, foils["daggerboard"], foils["rudder"], hull, source=f"pack {where}", notes=tuple(notes))
