"""Smoother benchmark: a method's smoother against its causal filter and the kinematic beta.

Run:  python bench/smooth.py [--method ekf|ukf|robust] [--seeds 10] [--jobs 2] [--hours 1.0]
          [--skip-speed] [--skip-own] [--skip-chunks] [--skip-grid] [--skip-real] [--keep DIR]
          [--data DIR]

``--method`` (default ``ekf``): the EKF's RTS smoother or the UKF's unscented RTS smoother
(docs/smoother.md); the sections below run that method.

* Accuracy on the own simulator (``sideslip.simulate``): every built-in maneuver x the
  vehicles punto, suv, sports x seeds 0 .. seeds - 1 (the development seeds 0-9 by default),
  the estimator given the true vehicle. Per cell, the mean over seeds of the beta RMSE [deg] of
  ``sideslip.estimate(method=...)`` (causal), of the same with ``smooth=True`` and of the
  kinematic beta (pose baseline), and of the smoothed +-2 sigma coverage, all scored by
  ``sideslip.evaluate`` on the same samples; then how many cells meet the floors of issue 19
  (smoothed below causal, below kinematic, coverage in [85, 99] %).
* The real development log (``../shared/data/mbds_race_dev.csv`` with ``mbds_race.toml``, read
  and scored as bench/real.py does, on the samples both runs call valid): causal and smoothed
  beta RMSE, max, bias, coverage, NEES; floor smoothed RMSE <= 0.30 deg. A development
  figure: nothing is tuned on it.
* Chunks: on every built-in maneuver (punto, seed 0), the largest difference between the
  chunked smoother (chunks of 256 samples) and one backward pass over the whole log, in beta
  [deg] and relative beta_std, for lags of 0, 100, 200 and the default 500 samples.
* The filter's own model: truth drawn from the EKF's process model with its own Q and R
  (:func:`own_model_run`, also tests/test_smoother.py's; the UKF on the same model, Q and R:
  :func:`own_model_ukf_run`, tests/test_ukf_smoother.py's), per state the RMSE and mean std
  of the filter and the smoother, their +-2 sigma coverage and NEES (8 dof): where the future
  samples help when the model is right. Both methods, whatever ``--method``.
* Speed and memory: ``sideslip estimate --method M`` with and without ``--smooth`` as a
  subprocess on a ``--hours`` long 100 Hz Parquet log (bench/throughput.py's concatenated
  maneuvers): warm wall time (best of two after a cold run), their ratio (floor <= 3x) and the
  peak RSS per sample (floor <= 1 kB).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import real  # noqa: E402
from throughput import long_recording, run_cli  # noqa: E402

VEHICLES = ("punto", "suv", "sports")
#: Floors of issue 19: coverage band of the smoothed +-2 sigma, real-log RMSE [deg], time
#: ratio, memory per sample [bytes].
COVERAGE = (0.85, 0.99)
REAL_RMSE_DEG = 0.30
TIME_RATIO = 3.0
BYTES_PER_SAMPLE = 1024.0


def score_run(job: tuple[str, str, int, str]) -> dict[str, float]:
    """Causal and smoothed ``method`` and the kinematic beta on one simulated run."""
    import sideslip

    maneuver, vehicle, seed, method = job
    rec = sideslip.simulate(maneuver, vehicle=vehicle, seed=seed)
    row: dict[str, float] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, smooth in (("causal", False), ("smoothed", True)):
            est = sideslip.estimate(rec, vehicle=vehicle, method=method, smooth=smooth)
            m = sideslip.evaluate(est, rec, vehicle)
            row[name] = m["beta_rmse_deg"]
            row[f"{name}_cover"] = m["beta_coverage_2sigma"]
            row["kinematic"] = m.baselines.get("kinematic", {}).get("beta_rmse_deg", np.nan)
    return row


def grid(seeds: int, jobs: int, method: str) -> None:
    from sideslip.sim import MANEUVERS

    cells = [(m, v) for m in MANEUVERS for v in VEHICLES]
    work = [(m, v, s, method) for m, v in cells for s in range(seeds)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        rows = list(pool.map(score_run, work))
    print(f"\n## Own simulator, method {method}, seeds 0-{seeds - 1}, true vehicle "
          f"({len(work)} runs, {time.perf_counter() - t0:.0f} s)\n")
    print(f"| maneuver | vehicle | causal {method} β RMSE [deg] | smoothed [deg] | kinematic [deg] "
          "| causal ±2σ | smoothed ±2σ | smoothed < causal | < kinematic |")
    print("|---|---|---|---|---|---|---|---|---|")
    better = beats_kin = covered = 0
    for i, (m, v) in enumerate(cells):
        part = rows[i * seeds:(i + 1) * seeds]
        mean = {k: float(np.mean([r[k] for r in part])) for k in part[0]}
        ok_c = mean["smoothed"] < mean["causal"]
        ok_k = mean["smoothed"] < mean["kinematic"]
        ok_v = COVERAGE[0] <= mean["smoothed_cover"] <= COVERAGE[1]
        better, beats_kin, covered = better + ok_c, beats_kin + ok_k, covered + ok_v
        print(f"| {m} | {v} | {mean['causal']:.4f} | {mean['smoothed']:.4f} | "
              f"{mean['kinematic']:.4f} | {100 * mean['causal_cover']:.1f} % | "
              f"{100 * mean['smoothed_cover']:.1f} % | {'yes' if ok_c else 'no'} | "
              f"{'yes' if ok_k else 'no'} |")
    n = len(cells)
    print(f"\nfloors: smoothed below causal on {better}/{n} cells (floor: all), below the "
          f"kinematic beta on {beats_kin}/{n} (floor: all), coverage in "
          f"[{100 * COVERAGE[0]:.0f}, {100 * COVERAGE[1]:.0f}] % on {covered}/{n} "
          f"(floor: >= 90 %)")


def real_log(data: Path, method: str) -> None:
    import sideslip

    rec, vehicle = real.load(data, "mbds_race_dev.csv", "mbds_race.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        runs = {name: sideslip.estimate(rec, vehicle=vehicle, method=method, smooth=smooth)
                for name, smooth in ((f"causal {method}", False), (f"smoothed {method}", True))}
    common = np.logical_and.reduce([e.valid for e in runs.values()])
    truth = np.asarray(rec["true_beta"])
    print(f"\n## Real development log: mbds_race_dev.csv, {len(rec)} samples, "
          f"{int(common.sum())} valid in both\n")
    print("| beta from | RMSE [deg] | max [deg] | mean error [deg] | inside ±2σ | NEES |")
    print("|---|---|---|---|---|---|")
    for name, est in runs.items():
        s = real.scores((np.asarray(est["beta"]) - truth)[common],
                        np.asarray(est["beta_std"])[common])
        print(f"| {name} | {s['rmse_deg']:.3f} | {s['max_deg']:.2f} | {s['bias_deg']:+.3f} | "
              f"{100 * s['coverage_2sigma']:.1f} % | {s['nees']:.1f} |")
        if name.startswith("smoothed"):
            met = "met" if s["rmse_deg"] <= REAL_RMSE_DEG else "NOT met"
            print(f"\nfloor smoothed RMSE <= {REAL_RMSE_DEG} deg: {met}")


def speed(hours: float, keep: Path | None, method: str) -> None:
    from sideslip.io.tables import write_recording

    rec = long_recording(hours)
    n = len(rec)
    with tempfile.TemporaryDirectory() as tmp:
        folder = keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        src = folder / "hour.parquet"
        if not src.exists():
            write_recording(rec, src)
        del rec
        walls, rss = {}, {}
        for name, extra in (("causal", []), ("smoothed", ["--smooth"])):
            args = ["estimate", str(src), "--vehicle", "punto", "--method", method, "--quiet",
                    "--out", str(folder / f"estimates-{name}.parquet"), *extra]
            run_cli(args)  # cold: the JIT cache and the page cache
            walls[name], rss[name] = min(run_cli(args) for _ in range(2))
    print(f"\n## Speed and memory: sideslip estimate --method {method}, {hours:g} h of 100 Hz "
          f"({n} samples, Parquet in and out, warm, best of 2)\n")
    print("| run | wall [s] | peak RSS [MB] | per sample [kB] |")
    print("|---|---|---|---|")
    for name in walls:
        print(f"| {name} | {walls[name]:.2f} | {rss[name] / 1e6:.0f} | "
              f"{rss[name] / n / 1e3:.2f} |")
    ratio = walls["smoothed"] / walls["causal"]
    print(f"\nsmoothed / causal: {ratio:.2f}x (floor <= {TIME_RATIO:g}x: "
          f"{'met' if ratio <= TIME_RATIO else 'NOT met'}); memory "
          f"{rss['smoothed'] / n:.0f} B/sample (floor <= {BYTES_PER_SAMPLE:.0f}: "
          f"{'met' if rss['smoothed'] / n <= BYTES_PER_SAMPLE else 'NOT met'})")


def chunks(method: str) -> None:
    import importlib

    import sideslip
    from sideslip.estimates import Estimates
    from sideslip.estimators.smoother_chunks import SMOOTHER_LAG
    from sideslip.methods import REGISTRY
    from sideslip.sim import MANEUVERS

    where = REGISTRY[method].smoothed
    assert where is not None, f"method {method} has no smoother"
    module, name = where.rsplit(".", 1)
    pieces = getattr(importlib.import_module(module), name)  # (rec, vehicle, *, rows, lag)

    lags: tuple[int, ...] = (0, 100, 200, SMOOTHER_LAG)
    print(f"\n## Chunked (256 samples) against the whole-log smoother, method {method}: "
          "max |d beta| [deg] / max relative d beta_std\n")
    print("| maneuver | samples | " + " | ".join(f"lag {lag}" for lag in lags) + " |")
    print("|---" * (len(lags) + 2) + "|")
    for maneuver in MANEUVERS:
        rec = sideslip.simulate(maneuver, "punto", seed=0)
        whole = Estimates.concatenate(list(pieces(rec, "punto", rows=len(rec))))
        cells = []
        for lag in lags:
            part = Estimates.concatenate(list(pieces(rec, "punto", rows=256, lag=lag)))
            d_beta = np.degrees(np.abs(part["beta"] - whole["beta"]).max())
            d_std = (np.abs(part["beta_std"] - whole["beta_std"]) / whole["beta_std"]).max()
            cells.append(f"{d_beta:.1e} / {d_std:.1e}")
        print(f"| {maneuver} | {len(rec)} | " + " | ".join(cells) + " |")
    if method == "robust":
        bank_chunks()


def bank_chunks() -> None:
    """The bank's probabilities: chunked (256 samples, the states' lag 500) against the
    whole log for bank lags of 500 .. BANK_LAG samples."""
    import sideslip
    from sideslip.estimates import Estimates
    from sideslip.estimators.robust_filter import RobustFilter
    from sideslip.estimators.ukf_smoother import BANK_LAG, bank_smoothed_pieces
    from sideslip.sim import MANEUVERS

    lags = (500, 1000, 2000, BANK_LAG)
    print("\n## The bank's lag: chunked (256 samples) against the whole log, max |d beta| [deg] "
          "/ max relative d beta_std / max |d w|\n")
    print("| maneuver | samples | " + " | ".join(f"bank lag {lag}" for lag in lags) + " |")
    print("|---" * (len(lags) + 2) + "|")
    for maneuver in MANEUVERS:
        rec = sideslip.simulate(maneuver, "punto", seed=0)
        flt = RobustFilter("punto")
        whole = Estimates.concatenate(list(bank_smoothed_pieces(flt, rec, rows=len(rec))))
        cells = []
        for lag in lags:
            part = Estimates.concatenate(list(bank_smoothed_pieces(flt, rec, rows=256,
                                                                   bank_lag=lag)))
            d_beta = np.degrees(np.abs(part["beta"] - whole["beta"]).max())
            d_std = (np.abs(part["beta_std"] - whole["beta_std"]) / whole["beta_std"]).max()
            d_w = np.abs(part["adaptive_probability"] - whole["adaptive_probability"]).max()
            cells.append(f"{d_beta:.1e} / {d_std:.1e} / {d_w:.1e}")
        print(f"| {maneuver} | {len(rec)} | " + " | ".join(cells) + " |")


def own_model_data(seed: int) -> tuple[Any, Any, Any, Any, Any]:
    """Truth (n, 8) drawn from the EKF's own process model with its Q and R (a 0.5 Hz steer
    and lateral acceleration at 20 m/s, 15 s at 100 Hz; the Fx drift low so the truth stays
    near the maneuver) and its measurements: (the EKF, with the gate off, t, u, z, truth)."""
    from sideslip.estimators.ekf_params import EkfConfig
    from sideslip.estimators.ekf_transition import measurement, transition
    from sideslip.estimators.paper_ekf import PaperEKF

    ekf = PaperEKF("punto", config=EkfConfig(longitudinal_jerk=0.05, gate_sigma=0.0),
                   vx_source="vx")
    rng = np.random.default_rng(seed)
    n, dt = 1500, 0.01
    t = np.arange(n) * dt
    steer = 0.03 * np.sin(2 * np.pi * 0.5 * t)
    u = ekf.inputs(steer, np.zeros(n), 2.0 * np.sin(2 * np.pi * 0.5 * t - 0.3))
    x = np.array([0.0, 20.0, 0.0, 0.0, 0.0, 0.0, 0.0, 100.0])
    truth, z = np.empty((n, 8)), np.empty((n, 4))
    nsub = ekf.substeps(dt)
    for k in range(n):
        if k > 0:
            x, _ = transition(x, u[k], dt, ekf.model, nsub)
            x = x + rng.multivariate_normal(np.zeros(8), ekf.process_cov(u[k], dt))
        truth[k] = x
        y, _ = measurement(x, u[k], ekf.model)
        z[k] = y + rng.multivariate_normal(np.zeros(4), ekf.measurement_cov)
    return ekf, t, u, z, truth


def own_model_run(seed: int) -> tuple[Any, Any, Any, Any, int]:
    """The EKF run on :func:`own_model_data` and its smoother: (truth, the filter's
    EkfOutputs, x_k|N, P_k|N, failed steps)."""
    from sideslip.estimators.ekf_sample import EkfInputs
    from sideslip.estimators.ekf_smoother import filter_pass, smooth_outputs

    ekf, t, u, z, truth = own_model_data(seed)
    avail = np.ones((t.size, 4), dtype=bool)
    out = filter_pass(ekf.params)(EkfInputs(t, u, z, avail))
    xs, ps, failed = smooth_outputs(out, ekf.params, t, u, avail)
    return truth, out, xs, ps, failed


def own_model_ukf_run(seed: int) -> tuple[Any, Any, Any, Any, int]:
    """The UKF (``method="ukf"``, the same model, Q, R and gate as the EKF of
    :func:`own_model_data`) run on it and its unscented RTS smoother: (truth, the filter's
    UkfOutputs, x_k|N, P_k|N, failed steps)."""
    import dataclasses

    from sideslip.estimators.robust_config import RobustConfig
    from sideslip.estimators.robust_filter import RobustFilter
    from sideslip.estimators.robust_state import RobustInputs
    from sideslip.estimators.ukf_smoother import smooth_outputs

    ekf, t, u, z, truth = own_model_data(seed)
    cfg = dataclasses.replace(RobustConfig.ukf(), base=ekf.config)
    flt = RobustFilter("punto", config=cfg, vx_source="vx", with_pose=False)
    inputs = RobustInputs(t, u, u, z, None, np.ones((t.size, 4), dtype=bool))
    out = flt.output_pass(flt.log_rate(inputs), transitions=True)(inputs)
    xs, ps, failed = smooth_outputs(out)
    return truth, out, xs, ps, failed


def own_model(seed: int = 1) -> None:
    from sideslip.estimators.state import State

    for method, run in (("ekf", own_model_run), ("ukf", own_model_ukf_run)):
        truth, out, xs, ps, failed = run(seed)
        sl = slice(300, -10)  # after the filter settled
        print(f"\n## The filter's own model, method {method} (seed {seed}, samples 300 .. "
              f"n - 10; {failed} failed steps)\n")
        print("| state | filter RMSE | smoothed RMSE | filter mean std | smoothed mean std "
              "| filter ±2σ | smoothed ±2σ |")
        print("|---|---|---|---|---|---|---|")
        res = {}
        pf = out.covariance if method == "ekf" else out.p
        for name, xe, pe in (("filter", out.x, pf), ("smoothed", xs, ps)):
            err = xe[sl] - truth[sl]
            std = np.sqrt(np.einsum("nii->ni", pe[sl]))
            nees = float(np.einsum("ni,nij,nj->n", err, np.linalg.inv(pe[sl]), err).mean())
            res[name] = (np.sqrt((err**2).mean(0)), std.mean(0),
                         (np.abs(err) <= 2.0 * std).mean(0), nees)
        for i, state in enumerate(State):
            f, s = res["filter"], res["smoothed"]
            print(f"| {state.name.lower()} | {f[0][i]:.4g} | {s[0][i]:.4g} | {f[1][i]:.4g} | "
                  f"{s[1][i]:.4g} | {100 * f[2][i]:.1f} % | {100 * s[2][i]:.1f} % |")
        print(f"\nNEES (8 dof): filter {res['filter'][3]:.2f}, smoothed "
              f"{res['smoothed'][3]:.2f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", choices=("ekf", "ukf", "robust"), default="ekf")
    parser.add_argument("--seeds", type=int, default=10, help="simulator seeds 0 .. N - 1")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--hours", type=float, default=1.0, help="length of the speed log")
    parser.add_argument("--skip-grid", action="store_true")
    parser.add_argument("--skip-real", action="store_true")
    parser.add_argument("--skip-speed", action="store_true")
    parser.add_argument("--skip-chunks", action="store_true")
    parser.add_argument("--skip-own", action="store_true")
    parser.add_argument("--keep", type=Path, default=None, help="keep the speed log here")
    parser.add_argument("--data", type=Path, default=real.DATA,
                        help="folder of the real data (as bench/real.py)")
    args = parser.parse_args()
    import platform

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if not args.skip_speed:
        speed(args.hours, args.keep, args.method)
    if not args.skip_own:
        own_model()
    if not args.skip_chunks:
        chunks(args.method)
    if not args.skip_real:
        real_log(args.data, args.method)
    if not args.skip_grid:
        grid(args.seeds, args.jobs, args.method)
    return 0


if __name__ == "__main__":
    sys.exit(main())
