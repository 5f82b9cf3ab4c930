"""The section of the vortex-lattice twist rates (seed 000 eq. 9-10) beside the published ones."""

from __future__ import annotations

import numpy as np

from .. import figures as fg
from ..html import fmt
from .common import Section, is_number, leaves, ci95, fit_metrics, metrics_table, records_table


def render_twist(pack, key: str, qa: dict) -> Section:
    sec = Section(key, "twist")
    _lattice(sec, qa)
    _loading(sec, qa)
    pts = _lines(sec, qa)
    _rates(sec, qa, pts)
    return sec


def _lattice(sec: Section, qa: dict) -> None:
    """The vortex lattice at both ends of the twist range, drawn in 3-D."""
    key = sec.key
    lattice = qa.get("lattice")
    if lattice and lattice.get("nodes"):
        nodes = lattice["nodes"]
        fig, axes = fg.panels3d(len(nodes), ncols=2)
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
            ax.set_max_ticks(1, 3)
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



def _loading(sec: Section, qa: dict) -> None:
    """The spanwise loading c cl(z) of every surface at both ends of the twist range."""
    key = sec.key
    if qa.get("loading"):
        loads = qa["loading"]
        surfaces = sorted({n for ld in loads for n in ld.get("surfaces", {})})
        fig, axes = fg.panels2d(len(surfaces), ncols=2)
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



def _lines(sec: Section, qa: dict):
    """cdi and vce over twist with the least-squares lines of eq. 9-10; returns the points."""
    key = sec.key
    pts, fits = qa.get("points"), qa.get("fits") or {}
    if pts:
        t = np.array([p["twist_deg"] for p in pts], float)
        shown = [(q, col, f"d{q}_dtwist_per_deg") for q, col in (("cd", "cdi"), ("vce", "vce")) if q in fits]
        fig, axes = fg.panels2d(max(1, len(shown)), ncols=2)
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

    return pts


def _rates(sec: Section, qa: dict, pts) -> None:
    """Our rates beside the published ones, their sensitivity to cl_ref, the lattice's span."""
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
        nodes = (qa.get("lattice") or {}).get("nodes") or []
        _sensitivity_table(sec, qa["cl_sensitivity"], [n["twist_deg"] for n in nodes if is_number(n.get("twist_deg"))])
    span = qa.get("effective_span")
    if isinstance(span, dict):
        sec.h("Effective span of the lattice (compare with the wind tunnel's, aero sections)")
        sec.table(["", "value"], [(k, v) for k, v in leaves(span) if is_number(v)], left=1)
    sec.h("Outliers")
    records_table(sec, sec.outliers)


def _sensitivity_table(sec: Section, rows: list, twist_ends) -> None:
    """One row per cl_ref: the rates, then every quantity at each end of the twist range in its own column."""
    ends = max((len(v) for r in rows for v in r.values() if isinstance(v, list)), default=0)
    scalars = sorted({k for r in rows for k, v in r.items() if not isinstance(v, (list, dict))})
    per_end = sorted({k for r in rows for k, v in r.items() if isinstance(v, list)})
    where = ([f"twist {t:g} deg" for t in twist_ends] if len(twist_ends) == ends
             else [f"end {i + 1} of the twist range" for i in range(ends)])

    def at(values, i):
        return values[i] if isinstance(values, list) and i < len(values) else None

    sec.table(scalars + [f"{k} at {where[i]}" for k in per_end for i in range(ends)],
              [[r.get(k) for k in scalars] + [at(r.get(k), i) for k in per_end for i in range(ends)] for r in rows])
