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
(``off``); each mode given is a row, their estimators taking each sample in turn (so that a
busy machine weighs on each alike). Floor (issue 21): online p99 <= 1 ms per sample with the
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
    modes = args.offsets.split(",")
    for method in args.methods.split(","):
        noise = NoiseSpec()
        sideslip.estimate(rec.slice(0.0, 5.0), method=method, noise=noise)  # compiled first
        batch = {}
        for offsets in modes:
            c0 = time.process_time()
            sideslip.estimate(rec, method=method, noise=noise, offsets=offsets)
            batch[offsets] = (time.process_time() - c0) / len(rec) * 1e6
        # the modes' estimators take each sample in turn: the same load for each
        ests = [OnlineEstimator("punto", method=method, noise=noise, offsets=o) for o in modes]
        wall = np.empty((len(modes), len(rec)))
        cpu = np.empty((len(modes), len(rec)))
        for k, (t, sample) in enumerate(zip(times, samples, strict=True)):
            for i, est in enumerate(ests):
                w0, c0 = time.perf_counter(), time.thread_time()
                est.push(t, **sample)
                wall[i, k] = time.perf_counter() - w0
                cpu[i, k] = time.thread_time() - c0
        for i, offsets in enumerate(modes):
            ests[i].close()
            w, c = wall[i, WARM_UP:] * 1e6, cpu[i, WARM_UP:] * 1e6
            p99 = float(np.percentile(w, 99))
            floor = ""
            if method == "ekf":
                met = "met" if p99 <= FLOOR_P99_US else "NOT met"
                floor = f" (floor {FLOOR_P99_US:.0f} us: {met})"
            print(f"| {method} | {offsets} | {np.median(w):.0f} | {p99:.0f}{floor} | "
                  f"{w.max():.0f} | {np.median(c):.0f} | {np.percentile(c, 99):.0f} | "
                  f"{batch[offsets]:.1f} | {np.median(c) / batch[offsets]:.0f}x |")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")

if __name__ == "__main__":
    main()
