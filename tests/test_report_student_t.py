"""The report's Student-t quantile (95 % intervals) against SciPy and against the t table's defining property."""

from __future__ import annotations

import math

import pytest
from scipy import stats

from coefpack.pipeline.report.sections.common import ci95, student_t_central, student_t_quantile


@pytest.mark.parametrize("dof", [1, 2, 3, 4, 5, 7, 10, 11, 30, 31, 120, 1001])
def test_quantile_and_central_probability_match_scipy(dof):
    assert student_t_quantile(0.975, dof) == pytest.approx(stats.t.ppf(0.975, dof), rel=1e-12)
    for t in (0.1, 1.0, 2.5, 8.0):
        assert student_t_central(t, dof) == pytest.approx(stats.t.cdf(t, dof) - stats.t.cdf(-t, dof), rel=1e-12)


def test_closed_forms_of_one_and_two_degrees_of_freedom():
    # dof 1 is Cauchy: quantile tan(pi (p - 1/2)); dof 2: t = (2p - 1) sqrt(2 / (1 - (2p - 1)**2))
    assert student_t_quantile(0.975, 1) == pytest.approx(math.tan(math.pi * 0.475), rel=1e-13)
    a = 0.95
    assert student_t_quantile(0.975, 2) == pytest.approx(a * math.sqrt(2.0 / (1.0 - a * a)), rel=1e-13)
    assert ci95(1.0, 0.5) == pytest.approx((1.0 - 1.959963984540054 * 0.5, 1.0 + 1.959963984540054 * 0.5))
