"""Designs for a foil regression: the CFD cases that most reduce its coefficients' uncertainty.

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

import numpy as np

from .criteria import DCriterion, augment, check_runs, checked_candidates

FOIL_INPUTS = ("u_mps", "leeway_deg", "pitch_deg", "fly_mm")
FOIL_OUTPUTS = ("lift_n", "drag_n", "side_n")
GRID_LEVELS_MAX = 12   # inputs with more distinct levels in the data get an even grid ...
GRID_LEVELS = 7        # ... of this many levels over the validity box


def foil_information(foil, candidates: np.ndarray) -> DCriterion:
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
        quantities.append(key)
        rows.append((jac / sigma[:, None]) @ whitening(cov))
    return DCriterion(tuple(quantities), tuple(rows))


def whitening(cov: np.ndarray) -> np.ndarray:
    """``L`` with ``L L^T = cov`` (Cholesky; a small ridge keeps it defined for a parameter held at a bound).

    Only used inside a design, never stored: the choice of factor does not change any criterion.
    """
    return np.linalg.cholesky(cov + 1e-300 * np.eye(cov.shape[0]))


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
    parameters. The same figure as :meth:`DCriterion.reduction` predicts.
    """
    logdet, dims = 0.0, 0
    for key, c0 in before.items():
        logdet += np.linalg.slogdet(np.asarray(after[key]))[1] - np.linalg.slogdet(np.asarray(c0))[1]
        dims += np.asarray(c0).shape[0]
    return 1.0 - math.exp(logdet / dims)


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


def design_foil(pack, *, name: str, runs: int, candidates: np.ndarray | None = None):
    """D-optimal augmentation of one foil's CFD matrix by ``runs`` new cases (see the module docstring)."""
    foil = pack.foil(name)
    candidates = foil_candidates(pack, name=name, candidates=candidates)
    check_runs(runs, candidates.shape[0])
    return augment(model=f"foil/{name}", info=foil_information(foil, candidates), candidates=candidates,
                   scaled=foil.validity.scale(candidates), inputs=FOIL_INPUTS, runs=runs)


def foil_candidates(pack, *, name: str, candidates: np.ndarray | None = None) -> np.ndarray:
    """The default grid of candidates of a foil, or ``candidates`` checked against its validity range."""
    foil = pack.foil(name)
    if candidates is None:
        return grid_candidates(validity=foil.validity, existing=_existing_foil_cases(pack, name))
    return checked_candidates(candidates, validity=foil.validity, inputs=FOIL_INPUTS, model=f"foil/{name}")


def _existing_foil_cases(pack, name: str) -> np.ndarray:
    """Inputs of every fitted case of the foil (its QA document, numpy only): these are not candidates."""
    cases = pack.qa(f"foil/{name}")["cases"]
    return np.column_stack([np.asarray(cases[c], dtype=float) for c in FOIL_INPUTS])
