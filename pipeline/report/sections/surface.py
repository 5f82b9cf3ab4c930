"""The section of a response surface of a sweep: CV error of every candidate, the choice, residuals."""

from __future__ import annotations

import numpy as np

from .. import figures as fg
from .common import Section, cell, lookup, fit_metrics, metrics_table, records_table, validity_table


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
            rows.append([o, name, b.get("model"), lookup(b, o, "cv_rmse"), None, None])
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
    fig, axes = fg.panels2d(len(names), ncols=3)
    rows = []
    for ax, o in zip(axes, names):
        cands = outputs[o].get("candidates", {})
        cn = sorted(cands)
        fg.candidate_bars(ax, cn, [cands[c].get("cv_rmse", np.nan) for c in cn], outputs[o].get("chosen"), o)
        for c in cn:
            rows.append([o, c, "chosen" if c == outputs[o].get("chosen") else "",
                         cands[c].get("cv_rmse"), cands[c].get("cv_nrmse"), cands[c].get("cv_max_abs")])
    cv = qa.get("cross_validation", {})
    sec.figure(fig, f"{key}: {cv.get('folds', 'k')}-fold CV error of every candidate (chosen in orange)")
    sec.h("Candidates and the choice")
    sec.table(["output", "candidate", "", "CV RMSE", "CV NRMSE", "CV max |error|"], rows, left=3)
    sec.table(["output", "chosen", "reason"], [[o, outputs[o].get("chosen"), outputs[o].get("reason")]
                                               for o in names], left=3)

    _parity_and_residuals(sec, pack, qa, cv)
    for label, value in (("grid", qa.get("grid")), ("moments", qa.get("moments"))):
        if isinstance(value, dict):
            sec.h(label)
            sec.table(["", "value"], [[k, cell(v)]
                                      for k, v in sorted(value.items())], left=2)
    _surface_grouped(sec, qa)
    sec.h("Merged duplicate runs (excluded as separate points)")
    sec.exclusions = list(qa.get("merged_duplicates", []))
    records_table(sec, [d if isinstance(d, dict) else {"run": d} for d in sec.exclusions])
    validity_table(sec, lookup(pack.document(key), "validity") if key in pack.models else None)
    return sec



def _parity_and_residuals(sec: Section, pack, qa: dict, cv: dict) -> None:
    """Parity and residuals of the pack reader against the table rows the stage fitted."""
    key, outputs = sec.key, qa["outputs"]
    names = sorted(outputs)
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
        fig, axes = fg.panels2d(len(outs), ncols=3)
        for ax, o in zip(axes, outs):
            fitted = np.asarray(pred[o], float)
            measured = fitted - np.asarray(res[o], float)  # the stage's residual is reader - data
            fg.parity(ax, measured, fitted, o)
            m = fit_metrics(measured, fitted)
            chosen = outputs[o].get("chosen")
            cvr = lookup(outputs[o], "candidates", chosen, "cv_rmse")
            if cvr is not None:
                m["cv_rmse"] = cvr
                m["cv_method"] = f"{cv.get('folds', 'k')}-fold CV of {chosen}"
            sec.metrics[o] = m
        sec.figure(fig, f"{key}: parity (data about the VPP origin against the pack reader)")
        # one panel per input, every output on it scaled by its own RMSE: 5 panels, not 30
        fig, axes = fg.panels2d(len(surf.inputs), ncols=3)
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
