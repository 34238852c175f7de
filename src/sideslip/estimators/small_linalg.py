"""Kernels of the small linear algebra of a Kalman update (Eq 13): L D L^T factor and solve,
the Joseph-form update on the used outputs, and the NaN/inf check.

The sizes, n = 8 states and m = 4 outputs, are compile-time constants, and the update uses its
structure instead of generic products:

* S = L D L^T (no square roots); a non-positive pivot is a failed update (the filter resets);
* unused outputs (masked or rejected) get zero rows of H P and nu and identity rows and columns
  of S, so the update is exactly the one on the used rows, without gathering them;
* P = (I - K H) P^- (I - K H)^T + K R K^T is computed as M + N K^T, M = P^- - K H P^-,
  N = K R - M H^T = K S - (H P^-)^T, neither stored, on the upper triangle, mirrored.

What each choice gains: docs/performance.md, "The compiled EKF loop"; the sizes:
docs/estimator.md.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import inline_kernel
from sideslip.estimators.state import N_OUTPUTS, N_STATES

Array = NDArray[np.float64]

#: The largest finite float64.
FLOAT_MAX = float(np.finfo(np.float64).max)
#: The sizes the kernels are compiled for (module docstring).
N, M = N_STATES, N_OUTPUTS


@inline_kernel
def ldl(a: Array, dinv: Array) -> bool:
    """S = L D L^T of the symmetric ``a`` (4, 4) in place (L below the diagonal, L_ij D_j at
    [j, i]), 1 / D into ``dinv``; False on a non-positive or NaN pivot (then taken as 1)."""
    ok = True
    for i in range(M):
        for j in range(i):
            t = a[i, j]
            for kk in range(j):
                t -= a[i, kk] * a[kk, j]
            a[j, i] = t
            a[i, j] = t * dinv[j]
        d = a[i, i]
        for kk in range(i):
            d -= a[i, kk] * a[kk, i]
        if not d > 0.0:
            ok = False
            d = 1.0
        dinv[i] = 1.0 / d
    return ok


@inline_kernel
def ldl_solve4(lo: tuple[float, float, float, float, float, float],
               di: tuple[float, float, float, float], b0: float, b1: float, b2: float,
               b3: float) -> tuple[float, float, float, float]:
    """S^-1 b for S = L D L^T (:func:`ldl`), in registers: ``lo`` = L's (1,0), (2,0), (2,1),
    (3,0), (3,1), (3,2), ``di`` = 1 / D."""
    l10, l20, l21, l30, l31, l32 = lo
    y1 = b1 - l10 * b0
    y2 = b2 - (l20 * b0 + l21 * y1)
    y3 = b3 - (l30 * b0 + (l31 * y1 + l32 * y2))
    x3 = y3 * di[3]
    x2 = y2 * di[2] - l32 * x3
    x1 = y1 * di[1] - (l21 * x2 + l31 * x3)
    x0 = b0 * di[0] - (l10 * x1 + (l20 * x2 + l30 * x3))
    return x0, x1, x2, x3


@inline_kernel
def ldl_used(s: Array, used: NDArray[np.bool_], work: Array, dinv: Array) -> bool:
    """:func:`ldl` of S (4, 4) on the ``used`` outputs: their rows and columns of ``s``, the
    identity's elsewhere (a pivot 1: nothing to ln det, a zero innovation nothing to a
    quadratic form), factored into ``work`` and ``dinv``; False as :func:`ldl`."""
    for i in range(M):
        for j in range(M):
            work[i, j] = s[i, j] if (used[i] and used[j]) else 0.0
        if not used[i]:
            work[i, i] = 1.0
    return ldl(work, dinv)


@inline_kernel
def ldl_factors(work: Array, dinv: Array) -> tuple[tuple[float, float, float, float, float,
                                                         float], tuple[float, float, float,
                                                                       float]]:
    """The factors of an :func:`ldl` in registers, as :func:`ldl_solve4` takes them: L's
    (1,0), (2,0), (2,1), (3,0), (3,1), (3,2) and 1 / D."""
    return ((work[1, 0], work[2, 0], work[2, 1], work[3, 0], work[3, 1], work[3, 2]),
            (dinv[0], dinv[1], dinv[2], dinv[3]))


@inline_kernel
def joseph_update4(x: Array, p: Array, hp: Array, s: Array, nu: Array, used: NDArray[np.bool_],
                   kg: Array, work: Array, dinv: Array) -> tuple[bool, float]:
    """The Kalman update on the ``used`` outputs, in place (module docstring): prior ``x``
    (8,), ``p`` (8, 8) -> posterior, from H P^- ``hp`` (4, 8), S ``s`` (4, 4) and the
    innovations ``nu`` (4,); ``kg``, ``work``, ``dinv`` are work arrays (8, 4), (4, 4), (4,).
    Returns (ok, nis): ok False, x and P unchanged, when S on the used rows is not positive
    definite; nis = nu^T S^-1 nu over the used outputs."""
    n = N
    if not ldl_used(s, used, work, dinv):
        return False, 0.0
    # K^T = S^-1 H P- column by column, and S^-1 nu, with the factors in registers
    lo, di = ldl_factors(work, dinv)
    u0, u1, u2, u3 = used[0], used[1], used[2], used[3]
    for c in range(n):
        k0, k1, k2, k3 = ldl_solve4(lo, di, hp[0, c] if u0 else 0.0, hp[1, c] if u1 else 0.0,
                                    hp[2, c] if u2 else 0.0, hp[3, c] if u3 else 0.0)
        kg[c, 0] = k0
        kg[c, 1] = k1
        kg[c, 2] = k2
        kg[c, 3] = k3
    b0 = nu[0] if u0 else 0.0
    b1 = nu[1] if u1 else 0.0
    b2 = nu[2] if u2 else 0.0
    b3 = nu[3] if u3 else 0.0
    s0, s1, s2, s3 = ldl_solve4(lo, di, b0, b1, b2, b3)
    for i in range(n):
        x[i] += (kg[i, 0] * nu[0] + kg[i, 1] * nu[1]) + (kg[i, 2] * nu[2] + kg[i, 3] * nu[3])
    nis = (b0 * s0 + b1 * s1) + (b2 * s2 + b3 * s3)
    for i in range(n):
        k0, k1, k2, k3 = kg[i, 0], kg[i, 1], kg[i, 2], kg[i, 3]
        n0, n1, n2, n3 = -hp[0, i], -hp[1, i], -hp[2, i], -hp[3, i]
        for o in range(4):
            ko = kg[i, o]
            n0 += ko * s[o, 0]
            n1 += ko * s[o, 1]
            n2 += ko * s[o, 2]
            n3 += ko * s[o, 3]
        for j in range(i, n):
            mij = p[i, j] - (k0 * hp[0, j] + k1 * hp[1, j] + k2 * hp[2, j] + k3 * hp[3, j])
            new = mij + (n0 * kg[j, 0] + n1 * kg[j, 1] + n2 * kg[j, 2] + n3 * kg[j, 3])
            p[i, j] = new
            p[j, i] = new
    return True, nis


@inline_kernel
def finite_n(nis: float, x: Array, p: Array, n: int) -> bool:
    """Whether ``nis``, ``x`` (n,) and the symmetric ``p`` (n, n) are all finite: one sum per
    row of the upper triangle carries any NaN/inf (the entries are far below overflow)."""
    chk = nis
    for i in range(n):
        row = x[i]
        for j in range(i, n):
            row += p[i, j]
        chk += row
    # a comparison, false for NaN and +-inf (not v - v, which fast-math may simplify)
    return abs(chk) <= FLOAT_MAX


@inline_kernel
def finite(nis: float, x: Array, p: Array) -> bool:
    """:func:`finite_n` for the EKF's 8 states (a compile-time size)."""
    return finite_n(nis, x, p, N)
