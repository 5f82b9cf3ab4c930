"""Local solves side by side (vpp/lockstep.py): the same records bit for bit, in fewer model calls.

The truth is the solver that runs every local solve and every chain one after
the other (``batched=False``), on the demo pack of tests/test_vpp.py, and the
force model evaluated one row at a time.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from test_vpp import demo, demo_pack, demo_path  # noqa: F401  (module fixtures: the demo pack)

from coefpack.vpp import lockstep, physics
from coefpack.vpp.models import Halfspaces
from coefpack.vpp.polar import best_per_condition, run_conditions, speed_conditions
from coefpack.vpp.solve import Condition, Problem, solve, stacked_vectors


def _same(a: dict, b: dict) -> list:
    """Keys whose values differ (NaN equal to NaN); ``evaluations`` may differ by cache hits."""
    return [k for k in a if k != "evaluations" and a[k] != b[k]
            and not (isinstance(a[k], float) and np.isnan(a[k]) and np.isnan(b[k]))]


def test_a_stacked_row_is_the_row_alone_bit_for_bit(demo):  # noqa: F811
    _, boat, models = demo
    rng = np.random.default_rng(7)
    for side in (1, -1):
        problems = [Problem(models, boat, Condition(tws, sail_set, twa_deg=twa, side=side, mode=mode))
                    for tws, sail_set, twa, mode in ((6.0, "upwind", 50.0, "flying"),
                                                     (14.0, "downwind", 130.0, "displacement"),
                                                     (9.0, "upwind", 80.0, None))]
        rows = [rng.random((k, len(p.free))) for p, k in zip(problems, (14, 1, 5))]
        xs = [p.states(r) for p, r in zip(problems, rows)]
        x = {k: np.concatenate([xi[k] for xi in xs]) for k in xs[0]}
        sets = [p.cond.sail_set for p, r in zip(problems, rows) for _ in r]
        tws = np.concatenate([np.full(len(r), p.tws_mps) for p, r in zip(problems, rows)])
        out = physics.evaluate(models, boat, sets, tws, side, x)
        stacked = stacked_vectors(problems, [len(r) for r in rows], out, x)
        for p, r, vec in zip(problems, rows, stacked):
            for i in range(len(r)):
                alone = p.scaled_vectors(p.evaluate_rows(r[i:i + 1]), p.states(r[i:i + 1]))
                for a, b in zip(alone, vec):
                    np.testing.assert_array_equal(a, b[i:i + 1])


def test_halfspace_distances_are_the_matrix_product():
    rng = np.random.default_rng(3)
    hs = Halfspaces(rng.random(4), 1.0 + rng.random(4), rng.standard_normal((9, 4)), rng.standard_normal(9))
    x = rng.random((6, 4)) * 3.0
    s = (x - hs.lower) / hs.span
    np.testing.assert_allclose(hs.inside(x), -(s @ hs.a.T + hs.b), rtol=1e-13, atol=1e-14)
    assert np.all(hs.margin(x) <= hs.inside(x).min(axis=1))


def test_one_point_side_by_side_is_the_point_one_start_after_the_other(demo):  # noqa: F811
    _, boat, models = demo
    for cond in (Condition(12.0, "upwind", twa_deg=60.0, mode="flying"),
                 Condition(8.0, "downwind", twa_deg=130.0, side=-1, mode="displacement")):
        alone = solve(models, boat, cond, batched=False)
        assert _same(alone, solve(models, boat, cond)) == []
        warm = {**alone, "u_mps": 0.97 * alone["u_mps"]}
        assert _same(solve(models, boat, cond, warm_start=warm, batched=False),
                     solve(models, boat, cond, warm_start=warm)) == []


def test_small_polar_side_by_side_has_every_record_of_the_solver_before(demo, monkeypatch):  # noqa: F811
    _, boat, models = demo
    # 5 kts (light air) and 16 kts (overpowered) hold infeasible points, 9 kts feasible ones
    conds = speed_conditions(boat, [5.0, 9.0, 16.0], [40.0, 90.0, 130.0])
    calls = {"n": 0}
    evaluate = physics.evaluate

    def counted(*args, **kw):
        calls["n"] += 1
        return evaluate(*args, **kw)

    monkeypatch.setattr(physics, "evaluate", counted)
    filters = list(warnings.filters)
    work, runs = {}, {}
    for batched in (False, True):
        calls["n"] = 0
        runs[batched] = run_conditions(models, boat, conds, workers=1, batched=batched)
        work[batched] = calls["n"]
    assert all(_same(a, b) == [] for a, b in zip(runs[False], runs[True]))
    assert list(warnings.filters) == filters   # the threads left the process's warning filters as they were
    before, after = (best_per_condition(runs[b]) for b in (False, True))
    assert [(r["feasible"], r["sail_set"], r["mode"], r["u_kts"]) for r in before] == \
        [(r["feasible"], r["sail_set"], r["mode"], r["u_kts"]) for r in after]
    assert 0 < sum(r["feasible"] for r in after) < len(after)   # both kinds of point are exercised
    # the saving is real: far fewer calls of the force model for the same local solves
    assert work[True] < 0.4 * work[False]
    # and across processes: the same records with the chains' blocks on two workers
    assert all(_same(a, b) == [] for a, b in zip(runs[True], run_conditions(models, boat, conds, workers=2)))


def test_together_keeps_order_nests_and_raises_after_every_callable_ended():
    ended = []

    def inner(i):
        return lockstep.together([lambda j=j: (i, j) for j in range(3)])

    assert lockstep.together([lambda i=i: inner(i) for i in range(3)]) == [[(i, j) for j in range(3)] for i in range(3)]

    def boom():
        raise ValueError("one callable fails")

    def fine():
        ended.append(1)
        return 1

    with pytest.raises(ValueError, match="one callable fails"):
        lockstep.together([fine, boom, fine])
    assert ended == [1, 1]


def test_tasks_take_turns_in_the_callers_thread():
    # greenlets, not threads: no operating-system hand-off per request, and the caller's thread state
    import threading

    caller = threading.get_ident()
    before = {t.ident for t in threading.enumerate()}

    def seen():   # this thread, and whether any thread exists now that did not before
        return threading.get_ident(), bool({t.ident for t in threading.enumerate()} - before)

    def inner(i):
        return lockstep.together([seen, seen])

    observed = [pair for group in lockstep.together([lambda i=i: inner(i) for i in range(3)]) for pair in group]
    assert observed == [(caller, False)] * 6
    assert not lockstep.inside()
