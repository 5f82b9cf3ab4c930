"""Design of the next runs: the CFD cases that most reduce a regression's uncertainty.

``coefpack design PACK --model foil/daggerboard --runs 8`` picks, from a set of
candidate cases inside the model's validity range that were not run yet, the
``N`` cases whose addition most shrinks the covariance of the regression's
coefficients (a D-optimal augmentation of the existing design), and writes
them as a CSV in the raw-data contract with the outputs left empty: the file
to send to the CFD team.

Method. A fitted regression with parameter covariance ``C`` (the stage's
``s^2 (J^T W J)^-1``) has information ``C^-1``. A new run at ``x`` with noise
``sigma(x)`` (the fit's error model: constant, or growing with the force)
adds ``h h^T`` with ``h = J(x) / sigma(x)``, ``J`` the derivative of the
prediction by the parameters. With ``C = L L^T`` and ``z = L^T h``, the
covariance after adding runs with weights ``w`` is
``L (I + sum_i w_i z_i z_i^T)^-1 L^T``, and the D-criterion to maximize is

    Phi(w) = sum_q (1 / p_q) log det(I + Z_q^T diag(w) Z_q)

over the force areas ``q`` (each has its own ``p_q`` parameters; dividing by
``p_q`` weighs them as D-efficiencies). Over the relaxation ``0 <= w <= 1``,
``sum w = N`` it is concave (Boyd & Vandenberghe, "Convex Optimization",
2004, sec. 7.5: experiment design), solved with cvxpy; the ``N`` largest
weights are then rounded to a selection and improved by Fedorov exchanges
(Fedorov, "Theory of Optimal Experiments", 1972) on the exact criterion.

Reported beside it, in the same units: ``N`` random candidates (mean over
seeded draws) and ``N`` space-filling candidates (greedy maximin over the
candidate grid: the "grid" a planner would draw by hand). The reduction is
``1 - (det C_after / det C_before)^(1 / p)``: the fraction by which the
geometric-mean standard error shrinks, squared.

The model is seed 000's foil regression (eq. 18-20): "VPP-driven sail and
foil trim optimization for the Nacra 17 foiling catamaran".

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import CoefpackError

FOIL_INPUTS = ("u_mps", "leeway_deg", "pitch_deg", "fly_mm")
FOIL_OUTPUTS = ("lift_n", "drag_n", "side_n")
RANDOM_DRAWS = 50      # random baselines averaged over this many seeded draws
RANDOM_SEED = 20261218
EXCHANGE_PASSES = 4
GRID_LEVELS_MAX = 12   # inputs with more distinct levels in the data get an even grid ...
GRID_LEVELS = 7        # ... of this many levels over the validity box


@dataclass(frozen=True)
class Information:
    """Whitened information of every candidate, per force area: ``z`` rows of ``L^T J / sigma``."""

    quantities: tuple[str, ...]
    z: tuple[np.ndarray, ...]          # one (n_candidates, p_q) array per quantity

    def criterion(self, weights: np.ndarray) -> float:
        """``Phi(w)``: the sum over quantities of ``log det(I + Z^T diag(w) Z) / p``."""
        total = 0.0
        for z in self.z:
            m = np.eye(z.shape[1]) + z.T @ (weights[:, None] * z)
            sign, logdet = np.linalg.slogdet(m)
            total += logdet / z.shape[1]
        return float(total)

    def reduction(self, selected: np.ndarray) -> dict:
        """Predicted D-reduction ``1 - (det C_after / det C_before)^(1/p)`` per quantity and overall."""
        w = np.zeros(self.z[0].shape[0])
        w[np.asarray(selected, dtype=int)] = 1.0
        per, logdets, dims = {}, 0.0, 0
        for name, z in zip(self.quantities, self.z):
            _, logdet = np.linalg.slogdet(np.eye(z.shape[1]) + z.T @ (w[:, None] * z))
            per[name] = 1.0 - math.exp(-logdet / z.shape[1])
            logdets, dims = logdets + logdet, dims + z.shape[1]
        return {"overall": 1.0 - math.exp(-logdets / dims), "per_quantity": per}


def foil_information(foil, candidates: np.ndarray) -> Information:
    """Whitened information rows of candidate cases for a :class:`FoilModel`.

    Parameters
    ----------
    foil : coefpack.pipeline.pack.models.foil.FoilModel
        The fitted regression (its covariance and error model).
    candidates : ndarray, shape (n, 4)
        ``u_mps, leeway_deg, pitch_deg, fly_mm`` of each candidate.
    """
    quantities, rows = [], []
    cols = [candidates[:, j] for j in range(candidates.shape[1])]
    areas = foil.force_areas(*cols)._asdict()
    for key in ("al_m2", "ad_m2", "as_m2"):
        _, cov = foil.covariance(key)
        jac = foil.parameter_jacobian(key, *cols)
        sigma = _noise_m2(foil.fit[key], areas[key])
        # C = L L^T; a small ridge keeps Cholesky defined for a parameter held at a bound.
        L = np.linalg.cholesky(cov + 1e-300 * np.eye(cov.shape[0]))
        quantities.append(key)
        rows.append((jac / sigma[:, None]) @ L)
    return Information(tuple(quantities), tuple(rows))


def _noise_m2(fit: dict, area_m2: np.ndarray) -> np.ndarray:
    """Standard deviation of one new run's force area, from the fit's error model (m^2)."""
    model = fit["error_model"]
    scale = float(model["residual_scale"])
    if model["kind"] == "relative":
        a, b = float(model["a_m2"]), float(model["b"])
        return scale * np.sqrt(a * a + (b * area_m2) ** 2)
    return np.full(area_m2.shape, scale)


def covariance_reduction(before: dict, after: dict) -> float:
    """Measured D-reduction ``1 - (det C_after / det C_before)^(1/p)`` over several covariance matrices.

    ``before`` and ``after`` map each force area to its parameter covariance
    (e.g. from two fits of the same regression); ``p`` is the total number of
    parameters. The same figure as :meth:`Information.reduction` predicts.
    """
    logdet, dims = 0.0, 0
    for key, c0 in before.items():
        logdet += np.linalg.slogdet(np.asarray(after[key]))[1] - np.linalg.slogdet(np.asarray(c0))[1]
        dims += np.asarray(c0).shape[0]
    return 1.0 - math.exp(logdet / dims)


def relaxed_weights(info: Information, runs: int) -> np.ndarray:
    """The concave relaxation ``max Phi(w), 0 <= w <= 1, sum w = runs`` solved with cvxpy."""
    import cvxpy as cp

    n = info.z[0].shape[0]
    w = cp.Variable(n)
    terms = []
    for z in info.z:
        m = np.eye(z.shape[1]) + z.T @ cp.multiply(w[:, None], z)
        terms.append(cp.log_det((m + m.T) / 2) / z.shape[1])
    problem = cp.Problem(cp.Maximize(cp.sum(terms)), [w >= 0, w <= 1, cp.sum(w) == runs])
    try:
        problem.solve(solver=cp.CLARABEL)
    except cp.SolverError:
        problem.solve(solver=cp.SCS, eps=1e-9, max_iters=200000)
    if w.value is None:
        raise CoefpackError(f"design: the relaxation did not solve ({problem.status})")
    return np.clip(np.asarray(w.value, dtype=float), 0.0, 1.0)


def exchange(info: Information, selected: np.ndarray) -> np.ndarray:
    """Fedorov exchanges on the exact criterion until no single swap improves it."""
    n = info.z[0].shape[0]
    chosen = list(int(i) for i in selected)
    weights = np.zeros(n)
    weights[chosen] = 1.0
    best = info.criterion(weights)
    for _ in range(EXCHANGE_PASSES):
        improved = False
        for slot in range(len(chosen)):
            for cand in range(n):
                if weights[cand]:
                    continue
                trial = weights.copy()
                trial[chosen[slot]], trial[cand] = 0.0, 1.0
                value = info.criterion(trial)
                if value > best + 1e-12:
                    weights, best, chosen[slot], improved = trial, value, cand, True
        if not improved:
            break
    return np.array(sorted(chosen), dtype=int)


def d_optimal(info: Information, runs: int) -> tuple[np.ndarray, float]:
    """Selected candidate indices and the relaxation's bound on ``Phi``."""
    w = relaxed_weights(info, runs)
    start = np.sort(np.argsort(-w, kind="stable")[:runs])
    return exchange(info, start), info.criterion(w)


def maximin(candidates_scaled: np.ndarray, runs: int) -> np.ndarray:
    """Greedy maximin (farthest point) selection from the box centre: a space-filling grid."""
    first = int(np.argmin(np.sum((candidates_scaled - 0.5) ** 2, axis=1)))
    chosen = [first]
    dist = np.sum((candidates_scaled - candidates_scaled[first]) ** 2, axis=1)
    while len(chosen) < runs:
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.sum((candidates_scaled - candidates_scaled[nxt]) ** 2, axis=1))
    return np.array(sorted(chosen), dtype=int)


def random_reduction(info: Information, runs: int) -> tuple[float, float]:
    """Mean and standard deviation of the overall reduction of ``runs`` random candidates."""
    rng = np.random.default_rng(RANDOM_SEED)
    n = info.z[0].shape[0]
    values = [info.reduction(rng.choice(n, size=runs, replace=False))["overall"] for _ in range(RANDOM_DRAWS)]
    return float(np.mean(values)), float(np.std(values, ddof=1))


def grid_candidates(*, validity, existing: np.ndarray, levels: dict | None = None) -> np.ndarray:
    """Candidate cases: a grid over the validity box, inside the validity range, not already run.

    ``levels`` maps an input to its grid values; by default an input takes
    the distinct values of the existing runs when they are few (the CFD
    matrix's own levels), otherwise ``GRID_LEVELS`` even steps over its range.
    """
    axes = []
    for j, name in enumerate(validity.names):
        if levels and name in levels:
            axes.append(np.asarray(levels[name], dtype=float))
            continue
        distinct = np.unique(existing[:, j])
        axes.append(distinct if distinct.size <= GRID_LEVELS_MAX
                    else np.linspace(validity.lower[j], validity.upper[j], GRID_LEVELS))
    grid = np.stack([m.ravel() for m in np.meshgrid(*axes, indexing="ij")], axis=-1)
    grid = grid[~validity.outside(grid)]
    span = np.where(validity.upper > validity.lower, validity.upper - validity.lower, 1.0)
    tol = 1e-9
    run = {tuple(np.round((row - validity.lower) / span / tol).astype(np.int64)) for row in existing}
    keep = [tuple(np.round((row - validity.lower) / span / tol).astype(np.int64)) not in run for row in grid]
    return grid[np.asarray(keep, dtype=bool)]


@dataclass(frozen=True)
class Design:
    """A design of new runs and the predicted reductions of it and of its baselines."""

    model: str
    candidates: np.ndarray
    selected: np.ndarray
    designed: dict
    relaxation_bound: float
    random_mean: float
    random_std: float
    grid: dict

    def cases(self) -> np.ndarray:
        return self.candidates[self.selected]

    def summary(self) -> dict:
        return {"model": self.model, "runs": int(self.selected.size), "candidates": int(self.candidates.shape[0]),
                "designed": self.designed, "random_mean": self.random_mean, "random_std": self.random_std,
                "random_draws": RANDOM_DRAWS, "grid": self.grid, "relaxation_bound": self.relaxation_bound,
                "criterion": "D: 1 - (det C_after / det C_before)^(1/p), per force area and overall",
                "cases": [dict(zip(FOIL_INPUTS, map(float, row))) for row in self.cases()]}


def design_foil(pack, *, name: str, runs: int, candidates: np.ndarray | None = None) -> Design:
    """D-optimal augmentation of one foil's CFD matrix by ``runs`` new cases (see the module docstring)."""
    foil = pack.foil(name)
    existing = _existing_foil_cases(pack, name)
    if candidates is None:
        candidates = grid_candidates(validity=foil.validity, existing=existing)
    else:
        candidates = np.asarray(candidates, dtype=float)
        outside = foil.validity.outside(candidates)
        if outside.any():
            row = candidates[int(np.flatnonzero(outside)[0])]
            raise CoefpackError(f"design: candidate {dict(zip(FOIL_INPUTS, map(float, row)))} lies outside "
                                f"the validity range of foil/{name}")
    if runs < 1 or runs > candidates.shape[0]:
        raise CoefpackError(f"design: --runs {runs} must lie between 1 and the {candidates.shape[0]} "
                            f"candidate cases inside the validity range that were not run yet")
    info = foil_information(foil, candidates)
    selected, bound = d_optimal(info, runs)
    span = np.where(foil.validity.upper > foil.validity.lower, foil.validity.upper - foil.validity.lower, 1.0)
    grid = maximin((candidates - foil.validity.lower) / span, runs)
    mean, std = random_reduction(info, runs)
    return Design(model=f"foil/{name}", candidates=candidates, selected=selected,
                  designed=info.reduction(selected), relaxation_bound=bound, random_mean=mean, random_std=std,
                  grid=info.reduction(grid))


def _existing_foil_cases(pack, name: str) -> np.ndarray:
    """Inputs of every fitted case of the foil (its QA document, numpy only): these are not candidates."""
    cases = pack.qa(f"foil/{name}")["cases"]
    return np.column_stack([np.asarray(cases[c], dtype=float) for c in FOIL_INPUTS])


def write_cases_csv(design: Design, *, note: str) -> bytes:
    """The designed cases in the foil CFD contract (docs/raw-data.md), outputs empty."""
    lines = [f"# {note}", "# outputs (lift_n, drag_n, side_n) to be filled by the CFD runs",
             ",".join(("case_id",) + FOIL_INPUTS + FOIL_OUTPUTS)]
    for i, row in enumerate(design.cases(), start=1):
        lines.append(",".join([f"design-{i:04d}"] + [f"{v:.12g}" for v in row] + [""] * len(FOIL_OUTPUTS)))
    return ("\n".join(lines) + "\n").encode()


# --------------------------------------------------------------------------- #
# coefpack design
# --------------------------------------------------------------------------- #
def add_parser(sub) -> None:
    p = sub.add_parser("design", help="the next CFD runs that most reduce a model's uncertainty (D-optimal)")
    p.add_argument("pack", type=Path, help="pack folder or .zip holding the model")
    p.add_argument("--model", required=True, help="model to design runs for: foil/<name>")
    p.add_argument("--runs", type=int, required=True, help="number of new runs")
    p.add_argument("--candidates", type=Path, help="CSV of candidate cases (the model's input columns); "
                                                   "default: a grid over the validity range")
    p.add_argument("--out", type=Path, required=True, help="CSV to write the cases to (outputs empty)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    import json

    from .pack.reader import load_pack

    family, _, name = args.model.partition("/")
    if family != "foil" or not name:
        raise CoefpackError(f"design: --model {args.model}: only foil/<name> models can be designed for "
                            "(the aero tunnel angles and sweeps are not built yet)")
    from .outputs import check_target

    check_target(args.out, "cases")  # before any work; never a file that exists, never in fits/releases/
    pack = load_pack(args.pack)
    candidates = _read_candidates(args.candidates) if args.candidates else None
    design = design_foil(pack, name=name, runs=args.runs, candidates=candidates)
    note = (f"{args.runs} D-optimal runs for {args.model} of {pack.campaign} {pack.version} "
            f"(manifest sha256 {pack.sha256[:16]}), coefpack design")
    _write_new(args.out, write_cases_csv(design, note=note))
    summary = design.summary()
    if args.json:
        print(json.dumps(summary, indent=1, sort_keys=True))
        return 0
    print(f"wrote {args.out}: {args.runs} cases from {summary['candidates']} candidates")
    print("predicted reduction of the coefficients' covariance (1 - det ratio^(1/p)):")
    print(f"  designed {design.designed['overall']:.2%}  "
          + "  ".join(f"{k} {v:.2%}" for k, v in design.designed["per_quantity"].items()))
    print(f"  random   {design.random_mean:.2%} +- {design.random_std:.2%} ({RANDOM_DRAWS} draws)")
    print(f"  grid     {design.grid['overall']:.2%} (space-filling maximin)")
    return 0


def _read_candidates(path: Path) -> np.ndarray:
    import pandas as pd

    from .errors import DataError

    try:
        frame = pd.read_csv(path, comment="#")
    except (OSError, ValueError) as exc:
        raise DataError(str(path), f"cannot read candidates: {exc}") from None
    missing = [c for c in FOIL_INPUTS if c not in frame.columns]
    if missing:
        raise DataError(str(path), f"missing column(s) {', '.join(missing)}", line=1, column=missing[0])
    values = frame[list(FOIL_INPUTS)].to_numpy(float)
    bad = np.argwhere(~np.isfinite(values))
    if bad.size:
        row, col = bad[0]
        raise DataError(str(path), "not a finite number", line=int(row) + 2, column=FOIL_INPUTS[col])
    return values


def _write_new(path: Path, data: bytes) -> None:
    """Create ``path`` exclusively (never replacing a file), written in full or not at all."""
    import os

    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        path.unlink(missing_ok=True)
        raise
