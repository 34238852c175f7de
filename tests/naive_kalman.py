"""Kalman-filter maths in numpy: predict and update on arrays, returning new arrays; the oracle
of the filters' linear-algebra kernels (:mod:`sideslip.estimators.small_linalg`,
:mod:`sideslip.estimators.sigma_points`), checked against a textbook Kalman filter written out
by hand (tests/test_kalman.py). The functions never modify their arguments.

References
----------
Kalman (1960); Welch and Bishop (2001), "An introduction to the Kalman filter" (paper Eqs 12-13);
Bucy and Joseph (1968) for the Joseph-form covariance update; Bar-Shalom, Li and Kirubarajan
(2001), "Estimation with Applications to Tracking and Navigation", sec. 5.4 (NIS).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def symmetrise(p: Array) -> Array:
    """(P + P^T) / 2: removes the round-off asymmetry that products of matrices accumulate."""
    return 0.5 * (p + p.T)


def predict_covariance(p: Array, a: Array, q: Array) -> Array:
    """A priori covariance P^- = A P A^T + Q (paper Eq 12), symmetrised.

    Parameters
    ----------
    p : ndarray, shape (n, n)
        Covariance after the previous update.
    a : ndarray, shape (n, n)
        Jacobian of the discrete transition at the previous estimate (paper Eq 14).
    q : ndarray, shape (n, n)
        Discrete process-noise covariance of the step.
    """
    return symmetrise(a @ p @ a.T + q)


def innovation_covariance(p_pred: Array, h: Array, r: Array) -> Array:
    """S = H P^- H^T + R, symmetrised."""
    return symmetrise(h @ p_pred @ h.T + r)


def gain(p_pred: Array, h: Array, s: Array) -> Array:
    """Kalman gain K = P^- H^T S^-1 (paper Eq 13), by a linear solve rather than an inverse."""
    return np.asarray(np.linalg.solve(s, h @ p_pred).T, dtype=np.float64)


def joseph_covariance(p_pred: Array, k: Array, h: Array, r: Array) -> Array:
    """Joseph-form update P = (I - K H) P^- (I - K H)^T + K R K^T, symmetrised.

    Algebraically equal to the paper's (I - K H) P^- (Eq 13) for the optimal gain, but a sum of
    two positive semi-definite terms for *any* gain, so round-off cannot make it indefinite.
    """
    i_kh = np.eye(p_pred.shape[0]) - k @ h
    return symmetrise(i_kh @ p_pred @ i_kh.T + k @ r @ k.T)


def nis(innovation: Array, s: Array) -> float:
    """Normalised innovation squared nu^T S^-1 nu; chi-square with dim(nu) dof if consistent."""
    return float(innovation @ np.linalg.solve(s, innovation))


def update(
    x_pred: Array, p_pred: Array, innovation: Array, h: Array, r: Array
) -> tuple[Array, Array, Array, float]:
    """Measurement update given the innovation nu = z - h(x^-) and the Jacobian H.

    Parameters
    ----------
    x_pred, p_pred : ndarray, shapes (n,), (n, n)
        A priori mean and covariance.
    innovation : ndarray, shape (m,)
        z - h(x^-) (for a linear model z - H x^-).
    h : ndarray, shape (m, n)
        Measurement Jacobian at x^- (paper Eq 15).
    r : ndarray, shape (m, m)
        Measurement-noise covariance.

    Returns
    -------
    x, p : ndarray
        A posteriori mean x^- + K nu and Joseph-form covariance.
    s : ndarray, shape (m, m)
        Innovation covariance.
    nis : float
        nu^T S^-1 nu.
    """
    s = innovation_covariance(p_pred, h, r)
    # one solve for both S^-1 H P^- (the gain) and S^-1 nu (the NIS)
    rhs = np.empty((s.shape[0], p_pred.shape[0] + 1))
    rhs[:, :-1] = h @ p_pred
    rhs[:, -1] = innovation
    sol = np.linalg.solve(s, rhs)
    k = np.asarray(sol[:, :-1].T, dtype=np.float64)
    x = x_pred + k @ innovation
    p = joseph_covariance(p_pred, k, h, r)
    return x, p, s, float(innovation @ sol[:, -1])


def kf_predict(x: Array, p: Array, f: Array, q: Array) -> tuple[Array, Array]:
    """Linear time update x^- = F x, P^- = F P F^T + Q."""
    return f @ x, predict_covariance(p, f, q)


def kf_update(
    x_pred: Array, p_pred: Array, z: Array, h: Array, r: Array
) -> tuple[Array, Array, Array, float]:
    """Linear measurement update: :func:`update` with the innovation z - H x^-."""
    return update(x_pred, p_pred, z - h @ x_pred, h, r)


def ekf_predict(
    transition: Callable[[Array], tuple[Array, Array]], x: Array, p: Array, q: Array
) -> tuple[Array, Array]:
    """EKF time update (paper Eq 12) for a transition returning (f(x), df/dx)."""
    x_pred, a = transition(x)
    return x_pred, predict_covariance(p, a, q)


def ekf_update(
    observe: Callable[[Array], tuple[Array, Array]], x_pred: Array, p_pred: Array, z: Array,
    r: Array,
) -> tuple[Array, Array, Array, float]:
    """EKF measurement update (paper Eq 13) for an observation returning (h(x), dh/dx)."""
    y_pred, h = observe(x_pred)
    return update(x_pred, p_pred, z - y_pred, h, r)


def rts_smooth(xf: Array, pf: Array, xp: Array, pp: Array, a: Array) -> tuple[Array, Array]:
    """The Rauch-Tung-Striebel smoother of one segment (Sarkka 2013, Theorem 8.2): filtered
    ``xf``, ``pf``; rows k + 1 of ``xp``, ``pp``, ``a`` the prediction from k to k + 1."""
    xs, ps = xf.copy(), pf.copy()
    for k in range(len(xf) - 2, -1, -1):
        g = np.linalg.solve(pp[k + 1], a[k + 1] @ pf[k]).T  # P A^T Pp^-1 (Pp symmetric)
        xs[k] = xf[k] + g @ (xs[k + 1] - xp[k + 1])
        ps[k] = pf[k] + g @ (ps[k + 1] - pp[k + 1]) @ g.T
    return xs, ps
