"""One report section per QA document: figures, fit statistics, tables.

Each model family has its renderer (seed 000 Fig. 5-7 for the sails, Fig.
10-11 for the foils, Fig. 15 for the hull; the response-surface candidates;
the vortex-lattice twist rates). A renderer draws what its QA document holds
and records what it lacks in :attr:`Section.missing`, so a document from an
older or newer stage still renders. A document of a family nobody knows, or
one whose layout a renderer does not understand, goes to :func:`render_generic`
(every number it holds, arrays drawn against the first array beside them).

Fit statistics are computed here, the same way for every fit, from the
measured values and the values the *pack reader* gives at the same inputs
(what the VPP will use): ``r2 = 1 - SS_res / SS_tot``, ``rmse = sqrt(mean(r²))``,
``max_abs_error = max |r|``. Cross-validation errors are the stage's own
(the fits know their folds); where a stage reports none the report says so.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from matplotlib.ticker import MaxNLocator

from . import figures as fg
from .html import Raw, esc, fmt, img, table

T975_NORMAL = 1.959963984540054  # two-sided 95 % quantile of the normal distribution


@dataclass
class Section:
    """What the report shows of one QA document."""

    key: str
    renderer: str
    blocks: list = field(default_factory=list)     # HTML fragments, in order
    metrics: dict = field(default_factory=dict)    # quantity -> fit statistics
    outliers: list = field(default_factory=list)
    exclusions: list = field(default_factory=list)
    figures: list = field(default_factory=list)    # figure titles
    missing: list = field(default_factory=list)    # what the QA document did not hold
    notes: list = field(default_factory=list)

    def h(self, text: str) -> None:
        self.blocks.append(f"<h3>{esc(text)}</h3>")

    def p(self, text: str, cls: str = "note") -> None:
        self.blocks.append(f'<p class="{cls}">{esc(text)}</p>')

    def figure(self, fig, title: str) -> None:
        self.figures.append(title)
        self.blocks.append(f"<h3>{esc(title)}</h3>" + img(fg.png(fig), title))

    def table(self, headers, rows, left: int = 1) -> None:
        self.blocks.append(table(headers, rows, left))

    def lack(self, what: str) -> None:
        self.missing.append(what)
        self.blocks.append(f'<p class="missing">not in this QA document: {esc(what)}</p>')

    def to_json(self) -> dict:
        return {"renderer": self.renderer, "metrics": self.metrics, "outliers": self.outliers,
                "exclusions": self.exclusions, "figures": self.figures, "missing": self.missing,
                "notes": self.notes}


# --------------------------------------------------------------------------- #
# statistics
# --------------------------------------------------------------------------- #
def fit_metrics(measured, fitted) -> dict:
    """R², RMSE and largest absolute error of ``fitted`` against ``measured``.

    Parameters
    ----------
    measured, fitted : array_like
        Same shape, same unit (the unit of the quantity).

    Returns
    -------
    dict
        ``n``, ``r2`` (None when ``measured`` is constant), ``rmse``, ``max_abs_error``.
    """
    y, f = np.asarray(measured, float).ravel(), np.asarray(fitted, float).ravel()
    r = y - f
    ss_tot = float(np.sum((y - y.mean()) ** 2)) if y.size else 0.0
    ss_res = float(np.sum(r ** 2))
    return {"n": int(y.size), "r2": 1.0 - ss_res / ss_tot if ss_tot > 0 else None,
            "rmse": float(np.sqrt(np.mean(r ** 2))) if y.size else None,
            "max_abs_error": float(np.max(np.abs(r))) if y.size else None}


def ci95(estimate: float, stderr: float, dof: int | None = None) -> tuple[float, float]:
    """Two-sided 95 % interval ``estimate -+ t stderr`` (Student t with ``dof``, normal without)."""
    if dof is not None and dof > 0:
        from scipy.stats import t

        q = float(t.ppf(0.975, dof))
    else:
        q = T975_NORMAL
    return estimate - q * stderr, estimate + q * stderr


def metrics_table(sec: Section, unit_of=lambda q: "") -> None:
    rows = []
    for q, m in sec.metrics.items():
        rows.append([q, unit_of(q), m["n"], m["r2"], m["rmse"], m["max_abs_error"], m.get("cv_rmse"),
                     m.get("cv_method", "not reported by the stage")])
    sec.table(["quantity", "unit", "points", "R²", "RMSE", "max |error|", "CV RMSE", "CV method"], rows, left=2)


def records_table(sec: Section, records: list, limit: int = 60) -> None:
    """A list of flat dicts as a table (nested values shown as text)."""
    if not records:
        sec.p("none")
        return
    cols = sorted({k for r in records for k in r})
    rows = [[_cell(r.get(c)) for c in cols] for r in records[:limit]]
    sec.table(cols, rows, left=len(cols))
    if len(records) > limit:
        sec.p(f"... {len(records) - limit} more in the QA document")


def _cell(v):
    if isinstance(v, (dict, list)):
        return str(v)
    return v


def validity_table(sec: Section, validity) -> None:
    if not validity or "inputs" not in validity:
        sec.lack("validity")
        return
    sec.h("Validity range (the hull of the fitted data; outside it the reader refuses unless extrapolate=True)")
    sec.table(["input", "lower", "upper"], [[n, lo, hi] for n, lo, hi in
                                            zip(validity["inputs"], validity["lower"], validity["upper"])])


def _get(doc, *path):
    for key in path:
        if not isinstance(doc, dict) or key not in doc:
            return None
        doc = doc[key]
    return doc


# --------------------------------------------------------------------------- #
# sails: seed 000 Fig. 5-7
# --------------------------------------------------------------------------- #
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
    have = [c for c in ("cl", "cd", "cs", "ml", "md", "ms") if c in points]

    # Fig. 5-6: coefficients over AWA with the raw points and the smoothed curves
    fig, axes = fg.panels(len(have) + (1 if curves and "vce" in curves else 0), ncols=3)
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

    # Fig. 7: cd over cl² with the fitted line and the range it was fitted on
    polar = qa.get("drag_polar")
    if polar is None:
        sec.lack("drag_polar (Fig. 7)")
    else:
        fig, (ax,) = fg.panels(1, ncols=1)
        x = np.asarray(polar.get("cl2_smoothed", polar.get("cl2_measured")), float)
        y = np.asarray(polar["cd"], float)
        inside = np.asarray(polar.get("in_linear_range", [False] * x.size), bool)
        ax.scatter(x[~inside], y[~inside], color="0.6", s=9, label="outside the linear range")
        ax.scatter(x[inside], y[inside], s=12, color="#1f77b4", label="linear range (fitted)")
        line = polar.get("line") or {}
        if {"slope", "intercept", "cl2_range"} <= set(line):
            xr = np.asarray(line["cl2_range"], float)
            ax.plot(xr, line["intercept"] + line["slope"] * xr, label="fitted line", **fg.FIT)
        ax.set_xlabel("cl² (smoothed cl)")
        ax.set_ylabel("cd")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        src = polar.get("source_sail_set")
        title = f"{key}: cd over cl² with the fitted line, AWA {polar.get('linear_awa_deg')} deg (seed 000 Fig. 7)"
        sec.figure(fig, title)
        if isinstance(polar.get("linearity"), dict):
            sec.table(["linearity of the fitted range", "value"], sorted(polar["linearity"].items()))
        if src and src != key.split("/", 1)[1]:
            sec.p(f"too few points of this sail set in the linear range: the effective span is that of "
                  f"sail set '{src}' (the line drawn)")

    # parity and residuals against AWA
    if fitted:
        qs = [c for c in AERO_SMOOTHED if c in fitted and c in points]
        fig, axes = fg.panels(len(qs), ncols=5)
        for ax, c in zip(axes, qs):
            fg.parity(ax, points[c], fitted[c], c, masks[c])
        sec.figure(fig, f"{key}: parity, smoothed against measured")
        fig, axes = fg.panels(len(qs), ncols=5)
        for ax, c in zip(axes, qs):
            fg.residuals(ax, awa, np.asarray(points[c], float) - fitted[c], "AWA (deg)", f"{c} residual",
                         masks[c])
        sec.figure(fig, f"{key}: residuals against AWA (the only input)")
        smoothing = (model_doc or {}).get("smoothing", {})
        for c in qs:
            inl = ~masks[c]
            m = fit_metrics(np.asarray(points[c], float)[inl], fitted[c][inl])
            gcv = _get(smoothing, c, "gcv")
            if gcv is not None:
                m["cv_rmse"] = float(np.sqrt(gcv))
                m["cv_method"] = "sqrt(GCV score) of the penalized spline (leave-one-out estimate)"
            m["outliers"] = int(masks[c].sum())
            sec.metrics[c] = m
        sec.h("Fit statistics (outliers left out, as in the fit)")
        metrics_table(sec)
    else:
        sec.lack("model document or curves: no parity, residuals or statistics")

    # coefficient table: effective span, induced-drag factor, spanwise force, twist rates
    sec.h("Coefficients with standard errors and 95 % intervals")
    rows = []
    fit = _get(polar, "fit") or _get(model_doc, "effective_span", "fit") or {}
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
    cs = qa.get("cs") or _get(model_doc, "cs")
    if cs:
        lo, hi = ci95(cs["value"], cs["stderr"], cs.get("n_points", 0) - 1)
        rows.append(["cs (averaged, seed 000 sec. 4.2)", "1", cs["value"], cs["stderr"], lo, hi])
    twist = _get(model_doc, "twist") or {}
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
    if isinstance(_get(model_doc, "effective_span", "source"), str):
        sec.p(f"effective span: {model_doc['effective_span']['source']}")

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
    validity_table(sec, _get(model_doc, "validity") or {"inputs": ["awa_deg"], "lower": [float(awa.min())],
                                                          "upper": [float(awa.max())]})
    return sec


# --------------------------------------------------------------------------- #
# foils: seed 000 Fig. 10-11 (eq. 17-20)
# --------------------------------------------------------------------------- #
def render_foil(pack, key: str, qa: dict) -> Section:
    sec = Section(key, "foil")
    cases = qa["cases"]
    quantities = [q for q in ("al_m2", "ad_m2", "as_m2") if q in cases and f"{q}_fit" in cases]
    quantities += sorted(q[:-4] for q in cases if q.endswith("_fit") and q[:-4] not in quantities and q[:-4] in cases)
    validity = qa.get("validity") or _get(pack.document(key) if key in pack.models else None, "validity")
    inputs = [i for i in (validity or {}).get("inputs", ["u_mps", "leeway_deg", "pitch_deg", "fly_mm"]) if i in cases]
    ids = np.asarray(cases.get("case_id", []), dtype=object)
    sec.outliers = list(qa.get("outliers", []))
    flagged = {q: np.isin(ids, [o.get("case_id") for o in sec.outliers if o.get("quantity", q) == q])
               for q in quantities}

    # Fig. 10-11: the regression against the CFD results
    fig, axes = fg.panels(len(quantities), ncols=3)
    for ax, q in zip(axes, quantities):
        fg.parity(ax, cases[q], cases[f"{q}_fit"], q, flagged[q])
    sec.figure(fig, f"{key}: force-area regression against the CFD results (seed 000 Fig. 10-11)")
    fig, axes = fg.panels(len(quantities) * len(inputs), ncols=max(1, len(inputs)))
    for i, q in enumerate(quantities):
        r = np.asarray(cases[q], float) - np.asarray(cases[f"{q}_fit"], float)
        for j, x in enumerate(inputs):
            fg.residuals(axes[i * len(inputs) + j], cases[x], r, x, f"{q} residual", flagged[q])
    sec.figure(fig, f"{key}: residuals against each input")

    fitstats = qa.get("fit", {})
    for q in quantities:
        m = fit_metrics(cases[q], cases[f"{q}_fit"])
        cv = next((v for k, v in sorted(fitstats.get(q, {}).items()) if k.startswith("cv_rmse")), None)
        if cv is not None:
            m["cv_rmse"] = cv
            m["cv_method"] = f"{fitstats[q].get('cv_folds', 'k')}-fold cross-validation"
        m["outliers"] = int(flagged[q].sum())
        sec.metrics[q] = m
    sec.h("Fit statistics")
    metrics_table(sec, lambda q: "m²" if q.endswith("_m2") else "")

    coefs = qa.get("coefficients") or _get(pack.document(key) if key in pack.models else None, "coefficients")
    sec.h("Coefficients (eq. 18-20) with standard errors and 95 % intervals")
    if coefs:
        sec.table(["coefficient", "quantity", "unit", "estimate", "stderr", "95 % low", "95 % high", "at a bound"],
                  [[n, c.get("quantity"), c.get("unit"), c.get("estimate"), c.get("stderr"), c.get("ci95_low"),
                    c.get("ci95_high"), c.get("bound_active")] for n, c in sorted(coefs.items())], left=3)
    else:
        sec.lack("coefficients")
    if "constraints" in qa:
        sec.h("Constraints")
        records_table(sec, [{"quantity": q, **c} for q, cs in sorted(qa["constraints"].items()) for c in cs])
    trends = qa.get("residuals_by_input")
    if isinstance(trends, dict):
        sec.h(f"Mean residual at each level of each input (|t| > {qa.get('trend_threshold_t', '?')} is a trend "
              "the equation misses)")
        records_table(sec, [{"quantity": q, "input": x, **level} for q in sorted(trends)
                            for x in sorted(trends[q]) for level in trends[q][x]], limit=120)
    if "validity_hull_volume_fraction" in qa:
        sec.p(f"the data's convex hull fills {qa['validity_hull_volume_fraction']:.1%} of the validity box; "
              "the reader refuses points outside the hull")
    sec.h(f"Outliers (|studentized residual| > {qa.get('outlier_threshold', '?')}; kept in the fit)")
    records_table(sec, sec.outliers)
    sec.h("Excluded cases")
    sec.exclusions = list(qa.get("exclusions", []))
    records_table(sec, sec.exclusions)
    validity_table(sec, validity)
    return sec


# --------------------------------------------------------------------------- #
# hull: seed 000 Fig. 15
# --------------------------------------------------------------------------- #
def render_hull(pack, key: str, qa: dict) -> Section:
    sec = Section(key, "hull")
    cases = qa["cases"]
    u, b = np.asarray(cases["u_mps"], float), np.asarray(cases["buoyancy_m3"], float)
    r, rf = np.asarray(cases["resistance_n"], float), np.asarray(cases["resistance_fit_n"], float)
    validity = qa.get("validity")
    if key in pack.models:
        hull = pack.hull()
        _hull_surface_figure(sec, key, hull, b, u, r)
        _hull_speed_curves(sec, key, hull, b, u, r)
    else:
        sec.lack("model document: no surface drawn")
    fig, axes = fg.panels(3, ncols=3)
    fg.parity(axes[0], r, rf, "resistance (N)")
    fg.residuals(axes[1], u, r - rf, "u (m/s)", "residual (N)")
    fg.residuals(axes[2], b, r - rf, "buoyancy (m³)", "residual (N)")
    sec.figure(fig, f"{key}: parity and residuals against each input")
    fit = qa.get("fit", {})
    m = fit_metrics(r, rf)
    cv = qa.get("cross_validation") or {}
    loso = cv.get("leave_one_speed_out")
    if loso:
        m.update(cv_rmse=loso["rmse_n"], cv_method="leave-one-speed-out")
    if fit.get("method") == "interpolation":
        m["r2"] = None   # an interpolant's reproduction of its own points is no fit statistic
    sec.metrics["resistance_n"] = m
    sec.h("Fit statistics")
    metrics_table(sec, lambda q: "N")
    if "method" in fit:
        sec.p(f"surface: {fit['method']} (penalty {fit['lambda_relative']:.3g} x trace ratio, aspect "
              f"{fit['aspect']:g}, {fit['effective_dof']:.1f} effective dof of {fit['n_cases']} cases), "
              f"chosen by grouped cross-validation; noise std {100 * fit['noise_std_rel']:.2f} % "
              f"(from the {fit['noise_source']})")
    else:
        sec.lack("fit method and cross-validation (document of an older stage)")
    if fit:
        sec.table(["statistic", "value"], sorted((k, _cell(v)) for k, v in fit.items()))
    _hull_cross_validation(sec, cv)
    sec.outliers = list(qa.get("outliers", []))
    sec.exclusions = list(qa.get("exclusions", []))
    sec.h("Named points: kept in the fit, fitted as noise")
    records_table(sec, sec.outliers + sec.exclusions)
    pairs = qa.get("non_monotone", [])
    if pairs:
        sec.h("Cases where the measured resistance falls with buoyancy")
        sec.table(["u (m/s)", "lighter case", "R (N)", "heavier case", "R (N)", "further from the surface"],
                  [[p["u_mps"], p["lighter"]["case_id"], p["lighter"]["resistance_n"], p["heavier"]["case_id"],
                    p["heavier"]["resistance_n"], p["odd_case_id"]] for p in pairs], left=6)
    validity_table(sec, validity)
    return sec


def _hull_surface_figure(sec: Section, key: str, hull, b, u, r) -> None:
    """Seed 000 Fig. 15: the surface over the validity box with the measured points."""
    lo, hi = hull.validity.lower, hull.validity.upper
    ug, bg = np.meshgrid(np.linspace(lo[0], hi[0], 40), np.linspace(lo[1], hi[1], 30))
    rg = np.asarray(hull.resistance_n(ug, bg, extrapolate=True), float)
    rg[hull.validity.outside(np.column_stack([ug.ravel(), bg.ravel()])).reshape(ug.shape)] = np.nan
    fig, (ax,) = fg.panels(1, ncols=1, three_d=True)
    fig.set_size_inches(6.5, 4.8)
    ax.plot_surface(ug, bg, rg, cmap="viridis", alpha=0.6, linewidth=0)
    ax.scatter(u, b, r, color="#d62728", s=10, depthshade=False, label="data")
    ax.set_xlabel("u (m/s)")
    ax.set_ylabel("buoyancy (m³)")
    ax.set_zlabel("resistance (N)")
    ax.view_init(elev=22, azim=-130)
    sec.figure(fig, f"{key}: resistance surface with the measured points (seed 000 Fig. 15)")


def _hull_speed_curves(sec: Section, key: str, hull, b, u, r) -> None:
    """Resistance over speed at every measured buoyancy, with the 95 % band of the surface."""
    lo, hi = hull.validity.lower, hull.validity.upper
    fig, (ax,) = fg.panels(1, ncols=1)
    fig.set_size_inches(6.5, 4.0)
    ucurve = np.linspace(lo[0], hi[0], 200)
    banded = hull.std_spline is not None
    for j, bv in enumerate(np.unique(b)):
        color = f"C{j % 10}"
        bcurve = np.full_like(ucurve, bv)
        rc = np.asarray(hull.resistance_n(ucurve, bcurve, extrapolate=True), float)
        rc[hull.validity.outside(np.column_stack([ucurve, bcurve]))] = np.nan
        ax.plot(ucurve, rc, color=color, lw=1.2, label=f"{bv:g} m³")
        if banded:
            _, sd = hull.resistance_n(ucurve, bcurve, extrapolate=True, with_std=True)
            ax.fill_between(ucurve, rc - T975_NORMAL * np.asarray(sd), rc + T975_NORMAL * np.asarray(sd),
                            color=color, alpha=0.2, lw=0)
        sel = b == bv
        ax.scatter(u[sel], r[sel], color=color, s=12)
    ax.set_xlabel("u (m/s)")
    ax.set_ylabel("resistance (N)")
    ax.legend(fontsize=7, title="buoyancy")
    ax.grid(alpha=0.3)
    band = " and the 95 % band of the surface" if banded else ""
    sec.figure(fig, f"{key}: resistance over speed at each measured buoyancy{band}")
    if not banded:
        sec.lack("prediction std (document of an older stage)")


def _hull_cross_validation(sec: Section, cv: dict) -> None:
    """Held-out errors of every left-out speed and load (not the reproduction of the points)."""
    if not cv:
        sec.lack("cross-validated errors (too few levels to leave one out, or an older stage)")
        return
    sec.h("Cross-validation: each speed and each load left out, predicted from the rest")
    sec.table(["scheme", "held-out points", "max |rel. error| (interior levels)", "max |rel. error|",
               "RMS rel. error", "RMSE (N)", "inside 95 % band"],
              [[name, c["n"], c["interior_max_rel_error"], c["max_rel_error"], c["rms_rel_error"], c["rmse_n"],
                c["coverage_95"]] for name, c in sorted(cv.items())], left=1)
    for name, c in sorted(cv.items()):
        sec.h(f"{name}: every left-out level (end levels are extrapolation, which the reader refuses)")
        records_table(sec, c["levels"])


# --------------------------------------------------------------------------- #
# response surfaces of sweeps: CV error of each candidate and the choice
# --------------------------------------------------------------------------- #
def _surface_grouped(sec: Section, qa: dict) -> None:
    """Rows grouped by design: held-out-design error beside the row-wise one, baselines, findings."""
    grouped = qa.get("grouped")
    cv = qa.get("cross_validation", {})
    if not grouped:
        sec.p(f"cross-validation: {cv.get('kind', 'k-fold')} over rows "
              f"(the campaign says the points are independent)")
        return
    sec.h(f"Prediction for a new design: {cv.get('kind')} over {cv.get('designs')} designs "
          f"({', '.join(cv.get('groups', []))})")
    rows = []
    for o, e in sorted(grouped.get("errors", {}).items()):
        rows.append([o, e.get("chosen"), "coefpack (chosen)", e.get("grouped_cv_rmse"), e.get("rowwise_cv_rmse"),
                     e.get("heldout_coverage_95")])
        for name, b in sorted(grouped.get("baselines", {}).items()):
            rows.append([o, name, b.get("model"), _get(b, o, "cv_rmse"), None, None])
    sec.table(["output", "model", "what", "RMSE, design held out", f"RMSE, {grouped.get('rowwise_folds')}-fold rows",
               "95 % band coverage, design held out"], rows, left=3)
    sec.p("The row-wise error keeps each design's other points in training and measures interpolation "
          "along a design; the held-out-design error is what a new design of the series will see.")
    found = grouped.get("identical_designs", [])
    sec.h("Designs with identical outputs (data-quality finding; kept and fitted)")
    records_table(sec, [{"case ids (first of each)": ", ".join(c[0] for c in f["case_ids"] or []),
                         "designs": f["designs"], "finding": f["finding"]} for f in found])


def render_surface(pack, key: str, qa: dict) -> Section:
    sec = Section(key, "surface")
    outputs = qa["outputs"]
    names = sorted(outputs)
    fig, axes = fg.panels(len(names), ncols=3)
    rows = []
    for ax, o in zip(axes, names):
        cands = outputs[o].get("candidates", {})
        cn = sorted(cands)
        fg.candidate_bars(ax, cn, [cands[c].get("cv_rmse", np.nan) for c in cn], outputs[o].get("chosen"), o)
        for c in cn:
            rows.append([o, c, Raw("<b>chosen</b>") if c == outputs[o].get("chosen") else "",
                         cands[c].get("cv_rmse"), cands[c].get("cv_nrmse"), cands[c].get("cv_max_abs")])
    cv = qa.get("cross_validation", {})
    sec.figure(fig, f"{key}: {cv.get('folds', 'k')}-fold CV error of every candidate (chosen in orange)")
    sec.h("Candidates and the choice")
    sec.table(["output", "candidate", "", "CV RMSE", "CV NRMSE", "CV max |error|"], rows, left=3)
    sec.table(["output", "chosen", "reason"], [[o, outputs[o].get("chosen"), outputs[o].get("reason")]
                                               for o in names], left=3)

    res = qa.get("residuals") or {}
    table_entry = next((t for t in pack.meta["tables"] if t["source"] == qa.get("file")), None)
    if key in pack.models and table_entry is not None and "lines" in res:
        surf = pack.surface(key.split("/", 1)[1])
        tab = pack.table(table_entry["name"]).to_pydict()
        row_of = {int(ln): i for i, ln in enumerate(tab["source_line"])}
        idx = np.array([row_of[int(ln)] for ln in res["lines"]])
        inputs = {i: np.asarray(tab[i], float)[idx] for i in surf.inputs}
        pred = surf.predict(**inputs)
        outs = [o for o in names if o in res]
        fig, axes = fg.panels(len(outs), ncols=3)
        for ax, o in zip(axes, outs):
            fitted = np.asarray(pred[o], float)
            measured = fitted - np.asarray(res[o], float)  # the stage's residual is reader - data
            fg.parity(ax, measured, fitted, o)
            m = fit_metrics(measured, fitted)
            chosen = outputs[o].get("chosen")
            cvr = _get(outputs[o], "candidates", chosen, "cv_rmse")
            if cvr is not None:
                m["cv_rmse"] = cvr
                m["cv_method"] = f"{cv.get('folds', 'k')}-fold CV of {chosen}"
            sec.metrics[o] = m
        sec.figure(fig, f"{key}: parity (data about the VPP origin against the pack reader)")
        # one panel per input, every output on it scaled by its own RMSE: 5 panels, not 30
        fig, axes = fg.panels(len(surf.inputs), ncols=3)
        for ax, x in zip(axes, surf.inputs):
            for j, o in enumerate(outs):
                r = np.asarray(res[o], float)
                scale = sec.metrics[o]["rmse"] or 1.0
                ax.scatter(inputs[x], r / scale, s=4, color=f"C{j}", alpha=0.5, linewidths=0, label=o)
            ax.axhline(0.0, color="0.3", lw=0.8)
            ax.set_xlabel(x)
            ax.set_ylabel("residual / RMSE of its output")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7, markerscale=3)
        sec.figure(fig, f"{key}: residuals against each input (each output over its RMSE, table below)")
        sec.h("Fit statistics")
        metrics_table(sec)
    else:
        sec.lack("residuals with their table lines, or the model: no parity or residual plots")
    for label, value in (("grid", qa.get("grid")), ("moments", qa.get("moments"))):
        if isinstance(value, dict):
            sec.h(label)
            sec.table(["", "value"], [[k, str(v) if isinstance(v, (list, dict)) else v]
                                      for k, v in sorted(value.items())], left=2)
    _surface_grouped(sec, qa)
    sec.h("Merged duplicate runs (excluded as separate points)")
    sec.exclusions = list(qa.get("merged_duplicates", []))
    records_table(sec, [d if isinstance(d, dict) else {"run": d} for d in sec.exclusions])
    validity_table(sec, _get(pack.document(key), "validity") if key in pack.models else None)
    return sec


# --------------------------------------------------------------------------- #
# vortex lattice: twist rates (seed 000 eq. 9-10)
# --------------------------------------------------------------------------- #
def render_twist(pack, key: str, qa: dict) -> Section:
    sec = Section(key, "twist")
    lattice = qa.get("lattice")
    if lattice and lattice.get("nodes"):
        nodes = lattice["nodes"]
        fig, axes = fg.panels(len(nodes), ncols=2, three_d=True)
        fig.set_size_inches(5.0 * len(nodes), 4.6)
        for ax, snap in zip(axes, nodes):
            extent = []
            for j, (name, grid) in enumerate(sorted(snap["grid_m"].items())):
                g = np.asarray(grid, float)
                ax.plot_wireframe(g[..., 0], g[..., 1], g[..., 2], color=f"C{j}", lw=0.4, label=name)
                extent.append(g.reshape(-1, 3))
            span = np.ptp(np.concatenate(extent), axis=0)
            # x and z to scale; the thin y (camber, twist) stretched to half the chordwise extent to be seen
            ax.set_box_aspect((span[0], max(span[1], 0.5 * span[0]), span[2]))
            ax.yaxis.set_major_locator(MaxNLocator(3))
            ax.set_title(f"twist {snap.get('twist_deg')} deg", fontsize=9)
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
            ax.set_zlabel("z (m)")
            ax.view_init(elev=12, azim=-60)
            ax.legend(fontsize=7)
        sec.figure(fig, f"{key}: the vortex lattice at both ends of the twist range "
                        f"({lattice.get('n_panels', '?')} panels)")
        if lattice.get("surfaces"):
            records_table(sec, lattice["surfaces"])
    else:
        sec.lack("lattice")

    if qa.get("loading"):
        loads = qa["loading"]
        surfaces = sorted({n for ld in loads for n in ld.get("surfaces", {})})
        fig, axes = fg.panels(len(surfaces), ncols=2)
        for ax, name in zip(axes, surfaces):
            for ld in loads:
                s = ld["surfaces"].get(name)
                if s:
                    ax.plot(s["cl_c_m"], s["z_m"], label=f"twist {ld.get('twist_deg')} deg")
            ax.set_xlabel("c cl (m)")
            ax.set_ylabel("z (m)")
            ax.set_title(name, fontsize=9)
            ax.legend(fontsize=7)
            ax.grid(alpha=0.3)
        sec.figure(fig, f"{key}: spanwise loading at both ends of the twist range")
    else:
        sec.lack("loading")

    pts, fits = qa.get("points"), qa.get("fits") or {}
    if pts:
        t = np.array([p["twist_deg"] for p in pts], float)
        shown = [(q, col, f"d{q}_dtwist_per_deg") for q, col in (("cd", "cdi"), ("vce", "vce")) if q in fits]
        fig, axes = fg.panels(max(1, len(shown)), ncols=2)
        for ax, (q, col, rate) in zip(axes, shown):
            y = np.array([p[col] for p in pts], float)
            line = fits[q]
            yfit = line["intercept"] + line[rate] * t
            fg.data_and_curve(ax, t, y, t, yfit, None, "twist (deg)", col)
            ax.set_title(f"{col}: rate {line[rate]:.4g} /deg", fontsize=9)
            m = fit_metrics(y, yfit)
            sec.metrics[col] = m
        sec.figure(fig, f"{key}: cdi and vce over twist with the fitted lines (eq. 9-10)")
        sec.h("Fit statistics of the lines")
        metrics_table(sec)
        sec.p("a least-squares line through the lattice results: no cross-validation (the points are "
              "computed, not measured)")
        sec.outliers = [{"quantity": q, **o} for q in sorted(fits) for o in fits[q].get("outliers", [])]
    else:
        sec.lack("points (cdi and vce at each twist)")

    rates = qa.get("rates")
    if rates:
        pub = qa.get("published_nacra17") or {}
        ratio = qa.get("ratio_to_published") or {}
        rows = []
        for rate, se, r in (("dcd_dtwist_per_deg", "dcd_dtwist_stderr", "dcd_dtwist"),
                            ("dvce_dtwist_per_deg", "dvce_dtwist_stderr", "dvce_dtwist")):
            if rate in rates:
                lo, hi = ci95(rates[rate], rates.get(se, 0.0), len(pts) - 2 if pts else None)
                rows.append([rate, rates[rate], rates.get(se), lo, hi, pub.get(rate), ratio.get(r)])
        sec.h("Our rates beside the published ones")
        sec.table(["rate (1/deg)", "ours", "stderr", "95 % low", "95 % high", "published", "ours / published"],
                  rows)
        if pub.get("source"):
            sec.p(f"published: {pub['source']}")
        if "cl_ref" in qa:
            sec.p(f"at cl_ref = {fmt(qa['cl_ref'])}: {qa.get('cl_ref_reason', '')}")
    else:
        sec.lack("rates")
    if isinstance(qa.get("cl_sensitivity"), list):
        sec.h("Sensitivity of the rates to cl_ref (end points of the twist range)")
        records_table(sec, qa["cl_sensitivity"])
    span = qa.get("effective_span")
    if isinstance(span, dict):
        sec.h("Effective span of the lattice (compare with the wind tunnel's, aero sections)")
        sec.table(["", "value"], [(k, v) for k, v in _leaves(span) if _is_number(v)], left=1)
    sec.h("Outliers")
    records_table(sec, sec.outliers)
    return sec


# --------------------------------------------------------------------------- #
# anything else: every number, arrays against the first array beside them
# --------------------------------------------------------------------------- #
def _leaves(doc, path=()):
    if isinstance(doc, dict):
        for k in sorted(doc):
            yield from _leaves(doc[k], path + (k,))
    elif not isinstance(doc, list):
        yield "/".join(path), doc


def _array_groups(doc, path=()):
    """``(path, {name: 1-d float array})`` for every dict holding equal-length numeric lists."""
    if not isinstance(doc, dict):
        return
    arrays = {k: v for k, v in sorted(doc.items()) if isinstance(v, list) and len(v) >= 3
              and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)}
    by_len: dict[int, dict] = {}
    for k, v in arrays.items():
        by_len.setdefault(len(v), {})[k] = np.asarray(v, float)
    for group in by_len.values():
        if len(group) >= 2:
            yield "/".join(path) or "(top)", group
    for k in sorted(doc):
        if isinstance(doc[k], dict):
            yield from _array_groups(doc[k], path + (k,))


def render_generic(pack, key: str, qa: dict, why: str = "") -> Section:
    sec = Section(key, "generic")
    sec.p(why or f"no specific renderer for QA document '{key}': every number it holds is listed, and "
                 "arrays are drawn against the first array beside them", "missing")
    groups = list(_array_groups(qa))[:12]
    for where, group in groups:
        names = list(group)
        x = names[0]
        ys = names[1:9]
        fig, axes = fg.panels(len(ys), ncols=4)
        for ax, y in zip(axes, ys):
            fg.data_and_curve(ax, group[x], group[y], xlabel=x, ylabel=y)
        sec.figure(fig, f"{key}: {where}: {', '.join(ys)} against {x}")
    leaves = [(p, v) for p, v in _leaves(qa) if not isinstance(v, dict)]
    sec.h("Values")
    sec.table(["entry", "value"], leaves[:300], left=1)
    if len(leaves) > 300:
        sec.p(f"... {len(leaves) - 300} more")
    r2 = [(p, v) for p, v in leaves if p.split("/")[-1] == "r2" and isinstance(v, (int, float))]
    for p, v in r2:
        sec.metrics[p] = {"n": None, "r2": float(v), "rmse": None, "max_abs_error": None}
    if isinstance(qa.get("outliers"), list):
        sec.outliers = list(qa["outliers"])
    return sec


RENDERERS = {"aero": render_aero, "foil": render_foil, "hull": render_hull, "surface": render_surface,
             "twist": render_twist}


def render(pack, key: str) -> Section:
    """The section of QA document ``key``: its family's renderer, or the generic one."""
    qa = pack.qa(key)
    family = key.split("/")[0]
    renderer = RENDERERS.get(family)
    if renderer is None:
        return render_generic(pack, key, qa)
    try:
        sec = renderer(pack, key, qa)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        # A layout this renderer does not know (an older or newer stage): show what is there.
        sec = render_generic(pack, key, qa, why=f"the {family} renderer could not read this QA document "
                                                f"({type(exc).__name__}: {exc}); every number it holds is "
                                                "listed instead")
        sec.missing.append(f"{family} layout: {type(exc).__name__}: {exc}")
        return sec
    notes = qa.get("notes")
    if isinstance(notes, list) and notes:
        sec.notes = [str(n) for n in notes]
        sec.h("Notes of the stage")
        sec.blocks.append("<ul>" + "".join(f"<li>{esc(n)}</li>" for n in sec.notes) + "</ul>")
    return sec


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)
