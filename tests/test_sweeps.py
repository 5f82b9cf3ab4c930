"""Sweeps to response surfaces (issue 5; seed 001 sec. 6.2 and 7.1).

Truth comes from outside the code under test: the AC75 sweep function of the
generator (``coefpack.synthetic.ac75``, moments of a force at a centre of
effort), hand-made forces at known points for the moment transfer, and
central finite differences for the gradients. Data sets are small (at most
180 points over three inputs) so that the file runs in a few seconds.
"""

from __future__ import annotations

import itertools
import json

import numpy as np
import pandas as pd
import pytest

from coefpack import load_pack
from coefpack.pipeline import records
from coefpack.pipeline.build import build_campaign
from coefpack.pipeline.errors import DataError, FitError
from coefpack.pipeline.ingest import read_sweep
from coefpack.pipeline.pack import numerics
from coefpack.pipeline.pack.models.surface import FORM_VERSION, ResponseSurface
from coefpack.pipeline.stages import sweeps
from coefpack.synthetic import ac75

from conftest import CAMPAIGN_TOML, run_blocked, write_campaign

INPUTS = ("awa_deg", "m_tv", "m_hr")
OUTPUTS = ac75.OUTPUTS
#: j_tv, j_hr held at these values: the 3-input slice of the AC75 sweep function.
J_TV, J_HR = 0.5, 0.25


# --------------------------------------------------------------------------- #
# Helpers
# --------------------------------------------------------------------------- #
def ac75_slice(X: np.ndarray) -> np.ndarray:
    """Generator truth (cfx .. cmz about the VPP origin) at ``X`` = (awa_deg, m_tv, m_hr)."""
    cf, cm = ac75.coefficients_about(ac75.VPP_ORIGIN_M, X[:, 0], X[:, 1], X[:, 2], J_TV, J_HR)
    return np.column_stack([cf, cm])


def full_grid(n_awa: int = 4, n_mtv: int = 5, n_mhr: int = 5) -> np.ndarray:
    axes = [np.linspace(9.0, 18.0, n_awa), np.linspace(0.0, 1.0, n_mtv), np.linspace(0.0, 1.0, n_mhr)]
    return np.array(list(itertools.product(*axes)))


def scattered(n: int = 60, seed: int = 7) -> np.ndarray:
    u = np.random.default_rng(seed).random((n, 3))
    return np.array([9.0, 0.0, 0.0]) + u * np.array([9.0, 1.0, 1.0])


def table(X, Y, inputs=INPUTS, outputs=OUTPUTS, path="bem/t.csv") -> records.Table:
    frame = pd.DataFrame(np.column_stack([X, Y]), columns=list(inputs) + list(outputs))
    return records.Table(path, frame, np.arange(len(frame)) + 2, "sweep")


def config(inputs=INPUTS, outputs=OUTPUTS, **kw) -> records.SweepConfig:
    kw.setdefault("reference_area_m2", 220.0)
    kw.setdefault("reference_length_m", 1.0)
    kw.setdefault("independent", True)
    return records.SweepConfig("t", "bem/t.csv", tuple(inputs), tuple(outputs), **kw)


def fit(X, Y, inputs=INPUTS, outputs=OUTPUTS, **kw):
    """Fit through the stage; return (document, QA document, reader)."""
    out = sweeps.fit_sweep(table(X, Y, inputs, outputs), config(inputs, outputs, **kw))
    doc = out.models["surface/t"]
    return doc, out.qa["surface/t"], ResponseSurface.from_dict(doc)


def predict(surf: ResponseSurface, X: np.ndarray, **kw) -> np.ndarray:
    ev = surf.predict(**{n: X[:, i] for i, n in enumerate(surf.inputs)}, **kw)
    return np.column_stack([ev[o] for o in surf.outputs])


def inside_box(surf: ResponseSurface, n: int, seed: int) -> np.ndarray:
    lo, hi = surf.validity.lower, surf.validity.upper
    return lo + np.random.default_rng(seed).random((n, lo.size)) * (hi - lo)


def reader_of(est, X, outputs=OUTPUTS) -> ResponseSurface:
    """A reader built from one fitted estimator's stored parts (as the stage stores them)."""
    validity = numerics.Validity(INPUTS, X.min(axis=0), X.max(axis=0))
    doc = {"kind": "surface", "form_version": FORM_VERSION, "name": "t", "inputs": list(INPUTS),
           "outputs": list(outputs), "units": {}, "validity": validity.to_dict(),
           "parts": est.to_parts(list(outputs))}
    return ResponseSurface.from_dict(doc)


# --------------------------------------------------------------------------- #
# Interpolants reproduce the points; the numpy reader is the fitted model
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("points, model", [("grid", "spline"), ("grid", "rbf"), ("grid", None),
                                           ("scattered", "rbf"), ("scattered", None)])
def test_interpolating_surfaces_reproduce_every_point(points, model):
    X = full_grid() if points == "grid" else scattered()
    Y = ac75_slice(X)
    _, qa, surf = fit(X, Y, model=model)
    scale = np.abs(Y).max(axis=0)
    rel = np.abs(predict(surf, X) - Y).max(axis=0) / scale
    assert rel.max() <= 1e-9, dict(zip(OUTPUTS, rel))
    if model is not None:
        assert {v["family"] for v in qa["outputs"].values()} == {model}


ESTIMATORS = {
    "spline": lambda: sweeps.TensorSplineSurface(),
    "rbf:thin_plate_spline": lambda: sweeps.RBFSurface("thin_plate_spline"),
    "rbf:cubic": lambda: sweeps.RBFSurface("cubic"),
    "rbf:quintic": lambda: sweeps.RBFSurface("quintic"),
    "polynomial:3": lambda: sweeps.PolynomialSurface(3),
    "rbf:cubic+polynomial:3": lambda: sweeps.TrendRBFSurface(3),
}


@pytest.mark.parametrize("name", ESTIMATORS)
def test_numpy_reader_equals_fitted_model(name):
    X = full_grid()
    Y = ac75_slice(X)
    est = ESTIMATORS[name]().fit(X, Y)
    surf = reader_of(est, X)
    P = np.vstack([X, inside_box(surf, 400, seed=1)])
    fitted = est.predict(P)  # SciPy NdBSpline / RBFInterpolator, scikit-learn features
    diff = np.abs(surf.evaluate(P) - fitted).max(axis=0) / np.abs(fitted).max(axis=0)
    assert diff.max() <= 1e-12, dict(zip(OUTPUTS, diff))


@pytest.mark.parametrize("name", ESTIMATORS)
def test_gradient_matches_central_differences(name):
    X = full_grid()
    est = ESTIMATORS[name]().fit(X, ac75_slice(X))
    surf = reader_of(est, X)
    P = inside_box(surf, 50, seed=2)
    P = np.clip(P, surf.validity.lower + 1e-3, surf.validity.upper - 1e-3)
    jac = surf.jacobian(**{n: P[:, i] for i, n in enumerate(INPUTS)})  # (n, m, d)
    h = 1e-5 * (surf.validity.upper - surf.validity.lower)
    fd = np.empty_like(np.asarray(jac))
    for i in range(len(INPUTS)):
        step = np.zeros(len(INPUTS))
        step[i] = h[i]
        fd[:, :, i] = (surf.evaluate(P + step) - surf.evaluate(P - step)) / (2 * h[i])
    # Derivatives times the input's range (output change across the box), per
    # output relative to its largest: truncation O(h^2 f''') and rounding
    # eps |f| / h are both far below 1e-6 of that.
    span = surf.validity.upper - surf.validity.lower
    scale = np.abs(fd * span).max(axis=(0, 2))[None, :, None]
    err = np.abs(np.asarray(jac) - fd) * span / scale
    assert err.max() <= 1e-6
    assert np.abs(fd).max() > 0  # the check compared something


def test_gradient_of_chosen_surface_is_the_derivative_of_the_truth():
    """On the AC75 slice the fitted surface's gradient approximates the true one."""
    X = full_grid(6, 6, 5)
    _, _, surf = fit(X, ac75_slice(X))
    P = np.clip(inside_box(surf, 200, seed=3), surf.validity.lower + 0.1, surf.validity.upper - 0.1)
    grad = surf.gradient(**{n: P[:, i] for i, n in enumerate(INPUTS)})
    h = np.array([1e-4, 1e-6, 1e-6])
    for i, name in enumerate(INPUTS):
        step = np.zeros(3)
        step[i] = h[i]
        true = (ac75_slice(P + step) - ac75_slice(P - step)) / (2 * h[i])
        for j, o in enumerate(OUTPUTS):
            span = np.abs(true[:, j]).max()
            if span < 1e-12:  # e.g. cfz does not depend on m_tv
                assert np.abs(grad[o][name]).max() < 1e-9
                continue
            assert np.abs(grad[o][name] - true[:, j]).max() <= 2e-2 * span, (o, name)


# --------------------------------------------------------------------------- #
# Model choice: error bound on smooth data, regression on noisy data, forcing
# --------------------------------------------------------------------------- #
def test_smooth_sweep_error_at_held_out_points_within_bound():
    """Bound: 2e-4 of each output's range at 5000 random off-grid points (4x the measured 5e-5)."""
    X = full_grid(4, 5, 4)  # 80 points, AWA every 3 deg as in seed 001
    Y = ac75_slice(X)
    _, qa, surf = fit(X, Y)
    P = inside_box(surf, 5000, seed=4)
    err = np.abs(predict(surf, P) - ac75_slice(P)).max(axis=0) / np.ptp(Y, axis=0)
    assert err.max() <= 2e-4, dict(zip(OUTPUTS, err))
    for o, v in qa["outputs"].items():  # smooth panel-like data: interpolants, points reproduced
        assert v["family"] in ("spline", "rbf") and v["max_rel_residual"] <= 1e-9, (o, v["reason"])
        assert set(v["candidates"]) >= {"spline", "rbf:cubic", "polynomial:2"}  # every score reported


def test_noisy_sweep_prefers_a_regression():
    X = full_grid(6, 6, 5)  # 180 points
    T = ac75_slice(X)[:, [0, 1, 3]]
    sigma = 0.02 * T.std(axis=0)
    Y = T + sigma * np.random.default_rng(1).standard_normal(T.shape)
    outputs = ("cfx", "cfy", "cmx")
    _, qa, surf = fit(X, Y, outputs=outputs)
    _, _, interp = fit(X, Y, outputs=outputs, model="rbf")
    P = inside_box(surf, 5000, seed=5)
    truth = ac75_slice(P)[:, [0, 1, 3]]
    rms = np.sqrt(np.mean((predict(surf, P) - truth) ** 2, axis=0)) / sigma
    rms_interp = np.sqrt(np.mean((predict(interp, P) - truth) ** 2, axis=0)) / sigma
    for j, o in enumerate(outputs):
        v = qa["outputs"][o]
        assert v["family"] in ("polynomial", "gp"), (o, v["reason"])  # a smoother, not an interpolant
        assert "noise" in v["reason"]
        # smoothing: well below the noise, and below the interpolant's error
        assert rms[j] < 0.5 and rms[j] < 0.7 * rms_interp[j], (o, rms[j], rms_interp[j])


SWEEP_TOML = CAMPAIGN_TOML.split("[windtunnel]")[0] + """
[[sweep]]
name = "bem-sails"
file = "bem/sails.csv"
inputs = ["awa_deg", "m_tv", "m_hr"]
outputs = ["cfx", "cmx"]
reference_area_m2 = 220.0
reference_length_m = 1.0
independent = true
"""


def sweep_csv(X: np.ndarray) -> str:
    Y = ac75_slice(X)[:, [0, 3]]
    rows = "\n".join(",".join(repr(float(v)) for v in r) for r in np.column_stack([X, Y]))
    return "awa_deg,m_tv,m_hr,cfx,cmx\n" + rows + "\n"


@pytest.mark.parametrize("model", ["spline", "rbf", "polynomial"])
def test_model_in_campaign_toml_forces_the_family(tmp_path, model):
    root = write_campaign(tmp_path / "raw" / "mini", toml=SWEEP_TOML + f'model = "{model}"\n',
                          files={"bem/sails.csv": sweep_csv(full_grid(3, 4, 3))})
    out, _ = build_campaign(root, out_dir=tmp_path / "pack", stages=("sweeps",))
    pack = load_pack(out)
    surf = pack.surface("bem-sails")
    form = {"spline": "tensor_spline", "rbf": "rbf", "polynomial": "polynomial"}[model]
    assert all(f.split("+")[-1] == form for f in surf.families.values()), surf.families
    qa = pack.qa("surface/bem-sails")
    assert qa["outputs"]["cfx"]["reason"].startswith(f"family forced by campaign.toml (model = '{model}')")
    assert pack.document("surface/bem-sails")["fit"]["forced_family"] == model


def test_pack_surface_evaluates_with_numpy_alone(tmp_path):
    """predict and jacobian of a built pack where SciPy and scikit-learn cannot be imported."""
    X = full_grid(3, 4, 3)
    root = write_campaign(tmp_path / "raw" / "mini", toml=SWEEP_TOML, files={"bem/sails.csv": sweep_csv(X)})
    out, _ = build_campaign(root, out_dir=tmp_path / "pack", stages=("sweeps",))
    P = inside_box(load_pack(out).surface("bem-sails"), 5, seed=8)
    code = (f"import json\nimport numpy as np\nfrom coefpack import load_pack\n"
            f"s = load_pack({str(out)!r}).surface('bem-sails')\n"
            f"P = np.array({P.tolist()!r})\n"
            f"v = s.predict(awa_deg=P[:, 0], m_tv=P[:, 1], m_hr=P[:, 2])\n"
            f"j = s.jacobian(awa_deg=P[:, 0], m_tv=P[:, 1], m_hr=P[:, 2])\n"
            f"print(json.dumps({{'cfx': v['cfx'].tolist(), 'cmx': v['cmx'].tolist(), "
            f"'jacobian_shape': list(j.shape), 'forms': sorted(s.families.values())}}))\n")
    result = run_blocked(code, {"scipy", "sklearn", "pandas", "pyarrow"})
    assert result.returncode == 0, result.stderr
    got = json.loads(result.stdout)
    here = load_pack(out).surface("bem-sails").predict(awa_deg=P[:, 0], m_tv=P[:, 1], m_hr=P[:, 2])
    assert got["cfx"] == here["cfx"].tolist() and got["cmx"] == here["cmx"].tolist()
    truth = ac75_slice(P)  # and they are the sweep's function (a coarse 3 x 4 x 3 grid: 1 %)
    assert np.abs(np.array(got["cmx"]) - truth[:, 3]).max() < 1e-2 * np.ptp(truth[:, 3])
    assert got["jacobian_shape"] == [5, 2, 3] and got["forms"]


def test_forced_spline_on_scattered_points_is_a_clear_error(tmp_path):
    root = write_campaign(tmp_path / "raw" / "mini", toml=SWEEP_TOML + 'model = "spline"\n',
                          files={"bem/sails.csv": sweep_csv(scattered(40))})
    with pytest.raises(FitError, match=r"model = 'spline' cannot be fitted to this sweep "
                                       r"\(spline: inputs are not a full grid"):
        build_campaign(root, out_dir=tmp_path / "pack", stages=("sweeps",))
    assert not (tmp_path / "pack").exists()


# --------------------------------------------------------------------------- #
# Moments at the VPP origin
# --------------------------------------------------------------------------- #
Q_PA, AREA_M2, LENGTH_M = 0.5 * 1.25 * 12.0 ** 2, 220.0, 4.1
P_M = np.array([3.0, 0.2, -1.2])     # panel-code origin (moments in the file)
O_M = np.array([0.5, -0.1, 0.3])     # VPP origin


def force_at_point(X: np.ndarray):
    """A force (N) and its point of action (m) varying smoothly with (awa_deg, m_tv)."""
    a, t = np.radians(X[:, 0]), X[:, 1]
    F = np.column_stack([3000 * np.sin(a) * (1 + 0.2 * t), 12000 * np.cos(a) + 800 * t, 300 + 50 * t])
    r = np.column_stack([-0.5 + 0.3 * t, 0.1 + 0 * t, 8.0 + 1.5 * t + 0.05 * X[:, 0]])
    return F, r


def test_transfer_moments_of_a_pure_force():
    X = full_grid(4, 3, 1)[:, :2]
    F, r = force_at_point(X)
    expected = np.cross(r - O_M, F)
    # dimensional outputs: levers in metres
    dim = {"fx_n": F[:, 0], "fy_n": F[:, 1], "fz_n": F[:, 2]}
    dim.update({m: v for m, v in zip(("mx_nm", "my_nm", "mz_nm"), np.cross(r - P_M, F).T)})
    moved, rec = sweeps.transfer_moments(dim, P_M, O_M)
    assert np.allclose(np.column_stack([moved[m] for m in ("mx_nm", "my_nm", "mz_nm")]), expected,
                       rtol=1e-13, atol=1e-9)
    assert rec["transferred"] == ["mx_nm", "my_nm", "mz_nm"] and rec["about_m"] == O_M.tolist()
    # coefficients: cf = F / (q A), cm = M / (q A L)
    coef = {c: F[:, i] / (Q_PA * AREA_M2) for i, c in enumerate(("cfx", "cfy", "cfz"))}
    coef.update({c: v / (Q_PA * AREA_M2 * LENGTH_M)
                 for c, v in zip(("cmx", "cmy", "cmz"), np.cross(r - P_M, F).T)})
    moved, _ = sweeps.transfer_moments(coef, P_M, O_M, LENGTH_M)
    got = np.column_stack([moved[c] for c in ("cmx", "cmy", "cmz")])
    assert np.allclose(got, expected / (Q_PA * AREA_M2 * LENGTH_M), rtol=1e-13, atol=1e-15)
    assert np.array_equal(moved["cfx"], coef["cfx"])  # forces do not move


def test_moment_sign_convention():
    """A side force to port (+y) 10 m above the origin heels to starboard: cmx < 0."""
    moved, _ = sweeps.transfer_moments({"cfx": np.zeros(1), "cfy": np.ones(1), "cfz": np.zeros(1),
                                        "cmx": np.zeros(1), "cmy": np.zeros(1), "cmz": np.zeros(1)},
                                       moment_point_m=(0.0, 0.0, 10.0), vpp_origin_m=(0.0, 0.0, 0.0),
                                       reference_length_m=2.0)
    assert moved["cmx"][0] == pytest.approx(-5.0) and moved["cmy"][0] == 0 and moved["cmz"][0] == 0


def test_surface_reports_moments_about_the_vpp_origin():
    X = full_grid(5, 4, 1)[:, :2]
    F, r = force_at_point(X)
    cf = F / (Q_PA * AREA_M2)
    cm_file = np.cross(r - P_M, F) / (Q_PA * AREA_M2 * LENGTH_M)
    _, qa, surf = fit(X, np.column_stack([cf, cm_file]), inputs=("awa_deg", "m_tv"),
                      moment_point_m=tuple(P_M), vpp_origin_m=tuple(O_M),
                      reference_area_m2=AREA_M2, reference_length_m=LENGTH_M)
    expected = np.cross(r - O_M, F) / (Q_PA * AREA_M2 * LENGTH_M)
    got = predict(surf, X)[:, 3:]
    assert np.abs(got - expected).max() <= 1e-9 * np.abs(expected).max()
    assert surf.moments["about_m"] == O_M.tolist() and qa["moments"]["reference_area_m2"] == AREA_M2
    assert np.abs(expected - cm_file).max() > 0.1  # the transfer mattered


def test_moment_transfer_needs_the_forces_it_uses():
    X = full_grid(4, 3, 1)[:, :2]
    Y = np.column_stack([X[:, 0] * 0.01, X[:, 1] * 0.1 + 1])
    with pytest.raises(FitError, match=r"cmx must move .* needs the output\(s\) \['cfy'\]"):
        fit(X, Y, inputs=("awa_deg", "m_tv"), outputs=("cfz", "cmx"),
            moment_point_m=(0.0, 0.0, 1.0), vpp_origin_m=(0.0, 0.0, 0.0))


# --------------------------------------------------------------------------- #
# Bad sweeps and the validity range
# --------------------------------------------------------------------------- #
def csv_table(text: str, inputs=("awa_deg", "m_tv"), outputs=("cfx",)) -> records.Table:
    return read_sweep("bem/bad.csv", text.encode(), inputs, outputs)


def bad_config(inputs=("awa_deg", "m_tv"), outputs=("cfx",)) -> records.SweepConfig:
    return records.SweepConfig("bad", "bem/bad.csv", inputs, outputs, independent=True)


GOOD_ROWS = "".join(f"{a},{t},{0.01 * a + 0.1 * t:.6g}\n" for a in (9, 12, 15, 18) for t in (0, 0.5, 1))


def test_input_that_never_varies_is_refused():
    text = "awa_deg,m_tv,cfx\n" + "".join(f"{a},0.5,{0.01 * a}\n" for a in (9, 10, 11, 12, 13, 14))
    with pytest.raises(DataError, match=r"input 'm_tv' never varies \(all 6 rows, lines 2-7, have 0.5\)") as e:
        sweeps.fit_sweep(csv_table(text), bad_config())
    assert e.value.path == "bem/bad.csv" and e.value.column == "m_tv"


def test_declared_column_missing_is_refused():
    with pytest.raises(DataError, match=r"bem/bad.csv, line 1: required column 'm_hr' is missing"):
        csv_table("awa_deg,m_tv,cfx\n" + GOOD_ROWS, inputs=("awa_deg", "m_tv", "m_hr"))
    # a table without the column (not from ingest) is refused by the stage too
    t = csv_table("awa_deg,m_tv,cfx\n" + GOOD_ROWS)
    with pytest.raises(DataError, match=r"declared column\(s\) \['m_hr'\] of sweep 'bad'") as e:
        sweeps.fit_sweep(t, bad_config(inputs=("awa_deg", "m_tv", "m_hr")))
    assert e.value.column == "m_hr"


def test_non_finite_cell_is_refused_with_line_and_column():
    with pytest.raises(DataError, match=r"bem/bad.csv, line 4, column 'cfx'"):
        csv_table("awa_deg,m_tv,cfx\n9,0,0.1\n9,1,0.2\n12,0,nan\n")


def test_duplicate_inputs_with_different_outputs_are_refused():
    text = "# sweep\nawa_deg,m_tv,cfx\n" + GOOD_ROWS + "12,0.5,0.99\n"  # repeats line 7 (12, 0.5)
    with pytest.raises(DataError, match=r"same inputs as line 7 but cfx = 0.99 there is 0.17") as e:
        sweeps.fit_sweep(csv_table(text), bad_config())
    assert (e.value.path, e.value.line, e.value.column) == ("bem/bad.csv", 15, "cfx")
    # an identical repeat is the same run: merged and reported, not an error
    out = sweeps.fit_sweep(csv_table("awa_deg,m_tv,cfx\n" + GOOD_ROWS + "12,0.5,0.17\n"), bad_config())
    qa = out.qa["surface/bad"]
    assert qa["merged_duplicates"] == [[6, 14]] and qa["rows"] == 13 and qa["points"] == 12


def test_points_outside_the_hull_are_refused_or_marked():
    # a partial grid: the triangle awa_deg - 9 + 9 m_tv <= 9 of a 7 x 7 grid
    X = np.array([(a, t) for a in np.linspace(9, 18, 7) for t in np.linspace(0, 1, 7)
                  if (a - 9) / 9 + t <= 1 + 1e-12])
    Y = (0.01 * X[:, 0] + 0.1 * X[:, 1] ** 2)[:, None]
    _, qa, surf = fit(X, Y, inputs=("awa_deg", "m_tv"), outputs=("cfx",))
    assert qa["grid"]["kind"] == "partial"
    inside = np.array([[10.0, 0.2], [13.5, 0.5], [9.0, 1.0], [18.0, 0.0]])
    in_box_out_of_hull = np.array([[17.0, 0.9], [14.0, 0.6]])
    beyond_box = np.array([[8.0, 0.1], [12.0, 1.2]])
    P = np.vstack([inside, in_box_out_of_hull, beyond_box])
    outside = np.r_[np.zeros(4, bool), np.ones(4, bool)]
    surf.predict(awa_deg=inside[:, 0], m_tv=inside[:, 1])  # no error
    for bad in (in_box_out_of_hull, beyond_box):
        with pytest.raises(numerics.OutOfRangeError, match="convex hull"):
            surf.predict(awa_deg=bad[:, 0], m_tv=bad[:, 1])
    ev = surf.predict(awa_deg=P[:, 0], m_tv=P[:, 1], extrapolate=True)
    assert np.array_equal(ev.extrapolated, outside)
    assert np.all(np.isfinite(ev["cfx"]))
    jac = surf.jacobian(awa_deg=P[:, 0], m_tv=P[:, 1], extrapolate=True)
    assert np.array_equal(jac.extrapolated[:, 0, 0], outside)


def test_fit_is_deterministic_and_independent_of_row_order():
    X = scattered(50)
    Y = ac75_slice(X)[:, [1, 3]]
    doc_a, _, _ = fit(X, Y, outputs=("cfy", "cmx"))
    perm = np.random.default_rng(0).permutation(X.shape[0])
    doc_b, _, _ = fit(X[perm], Y[perm], outputs=("cfy", "cmx"))
    assert doc_a == doc_b
