"""The VPP's small-batch kinematics (vpp/physics.py, vpp/jets.py) against numpy's own cross product and rotation matrices."""

from __future__ import annotations

import numpy as np
import pytest

from coefpack.vpp import jets, physics


def test_cross_is_numpys_cross_for_rows_and_a_fixed_vector():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(14, 3)), rng.normal(size=(14, 3))
    assert np.allclose(jets.cross(a, b), np.cross(a, b), rtol=1e-15, atol=1e-15)
    assert np.allclose(jets.cross(a[0], b), np.cross(a[0], b), rtol=1e-15, atol=1e-15)


@pytest.mark.parametrize("side", [1, -1])
def test_rotations_are_heel_about_x_then_leeway_about_z(side):
    heel, leeway = np.array([0.0, 10.0, -25.0, 3.0]), np.array([0.0, 2.0, 5.0, -1.5])
    R, hm = physics.rotations(side, heel, leeway)
    for i, (p, l) in enumerate(zip(np.radians(heel), np.radians(leeway))):
        rx = np.array([[1, 0, 0], [0, np.cos(p), side * np.sin(p)], [0, -side * np.sin(p), np.cos(p)]])
        rz = np.array([[np.cos(l), side * np.sin(l), 0], [-side * np.sin(l), np.cos(l), 0], [0, 0, 1]])
        assert np.allclose(hm[i], rz, rtol=0, atol=1e-15)
        assert np.allclose(R[i], rz @ rx, rtol=0, atol=1e-15)
        assert np.allclose(R[i] @ R[i].T, np.eye(3), atol=1e-15) and np.isclose(np.linalg.det(R[i]), 1.0)
