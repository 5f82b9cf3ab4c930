"""Designs for the aero stage: the tunnel angles whose new points most reduce a sail set's uncertainty.

``coefpack design PACK --model aero/upwind --runs 8`` picks, among the whole
angles inside the set's AWA range that the tunnel has not run yet, the ``N``
angles whose new reference-trim points (one each) most shrink

* the variance of the drag-line slope ``k`` of the linear range (seed 000
  eq. 6-7): ``CE = k`` and ``S_E = sqrt(A_ref / (pi k))`` are both functions of
  it, so their variances shrink by the same fraction to first order;
* the posterior variance of each smoothed curve (``cl, cd, ml, md, ms``)
  averaged over the angles the VPP evaluates (a fine grid over the range).

Information (docs/uncertainty.md). Curves: the smoother's posterior is
``C = sigma^2 (B'WB + lam P)^-1 = F F^T`` (Wahba 1983), stored as ``F``
(``AeroModel.curve_factor``); a new point at ``a`` adds ``b b^T / sigma^2``
with ``b = B(a)``, so its whitened row is ``z = F b / sigma`` (``F`` is
symmetric), ``sigma`` the curve's residual SD. The penalty weight is held at
its REML value (a rebuild re-chooses it: the measured figure checks this).
Slope: the stage's control-function line ``cd = cd0 + k cl_s^2 + k_t (cl^2 -
cl_s^2)`` (``stages/aero_span.py``) over the QA document's points in
``linear_awa_deg``; its OLS covariance ``s^2 (X'X)^-1 = L L^T``, and a new point
at ``a`` inside the range has the row ``(1, cl_s(a)^2, 0) / s`` (the trim
scatter averages to zero). The stored standard error is the jackknife's,
larger than the OLS one; the *fraction* it shrinks by is predicted from the
OLS form. Outside ``linear_awa_deg`` a point does not enter the line.

Criterion: :class:`~.criteria.ACriterion` over the six quantities, each as
the fraction of its variance left, averaged (equal weights: the one slope
and each curve count alike).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import CoefpackError
from ..pack.numerics import TensorBSpline
from ..stages.covariance import covariance_factor
from .criteria import ACriterion, augment

AERO_INPUTS = ("awa_deg",)
SMOOTHED = ("cl", "cd", "ml", "md", "ms")
CANDIDATE_STEP_DEG = 1.0   # the tunnel's turntable steps whole degrees
TARGET_STEP_DEG = 0.5      # the angles whose curve variance counts: a fine grid over the range
SLOPE = "ce"               # the quantity name of the drag-line slope (CE = k; S_E shrinks alike)


def _curve_rows(doc: dict, model, curve: str, awa_deg: np.ndarray) -> np.ndarray:
    """``B(awa) F``: the basis rows of one curve times its posterior factor, shape ``(n, p)``."""
    sp = doc["curves"][curve]
    spline = TensorBSpline.from_dict(sp)
    along = TensorBSpline(spline.knots, spline.degrees, model.curve_factor(curve))
    return along.evaluate(np.asarray(awa_deg, float).reshape(-1, 1))


def slope_design(qa: dict) -> tuple[np.ndarray, float]:
    """The drag-line fit's regressors over the points it used and its residual SD (``stages/aero_span.py``).

    Columns ``1, cl_s^2`` and, when the measured lift scatters about the smoothed
    one, the control term ``cl^2 - cl_s^2``; rows: the reference-trim points in
    ``linear_awa_deg`` that are no outlier of ``cl`` or ``cd``.
    """
    pts, polar = qa["points"], qa["drag_polar"]
    used = (np.asarray(polar["in_linear_range"], bool) & ~np.asarray(pts["outlier"]["cl"], bool)
            & ~np.asarray(pts["outlier"]["cd"], bool))
    x = np.asarray(polar["cl2_smoothed"], float)[used]
    v = np.asarray(polar["cl2_measured"], float)[used] - x
    control = float(np.ptp(v)) > 1e-9 * max(1.0, float(np.max(x)))  # the stage's own rule
    cols = [np.ones_like(x), x] + ([v] if control else [])
    return np.column_stack(cols), float(polar["fit"]["residual_std"])


def aero_information(pack, *, sail_set: str, candidates_awa: np.ndarray, targets_awa: np.ndarray) -> ACriterion:
    """Whitened information of new points at ``candidates_awa`` for one sail set (see the module docstring)."""
    key = f"aero/{sail_set}"
    model, doc, qa = pack.aero(sail_set), pack.document(key), pack.qa(key)
    if "uncertainty" not in doc or "drag_polar" not in qa:
        raise CoefpackError(f"design: {key} stores no covariances (a tabulated, noise-free set): "
                            "new tunnel points would not change it")
    cand = np.asarray(candidates_awa, float)
    names, zs, rs = [], [], []
    if doc["effective_span"]["source_sail_set"] == sail_set:  # a borrowed span is not this set's line
        x, s = slope_design(qa)
        root = covariance_factor(s * s * np.linalg.pinv(x.T @ x))
        lo, hi = sorted(map(float, doc["effective_span"]["linear_awa_deg"]))
        cl_s = _curve_values(doc, "cl", cand)
        rows = np.zeros((cand.size, x.shape[1]))
        rows[:, 0], rows[:, 1] = 1.0, cl_s ** 2
        rows[(cand < lo) | (cand > hi)] = 0.0
        names.append(SLOPE)
        zs.append(rows @ root / s)
        rs.append(root[1:2, :])
    sigma = qa["residual_std"]
    for c in SMOOTHED:
        names.append(c)
        zs.append(_curve_rows(doc, model, c, cand) / float(sigma[c]))
        target = _curve_rows(doc, model, c, targets_awa)
        rs.append(covariance_factor(target.T @ target / target.shape[0]))
    return ACriterion(tuple(names), tuple(zs), tuple(rs))


def _curve_values(doc: dict, curve: str, awa_deg: np.ndarray) -> np.ndarray:
    return TensorBSpline.from_dict(doc["curves"][curve]).evaluate(awa_deg.reshape(-1, 1))[:, 0]


def angle_grid(lower: float, upper: float, step: float) -> np.ndarray:
    """Angles ``step`` apart from ``ceil(lower)`` to ``upper`` (bounds included when on the grid)."""
    first = math.ceil(lower / step) * step
    return first + step * np.arange(int(math.floor((upper - first) / step + 1e-9)) + 1)


def aero_candidates(pack, *, sail_set: str) -> np.ndarray:
    """Whole angles inside the set's AWA range at which no reference-trim point was run yet."""
    v = pack.aero(sail_set).validity
    grid = angle_grid(float(v.lower[0]), float(v.upper[0]), CANDIDATE_STEP_DEG)
    run = np.asarray(pack.qa(f"aero/{sail_set}")["points"]["awa_deg"], float)
    return grid[~np.any(np.isclose(grid[:, None], run[None, :], atol=1e-6), axis=1)]


def target_angles(pack, *, sail_set: str) -> np.ndarray:
    v = pack.aero(sail_set).validity
    return angle_grid(float(v.lower[0]), float(v.upper[0]), TARGET_STEP_DEG)


def design_aero(pack, *, sail_set: str, runs: int, candidates: np.ndarray | None = None):
    """The ``runs`` tunnel angles of one sail set that most reduce its uncertainty (module docstring)."""
    model = pack.aero(sail_set)
    if candidates is None:
        candidates = aero_candidates(pack, sail_set=sail_set)
    else:
        candidates = np.asarray(candidates, dtype=float).reshape(-1, 1)
        outside = model.validity.outside(candidates)
        if outside.any():
            raise CoefpackError(f"design: candidate awa_deg {float(candidates[np.flatnonzero(outside)[0], 0]):g} "
                                f"lies outside the AWA range of aero/{sail_set}")
        candidates = candidates[:, 0]
    info = aero_information(pack, sail_set=sail_set, candidates_awa=candidates,
                            targets_awa=target_angles(pack, sail_set=sail_set))
    column = candidates.reshape(-1, 1)
    return augment(model=f"aero/{sail_set}", info=info, candidates=column, scaled=model.validity.scale(column),
                   inputs=AERO_INPUTS, runs=runs)


def target_variances(model, targets_awa: np.ndarray, quantities) -> dict:
    """What the design shrinks, as a fitted pack states it: ``CE``'s variance and each curve's mean variance."""
    ev = model.coefficients(np.asarray(targets_awa, float), with_std=True)
    out = {SLOPE: model.ce_stderr ** 2, **{c: float(np.mean(ev[f"{c}_std"] ** 2)) for c in SMOOTHED}}
    return {q: out[q] for q in quantities}


def variance_reduction(before: dict, after: dict) -> dict:
    """Measured ``1 - var_after / var_before`` per quantity and their mean (the A-criterion's figure)."""
    per = {q: 1.0 - after[q] / before[q] for q in before}
    return {"overall": float(np.mean(list(per.values()))), "per_quantity": per}


def refit_with_points(campaign, *, sail_set: str, points: dict):
    """The set's aero model refitted with new tunnel ``points`` (columns of its file) added to its table.

    What a rebuild gives once the tunnel has run the designed angles (the
    twist rates left out: they do not enter the quantities designed for).
    """
    import pandas as pd

    from .. import records
    from ..pack.models.aero import AeroModel
    from ..stages.aero import fit_aero

    tables = []
    for t in campaign.windtunnel:
        if sail_set in set(t.frame["sail_set"]):
            extra = pd.DataFrame(points)[list(t.frame.columns)]
            t = records.Table(t.path, pd.concat([t.frame, extra], ignore_index=True),
                              np.concatenate([t.lines, t.lines.max() + 1 + np.arange(len(extra))]), t.kind)
        tables.append(t)
    out = fit_aero(tuple(tables), campaign.config.boat, campaign.config.windtunnel, None, "not refitted")
    return AeroModel.from_dict(out.models[f"aero/{sail_set}"])
