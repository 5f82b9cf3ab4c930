"""The aero stage in memory linear in the points: leverages, leave-one-out and jackknife without (n, n) arrays.

Truth here is the explicit computation: the (n, n) hat matrix, the (m, m) arrays of
the delete-one fits, and delete-one refits solved from scratch.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from coefpack.pipeline import records
from coefpack.pipeline.stages import aero, aero_span
from coefpack.synthetic import nacra17 as n17
from coefpack.synthetic import write

from test_aero import BOAT, CONFIG


def _explicit_jackknife_slopes(loo_values, cl2, y, control):
    """Delete-one slopes from the explicit (m, m) leave-one-out values (the former implementation)."""
    m = loo_values.shape[0]
    x = loo_values ** 2
    cols = [np.ones_like(x), x] + ([cl2[None, :] - x] if control else [])
    xs = np.stack(cols, axis=-1)
    keep = 1.0 - np.eye(m)
    xtx = np.einsum("ij,ijk,ijl->ikl", keep, xs, xs)
    xty = np.einsum("ij,ijk,j->ik", keep, xs, y)
    return np.linalg.solve(xtx, xty[..., None])[:, 1, 0]


def _dense_state(fit, awa):
    knots = fit.spline.knots[0]
    b = aero.design_matrix(awa, knots, 3)
    w = (~fit.outlier).astype(float)
    m = b.T @ (b * w[:, None]) + fit.lam * aero.curvature_penalty(knots, 3)
    return b, w, np.linalg.inv(m)


@pytest.mark.parametrize("repeats", [1, 30, 260])
def test_downdate_and_jackknife_equal_the_explicit_n_by_n_computation(repeats, monkeypatch):
    # repeats=260: every knot interval holds more than 4**4 points, so every power of the
    # per-interval sums takes the outer-power path; repeats=30 (90 points an interval): powers
    # 1-3 that path, 4 the direct one; repeats=1: the direct path. Small blocks make the
    # deleted points span several blocks.
    monkeypatch.setattr(aero_span, "CHUNK_ROWS", 97)
    rng = np.random.default_rng(11)
    angles = np.array([8.0, 10.0, 13.0, 16.0, 20.0, 25.0, 32.0])
    awa = np.repeat(angles, 3 * repeats)
    cl = n17.upwind_cl(awa) + rng.normal(0.0, 0.04, awa.size)
    cl[5] += 0.5                                                     # one rejected point
    cd = n17.upwind_cd(awa, cl) + rng.normal(0.0, 0.006, awa.size)
    fit = aero.smooth_coefficient(awa, cl)
    b, w, inv = _dense_state(fit, awa)
    hat = b @ inv @ b.T                                              # the (n, n) matrix the stage no longer forms
    np.testing.assert_allclose(fit.fitted, hat @ (w * cl), rtol=1e-9, atol=1e-12)
    rows = np.flatnonzero(aero.span_points(awa, (10.0, 25.0)) & ~fit.outlier)
    d = fit.downdate(rows)
    np.testing.assert_allclose(d.leverage, np.diag(hat)[rows], rtol=1e-9)
    explicit = fit.fitted[None, :] - hat[:, rows].T * (fit.residuals[rows] / (1.0 - np.diag(hat)[rows]))[:, None]
    np.testing.assert_allclose(fit.leave_one_out(rows), explicit, rtol=1e-9, atol=1e-12)
    for control in (True, False):
        formula = aero_span._jackknife_slopes(d, cl[rows] ** 2, cd[rows], control)
        truth = _explicit_jackknife_slopes(explicit[:, rows], cl[rows] ** 2, cd[rows], control)
        np.testing.assert_allclose(formula, truth, rtol=1e-9)
        assert np.ptp(truth) > 1e-6 * np.abs(truth).max()           # the deletions do move the slope


def _replicated_upwind(factor: int) -> records.Table:
    """The demo's upwind runs drawn ``factor`` times from the generator (root seeds 1..factor), pooled."""
    saved, parts = n17.SEED, []
    try:
        for k in range(1, factor + 1):
            n17.SEED = k
            up = write.upwind_points()
            parts.append(pd.DataFrame({"sail_set": "upwind", "awa_deg": up["awa"],
                                       **{c: up[c] for c in aero.COEFFICIENTS}}))
    finally:
        n17.SEED = saved
    frame = pd.concat(parts, ignore_index=True)
    return records.Table("windtunnel/upwind.csv", frame, np.arange(2, len(frame) + 2), "windtunnel-coefficients")


def test_stage_span_on_pooled_runs_equals_refits_from_scratch():
    """S_E, CE and the jackknife error of the stage equal the formulas on the pooled points.

    The reference solves the smoother and the control-function line directly, and for the
    jackknife refits both with each point of the line left out (m penalized solves), never
    using the downdate: by the Sherman-Morrison identity the two must agree.
    """
    table = _replicated_upwind(8)
    out = aero.fit_aero((table,), BOAT, CONFIG, None)
    doc, qa_doc = out.models["aero/upwind"], out.qa["aero/upwind"]
    f = table.frame
    awa, cl, cd = (f[c].to_numpy(float) for c in ("awa_deg", "cl", "cd"))
    knots = np.asarray(doc["curves"]["cl"]["knots"][0], float)
    lam = doc["smoothing"]["cl"]["lambda"]
    b = aero.design_matrix(awa, knots, 3)
    pen = aero.curvature_penalty(knots, 3)
    w = 1.0 - np.asarray(qa_doc["points"]["outlier"]["cl"], float)
    clean = (w > 0) & ~np.asarray(qa_doc["points"]["outlier"]["cd"], bool)
    line = np.flatnonzero(clean & aero.span_points(awa, CONFIG.linear_awa_deg))

    def slope(weights, rows):
        c = np.linalg.solve(b.T @ (b * weights[:, None]) + lam * pen, b.T @ (weights * cl))
        x = (b[rows] @ c) ** 2
        design = np.column_stack([np.ones_like(x), x, cl[rows] ** 2 - x])
        return np.linalg.lstsq(design, cd[rows], rcond=None)[0][1]

    k = slope(w, line)
    assert doc["effective_span"]["ce"] == pytest.approx(k, rel=1e-7)
    assert doc["effective_span"]["effective_span_m"] == pytest.approx(
        math.sqrt(BOAT.reference_area_m2 / (math.pi * k)), rel=1e-7)
    jack = []
    for i in line:
        wi = w.copy()
        wi[i] = 0.0
        jack.append(slope(wi, line[line != i]))
    jack = np.asarray(jack)
    se = math.sqrt((jack.size - 1) / jack.size * float(np.sum((jack - jack.mean()) ** 2)))
    assert doc["effective_span"]["ce_stderr"] == pytest.approx(se, rel=1e-6)
    assert doc["effective_span"]["fit"]["n_points"] == line.size
