"""Sweeps of measured, grouped data: grouped CV, smoothing surfaces, prediction std, the gate.

Truth here is a generated varying-coefficient function (a known curve in t
times a known polynomial of the design parameters) with Gaussian noise of
known sigma, so the tests can check errors, bands and the numpy reader
against numbers that no fit produced.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from coefpack.pipeline import records
from coefpack.pipeline.errors import FitError
from coefpack.pipeline.pack import numerics
from coefpack.pipeline.pack.models.surface import FORM_VERSION, ResponseSurface
from coefpack.pipeline.stages import sweep_qa, sweeps
from coefpack.pipeline.stages.sweep_smoothers import GPSurface, VaryingCoefficientSurface

from conftest import run_blocked

NOISE = 0.03
T = np.linspace(0.0, 1.0, 7)


def truth(X: np.ndarray) -> np.ndarray:
    a, b, t = X[:, 0], X[:, 1], X[:, 2]
    return np.exp(2.0 * t) * (1.0 + 0.3 * a - 0.2 * b + 0.15 * a * b)


def designs(n: int, seed: int, within: np.ndarray | None = None) -> np.ndarray:
    """``n`` designs at every station of t; new designs ``within`` the box of the rows given."""
    lo, hi = (-1.0, 1.0) if within is None else (within.min(axis=0)[:2], within.max(axis=0)[:2])
    D = np.random.default_rng(seed).uniform(lo, hi, (n, 2))
    return np.array([[a, b, t] for a, b in D for t in T])


def noisy(X: np.ndarray, seed: int) -> np.ndarray:
    return truth(X) + NOISE * np.random.default_rng(seed).normal(size=X.shape[0])


def fit(X, y, **kw):
    frame = pd.DataFrame(np.column_stack([X, y]), columns=["a", "b", "t", "y"])
    table = records.Table("g.csv", frame, np.arange(len(frame)) + 2, "sweep")
    out = sweeps.fit_sweep(table, records.SweepConfig("g", "g.csv", ("a", "b", "t"), ("y",), **kw))
    return out.models["surface/g"], out.qa["surface/g"]


@pytest.fixture(scope="module")
def grouped_fit():
    X = designs(14, seed=3)
    return X, *fit(X, noisy(X, seed=4), groups=("a", "b"))


def test_grouped_sweep_leaves_one_design_out_and_smooths(grouped_fit):
    X, doc, qa = grouped_fit
    cv = qa["cross_validation"]
    assert cv["kind"] == "leave-one-group-out" and cv["designs"] == 14 and cv["folds"] == 14
    out = qa["outputs"]["y"]
    assert out["family"] in ("varying", "gp", "polynomial"), out["reason"]
    # New designs: against the noise-free truth, well inside the noise-free spread.
    surf = ResponseSurface.from_dict(doc)
    P = designs(40, seed=9, within=X)
    err = surf.evaluate(P)[:, 0] - truth(P)
    assert np.sqrt(np.mean(err ** 2)) < 2.0 * NOISE
    # The QA shows the row-wise error beside the grouped one, and both baselines.
    e = qa["grouped"]["errors"]["y"]
    assert e["grouped_cv_rmse"] == pytest.approx(out["candidates"][out["chosen"]]["cv_rmse"])
    assert e["rowwise_cv_rmse"] > 0
    assert set(qa["grouped"]["baselines"]) == {"gradient_boosting", "gp_raw"}
    assert qa["grouped"]["identical_designs"] == []


def test_prediction_std_covers_new_designs(grouped_fit):
    """95 % bands from predict(with_std=True) hold fresh observations of unseen designs about 95 % of the time."""
    X, doc, _ = grouped_fit
    surf = ResponseSurface.from_dict(doc)
    P = designs(60, seed=11, within=X)
    ev = surf.predict(a=P[:, 0], b=P[:, 1], t=P[:, 2], with_std=True)
    obs = noisy(P, seed=12)
    inside = np.abs(obs - ev["y"]) <= 1.96 * ev["y_std"]
    assert 0.85 <= inside.mean() <= 1.0, inside.mean()
    assert np.all(ev["y_std"] >= 0.5 * NOISE)  # never claims less than the noise it saw


def test_validity_of_grouped_designs_is_the_box(grouped_fit):
    """A new design inside every parameter's range but outside the designs' hull is accepted."""
    X, doc, _ = grouped_fit
    surf = ResponseSurface.from_dict(doc)
    lo, hi = X.min(axis=0), X.max(axis=0)
    corner = np.array([lo[0], hi[1], 0.5])  # no design there
    surf.predict(a=corner[0], b=corner[1], t=corner[2])
    with pytest.raises(numerics.OutOfRangeError):
        surf.predict(a=hi[0] + 0.1, b=0.0, t=0.5)


def test_a_sweep_must_say_how_its_points_relate():
    X = designs(6, seed=1)
    with pytest.raises(FitError, match="independent = true"):
        fit(X, truth(X))
    with pytest.raises(FitError, match="not inputs"):
        fit(X, truth(X), groups=("c",))


def _reader(est, X, outputs=("y",)) -> ResponseSurface:
    validity = numerics.Validity(("a", "b", "t"), X.min(axis=0), X.max(axis=0))
    doc = {"kind": "surface", "form_version": FORM_VERSION, "name": "g", "inputs": ["a", "b", "t"],
           "outputs": list(outputs), "units": {}, "validity": validity.to_dict(),
           "parts": est.to_parts(list(outputs)), "std": est.to_std(list(outputs))}
    return ResponseSurface.from_dict(doc)


@pytest.mark.parametrize("make", [lambda: GPSurface(), lambda: VaryingCoefficientSurface(2, 2)],
                         ids=["gp", "varying"])
def test_numpy_reader_equals_the_fitted_smoother(make):
    X = designs(10, seed=5)
    est = make().fit(X, noisy(X, seed=6)[:, None])
    surf = _reader(est, X)
    P = np.vstack([X, designs(20, seed=7)])
    P[:, 2] = np.random.default_rng(8).uniform(0.0, 1.0, P.shape[0])  # between the stations too
    want = est.predict(P)[:, 0]
    assert np.abs(surf.evaluate(P)[:, 0] - want).max() <= 1e-10 * np.abs(want).max()
    s_want = est.predict_std(P)[:, 0]
    # as variances: the GP's a + noise - |L^-1 k|^2 cancels where the noise is small
    assert np.abs(surf.predict_std(P)[:, 0] ** 2 - s_want ** 2).max() <= 1e-8 * s_want.max() ** 2
    # Analytic gradient against central differences (t kept off the ends of its range).
    Q = P[:30].copy()
    Q[:, 2] = np.clip(Q[:, 2], 0.01, 0.99)
    _, jac = surf.evaluate(Q, gradient=True)
    h = 1e-3  # the GP's weighted sums cancel to ~1e-9: smaller steps measure rounding
    for i in range(3):
        dq = np.zeros(3)
        dq[i] = h
        fd = (surf.evaluate(Q + dq)[:, 0] - surf.evaluate(Q - dq)[:, 0]) / (2 * h)
        assert np.allclose(jac[:, 0, i], fd, rtol=1e-4, atol=1e-5 * np.abs(want).max()), i


def test_smoothing_surface_evaluates_with_numpy_alone(grouped_fit, tmp_path):
    import json
    X, doc, _ = grouped_fit
    (tmp_path / "doc.json").write_text(json.dumps(doc))
    code = ("import json\nfrom coefpack.pipeline.pack.models.surface import ResponseSurface\n"
            "s = ResponseSurface.from_dict(json.load(open('doc.json')))\n"
            "ev = s.predict(a=0.1, b=-0.2, t=0.4, with_std=True)\n"
            "print(float(ev['y']), float(ev['y_std']))\n")
    res = run_blocked(code, {"scipy", "sklearn"}, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    y, s = map(float, res.stdout.split())
    assert y == pytest.approx(truth(np.array([[0.1, -0.2, 0.4]]))[0], abs=3 * NOISE)
    assert s > 0


def test_gate_refuses_predictions_orders_of_magnitude_outside_the_data():
    y = np.array([0.0, 62.0])
    assert sweep_qa.gate(np.array([1.0, 61.0, -600.0]), y)["passed"]       # within 10 spans
    assert not sweep_qa.gate(np.array([1.0, 76000.0]), y)["passed"]        # the failure
    assert not sweep_qa.gate(np.array([1.0, np.nan]), y)["passed"]


def test_identical_designs_are_named():
    X = designs(4, seed=2)
    y = truth(X)
    y[7:14] = y[14:21]  # design 1 gets design 2's outputs
    ids = [f"d{i // 7}-{i % 7}" for i in range(X.shape[0])]
    labels = np.repeat(np.arange(4), 7)
    found = sweep_qa.identical_groups(X, y[:, None], labels, np.arange(28) + 2, ids, ["a", "b"], [0, 1])
    assert len(found) == 1
    assert [c[0] for c in found[0]["case_ids"]] == ["d1-0", "d2-0"]


def test_interpolant_std_is_its_held_out_rmse():
    """Noise-free independent points: an interpolant, whose std is the CV RMSE the QA document gives."""
    X = designs(8, seed=13)
    doc, qa = fit(X, truth(X), independent=True)
    out = qa["outputs"]["y"]
    assert doc["std"]["y"]["form"] == "constant"
    assert doc["std"]["y"]["value"] == out["candidates"][out["chosen"]]["cv_rmse"]
    surf = ResponseSurface.from_dict(doc)
    ev = surf.predict(a=X[:3, 0], b=X[:3, 1], t=X[:3, 2], with_std=True)
    assert np.all(ev["y_std"] == doc["std"]["y"]["value"])
    assert qa["cross_validation"]["kind"] == "k-fold" and "grouped" not in qa


def test_a_surface_failing_the_gate_is_never_a_pack(monkeypatch):
    """With the allowed range shrunk inside the data, every candidate fails: FitError, no document."""
    monkeypatch.setattr(sweep_qa, "GATE_SPAN_FACTOR", -0.4)
    X = designs(6, seed=14)
    with pytest.raises(FitError, match="a failed fit"):
        fit(X, noisy(X, seed=15), groups=("a", "b"))
