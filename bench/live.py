"""Live benchmark: the `sideslip live` loop over a simulated 100 Hz, 8-message bus.

Run:  python bench/live.py [--minutes 10] [--method ekf] [--virtual]

The bus of bench/canbus.py (the drive of bench/throughput.py, 8 messages at 100 Hz, 4 of them
mapped) as python-can messages, fed through `sideslip.live.run` and `sideslip.live.live_session`
(the FrameDecoder and an OnlineEstimator), as fast as the loop takes them. Printed: the frames, the
loop's rate, and the summary's latencies: decoding a frame, and a push that ran a filter step
(median and 99th percentile, measured with time.perf_counter around each call in the loop;
the push's p99 also in the thread's CPU time, time.thread_time).
`--virtual` sends the frames through a python-can virtual bus from a thread (the bus's copy and
queue, and the sender's share of the GIL, in the figures). Floor (issue 21): p99 <= 1 ms per
step with the EKF.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from canbus import MAP, MESSAGES, START, dbc, payloads  # noqa: E402
from throughput import long_recording  # noqa: E402


def bus_frames(rec) -> list:
    """The drive's frames in time order (each message a little after the sample time)."""
    import can

    data = payloads(rec)
    t = START + np.asarray(rec.t)
    return [can.Message(timestamp=float(t[k]) + 1e-4 * (fid % 7), arbitration_id=fid,
                        is_extended_id=fid > 0x7FF, channel=1, data=data[name][k].tobytes())
            for k in range(len(rec)) for name, fid, _ in MESSAGES]


def through_virtual_bus(frames: list):
    """The frames as a virtual bus delivers them, sent from a thread; ends when all came."""
    import can

    done = threading.Event()
    rx = can.Bus(interface="virtual", channel="bench")

    def send() -> None:
        with can.Bus(interface="virtual", channel="bench", preserve_timestamps=True) as tx:
            for frame in frames:
                tx.send(frame)
        done.set()

    threading.Thread(target=send, daemon=True).start()
    try:
        while True:
            frame = rx.recv(timeout=0.05)
            if frame is None and done.is_set():
                return
            yield frame
    finally:
        rx.shutdown()


def main() -> int:
    from sideslip.io.channel_map import parse_channel_map
    from sideslip.live import live_session, run

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--method", default="ekf")
    parser.add_argument("--virtual", action="store_true")
    args = parser.parse_args()

    rec = long_recording(args.minutes / 60.0)
    frames = bus_frames(rec)
    with tempfile.TemporaryDirectory(prefix="sideslip-live-") as folder:
        path = Path(folder) / "car.dbc"
        path.write_text(dbc().as_dbc_string())
        cmap = parse_channel_map({"input": {"dbc": str(path), "rate": 100.0},
                                  "channels": {ch: {"source": s} for ch, s in MAP.items()}})
        # a first, short run loads the compiled filter (numba's cache) outside the timing
        run(frames[:800], live_session(cmap, method=args.method))
        session = live_session(cmap, method=args.method, out=Path(folder) / "live.parquet")
        source = through_virtual_bus(frames) if args.virtual else frames
        t0 = time.perf_counter()
        summary = run(source, session)
        wall = time.perf_counter() - t0
    print(f"bus: {len(rec)} samples ({args.minutes:g} min at 100 Hz), {len(MESSAGES)} messages, "
          f"{len(frames):,} frames{' through a virtual bus' if args.virtual else ''}")
    print(f"loop: {wall:.1f} s, {len(frames) / wall:,.0f} frames/s "
          f"({len(frames) / wall / (100 * len(MESSAGES)):.0f}x the bus's rate)")
    for line in summary.lines()[1:]:
        print(line)
    if summary.push_p99 is not None and args.method == "ekf":
        print(f"floor p99 <= 1 ms per step: wall {_met(summary.push_p99)}, thread CPU "
              f"{_met(summary.push_cpu_p99)}")
    return 0


def _met(p99: float | None) -> str:
    return "met" if p99 is not None and p99 <= 1e-3 else "NOT met"


if __name__ == "__main__":
    sys.exit(main())
