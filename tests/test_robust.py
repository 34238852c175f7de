"""Robust estimator: load-dependent stiffness, adaptation, GNSS, NIS monitor, low speed."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest

import sideslip
from estimate_checks import assert_all_finite
from naive_robust_model import (
    dugoff_lateral_force,
    magic_lateral_force,
    tire_parameters,
    transition_batch,
)
from recordings import kinematic_recording_with_pose
from sideslip.estimators.adaptive import MIN_YAW_ACCEL, AdaptationConfig, excitation
from sideslip.estimators.gnss import pose_noise, pose_track
from sideslip.estimators.robust_config import (
    INIT_POSITION_STD,
    NO_POSE_ADAPTATION,
    STALE_FIX_AGE,
    BetaTerms,
    PoseFree,
    RobustConfig,
    RobustReason,
)
from sideslip.estimators.robust_filter import PoseSample, RobustFilter, run_robust
from sideslip.estimators.robust_model import (
    MU_MAX,
    MU_MIN,
    SCALE_MAX,
    SCALE_MIN,
    STIFFNESS_EXPONENT,
    ModelOptions,
    RobustModel,
    stiffness_factor,
)
from sideslip.params import NoiseSpec, load_vehicle
from sideslip.recording import Recording
from vehicle_variants import stiffer

VEHICLE = load_vehicle("punto")
NO_GNSS = RobustConfig(use_gnss=False)
#: The adaptive filter alone (the robust default runs it in a bank with a fixed-parameter twin)
ADAPTIVE = RobustConfig(model_bank=False)


@functools.cache
def _step_stiff(gnss_rate: float = 0.0, seed: int = 1) -> Recording:
    """ISO 7401 step steer, truth tires 1.4x stiffer than the estimator's file."""
    return sideslip.simulate("step", vehicle=stiffer(VEHICLE, 1.4), seed=seed,
                             noise=NoiseSpec(gnss_rate=gnss_rate))


def _mean_rmse_over_seeds(gnss_rate: float, config: RobustConfig | None = None) -> float:
    """Mean beta RMSE [deg] of ``run_robust`` on the x1.4 step, seeds 0-2."""
    errs = []
    for seed in range(3):
        rec = _step_stiff(gnss_rate, seed)
        errs.append(_rmse_deg(run_robust(rec, VEHICLE, config=config), rec))
    return float(np.mean(errs))


def _rmse_deg(est, rec) -> float:
    v = est.valid
    return float(np.degrees(np.sqrt(np.mean((est["beta"][v] - rec["true_beta"][v]) ** 2))))


# --- load-dependent stiffness --------------------------------------------------------------

@pytest.mark.parametrize("form", ["power", "pacejka"])
def test_load_stiffness_is_nominal_at_fz0_and_degressive(form: str) -> None:
    opt = ModelOptions(stiffness_load=form)
    fz0 = 4000.0
    fz = np.linspace(200.0, 3.0 * fz0, 300)
    g = stiffness_factor(fz, fz0, opt)
    assert math.isclose(float(stiffness_factor(np.array([fz0]), fz0, opt)[0]), 1.0,
                        rel_tol=1e-12)
    assert np.all(np.diff(g[fz <= 2 * fz0]) > 0)         # grows with load ...
    secant = g / fz
    assert np.all(np.diff(secant) < 0)                   # ... ever more slowly (degressive)
    assert np.all(np.diff(g, 2)[fz[1:-1] <= 2 * fz0] < 0)  # concave
    assert float(stiffness_factor(np.array([0.0]), fz0, opt)[0]) == 0.0


def test_power_law_default_and_constant_option() -> None:
    opt = ModelOptions()
    assert opt.stiffness_load == "power" and STIFFNESS_EXPONENT == 0.7
    np.testing.assert_allclose(stiffness_factor(np.array([8000.0]), 4000.0, opt), 2.0**0.7)
    np.testing.assert_array_equal(
        stiffness_factor(np.array([100.0, 4000.0, 9000.0]), 4000.0, ModelOptions.paper()), 1.0)


def test_axle_split_softens_the_axle_without_splitting_left_right() -> None:
    # lateral load transfer of +-50 % of the static load on both axles
    fz_f, fz_r = VEHICLE.static_loads()
    e = 0.5
    fz = np.array([fz_f * (1 - e), fz_f * (1 + e), fz_r * (1 - e), fz_r * (1 + e)])
    t = VEHICLE.tires
    c0 = np.array([t.cornering_stiffness_front] * 2 + [t.cornering_stiffness_rear] * 2)
    axle = RobustModel.build(VEHICLE, ModelOptions(stiffness_split="axle", adaptive=False,
                                                   pose=False))
    tire = RobustModel.build(VEHICLE, ModelOptions(stiffness_split="tire", adaptive=False,
                                                   pose=False))
    x = np.zeros((1, axle.layout.n))
    c_axle = tire_parameters(axle, x, fz)[0][0]
    c_tire = tire_parameters(tire, x, fz)[0][0]
    # by hand: the power law with p = 0.7 at (1 -+ e) Fz0
    lo, hi = (1 - e) ** 0.7, (1 + e) ** 0.7
    np.testing.assert_allclose(c_tire, c0 * [lo, hi, lo, hi], rtol=1e-12)
    np.testing.assert_allclose(c_axle, c0 * (lo + hi) / 2, rtol=1e-12)
    assert (lo + hi) / 2 < 0.98  # the degressive law softens the loaded axle
    # the same axle total either way
    np.testing.assert_allclose(c_axle[:2].sum(), c_tire[:2].sum(), rtol=1e-12)


@pytest.mark.parametrize("shape,curvature", [(1.3, 0.0), (1.3, -1.0), (1.6, 0.5)])
def test_magic_curve_slope_peak_and_symmetry(shape: float, curvature: float) -> None:
    c, fz, mu = 60000.0, 3500.0, 0.9
    f = functools.partial(magic_lateral_force, fz=fz, c=c, mu=mu, shape=shape,
                          curvature=curvature)
    h = 1e-6
    slope = (f(np.array(h)) - f(np.array(-h))) / (2 * h)
    assert math.isclose(float(slope), c, rel_tol=1e-6)           # C_alpha at 0
    alpha = np.linspace(-0.5, 0.5, 20001)
    fy = f(alpha)
    np.testing.assert_allclose(f(-alpha), -fy, rtol=0, atol=1e-9)  # odd
    assert math.isclose(float(np.max(fy)), mu * fz, rel_tol=1e-6)  # peak mu Fz ...
    assert np.all(np.abs(fy) <= mu * fz * (1 + 1e-12))            # ... and never above
    # the peak is where C atan(.) = pi/2; for E = 0 that is B tan(alpha) = tan(pi / (2 C))
    if curvature == 0.0:
        a_peak = math.atan(math.tan(math.pi / (2 * shape)) * shape * mu * fz / c)
        assert math.isclose(float(alpha[np.argmax(fy)]), a_peak, abs_tol=1e-4)
    # a lifted tire carries nothing
    assert float(magic_lateral_force(np.array(0.1), np.array(0.0), c, mu)) == 0.0
    assert float(magic_lateral_force(np.array(0.1), np.array(-50.0), c, mu)) == 0.0


def test_magic_curve_is_the_default_and_the_paper_keeps_dugoff() -> None:
    assert ModelOptions().lateral_curve == "magic"
    assert ModelOptions.paper().lateral_curve == "dugoff"
    u = np.array([0.04, 4000.0, 3500.0, 3800.0, 3300.0])
    x = np.zeros(RobustModel.build(VEHICLE, ModelOptions()).layout.n)
    x[1], x[2], x[0] = 20.0, -0.2, 0.15
    out = {}
    for curve in ("magic", "dugoff"):
        m = RobustModel.build(VEHICLE, ModelOptions(lateral_curve=curve))
        out[curve] = transition_batch(x, u, 0.5, m, 50)
    # both curves share the slope at 0: near-equal at small slip, different once they bend
    assert not np.allclose(out["magic"][3:7], out["dugoff"][3:7], rtol=1e-3)
    small = np.array(0.002)
    np.testing.assert_allclose(magic_lateral_force(small, 4000.0, 60000.0, 0.9),
                               dugoff_lateral_force(small, 4000.0, 60000.0, 0.9), rtol=1e-3)
    with pytest.raises(ValueError):
        ModelOptions(lateral_curve="brush")  # type: ignore[arg-type]


def test_model_batch_matches_single_states() -> None:
    model = RobustModel.build(VEHICLE, ModelOptions())
    rng = np.random.default_rng(0)
    x = np.zeros((5, model.layout.n))
    x[:, 0] = rng.normal(0, 0.2, 5)
    x[:, 1] = 15 + rng.normal(0, 1, 5)
    x[:, 2] = rng.normal(0, 0.3, 5)
    x[:, 3:7] = rng.normal(0, 1500, (5, 4))
    x[:, model.layout.params] = rng.normal(0, 0.2, (5, 3))
    u = np.array([0.03, 4000.0, 3500.0, 3800.0, 3300.0])
    batch = transition_batch(x, u, 0.01, model, 2)
    for i in range(5):
        np.testing.assert_allclose(transition_batch(x[i], u, 0.01, model, 2), batch[i])
    np.testing.assert_array_equal(batch[:, model.layout.params], x[:, model.layout.params])


# --- adaptation ----------------------------------------------------------------------------

def test_adaptive_stiffness_converges_toward_the_truths_scale() -> None:
    rec = _step_stiff()
    est = run_robust(rec, VEHICLE)
    kf, kr = est["stiffness_scale_front"][-1], est["stiffness_scale_rear"][-1]
    assert est["stiffness_scale_front"][0] == 1.0
    # the truth's tires are 1.4x the file at the static load; the estimator's other model errors
    # (its tire shape C, E, the Eq 1 loads) leave it a little short (measured 1.38 / 1.41)
    assert 1.2 < kf < 1.6 and 1.2 < kr < 1.6
    # excitation while turning only
    exc = est.extras["excitation"][:, 0].astype(bool)
    steer_on = rec.t > 1.3
    assert exc[steer_on].mean() > 0.9 and not exc[rec.t < 1.0].any()


def test_adaptive_states_freeze_on_straight_driving() -> None:
    # the step steer begins at 20 s: the 4 s simulated are all straight driving
    rec = sideslip.simulate("step", vehicle=stiffer(VEHICLE, 1.4), seed=2, start=20.0,
                            duration=4.0)
    est = run_robust(rec, VEHICLE, config=ADAPTIVE)
    assert not est.extras["excitation"].any()
    lay = est.metadata["states"]
    i = lay.index("log_stiffness_front")
    p = est.extras["augmented_covariance"]
    x = est.extras["augmented_state"]
    # no process noise and no information: mean and variance frozen at the prior
    np.testing.assert_allclose(x[:, i], 0.0, atol=1e-6)
    np.testing.assert_allclose(p[1:, i, i], p[1, i, i], rtol=1e-6)
    assert est["stiffness_scale_front"][-1] == pytest.approx(1.0, abs=1e-6)


#: The quasi-steady gate of the stiffness scales (an option; the robust default adapts the
#: yaw inertia instead and has no such gate)
QUASI = AdaptationConfig(yaw_inertia=False, max_yaw_accel=0.5)
QUASI_STEADY = RobustConfig(adaptation=QUASI)


def test_quasi_steady_gate_freezes_stiffness_in_yaw_transients() -> None:
    rec = _step_stiff()
    est = run_robust(rec, VEHICLE, config=QUASI_STEADY)
    assert "log_yaw_inertia" not in est.metadata["states"]
    exc = est.extras["excitation"][:, 0].astype(bool)
    # the truth's yaw acceleration, by finite differences of the true yaw rate
    yaw_acc = np.gradient(rec["true_yaw_rate"], rec.t)
    gate = QUASI.max_yaw_accel
    fast = np.abs(yaw_acc) > 1.5 * gate
    steady = (np.abs(yaw_acc) < 0.3 * gate) & (np.abs(rec["true_ay"]) > 2.0)
    assert fast.sum() >= 10 and steady.sum() > 100
    assert exc[fast].mean() < 0.1   # the steer ramp: k_f, k_r are not adapted ...
    assert exc[steady].mean() > 0.9  # ... the steady turn is where they are


def test_excitation_test() -> None:
    cfg = QUASI
    x = np.zeros(8)
    x[1] = 20.0
    fz = np.full(4, 4000.0)
    assert not excitation(x, fz, 0.9, cfg).stiffness
    x[0] = 0.1  # |r Vx| = 2 m/s^2
    x[3:7] = 1000.0
    e = excitation(x, fz, 0.9, cfg)
    assert e.stiffness and not e.friction
    x[3:7] = 0.6 * 0.9 * 4000.0
    assert excitation(x, fz, 0.9, cfg).friction
    x[1] = 3.0
    assert not excitation(x, fz, 0.9, cfg).stiffness
    x[1] = 20.0
    # a yaw transient above the quasi-steady gate freezes both
    e = excitation(x, fz, 0.9, cfg, yaw_accel=2.0 * cfg.max_yaw_accel)
    assert not e.stiffness and not e.friction
    assert excitation(x, fz, 0.9, cfg, yaw_accel=0.5 * cfg.max_yaw_accel).stiffness
    # the yaw-inertia scale: only in yaw transients, only when moving
    assert not excitation(x, fz, 0.9, cfg, yaw_accel=0.5 * MIN_YAW_ACCEL).yaw_inertia
    assert excitation(x, fz, 0.9, cfg, yaw_accel=-2.0 * MIN_YAW_ACCEL).yaw_inertia
    x[1] = 3.0
    assert not excitation(x, fz, 0.9, cfg, yaw_accel=2.0 * MIN_YAW_ACCEL).yaw_inertia


def _iz_scaled(factor: float) -> sideslip.VehicleParams:
    body = dataclasses.replace(VEHICLE.body, yaw_inertia=VEHICLE.body.yaw_inertia * factor)
    return dataclasses.replace(VEHICLE, body=body)


@functools.cache
def _yaw_inertia_scale(factor: float) -> tuple[float, float, float]:
    """Final s_Iz, and the fraction of samples where it is excited during the sine's yaw
    transients and in its straight lead-in, with the truth's Iz = factor x the file's."""
    rec = sideslip.simulate("paper-sine", vehicle=_iz_scaled(factor), seed=0)
    est = run_robust(rec, VEHICLE)
    exc = est.extras["excitation"][:, 2].astype(bool)
    yaw_acc = np.abs(np.gradient(rec["true_yaw_rate"], rec.t))
    gate = MIN_YAW_ACCEL
    return (float(est["yaw_inertia_scale"][-1]), float(exc[yaw_acc > 2.0 * gate].mean()),
            float(exc[rec.t < 0.9].mean()))


def test_yaw_inertia_scale_follows_the_truths_inertia() -> None:
    # the truth simulator's yaw inertia is 0.8 / 1 / 1.25 x the file's; measured 0.86 / 1.04 /
    # 1.27 (seeds 0-2: 0.85-0.88 / 1.02-1.07 / 1.27-1.31): the model's other errors (no roll
    # lag in its Eq 1 loads, its tire curve) leave a bias of ~+0.05
    low, nominal, high = (_yaw_inertia_scale(f)[0] for f in (0.8, 1.0, 1.25))
    assert low < 0.93 and high > 1.15 and abs(nominal - 1.0) < 0.1
    assert low < nominal < high


def test_yaw_inertia_scale_is_excited_in_yaw_transients_only() -> None:
    _, transient, straight = _yaw_inertia_scale(1.0)
    assert transient > 0.9 and straight == 0.0


def test_without_the_pose_the_yaw_inertia_is_not_adapted() -> None:
    # without the pose, beta has no absolute reference and an adapted Iz made the grid worse
    # (docs/robust.md): NO_POSE_ADAPTATION keeps it at the file's
    rec = _step_stiff()
    est = run_robust(rec, VEHICLE, config=NO_GNSS)
    assert "log_yaw_inertia" not in est.metadata["states"]
    assert "yaw_inertia_scale" not in est.columns
    assert "log_yaw_inertia" in run_robust(rec, VEHICLE).metadata["states"]


# --- GNSS fusion ---------------------------------------------------------------------------

def test_gnss_fusion_reduces_beta_error_under_stiffness_mismatch() -> None:
    rec = _step_stiff()
    with_gnss = run_robust(rec, VEHICLE)
    without = run_robust(rec, VEHICLE, config=NO_GNSS)
    assert with_gnss.metadata["gnss"] and not without.metadata["gnss"]
    e_gnss = _rmse_deg(with_gnss, rec)
    assert e_gnss < 0.05  # deg (measured 0.036); the paper's EKF has ~0.35 deg here
    # over seeds 0-2: measured 0.051 vs 0.21 deg (seed 1 alone: 0.036 vs 0.044)
    assert _mean_rmse_over_seeds(0.0) < 0.5 * _mean_rmse_over_seeds(0.0, NO_GNSS)
    paper = sideslip.estimate(rec, VEHICLE, method="ekf")
    assert e_gnss < 0.3 * _rmse_deg(paper, rec)


def test_gnss_at_a_lower_rate_uses_fresh_fixes_only() -> None:
    rec = _step_stiff(gnss_rate=10.0)
    track = pose_track(rec)
    assert track is not None
    assert 0.08 < track.position_fresh.mean() < 0.12
    # the same log without gnss_fresh: fixes found from the held values
    bare = Recording(t=rec.t, channels={k: rec[k] for k in rec.channels if k != "gnss_fresh"})
    np.testing.assert_array_equal(pose_track(bare).position_fresh, track.position_fresh)
    est = run_robust(rec, VEHICLE)
    fresh = track.position_fresh
    assert np.all(est.extras["pose_innovations"][~fresh] == 0.0)
    assert np.any(est.extras["pose_innovations"][fresh] != 0.0)
    # seed 1: measured 0.061 deg at 10 Hz (0.044 without fusion), ~0.38 for the paper's EKF
    e10 = _rmse_deg(est, rec)
    assert e10 < 0.3 * _rmse_deg(sideslip.estimate(rec, VEHICLE, method="ekf"), rec)
    # over seeds 0-2 a 10 Hz GNSS still beats no fusion: measured 0.073 vs 0.120 deg
    assert _mean_rmse_over_seeds(10.0) < 0.75 * _mean_rmse_over_seeds(10.0, NO_GNSS)


def test_a_restart_widens_a_held_fix_by_how_far_the_car_can_have_moved() -> None:
    """Initial pose variance: the fix's R and the extra init std, plus (Vx age)^2 on X, Y and
    (r age)^2 on psi for a fix that is not fresh on the restarting sample."""
    f = RobustFilter(VEHICLE, NoiseSpec(), RobustConfig())
    cfg, lay = f.config, f.layout
    u = np.array([0.02, 4000.0, 4000.0, 3500.0, 3500.0])
    z = np.array([0.3, 15.0, 0.0, 4.5])  # r [rad/s], Vx [m/s], ax, ay
    held = PoseSample(z=np.array([0.5, 10.0, -3.0]), heading=False, position=False)
    fresh = dataclasses.replace(held, heading=True, position=True)
    p_fresh = f.initial_state(u, z, fresh).P
    p_held = f.initial_state(u, z, held).P
    age = STALE_FIX_AGE
    assert age == 0.2
    assert p_held[lay.pos_x, lay.pos_x] - p_fresh[lay.pos_x, lay.pos_x] == pytest.approx(
        (15.0 * age) ** 2, rel=1e-12)  # 3 m: a 10 Hz fix at 15 m/s is up to 1.5 m behind
    assert p_held[lay.pos_y, lay.pos_y] - p_fresh[lay.pos_y, lay.pos_y] == pytest.approx(
        (15.0 * age) ** 2, rel=1e-12)
    assert p_held[lay.heading, lay.heading] - p_fresh[lay.heading, lay.heading] == \
        pytest.approx((0.3 * age) ** 2, rel=1e-12)
    assert p_fresh[lay.pos_x, lay.pos_x] == pytest.approx(
        pose_noise(NoiseSpec(), heading_floor=cfg.heading_floor,
                   position_floor=cfg.position_floor)[1] ** 2 + INIT_POSITION_STD**2,
        rel=1e-12)
    np.testing.assert_array_equal(f.initial_state(u, z, held).x, f.initial_state(u, z, fresh).x)


def test_without_the_pose_the_stiffness_level_does_not_run_away() -> None:
    """The suv's nominal circle without the pose: the no-pose gates (no quasi-steady gate, no
    adaptation above 0.5 utilisation) keep the stiffness scales within 1.3, where the pose's
    gates let the rear one run further (measured 1.39), and beta better than the EKF's."""
    suv = load_vehicle("suv")
    rec = sideslip.simulate("circle", vehicle=suv, seed=0)
    cfg = RobustConfig(use_gnss=False)
    assert RobustFilter(suv, config=cfg, with_pose=False).adaptation == NO_POSE_ADAPTATION
    assert RobustFilter(suv, with_pose=True).adaptation == AdaptationConfig()
    single = run_robust(rec, suv, config=dataclasses.replace(cfg, model_bank=False))
    assert single["stiffness_scale_rear"].max() < 1.3
    assert single["stiffness_scale_front"].max() < 1.3
    # without the pose, the pose filter's gates of the parameter block of three (mu, k_f, k_r)
    pose_gates = PoseFree(adaptation=QUASI)
    old = run_robust(rec, suv, config=dataclasses.replace(cfg, model_bank=False,
                                                          pose_free=pose_gates))
    assert old["stiffness_scale_rear"].max() > single["stiffness_scale_rear"].max() + 0.05
    est = run_robust(rec, suv, config=cfg)
    # measured 0.118 vs 0.127 deg (seed 0; the grid's 5 seeds: 0.093 vs 0.128)
    assert _rmse_deg(est, rec) < _rmse_deg(sideslip.estimate(rec, suv, method="ekf"), rec)


def test_without_pose_channels_the_filter_still_runs() -> None:
    rec = _step_stiff()
    bare = Recording(t=rec.t, channels={k: rec[k] for k in rec.channels
                                        if not k.startswith(("pos_", "heading", "quat_",
                                                             "gnss"))})
    est = run_robust(bare, VEHICLE)
    assert not est.metadata["gnss"]
    assert "heading" not in est.metadata["states"]
    assert np.all(np.isfinite(est["beta"]))
    assert _rmse_deg(est, rec) < 0.2


# --- consistency and the NIS monitor -------------------------------------------------------

def test_nis_monitor_flags_an_injected_break_and_recovers() -> None:
    rec = sideslip.simulate("paper-sine", vehicle=VEHICLE, seed=4)
    t = rec.t
    broken = (t >= 4.0) & (t < 5.0)
    # a model break: for 1 s the accelerometer reads 3 m/s^2 of lateral force the model lacks
    bad = rec.with_channels({"ay": rec["ay"] + np.where(broken, 3.0, 0.0)})
    est = run_robust(bad, VEHICLE)
    alarm = est["reason"] == RobustReason.NIS_ALARM
    assert not alarm[t < 4.0].any()
    assert alarm[(t >= 4.0) & (t < 5.5)].any()
    assert not alarm[t > 6.5].any()  # recovered: no alarms long after the break
    err = np.abs(np.degrees(est["beta"] - rec["true_beta"]))
    assert err[t > 7.0].max() < 0.25  # measured 0.20 deg
    off = run_robust(bad, VEHICLE, config=RobustConfig(nis_monitor=False))
    assert not (off["reason"] == RobustReason.NIS_ALARM).any()


def test_nominal_run_is_consistent_and_raises_no_alarm() -> None:
    rec = sideslip.simulate("paper-sine", vehicle=VEHICLE, seed=5)
    est = run_robust(rec, VEHICLE)
    v = est.valid
    e = est["beta"][v] - rec["true_beta"][v]
    coverage = np.mean(np.abs(e) <= 2 * est["beta_std"][v])
    assert 0.85 <= coverage <= 0.99
    assert not (est["reason"] == RobustReason.NIS_ALARM).any()
    assert est.metadata["method"] == "robust"
    assert sideslip.estimate(rec, VEHICLE, method="robust").metadata["method"] == "robust"


def test_beta_std_is_wider_in_transients_than_in_the_steady_turn() -> None:
    rec = _step_stiff()
    est = run_robust(rec, VEHICLE)
    v = est.valid
    err = est["beta"] - rec["true_beta"]
    coverage = np.mean(np.abs(err[v]) <= 2 * est["beta_std"][v])
    assert 0.85 <= coverage <= 0.99
    # the truth's beta rate: the timing term widens the band where beta moves
    rate = np.abs(np.gradient(rec["true_beta"], rec.t))
    moving = v & (rate > np.radians(2.0))
    still = v & (rate < np.radians(0.1)) & (np.abs(rec["true_ay"]) > 2.0)
    assert moving.sum() > 10 and still.sum() > 100
    assert np.median(est["beta_std"][moving]) > 1.5 * np.median(est["beta_std"][still])


def test_parameters_stay_in_the_models_range_on_data_no_tire_explains() -> None:
    # no-slip kinematic driving at 8.6 deg of steer: ay = 7.8 m/s^2 at zero slip angle
    rate = 100.0
    t = np.arange(int(20 * rate)) / rate
    speed = np.interp(t, [0, 5, 20], [5, 12, 12])
    rec = kinematic_recording_with_pose(speed, np.full_like(t, 0.15), rate)
    est = run_robust(rec, VEHICLE)
    assert_all_finite(est)
    x = est.extras["augmented_state"]
    lay = est.metadata["states"]
    k = x[:, [lay.index("log_stiffness_front"), lay.index("log_stiffness_rear")]]
    assert np.all(k >= math.log(SCALE_MIN) - 1e-12)
    assert np.all(k <= math.log(SCALE_MAX) + 1e-12)
    mu = x[:, lay.index("log_mu")]
    assert np.all((mu >= math.log(MU_MIN) - 1e-12) & (mu <= math.log(MU_MAX) + 1e-12))


# --- low speed -----------------------------------------------------------------------------

def test_no_nan_at_low_speed_and_kinematic_beta_while_parked() -> None:
    rate = 100.0
    t = np.arange(int(30 * rate)) / rate
    # standstill, launch to 12 m/s, back to a crawl of 1 m/s, stop
    speed = np.interp(t, [0, 5, 10, 18, 22, 26, 30], [0, 0, 12, 12, 1, 1, 0])
    steer = np.full_like(t, 0.15)
    rec = kinematic_recording_with_pose(speed, steer, rate)
    est = run_robust(rec, VEHICLE)
    assert_all_finite(est)
    slow = speed < 3.0
    assert not est.valid[slow].any()
    assert np.all(est["reason"][slow] == RobustReason.LOW_SPEED)
    expected = np.arctan(VEHICLE.body.cg_to_rear_axle * np.tan(rec["steer"]) / VEHICLE.wheelbase)
    np.testing.assert_allclose(est["beta"][slow], expected[slow], atol=1e-12)
    assert est.valid[(t > 8.0) & (t < 18.0)].all()
    # adapted parameters survive the parking: the scale at the end is the one before the stop
    assert np.isfinite(est["stiffness_scale_front"]).all()


def test_reversing_is_parked_without_nan() -> None:
    n = 100 * 10
    speed = -np.clip(np.arange(n) / 100.0, 0, 4.0)
    rec = kinematic_recording_with_pose(speed, np.full(n, -0.1))
    est = run_robust(rec, VEHICLE)
    assert_all_finite(est)
    assert not est.valid.any()


def test_step_is_pure() -> None:
    f = RobustFilter(VEHICLE)
    u = f.inputs(0.02, 0.0, 1.0)
    z = f.measurements(0.05, 15.0, 0.0, 1.0)
    s0 = f.initial_state(u, z)
    x0, p0 = s0.x.copy(), s0.P.copy()
    s1, _ = f.step(s0, u, z, 0.01)
    np.testing.assert_array_equal(s0.x, x0)
    np.testing.assert_array_equal(s0.P, p0)
    assert s1.x.shape == (f.layout.n,) == (15,)


def test_config_validation_names_the_field() -> None:
    with pytest.raises(ValueError, match="heading_noise"):
        RobustConfig(heading_noise=-1.0)
    with pytest.raises(ValueError, match="stiffness_load"):
        ModelOptions(stiffness_load="cubic")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_yaw_accel"):
        AdaptationConfig(max_yaw_accel=float("nan"))
    # the filter decides the yaw-inertia block from the adaptation in use: a value in the
    # model options would be overwritten, so it is refused rather than ignored
    with pytest.raises(ValueError, match="adaptation.yaw_inertia"):
        RobustConfig(model=ModelOptions(adaptive=True, adaptive_yaw_inertia=True))
    with pytest.raises(ValueError, match="BetaTerms.rate"):
        BetaTerms(rate=-0.1)
