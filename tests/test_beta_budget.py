"""The reported beta_std budget of the robust filter: its low-pass, its friction term, its
correction term and the bank's budget by hypothesis."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import sideslip
from sideslip.estimates import Estimates
from sideslip.estimators.beta_budget import (
    beta_rate,
    correction_rate,
    explained_variance,
    explained_variance_block,
    lowpass,
)
from sideslip.estimators.robust_config import (
    BETA_RATE_SMOOTHING,
    BetaTerms,
    PoseFree,
    RobustConfig,
)
from sideslip.estimators.robust_filter import (
    RobustFilter,
    run_robust,
)
from sideslip.estimators.state import Input, State
from sideslip.params.loader import load_vehicle
from sideslip.params.noise import NoiseSpec
from vehicle_variants import stiffer

VEHICLE = load_vehicle("punto")
#: the body velocities (Vx, Vy) in the state
BODY = slice(State.VX, State.VY + 1)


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
    """For (g, theta) jointly Gaussian, Var(g) - Var(g | theta) = 1 / [P^-1]_gg removed.

    The expected value is a difference of two variances of g: it is known to a few ulps of
    Var(g), not of itself, so the tolerance is relative to Var(g) where it is small."""
    rng = np.random.default_rng(5)
    jac, cross, var, expect, scale = [], [], [], [], []
    for _ in range(20):
        a = rng.standard_normal((3, 3))
        p = a @ a.T + 0.1 * np.eye(3)  # states (vx, vy, theta)
        j = rng.standard_normal(2)
        # the joint covariance of g = j . (vx, vy) and theta
        m = np.array([[j @ p[:2, :2] @ j, j @ p[:2, 2]], [j @ p[:2, 2], p[2, 2]]])
        conditional = 1.0 / np.linalg.inv(m)[0, 0]
        jac.append(j), cross.append(p[:2, 2]), var.append(p[2, 2])
        expect.append(m[0, 0] - conditional)
        scale.append(m[0, 0])
    got = explained_variance(np.array(jac), np.array(cross), np.array(var))
    # the inverse of a 2 x 2 of condition number up to ~1e3 loses ~1e3 ulps of Var(g)
    tolerance = 1e-9 * np.abs(expect) + 1e-12 * np.array(scale)
    assert np.all(np.abs(got - np.array(expect)) <= tolerance), (got, expect)
    none = explained_variance(np.ones((2, 2)), np.ones((2, 2)), np.zeros(2))
    np.testing.assert_array_equal(none, 0.0)


def _beta_jacobian(est: Estimates) -> np.ndarray:
    """d beta / d(Vx, Vy) (N, 2) of the estimate's state, by hand: (-Vy, Vx) / V^2."""
    x = est.extras["augmented_state"]
    vx, vy = x[:, State.VX], x[:, State.VY]
    return np.stack([-vy, vx], axis=-1) / (vx**2 + vy**2)[:, None]


def _propagated_and_friction(est: Estimates, f: RobustFilter) -> tuple[np.ndarray, np.ndarray]:
    p = est.extras["augmented_covariance"]
    jac = _beta_jacobian(est)
    total = np.einsum("ni,nij,nj->n", jac, p[:, BODY, BODY], jac)
    mu = f.layout.log_mu
    c = np.einsum("ni,ni->n", jac, p[:, BODY, mu])
    return total, c**2 / p[:, mu, mu]


def test_reported_beta_std_assembles_the_propagated_parts() -> None:
    """With the timing and beta terms off, beta_std^2 is 0.1^2 (propagated - friction part)
    + the friction part at full scale, recomputed here from the reported covariance."""
    rec = sideslip.simulate("circle", vehicle=VEHICLE, seed=1)
    cfg = RobustConfig(beta_terms=BetaTerms())
    est = run_robust(rec, VEHICLE, config=cfg)
    flt = RobustFilter(VEHICLE, config=cfg).for_recording(rec)
    total, friction = _propagated_and_friction(est, flt)
    on = est.valid
    assert np.all(friction[on] <= total[on] * (1 + 1e-9))
    assert np.max(friction[on] / total[on]) > 0.1  # the friction state matters somewhere
    expect = np.sqrt(0.01 * (total - friction) + friction)
    np.testing.assert_allclose(est["beta_std"][on], expect[on], rtol=1e-9)


def test_smoothed_timing_term_is_narrower_in_the_steady_turn_and_keeps_the_step() -> None:
    """The low-pass (BETA_RATE_SMOOTHING) removes the force states' noise from d beta/dt
    (steady part of the step narrower) while the transient stays wide: the band against the
    same band with the unsmoothed d beta/dt in its timing term, both from the filter's own
    states."""
    rec = sideslip.simulate("step", vehicle=VEHICLE, seed=2)
    cfg = RobustConfig(beta_terms=BetaTerms(rate=0.25))
    flt = RobustFilter(VEHICLE, NoiseSpec(), cfg).for_recording(rec)
    est = flt.run(rec)
    steer = flt.loop_inputs(rec).u_point[:, Input.STEER]
    rate = beta_rate(est.extras["augmented_state"], steer, flt.model.mass, cfg.base.min_speed)
    rate_smooth = lowpass(rate, est.t, BETA_RATE_SMOOTHING, math.nan, math.nan)
    smooth = np.asarray(est["beta_std"])
    on = est.valid
    assert np.all(smooth[on] ** 2 >= (0.25 * rate_smooth[on]) ** 2)  # the term is in the band
    raw = np.sqrt(smooth**2 + 0.25**2 * (rate**2 - rate_smooth**2))
    t = rec.t
    steady = on & (t > 3.0)
    ramp = on & (t > 1.0) & (t < 1.4)
    # measured 0.74 (the interval-mean loads already halve the accelerometer noise's share)
    assert np.median(smooth[steady]) < 0.8 * np.median(raw[steady])
    assert np.max(smooth[ramp]) > 0.5 * np.max(raw[ramp])
    assert np.median(smooth[ramp]) > 3 * np.median(smooth[steady])


def test_correction_rate_by_hand() -> None:
    t = np.array([0.0, 0.01, 0.02, 0.02])
    beta = np.array([0.0, 0.01, 0.03, 0.05])
    rate = np.array([0.5, 0.5, 1.0, 1.0])
    # first sample: no previous beta, 0; then 1 - 0.5 and 2 - 1; a zero interval: 0
    np.testing.assert_allclose(correction_rate(beta, rate, t, math.nan, math.nan),
                               [0.0, 0.5, 1.0, 0.0], rtol=1e-12)
    # continuing a piece: the first difference is to the previous piece's last sample
    got = correction_rate(beta[1:], rate[1:], t[1:], 0.0, 0.0)
    np.testing.assert_allclose(got, [0.5, 1.0, 0.0], rtol=1e-12)


def _band(maneuver: str, factor: float, cfg: RobustConfig) -> tuple[float, float, float]:
    """Mean beta_std, beta RMSE and +-2 sigma coverage of a run against the truth."""
    rec = sideslip.simulate(maneuver, vehicle=stiffer(VEHICLE, factor), seed=0)
    est = run_robust(rec, VEHICLE, config=cfg)
    ok = est.valid
    err = np.asarray(est["beta"])[ok] - np.asarray(rec["true_beta"])[ok]
    std = np.asarray(est["beta_std"])[ok]
    coverage = float(np.mean(np.abs(err) <= 2 * std))
    return float(np.mean(std)), float(np.sqrt(np.mean(err**2))), coverage


def test_correction_term_grows_with_the_model_error() -> None:
    """With only the correction term on (and the scaled P), the band of a lane change is wider
    on a file whose tires are 1/0.7 too stiff than on the right file, as the error is
    (measured: mean std 0.086 vs 0.036 deg, RMSE 0.065 vs 0.016 deg)."""
    only = RobustConfig(beta_terms=BetaTerms(correction=0.8))
    right, wrong = _band("lane-change", 1.0, only), _band("lane-change", 0.7, only)
    assert wrong[1] > 2.0 * right[1]
    assert wrong[0] > 1.5 * right[0]


def test_band_follows_the_error_not_the_slip_rate() -> None:
    """On a slalom beta changes fast where the model fits: the timing term alone (the
    session-4 budget) made the band ~9x the error (mean std 0.24 deg, RMSE 0.026 deg); with the
    correction term it is ~3x and still covers; on a wrong file it still covers >= 85 %
    (measured 89 %)."""
    old = RobustConfig(beta_terms=BetaTerms(consider=0.025, rate=0.25))
    std_old, rmse, _ = _band("slalom", 1.0, old)
    std_new, rmse_new, cov = _band("slalom", 1.0, RobustConfig())
    assert rmse_new == rmse  # the budget does not touch the estimate
    assert std_new < 0.4 * std_old and cov > 0.9
    assert _band("slalom", 0.7, RobustConfig())[2] > 0.85


def test_explained_variance_of_a_block_is_the_schur_complement() -> None:
    """Var(g) - Var(g | theta) for a block theta of 3 states: m_gg - m_gt m_tt^-1 m_tg removed,
    computed here from the joint covariance; for one state the same as explained_variance."""
    rng = np.random.default_rng(6)
    jac, cross, cov, expect = [], [], [], []
    for _ in range(20):
        a = rng.standard_normal((5, 5))
        p = a @ a.T + 0.1 * np.eye(5)  # states (vx, vy, theta_1..3)
        j = rng.standard_normal(2)
        m_gt = j @ p[:2, 2:]
        conditional = j @ p[:2, :2] @ j - m_gt @ np.linalg.solve(p[2:, 2:], m_gt)
        jac.append(j), cross.append(p[:2, 2:]), cov.append(p[2:, 2:])
        expect.append(j @ p[:2, :2] @ j - conditional)
    got = explained_variance_block(np.array(jac), np.array(cross), np.array(cov))
    np.testing.assert_allclose(got, expect, rtol=1e-9)
    one = explained_variance_block(np.array(jac), np.array(cross)[:, :, :1],
                                   np.array(cov)[:, :1, :1])
    single = explained_variance(np.array(jac), np.array(cross)[:, :, 0], np.array(cov)[:, 0, 0])
    np.testing.assert_allclose(one, single, rtol=1e-9)


def test_without_the_pose_the_band_includes_the_stiffness_level() -> None:
    """Without the pose the stiffness level is observable only in transients, and the reported
    band includes what the parameter block's uncertainty explains (NO_POSE_BETA): on the step
    with tires 1.4x the file's, beta is 0.21 deg off and the band covers it 86 % of the time
    (with the friction part only: 26 %)."""
    rec = sideslip.simulate("step", vehicle=stiffer(VEHICLE, 1.4), seed=0)
    friction_only = RobustConfig(
        use_gnss=False, pose_free=PoseFree(beta_terms=BetaTerms(consider=0.025, rate=0.25)))

    def coverage(cfg: RobustConfig) -> float:
        est = run_robust(rec, VEHICLE, config=cfg)
        ok = est.valid
        err = np.asarray(est["beta"])[ok] - np.asarray(rec["true_beta"])[ok]
        return float(np.mean(np.abs(err) <= 2 * np.asarray(est["beta_std"])[ok]))

    assert coverage(RobustConfig(use_gnss=False)) > 0.8
    assert coverage(friction_only) < 0.4


def _members(rec, cfg: RobustConfig) -> tuple[RobustFilter, Estimates, Estimates, Estimates]:
    """The bank's filter and estimate and, filtered apart, its adaptive filter's and its fixed
    twin's estimates."""
    flt = RobustFilter(VEHICLE, NoiseSpec(), cfg).for_recording(rec)
    alone = dataclasses.replace(cfg, model_bank=False)
    adaptive = RobustFilter(VEHICLE, NoiseSpec(), alone).run(rec)
    return flt, flt.run(rec), adaptive, flt.fixed_twin().run(rec)


def test_the_bank_budget_reports_the_hypotheses_spread_at_full_scale() -> None:
    """BetaTerms.by_hypothesis: the mixture's sigma_P^2 holds the spread of its two hypotheses,
    D = w (1 - w) (beta_a - beta_f)^2 to first order, recomputed here from the adaptive filter
    and the fixed twin run apart; it is reported at full scale and only the rest is scaled
    (0.1). On a lane change with tires 1/0.7 too stiff in the file the spread matters."""
    rec = sideslip.simulate("lane-change", vehicle=stiffer(VEHICLE, 0.7), seed=0)
    cfg = RobustConfig(beta_terms=BetaTerms(by_hypothesis=True))
    flt, mixed, adaptive, fixed = _members(rec, cfg)
    total, friction = _propagated_and_friction(mixed, flt)
    w = np.asarray(mixed["adaptive_probability"])
    beta_a = np.arctan2(adaptive["vy"], adaptive["vx"])
    beta_f = np.arctan2(fixed["vy"], fixed["vx"])
    spread = w * (1.0 - w) * (beta_a - beta_f) ** 2
    on = mixed.valid
    assert np.all(spread[on] <= total[on] * 1.001)  # a part of the mixture's variance
    assert np.max(spread[on] / (0.01 * total[on])) > 3.0  # which the 0.1 scale hid
    diff = adaptive.extras["augmented_state"][:, BODY] - fixed.extras["augmented_state"][:, BODY]
    linear = w * (1.0 - w) * np.einsum("ni,ni->n", _beta_jacobian(mixed), diff) ** 2
    np.testing.assert_allclose(mixed.extras["bank_difference"], diff, rtol=1e-9, atol=1e-12)
    big = on & (spread > 1e-3 * np.max(spread[on]))
    np.testing.assert_allclose(linear[big], spread[big], rtol=2e-3)
    expect = np.sqrt(0.01 * np.maximum(total - friction - linear, 0.0) + friction + linear)
    np.testing.assert_allclose(mixed["beta_std"][on], expect[on], rtol=1e-9)


def test_the_bank_budget_weights_the_timing_term_by_the_adaptive_probability() -> None:
    """BetaTerms.by_hypothesis: the timing term is the adaptive hypothesis' model error, so it
    enters weighted by that hypothesis' probability w: what it adds to the variance is w times
    what it adds to the single budget (both from the same states: the budget does not change
    the estimate)."""
    rec = sideslip.simulate("slalom", vehicle=VEHICLE, seed=0)

    def var(**terms: object) -> tuple[np.ndarray, Estimates]:
        est = run_robust(rec, VEHICLE, config=RobustConfig(beta_terms=BetaTerms(**terms)))
        return np.asarray(est["beta_std"]) ** 2, est

    split_timing, est = var(rate=0.25, by_hypothesis=True)
    split, _ = var(by_hypothesis=True)
    single_timing, _ = var(rate=0.25)
    single, _ = var()
    w = np.asarray(est["adaptive_probability"])
    on = est.valid
    assert np.max(w[on]) - np.min(w[on]) > 0.3  # the weight moves: not a constant factor
    np.testing.assert_allclose((split_timing - split)[on], (w * (single_timing - single))[on],
                               rtol=1e-9, atol=1e-16)
