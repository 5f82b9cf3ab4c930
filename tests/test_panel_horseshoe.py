"""The peers' horseshoe lattice (``lattice="horseshoe"``, issue 18 item 1) against AeroSandbox.

Reference numbers: ``bench/asb_sail_reference.py`` -> ``tests/data/panel_sail_reference.json``
(AeroSandbox 4.2.10's ``VortexLatticeMethod`` on the same sails, each lattice level recorded
and Richardson-extrapolated). With the horseshoe lattice and the peers' conventions
(legs along the body axis, forces on the bound legs) coefpack builds AeroSandbox's lattice,
so every level must agree to rounding on flat sails, and to the 11 um by which the two
codes place a cambered sail's nodes on the cambered one.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from coefpack.panel import forces, geometry
from coefpack.panel.solver import IllPosedWakeError, OnsetFlow, Solver

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = json.loads((ROOT / "tests" / "data" / "panel_sail_reference.json").read_text(encoding="utf-8"))
CASES = {c["name"]: c for c in REFERENCE["cases"]}
PEERS = {"wake": "body", "forces": "spanwise", "lattice": "horseshoe"}


sys.path.insert(0, str(ROOT / "bench"))
try:
    # Geometry and area only: AeroSandbox is not needed.
    from asb_reference import richardson  # noqa: E402
    from panel_sail_compare import sail_sections as sections_of, trapezoid_area_m2  # noqa: E402
finally:
    sys.path.pop(0)


def tolerances(case):
    # Flat sails: the same lattice, rounding only. Cambered: the nodes differ by 11 um.
    return (1e-7, 1e-6, 1e-5) if case["camber"] == 0.0 else (1e-4, 1e-5, 1e-3)


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("level", [0, 1])
def test_every_lattice_level_is_aerosandboxs(name, level):
    case = CASES[name]
    run = case["runs"][level]
    sections = sections_of(case)
    kw = dict(mirror_z_m=0.0, n_chord=run["n_chord"], n_span=run["n_span"],
              reference_area_m2=trapezoid_area_m2(sections), **PEERS)
    rel, zce_m, alpha_deg = tolerances(case)
    fixed = forces.run_case(sections, OnsetFlow(awa_deg=case["alpha_deg"]), **kw).result
    assert fixed.cl == pytest.approx(run["at_alpha"]["cl"], rel=rel)
    assert fixed.cdi == pytest.approx(run["at_alpha"]["cdi"], rel=rel)
    assert fixed.z_ce_m == pytest.approx(run["at_alpha"]["z_ce_m"], abs=zce_m)
    trim = forces.run_case(sections, OnsetFlow(awa_deg=case["alpha_deg"]), cl_target=REFERENCE["cl_target"],
                           **kw).result
    assert trim.awa_deg == pytest.approx(run["trimmed"]["alpha_deg"], abs=alpha_deg)
    assert trim.cdi == pytest.approx(run["trimmed"]["cdi"], rel=rel)
    assert trim.z_ce_m == pytest.approx(run["trimmed"]["z_ce_m"], abs=zce_m)


@pytest.mark.parametrize("name", ["sail_gap0.3_twist20", "sail_gap0.3_camber0.06_twist10", "main_jib_0.3_leeward",
                                  "main_jib_0.5_leeward_camber0.06"])
def test_extrapolated_figures_meet_the_issues_bar(name):
    # Issue 18's done-when: within 0.5 % in cl and cdi and 0.01 m in z_ce of the peers, on the
    # extrapolated figures (each code extrapolated over the same three lattices, by the
    # reference's own rule: bench/asb_reference.py's richardson).
    case = CASES[name]
    sections = sections_of(case)
    runs = [forces.run_case(sections, OnsetFlow(awa_deg=case["alpha_deg"]), mirror_z_m=0.0, n_chord=r["n_chord"],
                            n_span=r["n_span"], reference_area_m2=trapezoid_area_m2(sections), **PEERS).result
            for r in case["runs"]]
    ref = case["extrapolated"]["at_alpha"]
    for key, tol in (("cl", 5e-3), ("cdi", 5e-3)):
        assert richardson([getattr(r, key) for r in runs])["value"] == pytest.approx(ref[key]["value"], rel=tol)
    assert richardson([r.z_ce_m for r in runs])["value"] == pytest.approx(ref["z_ce_m"]["value"], abs=0.01)


def _horseshoe_velocity(p, left, right, d, gamma):
    """Brute force: every horseshoe's bound leg and two semi-infinite legs along ``d`` (Katz &
    Plotkin eq. 10.115 and its semi-infinite limit), summed point by point."""
    v = np.zeros((len(p), 3))
    for a, b, g in zip(left, right, gamma):
        r1, r2 = p - a, p - b
        c = np.cross(r1, r2)
        n1, n2 = np.linalg.norm(r1, axis=1), np.linalg.norm(r2, axis=1)
        v += g / (4 * np.pi) * c * ((n1 + n2) / (n1 * n2 * (n1 * n2 + np.sum(r1 * r2, axis=1))))[:, None]
        for r, n, s in ((r1, n1, -1.0), (r2, n2, 1.0)):
            v += s * g / (4 * np.pi) * np.cross(d, r) / (n * (n - r @ d))[:, None]
    return v


def test_induced_velocity_is_the_sum_of_horseshoes():
    main = geometry.read_sections_csv(ROOT / "raw_data" / "nacra17-demo" / "geometry" / "sailplan.csv")
    sections = geometry.Sections(main.path, (geometry.twisted(main, 8.0).surface("main"),))
    lat = geometry.build_lattice(sections, 3, 5, kind="horseshoe")
    solver = Solver(lat, OnsetFlow(awa_deg=20.0), None, wake="body")
    gamma = np.random.default_rng(7).normal(size=lat.n_panels)
    p = np.array([[-0.7, 0.3, 2.0], [-1.5, -0.4, 6.5], [0.2, 0.1, 9.0]])
    expected = _horseshoe_velocity(p, lat.seg_a_m, lat.seg_b_m, np.array([-1.0, 0.0, 0.0]), gamma)
    assert np.allclose(solver.induced_velocity(p, gamma), expected, rtol=1e-10, atol=1e-12)
    # The influence matrix is the same kernel contracted with the normals.
    aic = solver.aic
    unit = np.eye(lat.n_panels)[:, :4]
    direct = np.stack([np.einsum("nc,nc->n", lat.normal,
                                 _horseshoe_velocity(lat.collocation_m, lat.seg_a_m, lat.seg_b_m,
                                                     np.array([-1.0, 0.0, 0.0]), unit[:, k]))
                       for k in range(4)], axis=1)
    assert np.allclose(aic[:, :4], direct, rtol=1e-9, atol=1e-12)


def test_horseshoes_book_only_bound_legs_and_shed_their_sum():
    demo = geometry.read_sections_csv(ROOT / "raw_data" / "nacra17-demo" / "geometry" / "sailplan.csv")
    lat = geometry.build_lattice(demo, 4, 6, kind="horseshoe")
    assert lat.seg_spanwise.all() and len(lat.seg_a_m) == lat.n_panels
    gamma = np.arange(1.0, lat.n_panels + 1.0)
    # What a strip sheds is the sum of its horseshoes; each leg carries the difference of the
    # two horseshoes of its row meeting at its node, and the legs of a row sum to zero.
    strips = lat.strip_circulation(gamma)
    assert strips[0] == pytest.approx(sum(gamma[i * 6] for i in range(4)))
    legs = (lat.legs_incidence @ gamma).reshape(2, 4, 7)
    assert np.allclose(legs.sum(axis=2), 0.0)
    assert legs[0, 0, 0] == -gamma[0] and legs[0, 0, 6] == gamma[5]


def test_a_built_lattice_must_be_of_the_asked_kind():
    demo = geometry.read_sections_csv(ROOT / "raw_data" / "nacra17-demo" / "geometry" / "sailplan.csv")
    with pytest.raises(ValueError, match="a ring lattice was given"):
        forces.run_case(geometry.build_lattice(demo, 2, 4), OnsetFlow(awa_deg=25.0), lattice="horseshoe")
    with pytest.raises(ValueError, match="lattice must be one of"):
        geometry.build_lattice(demo, 2, 4, kind="rings")


def test_the_twist_stage_solves_on_the_lattice_it_is_given():
    from coefpack.pipeline.stages.twist import twist_sweep

    demo = geometry.read_sections_csv(ROOT / "raw_data" / "nacra17-demo" / "geometry" / "sailplan.csv")
    main = geometry.Sections(demo.path, (demo.surface("main"),))
    conventions = {"wake": "body", "forces": "spanwise", "lattice": "horseshoe"}
    points, _ = twist_sweep(main, [0.0, 10.0], cl_ref=1.2, reference_area_m2=10.0, mirror_z_m=0.0, rho_kgm3=1.2,
                            n_chord=3, n_span=8, conventions=conventions)
    for p in points:
        assert p.case.solver.lattice.kind == "horseshoe"
        again = forces.run_case(geometry.twisted(main, p.twist_deg), OnsetFlow(awa_deg=p.case.result.awa_deg),
                                mirror_z_m=0.0, n_chord=3, n_span=8, reference_area_m2=10.0, **conventions).result
        assert again.cl == pytest.approx(1.2, rel=1e-9) and again.cdi == pytest.approx(p.case.result.cdi, rel=1e-9)


def _leg_offsets_in_strip_widths(lattice, legs_dir):
    """Largest distance of a collocation point behind a horseshoe's bound leg, on its own strip,
    from the plane of its two legs, in strip widths."""
    shape = (len(lattice.names), lattice.n_chord, lattice.n_span + 1, 3)
    q, d = lattice.legs_m.reshape(shape), legs_dir.reshape(shape)
    c = lattice.collocation_m.reshape(shape[0], shape[1], shape[2] - 1, 3)
    worst = 0.0
    for s in range(shape[0]):
        for i in range(shape[1]):
            a, b = q[s, i, :-1], q[s, i, 1:]
            n = np.cross(b - a, 0.5 * (d[s, i, :-1] + d[s, i, 1:]))
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            h = np.abs(np.einsum("ijc,jc->ij", c[s, i:] - a, n)) / np.linalg.norm(b - a, axis=1)
            worst = max(worst, float(h.max()))
    return worst


def test_straight_legs_along_the_onset_leave_the_panels_behind_and_are_refused():
    # The cause: on a flat, untwisted sail at 8 deg the legs from each quarter chord along the
    # onset pass the collocation points behind them tens of strip widths off the legs' plane
    # (body-axis legs on AVL's flat lattice: in it). cl was +15 %, cdi +31 % against AVL there.
    sections = sections_of(CASES["sail_gap0.3_twist0"])
    flow = OnsetFlow(awa_deg=8.0)
    lat = geometry.build_lattice(sections, 16, 40, kind="planar")
    onset_dirs = flow.velocity(lat.legs_m) / np.linalg.norm(flow.velocity(lat.legs_m), axis=1, keepdims=True)
    assert _leg_offsets_in_strip_widths(lat, onset_dirs) > 20.0
    body = Solver(lat, flow, 0.0, wake="body")
    assert _leg_offsets_in_strip_widths(lat, body.legs_dir) < 1e-9
    # Refused on both horseshoe lattices, whatever the geometry; rings take the onset wake.
    for kind in ("horseshoe", "planar"):
        with pytest.raises(IllPosedWakeError, match=f"the {kind} lattice cannot take wake 'onset'"):
            forces.run_case(sections, flow, mirror_z_m=0.0, n_chord=4, n_span=10, lattice=kind, wake="onset")
    ring = forces.run_case(sections, flow, mirror_z_m=0.0, n_chord=4, n_span=10, lattice="ring", wake="onset").result
    assert 0.5 < ring.span_efficiency < 1.0
