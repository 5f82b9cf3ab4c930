"""The QA report of a pack: ``report.html`` (self-contained) and ``qa.json``.

The summary comes first: the verdict of the gates, every model with its
gates, its worst gated figure and its cross-validated error, every gate, what
is missing and why, whether the data are synthetic. Then one section per QA
document (:mod:`.sections`). The page is rendered from the Jinja2 templates
in ``templates/``; the sections hand them data, not markup. Same pack, same bytes: figures carry no
metadata and nothing depends on the clock.
"""

from __future__ import annotations

from pathlib import Path

from ..pack.format import canonical_json
from ..pack.writer import write_atomic
from . import sections
from .html import Raw, esc, fmt, status
from .sections.common import Section
from .templates import render_page

REPORT_HTML = "report.html"
REPORT_JSON = "qa.json"


GATE_ORDER = {"failed": 0, "warned": 1, "passed": 2}


def gate_status(gate: dict) -> str:
    """``passed``, ``failed`` (fails the build) or ``warned`` (failed, recorded only)."""
    if gate["status"] != "failed":
        return "passed"
    return "failed" if gate.get("on_fail", "error") == "error" else "warned"


def _anchor(key: str) -> str:
    return "fit-" + key.replace("/", "-")


def _link(key: str) -> Raw:
    return Raw(f'<a href="#{_anchor(key)}">{esc(key)}</a>')


def _ranges(validity) -> str:
    if not validity:
        return "—"
    return ", ".join(f"{n} {lo:g}..{hi:g}" for n, lo, hi in
                     zip(validity["inputs"], validity["lower"], validity["upper"]))


def gate_margin(gate: dict) -> float:
    """How far a gate's value is inside its limit (negative: failed); the worst figure has the least."""
    if gate["gate"] == "min_r2":
        return float(gate["value"]) - float(gate["limit"])
    return float(gate["limit"]) - float(gate["value"])


def worst_gate(gates: list) -> dict | None:
    """The gate of one model closest to (or furthest beyond) its limit; failures before warnings."""
    if not gates:
        return None
    return min(gates, key=lambda g: (GATE_ORDER[gate_status(g)], gate_margin(g), g["figure"]))


def cv_r2(metric: dict) -> float | None:
    """Cross-validated R² (Q² = 1 - CV MSE / variance of the data), or None without a CV error.

    Unlike the R² of a fit reproducing its own points (1 for an interpolant),
    Q² measures prediction of points the fit has not seen (Allen 1974,
    "The relationship between variable selection and data augmentation and a
    method for prediction", Technometrics 16(1), the PRESS statistic).
    """
    var, cv = metric.get("variance"), metric.get("cv_rmse")
    if cv is None or not var:
        return None
    return 1.0 - float(cv) ** 2 / float(var)


def worst_cv(sec) -> tuple:
    """``(quantity, Q², CV RMSE, method)`` of the section's least predictable quantity, or Nones."""
    scored = [(cv_r2(m), q, m) for q, m in sec.metrics.items() if cv_r2(m) is not None]
    if not scored:
        return None, None, None, None
    q2, q, m = min(scored, key=lambda t: (t[0], t[1]))
    return q, q2, m["cv_rmse"], m.get("cv_method")


def _model_rows(meta: dict, by_qa: dict) -> list:
    rows = []
    for m in meta["models"]:
        key, s = m["key"], by_qa.get(m["key"])
        gates = [g for g in meta.get("gates", []) if g["model"] == key]
        worst = worst_gate(gates)
        verdict = status(gate_status(worst)) if worst else "no gate"
        n_bad = sum(gate_status(g) != "passed" for g in gates)
        q, q2, cvr, method = worst_cv(s) if s else (None, None, None, None)
        rows.append([_link(key) if s else key, m["kind"], _ranges(m.get("validity")), verdict,
                     f"{len(gates) - n_bad} of {len(gates)}" if gates else "—",
                     f"{worst['figure']} = {fmt(worst['value'])} (limit {fmt(worst['limit'])})" if worst else "—",
                     f"{q}: Q² {fmt(q2, 6)}, CV RMSE {fmt(cvr)} ({method})" if q else "no cross-validation",
                     len(s.outliers) if s else None, len(s.exclusions) if s else None,
                     len(s.figures) if s else None])
    return rows


def _gates(summary, gates: list) -> None:
    summary.h("QA gates (campaign.toml [qa]), every one: the worst first")
    if not gates:
        summary.p("no gates set in campaign.toml")
        return
    counts = {w: sum(gate_status(g) == w for g in gates) for w in GATE_ORDER}
    summary.p(f"{counts['failed']} failed, {counts['warned']} warned, {counts['passed']} passed. A gate holds "
              "every R² its stage's QA document reports (fit lines and regressions) and every outlier count; "
              "the smoothing and reproduction R² the report computes below are figures to read, not gated.")
    shown = sorted(gates, key=lambda g: (GATE_ORDER[gate_status(g)], gate_margin(g), g["model"], g["figure"]))
    summary.table(["status", "model", "figure", "gate", "limit", "value", "message"],
                  [[status(gate_status(g)), _link(g["model"]), g["figure"], g["gate"], g["limit"], g["value"],
                    g["message"] if gate_status(g) != "passed" else ""] for g in shown],
                  left=4, collapse=False)  # a failed gate must not hide behind a fold


def summary_blocks(pack, secs: list):
    """The summary as a section of blocks: models and gates first, then what is missing and where from."""
    meta = pack.meta
    summary = Section("summary", "summary")
    by_qa = {s.key: s for s in secs}
    summary.h("Every model: its gates, its worst gated figure, its cross-validated error")
    summary.table(["model", "kind", "validity", "gates", "passed", "worst gated figure",
                   "least predictable quantity (cross-validated)", "outliers", "excluded", "figures"],
                  _model_rows(meta, by_qa), left=7)
    extra_qa = [s.key for s in secs if s.key not in {m["key"] for m in meta["models"]}]
    if extra_qa:
        summary.p("QA documents without a model of their own (their results feed other models): "
                  + ", ".join(extra_qa))
    no_qa = [m["key"] for m in meta["models"] if m["key"] not in by_qa]
    if no_qa:
        summary.p(f"models without a QA document: {', '.join(no_qa)}", "missing")
    _gates(summary, meta.get("gates", []))
    if meta.get("tables"):
        summary.p("input tables (validated, SI): "
                  + ", ".join(f"{t['name']} ({t['rows']} rows from {t['source']})" for t in meta["tables"]))
    summary.h("Missing from the pack")
    if meta["missing"]:
        summary.table(["stage", "why"], [[m["stage"], m["reason"]] for m in meta["missing"]], left=2)
    else:
        summary.p("nothing: every stage ran")
    incomplete = [s for s in secs if s.missing]
    if incomplete:
        summary.table(["QA document", "lacks"], [[s.key, "; ".join(s.missing)] for s in incomplete], left=2)
    summary.h("Excluded cases (ingest)")
    if meta["exclusions"]:
        summary.table(["file", "line", "case", "reason"],
                      [[e["path"], e["line"], e["case_id"], e["reason"]] for e in meta["exclusions"]], left=1)
    else:
        summary.p("none")
    if meta.get("notes"):
        summary.h("Build notes")
        summary.items(meta["notes"])
    changelog = pack.files.get("CHANGELOG.md")  # a release (pipeline/report/release.py) carries one
    if changelog is not None:
        summary.h("Changelog of this release")
        summary.blocks.append({"kind": "p", "text": changelog.decode("utf-8"), "cls": "pre"})
    prov = pack.provenance
    summary.h("Provenance")
    summary.table(["", "value"], [["code version", prov.get("code_version")],
                                  ["code sha256", prov.get("code_sha256")], ["python", prov.get("python")]]
                  + [[f"package {k}", v] for k, v in sorted(prov.get("packages", {}).items())]
                  + [[f"raw {k}", v] for k, v in sorted(prov.get("raw_files", {}).items())], left=2)
    return summary.blocks


def verdict(gates: list) -> dict:
    """The sign-off line at the top of the page."""
    counts = {w: sum(gate_status(g) == w for g in gates) for w in GATE_ORDER}
    if not gates:
        return {"status": "warned", "text": "no QA gate set: nothing was checked against a limit"}
    word = "failed" if counts["failed"] else "warned" if counts["warned"] else "passed"
    return {"status": word, "text": f"gates {word}: {counts['failed']} failed, {counts['warned']} warned, "
                                    f"{counts['passed']} passed of {len(gates)}"}


def build_report(pack) -> tuple[str, dict]:
    """``(html, qa_summary)`` of a loaded pack."""
    secs = [sections.render(pack, key) for key in pack.qa_keys]
    gates = pack.meta.get("gates", [])
    title = f"QA report {pack.campaign} {pack.version}" + (" (SYNTHETIC)" if pack.synthetic else "")
    page = render_page("report.html.j2", title=title, pack=pack, verdict=verdict(gates),
                       summary=summary_blocks(pack, secs),
                       sections=[{"key": s.key, "anchor": _anchor(s.key), "blocks": s.blocks} for s in secs])
    summary = {
        "campaign": pack.campaign, "title": pack.title, "pack_version": pack.version,
        "format_version": pack.format_version, "pack_sha256": pack.sha256, "synthetic": pack.synthetic,
        "models": pack.models, "missing": pack.missing, "exclusions": pack.meta["exclusions"],
        "gates": {"failed": [g for g in gates if gate_status(g) == "failed"],
                  "warned": [g for g in gates if gate_status(g) == "warned"],
                  "passed": sum(gate_status(g) == "passed" for g in gates)},
        "fits": {s.key: s.to_json() for s in secs},
        "images": sum(len(s.figures) for s in secs),
    }
    return page, summary


def default_out(pack) -> Path:
    return Path("fits") / "reports" / pack.campaign


def write_report(pack_path, out_dir=None) -> Path:
    """Render the report of the pack at ``pack_path`` into ``out_dir`` atomically; return the folder.

    ``out_dir`` defaults to ``fits/reports/<campaign>/``; it must not be the pack
    itself (a pack holds only the files its manifest lists).
    """
    from coefpack import load_pack

    from ..outputs import check_target

    if out_dir is not None:
        check_target(out_dir, "report")  # before reading the pack: a wrong --out fails at once
    pack = load_pack(pack_path)
    out = check_target(default_out(pack) if out_dir is None else out_dir, "report", make_parents=out_dir is None)
    page, summary = build_report(pack)
    write_atomic({REPORT_HTML: page.encode("utf-8"), REPORT_JSON: canonical_json(summary)}, out)
    return out

