"""Sensor models: noise statistics, biases, GNSS hold, quantisation, determinism."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import trapezoid

from sideslip.params import NoiseSpec
from sideslip.physics.wheels import WHEELS
from sideslip.sim import measure, simulate
from sideslip.sim.sensors import TRUTH_INPUTS, euler_to_quaternion, wrap_angle


@pytest.fixture(scope="module")
def long_run():
    # 3001 samples: the std of a std estimate is ~1.3 %, so 10 % is a > 7 sigma margin
    return simulate("paper-sine", rate=1000.0, duration=3.0, seed=1)


def test_noise_std_matches_the_spec(long_run) -> None:
    rec, spec = long_run, NoiseSpec()
    pairs = {
        "steer": spec.steer_std, "yaw_rate": spec.gyro_std, "ax": spec.accel_std,
        "ay": spec.accel_std, "pos_x": spec.position_std, "pos_y": spec.position_std,
        **{f"omega_{w}": spec.wheel_speed_std for w in WHEELS},
    }
    for name, std in pairs.items():
        err = rec[name] - rec[f"true_{name}"]
        assert np.std(err) == pytest.approx(std, rel=0.1), name
        assert abs(np.mean(err)) < 5 * std / math.sqrt(err.size), name
    err = wrap_angle(rec["heading"] - rec["true_heading"])
    assert np.std(err) == pytest.approx(spec.heading_std, rel=0.1)


def test_noise_is_independent_between_channels(long_run) -> None:
    e1 = long_run["ax"] - long_run["true_ax"]
    e2 = long_run["ay"] - long_run["true_ay"]
    assert abs(np.corrcoef(e1, e2)[0, 1]) < 0.1


def test_same_seed_same_data_other_seed_other_noise() -> None:
    a = simulate("step", duration=1.0, seed=3)
    b = simulate("step", duration=1.0, seed=3)
    c = simulate("step", duration=1.0, seed=4)
    for name in a.names:
        np.testing.assert_array_equal(a[name], b[name])
    assert not np.array_equal(a["ay"], c["ay"])
    np.testing.assert_array_equal(a["true_ay"], c["true_ay"])


def test_noiseless_sensors_read_the_truth() -> None:
    rec = simulate("lane-change", noise=NoiseSpec.noiseless(), duration=3.0)
    for name in ("steer", "yaw_rate", "ax", "ay", "pos_x", "pos_y", "omega_rl"):
        np.testing.assert_array_equal(rec[name], rec[f"true_{name}"])
    np.testing.assert_allclose(rec["heading"], wrap_angle(rec["true_heading"]), atol=1e-15)
    assert np.all(rec["gnss_fresh"] == 1.0)


def test_biases_shift_the_mean() -> None:
    spec = replace(NoiseSpec.noiseless(), accel_bias_x=0.2, accel_bias_y=-0.3, gyro_bias=0.01,
                   steer_bias=0.002)
    rec = simulate("step", noise=spec, duration=1.0)
    np.testing.assert_allclose(rec["ax"] - rec["true_ax"], 0.2)
    np.testing.assert_allclose(rec["ay"] - rec["true_ay"], -0.3)
    np.testing.assert_allclose(rec["yaw_rate"] - rec["true_yaw_rate"], 0.01)
    np.testing.assert_allclose(rec["steer"] - rec["true_steer"], 0.002)


def test_gnss_fixes_are_held_between_fixes() -> None:
    spec = replace(NoiseSpec(), gnss_rate=10.0)
    rec = simulate("paper-sine", noise=spec, duration=2.0, rate=100.0)
    fresh = rec["gnss_fresh"].astype(bool)
    assert fresh.sum() == 21 and fresh[0]
    assert np.all(np.flatnonzero(fresh) % 10 == 0)
    for name in ("pos_x", "pos_y", "heading"):
        changes = np.flatnonzero(np.diff(rec[name]) != 0) + 1
        assert set(changes) <= set(np.flatnonzero(fresh)), name
    # the quaternion is not held (an INS attitude, every sample)
    assert np.count_nonzero(np.diff(rec["quat_z"])) > 150


def test_quaternion_encodes_heading_roll_pitch() -> None:
    rec = simulate("slalom", noise=NoiseSpec.noiseless(), duration=4.0)
    w, x, y, z = (rec[f"quat_{c}"] for c in "wxyz")
    np.testing.assert_allclose(w**2 + x**2 + y**2 + z**2, 1.0, atol=1e-12)
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y**2 + z**2))
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x**2 + y**2))
    pitch = np.arcsin(2 * (w * y - z * x))
    np.testing.assert_allclose(wrap_angle(yaw - rec["true_heading"]), 0.0, atol=1e-12)
    np.testing.assert_allclose(roll, rec["true_roll"], atol=1e-12)
    np.testing.assert_allclose(pitch, rec["true_pitch"], atol=1e-12)
    # body x axis in ENU: (cos psi cos theta, sin psi cos theta, -sin theta); nose down > 0
    qw, qx, qy, qz = euler_to_quaternion(np.array(0.0), np.array(0.1), np.array(0.0))
    x_axis_z = 2 * (qx * qz - qw * qy)
    assert x_axis_z == pytest.approx(-math.sin(0.1))


def test_gravity_pick_up_in_the_accelerometer() -> None:
    spec = replace(NoiseSpec.noiseless(), gravity_in_accel=True)
    rec = simulate("step", noise=spec, duration=4.0, amplitude_deg=3.0, speed=15.0)
    g = 9.8  # the Punto file's gravity
    np.testing.assert_allclose(rec["ay"], rec["true_ay"] + g * np.sin(rec["true_roll"]))
    np.testing.assert_allclose(rec["ax"], rec["true_ax"] - g * np.sin(rec["true_pitch"]))
    assert rec["true_roll"][-1] > 0 and rec["ay"][-1] > rec["true_ay"][-1]  # rolls outward


def test_wheel_tick_quantisation() -> None:
    spec = replace(NoiseSpec.noiseless(), wheel_ticks_per_rev=48)
    rec = simulate("step", noise=spec, duration=2.0, rate=50.0)
    step = 2 * math.pi / (48 * 0.02)
    q = rec["omega_rl"][1:] / step
    np.testing.assert_allclose(q, np.round(q), atol=1e-9)
    assert np.abs(rec["omega_rl"] - rec["true_omega_rl"])[1:].max() <= step + 1e-9
    # over the run the tick count is the wheel angle
    angle = np.sum(rec["omega_rl"][1:] * 0.02)
    true_angle = trapezoid(rec["true_omega_rl"], rec.t)
    assert abs(angle - true_angle) < 2 * math.pi / 48


def test_measure_without_noise_is_deterministic_and_needs_rng_for_noise() -> None:
    rec = simulate("step", duration=0.5, noise=NoiseSpec.noiseless())
    truth = {k: rec[k] for k in TRUTH_INPUTS}
    a = measure(truth, rec.t, NoiseSpec())
    b = measure(truth, rec.t, NoiseSpec())
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    with pytest.raises(ValueError, match="Generator"):
        measure(truth, rec.t, NoiseSpec(), noise=True)
