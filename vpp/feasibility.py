"""Infeasibility found cheaply, and named (issue 19 item 6, issue 13's leftovers).

A condition with no feasible equilibrium (light air below the foils' lowest
CFD speed, an overpowered rig at the flat bound, a yaw balance the rudder's
data cannot reach) used to run every start of its multistart to the
evaluation budget: SLSQP's line search loops at an infeasible stationary
point of the linearized constraints (Kraft, "A software package for sequential
quadratic programming", DFVLR-FB 88-28, 1988, sec. 2.2: the inconsistent QP is
replaced by its least-squares relaxation, whose steps then shrink to nothing).
Two thirds of a polar's local solves were spent there.

:class:`StallWatch` follows the largest scaled constraint violation of the
iterates of one local solve and ends it when that violation has not fallen
by :data:`STALL_FACTOR` over :data:`STALL_EVALUATIONS` model evaluations
while still above the tolerance. A solve that has once reached the feasible
set is never stopped early, so feasible optima are those of the full budget;
a condition whose every start stalls is reported infeasible, with the
constraint violated most at its least-violation point named (:func:`binding`).
This is the multistart's own evidence found sooner, not a proof: a point is
infeasible when none of its starts finds a balance, as before.
"""

from __future__ import annotations

import math

import numpy as np

#: Model evaluations without progress after which an infeasible local solve is ended.
STALL_EVALUATIONS = 20
#: Progress: the best violation falls below this fraction of what it was.
STALL_FACTOR = 0.9


class StallWatch:
    """Says when the iterates of one local solve have stopped approaching the feasible set.

    Parameters
    ----------
    tolerance : float
        The solver's tolerance on the scaled violation (fraction of ``m g``).
    evaluations, factor : optional
        :data:`STALL_EVALUATIONS`, :data:`STALL_FACTOR`.
    """

    def __init__(self, tolerance: float, *, evaluations: int | None = None, factor: float | None = None):
        self.tolerance = float(tolerance)
        self.evaluations = int(STALL_EVALUATIONS if evaluations is None else evaluations)
        self.factor = float(STALL_FACTOR if factor is None else factor)
        self.best, self.reference, self.since = math.inf, math.inf, 0

    def stalled(self, violation: float) -> bool:
        """Record the violation of a new iterate; ``True`` when the solve should end (still infeasible)."""
        if self.best <= self.tolerance:
            return False          # once feasible, the optimizer runs its course
        self.best = min(self.best, float(violation))
        if self.best < self.factor * self.reference:
            self.reference, self.since = self.best, 0
        else:
            self.since += 1
        return self.best > self.tolerance and self.since >= self.evaluations


def binding(problem, z) -> str:
    """The constraint violated most at ``z``: a residual (N or N m) or an inequality's label, with its value."""
    z2 = np.atleast_2d(np.asarray(z, float))
    out, x = problem.evaluate_rows(z2), problem.states(z2)
    _, eq, ineq = problem.scaled_vectors(out, x)
    labels = [f"{name} = {out[name][0]:.3g}" for name in problem.residuals]
    labels += [f"{label or 'mode ' + str(problem.cond.mode)} (short by {-g[0]:.3g}, scaled)"
               for label, g in problem.inequalities(out, x)]
    worst = np.concatenate([np.abs(eq[0]), np.maximum(-ineq[0], 0.0)])
    return labels[int(np.argmax(worst))]
