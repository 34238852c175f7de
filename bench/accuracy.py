"""Accuracy benchmark: every built-in maneuver x N seeds, the EKF against the baselines.

Run:  python bench/accuracy.py [--seeds 10] [--vehicle punto] [--rate 100] [--method ekf]
      [--no-write]

Prints, per maneuver, the mean over seeds of beta RMSE and max |error| [deg], the fraction of
valid samples whose truth lies inside +-2 sigma, the mean NEES, the same method's smoother
(``smooth=True``, where it has one: beta RMSE and +-2 sigma coverage), and the beta figures of
every baseline (beta = 0, linear steady state from steer, from yaw rate, kinematic) scored by
the same code on the same samples. Writes the table into docs/accuracy.md between the markers.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

BASELINES = ("zero", "linear_steer", "linear_yaw_rate", "kinematic")
DOC = Path(__file__).resolve().parents[1] / "docs" / "accuracy.md"
BEGIN, END = "<!-- accuracy:begin -->", "<!-- accuracy:end -->"


def runs(seeds: int) -> list[tuple[str, int]]:
    """The grid's runs: every built-in maneuver x seeds 0 .. seeds - 1, in table order."""
    from sideslip.sim import MANEUVERS

    return [(m, s) for m in MANEUVERS for s in range(seeds)]


def estimate_run(maneuver: str, seed: int, vehicle: str, rate: float, method: str
                 ) -> tuple[Any, Any]:
    """(recording, estimates) of one run: the simulated maneuver and ``sideslip.estimate``."""
    import sideslip

    rec = sideslip.simulate(maneuver, vehicle=vehicle, seed=seed, rate=rate)
    return rec, sideslip.estimate(rec, vehicle=vehicle, method=method)


def one_run(args: tuple[str, int, str, float, str]) -> dict[str, float]:
    import sideslip
    from sideslip.methods import REGISTRY

    rec, est = estimate_run(*args)
    m = sideslip.evaluate(est, rec)
    smoothed = {"smooth_rmse": np.nan, "smooth_cover": np.nan}
    if REGISTRY[args[4]].smoothed:
        ms = sideslip.evaluate(sideslip.estimate(rec, vehicle=args[2], method=args[4],
                                                 smooth=True), rec)
        smoothed = {"smooth_rmse": ms["beta_rmse_deg"], "smooth_cover": ms["beta_coverage_2sigma"]}
    row = {"rmse": m["beta_rmse_deg"], "max": m["beta_max_deg"],
           "cover": m["beta_coverage_2sigma"], "nees": m.values.get("nees_mean", np.nan),
           "peak": m["beta_peak_true_deg"], "fy_front_pct": m.values.get("fy_front_rmse_pct_peak",
                                                                         np.nan)}
    for b in BASELINES:
        row[b] = m.baselines[b]["beta_rmse_deg"] if b in m.baselines else np.nan
    return {**row, **smoothed}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--vehicle", default="punto")
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--method", default="ekf", help="estimator (default: the paper's ekf)")
    parser.add_argument("--no-write", action="store_true", help="do not update docs/accuracy.md")
    args = parser.parse_args()

    grid = runs(args.seeds)
    maneuvers = list(dict.fromkeys(m for m, _ in grid))
    jobs = [(m, s, args.vehicle, args.rate, args.method) for m, s in grid]
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        rows = list(pool.map(one_run, jobs))
    wall = time.perf_counter() - start
    m = args.method
    head = (f"| maneuver | peak true β [deg] | {m} β RMSE [deg] | {m} max [deg] | ±2σ coverage "
            "| NEES (8 dof) | F_y front RMSE [% peak] | smoothed β RMSE [deg] | smoothed ±2σ | "
            + " | ".join(f"{b} RMSE [deg]" for b in BASELINES) + " | best? |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    floors_ok = True
    for k, man in enumerate(maneuvers):
        block = rows[k * args.seeds:(k + 1) * args.seeds]
        mean = {key: float(np.nanmean([r[key] for r in block])) for key in block[0]}
        best_baseline = min(mean[b] for b in BASELINES if np.isfinite(mean[b]))
        wins = mean["rmse"] < best_baseline
        floors_ok &= wins
        lines.append(f"| {man} | {mean['peak']:.2f} | {mean['rmse']:.3f} | {mean['max']:.3f} | "
                     f"{100 * mean['cover']:.1f} % | {mean['nees']:.1f} | "
                     f"{mean['fy_front_pct']:.1f} | {mean['smooth_rmse']:.3f} | "
                     f"{100 * mean['smooth_cover']:.1f} % | "
                     + " | ".join(f"{mean[b]:.3f}" for b in BASELINES)
                     + f" | {'yes' if wins else 'NO'} |")
    sine = rows[maneuvers.index("paper-sine") * args.seeds:][:args.seeds]
    sine_rmse = float(np.mean([r["rmse"] for r in sine]))
    sine_cover = float(np.mean([r["cover"] for r in sine]))
    summary = (f"{args.vehicle}, {args.seeds} seeds per maneuver, {args.rate:g} Hz, paper noise; "
               f"{len(jobs)} runs in {wall:.0f} s on {os.cpu_count()} cores. "
               f"Floors: paper-sine mean β RMSE {sine_rmse:.3f}° (floor 0.10°: "
               f"{'met' if sine_rmse <= 0.10 else 'NOT met'}), coverage "
               f"{100 * sine_cover:.1f} % (floor 90 %: "
               f"{'met' if sine_cover >= 0.90 else 'NOT met'}); {m} below every baseline on "
               f"every maneuver: {'yes' if floors_ok else 'NO'}.")
    table = "\n".join(lines)
    print(table)
    print()
    print(summary)
    if not args.no_write and args.method == "ekf" and DOC.exists():
        text = DOC.read_text()
        if BEGIN in text and END in text:
            pre, rest = text.split(BEGIN, 1)
            _, post = rest.split(END, 1)
            DOC.write_text(f"{pre}{BEGIN}\n{table}\n\n{summary}\n{END}{post}")
            print(f"updated {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
