"""Warm starts of the VPP polar (vpp/warm.py, ``solve(warm_start=...)``): the same optima with fewer solves.

The truth is the solver without the speed-up: the full Sobol multistart of
every condition (``warm_start=False``), on the demo pack of tests/test_vpp.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_vpp import demo, demo_pack, demo_path  # noqa: F401  (module fixtures: the demo pack)

from coefpack.vpp.boat import default_boat_path, load_boat
from coefpack.vpp.polar import best_per_condition, run_conditions, speed_conditions
from coefpack.vpp.solve import WARM_SOBOL_STARTS, Condition, solve
from coefpack.vpp.warm import WARM_CHAIN_TWS, warm_chains


def test_chains_visit_every_condition_once_stepping_to_a_neighbour():
    boat = load_boat(default_boat_path())
    tws, twa = [6.0, 9.0, 12.0, 15.0, 18.0], [40.0, 60.0, 80.0, 100.0, 110.0, 140.0]
    conds = speed_conditions(boat, tws, twa)
    chains = warm_chains(conds)
    assert sorted(i for ch in chains for i in ch) == list(range(len(conds)))
    for ch in chains:
        c = [conds[i] for i in ch]
        assert len({(x.sail_set, x.mode, x.side) for x in c}) == 1
        assert len({x.tws_kts for x in c}) <= WARM_CHAIN_TWS
        for a, b in zip(c, c[1:]):
            # a neighbour: the next TWA of the set's range at one TWS, or the same TWA at the next TWS
            row = sorted(t for t in twa if boat.sails[a.sail_set][0] <= t <= boat.sails[a.sail_set][1])
            if a.tws_kts == b.tws_kts:
                assert abs(row.index(a.twa_deg) - row.index(b.twa_deg)) == 1
            else:
                assert a.twa_deg == b.twa_deg and tws.index(b.tws_kts) == tws.index(a.tws_kts) + 1


def test_warm_start_at_the_optimum_stays_there_with_a_short_multistart(demo):  # noqa: F811
    _, boat, models = demo
    cond = Condition(8.0, "upwind", twa_deg=75.0, mode="displacement")
    cold = solve(models, boat, cond)
    warm = solve(models, boat, cond, warm_start=cold, speedups=False)
    assert cold["feasible"] and warm["feasible"]
    assert warm["starts"] == 1 + WARM_SOBOL_STARTS < cold["starts"]
    assert warm["u_kts"] == pytest.approx(cold["u_kts"], rel=1e-4)
    assert warm["max_residual_fraction"] <= boat.tolerance


def test_warm_started_polar_has_the_optima_of_the_full_multistart(demo):  # noqa: F811
    _, boat, models = demo
    conds = speed_conditions(boat, [7.0, 8.5], [50.0, 60.0, 75.0, 95.0])
    runs = {w: run_conditions(models, boat, conds, workers=2, warm_start=w, speedups=False) for w in (False, True)}
    # the speed-up is real: fewer local solves than the full multistart of every condition
    assert sum(r["starts"] for r in runs[True]) < sum(r["starts"] for r in runs[False])
    assert sum(r["starts"] == 1 + WARM_SOBOL_STARTS for r in runs[True]) >= len(conds) // 2
    cold, warm = (best_per_condition(runs[w]) for w in (False, True))
    assert [(r["tws_kts"], r["twa_deg"]) for r in cold] == [(r["tws_kts"], r["twa_deg"]) for r in warm]
    assert [r["feasible"] for r in warm] == [r["feasible"] for r in cold]
    u_cold = np.array([r["u_kts"] for r in cold if r["feasible"]])
    u_warm = np.array([r["u_kts"] for r in warm if r["feasible"]])
    assert u_cold.size >= 6
    # the same optima within 0.1 % (the solver's own spread between starts that reach one optimum)
    np.testing.assert_allclose(u_warm, u_cold, rtol=1e-3)
