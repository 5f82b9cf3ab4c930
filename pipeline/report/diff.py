"""What changed between two packs: coefficients (in standard errors) and surfaces.

Two packs are the **same** when they hold the same models with model
documents equal within the reproducibility tolerance
(:mod:`coefpack.pipeline.reproducibility`; provenance, version and QA
documents may differ); otherwise they have **changed**. For every model
present in both whose document changed beyond the tolerance:

* every scalar coefficient that moved beyond it, with ``delta = b - a`` and,
  where the documents give non-zero standard errors,
  ``sigmas = delta / sqrt(se_a² + se_b²)``;
* every output surface evaluated by the pack readers on a grid over the
  intersection of the two validity ranges that moved beyond the tolerance:
  the largest ``|b - a|``, where it is, and that change over the fit's
  residual standard deviation (``scale``) where the QA document gives one
  above the tolerance's ``atol`` (a zero-up-to-rounding scale is no yardstick).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ..reproducibility import POLICY, Tolerance, compare_values
from .html import Raw, esc, img, table

GRID_POINTS = 4000  # evaluation points per model (spread over its inputs)


@dataclass(frozen=True)
class CoefficientChange:
    """One scalar coefficient of one model (``a`` or ``b`` None when only one pack has it)."""

    model: str
    name: str
    a: float | None
    b: float | None
    stderr_a: float | None = None
    stderr_b: float | None = None

    @property
    def delta(self) -> float | None:
        return None if self.a is None or self.b is None else self.b - self.a

    @property
    def sigmas(self) -> float | None:
        """``delta`` in combined standard errors ``sqrt(se_a² + se_b²)``; None without them."""
        if self.delta is None or self.stderr_a is None or self.stderr_b is None:
            return None
        s = math.hypot(self.stderr_a, self.stderr_b)
        return self.delta / s if s > 0 else None

    @property
    def relative(self) -> float | None:
        return self.delta / abs(self.a) if self.delta is not None and self.a else None

    def to_dict(self) -> dict:
        return {**asdict(self), "delta": self.delta, "sigmas": self.sigmas, "relative": self.relative}


@dataclass(frozen=True)
class SurfaceChange:
    """Largest change of one output of one model over the common validity range."""

    model: str
    output: str
    max_abs_change: float
    at: dict                       # input -> value where the largest change is
    scale: float | None = None     # residual std of the fit (a), same unit as the output
    scale_name: str = ""
    points: int = 0

    @property
    def in_scale(self) -> float | None:
        return self.max_abs_change / self.scale if self.scale else None

    def to_dict(self) -> dict:
        return {**asdict(self), "in_scale": self.in_scale}


@dataclass
class PackDiff:
    a: dict
    b: dict
    added: list = field(default_factory=list)
    removed: list = field(default_factory=list)
    changed: list = field(default_factory=list)
    unchanged: list = field(default_factory=list)
    coefficients: list = field(default_factory=list)
    surfaces: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    raw_files_changed: list = field(default_factory=list)
    tolerance: Tolerance = POLICY
    largest_relative: float = 0.0   # largest relative change of a model number within the tolerance

    @property
    def status(self) -> str:
        return "changed" if self.added or self.removed or self.changed else "same"

    @property
    def verdict(self) -> str:
        """``same``, ``same within numerical noise (largest relative change 3e-16)`` or ``changed``."""
        if self.status == "same" and self.largest_relative > 0:
            return f"same within numerical noise (largest relative change {self.largest_relative:.1g})"
        return self.status

    def to_dict(self) -> dict:
        return {"status": self.status, "verdict": self.verdict, "largest_relative_change": self.largest_relative,
                "tolerance": {"rtol": self.tolerance.rtol, "atol": self.tolerance.atol}, "a": self.a, "b": self.b, "added": self.added, "removed": self.removed,
                "changed": self.changed, "unchanged": self.unchanged,
                "coefficients": [c.to_dict() for c in self.coefficients],
                "surfaces": [s.to_dict() for s in self.surfaces if s.max_abs_change > 0],
                "raw_files_changed": self.raw_files_changed, "notes": self.notes}


# --------------------------------------------------------------------------- #
# coefficients
# --------------------------------------------------------------------------- #
def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _stderr_key(doc: dict, key: str) -> str | None:
    """The sibling holding the standard error of ``doc[key]`` (``ce`` -> ``ce_stderr``,
    ``effective_span_m`` -> ``effective_span_stderr_m``, ``dcd_dtwist_per_deg`` -> ``dcd_dtwist_stderr``)."""
    for s in sorted(doc):
        if "stderr" in s and s != key:
            base = s.replace("_stderr", "")
            if base == key or key.startswith(base + "_"):
                return s
    return None


def coefficients_of(doc, path: str = "") -> dict[str, tuple[float, float | None]]:
    """Every scalar number of a model document with its standard error where it has one.

    ``{"coefficients/AL0": (estimate, stderr), "effective_span/ce": (value, stderr), ...}``.
    Lists (spline knots and coefficients, grids) are left to :func:`surface_changes`.
    """
    out: dict = {}
    if not isinstance(doc, dict):
        return out
    if _number(doc.get("estimate")):
        return {path: (float(doc["estimate"]), doc.get("stderr") if _number(doc.get("stderr")) else None)}
    if _number(doc.get("value")) and _number(doc.get("stderr")):
        return {path: (float(doc["value"]), float(doc["stderr"]))}
    for k in sorted(doc):
        v = doc[k]
        where = f"{path}/{k}" if path else k
        if isinstance(v, dict):
            out.update(coefficients_of(v, where))
        elif _number(v) and "stderr" not in k:
            s = _stderr_key(doc, k)
            out[where] = (float(v), float(doc[s]) if s and _number(doc[s]) else None)
    return out


def coefficient_changes(key: str, doc_a: dict, doc_b: dict, tolerance: Tolerance = POLICY) -> list[CoefficientChange]:
    """Coefficients present in one document only, or moved beyond ``tolerance``."""
    ca, cb = coefficients_of(doc_a), coefficients_of(doc_b)
    changes = []
    for name in sorted(set(ca) | set(cb)):
        (a, sa), (b, sb) = ca.get(name, (None, None)), cb.get(name, (None, None))
        if a is None or b is None or not tolerance.close(a, b):
            changes.append(CoefficientChange(key, name, a, b, sa, sb))
    return changes


# --------------------------------------------------------------------------- #
# surfaces, through the pack readers
# --------------------------------------------------------------------------- #
# Family -> how to evaluate its reader object on a mapping of input arrays (all with extrapolate=True);
# the rows follow the family table of pipeline/pack/models/__init__.py.
EVALUATORS = {
    "aero": lambda m, p: dict(m.coefficients(p["awa_deg"], extrapolate=True)),
    "foil": lambda m, p: m.force_areas(p["u_mps"], p["leeway_deg"], p["pitch_deg"], p["fly_mm"],
                                       extrapolate=True)._asdict(),
    "hull": lambda m, p: {"resistance_n": m.resistance_n(p["u_mps"], p["buoyancy_m3"], extrapolate=True)},
    "surface": lambda m, p: dict(m.predict(extrapolate=True, **p)),
}


def evaluator(pack, key: str):
    """``(validity, f)`` of a model: ``f(mapping of input arrays) -> mapping of output arrays``.

    ``f`` evaluates with ``extrapolate=True``; callers keep the points inside
    ``validity`` (a box, possibly cut to the data's convex hull).
    """
    family = key.split("/")[0]
    if family not in EVALUATORS:
        raise KeyError(f"no reader for model family '{family}'")
    model = pack.model(key)
    return model.validity, lambda points: EVALUATORS[family](model, points)


def inside(validity, points: dict) -> np.ndarray:
    """Mask of the points (mapping of equal-length arrays) inside ``validity``."""
    return ~validity.outside(np.column_stack([points[n] for n in validity.names]))


def _grid(inputs, lower, upper) -> dict:
    d = len(inputs)
    n = 200 if d == 1 else max(2, min(60, int(round(GRID_POINTS ** (1.0 / d)))))
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(lower, upper)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return {name: g.ravel() for name, g in zip(inputs, mesh)}


def _surface_scales(qa: dict) -> dict:
    out = {}
    for o, d in qa["outputs"].items():
        cv = d.get("candidates", {}).get(d.get("chosen"), {}).get("cv_rmse")
        if cv:
            out[o] = cv
    return out


# Family -> (QA field that must be a mapping, its scales per output, what the scale is).
QA_SCALES = {
    "aero": ("residual_std", lambda qa: dict(qa["residual_std"]), "residual std of the smoothing fit"),
    "foil": ("fit", lambda qa: {q: s["residual_std_m2"] for q, s in qa["fit"].items() if "residual_std_m2" in s},
             "residual std of the regression"),
    "surface": ("outputs", _surface_scales, "CV RMSE of the chosen form"),
}


def _scales(pack, key: str) -> tuple[dict, str]:
    """Residual standard deviation of each output of the fit, from its QA document."""
    try:
        qa = pack.qa(key)
    except KeyError:
        return {}, ""
    row = QA_SCALES.get(key.split("/")[0])
    if row is None or not isinstance(qa.get(row[0]), dict):
        return {}, ""
    return row[1](qa), row[2]


def common_box(pa, key: str, pb):
    """``(inputs, lower, upper, va, fa, vb, fb)``: the intersection of the two validity boxes, or None."""
    va, fa = evaluator(pa, key)
    vb, fb = evaluator(pb, key)
    if va.names != vb.names:
        return None
    lo, hi = np.maximum(va.lower, vb.lower), np.minimum(va.upper, vb.upper)
    if np.any(lo > hi):
        return None
    return list(va.names), lo, hi, va, fa, vb, fb


def surface_changes(pa, pb, key: str, tolerance: Tolerance = POLICY) -> list[SurfaceChange]:
    """Outputs of model ``key`` that moved beyond ``tolerance`` somewhere on the common grid."""
    box = common_box(pa, key, pb)
    if box is None:
        raise ValueError("the inputs or validity ranges of the two packs do not overlap")
    inputs, lo, hi, va, fa, vb, fb = box
    pts = _grid(inputs, lo, hi)
    keep = inside(va, pts) & inside(vb, pts)
    if not keep.any():
        raise ValueError("no grid point lies inside both validity ranges")
    pts = {n: v[keep] for n, v in pts.items()}
    ya, yb = fa(pts), fb(pts)
    scales, scale_name = _scales(pa, key)
    scales = {o: s for o, s in scales.items() if s > tolerance.atol}
    out = []
    for o in sorted(set(ya) & set(yb)):
        a, b = np.asarray(ya[o], float), np.asarray(yb[o], float)
        d = np.abs(b - a)
        if np.all(d <= tolerance.atol + tolerance.rtol * np.maximum(np.abs(a), np.abs(b))):
            continue  # numerical noise
        i = int(np.argmax(d))
        out.append(SurfaceChange(key, o, float(d[i]), {n: float(pts[n][i]) for n in inputs},
                                 scales.get(o), scale_name if o in scales else "", int(d.size)))
    return out


# --------------------------------------------------------------------------- #
# the comparison
# --------------------------------------------------------------------------- #
def _label(pack, where: str) -> dict:
    return {"path": str(where), "campaign": pack.campaign, "version": pack.version, "sha256": pack.sha256}


def diff_packs(pa, pb, where_a: str = "A", where_b: str = "B", tolerance: Tolerance = POLICY) -> PackDiff:
    """Compare two loaded packs (``a`` the old, ``b`` the new); numbers within ``tolerance`` are the same."""
    d = PackDiff(_label(pa, where_a), _label(pb, where_b), tolerance=tolerance)
    ka, kb = set(pa.models), set(pb.models)
    d.added, d.removed = sorted(kb - ka), sorted(ka - kb)
    if pa.campaign != pb.campaign:
        d.notes.append(f"different campaigns: {pa.campaign} and {pb.campaign}")
    ra, rb = pa.provenance.get("raw_files", {}), pb.provenance.get("raw_files", {})
    d.raw_files_changed = sorted(f for f in set(ra) | set(rb) if ra.get(f) != rb.get(f))
    for key in sorted(ka & kb):
        doc_a, doc_b = pa.document(key), pb.document(key)
        same = compare_values(doc_a, doc_b, tolerance=tolerance, where=key)
        if same.same:
            d.unchanged.append(key)
            d.largest_relative = max(d.largest_relative, same.largest_relative)
            continue
        d.changed.append(key)
        d.coefficients.extend(coefficient_changes(key, doc_a, doc_b, tolerance))
        try:
            d.surfaces.extend(surface_changes(pa, pb, key, tolerance))
        except Exception as exc:  # a reader that cannot evaluate is reported, not fatal: the docs differ anyway
            d.notes.append(f"{key}: surfaces not compared ({type(exc).__name__}: {exc})")
    return d


def text_summary(d: PackDiff, limit: int = 40) -> str:
    lines = [f"{d.verdict}: {d.a['campaign']} {d.a['version']} ({d.a['path']}) -> "
             f"{d.b['campaign']} {d.b['version']} ({d.b['path']})"]
    for k in d.added:
        lines.append(f"  added   {k}")
    for k in d.removed:
        lines.append(f"  removed {k}")
    for k in d.changed:
        lines.append(f"  changed {k}")
    ranked = sorted(d.coefficients, key=lambda c: -abs(c.sigmas if c.sigmas is not None else 0.0))
    for c in ranked[:limit]:
        sig = f", {c.sigmas:+.2f} sigma" if c.sigmas is not None else ""
        rel = f" ({c.relative:+.2%})" if c.relative is not None else ""
        lines.append(f"    {c.model} {c.name}: {_g(c.a)} -> {_g(c.b)}{rel}{sig}")
    if len(ranked) > limit:
        lines.append(f"    ... {len(ranked) - limit} more coefficients")
    for s in d.surfaces:
        if s.max_abs_change > 0:
            scale = f" = {s.in_scale:.3g} x {s.scale_name}" if s.in_scale is not None else ""
            lines.append(f"    {s.model} {s.output}: max |change| {s.max_abs_change:.4g}{scale}")
    for f in d.raw_files_changed:
        lines.append(f"  raw file changed: {f}")
    lines.extend(f"  note: {n}" for n in d.notes)
    return "\n".join(lines)


def _g(v) -> str:
    return "absent" if v is None else f"{v:.6g}"


def overlay_figures(pa, pb, key: str) -> bytes | None:
    """Curves of both packs over the first input (others at mid-range), one panel per output."""
    from . import figures as fg

    box = common_box(pa, key, pb)
    if box is None:
        return None
    inputs, lo, hi, va, fa, vb, fb = box
    x = np.linspace(lo[0], hi[0], 150)
    pts = {inputs[0]: x, **{n: np.full_like(x, 0.5 * (l + h)) for n, l, h in zip(inputs[1:], lo[1:], hi[1:])}}
    keep = inside(va, pts) & inside(vb, pts)
    ya, yb = fa(pts), fb(pts)
    outs = sorted(set(ya) & set(yb))
    fig, axes = fg.panels(len(outs), ncols=4)
    for ax, o in zip(axes, outs):
        # outside either validity range (the data's hull) nothing is drawn
        ax.plot(x, np.where(keep, np.asarray(ya[o], float), np.nan), color="#1f77b4", lw=1.5, label="A")
        ax.plot(x, np.where(keep, np.asarray(yb[o], float), np.nan), color="#d62728", lw=1.2, ls="--", label="B")
        ax.set_xlabel(inputs[0])
        ax.set_title(o, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    return fg.png(fig)


def diff_html(d: PackDiff, pa, pb, vmg=None) -> str:
    from .html import document

    parts = [f"<h1>Pack diff: {esc(d.verdict)}</h1>",
             table(["", "path", "campaign", "version", "sha256"],
                   [["A", d.a["path"], d.a["campaign"], d.a["version"], d.a["sha256"]],
                    ["B", d.b["path"], d.b["campaign"], d.b["version"], d.b["sha256"]]], left=5)]
    parts.append(table(["models", ""], [["added", ", ".join(d.added) or "none"],
                                        ["removed", ", ".join(d.removed) or "none"],
                                        ["changed", ", ".join(d.changed) or "none"],
                                        ["unchanged", ", ".join(d.unchanged) or "none"],
                                        ["raw files changed", ", ".join(d.raw_files_changed) or "none"]], left=2))
    if d.coefficients:
        parts.append("<h2>Coefficients that moved</h2>")
        parts.append(table(["model", "coefficient", "A", "B", "B - A", "relative", "stderr A", "stderr B",
                            "(B - A) / combined stderr"],
                           [[c.model, c.name, c.a, c.b, c.delta, c.relative, c.stderr_a, c.stderr_b, c.sigmas]
                            for c in d.coefficients], left=2))
    moved = [s for s in d.surfaces if s.max_abs_change > 0]
    if moved:
        parts.append("<h2>Surfaces that moved (pack readers on a grid over the common validity range)</h2>")
        parts.append(table(["model", "output", "max |B - A|", "where", "scale", "in scale", "grid points"],
                           [[s.model, s.output, s.max_abs_change,
                             ", ".join(f"{k} {v:.4g}" for k, v in s.at.items()), Raw(esc(s.scale_name or "—")),
                             s.in_scale, s.points] for s in moved], left=2))
    for key in d.changed:
        try:
            png = overlay_figures(pa, pb, key)
        except Exception as exc:  # drawing is best effort; the tables above are the diff
            parts.append(f'<p class="missing">{esc(key)}: no overlay ({esc(type(exc).__name__)}: {esc(exc)})</p>')
            continue
        if png is not None:
            parts.append(f"<h3>{esc(key)}: A (solid) and B (dashed) over the first input, others at mid-range</h3>"
                         + img(png, f"{key} overlay"))
    if vmg is not None:
        parts.append("<h2>VMG change (coefpack.vpp.compare.vmg_change)</h2>"
                     f"<pre>{esc(json.dumps(vmg, indent=1, sort_keys=True, default=str))}</pre>")
    if d.notes:
        parts.append("<ul>" + "".join(f"<li>{esc(n)}</li>" for n in d.notes) + "</ul>")
    return document(f"coefpack diff: {d.status}", "\n".join(parts))
