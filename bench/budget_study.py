"""The robust filter's beta_std budget re-scored offline: how many cells of the robustness grid
each variant of the budget puts inside the [85, 99] % band of +-2 sigma coverage.

Run (seeds 15-19 are the ones no choice of the budget has seen, docs/robust.md, "The bank
budgeted by hypothesis")::

    python bench/budget_study.py --seeds 20 --jobs 2

Each run of the grid (bench/campaigns/robustness.toml: maneuver x vehicle x truth file x seed,
simulated as :func:`sideslip.scale.campaign.simulate_run` does) is filtered once by the robust
default with the pose and the noise the log shows, and the terms of its beta_std budget
(``RobustFilter._beta_variance``; docs/robust.md, "Process noise and consistency") are stored
per sample: the propagated variance of beta and the parts of it that the friction state, the
whole parameter block and the bank's disagreement D explain, the bank's weight w, beta, the
low-passed d beta/dt and correction rate, the raw correction rate, the a_y and yaw-rate
innovations and their variances, with the run's valid mask (every method of the campaign
valid, through :func:`sideslip.scale.campaign.estimate_with`) and whether it is beyond the
limit. Cache: ``$SIDESLIP_BENCH_CACHE`` (default ``~/.cache/sideslip/budget``), keyed by a hash
of sideslip's sources and of :func:`dump_terms`.

A variant is a formula over the stored terms. It is scored as robustness.py scores ``robust``:
per run the fraction of samples with |error| <= 2 beta_std, on the samples where ``ekf``,
``robust`` and ``robust-nognss`` are all valid, averaged over the seeds of a cell; cells beyond
the limit are left out. The first two lines are checks: the stored beta_std and the default
formula recomputed from the terms, which give robustness.py's counts; the third is the
one-budget form (one budget for the bank's mixture: 0.015 beta, 0.05 s), which docs/robust.md
compares the by-hypothesis budget with. Printed per variant: the cells inside the band for
each group of 5 seeds, for seeds 0-9 and for all seeds pooled, with the lowest and highest cell
coverage; then the variants with the most cells inside, and the one chosen on seeds 0-9.
"""

from __future__ import annotations

import argparse
import hashlib
import inspect
import itertools
import math
import multiprocessing as mp
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import robustness as rb  # noqa: E402  (the benchmark next to this file: its grid)

CACHE = Path(os.environ.get("SIDESLIP_BENCH_CACHE",
                           Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
                           / "sideslip" / "budget"))
Run = Any  # sideslip.scale.campaign_config.Run
Terms = dict[str, np.ndarray]
#: a variant: the variance of beta [rad^2] (n,) from the terms of one run
Variant = Callable[[Terms], np.ndarray]


def terms_version() -> str:
    """A hash of sideslip's sources and of :func:`dump_terms` (the variants can change without
    filtering again)."""
    import sideslip

    h = hashlib.sha256(inspect.getsource(dump_terms).encode())
    for path in sorted(Path(sideslip.__file__).parent.rglob("*.py")):
        h.update(path.read_bytes())
    return h.hexdigest()[:12]


def cell(run: Run) -> tuple[str, str, str]:
    """(maneuver, vehicle, truth) of a run."""
    return run[0], run[1], run[2].name


def terms_path(run: Run, version: str) -> Path:
    name = "__".join((*cell(run), f"s{run[4]}", version))
    return CACHE / ("".join(c if c.isalnum() or c in ".-" else "_" for c in name) + ".npz")


def _save(path: Path, **arrays: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def dump_terms(job: tuple[Run, tuple[Any, ...], str]) -> Run:
    """Filter one run with the robust default and store its budget terms, the campaign's
    valid mask and the beyond-the-limit flag."""
    run, methods, version = job
    path = terms_path(run, version)
    if path.exists():
        return run
    from sideslip.errors import SideslipError
    from sideslip.estimators.beta_budget import (
        bank_spread,
        beta_gradient,
        beta_rate,
        correction_rate,
        explained_variance,
        explained_variance_block,
        lowpass,
    )
    from sideslip.estimators.robust_config import (
        BETA_CORRECTION_SMOOTHING,
        BETA_RATE_SMOOTHING,
        RobustConfig,
    )
    from sideslip.estimators.robust_filter import RobustFilter
    from sideslip.estimators.state import Input, Output, State
    from sideslip.scale.campaign import beyond_limit, estimate_with, simulate_run
    from sideslip.sensor_noise import noise_from_log

    try:
        rec, nominal, truth = simulate_run(run)
    except SideslipError as exc:
        _save(path, error=np.array(str(exc)))
        return run
    valid = np.logical_and.reduce([estimate_with(rec, nominal, m).valid for m in methods])
    cfg = RobustConfig()
    # the campaign's robust estimate (sideslip.estimate: the log's noise), its layout and the
    # held steer it used
    flt = RobustFilter(nominal, noise_from_log(rec).spec, cfg).for_recording(rec)
    est = flt.run(rec, backend="numba")
    lay, t, x = flt.layout, est.t, est.extras
    xs, ps = x["augmented_state"], x["augmented_covariance"]
    jac = beta_gradient(xs[:, State.VX], xs[:, State.VY])
    body = slice(State.VX, State.VY + 1)
    beta, w = np.asarray(est["beta"]), np.asarray(est["adaptive_probability"])
    raw = beta_rate(xs, flt.loop_inputs(rec).u_point[:, Input.STEER], flt.model.mass,
                    flt.config.base.min_speed)
    corr = correction_rate(beta, raw, t, math.nan, math.nan)
    s_diag = np.einsum("nii->ni", x["innovation_cov"])
    _save(path, err=beta - np.asarray(rec["true_beta"]), std=np.asarray(est["beta_std"]),
          valid=valid & est.valid, beyond=np.array(beyond_limit(rec, truth.tires.friction)),
          beta=beta, t=t, vx=xs[:, State.VX],
          P=np.einsum("ni,nij,nj->n", jac, ps[:, body, body], jac),
          F=explained_variance(jac, ps[:, body, lay.log_mu], ps[:, lay.log_mu, lay.log_mu]),
          B=explained_variance_block(jac, ps[:, body, lay.params], ps[:, lay.params,
                                                                       lay.params]),
          lraw=lowpass(raw, t, BETA_RATE_SMOOTHING, math.nan, math.nan),
          lcorr=lowpass(corr, t, BETA_CORRECTION_SMOOTHING, math.nan, math.nan),
          corr=corr, nu_ay=x["innovations"][:, Output.AY], s_ay=s_diag[:, Output.AY],
          nu_r=x["innovations"][:, Output.YAW_RATE], s_r=s_diag[:, Output.YAW_RATE],
          w=w, D=bank_spread(w, jac, x["bank_difference"]))
    return run


def noise_share(tau: float, dt: float = 0.01) -> float:
    """Share of a white input's variance that a first-order low-pass of time constant tau
    leaves at sampling interval dt: (1 - a) / (1 + a), a = exp(-dt / tau)."""
    a = math.exp(-dt / tau)
    return (1.0 - a) / (1.0 + a)


def extra_terms(d: Terms) -> Terms:
    """Terms of the candidate variants, from the stored ones: the correction term less its
    noise floor, and the a_y and yaw-rate innovations' means in excess of theirs."""
    from sideslip.estimators.beta_budget import lowpass

    t, out = d["t"], {}
    for slow in (1.0, 3.0):
        c2 = lowpass(d["corr"] ** 2, t, slow, math.nan, math.nan)
        out[f"corr-debiased-{slow:g}"] = np.maximum(d["lcorr"] ** 2 - noise_share(0.3) * c2, 0.0)
    for name, scale in (("ay", np.maximum(d["vx"], 5.0) ** -2), ("r", 1.0)):
        for tau in (0.1, 0.3, 1.0):
            mean = lowpass(d[f"nu_{name}"], t, tau, math.nan, math.nan)  # NaN (unused) holds
            mean2 = np.nan_to_num(mean) ** 2
            floor = noise_share(tau) * np.nan_to_num(d[f"s_{name}"])
            out[f"{name}-{tau:g}"] = np.maximum(mean2 - floor, 0.0) * scale
            out[f"{name}-{tau:g}-raw"] = mean2 * scale
    return out


def budget(consider: float = 0.0, rate: float = 0.06, correction: float = 0.8,
           block: float = 0.0, noise: float = 0.1, corr_term: str | None = None,
           extra: str | None = None, extra_scale: float = 0.0,
           by_hypothesis: bool = True, fixed_rate: float = 0.0,
           spread_scale: float = 1.0) -> Variant:
    """The robust default's formula with other coefficients (0.1 sigma_rest, full-scale
    friction part, consider beta, timing, correction; ``corr_term`` one of
    :func:`extra_terms` in place of the squared correction rate; ``by_hypothesis``: the bank's
    disagreement D at full scale and the timing term weighted by w, ``BetaTerms``) and
    optionally the parameter block's part at ``block`` and one of :func:`extra_terms` times
    ``extra_scale`` squared; with ``by_hypothesis``, a timing term ``fixed_rate`` of the fixed
    hypothesis too and D at ``spread_scale``. ``by_hypothesis=False, consider=0.015,
    rate=0.05`` is the one-budget form (one budget for the bank's mixture)."""
    def var(d: Terms) -> np.ndarray:
        if by_hypothesis:
            spread, w = d["D"], d["w"]
            timing = w * rate**2 + (1.0 - w) * fixed_rate**2
        else:
            spread, timing = np.zeros_like(d["P"]), np.full_like(d["P"], rate**2)
        v = (noise**2 * np.maximum(d["P"] - d["F"] - spread, 0.0) + d["F"]
             + spread_scale**2 * spread + (consider * d["beta"]) ** 2 + timing * d["lraw"] ** 2)
        v = v + correction**2 * (d["lcorr"] ** 2 if corr_term is None else d[corr_term])
        if block:
            v = v + (block**2 - noise**2) * np.maximum(d["B"] - d["F"], 0.0)
        if extra:
            v = v + extra_scale**2 * d[extra]
        return v
    return var


def variants() -> list[tuple[str, Variant]]:
    one_budget: dict[str, Any] = {"by_hypothesis": False, "consider": 0.015, "rate": 0.05}
    out: list[tuple[str, Variant]] = [("stored beta_std", lambda d: d["std"] ** 2),
                                      ("default, recomputed", budget()),
                                      ("one budget for the mixture (0.015 beta, 0.05 s)",
                                       budget(**one_budget))]
    # the bank's two hypotheses budgeted apart (BetaTerms.by_hypothesis)
    for c, r, k, rf, sp in itertools.product((0.0, 0.015), (0.04, 0.05, 0.055, 0.06, 0.065, 0.07),
                                             (0.6, 0.8, 1.0), (0.0, 0.02), (0.5, 1.0)):
        out.append((f"by hypothesis: consider {c} rate {r} correction {k} fixed rate {rf} "
                    f"spread x{sp}", budget(c, r, k, fixed_rate=rf, spread_scale=sp)))
    # the one-budget form over its coefficients
    for c, r, k, b in itertools.product((0.0, 0.015, 0.025), (0.0, 0.02, 0.035, 0.05),
                                        (0.6, 0.8, 1.0, 1.2, 1.5), (0.0, 0.2, 0.3)):
        out.append((f"consider {c} rate {r} correction {k} block {b}",
                    budget(c, r, k, b, by_hypothesis=False)))
    for slow, c, r, k in itertools.product((1.0, 3.0), (0.0, 0.015), (0.02, 0.035, 0.05),
                                           (0.8, 1.0, 1.2, 1.5, 2.0)):
        out.append((f"correction debiased ({slow:g} s) consider {c} rate {r} correction {k}",
                    budget(c, r, k, corr_term=f"corr-debiased-{slow:g}", by_hypothesis=False)))
    for name, tau, raw, s, k in itertools.product(("ay", "r"), (0.1, 0.3, 1.0), ("", "-raw"),
                                                  (0.1, 0.3, 1.0, 3.0), (0.6, 0.8)):
        key = f"{name}-{tau:g}{raw}"
        out.append((f"innovation {key} x {s} s, correction {k}",
                    budget(correction=k, extra=key, extra_scale=s, **one_budget)))
    return out


def load_runs(runs: list[Run], version: str) -> list[tuple[Run, Terms]]:
    """The stored terms of each run within the grip, on the campaign's common samples."""
    out = []
    for run in runs:
        with np.load(terms_path(run, version)) as f:
            d = {k: f[k] for k in f.files}
        if "error" in d or bool(d["beyond"]):
            continue
        keep = d.pop("valid")
        d.update(extra_terms(d))
        out.append((run, {k: v[keep] for k, v in d.items() if v.shape == keep.shape}))
    return out


def score(data: list[tuple[Run, Terms]], var: Variant,
          groups: list[range]) -> list[tuple[int, float, float]]:
    """(cells inside [85, 99] %, lowest, highest cell coverage) per seed group."""
    cov: dict[tuple[str, str, str], dict[int, float]] = {}
    for run, d in data:
        std = np.sqrt(np.maximum(var(d), 1e-24))
        cov.setdefault(cell(run), {})[run[4]] = float(np.mean(np.abs(d["err"]) <= 2.0 * std))
    out = []
    for g in groups:
        vals = np.array([np.mean([c[s] for s in g if s in c]) for c in cov.values()])
        out.append((int(np.sum((vals >= 0.85) & (vals <= 0.99))), float(vals.min()),
                    float(vals.max())))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=15)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    import dataclasses

    from sideslip.scale.campaign import load_campaign

    version = terms_version()
    plan = load_campaign(rb.CONFIGS["default"])
    runs = dataclasses.replace(plan, seeds=tuple(range(args.seeds))).runs()
    todo = [(r, plan.methods, version) for r in runs if not terms_path(r, version).exists()]
    print(f"{len(runs)} runs, {len(todo)} to filter (terms version {version})", flush=True)
    if todo:
        os.environ.setdefault("SIDESLIP_BANK_THREADS", "0")
        with mp.get_context("fork").Pool(args.jobs) as pool:
            for i, _ in enumerate(pool.imap_unordered(dump_terms, todo, chunksize=4)):
                if (i + 1) % 200 == 0:
                    print(f"  {i + 1}/{len(todo)}", flush=True)
    data = load_runs(runs, version)
    # groups of 5 seeds (the benchmark's size), the first 10 (to choose on, scoring the rest)
    # and all of them pooled
    groups = [range(a, min(a + 5, args.seeds)) for a in range(0, args.seeds, 5)]
    if args.seeds > 10:
        groups.append(range(10))
    groups.append(range(args.seeds))
    names = [f"seeds {g.start}-{g.stop - 1}" for g in groups[:-1]] + ["pooled"]
    print(f"{len(data) // args.seeds} cells within the grip; cells inside [85, 99] % "
          f"[lowest, highest cell coverage] for " + " | ".join(names))
    table = []
    for label, var in variants():
        res = score(data, var, groups)
        table.append((label, res))
        print(f"{label:64s} " + " | ".join(f"{n:3d} [{lo * 100:.1f}, {hi * 100:.1f}]"
                                          for n, lo, hi in res), flush=True)
    print(f"\n{len(table) - 3} variants. Most cells inside on seeds 0-4 (the benchmark's) and "
          "pooled:")
    for col in (0, len(groups) - 1):
        best = max(table[3:], key=lambda row: row[1][col][0])
        print(f"  {names[col]}: {best[1][col][0]} ({best[0]})")
    if args.seeds > 10:
        # choose on seeds 0-9 (column -2), score on the later groups (2 ...)
        top = max(row[1][-2][0] for row in table[3:])
        tied = [row for row in table[3:] if row[1][-2][0] == top]
        later = "; ".join(f"{names[g]} {min(r[1][g][0] for r in tied)}-"
                          f"{max(r[1][g][0] for r in tied)}" for g in range(2, len(groups) - 2))
        print(f"  chosen on seeds 0-9: {len(tied)} variants reach {top} there; later: {later}; "
              f"the default among them: {table[1][1][-2][0] == top}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
