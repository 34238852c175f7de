"""Throughput benchmark: EKF steps/s per backend, filterpy on the same model, the CLI end to end,
and the truth simulator's real-time factor. Prints every figure and ratio measured in this run,
with the machine.

Run:  python bench/throughput.py [--hours 1.0] [--keep DIR]

* EKF steps/s, single-threaded, 100 Hz (one sub-step per sample): sideslip's compiled loop
  (:mod:`sideslip.estimators.ekf_sample` under the driver) over a long recording; the numpy
  reference of the tests (``tests/naive_ekf.py``, one ``step`` per sample); filterpy's
  ``ExtendedKalmanFilter`` driven with sideslip's own model, i.e. the same sub-stepped
  transition and Jacobian (``ekf_transition.transition``), the same h and H
  (``ekf_transition.measurement``), Q, R and P0: an honest same-model comparison of the filter
  machinery. filterpy is a benchmark-only dependency (``pip install filterpy``); it is skipped
  with a message if missing. Times are process CPU time (``time.process_time``, best of
  several) so that other load on a shared machine does not count; wall time is printed too.
* End to end: ``sideslip estimate`` as a subprocess (the real CLI: start-up, imports, read,
  filter, kinematic beta, write) on a ``--hours`` long 100 Hz log built by concatenating
  simulated maneuvers with continuous time, ``--method ekf`` as CSV and as Parquet, and the
  default method (``robust``) on the Parquet file; wall time (warm: the second
  of two runs, so the JIT cache and the page cache are warm) and the child's peak RSS
  (``/usr/bin/time -v`` when present, else ``resource.getrusage(RUSAGE_CHILDREN)`` in a fresh
  wrapper process per measurement).
* Sigma-point filters (``method="ukf"``, 8 states; ``"robust"``, 14 states with the pose):
  steps/s on a simulated slalom of ``run_ukf`` / ``run_robust`` (the compiled loop of
  :mod:`sideslip.estimators.ukf_sample` under the driver, the bank and the Estimates) and of
  the numpy reference of the tests (``tests/naive_robust.py``, one filter's ``step`` per
  sample), their ratio from the same run, and the compiled robust loop alone on the long log.
* The truth simulator: simulated seconds per wall second at its integration rate.

Floors (the issue "Speed"): compiled >= 1.5 M steps/s and >= 100x filterpy; Parquet end to end
<= 3 s warm and <= 1 kB peak RSS per sample; simulator >= 50x real time. The end-to-end floors
were set for the paper's EKF and are checked on ``--method ekf``; ``robust``, the default since
it is the most accurate (docs/robust.md), is ~5x slower and its figures are reported.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

MANEUVERS = ("paper-sine", "step", "sine-dwell", "lane-change", "circle", "slalom")


# --- machine ---------------------------------------------------------------------------------

def machine() -> dict[str, str]:
    cpu = platform.processor() or "unknown"
    try:
        text = Path("/proc/cpuinfo").read_text()
        found = re.search(r"^model name\s*:\s*(.+)$", text, re.M)
        if found:
            cpu = found.group(1).strip()
    except OSError:
        pass
    import numba

    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {"platform": platform.platform(), "python": platform.python_version(),
            "cpu": cpu, "cores": str(os.cpu_count()), "numpy": np.__version__,
            "numba": numba.__version__,
            "load average (1, 5, 15 min)": ", ".join(f"{x:.2f}" for x in load)}


# --- inputs ----------------------------------------------------------------------------------

def long_recording(hours: float, rate: float = 100.0):
    """Simulated maneuvers (seeds 0, 1, ...) concatenated into one log with continuous time and
    position; sensor channels only (what a car's logger has)."""
    import sideslip
    from sideslip.recording import Recording

    n_target = int(round(hours * 3600 * rate))
    pieces: list[dict[str, np.ndarray]] = []
    total = 0
    seed = 0
    while total < n_target:
        for name in MANEUVERS:
            rec = sideslip.simulate(name, "punto", seed=seed, rate=rate).without_truth()
            ch = {"t": rec.t.copy(), **{k: v.copy() for k, v in rec.channels.items()}}
            pieces.append(ch)
            total += len(rec)
            if total >= n_target:
                break
        seed += 1
    t0, x0, y0 = 0.0, 0.0, 0.0
    for ch in pieces:
        ch["t"] = ch["t"] - ch["t"][0] + t0
        if "pos_x" in ch:
            ch["pos_x"] = ch["pos_x"] - ch["pos_x"][0] + x0
            ch["pos_y"] = ch["pos_y"] - ch["pos_y"][0] + y0
            x0, y0 = ch["pos_x"][-1], ch["pos_y"][-1]
        t0 = ch["t"][-1] + 1.0 / rate
    names = [k for k in pieces[0] if k != "t"]
    t = np.concatenate([p["t"] for p in pieces])[:n_target]
    chans = {k: np.concatenate([p[k] for p in pieces])[:n_target] for k in names}
    return Recording(t=t, channels=chans, metadata={"source": "bench/throughput.py"},
                     source="bench")


def filter_inputs(rec):
    from sideslip.estimators import PaperEKF
    from sideslip.estimators.paper_ekf import availability
    from sideslip.physics.kinematics import speed_from_rear_wheels

    ekf = PaperEKF("punto")
    vx = speed_from_rear_wheels(rec["omega_rl"], rec["omega_rr"], ekf.vehicle.tires.wheel_radius)
    u = ekf.inputs(rec["steer"], rec["ax"], rec["ay"])
    z = ekf.measurements(rec["yaw_rate"], vx, rec["ax"], rec["ay"])
    return ekf, np.array(rec.t), u, z, availability(rec)


def best_of(fn: Any, repeat: int) -> tuple[float, float]:
    """(best CPU time, wall time of that run) [s]."""
    best_cpu, best_wall = float("inf"), float("inf")
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        c, w = time.process_time() - c0, time.perf_counter() - w0
        if c < best_cpu:
            best_cpu, best_wall = c, w
    return best_cpu, best_wall


# --- EKF steps/s -----------------------------------------------------------------------------

def bench_compiled(ekf, t, u, z, avail) -> tuple[float, float]:
    """Steps/s of the EKF's compiled loop alone (:mod:`sideslip.estimators.ekf_sample`)."""
    from sideslip.estimators import ekf_sample as es

    inp = es.EkfInputs(*(np.ascontiguousarray(a) for a in (t, u, z, avail)))
    out, work = es.EkfOutputs.empty(t.size, False), es.EkfWork.empty()

    def run(n: int) -> None:
        es.ekf_loop(n, es.EkfMode.before_start(), es.FilterState.zeros(), inp, ekf.params, work,
                    out)

    run(200)
    cpu, wall = best_of(lambda: run(t.size), 3)
    return (t.size - 1) / cpu, (t.size - 1) / wall


def bench_numpy(ekf, t, u, z, avail, n: int) -> tuple[float, float]:
    """Steps/s of the numpy reference the tests compare the kernels with
    (``tests/naive_ekf.py``)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from naive_ekf import NaiveEKF
    from sideslip.estimators.ekf_sample import EkfOutputs

    ref = NaiveEKF(ekf.vehicle, ekf.noise, ekf.config)
    out = EkfOutputs.empty(n, False)
    cpu, wall = best_of(lambda: ref.run_arrays(t[:n], u[:n], z[:n], avail[:n], out), 2)
    return (n - 1) / cpu, (n - 1) / wall


def bench_filterpy(ekf, t, u, z, n: int) -> tuple[float, float] | str:
    try:
        from filterpy.kalman import ExtendedKalmanFilter
    except ImportError:
        return "skipped: filterpy not installed (pip install filterpy; benchmark-only)"
    from sideslip.estimators.ekf_transition import measurement, transition
    from sideslip.estimators.state import Output

    model = ekf.model
    dt = float(t[1] - t[0])
    nsub = ekf.substeps(dt)

    class SameModelEKF(ExtendedKalmanFilter):  # type: ignore[misc]
        """filterpy's EKF with sideslip's transition: predict_x sets x and F = A."""

        def predict_x(self, u: np.ndarray = 0) -> None:  # type: ignore[override]
            self.x, self.F = transition(self.x, u, dt, model, nsub)

    def hx(x: np.ndarray, uk: np.ndarray) -> np.ndarray:
        return measurement(x, uk, model)[0]

    def hjac(x: np.ndarray, uk: np.ndarray) -> np.ndarray:
        return measurement(x, uk, model)[1]

    k0 = int(np.argmax(z[:, Output.VX] > 4.0))
    start = ekf.initial_state(u[k0], z[k0])

    def run() -> None:
        f = SameModelEKF(dim_x=8, dim_z=4)
        f.x = start.x.copy()
        f.P = start.P.copy()
        f.R = ekf.measurement_cov
        for k in range(k0 + 1, k0 + n):
            f.Q = ekf.process_cov(u[k], dt)
            f.predict(u=u[k])
            f.update(z[k], hjac, hx, args=(u[k],), hx_args=(u[k],))

    cpu, wall = best_of(run, 2)
    return (n - 1) / cpu, (n - 1) / wall


def bench_sigma_point(method: str, backend: str, seconds: float = 20.0) -> tuple[float, float]:
    """Steps/s of a sigma-point filter (``ukf``: 8 states; ``robust``: 14 states with the pose)
    through its public ``run_*`` with ``backend`` on the first ``seconds`` of a simulated
    slalom (the whole call: channels, pose track, the loop, the Estimates)."""
    import sideslip
    from sideslip.estimators.robust_filter import run_robust, run_ukf

    rec = sideslip.simulate("slalom", "punto", seed=0).without_truth()
    rec = rec.slice(rec.t[0], rec.t[0] + seconds)
    run = run_ukf if method == "ukf" else run_robust
    run(rec, "punto", backend=backend)  # warm: imports, caches, the JIT cache
    cpu, wall = best_of(lambda: run(rec, "punto", backend=backend),
                        5 if backend == "numba" else 2)
    return (len(rec) - 1) / cpu, (len(rec) - 1) / wall


def bench_sigma_point_numpy(method: str, seconds: float = 20.0) -> tuple[float, float]:
    """Steps/s of the numpy reference of the tests (``tests/naive_robust.py``, one ``step``
    per sample) over the slalom of :func:`bench_sigma_point`: one filter's pass (the bank's
    adaptive filter for ``robust``), without the Estimates."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import sideslip
    from naive_robust import NaiveRobust
    from sideslip.estimators.robust_config import RobustConfig
    from sideslip.estimators.robust_filter import RobustFilter
    from sideslip.estimators.ukf_carry import UkfOutputs

    rec = sideslip.simulate("slalom", "punto", seed=0).without_truth()
    rec = rec.slice(rec.t[0], rec.t[0] + seconds)
    cfg = RobustConfig.ukf() if method == "ukf" else RobustConfig()
    f = RobustFilter("punto", config=cfg).for_recording(rec)
    inp = f.loop_inputs(rec)
    naive = NaiveRobust(f)

    def run() -> None:
        out = UkfOutputs.empty(inp.t.size, f.layout.n)
        naive.run(inp.t, inp.u, inp.z, inp.track, out, avail=inp.avail)

    cpu, wall = best_of(run, 2)
    return (len(rec) - 1) / cpu, (len(rec) - 1) / wall


def bench_robust_loop(rec) -> tuple[float, float]:
    """Steps/s of the compiled robust loop alone (no channel preparation, no Estimates) over
    the long log, with the pose: the figure of a 1-hour log."""
    from sideslip.estimators.gnss import pose_track
    from sideslip.estimators.robust_filter import RobustFilter
    from sideslip.estimators.ukf_carry import ukf_inputs
    from sideslip.estimators.ukf_sample import filter_arrays
    from sideslip.physics.kinematics import speed_from_rear_wheels

    f = RobustFilter("punto")
    f.set_rate(100.0)
    vx = speed_from_rear_wheels(rec["omega_rl"], rec["omega_rr"], f.vehicle.tires.wheel_radius)
    u = f.inputs(rec["steer"], rec["ax"], rec["ay"])
    z = f.measurements(rec["yaw_rate"], vx, rec["ax"], rec["ay"])
    track = pose_track(rec)
    n = min(len(rec), 60_000)
    t = np.array(rec.t[:n])
    inputs = ukf_inputs(t, u[:n], z[:n], _head(track, n), np.ones((n, 4), dtype=bool))
    prm = f.parameters()
    cpu, wall = best_of(lambda: filter_arrays(prm, inputs), 2)
    return (n - 1) / cpu, (n - 1) / wall


def _head(track, n: int):
    from sideslip.estimators.gnss import PoseTrack

    return PoseTrack(heading=track.heading[:n], pos_x=track.pos_x[:n], pos_y=track.pos_y[:n],
                     position_fresh=track.position_fresh[:n],
                     heading_fresh=track.heading_fresh[:n])


# --- end to end ------------------------------------------------------------------------------

def run_cli(args: list[str]) -> tuple[float, float]:
    """Wall time [s] and peak RSS [bytes] of one ``sideslip`` subprocess."""
    exe = [sys.executable, "-m", "sideslip.cli", *args]
    if shutil.which("time") and Path("/usr/bin/time").exists():
        w0 = time.perf_counter()
        res = subprocess.run(["/usr/bin/time", "-v", *exe], capture_output=True, text=True)
        wall = time.perf_counter() - w0
        if res.returncode != 0:
            raise RuntimeError(res.stderr[-2000:])
        rss_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", res.stderr)[1])
        return wall, rss_kb * 1024.0
    wrapper = ("import resource, subprocess, sys, time; w = time.perf_counter(); "
               "r = subprocess.run(sys.argv[1:]); w = time.perf_counter() - w; "
               "print(w, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); "
               "sys.exit(r.returncode)")
    res = subprocess.run([sys.executable, "-c", wrapper, *exe], capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(res.stderr[-2000:])
    wall, rss = res.stdout.strip().splitlines()[-1].split()
    return float(wall), float(rss) * 1024.0


def bench_end_to_end(rec, folder: Path) -> list[tuple[str, float, float, float]]:
    """``sideslip estimate --method ekf`` on the log as Parquet and CSV, and the default method
    (``robust``) on the Parquet file: (label, wall [s], peak RSS [bytes], time to write the
    input [s])."""
    from sideslip.io.tables import write_recording

    rows = []
    for kind, method in (("parquet", "ekf"), ("csv", "ekf"), ("parquet", "robust")):
        src = folder / f"hour.{kind}"
        w0 = time.perf_counter()
        if not src.exists():
            write_recording(rec, src)
        written = time.perf_counter() - w0
        out = folder / f"estimates-{method}.{kind}"
        args = ["estimate", str(src), "--vehicle", "punto", "--method", method, "--out",
                str(out)]
        run_cli(args)  # cold: fills the JIT cache and the page cache
        wall, rss = min(run_cli(args) for _ in range(2))
        rows.append((f"{kind}, {method}", wall, rss, written))
    return rows


def bench_cli_startup() -> float:
    best = float("inf")
    for _ in range(3):
        w0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "sideslip.cli", "--help"], capture_output=True,
                       check=True)
        best = min(best, time.perf_counter() - w0)
    return best


# --- simulator -------------------------------------------------------------------------------

def bench_simulator() -> tuple[float, float, float]:
    """(real-time factor, integration rate [Hz], first-call seconds) on a 40 s circle."""
    import sideslip

    w0 = time.perf_counter()
    rec = sideslip.simulate("circle", "punto", seed=0, rate=100.0)
    first = time.perf_counter() - w0
    cpu, wall = best_of(lambda: sideslip.simulate("circle", "punto", seed=0, rate=100.0), 3)
    return rec.duration / cpu, float(rec.metadata["integration_rate"]), first


# --- main ------------------------------------------------------------------------------------

def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=1.0, help="length of the log [h]")
    parser.add_argument("--keep", type=Path, default=None, help="keep the files in this folder")
    args = parser.parse_args()

    print("machine")
    for key, value in machine().items():
        print(f"  {key:<28} {value}")

    w0 = time.perf_counter()
    rec = long_recording(args.hours)
    n = len(rec)
    print(f"\nlog: {n} samples ({n / 100 / 3600:.2f} h at 100 Hz, {len(rec.names)} channels), "
          f"built in {time.perf_counter() - w0:.1f} s")

    ekf, t, u, z, avail = filter_inputs(rec)
    comp_cpu, comp_wall = bench_compiled(ekf, t, u, z, avail)
    np_cpu, np_wall = bench_numpy(ekf, t, u, z, avail, 3000)
    fp = bench_filterpy(ekf, t, u, z, 3000)
    print("\nEKF steps/s, single-threaded, 100 Hz (CPU time; wall time in brackets)")
    print(f"  sideslip compiled (numba)   {comp_cpu:12,.0f}  ({comp_wall:,.0f})")
    print(f"  sideslip numpy reference    {np_cpu:12,.0f}  ({np_wall:,.0f})")
    if isinstance(fp, str):
        print(f"  filterpy EKF, same model    {fp}")
    else:
        print(f"  filterpy EKF, same model    {fp[0]:12,.0f}  ({fp[1]:,.0f})")
        print(f"  compiled / filterpy         {comp_cpu / fp[0]:12.0f}x   (floor 100x)")
    print(f"  compiled / numpy            {comp_cpu / np_cpu:12.0f}x")
    print(f"  compiled floor 1.5 M/s      {'met' if comp_cpu >= 1.5e6 else 'NOT met'}")
    print("sigma-point filters, steps/s through run_ukf / run_robust (CPU time; wall time in "
          "brackets)")
    for method in ("ukf", "robust"):
        cpu, wall = bench_sigma_point_numpy(method)
        fast_cpu, fast_wall = bench_sigma_point(method, "numba")
        print(f"  {method:<8} numpy    {cpu:12,.0f}  ({wall:,.0f})   (tests/naive_robust.py, "
              f"one filter)   compiled EKF / {method} "
              f"{comp_cpu / cpu:,.0f}x")
        print(f"  {method:<8} compiled {fast_cpu:12,.0f}  ({fast_wall:,.0f})   compiled / numpy "
              f"{fast_cpu / cpu:,.0f}x")
    loop_cpu, loop_wall = bench_robust_loop(rec)
    print(f"  robust compiled loop alone, 100 Hz with pose {loop_cpu:12,.0f}  ({loop_wall:,.0f})"
          f"   1 h at 100 Hz: {360_000 / loop_cpu:.1f} s")

    folder = args.keep or Path(tempfile.mkdtemp(prefix="sideslip-bench-"))
    folder.mkdir(parents=True, exist_ok=True)
    try:
        print(f"\nsideslip --help: {bench_cli_startup():.2f} s")
        print(f"sideslip estimate, {n} samples, warm (wall time incl. start-up, read, write)")
        for label, wall, rss, written in bench_end_to_end(rec, folder):
            size = (folder / f"hour.{label.split(',')[0]}").stat().st_size / 1e6
            floor = ""
            if label == "parquet, ekf":
                floor = (f"   floors 3 s, 1 kB: {'met' if wall <= 3.0 else 'NOT met'}, "
                         f"{'met' if rss / n <= 1000.0 else 'NOT met'}")
            print(f"  {label:<16} {wall:6.2f} s   peak RSS {rss / 1e6:6.0f} MB = "
                  f"{rss / n:5.0f} B/sample   (input {size:.0f} MB, written in {written:.1f} s)"
                  f"{floor}")
    finally:
        if args.keep is None:
            shutil.rmtree(folder, ignore_errors=True)

    rtf, rate, first = bench_simulator()
    print(f"\ntruth simulator: {rtf:,.0f}x real time at its {rate:.0f} Hz integration rate "
          f"(CPU time; first call incl. JIT/cache load {first:.2f} s)  (floor 50x)")


if __name__ == "__main__":
    main()
