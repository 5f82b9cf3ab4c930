"""Equilibrium and trim optimization of one sailing condition (seed 000 eq. 21-25).

For a true wind speed ``TWS`` and either a fixed true wind angle (objective:
boat speed) or a TWA range (objective: VMG, eq. 25, TWA free) the optimizer
looks for the free variables of the reduced eq. 24 (:data:`coefpack.vpp.boat.VARIABLES`)
that maximize the objective subject to

* the equality constraints of eq. 22 and the roll balance, ``sum Fx = sum Fy
  = sum Fz + m g = sum Mx = sum My = sum Mz = 0`` (:data:`RESIDUALS`; the
  boat file's ``[equilibrium] yaw_balance = false`` drops ``sum Mz``, seed
  000's variant). The crew's lateral position ``crew_y_m`` balances roll within
  its bounds, which replace eq. 23's inequality (the heeling moment can be at
  most what the crew at full trapeze rights); the rudder angle balances yaw;
* the validity box of every model it evaluates (sail AWA, foil leeway and fly
  height of each of the four foils, hull speed when a hull is wet and hull
  buoyancy): the VPP never reports a number extrapolated from a pack;
* optionally a sailing mode (:data:`MODES`): flying, or with a hull in the water;
* the bounds of the boat file, intersected with the models' ranges.

The optimizer is SciPy's ``SLSQP`` or ``trust-constr`` (the interior-point
method of the paper) in variables scaled to ``[0, 1]``; constraints are scaled
by ``m g`` (forces) and ``m g x 1 m`` (moments). Gradients are forward
differences computed in **one** vectorized call of the force model (all
perturbed states are rows of one array; ``[solver] jacobian = "differences"``,
the default), or exact (``"analytic"``): the readers' analytic gradients
chained through the force model by forward-mode derivatives
(:mod:`coefpack.vpp.jets`), objective and constraints alike. Both give the same
optima; at the lockstep's stacked shapes the exact ones cost more, because a
call's cost is numpy's per-operation overhead, not its rows (docs/vpp.md,
"Exact Jacobians"). Starts are a scrambled Sobol
sequence (:mod:`scipy.stats.qmc`, seeded from the boat file), stratified
into the displacement and the flying regime (:func:`start_points`); the best
*feasible* optimum is kept.

A reported point carries its equilibrium residuals, ``converged`` (the local
optimizer said so and every constraint holds within the tolerance),
``feasible``, the number of starts that converged, and ``limited_by``: the
model validity bound that is active at the optimum, if any (the true optimum
may lie outside what the pack covers).
"""

from __future__ import annotations

import contextlib
import copy
import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from . import feasibility, physics
from . import lockstep
from .boat import RESIDUALS, STATE_NAMES, TWA, VARIABLES, Boat, state_dict  # noqa: F401  (re-exported)
from .errors import RangeError
from .models import Models
from .modes import MODES  # noqa: F401  (re-exported: vpp/polar.py)
from .records import KNOT_MPS, record  # noqa: F401  (KNOT_MPS re-exported)
from .starts import WARM_SOBOL_STARTS, scaled, start_points  # noqa: F401  (re-exported)
from .vectors import FOIL_KEYS, margins, stacked_vectors  # noqa: F401  (stacked_vectors re-exported)

def kts_to_mps(v_kts):
    """Knots to m/s."""
    return np.asarray(v_kts, dtype=float) * KNOT_MPS


@dataclass(frozen=True)
class Condition:
    """One sailing condition to optimize.

    ``twa_deg`` fixed (objective boat speed) or ``None`` with ``twa_range_deg``
    (objective VMG, ``direction`` +1 upwind, -1 downwind). ``side`` is the tack:
    +1 wind from starboard, -1 from port.
    """

    tws_kts: float
    sail_set: str
    twa_deg: float | None = None
    twa_range_deg: tuple | None = None
    direction: int = 1
    side: int = 1
    mode: str | None = None        # "flying", "displacement" (:data:`MODES`) or None: either


def _box(models: Models, boat: Boat, cond: Condition):
    """Bounds ``{name: (lo, hi)}`` of every variable: boat file intersected with the model ranges."""
    b = dict(boat.bounds)

    def cut(name, rng, why):
        lo, hi = max(b[name][0], rng[0]), min(b[name][1], rng[1])
        if lo > hi:
            raise RangeError(f"{why}: its validity range {rng[0]:g}..{rng[1]:g} does not overlap the "
                             f"boat file's bounds.{name} {b[name][0]:g}..{b[name][1]:g} ({boat.path})")
        b[name] = (lo, hi)

    for role in ("daggerboard", "rudder"):
        m = getattr(models, role)
        cut("u_mps", m.ranges["u_mps"], f"{m.name} u_mps")
        # The rudders see leeway + rudder angle: only the boards bound LW itself.
        if role == "daggerboard":
            cut("leeway_deg", m.ranges["leeway_deg"], f"{m.name} leeway_deg")
        for var in ("pitch_board_lee_deg", "pitch_board_wind_deg") if role == "daggerboard" else (
                "pitch_rudder_lee_deg", "pitch_rudder_wind_deg"):
            cut(var, m.ranges["pitch_deg"], f"{m.name} pitch_deg")
    sail = models.sail(cond.sail_set)
    if "flat" in sail.ranges:
        cut("flat", sail.ranges["flat"], f"{sail.name} flat")
    if not sail.twist_available:
        b["twist_deg"] = (0.0, 0.0)  # no twist rates in the pack: sail untwisted
    if cond.twa_deg is None:
        lo, hi = cond.twa_range_deg
        b[TWA] = (float(lo), float(hi))
    else:
        b[TWA] = (float(cond.twa_deg), float(cond.twa_deg))
    return b


class Problem:
    """The scaled nonlinear program of one condition; evaluations are cached by ``z``.

    ``z`` are the free variables (bounds with lower < upper) scaled to ``[0, 1]``.
    """

    #: forward-difference step in scaled variables (``jacobian = "differences"``)
    STEP = 1e-7

    def __init__(self, models: Models, boat: Boat, cond: Condition):
        self.models, self.boat, self.cond = models, boat, cond
        self.bounds = _box(models, boat, cond)
        self.free = tuple(n for n in STATE_NAMES if self.bounds[n][1] > self.bounds[n][0])
        self.fixed = {n: self.bounds[n][0] for n in STATE_NAMES if n not in self.free}
        self.lo = np.array([self.bounds[n][0] for n in self.free])
        self._template = np.array([self.fixed.get(n, 0.0) for n in STATE_NAMES])[:, None]
        self._free_rows = np.array([STATE_NAMES.index(n) for n in self.free], dtype=np.intp)
        #: exact Jacobians (the boat file's ``[solver] jacobian``, when every model gives gradients)
        self.analytic = boat.solver_jacobian == "analytic" and models.tangents
        self._steps = self.STEP * np.eye(len(self.free))   # the forward-difference perturbations, formed once
        self.span = np.array([self.bounds[n][1] - self.bounds[n][0] for n in self.free])
        self.tws_mps = float(kts_to_mps(cond.tws_kts))
        self.side = 1 if cond.side >= 0 else -1
        self.vmg = cond.twa_deg is None
        self.mg = boat.mass_kg * boat.g_mps2
        self._cache: dict = {}
        self.evaluations, self.budget, self.last_z = 0, math.inf, None
        self.watch = None      # a feasibility.StallWatch while a local solve may end early
        self.evaluations_total = 0
        self.evaluator = None  # rows -> vectors of a twin whose calls are shared (vpp/lockstep.py)
        self._rows_memo = None
        sail = models.sail(cond.sail_set)
        self.awa_range = sail.ranges["awa_deg"]
        self.fly_ranges = {"board": models.daggerboard.ranges["fly_mm"], "rudder": models.rudder.ranges["fly_mm"]}
        self.rudder_lw_hi = models.rudder.ranges["leeway_deg"][1]
        self.rudder_lw_lo = models.rudder.ranges["leeway_deg"][0]
        self.hull_u_hi = models.hull.ranges["u_mps"][1]
        self.residuals = RESIDUALS if boat.yaw_balance else RESIDUALS[:-1]
        self.hull_v_hi = models.hull.ranges["buoyancy_m3"][1]

    # -- states -----------------------------------------------------------------
    def states(self, z) -> dict:
        """Variables (physical units) of the rows of ``z`` (shape ``(k, n_free)``)."""
        return state_dict(self.state_matrix(z))

    def state_matrix(self, z) -> np.ndarray:
        """:meth:`states` as one ``(len(STATE_NAMES), k)`` array, a row per name: the rows of several
        problems are stacked by one concatenation (vpp/lockstep.py)."""
        z = np.atleast_2d(np.asarray(z, float))
        out = np.repeat(self._template, z.shape[0], axis=1)
        out[self._free_rows] = (self.lo + z * self.span).T
        return out

    def evaluate_rows(self, z) -> dict:
        """The force model's outputs at the rows of ``z`` (read only: the last call's are kept, because
        a record, its limits and its binding constraint ask for the same point in turn)."""
        key = np.asarray(z, float).tobytes() + bytes(str(np.shape(z)), "ascii")
        if self._rows_memo is None or self._rows_memo[0] != key:
            self._rows_memo = (key, physics.evaluate(self.models, self.boat, self.cond.sail_set, self.tws_mps,
                                                     self.side, self.states(z), extrapolate=True))
        return self._rows_memo[1]

    def vectors(self, z):
        """Objective, equality and inequality vectors (scaled) of the rows of ``z``: one model call
        (Jets of the state's derivatives when :attr:`analytic`)."""
        x = self.states(z)
        if self.analytic:
            x = physics.seeded(x)
        return self.scaled_vectors(physics.evaluate(self.models, self.boat, self.cond.sail_set, self.tws_mps,
                                                    self.side, x, extrapolate=True), x)

    def twin(self):
        """A copy for one of several local solves run side by side: its own counters and cache; the caller
        sets its ``evaluator(rows) -> vectors``, which makes its model calls (:func:`coefpack.vpp.lockstep.shared`)."""
        twin = copy.copy(self)
        twin._cache, twin.evaluations, twin.evaluations_total = {}, 0, 0
        twin.budget, twin.last_z, twin.watch, twin.evaluator = math.inf, None, None, None
        twin._rows_memo = None
        return twin

    def absorb(self, twin) -> None:
        """Count a finished twin's evaluations and keep its cached ones (their values are this problem's)."""
        self.evaluations_total += twin.evaluations_total
        self._cache.update(twin._cache)

    @staticmethod
    def stacked_vectors(problems, counts, out, x) -> list:
        """:func:`stacked_vectors` (vpp/lockstep.py calls it through a problem, not an import)."""
        return stacked_vectors(problems, counts, out, x)

    def scaled_vectors(self, out, x):
        """Objective, equality and inequality vectors (scaled) of evaluated rows."""
        return stacked_vectors([self], [np.size(x["u_mps"])], out, x)[0]

    def inequalities(self, out, x) -> list:
        """``(label, margin)`` of every inequality, ``margin >= 0`` when it holds (scaled).

        ``label`` names the model validity bound, ``""`` for the regime (mode)
        constraints, which are not validity bounds.
        """
        validity = margins(self, out, x, *self.awa_range)
        mode = MODES[self.cond.mode](out) if self.cond.mode else []
        return list(zip(self.labels(), validity)) + mode

    def labels(self) -> list:
        """The labels of :meth:`inequalities`' validity bounds, in their order (formed once)."""
        if getattr(self, "_labels", None) is None:
            sail, board, rudder = self.models.sail(self.cond.sail_set), self.models.daggerboard, self.models.rudder
            lo, hi = self.awa_range
            out = [f"{sail.name} awa_deg >= {lo:g}", f"{sail.name} awa_deg <= {hi:g}"]
            for key in FOIL_KEYS:
                model = board if key.startswith("board") else rudder
                lo, hi = model.ranges["fly_mm"]
                out += [f"{model.name} fly_mm >= {lo:g} ({key})", f"{model.name} fly_mm <= {hi:g} ({key})"]
            for key in FOIL_KEYS:
                model = board if key.startswith("board") else rudder
                if getattr(model, "halfspaces", None) is not None:
                    out.append(f"{model.name} convex hull of the data ({key})")
            out += [f"{rudder.name} leeway_deg <= {self.rudder_lw_hi:g} (with rudder angle)",
                    f"{rudder.name} leeway_deg >= {self.rudder_lw_lo:g} (with rudder angle)"]
            hull = self.models.hull.name
            for side in ("lee", "wind"):
                out += [f"{hull} buoyancy_m3 <= {self.hull_v_hi:g} ({side})",
                        f"{hull} u_mps <= {self.hull_u_hi:g} while wet ({side})"]
            self._labels = out
        return self._labels

    def _at(self, z):
        """Objective, constraints and their Jacobians at ``z``: exact (:attr:`analytic`) or forward differences.

        Exact: one row whose Jets carry the derivatives with respect to the state,
        scaled here to ``z``. Differences: the point and its ``n`` perturbations are
        rows of **one** model call, which costs little more than the point alone.
        SLSQP asks for values and Jacobians at the same points, so both come from
        this cached call.
        """
        key = np.asarray(z, float).tobytes()
        hit = self._cache.get(key)
        if hit is None:
            self.evaluations += 1
            self.evaluations_total += 1
            if self.evaluations > self.budget:
                raise _OutOfBudget
            z = np.asarray(z, float)
            self.last_z = z.copy()
            if self.analytic:
                obj, eq, ineq = (self.evaluator or self.vectors)(z[None, :])
                d = lambda v: v.d[0][..., self._free_rows] * self.span  # noqa: E731  (m, n) Jacobian in z
                hit = (obj.v[0], eq.v[0], ineq.v[0], d(obj), d(eq), d(ineq))
                obj, eq, ineq = obj.v, eq.v, ineq.v
            else:
                rows = np.vstack([z, z + self._steps])
                obj, eq, ineq = (self.evaluator or self.vectors)(rows)
                d = lambda v: ((v[1:] - v[0]) / self.STEP).T  # noqa: E731  (m, n) Jacobian
                hit = (obj[0], eq[0], ineq[0], d(obj[:, None])[0], d(eq), d(ineq))
            if self.watch is not None and self.watch.stalled(
                    max(np.max(np.abs(eq[0])), np.max(np.maximum(-ineq[0], 0.0)))):
                raise _OutOfBudget
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = hit
        return hit

    def _part(i, doc):  # noqa: N805 - a factory used in the class body only
        def get(self, z):
            return self._at(z)[i]
        get.__doc__ = doc
        return get

    objective = _part(0, "Scaled objective (minimized).")
    eq = _part(1, "Scaled equality residuals (eq. 22).")
    ineq = _part(2, "Scaled inequality margins, >= 0 when satisfied.")
    objective_grad = _part(3, "Gradient of :meth:`objective`.")
    eq_jac = _part(4, "Jacobian of :meth:`eq`.")
    ineq_jac = _part(5, "Jacobian of :meth:`ineq`.")
    del _part

    def violation(self, z) -> float:
        """Largest scaled constraint violation at ``z`` (0 when feasible)."""
        _, e, i, *_ = self._at(z)
        return float(max(np.max(np.abs(e)), np.max(np.maximum(-i, 0.0))))


class _OutOfBudget(Exception):
    """A local solve used its evaluation budget (SLSQP's line search can loop at an infeasible point)."""


def local_solve(problem: Problem, z0, method: str, maxiter: int, tol: float, *, stall: bool = False):
    """One local solve from ``z0``: ``(z, success, feasible, message)``.

    Model evaluations are capped at ``maxiter`` (SLSQP's ``maxiter`` counts
    major iterations only, and its line search can spend hundreds of
    evaluations at an infeasible stationary point). With ``stall`` a solve
    that stays infeasible without progress ends sooner
    (:class:`~coefpack.vpp.feasibility.StallWatch`). SciPy's warnings are
    silenced (:func:`_quiet`).
    """
    problem.evaluations, problem.budget = 0, maxiter
    problem.watch = feasibility.StallWatch(tol) if stall else None
    try:
        try:
            with _quiet():
                return _minimize(problem, np.asarray(z0, float), method, maxiter, tol)
        finally:
            # The budget caps the optimizer only: judging where it stopped needs evaluations too
            # (trust-constr's last point lies outside the unit box, so its clipped copy is a new point).
            problem.budget, problem.watch = math.inf, None
    except _OutOfBudget:
        z = np.clip(problem.last_z, 0.0, 1.0)
        spent = min(problem.evaluations, maxiter)
        why = "without approaching a balance" if spent < maxiter else ""
        return z, False, problem.violation(z) <= tol, f"stopped after {spent} evaluations {why}".strip()


@contextlib.contextmanager
def _quiet():
    """SciPy's bound-clipping and delta_grad chatter silenced; nothing inside a task of
    :func:`coefpack.vpp.lockstep.together`: the filters are global, and tasks that take turns would
    restore each other's, so the caller that started them silences them for all (:func:`quiet`)."""
    if lockstep.inside():
        yield
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


quiet = _quiet


def _minimize(problem: Problem, z0, method: str, maxiter: int, tol: float):
    bounds = optimize.Bounds(np.zeros(z0.size), np.ones(z0.size))
    if method == "SLSQP":
        cons = [{"type": "eq", "fun": problem.eq, "jac": problem.eq_jac},
                {"type": "ineq", "fun": problem.ineq, "jac": problem.ineq_jac}]
        res = optimize.minimize(problem.objective, z0, jac=problem.objective_grad, method="SLSQP",
                                bounds=bounds, constraints=cons,
                                options={"maxiter": maxiter, "ftol": 1e-9})
    else:
        cons = [optimize.NonlinearConstraint(problem.eq, 0.0, 0.0, jac=problem.eq_jac),
                optimize.NonlinearConstraint(problem.ineq, 0.0, np.inf, jac=problem.ineq_jac)]
        res = optimize.minimize(problem.objective, z0, jac=problem.objective_grad, method="trust-constr",
                                bounds=bounds, constraints=cons, hess=optimize.BFGS(),
                                options={"maxiter": maxiter, "gtol": 1e-8, "xtol": 1e-10})
    z = np.clip(res.x, 0.0, 1.0)
    return z, bool(res.success), problem.violation(z) <= tol, str(res.message)


def solve(models: Models, boat: Boat, cond: Condition, *, starts: int | None = None,
          seed: int | None = None, method: str | None = None, warm_start=None, speedups: bool = True,
          batched: bool = True) -> dict:
    """Optimize one condition from a Sobol multistart; the best feasible optimum.

    Parameters
    ----------
    models, boat : Models, Boat
    cond : Condition
    starts, seed, method : optional
        Override the boat file's ``[solver]`` settings.
    warm_start : mapping, optional
        The variables (physical units, :data:`TWA` and every name of
        ``VARIABLES``) of a neighbouring condition's feasible optimum, e.g.
        its record. Its local solve comes first; when that ends feasible only
        :data:`WARM_SOBOL_STARTS` Sobol starts follow, otherwise the whole
        multistart does. (Trusting a converged warm start alone, with no Sobol
        start, was measured and left out: at 11 kts, TWA 80 it kept a local
        optimum 2.9 % slower than the one the Sobol start finds.)
    speedups : bool
        Issue 19's speed-up: a local solve that stays infeasible without
        progress ends early (:class:`~coefpack.vpp.feasibility.StallWatch`).
        ``False`` is the solver before it (the benchmark's and the tests' reference).
    batched : bool
        Run the local solves side by side, their model calls stacked into one
        (:mod:`coefpack.vpp.lockstep`): the same record bit for bit (but its ``evaluations`` count), in fewer
        calls. ``False`` runs them one after the other (each still shares its calls when
        ``solve`` itself runs in a task of :func:`coefpack.vpp.lockstep.together`).

    Returns
    -------
    dict
        A flat record (:func:`record`): condition, every variable, VMG, AWA,
        AWS, residuals (N, N m), heeling and righting moments, ``feasible``,
        ``converged``, ``starts`` (local solves run), ``starts_converged``,
        ``limited_by``, ``twist_fixed``, ``message``.
    """
    problem = Problem(models, boat, cond)
    starts = boat.solver_starts if starts is None else int(starts)
    seed = boat.solver_seed if seed is None else int(seed)
    method = method or boat.solver_method
    tol = boat.tolerance
    if not problem.free:
        raise RangeError("every free variable is fixed by its bounds; nothing to optimize")
    z_starts = list(start_points(problem, starts, seed))

    def one(z0):
        twin = lockstep.shared(problem)
        return twin, local_solve(twin, z0, method, boat.solver_maxiter, tol, stall=speedups)

    def run(z0s):
        fns = [lambda z0=z0: one(z0) for z0 in z0s]
        pairs = lockstep.together(fns) if batched else [fn() for fn in fns]
        for twin, _ in pairs:
            if twin is not problem:
                problem.absorb(twin)
        return [r for _, r in pairs]

    with _quiet():
        if warm_start is None:
            runs = run(z_starts)
        else:
            # The warm start and the first Sobol start side by side; the rest only when the
            # neighbour's optimum did not lead to a feasible one (a short multistart suffices then).
            runs = run([scaled(problem, warm_start)] + z_starts[:WARM_SOBOL_STARTS])
            if not runs[0][2]:
                runs += run(z_starts[WARM_SOBOL_STARTS:])
    return _best(problem, runs)


def _best(problem: Problem, runs) -> dict:
    """The record of the best feasible local optimum of ``runs`` (``local_solve`` results), else the least violation."""
    best, best_key, n_ok = None, None, 0
    fallback, fallback_v = None, np.inf
    for z, success, feasible, msg in runs:
        if feasible:
            n_ok += success
            key = (problem.objective(z), not success)   # a faster equilibrium wins, converged or not
            if best_key is None or key < best_key:
                best, best_key = (z, success, msg), key
        else:
            v = problem.violation(z)
            if v < fallback_v:
                fallback, fallback_v = (z, success, msg), v
    starts = len(runs)
    if best is not None:
        z, success, msg = best
        return record(problem, z, feasible=True, converged=success, starts=starts, n_ok=n_ok, message=msg)
    z, _, msg = fallback
    return record(problem, z, feasible=False, converged=False, starts=starts, n_ok=0,
                  message=f"no feasible equilibrium from {starts} starts (least violation "
                          f"{fallback_v:.2g} of m g; binding: {feasibility.binding(problem, z)}); "
                          f"last optimizer message: {msg}")
