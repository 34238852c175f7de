"""The sigma-point filter's weights and the kernels of its linear algebra, for any state size n.

Sigma points (van der Merwe's scaled set, :class:`SigmaWeights`). For an n-dimensional mean m
with covariance P = L L^T (lower Cholesky factor L)::

    lambda = alpha^2 (n + kappa) - n,   c = sqrt(n + lambda)
    X_0 = m,   X_i = m + c L[:, i-1],   X_{n+i} = m - c L[:, i-1]    (i = 1..n)
    Wm_0 = lambda / (n + lambda),   Wc_0 = Wm_0 + (1 - alpha^2 + beta)
    Wm_i = Wc_i = 1 / (2 (n + lambda))

The filters use alpha = 1, beta = 2, kappa = 0: lambda = 0, Wm_0 = 0, Wc_0 = 2 and every
covariance weight positive, so the propagated covariance is a sum of positive semi-definite
outer products and cannot turn indefinite (with the textbook alpha = 1e-3, Wc_0 is about -1e6).
The price is a spread of sqrt(n) standard deviations, which the model tolerates: its angles are
guarded and its positive parameters carried as logarithms. beta = 2 is optimal for Gaussian
priors.

The kernels: the Cholesky factor (on failure a diagonal jitter of 1e-12 ... 1e-6 of the mean
diagonal, then an eigenvalue clip: never NaN for a finite input), the weighted moments of the
transformed points, the LU solve and the linear update with frozen (Schmidt) gain rows in
Joseph form, and the NIS window's sum. The numpy reference they are tested against is
tests/naive_ukf.py. Where they differ from it (round-off only):

* P is kept exactly symmetric: the moments and the Joseph update are computed on full rows
  (vectorised) and their upper triangle mirrored;
* the Cholesky factor is hand-written (numpy's is LAPACK's); it fails on the same test (a pivot
  that is not positive); the eigenvalues are Jacobi's (numpy.linalg.eigh in compiled code needs
  scipy's LAPACK at load time, which the CLI keeps unloaded);
* S is solved by LU with partial pivoting (as LAPACK's gesv: a failure only on an exactly
  singular S); the Joseph form P = (I - K H) P^- (I - K H)^T + K R K^T is evaluated as
  M + N K^T with M = P^- - K (H P^-) and N = K S - (H P^-)^T (an identity for any K, also with
  the frozen rows of K zeroed);
* the NIS window's sum is an 8-way (pairwise) sum like numpy's.

References
----------
Julier and Uhlmann (1997), "A new extension of the Kalman filter to nonlinear systems", SPIE
3068; van der Merwe (2004), "Sigma-point Kalman filters for probabilistic inference in dynamic
state-space models", PhD thesis, OGI, sec. 3.2; Wan and van der Merwe (2000), "The unscented
Kalman filter for nonlinear estimation", IEEE AS-SPCC.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import inline_kernel, kernel

Array = NDArray[np.float64]


@dataclass(frozen=True, slots=True, kw_only=True)
class SigmaWeights:
    """Weights of the scaled sigma-point set for dimension ``n`` (module docstring).

    Parameters
    ----------
    n : int
        State dimension.
    alpha, beta, kappa : float
        Spread, prior-distribution and secondary scaling parameters.
    scale : float
        sqrt(n + lambda), the distance of the points in Cholesky columns.
    mean : ndarray, shape (2n+1,)
        Wm, sums to 1.
    cov : ndarray, shape (2n+1,)
        Wc.
    """

    n: int
    alpha: float
    beta: float
    kappa: float
    scale: float
    mean: Array
    cov: Array

    @classmethod
    def merwe(cls, n: int, alpha: float = 1.0, beta: float = 2.0,
              kappa: float = 0.0) -> SigmaWeights:
        """van der Merwe's scaled weights for dimension ``n``.

        Raises
        ------
        ValueError
            n < 1, alpha <= 0 or n + lambda <= 0.
        """
        if n < 1:
            raise ValueError(f"sigma points: n must be >= 1, got {n}")
        if not alpha > 0:
            raise ValueError(f"sigma points: alpha must be > 0, got {alpha}")
        lam = alpha**2 * (n + kappa) - n
        if not n + lam > 0:
            raise ValueError(f"sigma points: n + lambda must be > 0 (alpha={alpha}, "
                             f"kappa={kappa}, n={n})")
        wm = np.full(2 * n + 1, 1.0 / (2.0 * (n + lam)))
        wc = wm.copy()
        wm[0] = lam / (n + lam)
        wc[0] = wm[0] + (1.0 - alpha**2 + beta)
        return cls(n=n, alpha=alpha, beta=beta, kappa=kappa, scale=math.sqrt(n + lam),
                   mean=wm, cov=wc)


@inline_kernel
def cholesky(a: NDArray[np.float64], n: int, jitter: float,
              lo: NDArray[np.float64]) -> bool:
    """Lower Cholesky factor of a + jitter I (a symmetric, its lower triangle read) into lo;
    False when a pivot is not positive (or NaN), as LAPACK's potrf."""
    for j in range(n):
        d = a[j, j] + jitter
        for k in range(j):
            d -= lo[j, k] * lo[j, k]
        if not d > 0.0:
            return False
        ljj = math.sqrt(d)
        lo[j, j] = ljj
        inv = 1.0 / ljj
        for i in range(j + 1, n):
            acc = a[i, j]  # the lower triangle, as numpy.linalg.cholesky
            for k in range(j):
                acc -= lo[i, k] * lo[j, k]
            lo[i, j] = acc * inv
        for i in range(j):
            lo[i, j] = 0.0
    return True


@kernel
def jacobi_eigh(a: NDArray[np.float64], n: int) -> tuple[NDArray[np.float64],
                                                         NDArray[np.float64]]:
    """Eigenvalues and eigenvectors (columns) of the symmetric n x n ``a`` (its upper triangle
    read) by cyclic Jacobi rotations, to round-off. Hand-written rather than numpy.linalg.eigh,
    which in compiled code needs scipy's LAPACK at load time (the CLI keeps it unloaded:
    ``cli._numba_without_blas``). For the rare eigenvalue clip only; allocates."""
    m = np.empty((n, n))
    vec = np.zeros((n, n))
    for i in range(n):
        vec[i, i] = 1.0
        for j in range(i, n):
            m[i, j] = a[i, j]
            m[j, i] = a[i, j]
    for _sweep in range(100):
        off = 0.0
        scale = 0.0
        for i in range(n):
            scale += m[i, i] * m[i, i]
            for j in range(i + 1, n):
                off += m[i, j] * m[i, j]
        if not off > 1e-32 * scale:  # converged (or NaN: give up)
            break
        for pi in range(n - 1):
            for qi in range(pi + 1, n):
                apq = m[pi, qi]
                if apq == 0.0:
                    continue
                theta = (m[qi, qi] - m[pi, pi]) / (2.0 * apq)
                tt = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    tt = -tt
                c = 1.0 / math.sqrt(tt * tt + 1.0)
                sn = tt * c
                for k in range(n):  # columns p, q
                    mkp, mkq = m[k, pi], m[k, qi]
                    m[k, pi] = c * mkp - sn * mkq
                    m[k, qi] = sn * mkp + c * mkq
                for k in range(n):  # rows p, q
                    mpk, mqk = m[pi, k], m[qi, k]
                    m[pi, k] = c * mpk - sn * mqk
                    m[qi, k] = sn * mpk + c * mqk
                for k in range(n):
                    vkp, vkq = vec[k, pi], vec[k, qi]
                    vec[k, pi] = c * vkp - sn * vkq
                    vec[k, qi] = sn * vkp + c * vkq
    w = np.empty(n)
    for i in range(n):
        w[i] = m[i, i]
    return w, vec


@kernel
def eigen_clip_cholesky(a: NDArray[np.float64], n: int, floor: float,
                         lo: NDArray[np.float64]) -> bool:
    """The last resort of :func:`safe_cholesky`: eigenvalues clipped to ``floor``, then Cholesky.
    A rare path, allowed to allocate."""
    w, vec = jacobi_eigh(a, n)
    for i in range(n):
        if w[i] < floor:
            w[i] = floor
    rebuilt = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += vec[i, k] * w[k] * vec[j, k]
            rebuilt[i, j] = acc
    return cholesky(rebuilt, n, 0.0, lo)


@inline_kernel
def safe_cholesky(a: NDArray[np.float64], n: int, lo: NDArray[np.float64]) -> bool:
    """Cholesky, else with a jitter of 1e-12 ... 1e-6 of the mean
    diagonal, else of the eigenvalue-clipped matrix. False only if even that fails."""
    if cholesky(a, n, 0.0, lo):
        return True
    tr = 0.0
    for i in range(n):
        tr += a[i, i]
    level = tr / n
    if level < 1e-300:  # max(trace / n, 1e-300)
        level = 1e-300
    for jitter in (1e-12, 1e-10, 1e-8, 1e-6):
        if cholesky(a, n, jitter * level, lo):
            return True
    return eigen_clip_cholesky(a, n, 1e-6 * level, lo)


@inline_kernel
def lu_solve(a: NDArray[np.float64], m: int, b: NDArray[np.float64], ncol: int) -> bool:
    """a X = b for the m x m ``a`` (overwritten by its LU factors) and the m x ncol ``b``
    (overwritten by X), partial pivoting as LAPACK's gesv; False on an exactly zero pivot."""
    for j in range(m):
        piv = j
        big = abs(a[j, j])
        for i in range(j + 1, m):
            if abs(a[i, j]) > big:
                big = abs(a[i, j])
                piv = i
        if a[piv, j] == 0.0:
            return False
        if piv != j:
            for k in range(m):
                tmp = a[j, k]
                a[j, k] = a[piv, k]
                a[piv, k] = tmp
            for k in range(ncol):
                tmp = b[j, k]
                b[j, k] = b[piv, k]
                b[piv, k] = tmp
        inv = 1.0 / a[j, j]
        for i in range(j + 1, m):
            lij = a[i, j] * inv
            a[i, j] = lij
            for k in range(j + 1, m):
                a[i, k] -= lij * a[j, k]
            for k in range(ncol):
                b[i, k] -= lij * b[j, k]
    for j in range(m - 1, -1, -1):
        for i in range(j + 1, m):
            aji = a[j, i]
            for k in range(ncol):
                b[j, k] -= aji * b[i, k]
        inv = 1.0 / a[j, j]
        for k in range(ncol):
            b[j, k] *= inv
    return True


@inline_kernel
def sigma_set(x: NDArray[np.float64], chol: NDArray[np.float64], n: int, scale: float,
              pts: NDArray[np.float64]) -> None:
    """The 2n + 1 points of mean ``x`` and lower factor ``chol`` into ``pts`` (module
    docstring): X_0 = x, X_i = x + scale L[:, i-1], X_n+i = x - scale L[:, i-1]."""
    for i in range(n):
        pts[0, i] = x[i]
    for j in range(n):
        for i in range(n):
            d = chol[i, j] * scale
            pts[1 + j, i] = x[i] + d
            pts[1 + n + j, i] = x[i] - d


@inline_kernel
def cross_covariance(dev: NDArray[np.float64], chol: NDArray[np.float64], n: int,
                     scale: float, wc1: float, ct: NDArray[np.float64]) -> None:
    """C = cov(y, x) = sum_i Wc_i (Y_i - y) (X_i - x)^T (n, n) into ``ct``, for points drawn by
    :func:`sigma_set` with ``chol`` and ``scale`` and transformed to Y, ``dev`` holding
    Y_i - y (as :func:`moments` leaves them). X_0 - x = 0 and X_i - x = -(X_n+i - x) =
    scale L[:, i-1], so C[:, m] = Wc_1 scale sum_j (dev_1+j - dev_1+n+j) L[m, j]: the
    unscented RTS smoother's cross covariance (Sarkka 2008, eq. 9; Sarkka 2013, Alg. 9.3)."""
    f = wc1 * scale
    for i in range(n):
        for m in range(n):
            acc = 0.0
            for j in range(m + 1):  # L is lower triangular: L[m, j] = 0 for j > m
                acc += (dev[1 + j, i] - dev[1 + n + j, i]) * chol[m, j]
            ct[i, m] = f * acc


@inline_kernel
def moments(pts: NDArray[np.float64], npts: int, n: int, wm0: float, wm1: float, wc0: float,
             wc1: float, xp: NDArray[np.float64], pp: NDArray[np.float64]) -> None:
    """Weighted mean ``xp`` and covariance ``pp`` of the
    transformed points ``pts`` (left holding their deviations from the mean). Full rows
    (vectorised), the other points four at a time (a quarter of the loads and stores of P),
    then the upper triangle mirrored: P exactly symmetric."""
    for i in range(n):
        xp[i] = wm0 * pts[0, i]
    for ip in range(1, npts):
        for i in range(n):
            xp[i] += wm1 * pts[ip, i]
    for i in range(n):
        for j in range(n):
            pp[i, j] = 0.0
    for ip in range(npts):
        for i in range(n):
            pts[ip, i] -= xp[i]
    for i in range(n):
        a = pts[0, i] * wc0
        for j in range(n):
            pp[i, j] += a * pts[0, j]
    ip = 1
    while ip + 4 <= npts:
        for i in range(n):
            a0, a1 = pts[ip, i] * wc1, pts[ip + 1, i] * wc1
            a2, a3 = pts[ip + 2, i] * wc1, pts[ip + 3, i] * wc1
            for j in range(n):
                pp[i, j] += ((a0 * pts[ip, j] + a1 * pts[ip + 1, j])
                             + (a2 * pts[ip + 2, j] + a3 * pts[ip + 3, j]))
        ip += 4
    while ip < npts:
        for i in range(n):
            a = pts[ip, i] * wc1
            for j in range(n):
                pp[i, j] += a * pts[ip, j]
        ip += 1
    for i in range(n):
        for j in range(i + 1, n):
            pp[j, i] = pp[i, j]


@inline_kernel
def schmidt_update(xp: NDArray[np.float64], pp: NDArray[np.float64],
                   hp: NDArray[np.float64], s_mat: NDArray[np.float64],
                   nu: NDArray[np.float64], m: int, n: int, frozen: NDArray[np.bool_],
                   lu: NDArray[np.float64], rhs: NDArray[np.float64], kt: NDArray[np.float64],
                   nt: NDArray[np.float64]) -> tuple[bool, float]:
    """The linear update (Schmidt's frozen rows) of x^- = ``xp``,
    P^- = ``pp`` in place, with H P^- = ``hp`` (m, n), S = ``s_mat`` and the innovation
    ``nu``: K = (S^-1 H P^-)^T with the
    ``frozen`` states' rows zeroed, x = x^- + K nu, P in Joseph form, computed as M + N K^T with
    M = P^- - K (H P^-) and N = K S - (H P^-)^T (full rows, the upper triangle mirrored).
    Returns (False, 0) for a singular S, else (True, NIS). ``lu``, ``rhs``, ``kt``, ``nt``:
    work arrays."""
    for o in range(m):
        for o2 in range(m):
            lu[o, o2] = s_mat[o, o2]
        for j in range(n):
            rhs[o, j] = hp[o, j]
        rhs[o, n] = nu[o]
    if not lu_solve(lu, m, rhs, n + 1):
        return False, 0.0
    nis = 0.0
    for o in range(m):
        for i in range(n):
            kt[o, i] = 0.0 if frozen[i] else rhs[o, i]
        nis += nu[o] * rhs[o, n]
    for o in range(m):
        nuo = nu[o]
        for i in range(n):
            xp[i] += kt[o, i] * nuo
    for o in range(m):
        for i in range(n):
            nt[o, i] = -hp[o, i]
        for o2 in range(m):
            so = s_mat[o2, o]
            for i in range(n):
                nt[o, i] += kt[o2, i] * so
    for i in range(n):
        for o in range(m):
            ni = nt[o, i]
            ki = kt[o, i]
            for j in range(n):
                pp[i, j] += ni * kt[o, j] - ki * hp[o, j]
    for i in range(n):
        for j in range(i + 1, n):
            pp[j, i] = pp[i, j]
    return True, nis


@inline_kernel
def window_sum(a: NDArray[np.float64], w: int) -> float:
    """Sum of a[:w] in 8 interleaved partial sums (numpy's pairwise summation for w <= 128)."""
    if w < 8:
        tot = 0.0
        for i in range(w):
            tot += a[i]
        return tot
    r0, r1, r2, r3 = a[0], a[1], a[2], a[3]
    r4, r5, r6, r7 = a[4], a[5], a[6], a[7]
    i = 8
    while i + 8 <= w:
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    tot = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < w:
        tot += a[i]
        i += 1
    return tot
