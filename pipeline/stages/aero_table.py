"""Published, noise-free sail coefficient tables, fitted exactly (docs/aero.md sec. 9).

The aero stage's path when ``[windtunnel] noise_free = true``: no smoothing, no
outlier rejection, every table value reproduced.

Interpolation
    Each sail's ``cl``, ``cd`` (and tabulated moments) over AWA by PCHIP, the
    shape-preserving piecewise cubic Hermite interpolant (F. N. Fritsch and
    R. E. Carlson, "Monotone piecewise cubic interpolation", SIAM J. Numer.
    Anal. 17, 1980; slopes of Fritsch and Butland 1984 as in SciPy's
    ``PchipInterpolator``): between two table points the curve stays between
    their values, so it never overshoots a lift peak.

Sails into a sail set (areas)
    Forces add, ``F = sum q A_i c_i = q A_ref c``, so every force coefficient
    combines as ``c = sum c_i A_i / A_ref`` (the ORC VPP 2013 documentation
    writes it for ``CL``); moments on each sail's own area, ``m = M / (q A**1.5)``,
    as ``m = sum m_i (A_i / A_ref)**1.5``.

Moments without moment columns
    From each sail's centre of effort ``r_i = (x_ce_m, 0, z_ce_m)`` (given in
    ``[[windtunnel.sail]]``, boat axes from the balance origin): ``m = r x c /
    sqrt(A_ref)`` projected on the contract's axes ``D = (-cos a, sin a, 0)``,
    ``L = (sin a, cos a, 0)``, ``S = (0, 0, 1)``. With ``r x D = (-z sin a,
    -z cos a, x sin a)`` and ``r x L = (-z cos a, z sin a, x cos a)``::

        md =  sum w_i cl_i z_i / sqrt(A_ref)
        ml = -sum w_i cd_i z_i / sqrt(A_ref)
        ms =  sum w_i x_i (cd_i sin a + cl_i cos a) / sqrt(A_ref)      (w_i = A_i / A_ref)

    ``cs`` is then 0 (a table without it states no vertical force).

Profile-drag tables (``drag_in_table = "profile"``)
    ORC tables hold the parasitic drag only; the induced drag ``CE cl**2``
    (eq. 1, 7) is added, acting at the lift-weighted centre of effort
    ``sum w_i cl_i r_i / cl`` (so ``ml`` gains ``-CE cl sum w_i cl_i z_i`` and
    ``ms`` gains ``CE cl sin a sum w_i cl_i x_i``, over ``sqrt(A_ref)``).

Storage, exact
    A sum of C1 piecewise cubics is a C1 piecewise cubic on the union of
    their breakpoints, hence exactly its cubic Hermite interpolant (value and
    slope at each breakpoint), and a cubic Hermite spline is a cubic B-spline
    with double interior knots whose coefficients are its Bezier points (C. de
    Boor, "A Practical Guide to Splines", 1978, ch. IX): the pack's
    :class:`numerics.TensorBSpline` holds the curves without approximation. Parts
    that are not piecewise cubic (``cl**2``, ``sin a``) are Hermite interpolants
    of their exact values and slopes on breakpoints at most ``REFINE_DEG``
    apart (error below ``h**4 max|f''''| / 384``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from coefpack.pipeline import errors, records
from coefpack.pipeline.pack import numerics
from coefpack.pipeline.stages import aero
from coefpack.pipeline.stages.aero_qa import jsonable
from coefpack.pipeline.stages.aero_span import fit_effective_span, has_span_points, span_points

REFINE_DEG = 1.0          # largest breakpoint spacing of the stored curves (exact for sums of PCHIPs)
MOMENTS = ("md", "ml", "ms")
GRID_STEP_DEG = aero.GRID_STEP_DEG


# --------------------------------------------------------------------------- #
# Exact piecewise cubics
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class Jet:
    """Values ``v`` and AWA slopes ``d`` (per deg) at the breakpoints; sums and products are exact."""

    v: np.ndarray
    d: np.ndarray

    @staticmethod
    def of(o) -> "Jet":
        return o if isinstance(o, Jet) else Jet(np.asarray(o, float), np.zeros(()))

    def __add__(self, o):
        o = Jet.of(o)
        return Jet(self.v + o.v, self.d + o.d)

    __radd__ = __add__

    def __neg__(self):
        return Jet(-self.v, -self.d)

    def __sub__(self, o):
        return self + (-Jet.of(o))

    def __rsub__(self, o):
        return Jet.of(o) - self

    def __mul__(self, o):
        o = Jet.of(o)
        return Jet(self.v * o.v, self.d * o.v + self.v * o.d)

    __rmul__ = __mul__


def pchip_jet(x, y, at) -> Jet:
    """PCHIP through ``(x, y)`` (``x`` increasing) as values and slopes at ``at`` (inside ``x``'s range)."""
    from scipy.interpolate import PchipInterpolator

    p = PchipInterpolator(np.asarray(x, float), np.asarray(y, float), extrapolate=False)
    at = np.asarray(at, float)
    return Jet(p(at), p.derivative()(at))


def hermite_bspline(x, jet: Jet) -> numerics.TensorBSpline:
    """The cubic Hermite spline of ``jet`` on breakpoints ``x`` as a B-spline, exactly.

    Double interior knots (C1); the coefficients are the Bezier points of each
    piece, ``y_i + h d_i / 3`` and ``y_{i+1} - h d_{i+1} / 3`` (de Boor 1978, ch. IX).
    """
    x = np.asarray(x, float)
    v, d = np.broadcast_to(jet.v, x.shape), np.broadcast_to(jet.d, x.shape)
    h = np.diff(x)
    inner = np.column_stack([v[:-1] + h * d[:-1] / 3.0, v[1:] - h * d[1:] / 3.0]).ravel()
    coef = np.concatenate([[v[0]], inner, [v[-1]]])
    knots = np.concatenate([np.full(4, x[0]), np.repeat(x[1:-1], 2), np.full(4, x[-1])])
    return numerics.TensorBSpline((knots,), (3,), coef.reshape(-1, 1))


def _evaluate(spline: numerics.TensorBSpline, awa) -> np.ndarray:
    a = np.asarray(awa, float)
    return spline.evaluate(a.reshape(-1, 1))[:, 0].reshape(a.shape)


# --------------------------------------------------------------------------- #
# Sails and their tables
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class SailTable:
    """One sail's rows of a set, sorted by AWA, with its area weight and centre of effort."""

    name: str
    rows: pd.DataFrame
    weight: float                 # A_i / A_ref
    z_ce_m: float | None
    x_ce_m: float | None


def sail_tables(p: pd.DataFrame, sail_set: str, config: records.WindtunnelConfig,
                reference_area_m2: float) -> list[SailTable]:
    """Split a set's rows by sail and check them: one value per angle, at least two angles.

    Without a ``sail`` column the table is the whole set on ``A_ref`` (weight 1).
    """
    sails = {s.name: s for s in config.sails}
    per_sail = "sail" in p.columns and p["sail"].notna().all()
    out = []
    for name in (sorted(p["sail"].unique()) if per_sail else [sail_set]):
        rows = (p[p["sail"] == name] if per_sail else p).sort_values("awa_deg", kind="stable")
        cfg = sails.get(name)
        if per_sail and cfg is None:
            raise errors.DataError("campaign.toml", f"sail '{name}' of {rows['file'].iloc[0]} has no "
                                   "[[windtunnel.sail]] giving its area_m2: per-sail coefficients combine by area")
        a = rows["awa_deg"].to_numpy()
        dup = np.flatnonzero(np.diff(a) == 0)
        if dup.size:
            r = rows.iloc[dup[0] + 1]
            raise errors.DataError(str(r["file"]), f"sail '{name}' of set '{sail_set}' has two values at AWA "
                                   f"{a[dup[0]]:g} deg: a noise-free table holds one per angle",
                                   line=int(r["line"]), column="awa_deg")
        if a.size < 2:
            raise errors.FitError(f"aero/{sail_set}", f"sail '{name}': {a.size} table point(s); at least 2")
        weight = cfg.area_m2 / reference_area_m2 if (per_sail or cfg is not None) else 1.0
        out.append(SailTable(name, rows.reset_index(drop=True), weight,
                             None if cfg is None else cfg.z_ce_m, None if cfg is None else cfg.x_ce_m))
    return out


def breakpoints(sails: list[SailTable]) -> np.ndarray:
    """Union of the sails' angles over their common range, refined to ``REFINE_DEG`` spacing."""
    lo = max(float(s.rows["awa_deg"].min()) for s in sails)
    hi = min(float(s.rows["awa_deg"].max()) for s in sails)
    if not hi > lo:
        raise errors.FitError("aero", f"the sails {', '.join(s.name for s in sails)} share no AWA range")
    pts = [s.rows["awa_deg"].to_numpy() for s in sails] + [np.arange(lo, hi, REFINE_DEG), [hi]]
    x = np.unique(np.concatenate(pts))
    return x[(x >= lo) & (x <= hi)]


# --------------------------------------------------------------------------- #
# A sail set from its sails
# --------------------------------------------------------------------------- #
def table_angles(sails: list[SailTable], x: np.ndarray) -> np.ndarray:
    """Mask of the breakpoints that are an angle of some sail's table."""
    return np.isin(x, np.concatenate([s.rows["awa_deg"].to_numpy() for s in sails]))


def set_span(x, cl: Jet, cd_profile: Jet, mask, *, config: records.WindtunnelConfig,
             boat: records.BoatConfig, model: str) -> dict:
    """Effective span and ``CE`` of a tabulated set: its own drag polar when it can, else the campaign's.

    The polar (eq. 6-8, the line of ``cd`` over ``cl**2`` at the table angles inside
    ``linear_awa_deg``) needs a total-drag table with ``MIN_SPAN_POINTS`` points at
    three angles there; its standard error is the line's lack of fit (the values are
    exact). Otherwise ``[windtunnel] effective_span_m`` is used, with no error stated.
    """
    area, s_g = boat.reference_area_m2, boat.geometric_span_m
    a = x[mask]
    if config.drag_in_table == "total" and has_span_points(a, config.linear_awa_deg):
        fit = fit_effective_span(a, cl.v[mask], cl.v[mask], cd_profile.v[mask],
                                 linear_awa_deg=config.linear_awa_deg, reference_area_m2=area,
                                 geometric_span_m=s_g, model=model)
        return {"effective_span_m": fit.effective_span_m, "effective_span_stderr_m": fit.effective_span_stderr_m,
                "ce": fit.ce, "ce_stderr": fit.ce_stderr, "span_ratio": fit.span_ratio,
                "span_ratio_stderr": fit.span_ratio_stderr, "linear_awa_deg": list(config.linear_awa_deg),
                "source": "table drag polar: OLS of cd on cl**2 at the table angles in linear_awa_deg "
                          "(stderr = lack of fit; the values are exact)", "fit": fit.to_dict()}
    if config.effective_span_m is None:
        why = ("the table's cd is profile drag only (drag_in_table = \"profile\")" if config.drag_in_table == "profile"
               else f"fewer than 5 table points at 3 angles in linear_awa_deg {list(config.linear_awa_deg)}")
        raise errors.FitError(model, f"effective span: {why}; give [windtunnel] effective_span_m")
    span = float(config.effective_span_m)
    return {"effective_span_m": span, "effective_span_stderr_m": 0.0, "ce": area / (math.pi * span ** 2),
            "ce_stderr": 0.0, "span_ratio": span / s_g, "span_ratio_stderr": 0.0,
            "linear_awa_deg": list(config.linear_awa_deg),
            "source": "campaign: [windtunnel] effective_span_m (no error stated: stderr 0); CE = A_ref / (pi S_E**2)"}


def set_moments(sails: list[SailTable], x, cl: Jet, *, ce: float, profile: bool,
                reference_area_m2: float, model: str) -> tuple[dict, str]:
    """``md, ml, ms`` of a set: tabulated ones combined by area, else from the sails' centres of effort."""
    if all(all(m in s.rows.columns and s.rows[m].notna().all() for m in MOMENTS) for s in sails):
        return ({m: sum(s.weight ** 1.5 * pchip_jet(s.rows["awa_deg"], s.rows[m], x) for s in sails)
                 for m in MOMENTS}, "tabulated, combined as sum m_i (A_i / A_ref)**1.5")
    missing = [s.name for s in sails if s.z_ce_m is None or s.x_ce_m is None]
    if missing:
        raise errors.DataError("campaign.toml", f"{model}: the table has no moments and sail(s) "
                               f"{', '.join(missing)} have no [[windtunnel.sail]] z_ce_m and x_ce_m to derive them")
    root = math.sqrt(reference_area_m2)
    r = np.radians(x)
    sin = Jet(np.sin(r), np.cos(r) * math.pi / 180.0)
    cos = Jet(np.cos(r), -np.sin(r) * math.pi / 180.0)
    md = ml = ms = zl = xl = 0.0
    for s in sails:
        a = s.rows["awa_deg"]
        cl_i, cd_i = pchip_jet(a, s.rows["cl"], x), pchip_jet(a, s.rows["cd"], x)
        md = md + s.weight * s.z_ce_m * cl_i
        ml = ml - s.weight * s.z_ce_m * cd_i
        ms = ms + s.weight * s.x_ce_m * (cd_i * sin + cl_i * cos)
        zl, xl = zl + s.weight * s.z_ce_m * cl_i, xl + s.weight * s.x_ce_m * cl_i
    if profile:  # the added induced drag acts at the lift-weighted centre of effort
        ml = ml - ce * cl * zl
        ms = ms + ce * cl * sin * xl
    how = "derived: m = r x c / sqrt(A_ref) with each sail's [[windtunnel.sail]] z_ce_m, x_ce_m (cs = 0)"
    return {"md": (1.0 / root) * md, "ml": (1.0 / root) * ml, "ms": (1.0 / root) * ms}, how


def positive_lift_range(x, cl: Jet) -> tuple[float, float]:
    """Longest run of breakpoints with positive lift: where ``vce = md / cl`` has a meaning."""
    ok = np.append(cl.v > 0, False)
    best, start = (0, -1), None
    for i, flag in enumerate(ok):
        if flag and start is None:
            start = i
        elif not flag and start is not None:
            if i - start > best[1] - best[0] + 1:
                best = (start, i - 1)
            start = None
    if best[1] <= best[0]:
        raise errors.FitError("aero", "the tabulated lift is nowhere positive over two breakpoints")
    return float(x[best[0]]), float(x[best[1]])


# --------------------------------------------------------------------------- #
# The stage's tabulated path
# --------------------------------------------------------------------------- #
def table_points(tables: tuple[records.Table, ...]) -> pd.DataFrame:
    """All rows of the tables with ``file`` and ``line``; refuses depowered rows (a table is one trim)."""
    frames = []
    for t in tables:
        if t.kind not in ("windtunnel-table", "windtunnel-coefficients"):
            raise errors.DataError(t.path, "noise_free = true takes coefficient tables (awa_deg, cl, cd), "
                                   "not balance forces: forces are measurements, smooth them")
        f = t.frame.copy()
        for col in ("flat", "twist_deg"):
            if col in f.columns and not np.all(f[col].fillna({"flat": 1.0, "twist_deg": 0.0}[col])
                                               == {"flat": 1.0, "twist_deg": 0.0}[col]):
                raise errors.DataError(t.path, f"a noise-free table is one trim: '{col}' must be the reference "
                                       "trim throughout", column=col)
        f["file"] = t.path
        f["line"] = np.asarray(t.lines, dtype=np.int64)
        frames.append(f)
    return pd.concat(frames, ignore_index=True)


def fit_tabulated_set(p: pd.DataFrame, sail_set: str, boat: records.BoatConfig,
                      config: records.WindtunnelConfig, twist: dict | None, twist_missing_reason: str | None):
    """One sail set of noise-free tables: ``(model document, QA document, notes)``."""
    model = f"aero/{sail_set}"
    area, s_g = boat.reference_area_m2, boat.geometric_span_m
    sails = sail_tables(p, sail_set, config, area)
    x = breakpoints(sails)
    jets = {c: [pchip_jet(s.rows["awa_deg"], s.rows[c], x) for s in sails] for c in ("cl", "cd")}
    cl = sum(s.weight * j for s, j in zip(sails, jets["cl"]))
    cd_p = sum(s.weight * j for s, j in zip(sails, jets["cd"]))
    on_table = table_angles(sails, x)
    span = set_span(x, cl, cd_p, on_table, config=config, boat=boat, model=model)
    profile = config.drag_in_table == "profile"
    cd = cd_p + span["ce"] * cl * cl if profile else cd_p
    moments, moments_how = set_moments(sails, x, cl, ce=span["ce"], profile=profile, reference_area_m2=area,
                                       model=model)
    splines = {"cl": hermite_bspline(x, cl), "cd": hermite_bspline(x, cd),
               **{m: hermite_bspline(x, moments[m]) for m in MOMENTS}}
    rng = positive_lift_range(x, cl)
    vce = aero.fit_vce(lambda g: _evaluate(splines["cl"], g), lambda g: _evaluate(splines["md"], g), rng,
                       reference_area_m2=area, geometric_span_m=s_g, model=model)
    grid = vce["awa_deg"]
    curves = {c: _evaluate(splines[c], grid) for c in aero.SMOOTHED}
    has_cs = all("cs" in s.rows.columns and s.rows["cs"].notna().all() for s in sails)
    cs_values = np.concatenate([s.weight * s.rows["cs"].to_numpy() for s in sails]) if has_cs else np.zeros(1)
    cs = {"value": float(cs_values.mean()) if has_cs else 0.0, "stderr": 0.0, "n_points": int(has_cs and cs_values.size),
          "source": "mean of the tabulated cs" if has_cs else "not tabulated: 0 (no vertical force stated)"}
    notes = []
    if rng != (float(x[0]), float(x[-1])):
        notes.append(f"{model}: valid over AWA [{rng[0]:g}, {rng[1]:g}] deg, where the tabulated lift is positive "
                     f"(the sails share [{x[0]:g}, {x[-1]:g}]; vce = md / cl needs lift)")
    settings = {"fit": "tabulated, noise-free: PCHIP per sail (Fritsch & Carlson 1980), no smoothing and "
                       "no outlier rejection; sails combined by area, c = sum c_i A_i / A_ref",
                "storage": "cubic Hermite as a B-spline with double knots (exact)",
                "refine_deg": REFINE_DEG, "drag_in_table": config.drag_in_table, "moments": moments_how,
                "sails": [{"name": s.name, "area_fraction": s.weight, "z_ce_m": s.z_ce_m, "x_ce_m": s.x_ce_m}
                          for s in sails]}
    doc = aero.model_document(
        sail_set, rng, splines, cs, vce["scale"], boat, config,
        effective_span={**{k: v for k, v in span.items() if k != "fit"}, "source_sail_set": sail_set},
        twist=aero.twist_document(sail_set, twist, twist_missing_reason, grid, curves["cl"]), settings=settings)
    if profile:
        doc["settings"]["cd"] = "table cd (profile) + CE cl**2 (induced, eq. 1 and 7)"
    inside = on_table & (x >= rng[0]) & (x <= rng[1])
    qa = _table_qa(sail_set, sails, splines, span, grid, curves, vce["vce"], x, cd_p, inside, cl)
    return doc, qa, notes


def _table_qa(sail_set, sails, splines, span, grid, curves, vce, x, cd_p, on_table, cl) -> dict:
    """Table values beside the pack's curves (reproduction), the combined table points, the curves."""
    per_sail = {}
    for s in sails:
        a = s.rows["awa_deg"].to_numpy()
        fit = {c: pchip_jet(a, s.rows[c], a).v for c in ("cl", "cd")}
        per_sail[s.name] = {"file": [str(v) for v in s.rows["file"]], "line": [int(v) for v in s.rows["line"]],
                            "area_fraction": s.weight, "awa_deg": jsonable(a),
                            **{c: jsonable(s.rows[c]) for c in ("cl", "cd")},
                            "max_abs_reproduction_error": {
                                c: float(np.max(np.abs(fit[c] - s.rows[c].to_numpy()))) for c in ("cl", "cd")}}
    doc = {"kind": "aero-qa", "sail_set": sail_set, "method": "tabulated (noise-free): exact PCHIP",
           "sails": per_sail,
           # The set's values at the table angles (each sail's value, or its PCHIP where only the other
           # sail has a point there), combined by area: what the report plots as the set's points.
           "points": {"awa_deg": jsonable(x[on_table]), "cl": jsonable(cl.v[on_table]),
                      "cd": jsonable(_evaluate(splines["cd"], x[on_table])),
                      "cd_table": jsonable(cd_p.v[on_table]),
                      "note": "sails combined by area at every table angle inside the validity range"},
           "curves": {"awa_deg": jsonable(grid), **{c: jsonable(curves[c]) for c in aero.SMOOTHED},
                      "vce": jsonable(vce), "profile_cd": jsonable(curves["cd"] - span["ce"] * curves["cl"] ** 2)},
           "effective_span": {k: v for k, v in span.items() if k != "fit"},
           "outliers": []}
    if "fit" in span:
        doc["drag_polar"] = {"fit": span["fit"], "linear_awa_deg": span["linear_awa_deg"]}
    return doc


def fit_tabulated(tables, boat: records.BoatConfig, config: records.WindtunnelConfig, twist: dict | None,
                  twist_missing_reason: str | None = None) -> records.StageOutput:
    """The aero stage on noise-free tables: one exact model and QA document per sail set."""
    pts = table_points(tables)
    models, qa, notes = {}, {}, []
    for s in sorted(pts["sail_set"].unique()):
        doc, q, n = fit_tabulated_set(pts[pts["sail_set"] == s], s, boat, config, twist, twist_missing_reason)
        models[f"aero/{s}"], qa[f"aero/{s}"] = doc, q
        notes.extend(n)
    return records.StageOutput(models=models, qa=qa, notes=tuple(notes))
