"""CAN benchmark: an hour of a 100 Hz, 8-message bus decoded with a DBC and estimated.

Run:  python bench/canbus.py [--hours 1.0] [--formats blf,asc,log] [--keep DIR [--reuse]]

(Not bench/can.py: the script's folder comes first on sys.path, and that name would hide
python-can.)

Builds the simulated drive of bench/throughput.py (sensor channels only), encodes it as a car's
bus would carry it (IMU, steering, wheel speeds and vehicle speed, plus four messages the map
does not use, each at 100 Hz: 8 frames per sample) with a DBC written here by cantools, writes it
with python-can's writers, then times, per format: python-can's reader alone (frames/s), the
whole `sideslip.read` with the map (frames/s) and what of it is sideslip's own (its CPU time
less the reader's), and `sideslip.read` + `sideslip.estimate_to_file` with the EKF to Parquet
from the bus log (wall and CPU time). The estimator's compiled code is loaded from numba's disk
cache before the timing, on a short run, and that load is printed on its own (a process pays it
once; a fresh install compiles first). `--reuse` times the logs an earlier `--keep DIR` run left
there, so two versions of sideslip can be timed on the same files. Floor (issue 21): an hour of
bus log decoded and estimated in <= 30 s.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from throughput import long_recording  # noqa: E402

#: (name, frame id, [(signal, start, length, byte order, signed, scale, unit)]).
MESSAGES = [
    ("IMU", 0x100, [("YawRate", 0, 16, "little_endian", True, 0.005, "deg/s"),
                    ("AccX", 16, 16, "little_endian", True, 0.001, "m/s^2"),
                    ("AccY", 32, 16, "little_endian", True, 0.001, "m/s^2")]),
    ("STEER", 0x200, [("SteerAngle", 7, 16, "big_endian", True, 0.0005, "deg")]),
    ("WHEELS", 0x300, [(f"Omega{w}", 16 * i, 16, "little_endian", False, 0.01, "rad/s")
                       for i, w in enumerate(("FL", "FR", "RL", "RR"))]),
    ("SPEED", 0x18FF0300, [("Speed", 0, 16, "little_endian", False, 0.01, "km/h")]),
    *[(f"OTHER{k}", 0x400 + 16 * k, [(f"Value{k}", 0, 32, "little_endian", False, 1.0, None)])
      for k in range(4)],
]
MAP = {"steer": "STEER.SteerAngle", "yaw_rate": "IMU.YawRate", "ax": "IMU.AccX",
       "ay": "IMU.AccY", "omega_rl": "WHEELS.OmegaRL", "omega_rr": "WHEELS.OmegaRR"}
START = 1.7e9  # Unix time of the first frame [s]


def dbc():
    from cantools.database.can import Database, Message, Signal
    from cantools.database.conversion import BaseConversion

    return Database([Message(fid, name, 8, [
        Signal(s, start, length, order, signed, unit=unit,
               conversion=BaseConversion.factory(scale=scale, offset=0.0))
        for s, start, length, order, signed, scale, unit in sigs],
        is_extended_frame=fid > 0x7FF) for name, fid, sigs in MESSAGES])


def payloads(rec) -> dict[str, np.ndarray]:
    """Each message's payloads (n, 8) packed with numpy in the DBC's layout."""
    n = len(rec)

    def counts(x, scale, dtype):
        return np.round(np.asarray(x) / scale).astype(dtype)

    out = {}
    imu = np.zeros((n, 4), dtype="<i2")
    imu[:, 0] = counts(np.degrees(rec["yaw_rate"]), 0.005, np.int16)
    imu[:, 1] = counts(rec["ax"], 0.001, np.int16)
    imu[:, 2] = counts(rec["ay"], 0.001, np.int16)
    out["IMU"] = imu.view(np.uint8).reshape(n, 8)
    steer = np.zeros((n, 4), dtype=">i2")
    steer[:, 0] = counts(np.degrees(rec["steer"]), 0.0005, np.int16)
    out["STEER"] = steer.view(np.uint8).reshape(n, 8)
    wheels = np.stack([counts(rec[f"omega_{w}"], 0.01, np.uint16)
                       for w in ("fl", "fr", "rl", "rr")], axis=1).astype("<u2")
    out["WHEELS"] = wheels.view(np.uint8).reshape(n, 8)
    speed = np.zeros((n, 4), dtype="<u2")
    speed[:, 0] = counts(3.6 * 0.5 * (np.asarray(rec["omega_rl"]) + rec["omega_rr"]) * 0.3,
                         0.01, np.uint16)
    out["SPEED"] = speed.view(np.uint8).reshape(n, 8)
    for k in range(4):
        other = np.zeros((n, 2), dtype="<u4")
        other[:, 0] = np.arange(n, dtype=np.uint32) * (k + 1)
        out[f"OTHER{k}"] = other.view(np.uint8).reshape(n, 8)
    return out


def write_bus_log(path: Path, rec) -> int:
    """The recording as a bus log in ``path``'s format; the frames written."""
    import can

    writer = {".blf": can.BLFWriter, ".asc": can.ASCWriter,
              ".log": can.CanutilsLogWriter}[path.suffix](str(path))
    data = payloads(rec)
    ids = {name: fid for name, fid, _ in MESSAGES}
    t = START + np.asarray(rec.t)
    written = 0
    for k in range(len(rec)):
        for name, fid in ids.items():
            writer.on_message_received(can.Message(
                timestamp=float(t[k]) + 1e-4 * (fid % 7), arbitration_id=fid,
                is_extended_id=fid > 0x7FF, channel=1, data=data[name][k].tobytes()))
            written += 1
    writer.stop()
    return written


def timed(work):
    """(work(), wall-clock [s], this process's CPU time [s]): on a machine shared with other
    jobs the CPU time says what the work costs, the wall time what a user waits."""
    wall, cpu = time.perf_counter(), time.process_time()
    out = work()
    return out, time.perf_counter() - wall, time.process_time() - cpu


def main() -> int:
    import can

    import sideslip

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--formats", default="blf,asc,log")
    parser.add_argument("--keep", type=Path, default=None)
    parser.add_argument("--reuse", action="store_true",
                        help="with --keep: time the logs already in DIR (not written anew)")
    args = parser.parse_args()
    if args.reuse and args.keep is None:
        parser.error("--reuse needs --keep DIR")

    folder = args.keep or Path(tempfile.mkdtemp(prefix="sideslip-can-"))
    folder.mkdir(parents=True, exist_ok=True)
    try:
        rec = None if args.reuse else long_recording(args.hours)
        if rec is not None:
            (folder / "car.dbc").write_text(dbc().as_dbc_string())
            print(f"bus: {len(rec)} samples ({len(rec) / 360_000:.2f} h at 100 Hz), "
                  f"{len(MESSAGES)} messages at 100 Hz")
        else:
            print(f"bus: the logs in {folder}")
        cmap = {"input": {"dbc": str(folder / "car.dbc"), "rate": 100.0},
                "channels": {ch: {"source": src} for ch, src in MAP.items()}}
        t0 = time.perf_counter()
        sideslip.estimate(sideslip.simulate("paper-sine", "punto", seed=1), vehicle="punto",
                          method="ekf")
        print(f"estimator loaded (and a 11 s run estimated) in {time.perf_counter() - t0:.1f} s"
              f"; sideslip from {Path(sideslip.__file__).parent}")
        print("\n| format | frames | file [MB] | python-can read [frames/s] | sideslip.read "
              "[frames/s] | sideslip's own CPU in the read [s] | read + estimate (ekf, to "
              "Parquet) [s] | its CPU [s] |")
        print("|---|---|---|---|---|---|---|---|")
        for suffix in ("." + f for f in args.formats.split(",")):
            log = folder / f"bus{suffix}"
            if rec is not None:
                write_bus_log(log, rec)
            frames, alone, alone_cpu = timed(lambda log=log: sum(
                1 for _ in can.LogReader(str(log))))
            _, read, read_cpu = timed(lambda log=log: sideslip.read(log, cmap))
            _, total, total_cpu = timed(lambda log=log: sideslip.estimate_to_file(
                sideslip.read(log, cmap), folder / "est.parquet", vehicle="punto",
                method="ekf"))
            hours = frames / (len(MESSAGES) * 360_000)
            floor = "" if abs(hours - 1.0) > 1e-3 else (" (floor 30 s: "
                                                        f"{'met' if total <= 30 else 'NOT met'})")
            print(f"| {suffix[1:]} | {frames:,} | {log.stat().st_size / 1e6:.0f} | "
                  f"{frames / alone:,.0f} | {frames / read:,.0f} | {read_cpu - alone_cpu:.1f} | "
                  f"{total:.1f}{floor} | {total_cpu:.1f} |", flush=True)
    finally:
        if args.keep is None:
            shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
