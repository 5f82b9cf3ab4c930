"""Sail aerodynamics: balance forces to smoothed 6-DOF coefficients, effective span, depowering.

Seed 000 sec. 4 (eq. 3-16) implemented as pure functions; :func:`fit_aero` is
the stage entry point and returns one model document and one QA document per
sail set (keys ``"aero/<sail_set>"``). The reader side is
:class:`coefpack.pipeline.pack.models.aero.AeroModel` (numpy only).

Reduction (eq. 3-5)
    ``c = F / (q A_m)`` and ``m = M / (q A_m**1.5)`` with ``q = 0.5 rho AWS**2``
    (``rho`` per row) and the model-scale reference area
    ``A_m = A_ref / model_scale**2``, ``A_ref = 0.5 (E P + I J)``. Coefficients
    are scale-free, so the full-scale model uses them as they are.

Centre of effort (eq. 10, 15)
    In the DLS axes of the contract the moment about the D (flow) axis through
    the balance origin is produced by the horizontal force perpendicular to
    the flow, the lift ``F_L``, acting at the height ``z_ce`` of its centre of
    effort: ``M_D = z_ce F_L`` (``F_D`` and ``F_S`` are parallel to, or pass
    through, the axes that would pair them with a height: ``F_D`` gives
    ``M_L``, ``F_S`` gives no moment about the D axis from a point on the S
    axis). This is also the contract's definition of ``z_ce_m`` for the
    vortex-lattice stage (moment of the lift about the flow-direction axis
    over the lift), so the twist rate ``dvce/dtwist`` and ``vce_wt`` are the same
    quantity. With eq. 3-4, ``z_ce = (md / cl) sqrt(A_ref)`` (scale-free), and
    normalized by the geometric span as eq. 10 states::

        vce_wt(AWA) = md(AWA) / cl(AWA) * sqrt(A_ref) / S_G

    evaluated from the two smoothed curves, so that ``md = cl vce S_G /
    sqrt(A_ref)`` holds exactly. The sign convention this implies is the one of
    eq. 15-16 (moment = force times height, positive for lift above the
    origin); data with a negative centre of effort are refused.

Depowering (eq. 11-13)
    Eq. 12 as printed, ``cd + CE cl**2 flat**2 + ...``, adds the induced drag to
    a wind-tunnel drag that already contains it (seed 000 calls the measured
    drag ``c_D0`` in sec. 4.2; the Hazen form it comes from, seed 002 eq. 19,
    adds ``CE flat**2 cl**2`` to the *parasitic* drag). The induced part scales
    with the square of the lift actually carried, ``flat cl``. Writing the
    tunnel drag as ``cd_wt = cd_p + CE cl**2`` (eq. 1 with eq. 7) and keeping
    the profile part ``cd_p``::

        cd_sailed = cd_p + CE (flat cl)**2 + dcd/dtwist twist
                  = cd_wt - CE cl**2 (1 - flat**2) + dcd/dtwist twist

    Twist rates are each sail set's own (the lattice of that set's sails at its
    reference lift) and hold only over the tunnel AWA where the set carries
    that lift (:func:`twist_awa_range`), never past the beam.

    So ``flat = 1, twist = 0`` returns ``cd_wt`` exactly, and the drag removed
    by flattening is ``CE cl**2 (1 - flat**2)``. Lift, ``cs`` and the three
    moments scale with ``flat`` (eq. 11, 13 and the text after them), which
    leaves ``vce`` unchanged by ``flat``; twist lowers it by eq. 10. The
    moment shift of the lowered centre of effort (eq. 15-16) is applied by
    the reader (``sailed``, the ``md``/``ml`` lines of :data:`DEPOWERING`) in the
    sail axes with the lever ``S_G dvce/dtwist twist``: the paper
    writes ``S_E`` there but defines it as "the distance from the main headboard
    to the water surface", which is ``S_G``, the length ``vce`` is normalized
    by; the effective span would under-correct by ``1 - S_E/S_G`` (28 %).

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
* seed 002: C. Boehm and K. Graf, "Coupling of RANSE-CFD with VPP methods: from the numerical
    tank to virtual boat testing", 2nd Int. Conf. on Innovation in High Performance Sailing Yachts,
    Lorient, 2010.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from threadpoolctl import threadpool_limits

from coefpack.pipeline import errors, records
from coefpack.pipeline.pack import numerics
from coefpack.pipeline.stages.aero_smoothing import (  # noqa: F401  (the stage's public names)
    COEFFICIENTS, SMOOTHED, DEGREE, GRID_STEP_DEG, HUBER_C, MAX_SEGMENTS, OUTLIER_Z, SmoothFit, curvature_penalty, design_matrix,
    reml_fit, smooth_coefficient, spline_knots)
from coefpack.pipeline.stages.aero_qa import qa_document
from coefpack.pipeline.stages.aero_span import (  # noqa: F401
    MIN_SPAN_POINTS, SpanFit, fit_effective_span, has_span_points, span_points, uncertainty_document)

# --------------------------------------------------------------------------- #
# Settings (recorded in every model document)
# --------------------------------------------------------------------------- #
FORCE_COLUMNS = ("awa_deg", "aws_mps", "fd_n", "fl_n", "fs_n", "md_nm", "ml_nm", "ms_nm")

_UNITS = {
    "awa_deg": "deg", "cl": "1", "cd": "1", "cs": "1", "ml": "1", "md": "1", "ms": "1",
    "vce": "1 (height of the centre of effort over geometric_span_m)",
    "z_ce_m": "m", "dz_ce_m": "m", "flat": "1", "twist_deg": "deg",
    "effective_span_m": "m", "ce": "1", "span_ratio": "1",
    "reference_area_m2": "m^2", "geometric_span_m": "m",
    "dcd_dtwist_per_deg": "1/deg", "dvce_dtwist_per_deg": "1/deg",
}


# --------------------------------------------------------------------------- #
# Reduction (eq. 3-5)
# --------------------------------------------------------------------------- #
def force_coefficients(fd_n, fl_n, fs_n, md_nm, ml_nm, ms_nm, aws_mps, rho_kgm3,
                       reference_area_m2: float, model_scale: float) -> dict:
    """Balance forces and moments at model scale to coefficients (seed 000 eq. 3-5).

    Parameters
    ----------
    fd_n, fl_n, fs_n : array_like
        Drag, lift and spanwise force in the DLS axes, N (model scale).
    md_nm, ml_nm, ms_nm : array_like
        Moments about the D, L and S axes through the balance origin, N m.
    aws_mps : array_like
        Tunnel reference speed, m/s.
    rho_kgm3 : array_like
        Air density of each point, kg/m^3.
    reference_area_m2 : float
        Full-scale ``A_ref = 0.5 (E P + I J)``, m^2.
    model_scale : float
        Full-scale length over model length.

    Returns
    -------
    dict
        ``cl, cd, cs, ml, md, ms`` as float arrays (dimensionless).
    """
    area_m = reference_area_m2 / model_scale ** 2          # model-scale A_ref
    q = 0.5 * np.asarray(rho_kgm3, float) * np.asarray(aws_mps, float) ** 2
    force = q * area_m
    moment = q * area_m ** 1.5
    return {
        "cd": np.asarray(fd_n, float) / force,
        "cl": np.asarray(fl_n, float) / force,
        "cs": np.asarray(fs_n, float) / force,
        "md": np.asarray(md_nm, float) / moment,
        "ml": np.asarray(ml_nm, float) / moment,
        "ms": np.asarray(ms_nm, float) / moment,
    }


def reduce_forces(table: records.Table, boat: records.BoatConfig, model_scale: float) -> pd.DataFrame:
    """One wind-tunnel table to a frame of coefficients, one row per point.

    Force tables (``kind == "windtunnel-forces"``) go through
    :func:`force_coefficients` with each row's ``rho_kgm3`` (``boat.rho_air_kgm3``
    where the column is absent); coefficient tables pass through.

    Returns
    -------
    pandas.DataFrame
        Columns ``sail_set, awa_deg, cl, cd, cs, ml, md, ms, flat, twist_deg,
        file, line``; ``flat`` is 1 and ``twist_deg`` 0 where the file has no
        such column (the reference trim: sheeted for maximum drive).

    Raises
    ------
    errors.DataError
        Non-positive speed or density, or a table of unknown kind.
    """
    f = table.frame
    n = len(f)
    lines = np.asarray(table.lines, dtype=np.int64) if table.lines is not None else np.arange(2, n + 2)
    if table.kind == "windtunnel-forces":
        for col in FORCE_COLUMNS:
            if col not in f.columns:
                raise errors.DataError(table.path, f"force table without column '{col}'", column=col)
        rho = (f["rho_kgm3"].to_numpy(float) if "rho_kgm3" in f.columns
               else np.full(n, boat.rho_air_kgm3))
        rho = np.where(np.isfinite(rho), rho, boat.rho_air_kgm3)
        for col, values in (("aws_mps", f["aws_mps"].to_numpy(float)), ("rho_kgm3", rho)):
            bad = np.flatnonzero(~(values > 0))
            if bad.size:
                raise errors.DataError(table.path, f"must be positive, got {values[bad[0]]:g}",
                                       line=int(lines[bad[0]]), column=col)
        coef = force_coefficients(f["fd_n"], f["fl_n"], f["fs_n"], f["md_nm"], f["ml_nm"], f["ms_nm"],
                                  f["aws_mps"], rho, boat.reference_area_m2, model_scale)
    elif table.kind == "windtunnel-coefficients":
        for col in ("awa_deg",) + COEFFICIENTS:
            if col not in f.columns:
                raise errors.DataError(table.path, f"coefficient table without column '{col}'", column=col)
        coef = {c: f[c].to_numpy(float) for c in COEFFICIENTS}
    else:
        raise errors.DataError(table.path, f"not a wind-tunnel table (kind '{table.kind}')")
    sail_set = (f["sail_set"].astype(str).to_numpy() if "sail_set" in f.columns
                else np.full(n, table.path.rsplit("/", 1)[-1].rsplit(".", 1)[0]))
    out = pd.DataFrame({"sail_set": sail_set, "awa_deg": f["awa_deg"].to_numpy(float)})
    for c in COEFFICIENTS:
        out[c] = np.asarray(coef[c], float)
    out["flat"] = f["flat"].to_numpy(float) if "flat" in f.columns else 1.0
    out["twist_deg"] = f["twist_deg"].to_numpy(float) if "twist_deg" in f.columns else 0.0
    out["flat"] = out["flat"].fillna(1.0)
    out["twist_deg"] = out["twist_deg"].fillna(0.0)
    out["file"] = table.path
    out["line"] = lines
    return out


# --------------------------------------------------------------------------- #
# Centre of effort (eq. 10)
# --------------------------------------------------------------------------- #
def vce_scale(reference_area_m2: float, geometric_span_m: float) -> float:
    """Factor ``sqrt(A_ref) / S_G`` with ``vce = scale * md / cl`` (see the module docstring)."""
    return math.sqrt(reference_area_m2) / geometric_span_m


def fit_vce(cl: SmoothFit, md: SmoothFit, awa_range, *, reference_area_m2: float,
            geometric_span_m: float, model: str = "aero") -> dict:
    """``vce_wt(AWA) = md / cl * sqrt(A_ref) / S_G`` from the smoothed curves, checked.

    Parameters
    ----------
    cl, md : SmoothFit
        Smoothed lift and heeling-moment (about the D axis) coefficients.
    awa_range : (float, float)
        Range the curves are valid over, deg.
    reference_area_m2, geometric_span_m : float
        ``A_ref`` (m^2) and ``S_G`` (m).

    Returns
    -------
    dict
        ``scale`` (``sqrt(A_ref)/S_G``), ``awa_deg`` grid and ``vce`` on it.

    Raises
    ------
    errors.FitError
        Where the smoothed lift is not positive (the ratio has no meaning) or
        the centre of effort comes out below the balance origin (the moment
        sign convention disagrees with eq. 15-16 / the contract's ``z_ce``).
    """
    lo, hi = awa_range
    grid = np.arange(lo, hi + 0.5 * GRID_STEP_DEG, GRID_STEP_DEG)
    grid[-1] = min(grid[-1], hi)
    clg, mdg = cl(grid), md(grid)
    if np.min(clg) <= 0:
        a = grid[int(np.argmin(clg))]
        raise errors.FitError(model, f"vce = md/cl is undefined: the smoothed lift is {np.min(clg):.3g} "
                                     f"<= 0 at AWA {a:g} deg")
    scale = vce_scale(reference_area_m2, geometric_span_m)
    vce = scale * mdg / clg
    if np.median(vce) <= 0:
        raise errors.FitError(model, f"the centre of effort md/cl*sqrt(A_ref)/S_G is negative "
                                     f"(median {np.median(vce):.3g}): md must be the moment of the lift "
                                     f"about the D axis taken positive for lift above the balance origin "
                                     f"(seed 000 eq. 15-16); the data use the opposite sign")
    return {"scale": scale, "awa_deg": grid, "vce": vce}


# --------------------------------------------------------------------------- #
# The stage
# --------------------------------------------------------------------------- #
DEFAULT_TWIST_MISSING = ("the vortex-lattice stage did not run or gave no twist rates "
                         "(no [sailplan] section in campaign.toml, or its fit failed)")


#: What the reader's ``sailed(awa, flat, twist_deg)`` computes, in its order (tunnel values on the
#: right-hand side; ``cl, cd`` in the moment lines are the sailed ones). Twist terms only where the
#: rates hold (``twist.validity``), else twist 0 is required or the point is flagged.
DEPOWERING = {
    "cl": "cl * flat", "cs": "cs * flat", "ms": "ms * flat",
    "cd": "cd - ce * cl**2 * (1 - flat**2) + dcd_dtwist_per_deg * twist_deg",
    "vce": "vce + dvce_dtwist_per_deg * twist_deg",
    "dz_ce_m": "geometric_span_m * dvce_dtwist_per_deg * twist_deg",
    "md": "md * flat + cl_sailed * dz_ce_m / sqrt(reference_area_m2)",
    "ml": "ml * flat - cd_sailed * dz_ce_m / sqrt(reference_area_m2)",
    "note": "python expressions of the tunnel curves at the AWA; cl_sailed, cd_sailed are the lines above; "
            "cd acts along the apparent wind (the sail's own drag axis); dz_ce_m is the lever of eq. 15-16; "
            "the twist terms count only inside twist.validity (else twist_deg must be 0)",
}


def fit_aero(tables: tuple[records.Table, ...], boat: records.BoatConfig,
             config: records.WindtunnelConfig, twist: dict | None,
             twist_missing_reason: str | None = None) -> records.StageOutput:
    """The aero stage: wind-tunnel tables to one model and one QA document per sail set.

    Parameters
    ----------
    tables : tuple of records.Table
        Wind-tunnel tables (kinds ``windtunnel-forces`` / ``windtunnel-coefficients``);
        a file may hold several sail sets and a set may span several files.
    boat : records.BoatConfig
        Rig dimensions (``A_ref``, ``S_G``) and default air density.
    config : records.WindtunnelConfig
        ``model_scale`` and ``linear_awa_deg``.
    twist : dict of str to records.TwistRates, or None
        Twist rates from the vortex-lattice stage (eq. 9-10) per sail set, each
        from that set's own sails; a set without an entry, and every set when
        ``None`` (then with ``twist_missing_reason``), stores them as missing.
    twist_missing_reason : str, optional
        Why the rates are missing (stored in the pack, raised by the reader).

    Returns
    -------
    records.StageOutput
        ``models`` and ``qa`` keyed ``"aero/<sail_set>"``.

    Raises
    ------
    errors.FitError
        A set that cannot be smoothed, no set with enough points for the
        effective span, or an ill-posed span fit (see :func:`fit_effective_span`).
    errors.DataError
        Bad rows (see :func:`reduce_forces`).
    """
    # One BLAS thread, as in every fit: sums do not depend on the core count (docs/architecture.md).
    with threadpool_limits(limits=1, user_api="blas"):
        return _fit_sail_sets(tables, boat, config, twist, twist_missing_reason)


def _fit_sail_sets(tables, boat, config, twist, twist_missing_reason) -> records.StageOutput:
    """:func:`fit_aero` inside its thread limit."""
    if config.noise_free:  # published tables: fitted exactly, never smoothed (aero_table.py)
        from coefpack.pipeline.stages.aero_table import fit_tabulated

        return fit_tabulated(tuple(t for t in tables if len(t.frame)), boat, config, twist, twist_missing_reason)
    frames = [reduce_forces(t, boat, config.model_scale) for t in tables if len(t.frame)]
    if not frames:
        raise errors.FitError("aero", "no wind-tunnel points")
    pts = pd.concat(frames, ignore_index=True)
    reference = (pts["flat"].to_numpy() == 1.0) & (pts["twist_deg"].to_numpy() == 0.0)
    sets = sorted(pts["sail_set"].unique())
    fits = {s: _smooth_set(pts[(pts["sail_set"].to_numpy() == s) & reference].reset_index(drop=True), s)
            for s in sets}
    spans, donor = _span_fits(fits, config, boat)
    lo, hi = sorted(map(float, config.linear_awa_deg))
    models, qa, notes = {}, {}, []
    for s in sets:
        key = f"aero/{s}"
        p, smooth = fits[s]
        src = s if s in spans else donor
        span = spans[src]
        if src != s:
            notes.append(f"{key}: fewer than {MIN_SPAN_POINTS} points in linear_awa_deg "
                         f"[{lo:g}, {hi:g}]; uses the effective span of sail set '{src}'")
        a = p["awa_deg"].to_numpy()
        rng = (float(a.min()), float(a.max()))
        vce = fit_vce(smooth["cl"], smooth["md"], rng, reference_area_m2=boat.reference_area_m2,
                      geometric_span_m=boat.geometric_span_m, model=key)
        cs_values = p["cs"].to_numpy()
        cs = {"value": float(cs_values.mean()),
              "stderr": float(cs_values.std(ddof=1) / math.sqrt(cs_values.size)) if cs_values.size > 1 else 0.0,
              "n_points": int(cs_values.size)}
        grid = vce["awa_deg"]
        curves = {c: smooth[c](grid) for c in SMOOTHED}
        # Drag left when the induced part is removed: negative means CE overstates the
        # induced drag at that angle (flattening there would remove more drag than there is).
        profile = curves["cd"] - span.ce * curves["cl"] ** 2
        models[key] = model_document(
            s, rng, {c: smooth[c].spline for c in SMOOTHED}, cs, vce["scale"], boat, config,
            effective_span={"effective_span_m": span.effective_span_m,
                            "effective_span_stderr_m": span.effective_span_stderr_m,
                            "ce": span.ce, "ce_stderr": span.ce_stderr,
                            "span_ratio": span.span_ratio, "span_ratio_stderr": span.span_ratio_stderr,
                            "source_sail_set": src, "linear_awa_deg": [lo, hi], "fit": span.to_dict()},
            twist=twist_document(s, twist, twist_missing_reason, grid, curves["cl"]), settings=SMOOTHING_SETTINGS,
            smoothing={c: smooth[c].summary() for c in SMOOTHED})
        models[key]["uncertainty"] = uncertainty_document(
            span, {c: smooth[c].posterior_factor() for c in SMOOTHED}, cs["stderr"], models[key]["twist"])
        qa[key] = qa_document(sail_set=s, points=p, smoothers=smooth, span=span, span_source_sail_set=src,
                              awa_grid_deg=grid, curves=curves, vce_curve=vce["vce"], cs=cs, profile_cd=profile,
                              depowered_points=pts[(pts["sail_set"].to_numpy() == s) & ~reference],
                              linear_awa_deg=(lo, hi))
        if np.min(profile) < 0:
            notes.append(f"{key}: cd - CE cl**2 is negative (min {np.min(profile):.3g}) somewhere in "
                         f"[{rng[0]:g}, {rng[1]:g}] deg: full flattening would remove more drag than measured")
    return records.StageOutput(models=models, qa=qa, notes=tuple(notes))


SMOOTHING_SETTINGS = {
    "degree": DEGREE, "knots": "every distinct AWA (quantiles above max_segments)",
    "penalty": "integral of the squared second derivative", "max_segments": MAX_SEGMENTS,
    "smoothing_parameter": "REML", "robust_loss": f"Huber c={HUBER_C}",
    "outlier_rule": f"|standardized residual| > {OUTLIER_Z} robust std: rejected", "constraints": {"cd": ">= 0"},
    "span_estimator": "cd = cd0 + k cl_s**2 + k_t (cl**2 - cl_s**2), cl_s smoothed (AWA as instrument); "
                      "jackknife standard error",
    "min_span_points": MIN_SPAN_POINTS,
}


def _smooth_set(p: pd.DataFrame, s: str):
    """The reference-trim points of one set and their five smoothed curves (sec. 4.2)."""
    model = f"aero/{s}"
    if len(p) == 0:
        raise errors.FitError(model, "no point at the reference trim (flat = 1, twist = 0)")
    a = p["awa_deg"].to_numpy()
    return p, {c: smooth_coefficient(a, p[c].to_numpy(), lower_bound=0.0 if c == "cd" else None, name=c,
                                     model=model) for c in SMOOTHED}


def _span_fits(fits: dict, config: records.WindtunnelConfig, boat: records.BoatConfig):
    """Own span fit of every set with the points (outliers of cl or cd left out), and the donor set.

    A set without the points borrows the span of the set with the most points in the range
    (seed 000 applies one ``S_E`` to all angles).
    """
    spans, own = {}, {}
    for s, (p, smooth) in fits.items():
        clean = ~(smooth["cl"].outlier | smooth["cd"].outlier)
        a = p["awa_deg"].to_numpy()[clean]
        if has_span_points(a, config.linear_awa_deg):
            own[s] = int(span_points(a, config.linear_awa_deg).sum())
            rows = np.flatnonzero(clean)[span_points(a, config.linear_awa_deg)]
            spans[s] = fit_effective_span(a, p["cl"].to_numpy()[clean], smooth["cl"](a),
                                          p["cd"].to_numpy()[clean], linear_awa_deg=config.linear_awa_deg,
                                          reference_area_m2=boat.reference_area_m2,
                                          geometric_span_m=boat.geometric_span_m, model=f"aero/{s}",
                                          cl_downdate=smooth["cl"].downdate(rows))
    if not own:
        lo, hi = sorted(map(float, config.linear_awa_deg))
        counts = ", ".join(f"{s}: {int(span_points(p['awa_deg'], config.linear_awa_deg).sum())}"
                           for s, (p, _) in fits.items())
        raise errors.FitError("aero", f"effective span: no sail set has at least {MIN_SPAN_POINTS} points "
                                      f"at 3 angles in linear_awa_deg [{lo:g}, {hi:g}] ({counts})")
    return spans, sorted(own, key=lambda s: (-own[s], s))[0]


def model_document(sail_set: str, awa_range, splines: dict, cs: dict, vce_scale_value: float,
                   boat: records.BoatConfig, config: records.WindtunnelConfig, *, effective_span: dict,
                   twist: dict, settings: dict, **extra) -> dict:
    """The ``aero`` model document the reader loads (smoothed and tabulated sets alike)."""
    return {
        "kind": "aero", "name": sail_set, "sail_set": sail_set,
        "units": dict(sorted(_UNITS.items())),
        "validity": numerics.Validity(("awa_deg",), [awa_range[0]], [awa_range[1]]).to_dict(),
        "curves": {c: splines[c].to_dict() for c in SMOOTHED},
        "cs": cs, "vce": {"definition": "vce = scale * md / cl", "scale": vce_scale_value},
        "reference_area_m2": float(boat.reference_area_m2), "geometric_span_m": float(boat.geometric_span_m),
        "model_scale": float(config.model_scale),
        "effective_span": effective_span, "twist": twist, "settings": settings,
        "depowering": DEPOWERING, **extra,
    }


MAX_TWIST_AWA_DEG = 90.0  # beyond the beam the drag axis points forward: an added drag would be drive
DEFAULT_CL_HALF_BAND = 0.2  # = twist.CL_SENSITIVITY, the lift band around cl_ref the twist QA checks


def twist_awa_range(awa_deg, cl, cl_range) -> tuple[float, float] | None:
    """AWA range (deg) where a sail set's tunnel lift lies in the lift range its twist rates hold for.

    The rates are computed in the lattice at constant lift ``cl_ref`` (docs/twist.md) and
    checked at ``cl_ref -+ 0.2`` (``cl_range``), so they describe the set where it carries
    that lift. The range is the run of consecutive grid angles with ``cl`` inside
    ``cl_range`` that holds the angle closest to ``cl_ref``, capped at
    :data:`MAX_TWIST_AWA_DEG` (past the beam the tunnel's drag axis points forward and
    the drag increment of eq. 9 would act as drive). ``None`` when no angle qualifies.
    """
    a = np.asarray(awa_deg, float)
    c = np.asarray(cl, float)
    lo, hi = (float(v) for v in cl_range)
    ok = (c >= lo) & (c <= hi) & (a <= MAX_TWIST_AWA_DEG)
    if not ok.any():
        return None
    best = int(np.argmin(np.where(ok, np.abs(c - 0.5 * (lo + hi)), np.inf)))
    start = best
    while start > 0 and ok[start - 1]:
        start -= 1
    end = best
    while end < a.size - 1 and ok[end + 1]:
        end += 1
    return float(a[start]), float(a[end])


def twist_document(sail_set: str, twist: dict | None, reason: str | None, grid, cl) -> dict:
    """The ``twist`` object of one set's model document: its own rates and where they hold, or why none."""
    if twist is None:
        return {"available": False, "missing_reason": reason or DEFAULT_TWIST_MISSING}
    rates = twist.get(sail_set)
    if rates is None:
        named = ", ".join(f"'{k}' ({' + '.join(v.surfaces)})" for k, v in sorted(twist.items()))
        return {"available": False,
                "missing_reason": f"no [[sailplan.sail_set]] is named '{sail_set}': the vortex lattice was solved "
                                  f"for {named} only, so this set's own sails (a gennaker, say) are not in the "
                                  "sail plan; rates of other sails at another trim do not apply to it"}
    # Rates made before they carried their lift range: the band the twist stage checks (CL_SENSITIVITY).
    cl_range = (tuple(float(v) for v in rates.cl_range)
                or (float(rates.cl_ref) - DEFAULT_CL_HALF_BAND, float(rates.cl_ref) + DEFAULT_CL_HALF_BAND))
    awa = twist_awa_range(grid, cl, cl_range)
    if awa is None:
        return {"available": False,
                "missing_reason": f"the tunnel lift of '{sail_set}' never lies in [{cl_range[0]:g}, "
                                  f"{cl_range[1]:g}] below AWA {MAX_TWIST_AWA_DEG:g} deg, the lift its twist "
                                  f"rates (cl_ref {rates.cl_ref:g}) hold for"}
    return {"available": True, "sail_set": sail_set, "surfaces": list(rates.surfaces),
            "dcd_dtwist_per_deg": float(rates.dcd_dtwist_per_deg),
            "dvce_dtwist_per_deg": float(rates.dvce_dtwist_per_deg),
            "dcd_dtwist_stderr": float(rates.dcd_dtwist_stderr),
            "dvce_dtwist_stderr": float(rates.dvce_dtwist_stderr),
            "dcd_dvce_dtwist_covariance": float(rates.dcd_dvce_dtwist_covariance),
            "cl_ref": float(rates.cl_ref), "awa_deg": float(rates.awa_deg),
            "r2_cd": float(rates.r2_cd), "r2_vce": float(rates.r2_vce),
            "twist_range_deg": [float(t) for t in rates.twist_range_deg],
            "validity": {"awa_deg": list(awa), "cl": list(cl_range),
                         "twist_deg": [float(t) for t in rates.twist_range_deg],
                         "meaning": "the reader applies the rates only at these tunnel AWA (where this set's "
                                    "smoothed lift lies in the cl range, at most 90 deg) and twists; "
                                    "awa_deg of the rates is the lattice's inviscid trim angle, not a tunnel AWA"}}
