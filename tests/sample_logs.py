"""Small logs in the formats the readers take, each written by that format's own library
(rosbags, asammdf, pandas), from the smooth signals of ``synthetic.py``.

A helper module of the tests (not collected): the format tests and the `sideslip info` tests
build their logs here. rosbags and asammdf are imported inside the writers, so a test module
can ``pytest.importorskip`` them first.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from synthetic import DURATION, jittered_times, smooth_truth

T0_NS = 1_700_000_000 * 1_000_000_000  # a Unix time, as real bags have
STEER_RATIO = 16.0
VEHICLE_MSG = """\
std_msgs/Header header
float64 steering_wheel_angle
float32[4] wheel_speeds
uint8 GEAR_DRIVE=1
uint8 gear
"""
VEHICLE_TYPE = "my_car/msg/VehicleState"
LAT0, LON0 = 48.1, 11.5


def ros_store(ros1: bool) -> Any:
    """The standard ROS 1 Noetic / ROS 2 Humble types plus the custom vehicle message."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(VEHICLE_MSG, VEHICLE_TYPE))
    return store


def ros_header(store: Any, ros1: bool, t_ns: int) -> Any:
    """A std_msgs/Header stamped ``t_ns`` [Unix ns]."""
    T = store.types
    stamp = T["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000,
                                             nanosec=t_ns % 1_000_000_000)
    if ros1:
        return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id="base_link")
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id="base_link")


def ros_messages(store: Any, ros1: bool, rng: np.random.Generator,
              gap: tuple[float, float] | None = None) -> list[tuple[str, str, int, Any]]:
    """(topic, type, log time ns, message) for every message; header stamps are exact."""
    T = store.types
    out: list[tuple[str, str, int, Any]] = []
    zeros9 = np.zeros(9)

    def ns(t: float) -> int:
        return T0_NS + int(round(t * 1e9))

    times = jittered_times(200.0, rng, t0=0.0, duration=DURATION + 0.2)
    if gap:
        times = times[(times < gap[0]) | (times >= gap[1])]
    truth = smooth_truth(times)
    for k, t in enumerate(times):
        s = {n: v[k:k + 1] for n, v in truth.items()}
        v3 = T["geometry_msgs/msg/Vector3"]
        msg = T["sensor_msgs/msg/Imu"](
            header=ros_header(store, ros1, ns(t)),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=zeros9,
            angular_velocity=v3(x=0.0, y=0.0, z=float(s["yaw_rate"][0])),
            angular_velocity_covariance=zeros9,
            linear_acceleration=v3(x=float(s["ax"][0]), y=float(s["ay"][0]), z=9.81),
            linear_acceleration_covariance=zeros9)
        out.append(("/imu/data", "sensor_msgs/msg/Imu", ns(t) + 3_000_000, msg))
    times = jittered_times(50.0, rng, t0=0.01, duration=DURATION + 0.1)
    truth = smooth_truth(times)
    for k, t in enumerate(times):
        s = {n: v[k:k + 1] for n, v in truth.items()}
        rpm = 60.0 / (2.0 * np.pi)
        wheels = np.array([s[f"omega_{w}"][0] * rpm for w in ("fl", "fr", "rl", "rr")],
                          dtype=np.float32)
        msg = T[VEHICLE_TYPE](header=ros_header(store, ros1, ns(t)),
                              steering_wheel_angle=float(np.degrees(s["steer"][0]) * STEER_RATIO),
                              wheel_speeds=wheels, gear=1)
        out.append(("/vehicle/state", VEHICLE_TYPE, ns(t) + 5_000_000, msg))
    status = T["sensor_msgs/msg/NavSatStatus"](status=0, service=1)
    from sideslip.io.ros import WGS84_A, WGS84_E2

    phi0 = np.radians(LAT0)
    s2 = np.sin(phi0) ** 2
    n_r = WGS84_A / np.sqrt(1 - WGS84_E2 * s2)
    m_r = WGS84_A * (1 - WGS84_E2) / (1 - WGS84_E2 * s2) ** 1.5
    p0 = smooth_truth(np.array([0.0]))
    times = np.arange(0.0, DURATION + 0.3, 0.1)
    truth = smooth_truth(times)
    for k, t in enumerate(times):
        s = {n: v[k:k + 1] for n, v in truth.items()}
        lat = LAT0 + np.degrees((s["pos_y"][0] - p0["pos_y"][0]) / m_r)
        lon = LON0 + np.degrees((s["pos_x"][0] - p0["pos_x"][0]) / (n_r * np.cos(phi0)))
        msg = T["sensor_msgs/msg/NavSatFix"](header=ros_header(store, ros1, ns(t)), status=status,
                                             latitude=float(lat), longitude=float(lon),
                                             altitude=500.0, position_covariance=zeros9,
                                             position_covariance_type=0)
        out.append(("/gps/fix", "sensor_msgs/msg/NavSatFix", ns(t) + 20_000_000, msg))
    out.sort(key=lambda x: x[2])
    return out


def write_bag(path: Path, kind: str, rng: np.random.Generator, **kw: Any) -> None:
    """A ROS 1 ``.bag`` (``kind`` ros1) or a ROS 2 bag folder (sqlite3 or mcap) of
    :func:`ros_messages`."""
    ros1 = kind == "ros1"
    store = ros_store(ros1)
    msgs = ros_messages(store, ros1, rng, **kw)
    if ros1:
        from rosbags.rosbag1 import Writer as W1

        writer: Any = W1(path)
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as W2

        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = W2(path, version=8, storage_plugin=plugin)
    conns: dict[str, Any] = {}
    with writer:
        for topic, typ, log_ns, msg in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typ, typestore=store)
            data = store.serialize_ros1(msg, typ) if ros1 else store.serialize_cdr(msg, typ)
            writer.write(conns[topic], log_ns, data)


RPM = 60.0 / (2.0 * np.pi)


def write_mf4(path: Path) -> None:
    """An MF4 (asammdf): IMU 200 Hz, chassis CAN 50 Hz, and a 10 Hz bus that repeats
    WheelSpeedRL in km/h."""
    import asammdf

    rng = np.random.default_rng(5)
    t_imu = jittered_times(200.0, rng, duration=DURATION + 0.1)
    t_ch = jittered_times(50.0, rng, t0=0.005, duration=DURATION + 0.1)
    s, c = smooth_truth(t_imu), smooth_truth(t_ch)
    Sig = asammdf.Signal
    mdf = asammdf.MDF(version="4.10")
    mdf.append([Sig(np.degrees(s["yaw_rate"]), t_imu, name="YawRate", unit="deg/s"),
                Sig(s["ax"] / 9.80665, t_imu, name="AccX", unit="g"),
                Sig(s["ay"], t_imu, name="AccY", unit="m/s^2")], comment="IMU 200 Hz")
    mdf.append([Sig(np.degrees(c["steer"]) * 16.0, t_ch, name="SteeringWheelAngle", unit="deg"),
                Sig(c["omega_rl"] * RPM, t_ch, name="WheelSpeedRL", unit="rpm"),
                Sig(c["omega_rr"] * RPM, t_ch, name="WheelSpeedRR", unit="rpm")],
               comment="chassis CAN 50 Hz")
    # a second bus repeats one name, in km/h: picking it would be wrong
    t2 = np.arange(0.0, DURATION, 0.1)
    mdf.append([Sig(smooth_truth(t2)["vx"] * 3.6, t2, name="WheelSpeedRL", unit="km/h")],
               comment="ABS bus 10 Hz")
    mdf.save(path, overwrite=True)
    mdf.close()


def logger_frame(rate: float = 50.0) -> pd.DataFrame:
    """A logger's CSV: ms, SAE axes (y right), degrees, g, km/h, steering-wheel angle."""
    t = np.arange(0.0, 8.0, 1.0 / rate) + 0.013
    s = smooth_truth(t)
    return pd.DataFrame({
        "time_ms": t * 1000.0,
        "SWA_deg": -np.degrees(s["steer"]) * 16.0,
        "YawRate_dps": -np.degrees(s["yaw_rate"]),
        "AccX_g": s["ax"] / 9.80665,
        "AccY_g": -s["ay"] / 9.80665,
        "Speed_kph": s["vx"] * 3.6,
    })
