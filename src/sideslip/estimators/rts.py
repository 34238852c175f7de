"""The Rauch-Tung-Striebel fixed-interval smoother's backward pass, generic over the model.

Given the filtered means and covariances x_k|k, P_k|k of a run and, for each interval, what
the forward pass predicted over it (x_k+1|k, P_k+1|k and the cross covariance
C_k+1 = cov(x_k+1, x_k | y_1..k), = A_k P_k|k for a linearised model), the backward pass is

    G_k = P_k|k A_k^T P_k+1|k^-1 = C_k+1^T P_k+1|k^-1,
    x_k|N = x_k|k + G_k (x_k+1|N - x_k+1|k),
    P_k|N = P_k|k + G_k (P_k+1|N - P_k+1|k) G_k^T,

backward from the last filtered sample, x_N|N (Rauch, Tung and Striebel 1965; Sarkka 2013,
ch. 8, Theorem 8.2; with C as the gain's cross covariance the same step is the unscented RTS
smoother's, Sarkka 2008 and 2013, ch. 9). G is solved through the Cholesky factor of
P_k+1|k, never an inverse, and P_k|N is written on its upper triangle and mirrored, so it stays
exactly symmetric.

What the forward pass predicted comes from a *transition* kernel,
``transition(k, xf, pf, model, wk) -> bool``: the prediction from sample k to k + 1 into
``wk.xp``, ``wk.pp``, ``wk.ct`` (C_k+1, i.e. A P_k|k), False when there is none. A filter can
store its predictions (:func:`stored_transition`: the UKF's, :mod:`.ukf_smoother`, with C from
its sigma points, and the textbook form the tests check) or recompute them from x_k|k (the
EKF's, :mod:`.ekf_smoother`, which keeps the smoother's memory to the filtered x and P).
:func:`backward_pass` makes the compiled loop of a transition.

Chunks of bounded memory, the same for every filter: :mod:`.smoother_chunks`.

References
----------
H. E. Rauch, F. Tung and C. T. Striebel, "Maximum likelihood estimates of linear dynamic
systems", AIAA Journal 3(8), 1445-1450, 1965.
S. Sarkka, "Unscented Rauch-Tung-Striebel smoother", IEEE Transactions on Automatic Control
53(3), 845-849, 2008.
S. Sarkka, *Bayesian Filtering and Smoothing*, Cambridge University Press, 2013, ch. 8-9.
"""

from __future__ import annotations

import types as pytypes
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import inline_kernel, kernel
from sideslip.estimators.sigma_points import cholesky

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class RtsWork(NamedTuple):
    """Work arrays of one backward step for n states (:meth:`empty`): the prediction ``xp``
    (n,), ``pp`` (n, n), its cross covariance ``ct`` (n, n; C = A P_k|k), the Cholesky factor
    ``lo`` of ``pp``, G^T ``gt``, a product ``w`` (n, n) and the mean correction ``dx`` (n,)."""

    xp: Array
    pp: Array
    ct: Array
    lo: Array
    gt: Array
    w: Array
    dx: Array

    @classmethod
    def empty(cls, n: int) -> RtsWork:
        """Zeroed work arrays for ``n`` states."""
        return cls(xp=np.zeros(n), pp=np.zeros((n, n)), ct=np.zeros((n, n)),
                   lo=np.zeros((n, n)), gt=np.zeros((n, n)), w=np.zeros((n, n)),
                   dx=np.zeros(n))


@inline_kernel
def cholesky_solve(lo: Array, n: int, b: Array) -> None:
    """B <- (L L^T)^-1 B for the lower Cholesky factor ``lo`` (n, n) and ``b`` (n, n), in place
    (forward then back substitution, column by column)."""
    for c in range(n):
        for i in range(n):
            acc = b[i, c]
            for j in range(i):
                acc -= lo[i, j] * b[j, c]
            b[i, c] = acc / lo[i, i]
        for i in range(n - 1, -1, -1):
            acc = b[i, c]
            for j in range(i + 1, n):
                acc -= lo[j, i] * b[j, c]
            b[i, c] = acc / lo[i, i]


@inline_kernel
def jacobian_cross(a: Array, pf: Array, ct: Array) -> None:
    """C = A P (n, n) into ``ct``: the cross covariance cov(x_k+1, x_k) of a linear(ised)
    transition A from a state of covariance P."""
    n = a.shape[0]
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for m in range(n):
                acc += a[i, m] * pf[m, j]
            ct[i, j] = acc


@inline_kernel
def rts_step(xf: Array, pf: Array, xs_next: Array, ps_next: Array, wk: RtsWork, xs: Array,
             ps: Array) -> bool:
    """One backward step (module docstring): x_k|N, P_k|N into ``xs``, ``ps`` from the filtered
    ``xf``, ``pf`` of sample k, the smoothed ``xs_next``, ``ps_next`` of k + 1 and the
    prediction in ``wk`` (xp, pp, ct). False, and nothing written, when P_k+1|k is not
    positive definite."""
    n = xf.shape[0]
    if not cholesky(wk.pp, n, 0.0, wk.lo):
        return False
    gt = wk.gt
    for i in range(n):
        for j in range(n):
            gt[i, j] = wk.ct[i, j]
    cholesky_solve(wk.lo, n, gt)  # G^T = P_k+1|k^-1 C (C = A P_k|k, P symmetric)
    for j in range(n):
        wk.dx[j] = xs_next[j] - wk.xp[j]
    for i in range(n):
        acc = xf[i]
        for j in range(n):
            acc += gt[j, i] * wk.dx[j]
        xs[i] = acc
    w = wk.w  # W = (P_k+1|N - P_k+1|k) G^T
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for m in range(n):
                acc += (ps_next[i, m] - wk.pp[i, m]) * gt[m, j]
            w[i, j] = acc
    for i in range(n):
        for j in range(i, n):
            acc = pf[i, j]
            for m in range(n):
                acc += gt[m, i] * w[m, j]
            ps[i, j] = acc
            ps[j, i] = acc
    return True


class StoredTransitions(NamedTuple):
    """Predictions a forward pass stored, one row per sample, row k + 1 over the interval
    from k to k + 1 (row 0 unused): ``xp`` (n, m), ``pp`` (n, m, m) and the cross covariance
    ``ct`` (n, m, m), C_k+1 = cov(x_k+1, x_k | y_1..k) (A P_k|k for a linear model, the sigma
    points' for the unscented transform: :func:`.sigma_points.cross_covariance`)."""

    xp: Array
    pp: Array
    ct: Array


@inline_kernel
def stored_transition(k: int, xf: Array, pf: Array, model: StoredTransitions,
                      wk: RtsWork) -> bool:
    """The stored prediction from sample k to k + 1 into ``wk`` (a transition kernel for
    :func:`backward_pass`)."""
    n = xf.shape[1]
    for i in range(n):
        wk.xp[i] = model.xp[k + 1, i]
        for j in range(n):
            wk.pp[i, j] = model.pp[k + 1, i, j]
            wk.ct[i, j] = model.ct[k + 1, i, j]
    return True


def _transition(*args: Any) -> bool:  # pragma: no cover - replaced in every backward_pass()
    raise NotImplementedError("a loop of backward_pass() calls its own transition kernel")


def _backward(n: int, start: BoolArray, xf: Array, pf: Array, model: Any, wk: RtsWork,
              xs: Array, ps: Array) -> int:
    xs[n - 1] = xf[n - 1]
    ps[n - 1] = pf[n - 1]
    failed = 0
    for k in range(n - 2, -1, -1):
        done = False
        if not start[k + 1] and _transition(k, xf, pf, model, wk):
            done = rts_step(xf[k], pf[k], xs[k + 1], ps[k + 1], wk, xs[k], ps[k])
            failed += 0 if done else 1
        if not done:  # the last sample of a segment (or no usable prediction): as filtered
            xs[k] = xf[k]
            ps[k] = pf[k]
    return failed


def backward_pass(transition: Callable[..., bool]) -> Callable[..., int]:
    """The compiled backward pass of a transition kernel (module docstring):
    ``loop(n, start, xf, pf, model, wk, xs, ps) -> failed``.

    Samples 0 .. n - 1 of ``xf`` (n, m), ``pf`` (n, m, m) into ``xs``, ``ps`` (same shapes),
    from x_n-1|N = x_n-1|n-1; ``start[k]``: sample k has no transition from k - 1 (the filter
    (re)started or parked there), so sample k - 1 ends a segment and is left as filtered; so is
    a sample whose step fails (P_k+1|k not positive definite), and ``failed`` counts those.
    ``model`` is what ``transition`` reads; ``wk``: :class:`RtsWork` for m states.

    A copy of one template whose global ``_transition`` is ``transition``, so numba inlines it
    and caches the loop under its own name (as :func:`.driver.scan`).
    """
    name = f"rts_{transition.__name__}"
    loop = pytypes.FunctionType(_backward.__code__,
                                {**_backward.__globals__, "_transition": transition}, name)
    loop.__qualname__ = name
    loop.__doc__ = f"The RTS backward pass of ``{transition.__name__}`` (:func:`backward_pass`)."
    return kernel(loop)  # type: ignore[no-any-return]


#: The backward pass over stored predictions (:class:`StoredTransitions`).
rts_stored = backward_pass(stored_transition)

