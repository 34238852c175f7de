"""A sensor description (--sensors): its TOML, the IMU moved to the CG, gravity and offsets
removed, its noise levels used."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import sideslip
from cli_runner import cli_runner
from sideslip.cli import app
from sideslip.errors import SideslipError
from sideslip.params import NoiseSpec, load_vehicle
from sideslip.params.sensors import Sensors, load_sensors
from sideslip.sensor_frame import cg_acceleration, to_model_frame

QUIET = NoiseSpec.noiseless()
runner = cli_runner()


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def test_rigid_body_terms_by_hand() -> None:
    one, zero = np.ones(1), np.zeros(1)
    # steady yaw at r = 1 rad/s, IMU 0.5 m ahead: it reads the centripetal -r^2 x = -0.5 on x
    ax, ay = cg_acceleration(-0.5 * one, zero, (zero, zero, one), (zero, zero, zero),
                             (0.5, 0.0, 0.0))
    assert (ax[0], ay[0]) == pytest.approx((0.0, 0.0))
    # yaw acceleration 2 rad/s^2, IMU 0.5 m ahead: the tangential r' x = 1.0 on y
    ax, ay = cg_acceleration(zero, one, (zero, zero, zero), (zero, zero, 2.0 * one),
                             (0.5, 0.0, 0.0))
    assert (ax[0], ay[0]) == pytest.approx((0.0, 0.0))
    # roll acceleration 1 rad/s^2, IMU 0.3 m above the CG: -p' z = -0.3 on y
    ax, ay = cg_acceleration(zero, -0.3 * one, (zero, zero, zero), (one, zero, zero),
                             (0.0, 0.0, 0.3))
    assert (ax[0], ay[0]) == pytest.approx((0.0, 0.0))


def test_an_imu_ahead_of_the_cg_is_moved_back() -> None:
    # the simulator's own rigid-body point acceleration (sideslip.sim.sensors) is the truth
    rec = sideslip.simulate("slalom", noise=replace(QUIET, imu_position_x=0.5), seed=0)
    moved, notes = to_model_frame(rec, Sensors(imu_position=(0.5, 0.0, 0.0)), 9.81)
    before = _rms(rec["ay"] - rec["true_ay"])
    after = _rms(moved["ay"] - moved["true_ay"])
    assert before > 0.1  # the yaw acceleration of a slalom at 0.5 m
    assert after < 0.1 * before
    assert any("moved from the IMU at (0.5, 0, 0) m to the CG" in n for n in notes)
    assert any("no roll_rate or pitch_rate channel" in n for n in notes)


def test_gravity_is_removed_with_an_ins_roll_and_pitch() -> None:
    rec = sideslip.simulate("circle", noise=replace(QUIET, gravity_in_accel=True), seed=0)
    ins = rec.with_channels({"roll": rec["true_roll"], "pitch": rec["true_pitch"]})
    g = load_vehicle("punto").gravity  # the gravity the simulator ran with
    moved, notes = to_model_frame(ins, Sensors(gravity_in_accel=True), g)
    assert _rms(rec["ay"] - rec["true_ay"]) > 0.05
    np.testing.assert_allclose(moved["ay"], rec["true_ay"], atol=1e-9)
    np.testing.assert_allclose(moved["ax"], rec["true_ax"], atol=1e-9)
    _, without = to_model_frame(rec, Sensors(gravity_in_accel=True), g)
    assert any("no roll and pitch channels" in n for n in without)


def test_known_offsets_are_removed_and_beta_recovers() -> None:
    bias = math.radians(0.5)
    rec = sideslip.simulate("circle", noise=replace(NoiseSpec(), steer_bias=bias), seed=1)
    clean = sideslip.simulate("circle", seed=1)
    np.testing.assert_allclose(
        to_model_frame(rec, Sensors(steer_bias=bias), 9.81)[0]["steer"], clean["steer"],
        atol=1e-12)
    truth = rec["true_beta"]

    def rmse(e: sideslip.Estimates) -> float:
        v = e.valid
        return _rms(e["beta"][v] - truth[v])

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        untold = sideslip.estimate(rec, vehicle="punto", method="ekf")
        told = sideslip.estimate(rec, vehicle="punto", method="ekf",
                                 sensors=Sensors(steer_bias=bias))
        reference = sideslip.estimate(clean, vehicle="punto", method="ekf")
    assert rmse(told) == pytest.approx(rmse(reference), rel=0.05)
    assert rmse(told) < 0.8 * rmse(untold)
    assert told.metadata["sensors"]["steer_bias"] == bias


def test_file_noise_levels_replace_the_logs(tmp_path: Path) -> None:
    path = tmp_path / "sensors.toml"
    path.write_text("[sensors]\naccel_std = 0.25\nimu_position = [0.0, 0.0, 0.0]\n")
    rec = sideslip.simulate("paper-sine", seed=0)
    est = sideslip.estimate(rec, vehicle="punto", method="ekf", sensors=path)
    assert est.metadata["noise"]["accel_std"] == 0.25
    # the gyro's level is still the log's own (the simulator's 1 deg/s, within 10 %)
    assert est.metadata["noise"]["gyro_std"] == pytest.approx(math.radians(1.0), rel=0.1)


@pytest.mark.parametrize(("text", "message"), [
    ("[sensors]\naccel_sd = 1.0\n", "unknown key 'accel_sd'"),
    ("[sensors]\naccel_std = -1.0\n", "accel_std must be >= 0"),
    ("[sensors]\nimu_position = [0.5, 0.0]\n", "imu_position must be \\[x, y, z\\]"),
    ("[sensors]\ngravity_in_accel = 1\n", "gravity_in_accel must be true or false"),
    ("[imu]\naccel_std = 1.0\n", "expected one \\[sensors\\] table"),
    ("[sensors\n", "not valid TOML"),
])
def test_bad_sensors_files_are_named(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(SideslipError, match=f"s.toml: .*{message}|s.toml: {message}"):
        load_sensors(path)


def test_cli_takes_a_sensors_file(tmp_path: Path) -> None:
    log = tmp_path / "log.csv"
    sideslip.simulate("paper-sine", seed=0, noise=replace(NoiseSpec(), gyro_bias=0.01)
                      ).without_truth().to_pandas().to_csv(log, index=False)
    sensors = tmp_path / "sensors.toml"
    sensors.write_text("[sensors]\ngyro_bias = 0.01\n")
    out = tmp_path / "est.csv"
    result = runner.invoke(app, ["estimate", str(log), "--sensors", str(sensors), "--out",
                                 str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    bad = runner.invoke(app, ["estimate", str(log), "--sensors", str(tmp_path / "none.toml"),
                              "--out", str(out)])
    assert bad.exit_code == 2
    assert "none.toml: cannot read the sensors file" in bad.output
