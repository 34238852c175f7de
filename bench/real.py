"""Real-car benchmark: every method and baseline on a real log with an independent beta truth.

Run:  python bench/real.py [--data DIR] [--log mbds_race_dev.csv] [--vehicle mbds_race.toml]
          [--figure FILE] [--json FILE] [--offsets online|off]

The log is the development half of a real race (``../shared/data/README.md``: Stanford Revs via
MBDS/sideslip-angle-vehicle-estimation, beta from an onboard INS, no wheel speeds, no pose),
estimated with the vehicle file a user would write for it (mass and geometry known, tire
values guessed). It is a **development set**: what this script prints may guide a choice, and a
figure from it is reported as a development figure, never as a held-out one (docs/accuracy.md,
"Protocol"). Nothing here is tuned to the log: every method runs with its defaults, and the
estimator is given no noise figure (it takes the method's own defaults, as for any user log).

For each method (``sideslip.METHODS``), each method's smoother where it has one
(``smooth=True``: "ekf smoothed"), and each baseline (beta = 0, the linear steady state from
steer and from yaw rate) it prints, on one common sample set (where every method is valid):
beta RMSE, max |error|, mean error, and for the methods the fraction of samples whose truth lies
inside beta +- 2 beta_std and the mean NEES (beta error^2 / beta_std^2); then the beta RMSE by
band of measured speed and of |a_y|, with the samples per band. It writes a figure of beta
estimated against the truth (default ``bench/out/real_beta.png``: the whole log, and the
default method's error with its +-2 sigma band) and optionally the scores as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("SIDESLIP_REAL_DATA", ROOT.parent / "shared" / "data"))
#: Bands of the measured speed [m/s] and of |a_y| [m/s^2] the RMSE is broken down by.
SPEED_BANDS = ((0.0, 25.0), (25.0, 35.0), (35.0, 45.0), (45.0, np.inf))
LATERAL_BANDS = ((0.0, 4.0), (4.0, 8.0), (8.0, 12.0), (12.0, np.inf))


def load(data: Path, log: str, vehicle: str) -> tuple[Any, Any]:
    """The recording and the vehicle file, with a clear error when the data are missing."""
    import sideslip

    for name in (log, vehicle):
        if not (data / name).is_file():
            raise SystemExit(f"error: {data / name}: not found (the real data live in "
                             "../shared/data, or set SIDESLIP_REAL_DATA / --data)")
    return sideslip.read(data / log), sideslip.load_vehicle(data / vehicle)


def scores(err: np.ndarray, std: np.ndarray | None) -> dict[str, float]:
    """beta RMSE, max and mean error [deg]; with ``std`` the +-2 sigma coverage and NEES."""
    out = {"rmse_deg": float(np.degrees(np.sqrt(np.mean(err**2)))),
           "max_deg": float(np.degrees(np.max(np.abs(err)))),
           "bias_deg": float(np.degrees(np.mean(err)))}
    if std is not None:
        out["coverage_2sigma"] = float(np.mean(np.abs(err) <= 2.0 * std))
        out["nees"] = float(np.mean((err / std) ** 2))
    return out


def band_rmse(err: np.ndarray, value: np.ndarray,
              bands: tuple[tuple[float, float], ...]) -> list[tuple[float, int]]:
    """(beta RMSE [deg], samples) of ``err`` in each band lo <= value < hi."""
    rows = []
    for lo, hi in bands:
        inside = (value >= lo) & (value < hi)
        n = int(inside.sum())
        rows.append((float(np.degrees(np.sqrt(np.mean(err[inside] ** 2)))) if n else np.nan, n))
    return rows


def band_label(lo: float, hi: float) -> str:
    return f"{lo:g}-{hi:g}" if np.isfinite(hi) else f">= {lo:g}"


def figure(path: Path, t: np.ndarray, truth: np.ndarray, betas: dict[str, np.ndarray],
           default: str, std: np.ndarray, common: np.ndarray) -> None:
    """beta of every method against the truth, and the default method's error and band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    top.plot(t, np.degrees(truth), color="k", lw=1.2, label="true (INS)")
    for name, beta in betas.items():
        top.plot(t, np.where(common, np.degrees(beta), np.nan), lw=0.8, label=name)
    top.set_ylabel("β [deg]")
    top.legend(loc="upper right", ncol=len(betas) + 1, fontsize=8)
    top.grid(alpha=0.3)
    err = np.where(common, np.degrees(betas[default] - truth), np.nan)
    band = np.where(common, 2.0 * np.degrees(std), np.nan)
    bottom.fill_between(t, -band, band, color="C0", alpha=0.25, label=f"±2σ ({default})")
    bottom.plot(t, err, color="C0", lw=0.8, label=f"error ({default})")
    bottom.set_ylabel("β error [deg]")
    bottom.set_xlabel("t [s]")
    bottom.legend(loc="upper right", fontsize=8)
    bottom.grid(alpha=0.3)
    fig.suptitle("real race log (development set): β estimated vs INS truth")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> int:
    import sideslip
    from sideslip.metrics import baseline_betas, measured_speed

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DATA, help="folder of the real data")
    parser.add_argument("--log", default="mbds_race_dev.csv")
    parser.add_argument("--vehicle", default="mbds_race.toml")
    parser.add_argument("--figure", type=Path, default=ROOT / "bench" / "out" / "real_beta.png")
    parser.add_argument("--json", type=Path, default=None, help="also write the scores here")
    parser.add_argument("--offsets", choices=("online", "off"), default=None,
                        help="the online offsets (docs/offsets.md); default the library's")
    args = parser.parse_args()

    rec, vehicle = load(args.data, args.log, args.vehicle)
    print(f"{args.log}: {len(rec)} samples, {rec.duration:.0f} s (development set)")
    mode = args.offsets or sideslip.methods.DEFAULT_OFFSETS
    print(f"offsets: {mode}")
    estimates, seconds = {}, {}
    from sideslip.methods import REGISTRY

    runs = [(m, False) for m in sideslip.METHODS]
    runs += [(m, True) for m in sideslip.METHODS if REGISTRY[m].smoothed]
    for method, smooth in runs:
        name = f"{method} smoothed" if smooth else method
        t0 = time.perf_counter()
        offsets = {} if args.offsets is None else {"offsets": args.offsets}
        estimates[name] = sideslip.estimate(rec, vehicle=vehicle, method=method, smooth=smooth,
                                            **offsets)
        seconds[name] = time.perf_counter() - t0
    common = np.logical_and.reduce([est.valid for est in estimates.values()])
    truth = np.asarray(rec["true_beta"])
    speed = measured_speed(rec, vehicle)
    lateral = np.abs(np.asarray(rec["ay"]))
    baselines, _ = baseline_betas(rec, vehicle)
    print(f"common valid samples: {int(common.sum())} of {len(rec)}")

    result: dict[str, Any] = {"log": args.log, "samples": int(common.sum()), "methods": {},
                              "baselines": {}}
    print("\n| beta from | RMSE [deg] | max [deg] | mean error [deg] | inside ±2σ | NEES |"
          " run [s] |")
    print("|---|---|---|---|---|---|---|")
    for method, est in estimates.items():
        err = (np.asarray(est["beta"]) - truth)[common]
        s = scores(err, np.asarray(est["beta_std"])[common])
        result["methods"][method] = {**s, "seconds": seconds[method]}
        print(f"| {method} | {s['rmse_deg']:.3f} | {s['max_deg']:.2f} | {s['bias_deg']:+.3f} | "
              f"{100 * s['coverage_2sigma']:.1f} % | {s['nees']:.1f} | {seconds[method]:.1f} |")
    for name, beta in baselines.items():
        s = scores((beta - truth)[common], None)
        result["baselines"][name] = s
        print(f"| {name} | {s['rmse_deg']:.3f} | {s['max_deg']:.2f} | {s['bias_deg']:+.3f} |"
              " | | |")

    errors = {**{m: (np.asarray(e["beta"]) - truth)[common] for m, e in estimates.items()},
              **{b: (beta - truth)[common] for b, beta in baselines.items()}}
    for title, value, bands in (("speed [m/s]", speed[common], SPEED_BANDS),
                                ("|a_y| [m/s^2]", lateral[common], LATERAL_BANDS)):
        labels = [band_label(lo, hi) for lo, hi in bands]
        print(f"\nbeta RMSE [deg] by {title}\n\n| beta from | " + " | ".join(labels) + " |")
        print("|---" * (len(bands) + 1) + "|")
        result.setdefault("bands", {})[title] = {}
        for name, err in errors.items():
            cells = band_rmse(err, value, bands)
            result["bands"][title][name] = [r for r, _ in cells]
            print(f"| {name} | " + " | ".join(f"{r:.3f}" for r, _ in cells) + " |")
        print("| samples | " + " | ".join(str(n) for _, n in cells) + " |")

    default = sideslip.DEFAULT_METHOD
    figure(args.figure, np.asarray(rec.t), truth,
           {m: np.asarray(e["beta"]) for m, e in estimates.items()}, default,
           np.asarray(estimates[default]["beta_std"]), common)
    print(f"\nfigure: {args.figure}")
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1))
        print(f"scores: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
