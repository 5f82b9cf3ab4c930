"""Numpy-only numerics shared by every model a pack stores.

This module is imported by the pack reader, so it must never import SciPy,
scikit-learn, cvxpy or trimesh: a pack has to evaluate with numpy alone.

B-splines are evaluated with the local-support recurrence of de Boor (The NURBS
Book, algorithms A2.1-A2.2): for each point only the ``k + 1`` basis functions
of degree ``k`` that are non-zero there are formed, so a tensor product over
``d`` inputs costs ``(k + 1)**d`` products per point whatever the grid size.
Outside the knot range the end polynomials are continued (as SciPy's
``BSpline(extrapolate=True)``); whether that is allowed is decided by the
caller's validity check, not here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from .hullcells import HullCells

#: How far ``extrapolate=True`` may go, in widths of the validity range beyond
#: its nearer end. Generous (the VPP's solver probes a few widths out), yet it
#: keeps 1e308 and the like from overflowing the splines into inf and NaN.
MAX_EXTRAPOLATION = 100.0

#: The hull test goes through a :class:`hullcells.HullCells` tree (built once per validity range, on
#: the first call whose plain test would cost more than this many point-facet products) for calls
#: of at least ``CELL_TREE_MIN_POINTS`` points; smaller calls (the VPP's ~14) test every facet.
CELL_TREE_MIN_WORK = 1 << 22
CELL_TREE_MIN_POINTS = 64
#: A point is outside the hull when any facet has ``a . s + b`` above this (scaled inputs); the plain
#: test and the cell tree must use the same figure to give the same answers.
FACET_TOLERANCE = 1e-7

# Points per chunk in tensor evaluation: bounds the (n, (k+1)**d, n_out) gather.
_CHUNK = 16384


class OutOfRangeError(ValueError):
    """An evaluation point lies outside a model's validity range."""


class FlaggedArray(np.ndarray):
    """An ndarray that carries the boolean mask of extrapolated points.

    Returned by evaluations called with ``extrapolate=True``; ``.extrapolated``
    is True where the point lay outside the model's validity range.
    """

    extrapolated: np.ndarray

    def __new__(cls, values: np.ndarray, extrapolated: np.ndarray) -> "FlaggedArray":
        obj = np.asarray(values).view(cls)
        mask = np.asarray(extrapolated, dtype=bool)
        # An own copy either way; broadcast_to only when the mask's shape differs (its cost per call).
        obj.extrapolated = mask.copy() if mask.shape == obj.shape else np.broadcast_to(mask, obj.shape).copy()
        return obj

    def __array_finalize__(self, obj) -> None:  # keeps the attribute on views
        if obj is not None:
            self.extrapolated = getattr(obj, "extrapolated", None)


class Evaluation(dict):
    """A mapping of output name to array, plus the ``extrapolated`` mask."""

    def __init__(self, values: Mapping[str, np.ndarray], extrapolated: np.ndarray):
        super().__init__(values)
        self.extrapolated = np.asarray(extrapolated, dtype=bool)


# --------------------------------------------------------------------------- #
# B-spline basis
# --------------------------------------------------------------------------- #
def find_span(x: np.ndarray, knots: np.ndarray, degree: int) -> np.ndarray:
    """Index ``i`` of the knot interval ``[t_i, t_{i+1})`` holding each ``x``.

    Clamped to the interior intervals ``degree .. n_basis - 1`` so that points
    at (or beyond) the ends use the end polynomial pieces.
    """
    n_basis = knots.size - degree - 1
    span = np.searchsorted(knots, x, side="right") - 1
    # minimum/maximum rather than np.clip: the same integers without clip's Python-level wrapper.
    return np.minimum(np.maximum(span, degree), n_basis - 1)


def local_basis(x: np.ndarray, knots: np.ndarray, degree: int, span: np.ndarray) -> np.ndarray:
    """The ``degree + 1`` non-zero basis values at each point, shape ``(n, degree + 1)``.

    Column ``r`` belongs to basis function ``span - degree + r``.

    The triangle of The NURBS Book's A2.2 is formed one degree at a time over
    all its columns at once (a handful of array operations per degree instead
    of one per basis function): the VPP calls this with ~14 points, where the
    cost is the count of numpy calls, not the arithmetic. Each value is the
    same sum of the same two products as in A2.2 (``a + b == b + a`` exactly
    in IEEE arithmetic), so the results are bit for bit those of the
    one-function-at-a-time loop.
    """
    n = x.shape[0]
    basis = np.ones((n, 1))
    if degree == 0:
        return basis
    steps = np.arange(1, degree + 1)
    left = x[:, None] - knots[span[:, None] + 1 - steps]    # left[:, j - 1] = x - t[span + 1 - j]
    right = knots[span[:, None] + steps] - x[:, None]       # right[:, j - 1] = t[span + j] - x
    for j in range(1, degree + 1):
        # Column r of this degree: right_{r+1} temp_r + left_{j-r} temp_{r-1}, temp_r = N_r / (right_{r+1} + left_{j-r}).
        left_rev = left[:, j - 1::-1] if j > 1 else left[:, :1]
        temp = basis / (right[:, :j] + left_rev)
        nxt = np.empty((n, j + 1))
        nxt[:, :j] = right[:, :j] * temp
        nxt[:, j] = left_rev[:, -1] * temp[:, -1]
        nxt[:, 1:j] += left_rev[:, :-1] * temp[:, :-1]
        basis = nxt
    return basis


def local_basis_derivative(x: np.ndarray, knots: np.ndarray, degree: int, span: np.ndarray) -> np.ndarray:
    """First derivative of the ``degree + 1`` non-zero basis functions at each point."""
    if degree == 0:
        return np.zeros((x.shape[0], 1))
    lower = local_basis(x, knots, degree - 1, span)  # functions span-degree+1 .. span
    padded = np.zeros((x.shape[0], degree + 2))
    padded[:, 1:-1] = lower
    out = np.empty((x.shape[0], degree + 1))
    for r in range(degree + 1):
        j = span - degree + r
        d1 = knots[j + degree] - knots[j]
        d2 = knots[j + degree + 1] - knots[j + 1]
        # A zero-length support only occurs with repeated knots, where the
        # matching lower-degree function is identically zero.
        a = np.divide(padded[:, r], d1, out=np.zeros_like(d1, dtype=float), where=d1 > 0)
        b = np.divide(padded[:, r + 1], d2, out=np.zeros_like(d2, dtype=float), where=d2 > 0)
        out[:, r] = degree * (a - b)
    return out


@dataclass(frozen=True)
class TensorBSpline:
    """A tensor-product B-spline ``R^d -> R^m`` stored as knots and coefficients.

    Parameters
    ----------
    knots : sequence of 1-D arrays, one per input
        Full knot vectors (boundary knots repeated ``degree + 1`` times).
    degrees : sequence of int, one per input
    coefficients : ndarray, shape ``(n_1, ..., n_d, m)``
        ``n_i = len(knots[i]) - degrees[i] - 1``.
    """

    knots: tuple
    degrees: tuple
    coefficients: np.ndarray

    def __post_init__(self) -> None:
        knots = tuple(np.asarray(k, dtype=float) for k in self.knots)
        degrees = tuple(int(k) for k in self.degrees)
        coef = np.asarray(self.coefficients, dtype=float)
        if len(knots) != len(degrees) or coef.ndim != len(knots) + 1:
            raise ValueError("TensorBSpline: knots, degrees and coefficient dimensions disagree")
        for i, (t, k) in enumerate(zip(knots, degrees)):
            if coef.shape[i] != t.size - k - 1:
                raise ValueError(f"TensorBSpline: input {i} has {coef.shape[i]} coefficients, "
                                 f"knots and degree give {t.size - k - 1}")
            if np.any(np.diff(t) < 0):
                raise ValueError(f"TensorBSpline: knots of input {i} are not sorted")
        object.__setattr__(self, "knots", knots)
        object.__setattr__(self, "degrees", degrees)
        object.__setattr__(self, "coefficients", coef)
        # What every evaluation needs, formed once (a VPP call evaluates ~14 points, where set-up
        # dominates): the coefficients as one contiguous (terms, m) table, the flat strides of the
        # coefficient grid and the local index offsets 0..k of each input.
        object.__setattr__(self, "_flat_coef", np.ascontiguousarray(coef.reshape(-1, coef.shape[-1])))
        object.__setattr__(self, "_strides", tuple(int(x) for x in np.cumprod((1,) + coef.shape[-2::-1])[:-1][::-1]))
        object.__setattr__(self, "_offsets", tuple(np.arange(k + 1) for k in degrees))

    @property
    def n_inputs(self) -> int:
        return len(self.knots)

    @property
    def n_outputs(self) -> int:
        return self.coefficients.shape[-1]

    def evaluate(self, points: np.ndarray, gradient: bool = False):
        """Values at ``points`` (shape ``(n, d)``), shape ``(n, m)``.

        With ``gradient=True`` also returns the Jacobian, shape ``(n, m, d)``.
        """
        points = np.atleast_2d(np.asarray(points, dtype=float))
        n = points.shape[0]
        values = np.empty((n, self.n_outputs))
        jac = np.empty((n, self.n_outputs, self.n_inputs)) if gradient else None
        for start in range(0, n, _CHUNK):
            sl = slice(start, min(start + _CHUNK, n))
            v, g = self._evaluate_chunk(points[sl], gradient)
            values[sl] = v
            if gradient:
                jac[sl] = g
        return (values, jac) if gradient else values

    def _evaluate_chunk(self, pts: np.ndarray, gradient: bool):
        return self._contract(self._local_terms(pts, gradient), gradient)

    def _local_terms(self, pts: np.ndarray, gradient: bool):
        """Flat coefficient index and weight of every local tensor term, ``(n, terms)`` each,
        and with ``gradient`` the weights of the derivative along each input."""
        bases, derivs, flat_idx = self._local_factors(pts, gradient)
        weight = _tensor_weights(bases)
        dweights = [_tensor_weights([derivs[i] if i == j else bases[i] for i in range(len(bases))])
                    for j in range(len(bases) if gradient else 0)]
        return flat_idx, weight, dweights

    def _local_factors(self, pts: np.ndarray, derivatives: bool):
        """Per input the local basis and, with ``derivatives``, its derivative ``(n, k + 1)``; and the
        flat coefficient index of every local tensor term ``(n, terms)``."""
        n = pts.shape[0]
        bases, derivs, index = [], [], []
        for i in range(self.n_inputs):
            x, t, k = pts[:, i], self.knots[i], self.degrees[i]
            span = find_span(x, t, k)
            bases.append(local_basis(x, t, k, span))
            if derivatives:
                derivs.append(local_basis_derivative(x, t, k, span))
            index.append((span - k)[:, None] + self._offsets[i][None, :])
        # The first input's terms as they are: 0 + i s is exact.
        strides = self._strides
        flat_idx = index[0] * strides[0]
        for i in range(1, self.n_inputs):
            flat_idx = (flat_idx[:, :, None] + index[i][:, None, :] * strides[i]).reshape(n, -1)
        return bases, derivs, flat_idx

    def _contract(self, terms, gradient: bool):
        flat_idx, weight, dweights = terms
        gathered = self._flat_coef[flat_idx]  # (n, terms, m)
        values = np.einsum("nt,ntm->nm", weight, gathered)
        if not gradient:
            return values, None
        jac = np.empty((weight.shape[0], self.n_outputs, self.n_inputs))
        for j, w in enumerate(dweights):
            jac[:, :, j] = np.einsum("nt,ntm->nm", w, gathered)
        return values, jac

    def mixed_partial(self, points: np.ndarray, i: int, j: int) -> np.ndarray:
        """``d^2 s / dx_i dx_j`` at ``points`` (``i != j``), shape ``(n, m)``: the term a linear
        continuation beyond the knots needs in its gradient (pipeline/pack/models/hull.py)."""
        if i == j:
            raise ValueError("TensorBSpline.mixed_partial: i and j must differ (a pure second derivative)")
        bases, derivs, flat_idx = self._local_factors(np.atleast_2d(np.asarray(points, dtype=float)), True)
        weight = _tensor_weights([derivs[a] if a in (i, j) else bases[a] for a in range(len(bases))])
        return np.einsum("nt,ntm->nm", weight, self._flat_coef[flat_idx])

    def same_basis(self, other: "TensorBSpline") -> bool:
        """Whether ``other`` has this spline's knots and degrees (so one basis evaluation serves both)."""
        return self.degrees == other.degrees and all(
            a.shape == b.shape and np.array_equal(a, b) for a, b in zip(self.knots, other.knots))


    def to_dict(self) -> dict:
        return {
            "degrees": list(self.degrees),
            "knots": [t.tolist() for t in self.knots],
            "coefficient_shape": list(self.coefficients.shape),
            "coefficients": self.coefficients.ravel().tolist(),
        }

    @classmethod
    def from_dict(cls, doc: Mapping) -> "TensorBSpline":
        coef = np.asarray(doc["coefficients"], dtype=float).reshape(doc["coefficient_shape"])
        return cls(tuple(doc["knots"]), tuple(doc["degrees"]), coef)


def _tensor_weights(factors) -> np.ndarray:
    """Row-wise outer product of per-input factors ``(n, k_i + 1)``, flattened to ``(n, terms)`` in the
    coefficients' order. The first input's factors as they are: 1 * B is exact."""
    weight = factors[0]
    for f in factors[1:]:
        weight = (weight[:, :, None] * f[:, None, :]).reshape(weight.shape[0], -1)
    return weight


def evaluate_shared(splines: Sequence[TensorBSpline], points: np.ndarray, gradient: bool = False) -> list:
    """``[s.evaluate(points, gradient) for s in splines]`` for splines of one basis (:meth:`TensorBSpline.same_basis`).

    The basis is evaluated once and contracted with each spline's own
    coefficients: the same operations as separate calls, so bit for bit the
    same values, for the price of one basis set-up (the aero reader's five
    smoothed curves share their knots).
    """
    first = splines[0]
    if not all(first.same_basis(s) for s in splines[1:]):
        raise ValueError("evaluate_shared: the splines do not share knots and degrees")
    points = np.atleast_2d(np.asarray(points, dtype=float))
    n = points.shape[0]
    out = [np.empty((n, s.n_outputs)) for s in splines]
    jac = [np.empty((n, s.n_outputs, s.n_inputs)) for s in splines] if gradient else None
    for start in range(0, n, _CHUNK):
        sl = slice(start, min(start + _CHUNK, n))
        terms = first._local_terms(points[sl], gradient)
        for i, s in enumerate(splines):
            out[i][sl], g = s._contract(terms, gradient)
            if gradient:
                jac[i][sl] = g
    return list(zip(out, jac)) if gradient else out

# --------------------------------------------------------------------------- #
# Validity ranges
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class Validity:
    """Where a model may be evaluated: a box, optionally cut to the data's convex hull.

    The hull is stored as half-spaces ``A @ x_scaled + b <= 0`` (Qhull's
    ``equations``) in coordinates scaled to the unit box, so a reader needs
    no SciPy to test it.
    """

    names: tuple
    lower: np.ndarray
    upper: np.ndarray
    hull_equations: np.ndarray | None = None
    tolerance: float = 1e-9

    def __post_init__(self) -> None:
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "lower", np.asarray(self.lower, dtype=float))
        object.__setattr__(self, "upper", np.asarray(self.upper, dtype=float))
        if self.hull_equations is not None:
            object.__setattr__(self, "hull_equations", np.asarray(self.hull_equations, dtype=float))
        # Formed once, not per call (the VPP checks ~14 points at a time): the widths and the
        # half-spaces' normals and offsets, as the views the per-call code used to take.
        object.__setattr__(self, "_span", np.where(self.upper > self.lower, self.upper - self.lower, 1.0))
        eq = self.hull_equations
        object.__setattr__(self, "_facets", (eq[:, :-1], eq[:, -1]) if eq is not None and eq.size else None)

    def scale(self, points: np.ndarray) -> np.ndarray:
        return (points - self.lower) / self._span

    def outside(self, points: np.ndarray) -> np.ndarray:
        """Boolean mask, True where a point (row of ``points``) lies outside."""
        return self._outside_scaled(self.scale(np.atleast_2d(points)))

    def _outside_scaled(self, s: np.ndarray) -> np.ndarray:
        out = np.any((s < -self.tolerance) | (s > 1 + self.tolerance), axis=1)
        if self._facets is None:
            return out
        tree = self._cell_tree(s.shape[0])
        if tree is not None:
            # NaN rows pass the box and, as in the plain test, every facet (NaN > tol is False):
            # they stay False without a cell to look up.
            inside_box = np.flatnonzero(~out & np.isfinite(s).all(axis=1))
            out[inside_box] = tree.outside(s[inside_box])
        else:
            a, b = self._facets
            # Chunked: a 5-D hull of scattered points has ~10^4 facets, and
            # (points x facets) at once would need gigabytes for 10^5 points.
            step = max(1, (1 << 22) // a.shape[0])
            for start in range(0, s.shape[0], step):
                sl = slice(start, start + step)
                out[sl] |= np.any(s[sl] @ a.T + b > FACET_TOLERANCE, axis=1)
        return out

    def _cell_tree(self, n_points: int) -> HullCells | None:
        """The hull's cell tree if a call of ``n_points`` should use it (built on first need), else None.

        Its answer is the plain facet test's for every point (:mod:`hullcells`); it only saves work.
        """
        if n_points < CELL_TREE_MIN_POINTS:
            return None
        tree = self.__dict__.get("_tree")
        if tree is None:
            a, b = self._facets
            if n_points * a.shape[0] < CELL_TREE_MIN_WORK:
                return None
            tree = HullCells(normals=a, offsets=b, tolerance=FACET_TOLERANCE, box_tolerance=self.tolerance)
            object.__setattr__(self, "_tree", tree)
        return tree

    def check(self, points: np.ndarray, extrapolate: bool, model: str) -> np.ndarray:
        """Raise :class:`OutOfRangeError` for points outside, unless ``extrapolate``.

        Non-finite points (NaN compares as inside every box) and, even with
        ``extrapolate``, points farther than :data:`MAX_EXTRAPOLATION` box
        widths from the box always raise: a polynomial continued that far
        means nothing, and near 1e308 it overflows to inf or NaN.

        Returns the mask of points outside (all False when it did not raise
        with ``extrapolate=False``).
        """
        points = np.atleast_2d(np.asarray(points, dtype=float))
        scaled = self._refuse_unusable(points, model)
        mask = self._outside_scaled(scaled)
        if mask.any() and not extrapolate:
            points = np.atleast_2d(points)
            first = int(np.flatnonzero(mask)[0])
            where = ", ".join(f"{n}={v:g}" for n, v in zip(self.names, points[first]))
            ranges = ", ".join(f"{n} in [{lo:g}, {hi:g}]"
                               for n, lo, hi in zip(self.names, self.lower, self.upper))
            hull = " and the data's convex hull" if self.hull_equations is not None else ""
            raise OutOfRangeError(
                f"{model}: {int(mask.sum())} point(s) outside the validity range "
                f"({ranges}{hull}); first at {where}. Pass extrapolate=True to "
                f"evaluate anyway (the result is then marked).")
        return mask

    def _refuse_unusable(self, points: np.ndarray, model: str) -> np.ndarray:
        """Raise for non-finite points and points too far out; return the points scaled to the box."""
        finite = np.isfinite(points)
        if not finite.all():
            row, col = (int(i[0]) for i in np.nonzero(~finite))
            raise OutOfRangeError(f"{model}: {self.names[col]}={float(points[row, col])!r} is not a finite number "
                                  f"(point {row}); no model evaluates there, not even with extrapolate=True")
        with np.errstate(over="ignore", invalid="ignore"):
            scaled = self.scale(points)
            far = np.abs(scaled - 0.5) > 0.5 + MAX_EXTRAPOLATION
        if far.any():
            row, col = (int(i[0]) for i in np.nonzero(far))
            lo, hi = self.lower[col], self.upper[col]
            raise OutOfRangeError(f"{model}: {self.names[col]}={points[row, col]:g} lies more than "
                                  f"{MAX_EXTRAPOLATION:g} widths of its range [{lo:g}, {hi:g}] outside it "
                                  f"(point {row}); refused even with extrapolate=True")
        return scaled

    def to_dict(self) -> dict:
        doc = {"inputs": list(self.names), "lower": self.lower.tolist(), "upper": self.upper.tolist()}
        if self.hull_equations is not None:
            doc["hull_equations"] = self.hull_equations.tolist()
        return doc

    @classmethod
    def from_dict(cls, doc: Mapping) -> "Validity":
        eq = doc.get("hull_equations")
        return cls(tuple(doc["inputs"]), np.asarray(doc["lower"]), np.asarray(doc["upper"]),
                   None if eq is None else np.asarray(eq))


def broadcast_inputs(names: Sequence[str], values: Sequence) -> tuple[np.ndarray, tuple]:
    """Broadcast named inputs to one shape; return ``(points (n, d), shape)``.

    Raises :class:`OutOfRangeError` (a ValueError) naming the input when a
    value is not finite: NaN lies in no validity range.
    """
    arrays = [np.asarray(v, dtype=float) for v in values]
    shape = arrays[0].shape
    if any(a.shape != shape for a in arrays):
        _refuse_non_finite(names, arrays)
        arrays = np.broadcast_arrays(*arrays)
        shape = arrays[0].shape
    # Inputs of one shape (the VPP's batches) skip broadcast_arrays; one finite test of all points
    # replaces one per input, which only runs to name the culprit.
    pts = np.stack([a.ravel() for a in arrays], axis=1)
    if not np.isfinite(pts).all():
        _refuse_non_finite(names, arrays)
    return pts, shape


def _refuse_non_finite(names: Sequence[str], arrays: Sequence[np.ndarray]) -> None:
    """Raise :class:`OutOfRangeError` naming the first input that holds a non-finite value."""
    for name, a in zip(names, arrays):
        if not np.all(np.isfinite(a)):
            raise OutOfRangeError(f"{name}: inputs must be finite numbers, not {float(a[~np.isfinite(a)].flat[0])!r}")
