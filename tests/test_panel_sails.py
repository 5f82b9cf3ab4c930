"""Sails on the image plane against AeroSandbox 4.2.10 (issue 18 item 2).

Reference numbers: ``bench/asb_sail_reference.py`` -> ``tests/data/panel_sail_reference.json``
(AeroSandbox Richardson-extrapolated over 4x10, 8x20, 16x40 per sail). coefpack is
extrapolated over the same lattices with :func:`coefpack.panel.convergence.extrapolated_case`.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from coefpack.errors import FitError
from coefpack.panel import convergence, forces
from coefpack.panel.solver import OnsetFlow

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = json.loads((ROOT / "tests" / "data" / "panel_sail_reference.json").read_text(encoding="utf-8"))
CASES = {c["name"]: c for c in REFERENCE["cases"]}
PEERS = {"wake": "body", "forces": "spanwise"}


def sections_of(case):
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        from asb_sail_reference import sail_sections   # builds geometry only; AeroSandbox not needed
    finally:
        sys.path.pop(0)
    return sail_sections(case)


def ours(name, *, trimmed=False, **conventions):
    case = CASES[name]
    kw = {"cl_target": REFERENCE["cl_target"]} if trimmed else {}
    return convergence.extrapolated_case(sections_of(case), OnsetFlow(awa_deg=case["alpha_deg"]),
                                         mirror_z_m=0.0, **kw, **conventions)


def ref(name, group, key):
    return CASES[name]["extrapolated"][group][key]["value"]


def test_reference_file_records_its_source():
    assert REFERENCE["aerosandbox_version"] == "4.2.10"
    # Both codes' panel corners coincide: exactly on flat sails, to 11 um on the cambered one.
    assert all(r["node_mismatch_m"] < 1e-6 for c in CASES.values() if c["camber"] == 0.0 for r in c["runs"])
    assert all(r["node_mismatch_m"] < 2e-5 for c in CASES.values() for r in c["runs"])


def test_untwisted_sail_on_the_image_plane_matches_aerosandbox_under_its_conventions():
    name = "sail_gap0.3_twist0"
    fixed, trim = ours(name, **PEERS), ours(name, trimmed=True, **PEERS)
    assert fixed["cl"].value == pytest.approx(ref(name, "at_alpha", "cl"), rel=5e-3)
    assert fixed["cdi"].value == pytest.approx(ref(name, "at_alpha", "cdi"), rel=5e-3)
    assert fixed["z_ce_m"].value == pytest.approx(ref(name, "at_alpha", "z_ce_m"), abs=0.01)
    assert trim["awa_deg"].value == pytest.approx(ref(name, "trimmed", "alpha_deg"), abs=0.1)
    assert trim["z_ce_m"].value == pytest.approx(ref(name, "trimmed", "z_ce_m"), abs=0.01)
    # Our default conventions sit about 1 % higher in cl: the legs along the onset leave the
    # sail plane at the trailing edge, the peers' along the chord stay in it.
    default = ours(name)
    assert default["cl"].value / ref(name, "at_alpha", "cl") - 1.0 > 0.007


@pytest.mark.parametrize("name, cl_gap", [("sail_gap0.3_twist10", 0.025), ("sail_gap0.3_twist20", 0.04),
                                          ("sail_gap1.0_twist10", 0.025)])
def test_twisted_sails_stay_within_the_horseshoe_difference(name, cl_gap):
    # AeroSandbox's horseshoe legs leave every panel's quarter chord along +x, so on a twisted
    # sail they leave the surface by up to the local twist; ours follow the surface to the
    # trailing edge. That model difference, not a convention, grows with twist (measured:
    # cl 1.9 % low at 10 deg, 3.2 % at 20 deg under the peers' conventions).
    fixed = ours(name, **PEERS)
    assert fixed["cl"].value == pytest.approx(ref(name, "at_alpha", "cl"), rel=cl_gap)
    assert fixed["cdi"].value == pytest.approx(ref(name, "at_alpha", "cdi"), rel=1.5 * cl_gap)
    assert fixed["z_ce_m"].value == pytest.approx(ref(name, "at_alpha", "z_ce_m"), abs=0.03)


def test_main_and_jib_with_a_gap_the_peers_conventions_close_most_of_the_difference():
    # Two sails on 4 x 10 are too coarse to extrapolate (both codes' sequences are erratic):
    # our 16 x 40 lattice against AeroSandbox's extrapolation.
    name = "main_jib_0.3_leeward"
    case = CASES[name]

    def fine(**conventions):
        return forces.run_case(sections_of(case), OnsetFlow(awa_deg=case["alpha_deg"]), mirror_z_m=0.0,
                               n_chord=16, n_span=40, **conventions).result

    peers, default = fine(**PEERS), fine()
    r_cl, r_zce = ref(name, "at_alpha", "cl"), ref(name, "at_alpha", "z_ce_m")
    assert peers.cdi == pytest.approx(ref(name, "at_alpha", "cdi"), rel=5e-3)
    assert abs(peers.cl / r_cl - 1.0) < 0.025 < abs(default.cl / r_cl - 1.0)
    assert abs(peers.z_ce_m - r_zce) < 0.07 < abs(default.z_ce_m - r_zce)


def test_sails_converge_at_first_order():
    # Trimmed onset angle and fixed-angle cl of a twisted sail on the image plane converge at
    # first order (wings at second, tests/test_panel_validation.py).
    case = CASES["sail_gap0.3_twist10"]
    for kw, q in (({}, "cl"), ({"cl_target": 1.0}, "awa_deg")):
        v = [getattr(forces.run_case(sections_of(case), OnsetFlow(awa_deg=case["alpha_deg"]), mirror_z_m=0.0,
                                     n_chord=nc, n_span=ns, **kw).result, q) for nc, ns in ((4, 10), (8, 20), (16, 40))]
        order = np.log2((v[1] - v[0]) / (v[2] - v[1]))
        assert 0.6 < order < 1.6, (q, v, order)


def test_richardson_recovers_a_known_limit_and_refuses_erratic_sequences():
    # f(h) = 2 + 0.3 h + 0.05 h^2 on h = 1, 1/2, 1/4: first order, limit 2 up to the h^2 term.
    f = [2.0 + 0.3 * h + 0.05 * h * h for h in (1.0, 0.5, 0.25)]
    ext = convergence.richardson(*f)
    assert abs(ext.value - 2.0) < abs(f[-1] - 2.0) / 5 and 1.0 < ext.order < 1.3
    exact = convergence.richardson(*(1.0 + h * h for h in (1.0, 0.5, 0.25)))
    assert exact.value == pytest.approx(1.0, abs=1e-12) and exact.order == pytest.approx(2.0)
    with pytest.raises(FitError, match="do not converge monotonically"):
        convergence.richardson(1.0, 1.1, 1.05)
    settled = convergence.richardson(1.0, 1.002, 1.0025)
    assert settled.value == 1.0025 and settled.error_estimate == pytest.approx(5e-4)


@pytest.mark.parametrize("name", ["rect_ar6", "rect_ar12"])
def test_flat_wings_under_the_peers_conventions_match_aerosandbox_closer(name):
    # tests/data/panel_reference.json (bench/asb_reference.py): alpha 5 deg, no image. Under
    # the peers' conventions our 16 x 64 lattice lands within 0.1 % of AeroSandbox's
    # extrapolated cl (0.2-0.25 % under ours) and 0.1 % of its Trefftz cdi.
    from coefpack.panel import geometry

    wings = json.loads((ROOT / "tests" / "data" / "panel_reference.json").read_text(encoding="utf-8"))
    case = next(c for c in wings["cases"] if c["name"] == name)
    sections = geometry.wing_sections(case["span_m"], case["root_chord_m"], case["tip_chord_m"],
                                      case["washout_deg"])
    area = case["span_m"] * case["root_chord_m"]

    def solve(**conventions):
        return forces.run_case(sections, OnsetFlow(awa_deg=case["alpha_deg"]), n_chord=16, n_span=64,
                               reference_area_m2=area, **conventions).result

    peers, default = solve(**PEERS), solve()
    assert peers.cl == pytest.approx(case["cl"]["value"], rel=1e-3)
    assert peers.cdi == pytest.approx(case["cdi"]["value"], rel=1e-3)
    assert abs(peers.cl / case["cl"]["value"] - 1.0) < abs(default.cl / case["cl"]["value"] - 1.0)
