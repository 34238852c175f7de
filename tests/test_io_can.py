"""Raw CAN logs with a DBC (sideslip.io.can): the vectorised decoder against cantools' own, and
BLF, ASC, candump and TRC logs written by python-can from a simulated run against the same
signals given decoded.

The DBC and the logs are made here with cantools and python-can (the formats' own libraries),
from the simulator's sensor channels encoded with the DBC's resolution; the expected values are
those channels rounded to that resolution, not values the reader produced.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

can = pytest.importorskip("can")
cantools = pytest.importorskip("cantools")

from cantools.database.can import Database, Message, Signal  # noqa: E402
from cantools.database.conversion import BaseConversion  # noqa: E402

import sideslip  # noqa: E402
from can_logs import (  # noqa: E402
    RES,
    UNIX_START,
    can_signal,
    car_dbc,
    channel_map,
    frames,
    write_log,
)
from sideslip.errors import SideslipError  # noqa: E402
from sideslip.io.can import decode, signal_values  # noqa: E402


@pytest.fixture(scope="module")
def run() -> sideslip.Recording:
    return sideslip.simulate("paper-sine", "punto", seed=3)


def expected(rec: sideslip.Recording) -> dict[str, np.ndarray]:
    """The run's channels rounded to the DBC's resolution, in SI."""
    def q(x: np.ndarray, res: float) -> np.ndarray:
        return np.round(np.asarray(x) / res) * res
    vx = 3.6 * 0.5 * (np.asarray(rec["omega_rl"]) + np.asarray(rec["omega_rr"])) * 0.3
    return {"steer": np.radians(q(np.degrees(np.asarray(rec["steer"])), RES["SteerAngle"])),
            "yaw_rate": np.radians(q(np.degrees(np.asarray(rec["yaw_rate"])), RES["YawRate"])),
            "ax": q(rec["ax"], RES["AccX"]), "ay": q(rec["ay"], RES["AccY"]),
            "vx": q(vx, RES["Speed"]) / 3.6}


def _si_resolution(channel: str) -> float:
    """The DBC's resolution of a canonical channel, in SI."""
    return {"steer": math.radians(RES["SteerAngle"]), "yaw_rate": math.radians(RES["YawRate"]),
            "ax": RES["AccX"], "ay": RES["AccY"], "vx": RES["Speed"] / 3.6}[channel]


@pytest.fixture(scope="module")
def dbc_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("dbc") / "car.dbc"
    path.write_text(car_dbc().as_dbc_string())
    return path


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".trc", ".mf4"])
def test_a_bus_log_reads_the_signals_it_carries(run, dbc_file: Path, tmp_path: Path,
                                                suffix: str) -> None:
    if suffix == ".mf4":
        pytest.importorskip("asammdf")
    log = write_log(tmp_path / f"drive{suffix}", frames(run, cantools.database.load_file(
        str(dbc_file))))
    rec = sideslip.read(log, channel_map(dbc_file))
    want = expected(run)
    # a_y comes on every other frame (its mux page), so the overlap may end a sample early
    n = len(rec)
    assert n in (len(run), len(run) - 1)
    for name in ("steer", "yaw_rate", "ax", "vx"):
        atol = 0.5 * _si_resolution(name)
        np.testing.assert_allclose(rec[name], want[name][:n], rtol=0, atol=atol, err_msg=name)
    ay = np.asarray(rec["ay"])
    np.testing.assert_allclose(ay[::2], want["ay"][:n:2], rtol=0, atol=0.5 * RES["AccY"])
    between = 0.5 * (want["ay"][0:n - 2:2] + want["ay"][2:n:2])
    np.testing.assert_allclose(ay[1:n - 1:2][:between.size], between, atol=0.5 * RES["AccY"])
    assert rec.metadata["source_format"] == suffix.lstrip(".")


def test_the_estimate_of_a_bus_log_is_that_of_its_decoded_signals(run, dbc_file: Path,
                                                                  tmp_path: Path) -> None:
    log = write_log(tmp_path / "drive.blf", frames(run, cantools.database.load_file(
        str(dbc_file))))
    bus = sideslip.read(log, channel_map(dbc_file))
    decoded = bus.select(["steer", "yaw_rate", "ax", "ay", "vx"])
    path = tmp_path / "decoded.parquet"
    from sideslip.io.tables import write_recording

    write_recording(decoded, path)
    a = sideslip.estimate(bus, vehicle="punto", method="ekf")
    b = sideslip.estimate(sideslip.read(path), vehicle="punto", method="ekf")
    np.testing.assert_array_equal(a["beta"], b["beta"])
    assert bus.metadata["time_offset"] == pytest.approx(UNIX_START, abs=1e-3)


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".trc", ".mf4"])
def test_each_format_estimates_as_the_decoded_signals_do(run, dbc_file: Path, tmp_path: Path,
                                                         suffix: str) -> None:
    """The EKF on a bus log of each format against the EKF on the run's own signals at the
    DBC's resolution (a_y where the multiplexer sends it, every other frame, linear between):
    the same valid samples, beta within one step of the steering angle's resolution (the
    logs' Unix time stamps round at ~1e-7 s)."""
    log = write_log(tmp_path / f"drive{suffix}", frames(run, cantools.database.load_file(
        str(dbc_file))))
    decoded = expected(run)
    t = np.asarray(run.t)
    decoded["ay"] = np.interp(t, t[::2], decoded["ay"][::2])
    noise = sideslip.NoiseSpec()
    want = sideslip.estimate(sideslip.Recording(t, decoded), method="ekf", noise=noise)
    got = sideslip.estimate(sideslip.read(log, channel_map(dbc_file)), method="ekf",
                            noise=noise)
    assert len(got) == len(want)
    np.testing.assert_array_equal(got.valid, want.valid)
    np.testing.assert_allclose(got["beta"], want["beta"], rtol=0,
                               atol=_si_resolution("steer"))


def test_only_the_named_bus_is_read(run, dbc_file: Path, tmp_path: Path) -> None:
    """The same ids on two buses: bus 2 carries other values, `channel = 1` ignores them."""
    db = cantools.database.load_file(str(dbc_file))
    other = run.with_channels({"yaw_rate": -np.asarray(run["yaw_rate"])})
    both = sorted(frames(run, db, 1) + frames(other, db, 2), key=lambda m: m.timestamp)
    log = write_log(tmp_path / "two.blf", both)
    tol = 0.5 * _si_resolution("yaw_rate")
    rec = sideslip.read(log, channel_map(dbc_file, channel=1))
    want = expected(run)["yaw_rate"][:len(rec)]
    np.testing.assert_allclose(rec["yaw_rate"], want, atol=tol)
    with pytest.warns(UserWarning, match="yaw_rate: sign looks flipped"):  # bus 2's is
        rec2 = sideslip.read(log, channel_map(dbc_file, channel=2))
    np.testing.assert_allclose(rec2["yaw_rate"], -want[:len(rec2)], atol=tol)


def dirty_frames(run: sideslip.Recording, db: Database) -> list:
    """The run's frames on buses 1 and 2 (bus 2's yaw rate negated) with, just after the first
    frame, an error frame of no id, one carrying IMU's id and a payload, a remote frame of
    IMU's id, a frame of an id the DBC does not know and a 1-byte IMU frame."""
    other = run.with_channels({"yaw_rate": -np.asarray(run["yaw_rate"])})
    msgs = frames(run, db, 1) + frames(other, db, 2)
    t0 = msgs[0].timestamp
    extra = [can.Message(timestamp=t0 + 0.0005, is_error_frame=True, channel=1),
             can.Message(timestamp=t0 + 0.0006, arbitration_id=0x100, is_error_frame=True,
                         data=b"\x7f" * 8, channel=1),
             can.Message(timestamp=t0 + 0.0007, arbitration_id=0x100, is_remote_frame=True,
                         dlc=8, channel=1),
             can.Message(timestamp=t0 + 0.0008, arbitration_id=0x7FF, data=b"\1\2", channel=1),
             can.Message(timestamp=t0 + 0.0009, arbitration_id=0x100, data=b"\1", channel=1)]
    return sorted(msgs + extra, key=lambda m: m.timestamp)


def test_error_frames_remote_frames_unknown_ids_and_short_frames_are_counted(
        run, dbc_file: Path, tmp_path: Path) -> None:
    log = write_log(tmp_path / "dirty.blf", dirty_frames(run, cantools.database.load_file(
        str(dbc_file))))
    rec = sideslip.read(log, channel_map(dbc_file, channel=1))
    notes = rec.metadata["notes"]
    assert f"{8 * len(run) + 5} frames read; left out: 2 error, 1 remote, 1 unknown" in notes
    assert "IMU: 1 frames shorter than the DBC's 8 bytes left out" in notes
    np.testing.assert_allclose(rec["yaw_rate"], expected(run)["yaw_rate"][:len(rec)],
                               atol=0.5 * _si_resolution("yaw_rate"))


def test_no_faulty_frame_reaches_a_signal(run, dbc_file: Path, tmp_path: Path) -> None:
    """IMU's signals hold exactly its data frames of bus 1: one per sample, at the sample's
    time, none of the error, remote or short frames carrying its id."""
    from sideslip.io.can import read_can
    from sideslip.io.channel_map import parse_channel_map
    from sideslip.io.progress import Bar

    log = write_log(tmp_path / "dirty.blf", dirty_frames(run, cantools.database.load_file(
        str(dbc_file))))
    signals, _ = read_can(log, parse_channel_map(channel_map(dbc_file, channel=1)), Bar(None))
    yaw = next(s for s in signals if s.name == "yaw_rate")
    np.testing.assert_allclose(yaw.t, UNIX_START + np.asarray(run.t), rtol=0, atol=1e-5)
    np.testing.assert_allclose(np.radians(yaw.values), expected(run)["yaw_rate"], rtol=0,
                               atol=0.5 * _si_resolution("yaw_rate"))


def test_info_counts_each_bus_and_every_fault(run, dbc_file: Path, tmp_path: Path) -> None:
    from sideslip.io.can import can_log_info
    from sideslip.io.progress import Bar

    log = write_log(tmp_path / "dirty.blf", dirty_frames(run, cantools.database.load_file(
        str(dbc_file))))
    info = can_log_info(log, (dbc_file,), Bar(None))
    found = {(e.name, e.type): e for e in info.entries}
    for bus in (1, 2):
        assert found["IMU.YawRate", f"0x100 on channel {bus}"].count == len(run)
        assert found["LAT.AccY", f"0x300 on channel {bus}"].count == (len(run) + 1) // 2
    assert found["0x7ff", "frame on channel 1, not in the DBC"].count == 1
    assert f"{8 * len(run) + 5} frames; 2 error, 1 remote" in info.notes
    assert "IMU (0x100 on channel 1): 1 frames shorter than the DBC's 8 bytes left out" \
        in info.notes
    assert info.duration == pytest.approx(float(run.t[-1] - run.t[0]), abs=1e-5)


def test_a_log_read_in_many_small_chunks_reads_the_same(run, dbc_file: Path, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """The frames are taken from python-can in pieces and filed in chunks: 3-frame pieces and
    9-frame chunks (ids, buses and faults split across their edges) give the same recording
    and notes as one chunk."""
    import sideslip.io.can as can_io

    log = write_log(tmp_path / "dirty.blf", dirty_frames(run, cantools.database.load_file(
        str(dbc_file))))
    whole = sideslip.read(log, channel_map(dbc_file, channel=1))
    monkeypatch.setattr(can_io, "_PIECE", 3)
    monkeypatch.setattr(can_io, "_CHUNK", 7)
    pieces = sideslip.read(log, channel_map(dbc_file, channel=1))
    assert pieces.metadata["notes"] == whole.metadata["notes"]
    for name in whole.channels:
        np.testing.assert_array_equal(pieces[name], whole[name], err_msg=name)
    np.testing.assert_array_equal(pieces.t, whole.t)


def test_a_can_fd_message_longer_than_8_bytes(run, tmp_path: Path) -> None:
    """a_x in bytes 12-13 of a 16-byte CAN FD message, decoded by cantools frame by frame; an
    FD frame of 8 bytes only is counted as short."""
    fd = Message(0x500, "FD", 16,
                 [can_signal("AccX", 96, 16, scale=RES["AccX"], unit="m/s^2")], is_fd=True)
    db = Database([*car_dbc().messages, fd])
    dbc = tmp_path / "fd.dbc"
    dbc.write_text(db.as_dbc_string())
    msgs = frames(run, db) + [
        can.Message(timestamp=UNIX_START + float(t), arbitration_id=0x500, is_fd=True,
                    channel=1, data=fd.encode({"AccX": float(ax)}, strict=False))
        for t, ax in zip(np.asarray(run.t), np.asarray(run["ax"]), strict=True)]
    msgs.append(can.Message(timestamp=UNIX_START + 0.0005, arbitration_id=0x500, is_fd=True,
                            channel=1, data=bytes(8)))
    log = write_log(tmp_path / "fd.blf", sorted(msgs, key=lambda m: m.timestamp))
    cmap = channel_map(dbc)
    cmap["channels"]["ax"] = {"source": "FD.AccX"}
    rec = sideslip.read(log, cmap)
    assert "FD: 1 frames shorter than the DBC's 16 bytes left out" in rec.metadata["notes"]
    np.testing.assert_allclose(rec["ax"], expected(run)["ax"][:len(rec)], rtol=0,
                               atol=0.5 * RES["AccX"])


@pytest.mark.parametrize(("change", "message"), [
    ({"input": {"dbc": "missing.dbc"}}, "missing.dbc': file not found"),
    ({"channels": {"yaw_rate": {"source": "IMU"}}}, "a CAN source is 'MESSAGE.SIGNAL'"),
    ({"channels": {"yaw_rate": {"source": "GYRO.YawRate"}}}, "no message 'GYRO' in the DBC"),
    ({"channels": {"yaw_rate": {"source": "IMU.Yaw"}}},
     "message IMU has no signal 'Yaw' (it has YawRate, AccX)"),
    ({"channels": {"yaw_rate": {"source": "IMU.YawRate", "channel": 5}}},
     "no frame of IMU (0x100) on channel 5"),
])
def test_map_errors_name_the_entry(run, dbc_file: Path, tmp_path: Path, change: dict,
                                   message: str) -> None:
    log = write_log(tmp_path / "drive.blf", frames(run, cantools.database.load_file(
        str(dbc_file)))[:400])
    cmap = channel_map(dbc_file)
    for key, table in change.items():
        for name, value in table.items():
            if key == "channels":
                cmap["channels"][name] = value
            else:
                cmap[key][name] = str(tmp_path / value)
    with pytest.raises(SideslipError, match=message.replace("(", r"\(").replace(")", r"\)")):
        sideslip.read(log, cmap)


def test_a_file_that_is_not_a_can_log(dbc_file: Path, tmp_path: Path) -> None:
    bad = tmp_path / "broken.blf"
    bad.write_bytes(b"not a blf file at all" * 10)
    with pytest.raises(SideslipError, match="broken.blf: not a readable CAN log"):
        sideslip.read(bad, channel_map(dbc_file))
    with pytest.raises(SideslipError, match="a CAN log needs a channel map with \\[input\\] dbc"):
        sideslip.read(bad, {"channels": {"yaw_rate": {"source": "IMU.YawRate"}}})


def _motorola_start(msb: int) -> int:
    """The DBC start bit of a Motorola signal whose MSB is bit ``msb`` of the payload read as
    one big-endian bit string (bit 0 = the MSB of byte 0)."""
    return 8 * (msb // 8) + 7 - msb % 8


LAYOUTS = (
    [(start, length, "little_endian", signed, False) for signed in (False, True)
     for start, length in ((0, 1), (3, 7), (8, 16), (13, 12), (24, 32), (40, 24), (0, 64))]
    + [(_motorola_start(msb), length, "big_endian", signed, False) for signed in (False, True)
       for msb, length in ((0, 1), (3, 7), (8, 16), (13, 12), (24, 32), (40, 24), (0, 64))]
    + [(0, 32, "little_endian", False, True), (0, 64, "little_endian", False, True),
       (_motorola_start(0), 32, "big_endian", False, True)])


@pytest.mark.parametrize(("start", "length", "order", "signed", "is_float"), LAYOUTS)
def test_the_vectorised_decoder_is_cantools(start: int, length: int, order: str, signed: bool,
                                            is_float: bool) -> None:
    """Every layout against cantools' per-frame decoder on random payloads."""
    sig = Signal("S", start, length, order, signed,
                 conversion=BaseConversion.factory(scale=1.0 if is_float else 0.25,
                                                   offset=0.0 if is_float else -3.0,
                                                   is_float=is_float))
    msg = Message(0x10, "M", 8, [sig], strict=False)
    rng = np.random.default_rng(length + start)
    payloads = [bytes(rng.integers(0, 256, 8, dtype=np.uint8)) for _ in range(300)]
    values, present = decode(msg, sig, payloads)
    want = np.array([msg.decode(p, decode_choices=False)["S"] for p in payloads], dtype=float)
    assert present.all()
    np.testing.assert_array_equal(np.isnan(values), np.isnan(want))
    ok = np.isfinite(want)
    np.testing.assert_allclose(values[ok], want[ok], rtol=1e-12, atol=0)


def test_multiplexed_signals_only_where_their_page_is_sent() -> None:
    db = car_dbc()
    lat = db.get_message_by_name("LAT")
    payloads = [lat.encode({"Page": k % 2, "AccY": 0.5 * k, "Spare": 3.0} if k % 2 else
                           {"Page": 0, "Spare": float(k)}, strict=False) for k in range(10)]
    values, present = decode(lat, lat.get_signal_by_name("AccY"), payloads)
    assert present.tolist() == [k % 2 == 1 for k in range(10)]
    np.testing.assert_allclose(values[present], [0.5 * k for k in range(1, 10, 2)])
    spare, on = decode(lat, lat.get_signal_by_name("Spare"), payloads)
    np.testing.assert_allclose(spare[on], [float(k) for k in range(0, 10, 2)])


def test_signal_values_of_a_16_bit_motorola_signal_by_hand() -> None:
    """SteerAngle at DBC start bit 7 (the MSB of byte 0), 16 bits, signed: bytes 0xFB 0x2E are
    0xFB2E = 64302 - 65536 = -1234 counts."""
    sig = car_dbc().get_message_by_name("STEER").get_signal_by_name("SteerAngle")
    data = np.frombuffer(bytes([0xFB, 0x2E, 0, 0, 0, 0, 0, 0]), dtype=np.uint8).reshape(1, 8)
    assert signal_values(sig, data)[0] == pytest.approx(-1234 * RES["SteerAngle"], rel=1e-12)


def test_info_lists_the_decoded_signals_and_writes_a_map_that_reads(run, dbc_file: Path,
                                                                     tmp_path: Path) -> None:
    import json

    from cli_runner import cli_runner
    from sideslip.cli import app

    log = write_log(tmp_path / "drive.blf", frames(run, cantools.database.load_file(
        str(dbc_file))))
    runner = cli_runner()
    started = tmp_path / "map.toml"
    result = runner.invoke(app, ["info", str(log), "--dbc", str(dbc_file), "--json",
                                 "--write-map", str(started)])
    assert result.exit_code == 0, result.output
    found = {e["name"]: e for e in json.loads(result.stdout)["entries"]}
    assert found["IMU.YawRate"]["unit"] == "deg/s"
    assert found["IMU.YawRate"]["rate"] == pytest.approx(100.0)
    assert found["IMU.YawRate"]["count"] == len(run)
    assert found["LAT.AccY"]["rate"] == pytest.approx(50.0)  # its mux page: every other frame
    assert found["SPEED.Speed"]["type"] == "0x18ff0300 on channel 1"
    assert found["STEER.SteerAngle"]["maximum"] == pytest.approx(
        np.degrees(np.max(expected(run)["steer"])), abs=RES["SteerAngle"])
    assert f'dbc = ["{dbc_file}"]' in started.read_text()
    rec = sideslip.read(log, started)
    for name in ("steer", "yaw_rate", "ax", "vx"):
        np.testing.assert_allclose(rec[name], expected(run)[name][:len(rec)], rtol=0,
                                   atol=0.5 * _si_resolution(name), err_msg=name)
    plain = runner.invoke(app, ["info", str(log), "--json"])
    assert plain.exit_code == 0, plain.output
    ids = [e["name"] for e in json.loads(plain.stdout)["entries"]]
    assert ids == ["0x100", "0x200", "0x300", "0x18ff0300"]
    assert "no DBC" in " ".join(json.loads(plain.stdout)["notes"])
