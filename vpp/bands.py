"""Polar bands: the standard deviation of boat speed and VMG from the pack's uncertainty (issue 14 item 2).

Two methods, which check each other (docs/uncertainty.md):

* **linearized** (:func:`linear_bands`): for every polar point and VMG
  optimum, the optimum is re-solved with one model moved by one standard
  deviation either way along each direction of its stored covariance
  (:mod:`coefpack.pipeline.pack.sample`), warm-started from the nominal
  optimum; with ``d_k`` half the difference of the two along unit direction
  ``k`` of ``z`` (``theta = theta_hat + G z``),
  ``var = sum_k d_k**2`` (first order, Var ``z_k`` = 1). At a speed point,
  for the aero curves and the hull surface only the directions that move
  their values at the point's AWA (at the wet hulls' speed and buoyancy)
  are taken (:func:`~coefpack.pipeline.pack.sample.local_directions`): by
  the envelope theorem the optimal objective moves,
  to first order, only with the models' values at the optimum (Milgrom & Segal,
  "Envelope theorems for arbitrary choice sets", Econometrica 70, 2002,
  Theorem 1). The variance splits into the share of each model family
  (``foils``, ``sails``, ``hull``): which data limit the answer;
* **Monte Carlo** (:func:`monte_carlo_bands`): ``samples`` packs drawn from
  the covariances (seeded), each point re-solved the same way; the
  sample standard deviation, whose own sampling error is
  ``SD / sqrt(2 (K - 1))``.

Both re-solve the point's own condition (its sail set and sailing mode) from
the nominal optimum; a band says how far *that* optimum moves, not whether
another sail set would win. Re-solves run on the executor the polar used
(a ``ProcessPoolExecutor`` or a Dask cluster's), each task one model variant
over its points. The linearized method takes central differences, which
remove the second-order term a one-sided step of one SD would leave.
"""

from __future__ import annotations

import math
from concurrent.futures import Executor

import numpy as np

from coefpack.pipeline.pack.sample import perturbed_pack, sample_packs, uncertain_models

from .boat import Boat
from .errors import ModelNeededError
from .models import models_from_pack
from .polar import map_tasks, vmg_conditions
from .solve import KNOT_MPS, Condition, Problem, local_solve, record, solve

#: Model family of a pack key -> the group its variance share is reported under.
GROUPS = {"foil": "foils", "aero": "sails", "hull": "hull"}
#: Quantities a band is computed for (record keys, m/s) and their column stems (kts).
QUANTITIES = (("u_mps", "u_kts"), ("vmg_mps", "vmg_kts"))


def condition_of(rec: dict, boat: Boat) -> Condition:
    """The condition a polar record was solved for, with its sailing mode fixed."""
    if rec["objective"] == "speed":
        return Condition(rec["tws_kts"], rec["sail_set"], twa_deg=rec["twa_deg"], side=rec["side"], mode=rec["mode"])
    for c in vmg_conditions(boat, [rec["tws_kts"]]):
        if (c.sail_set, c.direction, c.mode) == (rec["sail_set"], rec["direction"], rec["mode"]):
            return Condition(c.tws_kts, c.sail_set, twa_range_deg=c.twa_range_deg, direction=c.direction,
                             side=rec["side"], mode=c.mode)
    raise ValueError(f"no VMG condition of the boat matches the record {rec['sail_set']}/{rec['mode']}")


def resolve(models, boat: Boat, cond: Condition, nominal: dict, method: str) -> dict:
    """One local solve of ``cond`` from the nominal optimum ``nominal`` (a record); the new record.

    When that local solve ends infeasible, the condition's multistart (:func:`~coefpack.vpp.solve.solve`).
    """
    problem = Problem(models, boat, cond)
    z0 = np.clip([(nominal[n] - lo) / span for n, lo, span in zip(problem.free, problem.lo, problem.span)], 0.0, 1.0)
    z, success, feasible, msg = local_solve(problem, z0, method, boat.solver_maxiter, boat.tolerance)
    if not feasible:
        # The nominal optimum can sit at a corner of the perturbed problem's constraints where
        # SLSQP's first line search fails ("positive directional derivative"): then the
        # condition's own multistart, as the polar solved it.
        return solve(models, boat, cond, method=method)
    return record(problem, z, feasible=feasible, converged=success, starts=1, n_ok=int(success),
                  message="" if feasible else msg)


def _variant_task(args):
    models, boat, jobs, method = args
    return [resolve(models, boat, cond, rec, method) for cond, rec in jobs]


def run_variants(variants, boat: Boat, *, method: str, executor: Executor | None = None,
                 workers: int | None = None) -> list[list[dict]]:
    """Re-solve each ``(pack, [(condition, nominal record), ...])``; results in the same order.

    The workers get the VPP's models of each pack (built here), not the pack's files.

    ``executor`` is used as given and not shut down; without it a
    ``ProcessPoolExecutor(workers)`` (``workers=1``: this process).
    """
    tasks = [(models_from_pack(p, boat), boat, jobs, method) for p, jobs in variants]
    return map_tasks(_variant_task, tasks, executor=executor, workers=workers)


def _keys_of(rec: dict, boat: Boat, views: dict) -> list[str]:
    """The uncertain models a point evaluates: its sail set, the two foil models, and the hull when
    one is wet (a flying boat's hull resistance is zero whatever the surface: no variance)."""
    keys = [f"aero/{rec['sail_set']}", f"foil/{boat.daggerboard.model}", f"foil/{boat.rudder.model}"]
    keys += ["hull"] if not rec["flying"] else []
    return [k for k in dict.fromkeys(keys) if k in views]


def _operating_point(key: str, rec: dict) -> dict | None:
    """Where a speed point evaluates model ``key`` (for its local directions); None: everywhere."""
    if rec["objective"] != "speed":
        return None
    if key.startswith("aero/"):
        return {"awa_deg": [rec["awa_deg"]]}
    if key == "hull":
        wet = [rec[f"buoyancy_{s}_m3"] for s in ("lee", "wind") if rec[f"buoyancy_{s}_m3"] > 0.0]
        return {"u_mps": [rec["u_mps"]] * len(wet), "buoyancy_m3": wet}
    return None


def _good(rec: dict) -> bool:
    return bool(rec["feasible"])


def linear_bands(pack, boat: Boat, points, *, method: str, objective_only: bool = False, **run) -> list[dict]:
    """First-order bands of every ``(condition, record)`` point: ``{u_kts_std, vmg_kts_std, u_var_share_*}``.

    Central differences, one standard deviation either way along every
    direction (variants are shared by the points that use the same one). A
    speed point takes the aero curves' and the hull's local directions only
    (:func:`_operating_point`; the envelope theorem: boat speed is its
    objective); a VMG optimum takes every direction, because its boat speed is
    not the objective and moves with the curves' slopes too; ``objective_only`` takes the local directions there as well
    (then only ``vmg_kts_std`` of a VMG optimum is first-order complete:
    ``coefpack diff --boat``). ``run`` goes to :func:`run_variants`.
    """
    views = uncertain_models(pack)
    variants, slots, shared = [], [], {}
    for i, (cond, rec) in enumerate(points):
        for key in _keys_of(rec, boat, views):
            at = _operating_point(key, dict(rec, objective="speed") if objective_only else rec)
            for label, z in views[key].directions(at):
                ends = []
                for sign in (1.0, -1.0):
                    tag = (key, label, sign)  # a local label holds its operating point: shared where equal
                    if tag not in shared:
                        shared[tag] = len(variants)
                        variants.append((perturbed_pack(pack, {key: sign * z}, views), []))
                    variants[shared[tag]][1].append((cond, rec))
                    ends.append((shared[tag], len(variants[shared[tag]][1]) - 1))
                slots.append((i, GROUPS[key.split("/")[0]], ends))
    results = run_variants(variants, boat, method=method, **run)
    out = [{"ok": True, "var": {q: 0.0 for q, _ in QUANTITIES}, "share": {g: 0.0 for g in GROUPS.values()}}
           for _ in points]
    for i, group, ends in slots:
        plus, minus = (results[v][j] for v, j in ends)
        if not (_good(plus) and _good(minus)):
            out[i]["ok"] = False
            continue
        for q, _ in QUANTITIES:
            d2 = (0.5 * (plus[q] - minus[q])) ** 2
            out[i]["var"][q] += d2
            if q == "u_mps":
                out[i]["share"][group] += d2
    return [_summarize(o) for o in out]


def _summarize(o: dict) -> dict:
    res = {f"{stem}_std": math.sqrt(o["var"][q]) / KNOT_MPS if o["ok"] else math.nan for q, stem in QUANTITIES}
    total = o["var"]["u_mps"]
    for g, v in sorted(o["share"].items()):
        res[f"u_var_share_{g}"] = v / total if o["ok"] and total > 0 else math.nan
    return res


def monte_carlo_bands(pack, boat: Boat, points, *, samples: int, seed: int, method: str, **run) -> list[dict]:
    """Sample bands: ``{u_kts_std_mc, vmg_kts_std_mc, band_samples}`` of every point over ``samples``
    packs drawn from the stored covariances (:func:`~coefpack.pipeline.pack.sample.sample_packs`).

    A draw whose re-solve of a point finds no feasible equilibrium is left out of that
    point's SD and counted out of ``band_samples``.
    """
    if samples < 2:
        raise ValueError("a Monte Carlo band needs at least 2 samples")
    draws = sample_packs(pack, samples=samples, seed=seed)
    results = run_variants([(p, list(points)) for p in draws], boat, method=method, **run)
    out = []
    for i in range(len(points)):
        good = [r[i] for r in results if _good(r[i])]
        res = {f"{stem}_std_mc": (float(np.std([r[q] for r in good], ddof=1)) / KNOT_MPS if len(good) > 1
                                  else math.nan) for q, stem in QUANTITIES}
        res["band_samples"] = len(good)
        out.append(res)
    return out


def polar_bands(pack, boat: Boat, records: list[dict], *, samples: int = 16, seed: int = 0,
                method: str | None = None, objective_only: bool = False, **run) -> list[dict]:
    """``records`` (a polar) with band columns added to each: linearized ``u_kts_std, vmg_kts_std``,
    the variance shares ``u_var_share_foils|sails|hull``, and with ``samples`` > 0 the Monte Carlo
    ``u_kts_std_mc, vmg_kts_std_mc, band_samples``. Infeasible points get NaN bands.
    ``objective_only``: see :func:`linear_bands`."""
    method = method or boat.solver_method
    idx = [i for i, r in enumerate(records) if _good(r)]
    points = [(condition_of(records[i], boat), records[i]) for i in idx]
    lin = linear_bands(pack, boat, points, method=method, objective_only=objective_only, **run)
    mc = monte_carlo_bands(pack, boat, points, samples=samples, seed=seed, method=method, **run) if samples else None
    blank = {**dict.fromkeys(lin[0] if lin else (), math.nan), **dict.fromkeys(mc[0] if mc else (), math.nan)}
    out = [dict(r, **blank) for r in records]
    for n, i in enumerate(idx):
        out[i].update(lin[n])
        if mc:
            out[i].update(mc[n])
    if mc:
        for r in out:
            r["band_samples"] = int(r["band_samples"]) if r["band_samples"] == r["band_samples"] else 0
    return out


def vmg_sensitivities(pack, boat: Boat, tws_kts, key: str, *, method: str | None = None, **run) -> dict:
    """Gradients of the optimal VMG targets by the parameters of model ``key`` (``coefpack design --for vmg``).

    The VMG optima at ``tws_kts`` (the fastest feasible sail set and mode per
    TWS and direction), each re-solved with the model moved one standard
    deviation either way along every direction of its stored covariance (as
    :func:`linear_bands` does): ``d_k = (VMG+ - VMG-) / 2`` per unit ``z_k``,
    ``theta = theta_hat + G z``. The gradient by the parameters solves
    ``G^T g = d`` (least squares: directions the covariance lacks get none),
    so that ``g^T C g = |d|^2`` is the linearized VMG variance this model gives.

    Returns
    -------
    dict
        ``parameters`` (the names, in the order of
        :func:`~coefpack.pipeline.pack.sample.uncertain_models`' view),
        ``gradient_kts`` (one row per optimum, kts per parameter unit) and
        ``optima`` (``tws_kts, direction, sail_set, mode, twa_deg, vmg_kts`` of
        each, infeasible optima and those whose re-solves failed left out).
    """
    from .polar import polar

    method = method or boat.solver_method
    views = uncertain_models(pack, [key])
    if key not in views:
        raise ModelNeededError(key, "the pack stores no covariance for it, so no VMG sensitivities")
    recs = [r for r in polar(models_from_pack(pack, boat), boat, tws_kts, (), vmg=True, **run) if _good(r)]
    points = [(condition_of(r, boat), r) for r in recs]
    view = views[key]
    steps = [z for _, z in view.directions(None)]
    variants = [(perturbed_pack(pack, {key: sign * z}, views), points) for z in steps for sign in (1.0, -1.0)]
    results = run_variants(variants, boat, method=method, **run)
    d = np.full((len(points), len(steps)), np.nan)
    for k in range(len(steps)):
        plus, minus = results[2 * k], results[2 * k + 1]
        for i in range(len(points)):
            if _good(plus[i]) and _good(minus[i]):
                d[i, k] = 0.5 * (plus[i]["vmg_mps"] - minus[i]["vmg_mps"]) / KNOT_MPS
    ok = np.all(np.isfinite(d), axis=1)
    grad = np.linalg.lstsq(view.factor.T, d[ok].T, rcond=None)[0].T if ok.any() else np.zeros((0, 0))
    optima = [{"tws_kts": r["tws_kts"], "direction": r["direction"], "sail_set": r["sail_set"], "mode": r["mode"],
               "twa_deg": r["twa_deg"], "vmg_kts": r["vmg_mps"] / KNOT_MPS}
              for r, good in zip(recs, ok) if good]
    return {"parameters": list(view.slots), "gradient_kts": grad, "optima": optima}


__all__ = ["GROUPS", "condition_of", "resolve", "run_variants", "linear_bands", "monte_carlo_bands", "polar_bands",
           "vmg_sensitivities"]
