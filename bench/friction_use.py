"""Friction use benchmark: how well mu_y = F_y / F_z is known per tire and per axle.

For every maneuver x vehicle x truth/file mismatch x seed, the truth simulator's run is
estimated with the nominal file, and mu_y of each tire (``mu_y_<w>``) and each axle
(``mu_y_front``, ``mu_y_rear``: axle F_y / axle F_z) is scored against the truth's on the
valid samples: RMSE, the truth's peak |mu_y|, and the fraction of samples whose truth lies
inside the estimate's +-2 sigma band (``mu_y_*_std``, sideslip.estimators.friction_use).

Run:  python bench/friction_use.py [--first-seed 0] [--seeds 10] [--jobs 2]
          [--methods ekf,robust] [--mismatches nominal,...]

Seeds 0-9 are the development set on which the band's terms were checked; report seeds 10-19
(``--first-seed 10``) as held out. The mismatches are those of bench/robustness.py.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from robustness import MISMATCHES, VEHICLES, truth_vehicle  # noqa: E402

WHEELS = ("fl", "fr", "rl", "rr")
AXLES = {"front": ("fl", "fr"), "rear": ("rl", "rr")}
PLACES = (*WHEELS, *AXLES)


def _truth_mu(rec, place: str) -> np.ndarray:
    pair = AXLES.get(place, (place,))
    fy = sum(np.asarray(rec[f"true_fy_{w}"]) for w in pair)
    fz = sum(np.asarray(rec[f"true_fz_{w}"]) for w in pair)
    return fy / fz


def one_run(job: tuple[str, str, str, int, tuple[str, ...]]) -> list[dict]:
    import sideslip
    from sideslip.params.loader import load_vehicle

    maneuver, vname, mismatch, seed, methods = job
    nominal = load_vehicle(vname)
    rec = sideslip.simulate(maneuver, vehicle=truth_vehicle(nominal, mismatch), seed=seed)
    rows = []
    for method in methods:
        est = sideslip.estimate(rec, vehicle=nominal, method=method)
        ok = est.valid
        for place in PLACES:
            err = (est[f"mu_y_{place}"] - _truth_mu(rec, place))[ok]
            std = est[f"mu_y_{place}_std"][ok]
            rows.append({"method": method, "place": place, "mismatch": mismatch,
                         "sq": float(np.sum(err**2)), "n": int(err.size),
                         "inside": int(np.sum(np.abs(err) <= 2.0 * std)),
                         "std": float(np.sum(std)),
                         "peak": float(np.max(np.abs(_truth_mu(rec, place))))})
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--methods", default="ekf,robust")
    parser.add_argument("--mismatches", default=",".join(MISMATCHES))
    args = parser.parse_args()

    from sideslip.sim import MANEUVERS

    methods = tuple(args.methods.split(","))
    mismatches = tuple(args.mismatches.split(","))
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    jobs = [(m, v, mm, s, methods) for m in MANEUVERS for v in VEHICLES for mm in mismatches
            for s in seeds]
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = [r for run in pool.map(one_run, jobs) for r in run]
    print(f"{len(jobs)} runs ({len(MANEUVERS)} maneuvers x {len(VEHICLES)} vehicles x "
          f"{len(mismatches)} mismatches x seeds {seeds.start}-{seeds.stop - 1}) in "
          f"{time.perf_counter() - start:.0f} s; mu_y over the valid samples\n")
    groups = [("all", mismatches), *((mm, (mm,)) for mm in mismatches)]
    for label, selected in groups:
        print(f"## {label}\n")
        print("| method | mu_y of | RMSE | mean std | +-2 sigma coverage |")
        print("|---|---|---|---|---|")
        for method in methods:
            for place in PLACES:
                sel = [r for r in rows if r["method"] == method and r["place"] == place
                       and r["mismatch"] in selected]
                n = sum(r["n"] for r in sel)
                rmse = np.sqrt(sum(r["sq"] for r in sel) / n)
                print(f"| {method} | {place} | {rmse:.3f} | {sum(r['std'] for r in sel) / n:.3f}"
                      f" | {100 * sum(r['inside'] for r in sel) / n:.1f} % |")
        print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
