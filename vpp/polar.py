"""Polars and VMG over many conditions, in parallel through a ``concurrent.futures`` Executor.

Every condition is an independent optimization (:func:`coefpack.vpp.solve.solve`),
so the points are mapped over an Executor: a ``ProcessPoolExecutor`` over the
machine's cores by default, or whatever the caller hands in (a Dask
``Client(address).get_executor()`` from the CLI's ``--scheduler``). Results
come back in the order of the conditions, so the polar does not depend on the
executor or the number of workers.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import Executor, ProcessPoolExecutor

import numpy as np

from . import physics
from .boat import Boat
from .errors import RangeError
from .models import Models
from .solve import MODES, Condition, kts_to_mps, solve
from .warm import chain_blocks, solve_chains, spread_blocks, unchain, warm_chains


def speed_conditions(boat: Boat, tws_kts, twa_deg) -> list[Condition]:
    """Boat-speed conditions: every TWS x TWA with every sail set whose ``twa_deg`` range holds it,
    in every sailing mode (:data:`coefpack.vpp.solve.MODES`)."""
    out = []
    for tws in tws_kts:
        for twa in twa_deg:
            sets = [n for n, (lo, hi) in sorted(boat.sails.items()) if lo <= twa <= hi]
            if not sets:
                raise RangeError(f"TWA {twa:g} deg: no sail set of {boat.path} covers it "
                                 f"([sails.*] twa_deg: {boat.sails})")
            out += [Condition(float(tws), s, twa_deg=float(twa), mode=m) for s in sets for m in MODES]
    return out


def vmg_conditions(boat: Boat, tws_kts) -> list[Condition]:
    """Upwind and downwind VMG conditions per TWS (eq. 25, TWA free within ``[vmg]``): every sail
    set over the part of the VMG range its ``twa_deg`` range covers, in every sailing mode."""
    out = []
    for tws in tws_kts:
        for direction, (lo, hi) in ((1, boat.vmg_upwind_twa_deg), (-1, boat.vmg_downwind_twa_deg)):
            for name, (s_lo, s_hi) in sorted(boat.sails.items()):
                rng = (max(lo, s_lo), min(hi, s_hi))
                if rng[0] <= rng[1]:
                    out += [Condition(float(tws), name, twa_range_deg=rng, direction=direction, mode=m)
                            for m in MODES]
    return out


def check_tws(models: Models, boat: Boat, tws_kts) -> None:
    """Refuse wind speeds the pack's validity ranges cannot serve (:class:`RangeError`).

    Light air: at the lowest boat speed every foil model covers (``u_lo``, the
    foils are always wet), the best sail drive over every TWA, with the sails
    at full power, upright and without leeway, must exceed the least drag the
    four foils can have anywhere in their validity box. Otherwise no
    equilibrium inside the pack's ranges exists and any number would be an
    extrapolation. (A necessary condition: a TWS that passes can still give
    infeasible points, which then say so.)
    """
    u_lo = max(boat.bounds["u_mps"][0], models.daggerboard.ranges["u_mps"][0], models.rudder.ranges["u_mps"][0])
    drag = 0.0
    for m in (models.daggerboard, models.rudder):
        r = m.ranges
        grid = np.meshgrid(*(np.linspace(*r[k], 5) for k in ("leeway_deg", "pitch_deg", "fly_mm")), indexing="ij")
        _, d, _ = m.forces(np.full(grid[0].size, u_lo), *(g.ravel() for g in grid), extrapolate=True)
        drag += 2.0 * float(np.min(d))
    for tws in np.atleast_1d(np.asarray(tws_kts, float)):
        if not (math.isfinite(tws) and tws > 0):
            raise RangeError(f"TWS {tws:g} kts: true wind speeds must be positive")
        best, best_set = -math.inf, None
        for name in boat.sails:
            sail = models.sail(name)
            twa = np.radians(np.arange(1.0, 180.0, 1.0))
            w = float(kts_to_mps(tws)) * physics.wind_profile_factor(boat, physics.sail_height(boat, models, name))
            ax, ay = -w * np.cos(twa) - u_lo, w * np.sin(twa)   # apparent wind, starboard tack, upright
            awa, aws = np.degrees(np.arctan2(ay, -ax)), np.hypot(ax, ay)
            lo, hi = sail.ranges["awa_deg"]
            ok = (awa >= lo) & (awa <= hi)
            if not ok.any():
                continue
            f, _ = sail.wrench(awa[ok], aws[ok], np.ones(ok.sum()), np.zeros(ok.sum()))
            if float(np.max(f[:, 0])) > best:
                best, best_set = float(np.max(f[:, 0])), name
        if best < drag:
            raise RangeError(
                f"TWS {tws:g} kts is below what the pack can serve: the best sail drive "
                f"({max(best, 0.0):.0f} N{', ' + best_set if best_set else ''}) at the lowest boat speed the foil "
                f"models cover ({u_lo:g} m/s, {models.daggerboard.name} and {models.rudder.name} u_mps) is less "
                f"than the least drag of the four foils there ({drag:.0f} N)")


def _solve_task(args):
    models, boat, cond, starts, seed, method, speedups, batched = args
    return solve(models, boat, cond, starts=starts, seed=seed, method=method, speedups=speedups, batched=batched)


def run_conditions(models: Models, boat: Boat, conditions, *, executor: Executor | None = None,
                   workers: int | None = None, starts: int | None = None, seed: int | None = None,
                   method: str | None = None, warm_start: bool = True, speedups: bool = True,
                   batched: bool = True) -> list[dict]:
    """Solve every condition; records in the order of ``conditions``.

    ``executor`` (any ``concurrent.futures.Executor``) is used as given and
    not shut down; without it a ``ProcessPoolExecutor(workers)`` is made
    (``workers=1`` solves in this process). ``warm_start`` solves
    :func:`warm_chains` (each point from its neighbour's optimum, see
    :func:`coefpack.vpp.solve.solve`); ``False`` solves every condition from
    the full multistart alone. ``speedups`` ends local solves that stay infeasible
    without progress (see :func:`~coefpack.vpp.solve.solve`);
    ``warm_start=False, speedups=False`` is the solver before issue 19.
    ``batched`` solves the chains of one block of wind speeds (:func:`~coefpack.vpp.warm.chain_blocks`;
    without ``executor``, the blocks of one worker, :func:`~coefpack.vpp.warm.spread_blocks`)
    and the starts of each condition side by side, their model calls stacked
    (:mod:`coefpack.vpp.lockstep`): the same records bit for bit (but their
    ``evaluations`` counts), in fewer calls.
    """
    conditions = list(conditions)
    if warm_start:
        chains = warm_chains(conditions)
        blocks = chain_blocks(conditions, chains)
        if batched and executor is None:  # one task per worker: its chains side by side
            blocks = spread_blocks(blocks, workers or os.cpu_count() or 1)
        tasks = [(models, boat, [[conditions[i] for i in chains[k]] for k in block], starts, seed, method,
                  speedups, batched) for block in blocks]
        done = map_tasks(solve_chains, tasks, executor=executor, workers=workers)
        return unchain([chains[k] for block in blocks for k in block], [r for block in done for r in block])
    tasks = [(models, boat, c, starts, seed, method, speedups, batched) for c in conditions]
    return map_tasks(_solve_task, tasks, executor=executor, workers=workers)


def map_tasks(fn, tasks: list, *, executor: Executor | None = None, workers: int | None = None) -> list:
    """``[fn(t) for t in tasks]`` on ``executor`` (used as given, not shut down), else on a
    ``ProcessPoolExecutor(workers)`` made here (``workers=1`` or one task: in this process)."""
    if executor is not None:
        return list(executor.map(fn, tasks))
    workers = workers or os.cpu_count() or 1
    if workers <= 1 or len(tasks) <= 1:
        return [fn(t) for t in tasks]
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks))) as pool:
        # one task at a time: light-air points cost several times more than others
        return list(pool.map(fn, tasks))


def best_per_condition(records: list[dict]) -> list[dict]:
    """One record per (TWS, TWA, objective, direction): the fastest feasible sail set and mode.

    Keys keep their first-seen order; an infeasible record is kept only when no
    sail set gave a feasible one.
    """
    out: dict = {}
    for r in records:
        key = (r["tws_kts"], r["twa_deg"] if r["objective"] == "speed" else None, r["objective"], r["direction"])
        # Any feasible point is an equilibrium: the fastest wins, whether or not its local solve converged.
        score = (r["feasible"], r["u_mps"] if r["objective"] == "speed" else r["direction"] * r["vmg_mps"], r["converged"])
        if key not in out or score > out[key][0]:
            out[key] = (score, r)
    return [r for _, r in out.values()]


def polar(models: Models, boat: Boat, tws_kts, twa_deg=(), *, vmg: bool = False, **kw) -> list[dict]:
    """The boat-speed polar over ``tws_kts x twa_deg`` and, with ``vmg``, the VMG optima per TWS.

    Checks the wind speeds first (:func:`check_tws`). Keyword arguments go to
    :func:`run_conditions`. Returns one record per condition (speed records
    first, TWS-major), each with ``objective`` ``"speed"`` or ``"vmg"``.
    """
    tws_kts = [float(t) for t in tws_kts]
    check_tws(models, boat, tws_kts)
    conds = speed_conditions(boat, tws_kts, twa_deg) if len(twa_deg) else []
    if vmg:
        conds += vmg_conditions(boat, tws_kts)
    if not conds:
        raise RangeError("nothing to compute: give true wind angles or ask for VMG")
    return best_per_condition(run_conditions(models, boat, conds, **kw))


__all__ = ["speed_conditions", "vmg_conditions", "check_tws", "run_conditions", "map_tasks", "best_per_condition",
           "polar"]
