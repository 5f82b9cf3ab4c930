"""Issue 19's VPP speed-ups (vpp/feasibility.py, ``solve(speedups=...)``): the same polar for less work.

The truth is the solver without them (``speedups=False``, the warm-started
solver before issue 19 item 6) on the demo pack of tests/test_vpp.py, over a
small version of the benchmark's polar that holds feasible points and the
infeasible light-air (5 kt) and overpowered (16 kt) ones.
"""

from __future__ import annotations

import numpy as np
from test_vpp import demo, demo_pack, demo_path  # noqa: F401  (module fixtures: the demo pack)

from coefpack.vpp.feasibility import StallWatch, binding
from coefpack.vpp.polar import best_per_condition, run_conditions, speed_conditions
from coefpack.vpp.solve import RESIDUALS, Condition, Problem


def test_stall_watch_ends_only_a_solve_that_stays_infeasible_without_progress():
    w = StallWatch(1e-4, evaluations=3, factor=0.5)
    assert [w.stalled(v) for v in (1.0, 0.9, 0.8, 0.7)] == [False, False, False, True]
    w = StallWatch(1e-4, evaluations=3, factor=0.6)
    # halving the violation every second evaluation is progress: never stopped
    assert not any(w.stalled(v) for v in 0.5 ** (np.arange(40) // 2))
    w = StallWatch(1e-4, evaluations=3, factor=0.5)
    # once feasible, the optimizer runs its course whatever the later iterates do
    assert not any(w.stalled(v) for v in (1.0, 5e-5, 1.0, 1.0, 1.0, 1.0, 1.0))


def test_binding_names_the_largest_scaled_violation(demo):  # noqa: F811
    _, boat, models = demo
    problem = Problem(models, boat, Condition(16.0, "upwind", twa_deg=40.0, mode="flying"))
    z = np.full(len(problem.free), 0.5)
    name = binding(problem, z)
    out = problem.evaluate_rows(z[None, :])
    eq = np.array([abs(out[k][0]) / problem.mg for k in problem.residuals])
    ineq = problem.ineq(z)
    if eq.max() >= np.max(-ineq):       # a residual binds: named with its value in N or N m
        k = problem.residuals[int(np.argmax(eq))]
        assert name == f"{k} = {out[k][0]:.3g}"
    else:
        assert "short by" in name


def test_polar_with_speedups_has_the_optima_and_feasible_set_without(demo):  # noqa: F811
    _, boat, models = demo
    conds = speed_conditions(boat, [5.0, 9.0, 16.0], [40.0, 90.0, 150.0])
    runs = {s: run_conditions(models, boat, conds, workers=2, speedups=s) for s in (False, True)}
    # the speed-up is real: fewer model evaluations, most of the saving in the infeasible conditions
    work = {s: sum(r["evaluations"] for r in runs[s]) for s in runs}
    assert work[True] < 0.6 * work[False]
    off, on = (best_per_condition(runs[s]) for s in (False, True))
    assert [(r["tws_kts"], r["twa_deg"]) for r in off] == [(r["tws_kts"], r["twa_deg"]) for r in on]
    assert [r["feasible"] for r in on] == [r["feasible"] for r in off]
    assert 0 < sum(r["feasible"] for r in on) < len(on)    # both kinds of point are exercised
    u_off = np.array([r["u_kts"] for r in off if r["feasible"]])
    u_on = np.array([r["u_kts"] for r in on if r["feasible"]])
    np.testing.assert_allclose(u_on, u_off, rtol=1e-3)
    for r in runs[True]:
        if r["feasible"]:
            assert r["max_residual_fraction"] <= boat.tolerance
        else:  # infeasible points name their binding constraint, and say it with the record's own residual
            named = r["message"].split("binding: ")[1].split(")")[0]
            key = named.split(" = ")[0]
            if key in RESIDUALS:
                assert named == f"{key} = {r[key]:.3g}"
            # ended without spending every start's budget
            assert r["evaluations"] < r["starts"] * boat.solver_maxiter
