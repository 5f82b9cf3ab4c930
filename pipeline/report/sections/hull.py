"""The section of the hull fit: seed 000 Fig. 15, speed curves with bands, held-out errors."""

from __future__ import annotations

import numpy as np

from .. import figures as fg
from .common import T975_NORMAL, Section, cell, fit_metrics, metrics_table, records_table, validity_table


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
    fig, axes = fg.panels2d(3, ncols=3)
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
        sec.table(["statistic", "value"], sorted((k, cell(v)) for k, v in fit.items()))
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
    fig, (ax,) = fg.panels3d(1, ncols=1)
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
    fig, (ax,) = fg.panels2d(1, ncols=1)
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

