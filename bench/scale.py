"""Scale-out benchmark: `sideslip.batch` on Dask against the serial path, 1 and 2 workers, the
overhead per task, and a batch of 1 000 short logs. Prints every figure and ratio measured in
this run, with the machine and its load.

Run:  python bench/scale.py [--quick] [--method ekf] [--repeat 5] [--keep DIR]
                            [--logs N] [--seconds S] [--campaign-only | --long-only | --memory]

* Long logs (default 24 logs of 5 min at 100 Hz; ``--quick`` 8 of 1 min): the serial path
  (``sideslip.estimate_to_file`` on each log in turn, in this process, warm, with
  ``SIDESLIP_BANK_THREADS=0`` and ``ARROW_DEFAULT_MEMORY_POOL=system`` as in the workers and
  in ``sideslip estimate``: one thread per log), and ``sideslip.batch`` on a ``LocalCluster``
  of 1 and of 2 worker processes (one thread each, the same environment), both clusters up
  and warmed by a batch of one log first (the workers load the compiled filters from numba's
  cache), every log timed (``force=True``); beside them the same logs split between two plain
  processes (a ``ProcessPoolExecutor``, no Dask), each running the serial path on its half:
  what two cores of this machine give this work, the ceiling the 2-worker batch is set
  against. The four paths take turns, ``--repeat`` rounds (default 5): serial, 1 worker,
  2 workers, 2 processes, again. A round's ratios compare runs seconds
  apart, so the machine's drift (other jobs, a shared host) cancels out of them; the median
  over the rounds is the figure, the best wall time of each path is printed too.
  Logs/s and samples/s are wall-clock. The overhead of a batch is the 1-worker batch's wall
  time over the serial one; it splits into Dask's share (the batch's wall time beyond the
  tasks' own ``run_time_s``) and the worker's (the tasks' own time over the serial time).
* Short logs (default 1 000 logs of 10 s; ``--quick`` 100): one batch on 2 workers, its
  summary checked complete (one row per log, every one done).
* A campaign of >= 500 runs (``--quick`` 100): five maneuvers x two vehicles x five truths
  (the file, and its stiffness, friction, mass and relaxation off) x ten seeds, each simulated,
  estimated by the EKF with the nominal file and scored with the baselines, on 2 workers
  (``sideslip.campaign``); its wall time, runs/s and the table checked complete (a row per run
  and estimator, the errors counted).
* The logs are the truth simulator's paper-sine maneuver (4 seeds, cycled), sensor channels
  only, written as Parquet; the results as Parquet. Wall time on a shared machine counts the
  other load too: the load average is printed before and after.

* ``--memory`` (alone): the peak RSS of a worker running a 1-hour 100 Hz log (bench/throughput's
  log), before and after, beside ``sideslip estimate`` on the same log in a subprocess
  (``/usr/bin/time -v``'s maximum resident set) and a bare interpreter with sideslip's imports:
  what a task adds to its worker against what the CLI needs for the same log.

Floors (issue 20): 2 workers >= 1.8x one worker; overhead <= 5 % for logs of a minute or more;
the 1 000-log batch finishes with its summary complete; so does the campaign of >= 500 runs.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def load() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "-"


def write_logs(folder: Path, count: int, seconds: float) -> tuple[list[Path], int]:
    """``count`` Parquet logs of ``seconds`` each; their paths and the samples of one."""
    import sideslip
    from sideslip.io.tables import write_recording

    folder.mkdir(parents=True, exist_ok=True)
    recs = [sideslip.simulate("paper-sine", duration=seconds, seed=s).without_truth()
            for s in range(min(4, count))]
    paths = []
    for k in range(count):
        path = folder / f"log{k:04d}.parquet"
        write_recording(recs[k % len(recs)], path)
        paths.append(path)
    return paths, len(recs[0])


def serial_once(logs: list[Path], out: Path, method: str) -> float:
    """Wall time [s] of ``estimate_to_file`` on every log in turn."""
    import sideslip

    start = time.perf_counter()
    for log in logs:
        sideslip.estimate_to_file(str(log), out / f"{log.name}.parquet", method=method)
    return time.perf_counter() - start


def batch_once(client: Any, logs: list[Path], out: Path, method: str
               ) -> tuple[float, float, int, int]:
    """(wall time [s], the tasks' summed run time [s], rows, rows done) of one batch."""
    import sideslip

    start = time.perf_counter()
    summary = sideslip.batch([str(p) for p in logs], out, method=method, client=client,
                             force=True)
    wall = time.perf_counter() - start
    return (wall, float(summary["run_time_s"].sum()), len(summary),
            int((summary["status"] == "done").sum()))


def two_processes_once(pool: Any, logs: list[Path], out: Path, method: str) -> float:
    """Wall time [s] of the logs split between two plain processes (no Dask), each running
    :func:`serial_once` on its half (the environment of :func:`main`, inherited): what two
    cores of this machine give this work."""
    start = time.perf_counter()
    halves = [pool.submit(serial_once, logs[k::2], out, method) for k in range(2)]
    for half in halves:
        half.result()
    return time.perf_counter() - start


def long_logs(logs: list[Path], out: Path, method: str, rounds: int
              ) -> dict[str, list[tuple[float, float, int, int]]]:
    """``rounds`` rounds of serial, 1-worker and 2-worker batches and two plain processes,
    taking turns (module docstring): each path's results, a tuple per round as
    :func:`batch_once`'s."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    import sideslip
    from sideslip.scale.batch_run import connect

    runs: dict[str, list[tuple[float, float, int, int]]] = {
        "serial": [], "1": [], "2": [], "procs": []}
    sideslip.estimate_to_file(str(logs[0]), out / "warm.parquet", method=method)
    spawn = multiprocessing.get_context("spawn")
    with connect(workers=1) as one, connect(workers=2) as two, \
            ProcessPoolExecutor(2, mp_context=spawn) as pool:
        for name, client in (("1", one), ("2", two)):
            sideslip.batch([logs[0]], out / f"warm{name}", method=method, client=client,
                           force=True)
        two_processes_once(pool, logs[:2], out / "warmp", method)
        for _ in range(rounds):
            wall = serial_once(logs, out, method)
            runs["serial"].append((wall, wall, len(logs), len(logs)))
            for name, client in (("1", one), ("2", two)):
                runs[name].append(batch_once(client, logs, out / f"w{name}", method))
            wall = two_processes_once(pool, logs, out / "wp", method)
            runs["procs"].append((wall, wall, len(logs), len(logs)))
    return runs


def on_cluster(logs: list[Path], out: Path, method: str, workers: int
               ) -> tuple[float, float, int, int]:
    """:func:`batch_once` on a fresh local cluster of ``workers`` processes, warmed by a
    batch of one log."""
    import sideslip
    from sideslip.scale.batch_run import connect

    with connect(workers=workers) as client:
        sideslip.batch([logs[0]], out / "warm", method=method, client=client, force=True)
        return batch_once(client, logs, out / f"w{workers}", method)


CAMPAIGN = """\
[campaign]
maneuvers = ["paper-sine", "step", "lane-change", "slalom", "circle"]
vehicles = ["punto", "suv"]
seeds = {seeds}
methods = ["ekf"]

[truth.nominal]
[truth."stiffness x0.7"]
tires = {{ cornering_stiffness_front = 0.7, cornering_stiffness_rear = 0.7 }}
[truth."friction x0.6"]
tires = {{ friction = 0.6 }}
[truth."mass x1.2"]
body = {{ mass = 1.2, yaw_inertia = 1.2 }}
[truth."relaxation x2"]
tires = {{ relaxation_length = 2.0 }}

[sensors.default]
"""


def run_campaign(folder: Path, seeds: int) -> None:
    """The campaign of :data:`CAMPAIGN` on a local cluster of 2 workers: wall time, runs/s and
    whether its table is complete."""
    import sideslip
    from sideslip.scale.batch_run import connect
    from sideslip.scale.campaign import load_campaign

    folder.mkdir(parents=True, exist_ok=True)
    config = folder / "campaign.toml"
    config.write_text(CAMPAIGN.format(seeds=seeds))
    plan = load_campaign(config)
    runs = len(plan.runs())
    with connect(workers=2) as client:
        start = time.perf_counter()
        table = sideslip.campaign(plan, client=client, out=folder)
        wall = time.perf_counter() - start
    per_run = table.groupby(["maneuver", "vehicle", "truth", "sensors", "seed"]).size()
    errors = int((table["error"] != "").sum())
    complete = len(per_run) == runs and errors == 0
    print(f"\ncampaign: {runs} runs (5 maneuvers x 2 vehicles x 5 truths x {seeds} seeds, "
          f"ekf + {len(plan.baselines)} baselines), 2 workers: {wall:.1f} s, "
          f"{runs / wall:.2f} runs/s")
    print(f"  table: {len(table)} rows, {len(per_run)} runs, {errors} errors "
          f"({'complete' if complete else 'INCOMPLETE'})")
    means = table[table["error"] == ""].groupby("estimator")["beta_rmse_deg"].mean()
    print("  mean beta RMSE [deg] (own simulator): "
          + ", ".join(f"{k} {v:.3f}" for k, v in means.items()))


def _rss_kb() -> tuple[float, float]:
    """(resident set now, its peak so far) [kB] of the process it runs in."""
    import resource

    import psutil

    return psutil.Process().memory_info().rss / 1e3, resource.getrusage(
        resource.RUSAGE_SELF).ru_maxrss


def memory(base: Path, method: str) -> None:
    """``--memory`` (module docstring)."""
    import subprocess
    import sys

    import sideslip
    from sideslip.io.tables import write_recording
    from sideslip.scale.batch_run import connect

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import throughput

    base.mkdir(parents=True, exist_ok=True)
    hour = base / "hour.parquet"
    write_recording(throughput.long_recording(1.0).without_truth(), hour)
    short, _ = write_logs(base / "warm", 1, 60.0)
    with connect(workers=1) as client:
        sideslip.batch([str(short[0])], base / "warm-out", method=method, client=client)
        before = next(iter(client.run(_rss_kb).values()))[0]
        summary = sideslip.batch([str(hour)], base / "out", method=method, client=client)
        after = next(iter(client.run(_rss_kb).values()))[1]
    print(f"\n1-hour log, {method}: the warm worker's RSS {before / 1e3:.0f} MB, its peak "
          f"after the log {after / 1e3:.0f} MB: the task added at most "
          f"{(after - before) / 1e3:.0f} MB ({summary['status'].iloc[0]})")

    def peak(args: list[str]) -> float:
        run = subprocess.run(["/usr/bin/time", "-f", "%M", *args], capture_output=True,
                             text=True, check=True)
        return float(run.stderr.strip().splitlines()[-1]) / 1e3

    cli = peak([sys.executable, "-m", "sideslip", "estimate", str(hour), "--method", method,
                "--out", str(base / "cli.parquet"), "--quiet"])
    bare = peak([sys.executable, "-c", "import sideslip.api, sideslip.estimators, pyarrow"])
    print(f"  sideslip estimate on it: peak RSS {cli:.0f} MB, {cli - bare:.0f} MB beyond the "
          f"imports' {bare:.0f} MB")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="8 one-minute logs, 100 short logs")
    ap.add_argument("--method", default="ekf", help="estimator (default ekf, the fastest)")
    ap.add_argument("--keep", type=Path, default=None, help="keep the logs and results here")
    ap.add_argument("--repeat", type=int, default=5, help="rounds of the long logs, the "
                    "three paths taking turns (default 5)")
    ap.add_argument("--campaign-only", action="store_true", help="only the campaign")
    ap.add_argument("--memory", action="store_true", help="only the memory of a 1-hour log")
    ap.add_argument("--long-only", action="store_true", help="only the long logs (e.g. for "
                    "the default method: --method robust --quick --long-only)")
    ap.add_argument("--logs", type=int, default=None, help="how many long logs (default 24, "
                    "--quick 8)")
    ap.add_argument("--seconds", type=float, default=None, help="each long log's length [s] "
                    "(default 300, --quick 60)")
    args = ap.parse_args(argv)
    # the serial path runs as the workers and `sideslip estimate` do (before pyarrow loads)
    os.environ["SIDESLIP_BANK_THREADS"] = "0"
    os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")
    n_long, long_s = (8, 60.0) if args.quick else (24, 300.0)
    n_long, long_s = args.logs or n_long, args.seconds or long_s
    n_short, short_s = (100, 10.0) if args.quick else (1000, 10.0)
    base = args.keep or Path(tempfile.mkdtemp(prefix="sideslip-scale-"))
    print(f"machine: {platform.platform()}, python {platform.python_version()}, "
          f"{os.cpu_count()} cores; load average (1, 5, 15 min) {load()}")
    print(f"method {args.method}; logs in {base}")
    try:
        if args.campaign_only:
            run_campaign(base / "campaign", 2 if args.quick else 10)
            return 0
        if args.memory:
            memory(base / "memory", args.method)
            return 0
        logs, n = write_logs(base / "long", n_long, long_s)
        samples = n * len(logs)
        out = base / "out-long"
        out.mkdir(parents=True, exist_ok=True)
        runs = long_logs(logs, out, args.method, args.repeat)
        print(f"\n{n_long} logs of {long_s:g} s ({n} samples each, {samples:,} in all), "
              f"{args.repeat} rounds; best wall time of each path:")
        for name, label in (("serial", "serial (estimate_to_file in turn)"),
                            ("1", "batch, 1 worker"), ("2", "batch, 2 workers"),
                            ("procs", "2 plain processes, half each")):
            wall, work, rows, done = min(runs[name])
            print(f"  {label:34s} {wall:7.2f} s  {n_long / wall:8.2f} logs/s  "
                  f"{samples / wall:12,.0f} samples/s  (tasks' own time {work:.2f} s; "
                  f"{done}/{rows} done)")
        ser = np.array([r[0] for r in runs["serial"]])
        w1 = np.array([r[0] for r in runs["1"]])
        own1 = np.array([r[1] for r in runs["1"]])
        w2 = np.array([r[0] for r in runs["2"]])
        procs = np.array([r[0] for r in runs["procs"]])
        print("  per round (serial / 1 worker / 2 workers / 2 processes [s]): "
              + "; ".join(f"{a:.2f} / {b:.2f} / {c:.2f} / {d:.2f}"
                          for a, b, c, d in zip(ser, w1, w2, procs, strict=True)))
        print(f"  2 workers / 1 worker: median {np.median(w1 / w2):.2f}x over the rounds "
              f"(range {np.min(w1 / w2):.2f}-{np.max(w1 / w2):.2f}; floor 1.8x)")
        print(f"  the machine's ceiling, 2 plain processes (no Dask) / serial: median "
              f"{np.median(ser / procs):.2f}x (range {np.min(ser / procs):.2f}-"
              f"{np.max(ser / procs):.2f}); 2 workers against it: median "
              f"{100 * np.median(procs / w2):.0f} %")
        over = w1 / ser - 1.0
        print(f"  overhead of a batch (1 worker vs serial): median {100 * np.median(over):.1f} % "
              f"(range {100 * over.min():.1f} to {100 * over.max():.1f} %; floor 5 %), "
              f"{1e3 * np.median(w1 - ser) / n_long:.1f} ms per log")
        print(f"    Dask's share (wall beyond the tasks' own time): "
              f"{1e3 * np.median(w1 - own1) / n_long:.1f} ms per log; the worker's (its "
              f"tasks' own time over serial): {100 * np.median(own1 / ser - 1.0):+.1f} %")
        per_hour = 3600.0 * 100.0 * float(np.median(ser)) / samples
        print(f"  cost: {per_hour:.2f} worker-seconds per hour of 100 Hz log (serial rate)")

        if not args.long_only:
            short_logs_and_campaign(base, n_short, short_s, args)
        print(f"\nload average after (1, 5, 15 min): {load()}")
    finally:
        if args.keep is None:
            shutil.rmtree(base, ignore_errors=True)
    return 0


def short_logs_and_campaign(base: Path, n_short: int, short_s: float,
                            args: argparse.Namespace) -> None:
    """The batch of short logs on 2 workers, then the campaign."""
    short, m = write_logs(base / "short", n_short, short_s)
    wall, work, rows, done = on_cluster(short, base / "out-short", args.method, 2)
    print(f"\n{n_short} logs of {short_s:g} s ({m} samples each), 2 workers: {wall:.2f} s, "
          f"{n_short / wall:.1f} logs/s, {m * n_short / wall:,.0f} samples/s")
    print(f"  overhead per task: {1e3 * (2 * wall - work) / n_short:.1f} ms of worker "
          f"time beyond the tasks' own {1e3 * work / n_short:.1f} ms")
    print(f"  summary: {rows} rows, {done} done "
          f"({'complete' if rows == done == n_short else 'INCOMPLETE'})")
    run_campaign(base / "campaign", 2 if args.quick else 10)


if __name__ == "__main__":
    raise SystemExit(main())
