"""The convex hull of a foil model's CFD data as half-spaces: the VPP's smooth validity constraint.

Split from :mod:`coefpack.vpp.models` (which re-exports both names): the
readers' ``validity.hull_equations`` (Qhull's facets) reordered to the VPP's
inputs, and a log-sum-exp soft minimum of the face distances that the
optimizer takes as one inequality per foil, with its exact derivative for
:class:`~coefpack.vpp.jets.Jet` inputs.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from . import jets as J


#: Order of a foil model's inputs in :class:`FoilModel` and its ``halfspaces``.
FOIL_INPUTS = ("u_mps", "leeway_deg", "pitch_deg", "fly_mm")


@dataclass(frozen=True)
class Halfspaces:
    """The convex hull of a model's data as ``A s + b <= 0`` in box-scaled inputs ``s = (x - lower) / span``.

    Rows of ``a`` are unit normals in the scaled coordinates (Qhull's
    ``equations``), so ``-(A s + b)`` is the distance inside each face as a
    fraction of the box: the VPP uses it as a smooth inequality constraint.
    """

    lower: np.ndarray
    span: np.ndarray
    a: np.ndarray
    b: np.ndarray

    #: smoothing length of :meth:`margin`, fraction of the box
    TAU = 0.004

    def inside(self, x) -> np.ndarray:
        """``-(A s + b)`` for the rows of ``x`` (inputs in :data:`FOIL_INPUTS` order), ``(n, faces)``."""
        s = (np.atleast_2d(x) - self.lower) / self.span
        # Summed column by column, not ``s @ a.T``: BLAS picks its kernel by the number of rows, so a
        # row's margin would change in the last bit with the rows evaluated beside it (vpp/lockstep.py).
        cols = self._columns
        d = s[:, :1] * cols[0]
        for j in range(1, s.shape[1]):
            d += s[:, j:j + 1] * cols[j]
        d += self.b
        return np.negative(d, out=d)

    @functools.cached_property
    def _columns(self) -> tuple:
        """The face normals' components, one contiguous array per input (:meth:`inside` sums them)."""
        return tuple(np.ascontiguousarray(self.a[:, j]) for j in range(self.a.shape[1]))

    def margin(self, x) -> np.ndarray:
        """Smooth lower bound of the distance inside the hull, ``(n,)``, fraction of the box.

        ``-TAU log sum exp(-d_i / TAU)`` over the faces' distances ``d_i``: one
        smooth constraint instead of one per face (SLSQP's cost grows with the
        number of constraints), never above ``min d_i`` and at most
        ``TAU log(faces)`` below it.
        """
        d = self.inside(J.value(x))
        m = d.min(axis=1)
        # In place, the same operations as -(d - m) / TAU (IEEE negation and division commute):
        # the VPP asks for four hulls per force-model call.
        np.subtract(d, m[:, None], out=d)
        np.divide(d, -self.TAU, out=d)
        e = np.exp(d, out=d)
        total = e.sum(axis=1)
        margin = m - self.TAU * np.log(total)
        if not J.is_jet(x):
            return margin
        # d margin / d d_i = the softmin weight e_i / sum e, and d d_i / d x_j = -a_ij / span_j;
        # summed column by column, like inside(), so that a row's derivative is its own.
        e /= total[:, None]
        grad = [-(e * col).sum(axis=1) / span for col, span in zip(self._columns, self.span)]
        return J.chain(margin, grad, [x[:, j] for j in range(len(grad))])


def halfspaces_of(validity, names) -> Halfspaces | None:
    """The reader's convex-hull half-spaces (``validity.hull_equations``) reordered to ``names``; None without."""
    eq = getattr(validity, "hull_equations", None)
    if eq is None or np.size(eq) == 0:
        return None
    order = [list(validity.names).index(n) for n in names]
    eq = np.asarray(eq, float)
    lo, hi = np.asarray(validity.lower, float)[order], np.asarray(validity.upper, float)[order]
    span = np.where(hi > lo, hi - lo, 1.0)
    return Halfspaces(lo, span, eq[:, :-1][:, order], eq[:, -1])
