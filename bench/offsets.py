"""Online offsets benchmark: each default estimator with its offsets learned and off, paired on
the structural grid's nominal cell and its three offset cells (docs/offsets.md).

Usage::

    python bench/robustness.py --grid structural --config bench/campaigns/offsets.toml \\
        --workers 0 --save offsets_dev.parquet                   # seeds 0-9 (development)
    python bench/robustness.py --grid structural --config bench/campaigns/offsets.toml \\
        --workers 0 --held-out --save offsets_held.parquet       # seeds 10-19 (held out)
    python bench/offsets.py offsets_dev.parquet                  # the paired table

For each cell (nominal and each offset) and each estimator ``X`` of the campaign that has an
``X-off`` twin: the mean β RMSE and ±2σ coverage over the cell's runs (maneuver x vehicle, each
the mean of its seeds) with the offsets learned and off, and the runs where online is better /
worse than off by more than 2 paired standard errors over the seeds and 0.002°; those worse are
listed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

#: Paired differences smaller than this [deg] are not counted, however many seeds agree.
MIN_DIFFERENCE = 0.002


def paired_table(frame: pd.DataFrame) -> tuple[str, list[str]]:
    """The Markdown table (module docstring) and one line per run-cell worse online."""
    keys = ["maneuver", "vehicle", "sensors", "seed"]
    cell = ["maneuver", "vehicle", "sensors"]
    rmse = frame.pivot_table(index=keys, columns="estimator", values="beta_rmse_deg")
    cover = frame.pivot_table(index=keys, columns="estimator", values="coverage_2sigma")
    names = [n for n in rmse.columns if f"{n}-off" in rmse.columns]
    rows = ["| cell | estimator | β RMSE online / off [deg] | ±2σ coverage online / off | "
            "runs better / worse |", "|---|---|---|---|---|"]
    worse_lines = []
    for name in names:
        diff = (rmse[name] - rmse[f"{name}-off"]).groupby(level=cell)
        mean, se = diff.mean(), diff.std() / np.sqrt(diff.count())
        on = rmse[name].groupby(level=cell).mean()
        off = rmse[f"{name}-off"].groupby(level=cell).mean()
        for sensors in dict.fromkeys(frame["sensors"]):  # the campaign's order
            sel = mean.index.get_level_values("sensors") == sensors
            worse = ((mean > 2 * se) & (mean > MIN_DIFFERENCE))[sel]
            better = ((mean < -2 * se) & (mean < -MIN_DIFFERENCE))[sel]
            rows_of = cover.index.get_level_values("sensors") == sensors
            label = "nominal" if sensors == "default" else sensors
            rows.append(f"| {label} | `{name}` | {on[sel].mean():.3f} / {off[sel].mean():.3f} | "
                        f"{100 * cover[name][rows_of].mean():.0f} / "
                        f"{100 * cover[f'{name}-off'][rows_of].mean():.0f} % | "
                        f"{int(better.sum())} / {int(worse.sum())} of {int(sel.sum())} |")
            worse_lines += [f"{name} {' / '.join(idx)}: {on[idx]:.3f} vs off {off[idx]:.3f} "
                            f"(+{mean[idx]:.4f} +- {se[idx]:.4f} s.e.)"
                            for idx in worse[worse].index]
    return "\n".join(rows), worse_lines


def main(argv: list[str] | None = None) -> int:
    import pandas as pd

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("table", type=Path, help="a campaign table of bench/campaigns/offsets.toml")
    args = ap.parse_args(argv)
    frame = pd.read_parquet(args.table)
    frame = frame[frame["error"] == ""]
    table, worse = paired_table(frame)
    seeds = sorted(frame["seed"].unique())
    print(f"{args.table}: seeds {seeds[0]}-{seeds[-1]}\n\n{table}")
    if worse:
        print("\nworse online:\n" + "\n".join(f"* {line}" for line in worse))
    return 0


if __name__ == "__main__":
    sys.exit(main())
