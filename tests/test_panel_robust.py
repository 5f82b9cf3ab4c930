"""Robust inputs (issue 18 item 4): every bad input refused in one located line, pointed tips
accepted, a trim that finds its root from any start and says what it can reach."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from coefpack.errors import CoefpackError, DataError, FitError
from coefpack.panel import forces, geometry
from coefpack.panel.solver import IllPosedWakeError, OnsetError, OnsetFlow

DEMO_CSV = Path(__file__).resolve().parents[1] / "raw_data" / "nacra17-demo" / "geometry" / "sailplan.csv"
SMALL = {"n_chord": 4, "n_span": 12}


@pytest.fixture(scope="module")
def main_sail():
    demo = geometry.read_sections_csv(DEMO_CSV)
    return geometry.Sections(demo.path, (demo.surface("main"),))


def lowered(sections, dz_m):
    return replace(sections, surfaces=tuple(replace(s, le_m=s.le_m - [0.0, 0.0, dz_m]) for s in sections.surfaces))


def test_geometry_below_the_image_plane_is_refused_with_its_line(main_sail):
    foot = main_sail.surfaces[0].le_m[0, 2]
    with pytest.raises(DataError, match=r"surface 'main' reaches z = -0.001 m, below the image plane") as err:
        forces.run_case(lowered(main_sail, foot + 0.001), OnsetFlow(awa_deg=25.0), mirror_z_m=0.0, **SMALL)
    assert err.value.line == 4
    # A foot exactly on the plane is the classic endplate case and stays accepted.
    on = forces.run_case(lowered(main_sail, foot), OnsetFlow(awa_deg=25.0), mirror_z_m=0.0, **SMALL).result
    assert np.isfinite(on.cl) and on.z_ce_m > 0.0


@pytest.mark.parametrize("awa_deg", [120.0, 150.0])
def test_a_wake_running_forward_over_the_sail_is_refused_with_the_limit(main_sail, awa_deg):
    with pytest.raises(IllPosedWakeError, match=r"running forward over the sail; .* within 90 deg"):
        forces.run_case(main_sail, OnsetFlow(awa_deg=awa_deg), mirror_z_m=0.0, **SMALL)


@pytest.mark.parametrize("kw, message", [
    ({"awa_deg": float("nan")}, "apparent wind angle must be finite, not nan"),
    ({"awa_deg": 25.0, "aws_mps": 0.0}, "apparent wind speed must be finite and above 0 m/s, not 0"),
    ({"awa_deg": 25.0, "aws_mps": float("inf")}, "apparent wind speed must be finite"),
    ({"awa_deg": 25.0, "rho_kgm3": 0.0}, "rho_kgm3 must be finite and above 0"),
])
def test_non_finite_or_zero_speed_onsets_are_refused_in_one_line(kw, message):
    with pytest.raises(OnsetError, match=message) as err:
        OnsetFlow(**kw)
    assert isinstance(err.value, CoefpackError) and "\n" not in str(err.value)


def test_an_onset_profile_that_stalls_somewhere_is_refused(main_sail):
    flow = OnsetFlow(awa_deg=25.0, aws_mps=lambda z: np.asarray(z) - 3.0)   # calm at 3 m
    with pytest.raises(OnsetError, match="profile: the apparent wind speed must be finite and above 0"):
        forces.run_case(main_sail, flow, mirror_z_m=0.0, **SMALL)


def test_a_non_finite_target_or_geometry_is_refused(main_sail):
    with pytest.raises(FitError, match="target lift coefficient must be finite, not nan"):
        forces.run_case(main_sail, OnsetFlow(awa_deg=25.0), mirror_z_m=0.0, cl_target=float("nan"), **SMALL)
    s = main_sail.surfaces[0]
    le = s.le_m.copy()
    le[2, 1] = np.nan
    with pytest.raises(DataError, match="section 3 has a non-finite leading edge") as err:
        geometry.make_surface("main", le, s.te_m, s.camber, "sails.csv", s.lines)
    assert err.value.line == s.lines[2]


def test_pointed_tips_are_accepted_and_match_a_tiny_tip():
    # An elliptic wing whose tips end in a point: span efficiency one, as with a 1 % tip chord.
    pointed = forces.run_case(geometry.elliptic_wing_sections(6.0, 1.0, tip_fraction=0.0),
                              OnsetFlow(awa_deg=5.0), n_chord=4, n_span=48).result
    tiny = forces.run_case(geometry.elliptic_wing_sections(6.0, 1.0, tip_fraction=0.01),
                           OnsetFlow(awa_deg=5.0), n_chord=4, n_span=48).result
    assert pointed.span_efficiency == pytest.approx(1.0, abs=0.01)
    assert pointed.cl == pytest.approx(tiny.cl, rel=2e-3)


def test_a_pointed_head_on_a_sail(main_sail):
    s = main_sail.surfaces[0]
    te = s.te_m.copy()
    te[-1] = s.le_m[-1]                                   # head chord zero
    sail = geometry.Sections("<p>", (geometry.make_surface("main", s.le_m, te, s.camber, "<p>"),))
    r = forces.run_case(sail, OnsetFlow(awa_deg=25.0), mirror_z_m=0.0, **SMALL).result
    assert np.isfinite([r.cl, r.cdi, r.z_ce_m]).all() and 0.0 < r.z_ce_m < s.le_m[-1, 2]
    inner = geometry.make_surface("main", s.le_m, te, s.camber, "<p>")
    assert inner.chord_m[-1] == 0.0 and np.allclose(inner.direction[-1], inner.direction[-2])


def test_the_trim_finds_its_root_from_a_start_abaft_the_beam(main_sail):
    near = forces.run_case(main_sail, OnsetFlow(awa_deg=25.0), mirror_z_m=0.0, cl_target=1.5, **SMALL)
    far = forces.run_case(main_sail, OnsetFlow(awa_deg=90.0), mirror_z_m=0.0, cl_target=1.5, **SMALL)
    assert far.result.cl == pytest.approx(1.5, abs=1e-9)
    assert far.result.awa_deg == pytest.approx(near.result.awa_deg, abs=0.02)


def test_a_target_out_of_reach_reports_the_reachable_range(main_sail):
    lat = geometry.build_lattice(main_sail, **SMALL)
    solver = forces.Solver(lat, OnsetFlow(awa_deg=25.0), 0.0)
    cl_of = forces.lift_curve(solver, OnsetFlow(awa_deg=25.0))
    admissible = forces.onset_from_ahead(lat, OnsetFlow(awa_deg=25.0))
    top = max(cl_of(d) for d in np.arange(-180.0, 180.0, 0.25) if admissible(d))
    with pytest.raises(FitError, match=rf"reaches cl -?[0-9.]+ \.\. {top:.3f}"):
        forces.run_case(main_sail, OnsetFlow(awa_deg=25.0), mirror_z_m=0.0, cl_target=1.05 * top, **SMALL)


def test_the_wake_settles_close_to_the_largest_cl(main_sail):
    # The fixed-point re-alignment crawls where the trim barely depends on the legs; the secant
    # step converges within the default six passes up to 97 % of the reachable cl.
    lat = geometry.build_lattice(main_sail, **SMALL)
    cl_of = forces.lift_curve(forces.Solver(lat, OnsetFlow(awa_deg=25.0), 0.0), OnsetFlow(awa_deg=25.0))
    top = max(cl_of(d) for d in np.arange(-20.0, 60.0, 0.25))
    case = forces.run_case(lat, OnsetFlow(awa_deg=25.0), mirror_z_m=0.0, cl_target=0.97 * top)
    assert case.result.cl == pytest.approx(0.97 * top, abs=1e-9) and case.factorizations <= 6
