"""ax derived from the measured speed when a log has no accelerometer channel."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import sideslip
from sideslip.derived_channels import speed_derivative, with_derived_ax
from sideslip.errors import SideslipError
from sideslip.recording import Recording
from sideslip.sensor_noise import noise_from_log


def test_derivative_of_a_quadratic_speed_is_exact_to_the_ends() -> None:
    # by hand: v = 3 + 0.5 t + 0.2 t^2, dv/dt = 0.5 + 0.4 t
    t = np.arange(0.0, 4.0, 0.01)
    v = 3.0 + 0.5 * t + 0.2 * t**2
    np.testing.assert_allclose(speed_derivative(t, v), 0.5 + 0.4 * t, atol=1e-9)


def test_noise_is_averaged_and_a_sine_keeps_its_amplitude() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 20.0, 0.01)
    v = 15.0 + np.sin(2 * math.pi * 0.5 * t)  # a 0.5 Hz speed change, amplitude pi m/s^2
    noisy = v + rng.normal(0.0, 0.05, t.size)  # the wheel speeds' 0.05 m/s
    d = speed_derivative(t, noisy)
    true = 2 * math.pi * 0.5 * np.cos(2 * math.pi * 0.5 * t)
    inner = slice(50, -50)
    # the quadratic fit over 25 samples: white noise of 0.05 m/s becomes
    # 0.05 / dt * sqrt(12 / (N (N^2 - 1))) = 0.28 m/s^2 (N = 25), well below the raw 7 m/s^2
    assert np.std(d[inner] - true[inner]) < 0.4
    # the 0.25 s fit attenuates a 0.5 Hz signal by ~1 - (pi f w)^2 / 6 ... < 2 %
    amplitude = np.max(np.abs(speed_derivative(t, v)[inner]))
    assert amplitude == pytest.approx(math.pi, rel=0.02)


def test_unusable_speed_samples_flag_the_derived_ax() -> None:
    t = np.arange(0.0, 2.0, 0.01)
    vx = 10.0 + t
    avail = np.ones_like(t)
    avail[50:60] = 0.0
    gap = np.zeros_like(t)
    gap[150] = 1.0
    rec = Recording(t=t, channels={"vx": vx, "avail_vx": avail, "gap": gap,
                                   "ay": np.zeros_like(t)})
    out, note = with_derived_ax(rec, vx, "vx channel")
    assert "ax" in out and out.units["ax"] == "m/s^2"
    assert out.metadata["derived"] == ["ax"]
    flagged = np.flatnonzero(out["avail_ax"] == 0.0)
    np.testing.assert_array_equal(flagged, [*range(50, 60), 150])
    np.testing.assert_allclose(out["ax"], 1.0, atol=1e-9)
    assert note.startswith("ax: no accelerometer channel")


def test_a_log_with_ax_is_left_alone() -> None:
    t = np.arange(0.0, 1.0, 0.01)
    rec = Recording(t=t, channels={"ax": np.ones_like(t)})
    assert with_derived_ax(rec, t, "vx channel") == (rec, "")


def test_too_few_samples_is_a_clear_error() -> None:
    with pytest.raises(SideslipError, match="ax: too few samples"):
        speed_derivative(np.arange(3.0), np.ones(3))


def test_the_log_noise_leaves_a_derived_ax_out() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 30.0, 0.01)
    ay = np.sin(t) + rng.normal(0.0, 0.8, t.size)
    rec = Recording(t=t, channels={"ay": ay, "vx": 10.0 + 0.1 * t})
    derived, _ = with_derived_ax(rec, rec["vx"], "vx channel")
    # the accelerometer level is ay's alone, not pooled with the smooth derived ax
    assert noise_from_log(derived).spec.accel_std == pytest.approx(0.8, rel=0.05)


@pytest.mark.parametrize("method", ["ekf", "robust"])
def test_estimate_without_ax_warns_and_stays_close(method: str) -> None:
    rec = sideslip.simulate("lane-change", seed=3)
    told = sideslip.estimate(rec, vehicle="punto", method=method)
    no_ax = rec.select([n for n in rec.names if n != "ax"])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        est = sideslip.estimate(no_ax, vehicle="punto", method=method)
    assert any("ax: no accelerometer channel" in str(w.message) for w in caught)
    truth = rec["true_beta"]

    def rmse(e: sideslip.Estimates) -> float:
        v = e.valid
        return float(np.sqrt(np.mean((e["beta"][v] - truth[v]) ** 2)))

    assert len(est) == len(rec)
    assert rmse(est) < 1.5 * rmse(told) + math.radians(0.005)


def test_no_speed_either_names_the_channels() -> None:
    rec = sideslip.simulate("paper-sine", seed=0)
    bare = rec.select(["steer", "yaw_rate", "ay"])
    with pytest.raises(SideslipError, match="omega_rl.*vx"):
        sideslip.estimate(bare, vehicle="punto")
