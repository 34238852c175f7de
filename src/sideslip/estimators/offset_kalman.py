"""The offsets learner's Kalman algebra (:mod:`sideslip.estimators.offsets`), written as loops
for the 4-state filter: the compiled loops use no BLAS (``sideslip.cli._numba_without_blas``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import kernel

Array = NDArray[np.float64]


@kernel
def mul_t(a: Array, b: Array) -> Array:
    """a @ b.T by loops (the compiled loops use no BLAS: sideslip.cli._numba_without_blas)."""
    out = np.zeros((a.shape[0], b.shape[0]))
    for i in range(a.shape[0]):
        for j in range(b.shape[0]):
            acc = 0.0
            for k in range(a.shape[1]):
                acc += a[i, k] * b[j, k]
            out[i, j] = acc
    return out


@kernel
def update(x: Array, p: Array, h: Array, innovation: Array, r: Array) -> None:
    """Kalman update of ``x``, ``p`` in place with one or two measurements: rows of ``h``
    (m x 4), ``innovation`` (m), noise covariance ``r`` (m x m), Joseph form."""
    m = innovation.shape[0]
    ph = mul_t(p, h)  # p symmetric: p @ h.T
    s = mul_t(h, ph.T.copy()) + r
    s_inv = np.zeros((m, m))
    if m == 1:
        s_inv[0, 0] = 1.0 / s[0, 0]
    else:
        det = s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0]
        s_inv[0, 0], s_inv[1, 1] = s[1, 1] / det, s[0, 0] / det
        s_inv[0, 1], s_inv[1, 0] = -s[0, 1] / det, -s[1, 0] / det
    gain = mul_t(ph, s_inv)  # s_inv symmetric
    for i in range(4):
        for k in range(m):
            x[i] += gain[i, k] * innovation[k]
    a = np.eye(4) - mul_t(gain, h.T.copy())
    keep = mul_t(mul_t(a, p), a)
    noise = mul_t(mul_t(gain, r), gain)
    p[:, :] = keep + noise


@kernel
def bound(p: Array, prior_var: Array) -> None:
    """No offset's variance beyond its prior's: row and column scaled (stays PSD)."""
    for i in range(prior_var.shape[0]):
        if p[i, i] > prior_var[i]:
            f = math.sqrt(prior_var[i] / p[i, i])
            p[i, :] *= f
            p[:, i] *= f


@kernel
def distance_from_zero(x: Array, p: Array) -> float:
    """x' P^-1 x over the three offsets (one held at 0 with no variance left out), by the
    3 x 3 adjugate."""
    a = np.empty((3, 3))
    for i in range(3):
        for k in range(3):
            a[i, k] = p[i, k]
        if a[i, i] <= 0.0:  # not learned: x_i = 0, row and column 0
            a[i, i] = 1.0
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    inv = np.empty((3, 3))
    inv[0, 0], inv[0, 1], inv[0, 2] = c00, a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2], \
        a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]
    inv[1, 0], inv[1, 1], inv[1, 2] = c01, a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0], \
        a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]
    inv[2, 0], inv[2, 1], inv[2, 2] = c02, a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1], \
        a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    out = 0.0
    for i in range(3):
        for k in range(3):
            out += x[i] * inv[i, k] * x[k]
    return out / det
