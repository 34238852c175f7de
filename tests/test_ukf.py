"""Unscented-transform maths and the plain UKF against the paper's EKF."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

import naive_kalman as kalman
import sideslip
from naive_ukf import (
    SigmaWeights,
    safe_cholesky,
    sigma_points,
    ukf_predict,
    ukf_update,
    unscented_transform,
)
from sideslip.estimators import run_ekf
from sideslip.estimators.robust_filter import RobustConfig, RobustFilter, run_ukf
from sideslip.params import load_vehicle

VEHICLE = load_vehicle("punto")


def _random_cov(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return a @ a.T + 0.1 * np.eye(n)


@pytest.mark.parametrize(("n", "alpha", "beta", "kappa"),
                         [(1, 1.0, 2.0, 0.0), (5, 1.0, 2.0, 0.0), (14, 1.0, 2.0, 0.0),
                          (8, 0.5, 2.0, 0.0), (3, 1e-3, 2.0, 0.0), (4, 1.0, 0.0, 3.0 - 4)])
def test_weights_sum_to_one_and_match_formula(n: int, alpha: float, beta: float,
                                              kappa: float) -> None:
    w = SigmaWeights.merwe(n, alpha, beta, kappa)
    assert w.mean.shape == w.cov.shape == (2 * n + 1,)
    assert math.isclose(w.mean.sum(), 1.0, rel_tol=0, abs_tol=1e-9)
    lam = alpha**2 * (n + kappa) - n
    assert math.isclose(w.scale, math.sqrt(n + lam))
    assert math.isclose(w.cov[0], lam / (n + lam) + 1 - alpha**2 + beta)
    np.testing.assert_allclose(w.mean[1:], 1.0 / (2 * (n + lam)))


def test_default_weights_are_all_positive_for_the_covariance() -> None:
    w = SigmaWeights.merwe(14)
    assert w.mean[0] == 0.0
    assert w.cov[0] == 2.0
    assert np.all(w.cov > 0)


def test_invalid_weights_are_rejected() -> None:
    with pytest.raises(ValueError, match="n must be"):
        SigmaWeights.merwe(0)
    with pytest.raises(ValueError, match="n \\+ lambda"):
        SigmaWeights.merwe(3, alpha=1.0, kappa=-3.0)


@pytest.mark.parametrize("n", [2, 8, 14])
def test_points_reproduce_mean_and_covariance(n: int) -> None:
    rng = np.random.default_rng(n)
    m, p = rng.normal(size=n), _random_cov(rng, n)
    w = SigmaWeights.merwe(n)
    pts = sigma_points(m, p, w)
    np.testing.assert_allclose(w.mean @ pts, m, atol=1e-12)
    d = pts - m
    np.testing.assert_allclose((d * w.cov[:, None]).T @ d, p, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize(("n", "k", "alpha"), [(3, 2, 1.0), (8, 4, 1.0), (14, 7, 1.0),
                                               (6, 3, 0.3)])
def test_linear_transform_is_exact(n: int, k: int, alpha: float) -> None:
    rng = np.random.default_rng(100 + n)
    m, p = rng.normal(size=n), _random_cov(rng, n)
    a, b = rng.normal(size=(k, n)), rng.normal(size=k)
    w = SigmaWeights.merwe(n, alpha=alpha)
    y, pyy, pxy = unscented_transform(lambda x: x @ a.T + b, m, p, w)
    np.testing.assert_allclose(y, a @ m + b, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(pyy, a @ p @ a.T, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(pxy, p @ a.T, rtol=1e-8, atol=1e-9)


def test_linear_ukf_equals_kalman_filter() -> None:
    """Predict and update of a linear model: the UKF is the Kalman filter, to round-off."""
    rng = np.random.default_rng(7)
    n, k = 5, 3
    x, p = rng.normal(size=n), _random_cov(rng, n)
    f, q = np.eye(n) + 0.1 * rng.normal(size=(n, n)), 0.01 * np.eye(n)
    h, r = rng.normal(size=(k, n)), 0.2 * np.eye(k)
    z = rng.normal(size=k)
    w = SigmaWeights.merwe(n)
    xu, pu = ukf_predict(lambda s: s @ f.T, x, p, q, w)
    xk, pk = kalman.kf_predict(x, p, f, q)
    np.testing.assert_allclose(xu, xk, atol=1e-10)
    np.testing.assert_allclose(pu, pk, rtol=1e-9, atol=1e-10)
    xu2, pu2, su, nisu = ukf_update(lambda s: s @ h.T, xu, pu, z, r, w)
    xk2, pk2, sk, nisk = kalman.kf_update(xk, pk, z, h, r)
    np.testing.assert_allclose(xu2, xk2, atol=1e-9)
    np.testing.assert_allclose(pu2, pk2, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(su, sk, rtol=1e-9)
    assert math.isclose(nisu, nisk, rel_tol=1e-8)


def test_safe_cholesky_survives_semidefinite_and_asymmetric_input() -> None:
    v = np.array([[1.0, 2.0, 3.0]])
    p = v.T @ v  # rank 1
    p[0, 1] += 1e-12  # round-off asymmetry
    chol = safe_cholesky(p)
    assert np.all(np.isfinite(chol))
    np.testing.assert_allclose(chol @ chol.T, 0.5 * (p + p.T), atol=1e-5)


@functools.cache
def _near_linear() -> sideslip.Recording:
    # 1 deg road-wheel sine at 15 m/s: ~0.1 g, the tires far from saturation
    return sideslip.simulate("paper-sine", vehicle=VEHICLE, seed=3, amplitude_deg=1.0,
                             periods=2, duration=6.0)


def test_ukf_agrees_with_ekf_on_a_near_linear_run() -> None:
    rec = _near_linear()
    ekf, ukf = run_ekf(rec, VEHICLE), run_ukf(rec, VEHICLE)
    assert ukf.metadata["method"] == "ukf"
    both = ekf.valid & ukf.valid
    assert both.mean() > 0.9
    d_beta = np.degrees(np.abs(ekf["beta"] - ukf["beta"]))[both]
    assert d_beta.max() < 0.005  # deg; the true |beta| reaches ~0.1 deg
    np.testing.assert_allclose(ukf["beta_std"][both], ekf["beta_std"][both], rtol=0.02)
    for w in ("fl", "rr"):
        assert np.abs(ekf[f"fy_{w}"] - ukf[f"fy_{w}"])[both].max() < 20.0  # N


def test_ukf_step_is_pure_and_run_drives_step() -> None:
    f = RobustFilter(VEHICLE, config=RobustConfig.ukf(), with_pose=False)
    u = f.inputs(0.02, 0.0, 1.0)
    z = f.measurements(0.05, 15.0, 0.0, 1.0)
    s0 = f.initial_state(u, z)
    x0, p0 = s0.x.copy(), s0.P.copy()
    s1, info = f.step(s0, u, z, 0.01)
    np.testing.assert_array_equal(s0.x, x0)
    np.testing.assert_array_equal(s0.P, p0)
    assert s1.x.shape == (8,)
    assert np.all(np.linalg.eigvalsh(s1.P) > 0)
    assert info.dof == 4
