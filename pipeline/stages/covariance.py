"""Factors of covariance matrices that packs store, chosen to be the same number on every machine.

A pack stores a factor ``F`` with ``F F^T = Cov`` so that a numpy-only reader
gets a prediction's standard deviation as ``||F^T b(x)||``. Any ``F Q`` with
``Q`` orthogonal is such a factor, and an eigen-factor ``V sqrt(S)`` is only
fixed up to the signs of its columns and, where eigenvalues are (nearly)
equal, up to rotations inside their eigenspace: two BLAS kernels then give
factors that are equally right and differ in every digit, which the
cross-machine comparison of packs (docs/reproducibility.md) would call a
change. The symmetric square root ``V sqrt(S) V^T`` is the one factor that is
unique (Higham, "Functions of Matrices", 2008, thm. 1.29) and a continuous
function of ``Cov``, so rounding-level differences in ``Cov`` stay
rounding-level in ``F``.
"""

from __future__ import annotations

import numpy as np

RELATIVE_RANK_FLOOR = 1e-12  # eigenvalues below this fraction of the largest are rounding of a zero


def covariance_factor(cov: np.ndarray) -> np.ndarray:
    """The symmetric square root ``F`` of ``cov`` (``F F^T = cov``, ``F = F^T``), zero eigenvalues dropped."""
    s, v = np.linalg.eigh(0.5 * (cov + cov.T))
    root = np.sqrt(np.where(s > RELATIVE_RANK_FLOOR * max(float(s[-1]), 1e-300), s, 0.0))
    f = (v * root) @ v.T
    return 0.5 * (f + f.T)
