"""The rbf part's cache-sized chunks (pipeline/pack/models/surface_rbf.py) against SciPy's RBFInterpolator.

The reader evaluates ``CACHE_FLOATS // centres`` points at a time; the sums
over centres are BLAS products whose grouping may follow the chunk's row
count, so values agree with SciPy (the truth: the fitted interpolant) to the
rounding of a sum that cancels, not bit for bit: values to 1e-12 of each
output's magnitude for every chunk size, gradients to 1e-10 between chunk
sizes and to 1e-5 against finite differences.
"""

import numpy as np
import pytest
from scipy.interpolate import RBFInterpolator

from coefpack.pipeline.pack.models.surface_rbf import RBFPart


@pytest.mark.parametrize("kernel, degree, epsilon", [
    ("cubic", 1, 1.0), ("thin_plate_spline", 1, 1.0), ("quintic", 2, 1.0), ("linear", 0, 1.0),
    ("multiquadric", 0, 3.0), ("inverse_multiquadric", 0, 3.0), ("inverse_quadratic", 0, 3.0), ("gaussian", 0, 3.0)])
def test_chunked_rbf_equals_scipy(kernel, degree, epsilon):
    """Every kernel: the squared distances from one matrix product (all but linear) and the differences."""
    rng = np.random.default_rng(3)
    U = rng.random((700, 4))
    Y = np.column_stack([np.sin(3 * U[:, 0]) * U[:, 1], U @ [1.0, -2.0, 0.5, 0.25], np.exp(-U[:, 2] * U[:, 3])])
    fit = RBFInterpolator(U, Y, kernel=kernel, degree=degree, epsilon=epsilon)
    doc = {"outputs": ["a", "b", "c"], "kernel": kernel, "epsilon": epsilon, "input_offset": [0.0] * 4,
           "input_scale": [1.0] * 4, "centers": U.tolist(), "weights": fit._coeffs[:700].tolist(),
           "tail_exponents": fit.powers.tolist(), "tail_shift": fit._shift.tolist(),
           "tail_scale": fit._scale.tolist(), "tail_coefficients": fit._coeffs[700:].tolist()}
    part = RBFPart(doc, 4)
    assert (part._gram is None) == (kernel == "linear")
    P = np.vstack([U[:50], rng.random((1500, 4))])
    want = fit(P)
    scale = np.abs(want).max(axis=0)
    results = []
    for chunk in (1, 7, part.chunk, P.shape[0]):
        part.chunk = chunk
        values, jac = part.evaluate(P, gradient=True)
        assert (np.abs(values - want).max(axis=0) <= 1e-12 * scale).all(), chunk
        results.append(jac)
    for jac in results[1:]:
        assert np.abs(jac - results[0]).max() <= 1e-10 * np.abs(results[0]).max()
    # The gradient itself, against central differences of SciPy's interpolant.
    h = 1e-6
    fd = np.stack([(fit(P[:200] + h * e) - fit(P[:200] - h * e)) / (2 * h) for e in np.eye(4)], axis=-1)
    assert np.abs(results[-1][:200] - fd).max() <= 1e-5 * np.abs(fd).max()
