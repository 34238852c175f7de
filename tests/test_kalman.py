"""The pure Kalman maths against a textbook Kalman filter written out by hand."""

from __future__ import annotations

import numpy as np
import pytest

import naive_kalman as kalman


def _textbook_kf(x, p, zs, f, h, q, r):
    """Welch & Bishop (2001) Table 1-1/1-2, with an explicit inverse and P = (I - K H) P^-."""
    out = []
    for z in zs:
        x = f @ x
        p = f @ p @ f.T + q
        k = p @ h.T @ np.linalg.inv(h @ p @ h.T + r)
        x = x + k @ (z - h @ x)
        p = (np.eye(len(x)) - k @ h) @ p
        out.append((x, p))
    return out


def _cv_system(dt=0.1):
    f = np.array([[1.0, dt], [0.0, 1.0]])
    h = np.array([[1.0, 0.0]])
    q = 0.3 * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    r = np.array([[0.5**2]])
    return f, h, q, r


def test_linear_kf_equals_textbook_kf() -> None:
    f, h, q, r = _cv_system()
    rng = np.random.default_rng(1)
    zs = np.cumsum(rng.normal(size=(200, 1)), axis=0)
    x0, p0 = np.array([0.0, 1.0]), np.diag([4.0, 1.0])
    ref = _textbook_kf(x0, p0, zs, f, h, q, r)
    x, p = x0, p0
    for z, (x_ref, p_ref) in zip(zs, ref, strict=True):
        x, p = kalman.kf_predict(x, p, f, q)
        x, p, _, _ = kalman.kf_update(x, p, z, h, r)
        np.testing.assert_allclose(x, x_ref, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(p, p_ref, rtol=1e-9, atol=1e-12)


def test_ekf_with_a_linear_model_is_the_exact_kalman_filter() -> None:
    """dynamax's test_extended_kalman_filter_linear: the EKF on f(x) = F x, h(x) = H x."""
    f, h, q, r = _cv_system(0.05)
    rng = np.random.default_rng(2)
    zs = rng.normal(size=(100, 1))
    x0, p0 = np.array([1.0, -1.0]), np.eye(2)
    ref = _textbook_kf(x0, p0, zs, f, h, q, r)
    x, p = x0, p0
    for z, (x_ref, p_ref) in zip(zs, ref, strict=True):
        x, p = kalman.ekf_predict(lambda s: (f @ s, f), x, p, q)
        x, p, _, _ = kalman.ekf_update(lambda s: (h @ s, h), x, p, z, r)
        np.testing.assert_allclose(x, x_ref, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(p, p_ref, rtol=1e-9, atol=1e-12)


def test_joseph_form_is_symmetric_and_psd_for_any_gain() -> None:
    rng = np.random.default_rng(3)
    m = rng.normal(size=(8, 8))
    p = m @ m.T + 1e-3 * np.eye(8)
    h = rng.normal(size=(4, 8))
    r = np.diag(rng.uniform(0.1, 1.0, 4))
    s = kalman.innovation_covariance(p, h, r)
    k_opt = kalman.gain(p, h, s)
    joseph = kalman.joseph_covariance(p, k_opt, h, r)
    np.testing.assert_allclose(joseph, (np.eye(8) - k_opt @ h) @ p, atol=1e-9)
    k_bad = 3.0 * k_opt + rng.normal(size=k_opt.shape)
    p_bad = kalman.joseph_covariance(p, k_bad, h, r)
    assert np.array_equal(p_bad, p_bad.T)
    assert np.linalg.eigvalsh(p_bad).min() > 0


def test_functions_do_not_modify_their_arguments() -> None:
    f, h, q, r = _cv_system()
    x, p, z = np.array([1.0, 2.0]), np.eye(2), np.array([0.3])
    copies = [a.copy() for a in (x, p, f, q, h, r, z)]
    xp, pp = kalman.kf_predict(x, p, f, q)
    kalman.kf_update(xp, pp, z, h, r)
    for a, c in zip((x, p, f, q, h, r, z), copies, strict=True):
        assert np.array_equal(a, c)


def test_nis_is_chi_square_for_a_consistent_filter() -> None:
    """Mean NIS over a long simulated run of a correctly tuned filter ~ dim(z) = 1."""
    f, h, q, r = _cv_system()
    rng = np.random.default_rng(4)
    x_true = np.zeros(2)
    x, p = np.zeros(2), np.eye(2)
    chol_q = np.linalg.cholesky(q)
    values = []
    for _ in range(4000):
        x_true = f @ x_true + chol_q @ rng.normal(size=2)
        z = h @ x_true + rng.normal(0.0, 0.5, 1)
        x, p = kalman.kf_predict(x, p, f, q)
        x, p, _, nis = kalman.kf_update(x, p, z, h, r)
        values.append(nis)
    assert np.mean(values[100:]) == pytest.approx(1.0, abs=0.1)


def test_nis_by_hand() -> None:
    s = np.array([[4.0, 0.0], [0.0, 1.0]])
    assert kalman.nis(np.array([2.0, 1.0]), s) == pytest.approx(2.0)
