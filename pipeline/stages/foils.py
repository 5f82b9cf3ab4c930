"""Foil force-area regressions (seed 000 sec. 6, eq. 17-20).

The CFD forces of one foil (daggerboard, rudder ...) are normalized into force
areas (eq. 17)::

    A = F / (0.5 * rho_water * u**2)                                  [m^2]

and each force area is fitted by least squares in exactly the form of
eq. 18-20::

    AL = (AL0 + dAL_dLW LW + dAL_dpitch pitch)
         * (1 - l_f fly/1000 mm) * (u / 10 m/s)**l_u                   (18)
    AS = (AS0 + dAS_dLW LW + dAS_dpitch pitch)
         * (1 - s_f fly/1000 mm) * (u / 10 m/s)**s_u                   (19)
    AD = (AD0 + dAD_dLW LW + dAD_dpitch pitch + d2AD_dLW2 LW**2
          + d2AD_dpitch2 pitch**2 + d2AD_dLWdpitch LW pitch)
         * (1 - d_f fly/1000 mm) * (u / 10 m/s)**d_u                   (20)

with LW (leeway) and pitch in degrees and fly in mm. The OCR of the seed
renders ``l_f`` as "I_f"; it is the lift's fly-height factor, the counterpart
of ``s_f`` and ``d_f``. The quadratic drag coefficients are the regression
coefficients *as written in eq. 20*: they multiply ``LW**2``, ``pitch**2`` and
``LW*pitch`` directly, so ``d2AD_dLW2`` is half the mathematical second
derivative of AD.

Physical meaning for the VPP: forces are in the foil's drag-lift-span (DLS)
axes. For the semi-L daggerboards and T-rudders of a foiling catamaran, ``L``
is the horizontal side force of the vertical part of the foil (driven mostly by
leeway), ``S`` the spanwise force, which for these foils is the vertical lift
of the horizontal tip (driven mostly by pitch), and ``D`` the drag along the
flow. The fly-height factor models the loss of immersed span as the boat rises;
the speed exponent collects the remaining Reynolds/Froude dependence.

Method
------
For given fly and speed parameters ``theta = (f, e)`` the bracket is linear, so
the fit uses *variable projection* (Golub & Pereyra 1973; Kaufman's Jacobian):
the bracket coefficients are eliminated by linear least squares and only the
two nonlinear parameters are iterated (scipy ``least_squares``). The start
needs no hand tuning: for a fixed speed exponent the model is exactly linear
in ``beta`` and ``gamma = f * beta`` (the fly factor multiplied out), so a
1-D scan of the speed exponent over that lifted linear fit gives the start.

Physical bounds, imposed only where the data would break them:

* the fly factor ``1 - f fly/1000`` must stay non-negative over the validity
  range (a foil cannot make *negative* force for flying higher): a bound on
  ``f``;
* the drag bracket must stay non-negative over the validity box in
  (leeway, pitch): linear inequalities on the drag coefficients at a grid of
  points, tightened by exact cutting planes (the exact minimum of a quadratic
  on a rectangle), solved as a QP with cvxpy inside the projection.

Error model. CFD errors tend to scale with the force (mesh and convergence
errors are relative), and ordinary least squares then gives intervals that
cover the truth 78-99 % of the time instead of 95 %. After the ordinary fit,
Koenker's Breusch-Pagan test asks whether the squared residuals grow with the
fitted area; at p < 1e-3 the fit switches to weighted least squares with the
variance ``a^2 + (b A)^2`` (``a^2, b^2`` by non-negative least squares of the
squared residuals on ``[1, A^2]``; ``a`` floored at 5 % of the largest area's
error; two reweighting passes). The QA document says which model was used and
why (``error_model``).

Uncertainties come from the (weighted) Jacobian ``J`` of the full model at the
optimum and the residual variance ``s^2 = RSS_w / (n - p)``:
``cov = s^2 (J^T J)^-1``, 95 % intervals with Student's t on ``n - p`` degrees
of freedom. When a bound is active the coefficient is flagged ``bound_active``
and its interval is truncated to the feasible side (the linearized interval is
then only indicative). Studentized residuals are external (deleted) ones from
the Jacobian's hat matrix, in the weighted norm; cross validation is a seeded
10-fold refit with the same method, bounds and weights (its RMSE in m^2).
The residuals are also summarized per level of every input: a level whose
mean residual is more than 4 standard errors from zero is flagged as a
model-form misfit (a term eq. 18-20 do not have). An outer iteration that does
not converge is a FitError, never a silently accepted iterate.

Validity range: the box of the data in ``(u, LW, pitch, fly)``, cut to the
data's convex hull unless the cases form a full factorial (then the hull is the
box); the fraction of the box inside the hull is reported.

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from threadpoolctl import threadpool_limits

from .. import errors, records
from .foil_diagnostics import (check_identifiable, cross_validate, data_hull, finite_or_none, heteroscedasticity_test,
                               distinct_levels, residual_trends, studentized, t975, uncertainty, variance_weights)
from .foil_regression import (DRAG_TERMS, FLY_REF_MM, INPUTS, QUANTITIES, TERM_UNITS, U_REF_MPS, NotConverged,
                              Problem, design_matrix)

CV_FOLDS = 10
OUTLIER_T = 3.0
HETERO_P = 1e-3       # Koenker-Breusch-Pagan p below which the relative error model is used
IRLS_PASSES = 2
TREND_T = 4.0          # |mean residual| / its standard error at one input level: a model-form flag
REQUIRED = ("case_id",) + INPUTS + ("lift_n", "drag_n", "side_n")


# --------------------------------------------------------------------------- #
# The stage
# --------------------------------------------------------------------------- #
def force_areas(frame: pd.DataFrame, rho_water_kgm3: float) -> dict:
    """Force areas ``A = F / (0.5 rho u^2)`` of eq. 17, m^2, keyed ``al_m2, ad_m2, as_m2``."""
    q = 0.5 * float(rho_water_kgm3) * frame["u_mps"].to_numpy(float) ** 2
    return {qt.key: frame[qt.column].to_numpy(float) / q for qt in QUANTITIES}


def fit_foil(table: records.Table, config: records.FoilConfig, boat: records.BoatConfig,
             exclusions: tuple = (), *, cv_folds: int = CV_FOLDS) -> records.StageOutput:
    """Fit the force-area regressions of one foil (seed 000 eq. 17-20).

    Parameters
    ----------
    table : records.Table
        The foil's CFD matrix in canonical columns: ``case_id``, ``u_mps``
        (m/s), ``leeway_deg``, ``pitch_deg`` (deg), ``fly_mm`` (mm), ``lift_n``,
        ``drag_n``, ``side_n`` (N, foil DLS axes); optional ``heel_deg``.
        Unconverged cases are already removed.
    config : records.FoilConfig
        The foil's name and file.
    boat : records.BoatConfig
        ``rho_water_kgm3`` (kg/m^3) forms the force areas (eq. 17).
    exclusions : tuple of records.Exclusion
        Cases ingest left out (e.g. unconverged), reported in the QA document.
    cv_folds : int
        Folds of the cross validation (0 skips it; the coefficients do not
        depend on it).

    Returns
    -------
    records.StageOutput
        ``models["foil/<name>"]`` for :class:`coefpack.pipeline.pack.models.foil.FoilModel`
        and ``qa["foil/<name>"]`` for the report.

    Raises
    ------
    errors.DataError
        A required column is missing or a speed is not positive (file, line, column).
    errors.FitError
        The matrix cannot determine the coefficients (too few cases, a single
        speed or fly height, pitch and leeway varied together, a rank-deficient
        design), or the iteration does not converge.
    """
    # The linear algebra is small (at most a few hundred unknowns): BLAS
    # threads only contend for the cores (up to ten times slower on a busy
    # machine), and one thread gives the same bits whatever the core count.
    with threadpool_limits(limits=1, user_api="blas"):
        return _fit_foil(table, config, boat, exclusions, cv_folds)


@dataclass
class _QuantityResult:
    """What one force area (eq. 18, 19 or 20) adds to the model and QA documents."""

    coefficients: dict
    document: dict
    outliers: list
    cases: dict
    trends: dict
    notes: list


def _checked_frame(table: records.Table, model: str) -> pd.DataFrame:
    frame = table.frame.reset_index(drop=True)
    missing = [c for c in REQUIRED if c not in frame.columns]
    if missing:
        raise errors.DataError(table.path, f"missing column(s) {', '.join(missing)} for the foil "
                               f"regression", column=missing[0])
    u = frame["u_mps"].to_numpy(float)
    bad = np.flatnonzero(~(u > 0))
    if bad.size:
        row = int(bad[0])
        raise errors.DataError(table.path, f"speed must be positive (got {u[row]:g} m/s, case "
                               f"'{frame['case_id'].iloc[row]}'; {bad.size} such row(s)): force "
                               f"areas divide by u^2 and eq. 18-20 raise u to a power",
                               line=table.line_of(row), column="u_mps")
    check_identifiable(model, frame, len(DRAG_TERMS) + 2)
    return frame


def _fit_foil(table: records.Table, config: records.FoilConfig, boat: records.BoatConfig,
              exclusions: tuple, cv_folds: int) -> records.StageOutput:
    model = f"foil/{config.name}"
    frame = _checked_frame(table, model)
    box = np.array([[frame[c].min(), frame[c].max()] for c in INPUTS], dtype=float)
    validity, hull_fraction = data_hull(frame[list(INPUTS)].to_numpy(float), box)
    areas = force_areas(frame, boat.rho_water_kgm3)
    case_ids = [str(c) for c in frame["case_id"]]
    lines = [int(x) for x in np.asarray(table.lines)]

    results = {qt.key: _fit_quantity(model=model, quantity=qt, frame=frame, area_m2=areas[qt.key], box=box,
                                     case_ids=case_ids, lines=lines, cv_folds=cv_folds)
               for qt in QUANTITIES}
    coefficients = {name: row for r in results.values() for name, row in r.coefficients.items()}
    quantities = {key: r.document for key, r in results.items()}
    outliers = [o for r in results.values() for o in r.outliers]
    notes = [n for r in results.values() for n in r.notes]
    if outliers:
        notes.append(f"{model}: {len(outliers)} studentized residual(s) beyond {OUTLIER_T:g}: "
                     + ", ".join(f"{o['case_id']} (line {o['line']}, {o['quantity']})"
                                 for o in outliers[:10]) + (" ..." if len(outliers) > 10 else ""))
    if "heel_deg" in frame.columns and distinct_levels(frame["heel_deg"]).size > 1:
        notes.append(f"{model}: heel_deg varies in {table.path} but is not an input of "
                     f"eq. 18-20; its effect is left in the residuals")

    doc = _model_document(name=config.name, validity=validity, rho_water_kgm3=boat.rho_water_kgm3,
                          quantities=quantities, coefficients=coefficients)
    qa = {
        "kind": "foil-qa", "name": config.name, "path": table.path, "n_cases": len(frame),
        "validity": validity.to_dict(), "validity_hull_volume_fraction": hull_fraction,
        "coefficients": coefficients,
        "fit": {k: v["fit"] for k, v in quantities.items()},
        "constraints": {k: v["constraints"] for k, v in quantities.items()},
        "outliers": outliers, "outlier_threshold": OUTLIER_T,
        "residuals_by_input": {k: r.trends for k, r in results.items()}, "trend_threshold_t": TREND_T,
        "exclusions": [{"path": e.path, "line": int(e.line), "case_id": str(e.case_id),
                        "reason": str(e.reason)} for e in exclusions],
        "cases": {"case_id": case_ids, "line": lines, **{c: frame[c].astype(float).tolist() for c in INPUTS},
                  **{k: v for r in results.values() for k, v in r.cases.items()}},
        "notes": notes,
    }
    return records.StageOutput(models={model: doc}, qa={model: qa}, notes=tuple(notes))


def _model_document(*, name: str, validity, rho_water_kgm3: float, quantities: dict, coefficients: dict) -> dict:
    units = {"u_mps": "m/s", "leeway_deg": "deg", "pitch_deg": "deg", "fly_mm": "mm",
             "al_m2": "m^2", "ad_m2": "m^2", "as_m2": "m^2"}
    return {
        "kind": "foil", "name": name, "form": "seed000-eq18-20", "version": 1,
        "units": units, "validity": validity.to_dict(),
        "reference": {"u_ref_mps": U_REF_MPS, "fly_ref_mm": FLY_REF_MM,
                      "rho_water_kgm3": float(rho_water_kgm3)},
        "axes": ("foil DLS axes: al_m2 = L (for semi-L daggerboards and T-rudders the horizontal "
                 "side force of the vertical part, mostly leeway-driven), as_m2 = S (the spanwise "
                 "force: the vertical lift of the horizontal tip, mostly pitch-driven), ad_m2 = D; "
                 "force = 0.5 rho_water u^2 A"),
        "quantities": quantities, "coefficients": coefficients,
    }


def _solve_quantity(*, model: str, quantity, problem: Problem):
    """The fit of one force area, reweighted when the noise grows with the area (Koenker-Breusch-Pagan)."""
    try:
        fit = problem.fit()
        lm, p_value = heteroscedasticity_test(fit.residual, problem.y - fit.residual)
        relative = p_value < HETERO_P
        var_a = var_b = None
        # Variance growing with the area: weighted least squares, weights
        # from the residuals of the fit before (two reweighting passes).
        for _ in range(IRLS_PASSES if relative else 0):
            problem.sw, var_a, var_b = variance_weights(fit.residual, problem.y - fit.residual)
            fit = problem.fit(theta0=(fit.f, fit.e))
    except NotConverged as exc:
        raise errors.FitError(model, f"{exc}; the data do not pin the fly-height factor and "
                              f"speed exponent of eq. {quantity.equation}") from None
    error_model = {"kind": "relative" if relative else "absolute",
                   "variance": ("a^2 + (b * area)^2, scaled by residual_scale^2" if relative
                                else "constant, residual_scale^2"),
                   "a_m2": var_a, "b": var_b,
                   "breusch_pagan_lm": float(lm), "breusch_pagan_p": float(p_value), "switch_below_p": HETERO_P}
    return fit, error_model


def _constraints(*, quantity, problem: Problem, fit) -> tuple[list, np.ndarray]:
    """The bounds of the fit as the QA lists them, and which bracket terms an active bound touches."""
    active_terms = np.zeros(len(quantity.bracket), dtype=bool)
    constraints = []
    for pnt in fit.active_points:
        row = design_matrix(pnt[:1], pnt[1:], quantity.terms)[0]
        active_terms |= np.abs(row) > 0
        constraints.append({"kind": "drag-bracket-nonnegative", "active": True,
                            "leeway_deg": float(pnt[0]), "pitch_deg": float(pnt[1])})
    constraints.append({"kind": "fly-factor-nonnegative", "active": bool(fit.f_active),
                        "coefficient": quantity.fly_name,
                        "lower": finite_or_none(problem.f_lower), "upper": finite_or_none(problem.f_upper)})
    if quantity.nonnegative and not fit.active_points.size:
        constraints.append({"kind": "drag-bracket-nonnegative", "active": False})
    return constraints, active_terms


def _coefficient_rows(*, quantity, problem: Problem, fit, names, cov, dof, active_terms) -> dict:
    """Estimate, standard error and 95 % interval of every coefficient of one force area."""
    tq = t975(dof)
    est = np.concatenate([fit.beta, [fit.f, fit.e]])
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    rows = {}
    for i, name in enumerate(names):
        lo, hi = est[i] - tq * se[i], est[i] + tq * se[i]
        active = bool(active_terms[i]) if i < len(quantity.bracket) else (
            bool(fit.f_active) if name == quantity.fly_name else False)
        if name == quantity.fly_name and fit.f_active:
            # Truncate the linearized interval to the feasible side of the bound.
            lo, hi = max(lo, problem.f_lower), min(hi, problem.f_upper)
        unit = TERM_UNITS[quantity.terms[i]] if i < len(quantity.bracket) else "1"
        rows[name] = {"estimate": float(est[i]), "stderr": float(se[i]),
                      "ci95_low": float(lo), "ci95_high": float(hi),
                      "bound_active": active, "unit": unit, "quantity": quantity.key}
    return rows


def _fit_quantity(*, model: str, quantity, frame: pd.DataFrame, area_m2: np.ndarray, box: np.ndarray,
                  case_ids: list, lines: list, cv_folds: int) -> _QuantityResult:
    qt, n = quantity, len(frame)
    lw, pt = frame["leeway_deg"].to_numpy(float), frame["pitch_deg"].to_numpy(float)
    prob = Problem(area_m2, design_matrix(lw, pt, qt.terms), frame["fly_mm"].to_numpy(float),
                   frame["u_mps"].to_numpy(float), qt, tuple(box[1]), tuple(box[2]), tuple(box[3]))
    names = list(qt.bracket) + [qt.fly_name, qt.speed_name]
    fit, error_model = _solve_quantity(model=model, quantity=qt, problem=prob)
    cov, hat, s2, dof = uncertainty(model, prob, fit, names)
    stud = studentized(prob.sw * fit.residual, hat, s2, dof)
    constraints, active_terms = _constraints(quantity=qt, problem=prob, fit=fit)
    coefficients = _coefficient_rows(quantity=qt, problem=prob, fit=fit, names=names, cov=cov, dof=dof,
                                     active_terms=active_terms)
    notes = []
    if fit.f_active:
        notes.append(f"{model}: {qt.fly_name} is held at its bound {fit.f:g} (fly factor "
                     f"1 - {qt.fly_name} fly/1000 = 0 at a validity edge)")
    if fit.active_points.size:
        notes.append(f"{model}: drag non-negativity is active at (leeway, pitch) = "
                     + "; ".join(f"({a:g}, {b:g}) deg" for a, b in fit.active_points))

    y = area_m2
    rss = float(fit.residual @ fit.residual)
    tss = float(np.sum((y - y.mean()) ** 2))
    cv_rmse, k, cv_note = cross_validate(prob, fit, n, cv_folds)
    if cv_note:
        notes.append(f"{model}: {qt.key} cross validation skipped: {cv_note}")
    stats = {"n_cases": n, "n_coefficients": len(names), "dof": int(dof),
             "r2": float(1.0 - rss / tss) if tss > 0 else 0.0,
             "rmse_m2": float(math.sqrt(rss / n)), "residual_std_m2": float(math.sqrt(rss / dof)),
             "max_abs_error_m2": float(np.max(np.abs(fit.residual))),
             "cv_rmse_m2": cv_rmse, "cv_folds": int(k), "t975": t975(dof),
             "error_model": {**error_model, "residual_scale": float(math.sqrt(s2))},
             "optimizer": {"method": "variable projection (scipy least_squares, trf)",
                           "converged": True, "evaluations": fit.nfev}}
    document = {
        "equation": qt.equation, "force_column": qt.column,
        "bracket": [{"coefficient": nm, "leeway_power": a, "pitch_power": b}
                    for nm, (a, b) in zip(qt.bracket, qt.terms)],
        "fly_coefficient": qt.fly_name, "speed_exponent": qt.speed_name,
        "covariance_order": names, "covariance": cov.tolist(),
        "fit": stats, "constraints": constraints,
    }
    outliers = [{"case_id": case_ids[i], "line": lines[i], "quantity": qt.key,
                 "studentized_residual": float(stud[i]), "residual_m2": float(fit.residual[i]),
                 "reason": f"externally studentized residual {stud[i]:+.2f} of "
                           f"{qt.key} beyond +-{OUTLIER_T:g} (measured "
                           f"{y[i]:.6g} m^2, fitted {y[i] - fit.residual[i]:.6g} m^2)"}
                for i in np.flatnonzero(np.abs(stud) > OUTLIER_T)]
    trends = residual_trends(fit.residual, frame, math.sqrt(s2), prob.sw)
    for inp, rows in trends.items():
        worst = max(rows, key=lambda r: abs(r["t"]))
        if abs(worst["t"]) > TREND_T:
            notes.append(f"{model}: {qt.key} residuals trend with {inp}: mean "
                         f"{worst['mean_residual_m2']:+.3g} m^2 over the {worst['n']} cases at "
                         f"{inp} = {worst['level']:g} ({worst['t']:+.1f} standard errors); "
                         f"eq. {qt.equation} may miss a term in {inp}")
    cases = {qt.key: y.tolist(), qt.key + "_fit": (y - fit.residual).tolist(),
             qt.key + "_residual": fit.residual.tolist(), qt.key + "_studentized": stud.tolist()}
    return _QuantityResult(coefficients=coefficients, document=document, outliers=outliers, cases=cases,
                           trends=trends, notes=notes)
