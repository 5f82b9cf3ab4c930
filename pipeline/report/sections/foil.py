"""The section of a foil fit: seed 000 Fig. 10-11 (eq. 17-20), residuals, coefficients, trends."""

from __future__ import annotations

import numpy as np

from .. import figures as fg
from .common import Section, lookup, fit_metrics, metrics_table, records_table, validity_table


def render_foil(pack, key: str, qa: dict) -> Section:
    sec = Section(key, "foil")
    cases = qa["cases"]
    quantities = [q for q in ("al_m2", "ad_m2", "as_m2") if q in cases and f"{q}_fit" in cases]
    quantities += sorted(q[:-4] for q in cases if q.endswith("_fit") and q[:-4] not in quantities and q[:-4] in cases)
    doc = pack.document(key) if key in pack.models else None
    validity = qa.get("validity") or lookup(doc, "validity")
    inputs = [i for i in (validity or {}).get("inputs", ["u_mps", "leeway_deg", "pitch_deg", "fly_mm"]) if i in cases]
    ids = np.asarray(cases.get("case_id", []), dtype=object)
    sec.outliers = list(qa.get("outliers", []))
    flagged = {q: np.isin(ids, [o.get("case_id") for o in sec.outliers if o.get("quantity", q) == q])
               for q in quantities}
    _figures(sec, key, cases, quantities, inputs, flagged)
    _statistics(sec, qa, cases, quantities, flagged)
    _coefficients(sec, qa.get("coefficients") or lookup(doc, "coefficients"))
    _diagnostics(sec, qa)
    validity_table(sec, validity)
    return sec


def _figures(sec: Section, key: str, cases: dict, quantities: list, inputs: list, flagged: dict) -> None:
    """Seed 000 Fig. 10-11 (the regression against the CFD results) and residuals by input."""
    fig, axes = fg.panels2d(len(quantities), ncols=3)
    for ax, q in zip(axes, quantities):
        fg.parity(ax, cases[q], cases[f"{q}_fit"], q, flagged[q])
    sec.figure(fig, f"{key}: force-area regression against the CFD results (seed 000 Fig. 10-11)")
    fig, axes = fg.panels2d(len(quantities) * len(inputs), ncols=max(1, len(inputs)))
    for i, q in enumerate(quantities):
        r = np.asarray(cases[q], float) - np.asarray(cases[f"{q}_fit"], float)
        for j, x in enumerate(inputs):
            fg.residuals(axes[i * len(inputs) + j], cases[x], r, x, f"{q} residual", flagged[q])
    sec.figure(fig, f"{key}: residuals against each input")


def _statistics(sec: Section, qa: dict, cases: dict, quantities: list, flagged: dict) -> None:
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


def _coefficients(sec: Section, coefs: dict | None) -> None:
    sec.h("Coefficients (eq. 18-20) with standard errors and 95 % intervals")
    if not coefs:
        sec.lack("coefficients")
        return
    sec.table(["coefficient", "quantity", "unit", "estimate", "stderr", "95 % low", "95 % high", "at a bound"],
              [[n, c.get("quantity"), c.get("unit"), c.get("estimate"), c.get("stderr"), c.get("ci95_low"),
                c.get("ci95_high"), c.get("bound_active")] for n, c in sorted(coefs.items())], left=3)


def _diagnostics(sec: Section, qa: dict) -> None:
    """Constraints, residual trends, the hull's share of the box, outliers and exclusions."""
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
