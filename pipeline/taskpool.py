"""Stage tasks computed side by side in forked worker processes (docs/architecture.md, "The build").

A stage task is a pure function of its inputs (``stages.Task.compute``
returns a JSON document), so where it runs cannot change what it returns:
the build computes the tasks that do not wait for one another in up to
``workers`` processes at once (:func:`prefetch`), and then makes the pack by
its one serial loop, which takes a prefetched document where there is one
and computes the rest itself. A task that fails in a worker (a ``FitError``,
or a worker killed for memory) is therefore simply computed again by that
loop, in the serial order, so the build raises exactly the error a serial
build raises. Each stage fits with one BLAS thread (threadpoolctl), in a
worker as in the build's own process, so the numbers are the same bits.

Workers are forked (POSIX ``fork``): a task's closure and the validated
tables it reads are inherited, nothing is pickled on the way in; the
document comes back through a pipe.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Callable


#: Upper bound on :func:`default_workers` set by :func:`limited` (``None``: the cores).
LIMIT: int | None = None
#: Whether workers can be forked (POSIX); without, every pool is the serial loop.
CAN_FORK = "fork" in multiprocessing.get_all_start_methods()


def usable(workers: int) -> int:
    """``workers``, or 1 where no worker can be forked."""
    return max(1, int(workers)) if CAN_FORK else 1


def default_workers() -> int:
    """The cores this process may run on, at most :data:`LIMIT` (1 without POSIX ``fork``: serial)."""
    if not CAN_FORK:
        return 1
    try:
        cores = max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # no affinity call on this platform
        cores = max(1, os.cpu_count() or 1)
    return cores if LIMIT is None else max(1, min(cores, LIMIT))


@contextmanager
def limited(workers: int):
    """Within: :func:`default_workers` is at most ``workers`` (a build with ``workers=1`` is serial
    throughout, the stages' own pools included; forked workers inherit the bound)."""
    global LIMIT
    saved, LIMIT = LIMIT, max(1, int(workers))
    try:
        yield
    finally:
        LIMIT = saved


@dataclass
class Job:
    """One task started in a worker: its key, process and the read end of its pipe."""

    key: tuple
    process: object
    reader: object


#: Computing slots shared by a pool and the pools its workers open (inherited through
#: fork), so that at most ``workers`` processes compute at once however pools nest: the
#: build's workers and the sweeps' cross-validation workers inside one of them made 3-4
#: busy processes on 2 cores, whose switching cost 10-15 % more CPU (measured).
_SLOTS = None
#: Whether this process is a worker holding a slot.
_HOLDING = False
#: Longest wait (s) of a worker for its slot back after its own workers (a slot of a
#: worker that was killed is lost; the worker then computes without one).
SLOT_WAIT_S = 60.0


#: How often (s) a worker looks whether the process that forked it is still there.
ORPHAN_POLL_S = 0.1


def _end_when_orphaned(parent_pid: int) -> None:
    """In a worker: exit at once once the process that forked it is gone.

    A build killed outright (SIGKILL, or SIGTERM's default action) runs no
    cleanup, so its workers would go on computing for no one, holding the
    pipes of its standard output (a caller waiting for their end would wait
    with them) or waiting forever for a computing slot the dead build held.
    Nothing a worker does is kept (documents reach the cache only through the
    build's serial loop), so ending it loses nothing.
    """
    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(ORPHAN_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="coefpack-orphan-watch", daemon=True).start()


def _work(compute: Callable[[], dict], writer, parent_pid: int) -> None:
    """In the worker: with a slot, compute; send ``(doc, seconds)`` or ``None`` when the task raised."""
    global _HOLDING
    _end_when_orphaned(parent_pid)
    _SLOTS.acquire()
    _HOLDING = True
    start = time.perf_counter()
    try:
        message = (compute(), time.perf_counter() - start)
    except BaseException:  # the serial loop computes it again and raises the real error
        message = None
    finally:
        if _HOLDING:  # not when its nested pool lent the slot and could not get it back (close)
            _SLOTS.release()  # before sending: a reader may wait for a slot to read the pipe
        _HOLDING = False
    try:
        writer.send(message)
    finally:
        writer.close()


class TaskPool:
    """At most ``workers`` tasks at a time, each in its own forked process.

    ``submit(key, compute)`` starts a task (or queues it while every worker
    is busy); ``collect()`` waits until one or more tasks end and returns
    ``[(key, doc, seconds) or (key, None, None) for a failed one]``.
    ``close()`` ends any worker still running (used when the build stops).
    """

    def __init__(self, workers: int):
        self.workers = max(1, int(workers))
        self.context = multiprocessing.get_context("fork")
        self.queued: list[tuple[tuple, Callable]] = []
        self.running: list[Job] = []
        self.owner = self.lent = False

    @property
    def busy(self) -> bool:
        return bool(self.running or self.queued)

    def submit(self, key: tuple, compute: Callable[[], dict]) -> None:
        global _SLOTS
        if _SLOTS is None:  # the outermost pool: its workers and theirs share these slots
            _SLOTS, self.owner = self.context.Semaphore(self.workers), True
        if _HOLDING and not self.lent:  # a worker waiting for its own workers computes nothing
            _SLOTS.release()
            self.lent = True
        self.queued.append((key, compute))
        self._start()

    def _start(self) -> None:
        while self.queued and len(self.running) < self.workers:
            key, compute = self.queued.pop(0)
            reader, writer = self.context.Pipe(duplex=False)
            process = self.context.Process(target=_work, args=(compute, writer, os.getpid()), daemon=False)
            process.start()
            writer.close()  # the worker holds the only write end: EOF when it dies
            self.running.append(Job(key, process, reader))

    def collect(self) -> list[tuple]:
        ready = wait([job.reader for job in self.running])
        done = []
        for job in [j for j in self.running if j.reader in ready]:
            try:
                message = job.reader.recv()
            except Exception:  # killed (out of memory, a signal), or unreadable: the serial loop computes it
                message = None
            job.reader.close()
            job.process.join()
            self.running.remove(job)
            done.append((job.key, *(message if message is not None else (None, None))))
        self._start()
        return done

    def close(self) -> None:
        global _SLOTS, _HOLDING
        self.queued.clear()
        for job in self.running:
            job.process.terminate()
            job.process.join()
            job.reader.close()
        self.running.clear()
        if self.lent:  # this worker computes again: its slot back (held only if it came back in time)
            _HOLDING = _SLOTS.acquire(timeout=SLOT_WAIT_S)
            self.lent = False
        if self.owner:
            _SLOTS, self.owner = None, False


def run_all(jobs, workers: int) -> list:
    """The results of ``jobs``, ``(rank, compute)`` pairs, in their order; computed in up to ``workers``
    forked processes, the lowest ranks started first (the dearest work, so that the cheap jobs fill in
    behind it), ties in the jobs' order.

    A job whose worker failed (it raised, or was killed) is computed again in this process, so its
    exception is raised here as a serial loop would raise it; ``compute`` must not return ``None``.
    With one worker, or none that can be forked, a plain loop.
    """
    workers = usable(workers)
    done: dict = {}
    if workers > 1 and len(jobs) > 1:
        pool = TaskPool(workers)
        try:
            for i in sorted(range(len(jobs)), key=lambda i: jobs[i][0]):
                pool.submit((i,), jobs[i][1])
            while pool.busy:
                done.update({key[0]: got for key, got, _ in pool.collect() if got is not None})
        finally:
            pool.close()
    return [done[i] if i in done else compute() for i, (_, compute) in enumerate(jobs)]
