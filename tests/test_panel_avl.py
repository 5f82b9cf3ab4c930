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


SINGLE = ["sail_gap0.3_twist0", "sail_gap0.3_twist10", "sail_gap0.3_twist20", "sail_gap1.0_twist10",
          "sail_gap0.3_camber0.06_twist10"]


@pytest.mark.parametrize("name", SINGLE)
def test_the_planar_lattice_is_avls_on_single_sails(compare, name):
    # AVL's construction (lattice="planar"): cl and cdi converge onto AVL's level by level
    # (finest lattice within 0.1 % and 1 mm; AVL's chordwise vortex placement differs on the
    # coarser ones) and the extrapolated figures agree within 0.5 % in cl and 0.002 m in z_ce.
    from coefpack.panel import forces
    from coefpack.panel.solver import OnsetFlow

    case = CASES[name]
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
    assert r.cl == pytest.approx(finest["at_alpha"]["cl"], rel=1e-3)
    assert r.cdi == pytest.approx(finest["at_alpha"]["cdi"], rel=1e-3)
    assert r.z_ce_m == pytest.approx(finest["at_alpha"]["z_ce_m"], abs=1e-3)
    d = compare(case, AVL["cl_target"], lattice="planar", wake="body", forces="spanwise")
    assert abs(d["cl_rel"]) < 5e-3 and abs(d["cdi_rel"]) < 8e-3
    assert abs(d["trim_alpha_deg"]) < 0.08 and abs(d["trim_cdi_rel"]) < 5e-3
    assert abs(d["z_ce_m"]) < 2e-3 and abs(d["trim_z_ce_m"]) < 0.02
