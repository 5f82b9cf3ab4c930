"""What every report section shares: the :class:`Section` (blocks as data), fit statistics, tables.

Fit statistics are computed here, the same way for every fit, from the
measured values and the values the *pack reader* gives at the same inputs
(what the VPP will use): ``r2 = 1 - SS_res / SS_tot``, ``rmse = sqrt(mean(r²))``,
``max_abs_error = max |r|``. Cross-validation errors are the stage's own
(the fits know their folds); where a stage reports none the report says so.

A section holds no markup: its blocks are data (headings, paragraphs, tables
of values, figures as SVG text) that ``templates/section.html.j2`` renders.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .. import figures as fg

T975_NORMAL = 1.959963984540054  # two-sided 95 % quantile of the normal distribution
INTERPOLANT_RTOL = 1e-9  # RMS residual below this fraction of the data's spread: the fit interpolates
COLLAPSE_ROWS = 12  # a longer table is folded into <details> (open it to read every row)


@dataclass
class Section:
    """What the report shows of one QA document."""

    key: str
    renderer: str
    blocks: list = field(default_factory=list)     # dicts with a "kind", in order (see the template)
    metrics: dict = field(default_factory=dict)    # quantity -> fit statistics
    outliers: list = field(default_factory=list)
    exclusions: list = field(default_factory=list)
    figures: list = field(default_factory=list)    # figure titles
    missing: list = field(default_factory=list)    # what the QA document did not hold
    notes: list = field(default_factory=list)

    def h(self, text: str) -> None:
        self.blocks.append({"kind": "h", "text": text})

    def p(self, text: str, cls: str = "note") -> None:
        self.blocks.append({"kind": "p", "text": text, "cls": cls})

    def figure(self, fig, title: str) -> None:
        self.figures.append(title)
        # the title salts the SVG's ids: figures inlined in one page must not share an id
        self.blocks.append({"kind": "figure", "title": title, "svg": fg.svg(fig, salt=f"{self.key}|{title}")})

    def table(self, headers, rows, left: int = 1, collapse: bool = True) -> None:
        """A table of values (formatted by the template); ``collapse=False`` keeps a long one open."""
        rows = [list(r) for r in rows]
        self.blocks.append({"kind": "table", "headers": list(headers), "rows": rows, "left": left,
                            "collapsed": collapse and len(rows) > COLLAPSE_ROWS})

    def items(self, texts) -> None:
        self.blocks.append({"kind": "list", "items": [str(t) for t in texts]})

    def lack(self, what: str) -> None:
        self.missing.append(what)
        self.blocks.append({"kind": "p", "text": f"not in this QA document: {what}", "cls": "missing"})

    def to_json(self) -> dict:
        return {"renderer": self.renderer, "metrics": self.metrics, "outliers": self.outliers,
                "exclusions": self.exclusions, "figures": self.figures, "missing": self.missing,
                "notes": self.notes}


def fit_metrics(measured, fitted) -> dict:
    """R², RMSE and largest absolute error of ``fitted`` against ``measured``.

    Parameters
    ----------
    measured, fitted : array_like
        Same shape, same unit (the unit of the quantity).

    Returns
    -------
    dict
        ``n``, ``r2`` (None when ``measured`` is constant or ``fitted`` reproduces it to
        ``INTERPOLANT_RTOL`` of its spread: an interpolant, judged by its CV error alone),
        ``interpolates``, ``variance`` of ``measured``
        (population, what a cross-validated R² divides by), ``rmse``, ``max_abs_error``.
    """
    y, f = np.asarray(measured, float).ravel(), np.asarray(fitted, float).ravel()
    r = y - f
    ss_tot = float(np.sum((y - y.mean()) ** 2)) if y.size else 0.0
    ss_res = float(np.sum(r ** 2))
    # a fit that reproduces its points to rounding is an interpolant: its R² of 1 says nothing of quality
    interpolates = ss_tot > 0 and ss_res <= (INTERPOLANT_RTOL ** 2) * ss_tot
    return {"n": int(y.size), "r2": 1.0 - ss_res / ss_tot if ss_tot > 0 and not interpolates else None,
            "interpolates": bool(interpolates),
            "variance": ss_tot / y.size if y.size else None,
            "rmse": float(np.sqrt(np.mean(r ** 2))) if y.size else None,
            "max_abs_error": float(np.max(np.abs(r))) if y.size else None}


def student_t_central(t: float, dof: int) -> float:
    """``P(|T| <= t)`` for Student's t with an integer ``dof >= 1``, in closed form.

    Abramowitz and Stegun, *Handbook of Mathematical Functions* (1964), eq. 26.7.3
    (odd ``dof``) and 26.7.4 (even), with ``theta = atan(t / sqrt(dof))``: finite sums
    of positive terms, exact to rounding.
    """
    theta = math.atan(t / math.sqrt(dof))
    c2, s = math.cos(theta) ** 2, math.sin(theta)
    if dof % 2:
        term, total = math.cos(theta), 0.0
        for k in range(1, (dof - 1) // 2 + 1):  # cos + (2/3) cos**3 + ... (dof - 2 is the last power)
            total += term
            term *= c2 * (2 * k) / (2 * k + 1)
        return 2.0 / math.pi * (theta + s * total) if dof > 1 else 2.0 * theta / math.pi
    term, total = 1.0, 0.0
    for k in range(1, dof // 2 + 1):            # 1 + (1/2) cos**2 + (1 3)/(2 4) cos**4 + ...
        total += term
        term *= c2 * (2 * k - 1) / (2 * k)
    return s * total


def student_t_quantile(p: float, dof: int) -> float:
    """The ``p`` quantile (``p > 0.5``) of Student's t with an integer ``dof``, by bisection of
    :func:`student_t_central` to the last bit (scipy.stats costs a report 2 s to import)."""
    lo, hi = 0.0, 1.0
    while student_t_central(hi, dof) < 2.0 * p - 1.0:
        hi *= 2.0
    while hi - lo > 4.0 * math.ulp(hi):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if student_t_central(mid, dof) < 2.0 * p - 1.0 else (lo, mid)
    return 0.5 * (lo + hi)


def ci95(estimate: float, stderr: float, dof: int | None = None) -> tuple[float, float]:
    """Two-sided 95 % interval ``estimate -+ t stderr`` (Student t with ``dof``, normal without)."""
    q = student_t_quantile(0.975, int(dof)) if dof is not None and dof > 0 else T975_NORMAL
    return estimate - q * stderr, estimate + q * stderr


def metrics_table(sec: Section, unit_of=lambda q: "") -> None:
    rows = []
    for q, m in sec.metrics.items():
        r2 = "— (interpolant)" if m.get("interpolates") else m["r2"]
        rows.append([q, unit_of(q), m["n"], r2, m["rmse"], m["max_abs_error"], m.get("cv_rmse"),
                     m.get("cv_method", "not reported by the stage")])
    sec.table(["quantity", "unit", "points", "R²", "RMSE", "max |error|", "CV RMSE", "CV method"], rows, left=2)


def records_table(sec: Section, records: list, limit: int = 60) -> None:
    """A list of dicts as a table: nested dicts become columns ``a/b``, lists of numbers their values."""
    if not records:
        sec.p("none")
        return
    flat = [dict(_flat_items(r)) for r in records[:limit]]
    cols = sorted({k for r in flat for k in r})
    rows = [[r.get(c) for c in cols] for r in flat]
    sec.table(cols, rows, left=len(cols))
    if len(records) > limit:
        sec.p(f"... {len(records) - limit} more in the QA document")


def _flat_items(record: dict, prefix: str = ""):
    for k, v in record.items():
        if isinstance(v, dict):
            yield from _flat_items(v, f"{prefix}{k}/")
        else:
            yield f"{prefix}{k}", cell(v)


def cell(v):
    """A table cell of a nested value, never Python's repr: a list as its items (numbers at 4 digits),
    a dict as ``k: v``."""
    from ..html import fmt

    if isinstance(v, list):  # a list of lists: each inner one in parentheses, "(9, 12); (0, 0.5)"
        return "; ".join(f"({cell(x)})" for x in v) if v and all(isinstance(x, list) for x in v) else \
            ", ".join(cell(x) if isinstance(x, (list, dict)) else fmt(x) for x in v)
    if isinstance(v, dict):
        return "; ".join(f"{k}: {cell(x) if isinstance(x, (list, dict)) else fmt(x)}" for k, x in sorted(v.items()))
    return v


def validity_table(sec: Section, validity) -> None:
    if not validity or "inputs" not in validity:
        sec.lack("validity")
        return
    sec.h("Validity range (the hull of the fitted data; outside it the reader refuses unless extrapolate=True)")
    sec.table(["input", "lower", "upper"], [[n, lo, hi] for n, lo, hi in
                                            zip(validity["inputs"], validity["lower"], validity["upper"])])


def lookup(doc, *path):
    for key in path:
        if not isinstance(doc, dict) or key not in doc:
            return None
        doc = doc[key]
    return doc



def leaves(doc, path=()):
    if isinstance(doc, dict):
        for k in sorted(doc):
            yield from leaves(doc[k], path + (k,))
    elif not isinstance(doc, list):
        yield "/".join(path), doc



def is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)
