"""Robustness benchmark: the campaigns of bench/campaigns/ run on :func:`sideslip.campaign`,
then their report (docs/robust.md, docs/structural.md).

The default grid (``robustness.toml``): every maneuver x 3 vehicles x 5 seeds x a truth whose
vehicle file differs from the nominal one (stiffness x0.7 / x1.4, friction 0.5 / 1.0, mass
+15 %, yaw inertia -20 %, or nominal). The structural grid (``structural.toml``,
``--grid structural``): what the estimator is *not* told, one thing at a time beside the
nominal reference cell: each sensor's white noise x0.5, x2, x4, wheel-speed noise relative to
the value, rear wheel speeds only, the IMU ahead of the CG with gravity, steer / yaw-rate /
a_y offsets, the brush truth tire, friction 0.3 (docs/simulator.md has each truth option).
Every estimator gets the *nominal* vehicle file and a recording without the simulator's
``metadata["noise"]`` (as a user's log comes), so it takes the noise the log itself shows
(:func:`sideslip.estimate`). Estimators: the paper's EKF (``ekf``), the robust UKF
(``robust``), the same on the log without its pose channels (``robust-nognss``) and, in the
structural grid, the same told the run's sensors as a sensors file says them (``robust-told``:
the column that shows what not being told costs), beside the baselines beta = 0, the linear
steady state from steer and from yaw rate, and the kinematic beta. Scores
(:mod:`sideslip.scale.campaign`): per run on the samples where every estimator is valid, then
averaged over the seeds of a cell. A cell is beyond the limit when any of its seeds is
(:func:`sideslip.scale.campaign.beyond_limit`) and is left out of the floors (not of the
tables).

Protocol (issue 18): the structural grid's seeds 0-9 are the development set, on which any
constant of a default may be chosen; seeds 10-19 (``--held-out``) are held out: reported,
never tuned on, and no constant is tuned per cell.

Usage::

    python bench/robustness.py [--workers 2] [--write-docs]        # the default grid
    python bench/robustness.py --grid structural --held-out --write-docs
    python bench/robustness.py --maneuvers paper-sine,step --vehicles punto \\
        --mismatches "nominal,yaw inertia" --seeds 2 --only robust --workers 0   # a subset
    python bench/robustness.py --grid structural --table structural.parquet  # report again

The table is the result: each invocation writes it (``--save``, default ``<grid>.parquet``)
and ``--table FILE`` reports from one already written, without re-running. Part of a grid is
re-run by the subset options, which map onto the config: ``--maneuvers``, ``--vehicles``,
``--mismatches`` (truths and sensors variants whose names contain one of the words; the
reference cell of a one-at-a-time grid is always run), ``--seeds N`` (the first N of the
grid's seeds), ``--first-seed`` / ``--held-out`` (which seeds), ``--only`` (methods; the
paper's EKF, a baseline of the floors, is always added). ``--config FILE`` runs any campaign
file with this report. ``--workers N`` runs on a Dask LocalCluster of N processes, ``0`` here.
``--write-docs`` (the full grid only) replaces the block between ``<!-- grid:start -->`` and
``<!-- grid:end -->`` in docs/robust.md or docs/structural.md.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = {"default": ROOT / "bench" / "campaigns" / "robustness.toml",
           "structural": ROOT / "bench" / "campaigns" / "structural.toml"}
DOCS = {"default": ROOT / "docs" / "robust.md", "structural": ROOT / "docs" / "structural.md"}
#: The structural grid's held-out seeds (its config holds the development set, 0-9).
HELD_OUT_SEEDS = tuple(range(10, 20))
Agg = dict[tuple[str, str, str], dict[str, Any]]


def fmt(x: float, spec: str = ".3f") -> str:
    return "nan" if not np.isfinite(x) else format(x, spec)


def cell_names(frame: Any, plan: Any) -> Any:
    """Each row's cell: the sensors' name where they are not the reference (the config's
    first), else the truth's."""
    return frame["sensors"].where(frame["sensors"] != plan.sensors[0].name, frame["truth"])


def aggregate(frame: Any, plan: Any, names: tuple[str, ...]) -> Agg:
    """Per (maneuver, vehicle, cell): the runs, whether any seed is beyond the limit (or
    failed), the peak |beta| and each estimator's scores (means over seeds; max: the worst)."""
    frame = frame.assign(cell=cell_names(frame, plan))
    agg: Agg = {}
    for (m, v, c), rows in frame.groupby(["maneuver", "vehicle", "cell"], sort=False):
        ok = rows[rows["error"] == ""]
        failed = rows["seed"].nunique() - ok["seed"].nunique()
        entry: dict[str, Any] = {"runs": ok["seed"].nunique(), "errors": failed,
                                 "beyond": bool(ok["beyond_limit"].any()) or failed > 0,
                                 "peak": float(ok["peak_beta_deg"].max())}
        for name in names:
            est = ok[ok["estimator"] == name]
            if est.empty:
                continue
            score = {"rmse": float(np.nanmean(est["beta_rmse_deg"])),
                     "max": float(np.nanmax(est["beta_max_deg"])),
                     "rmse_runs": est["beta_rmse_deg"].tolist()}  # per seed, for pairs
            if name in {m_.name for m_ in plan.methods}:
                score["coverage"] = float(np.nanmean(est["coverage_2sigma"]))
                score["nees"] = float(np.nanmean(est["nees"]))
            entry[name] = score
        agg[(m, v, c)] = entry
    return agg


def _paired(entry: dict[str, Any], a: str, b: str) -> str:
    """The per-seed difference of a's and b's RMSE on one cell: mean, standard error, wins."""
    d = np.array(entry[a]["rmse_runs"]) - np.array(entry[b]["rmse_runs"])
    d = d[np.isfinite(d)]
    if d.size < 2:
        return ""
    se = float(np.std(d, ddof=1) / np.sqrt(d.size))
    return (f" (per seed {np.mean(d):+.4f} +- {se:.4f} s.e., better on "
            f"{int(np.sum(d < 0))}/{d.size} seeds)")


def report(agg: Agg, default: str, estimators: tuple[str, ...], baselines: tuple[str, ...]
           ) -> tuple[str, str]:
    """(per-cell table, summary with the floors of ``default``) as Markdown."""
    names = (*estimators, *baselines)
    head = ("| maneuver | vehicle | mismatch | peak beta | "
            + " | ".join(f"{n} RMSE/max" for n in names)
            + " | " + " | ".join(f"{n} cov/NEES" for n in estimators) + " |")
    lines = [head, "|" + "---|" * (4 + len(names) + len(estimators))]
    for cell in sorted(agg):
        e = agg[cell]
        tag = " **beyond the limit**" if e["beyond"] else ""
        row = [cell[0], cell[1], cell[2] + tag, fmt(e["peak"], ".2f")]
        row += [f"{fmt(e[n]['rmse'])}/{fmt(e[n]['max'], '.2f')}" if n in e else "-"
                for n in names]
        row += [f"{fmt(100 * e[n]['coverage'], '.0f')}%/{fmt(e[n]['nees'], '.2f')}"
                if n in e else "-" for n in estimators]
        lines.append("| " + " | ".join(row) + " |")

    inside = {c: e for c, e in agg.items() if not e["beyond"]}
    s = ["| estimator / baseline | mean beta RMSE [deg] | worst cell RMSE | worst max error | "
         "mean coverage | cells with coverage in [85, 99] % | mean NEES |",
         "|---|---|---|---|---|---|---|"]
    for n in names:
        vals = [e[n] for e in inside.values() if n in e]
        if not vals:
            continue
        rm = [v["rmse"] for v in vals]
        line = f"| {n} | {fmt(np.nanmean(rm))} | {fmt(np.nanmax(rm))} | " \
               f"{fmt(np.nanmax([v['max'] for v in vals]), '.2f')} | "
        if "coverage" in vals[0]:
            cov = np.array([v["coverage"] for v in vals])
            line += (f"{fmt(100 * np.mean(cov), '.1f')} % | "
                     f"{int(np.sum((cov >= 0.85) & (cov <= 0.99)))}/{len(cov)} | "
                     f"{fmt(np.nanmean([v['nees'] for v in vals]), '.2f')} |")
        else:
            line += "- | - | - |"
        s.append(line)
    rivals = (*baselines, "ekf")
    worse = []
    for c, e in inside.items():
        best = min((b for b in rivals if b in e and b != default), key=lambda b: e[b]["rmse"])
        if e[default]["rmse"] > e[best]["rmse"]:
            worse.append((c, best, e[default]["rmse"], e[best]["rmse"]))
    cov_bad = [(c, e[default]["coverage"]) for c, e in inside.items()
               if not 0.85 <= e[default]["coverage"] <= 0.99]
    mean_rmse = float(np.nanmean([e[default]["rmse"] for e in inside.values()]))
    s += ["", f"Cells: {len(agg)} ({len(agg) - len(inside)} beyond the limit, left out of the "
          f"floors). Floors for `{default}`:",
          f"* mean beta RMSE over the grid {mean_rmse:.3f} deg (floor <= 0.10): "
          f"{'holds' if mean_rmse <= 0.10 else 'FAILS'}",
          f"* never worse than the best baseline (incl. the paper's EKF): "
          f"{'holds' if not worse else f'FAILS on {len(worse)} cells'}"]
    for c, b, a, bb in sorted(worse):
        s.append(f"  * {' / '.join(c)}: {a:.3f} vs {b} {bb:.3f}{_paired(agg[c], default, b)}")
    s.append(f"* +-2 sigma coverage in [85, 99] % on every cell: "
             f"{'holds' if not cov_bad else f'FAILS on {len(cov_bad)} cells'}")
    for c, v in sorted(cov_bad):
        s.append(f"  * {' / '.join(c)}: {100 * v:.1f} %")
    beyond = sorted(c for c, e in agg.items() if e["beyond"])
    if beyond:
        s.append("* beyond the limit: " + "; ".join(" / ".join(c) for c in beyond))
    return "\n".join(lines), "\n".join(s)


def structural_summary(agg: Agg, cells: list[str], default: str, estimators: tuple[str, ...],
                       baselines: tuple[str, ...]) -> str:
    """Per cell (``cells[0]`` the reference), over its maneuvers and vehicles within the grip
    (over all of them, marked, when none is): mean beta RMSE and coverage of each estimator,
    mean RMSE of each baseline and of the best baseline per cell, the default's ratio to the
    reference; then the issue-18 floors for the default."""
    reference = cells[0]
    head = ("| truth / sensors | cells (beyond) | "
            + " | ".join(f"{n} RMSE / cov" for n in estimators) + " | "
            + " | ".join(f"{b} RMSE" for b in baselines)
            + f" | best baseline RMSE | {default} / {reference} | {default} worse than the "
            "best baseline or ekf |")
    lines = [head, "|" + "---|" * (5 + len(estimators) + len(baselines))]
    ref = {c[:2]: e[default]["rmse"] for c, e in agg.items() if c[2] == reference}
    ratios: dict[str, float] = {}
    for mm in (c for c in cells if any(k[2] == c for k in agg)):
        inside = {c: e for c, e in agg.items() if c[2] == mm and not e["beyond"]}
        n_all = sum(1 for c in agg if c[2] == mm)
        row = [mm, f"{len(inside)} ({n_all - len(inside)})"]
        if not inside:  # every cell beyond the grip: their scores, marked
            inside = {c: e for c, e in agg.items() if c[2] == mm}
            row[0] += " (all beyond the grip)"
        for n in estimators:
            vals = [e[n] for e in inside.values() if n in e] or [{"rmse": np.nan,
                                                                  "coverage": np.nan}]
            row.append(f"{fmt(np.nanmean([v['rmse'] for v in vals]))} / "
                       f"{fmt(100 * np.nanmean([v['coverage'] for v in vals]), '.0f')} %")
        for b in baselines:
            vals = [e[b]["rmse"] for e in inside.values() if b in e]
            row.append(fmt(np.nanmean(vals) if vals else np.nan))
        best = [min(e[b]["rmse"] for b in baselines if b in e) for e in inside.values()]
        row.append(fmt(np.nanmean(best) if best else np.nan))
        pairs = [(e[default]["rmse"], ref[c[:2]]) for c, e in inside.items() if c[:2] in ref]
        ratio = (float(np.mean([a for a, _ in pairs]) / np.mean([b for _, b in pairs]))
                 if pairs else float("nan"))
        ratios[mm] = ratio
        worse = sum(1 for e in inside.values()
                    if e[default]["rmse"] > min(e[b]["rmse"] for b in (*baselines, "ekf")
                                                if b in e and b != default))
        row += [fmt(ratio, ".2f"), f"{worse}/{len(inside)}"]
        lines.append("| " + " | ".join(row) + " |")
    inside_all = [e for e in agg.values() if not e["beyond"]]
    s = ["", f"Floors of issue 18 for `{default}` on these seeds (the protocol judges them on the "
         "held-out seeds):"]
    if inside_all:
        cov = np.array([e[default]["coverage"] for e in inside_all])
        share = float(np.mean((cov >= 0.85) & (cov <= 0.99)))
        mean_rmse = float(np.nanmean([e[default]["rmse"] for e in inside_all]))
        s.append(f"* mean beta RMSE {mean_rmse:.3f} deg over {len(inside_all)} cells within the "
                 "grip (floor 0.06 with a pose, 0.12 without)")
        s.append(f"* coverage in [85, 99] % on {100 * share:.0f} % of the cells (floor 90 %)")
    x4 = {k: v for k, v in ratios.items() if k.endswith(" x4")}
    if x4:
        s.append(f"* noise x4 over the {reference}, beta RMSE ratio (floor <= 2): "
                 + ", ".join(f"{k.split(' noise')[0]} {v:.2f}" for k, v in x4.items()))
    return "\n".join(lines + s)


def _pick(value: str | None, allowed: tuple[str, ...], what: str) -> tuple[str, ...]:
    """The names of ``allowed`` the comma list ``value`` names (exactly, else as substrings)."""
    if not value:
        return allowed
    out: list[str] = []
    for part in (p.strip() for p in value.split(",")):
        hits = [a for a in allowed if a == part] or [a for a in allowed if part in a]
        if not hits:
            raise SystemExit(f"--{what}: {part!r} is none of {', '.join(allowed)}")
        out += [h for h in hits if h not in out]
    return tuple(out)


def subset(plan: Any, args: argparse.Namespace) -> Any:
    """The config narrowed to the subset options (module docstring)."""
    from sideslip.scale.campaign import MethodRun

    seeds = HELD_OUT_SEEDS if args.held_out else tuple(args.first_seed + s for s in plan.seeds)
    seeds = seeds[:1] if args.quick else seeds[:args.seeds or len(seeds)]
    known = {m.name: m for m in plan.methods}
    methods = tuple(known.get(n) or MethodRun(n, n)
                    for n in _pick(args.only, tuple(known), "only") if n != "ekf")
    variants = {}
    for kind in ("truths", "sensors"):
        names = tuple(v.name for v in getattr(plan, kind))
        words = [w for w in (args.mismatches or "").split(",") if w.strip()]
        kept = [n for n in names if any(w.strip() in n for w in words)] if words else names
        if plan.combine == "one-at-a-time" and names[0] not in kept:
            kept = [names[0], *kept]
        variants[kind] = tuple(v for v in getattr(plan, kind) if v.name in (kept or names))
    return dataclasses.replace(
        plan, maneuvers=_pick(args.maneuvers, plan.maneuvers, "maneuvers"),
        vehicles=("punto",) if args.quick else _pick(args.vehicles, plan.vehicles, "vehicles"),
        seeds=seeds, methods=(known.get("ekf") or MethodRun("ekf", "ekf"), *methods),
        **variants)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", choices=tuple(CONFIGS), default="default",
                    help="the file-mismatch grid or the structural one (module docstring)")
    ap.add_argument("--config", type=Path, help="another campaign file, with this report")
    ap.add_argument("--seeds", type=int, default=None, help="the first N seeds of the grid's")
    ap.add_argument("--first-seed", type=int, default=0,
                    help="the grid's seeds shifted by this (5 with 5: seeds 5-9)")
    ap.add_argument("--held-out", action="store_true",
                    help="structural grid: the held-out seeds 10-19 instead of 0-9")
    ap.add_argument("--quick", action="store_true", help="1 seed, punto only")
    ap.add_argument("--only", help="comma list of methods (the paper's EKF is always added)")
    ap.add_argument("--maneuvers", help="comma list (substrings match)")
    ap.add_argument("--vehicles", help="comma list")
    ap.add_argument("--mismatches", help="comma list of truths / sensors (substrings match)")
    ap.add_argument("--workers", type=int, default=2,
                    help="processes of a Dask LocalCluster; 0 runs here, one run after another")
    ap.add_argument("--save", type=Path, help="the table's file (default <grid>.parquet)")
    ap.add_argument("--table", type=Path, help="report from this table, without running")
    ap.add_argument("--out", type=Path, help="also write the tables as Markdown to this file")
    ap.add_argument("--write-docs", action="store_true")
    ap.add_argument("--default", default="robust")
    args = ap.parse_args(argv)

    import pandas as pd

    import sideslip
    from sideslip.scale.batch_run import connect
    from sideslip.scale.campaign import load_campaign

    if args.held_out and (args.grid != "structural" or args.first_seed):
        raise SystemExit("--held-out goes with --grid structural, without --first-seed")
    full_plan = load_campaign(args.config or CONFIGS[args.grid])
    plan = subset(full_plan, args)
    estimators = tuple(m.name for m in plan.methods)
    if args.default not in estimators:
        raise SystemExit(f"--default {args.default!r} is not among {', '.join(estimators)}")
    full = (not args.config and not args.quick and args.first_seed == 0
            and dataclasses.replace(plan, seeds=full_plan.seeds, methods=full_plan.methods)
            == full_plan and len(plan.seeds) == len(full_plan.seeds)
            and set(full_plan.methods) <= set(plan.methods))
    if args.write_docs and not full:
        print("--write-docs needs the full grid (every seed of the set, every cell, the "
              "config's estimators)", file=sys.stderr)
        return 2
    runs = len(plan.runs())
    if args.table:
        frame = pd.read_parquet(args.table)
    else:
        print(f"{runs} runs on {args.workers or 'no'} workers", flush=True)
        with contextlib.ExitStack() as stack:
            client = stack.enter_context(connect(workers=args.workers)) if args.workers else None
            frame = sideslip.campaign(plan, client=client)
        save = args.save or Path(f"{args.grid}.parquet")
        frame.to_parquet(save, index=False)
        print(f"wrote {save}")
    agg = aggregate(frame, plan, (*estimators, *plan.baselines))
    table, summary = report(agg, args.default, estimators, plan.baselines)
    if plan.combine == "one-at-a-time":
        cells = [s.name if s is not plan.sensors[0] else t.name for t, s in plan.cells()]
        by_cell = structural_summary(agg, cells, args.default, estimators, plan.baselines)
        summary = (f"### By truth and sensors\n\n{by_cell}\n\n### Every cell, the default "
                   f"grid's floors\n\n{summary}")
    print(table, summary, sep="\n\n")
    ok = frame[frame["error"] == ""]
    times = ok.groupby("estimator", sort=False)["seconds"].sum()
    samples = int(ok[ok["estimator"] == estimators[0]]["samples"].sum())
    print("\nCPU time per estimator [s]: " + ", ".join(f"{n} {times.get(n, 0.0):.0f}"
                                                      for n in estimators)
          + f" ({samples} common samples)")
    # the command that makes this table (a --table run reports one made by it)
    command = ("python bench/robustness.py" + (" --grid structural" if args.grid == "structural"
                                               else "")
               + (" --held-out" if args.held_out else "") + " --write-docs")
    body = (f"Generated by `{command.strip()}` ({runs} runs, seeds {plan.seeds[0]}-"
            f"{plan.seeds[-1]}).\n\n### Summary\n\n{summary}\n\n### Per cell (mean over seeds; "
            f"max error: worst seed)\n\n{table}\n")
    if args.out:
        args.out.write_text(body)
        print(f"wrote {args.out}")
    if args.write_docs:
        doc = DOCS[args.grid]
        text = doc.read_text()
        start, end = "<!-- grid:start -->", "<!-- grid:end -->"
        if start not in text or end not in text:
            print(f"{doc}: no grid markers, not written", file=sys.stderr)
            return 1
        pre, rest = text.split(start, 1)
        doc.write_text(f"{pre}{start}\n\n{body}\n{end}{rest.split(end, 1)[1]}")
        print(f"wrote {doc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
