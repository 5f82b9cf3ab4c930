"""Local solves run side by side, their force-model calls stacked into one (issue 19 item 6).

A call of the force model costs about the same for 112 rows as for 14: at the
VPP's shapes its cost is numpy's and the readers' per-call overhead, not
arithmetic (docs/vpp.md, "Side by side"). A multistart's local
solves are independent, and so are the chains of a polar (one per sail set,
mode and tack), so they can share calls. :func:`together` runs callables in
threads; a local solve in such a thread evaluates through a :func:`shared`
twin of its problem, which posts its rows and waits. Whenever **every**
running thread waits, the coordinating thread (the one that called
:func:`together` first) stacks the rows of all of them into one force-model call per tack (sail set
and wind speed per row) and hands each its share. Threads never run
model code at the same time, so the GIL serializes nothing that could run in
parallel; the process pool of :mod:`coefpack.vpp.polar` still spreads the
work over cores.

Every solve sees exactly the numbers it would see alone: each row of the
force model depends on that row only (the convex-hull margin is summed column
by column for this, :meth:`coefpack.vpp.models.Halfspaces.inside`), so the
records are the same bit for bit whichever rows share a call, every field but
``evaluations`` (tests/test_vpp_lockstep.py: side by side, each solve starts
with its own evaluation cache, where solves one after the other share one).
"""

from __future__ import annotations

import threading

import numpy as np

from . import physics
from .boat import state_dict

_here = threading.local()   # .scheduler, .tag of a thread run by together()


class _Scheduler:
    """Counts the threads that may ask for evaluations and answers them when all of them wait."""

    def __init__(self):
        self.lock = threading.Lock()
        self.ready = threading.Event()
        self.pending: dict = {}
        self.running = 0

    def _check(self) -> None:       # under self.lock
        if len(self.pending) == self.running:
            self.ready.set()

    def ask(self, tag, problem, rows):
        """Post ``rows`` of ``problem`` and wait for their vectors (called from a worker thread)."""
        # A plain lock as a one-shot signal: cheaper than an Event, which is a Condition and a lock.
        box, done = [None], threading.Lock()
        done.acquire()
        with self.lock:
            self.pending[tag] = (problem, rows, box, done)
            self._check()
        done.acquire()
        if isinstance(box[0], BaseException):
            raise box[0]
        return box[0]

    def spawn(self, tag, fns, *, nested: bool) -> list:
        """Run ``fns`` in threads; a nested caller lends them its own slot while it waits."""
        results, errors, left = [None] * len(fns), [None] * len(fns), [len(fns)]

        def work(i, fn):
            _here.scheduler, _here.tag = self, tag + (i,)
            try:
                results[i] = fn()
            except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
                errors[i] = exc
            finally:
                with self.lock:
                    left[0] -= 1
                    if left[0] or not nested:   # the last one hands the slot back to its waiting parent
                        self.running -= 1
                    self._check()

        with self.lock:
            self.running += len(fns) - (1 if nested else 0)
        threads = [threading.Thread(target=work, args=(i, fn), daemon=True) for i, fn in enumerate(fns)]
        for t in threads:
            t.start()
        if not nested:
            self.coordinate()
        for t in threads:
            t.join()
        for exc in errors:
            if exc is not None:
                raise exc
        return results

    def coordinate(self) -> None:
        """Answer rounds of requests until no thread runs."""
        while True:
            self.ready.wait()
            with self.lock:
                self.ready.clear()
                if len(self.pending) != self.running:
                    continue
                if not self.pending:
                    return
                batch = [self.pending[k] for k in sorted(self.pending)]
                self.pending.clear()
            _answer(batch)


def _answer(batch) -> None:
    """One force-model call per (models, tack) for the rows of every waiting solve (sail set and TWS per row)."""
    groups: dict = {}
    for item in batch:
        p = item[0]
        groups.setdefault((id(p.models), id(p.boat), p.side), []).append(item)
    for items in groups.values():
        try:
            x = state_dict(np.concatenate([p.state_matrix(rows) for p, rows, *_ in items], axis=1))
            tws = np.concatenate([np.full(rows.shape[0], p.tws_mps) for p, rows, *_ in items])
            sets = [p.cond.sail_set for p, rows, *_ in items for _ in range(rows.shape[0])]
            p0 = items[0][0]
            out = physics.evaluate(p0.models, p0.boat, sets, tws, p0.side, x, extrapolate=True)
            vectors = p0.stacked_vectors([p for p, *_ in items], [rows.shape[0] for _, rows, *_ in items], out, x)
            for (_, _, box, _), vec in zip(items, vectors):
                box[0] = vec
        except Exception as exc:  # noqa: BLE001 - each waiting solve raises it, as it would alone
            for _, _, box, _ in items:
                box[0] = exc
        for *_, done in items:
            done.release()


def together(fns) -> list:
    """``[fn() for fn in fns]``, run side by side in threads whose :func:`shared` problems share model calls.

    Called inside such a thread, the new threads join its scheduler (nested
    multistarts inside chains). A single callable runs in the calling thread.
    Exceptions of the callables are raised after all of them have ended.
    """
    fns = list(fns)
    if len(fns) <= 1:
        return [fn() for fn in fns]
    sched = getattr(_here, "scheduler", None)
    if sched is None:
        return _Scheduler().spawn((), fns, nested=False)
    return sched.spawn(_here.tag, fns, nested=True)


def inside() -> bool:
    """Whether the calling thread is one of :func:`together`'s."""
    return getattr(_here, "scheduler", None) is not None


def shared(problem):
    """In a thread of :func:`together`, a twin of ``problem`` whose model calls are stacked with the
    other threads' (:meth:`coefpack.vpp.solve.Problem.twin`); elsewhere ``problem`` itself."""
    sched = getattr(_here, "scheduler", None)
    if sched is None:
        return problem
    tag = _here.tag
    twin = problem.twin()
    twin.evaluator = lambda rows: sched.ask(tag, twin, rows)
    return twin
