"""The Biot–Savart kernels against direct quadrature of the line integral.

The fast kernels (panel/influence.py) rewrite the filament formula without
vector components and split the cross product; here each ring's induced
velocity is compared with ``Γ/(4π) ∫ dl × (p − l) / |p − l|³`` summed by
Gauss–Legendre quadrature along every filament, the semi-infinite legs mapped
onto a finite interval.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from coefpack.panel import influence


@lru_cache(maxsize=None)
def _gauss(n: int = 600):
    return np.polynomial.legendre.leggauss(n)


def _segment(p, a, b):
    x, w = _gauss()
    t = 0.5 * (x + 1.0)
    l = a + t[:, None] * (b - a)
    r = p - l
    integrand = np.cross(b - a, r) / np.linalg.norm(r, axis=1)[:, None] ** 3
    return 0.5 * (w[:, None] * integrand).sum(axis=0) / (4 * np.pi)


def _leg(p, a, d):
    # l = a + s d, s = u / (1 - u), ds = du / (1 - u)^2, u in [0, 1)
    x, w = _gauss()
    u = 0.5 * (x + 1.0)
    s = u / (1.0 - u)
    l = a + s[:, None] * d
    r = p - l
    integrand = np.cross(d, r) / np.linalg.norm(r, axis=1)[:, None] ** 3 / (1.0 - u)[:, None] ** 2
    return 0.5 * (w[:, None] * integrand).sum(axis=0) / (4 * np.pi)


def _ring_by_quadrature(p, q, d, i, j):
    """Velocity at ``p`` of ring (i, j) of grid ``q`` with legs ``d``, per unit circulation."""
    nc = q.shape[0] - 1
    v = _segment(p, q[i, j], q[i, j + 1]) + _segment(p, q[i, j + 1], q[i + 1, j + 1]) \
        + _segment(p, q[i + 1, j], q[i, j])
    if i < nc - 1:
        v += _segment(p, q[i + 1, j + 1], q[i + 1, j])
    else:  # last row: closed through the wake legs, not a trailing-edge filament
        v += _leg(p, q[i + 1, j + 1], d[j + 1]) - _leg(p, q[i + 1, j], d[j])
    return v


@pytest.fixture
def grid():
    rng = np.random.default_rng(7)
    x = np.array([0.0, 0.6, 1.3])
    y = np.array([0.0, 0.8, 1.5, 2.4])
    q = np.stack(np.meshgrid(x, y, indexing="ij"), -1)
    q = np.concatenate([q, 0.05 * rng.standard_normal(q.shape[:2] + (1,))], -1)  # a warped, cambered sheet
    d = np.tile([1.0, 0.05, 0.02], (q.shape[1], 1))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return q, d


def test_ring_velocities_equal_the_biot_savart_integral(grid):
    q, d = grid
    system = influence.make_system(q, d, 1.0, 0, np.array([0.3, -0.2, 0.1]))
    points = np.array([[0.4, 0.5, 0.3], [2.5, 1.1, -0.4], [-1.0, 3.0, 0.7], [0.9, 1.2, -0.05]])
    out = np.zeros((3, len(points), system.n_rings))
    influence.add_ring_velocity_influence(out, points, system, core_m=0.0)
    nc, ns = q.shape[0] - 1, q.shape[1] - 1
    expected = np.array([[_ring_by_quadrature(p, q, d, i, j) for i in range(nc) for j in range(ns)]
                         for p in points])                          # (m, rings, 3)
    np.testing.assert_allclose(np.moveaxis(out, 0, -1), expected, rtol=1e-7, atol=1e-10)


def test_normal_influence_is_the_velocity_dotted_with_the_normal_and_images_flip_sign(grid):
    q, d = grid
    system = influence.make_system(q, d, -1.0, 0, np.zeros(3))
    points = np.array([[0.4, 0.5, 0.3], [2.5, 1.1, -0.4]])
    normals = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])
    vel = np.zeros((3, 2, system.n_rings))
    influence.add_ring_velocity_influence(vel, points, system, core_m=0.0)
    nrm = np.zeros((2, system.n_rings))
    influence.add_ring_normal_influence(nrm, points, normals, system, core_m=0.0)
    np.testing.assert_allclose(nrm, np.einsum("kmr,mk->mr", vel, normals), rtol=1e-12, atol=1e-15)
    plus = np.zeros_like(vel)
    influence.add_ring_velocity_influence(plus, points, influence.make_system(q, d, 1.0, 0, np.zeros(3)), 0.0)
    np.testing.assert_allclose(vel, -plus, rtol=0, atol=0)
