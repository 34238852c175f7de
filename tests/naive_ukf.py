"""The unscented transform in numpy: sigma points, a safe Cholesky, the weighted moments,
predict and update. The oracle of :mod:`sideslip.estimators.sigma_points`' kernels
(tests/test_ukf.py, tests/test_ukf_kernels.py, tests/naive_robust.py); the functions never
modify their arguments.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

import naive_kalman as kalman
from sideslip.estimators.sigma_points import SigmaWeights

Array = NDArray[np.float64]


def safe_cholesky(p: Array) -> Array:
    """Lower Cholesky factor of the symmetric part of ``p``, robust to round-off (module doc)."""
    ps = kalman.symmetrise(np.asarray(p, dtype=float))
    try:
        return np.asarray(np.linalg.cholesky(ps), dtype=np.float64)
    except np.linalg.LinAlgError:
        pass
    n = ps.shape[0]
    level = max(float(np.trace(ps)) / n, 1e-300)
    for jitter in (1e-12, 1e-10, 1e-8, 1e-6):
        try:
            return np.asarray(np.linalg.cholesky(ps + jitter * level * np.eye(n)),
                              dtype=np.float64)
        except np.linalg.LinAlgError:
            continue
    w, v = np.linalg.eigh(ps)
    w = np.maximum(w, 1e-6 * level)
    return np.asarray(np.linalg.cholesky((v * w) @ v.T), dtype=np.float64)


def sigma_points(m: Array, p: Array, weights: SigmaWeights) -> Array:
    """The 2n+1 sigma points of N(m, P), shape (2n+1, n); row 0 is the mean."""
    chol = safe_cholesky(p) * weights.scale
    n = m.shape[0]
    pts = np.empty((2 * n + 1, n))
    pts[0] = m
    pts[1:n + 1] = m + chol.T
    pts[n + 1:] = m - chol.T
    return pts


def unscented_moments(points: Array, weights: SigmaWeights) -> tuple[Array, Array]:
    """Weighted mean and covariance of transformed sigma points ``points`` (2n+1, k)."""
    mean = weights.mean @ points
    d = points - mean
    cov = kalman.symmetrise((d * weights.cov[:, None]).T @ d)
    return mean, cov


def unscented_transform(func: Callable[[Array], Array], m: Array, p: Array,
                        weights: SigmaWeights) -> tuple[Array, Array, Array]:
    """Mean, covariance and cross-covariance of y = func(x) for x ~ N(m, P).

    ``func`` maps a batch of points (2n+1, n) to (2n+1, k) (vectorised).

    Returns
    -------
    y_mean : ndarray, shape (k,)
    y_cov : ndarray, shape (k, k)
    cross : ndarray, shape (n, k)
        Cov(x, y).
    """
    pts = sigma_points(m, p, weights)
    ys = func(pts)
    y_mean, y_cov = unscented_moments(ys, weights)
    cross = ((pts - m) * weights.cov[:, None]).T @ (ys - y_mean)
    return y_mean, y_cov, cross


def ukf_predict(transition: Callable[[Array], Array], x: Array, p: Array, q: Array,
                weights: SigmaWeights) -> tuple[Array, Array]:
    """UKF time update: x^- and P^- = sum Wc (X_i - x^-)(X_i - x^-)^T + Q.

    ``transition`` maps a batch of states (2n+1, n) to the next states (2n+1, n).
    """
    x_pred, p_pred, _ = unscented_transform(transition, x, p, weights)
    return x_pred, kalman.symmetrise(p_pred + q)


def ukf_update(observe: Callable[[Array], Array], x_pred: Array, p_pred: Array, z: Array,
               r: Array, weights: SigmaWeights) -> tuple[Array, Array, Array, float]:
    """UKF measurement update for a nonlinear ``observe`` (batch (2n+1, n) -> (2n+1, m)).

    S = Pyy + R, K = Pxy S^-1, x = x^- + K (z - y^-), P = P^- - K S K^T (symmetrised).

    Returns
    -------
    x, p, s, nis
    """
    y_pred, pyy, pxy = unscented_transform(observe, x_pred, p_pred, weights)
    s = kalman.symmetrise(pyy + r)
    nu = z - y_pred
    k = np.linalg.solve(s, pxy.T).T
    x = x_pred + k @ nu
    p = kalman.symmetrise(p_pred - k @ s @ k.T)
    return x, p, s, kalman.nis(nu, s)
