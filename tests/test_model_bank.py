"""The two-filter bank of the robust estimator: mode probabilities, mixture moments, the bank."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import sideslip
from sideslip.estimators.model_bank import (
    mixture_moments,
    mode_probabilities,
    smoothed_mode_probabilities,
)
from sideslip.estimators.robust_filter import RobustConfig, RobustFilter, run_robust
from sideslip.params import load_vehicle

VEHICLE = load_vehicle("punto")


def _probabilities(diff, informative=None, dt=0.01, rate=0.0, prior=0.5):
    diff = np.asarray(diff, dtype=float)
    inf = np.ones(diff.size, dtype=bool) if informative is None else np.asarray(informative)
    return mode_probabilities(diff, np.zeros_like(diff), inf, np.full(diff.size, dt), rate,
                              prior)


def test_without_switching_the_probability_is_bayes_rule() -> None:
    rng = np.random.default_rng(0)
    diff = rng.normal(0.0, 0.3, 200)
    p = _probabilities(diff, prior=0.2)
    # posterior odds = prior odds x the product of likelihood ratios
    odds = 0.2 / 0.8 * np.exp(np.cumsum(diff))
    np.testing.assert_allclose(p, odds / (1.0 + odds), rtol=1e-12)


def test_switching_alone_relaxes_toward_one_half_at_the_switch_rate() -> None:
    n, dt, rate = 500, 0.01, 0.5
    p = _probabilities(np.zeros(n), informative=np.zeros(n, bool), dt=dt, rate=rate, prior=0.9)
    # p_k - 1/2 = (1 - 2 rate dt)^(k+1) (p_prior - 1/2): every sample is switched over its dt
    k = np.arange(1, n + 1)
    np.testing.assert_allclose(p - 0.5, 0.4 * (1.0 - 2.0 * rate * dt) ** k, rtol=1e-12)


def test_uninformative_and_non_finite_samples_leave_the_probability() -> None:
    diff = np.array([1.0, np.nan, 5.0, 1.0])
    p = _probabilities(diff, informative=[True, True, False, True])
    assert p[1] == p[0] and p[2] == p[0]
    assert p[3] == pytest.approx(1.0 / (1.0 + math.exp(-2.0)))


def test_overwhelming_evidence_cannot_lock_the_bank() -> None:
    # 1000 nats for "a", then 1 nat per sample for "b": without the switch the odds would
    # need 1000 samples to turn (30 with the log-odds clip); with it, p(b) is bounded below by
    # ~rate dt and the bank turns in ~10
    diff = np.r_[np.full(100, 10.0), np.full(300, -1.0)]
    p = _probabilities(diff, rate=0.03)
    assert p[99] > 1.0 - 1e-6
    assert p[110] < 0.05 and p[-1] < 1e-3
    locked = _probabilities(diff, rate=0.0)
    assert locked[110] > 0.999


def test_mixture_moments_are_those_of_the_mixture() -> None:
    rng = np.random.default_rng(1)
    n, dim = 3, 4
    xa, xb = rng.normal(size=(n, dim)), rng.normal(size=(n, dim))
    la, lb = rng.normal(size=(n, dim, dim)), rng.normal(size=(n, dim, dim))
    pa, pb = la @ la.transpose(0, 2, 1), lb @ lb.transpose(0, 2, 1)
    w = np.array([0.0, 0.3, 1.0])
    x, p = mixture_moments(w, xa, pa, xb, pb)
    for i in range(n):
        # E[x] and E[x x^T] - E[x] E[x]^T of the mixture, from the components' moments
        m2 = w[i] * (pa[i] + np.outer(xa[i], xa[i])) + (1 - w[i]) * (pb[i] + np.outer(xb[i], xb[i]))
        mean = w[i] * xa[i] + (1 - w[i]) * xb[i]
        np.testing.assert_allclose(x[i], mean, atol=1e-12)
        np.testing.assert_allclose(p[i], m2 - np.outer(mean, mean), atol=1e-12)


def test_mixture_of_headings_across_pi_stays_at_pi() -> None:
    xa = np.array([[math.pi - 0.01]])
    xb = np.array([[-math.pi + 0.01]])
    zero = np.zeros((1, 1, 1))
    x, p = mixture_moments(np.array([0.5]), xa, zero, xb, zero, angle=0)
    assert abs(abs(x[0, 0]) - math.pi) < 1e-9
    assert p[0, 0, 0] == pytest.approx(0.01**2, rel=1e-9)  # half the 0.02 rad spread, squared


def _rmse_deg(est, rec) -> float:
    keep = np.asarray(est.valid, bool)
    err = np.asarray(est["beta"]) - np.asarray(rec["true_beta"])
    return float(np.degrees(np.sqrt(np.mean(err[keep] ** 2))))


def test_bank_follows_the_adaptive_filter_when_the_file_is_wrong() -> None:
    t = VEHICLE.tires
    soft = dataclasses.replace(VEHICLE, tires=dataclasses.replace(
        t, cornering_stiffness_front=0.7 * t.cornering_stiffness_front,
        cornering_stiffness_rear=0.7 * t.cornering_stiffness_rear))
    rec = sideslip.simulate("step", vehicle=soft, seed=0)
    bank = run_robust(rec, VEHICLE)
    adaptive = run_robust(rec, VEHICLE, config=RobustConfig(model_bank=False))
    w = np.asarray(bank["adaptive_probability"])
    turning = rec.t > 3.0
    assert w[turning].mean() > 0.95
    assert _rmse_deg(bank, rec) < 1.2 * _rmse_deg(adaptive, rec)


def test_bank_leans_on_the_file_when_it_is_right() -> None:
    # the paper's test on the punto, truth = the estimator's file: the adaptation has nothing
    # to explain but the model's own errors, and the fixed twin predicts the data as well
    rec = sideslip.simulate("paper-sine", vehicle=VEHICLE, seed=1)
    bank = run_robust(rec, VEHICLE)
    adaptive = run_robust(rec, VEHICLE, config=RobustConfig(model_bank=False))
    w = np.asarray(bank["adaptive_probability"])[np.asarray(bank.valid, bool)]
    assert w.mean() < 0.5
    assert _rmse_deg(bank, rec) < _rmse_deg(adaptive, rec)
    assert bank.metadata["model_bank"] is True
    assert "adaptive_probability" not in adaptive.columns


def test_fixed_twin_has_no_parameter_block_and_the_same_pose() -> None:
    flt = RobustFilter(VEHICLE, with_pose=True)
    twin = flt.fixed_twin()
    assert flt.layout.adaptive and not twin.layout.adaptive
    assert twin.layout.has_pose and twin.layout.n == flt.layout.n - flt.layout.n_params == 11
    assert not twin.config.model_bank


def test_smoothed_probabilities_are_the_forward_backward_of_the_two_state_chain() -> None:
    """The filtered and smoothed probabilities against Rabiner's (1989) scaled forward-backward
    of the same two-state Markov chain, written here in numpy (emissions: the likelihoods)."""
    rng = np.random.default_rng(3)
    n, rate, prior = 400, 2.0, 0.3
    dt = rng.uniform(0.005, 0.02, n)
    shift = np.where(np.arange(n) < n // 2, 0.2, -0.3)  # the data favour a, then b
    loglik = np.stack([rng.normal(shift, 0.5), np.zeros(n)], axis=1)
    p = mode_probabilities(loglik[:, 0], loglik[:, 1], np.ones(n, dtype=bool), dt, rate, prior)
    s = smoothed_mode_probabilities(p, dt[1:], rate)

    def switch(k: int) -> np.ndarray:
        pi = min(rate * dt[k], 0.5)
        return np.array([[1.0 - pi, pi], [pi, 1.0 - pi]])

    alpha, beta = np.empty((n, 2)), np.ones((n, 2))
    prev = np.array([prior, 1.0 - prior])
    for k in range(n):
        a = (switch(k).T @ prev) * np.exp(loglik[k])
        alpha[k] = prev = a / a.sum()
    for k in range(n - 2, -1, -1):
        b = switch(k + 1) @ (np.exp(loglik[k + 1]) * beta[k + 1])
        beta[k] = b / b.sum()
    gamma = alpha * beta
    gamma /= gamma.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(p, alpha[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(s, gamma[:, 0], rtol=0, atol=1e-12)
    assert s[-1] == p[-1]
    assert np.abs(s - p).max() > 0.1  # the later samples do move it
