"""coefpack.panel solver features: image plane, twisted onset, factorization reuse, trims, wakes."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from coefpack.panel import forces, geometry, solver
from coefpack.panel.solver import IllPosedWakeError, OnsetFlow, Solver

DEMO_CSV = Path(__file__).resolve().parents[1] / "raw_data" / "nacra17-demo" / "geometry" / "sailplan.csv"


@pytest.fixture(scope="module")
def demo():
    return geometry.read_sections_csv(DEMO_CSV)


def test_demo_rig_main_and_jib_interact(demo):
    both = forces.run_case(demo, OnsetFlow(awa_deg=25.0), mirror_z_m=0.0, n_chord=6, n_span=16).result
    alone = {s.name: forces.run_case(replace(demo, surfaces=(s,)), OnsetFlow(awa_deg=25.0), mirror_z_m=0.0,
                                     n_chord=6, n_span=16).result for s in demo.surfaces}
    assert sum(both.lift_share.values()) == pytest.approx(1.0, abs=1e-12)
    lift_alone = {k: r.lift_n for k, r in alone.items()}
    # The jib sits in the main's upwash-free side: the main loses lift in the jib's wake and the
    # jib gains in the main's upwash (the classic slot effect); both must move by several %.
    main = both.lift_n * both.lift_share["main"]
    jib = both.lift_n * both.lift_share["jib"]
    assert main < 0.97 * lift_alone["main"]
    assert jib > 1.03 * lift_alone["jib"]
    # Trefftz and near-field (Kutta-Joukowski) induced drag agree on the interacting rig.
    assert both.cdi == pytest.approx(both.cdi_nearfield, rel=0.02)


def test_trefftz_and_nearfield_drag_agree_on_a_fine_lattice():
    r = forces.run_case(geometry.elliptic_wing_sections(6.0, 1.0), OnsetFlow(awa_deg=5.0),
                        n_chord=8, n_span=48).result
    assert r.cdi_nearfield == pytest.approx(r.cdi, rel=0.03)


def test_centre_of_effort_of_an_elliptic_half_wing():
    # Elliptic loading on 0 <= z <= h has its centroid at 4 h / (3 pi); a lifting surface's
    # loading is slightly fuller inboard than elliptic (observed z_ce = 0.991 of it).
    h = 3.0
    half = replace(geometry.elliptic_wing_sections(2 * h, 1.0, n_sections=81))
    surf = half.surfaces[0]
    keep = surf.le_m[:, 2] >= 0.0
    upper = geometry.make_surface("w", surf.le_m[keep], surf.te_m[keep], surf.camber[keep], "<e>")
    r = forces.run_case(geometry.Sections("<e>", (upper,)), OnsetFlow(awa_deg=5.0), mirror_z_m=0.0,
                        n_chord=4, n_span=24).result
    assert r.z_ce_m == pytest.approx(4.0 * h / (3.0 * np.pi), rel=0.015)


def test_centre_of_effort_moves_with_the_rig(demo):
    up = replace(demo, surfaces=tuple(replace(s, le_m=s.le_m + [0.0, 0.0, 0.5]) for s in demo.surfaces))
    a = forces.run_case(demo, OnsetFlow(awa_deg=25.0), mirror_z_m=0.0, n_chord=3, n_span=10).result
    b = forces.run_case(up, OnsetFlow(awa_deg=25.0), mirror_z_m=0.5, n_chord=3, n_span=10).result
    assert b.z_ce_m == pytest.approx(a.z_ce_m + 0.5, rel=1e-6)
    assert b.cl == pytest.approx(a.cl, rel=1e-6)


def test_image_plane_raises_lift_and_efficiency_of_a_sail_on_the_deck():
    sec = geometry.wing_sections(8.0, 1.0, half=True)
    free = forces.run_case(sec, OnsetFlow(awa_deg=5.0), n_chord=4, n_span=16).result
    plate = forces.run_case(sec, OnsetFlow(awa_deg=5.0), mirror_z_m=0.0, n_chord=4, n_span=16).result
    # A sail standing on an endplate works like a wing of twice its span.
    full = forces.run_case(geometry.wing_sections(8.0, 1.0), OnsetFlow(awa_deg=5.0),
                           n_chord=4, n_span=32).result
    assert plate.cl > 1.2 * free.cl
    assert plate.cl == pytest.approx(full.cl, rel=0.002)


def test_twisted_onset_equals_twisted_sail_to_first_order():
    # Incidence falling linearly with height, once in the geometry, once in the onset flow.
    h = 3.0
    sec = geometry.wing_sections(2 * h, 1.0, half=True)
    a = forces.run_case(geometry.twisted(sec, 6.0), OnsetFlow(awa_deg=8.0), mirror_z_m=0.0,
                        n_chord=4, n_span=16).result
    b = forces.run_case(sec, OnsetFlow(awa_deg=lambda z: 8.0 - 6.0 * z / h), mirror_z_m=0.0,
                        n_chord=4, n_span=16).result
    np.testing.assert_allclose(b.loading["wing"]["gamma_m2ps"], a.loading["wing"]["gamma_m2ps"], rtol=0.01)
    assert b.z_ce_m == pytest.approx(a.z_ce_m, rel=0.01)
    # The speed profile enters the loading too: faster air aloft lifts the centre of effort.
    c = forces.run_case(sec, OnsetFlow(awa_deg=8.0, aws_mps=lambda z: 1.0 + 0.1 * z), mirror_z_m=0.0,
                        n_chord=4, n_span=16).result
    d = forces.run_case(sec, OnsetFlow(awa_deg=8.0), mirror_z_m=0.0, n_chord=4, n_span=16).result
    assert c.z_ce_m > 1.03 * d.z_ce_m


def test_factorization_is_reused_for_new_onsets(monkeypatch, demo):
    lattice = geometry.build_lattice(demo, 3, 10)
    flow = OnsetFlow(awa_deg=25.0)
    calls = []
    real = scipy.linalg.lu_factor
    monkeypatch.setattr(scipy.linalg, "lu_factor", lambda *a, **k: calls.append(1) or real(*a, **k))
    s = Solver(lattice, flow, 0.0)
    assert len(calls) == 1
    cl_of = forces.lift_curve(s, flow)
    delta = forces.solve_delta_for_cl(cl_of, 1.2)
    # Back-substitution only, and the two-solve lift curve is exact (the force is a quadratic
    # form in cos/sin of the rotation), not an approximation.
    for dd in (delta, -3.0, 7.5):
        assert cl_of(dd) == pytest.approx(forces.evaluate(s, flow.rotated(dd)).cl, rel=1e-10)
    assert forces.evaluate(s, flow.rotated(delta)).cl == pytest.approx(1.2, rel=1e-9)
    d2, trimmed = forces.trim_to_cl(s, flow, 1.2)
    assert d2 == pytest.approx(delta, abs=1e-9) and trimmed.cl == pytest.approx(1.2, rel=1e-9)
    assert trimmed.awa_deg == pytest.approx(25.0 + delta, abs=1e-12)
    assert len(calls) == 1
    # Against a direct dense solve of the same system.
    gamma = s.circulation(flow)
    rhs = -np.einsum("nc,nc->n", lattice.normal, flow.velocity(lattice.collocation_m))
    np.testing.assert_allclose(gamma, np.linalg.solve(s.aic, rhs), rtol=1e-9, atol=1e-12)


def test_trim_to_cl_aligns_the_wake_with_the_trimmed_onset(demo):
    case = forces.run_case(demo, OnsetFlow(awa_deg=15.0), mirror_z_m=0.0, n_chord=3, n_span=10,
                           cl_target=1.3)
    assert case.result.cl == pytest.approx(1.3, abs=2e-3)
    np.testing.assert_allclose(case.solver.leg_dir, case.flow.direction(case.solver.lattice.te_m),
                               atol=np.radians(0.02))
    assert case.factorizations >= 2


def test_trim_out_of_reach_is_a_fit_error(demo):
    from coefpack.pipeline.errors import FitError

    with pytest.raises(FitError, match="no onset angle"):
        forces.run_case(demo, OnsetFlow(awa_deg=25.0), mirror_z_m=0.0, n_chord=3, n_span=6, cl_target=50.0)


def _tandem(gap_m, y_offset_m=0.0):
    """A jib ahead of the main in (or beside) the main's plane, chords along -x."""
    main = geometry.make_surface("main", [[0, 0, 1.0], [0, 0, 9.0]], [[-2.5, 0, 1.0], [-1.0, 0, 9.0]],
                                 [0, 0], "rig.csv", lines=(2, 3))
    jib_le_x = gap_m + 1.5
    jib = geometry.make_surface("jib", [[jib_le_x, y_offset_m, 1.0], [jib_le_x, y_offset_m, 6.0]],
                                [[gap_m, y_offset_m, 1.0], [gap_m + 1.0, y_offset_m, 6.0]],
                                [0, 0], "rig.csv", lines=(4, 5))
    return geometry.Sections("rig.csv", (main, jib))


def test_jib_wake_in_the_main_plane_is_refused():
    with pytest.raises(IllPosedWakeError, match="wake of 'jib' lies in the plane of 'main'") as err:
        forces.run_case(_tandem(0.1), OnsetFlow(awa_deg=5.0), mirror_z_m=0.0, n_chord=4, n_span=8)
    assert err.value.path == "rig.csv" and err.value.line == 4
    # Moved well to windward the same jib is fine.
    r = forces.run_case(_tandem(0.1, y_offset_m=-0.6), OnsetFlow(awa_deg=5.0), mirror_z_m=0.0,
                        n_chord=4, n_span=8).result
    assert np.isfinite(r.cl) and r.cl > 0.0
