"""`sideslip identify` measured: recovery on the own simulator, and the real log's held-out part.

Run:  python bench/identify.py [--seeds 2] [--fit-seconds 100] [--skip-real] [--skip-sim]
                               [--speed]

1. Own simulator (every built-in maneuver x the three presets x ``--seeds`` seeds): identify
   from a start file with the front cornering stiffness +30 % and the rear -30 %, and print each
   fitted value over the file's (the truth's Magic Formula stiffness at the static load is the
   file's), whether it was determined, and the EKF's beta RMSE on another seed of the same cell
   (seed + 100) with the start file and with the identified one. A figure about the project's
   own simulator.
2. The real race car (``../shared/data``, the development log: ``bench/real.py``): identify on
   its first ``--fit-seconds`` and score every method on the rest with the given file and with
   the identified one. The rest is a part of the development log the fit did not see, not a
   held-out set (docs/accuracy.md, "Protocol").
3. ``--speed`` (alone): the issue's floor, identify on a 10-minute 100 Hz log in <= 30 s. The
   own simulator's slalom for 600 s (punto, seed 1), sensor channels only, from the start file
   above; the wall time of ``sideslip.identify`` with the load average, the filter runs it
   took, and the fitted values over the file's.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import real  # noqa: E402


def _off(vehicle: Any, front: float, rear: float) -> Any:
    t = vehicle.tires
    return dataclasses.replace(vehicle, tires=dataclasses.replace(
        t, cornering_stiffness_front=front * t.cornering_stiffness_front,
        cornering_stiffness_rear=rear * t.cornering_stiffness_rear))


def _rmse_deg(est: Any, truth: np.ndarray) -> float:
    v = est.valid
    return float(np.degrees(np.sqrt(np.mean((est["beta"][v] - truth[v]) ** 2))))


def simulator(seeds: int) -> None:
    import sideslip
    import sideslip.sim

    print("| maneuver | vehicle | seed | C_f / file | C_r / file | sigma / file | offset [deg] "
          "| fit [s] | beta RMSE start -> identified [deg] (seed + 100) |")
    print("|---|---|---|---|---|---|---|---|---|")
    ratios: list[tuple[float, float]] = []
    for maneuver in sideslip.sim.MANEUVERS:
        for name in ("punto", "sports", "suv"):
            file = sideslip.load_vehicle(name)
            start = _off(file, 1.3, 0.7)
            for seed in range(seeds):
                rec = sideslip.simulate(maneuver, vehicle=file, seed=seed)
                t0 = time.perf_counter()
                found = sideslip.identify(rec, start)
                took = time.perf_counter() - t0
                cells = []
                for key in ("cornering_stiffness_front", "cornering_stiffness_rear",
                            "relaxation_length"):
                    ref = getattr(file.tires, key)
                    mark = "" if found.determined[key] else " (not det.)"
                    cells.append(f"{found.values[key] / ref:.3f}{mark}")
                if found.determined["cornering_stiffness_front"] and \
                        found.determined["cornering_stiffness_rear"]:
                    ratios.append((found.values["cornering_stiffness_front"]
                                   / file.tires.cornering_stiffness_front,
                                   found.values["cornering_stiffness_rear"]
                                   / file.tires.cornering_stiffness_rear))
                other = sideslip.simulate(maneuver, vehicle=file, seed=seed + 100)
                truth = other["true_beta"]
                before = _rmse_deg(sideslip.estimate(other, vehicle=start, method="ekf"), truth)
                after = _rmse_deg(sideslip.estimate(other, vehicle=found.vehicle, method="ekf"),
                                  truth)
                offset = math.degrees(found.values["steer_offset"])
                print(f"| {maneuver} | {name} | {seed} | {' | '.join(cells)} | {offset:+.3f}"
                      f"{'' if found.determined['steer_offset'] else ' (not det.)'} | "
                      f"{took:.1f} | {before:.3f} -> {after:.3f} |", flush=True)
    if ratios:
        r = np.asarray(ratios)
        print(f"\nstiffness determined on {len(r)} runs: C_f / file {r[:, 0].min():.3f}-"
              f"{r[:, 0].max():.3f} (mean {r[:, 0].mean():.3f}), C_r / file "
              f"{r[:, 1].min():.3f}-{r[:, 1].max():.3f} (mean {r[:, 1].mean():.3f})")


def real_log(fit_seconds: float) -> None:
    import sideslip

    rec, file = real.load(real.DATA, "mbds_race_dev.csv", "mbds_race.toml")
    t0 = float(rec.t[0])
    fit = rec.slice(t0, t0 + fit_seconds)
    rest = rec.slice(t0 + fit_seconds, None)
    start = time.perf_counter()
    found = sideslip.identify(fit, file)
    took = time.perf_counter() - start
    print(f"\nreal log: identified on t = {t0:.0f}-{t0 + fit_seconds:.0f} s ({len(fit)} samples, "
          f"{took:.1f} s); scored on the remaining {len(rest)} samples")
    for key, value in found.values.items():
        shown = (f"{math.degrees(value):+.3f} deg +- {math.degrees(2 * found.std[key]):.3f}"
                 if key == "steer_offset" else
                 f"{value:.4g} +- {2 * found.std[key]:.2g} (file {getattr(file.tires, key):.4g})")
        print(f"  {key}: {shown}" + ("" if found.determined[key] else "  not determined"))
    truth = rest["true_beta"]
    print("\n| method | beta RMSE given file [deg] | identified file [deg] | inside +-2 sigma "
          "given / identified |")
    print("|---|---|---|---|")
    for method in sideslip.METHODS:
        row = []
        cover = []
        for vehicle in (file, found.vehicle):
            est = sideslip.estimate(rest, vehicle=vehicle, method=method)
            v = est.valid
            err = est["beta"][v] - truth[v]
            row.append(f"{np.degrees(np.sqrt(np.mean(err ** 2))):.3f}")
            cover.append(f"{100 * np.mean(np.abs(err) <= 2 * est['beta_std'][v]):.1f} %")
        print(f"| {method} | {row[0]} | {row[1]} | {cover[0]} / {cover[1]} |", flush=True)


def speed() -> None:
    import os

    import sideslip
    import sideslip.identification as identification

    file = sideslip.load_vehicle("punto")
    rec = sideslip.simulate("slalom", duration=600.0, seed=1).without_truth()
    runs = [0]
    cost = identification.innovation_cost

    def counted(*args: Any) -> Any:
        runs[0] += 1
        return cost(*args)

    identification.innovation_cost = counted  # type: ignore[assignment]
    before = os.getloadavg()[0]
    start = time.perf_counter()
    found = sideslip.identify(rec, _off(file, 1.3, 0.7))
    took = time.perf_counter() - start
    identification.innovation_cost = cost  # type: ignore[assignment]
    print(f"identify on {len(rec)} samples (600 s at 100 Hz, slalom, punto): {took:.1f} s "
          f"(floor 30 s), {runs[0]} filter runs, {1e3 * took / runs[0]:.0f} ms each; load "
          f"average {before:.2f} -> {os.getloadavg()[0]:.2f}")
    for key in ("cornering_stiffness_front", "cornering_stiffness_rear", "relaxation_length"):
        print(f"  {key} / file: {found.values[key] / getattr(file.tires, key):.3f}"
              + ("" if found.determined[key] else "  (not determined)"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--fit-seconds", type=float, default=100.0)
    ap.add_argument("--skip-real", action="store_true")
    ap.add_argument("--skip-sim", action="store_true")
    ap.add_argument("--speed", action="store_true", help="only the 10-minute speed figure")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    if args.speed:
        speed()
        return 0
    if not args.skip_sim:
        simulator(args.seeds)
    if not args.skip_real:
        real_log(args.fit_seconds)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
