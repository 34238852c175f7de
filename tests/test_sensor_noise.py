"""Sensor noise from the log itself (sideslip.sensor_noise) against noise of known level.

The expected levels are the standard deviations the series were built with (numpy's generator
or the simulator's sensor model, which draws its noise from the NoiseSpec it is given), not
values the estimator produced.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import sideslip
from sideslip.params.noise import NoiseSpec
from sideslip.sensor_noise import MIN_SAMPLES, noise_from_log, quantum, white_noise_std

RATE = 100.0


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_pure_white_noise_gives_its_std(order: int) -> None:
    x = np.random.default_rng(order).normal(0.0, 2.0, 40_000)
    assert white_noise_std(x, order) == pytest.approx(2.0, rel=0.03)


def test_a_smooth_manoeuvre_adds_nothing_at_100_hz() -> None:
    """A 1 Hz, 10 m/s^2 sine: its second difference is (2 pi / 100)^2 10 = 0.04 m/s^2 at most,
    so the estimate is the noise's (1 m/s^2) and close to zero without noise."""
    t = np.arange(0.0, 120.0, 1.0 / RATE)
    signal = 10.0 * np.sin(2.0 * np.pi * t)
    noise = np.random.default_rng(0).normal(0.0, 1.0, t.size)
    assert white_noise_std(signal + noise) == pytest.approx(1.0, rel=0.04)
    assert white_noise_std(signal) < 0.02


def test_spikes_and_transients_do_not_count() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(0.0, 0.5, 30_000)
    x[rng.choice(x.size, 300, replace=False)] += 40.0  # 1 % spikes, 80 sigma
    x[10_000:10_050] += np.linspace(0.0, 30.0, 50)     # a fast ramp
    assert white_noise_std(x) == pytest.approx(0.5, rel=0.05)


def test_held_samples_count_once() -> None:
    """A sensor at a third of the log's rate: each value repeated three times."""
    x = np.random.default_rng(2).normal(0.0, 0.3, 10_000)
    assert white_noise_std(np.repeat(x, 3)) == white_noise_std(x)


def test_a_coarsely_quantised_channel_has_the_quantisation_noise() -> None:
    """Steps of 0.01 over a noise of 0.001: the noise seen is the quantiser's q / sqrt(12)."""
    t = np.arange(0.0, 60.0, 1.0 / RATE)
    raw = np.sin(t) + np.random.default_rng(3).normal(0.0, 0.001, t.size)
    x = np.round(raw / 0.01) * 0.01
    assert quantum(x) == pytest.approx(0.01, rel=1e-6)
    assert white_noise_std(x) == pytest.approx(0.01 / math.sqrt(12.0), rel=1e-6)


def test_a_continuous_series_is_not_quantised() -> None:
    t = np.arange(0.0, 60.0, 1.0 / RATE)
    assert quantum(22.0 * t + np.random.default_rng(4).normal(0.0, 0.02, t.size)) == 0.0


def test_too_few_samples_give_nan() -> None:
    x = np.random.default_rng(5).normal(size=MIN_SAMPLES - 1)
    assert math.isnan(white_noise_std(x))
    with pytest.raises(ValueError, match="order"):
        white_noise_std(np.zeros(1000), 0)


SPEC = NoiseSpec(accel_std=0.3, gyro_std=math.radians(0.3), steer_std=math.radians(0.05),
                 wheel_speed_std=0.02, position_std=0.05, heading_std=math.radians(0.3),
                 gyro_bias=0.01)


@pytest.mark.parametrize("maneuver", ["paper-sine", "slalom", "circle"])
def test_a_simulated_log_gives_the_noise_it_was_made_with(maneuver: str) -> None:
    rec = sideslip.simulate(maneuver, "punto", seed=7, noise=SPEC)
    found = noise_from_log(rec)
    for name in ("accel_std", "gyro_std", "steer_std", "wheel_speed_std", "position_std",
                 "heading_std"):
        assert getattr(found.spec, name) == pytest.approx(getattr(SPEC, name), rel=0.1), name
    assert set(found.estimated) == {"accel_std", "gyro_std", "steer_std", "wheel_speed_std",
                                    "position_std", "heading_std"}
    # a bias is invisible to differences: the base's (the paper's 0) stays
    assert found.spec.gyro_bias == NoiseSpec().gyro_bias
    assert found.as_dict()["channels"]["ay"] == pytest.approx(0.3, rel=0.1)


def test_gaps_and_dropouts_are_left_out() -> None:
    rec = sideslip.simulate("paper-sine", "punto", seed=8, noise=SPEC)
    n = len(rec)
    gap = np.zeros(n)
    gap[1000:1300] = 1.0
    avail = np.ones(n)
    avail[2000:2100] = 0.0
    ay = np.array(rec["ay"])
    ay[1000:1300] = 1e6
    yaw = np.array(rec["yaw_rate"])
    yaw[2000:2100] = -1e3
    bad = rec.with_channels({"gap": gap, "avail_yaw_rate": avail, "ay": ay, "yaw_rate": yaw})
    found = noise_from_log(bad)
    assert found.channels["ay"] == pytest.approx(0.3, rel=0.1)
    assert found.channels["yaw_rate"] == pytest.approx(SPEC.gyro_std, rel=0.1)


def test_a_log_with_a_speed_channel_and_no_pose() -> None:
    rec = sideslip.simulate("slalom", "punto", seed=9, noise=SPEC)
    rng = np.random.default_rng(9)
    vx = np.asarray(rec["true_vx"]) + rng.normal(0.0, 0.03, len(rec))
    keep = ("steer", "yaw_rate", "ax", "ay")
    plain = rec.select(keep).with_channels({"vx": vx})
    found = noise_from_log(plain)
    assert found.vx_std == pytest.approx(0.03, rel=0.1)
    # the filters' R for the channel is the log's level (not a constant of the filter)
    assert found.spec.speed_std == found.vx_std and "speed_std" in found.estimated
    from sideslip.estimators import EkfConfig, PaperEKF

    r = PaperEKF("punto", found.spec, vx_source="vx").measurement_cov
    assert r[1, 1] == pytest.approx(found.vx_std**2 + EkfConfig().vx_floor**2, rel=1e-12)
    est = sideslip.estimate(plain, method="ekf")
    assert est.metadata["noise"]["speed_std"] == pytest.approx(found.vx_std, rel=1e-12)
    assert "position_std" not in found.estimated and "wheel_speed_std" not in found.estimated
    assert found.spec.position_std == NoiseSpec().position_std


@pytest.mark.filterwarnings("ignore::sideslip.io.plausibility.PlausibilityWarning")
def test_a_slower_sensor_is_estimated_at_its_own_rate(tmp_path) -> None:
    # ay logged at 50 Hz with 0.5 m/s^2 of white noise, the rest at 100 Hz, read onto a 100 Hz
    # grid: the grid's midpoints of ay are the means of two readings, so half its second
    # differences vanish
    import pandas as pd

    rng = np.random.default_rng(4)
    t = np.arange(0.0, 30.0, 0.01)
    slow = np.arange(t.size) % 2 == 0
    ay = np.where(slow, np.sin(t) + 0.5 * rng.standard_normal(t.size), np.nan)
    pd.DataFrame({"t": t, "steer": 0.01 * np.sin(t), "yaw_rate": 0.01 * rng.standard_normal(t.size),
                  "ay": ay, "vx": np.full(t.size, 15.0)}).to_csv(tmp_path / "log.csv",
                                                                 index=False)
    cmap = tmp_path / "map.toml"
    cmap.write_text("[input]\nrate = 100.0\n" + "".join(
        f'[channels.{c}]\nsource = "{c}"\n' for c in ("steer", "yaw_rate", "ay", "vx")))
    rec = sideslip.read(tmp_path / "log.csv", channels=cmap)
    assert noise_from_log(rec).channels["ay"] == pytest.approx(0.5, rel=0.1)
    # on the grid alone the same channel looks far quieter than it is
    grid_only = sideslip.Recording(t=rec.t, channels=dict(rec.channels))
    assert noise_from_log(grid_only).channels["ay"] < 0.3
