"""Reader of an ``aero`` model document: smoothed sail coefficients and the depowering model.

numpy and :mod:`coefpack.pipeline.pack.numerics` only (a pack evaluates
without SciPy, scikit-learn or cvxpy). The document is written by
:func:`coefpack.pipeline.stages.aero.fit_aero`; docs/aero.md derives the
formulas. In short, at apparent wind angle ``AWA`` (deg):

* ``cl, cd, ml, md, ms``: smoothed wind-tunnel curves (1-D B-splines);
  ``cs``: a constant (seed 000 sec. 4.2);
* ``vce = md / cl * sqrt(A_ref) / S_G``: height of the centre of effort of the
  lift over the geometric span ``S_G`` (eq. 10);
* ``sailed(AWA, flat, twist)``: eq. 11-13 with the induced drag scaled by the
  square of the lift carried::

      cl, cs, ml, md, ms  -> value * flat
      cd                  -> cd - CE cl**2 (1 - flat**2) + dcd/dtwist * twist  (sail drag axis)
      vce                 -> vce + dvce/dtwist * twist
      dz_ce_m             =  S_G * dvce/dtwist * twist     (lever of eq. 15-16)
      md                  -> md + cl dz_ce_m / sqrt(A_ref)  (cl, cd as sailed)
      ml                  -> ml - cd dz_ce_m / sqrt(A_ref)

  The moment corrections are eq. 15-16 in the sail axes: the force moved by
  ``dz_ce_m`` up the mast adds ``dz S x F`` (``S x D = -L``, ``S x L = D``),
  so ``md / cl`` follows ``vce``. A consumer takes the moments as they are and
  must not add the lever again; ``dz_ce_m`` is returned for plots and checks.
  The twist terms are the set's own rates and hold only inside
  ``twist_validity`` (AWA, twist and lift ranges); elsewhere twist must be 0.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from coefpack.pipeline import errors
from coefpack.pipeline.pack import numerics
from coefpack.pipeline.pack.models import FAMILY

SMOOTHED = ("cl", "cd", "ml", "md", "ms")
OUTPUTS = ("cl", "cd", "cs", "ml", "md", "ms", "vce")


def _shared_basis_groups(curves: Mapping[str, numerics.TensorBSpline]) -> tuple[tuple[str, ...], ...]:
    """The curve names grouped by shared knots and degrees (the stage fits all five on one basis)."""
    groups: list[list[str]] = []
    for name, spline in curves.items():
        home = next((g for g in groups if curves[g[0]].same_basis(spline)), None)
        if home is None:
            groups.append([name])
        else:
            home.append(name)
    return tuple(tuple(g) for g in groups)


class AeroModel:
    """Smoothed 6-DOF sail coefficients of one sail set, effective span and depowering.

    Build with :meth:`from_dict`. Attributes (read-only):

    sail_set : str
    validity : numerics.Validity
        AWA range of the wind-tunnel points, deg.
    effective_span_m, effective_span_stderr_m : float
        ``S_E`` (eq. 6), m.
    ce, ce_stderr : float
        Induced-drag factor ``CE`` (eq. 7), dimensionless.
    span_ratio, span_ratio_stderr : float
        ``S_E / S_G`` (eq. 8).
    span_source : str
        Sail set whose linear range gave ``S_E`` (this one, or the one with
        points there when this set has too few).
    reference_area_m2, geometric_span_m : float
        ``A_ref`` (eq. 5) and ``S_G``, full scale.
    cs, cs_stderr : float
        The averaged spanwise-force coefficient and its standard error.
    """

    def __init__(self, doc: Mapping):
        self._doc = doc
        self.sail_set = str(doc["sail_set"])
        self.name = f"aero/{self.sail_set}"
        self.validity = numerics.Validity.from_dict(doc["validity"])
        self._curves = {c: numerics.TensorBSpline.from_dict(doc["curves"][c]) for c in SMOOTHED}
        self._curve_groups = _shared_basis_groups(self._curves)
        self.cs = float(doc["cs"]["value"])
        self.cs_stderr = float(doc["cs"]["stderr"])
        self.reference_area_m2 = float(doc["reference_area_m2"])
        self.geometric_span_m = float(doc["geometric_span_m"])
        self._vce_scale = float(doc["vce"]["scale"])
        span = doc["effective_span"]
        self.effective_span_m = float(span["effective_span_m"])
        self.effective_span_stderr_m = float(span["effective_span_stderr_m"])
        self.ce = float(span["ce"])
        self.ce_stderr = float(span["ce_stderr"])
        self.span_ratio = float(span["span_ratio"])
        self.span_ratio_stderr = float(span["span_ratio_stderr"])
        self.span_source = str(span["source_sail_set"])
        self._twist = dict(doc["twist"])
        self._twist_validity = self._read_twist_validity()  # asked on every twisted sailed() call
        self._uncertainty = doc.get("uncertainty")  # absent in packs before 1.x bands and in tabulated sets
        self.units = dict(doc.get("units", {}))

    @classmethod
    def from_dict(cls, doc: Mapping) -> "AeroModel":
        """Load a model document (``models/aero-<sail_set>.json`` of a pack)."""
        FAMILY["aero"].check_header(doc)
        return cls(doc)

    def __repr__(self) -> str:
        return (f"AeroModel({self.sail_set!r}, S_E={self.effective_span_m:.3f} m from "
                f"{self.span_source!r}, AWA {self.validity.lower[0]:g}-{self.validity.upper[0]:g} deg)")

    # ------------------------------------------------------------------ twist
    @property
    def has_twist_rates(self) -> bool:
        """Whether the vortex-lattice twist rates (eq. 9-10) are in the pack."""
        return bool(self._twist.get("available"))

    def _rate(self, key: str) -> float:
        if not self.has_twist_rates:
            raise errors.ModelMissingError(
                f"{self.name}: {key} is not in this pack: {self._twist.get('missing_reason', 'no reason given')}. "
                f"The twist rates come from the vortex-lattice stage (seed 000 eq. 9-10); "
                f"sailed() works with twist_deg = 0 without them.")
        return float(self._twist[key])

    @property
    def twist_validity(self) -> dict | None:
        """Where this set's twist rates hold, or ``None`` when the pack has no rates for it.

        ``{"awa_deg": (lo, hi), "twist_deg": (lo, hi), "cl": (lo, hi)}``: the tunnel AWA
        (deg) where the set carries the lift the rates were computed at (``cl``, on
        ``A_ref``; at most 90 deg, past which an added drag would be drive) and the twist
        range they were fitted over. :meth:`sailed` refuses a non-zero twist outside
        these ranges (``OutOfRangeError``) unless ``extrapolate=True``, which evaluates
        and marks the points; a consumer holds twist at 0 outside them. Packs written
        before the rates carried a range (release 1.0.0) give the model's whole AWA range.
        """
        return None if self._twist_validity is None else dict(self._twist_validity)

    def _read_twist_validity(self) -> dict | None:
        """:attr:`twist_validity` from the document (read once, at load)."""
        if not self.has_twist_rates:
            return None
        v = self._twist.get("validity")
        if v is None:
            lo, hi = self._twist.get("twist_range_deg", (-np.inf, np.inf))
            return {"awa_deg": (float(self.validity.lower[0]), float(self.validity.upper[0])),
                    "twist_deg": (float(lo), float(hi)), "cl": (float(self._twist["cl_ref"]),) * 2}
        return {k: tuple(float(x) for x in v[k]) for k in ("awa_deg", "twist_deg", "cl")}

    @property
    def dcd_dtwist_per_deg(self) -> float:
        """``dcd/dtwist`` (eq. 9), 1/deg. Raises ``ModelMissingError`` when absent."""
        return self._rate("dcd_dtwist_per_deg")

    @property
    def dvce_dtwist_per_deg(self) -> float:
        """``dvce/dtwist`` (eq. 10), fraction of ``S_G`` per deg. Raises ``ModelMissingError`` when absent."""
        return self._rate("dvce_dtwist_per_deg")

    @property
    def twist_rates(self) -> dict:
        """Everything the vortex-lattice stage stored (rates, standard errors, reference state)."""
        self._rate("dcd_dtwist_per_deg")
        return {k: v for k, v in self._twist.items() if k != "available"}

    def _check_twist(self, awa: np.ndarray, tw: np.ndarray, extrapolate: bool) -> np.ndarray:
        """Mask of twisted points outside :attr:`twist_validity`; raises there unless ``extrapolate``."""
        v = self._twist_validity
        twisted = tw != 0.0
        out = np.zeros(tw.shape, bool)
        # The rates are straight lines of one set's lattice at one lift; beyond these ranges a guess.
        for name, values in (("twist_deg", tw), ("awa_deg", awa)):
            lo, hi = v[name]
            bad = twisted & ((values < lo) | (values > hi))
            if bad.any() and not extrapolate:
                raise numerics.OutOfRangeError(
                    f"{self.name}: a non-zero twist needs {name} in [{lo:g}, {hi:g}], where the twist rates "
                    f"hold (got {values[bad].ravel()[0]:g}; see twist_validity); pass extrapolate=True to "
                    f"evaluate anyway (the result is then marked)")
            out |= bad
        return out

    # ------------------------------------------------------------ evaluation
    def _tunnel(self, awa: np.ndarray) -> dict:
        pts = awa.reshape(-1, 1)
        out = {}
        for names in self._curve_groups:  # one basis evaluation per group of curves on the same knots
            values = numerics.evaluate_shared([self._curves[c] for c in names], pts)
            out.update((c, v[:, 0].reshape(awa.shape)) for c, v in zip(names, values))
        out = {c: out[c] for c in SMOOTHED}
        out["cs"] = np.full(awa.shape, self.cs)
        return self._with_vce(out)

    def _with_vce(self, tunnel: dict) -> dict:
        with np.errstate(divide="ignore", invalid="ignore"):
            tunnel["vce"] = self._vce_scale * tunnel["md"] / tunnel["cl"]
        return tunnel

    def _depower(self, wt: dict, params: dict, fl, tw) -> dict:
        """Eq. 9-13, 15-16 on tunnel values ``wt`` with ``ce`` and the twist rates of ``params``."""
        out = {k: wt[k] * fl for k in ("cl", "cs", "ml", "md", "ms")}
        # Profile drag kept, induced part CE cl**2 scaled by flat**2; 1 - 1 = 0 exactly,
        # so flat = 1 returns the tunnel drag bit for bit.
        out["cd"] = wt["cd"] - params["ce"] * wt["cl"] ** 2 * (1.0 - fl ** 2)
        out["vce"] = wt["vce"]
        dz = self.geometric_span_m * params["dvce_dtwist_per_deg"] * tw
        if np.any(tw != 0.0):
            out["cd"] = out["cd"] + params["dcd_dtwist_per_deg"] * tw
            out["vce"] = out["vce"] + params["dvce_dtwist_per_deg"] * tw
            # The moment corrections of eq. 15-16: the force moved by dz up the mast (S) adds
            # dz S x F; in the sail axes S x D = -L and S x L = D, so md gains cl dz and ml
            # loses cd dz (per sqrt(A_ref), the moments' extra length). md / cl then follows vce.
            lever = dz / np.sqrt(self.reference_area_m2)
            out["md"] = out["md"] + out["cl"] * lever
            out["ml"] = out["ml"] - out["cd"] * lever
        out["dz_ce_m"] = np.broadcast_to(dz, np.shape(wt["cl"])).copy()
        return out

    # ------------------------------------------------------------ uncertainty
    def _require_uncertainty(self) -> dict:
        if self._uncertainty is None:
            raise errors.ModelMissingError(
                f"{self.name}: this pack stores no covariances for it (tabulated sets and packs built "
                f"before docs/uncertainty.md's bands have none); with_std and covariance() need them")
        return self._uncertainty

    def covariance(self) -> tuple[tuple[str, ...], np.ndarray]:
        """Parameter names and their joint covariance: ``effective_span_m, ce`` (rank one, correlation
        -1: one line fit), the twist rates when the pack has them (jointly: two line fits of the same
        lattice runs, their covariance ``twist.dcd_dvce_dtwist_covariance``; packs made before it was
        stored hold them as independent), and ``cs``."""
        p = self._require_uncertainty()["parameters"]
        return tuple(p["names"]), np.asarray(p["covariance"], float)

    def curve_factor(self, curve: str) -> np.ndarray:
        """Factor ``F`` of the posterior covariance of one curve's spline coefficients, ``C = F F^T``."""
        if curve not in SMOOTHED:
            raise KeyError(f"{self.name}: no smoothed curve {curve!r}; one of {', '.join(SMOOTHED)}")
        return np.asarray(self._require_uncertainty()["curves"][curve]["factor"], float)

    def _curve_std(self, curve: str, awa: np.ndarray) -> np.ndarray:
        """Posterior standard deviation of one curve at ``awa``: ``|B(awa) F|`` (the basis rows times F)."""
        sp = self._curves[curve]
        along = numerics.TensorBSpline(sp.knots, sp.degrees, self.curve_factor(curve))
        return np.linalg.norm(along.evaluate(awa.reshape(-1, 1)), axis=1).reshape(awa.shape)

    def _sailed_std(self, awa: np.ndarray, wt: dict, params: dict, fl, tw) -> dict:
        """``<name>_std`` of :meth:`_depower` by the delta method, one central difference per direction.

        Directions: each curve's value at the point (its posterior SD), and the
        principal axes of the covariance of ``ce``, the twist rates and ``cs``.
        Differences of one standard deviation are exact for the terms linear or
        quadratic in one direction (all but ``vce = md / cl``).
        """
        names, cov = self.covariance()
        pick = [i for i, n in enumerate(names) if n in params or n == "cs"]
        ev, vec = np.linalg.eigh(cov[np.ix_(pick, pick)])
        steps = [({}, {c: self._curve_std(c, awa)}) for c in SMOOTHED]
        for k in range(len(pick)):
            shift = {names[i]: np.sqrt(max(ev[k], 0.0)) * vec[j, k] for j, i in enumerate(pick)}
            steps.append((shift, {"cs": shift.pop("cs", 0.0)}))
        var = {k: 0.0 for k in OUTPUTS}
        for dp, dwt in steps:
            ends = []
            for sign in (1.0, -1.0):
                p2 = {k: v + sign * dp.get(k, 0.0) for k, v in params.items()}
                w2 = self._with_vce({k: (v + sign * dwt[k] if k in dwt else v) for k, v in wt.items() if k != "vce"})
                ends.append(self._depower(w2, p2, fl, tw))
            for k in OUTPUTS:
                var[k] = var[k] + (0.5 * (ends[0][k] - ends[1][k])) ** 2
        return {f"{k}_std": np.sqrt(v) for k, v in var.items()}

    def coefficients(self, awa_deg, *, extrapolate: bool = False, with_std: bool = False) -> numerics.Evaluation:
        """Smoothed wind-tunnel coefficients at ``awa_deg`` (deg).

        Returns
        -------
        numerics.Evaluation
            ``cl, cd, cs, ml, md, ms`` (dimensionless) and ``vce`` (fraction
            of ``geometric_span_m``), arrays of the input's shape, plus the
            ``extrapolated`` mask; with ``with_std`` also ``<name>_std``, the
            posterior standard deviation of each smoothed curve (of ``vce`` by
            the delta method over ``md`` and ``cl``, taken as independent).

        Raises
        ------
        numerics.OutOfRangeError
            Angles outside the wind-tunnel range unless ``extrapolate=True``.
        """
        pts, shape = numerics.broadcast_inputs(("awa_deg",), (awa_deg,))
        mask = self.validity.check(pts, extrapolate, self.name)
        out = self._tunnel(pts[:, 0].reshape(shape))
        res = {k: out[k] for k in OUTPUTS}
        if with_std:
            untwisted = {"ce": self.ce, "dcd_dtwist_per_deg": 0.0, "dvce_dtwist_per_deg": 0.0}
            res.update(self._sailed_std(pts[:, 0].reshape(shape), out, untwisted, 1.0, 0.0))
        return numerics.Evaluation(res, mask.reshape(shape))

    def sailed(self, awa_deg, flat, twist_deg, *, extrapolate: bool = False,
               with_std: bool = False) -> numerics.Evaluation:
        """Depowered coefficients (seed 000 eq. 9-13, induced drag as derived in docs/aero.md).

        Parameters
        ----------
        awa_deg : array_like
            Apparent wind angle, deg.
        flat : array_like
            Linear lift reduction in ``[0, 1]`` (flattening or traveller).
        twist_deg : array_like
            Twist added to the wind-tunnel trim, deg. Non-zero needs the twist rates.

        Returns
        -------
        numerics.Evaluation
            ``cl, cd, cs, ml, md, ms, vce`` and ``dz_ce_m`` (eq. 15-16 lever, m),
            broadcast over the inputs. ``flat = 1, twist_deg = 0`` gives exactly
            :meth:`coefficients`. With ``with_std``, also ``<name>_std`` of each
            (delta method over the curves' posterior, ``CE`` and the twist rates:
            :meth:`covariance`).

        Raises
        ------
        numerics.OutOfRangeError
            AWA outside the data, ``flat`` outside ``[0, 1]``, or a non-zero ``twist_deg``
            outside :attr:`twist_validity` (its twist or its AWA range), unless ``extrapolate``.
        errors.ModelMissingError
            Non-zero twist without twist rates in the pack.
        """
        awa, fl, tw, mask, params = self._sailed_inputs(awa_deg, flat, twist_deg, extrapolate)
        wt = self._tunnel(awa)
        out = self._depower(wt, params, fl, tw)
        if with_std:
            out.update(self._sailed_std(awa, wt, params, fl, tw))
        return numerics.Evaluation(out, mask)

    def _sailed_inputs(self, awa_deg, flat, twist_deg, extrapolate: bool):
        """:meth:`sailed`'s inputs broadcast and checked: ``(awa, flat, twist, mask, params)``."""
        pts, shape = numerics.broadcast_inputs(("awa_deg", "flat", "twist_deg"), (awa_deg, flat, twist_deg))
        awa, fl, tw = (pts[:, i].reshape(shape) for i in range(3))
        mask = self.validity.check(pts[:, :1], extrapolate, self.name).reshape(shape)
        flat_out = (fl < 0.0) | (fl > 1.0)
        if flat_out.any() and not extrapolate:
            raise numerics.OutOfRangeError(
                f"{self.name}: flat must lie in [0, 1] (got {fl[flat_out].ravel()[0]:g}); "
                f"pass extrapolate=True to evaluate anyway (the result is then marked)")
        mask = mask | flat_out
        twisted = bool(np.any(tw != 0.0))
        # the rates first: without them a twist is refused as missing, not as out of range
        params = {"ce": self.ce, "dcd_dtwist_per_deg": self.dcd_dtwist_per_deg if twisted else 0.0,
                  "dvce_dtwist_per_deg": self.dvce_dtwist_per_deg if twisted else 0.0}
        if twisted:
            mask = mask | self._check_twist(awa, tw, extrapolate)
        return awa, fl, tw, mask, params

    def sailed_gradient(self, awa_deg, flat, twist_deg, *, extrapolate: bool = False) -> dict:
        """Analytic partial derivatives of :meth:`sailed`'s coefficients (eq. 9-13, 15-16).

        Same inputs, validity handling and refusals as :meth:`sailed`.

        Returns
        -------
        dict
            ``{name: (d/d awa_deg, d/d flat, d/d twist_deg)}`` for ``cl, cd, cs,
            ml, md, ms, vce``: per deg, per unit flat, per deg of twist, arrays
            of the broadcast shape. The twist derivatives hold at zero twist too
            (the pack's rates; 0 without them).
        """
        awa, fl, tw, _, _ = self._sailed_inputs(awa_deg, flat, twist_deg, extrapolate)  # sailed()'s refusals
        shape = awa.shape
        rcd, rvce = ((self.dcd_dtwist_per_deg, self.dvce_dtwist_per_deg) if self.has_twist_rates else (0.0, 0.0))
        wt, slope = {"cs": np.full(shape, self.cs)}, {}
        for names in self._curve_groups:   # values and slopes of a group of curves from one basis
            for c, (v, g) in zip(names, numerics.evaluate_shared([self._curves[c] for c in names],
                                                                 awa.reshape(-1, 1), gradient=True)):
                wt[c], slope[c] = v[:, 0].reshape(shape), g[:, 0, 0].reshape(shape)
        zero = np.zeros(shape)
        # Eq. 11-13: every coefficient but cd scales with flat; cd keeps its profile part.
        g = {k: (slope.get(k, zero) * fl, wt[k] + zero, zero) for k in ("cl", "cs", "ml", "md", "ms")}
        ce, cl, dcl = self.ce, wt["cl"], slope["cl"]
        g["cd"] = (slope["cd"] - 2.0 * ce * cl * dcl * (1.0 - fl ** 2), 2.0 * ce * cl ** 2 * fl, zero + rcd)
        with np.errstate(divide="ignore", invalid="ignore"):
            dvce = self._vce_scale * (slope["md"] * cl - wt["md"] * dcl) / cl ** 2
        g["vce"] = (dvce, zero, zero + rvce)
        # Eq. 15-16: md gains cl lever, ml loses cd lever, lever = S_G dvce/dtwist twist / sqrt(A_ref).
        per_twist = self.geometric_span_m * rvce / np.sqrt(self.reference_area_m2)
        lever = per_twist * tw
        cd = wt["cd"] - ce * cl ** 2 * (1.0 - fl ** 2) + rcd * tw
        g["md"] = tuple(a + lever * b for a, b in zip(g["md"], g["cl"][:2])) + (cl * fl * per_twist,)
        g["ml"] = tuple(a - lever * b for a, b in zip(g["ml"], g["cd"][:2])) + (
            -(g["cd"][2] * lever + cd * per_twist),)
        return g
