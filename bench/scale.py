"""Scale-out benchmark: `sideslip.batch` on Dask against the serial path, 1 and 2 workers, the
overhead per task, and a batch of 1 000 short logs. Prints every figure and ratio measured in
this run, with the machine and its load.

Run:  python bench/scale.py [--quick] [--method ekf] [--keep DIR] [--campaign-only]

* Long logs (default 24 logs of 5 min at 100 Hz; ``--quick`` 8 of 1 min): the serial path
  (``sideslip.estimate_to_file`` on each log in turn, in this process, warm, with
  ``SIDESLIP_BANK_THREADS=0`` as in the workers: one thread per log), then
  ``sideslip.batch`` on a ``LocalCluster`` of 1 and of 2 worker processes (one thread each,
  ``SIDESLIP_BANK_THREADS=0``), each cluster warmed by a batch of one log first (the workers
  load the compiled filters from numba's cache), then timed on every log (``force=True``);
  each path ``--repeat`` times (default 3), the best wall time reported.
  Logs/s and samples/s are wall-clock; the overhead per task is the 1-worker batch's wall time
  over the serial one, per log; the in-worker time is the tasks' own ``run_time_s``.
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


def serial(logs: list[Path], out: Path, method: str, repeat: int) -> float:
    """Best wall time [s] of ``estimate_to_file`` on every log in turn (after one warm-up)."""
    import sideslip

    sideslip.estimate_to_file(str(logs[0]), out / "warm.parquet", method=method)
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        for log in logs:
            sideslip.estimate_to_file(str(log), out / f"{log.name}.parquet", method=method)
        best = min(best, time.perf_counter() - start)
    return best


def on_cluster(logs: list[Path], out: Path, method: str, workers: int, repeat: int = 1
               ) -> tuple[float, float, int, int]:
    """(best wall time [s], that run's summed task run time [s], rows, rows done) of a batch
    of ``logs`` on a fresh local cluster of ``workers`` processes, warmed by a batch of one
    log; ``repeat`` timed batches."""
    import sideslip
    from sideslip.scale.batch_run import connect

    best: tuple[float, float, int, int] = (float("inf"), 0.0, 0, 0)
    with connect(workers=workers) as client:
        sideslip.batch([logs[0]], out / "warm", method=method, client=client, force=True)
        for _ in range(repeat):
            start = time.perf_counter()
            summary = sideslip.batch([str(p) for p in logs], out / f"w{workers}", method=method,
                                     client=client, force=True)
            wall = time.perf_counter() - start
            if wall < best[0]:
                best = (wall, float(summary["run_time_s"].sum()), len(summary),
                        int((summary["status"] == "done").sum()))
    return best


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
          f"ekf + 3 baselines), 2 workers: {wall:.1f} s, {runs / wall:.2f} runs/s")
    print(f"  table: {len(table)} rows, {len(per_run)} runs, {errors} errors "
          f"({'complete' if complete else 'INCOMPLETE'})")
    means = table[table["error"] == ""].groupby("estimator")["beta_rmse_deg"].mean()
    print("  mean beta RMSE [deg] (own simulator): "
          + ", ".join(f"{k} {v:.3f}" for k, v in means.items()))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="8 one-minute logs, 100 short logs")
    ap.add_argument("--method", default="ekf", help="estimator (default ekf, the fastest)")
    ap.add_argument("--keep", type=Path, default=None, help="keep the logs and results here")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs of the long logs on "
                    "each path; the best wall time is reported (default 3)")
    ap.add_argument("--campaign-only", action="store_true", help="only the campaign")
    args = ap.parse_args(argv)
    os.environ["SIDESLIP_BANK_THREADS"] = "0"  # the serial path does the workers' work
    n_long, long_s = (8, 60.0) if args.quick else (24, 300.0)
    n_short, short_s = (100, 10.0) if args.quick else (1000, 10.0)
    base = args.keep or Path(tempfile.mkdtemp(prefix="sideslip-scale-"))
    print(f"machine: {platform.platform()}, python {platform.python_version()}, "
          f"{os.cpu_count()} cores; load average (1, 5, 15 min) {load()}")
    print(f"method {args.method}; logs in {base}")
    try:
        if args.campaign_only:
            run_campaign(base / "campaign", 2 if args.quick else 10)
            return 0
        logs, n = write_logs(base / "long", n_long, long_s)
        samples = n * len(logs)
        out = base / "out-long"
        out.mkdir(parents=True, exist_ok=True)
        t_serial = serial(logs, out, args.method, args.repeat)
        print(f"\n{n_long} logs of {long_s:g} s ({n} samples each, {samples:,} in all)")
        print(f"  serial (estimate_to_file in turn): {t_serial:7.2f} s  "
              f"{n_long / t_serial:8.2f} logs/s  {samples / t_serial:12,.0f} samples/s")
        walls = {}
        for workers in (1, 2):
            wall, work, rows, done = on_cluster(logs, out, args.method, workers, args.repeat)
            walls[workers] = wall
            print(f"  batch, {workers} worker{'s' if workers > 1 else ' '}:            "
                  f"{wall:7.2f} s  {n_long / wall:8.2f} logs/s  {samples / wall:12,.0f} "
                  f"samples/s  (tasks' own time {work:.2f} s; {done}/{rows} done)")
        print(f"  2 workers / 1 worker: {walls[1] / walls[2]:.2f}x (floor 1.8x)")
        over = walls[1] - t_serial
        print(f"  overhead per task (1-worker batch vs serial): {1e3 * over / n_long:.1f} ms "
              f"= {100.0 * over / t_serial:.1f} % of the serial time (floor 5 %)")
        per_hour = 3600.0 * 100.0 * t_serial / samples
        print(f"  cost: {per_hour:.2f} worker-seconds per hour of 100 Hz log (serial rate)")

        short, m = write_logs(base / "short", n_short, short_s)
        wall, work, rows, done = on_cluster(short, base / "out-short", args.method, 2)
        print(f"\n{n_short} logs of {short_s:g} s ({m} samples each), 2 workers: {wall:.2f} s, "
              f"{n_short / wall:.1f} logs/s, {m * n_short / wall:,.0f} samples/s")
        print(f"  overhead per task: {1e3 * (2 * wall - work) / n_short:.1f} ms of worker "
              f"time beyond the tasks' own {1e3 * work / n_short:.1f} ms")
        print(f"  summary: {rows} rows, {done} done "
              f"({'complete' if rows == done == n_short else 'INCOMPLETE'})")
        run_campaign(base / "campaign", 2 if args.quick else 10)
        print(f"\nload average after (1, 5, 15 min): {load()}")
    finally:
        if args.keep is None:
            shutil.rmtree(base, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
