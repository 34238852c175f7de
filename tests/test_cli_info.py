"""`sideslip info LOG`: columns, topics or channels with types, counts and rates, checked
against what the formats' own libraries wrote; `--write-map` writes a starter channel map that
load_channel_map takes and that reads the right signals."""

from __future__ import annotations

import json
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

import sideslip
from cli_runner import cli_runner
from sample_logs import T0_NS, logger_frame, ros_messages, ros_store, write_bag, write_mf4
from sideslip.cli import app
from sideslip.errors import SideslipError
from sideslip.io.channel_map import load_channel_map
from synthetic import assert_matches_truth

runner = cli_runner()
BAGS = ["ros1", "sqlite3", "mcap"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("info")
    frame = logger_frame()
    frame.loc[7, "AccY_g"] = np.nan
    frame.to_csv(root / "logger.csv", index=False)
    frame.to_parquet(root / "logger.parquet")
    out = {"csv": root / "logger.csv", "parquet": root / "logger.parquet"}
    if _has("rosbags"):
        for kind, name in (("ros1", "run.bag"), ("sqlite3", "run_db3"), ("mcap", "run_mcap")):
            write_bag(root / name, kind, np.random.default_rng(5))
            out[kind] = root / name
    if _has("asammdf"):
        write_mf4(root / "run.mf4")
        out["mf4"] = root / "run.mf4"
    return out


def _has(module: str) -> bool:
    from importlib.util import find_spec

    return find_spec(module) is not None


def _log(logs: dict[str, Path], kind: str) -> Path:
    if kind not in logs:
        pytest.skip(f"no {kind} writer installed")
    return logs[kind]


def _info(path: Path, *extra: str) -> dict:
    result = runner.invoke(app, ["info", str(path), "--json", *extra])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


@pytest.mark.parametrize("kind", ["csv", "parquet"])
def test_table_columns_dtypes_counts_and_rate(logs: dict[str, Path], kind: str) -> None:
    frame = logger_frame()
    found = _info(logs[kind])
    assert found["format"] == kind
    entries = {e["name"]: e for e in found["entries"]}
    assert list(entries) == list(frame.columns)
    assert all(e["type"] == "float64" and e["count"] == 400 for e in entries.values())
    assert entries["AccY_g"]["finite"] == 399 and entries["SWA_deg"]["finite"] == 400
    assert entries["SWA_deg"]["minimum"] == frame["SWA_deg"].min()
    assert entries["SWA_deg"]["maximum"] == frame["SWA_deg"].max()
    # 50 Hz from the time_ms column, read as milliseconds
    assert entries["YawRate_dps"]["rate"] == pytest.approx(50.0, rel=1e-9)
    assert found["duration"] == pytest.approx(7.98)


def test_text_columns_and_sideslip_parquet(tmp_path: Path) -> None:
    log = tmp_path / "notes.csv"
    log.write_text("t,steer,comment\n0.0,0.01,start\n0.1,0.02,x\n0.2,,y\n")
    entries = {e["name"]: e for e in _info(log)["entries"]}
    assert entries["comment"]["type"] in ("object", "str") and "finite" not in entries["comment"]
    assert entries["steer"]["finite"] == 2 and entries["t"]["rate"] == pytest.approx(10.0)
    rec = sideslip.simulate("paper-sine", duration=2.0)
    from sideslip.io.tables import write_recording

    write_recording(rec, tmp_path / "sim.parquet")
    entries = {e["name"]: e for e in _info(tmp_path / "sim.parquet")["entries"]}
    assert entries["steer"]["unit"] == "rad" and entries["ay"]["unit"] == "m/s^2"
    assert entries["ay"]["rate"] == pytest.approx(100.0) and entries["ay"]["count"] == 201


@pytest.mark.parametrize("kind", BAGS)
def test_bag_topics_types_counts_and_rates(logs: dict[str, Path], kind: str) -> None:
    bag = _log(logs, kind)
    ros1 = kind == "ros1"
    written = ros_messages(ros_store(ros1), ros1, np.random.default_rng(5))
    counts = Counter(topic for topic, *_ in written)
    types = {topic: typ for topic, typ, *_ in written}
    found = _info(bag)
    assert found["format"] == {"ros1": "ros1", "sqlite3": "ros2-sqlite3",
                               "mcap": "ros2-mcap"}[kind]
    entries = {e["name"]: e for e in found["entries"]}
    assert {t: e["count"] for t, e in entries.items()} == dict(counts)
    assert {t: e["type"] for t, e in entries.items()} == types
    for topic, rate in (("/imu/data", 200.0), ("/vehicle/state", 50.0), ("/gps/fix", 10.0)):
        assert entries[topic]["rate"] == pytest.approx(rate, rel=0.02), topic
    imu = [f for f, _ in entries["/imu/data"]["fields"]]
    assert {"angular_velocity.z", "linear_acceleration.x", "orientation.yaw"} <= set(imu)
    assert not any("covariance" in f or f.startswith("header") for f in imu)
    car = dict(entries["/vehicle/state"]["fields"])
    assert car == {"steering_wheel_angle": "float64", "wheel_speeds[0]": "float32",
                   "wheel_speeds[1]": "float32", "wheel_speeds[2]": "float32",
                   "wheel_speeds[3]": "float32", "gear": "uint8"}
    assert {"east", "north", "latitude"} <= {f for f, _ in entries["/gps/fix"]["fields"]}


def test_mf4_channels_groups_units_counts_and_rates(logs: dict[str, Path]) -> None:
    import asammdf

    mf4 = _log(logs, "mf4")
    found = _info(mf4)
    got = {(e["name"], e["group"]): e for e in found["entries"]}
    mdf = asammdf.MDF(str(mf4))
    try:
        for (name, group), e in got.items():
            signal = mdf.get(name, group=group)
            assert e["count"] == signal.samples.size and e["unit"] == signal.unit
    finally:
        mdf.close()
    assert set(got) == {("YawRate", 0), ("AccX", 0), ("AccY", 0), ("SteeringWheelAngle", 1),
                        ("WheelSpeedRL", 1), ("WheelSpeedRL", 2), ("WheelSpeedRR", 1)}
    assert got[("YawRate", 0)]["rate"] == pytest.approx(200.0, rel=0.02)
    assert got[("WheelSpeedRL", 1)]["rate"] == pytest.approx(50.0, rel=0.02)
    assert got[("WheelSpeedRL", 2)]["rate"] == pytest.approx(10.0, rel=1e-6)
    assert got[("WheelSpeedRL", 2)]["comment"] == "ABS bus 10 Hz"


EXPECTED = {
    "ros": {"yaw_rate": "/imu/data.angular_velocity.z", "ax": "/imu/data.linear_acceleration.x",
            "ay": "/imu/data.linear_acceleration.y",
            "steer": "/vehicle/state.steering_wheel_angle",
            "omega_rl": "/vehicle/state.wheel_speeds[2]",
            "omega_rr": "/vehicle/state.wheel_speeds[3]",
            "pos_x": "/gps/fix.east", "pos_y": "/gps/fix.north"},
    "mf4": {"yaw_rate": "YawRate", "ax": "AccX", "ay": "AccY", "steer": "SteeringWheelAngle",
            "omega_rl": "WheelSpeedRL", "omega_rr": "WheelSpeedRR"},
    "table": {"steer": "SWA_deg", "yaw_rate": "YawRate_dps", "ax": "AccX_g", "ay": "AccY_g",
              "vx": "Speed_kph"},
}


@pytest.mark.parametrize("kind", [*BAGS, "mf4"])
def test_starter_map_of_a_bag_or_mf4_loads_and_reads_the_right_signals(
        logs: dict[str, Path], kind: str, tmp_path: Path) -> None:
    log = _log(logs, kind)
    cmap_path = tmp_path / "map.toml"
    result = runner.invoke(app, ["info", str(log), "--write-map", str(cmap_path)])
    assert result.exit_code == 0, result.output
    assert f"wrote {cmap_path}" in result.output
    cmap = load_channel_map(cmap_path)
    expected = EXPECTED["mf4" if kind == "mf4" else "ros"]
    assert {n: cmap.channels[n].source for n in expected} == expected
    if kind == "mf4":  # the name repeats in groups 1 (rpm) and 2 (km/h): the angular one
        assert cmap.channels["omega_rl"].group == 1
        assert cmap.channels["yaw_rate"].unit is None  # the file's deg/s is used
    else:
        assert cmap.channels["yaw_rate"].unit == "rad/s"
    text = cmap_path.read_text()
    assert "TODO: a steering-wheel angle? set scale = 1/steering ratio" in text
    with warnings.catch_warnings():  # steer is the steering-wheel angle until the TODO is done
        warnings.simplefilter("ignore")
        rec = sideslip.read(log, channels=cmap_path)
    # signals whose units the message types or the file give are read right as guessed (ROS
    # recordings start at t = 0: the truth is at the bag's own clock)
    shift = rec.metadata["time_offset"] - T0_NS * 1e-9 if kind != "mf4" else 0.0
    assert_matches_truth(rec, ("yaw_rate", "ax", "ay"), t_shift=shift, rtol=3e-3)


@pytest.mark.parametrize("kind", ["csv", "parquet"])
def test_starter_map_of_a_logger_table(logs: dict[str, Path], kind: str,
                                       tmp_path: Path) -> None:
    """Names and unit suffixes (SWA_deg, YawRate_dps, AccX_g, Speed_kph, time_ms) give the
    sources, units and time column; the SAE axes cannot be guessed: with the TODO done
    (frame = "sae_j670", the steering ratio) the signals match the truth."""
    cmap_path = tmp_path / "map.toml"
    assert runner.invoke(app, ["info", str(logs[kind]), "--write-map", str(cmap_path),
                               "--quiet"]).exit_code == 0
    cmap = load_channel_map(cmap_path)
    assert {n: c.source for n, c in cmap.channels.items()} == EXPECTED["table"]
    assert {n: c.unit for n, c in cmap.channels.items()} == {
        "steer": "deg", "yaw_rate": "deg/s", "ax": "g", "ay": "g", "vx": "km/h"}
    assert (cmap.time_column, cmap.time_unit) == ("time_ms", "ms")
    done = cmap_path.read_text().replace('frame = "iso8855"', 'frame = "sae_j670"').replace(
        'unit = "deg"\n', 'unit = "deg"\nscale = 0.0625\n')
    cmap_path.write_text(done)
    with warnings.catch_warnings():  # the NaN put into AccY_g
        warnings.simplefilter("ignore")
        rec = sideslip.read(logs[kind], channels=cmap_path)
    assert_matches_truth(rec, ("steer", "yaw_rate", "ax", "vx"), rtol=3e-3)


def test_starter_map_marks_what_it_cannot_find(tmp_path: Path) -> None:
    log = tmp_path / "few.csv"
    log.write_text("t,YawRate,Foo\n0.0,0.1,1\n0.01,0.1,2\n0.02,0.1,3\n")
    cmap_path = tmp_path / "map.toml"
    assert runner.invoke(app, ["info", str(log), "--write-map", str(cmap_path)]).exit_code == 0
    text = cmap_path.read_text()
    for channel in ("steer", "ay"):
        assert f"# TODO: required, not found: {channel}" in text
    assert "# not found: ax (longitudinal acceleration, m/s^2); derived from the speed" in text
    assert "required, not found: ax" not in text
    assert "# TODO: required, not found: a speed" in text
    cmap = load_channel_map(cmap_path)
    assert list(cmap.channels) == ["yaw_rate"]
    with pytest.raises(SideslipError, match=r"no \[channels.steer\] \(required: steer, ay"):
        sideslip.read(log, channels=cmap_path)


@pytest.mark.parametrize("kind", ["csv", "mcap", "mf4"])
def test_info_prints_a_table(logs: dict[str, Path], kind: str) -> None:
    log = _log(logs, kind)
    result = runner.invoke(app, ["info", str(log)])
    assert result.exit_code == 0, result.output
    assert "rate [Hz]" in result.output and log.name in result.output
    if kind == "mcap":
        assert "/imu/data: orientation.{yaw,x,y,z,w}, angular_velocity.{x,y,z}" in \
            " ".join(result.output.split())
    if kind == "mf4":
        assert "WheelSpeedRL" in result.output and "km/h" in result.output


@pytest.mark.parametrize(("name", "message"), [("nope.csv", "file not found"),
                                                ("log.xlsx", "unsupported log type")])
def test_info_errors_are_one_line(tmp_path: Path, name: str, message: str) -> None:
    if name.endswith(".xlsx"):
        (tmp_path / name).write_text("x")
    result = runner.invoke(app, ["info", str(tmp_path / name)])
    assert result.exit_code == 2 and message in result.stderr
    assert result.stderr.count("\n") == 1


def test_a_semicolon_csv_with_decimal_commas_shows_its_columns(tmp_path: Path) -> None:
    """The CSV dialect is sniffed as the reader sniffs it (docs/logs.md): `t;steer` is two
    columns with their values, not one text column."""
    path = tmp_path / "export.csv"
    path.write_text("t;steer;yaw_rate\n" + "".join(
        f"{k / 100:.2f};{0.01 * k:.3f};{-0.5 * k:.1f}\n".replace(".", ",") for k in range(50)))
    info = _info(path)
    names = [c["name"] for c in info["entries"]]
    assert names == ["t", "steer", "yaw_rate"], names
    steer = next(c for c in info["entries"] if c["name"] == "steer")
    assert steer["finite"] == 50 and steer["maximum"] == pytest.approx(0.49)
    assert steer["rate"] == pytest.approx(100.0)
