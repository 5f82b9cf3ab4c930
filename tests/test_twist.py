"""Twist-rate stage (seed 000 eq. 9-10): least squares, lifting-line truth, invariants, the build.

The independent truth for the rates is Prandtl's lifting line solved by
Glauert's Fourier series (written here from scratch, not from coefpack.panel)
on a high-aspect-ratio tapered wing standing on the image plane like a sail:
at fixed lift, linear washout adds odd Fourier terms that are linear in the
twist, so ``vce`` is exactly linear and ``cdi`` exactly quadratic in it.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import scipy.stats

from coefpack import load_pack
from coefpack.pipeline.build import build_campaign
from coefpack.pipeline.errors import DataError, FitError, ModelMissingError
from coefpack.pipeline.pack.numerics import OutOfRangeError
from coefpack.pipeline.records import BoatConfig, Sailplan, SailplanConfig
from coefpack.pipeline.stages import twist

from conftest import DEMO

HALF_SPAN_M = 10.0            # wing height above the image plane
ROOT_CHORD_M, TIP_CHORD_M = 1.5, 0.5
AREA_M2 = 0.5 * (ROOT_CHORD_M + TIP_CHORD_M) * HALF_SPAN_M
CL_REF = 0.6
COARSE = {"n_chord": 4, "n_span": 24}


def wing_sailplan(chord_m, z_m, path: str = "<wing>") -> Sailplan:
    """A planar wing standing on z = 0 in contract axes: quarter chord on the z axis, chord along -x."""
    chord_m = np.asarray(chord_m, dtype=float)
    z_m = np.asarray(z_m, dtype=float)
    frame = pd.DataFrame({"surface": "wing", "x_le_m": 0.25 * chord_m, "y_le_m": 0.0, "z_le_m": z_m,
                          "x_te_m": -0.75 * chord_m, "y_te_m": 0.0, "z_te_m": z_m})
    return Sailplan(path, frame)


def wing_boat(area_m2: float, span_m: float = HALF_SPAN_M) -> BoatConfig:
    # A_ref = 0.5 (E P + I J) = the wing's area, S_G = its height.
    return BoatConfig(E_m=2.0 * area_m2, P_m=1.0, I_m=0.0, J_m=0.0, geometric_span_m=span_m)


def tapered():
    return wing_sailplan([ROOT_CHORD_M, TIP_CHORD_M], [0.0, HALF_SPAN_M])


# --------------------------------------------------------------------------- #
# Independent truth: Glauert's lifting-line solution for a symmetric wing
# --------------------------------------------------------------------------- #
def lifting_line(chord_of_eta, half_span_m: float, cl: float, twist_deg, n_terms: int = 40):
    """``(cdi, vce, alpha_deg)`` at lift ``cl`` for linear washout ``twist_deg`` (root 0, tips ``twist`` less).

    Full wing of span ``b = 2 h``, ``y = h cos(theta)``; odd terms only
    (symmetric loading), ``sum A_n sin(n theta) (mu n + sin theta) = mu alpha
    sin theta`` with ``mu = 2 pi c / (4 b)``; ``CL = pi AR A_1``,
    ``CDi = pi AR sum n A_n^2``. ``vce`` is the centroid height of the
    half wing's loading over ``h``, ``alpha_deg`` the root incidence that
    holds the lift.
    """
    b = 2.0 * half_span_m
    n = 2 * np.arange(n_terms) + 1
    theta = np.arange(1, n_terms + 1) * (0.5 * np.pi / n_terms)   # collocation on (0, pi/2]
    eta = np.cos(theta)                                            # |y| / h
    mu = 2.0 * np.pi * chord_of_eta(eta) / (4.0 * b)
    m = np.sin(np.outer(theta, n)) * (mu[:, None] * n[None] + np.sin(theta)[:, None])
    a_alpha = np.linalg.solve(m, mu * np.sin(theta))               # per radian of incidence
    a_twist = np.linalg.solve(m, -mu * eta * np.sin(theta))        # per radian of washout
    xg, wg = np.polynomial.legendre.leggauss(400)
    eg = 0.5 * (xg + 1.0)
    area_full = 2.0 * half_span_m * float(np.sum(0.5 * wg * chord_of_eta(eg)))
    ar = b * b / area_full
    tg = 0.25 * np.pi * (xg + 1.0)                                  # Gauss points on (0, pi/2)
    cdi, vce, alpha_deg = [], [], []
    for tw in np.radians(np.atleast_1d(twist_deg)):
        alpha = (cl / (np.pi * ar) - tw * a_twist[0]) / a_alpha[0]  # hold CL: A_1 fixed
        a = alpha * a_alpha + tw * a_twist
        cdi.append(np.pi * ar * float(np.sum(n * a * a)))
        gam = np.sin(np.outer(tg, n)) @ a                           # Gamma / (2 b V)
        lift = np.sum(wg * gam * np.sin(tg))
        moment = np.sum(wg * gam * np.sin(tg) * np.cos(tg))
        vce.append(float(moment / lift))
        alpha_deg.append(float(np.degrees(alpha)))
    return np.array(cdi), np.array(vce), np.array(alpha_deg)


def taper(eta):
    return ROOT_CHORD_M + (TIP_CHORD_M - ROOT_CHORD_M) * np.asarray(eta)


def test_lifting_line_reference_is_right():
    """The reference itself: elliptic wing e = 1 and CL-alpha = 2 pi / (1 + 2 / AR) (Prandtl)."""
    c0, h = 1.0, 10.0
    ar = (2 * h) ** 2 / (0.25 * np.pi * c0 * 2 * h)
    cdi, vce, _ = lifting_line(lambda e: c0 * np.sqrt(1.0 - e ** 2), h, 0.5, [0.0])
    assert cdi[0] == pytest.approx(0.25 / (np.pi * ar), rel=1e-6)
    assert vce[0] == pytest.approx(4.0 / (3.0 * np.pi), rel=1e-6)   # centroid of a quarter ellipse


# --------------------------------------------------------------------------- #
# Least squares
# --------------------------------------------------------------------------- #
def test_line_fit_matches_scipy_linregress():
    rng = np.random.default_rng(7)
    x = np.linspace(0.0, 20.0, 9)
    y = 0.11 + 1.6e-3 * x + rng.normal(0.0, 2e-4, x.size)
    fit = twist.polynomial_fit(x, y, 1)
    ref = scipy.stats.linregress(x, y)
    assert fit["coef"][1] == pytest.approx(ref.slope, rel=1e-10)
    assert fit["stderr"][1] == pytest.approx(ref.stderr, rel=1e-10)
    assert fit["r2"] == pytest.approx(ref.rvalue ** 2, rel=1e-10)


def test_curvature_check_and_outliers():
    t = np.linspace(0.0, 20.0, 9)
    y = 0.1 + 1e-3 * t + 3e-5 * t ** 2
    s = twist.line_summary(t, y, "cd")
    assert s["quadratic"]["curvature_per_deg2"] == pytest.approx(3e-5, rel=1e-8)
    # the least-squares slope of a parabola over evenly spaced points is its chord slope
    assert s["dcd_dtwist_per_deg"] == pytest.approx(1e-3 + 3e-5 * 20.0, rel=1e-10)
    assert s["quadratic"]["rate_at_range_end_per_deg"] == pytest.approx(1e-3 + 2 * 3e-5 * 20.0)
    assert s["outliers"] == []
    y[4] += 0.01 * np.ptp(y)                                        # one solver hiccup
    assert [o["twist_deg"] for o in twist.line_summary(t, y, "cd")["outliers"]] == [10.0]


# --------------------------------------------------------------------------- #
# The stage against lifting-line theory
# --------------------------------------------------------------------------- #
@pytest.fixture(scope="module")
def tapered_fit():
    cfg = SailplanConfig("wing.csv", (0.0, 8.0), mirror_z_m=0.0)
    return twist.fit_twist_rates(tapered(), wing_boat(AREA_M2), cfg, cl_ref=CL_REF, n_twist=5, **COARSE)


def elliptic_wing(h_m: float, c0_m: float = 1.0, n_sections: int = 25):
    """Elliptic half wing on the image plane: the sail plan, its chord(|y|/h) and its area."""
    theta = np.linspace(0.5 * np.pi, 0.0, n_sections)
    z = h_m * np.cos(theta)
    c = c0_m * np.maximum(np.sin(theta), 0.02)   # a section of zero chord is refused
    return wing_sailplan(c, z), (lambda e: np.interp(e, z / h_m, c)), float(np.trapezoid(c, z))


def test_rates_converge_to_lifting_line_as_the_aspect_ratio_grows():
    """Lifting line is the large-aspect-ratio limit of a lifting surface. On elliptic wings
    with linear washout (same piecewise-linear planform in both) the rates and the drag
    curvature approach it like 1/AR: the gap about halves from AR 25 to AR 51 and the
    Richardson extrapolation in 1/AR lands on lifting-line theory."""
    ratios = []
    for h in (10.0, 20.0):
        sp, chord, area = elliptic_wing(h)
        rates, qa = twist.fit_twist_rates(sp, wing_boat(area, h), SailplanConfig("w.csv", (0.0, 8.0), 0.0),
                                          cl_ref=0.5, n_twist=5, n_chord=4, n_span=24)
        t = np.array([p["twist_deg"] for p in qa["points"]])
        cdi, vce, alpha_deg = lifting_line(chord, h, 0.5, t, n_terms=160)
        ratios.append([rates.dcd_dtwist_per_deg / np.polyfit(t, cdi, 1)[0],
                       rates.dvce_dtwist_per_deg / np.polyfit(t, vce, 1)[0],
                       qa["fits"]["cd"]["quadratic"]["curvature_per_deg2"] / np.polyfit(t, cdi, 2)[0]])
        # the untwisted wing and the trim agree closely already
        assert qa["points"][0]["cdi"] == pytest.approx(cdi[0], rel=0.002)
        assert qa["points"][0]["vce"] == pytest.approx(vce[0], rel=0.005)
        awa = [p["awa_deg"] for p in qa["points"]]
        assert np.polyfit(t, awa, 1)[0] == pytest.approx(np.polyfit(t, alpha_deg, 1)[0], rel=0.005)
        assert rates.dvce_dtwist_per_deg < 0 < rates.dcd_dtwist_per_deg
    r25, r51 = np.array(ratios)
    assert np.all(np.abs(1 - r51) < 0.05)
    assert np.all(np.abs(1 - r51) < 0.6 * np.abs(1 - r25))
    assert 2 * r51 - r25 == pytest.approx(np.ones(3), abs=0.015)


def test_the_stage_runs_on_one_blas_thread(monkeypatch):
    """Every BLAS library, SciPy's included, on one thread through the stage whatever the caller set:
    the same bits on any core count, and no idle OpenBLAS thread spinning on the core the stage
    beside it in a build needs."""
    from threadpoolctl import threadpool_info, threadpool_limits

    seen, real = [], twist.twist_sweep

    def spy(*args, **kwargs):
        seen.append({lib["filepath"]: lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"})
        return real(*args, **kwargs)

    monkeypatch.setattr(twist, "twist_sweep", spy)
    cfg = SailplanConfig("wing.csv", (0.0, 8.0), mirror_z_m=0.0)
    with threadpool_limits(limits=2, user_api="blas"):
        twist.fit_twist_rates(tapered(), wing_boat(AREA_M2), cfg, cl_ref=CL_REF, n_twist=4, **COARSE)
    assert len(seen) == 1 and any("scipy" in path for path in seen[0]), seen
    assert set(seen[0].values()) == {1}, seen


def test_twist_holds_the_lift_and_opens_the_onset(tapered_fit):
    rates, qa = tapered_fit
    assert all(p["cl"] == pytest.approx(CL_REF, abs=1e-9) for p in qa["points"])
    t = np.array([p["twist_deg"] for p in qa["points"]])
    awa = np.array([p["awa_deg"] for p in qa["points"]])
    assert rates.awa_deg == awa[0]
    # washout must be made up by onset angle; lifting line gives how much (AR 20: a few % off)
    _, _, alpha_deg = lifting_line(taper, HALF_SPAN_M, CL_REF, t)
    assert np.all(np.diff(awa) > 0)
    assert np.polyfit(t, awa, 1)[0] == pytest.approx(np.polyfit(t, alpha_deg, 1)[0], rel=0.05)
    assert awa[0] == pytest.approx(alpha_deg[0], rel=0.05)


def test_linearity_is_reported(tapered_fit):
    rates, qa = tapered_fit
    vce, cd = qa["fits"]["vce"], qa["fits"]["cd"]
    # vce is linear in twist at fixed lift (lifting line: exactly); cdi is a parabola
    assert vce["nonlinearity"] < 0.01 and rates.r2_vce > 0.999
    assert cd["quadratic"]["r2"] > 0.99999 and cd["quadratic"]["r2"] > cd["r2"]
    assert rates.r2_cd == cd["r2"] and rates.r2_vce == vce["r2"]
    assert vce["outliers"] == [] and cd["outliers"] == []
    assert len(vce["residuals"]) == 5


def test_elliptic_loading_has_no_first_order_twist_drag():
    """At fixed lift the elliptic loading is the minimum of induced drag, so over a range
    symmetric about zero twist the fitted drag rate vanishes while vce still falls."""
    h, c0 = 8.0, 1.0
    theta = np.linspace(0.5 * np.pi, 0.0, 25)
    z = h * np.cos(theta)
    sp = wing_sailplan(c0 * np.maximum(np.sin(theta), 0.02), z)
    boat = wing_boat(float(np.trapezoid(c0 * np.maximum(np.sin(theta), 0.02), z)), h)
    kw = dict(cl_ref=0.5, n_twist=5, n_chord=4, n_span=20)
    sym, qa_sym = twist.fit_twist_rates(sp, boat, SailplanConfig("e.csv", (-6.0, 6.0), 0.0), **kw)
    one, _ = twist.fit_twist_rates(sp, boat, SailplanConfig("e.csv", (0.0, 6.0), 0.0), **kw)
    assert qa_sym["points"][2]["span_efficiency"] > 0.97             # the loading is elliptic
    assert one.dcd_dtwist_per_deg > 0.0
    assert abs(sym.dcd_dtwist_per_deg) < 0.1 * one.dcd_dtwist_per_deg
    assert sym.dvce_dtwist_per_deg == pytest.approx(one.dvce_dtwist_per_deg, rel=0.02)
    assert sym.dvce_dtwist_per_deg < 0.0


def test_qa_document_is_complete_and_json(tapered_fit):
    import json

    rates, qa = tapered_fit
    text = json.dumps(qa, allow_nan=False)
    assert qa["rates"]["dcd_dtwist_per_deg"] == rates.dcd_dtwist_per_deg
    assert qa["published_nacra17"]["dvce_dtwist_per_deg"] == -2.42e-3
    lat = qa["lattice"]
    assert lat["n_panels"] == 4 * 24 and lat["surfaces"][0]["panels"] == 96
    grid = np.array(lat["nodes"][0]["grid_m"]["wing"])
    assert grid.shape == (5, 25, 3) and grid[:, :, 2].max() == pytest.approx(HALF_SPAN_M)
    assert [ld["twist_deg"] for ld in qa["loading"]] == [0.0, 8.0]
    # the solver's effective span: S_E^2 = 2 e h^2 on the image plane (eq. 6-7 with the image)
    span = qa["effective_span"]["at_cl_ref"]
    assert span["S_E_m"] ** 2 == pytest.approx(2 * span["span_efficiency"] * HALF_SPAN_M ** 2, rel=1e-9)
    assert qa["effective_span"]["from_slope"]["r2"] > 0.999
    # trims reuse the factorization: about one LU per twist
    assert qa["solves"]["factorizations"] <= len(qa["points"]) + 3
    assert "NaN" not in text


# --------------------------------------------------------------------------- #
# Errors
# --------------------------------------------------------------------------- #
def test_unreachable_lift_is_a_fit_error_naming_twist():
    cfg = SailplanConfig("wing.csv", (0.0, 8.0), 0.0)
    with pytest.raises(FitError, match=r"^twist: .*cannot be trimmed to cl_ref = 50") as info:
        twist.fit_twist_rates(tapered(), wing_boat(AREA_M2), cfg, cl_ref=50.0, n_twist=4, **COARSE)
    assert info.value.model == "twist"


def test_empty_twist_range_is_a_fit_error():
    with pytest.raises(FitError, match="no spread"):
        twist.fit_twist_rates(tapered(), wing_boat(AREA_M2), SailplanConfig("w.csv", (5.0, 5.0), 0.0))


def test_bad_geometry_is_a_data_error():
    sp = wing_sailplan([1.0, 1.0, 1.0], [0.0, 6.0, 3.0], path="geometry/sailplan.csv")
    with pytest.raises(DataError, match=r"geometry/sailplan.csv.*foot to head"):
        twist.fit_twist_rates(sp, wing_boat(6.0), SailplanConfig("x", (0.0, 8.0), 0.0), **COARSE)
    mesh = Sailplan("geometry/sailplan.stl", None, mesh_path="/nowhere/sailplan.stl")
    with pytest.raises(DataError, match="sailplan.stl"):
        twist.fit_twist_rates(mesh, wing_boat(6.0), SailplanConfig("x", (0.0, 8.0), 0.0))


def test_a_jib_wake_along_the_main_is_refused_with_the_twist_context():
    z = [0.5, 6.0]
    frame = pd.DataFrame({"surface": ["main", "main", "jib", "jib"], "x_le_m": [0.0, 0.0, 3.5, 3.5],
                          "y_le_m": 0.0, "z_le_m": z + z, "x_te_m": [-2.0, -2.0, 1.5, 1.5],
                          "y_te_m": 0.0, "z_te_m": z + z})
    sp = Sailplan("geometry/sailplan.csv", frame)        # jib right ahead of the main, in its plane
    with pytest.raises(DataError, match=r"twist stage, twist 0 deg .*wake of 'jib'"):
        twist.fit_twist_rates(sp, wing_boat(22.0), SailplanConfig("x", (0.0, 8.0), 0.0), cl_ref=0.1,
                              n_twist=4, **COARSE)


def test_a_mesh_sail_plan_gives_the_rates_of_its_sections(tmp_path, tapered_fit):
    import trimesh

    h = HALF_SPAN_M
    v = np.array([[0.25 * ROOT_CHORD_M, 0, 0], [-0.75 * ROOT_CHORD_M, 0, 0],
                  [0.25 * TIP_CHORD_M, 0, h], [-0.75 * TIP_CHORD_M, 0, h]])
    path = tmp_path / "wing.stl"
    trimesh.Trimesh(v, [[0, 1, 3], [0, 3, 2]]).export(path)
    mesh = Sailplan("geometry/wing.stl", None, mesh_path=str(path))
    rates, qa = twist.fit_twist_rates(mesh, wing_boat(AREA_M2), SailplanConfig("w", (0.0, 8.0), 0.0),
                                      cl_ref=CL_REF, n_twist=5, **COARSE)
    ref, _ = tapered_fit
    # The slices sit 1e-6 of the height inside the foot and the head; the 10 um gap between
    # the foot and the image plane is all that differs (it moves the rates by ~1e-3).
    assert [s["name"] for s in qa["lattice"]["surfaces"]] == ["main"]
    assert rates.dvce_dtwist_per_deg == pytest.approx(ref.dvce_dtwist_per_deg, rel=3e-3)
    assert rates.dcd_dtwist_per_deg == pytest.approx(ref.dcd_dtwist_per_deg, rel=6e-3)


# --------------------------------------------------------------------------- #
# End to end: the demo campaign through the build
# --------------------------------------------------------------------------- #
@pytest.fixture(scope="module")
def demo_pack(tmp_path_factory):
    out, result = build_campaign(DEMO, out_dir=tmp_path_factory.mktemp("twist") / "pack",
                                 stages=("twist", "aero"))
    return load_pack(out), result


def test_demo_build_puts_the_rates_into_the_aero_model(demo_pack):
    pack, result = demo_pack
    assert "twist" not in pack.missing
    qa = pack.qa("twist/upwind")   # one QA document per [[sailplan.sail_set]]
    aero = pack.aero("upwind")
    assert qa["sail_set"] == "upwind" and aero.twist_rates["surfaces"] == ["main", "jib"]
    assert math.isfinite(aero.dcd_dtwist_per_deg) and math.isfinite(aero.dvce_dtwist_per_deg)
    assert aero.dcd_dtwist_per_deg == qa["rates"]["dcd_dtwist_per_deg"]
    assert aero.dvce_dtwist_per_deg == qa["rates"]["dvce_dtwist_per_deg"]
    assert aero.twist_rates["cl_ref"] == qa["cl_ref"] == twist.CL_REF
    assert aero.dvce_dtwist_per_deg < 0 < aero.dcd_dtwist_per_deg
    # the demo sail plan as generated (synthetic/nacra17.py, truth/sailplan.json): main and jib
    truth = __import__("json").loads((DEMO / "truth" / "sailplan.json").read_text())
    surfaces = {s["name"]: s for s in qa["lattice"]["surfaces"]}
    assert set(surfaces) == {"main", "jib"}
    for name in surfaces:
        assert surfaces[name]["area_m2"] == pytest.approx(truth[name]["area_m2"], rel=0.01)
    assert surfaces["main"]["z_head_m"] == pytest.approx(pack.boat["geometric_span_m"])
    assert all(p["cl"] == pytest.approx(twist.CL_REF, abs=1e-9) for p in qa["points"])
    # the lift is held, so the trimmed onset must open as the sails twist off
    awa = [p["awa_deg"] for p in qa["points"]]
    assert np.all(np.diff(awa) > 0)


def test_demo_rates_belong_to_the_upwind_set_only(demo_pack):
    """The demo sail plan has main and jib only: the downwind (gennaker) set gets no rates, and says why."""
    pack, _ = demo_pack
    down = pack.aero("downwind")
    assert not down.has_twist_rates and down.twist_validity is None
    assert "no [[sailplan.sail_set]] is named 'downwind'" in down._doc["twist"]["missing_reason"]
    with pytest.raises(ModelMissingError, match="downwind"):
        down.sailed(120.0, 1.0, 5.0)
    assert down.sailed(120.0, 1.0, 0.0)["cd"] == down.coefficients(120.0)["cd"]


def test_demo_rates_hold_where_the_tunnel_lift_is_the_reference_lift(demo_pack):
    """twist_validity: the AWA where the set's own smoothed lift lies in cl_ref -+ 0.2, never past the beam."""
    pack, _ = demo_pack
    aero = pack.aero("upwind")
    v = aero.twist_validity
    assert v["cl"] == pytest.approx((twist.CL_REF - 0.2, twist.CL_REF + 0.2))
    assert v["twist_deg"] == (0.0, 20.0)
    lo, hi = v["awa_deg"]
    assert hi <= 90.0
    inside = np.linspace(lo, hi, 41)
    cl = aero.coefficients(inside)["cl"]
    assert np.all((cl >= v["cl"][0] - 1e-12) & (cl <= v["cl"][1] + 1e-12))
    # just outside the range the lift has left the band (or the data end)
    if lo - 0.25 >= aero.validity.lower[0]:
        assert not v["cl"][0] <= aero.coefficients(lo - 0.25)["cl"] <= v["cl"][1]
    # a twist outside the AWA range is refused, evaluated and marked with extrapolate=True
    with pytest.raises(OutOfRangeError, match="awa_deg"):
        aero.sailed([lo - 1.0, hi], 1.0, 5.0)
    r = aero.sailed([lo - 1.0, hi], 1.0, 5.0, extrapolate=True)
    assert r.extrapolated.tolist() == [True, False]
    # twist 0 is fine anywhere in the data; the drag increment is the set's own rate times twist
    assert aero.sailed(lo - 1.0, 1.0, 0.0)["cd"] == aero.coefficients(lo - 1.0)["cd"]
    d = aero.sailed(hi, 1.0, 5.0)["cd"] - aero.coefficients(hi)["cd"]
    assert d == pytest.approx(5.0 * aero.dcd_dtwist_per_deg, rel=1e-12)


def test_a_sail_set_is_solved_with_its_own_sails_only():
    """Rates of a set naming one surface are those of a sail plan that holds that surface alone."""
    from dataclasses import replace

    from coefpack.pipeline.ingest import ingest
    from coefpack.pipeline.records import SailSetConfig

    c = ingest(DEMO)
    cfg = replace(c.config.sailplan, sail_sets=(SailSetConfig("main-only", ("main",), 1.2),))
    rates, qa = twist.fit_sail_set_rates(c.sailplan, c.config.boat, cfg, n_twist=4, **COARSE)
    assert list(rates) == ["main-only"] and rates["main-only"].surfaces == ("main",)
    keep = c.sailplan.sections["surface"].to_numpy() == "main"
    alone = Sailplan(c.sailplan.path, c.sailplan.sections[keep].reset_index(drop=True),
                     lines=tuple(np.asarray(c.sailplan.lines)[keep]))
    ref, _ = twist.fit_twist_rates(alone, c.config.boat, c.config.sailplan, cl_ref=1.2, n_twist=4, **COARSE)
    assert rates["main-only"].dcd_dtwist_per_deg == ref.dcd_dtwist_per_deg
    assert rates["main-only"].dvce_dtwist_per_deg == ref.dvce_dtwist_per_deg
    assert rates["main-only"].cl_ref == 1.2 and qa["main-only"]["cl_ref"] == 1.2
    assert [s["name"] for s in qa["main-only"]["lattice"]["surfaces"]] == ["main"]
    bad = replace(cfg, sail_sets=(SailSetConfig("downwind", ("main", "gennaker")),))
    with pytest.raises(DataError, match="gennaker"):
        twist.fit_sail_set_rates(c.sailplan, c.config.boat, bad, n_twist=4, **COARSE)


def test_the_aero_default_lift_band_is_the_twist_stage_sensitivity_step():
    from coefpack.pipeline.stages import aero

    assert aero.DEFAULT_CL_HALF_BAND == twist.CL_SENSITIVITY
