"""``sideslip live`` (sideslip.live, sideslip.io.can_frames): CAN frames decoded one by one and
estimated as they arrive.

The DBC and the frames are tests/can_logs.py's (cantools and python-can, from a simulated run): an
Intel and a Motorola message, an extended id, a multiplexed signal. The references are
independent of the loop under test: the file reader (``sideslip.read`` of a BLF of the same
frames) for the decoding, and an :class:`OnlineEstimator` fed the decoded samples directly for
the estimates.
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

can = pytest.importorskip("can")
cantools = pytest.importorskip("cantools")

import sideslip  # noqa: E402
from can_logs import RES, car_dbc, channel_map, frames, write_log  # noqa: E402
from cli_runner import cli_runner  # noqa: E402
from sideslip.errors import SideslipError  # noqa: E402
from sideslip.io.can_frames import FrameDecoder  # noqa: E402
from sideslip.io.channel_map import parse_channel_map  # noqa: E402
from sideslip.io.writers import read_estimates  # noqa: E402
from sideslip.live import (  # noqa: E402
    Durations,
    LiveSession,
    Stop,
    bus_frames,
    live_session,
    live_view,
    run,
)
from sideslip.online import OnlineEstimator  # noqa: E402
from waiting import wait_for  # noqa: E402

DURATION = 12.0  # [s] of the simulated run


@pytest.fixture(scope="module")
def drive() -> sideslip.Recording:
    return sideslip.simulate("paper-sine", "punto", seed=3, duration=DURATION)


@pytest.fixture(scope="module")
def dbc_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("live") / "car.dbc"
    path.write_text(car_dbc().as_dbc_string())
    return path


@pytest.fixture(scope="module")
def bus(drive: sideslip.Recording, dbc_file: Path) -> list:
    """The run's frames, four messages per 10 ms, in time order."""
    return frames(drive, cantools.database.load_file(str(dbc_file)))


def map_toml(path: Path, dbc: Path | None, bus: int | None = None) -> Path:
    """can_logs' map as a TOML file; ``bus``: every channel from that bus (``channel =``)."""
    lines = ["[input]", "rate = 100.0"] + ([f"dbc = '{dbc}'"] if dbc else [])
    for name, entry in channel_map(dbc or Path("x"))["channels"].items():
        lines += [f"[channels.{name}]", f"source = '{entry['source']}'"]
        lines += [] if bus is None else [f"channel = {bus}"]
    path.write_text("\n".join(lines) + "\n")
    return path


def decoded(frames_: list, cmap) -> list[tuple[float, dict[str, float]]]:
    """(time stamp, samples) of every frame that gives samples."""
    decoder = FrameDecoder(cmap)
    return [(f.timestamp, s) for f in frames_ if (s := decoder.decode(f))]


def reference(frames_: list, cmap, **kw) -> sideslip.Estimates:
    """An OnlineEstimator fed the decoded samples directly, on the loop's clock (the first
    time stamp rounded down to the second)."""
    samples = decoded(frames_, cmap)
    origin = math.floor(samples[0][0])
    est = OnlineEstimator("punto", method="ekf", rate=cmap.rate, **kw)
    pieces = [est.push(t - origin, **s) for t, s in samples] + [est.close()]
    return sideslip.Estimates.concatenate([p for p in pieces if p is not None and len(p)])


# -- decoding one frame at a time ------------------------------------------------------------

@pytest.mark.filterwarnings("ignore:.*looks like deg/s")
@pytest.mark.parametrize("extra", [
    {},
    # SAE axes and a map unit over the DBC's: the file reader's conversions, frame by frame
    {"input": {"frame": "sae_j670"}, "channels": {"yaw_rate": {"unit": "rad/s"}}},
])
def test_frames_decoded_one_by_one_equal_what_the_file_reader_gets(
        bus: list, dbc_file: Path, tmp_path: Path, extra: dict) -> None:
    data = channel_map(dbc_file)
    data["input"].update(extra.get("input", {}))
    for name, more in extra.get("channels", {}).items():
        data["channels"][name].update(more)
    rec = sideslip.read(write_log(tmp_path / "drive.blf", bus), data)
    offset = rec.metadata["time_offset"]
    got: dict[str, list[tuple[float, float]]] = {}
    for stamp, samples in decoded(bus, parse_channel_map(data)):
        for name, value in samples.items():
            got.setdefault(name, []).append((stamp - offset, value))
    assert set(got) == {"steer", "yaw_rate", "ax", "ay", "vx"}
    for name, pairs in got.items():
        t, values = np.array(pairs).T
        k = np.searchsorted(t, rec.t - 1e-6)
        inside = k < t.size
        same = inside & (np.abs(t[np.minimum(k, t.size - 1)] - rec.t) < 1e-6)
        # a_y is on every other frame (its mux page): the file reader interpolates between
        assert same.mean() > (0.49 if name == "ay" else 0.99), name
        np.testing.assert_array_equal(values[k[same]], np.asarray(rec[name])[same],
                                      err_msg=name)
    if extra:  # against cantools itself: yaw rate flipped (SAE) and taken as rad/s (the map)
        imu = [f for f in bus if f.arbitration_id == 0x100]
        raw = car_dbc().decode_message(0x100, imu[200].data)["YawRate"]
        assert got["yaw_rate"][200][1] == -raw != 0


def test_left_out_frames_are_counted_never_fatal(bus: list, dbc_file: Path) -> None:
    decoder = FrameDecoder(parse_channel_map(channel_map(dbc_file)))
    imu = bus[0]
    odd = [
        can.Message(timestamp=1.0, arbitration_id=0x7FF, data=bytes(8)),  # not in the DBC
        can.Message(timestamp=1.0, is_error_frame=True),
        can.Message(timestamp=1.0, arbitration_id=0x100, is_remote_frame=True, dlc=8),
        can.Message(timestamp=1.0, arbitration_id=0x100, data=bytes(3)),  # short for IMU
        can.Message(timestamp=1.0, arbitration_id=0x300, data=bytes([0] + [0] * 7)),  # page 0
    ]
    assert [decoder.decode(f) for f in odd] == [{}] * 5
    assert decoder.decode(imu).keys() == {"yaw_rate", "ax"}
    counts = decoder.counts
    assert (counts["frames"], counts["decoded"], counts["unknown"], counts["error"],
            counts["remote"], counts["short"]) == (6, 1, 1, 1, 1, 1)


# -- the loop ----------------------------------------------------------------------------------

def test_the_loop_gives_the_online_estimator_fed_the_decoded_samples(
        bus: list, dbc_file: Path, tmp_path: Path) -> None:
    """The frames through a python-can virtual bus, sent from a thread."""
    cmap = parse_channel_map(channel_map(dbc_file))
    out = tmp_path / "live.parquet"
    session = LiveSession(FrameDecoder(cmap), OnlineEstimator("punto", method="ekf",
                                                              rate=cmap.rate), out)
    done = threading.Event()
    with can.Bus(interface="virtual", channel="loop") as rx:
        def send() -> None:
            with can.Bus(interface="virtual", channel="loop", preserve_timestamps=True) as tx:
                for frame in bus:
                    tx.send(frame)
            done.set()

        def received() -> object:
            while True:
                frame = rx.recv(timeout=0.05)
                if frame is None and done.is_set():
                    return
                yield frame

        sender = threading.Thread(target=send)
        sender.start()
        summary = run(received(), session)
        sender.join()
    want = reference(bus, cmap)
    assert summary.stopped == "end of frames"
    assert summary.frames["frames"] == len(bus) and summary.rows == len(want) > 1000
    got = read_estimates(out)
    assert got.metadata["time_offset"] == math.floor(bus[0].timestamp)
    for name in want.columns:
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)
    assert summary.valid == int(np.count_nonzero(want.valid))
    assert summary.push_median is not None and summary.push_p99 >= summary.push_median > 0


def test_live_estimates_are_sideslip_estimate_of_the_bus_log_within_the_dbc_resolution(
        bus: list, dbc_file: Path, tmp_path: Path) -> None:
    """The loop's estimates (the reference, equal to them above) against the file path: the
    same frames as a BLF, `sideslip.read` and `sideslip.estimate` with the same noise. Both
    put Unix time stamps (2.4e-7 s apart at 1.7e9 s) on a 100 Hz grid, so their inputs differ
    by interpolation over that rounding, far below one step of the DBC's resolution; beta then
    differs by less than the steering angle's resolution (beta follows delta with a gain
    below 1 here, and the yaw rate's resolution acts less)."""
    from sideslip.params import NoiseSpec

    cmap = parse_channel_map(channel_map(dbc_file))
    live = reference(bus, cmap)
    rec = sideslip.read(write_log(tmp_path / "drive.blf", bus), channel_map(dbc_file))
    batch = sideslip.estimate(rec, "punto", method="ekf", noise=NoiseSpec())
    assert len(live) == len(batch) > 1000
    np.testing.assert_allclose(live.t + math.floor(bus[0].timestamp),
                               batch.t + rec.metadata["time_offset"], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(live.valid, batch.valid)
    steer_lsb = math.radians(RES["SteerAngle"])
    assert np.max(np.abs(live["beta"] - batch["beta"])) < steer_lsb
    assert np.max(np.abs(batch["beta"])) > 1000 * steer_lsb  # the run turns
    np.testing.assert_allclose(live["beta_std"], batch["beta_std"], rtol=1e-3)


def test_a_python_can_reader_feeds_the_loop_as_a_bus_does(bus: list, dbc_file: Path,
                                                          tmp_path: Path) -> None:
    cmap = parse_channel_map(channel_map(dbc_file))
    log = write_log(tmp_path / "drive.blf", bus)
    session = LiveSession(FrameDecoder(cmap), OnlineEstimator("punto", method="ekf",
                                                              rate=cmap.rate))
    summary = run(can.BLFReader(str(log)), session)
    want = reference(bus, cmap)
    assert summary.rows == len(want) and summary.written is None
    assert session.latest is not None and session.latest["beta"] == want["beta"][-1]


def test_a_steering_wheel_channel_reaches_the_estimator_with_its_ratio(
        bus: list, dbc_file: Path, tmp_path: Path) -> None:
    """The steering angle as a steering-wheel angle 16 times it (scale = 16, a power of two:
    exact) with steering_ratio = 16: the estimates of the road-wheel map, exactly."""
    data = channel_map(dbc_file)
    data["channels"]["steering_wheel"] = {**data["channels"].pop("steer"), "scale": 16.0,
                                          "steering_ratio": 16.0}
    session = live_session(parse_channel_map(data))
    run(bus, session)
    want = reference(bus, parse_channel_map(channel_map(dbc_file)))
    assert session.rows == len(want) > 1000
    assert session.latest is not None and session.latest["beta"] == want["beta"][-1]


def test_the_offsets_mode_reaches_the_estimator_and_its_note_the_summary(
        bus: list, dbc_file: Path) -> None:
    """`sideslip live --offsets`: learned by default (the note in the summary, the offset
    columns on each row, as the reference's), none with off."""
    cmap = parse_channel_map(channel_map(dbc_file))
    for mode in ("online", "off"):
        session = live_session(cmap, offsets=mode)
        summary = run(bus, session)
        want = reference(bus, cmap, offsets=mode)
        assert session.estimator.offset_mode == mode and summary.rows == len(want)
        assert session.latest is not None and session.latest["beta"] == want["beta"][-1]
        notes = [line for line in summary.lines() if line.startswith("offsets learned online")]
        assert len(notes) == (mode == "online")
        assert ("steer_offset" in want.columns) == (mode == "online")
        if mode == "online":
            assert session.latest["steer_offset"] == want["steer_offset"][-1]


def test_an_error_in_the_loop_leaves_no_file(bus: list, dbc_file: Path, tmp_path: Path) -> None:
    """Past the first piece written (its temporary file open), a bus error: raised, and
    neither the file nor its temporary is left (only a stop completes the file)."""
    cmap = parse_channel_map(channel_map(dbc_file))
    session = LiveSession(FrameDecoder(cmap), OnlineEstimator("punto", method="ekf",
                                                              rate=cmap.rate),
                          tmp_path / "live.parquet")

    def failing() -> object:
        yield from bus[:len(bus) * 9 // 10]  # 10.8 s: past the 1000 rows of a piece
        assert list(tmp_path.glob(".*.part")), "the first piece is written by now"
        raise SideslipError("CAN bus virtual: the interface went down")

    with pytest.raises(SideslipError, match="went down"):
        run(failing(), session)
    assert list(tmp_path.iterdir()) == []


def test_the_live_view_shows_the_last_estimate_in_degrees(bus: list, dbc_file: Path) -> None:
    from rich.console import Console

    cmap = parse_channel_map(channel_map(dbc_file))
    session = LiveSession(FrameDecoder(cmap), OnlineEstimator("punto", method="ekf",
                                                              rate=cmap.rate))
    run(bus[:2000], session)
    session.latest = {**session.latest, "beta": math.radians(1.5), "beta_std": 0.01}
    console = Console(record=True, width=160)
    console.print(live_view(session))
    text = console.export_text()
    assert "+1.50 deg" in text and "0.57 deg" in text  # 0.01 rad = 0.573 deg
    for channel in ("steer", "yaw_rate", "ay", "vx"):
        assert channel in text


def test_bus_frames_ends_after_its_duration_and_names_a_failing_bus() -> None:
    stop = Stop()
    with can.Bus(interface="virtual", channel="quiet") as quiet:
        start = time.monotonic()
        got = list(bus_frames(quiet, stop, duration=0.3))
    assert stop.reason == "duration" and 0.3 <= time.monotonic() - start < 5.0
    assert got and all(frame is None for frame in got)

    class Broken:
        channel_info = "socketcan channel 'can0'"

        def recv(self, timeout: float) -> None:
            raise can.CanOperationError("Network is down [Error Code 100]")

    with pytest.raises(SideslipError, match=r"^CAN bus socketcan channel 'can0': Network is "
                       r"down \[Error Code 100\]$"):
        next(bus_frames(Broken(), Stop()))


def test_a_quiet_bus_with_the_view_ends_after_its_duration(dbc_file: Path, tmp_path: Path,
                                                           capsys: pytest.CaptureFixture) -> None:
    from sideslip.live import live

    summary = live(interface="virtual", channel="idle", channels=map_toml(
        tmp_path / "map.toml", dbc_file), out=tmp_path / "est.csv", duration=0.3, show=True)
    assert (summary.stopped, summary.rows, summary.written) == ("duration", 0, None)
    assert summary.lines()[-1] == f"no estimates: nothing written to {tmp_path / 'est.csv'}"
    assert "sideslip live" in capsys.readouterr().out  # the view was drawn
    assert list(tmp_path.iterdir()) == [tmp_path / "map.toml"]  # no rows, no file


def test_durations_quantiles_from_the_histogram() -> None:
    d = Durations()
    assert d.quantile(0.5) is None
    for us in range(1, 1001):
        d.add(us * 1e-6)
    assert len(d) == 1000
    assert d.quantile(0.5) == pytest.approx(500e-6, rel=0.02)
    assert d.quantile(0.99) == pytest.approx(990e-6, rel=0.02)


# -- the command -------------------------------------------------------------------------------

def _virtual_receivers(channel: str) -> list:
    from can.interfaces import virtual

    return list(virtual.channels.get(channel, []))


def test_live_command_on_a_virtual_bus_and_ctrl_c(bus: list, dbc_file: Path,
                                                  tmp_path: Path) -> None:
    """The frames sent once the command listens; Ctrl-C (SIGINT) when it has taken them all:
    the summary, and the file complete, equal to the reference. The map's ``channel = 1``
    (a log's bus number) names the one bus listened to, whose frames python-can names by
    its channel ("cli")."""
    from sideslip.cli import app

    cmap_file = map_toml(tmp_path / "map.toml", dbc_file, bus=1)
    out = tmp_path / "live.parquet"
    extra = [can.Message(timestamp=bus[-1].timestamp, arbitration_id=0x7FF, data=bytes(8)),
             can.Message(timestamp=bus[-1].timestamp, is_error_frame=True)]

    def send() -> None:
        with can.Bus(interface="virtual", channel="cli", preserve_timestamps=True) as tx:
            assert wait_for(lambda: len(_virtual_receivers("cli")) >= 2, timeout=60)
            for frame in [*bus, *extra]:
                tx.send(frame)
            assert wait_for(lambda: all(q.empty() for q in _virtual_receivers("cli")),
                            timeout=60)
            time.sleep(0.2)
            signal.raise_signal(signal.SIGINT)

    sender = threading.Thread(target=send)
    sender.start()
    result = cli_runner().invoke(app, ["live", "--interface", "virtual", "--channel", "cli",
                                       "--channels", str(cmap_file), "--out", str(out),
                                       "--duration", "120"])
    sender.join()
    assert result.exit_code == 0, result.output
    want = reference(bus, parse_channel_map(channel_map(dbc_file)))
    lines = result.stdout.splitlines()
    assert lines[0] == "stopped: SIGINT"
    assert lines[1].startswith(f"frames: {len(bus) + 2} (") and "1 error, 1 unknown" in lines[1]
    assert lines[-1] == f"wrote {out}: {len(want)} rows, {int(want.valid.sum())} valid"
    assert lines[-2].startswith("offsets learned online: steer offset")  # the default
    got = read_estimates(out)
    for name in want.columns:
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)


SIGTERM_SCRIPT = """
import sys, threading, time, can, cantools
sys.path.insert(0, {tests!r})
import sideslip
from can_logs import frames
from sideslip.cli import main

drive = sideslip.simulate("paper-sine", "punto", seed=3, duration=4.0)
batch = frames(drive, cantools.database.load_file({dbc!r}))

def send():
    with can.Bus(interface="virtual", channel="term", preserve_timestamps=True) as tx:
        for lap in range(10_000):  # the drive again and again, on a continuing clock
            for frame in batch:
                frame.timestamp += 4.0 if lap else 0.0
                tx.send(frame)
                time.sleep(0.0001)

threading.Thread(target=send, daemon=True).start()
main(["live", "--interface", "virtual", "--channel", "term", "--channels", {cmap!r},
      "--out", {out!r}])
"""


@pytest.mark.skipif(os.name != "posix", reason="POSIX signals")
def test_sigterm_ends_the_run_with_the_file_complete(dbc_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "live.csv"
    script = SIGTERM_SCRIPT.format(tests=str(Path(__file__).parent), dbc=str(dbc_file),
                                   cmap=str(map_toml(tmp_path / "map.toml", dbc_file)),
                                   out=str(out))
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        started = wait_for(lambda: any(tmp_path.glob(".*.part")) or proc.poll() is not None,
                           timeout=120)
        assert started and proc.poll() is None, proc.communicate()[1]
        proc.send_signal(signal.SIGTERM)
        stdout, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:  # pragma: no cover - only if the handler failed
            proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    assert stdout.splitlines()[0] == "stopped: SIGTERM"
    rows = int(stdout.splitlines()[-1].split(": ")[1].split(" rows")[0])
    got = read_estimates(out)
    assert len(got) == rows >= 1000  # past the first piece
    assert np.all(np.diff(got.t) > 0)
    assert not list(tmp_path.glob(".*.part"))


@pytest.mark.parametrize("case, message", [
    ("missing dbc", r"\[input\] dbc '.*nope.dbc': file not found"),
    ("no dbc", r"no DBC to decode the bus: give --dbc car.dbc"),
    ("bad source", r"\[channels.yaw_rate\] source 'IMU.Nope': message IMU has no signal "
                   "'Nope'"),
    ("bad interface", r"--interface nope --channel x: cannot open the bus"),
    ("bad out", r"output must end in"),
    ("two buses", r"the channels come from 2 buses \(channel = 1, 2\); live estimation reads "
                  "one bus"),
    ("no ax", r"map.toml: no \[channels.ax\]: live estimation needs the longitudinal "
              "acceleration"),
])
def test_bad_input_is_a_one_line_error(dbc_file: Path, tmp_path: Path, case: str,
                                       message: str) -> None:
    from sideslip.cli import app

    cmap = map_toml(tmp_path / "map.toml", None if case == "no dbc" else dbc_file)
    args = ["live", "--interface", "virtual", "--channel", "x", "--channels", str(cmap),
            "--duration", "0.1"]
    if case == "missing dbc":
        args += ["--dbc", str(tmp_path / "nope.dbc")]
    elif case == "bad source":
        cmap.write_text(cmap.read_text().replace("IMU.YawRate", "IMU.Nope"))
    elif case == "bad interface":
        args[2] = "nope"
    elif case == "two buses":
        map_toml(cmap, dbc_file, bus=1)
        cmap.write_text(cmap.read_text().replace("IMU.YawRate'\nchannel = 1",
                                                 "IMU.YawRate'\nchannel = 2"))
    elif case == "no ax":
        cmap.write_text(cmap.read_text().replace("[channels.ax]\nsource = '0x100.AccX'\n", ""))
    elif case == "bad out":
        args += ["--out", str(tmp_path / "est.txt")]
    result = cli_runner().invoke(app, args)
    assert result.exit_code == 2
    err = result.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), result.stderr
    assert re.search(message, err[0]), err[0]
