"""The inputs of the sweep stage: validated arrays, merged repeated runs, the validity region.

Part of :mod:`coefpack.pipeline.stages.sweeps` (seed 001: "AC75 Aerodynamic
Performance Prediction via BEM", c. 2024: panel/BEM sweeps over sail trim
controls and apparent wind angle). The region is the box of the points, cut
to their convex hull where the points fill only part of it.

References
----------
* seed 001: Hamburg University of Technology, panMARE group (the seed's text names no authors),
    "AC75 Aerodynamic Performance Prediction via BEM", c. 2024.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pandas as pd
from scipy.spatial import ConvexHull, QhullError

from .. import errors, records
from ..pack import numerics
from .sweep_estimators import Grid
from .sweep_selection import FAMILIES

#: Relative tolerance under which repeated input points count as the same run.
DUPLICATE_RTOL = 1e-12


# --------------------------------------------------------------------------- #
# Validation
# --------------------------------------------------------------------------- #
def validated_arrays(table: records.Table, config: records.SweepConfig, model: str):
    inputs, outputs = list(config.inputs), list(config.outputs)
    if not inputs or not outputs:
        raise errors.FitError(model, "a sweep needs at least one input and one output")
    for kind, names in (("inputs", inputs), ("outputs", outputs)):
        dup = sorted({x for x in names if names.count(x) > 1})
        if dup:
            raise errors.FitError(model, f"{kind} name {dup} more than once")
    both = sorted(set(inputs) & set(outputs))
    if both:
        raise errors.FitError(model, f"{both} declared both as input and as output")
    if config.model is not None and config.model not in FAMILIES:
        raise errors.FitError(model, f"model = {config.model!r} is not one of {list(FAMILIES)}")
    frame = table.frame
    missing = [c for c in inputs + outputs if c not in frame.columns]
    if missing:
        raise errors.DataError(table.path, f"declared column(s) {missing} of sweep '{config.name}' "
                               f"are not in the file (columns: {list(frame.columns)})",
                               column=missing[0])
    arrays = {}
    for c in inputs + outputs:
        col = pd.to_numeric(frame[c], errors="coerce").to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(col))
        if bad.size:
            raise errors.DataError(table.path, f"{frame[c].iloc[bad[0]]!r} is not a finite number "
                                   f"({bad.size} such row(s))", line=table.line_of(bad[0]), column=c)
        arrays[c] = col
    X = np.column_stack([arrays[c] for c in inputs])
    Y = np.column_stack([arrays[c] for c in outputs])
    lines = np.asarray(table.lines, dtype=np.int64)
    if X.shape[0] == 0:
        raise errors.DataError(table.path, "the sweep file has no rows")
    for i, c in enumerate(inputs):
        if np.all(X[:, i] == X[0, i]):
            raise errors.DataError(table.path, f"input '{c}' never varies (all {X.shape[0]} rows, lines "
                                   f"{lines.min()}-{lines.max()}, have {X[0, i]:g}); a surface "
                                   f"cannot depend on it: drop it from the sweep's inputs", column=c)
    return X, Y, lines


def merge_duplicates(X, Y, lines, table, outputs):
    """Sort points, merge identical repeats, refuse conflicting ones."""
    order = np.lexsort(np.column_stack([X, lines]).T[::-1])  # inputs, then file order
    X, Y, lines = X[order], Y[order], lines[order]
    same = np.r_[False, np.all(X[1:] == X[:-1], axis=1)]
    keep = ~same
    merged = []
    first = np.maximum.accumulate(np.where(keep, np.arange(X.shape[0]), 0))
    for r in np.flatnonzero(same):
        f = first[r]
        close = np.abs(Y[r] - Y[f]) <= DUPLICATE_RTOL * np.maximum(np.abs(Y[r]), np.abs(Y[f]))
        if not close.all():
            j = int(np.flatnonzero(~close)[0])
            raise errors.DataError(table.path, f"same inputs as line {lines[f]} but {outputs[j]} = "
                                   f"{float(Y[r, j])!r} there is {float(Y[f, j])!r}; a sweep point must have one "
                                   f"result (remove or correct one of the runs)",
                                   line=int(lines[r]), column=outputs[j])
        merged.append([int(lines[f]), int(lines[r])])
    return X[keep], Y[keep], lines[keep], merged


def validity_region(X: np.ndarray, grid: Grid, names: Sequence[str], model: str,
              grouped: bool = False) -> numerics.Validity:
    """The data's box, cut to their convex hull for partial grids and scattered points.

    Rows grouped by design (``groups``) keep the box: the designs of a series
    are a thin set in their parameter space (18 hulls in 5-D), whose hull a
    new design of the same series falls outside, so the box of the
    parameters times the range of the within-design inputs is the region,
    and the gate (``sweep_qa.gate``) guards its interior.
    """
    box = numerics.Validity(tuple(names), X.min(axis=0), X.max(axis=0))
    n, d = X.shape
    s = box.scale(X)
    # Points on a hyperplane cannot determine a surface across it.
    sv = np.linalg.svd(s - s.mean(axis=0), compute_uv=False)
    if d > 1 and sv[-1] <= 1e-9 * sv[0]:
        raise errors.FitError(model, f"the inputs {list(names)} do not vary independently: the "
                              f"points lie on a hyperplane of the input space (e.g. one input is a "
                              f"fixed combination of the others)")
    if grid.kind == "full" or d == 1 or grouped:
        return box  # the hull is the box, or the box is the region (grouped designs)
    try:
        hull = ConvexHull(s)
    except QhullError as exc:  # pragma: no cover - the SVD test catches flat sets first
        raise errors.FitError(model, f"convex hull of the inputs failed: {exc}") from None
    # Qhull triangulates facets; coplanar pieces repeat one plane. Rounding
    # before np.unique makes the duplicates identical and the order sorted.
    eq = np.unique(np.round(hull.equations, 12), axis=0)
    return numerics.Validity(tuple(names), box.lower, box.upper, eq)
