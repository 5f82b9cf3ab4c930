"""The peers' lattice conventions as options: trailing legs along the body axis, forces on the
spanwise filaments only (issue 18 item 1). The agreement with AeroSandbox under them is
tests/test_panel_sails.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coefpack.panel import forces, geometry
from coefpack.panel.solver import IllPosedWakeError, OnsetFlow, Solver

DEMO_CSV = Path(__file__).resolve().parents[1] / "raw_data" / "nacra17-demo" / "geometry" / "sailplan.csv"


@pytest.fixture(scope="module")
def demo():
    return geometry.read_sections_csv(DEMO_CSV)


@pytest.fixture(scope="module")
def main_sail(demo):
    return geometry.Sections(demo.path, (demo.surface("main"),))


def test_body_wake_runs_aft_whatever_the_onset(main_sail):
    lat = geometry.build_lattice(main_sail, 3, 8)
    for awa in (20.0, 35.0):
        s = Solver(lat, OnsetFlow(awa_deg=awa), 0.0, wake="body")
        assert np.array_equal(s.leg_dir, np.tile([-1.0, 0.0, 0.0], (len(lat.te_m), 1)))
    onset = Solver(lat, OnsetFlow(awa_deg=35.0), 0.0)
    assert onset.leg_dir[0] == pytest.approx([-np.cos(np.radians(35.0)), np.sin(np.radians(35.0)), 0.0])


def test_trim_with_a_body_wake_needs_one_factorization_and_hits_the_target(main_sail):
    case = forces.run_case(main_sail, OnsetFlow(awa_deg=25.0), mirror_z_m=0.0, n_chord=4, n_span=12,
                           cl_target=1.3, wake="body")
    assert case.factorizations == 1
    assert case.result.cl == pytest.approx(1.3, abs=1e-9)


def test_body_wake_of_the_demo_jib_runs_through_the_main(demo):
    # The demo jib's trailing edge sits in the main's lee: legs run aft along the boat's axis
    # lie along the main at every onset, which a prescribed-wake lattice refuses.
    with pytest.raises(IllPosedWakeError, match="wake of 'jib'"):
        Solver(geometry.build_lattice(demo, 3, 8), OnsetFlow(awa_deg=25.0), 0.0, wake="body")


def test_spanwise_booking_drops_exactly_the_chordwise_filament_forces(demo):
    lat = geometry.build_lattice(demo, 4, 12)
    flow = OnsetFlow(awa_deg=25.0)
    every = Solver(lat, flow, 0.0)
    spanwise = Solver(lat, flow, 0.0, forces="spanwise")
    gamma = every.circulation(flow)
    assert np.array_equal(gamma, spanwise.circulation(flow))       # the same circulations ...
    f_all = forces.segment_forces(every, gamma, flow)
    f_span = forces.segment_forces(spanwise, gamma, flow)
    assert np.array_equal(f_span[~lat.seg_spanwise], np.zeros_like(f_span[~lat.seg_spanwise]))
    assert np.allclose(f_span[lat.seg_spanwise], f_all[lat.seg_spanwise], rtol=1e-12, atol=0.0)
    r_all, r_span = forces.evaluate(every, flow), forces.evaluate(spanwise, flow)
    assert r_all.cdi == r_span.cdi                                   # ... and the same Trefftz drag
    # The chordwise filaments of a cambered, twisted rig on the image plane carry lift.
    assert abs(r_span.cl / r_all.cl - 1.0) > 1e-3
    # lift_curve books the same filaments as evaluate.
    assert forces.lift_curve(spanwise, flow)(3.0) == pytest.approx(
        forces.evaluate(spanwise, flow.rotated(3.0)).cl, rel=1e-10)


@pytest.mark.parametrize("kw, message", [({"wake": "free"}, "wake must be one of"),
                                         ({"forces": "bound"}, "forces must be one of")])
def test_unknown_convention_is_refused(demo, kw, message):
    with pytest.raises(ValueError, match=message):
        Solver(geometry.build_lattice(demo, 2, 4), OnsetFlow(awa_deg=25.0), 0.0, **kw)


def _campaign_with_sailplan(tmp_path, extra: str) -> Path:
    root = tmp_path / "c"
    (root / "geometry").mkdir(parents=True)
    (root / "geometry" / "sailplan.csv").write_bytes(DEMO_CSV.read_bytes())
    demo = (DEMO_CSV.parents[1] / "campaign.toml").read_text(encoding="utf-8")
    boat = demo[demo.index("[boat]"):demo.index("[windtunnel]")]
    (root / "campaign.toml").write_text(
        f'[campaign]\nname = "c"\ntitle = "c"\nsynthetic = true\n\n{boat}[sailplan]\n'
        f'file = "geometry/sailplan.csv"\ntwist_deg = [0.0, 20.0]\n{extra}\n', encoding="utf-8")
    return root


def test_campaign_sailplan_takes_the_conventions(tmp_path):
    from coefpack.errors import DataError
    from coefpack.pipeline.campaign import load_campaign_config

    cfg = load_campaign_config(_campaign_with_sailplan(tmp_path / "a", 'wake = "body"\nforces = "spanwise"\n'
                                                                       'lattice = "horseshoe"'))
    assert (cfg.sailplan.wake, cfg.sailplan.forces, cfg.sailplan.lattice) == ("body", "spanwise", "horseshoe")
    cfg = load_campaign_config(_campaign_with_sailplan(tmp_path / "b", ""))
    assert (cfg.sailplan.wake, cfg.sailplan.forces, cfg.sailplan.lattice) == ("onset", "all", "ring")
    with pytest.raises(DataError, match="campaign.toml, line .*wake"):
        load_campaign_config(_campaign_with_sailplan(tmp_path / "c", 'wake = "free"'))
    with pytest.raises(DataError, match="campaign.toml, line .*lattice"):
        load_campaign_config(_campaign_with_sailplan(tmp_path / "d", 'lattice = "vortex"'))
    for kind in ("horseshoe", "planar"):  # straight legs along the onset: refused at load, on the lattice's line
        root = _campaign_with_sailplan(tmp_path / f"e-{kind}", f'forces = "spanwise"\nlattice = "{kind}"')
        line = root.joinpath("campaign.toml").read_text().splitlines().index(f'lattice = "{kind}"') + 1
        with pytest.raises(DataError, match=f"campaign.toml, line {line}: .*needs wake = 'body'"):
            load_campaign_config(root)


def test_trefftz_traces_follow_the_legs_to_a_far_plane(main_sail):
    # Legs along the awa 25 deg onset, drag evaluated for a flow at 28 deg (a re-trim on a kept
    # factorization): where the legs cut a plane 1 km downstream, normal to the flow, is the
    # trace used, up to the same drift of every leg (which a 2-D vortex system ignores).
    lat = geometry.build_lattice(main_sail, 3, 8)
    legs = Solver(lat, OnsetFlow(awa_deg=25.0), 0.0).leg_dir
    d = OnsetFlow(awa_deg=28.0).direction(np.zeros(3))
    far = 1000.0
    t = (far - lat.te_m @ d) / (legs @ d)
    cut = lat.te_m + t[:, None] * legs
    drift = far * legs[0] / (legs[0] @ d)
    expected = cut - drift - np.outer((cut - drift) @ d, d)          # in the plane through the origin
    got = forces._traces(lat.te_m, legs, d)
    assert np.allclose(got - np.outer(got @ d, d), expected, atol=1e-9)
    # The old projection along d misses the skew by up to (te . d) tan(3 deg) across the span.
    along_d = lat.te_m - np.outer(lat.te_m @ d, d)
    assert np.abs(along_d - expected).max() > 1e-3
