"""Third-order derivative jets: values and their first three path derivatives, carried together.

A jet is an array of shape (4, ...) holding d^k x / ds^k for k = 0..3; the chain and product
rules below propagate them exactly, so q', q'', q''' follow from P(s), O(s) without differencing.
"""
from __future__ import annotations

import numpy as np


def product(times, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Jet of a bilinear product ``times`` of the jets a and b (Leibniz's rule): an elementwise
    product (:func:`mul`), a matrix product (np.matmul), a matrix times a vector."""
    return np.stack([
        times(a[0], b[0]),
        times(a[1], b[0]) + times(a[0], b[1]),
        times(a[2], b[0]) + times(2 * a[1], b[1]) + times(a[0], b[2]),
        times(a[3], b[0]) + times(3 * a[2], b[1]) + times(3 * a[1], b[2]) + times(a[0], b[3]),
    ])


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Jet of a product (Leibniz rule); broadcasts like numpy."""
    return product(np.multiply, a, b)


def compose(d: tuple, x: np.ndarray) -> np.ndarray:
    r"""Jet of :math:`φ(x(s))` from φ and its first three derivatives ``d`` evaluated at x(s).

    Faà di Bruno to third order: :math:`(φ∘x)''' = φ''' x'^3 + 3 φ'' x' x'' + φ' x'''`.
    """
    f0, f1, f2, f3 = d
    x1, x2, x3 = x[1], x[2], x[3]
    return np.stack([f0, f1 * x1, f2 * x1 ** 2 + f1 * x2, f3 * x1 ** 3 + 3 * f2 * x1 * x2 + f1 * x3])


def sin(x):
    s, c = np.sin(x[0]), np.cos(x[0])
    return compose((s, c, -s, -c), x)


def cos(x):
    s, c = np.sin(x[0]), np.cos(x[0])
    return compose((c, -s, -c, s), x)


def recip(x):
    v = 1.0 / x[0]
    return compose((v, -v ** 2, 2 * v ** 3, -6 * v ** 4), x)


def sqrt(x):
    r = np.sqrt(x[0])
    return compose((r, 0.5 / r, -0.25 / (r * x[0]), 0.375 / (r * x[0] ** 2)), x)


def arccos(x):
    """Jet of arccos; undefined where |x| = 1 (the tool-axis singularity), guarded by callers."""
    v = x[0]
    w = np.maximum(1.0 - v * v, 1e-300)
    return compose((np.arccos(np.clip(v, -1, 1)), -w ** -0.5, -v * w ** -1.5,
                    -(1 + 2 * v * v) * w ** -2.5), x)


def atan2(y, x):
    """Jet of atan2(y, x) (via the imaginary part of log(x + i y))."""
    z = x + 1j * y
    v = 1.0 / z[0]
    out = compose((np.log(z[0]), v, -v ** 2, 2 * v ** 3), z).imag
    out[0] = np.arctan2(y[0], x[0])
    return out


def dot(a, b):
    """Jet of the dot product over the last axis."""
    return mul(a, b).sum(axis=-1)


def normalize(v):
    """Jet of v/|v| over the last axis."""
    return mul(v, recip(sqrt(dot(v, v)))[..., None])


def constant(value, like=None):
    """A jet whose derivatives are zero."""
    value = np.asarray(value, dtype=float)
    out = np.zeros((4,) + value.shape)
    out[0] = value
    return out
