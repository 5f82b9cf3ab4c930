"""QA gates: minimum R² and maximum outlier counts, set in ``[qa]`` of campaign.toml.

A gate applies to every fit statistic a stage's QA document reports: each
``r2`` found anywhere in the document is held to ``min_r2``, and the length of
each ``outliers`` list to ``max_outliers``. A failed gate fails the build
(``on_fail = "error"``, the default) or is recorded as a warning in the pack.
"""

from __future__ import annotations

from typing import Iterator


def _walk(doc, path=()) -> Iterator[tuple[tuple, str, object]]:
    if isinstance(doc, dict):
        for key in sorted(doc):
            yield path, key, doc[key]
            yield from _walk(doc[key], path + (key,))
    elif isinstance(doc, list):
        for i, item in enumerate(doc):
            yield from _walk(item, path + (str(i),))


def fit_statistics(qa_doc: dict) -> tuple[list, list]:
    """``(r2 values, outlier lists)`` found in a QA document, each with its path."""
    r2, outliers = [], []
    for path, key, value in _walk(qa_doc):
        where = "/".join(path + (key,))
        if key == "r2" and isinstance(value, (int, float)) and not isinstance(value, bool):
            r2.append((where, float(value)))
        elif key == "outliers" and isinstance(value, list):
            outliers.append((where, len(value)))
    return r2, outliers


def _settings_for(qa_cfg: dict, model: str, where: str) -> dict:
    """Gate settings for one statistic: the global ones, then every matching ``[[qa.gate]]`` in
    file order (a gate matches a model or a family, ``foil`` for ``foil/rudder``, and, with
    ``figure``, only the statistics at or below that path, ``fit/al_m2`` for ``fit/al_m2/r2``)."""
    settings = {k: qa_cfg[k] for k in ("min_r2", "max_outliers", "on_fail") if k in qa_cfg}
    for gate in qa_cfg.get("gate", []):
        if not (gate["model"] == model or model.startswith(gate["model"] + "/")):
            continue
        figure = gate.get("figure")
        if figure is not None and not (where == figure or where.startswith(figure.rstrip("/") + "/")):
            continue
        settings.update({k: v for k, v in gate.items() if k not in ("model", "figure")})
    settings.setdefault("on_fail", "error")
    return settings


def apply_gates(cfg, outputs: dict) -> list[dict]:
    """Verdict of every gate on every QA document, in a stable order."""
    qa_cfg = cfg.qa or {}
    if not qa_cfg:
        return []
    verdicts = []
    for label in sorted(outputs):
        for key, doc in sorted(outputs[label].qa.items()):
            r2, outliers = fit_statistics(doc)
            for where, value in r2:
                s = _settings_for(qa_cfg, key, where)
                if "min_r2" in s:
                    ok = value >= s["min_r2"]
                    verdicts.append({"model": key, "figure": where, "gate": "min_r2", "limit": s["min_r2"],
                                     "value": value, "status": "passed" if ok else "failed",
                                     "on_fail": s["on_fail"],
                                     "message": f"{key}: {where} = {value:.4f} below min_r2 = {s['min_r2']}"})
            for where, count in outliers:
                s = _settings_for(qa_cfg, key, where)
                if "max_outliers" in s:
                    ok = count <= s["max_outliers"]
                    verdicts.append({"model": key, "figure": where, "gate": "max_outliers",
                                     "limit": s["max_outliers"], "value": count,
                                     "status": "passed" if ok else "failed", "on_fail": s["on_fail"],
                                     "message": f"{key}: {where} has {count} outliers, above "
                                                f"max_outliers = {s['max_outliers']}"})
    return verdicts
