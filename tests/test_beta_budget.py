"""The reported beta_std budget of the robust filter: its low-pass and its friction term."""

from __future__ import annotations

import math

import numpy as np
import pytest

import sideslip
from sideslip.estimates import Estimates
from sideslip.estimators.beta_budget import explained_variance, lowpass
from sideslip.estimators.robust_filter import RobustConfig, RobustFilter, run_robust
from sideslip.estimators.state import State
from sideslip.params.loader import load_vehicle

VEHICLE = load_vehicle("punto")


def test_lowpass_step_response_is_the_exponential_on_uneven_samples() -> None:
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.002, 0.03, 200))
    y = lowpass(np.ones_like(t), t, 0.1, 0.0, 0.0)
    np.testing.assert_allclose(y, 1.0 - np.exp(-t / 0.1), rtol=1e-12, atol=1e-15)


def test_lowpass_starts_at_the_first_sample_and_holds_over_nans() -> None:
    t = np.arange(6) * 0.01
    x = np.array([2.0, 2.0, np.nan, np.nan, 2.0, 4.0])
    y = lowpass(x, t, 0.05, math.nan, math.nan)
    np.testing.assert_array_equal(y[:5], 2.0)
    a = 1.0 - math.exp(-0.01 / 0.05)
    assert y[5] == pytest.approx(2.0 + a * 2.0, rel=1e-14)


def test_lowpass_in_pieces_is_exactly_the_whole() -> None:
    rng = np.random.default_rng(4)
    t = np.arange(500) * 0.01
    x = rng.standard_normal(500)
    whole = lowpass(x, t, 0.1, math.nan, math.nan)
    first = lowpass(x[:137], t[:137], 0.1, math.nan, math.nan)
    rest = lowpass(x[137:], t[137:], 0.1, float(t[136]), float(first[-1]))
    np.testing.assert_array_equal(np.concatenate([first, rest]), whole)


def test_explained_variance_is_the_variance_conditioning_removes() -> None:
    """For (g, theta) jointly Gaussian, Var(g) - Var(g | theta) = 1 / [P^-1]_gg removed."""
    rng = np.random.default_rng(5)
    jac, cross, var, expect = [], [], [], []
    for _ in range(20):
        a = rng.standard_normal((3, 3))
        p = a @ a.T + 0.1 * np.eye(3)  # states (vx, vy, theta)
        j = rng.standard_normal(2)
        # the joint covariance of g = j . (vx, vy) and theta
        m = np.array([[j @ p[:2, :2] @ j, j @ p[:2, 2]], [j @ p[:2, 2], p[2, 2]]])
        conditional = 1.0 / np.linalg.inv(m)[0, 0]
        jac.append(j), cross.append(p[:2, 2]), var.append(p[2, 2])
        expect.append(m[0, 0] - conditional)
    got = explained_variance(np.array(jac), np.array(cross), np.array(var))
    np.testing.assert_allclose(got, expect, rtol=1e-9)
    none = explained_variance(np.ones((2, 2)), np.ones((2, 2)), np.zeros(2))
    np.testing.assert_array_equal(none, 0.0)


def _propagated_and_friction(est: Estimates, f: RobustFilter) -> tuple[np.ndarray, np.ndarray]:
    x, p = est.extras["augmented_state"], est.extras["augmented_covariance"]
    vx, vy = x[:, State.VX], x[:, State.VY]
    jac = np.stack([-vy, vx], axis=-1) / (vx**2 + vy**2)[:, None]
    body = slice(State.VX, State.VY + 1)
    total = np.einsum("ni,nij,nj->n", jac, p[:, body, body], jac)
    mu = f.layout.log_mu
    c = np.einsum("ni,ni->n", jac, p[:, body, mu])
    return total, c**2 / p[:, mu, mu]


@pytest.mark.parametrize("friction_scale", [0.1, 1.0])
def test_reported_beta_std_assembles_the_propagated_parts(friction_scale: float) -> None:
    """With the timing and beta terms off, beta_std^2 is 0.1^2 (propagated - friction part)
    + friction_scale^2 friction part, recomputed here from the reported covariance; with the
    friction scale equal to the noise scale it is the plain 0.1 sigma_P."""
    rec = sideslip.simulate("circle", vehicle=VEHICLE, seed=1)
    cfg = RobustConfig.robust(beta_consider=0.0, beta_rate_consider=0.0,
                              beta_friction_scale=friction_scale)
    est = run_robust(rec, VEHICLE, config=cfg)
    flt = RobustFilter(VEHICLE, config=cfg)._matching(rec)
    total, friction = _propagated_and_friction(est, flt)
    on = est.valid
    assert np.all(friction[on] <= total[on] * (1 + 1e-9))
    assert np.max(friction[on] / total[on]) > 0.1  # the friction state matters somewhere
    expect = np.sqrt(0.01 * (total - friction) + friction_scale**2 * friction)
    np.testing.assert_allclose(est["beta_std"][on], expect[on], rtol=1e-9)
    if friction_scale == 0.1:
        np.testing.assert_allclose(est["beta_std"][on], 0.1 * np.sqrt(total[on]), rtol=1e-9)


def test_smoothed_timing_term_is_narrower_in_the_steady_turn_and_keeps_the_step() -> None:
    """The low-pass removes the force states' noise from d beta/dt (steady part of the step
    narrower) while the transient stays wide."""
    rec = sideslip.simulate("step", vehicle=VEHICLE, seed=2)
    cfg = RobustConfig.robust(beta_consider=0.0)
    raw = run_robust(rec, VEHICLE, config=RobustConfig.robust(beta_consider=0.0,
                                                              beta_rate_smoothing=0.0))
    smooth = run_robust(rec, VEHICLE, config=cfg)
    t = rec.t
    steady = raw.valid & (t > 3.0)
    ramp = raw.valid & (t > 1.0) & (t < 1.4)
    assert np.median(smooth["beta_std"][steady]) < 0.7 * np.median(raw["beta_std"][steady])
    assert np.max(smooth["beta_std"][ramp]) > 0.5 * np.max(raw["beta_std"][ramp])
    assert np.median(smooth["beta_std"][ramp]) > 3 * np.median(smooth["beta_std"][steady])
