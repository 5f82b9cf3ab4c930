"""Twisted onset flow (panel/onset.py, issue 18 item 6): the physics against closed forms, and the
solver's local onset against the invariant of a twisted geometry in uniform onset."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from coefpack.panel import forces, geometry
from coefpack.panel.onset import (apparent_wind, linear_twist_onset, log_law_tws_mps, onset_twist_deg,
                                  power_law_tws_mps, twisted_onset)
from coefpack.panel.solver import OnsetError, OnsetFlow, Solver


def wing(half_span_m: float, root_m: float = 1.5, tip_m: float = 0.5):
    """A tapered planar wing standing on z = 0: quarter chord on the z axis, chord along -x."""
    z, c = np.array([0.0, half_span_m]), np.array([root_m, tip_m])
    frame = pd.DataFrame({"surface": "wing", "x_le_m": 0.25 * c, "y_le_m": 0.0, "z_le_m": z,
                          "x_te_m": -0.75 * c, "y_te_m": 0.0, "z_te_m": z})
    return geometry.sections_from_frame(frame, "<wing>")


# --------------------------------------------------------------------------- #
# Physics against closed forms
# --------------------------------------------------------------------------- #
def test_power_and_log_laws_hold_their_reference_and_their_ratios():
    z = np.array([1.0, 2.5, 10.0, 16.0])
    v = power_law_tws_mps(z, tws_ref_mps=6.0, z_ref_m=10.0, alpha=0.12)
    assert v[2] == 6.0
    assert v[3] / v[0] == pytest.approx(16.0 ** 0.12, rel=1e-14)
    assert np.all(power_law_tws_mps(z, tws_ref_mps=6.0, z_ref_m=10.0, alpha=0.0) == 6.0)
    z0 = 2e-4
    w = log_law_tws_mps(z, tws_ref_mps=6.0, z_ref_m=10.0, z0_m=z0)
    assert w[2] == pytest.approx(6.0, rel=1e-15)
    # equal steps in ln z give equal steps in speed: the friction velocity u* / kappa
    assert w[1] - w[0] == pytest.approx(6.0 * np.log(2.5) / np.log(10.0 / z0), rel=1e-12)


def test_apparent_wind_is_the_vector_sum():
    tws, twa, u = 5.0, 52.0, 4.0
    awa, aws = apparent_wind(tws, twa_deg=twa, boat_speed_mps=u)
    # law of cosines and of sines on the wind triangle
    assert aws == pytest.approx(np.sqrt(tws ** 2 + u ** 2 + 2 * tws * u * np.cos(np.radians(twa))), rel=1e-14)
    assert np.sin(np.radians(awa)) * aws == pytest.approx(tws * np.sin(np.radians(twa)), rel=1e-14)
    assert apparent_wind(tws, twa_deg=twa, boat_speed_mps=0.0) == pytest.approx((twa, tws), rel=1e-14)
    assert apparent_wind(3.0, twa_deg=0.0, boat_speed_mps=2.0) == pytest.approx((0.0, 5.0))
    # eq. 14: leeway adds U sin LW to the cross component, heel takes cos(heel) of the wind's
    awa_lw, aws_lw = apparent_wind(tws, twa_deg=twa, boat_speed_mps=u, leeway_deg=3.0, heel_deg=10.0)
    a_y = tws * np.sin(np.radians(twa)) * np.cos(np.radians(10.0)) + u * np.sin(np.radians(3.0))
    assert np.sin(np.radians(awa_lw)) * aws_lw == pytest.approx(a_y, rel=1e-14)


def test_twisted_onset_frees_aloft_and_evaluates_the_laws_at_each_height():
    flow = twisted_onset(profile="power", tws_ref_mps=5.0, z_ref_m=10.0, shape=0.11, twa_deg=45.0,
                         boat_speed_mps=5.0)
    z = np.array([1.0, 4.0, 9.0])
    awa, aws = apparent_wind(power_law_tws_mps(z, tws_ref_mps=5.0, z_ref_m=10.0, alpha=0.11),
                             twa_deg=45.0, boat_speed_mps=5.0)
    np.testing.assert_array_equal(flow.awa_deg_at(z), awa)
    np.testing.assert_array_equal(flow.aws_mps_at(z), aws)
    twist, ratio = onset_twist_deg(flow, z_low_m=1.0, z_high_m=9.0)
    assert twist > 0.0 and ratio > 1.0          # the apparent wind turns aft and grows with height
    # a trim turns the whole profile: the twist stays
    assert onset_twist_deg(flow.rotated(-3.0), z_low_m=1.0, z_high_m=9.0)[0] == pytest.approx(twist, rel=1e-12)


@pytest.mark.parametrize("kwargs, words", [
    ({"profile": "power", "shape": -0.1}, "alpha >= 0"),
    ({"profile": "log", "shape": 20.0}, "z0_m < z_ref_m"),
    ({"profile": "cubic", "shape": 0.1}, "profile must be one of"),
    ({"profile": "power", "shape": 0.1, "boat_speed_mps": -1.0}, "boat speed"),
])
def test_bad_profiles_are_refused_in_one_line(kwargs, words):
    base = {"tws_ref_mps": 5.0, "z_ref_m": 10.0, "twa_deg": 45.0, "boat_speed_mps": 5.0}
    with pytest.raises(OnsetError, match=words) as exc:
        twisted_onset(**{**base, **kwargs})
    assert "\n" not in str(exc.value)


def test_heights_at_or_below_the_water_are_refused():
    with pytest.raises(OnsetError, match="above the water plane"):
        power_law_tws_mps([1.0, -0.01], tws_ref_mps=5.0, z_ref_m=10.0, alpha=0.1)
    with pytest.raises(OnsetError, match="above z0_m"):
        log_law_tws_mps([1.0, 0.0], tws_ref_mps=5.0, z_ref_m=10.0, z0_m=2e-4)
    assert power_law_tws_mps([0.0], tws_ref_mps=5.0, z_ref_m=10.0, alpha=0.1)[0] == 0.0


# --------------------------------------------------------------------------- #
# The solver in a twisted onset
# --------------------------------------------------------------------------- #
def test_a_uniform_profile_gives_exactly_the_uniform_numbers():
    """alpha = 0: the profile's angle and speed are the same at every height, and every number of a
    trimmed case equals the one of today's uniform onset, bit for bit."""
    flow = twisted_onset(profile="power", tws_ref_mps=5.0, z_ref_m=10.0, shape=0.0, twa_deg=40.0,
                         boat_speed_mps=4.0)
    awa, aws = apparent_wind(5.0, twa_deg=40.0, boat_speed_mps=4.0)
    uniform = OnsetFlow(awa_deg=float(awa), aws_mps=float(aws))
    lattice = geometry.build_lattice(wing(10.0), 4, 16)
    a = forces.run_case(lattice, flow, mirror_z_m=0.0, cl_target=0.6).result
    b = forces.run_case(lattice, uniform, mirror_z_m=0.0, cl_target=0.6).result
    for key in ("awa_deg", "aws_mps", "cl", "cdi", "cdi_nearfield", "z_ce_m", "span_efficiency"):
        assert getattr(a, key) == getattr(b, key), key
    np.testing.assert_array_equal(a.gamma, b.gamma)


def _rotated_about_z(vectors, angle_deg):
    c, s = np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))
    v = np.asarray(vectors)
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]], axis=1)


def _twin_cases(half_span_m: float, twist_deg: float, awa_deg: float = 6.0):
    """(A) the wing twisted geometrically by ``-twist`` (incidence up to ``+twist`` at the tip) in
    uniform onset; (B) the untwisted wing in an onset whose angle grows linearly by ``twist``."""
    sections = wing(half_span_m)
    lat_a = geometry.build_lattice(geometry.twisted(sections, -twist_deg), 6, 24)
    lat_b = geometry.build_lattice(sections, 6, 24)
    flow_a = OnsetFlow(awa_deg=awa_deg)
    flow_b = linear_twist_onset(awa_deg=awa_deg, twist_deg_per_m=twist_deg / half_span_m, z0_m=0.0)
    solver_a, solver_b = Solver(lat_a, flow_a, 0.0), Solver(lat_b, flow_b, 0.0)
    return forces.evaluate(solver_a, flow_a), solver_b, flow_b


def test_linear_onset_twist_equals_the_sail_twisted_the_other_way():
    """Invariant. A rotation of the onset by ``d`` about the vertical is a rotation of the body by
    ``-d`` (``awa + d`` is the flow direction turned by ``-d``): so, section by section, the wing in
    an onset twisted by ``awa(z) = awa + T eta`` meets its flow as the wing twisted by ``-T``
    (``geometry.twisted``) meets the uniform onset. The normal onset velocities (right-hand sides)
    are identical; what differs is where the sections sit relative to each other (the twisted
    geometry turns them about their luffs) and the wake sheet, an effect of order twist x
    chord / span. So the circulations agree to that order, and the forces of (B), each turned by its
    section's onset twist into (A)'s frame (the rotation that maps (B) onto (A)), equal those of (A): lift, the near-field drag along the reference
    flow and the centre of effort. Booking (B)'s forces on the reference onset instead of the local
    one would turn the lift of every section and give a near-field drag of the wrong sign."""
    twist, awa = 6.0, 6.0
    for half_span in (10.0, 20.0):
        ra, solver_b, flow_b = _twin_cases(half_span, twist, awa)
        lat = solver_b.lattice
        np.testing.assert_allclose(solver_b.leg_dir, flow_b.direction(lat.te_m))   # legs on the local onset
        gamma_b = solver_b.circulation(flow_b)
        assert np.max(np.abs(gamma_b - ra.gamma)) < 3e-3 * np.max(np.abs(ra.gamma))
        f_b = forces.segment_forces(solver_b, gamma_b, flow_b)
        z = 0.5 * (lat.seg_a_m[:, 2] + lat.seg_b_m[:, 2])
        back = _rotated_about_z(f_b, flow_b.awa_deg_at(z) - awa)     # into (A)'s frame, section by section
        a = np.radians(awa)
        d0, l0 = np.array([-np.cos(a), np.sin(a), 0.0]), np.array([np.sin(a), np.cos(a), 0.0])
        q_area = 0.5 * flow_b.rho_kgm3 * ra.reference_area_m2
        lift = back @ l0
        assert lift.sum() / q_area == pytest.approx(ra.cl, rel=3e-3)
        assert back.sum(axis=0) @ d0 / q_area == pytest.approx(ra.cdi_nearfield, rel=1e-2)
        assert float(np.sum(z * lift) / lift.sum()) == pytest.approx(ra.z_ce_m, abs=2e-3)
        wrong = _rotated_about_z(forces.segment_forces(solver_b, gamma_b, OnsetFlow(awa_deg=awa + twist)),
                                 flow_b.awa_deg_at(z) - awa)
        assert wrong.sum(axis=0) @ d0 / q_area < 0.0          # the test tells the local onset from a fixed one


def test_the_invariant_gap_is_first_order_in_the_twist():
    """The gap between (A) and (B) is the geometric offset of turning sections about their luffs:
    halving the twist halves it (so it is no error of the onset's threading, which would not scale)."""
    gaps = []
    for twist in (3.0, 6.0):
        ra, solver_b, flow_b = _twin_cases(10.0, twist)
        gaps.append(np.max(np.abs(solver_b.circulation(flow_b) - ra.gamma)) / np.max(np.abs(ra.gamma)))
    assert gaps[1] / gaps[0] == pytest.approx(2.0, rel=0.2)


def test_twist_stage_in_a_uniform_profile_matches_the_uniform_stage():
    """The stage's twisted-onset path with alpha = 0 (same angle and speed at every height) gives the
    rates of the uniform path: the trim rotates the profile exactly as it rotates a uniform onset."""
    from coefpack.pipeline.records import BoatConfig, OnsetConfig, Sailplan, SailplanConfig
    from coefpack.pipeline.stages import twist

    z, c = np.array([0.0, 10.0]), np.array([1.5, 0.5])
    frame = pd.DataFrame({"surface": "wing", "x_le_m": 0.25 * c, "y_le_m": 0.0, "z_le_m": z + 0.5,
                          "x_te_m": -0.75 * c, "y_te_m": 0.0, "z_te_m": z + 0.5})
    plan = Sailplan("<wing>", frame)
    boat = BoatConfig(E_m=20.0, P_m=1.0, I_m=0.0, J_m=0.0, geometric_span_m=10.5)
    config = SailplanConfig(file="<wing>", twist_deg=(0.0, 8.0), mirror_z_m=0.0)
    flat = dataclasses.replace(config, onset=OnsetConfig("power", 0.0, 10.0, 5.0, 40.0, 4.0))
    options = {"cl_ref": 0.6, "n_twist": 4, "n_chord": 4, "n_span": 16}
    r0, _ = twist.fit_twist_rates(plan, boat, config, **options)
    r1, qa1 = twist.fit_twist_rates(plan, boat, flat, **options)
    assert r1.dcd_dtwist_per_deg == pytest.approx(r0.dcd_dtwist_per_deg, rel=1e-8)
    assert r1.dvce_dtwist_per_deg == pytest.approx(r0.dvce_dtwist_per_deg, rel=1e-8)
    assert qa1["onset"]["awa_twist_deg"] == pytest.approx(0.0, abs=1e-12)
    sheared = dataclasses.replace(config, onset=OnsetConfig("power", 0.12, 10.0, 5.0, 40.0, 4.0))
    r2, qa2 = twist.fit_twist_rates(plan, boat, sheared, **options)
    assert qa2["onset"]["awa_twist_deg"] > 1.0
    # more incidence aloft in the twisted onset: added geometric twist first undoes it, so the drag
    # rate starts lower than in uniform onset (the loading moves towards the elliptic one)
    assert r2.dcd_dtwist_per_deg < r0.dcd_dtwist_per_deg


# --------------------------------------------------------------------------- #
# The campaign's [sailplan.onset]
# --------------------------------------------------------------------------- #
def _demo_copy(tmp_path, onset_toml: str):
    import shutil

    from conftest import DEMO

    root = tmp_path / "campaign"
    shutil.copytree(DEMO, root, ignore=shutil.ignore_patterns("truth"))
    toml = root / "campaign.toml"
    text = toml.read_text().replace("sail_set = [", onset_toml + "\nsail_set = [", 1)
    toml.write_text(text)
    return root


def test_campaign_onset_is_read_into_the_sailplan_config(tmp_path):
    from coefpack.pipeline.campaign import load_campaign_config

    root = _demo_copy(tmp_path, 'onset = {profile = "log", z0_m = 0.0002, z_ref_m = 10.0, tws_mps = 5.0, '
                                'twa_deg = 45.0, boat_speed_mps = 5.0}')
    o = load_campaign_config(root).sailplan.onset
    assert (o.profile, o.shape, o.z_ref_m, o.tws_mps, o.twa_deg, o.boat_speed_mps) == ("log", 2e-4, 10.0, 5.0,
                                                                                     45.0, 5.0)


@pytest.mark.parametrize("onset, words", [
    ('{profile = "power", z0_m = 0.0002, z_ref_m = 10.0, tws_mps = 5.0, twa_deg = 45.0, boat_speed_mps = 5.0}',
     "takes 'alpha'"),
    ('{profile = "log", z0_m = 12.0, z_ref_m = 10.0, tws_mps = 5.0, twa_deg = 45.0, boat_speed_mps = 5.0}',
     "must lie below z_ref_m"),
    ('{profile = "power", alpha = 0.1, z_ref_m = 10.0, tws_mps = 5.0, twa_deg = 45.0}', "boat_speed_mps"),
])
def test_bad_campaign_onset_is_a_one_line_data_error(tmp_path, onset, words):
    from coefpack.pipeline.campaign import load_campaign_config
    from coefpack.pipeline.errors import DataError

    root = _demo_copy(tmp_path, f"onset = {onset}")
    with pytest.raises(DataError, match=words) as exc:
        load_campaign_config(root)
    assert "campaign.toml" in str(exc.value) and "\n" not in str(exc.value)


def test_a_campaign_with_a_gradient_builds_twist_rates_in_the_twisted_onset(tmp_path):
    """End to end through the build: the twist stage reads [sailplan] onset, says so in its QA
    document, and the demo's rates fall against the uniform onset's (docs/twist.md: -15 % and -9 %)."""
    from coefpack import load_pack
    from coefpack.pipeline.build import build_campaign

    root = _demo_copy(tmp_path, 'onset = {profile = "power", alpha = 0.11, z_ref_m = 10.0, tws_mps = 5.0, '
                                'twa_deg = 45.0, boat_speed_mps = 5.0}')
    out, _ = build_campaign(root, out_dir=tmp_path / "pack", cache_dir=None, stages=("twist",))
    qa = load_pack(out).qa("twist/upwind")
    assert qa["onset"]["profile"] == "power" and qa["onset"]["awa_twist_deg"] == pytest.approx(2.97, abs=0.01)
    import json
    from pathlib import Path

    release = Path(__file__).resolve().parents[1] / "fits" / "releases" / "nacra17-demo" / "1.1.0"
    rates = json.loads((release / "qa" / "twist-upwind.json").read_text())["rates"]   # the uniform onset's
    uniform = {"dcd": rates["dcd_dtwist_per_deg"], "dvce": rates["dvce_dtwist_per_deg"]}
    assert qa["rates"]["dcd_dtwist_per_deg"] == pytest.approx(0.850 * uniform["dcd"], rel=0.01)
    assert qa["rates"]["dvce_dtwist_per_deg"] == pytest.approx(0.906 * uniform["dvce"], rel=0.01)
