"""coefpack.panel against analytic results, AeroSandbox's VLM and invariants.

Reference numbers for the rectangular and tapered wings come from
``tests/data/panel_reference.json``, written by ``bench/asb_reference.py``
(AeroSandbox is a benchmark-only extra; these tests do not import it).
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from coefpack.panel import forces, geometry
from coefpack.panel.solver import OnsetFlow

REFERENCE = Path(__file__).parent / "data" / "panel_reference.json"
DEMO_CSV = Path(__file__).resolve().parents[1] / "raw_data" / "nacra17-demo" / "geometry" / "sailplan.csv"


def solve(sections, awa_deg=5.0, n_chord=4, n_span=32, **kw):
    return forces.run_case(sections, OnsetFlow(awa_deg=awa_deg), n_chord=n_chord, n_span=n_span, **kw).result


def test_elliptic_wing_span_efficiency_is_one():
    # Prandtl: the elliptic planform carries elliptic loading, e = 1, cdi = cl^2 / (pi AR).
    span, c0 = 6.0, 1.0
    r = solve(geometry.elliptic_wing_sections(span, c0), n_chord=4, n_span=64)
    area = np.pi * span * c0 / 4.0
    e_from_coefficients = r.cl ** 2 * area / (np.pi * span ** 2 * r.cdi) * (r.reference_area_m2 / area)
    assert r.span_efficiency == pytest.approx(1.0, abs=0.01)
    assert e_from_coefficients == pytest.approx(r.span_efficiency, rel=1e-9)


def test_long_rectangular_wing_reaches_two_pi():
    alpha = 2.0
    r = solve(geometry.wing_sections(1000.0, 1.0, half=True), awa_deg=alpha, n_chord=4, n_span=40,
              mirror_z_m=0.0)
    assert r.cl / np.radians(alpha) == pytest.approx(2.0 * np.pi, rel=0.01)


@pytest.mark.parametrize("camber", [0.01, 0.03])
def test_two_dimensional_camber_zero_lift_angle(camber):
    # Thin-airfoil theory: a parabolic camber line of camber f has alpha_0 = -2 f (rad).
    sec = geometry.wing_sections(1000.0, 1.0, half=True)
    sec = replace(sec, surfaces=(replace(sec.surfaces[0], camber=np.array([camber, camber])),))
    lift = [solve(sec, awa_deg=a, n_chord=8, n_span=20, mirror_z_m=0.0).cl for a in (0.0, 2.0)]
    alpha0_rad = -lift[0] / ((lift[1] - lift[0]) / np.radians(2.0))
    assert alpha0_rad == pytest.approx(-2.0 * camber, rel=0.01)


def _reference_cases():
    return json.loads(REFERENCE.read_text(encoding="utf-8"))["cases"]


def test_reference_file_records_its_source():
    data = json.loads(REFERENCE.read_text(encoding="utf-8"))
    assert data["aerosandbox_version"] == "4.2.10"
    for case in data["cases"]:
        assert [r["n_panels"] for r in case["runs"]] == sorted(r["n_panels"] for r in case["runs"])


@pytest.mark.parametrize("case", _reference_cases(), ids=lambda c: c["name"])
def test_against_aerosandbox_vlm(case):
    sections = geometry.wing_sections(case["span_m"], case["root_chord_m"], case["tip_chord_m"],
                                      case["washout_deg"])
    area = 0.5 * case["span_m"] * (case["root_chord_m"] + case["tip_chord_m"])
    r = solve(sections, awa_deg=case["alpha_deg"], n_chord=8, n_span=32, reference_area_m2=area)
    assert r.cl == pytest.approx(case["cl"]["value"], rel=0.01)
    assert r.cdi == pytest.approx(case["cdi"]["value"], rel=0.02)
    # AeroSandbox's own near-field drag on its finest lattice agrees too.
    assert r.cdi == pytest.approx(case["cdi_nearfield_finest"], rel=0.02)


def test_half_wing_on_image_plane_equals_full_wing():
    # The full wing as two surfaces meeting at z = 0 has exactly the nodes of the half wing and
    # its image, so the two systems are the same; they differ only by the vortex-core radius,
    # which scales with the lattice size (1e-7 of it).
    half = geometry.wing_sections(8.0, 1.2, 0.6, washout_deg=3.0, half=True)
    lower = replace(geometry.reflected(half, "z").surfaces[0], name="lower")
    full = replace(half, surfaces=(lower, half.surfaces[0]))
    rh = solve(half, n_span=16, mirror_z_m=0.0)
    rf = solve(full, n_span=16)
    assert rh.cl == pytest.approx(rf.cl, rel=1e-7)
    assert rh.cdi == pytest.approx(rf.cdi, rel=1e-7)
    assert rh.span_efficiency == pytest.approx(rf.span_efficiency, rel=1e-7)
    assert rh.z_ce_m > 0.0 and rf.z_ce_m == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(rh.loading["wing"]["gamma_m2ps"], rf.loading["wing"]["gamma_m2ps"],
                               rtol=1e-7)


def test_converges_at_second_order():
    sec = geometry.wing_sections(6.0, 1.0)
    runs = [solve(sec, n_chord=nc, n_span=ns) for nc, ns in ((2, 8), (4, 16), (8, 32))]
    values = np.array([[r.cl, r.cdi] for r in runs])
    d = np.abs(np.diff(values, axis=0))
    order = np.log2(d[0] / d[1])
    assert np.all(order > 1.5), order   # observed 1.8 (cl) and 1.7 (cdi), see docs/panel.md


def test_lift_is_linear_in_incidence():
    # Legs on the surface to the trailing edge, then along the stream: no spurious growth of
    # the lift slope with incidence (legs run straight from the quarter chords along the
    # stream pass over the panels behind and gain ~4 % at 4 deg).
    sec = geometry.wing_sections(6.0, 1.0)
    slope = [solve(sec, awa_deg=a).cl / np.sin(np.radians(a)) for a in (0.5, 4.0)]
    assert slope[1] == pytest.approx(slope[0], rel=0.005)


def test_symmetric_wing_has_symmetric_loading():
    r = solve(geometry.wing_sections(6.0, 1.2, 0.5, washout_deg=2.0), n_span=24)
    g = r.loading["wing"]["gamma_m2ps"]
    np.testing.assert_allclose(g, g[::-1], rtol=1e-9)
    assert r.z_ce_m == pytest.approx(0.0, abs=1e-9)


def test_mirror_image_of_the_rig_gives_mirrored_forces():
    # Rig reflected in the centre plane (y -> -y, camber to the other side) and the wind from
    # port (awa -> -awa): same drag and centre of effort, lift and side force flip sign.
    sec = geometry.read_sections_csv(DEMO_CSV)
    mirrored = geometry.reflected(sec, "y")
    a = solve(sec, awa_deg=25.0, n_chord=4, n_span=12, mirror_z_m=0.0)
    b = solve(mirrored, awa_deg=-25.0, n_chord=4, n_span=12, mirror_z_m=0.0)
    assert b.cl == pytest.approx(-a.cl, rel=1e-9)
    assert b.cdi == pytest.approx(a.cdi, rel=1e-9)
    assert b.z_ce_m == pytest.approx(a.z_ce_m, rel=1e-9)
    np.testing.assert_allclose(b.force_n, a.force_n * [1.0, -1.0, 1.0], rtol=1e-9, atol=1e-9)
    assert b.lift_share == pytest.approx(a.lift_share, rel=1e-9)
