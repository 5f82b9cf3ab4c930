"""Local solves of one condition run side by side, their model calls evaluated as one (issue 19 item 6).

A call of the force model costs about the same for 56 rows as for 14 (at the
VPP's shapes the cost is numpy's and the readers' per-call overhead, not
arithmetic: bench/bench_vpp.py's ``evaluation_ms``). A multistart's local
solves are independent, so they can share calls: each solve runs in its own
thread, and whenever **every** running solve waits for an evaluation, the
rows of all of them are stacked into one call of the force model and the
results handed back. The threads never run model code themselves and never
run at the same time as the call, so the GIL serializes nothing useful.

Each solve sees exactly the numbers it would see alone: every row of the
force model depends on that row only (the convex-hull margin is summed column
by column for this, :meth:`coefpack.vpp.models.Halfspaces.inside`;
tests/test_vpp_lockstep.py checks the records bit for bit), and which rows
share a call is fixed by the solves themselves (one request from every
running solve), never by thread timing. So a polar is byte-identical with or
without side-by-side solves, on any executor.
"""

from __future__ import annotations

import threading

import numpy as np


def side_by_side(problem, solves) -> list:
    """``[solve(twin) for solve in solves]``, each on its own twin of ``problem``, evaluated together.

    Parameters
    ----------
    problem : coefpack.vpp.solve.Problem
        The condition; each solve gets a :meth:`~coefpack.vpp.solve.Problem.twin`
        whose evaluations go through one shared call per round. The twins'
        evaluation counts and cached evaluations are added to ``problem``'s.
    solves : sequence of callables
        ``solve(twin) -> result``, e.g. one local solve from one start.

    Returns
    -------
    list
        The results in the order of ``solves``. An exception of a solve is
        raised here after every solve has ended.
    """
    solves = list(solves)
    if len(solves) <= 1:
        return [s(problem) for s in solves]
    cv = threading.Condition()
    pending, answers = {}, {}
    results, errors = [None] * len(solves), [None] * len(solves)
    running = [len(solves)]

    def ask(i, rows):
        with cv:
            pending[i] = rows
            cv.notify_all()
            cv.wait_for(lambda: i in answers)
            answer = answers.pop(i)
        if isinstance(answer, BaseException):
            raise answer
        return answer

    def work(i, solve, twin):
        try:
            results[i] = solve(twin)
        except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
            errors[i] = exc
        finally:
            with cv:
                running[0] -= 1
                cv.notify_all()

    twins = [problem.twin(lambda rows, i=i: ask(i, rows)) for i in range(len(solves))]
    threads = [threading.Thread(target=work, args=(i, s, t), daemon=True) for i, (s, t) in enumerate(zip(solves, twins))]
    for t in threads:
        t.start()
    while True:
        with cv:
            cv.wait_for(lambda: len(pending) == running[0])
            if not pending:
                break
            batch = sorted(pending.items())
            pending.clear()
        _answer(problem, batch, answers, cv)
    for t in threads:
        t.join()
    for twin in twins:
        problem.absorb(twin)
    for exc in errors:
        if exc is not None:
            raise exc
    return results


def _answer(problem, batch, answers, cv) -> None:
    """Evaluate the rows of every waiting solve in one call and hand each its share."""
    try:
        vectors = problem.vectors(np.vstack([rows for _, rows in batch]))
        out, start = {}, 0
        for i, rows in batch:
            stop = start + rows.shape[0]
            out[i] = tuple(v[start:stop] for v in vectors)
            start = stop
    except Exception as exc:  # noqa: BLE001 - each waiting solve raises it, as it would alone
        out = {i: exc for i, _ in batch}
    with cv:
        answers.update(out)
        cv.notify_all()
