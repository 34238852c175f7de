"""Behaviour equality: one method's beta over the accuracy and robustness grids, stored per run,
and the comparison of two such folders (a refactor must not move beta).

Run:  python bench/equality.py FOLDER [--method ekf] [--jobs 2] [--grids accuracy,robustness]
      python bench/equality.py FOLDER --compare REFERENCE [--skip-run]

Runs ``--method`` over every run of the two benchmark grids, with those scripts' own run lists
and run functions: ``bench/accuracy.py`` (every maneuver x seeds 0-9, punto, 100 Hz, through
``sideslip.estimate``) and ``bench/robustness.py`` (its campaign,
``bench/campaigns/robustness.toml``: every maneuver x 3 vehicles x 7 truth mismatches x seeds
0-4, the estimator given the nominal file, as :mod:`sideslip.scale.campaign` runs it), and
stores each run's ``beta``, ``beta_std`` [rad] and ``valid`` as one .npz under
``FOLDER/<grid>/``. A method the accuracy grid does not know (``robust-nognss``) runs on the
robustness grid only.

``--compare REFERENCE`` then prints, per grid, the largest |beta difference| and |beta_std
difference| [rad] over every run and sample, and the runs whose valid flags differ, and exits
with status 1 when a beta differs by more than ``--tol`` (1e-9 rad), a valid flag differs, or a
run is in one folder only. NaN equals NaN. Build the reference before a change, compare after.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import accuracy  # noqa: E402
import robustness  # noqa: E402

GRIDS = ("accuracy", "robustness")


def _slug(parts: tuple[Any, ...]) -> str:
    return "__".join("".join(c if c.isalnum() or c in ".-" else "_" for c in str(p))
                     for p in parts)


def _save(path: Path, est: Any) -> None:
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp.npz")
    np.savez_compressed(tmp, beta=np.asarray(est["beta"], dtype=np.float64),
                        beta_std=np.asarray(est["beta_std"], dtype=np.float64),
                        valid=np.asarray(est.valid, dtype=bool))
    os.replace(tmp, path)


@functools.cache
def _robustness_plan() -> Any:
    from sideslip.scale.campaign import load_campaign

    return load_campaign(robustness.CONFIGS["default"])


def accuracy_job(job: tuple[Path, str, int, str]) -> str:
    """One run of the accuracy grid (punto, 100 Hz: the script's defaults) into its file."""
    folder, maneuver, seed, method = job
    _, est = accuracy.estimate_run(maneuver, seed, "punto", 100.0, method)
    _save(folder / f"{_slug((maneuver, f's{seed}'))}.npz", est)
    return maneuver


def robustness_job(job: tuple[Path, Any, str]) -> str:
    """One run of the robustness grid into its file (a diverged truth: no file)."""
    from sideslip.errors import SideslipError
    from sideslip.scale.campaign import MethodRun, estimate_with, simulate_run

    folder, run, method = job
    maneuver, vehicle, truth, _, seed = run
    try:
        rec, nominal, _ = simulate_run(run)
    except SideslipError as exc:  # the campaign records these as results, so do we
        return f"{run[:2]} {truth.name} s{seed}: simulation failed: {exc}"
    known = {m.name: m for m in _robustness_plan().methods}
    est = estimate_with(rec, nominal, known.get(method, MethodRun(method, method)))
    _save(folder / f"{_slug((maneuver, vehicle, truth.name, f's{seed}'))}.npz", est)
    return ""


def run_grids(folder: Path, method: str, grids: tuple[str, ...], jobs: int) -> None:
    """Compute and store every run of ``grids`` with ``method``."""
    from sideslip.methods import METHODS

    work: list[tuple[Any, list[Any]]] = []
    if "accuracy" in grids:
        if method in METHODS:
            out = folder / "accuracy"
            out.mkdir(parents=True, exist_ok=True)
            work.append((accuracy_job, [(out, m, s, method) for m, s in accuracy.runs(10)]))
        else:
            print(f"accuracy grid: {method!r} is not a sideslip.estimate method, skipped")
    if "robustness" in grids:
        out = folder / "robustness"
        out.mkdir(parents=True, exist_ok=True)
        work.append((robustness_job, [(out, r, method) for r in _robustness_plan().runs()]))
    os.environ.setdefault("SIDESLIP_BANK_THREADS", "0")  # the runs fill the CPUs already
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for fn, items in work:
            t0 = time.perf_counter()
            notes = [n for n in pool.map(fn, items, chunksize=4) if n and fn is robustness_job]
            for note in notes:
                print(note)
            print(f"{fn.__name__.split('_')[0]}: {len(items)} runs in "
                  f"{time.perf_counter() - t0:.0f} s -> {items[0][0]}", flush=True)


def _load(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as f:
        return {k: f[k] for k in f.files}


def _largest(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| with NaN == NaN (inf where only one is NaN or the shapes differ)."""
    if a.shape != b.shape:
        return float("inf")
    both_nan = np.isnan(a) & np.isnan(b)
    diff = np.where(both_nan, 0.0, np.abs(a - b))
    return float(np.nan_to_num(diff, nan=np.inf).max(initial=0.0))


def compare(folder: Path, reference: Path, tol: float) -> bool:
    """Print the per-grid differences of ``folder`` against ``reference``; True if equal."""
    ok = True
    for grid in GRIDS:
        mine, ref = folder / grid, reference / grid
        names = {p.name for p in mine.glob("*.npz")} if mine.is_dir() else set()
        ref_names = {p.name for p in ref.glob("*.npz")} if ref.is_dir() else set()
        if not names and not ref_names:
            continue
        only = sorted(names ^ ref_names)
        worst_beta, worst_std, worst_run = 0.0, 0.0, "-"
        valid_diff: list[str] = []
        for name in sorted(names & ref_names):
            a, b = _load(mine / name), _load(ref / name)
            d = _largest(a["beta"], b["beta"])
            if d > worst_beta or worst_run == "-":
                worst_beta, worst_run = d, name
            worst_std = max(worst_std, _largest(a["beta_std"], b["beta_std"]))
            if a["valid"].shape != b["valid"].shape or np.any(a["valid"] != b["valid"]):
                valid_diff.append(name)
        equal = worst_beta <= tol and not valid_diff and not only
        ok &= equal
        print(f"{grid}: {len(names & ref_names)} runs compared; largest |beta difference| "
              f"{worst_beta:.3e} rad ({worst_run}), largest |beta_std difference| "
              f"{worst_std:.3e} rad; valid flags differ on {len(valid_diff)} runs; "
              f"{len(only)} runs in one folder only: {'EQUAL' if equal else 'DIFFERENT'} "
              f"(tolerance {tol:g} rad)")
        for name in valid_diff[:10] + only[:10]:
            print(f"  {name}")
    return ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path, help="where the runs' .npz files go")
    ap.add_argument("--method", default="ekf",
                    choices=tuple(m.name for m in _robustness_plan().methods))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--grids", default=",".join(GRIDS), help="comma list of accuracy, robustness")
    ap.add_argument("--compare", type=Path, help="a reference folder to compare with")
    ap.add_argument("--skip-run", action="store_true", help="only compare the folders")
    ap.add_argument("--tol", type=float, default=1e-9, help="largest beta difference [rad]")
    args = ap.parse_args(argv)
    grids = tuple(g.strip() for g in args.grids.split(","))
    if not set(grids) <= set(GRIDS):
        raise SystemExit(f"--grids: choose from {', '.join(GRIDS)}")
    if not args.skip_run:
        run_grids(args.folder, args.method, grids, args.jobs)
    if args.compare is not None:
        return 0 if compare(args.folder, args.compare, args.tol) else 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
