"""The CAN bus of the tests (a helper module, not collected): a DBC written with cantools and
the frames a simulated run gives on it, written to bus logs with python-can.

The DBC has an Intel and a Motorola message, an extended id and a multiplexed signal; each
signal's resolution is :data:`RES`.
"""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np
from cantools.database.can import Database, Message, Signal
from cantools.database.conversion import BaseConversion

import sideslip

UNIX_START = 1.7e9
#: Resolution of each signal in the DBC [its unit].
RES = {"YawRate": 0.005, "AccX": 0.001, "AccY": 0.001, "SteerAngle": 0.0005, "Speed": 0.01}


def can_signal(name: str, start: int, length: int, order: str = "little_endian",
               signed: bool = True, scale: float = 1.0, unit: str | None = None,
               **kw: object) -> Signal:
    """A DBC signal of the tests' car (cantools)."""
    return Signal(name, start, length, order, signed, unit=unit,
                  conversion=BaseConversion.factory(scale=scale, offset=0.0), **kw)


def car_dbc() -> Database:
    """IMU (Intel, standard id), STEER (Motorola), SPEED (extended id) and a multiplexed
    message carrying a_y on one mux page and a float on the other."""
    imu = Message(0x100, "IMU", 8, [
        can_signal("YawRate", 0, 16, scale=RES["YawRate"], unit="deg/s"),
        can_signal("AccX", 16, 16, scale=RES["AccX"], unit="m/s^2")])
    steer = Message(0x200, "STEER", 8, [
        can_signal("SteerAngle", 7, 16, "big_endian", scale=RES["SteerAngle"], unit="deg")])
    speed = Message(0x18FF0300, "SPEED", 8, [
        can_signal("Speed", 0, 16, signed=False, scale=RES["Speed"], unit="km/h")],
        is_extended_frame=True)
    muxed = Message(0x300, "LAT", 8, [
        can_signal("Page", 0, 8, signed=False, is_multiplexer=True),
        can_signal("AccY", 8, 16, scale=RES["AccY"], unit="m/s^2", multiplexer_ids=[1],
             multiplexer_signal="Page"),
        can_signal("Spare", 8, 16, scale=1.0, multiplexer_ids=[0], multiplexer_signal="Page")])
    return Database([imu, steer, speed, muxed])


def frames(rec: sideslip.Recording, db: Database, channel: int = 1) -> list:
    """The run's sensors as the car's bus would carry them, one frame per message per sample
    (the LAT message alternating its two mux pages: a_y on every other frame)."""
    msgs = {m.name: m for m in db.messages}
    steer = np.degrees(np.asarray(rec["steer"]))
    yaw = np.degrees(np.asarray(rec["yaw_rate"]))
    vx = 3.6 * 0.5 * (np.asarray(rec["omega_rl"]) + np.asarray(rec["omega_rr"])) * 0.3
    out = []
    for k, t in enumerate(np.asarray(rec.t)):
        ts = UNIX_START + float(t)
        payloads = {
            "IMU": {"YawRate": yaw[k], "AccX": float(rec["ax"][k])},
            "STEER": {"SteerAngle": steer[k]},
            "SPEED": {"Speed": vx[k]},
            "LAT": {"Page": 1, "AccY": float(rec["ay"][k])} if k % 2 == 0 else
                   {"Page": 0, "Spare": 7.0},
        }
        for name, values in payloads.items():
            m = msgs[name]
            out.append(can.Message(timestamp=ts, arbitration_id=m.frame_id,
                                   is_extended_id=m.is_extended_frame, channel=channel,
                                   data=m.encode(values, strict=False)))
    return out


def write_log(path: Path, messages: list) -> Path:
    writer = {".blf": can.BLFWriter, ".asc": can.ASCWriter, ".log": can.CanutilsLogWriter,
              ".trc": can.TRCWriter, ".mf4": can.MF4Writer}[path.suffix](str(path))
    for m in messages:
        writer.on_message_received(m)
    writer.stop()
    return path


def channel_map(dbc: Path, channel: int | str | None = None) -> dict:
    bus = {} if channel is None else {"channel": channel}
    return {"input": {"dbc": str(dbc), "rate": 100.0},
            "channels": {"steer": {"source": "STEER.SteerAngle", **bus},
                         "yaw_rate": {"source": "IMU.YawRate", **bus},
                         "ax": {"source": "0x100.AccX", **bus},
                         "ay": {"source": "LAT.AccY", **bus},
                         "vx": {"source": "SPEED.Speed", **bus}}}
