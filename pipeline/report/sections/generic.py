"""The section of a QA document nobody has a renderer for: every number, arrays drawn."""

from __future__ import annotations

import numpy as np

from .. import figures as fg
from .common import Section, leaves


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
        fig, axes = fg.panels2d(len(ys), ncols=4)
        for ax, y in zip(axes, ys):
            fg.data_and_curve(ax, group[x], group[y], xlabel=x, ylabel=y)
        sec.figure(fig, f"{key}: {where}: {', '.join(ys)} against {x}")
    values = [(p, v) for p, v in leaves(qa) if not isinstance(v, dict)]
    sec.h("Values")
    sec.table(["entry", "value"], values[:300], left=1)
    if len(values) > 300:
        sec.p(f"... {len(values) - 300} more")
    r2 = [(p, v) for p, v in values if p.split("/")[-1] == "r2" and isinstance(v, (int, float))]
    for p, v in r2:
        sec.metrics[p] = {"n": None, "r2": float(v), "rmse": None, "max_abs_error": None}
    if isinstance(qa.get("outliers"), list):
        sec.outliers = list(qa["outliers"])
    return sec

