"""The paper's EKF end to end on model-matched synthetic recordings."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from estimate_checks import assert_all_finite as _assert_all_finite
from recordings import kinematic_recording as _kinematic_recording
from recordings import synthetic_recording
from sideslip.estimates import ESTIMATE_COLUMNS
from sideslip.estimators import EkfConfig, EkfState, PaperEKF, Reason, State, run_ekf
from sideslip.estimators.ekf_params import SETTLE_TIME, SPEED_HYSTERESIS
from sideslip.estimators.paper_ekf import interval_mean
from sideslip.params import NoiseSpec, load_vehicle
from sideslip.physics.wheels import WHEELS
from sideslip.recording import Recording

VEHICLE = load_vehicle("punto")


@functools.cache
def _sine(rate: float = 100.0, duration: float = 8.0, seed: int = 0) -> Recording:
    return synthetic_recording(rate=rate, duration=duration, seed=seed)


def _beta_error_deg(rec: Recording, est) -> np.ndarray:
    v = est.valid
    return np.degrees(est["beta"][v] - rec["true_beta"][v])


def test_estimates_have_every_column_and_no_nan() -> None:
    rec = _sine()
    est = run_ekf(rec, VEHICLE)
    for name in ESTIMATE_COLUMNS:
        assert name in est
        assert np.all(np.isfinite(est[name])), name
    for name in ("vy_std", "yaw_rate_std", "fx_front_std", "nis", *(f"fy_{w}_std" for w in WHEELS)):
        assert np.all(np.isfinite(est[name])), name
    n = len(rec)
    assert est.extras["state"].shape == (n, 8)
    assert est.extras["covariance"].shape == (n, 8, 8)
    assert est.extras["innovations"].shape == (n, 4)
    assert est.extras["innovation_cov"].shape == (n, 4, 4)
    assert est.metadata["method"] == "ekf"
    assert est.metadata["vehicle"] == VEHICLE.name
    assert est.metadata["config"]["min_speed"] == 3.0
    # derived columns are the documented functions of the state
    x = est.extras["state"]
    np.testing.assert_allclose(est["beta"], np.arctan(x[:, State.VY] / x[:, State.VX]))
    np.testing.assert_allclose(est["mu_y_fl"], est["fy_fl"] / est["fz_fl"])
    # the first samples settle, then everything is valid
    assert not est.valid[0] and est.valid[100:].all()


def test_model_matched_accuracy_and_consistency() -> None:
    """Model-matched truth with the paper's sensor noise: beta within a few hundredths of a
    degree and the +-2 sigma band covering it."""
    rec = _sine()
    est = run_ekf(rec, VEHICLE)
    err = _beta_error_deg(rec, est)
    assert np.sqrt(np.mean(err**2)) < 0.1
    inside = np.abs(err) < 2 * np.degrees(est["beta_std"][est.valid])
    assert inside.mean() > 0.9
    for w in WHEELS:
        fy_err = (est[f"fy_{w}"] - rec[f"true_fy_{w}"])[est.valid]
        assert np.sqrt(np.mean(fy_err**2)) < 150.0  # N, vs. peak forces of ~2-3 kN


def test_step_and_run_give_identical_numbers() -> None:
    rec = _sine(duration=3.0)
    ekf = PaperEKF(VEHICLE)
    est = ekf.run(rec)  # step() runs one sample through run()'s compiled loop
    # run() steps with the inputs over each sample interval (paper_ekf.interval_mean)
    u = ekf.inputs(*(interval_mean(rec[name]) for name in ("steer", "ax", "ay")))
    vx = 0.5 * VEHICLE.tires.wheel_radius * (rec["omega_rl"] + rec["omega_rr"])
    z = ekf.measurements(rec["yaw_rate"], vx, rec["ax"], rec["ay"])
    state = ekf.initial_state(u[0], z[0])
    xs = [state.x]
    for k in range(1, len(rec)):
        state, _ = ekf.step(state, u[k], z[k], float(rec.t[k] - rec.t[k - 1]))
        xs.append(state.x)
    np.testing.assert_array_equal(np.array(xs), est.extras["state"])
    np.testing.assert_array_equal(state.P, est.extras["covariance"][-1])


def test_step_is_pure() -> None:
    ekf = PaperEKF(VEHICLE)
    u, z = ekf.inputs(0.02, 0.0, 1.0), ekf.measurements(0.05, 15.0, 0.0, 1.0)
    state = ekf.initial_state(u, z)
    x0, p0 = state.x.copy(), state.P.copy()
    u0, z0 = u.copy(), z.copy()
    new, _ = ekf.step(state, u, z, 0.01)
    new2, _ = ekf.step(state, u, z, 0.01)
    assert np.array_equal(state.x, x0) and np.array_equal(state.P, p0)
    assert np.array_equal(u, u0) and np.array_equal(z, z0)
    assert np.array_equal(new.x, new2.x) and new is not state
    with pytest.raises(AttributeError):
        state.x = x0  # type: ignore[misc]


def test_covariance_symmetric_positive_definite_every_step() -> None:
    rec = _sine(duration=8.0, seed=3)
    est = run_ekf(rec, VEHICLE)
    ps = est.extras["covariance"]
    assert np.array_equal(ps, np.transpose(ps, (0, 2, 1)))
    assert np.linalg.eigvalsh(ps).min() > 0.0


@pytest.mark.parametrize("rate", [10.0, 20.0, 50.0, 100.0, 200.0])
def test_stable_at_any_sample_rate(rate: float) -> None:
    """No divergence from 10 to 200 Hz at 15 m/s (explicit Euler on Eq 10 diverges at 20 Hz)."""
    rec = _sine(rate=rate, duration=6.0, seed=1)
    est = run_ekf(rec, VEHICLE)
    assert est.valid.mean() > 0.9
    err = _beta_error_deg(rec, est)
    assert np.all(np.isfinite(est.extras["state"]))
    assert np.abs(err).max() < 0.5
    assert np.sqrt(np.mean(err**2)) < 0.15
    for w in WHEELS:
        assert np.abs(est[f"fy_{w}"]).max() < VEHICLE.tires.friction * 6000.0


def test_left_turn_steady_state() -> None:
    rec = synthetic_recording(steer=lambda t: np.full(np.shape(t), math.radians(1.5)),
                              duration=4.0, seed=5)
    est = run_ekf(rec, VEHICLE)
    tail = slice(-100, None)
    assert np.all(est["fy_fl"][tail] > 0) and np.all(est["fy_fr"][tail] > 0)
    assert np.all(est["fy_rl"][tail] > 0) and np.all(est["fy_rr"][tail] > 0)
    assert np.all(est["yaw_rate"][tail] > 0)
    ay_model = (est["fy_fl"] + est["fy_fr"] + est["fy_rl"] + est["fy_rr"])[tail]
    assert np.all(ay_model > 0)
    assert np.all(est["alpha_fl"][tail] > 0)


def test_mirror_symmetry_noiseless() -> None:
    steer = functools.partial(_steer_sine, sign=1.0)
    left = synthetic_recording(steer=steer, duration=3.0, noise=NoiseSpec.noiseless())
    right = synthetic_recording(steer=functools.partial(_steer_sine, sign=-1.0), duration=3.0,
                                noise=NoiseSpec.noiseless())
    noise = NoiseSpec()
    a, b = run_ekf(left, VEHICLE, noise), run_ekf(right, VEHICLE, noise)
    np.testing.assert_allclose(a["beta"], -b["beta"], atol=1e-9)
    np.testing.assert_allclose(a["fy_fl"], -b["fy_fr"], atol=1e-5)


def _steer_sine(t, sign):
    return sign * np.where(t > 0.5, math.radians(2.0) * np.sin(2 * np.pi * 0.5 * (t - 0.5)), 0.0)


# --- low speed ------------------------------------------------------------------------------

def test_standstill_for_minutes() -> None:
    n = 100 * 120  # two minutes at 100 Hz
    rec = _kinematic_recording(np.zeros(n), np.full(n, 0.2))
    est = run_ekf(rec, VEHICLE)
    _assert_all_finite(est)
    assert not est.valid.any()
    assert np.all(est["reason"] == Reason.LOW_SPEED)
    expected = math.atan(VEHICLE.body.cg_to_rear_axle * math.tan(0.2) / VEHICLE.wheelbase)
    np.testing.assert_allclose(est["beta"], expected, atol=0.01)  # measured steer is noisy
    assert np.all(est["fy_fl"] == 0.0)


def test_reversing() -> None:
    n = 100 * 20
    speed = -np.clip(np.arange(n) / 100.0, 0, 4.0)  # back up to -4 m/s
    rec = _kinematic_recording(speed, np.full(n, -0.1))
    est = run_ekf(rec, VEHICLE)
    _assert_all_finite(est)
    assert not est.valid.any()
    assert np.all(np.abs(est["beta"]) < math.radians(10))


def test_speed_step_from_standstill_recovers() -> None:
    rate = 100.0
    t = np.arange(int(20 * rate)) / rate
    speed = np.clip((t - 2.0) * 3.0, 0.0, 15.0)  # 0 for 2 s, 3 m/s^2 up to 15 m/s
    steer = np.where(t > 12.0, 0.03 * np.sin(2 * np.pi * 0.3 * (t - 12.0)), 0.0)
    rec = _kinematic_recording(speed, steer, rate)
    est = run_ekf(rec, VEHICLE)
    _assert_all_finite(est)
    below = speed < 3.0
    assert not est.valid[below].any()
    cfg = EkfConfig()
    restart = np.argmax(speed > cfg.min_speed + SPEED_HYSTERESIS + 0.1)
    assert est.valid[restart + int(SETTLE_TIME * rate) + 5:].all()
    err = np.degrees(est["beta"] - rec["true_beta"])
    assert np.abs(err).max() < 3.0  # kinematic truth vs dynamic model: loose


def test_stop_and_go_hysteresis() -> None:
    """Speed hovering around min_speed does not chatter: it restarts only above the band."""
    rate = 100.0
    t = np.arange(int(10 * rate)) / rate
    speed = 3.2 + 0.2 * np.sin(2 * np.pi * 0.5 * t) + np.where(t > 5.0, 2.0, 0.0)
    rec = _kinematic_recording(speed, np.zeros_like(t), rate)
    ekf = PaperEKF(VEHICLE, NoiseSpec(wheel_speed_std=0.0))
    est = ekf.run(rec.with_channels({"omega_rl": speed / VEHICLE.tires.wheel_radius,
                                     "omega_rr": speed / VEHICLE.tires.wheel_radius}))
    active = est["reason"] != Reason.LOW_SPEED
    # started (first sample 3.2 >= 3) and stays running while speed >= 3 m/s
    assert active[speed >= 3.0].all()
    assert not active[speed < 3.0].any()


def test_vx_channel_when_no_wheel_speeds() -> None:
    rec = _sine(duration=3.0)
    vx = 0.5 * VEHICLE.tires.wheel_radius * (rec["omega_rl"] + rec["omega_rr"])
    rec_vx = rec.select(["steer", "yaw_rate", "ax", "ay", "true_beta"]).with_channels({"vx": vx})
    est = run_ekf(rec_vx, VEHICLE)
    assert est.metadata["vx_source"] == "vx"
    assert np.sqrt(np.mean(_beta_error_deg(rec_vx, est) ** 2)) < 0.15


def test_missing_speed_channel_is_a_one_line_error() -> None:
    from sideslip.errors import SideslipError

    rec = _sine(duration=1.0).select(["steer", "yaw_rate", "ax", "ay"])
    with pytest.raises(SideslipError, match="omega_rl"):
        run_ekf(rec, VEHICLE)


def test_config_validation_names_the_field() -> None:
    with pytest.raises(ValueError, match="min_speed"):
        EkfConfig(min_speed=-1.0)
    with pytest.raises(ValueError, match="gate_sigma"):
        EkfConfig(gate_sigma=float("nan"))


def test_numerical_failure_resets_instead_of_propagating_nan() -> None:
    ekf = PaperEKF(VEHICLE)
    u, z = ekf.inputs(0.0, 0.0, 0.0), ekf.measurements(0.0, 15.0, 0.0, 0.0)
    bad = EkfState(x=np.full(8, np.nan), P=np.eye(8))
    new, info = ekf.step(bad, u, z, 0.01)
    assert info.reason == Reason.RESET and not info.valid
    assert np.all(np.isfinite(new.x))
