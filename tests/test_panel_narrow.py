"""Narrow panels (issue 18 item 3): cl and cdi converge as the spanwise panels get narrow
against their chord, and a lattice that turns near-singular is refused with the reason."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from coefpack.panel import forces, geometry
from coefpack.panel.solver import IllConditionedLatticeError, OnsetFlow

DEMO_CSV = Path(__file__).resolve().parents[1] / "raw_data" / "nacra17-demo" / "geometry" / "sailplan.csv"
# Spanwise panels 25 ... 400 at 5, 10, 20 chordwise, up to 2,000 panels a lattice (a 20 x 400
# lattice would hold 8,000 and take minutes on this machine; its panels are less narrow
# against their chord than 5 x 400's, which is the hard end).
LATTICES = [(nc, ns) for nc in (5, 10, 20) for ns in (25, 50, 100, 200, 400) if nc * ns <= 2000]


@pytest.fixture(scope="module")
def main_sail():
    demo = geometry.read_sections_csv(DEMO_CSV)
    return geometry.Sections(demo.path, (demo.surface("main"),))


@pytest.fixture(scope="module")
def sweep(main_sail):
    out = {}
    for nc, ns in LATTICES:
        r = forces.run_case(main_sail, OnsetFlow(awa_deg=25.0), mirror_z_m=0.0, n_chord=nc, n_span=ns).result
        out[nc, ns] = (r.cl, r.cdi)
    return out


def test_cl_and_cdi_converge_as_panels_narrow(sweep):
    for nc in (5, 10, 20):
        spans = [ns for n, ns in LATTICES if n == nc]
        for k, name in enumerate(("cl", "cdi")):
            values = np.array([sweep[nc, ns][k] for ns in spans])
            steps = np.abs(np.diff(values))
            # Each doubling moves the value less than the one before (a convergent sequence),
            # and the finest lattice is within 0.5 % of the second finest.
            assert np.all(steps[1:] < steps[:-1] + 1e-4 * abs(values[-1])), (nc, name, values)
            assert values[-1] == pytest.approx(values[-2], rel=5e-3), (nc, name, values)
    cl = np.array([v[0] for v in sweep.values()])
    cdi = np.array([v[1] for v in sweep.values()])
    # Every lattice agrees to 1 %, 5 x 400 included (foot and head panels 5,700 times longer
    # than wide on the cosine spacing).
    assert cl.max() / cl.min() - 1.0 < 0.01 and cdi.max() / cdi.min() - 1.0 < 0.01


def test_the_finest_panels_really_are_narrow(main_sail):
    assert geometry.build_lattice(main_sail, 5, 400).panel_aspect_ratio() > 1000.0


def test_main_and_jib_at_a_fine_spanwise_lattice_agree_with_the_default(main_sail):
    demo = geometry.read_sections_csv(DEMO_CSV)
    default = forces.run_case(demo, OnsetFlow(awa_deg=25.0), mirror_z_m=0.0).result
    fine = forces.run_case(demo, OnsetFlow(awa_deg=25.0), mirror_z_m=0.0, n_chord=5, n_span=200).result
    assert fine.cl == pytest.approx(default.cl, rel=5e-3)
    assert fine.cdi == pytest.approx(default.cdi, rel=5e-3)
    assert fine.z_ce_m == pytest.approx(default.z_ce_m, abs=0.01)


def test_the_old_collocation_on_the_cambered_surface_is_refused(main_sail):
    # Issue 18's failure: collocation points on the cambered surface, off the plane of the
    # rings' chordwise filaments, made a spanwise saw-tooth free of cost (cl 1249 at 5 x 200).
    # The conditioning check must refuse that system rather than return its numbers.
    lat = geometry.build_lattice(main_sail, 5, 200)
    surface_points = []
    for grid in lat.grid_m:
        p34 = grid[:-1] + 0.75 * (grid[1:] - grid[:-1])
        f = geometry.span_collocation_fraction(lat.n_span)[None, :, None]
        surface_points.append((p34[:, :-1] + f * (p34[:, 1:] - p34[:, :-1])).reshape(-1, 3))
    old = replace(lat, collocation_m=np.concatenate(surface_points))
    with pytest.raises(IllConditionedLatticeError, match=r"ill-conditioned .* 5 x 200 panels per surface"):
        forces.run_case(old, OnsetFlow(awa_deg=25.0), mirror_z_m=0.0)
