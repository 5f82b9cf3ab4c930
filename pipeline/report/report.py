"""The QA report of a pack: ``report.html`` (self-contained) and ``qa.json``.

The summary comes first: what is in the pack, what is missing and why, which
gates failed or warned, whether the data are synthetic. Then one section per
QA document (:mod:`.sections`). Same pack, same bytes: figures carry no
metadata and nothing depends on the clock.
"""

from __future__ import annotations

from pathlib import Path

from ..pack.format import canonical_json
from ..pack.writer import write_atomic
from . import sections
from .html import Raw, esc, status, table

REPORT_HTML = "report.html"
REPORT_JSON = "qa.json"


def gate_status(gate: dict) -> str:
    """``passed``, ``failed`` (fails the build) or ``warned`` (failed, recorded only)."""
    if gate["status"] != "failed":
        return "passed"
    return "failed" if gate.get("on_fail", "error") == "error" else "warned"


def _anchor(key: str) -> str:
    return "fit-" + key.replace("/", "-")


def _ranges(validity) -> str:
    if not validity:
        return "—"
    return ", ".join(f"{n} {lo:g}..{hi:g}" for n, lo, hi in
                     zip(validity["inputs"], validity["lower"], validity["upper"]))


def summary_html(pack, secs: list) -> str:
    meta = pack.meta
    parts = [f"<h1>QA report: {esc(pack.title)}</h1>",
             f"<p>campaign <b>{esc(pack.campaign)}</b>, pack version <b>{esc(pack.version)}</b>, "
             f"format {esc(pack.format_version)}, sha256 <code>{esc(pack.sha256)}</code></p>"]
    if pack.synthetic:
        parts.append('<div class="banner">SYNTHETIC DATA: this campaign was generated, not measured. '
                     "Its coefficients are for testing the pipeline, not for sailing.</div>")
    parts.append("<nav>" + "".join(f'<a href="#{_anchor(s.key)}">{esc(s.key)}</a>' for s in secs) + "</nav>")
    parts.append("<h2>Summary</h2><h3>In the pack</h3>")
    by_qa = {s.key: s for s in secs}
    rows = []
    for m in meta["models"]:
        s = by_qa.get(m["key"])
        worst = min((v["r2"] for v in s.metrics.values() if v.get("r2") is not None), default=None) if s else None
        rows.append([Raw(f'<a href="#{_anchor(m["key"])}">{esc(m["key"])}</a>') if s else m["key"], m["kind"],
                     _ranges(m.get("validity")), worst, len(s.outliers) if s else None,
                     len(s.exclusions) if s else None, len(s.figures) if s else None])
    parts.append(table(["model", "kind", "validity", "lowest R²", "outliers", "excluded", "figures"], rows, left=3))
    extra_qa = [s for s in secs if s.key not in {m["key"] for m in meta["models"]}]
    if extra_qa:
        parts.append("<p>QA documents without a model of their own (their results feed other models): "
                     + ", ".join(f'<a href="#{_anchor(s.key)}">{esc(s.key)}</a>' for s in extra_qa) + "</p>")
    no_qa = [m["key"] for m in meta["models"] if m["key"] not in by_qa]
    if no_qa:
        parts.append(f'<p class="missing">models without a QA document: {esc(", ".join(no_qa))}</p>')

    if meta.get("tables"):
        parts.append("<p>input tables (validated, SI): "
                     + esc(", ".join(f"{t['name']} ({t['rows']} rows from {t['source']})" for t in meta["tables"]))
                     + "</p>")
    parts.append("<h3>Missing from the pack</h3>")
    if meta["missing"]:
        parts.append(table(["stage", "why"], [[m["stage"], m["reason"]] for m in meta["missing"]], left=2))
    else:
        parts.append("<p>nothing: every stage ran</p>")
    incomplete = [s for s in secs if s.missing]
    if incomplete:
        parts.append(table(["QA document", "lacks"], [[s.key, "; ".join(s.missing)] for s in incomplete], left=2))

    parts.append("<h3>QA gates (campaign.toml [qa])</h3>")
    gates = meta.get("gates", [])
    if not gates:
        parts.append("<p>no gates set in campaign.toml</p>")
    else:
        counts = {w: sum(gate_status(g) == w for g in gates) for w in ("failed", "warned", "passed")}
        parts.append(f"<p>{counts['failed']} failed, {counts['warned']} warned, {counts['passed']} passed</p>")
        shown = sorted(gates, key=lambda g: ({"failed": 0, "warned": 1, "passed": 2}[gate_status(g)],
                                             g["model"], g["figure"], g["gate"]))
        parts.append(table(["status", "model", "figure", "gate", "limit", "value", "message"],
                           [[status(gate_status(g)), g["model"], g["figure"], g["gate"], g["limit"], g["value"],
                             g["message"] if gate_status(g) != "passed" else ""] for g in shown], left=4))

    parts.append("<h3>Excluded cases (ingest)</h3>")
    if meta["exclusions"]:
        parts.append(table(["file", "line", "case", "reason"],
                           [[e["path"], e["line"], e["case_id"], e["reason"]] for e in meta["exclusions"]], left=1))
    else:
        parts.append("<p>none</p>")
    if meta.get("notes"):
        parts.append("<h3>Build notes</h3><ul>" + "".join(f"<li>{esc(n)}</li>" for n in meta["notes"]) + "</ul>")
    changelog = pack.files.get("CHANGELOG.md")  # a release (pipeline/report/release.py) carries one
    if changelog is not None:
        parts.append(f"<h3>Changelog of this release</h3><pre>{esc(changelog.decode('utf-8'))}</pre>")
    prov = pack.provenance
    parts.append("<h3>Provenance</h3>")
    parts.append(table(["", "value"], [["code version", prov.get("code_version")],
                                       ["code sha256", prov.get("code_sha256")],
                                       ["python", prov.get("python")]]
                       + [[f"package {k}", v] for k, v in sorted(prov.get("packages", {}).items())]
                       + [[f"raw {k}", v] for k, v in sorted(prov.get("raw_files", {}).items())], left=2))
    return "\n".join(parts)


def build_report(pack) -> tuple[str, dict]:
    """``(html, qa_summary)`` of a loaded pack."""
    from .html import document

    secs = [sections.render(pack, key) for key in pack.qa_keys]
    body = [summary_html(pack, secs)]
    for s in secs:
        body.append(f'<h2 id="{_anchor(s.key)}">{esc(s.key)}</h2>')
        body.extend(s.blocks)
    gates = pack.meta.get("gates", [])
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
    title = f"QA report {pack.campaign} {pack.version}" + (" (SYNTHETIC)" if pack.synthetic else "")
    return document(title, "\n".join(body)), summary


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

