"""Online benchmark: the latency of one OnlineEstimator step, per method, against the same
samples estimated in one batch in this process.

Run:  python bench/online.py [--seconds 120] [--methods ekf,ukf,robust] [--offsets online,off]

Builds the simulated drive of bench/throughput.py (sensor channels only, 100 Hz, pose
included), then per method pushes every sample (all its channels at once, as a bus whose
messages share a cycle gives them) into :class:`sideslip.OnlineEstimator` and times each
``push`` (wall, ``time.perf_counter``, and the thread's CPU, ``time.thread_time``: on a shared
machine the wall time's tail is other processes'). The baseline is ``sideslip.estimate`` of the
same samples in one batch (CPU per sample), and the ratio says what running a sample at a time
costs. Both paths learn the offsets (``--offsets online``, the default of both) or neither
(``off``); each mode given is a row. Floor (issue 21): online p99 <= 1 ms per sample with the
EKF.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from throughput import long_recording  # noqa: E402

#: What the online estimator is pushed: the sensors and the pose (the fixes' freshness too).
CHANNELS = ("steer", "yaw_rate", "ax", "ay", "omega_rl", "omega_rr", "pos_x", "pos_y",
            "heading", "gnss_fresh")
WARM_UP = 200  # samples not timed: the first steps compile and fill the caches
FLOOR_P99_US = 1000.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120.0)
    parser.add_argument("--methods", default="ekf,ukf,robust")
    parser.add_argument("--offsets", default="online", help="modes, comma-separated")
    args = parser.parse_args()

    import sideslip
    from sideslip import NoiseSpec, OnlineEstimator

    rec = long_recording(args.seconds / 3600.0)
    names = [c for c in CHANNELS if c in rec]
    samples = [{c: float(rec[c][k]) for c in names} for k in range(len(rec))]
    times = [float(t) for t in rec.t]
    print(f"log: {len(rec)} samples ({rec.duration:.0f} s at {rec.rate:.0f} Hz), channels "
          f"{', '.join(names)}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print("| method | offsets | push wall median [us] | wall p99 [us] | wall max [us] "
          "| CPU median [us] | CPU p99 [us] | batch CPU per sample [us] "
          "| online / batch (CPU median) |")
    print("|---|---|---|---|---|---|---|---|---|")
    runs = [(m, o) for m in args.methods.split(",") for o in args.offsets.split(",")]
    for method, offsets in runs:
        noise = NoiseSpec()
        sideslip.estimate(rec.slice(0.0, 5.0), method=method, noise=noise)  # compiled first
        c0 = time.process_time()
        sideslip.estimate(rec, method=method, noise=noise, offsets=offsets)
        batch = (time.process_time() - c0) / len(rec) * 1e6
        est = OnlineEstimator("punto", method=method, noise=noise, offsets=offsets)
        wall = np.empty(len(rec))
        cpu = np.empty(len(rec))
        for k, (t, sample) in enumerate(zip(times, samples, strict=True)):
            w0, c0 = time.perf_counter(), time.thread_time()
            est.push(t, **sample)
            wall[k] = time.perf_counter() - w0
            cpu[k] = time.thread_time() - c0
        est.close()
        wall, cpu = wall[WARM_UP:] * 1e6, cpu[WARM_UP:] * 1e6
        p99 = float(np.percentile(wall, 99))
        floor = ""
        if method == "ekf":
            floor = f" (floor {FLOOR_P99_US:.0f} us: {'met' if p99 <= FLOOR_P99_US else 'NOT met'})"
        print(f"| {method} | {offsets} | {np.median(wall):.0f} | {p99:.0f}{floor} | "
              f"{wall.max():.0f} | {np.median(cpu):.0f} | {np.percentile(cpu, 99):.0f} | "
              f"{batch:.1f} | {np.median(cpu) / batch:.0f}x |")


if __name__ == "__main__":
    main()
