"""Local solves run side by side, their force-model calls stacked into one (issue 19 item 6).

A call of the force model costs about the same for 112 rows as for 14: at the
VPP's shapes its cost is numpy's and the readers' per-call overhead, not
arithmetic (docs/vpp.md, "Side by side"). A multistart's local
solves are independent, and so are the chains of a polar (one per sail set,
mode and tack), so they can share calls. :func:`together` runs callables as
tasks (greenlets, https://greenlet.readthedocs.io: SciPy's optimizers call
back into Python, so a local solve can only wait for its rows mid-call on a
stack of its own); a local solve in a task evaluates through a :func:`shared`
twin of its problem, which posts its rows and switches back to the scheduler.
Once **every** task waits or has ended, the scheduler (in the caller of the
outermost :func:`together`) stacks the rows of all of them into one
force-model call per tack (sail set and wind speed per row) and hands each its
share. The tasks take turns in one thread, as the threads of the version
before did under the GIL, but a switch is a function call, not an
operating-system wake-up (the bench polar took 6.5 s with threads and 5.1 s
with tasks, docs/benchmarks.md); the process pool of :mod:`coefpack.vpp.polar`
spreads the work over cores.

Every solve sees exactly the numbers it would see alone: each row of the
force model depends on that row only (the convex-hull margin is summed column
by column for this, :meth:`coefpack.vpp.models.Halfspaces.inside`), so the
records are the same bit for bit whichever rows share a call, every field but
``evaluations`` (tests/test_vpp_lockstep.py: side by side, each solve starts
with its own evaluation cache, where solves one after the other share one).
"""

from __future__ import annotations

from collections import deque

import greenlet
import numpy as np

from . import physics
from .boat import state_dict


class _Task(greenlet.greenlet):
    """A callable of :func:`together`, run as a greenlet of one scheduler; ``tag`` orders its requests."""

    def __init__(self, run, scheduler, tag):
        super().__init__(run, parent=scheduler.hub)
        self.scheduler, self.tag = scheduler, tag


def _task():
    """The :class:`_Task` running now, or None outside :func:`together`."""
    current = greenlet.getcurrent()
    return current if isinstance(current, _Task) else None


class _Scheduler:
    """Runs the tasks in turn until each waits for its rows or ends, then answers all of them at once.

    The tasks' parent is the greenlet that called :func:`together` first (the hub): a task
    that asks, or ends, switches back to it.
    """

    def __init__(self):
        self.hub = greenlet.getcurrent()
        self.runnable: deque = deque()   # (task, the arguments of its next switch)
        self.pending: dict = {}     # tag -> (problem, rows, task)

    def ask(self, tag, problem, rows):
        """Post ``rows`` of ``problem`` and wait for their vectors (called from a task)."""
        self.pending[tag] = (problem, rows, greenlet.getcurrent())
        out = self.hub.switch()
        if isinstance(out, BaseException):
            raise out
        return out

    def spawn(self, tag, fns, *, nested: bool) -> list:
        """Run ``fns`` as tasks; a nested caller (itself a task) waits until the last of them ends."""
        results, errors, left = [None] * len(fns), [None] * len(fns), [len(fns)]
        parent = greenlet.getcurrent() if nested else None

        def work(i, fn):
            try:
                results[i] = fn()
            except Exception as exc:  # noqa: BLE001 - re-raised in the caller (KeyboardInterrupt goes on up)
                errors[i] = exc
            left[0] -= 1
            if not left[0] and parent is not None:
                self.runnable.append((parent, (None,)))

        self.runnable += [(_Task(lambda i=i, fn=fn: work(i, fn), self, tag + (i,)), ())
                          for i, fn in enumerate(fns)]
        if nested:
            self.hub.switch()          # resumed by the last child
        else:
            self.coordinate()
        for exc in errors:
            if exc is not None:
                raise exc
        return results

    def coordinate(self) -> None:
        """Answer rounds of requests until no task runs: every runnable task runs until it waits
        or ends, then one :func:`_answer` serves all the waiting ones, in the order of their tags."""
        while self.runnable or self.pending:
            while self.runnable:
                task, value = self.runnable.popleft()
                task.switch(*value)     # () starts a task; (vectors,) resumes one
            if self.pending:
                batch = [self.pending[k] for k in sorted(self.pending)]
                self.pending.clear()
                self.runnable += [(task, (value,)) for task, value in _answer(batch)]


def _answer(batch) -> list:
    """One force-model call per (models, tack) for the rows of every waiting solve (sail set and TWS
    per row); ``[(task, vectors or the exception)]``."""
    groups: dict = {}
    for item in batch:
        p = item[0]
        groups.setdefault((id(p.models), id(p.boat), p.side, p.analytic), []).append(item)
    answers = []
    for items in groups.values():
        try:
            x = state_dict(np.concatenate([p.state_matrix(rows) for p, rows, _ in items], axis=1))
            tws = np.concatenate([np.full(rows.shape[0], p.tws_mps) for p, rows, _ in items])
            sets = [p.cond.sail_set for p, rows, _ in items for _ in range(rows.shape[0])]
            p0 = items[0][0]
            if p0.analytic:
                x = physics.seeded(x)
            out = physics.evaluate(p0.models, p0.boat, sets, tws, p0.side, x, extrapolate=True)
            vectors = p0.stacked_vectors([p for p, _, _ in items], [rows.shape[0] for _, rows, _ in items], out, x)
        except Exception as exc:  # noqa: BLE001 - each waiting solve raises it, as it would alone
            vectors = [exc] * len(items)
        answers += [(task, vec) for (_, _, task), vec in zip(items, vectors)]
    return answers


def together(fns) -> list:
    """``[fn() for fn in fns]``, run side by side as tasks whose :func:`shared` problems share model calls.

    Called inside such a task, the new tasks join its scheduler (nested
    multistarts inside chains). A single callable runs in the caller.
    Exceptions of the callables are raised after all of them have ended.
    """
    fns = list(fns)
    if len(fns) <= 1:
        return [fn() for fn in fns]
    task = _task()
    if task is None:
        return _Scheduler().spawn((), fns, nested=False)
    return task.scheduler.spawn(task.tag, fns, nested=True)


def inside() -> bool:
    """Whether the caller runs in one of :func:`together`'s tasks."""
    return _task() is not None


def shared(problem):
    """In a task of :func:`together`, a twin of ``problem`` whose model calls are stacked with the
    other tasks' (:meth:`coefpack.vpp.solve.Problem.twin`); elsewhere ``problem`` itself."""
    task = _task()
    if task is None:
        return problem
    sched, tag = task.scheduler, task.tag
    twin = problem.twin()
    twin.evaluator = lambda rows: sched.ask(tag, twin, rows)
    return twin
