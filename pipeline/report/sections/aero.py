"""The section of a sail set's aero fit: seed 000 Fig. 5-7, parity, residuals and coefficients.

Seed 000: Ranzenbach, Armitage and Carrau, "Wind tunnel testing of a Nacra 17"
(the project's seed paper; see docs/architecture.md for its full reference).
"""

from __future__ import annotations

import numpy as np

from .. import figures as fg
from ..html import fmt
from .common import Section, lookup, ci95, fit_metrics, metrics_table, records_table, validity_table


AERO_SMOOTHED = ("cl", "cd", "ml", "md", "ms")


def render_aero(pack, key: str, qa: dict) -> Section:
    sec = Section(key, "aero")
    model_doc = pack.document(key) if key in pack.models else None
    points, curves = qa.get("points"), qa.get("curves")
    if points is None or "awa_deg" not in points:
        raise KeyError("points")
    awa = np.asarray(points["awa_deg"], float)
    masks = {c: np.asarray(points.get("outlier", {}).get(c, [False] * awa.size), bool) for c in AERO_SMOOTHED}
    fitted = {}
    if model_doc is not None:
        ev = pack.aero(key.split("/", 1)[1]).coefficients(awa)
        fitted = {c: np.asarray(ev[c]) for c in AERO_SMOOTHED}
    elif curves is not None:
        fitted = {c: np.interp(awa, curves["awa_deg"], curves[c]) for c in AERO_SMOOTHED if c in curves}
    dep = qa.get("depowered_points") or {}
    _coefficients_figure(sec, qa, awa, masks)
    polar = qa.get("drag_polar")
    _polar_figure(sec, polar)
    if fitted:
        _parity_and_statistics(sec, points, fitted, masks, model_doc)
    else:
        sec.lack("model document or curves: no parity, residuals or statistics")
    _coefficients_table(sec, qa, polar, model_doc)
    _outliers_and_exclusions(sec, qa, dep, awa, model_doc)
    return sec


def _coefficients_figure(sec: Section, qa: dict, awa, masks: dict) -> None:
    """Seed 000 Fig. 5-6: coefficients over AWA with the raw points and the smoothed curves."""
    key, points, curves = sec.key, qa["points"], qa.get("curves")
    dep = qa.get("depowered_points") or {}
    have = [c for c in ("cl", "cd", "cs", "ml", "md", "ms") if c in points]
    fig, axes = fg.panels2d(len(have) + (1 if curves and "vce" in curves else 0), ncols=3)
    for ax, c in zip(axes, have):
        xc = curves.get("awa_deg") if curves else None
        yc = curves.get(c) if curves else None
        excl = (dep.get("awa_deg", []), dep.get(c, [])) if dep.get("awa_deg") else None
        fg.data_and_curve(ax, awa, points[c], xc, yc, masks.get(c), "AWA (deg)", c, excluded=excl)
        ax.set_title(c, fontsize=9)
    if curves and "vce" in curves:
        ax = axes[-1]
        ax.plot(curves["awa_deg"], curves["vce"], **fg.FIT)
        ax.set_xlabel("AWA (deg)")
        ax.set_ylabel("vce (z_ce / S_G)")
        ax.set_title("vce (from the smoothed md / cl)", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    what = ("table points (sails combined by area) and the exact PCHIP curves"
            if str(qa.get("method", "")).startswith("tabulated") else "raw points and smoothed curves")
    sec.figure(fig, f"{key}: coefficients over AWA, {what} (seed 000 Fig. 5-6)")
    if not dep.get("awa_deg"):
        sec.p("no depowered points (flat < 1 or twist > 0): every point is at the reference trim")


def _polar_figure(sec: Section, polar) -> None:
    """Seed 000 Fig. 7: cd over cl² with the fitted line and the range it was fitted on.

    A sail set with too few points in the linear range borrows the effective
    span of another set: the line drawn is then that set's, and the legend and
    the title say so where the line is drawn.
    """
    key = sec.key
    if polar is None:
        sec.lack("drag_polar (Fig. 7)")
    else:
        src = polar.get("source_sail_set")
        borrowed = bool(src) and src != key.split("/", 1)[1]
        fig, (ax,) = fg.panels2d(1, ncols=1)
        fig.set_size_inches(*fg.WIDE_IN)
        x = np.asarray(polar.get("cl2_smoothed", polar.get("cl2_measured")), float)
        y = np.asarray(polar["cd"], float)
        inside = np.asarray(polar.get("in_linear_range", [False] * x.size), bool)
        ax.scatter(x[~inside], y[~inside], color="0.6", s=9, label="outside the linear range")
        ax.scatter(x[inside], y[inside], s=12, color="#1f77b4", label="linear range (fitted)")
        line = polar.get("line") or {}
        if {"slope", "intercept", "cl2_range"} <= set(line):
            xr = np.asarray(line["cl2_range"], float)
            label = f"line of sail set '{src}' (span borrowed)" if borrowed else "fitted line"
            ax.plot(xr, line["intercept"] + line["slope"] * xr, label=label, **fg.FIT)
        if borrowed:
            ax.set_title(f"the line is sail set '{src}'s: this set has too few points in the linear range",
                         fontsize=9, color="#a15c00")
        ax.set_xlabel("cl² (smoothed cl)")
        ax.set_ylabel("cd")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        title = (f"{key}: cd over cl² with the fitted line, AWA {polar.get('linear_awa_deg')} deg (seed 000 Fig. 7)"
                 + (f"; the line drawn is borrowed from sail set '{src}'" if borrowed else ""))
        sec.figure(fig, title)
        if isinstance(polar.get("linearity"), dict):
            sec.table(["linearity of the fitted range", "value"], sorted(polar["linearity"].items()))
        if borrowed:
            sec.p(f"too few points of this sail set in the linear range: the effective span is that of "
                  f"sail set '{src}' (the line drawn)")



def _parity_and_statistics(sec: Section, points: dict, fitted: dict, masks: dict, model_doc) -> None:
    """Parity and residuals against AWA; statistics with sqrt(GCV) as the cross-validated error."""
    key, awa = sec.key, np.asarray(points["awa_deg"], float)
    qs = [c for c in AERO_SMOOTHED if c in fitted and c in points]
    fig, axes = fg.panels2d(len(qs), ncols=3)
    for ax, c in zip(axes, qs):
        fg.parity(ax, points[c], fitted[c], c, masks[c])
    sec.figure(fig, f"{key}: parity, smoothed against measured")
    fig, axes = fg.panels2d(len(qs), ncols=3)
    for ax, c in zip(axes, qs):
        fg.residuals(ax, awa, np.asarray(points[c], float) - fitted[c], "AWA (deg)", f"{c} residual",
                     masks[c])
    sec.figure(fig, f"{key}: residuals against AWA (the only input)")
    smoothing = (model_doc or {}).get("smoothing", {})
    for c in qs:
        inl = ~masks[c]
        m = fit_metrics(np.asarray(points[c], float)[inl], fitted[c][inl])
        gcv = lookup(smoothing, c, "gcv")
        if gcv is not None:
            m["cv_rmse"] = float(np.sqrt(gcv))
            m["cv_method"] = "sqrt(GCV score) of the penalized spline (leave-one-out estimate)"
        m["outliers"] = int(masks[c].sum())
        sec.metrics[c] = m
    sec.h("Fit statistics (outliers left out, as in the fit)")
    metrics_table(sec)


def _coefficients_table(sec: Section, qa: dict, polar, model_doc) -> None:
    """Effective span, induced-drag factor, spanwise force and twist rates with 95 % intervals."""
    sec.h("Coefficients with standard errors and 95 % intervals")
    rows = []
    fit = lookup(polar, "fit") or lookup(model_doc, "effective_span", "fit") or {}
    dof = int(fit["n_points"]) - 2 if "n_points" in fit else None
    for name, est, se, unit in (("effective_span_m (S_E, eq. 6)", "effective_span_m", "effective_span_stderr_m", "m"),
                                ("span_ratio (S_E / S_G, eq. 8)", "span_ratio", "span_ratio_stderr", "1"),
                                ("ce (eq. 7)", "ce", "ce_stderr", "1"),
                                ("dcd/d(cl²)", "slope", "slope_stderr", "1"),
                                ("cd at cl = 0", "intercept", "intercept_stderr", "1"),
                                ("dcl/dAWA", "cl_slope_per_deg", "cl_slope_stderr_per_deg", "1/deg")):
        if est in fit:
            lo, hi = ci95(fit[est], fit.get(se, 0.0), dof)
            rows.append([name, unit, fit[est], fit.get(se), lo, hi])
    cs = qa.get("cs") or lookup(model_doc, "cs")
    if cs:
        lo, hi = ci95(cs["value"], cs["stderr"], cs.get("n_points", 0) - 1)
        rows.append(["cs (averaged, seed 000 sec. 4.2)", "1", cs["value"], cs["stderr"], lo, hi])
    twist = lookup(model_doc, "twist") or {}
    if twist.get("available"):
        for rate, se in (("dcd_dtwist_per_deg", "dcd_dtwist_stderr"), ("dvce_dtwist_per_deg", "dvce_dtwist_stderr")):
            if rate in twist:
                lo, hi = ci95(twist[rate], twist.get(se, 0.0))
                rows.append([f"{rate} (eq. {9 if 'cd' in rate else 10}, vortex lattice)", "1/deg", twist[rate],
                             twist.get(se), lo, hi])
    sec.table(["coefficient", "unit", "estimate", "stderr", "95 % low", "95 % high"], rows, left=2)
    if fit.get("r2") is not None:
        sec.p(f"drag-polar line: R² = {fmt(fit['r2'])} over {fit.get('n_points')} points; "
              f"cl over AWA line R² = {fmt(fit.get('cl_r2'))}")
        sec.metrics["drag_polar"] = {"n": fit.get("n_points"), "r2": fit["r2"], "rmse": None,
                                     "max_abs_error": None}
    if model_doc is not None and not twist.get("available"):
        sec.p(f"twist rates: {twist.get('missing_reason', 'absent')}", "missing")
    elif isinstance(twist.get("validity"), dict):
        v = twist["validity"]
        sec.p(f"twist rates of this set's own sails ({' + '.join(twist.get('surfaces', []))}) hold for AWA "
              f"{v['awa_deg']} deg, twist {v['twist_deg']} deg, cl {v['cl']}; twist is 0 elsewhere")
    if isinstance(lookup(model_doc, "effective_span", "source"), str):
        sec.p(f"effective span: {model_doc['effective_span']['source']}")


def _outliers_and_exclusions(sec: Section, qa: dict, dep: dict, awa, model_doc) -> None:
    sec.h("Outliers (rejected by the robust smoother)")
    sec.outliers = list(qa.get("outliers", []))
    records_table(sec, sec.outliers)
    sec.h("Excluded points")
    if dep.get("awa_deg"):
        sec.exclusions = [{"file": f, "line": ln, "awa_deg": a, "reason": dep.get("note", "depowered")}
                          for f, ln, a in zip(dep.get("file", []), dep.get("line", []), dep["awa_deg"])]
        records_table(sec, sec.exclusions)
    else:
        sec.p("none")
    validity_table(sec, lookup(model_doc, "validity") or {"inputs": ["awa_deg"], "lower": [float(awa.min())],
                                                          "upper": [float(awa.max())]})
