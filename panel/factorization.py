"""How a :class:`coefpack.panel.solver.Solver` factorizes its influence matrix: scipy's LU, reused
over onsets, or numpy's inverse for a one-shot run that then never imports scipy (docs/panel.md
"Factorizations"). Each factorization solves, tells whether the matrix is singular, and gives
the reciprocal condition number in the one norm of ``A^T`` (:func:`coefpack.panel.wake.check_conditioning`).
"""

from __future__ import annotations

import numpy as np

from . import influence


def factorize(aic: np.ndarray):
    """``scipy.linalg.lu_factor`` of ``aic.T`` in place, one BLAS thread.

    ``aic`` (C-ordered, as assembled row block by row block) is overwritten:
    its transpose is a Fortran-ordered view, which LAPACK factorizes without a
    copy. Solve ``aic x = b`` with ``lu_solve(lu, b, trans=1)``.

    The LU runs on one BLAS thread. OpenBLAS's two-thread ``getrf`` of
    n = 2,000 takes 0.06 s against 0.10 s when the machine's second core is
    idle, but 0.12-0.27 s against 0.12 s when it is busy (its threads wait for
    each other at every panel; measured 2026-12-18 on the 2-core bench machine,
    ``bench/bench_panel.py`` records both rates), and its last bits differ from
    the one-thread result: one thread is never slower by more than the idle
    case's 0.04 s and gives the same bits on any load.
    """
    import scipy.linalg as la   # here: a one-shot run solves through numpy (InverseFactors)

    with influence.one_blas_thread():
        return la.lu_factor(aic.T, overwrite_a=True, check_finite=False)


class LUFactors:
    """scipy.linalg's LU of the transposed influence matrix (:func:`factorize`, in place),
    reused by every solve (``lu_solve(..., trans=1)``): trims, sweeps, the twist stage."""

    def __init__(self, aic: np.ndarray):
        self.lu = factorize(aic)

    def solve(self, rhs):
        import scipy.linalg as la

        # One thread, as the factorization: with several right-hand sides (a trim's onsets)
        # OpenBLAS splits the triangular solves over its threads, whose idle spinning then
        # took the second core for 1 s of a 1.4 s twist stage.
        with influence.one_blas_thread():
            return la.lu_solve(self.lu, rhs, trans=1, check_finite=False)

    def singular(self) -> bool:
        """A zero (or 1e-12 relative) pivot: coinciding surfaces or a surface and its wake."""
        diag = np.abs(np.diag(self.lu[0]))
        return bool(not np.all(np.isfinite(diag)) or diag.min() <= 1e-12 * diag.max())

    def rcond(self, norm: float) -> float:
        """LAPACK ``gecon``'s estimate of the reciprocal condition number (one norm of ``A^T``)."""
        import scipy.linalg as la

        return float(la.lapack.dgecon(self.lu[0], norm, norm="1")[0])


class InverseFactors:
    """numpy's inverse of the influence matrix: one matrix product per solve, and no scipy
    import (0.2-0.4 s of a command line's start, docs/panel.md). Three times the LU's flops,
    so for runs of one or a few onsets on small lattices; the condition number is exact."""

    def __init__(self, aic: np.ndarray):
        with influence.one_blas_thread():
            try:
                self.inverse = np.linalg.inv(aic)
            except np.linalg.LinAlgError:
                self.inverse = None

    def solve(self, rhs):
        with influence.one_blas_thread():
            return self.inverse @ rhs

    def singular(self) -> bool:
        # Only an exactly singular matrix (or an inverse that overflowed): unlike LUFactors' 1e-12 pivot
        # test, a nearly coinciding pair of surfaces reaches check_conditioning's limit instead, and is
        # refused as ill-conditioned rather than as coinciding.
        return self.inverse is None or not np.all(np.isfinite(self.inverse))

    def rcond(self, norm: float) -> float:
        """``1 / (||A||_inf ||A^-1||_inf)``: the one norm of ``A^T``, as :class:`LUFactors`."""
        return 1.0 / (norm * float(np.abs(self.inverse).sum(axis=1).max()))


# How a Solver factorizes its influence matrix (``factorization=``): "lu" for a solver reused
# over onsets (the default: trims, sweeps, the twist stage), "inverse" for a one-shot run
# (``coefpack panel`` without --cl), which then never imports scipy.
FACTORIZATIONS = {"lu": LUFactors, "inverse": InverseFactors}
