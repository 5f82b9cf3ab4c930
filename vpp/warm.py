"""Warm starts along TWA and TWS: a polar's conditions solved in chains of neighbours.

Neighbouring conditions of one sail set and mode have nearby optima, so each
point of a chain starts its local solve from the previous point's feasible
optimum and then runs only a short Sobol multistart
(:func:`coefpack.vpp.solve.solve`, ``warm_start``); a point after an
infeasible one runs the whole multistart. Chains hold a fixed number of wind
speeds (:data:`WARM_CHAIN_TWS`), never a number that depends on the workers,
so a polar is the same on any executor.
"""

from __future__ import annotations

from . import lockstep
from .solve import quiet, solve


#: TWS values per warm-start chain: a chain starts with a full multistart, so the polar's points do
#: not depend on the number of workers, and several chains keep the workers busy.
WARM_CHAIN_TWS = 2


def warm_chains(conditions) -> list[list[int]]:
    """Indices of ``conditions`` in warm-start chains: one sail set, mode, objective and tack per chain,
    ordered by TWS and then TWA back and forth (each point next to its neighbour along TWA or TWS),
    :data:`WARM_CHAIN_TWS` wind speeds per chain."""
    groups: dict = {}
    for i, c in enumerate(conditions):
        key = (c.sail_set, c.mode, c.twa_deg is None, c.direction, c.side)
        groups.setdefault(key, []).append(i)
    chains = []
    for idx in groups.values():
        speeds = sorted({conditions[i].tws_kts for i in idx})
        for k in range(0, len(speeds), WARM_CHAIN_TWS):
            chain = []
            for j, tws in enumerate(speeds[k:k + WARM_CHAIN_TWS]):
                row = sorted((i for i in idx if conditions[i].tws_kts == tws),
                             key=lambda i: conditions[i].twa_deg or 0.0, reverse=bool(j % 2))
                chain += row
            chains.append(chain)
    return chains


def chain_blocks(conditions, chains) -> list[list[int]]:
    """Indices of ``chains`` grouped by the wind speeds they hold: the chains of one block (every sail
    set, mode and tack at those speeds) are solved side by side (:func:`solve_chains`)."""
    blocks: dict = {}
    for k, ch in enumerate(chains):
        blocks.setdefault(tuple(sorted({conditions[i].tws_kts for i in ch})), []).append(k)
    return [blocks[key] for key in sorted(blocks)]


def spread_blocks(blocks, tasks: int) -> list[list[int]]:
    """``blocks`` merged round-robin into at most ``tasks`` groups (one per worker): chains solved side by
    side share more model calls, and the records do not depend on how they are grouped."""
    tasks = max(1, min(int(tasks), len(blocks)))
    return [[k for b in blocks[t::tasks] for k in b] for t in range(tasks)]


def solve_chain(args):
    """Solve a chain in order, each point warm-started from the previous one when that was feasible."""
    models, boat, conds, starts, seed, method, speedups, batched = args
    out, warm = [], None
    for cond in conds:
        rec = solve(models, boat, cond, starts=starts, seed=seed, method=method, warm_start=warm,
                    speedups=speedups, batched=batched)
        warm = rec if rec["feasible"] else None
        out.append(rec)
    return out


def solve_chains(args):
    """:func:`solve_chain` of several chains (``args[2]`` a list of them), side by side when ``batched``
    (:func:`coefpack.vpp.lockstep.together`): the same records, fewer model calls."""
    models, boat, chains, *rest = args
    fns = [lambda conds=conds: solve_chain((models, boat, conds, *rest)) for conds in chains]
    if not rest[-1]:
        return [fn() for fn in fns]
    with quiet():   # here, in the caller that starts the tasks: the warning filters are global
        return lockstep.together(fns)


def unchain(chains, records_per_chain) -> list[dict]:
    """The records of :func:`solve_chain` over ``chains`` back in the order of the conditions."""
    out = [None] * sum(len(ch) for ch in chains)
    for ch, recs in zip(chains, records_per_chain):
        for i, r in zip(ch, recs):
            out[i] = r
    return out
