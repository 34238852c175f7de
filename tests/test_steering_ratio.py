"""The road-wheel angle from a steering-wheel channel and the map's steering ratio."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import sideslip
from sideslip.derived_channels import check_steering_ratio, road_wheel_angle
from sideslip.errors import SideslipError
from sideslip.estimators.filter_io import measured_vx
from sideslip.io.channel_map import load_channel_map
from sideslip.params import load_vehicle

TABLE = ((0.0, 18.0), (10.0, 16.0), (30.0, 14.0))


def test_constant_and_table_ratios_by_hand() -> None:
    sw = np.array([0.3, 0.3, 0.3, 0.3, -0.3])
    speed = np.array([0.0, 5.0, 20.0, 45.0, 10.0])
    np.testing.assert_allclose(road_wheel_angle(sw, speed, 15.0), sw / 15.0)
    # 0 m/s: 18; 5 m/s: halfway 18..16 = 17; 20 m/s: halfway 16..14 = 15; 45 m/s: held 14
    np.testing.assert_allclose(road_wheel_angle(sw, speed, TABLE),
                               [0.3 / 18, 0.3 / 17, 0.3 / 15, 0.3 / 14, -0.3 / 16])


@pytest.mark.parametrize(("ratio", "message"), [
    (0.0, "must be > 0"),
    (True, "a number or a table"),
    ([[0, 16.0]], "at least two"),
    ([[0, 16.0], [0, 15.0]], "speeds must increase"),
    ([[0, 16.0], [10, -1.0]], "every ratio must be > 0"),
    ([[0, 16.0], [10, "x"]], "a number or a table"),
])
def test_bad_ratios_are_named(ratio: object, message: str) -> None:
    with pytest.raises(SideslipError, match=f"map.toml: {message}|map.toml: steering_ratio"
                                            f".*{message}"):
        check_steering_ratio(ratio, "map.toml")


def _write(tmp_path: Path, ratio: str, channel: str = "steering_wheel") -> tuple[Path, Path]:
    rec = sideslip.simulate("lane-change", seed=2)
    vx = measured_vx(rec, "wheels", load_vehicle("punto"))
    table = np.asarray(TABLE)
    sw = rec["steer"] * np.interp(vx, table[:, 0], table[:, 1])
    frame = rec.to_pandas()
    frame["SWA_deg"] = np.degrees(sw)
    frame = frame[["t", "SWA_deg", "yaw_rate", "ax", "ay", "omega_rl", "omega_rr"]]
    log = tmp_path / "bus.csv"
    frame.to_csv(log, index=False)
    cmap = tmp_path / "map.toml"
    cmap.write_text(f"""
[channels.{channel}]
source = "SWA_deg"
unit = "deg"
steering_ratio = {ratio}
[channels.yaw_rate]
source = "yaw_rate"
[channels.ax]
source = "ax"
[channels.ay]
source = "ay"
[channels.omega_rl]
source = "omega_rl"
[channels.omega_rr]
source = "omega_rr"
""")
    return log, cmap


def test_a_speed_table_gives_back_the_road_wheel_angle(tmp_path: Path) -> None:
    log, cmap = _write(tmp_path, "[[0.0, 18.0], [10.0, 16.0], [30.0, 14.0]]")
    rec = sideslip.read(log, channels=cmap)
    assert rec.metadata["steering_ratio"] == TABLE
    with pytest.warns(UserWarning, match="steer: the road-wheel angle from steering_wheel"):
        est = sideslip.estimate(rec, vehicle="punto", method="ekf")
    truth = sideslip.simulate("lane-change", seed=2)
    direct = sideslip.estimate(truth, vehicle="punto", method="ekf")
    # the CSV's 6 significant digits of SWA_deg are the only difference
    assert np.max(np.abs(est["beta"] - direct["beta"])) < math.radians(1e-3)


def test_steering_ratio_only_on_the_steering_wheel(tmp_path: Path) -> None:
    _, cmap = _write(tmp_path, "15.0", channel="steer")
    with pytest.raises(SideslipError, match=r"\[channels.steer\]: steering_ratio belongs"):
        load_channel_map(cmap)


def test_a_steering_wheel_without_ratio_is_a_clear_error() -> None:
    rec = sideslip.simulate("paper-sine", seed=0)
    wheel = rec.with_channels({"steering_wheel": 15.0 * rec["steer"]})
    wheel = wheel.select([n for n in wheel.names if n != "steer"])
    with pytest.raises(SideslipError, match="'steering_wheel' has no steering ratio"):
        sideslip.estimate(wheel, vehicle="punto")
