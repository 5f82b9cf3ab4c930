"""Sails on the image plane against AVL 3.32 (issue 18 item 2).

Reference numbers: ``bench/avl_sail_reference.py`` -> ``tests/data/panel_sail_avl_reference.json``
(AVL built from its 3.32 sources with gfortran, the sails of ``bench/asb_sail_reference.py``,
Richardson-extrapolated over 4x10, 8x20, 16x40 per sail). AVL keeps its lattice on flat chord
lines along x and puts twist and camber into the normals; its legs run along x. coefpack's
``lattice="planar"`` is AVL's construction and converges onto it; the ring lattice with the
body-axis wake (legs on the surface to the trailing edge, then along x) lands within 0.9 % of
AVL in cl and cdi, while the horseshoe lattice (AeroSandbox's) sits 1.8-3.9 % above AVL on
twisted and cambered sails. The two peers themselves differ by that much there (docs/panel.md).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
AVL = json.loads((ROOT / "tests" / "data" / "panel_sail_avl_reference.json").read_text(encoding="utf-8"))
CASES = {c["name"]: c for c in AVL["cases"]}


@pytest.fixture(scope="module")
def compare():
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        from panel_sail_compare import compare
    finally:
        sys.path.pop(0)
    return compare


def test_reference_file_records_its_source():
    assert AVL["avl_version"] == "3.32"
    assert set(CASES) >= {"sail_gap0.3_twist0", "sail_gap0.3_twist20", "sail_gap0.3_camber0.06_twist10",
                          "main_jib_0.3_leeward"}


@pytest.mark.parametrize("lattice", ["ring", "horseshoe"])
def test_untwisted_flat_sail_matches_avl_with_either_lattice(compare, lattice):
    # Flat and untwisted, every construction is the same lattice up to collocation placement.
    d = compare(CASES["sail_gap0.3_twist0"], AVL["cl_target"], lattice=lattice, wake="body", forces="spanwise")
    assert abs(d["cl_rel"]) < 5e-3 and abs(d["cdi_rel"]) < 5e-3
    assert abs(d["z_ce_m"]) < 0.01
    assert abs(d["trim_alpha_deg"]) < 0.1


@pytest.mark.parametrize("name", ["sail_gap0.3_twist10", "sail_gap0.3_twist20", "sail_gap1.0_twist10",
                                  "sail_gap0.3_camber0.06_twist10"])
def test_twisted_and_cambered_sails_with_rings_and_the_body_wake_stay_near_avl(compare, name):
    # Measured: cl -0.08 / -0.71 / -0.13 / +0.59 %, cdi +0.11 / -0.76 / -0.33 / +0.07 %,
    # z_ce -0.003 / -0.015 / -0.003 / +0.012 m.
    d = compare(CASES[name], AVL["cl_target"], lattice="ring", wake="body", forces="spanwise")
    assert abs(d["cl_rel"]) < 0.01 and abs(d["cdi_rel"]) < 0.01
    assert abs(d["z_ce_m"]) < 0.02
    assert abs(d["trim_alpha_deg"]) < 0.15
    # The horseshoe lattice's legs leave the twisted surface, which AVL's flat lattice has not.
    h = compare(CASES[name], AVL["cl_target"], lattice="horseshoe", wake="body", forces="spanwise")
    assert h["cl_rel"] > d["cl_rel"] + 0.01


def _finest_planar(case):
    """The planar lattice with the body-axis wake on ``case``'s finest AVL lattice: (result, AVL run)."""
    from coefpack.panel import forces
    from coefpack.panel.solver import OnsetFlow

    sys.path.insert(0, str(ROOT / "bench"))
    try:
        from panel_sail_compare import sail_sections, trapezoid_area_m2
    finally:
        sys.path.pop(0)
    sections = sail_sections(case)
    finest = case["runs"][-1]
    r = forces.run_case(sections, OnsetFlow(awa_deg=case["alpha_deg"]), mirror_z_m=0.0, n_chord=finest["n_chord"],
                        n_span=finest["n_span"], lattice="planar", wake="body", forces="spanwise",
                        reference_area_m2=trapezoid_area_m2(sections)).result
    return r, finest


SINGLE = ["sail_gap0.3_twist0", "sail_gap0.3_twist10", "sail_gap0.3_twist20", "sail_gap1.0_twist10",
          "sail_gap0.3_camber0.06_twist10"]


TWIN = ["main_jib_0.3_leeward", "main_jib_0.5_leeward_camber0.06"]

# Limits: finest-level cdi (rel), extrapolated cdi (rel), z_ce (m), trimmed alpha (deg), trimmed z_ce (m).
LIMITS = {"single": (1e-3, 8e-3, 2e-3, 0.08, 0.02), "twin": (1.5e-3, 5e-3, 0.01, 0.05, 0.01)}


@pytest.mark.parametrize("name, rig", [(n, "single") for n in SINGLE] + [(n, "twin") for n in TWIN])
def test_the_planar_lattice_is_avls(compare, name, rig):
    # AVL's construction (lattice="planar"): cl and cdi converge onto AVL's level by level
    # (finest lattice within 0.1 % and 1 mm; AVL's chordwise vortex placement differs on the
    # coarser ones) and the extrapolated figures agree within 0.5 % in cl. On twin sails that
    # takes AVL's finite cores between surfaces (coefpack.panel.avlcore): without them the
    # planar lattice sat 1.4 % low in cl, 4.8 % low in cdi and 0.05 m off in z_ce on the main +
    # jib; with them the finest level is within cl 0.04 %, cdi 0.07 %, z_ce 0.3 mm.
    cdi_fine, cdi_ext, zce, alpha, trim_zce = LIMITS[rig]
    case = CASES[name]
    r, finest = _finest_planar(case)
    assert r.cl == pytest.approx(finest["at_alpha"]["cl"], rel=1e-3)
    assert r.cdi == pytest.approx(finest["at_alpha"]["cdi"], rel=cdi_fine)
    assert r.z_ce_m == pytest.approx(finest["at_alpha"]["z_ce_m"], abs=1e-3)
    d = compare(case, AVL["cl_target"], lattice="planar", wake="body", forces="spanwise")
    assert abs(d["cl_rel"]) < 5e-3 and abs(d["cdi_rel"]) < cdi_ext
    assert abs(d["trim_alpha_deg"]) < alpha and abs(d["trim_cdi_rel"]) < 5e-3
    assert abs(d["z_ce_m"]) < zce and abs(d["trim_z_ce_m"]) < trim_zce


def test_avls_cored_kernel_is_biot_savart_far_away_and_scully_on_the_line():
    import numpy as np

    from coefpack.panel.avlcore import core_radii_m, horseshoe_velocity

    a, b = np.array([[0.0, 0.0, -500.0]]), np.array([[0.0, 0.0, 500.0]])
    d = np.array([[-1.0, 0.0, 0.0]])
    # Near the middle of a long bound leg the cored kernel is the Scully vortex's
    # r / (2 pi (r^2 + rc^2)) (per unit circulation), finite on the line itself; the legs,
    # 500 m away, add only a y component.
    r = np.array([0.0, 0.05, 0.3, 1.0, 3.0])
    p = np.column_stack([np.zeros_like(r), r, np.zeros_like(r)])
    v = horseshoe_velocity(p, a_m=a, b_m=b, d_a=d, d_b=d, rcore_m=np.array([0.3]))[:, :, 0]
    assert np.allclose(np.abs(v[0]), r / (2 * np.pi * (r**2 + 0.09)), rtol=1e-4, atol=1e-12)
    # Far from a short horseshoe the core fades like (rc / distance)^2.
    a, b = np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 1.0]])
    far = np.array([[3.0, 40.0, 0.5], [-60.0, -2.0, 7.0]])
    bare = horseshoe_velocity(far, a_m=a, b_m=b, d_a=d, d_b=d, rcore_m=np.array([0.0]))
    cored = horseshoe_velocity(far, a_m=a, b_m=b, d_a=d, d_b=d, rcore_m=np.array([0.25]))
    assert np.allclose(cored, bare, rtol=5e-3)      # differs by ~(rc / distance)^2 = 0.2 %
    # AVL's radius: a quarter of the strip's chord, or half its width across the body axis.
    rc = core_radii_m(chord_m=np.array([2.0, 0.1]), a_m=np.zeros((2, 3)), b_m=np.array([[5.0, 0.0, 0.4], [0.0, 0.3, 0.4]]))
    assert rc == pytest.approx([0.5, 0.25])


def test_the_cored_kernel_without_core_is_the_solvers_biot_savart():
    import numpy as np

    from coefpack.panel.avlcore import horseshoe_velocity
    from coefpack.panel.solver import OnsetFlow, Solver

    sys.path.insert(0, str(ROOT / "bench"))
    try:
        from panel_sail_compare import sail_sections
    finally:
        sys.path.pop(0)
    from coefpack.panel import geometry

    lat = geometry.build_lattice(sail_sections(CASES["main_jib_0.3_leeward"]), 3, 5, kind="planar")
    solver = Solver(lat, OnsetFlow(awa_deg=10.0), None, wake="body", check_wake=False)   # coarse: 0.3 m clear
    p = lat.collocation_m[::4]
    d = np.tile([-1.0, 0.0, 0.0], (lat.n_panels, 1))
    mine = horseshoe_velocity(p, a_m=lat.seg_a_m, b_m=lat.seg_b_m, d_a=d, d_b=d, rcore_m=np.zeros(lat.n_panels))
    assert np.allclose(mine, solver.velocity_influence(p), rtol=1e-6, atol=1e-7)
