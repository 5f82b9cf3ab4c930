"""Reader of ``surface/<sweep>`` model documents: response surfaces of a sweep.

A sweep (panel/BEM or CFD runs over trim controls, see docs/raw-data.md) is
stored as one or more *parts*, each covering some of the declared outputs in
one of three numeric forms:

``tensor_spline``
    An interpolating tensor-product B-spline on the full grid of stations,
    stored as :class:`numerics.TensorBSpline` (knots in the inputs' own units).
``rbf``
    A radial-basis interpolant ``s(x) = sum_j w_j phi(eps |u - c_j|) + P(u)``
    in the scaled coordinates ``u = (x - input_offset) / input_scale``, with a
    polynomial tail ``P(u) = sum_k a_k prod_i ((u_i - tail_shift_i) /
    tail_scale_i) ** e_ki`` (SciPy ``RBFInterpolator``'s parametrisation).
``polynomial``
    A polynomial ``sum_k a_k prod_i u_i ** e_ki`` in the scaled coordinates
    ``u = (x - input_offset) / input_scale`` (the fitter maps the data to
    ``[-1, 1]``).
``pu_rbf``
    Local ``rbf`` interpolants blended by a smooth partition of unity over a
    grid of cells, for sweeps too large for one global system
    (``surface_local.py``).

A part lists the outputs it covers; where several parts list the same output
their values (and gradients) add -- a polynomial trend plus an RBF
interpolant of its residuals is stored that way. Every form has an analytic
gradient. This module imports numpy and
``numerics`` only, so a pack evaluates where SciPy and scikit-learn cannot be
imported.

Units: inputs and outputs are in the units of the document's ``units`` map
(column-name suffixes: ``awa_deg`` in degrees, coefficients dimensionless);
gradients are in output unit per input unit (e.g. ``1/deg`` for ``awa_deg``).
Moments are about the VPP origin given in ``moments.about_m`` (boat axes: x
forward, y to port, z up; right-handed), see
:func:`coefpack.pipeline.stages.sweeps.transfer_moments`.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from .. import numerics
from . import FAMILY, surface_local, surface_smooth
from .surface_tensor import CellContraction
from .surface_rbf import WORK_FLOATS, RBFPart, monomials

#: Version of the ``surface`` document layout this reader understands.
FORM_VERSION = 1

# --------------------------------------------------------------------------- #
# Parts: one numeric form covering some outputs. evaluate(points (n, d), gradient)
# returns values (n, m_part) and, with gradient, the Jacobian (n, m_part, d).
# --------------------------------------------------------------------------- #
class _SplinePart:
    form = "tensor_spline"

    def __init__(self, doc: Mapping, n_inputs: int):
        self.spline = numerics.TensorBSpline.from_dict(doc["spline"])
        if self.spline.n_inputs != n_inputs:
            raise ValueError("surface: tensor_spline part has the wrong number of inputs")
        self.cells = CellContraction(self.spline)
        # Blocks of points bound the per-axis basis arrays and the sort; CellContraction bounds the
        # term-by-term gathers and each cell's products itself.
        self.chunk = max(1, WORK_FLOATS // (sum(self.cells.widths) * (1 + n_inputs)))

    def evaluate(self, points: np.ndarray, gradient: bool):
        n, m = points.shape[0], self.spline.n_outputs
        values = np.empty((n, m))
        jac = np.empty((n, m, points.shape[1])) if gradient else None
        for s in range(0, n, self.chunk):
            sl = slice(s, min(s + self.chunk, n))
            v, g = self.cells.evaluate(points[sl], gradient)
            values[sl] = v
            if gradient:
                jac[sl] = g
        return values, jac


class _PolynomialPart:
    form = "polynomial"

    def __init__(self, doc: Mapping, n_inputs: int):
        self.offset = np.asarray(doc["input_offset"], dtype=float)
        self.scale = np.asarray(doc["input_scale"], dtype=float)
        self.exponents = np.asarray(doc["exponents"], dtype=np.int64).reshape(-1, n_inputs)
        self.coefficients = np.asarray(doc["coefficients"], dtype=float).reshape(
            self.exponents.shape[0], len(doc["outputs"]))
        self.chunk = max(1, WORK_FLOATS // (self.exponents.shape[0] * (n_inputs + 1)))

    def evaluate(self, points: np.ndarray, gradient: bool):
        n, d = points.shape
        m = self.coefficients.shape[1]
        values = np.empty((n, m))
        jac = np.empty((n, m, d)) if gradient else None
        for s in range(0, n, self.chunk):
            sl = slice(s, min(s + self.chunk, n))
            u = (points[sl] - self.offset) / self.scale
            mono, dmono = monomials(u, self.exponents, gradient)
            values[sl] = mono @ self.coefficients
            if gradient:
                # one matrix product over every (point, input) row: einsum's loop was 5 times the values'
                k = dmono.shape[0]
                rows = np.ascontiguousarray(dmono.transpose(0, 2, 1)).reshape(k * d, -1) @ self.coefficients
                jac[sl] = rows.reshape(k, d, m).transpose(0, 2, 1) / self.scale
        return values, jac


_PARTS = {cls.form: cls for cls in (_SplinePart, RBFPart, _PolynomialPart)}
_PARTS.update(surface_smooth.PARTS)  # gp, varying
_PARTS.update(surface_local.PARTS)  # pu_rbf

# What two RBF parts must share to be evaluated as one (the distances are the cost).
_RBF_SHARED = ("kernel", "epsilon", "input_offset", "input_scale", "centers", "tail_exponents",
               "tail_shift", "tail_scale")


def _merge_rbf_parts(parts: Sequence[Mapping]) -> list:
    """RBF parts on the same centres and scaling joined into one, other parts as they are.

    The stage writes one RBF part per chosen candidate, e.g. the residual
    interpolants of a degree-2 and a degree-4 trend: same centres, different
    weights. Joined, the point-to-centre distances are computed once; each
    output's values are the same sums as before.
    """
    out = []
    for pdoc in parts:
        if pdoc.get("form") == "rbf" and "weight" not in pdoc:
            for i, prev in enumerate(out):
                if prev.get("form") == "rbf" and all(prev[k] == pdoc[k] for k in _RBF_SHARED):
                    out[i] = dict(prev, outputs=list(prev["outputs"]) + list(pdoc["outputs"]),
                                  weights=[a + b for a, b in zip(prev["weights"], pdoc["weights"])],
                                  tail_coefficients=[a + b for a, b in zip(prev["tail_coefficients"],
                                                                           pdoc["tail_coefficients"])])
                    break
            else:
                out.append(pdoc)
        else:
            out.append(pdoc)
    return out


class ResponseSurface:
    """Response surfaces of one sweep: every declared output over the declared inputs.

    Build it with :meth:`from_dict` from a ``surface/<sweep>`` model document.
    All evaluation methods take the inputs as keyword arrays (broadcast
    together), check them against :attr:`validity` (the data's box and, for
    partial grids and scattered points, its convex hull) and raise
    :class:`numerics.OutOfRangeError` outside it unless ``extrapolate=True``,
    in which case the result carries the ``extrapolated`` mask.

    Attributes
    ----------
    name : str
        Sweep name (``bem-sails``).
    inputs, outputs : tuple of str
        Declared input and output columns, in the sweep's order.
    units : dict
        Unit of every input and output (``"deg"``, ``"1"`` ...).
    validity : numerics.Validity
    moments : dict
        Where the moment outputs are taken about (``about_m``, boat axes, m)
        and how they were transferred there.
    families : dict
        Output name -> stored form (``tensor_spline``, ``rbf``, ``polynomial``,
        or ``polynomial+rbf`` for a trend with interpolated residuals).
    """

    kind = "surface"

    def __init__(self, name: str, inputs: Sequence[str], outputs: Sequence[str], units: Mapping,
                 validity: numerics.Validity, parts: Sequence, moments: Mapping | None = None,
                 std: Mapping | None = None):
        self.name = str(name)
        #: Output -> callable ``points (n, d) -> (n,)``: prediction standard deviation.
        self._std = dict(std or {})
        self.inputs = tuple(inputs)
        self.outputs = tuple(outputs)
        self.units = dict(units)
        self.validity = validity
        self.moments = dict(moments or {})
        self._parts = list(parts)  # (part, output column indices)
        covered = set()
        self.families = {}
        for p, idx in self._parts:
            covered.update(int(i) for i in idx)
            for i in idx:
                prev = self.families.get(self.outputs[i])
                self.families[self.outputs[i]] = p.form if prev is None else f"{prev}+{p.form}"
        if covered != set(range(len(self.outputs))):
            raise ValueError(f"surface/{self.name}: parts do not cover every output")
        self.families = {o: self.families[o] for o in self.outputs}

    # ------------------------------------------------------------------ I/O
    @classmethod
    def from_dict(cls, doc: Mapping) -> "ResponseSurface":
        """Load a ``surface`` model document (see docs/pack-format.md).

        Raises
        ------
        ValueError
            If the document is not a ``surface`` document of a known version.
        """
        FAMILY["surface"].check_header(doc)
        inputs, outputs = list(doc["inputs"]), list(doc["outputs"])
        validity = numerics.Validity.from_dict(doc["validity"])
        if list(validity.names) != inputs:
            raise ValueError(f"surface/{doc['name']}: validity inputs differ from the inputs")
        parts = []
        for pdoc in _merge_rbf_parts(doc["parts"]):
            form = pdoc.get("form")
            if form not in _PARTS:
                raise ValueError(f"surface/{doc['name']}: unknown part form {form!r}")
            idx = np.array([outputs.index(o) for o in pdoc["outputs"]], dtype=np.int64)
            part = _PARTS[form](pdoc, len(inputs))
            part.weight = float(pdoc.get("weight", 1.0))  # members of a mean carry 1 / members
            parts.append((part, idx))
        std = {o: surface_smooth.std_evaluator(sdoc, len(inputs)) for o, sdoc in doc.get("std", {}).items()}
        unknown = sorted(set(std) - set(outputs))
        if unknown:
            raise ValueError(f"surface/{doc['name']}: std of undeclared outputs {unknown}")
        return cls(doc["name"], inputs, outputs, doc.get("units", {}), validity, parts,
                   doc.get("moments"), std)

    # ----------------------------------------------------------- evaluation
    def evaluate(self, points: np.ndarray, gradient: bool = False):
        """Raw evaluation at ``points`` (shape ``(n, n_inputs)``), without the validity check.

        Returns values of shape ``(n, n_outputs)`` and, with ``gradient=True``,
        also the Jacobian ``(n, n_outputs, n_inputs)``. Use :meth:`predict`,
        :meth:`gradient` or :meth:`jacobian` unless the points are known to be
        inside :attr:`validity`.
        """
        points = np.atleast_2d(np.asarray(points, dtype=float))
        n = points.shape[0]
        values = np.zeros((n, len(self.outputs)))
        jac = np.zeros((n, len(self.outputs), len(self.inputs))) if gradient else None
        for part, idx in self._parts:
            v, g = part.evaluate(points, gradient)
            w = getattr(part, "weight", 1.0)
            values[:, idx] += v if w == 1.0 else w * v
            if gradient:
                jac[:, idx, :] += g if w == 1.0 else w * g
        return (values, jac) if gradient else values

    def _points(self, inputs: Mapping, extrapolate: bool):
        missing = [n for n in self.inputs if n not in inputs]
        unknown = sorted(set(inputs) - set(self.inputs))
        if missing or unknown:
            raise TypeError(f"surface/{self.name}: needs inputs {list(self.inputs)}"
                            + (f"; missing {missing}" if missing else "")
                            + (f"; unknown {unknown}" if unknown else ""))
        points, shape = numerics.broadcast_inputs(self.inputs, [inputs[n] for n in self.inputs])
        mask = self.validity.check(points, extrapolate, f"surface/{self.name}")
        return points, shape, mask

    def predict(self, *, extrapolate: bool = False, with_std: bool = False, **inputs) -> numerics.Evaluation:
        """Every declared output at the given inputs.

        Parameters
        ----------
        extrapolate : bool, default False
            Evaluate points outside the validity range instead of raising.
        with_std : bool, default False
            Also return ``<output>_std``, the standard deviation of a new
            observation at the inputs (docs/pack-format.md, surface ``std``).
        **inputs : array_like
            One keyword per declared input, in its unit (``awa_deg=12.0`` ...);
            broadcast together.

        Returns
        -------
        numerics.Evaluation
            Output name -> array of the broadcast shape (moments about the VPP
            origin), with ``.extrapolated`` of the same shape.

        Raises
        ------
        numerics.OutOfRangeError
            A point lies outside the validity range and ``extrapolate`` is False.
        TypeError
            An input is missing or unknown.
        """
        points, shape, mask = self._points(inputs, extrapolate)
        values = self.evaluate(points)
        out = {o: values[:, j].reshape(shape) for j, o in enumerate(self.outputs)}
        if with_std:
            missing = [o for o in self.outputs if o not in self._std]
            if missing:
                raise ValueError(f"surface/{self.name}: the pack stores no prediction std for {missing} "
                                 f"(built by an older coefpack)")
            out.update({f"{o}_std": self._std[o](points).reshape(shape) for o in self.outputs})
        return numerics.Evaluation(out, mask.reshape(shape))

    def predict_std(self, points: np.ndarray) -> np.ndarray:
        """Raw prediction standard deviations at ``points`` ``(n, n_inputs)``, shape ``(n, n_outputs)``,
        without the validity check (the stage's self-check uses it)."""
        points = np.atleast_2d(np.asarray(points, dtype=float))
        return np.column_stack([self._std[o](points) for o in self.outputs])

    def gradient(self, *, extrapolate: bool = False, **inputs) -> numerics.Evaluation:
        """Partial derivatives of every output with respect to every input.

        Same arguments as :meth:`predict`. Returns a :class:`numerics.Evaluation`
        mapping output -> {input -> array of the broadcast shape}, in output
        unit per input unit (``1/deg`` for ``awa_deg``), with ``.extrapolated``.
        """
        points, shape, mask = self._points(inputs, extrapolate)
        _, jac = self.evaluate(points, gradient=True)
        return numerics.Evaluation(
            {o: {x: jac[:, j, i].reshape(shape) for i, x in enumerate(self.inputs)}
             for j, o in enumerate(self.outputs)}, mask.reshape(shape))

    def jacobian(self, *, extrapolate: bool = False, **inputs) -> numerics.FlaggedArray:
        """The Jacobian as one array, shape ``broadcast_shape + (n_outputs, n_inputs)``.

        Rows follow :attr:`outputs`, columns :attr:`inputs`; the array form of
        :meth:`gradient` for optimizers. ``.extrapolated`` has the same shape.
        """
        points, shape, mask = self._points(inputs, extrapolate)
        _, jac = self.evaluate(points, gradient=True)
        full = shape + (len(self.outputs), len(self.inputs))
        return numerics.FlaggedArray(jac.reshape(full), mask.reshape(shape + (1, 1)))

    def __repr__(self) -> str:
        forms = ", ".join(f"{o}: {f}" for o, f in self.families.items())
        return f"ResponseSurface({self.name!r}, inputs={list(self.inputs)}, {forms})"
