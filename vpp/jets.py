"""Forward-mode derivatives for the force model: a value and its partial derivatives (issue 19 item 6).

A :class:`Jet` is an array ``v`` of any shape ``S`` with ``d`` of shape ``S +
(k,)``: the partial derivatives of every entry with respect to ``k`` seeds
(the state variables of :data:`coefpack.vpp.boat.STATE_NAMES`,
:func:`seeds`). Arithmetic with plain arrays and numbers works as for arrays;
the functions below (``cos``, ``stack``, ``matvec`` ...) take plain arrays or
Jets, so :mod:`coefpack.vpp.physics` is written once and gives values for
arrays, values and exact Jacobians for Jets. Each entry of a result depends on
its own row only (no product summed across rows), as the lockstep needs
(vpp/lockstep.py).

Values are computed by the same numpy operations as on plain arrays, so a
Jet's ``v`` is the plain evaluation bit for bit.

References
----------
* A. Griewank and A. Walther, *Evaluating Derivatives: Principles and
  Techniques of Algorithmic Differentiation*, 2nd ed., SIAM, 2008, ch. 3
  (the forward mode, "tangents").
"""

from __future__ import annotations

import numpy as np


_SEEDS = (slice(None),)


class Jet:
    """A value ``v`` (shape ``S``) and its derivatives ``d`` (shape ``S + (k,)``)."""

    __slots__ = ("v", "d")
    __array_ufunc__ = None      # ``ndarray op Jet`` defers to the Jet's reflected operator

    def __init__(self, v, d):
        self.v, self.d = v, d

    shape = property(lambda self: self.v.shape)
    size = property(lambda self: self.v.size)
    ndim = property(lambda self: self.v.ndim)

    def __repr__(self) -> str:
        return f"Jet(shape={self.v.shape}, seeds={self.d.shape[-1]})"

    def __getitem__(self, index):
        # No Ellipsis in ``index``: the derivatives' last axis holds the seeds.
        index = index if type(index) is tuple else (index,)
        return Jet(self.v[index], self.d[index + _SEEDS])

    # -- arithmetic ---------------------------------------------------------
    def __neg__(self):
        return Jet(-self.v, -self.d)

    def __add__(self, other):
        if isinstance(other, Jet):
            return Jet(self.v + other.v, self.d + other.d)
        v = self.v + other
        return Jet(v, _fit(self.d, v))

    __radd__ = __add__

    def __sub__(self, other):
        if isinstance(other, Jet):
            return Jet(self.v - other.v, self.d - other.d)
        v = self.v - other
        return Jet(v, _fit(self.d, v))

    def __rsub__(self, other):
        v = other - self.v
        return Jet(v, _fit(-self.d, v))

    def __mul__(self, other):
        if isinstance(other, Jet):
            return Jet(self.v * other.v, self.d * other.v[..., None] + self.v[..., None] * other.d)
        return Jet(self.v * other, self.d * np.asarray(other)[..., None])

    __rmul__ = __mul__

    def __truediv__(self, other):
        if isinstance(other, Jet):
            v = self.v / other.v
            return Jet(v, (self.d - v[..., None] * other.d) / other.v[..., None])
        return Jet(self.v / other, self.d / np.asarray(other)[..., None])

    def __rtruediv__(self, other):
        v = other / self.v
        return Jet(v, -(v / self.v)[..., None] * self.d)

    def __pow__(self, p):
        if isinstance(p, Jet):
            raise TypeError("Jet ** Jet is not needed by the force model")
        with np.errstate(divide="ignore", invalid="ignore"):
            # 0 where the value is 0 (a hull just touching the water), not 0 * inf
            slope = np.where(self.v != 0.0, p * self.v ** (p - 1.0), 0.0)
        return Jet(self.v ** p, slope[..., None] * self.d)

    def __setitem__(self, index, other):
        index = index if type(index) is tuple else (index,)
        self.v[index] = value(other)
        self.d[index + _SEEDS] = other.d if isinstance(other, Jet) else 0.0

    def __iadd__(self, other):
        if isinstance(other, Jet):
            self.v += other.v
            self.d += other.d
        else:
            self.v += other
        return self

    def __isub__(self, other):
        if isinstance(other, Jet):
            self.v -= other.v
            self.d -= other.d
        else:
            self.v -= other
        return self

    def copy(self):
        return Jet(self.v.copy(), self.d.copy())

    def ravel(self):
        return Jet(self.v.ravel(), self.d.reshape(-1, self.d.shape[-1]))


def _fit(d, v):
    """``d`` broadcast to the derivatives of a value of ``v``'s shape (a copy when it grows)."""
    shape = np.shape(v) + d.shape[-1:]
    return d if d.shape == shape else np.broadcast_to(d, shape).copy()


def is_jet(x) -> bool:
    return isinstance(x, Jet)


def value(x):
    """The value of a Jet, or ``x`` itself."""
    return x.v if isinstance(x, Jet) else x


def seeds(arrays) -> list:
    """Jets of ``k`` arrays of one shape ``(n,)``, the ``i``-th with derivative 1 along seed ``i``."""
    k = len(arrays)
    eye = np.eye(k)
    return [Jet(a, np.broadcast_to(eye[i], a.shape + (k,)).copy()) for i, a in enumerate(arrays)]


def chain(v, partials, inputs):
    """A Jet of value ``v`` whose partials with respect to ``inputs`` (Jets or constants) are ``partials``.

    The way a model's analytic gradient enters: ``d = sum_i partial_i d(input_i)``;
    ``v`` itself when no input is a Jet.
    """
    d = None
    for p, x in zip(partials, inputs):
        if isinstance(x, Jet):
            term = np.asarray(p)[..., None] * x.d
            d = term if d is None else d + term
    return v if d is None else Jet(v, _fit(d, v))


def _unary(f, df):
    def g(x):
        if isinstance(x, Jet):
            return Jet(f(x.v), df(x.v)[..., None] * x.d)
        return f(x)
    g.__doc__ = f"``np.{f.__name__}`` of an array or a Jet."
    return g


sin = _unary(np.sin, np.cos)
cos = _unary(np.cos, lambda x: -np.sin(x))
exp = _unary(np.exp, np.exp)
log = _unary(np.log, lambda x: 1.0 / x)
radians = _unary(np.radians, lambda x: np.full(np.shape(x), np.pi / 180.0))
degrees = _unary(np.degrees, lambda x: np.full(np.shape(x), 180.0 / np.pi))


def arctan2(y, x):
    """``np.arctan2`` of arrays or Jets."""
    v = np.arctan2(value(y), value(x))
    r2 = value(x) ** 2 + value(y) ** 2
    return chain(v, (value(x) / r2, -value(y) / r2), (y, x))


def hypot(x, y):
    """``np.hypot`` of arrays or Jets."""
    v = np.hypot(value(x), value(y))
    return chain(v, (value(x) / v, value(y) / v), (x, y))


def where(mask, a, b):
    """``np.where`` of arrays or Jets (the derivative of the branch taken)."""
    if not (isinstance(a, Jet) or isinstance(b, Jet)):
        return np.where(mask, a, b)
    v = np.where(mask, value(a), value(b))
    da = a.d if isinstance(a, Jet) else 0.0
    db = b.d if isinstance(b, Jet) else 0.0
    return Jet(v, _fit(np.where(np.asarray(mask)[..., None], da, db), v))


def maximum(x, floor: float):
    """``np.maximum(x, floor)`` with a constant floor (derivative 0 where the floor holds)."""
    if not isinstance(x, Jet):
        return np.maximum(x, floor)
    return where(x.v > floor, x, np.maximum(x.v, floor))


def stack(items, axis: int = -1):
    """``np.stack(items, axis)`` of arrays or Jets; ``axis`` counts in the value's axes (-1: the last)."""
    items = list(items)
    jets = [i for i in items if isinstance(i, Jet)]
    if not jets:
        return np.stack(items, axis)
    v = np.stack([value(i) for i in items], axis)
    at = axis if axis >= 0 else v.ndim + axis
    d = np.zeros(v.shape + jets[0].d.shape[-1:])
    for j, i in enumerate(items):
        if isinstance(i, Jet):
            d[(slice(None),) * at + (j,)] = i.d   # a constant's derivatives stay 0
    return Jet(v, d)


def concatenate(items, axis: int = 0):
    """``np.concatenate(items, axis)`` of arrays or Jets (``axis`` >= 0)."""
    items = list(items)
    if not any(isinstance(i, Jet) for i in items):
        return np.concatenate(items, axis=axis)
    k = next(i for i in items if isinstance(i, Jet)).d.shape[-1]
    return Jet(np.concatenate([value(i) for i in items], axis=axis),
               np.concatenate([i.d if isinstance(i, Jet) else np.zeros(np.shape(i) + (k,)) for i in items],
                              axis=axis))


def _product(spec_v, spec_a, spec_b, a, b):
    """An einsum product of arrays or Jets, row by row (no sum across rows)."""
    v = np.einsum(spec_v, value(a), value(b))
    d = None
    if isinstance(a, Jet):
        d = np.einsum(spec_a, a.d, value(b))
    if isinstance(b, Jet):
        term = np.einsum(spec_b, value(a), b.d)
        d = term if d is None else d + term
    return v if d is None else Jet(v, d)


def matvec(m, x):
    """``m @ x`` row by row: ``(n,3,3) x (n,3) -> (n,3)``."""
    return _product("nij,nj->ni", "nijk,nj->nik", "nij,njk->nik", m, x)


def matvec_t(m, x):
    """``m.T @ x`` row by row."""
    return _product("nji,nj->ni", "njik,nj->nik", "nji,njk->nik", m, x)


def matmul(a, b):
    """``a @ b`` row by row: ``(n,3,3) x (n,3,3)``."""
    if not (isinstance(a, Jet) or isinstance(b, Jet)):
        return a @ b
    return _product("nij,njl->nil", "nijk,njl->nilk", "nij,njlk->nilk", a, b)


def apply_const(m, c):
    """``m @ c`` with a constant vector ``c``: ``(n,3,3) @ (3,) -> (n,3)`` or ``(n,3) @ (3,) -> (n,)``."""
    if not isinstance(m, Jet):
        return m @ c
    return Jet(m.v @ c, np.einsum("...jk,j->...k", m.d, c))


def dot(a, b):
    """Row-wise dot product ``(n,3) . (n,3) -> (n,)``."""
    return _product("ni,ni->n", "nik,ni->nk", "ni,nik->nk", a, b)


def norm(x):
    """Row-wise Euclidean norm ``(n,3) -> (n, 1)`` (``np.linalg.norm(..., axis=1, keepdims=True)``)."""
    v = np.linalg.norm(value(x), axis=1, keepdims=True)
    if not isinstance(x, Jet):
        return v
    return Jet(v, np.einsum("ni,nik->nk", x.v, x.d)[:, None, :] / v[..., None])


def cross(a, b):
    """Row-wise cross product of ``(n, 3)`` (or a constant ``(3,)`` and ``(n, 3)``) arrays or Jets."""
    if np.ndim(value(a)) == 1:
        a = np.broadcast_to(a, np.shape(value(b)))
    av, bv = value(a), value(b)
    out = _cross3(av, bv, np.empty(np.shape(bv)))
    if not (isinstance(a, Jet) or isinstance(b, Jet)):
        return out
    # d(a x b) = da x b + a x db, the seeds a trailing axis of the components'
    d = _cross3(a.d, bv[..., None], np.empty(a.d.shape)) if isinstance(a, Jet) else 0.0
    if isinstance(b, Jet):
        d = d + _cross3(av[..., None], b.d, np.empty(b.d.shape))
    return Jet(out, d)


def _cross3(a, b, out):
    """``a x b`` over axis 1 into ``out`` (filled, not np.stack-ed: the stack's set-up outweighs the products)."""
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def zeros_like(x, shape):
    """Zeros of ``shape`` (a Jet with zero derivatives when ``x`` is a Jet)."""
    v = np.zeros(shape)
    return Jet(v, np.zeros(shape + x.d.shape[-1:])) if isinstance(x, Jet) else v
