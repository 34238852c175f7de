"""Robustness benchmark: every maneuver x 3 vehicles x 5 seeds x truth/estimator mismatch.

The truth is the project simulator (Magic Formula tires, roll/pitch, ...) with a vehicle file
changed by :func:`dataclasses.replace` (stiffness x0.7 / x1.4, friction 0.5 / 1.0, mass +15 %,
yaw inertia -20 %, or nominal); every estimator gets the *nominal* file. Estimators: the paper's
EKF (``ekf``), the robust UKF (``robust``) and the same without GNSS (``robust-nognss``, the
pose channels ignored), beside the baselines beta = 0, the linear steady state from steer and
from yaw rate, and the kinematic beta (paper Eqs 19-20, an offline zero-phase differentiation).
The plain UKF (``ukf``) equals the EKF to < 0.002 deg on this grid's spot checks and is left out
to save time (``--with-ukf`` adds it).

Scores are per run on one common sample set: where every estimator is valid (the kinematic
baseline additionally where it is valid itself, as :func:`sideslip.metrics.evaluate` does),
then averaged over the seeds of a cell. beta RMSE and max error in degrees, the fraction of
samples with |error| <= 2 beta_std, and the mean beta NEES (error / beta_std)^2 (1 if
consistent).

"Beyond the limit": a run is beyond the grip when the truth's |beta| exceeds 10 deg or an axle's
lateral force reaches 95 % of mu_truth times its load for more than 0.2 s in total; a cell is
reported as such when any of its seeds is, and is left out of the floors (not of the tables).

Usage::

    python bench/robustness.py [--seeds 5] [--jobs 2] [--quick] [--with-ukf] [--write-docs]
    python bench/robustness.py --first-seed 5 --seeds 5     # held-out seeds 5-9
    python bench/robustness.py --only robust --maneuvers paper-sine,step --vehicles punto \
        --mismatches "nominal,yaw inertia" --seeds 2 --jobs 1      # a fast subset
    python bench/robustness.py --grid structural --only robust --seeds 2 --jobs 1
    python bench/robustness.py --grid structural --held-out --write-docs    # held-out 10-19

``--write-docs`` (full grid only) replaces the block between ``<!-- grid:start -->`` and
``<!-- grid:end -->`` in docs/robust.md.

The structural grid (``--grid structural``): what the estimator is *not* told. The truth differs
from what the estimator assumes in its sensors or its structure, while the estimator keeps the
nominal vehicle file and the recording carries no ``metadata["noise"]`` (stripped, as on a
user's log): each estimator takes the noise the log itself shows
(:func:`sideslip.sensor_noise.noise_from_log`), as :func:`sideslip.estimate` does. Cells
(:data:`STRUCTURAL`): ``untold nominal`` (the reference: the default NoiseSpec, untold); each
sensor's white noise (accel, gyro, steer, wheel
speed, position, heading) x0.5, x2 and x4 of the default NoiseSpec; wheel-speed noise 0.5 % of
the value instead of the absolute 0.05 rad/s; rear wheel speeds only; the IMU 0.5 m ahead of the
CG with gravity through roll and pitch; a steering offset of 0.5 deg; a yaw-rate bias of
0.5 deg/s; an a_y offset of 0.2 m/s^2; the brush (Fiala) truth tire instead of the Magic
Formula; friction 0.3 on the truth (docs/simulator.md has each truth option and its source).
The same baselines, scores and tables as the default grid, plus a summary by cell
(:func:`structural_summary`: means over maneuvers and vehicles within the grip, the default's
beta RMSE over the untold nominal's, and the issue-18 floors). Its cache keys add a hash of the
cells' definitions and of the truth's sources to every version; ``--write-docs`` writes
docs/structural.md, ``--out FILE`` any run's tables.

Protocol (issue 18): the structural grid's seeds 0-9 are the development set, on which any
constant of a default may be chosen; seeds 10-19 (``--held-out``) are held out: reported,
never tuned on, and no constant is tuned per cell. ``--seeds N`` takes the first N seeds of the
set.

Cache: one compressed .npz per run for the truth and the baselines (beta error, where defined,
the beyond-the-limit flag) and one per run *and estimator* (beta error, beta_std, valid), in
``$SIDESLIP_BENCH_CACHE`` (default ``~/.cache/sideslip/robustness``). Each file name carries a
version: a hash of the code (the AST: comments and docstrings do not count) of the sources that
decide it (the simulator and physics for the truth; the
EKF's modules; the UKF modules plus the ``repr`` of the estimator's config for ``robust``,
``robust-nognss``, ``ukf``), so editing the robust filter recomputes only the robust runs, and
stale files are never read. Scores are computed from the cached arrays on every invocation, on
the samples where every *selected* estimator is valid (``--only`` may therefore move a score by
the few samples where valid flags differ; the filters share one low-speed policy, so in practice
it does not). ``--only`` selects the estimators; the paper's EKF is always added.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import hashlib
import math
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CACHE = Path(os.environ.get("SIDESLIP_BENCH_CACHE",
                           Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
                           / "sideslip" / "robustness"))
DOC = ROOT / "docs" / "robust.md"
STRUCTURAL_DOC = ROOT / "docs" / "structural.md"

VEHICLES = ("punto", "suv", "sports")
MISMATCHES = ("nominal", "stiffness x0.7", "stiffness x1.4", "friction 0.5", "friction 1.0",
              "mass +15%", "yaw inertia -20%")
ESTIMATORS = ("ekf", "robust", "robust-nognss")
BASELINES = ("zero", "linear_steer", "linear_yaw_rate", "kinematic")


def truth_vehicle(vehicle: Any, mismatch: str) -> Any:
    """The truth's vehicle file: the nominal one with one parameter changed."""
    t, b = vehicle.tires, vehicle.body
    if mismatch.startswith("stiffness"):
        f = float(mismatch.split("x")[1])
        return dataclasses.replace(vehicle, tires=dataclasses.replace(
            t, cornering_stiffness_front=t.cornering_stiffness_front * f,
            cornering_stiffness_rear=t.cornering_stiffness_rear * f))
    if mismatch.startswith("friction"):
        return dataclasses.replace(vehicle, tires=dataclasses.replace(
            t, friction=float(mismatch.split()[1])))
    if mismatch == "mass +15%":
        return dataclasses.replace(vehicle, body=dataclasses.replace(b, mass=b.mass * 1.15))
    if mismatch == "yaw inertia -20%":
        return dataclasses.replace(vehicle, body=dataclasses.replace(
            b, yaw_inertia=b.yaw_inertia * 0.8))
    return vehicle


def beyond_limit(rec: Any, mu: float) -> bool:
    """The truth left the grip (module docstring)."""
    if np.max(np.abs(rec["true_beta"])) > math.radians(10.0):
        return True
    dt = float(np.median(np.diff(rec.t)))
    for pair in (("fl", "fr"), ("rl", "rr")):
        fy = np.abs(sum(rec[f"true_fy_{w}"] for w in pair))
        fz = sum(rec[f"true_fz_{w}"] for w in pair)
        if np.sum(fy >= 0.95 * mu * fz) * dt > 0.2:
            return True
    return False


# --- the structural grid: sensors and structure the estimator is not told ---------------------

#: The NoiseSpec field of each sensor whose white noise the structural grid scales.
NOISE_FIELDS = {"accel": "accel_std", "gyro": "gyro_std", "steer": "steer_std",
                "wheel speed": "wheel_speed_std", "position": "position_std",
                "heading": "heading_std"}
NOISE_FACTORS = (0.5, 2.0, 4.0)
#: The structural grid's cells (module docstring); every name differs from MISMATCHES'.
STRUCTURAL = ("untold nominal",
              *(f"{sensor} noise x{f:g}" for sensor in NOISE_FIELDS for f in NOISE_FACTORS),
              "wheel speed noise 0.5 % of value", "rear wheel speeds only",
              "imu 0.5 m ahead, gravity", "steer offset 0.5 deg", "yaw-rate bias 0.5 deg/s",
              "ay offset 0.2 m/s^2", "brush tire", "low friction 0.3")
#: Seeds of the structural grid: the development set and the held-out set.
DEV_SEEDS = range(0, 10)
HELD_OUT_SEEDS = range(10, 20)


def structural_setup(vehicle: Any, mismatch: str) -> tuple[Any, Any, Any]:
    """(truth vehicle, truth parameters or None for the defaults, sensor NoiseSpec) of one cell
    of the structural grid; the estimator keeps ``vehicle`` and is told none of it."""
    from sideslip.params import NoiseSpec
    from sideslip.sim import TruthParams

    rep = dataclasses.replace
    noise, truth = NoiseSpec(), None
    if " noise x" in mismatch:
        sensor, factor = mismatch.split(" noise x")
        name = NOISE_FIELDS[sensor]
        noise = rep(noise, **{name: getattr(noise, name) * float(factor)})
    elif mismatch == "wheel speed noise 0.5 % of value":
        noise = rep(noise, wheel_speed_std=0.0, wheel_speed_relative_std=0.005)
    elif mismatch == "rear wheel speeds only":
        noise = rep(noise, front_wheel_speeds=False)
    elif mismatch == "imu 0.5 m ahead, gravity":
        noise = rep(noise, imu_position_x=0.5, gravity_in_accel=True)
    elif mismatch == "steer offset 0.5 deg":
        noise = rep(noise, steer_bias=math.radians(0.5))
    elif mismatch == "yaw-rate bias 0.5 deg/s":
        noise = rep(noise, gyro_bias=math.radians(0.5))
    elif mismatch == "ay offset 0.2 m/s^2":
        noise = rep(noise, accel_bias_y=0.2)
    elif mismatch == "brush tire":
        truth = rep(TruthParams.for_vehicle(vehicle), tire_family="brush")
    elif mismatch == "low friction 0.3":
        vehicle = rep(vehicle, tires=rep(vehicle.tires, friction=0.3))
    elif mismatch != "untold nominal":
        raise ValueError(f"not a cell of the structural grid: {mismatch!r}")
    return vehicle, truth, noise


def untold(rec: Any) -> Any:
    """``rec`` without the simulator's noise spec in its metadata, as a user's log comes."""
    return dataclasses.replace(rec, metadata={k: v for k, v in rec.metadata.items()
                                              if k != "noise"})


def structural_version() -> str:
    """A hash of the structural grid's definitions (they enter every structural cache key)."""
    import inspect

    text = inspect.getsource(structural_setup) + inspect.getsource(untold) + repr(STRUCTURAL)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def grid_seeds(args: argparse.Namespace) -> range:
    """The seeds a run scores: ``--first-seed``/``--seeds`` on the default grid; on the
    structural grid the first ``--seeds`` of the development or (``--held-out``) held-out set."""
    if args.grid == "structural":
        pool = HELD_OUT_SEEDS if args.held_out else DEV_SEEDS
        return pool[:1] if args.quick else pool[:args.seeds or len(pool)]
    return range(args.first_seed, args.first_seed + (1 if args.quick else args.seeds or 5))


def structural_summary(agg: dict[tuple[str, str, str], dict[str, Any]], default: str,
                       estimators: tuple[str, ...]) -> str:
    """Per structural cell, over its maneuvers and vehicles within the grip (over all of them,
    marked, when none is): mean beta RMSE and coverage of each estimator, mean RMSE of each
    baseline and of the best baseline per cell, the default's ratio to the untold nominal
    truth; then the issue's floors for the default."""
    cells = [mm for mm in STRUCTURAL if any(c[2] == mm for c in agg)]
    head = ("| truth / sensors | cells (beyond) | "
            + " | ".join(f"{n} RMSE / cov" for n in estimators) + " | "
            + " | ".join(f"{b} RMSE" for b in BASELINES)
            + f" | best baseline RMSE | {default} / untold nominal | {default} worse than the "
            "best baseline or ekf |")
    lines = [head, "|" + "---|" * (5 + len(estimators) + len(BASELINES))]
    ref = {c[:2]: e[default]["rmse"] for c, e in agg.items() if c[2] == "untold nominal"}
    ratios: dict[str, float] = {}
    for mm in cells:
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
        for b in BASELINES:
            vals = [e[b]["rmse"] for e in inside.values() if b in e]
            row.append(fmt(np.nanmean(vals) if vals else np.nan))
        best = [min(e[b]["rmse"] for b in BASELINES if b in e) for e in inside.values()]
        row.append(fmt(np.nanmean(best) if best else np.nan))
        pairs = [(e[default]["rmse"], ref[c[:2]]) for c, e in inside.items() if c[:2] in ref]
        ratio = (float(np.mean([a for a, _ in pairs]) / np.mean([b for _, b in pairs]))
                 if pairs else float("nan"))
        ratios[mm] = ratio
        row.append(fmt(ratio, ".2f"))
        worse = sum(1 for e in inside.values()
                    if e[default]["rmse"] > min(e[b]["rmse"] for b in (*BASELINES, "ekf")
                                                if b in e and b != default))
        row.append(f"{worse}/{len(inside)}")
        lines.append("| " + " | ".join(row) + " |")
    inside = [e for e in agg.values() if not e["beyond"]]
    s = ["", f"Floors of issue 18 for `{default}` on these seeds (the protocol judges them on the "
         "held-out seeds):"]
    if inside:
        cov = np.array([e[default]["coverage"] for e in inside])
        share = float(np.mean((cov >= 0.85) & (cov <= 0.99)))
        mean_rmse = float(np.nanmean([e[default]["rmse"] for e in inside]))
        s.append(f"* mean beta RMSE {mean_rmse:.3f} deg over {len(inside)} cells within the grip "
                 "(floor 0.06 with a pose, 0.12 without)")
        s.append(f"* coverage in [85, 99] % on {100 * share:.0f} % of the cells (floor 90 %)")
    x4 = {k: v for k, v in ratios.items() if k.endswith(" x4")}
    if x4:
        s.append("* noise x4 over the untold nominal, beta RMSE ratio (floor <= 2): "
                 + ", ".join(f"{k.split(' noise')[0]} {v:.2f}" for k, v in x4.items()))
    return "\n".join(lines + s)


# --- estimators and their cache versions ------------------------------------------------------

SRC = ROOT / "src" / "sideslip"
#: Sources that decide the truth (simulator, physics, parameter files) and the baselines.
TRUTH_SOURCES = ("sim", "physics", "params", "recording.py", "metrics.py",
                 "estimators/baselines.py", "estimators/kinematic.py")
#: Sources of the paper's EKF (beside the truth's).
EKF_SOURCES = ("estimators/paper_ekf.py", "estimators/ekf_params.py", "estimators/ekf_sample.py",
               "estimators/ekf_transition.py", "estimators/small_linalg.py",
               "estimators/filter_policy.py", "estimators/filter_io.py", "estimators/driver.py",
               "estimators/paper_model.py", "estimators/tuning.py", "estimators/state.py",
               "estimators/friction_use.py", "_jit.py")
#: Sources of the UKF-based estimators (their settings enter the version through the config).
ROBUST_SOURCES = ("estimators/robust_filter.py", "estimators/robust_model.py",
                  "estimators/adaptive.py", "estimators/gnss.py",
                  "estimators/paper_model.py", "estimators/tuning.py",
                  "estimators/state.py", "estimators/model_bank.py",
                  "estimators/robust_config.py", "estimators/robust_params.py",
                  "estimators/robust_transition.py", "estimators/sigma_points.py",
                  "estimators/robust_policy.py", "estimators/ukf_carry.py",
                  "estimators/robust_bank.py", "estimators/robust_state.py",
                  "estimators/filter_io.py",
                  "estimators/ukf_sample.py",
                  "estimators/ekf_transition.py", "estimators/small_linalg.py",
                  "estimators/filter_policy.py", "estimators/driver.py",
                  "estimators/beta_budget.py")


def _code(path: Path) -> bytes:
    """The code of a source file without comments and docstrings (its AST), or its bytes."""
    if path.suffix != ".py":
        return path.read_bytes()
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if (body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                    and isinstance(body[0].value.value, str)):
                node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree).encode()


def source_hash(paths: tuple[str, ...], extra: str = "") -> str:
    """A short hash of the code (not the comments or docstrings) of the named sources."""
    h = hashlib.sha256(extra.encode())
    for rel in paths:
        p = SRC / rel
        files = sorted(p.rglob("*")) if p.is_dir() else [p]
        for f in files:
            if f.is_file() and f.suffix in (".py", ".toml"):
                h.update(str(f.relative_to(SRC)).encode())
                h.update(_code(f))
    return h.hexdigest()[:12]


def _run_ekf(rec: Any, nominal: Any, noise: Any = None) -> Any:
    from sideslip.estimators import run_ekf
    return run_ekf(rec, nominal, noise)


def robust_entry(make_config: Callable[[], Any], ukf: bool = False
                 ) -> tuple[Callable[[Any, Any], Any], Callable[[], str]]:
    """A registry entry for a UKF-based estimator with the config ``make_config()``."""
    def run(rec: Any, nominal: Any, noise: Any = None) -> Any:
        from sideslip.estimators.robust_filter import run_robust, run_ukf
        return (run_ukf if ukf else run_robust)(rec, nominal, noise, config=make_config())

    def version() -> str:
        return source_hash(ROBUST_SOURCES, repr(make_config()))
    return run, version


def _robust_default() -> Any:
    from sideslip.estimators.robust_filter import RobustConfig
    return RobustConfig()


def _robust_nognss() -> Any:
    from sideslip.estimators.robust_filter import RobustConfig
    return RobustConfig(use_gnss=False)


def _ukf() -> Any:
    from sideslip.estimators.robust_filter import RobustConfig
    return RobustConfig.ukf()


#: name -> (run(recording, nominal vehicle, noise=None) -> Estimates, version()); experiments
#: may add entries (e.g. ``robust_entry(lambda: RobustConfig(...))``) before calling main().
REGISTRY: dict[str, tuple[Callable[[Any, Any], Any], Callable[[], str]]] = {
    "ekf": (_run_ekf, lambda: source_hash(EKF_SOURCES)),
    "robust": robust_entry(_robust_default),
    "robust-nognss": robust_entry(_robust_nognss),
    "ukf": robust_entry(_ukf, ukf=True),
}


def truth_version() -> str:
    return source_hash(TRUTH_SOURCES)


# --- the cache: one .npz per (run, truth) and per (run, estimator, version) --------------------

def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in ".-" else "_" for c in text)


def cache_path(run: tuple[str, str, str, int], what: str, version: str) -> Path:
    m, v, mm, seed = run
    return CACHE / f"{_slug(m)}__{v}__{_slug(mm)}__s{seed}__{_slug(what)}__{version}.npz"


def _save(path: Path, **arrays: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def _load(path: Path) -> dict[str, Any] | None:
    if not path.exists():
        return None
    try:
        with np.load(path) as f:
            return {k: f[k] for k in f.files}
    except (OSError, ValueError, EOFError):
        return None


def grid_runs(maneuvers: tuple[str, ...] | None = None, vehicles: tuple[str, ...] = VEHICLES,
              mismatches: tuple[str, ...] = MISMATCHES, seeds: range = range(5)
              ) -> list[tuple[str, str, str, int]]:
    """The runs (maneuver, vehicle, mismatch, seed) of a grid, in table order; every built-in
    maneuver by default."""
    if maneuvers is None:
        import sideslip.sim

        maneuvers = tuple(sideslip.sim.MANEUVERS)
    return [(m, v, mm, s) for m in maneuvers for v in vehicles for mm in mismatches
            for s in seeds]


def simulate_run(run: tuple[str, str, str, int]) -> tuple[Any, Any, Any]:
    """(recording, nominal vehicle, truth vehicle) of one run: the truth simulated with the
    mismatched file; raises what the simulator raises on a diverged truth."""
    import sideslip
    from sideslip.params.loader import load_vehicle

    maneuver, vname, mismatch, seed = run
    nominal = load_vehicle(vname)
    if mismatch in STRUCTURAL:
        truth, params, noise = structural_setup(nominal, mismatch)
        rec = sideslip.simulate(maneuver, vehicle=truth, truth=params, noise=noise, seed=seed)
        return untold(rec), nominal, truth
    truth = truth_vehicle(nominal, mismatch)
    return sideslip.simulate(maneuver, vehicle=truth, seed=seed), nominal, truth


def run_one(job: tuple[str, str, str, int, tuple[tuple[str, str], ...], str]) -> dict[str, Any]:
    """Simulate one run, run the listed estimators and store truth, baselines and estimates."""
    maneuver, vname, mismatch, seed, todo, tver = job
    run = (maneuver, vname, mismatch, seed)
    from sideslip.metrics import baseline_betas

    t0 = time.perf_counter()
    try:
        rec, nominal, truth = simulate_run(run)
    except Exception as exc:  # a diverged truth is a result, not a crash
        _save(cache_path(run, "truth", tver), error=np.array(f"simulation failed: {exc}"))
        return {"run": run, "error": str(exc)}
    truth_beta = np.asarray(rec["true_beta"])
    tpath = cache_path(run, "truth", tver)
    if _load(tpath) is None:
        base, defined = baseline_betas(rec, nominal)
        arrays: dict[str, Any] = {
            "beyond": np.array(beyond_limit(rec, truth.tires.friction)),
            "peak_beta_deg": np.array(np.degrees(np.max(np.abs(truth_beta))))}
        for name in BASELINES:
            if name in base:
                arrays[f"err_{name}"] = (base[name] - truth_beta).astype(np.float32)
                arrays[f"def_{name}"] = np.asarray(defined[name], dtype=bool)
        _save(tpath, **arrays)
    times = {}
    noise = None
    if mismatch in STRUCTURAL:  # as sideslip.estimate: the noise the log itself shows
        from sideslip.sensor_noise import noise_from_log
        noise = noise_from_log(rec).spec
    for name, version in todo:
        ts = time.perf_counter()
        est = REGISTRY[name][0](rec, nominal, noise)
        times[name] = time.perf_counter() - ts
        _save(cache_path(run, name, version),
              err=(np.asarray(est["beta"]) - truth_beta).astype(np.float32),
              std=np.asarray(est["beta_std"], dtype=np.float32),
              valid=np.asarray(est.valid, dtype=bool), seconds=np.array(times[name]))
    return {"run": run, "times": times, "seconds": time.perf_counter() - t0}


def score_run(run: tuple[str, str, str, int], names: tuple[str, ...],
              versions: dict[str, str], tver: str) -> dict[str, Any]:
    """Scores of one run from the cache, on the samples where every estimator is valid."""
    truth = _load(cache_path(run, "truth", tver))
    if truth is None:
        raise RuntimeError(f"{run}: no cached truth")
    if "error" in truth:
        return {"job": list(run), "error": str(truth["error"])}
    ests: dict[str, dict[str, Any]] = {}
    for n in names:
        e = _load(cache_path(run, n, versions[n]))
        if e is None:
            raise RuntimeError(f"{run}: no cached result for {n}")
        ests[n] = e
    mask = np.ones(ests[names[0]]["err"].shape, dtype=bool)
    for e in ests.values():
        mask &= e["valid"]

    def score(err: np.ndarray, keep: np.ndarray, std: np.ndarray | None) -> dict[str, float]:
        e = err[keep].astype(np.float64)
        if e.size == 0:
            return {"rmse": float("nan"), "max": float("nan")}
        res = {"rmse": float(np.degrees(np.sqrt(np.mean(e**2)))),
               "max": float(np.degrees(np.max(np.abs(e))))}
        if std is not None:
            s = np.maximum(std[keep].astype(np.float64), 1e-12)
            res["coverage"] = float(np.mean(np.abs(e) <= 2.0 * s))
            res["nees"] = float(np.mean((e / s) ** 2))
        return res

    out: dict[str, Any] = {"job": list(run), "samples": int(mask.sum()),
                           "beyond": bool(truth["beyond"]),
                           "peak_beta_deg": float(truth["peak_beta_deg"]), "scores": {},
                           "times": {n: float(e["seconds"]) for n, e in ests.items()}}
    for n, e in ests.items():
        out["scores"][n] = score(e["err"], mask, e["std"])
    for b in BASELINES:
        if f"err_{b}" in truth:
            out["scores"][b] = score(truth[f"err_{b}"], mask & truth[f"def_{b}"], None)
    return out


def aggregate(results: list[dict[str, Any]], names: tuple[str, ...]) -> dict[tuple[str, str, str],
                                                                          dict[str, Any]]:
    cells: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in results:
        m, v, mm, _ = r["job"]
        cells.setdefault((m, v, mm), []).append(r)
    agg: dict[tuple[str, str, str], dict[str, Any]] = {}
    for cell, runs in cells.items():
        ok = [r for r in runs if "error" not in r]
        entry: dict[str, Any] = {"runs": len(ok), "errors": len(runs) - len(ok),
                                 "beyond": any(r["beyond"] for r in ok) or len(ok) < len(runs),
                                 "peak": max((r["peak_beta_deg"] for r in ok),
                                             default=float("nan"))}
        for name in names:
            vals = [r["scores"][name] for r in ok if name in r["scores"]]
            if not vals:
                continue
            entry[name] = {k: float(np.nanmean([v[k] for v in vals])) for k in vals[0]}
            entry[name]["max"] = float(np.nanmax([v["max"] for v in vals]))
            # per seed, in run order, for paired comparisons (NaN where not scored)
            entry[name]["rmse_runs"] = [r["scores"][name]["rmse"] if name in r["scores"]
                                        else float("nan") for r in ok]
        agg[cell] = entry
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


def fmt(x: float, spec: str = ".3f") -> str:
    return "nan" if not np.isfinite(x) else format(x, spec)


def report(agg: dict[tuple[str, str, str], dict[str, Any]], default: str,
           estimators: tuple[str, ...]) -> tuple[str, str]:
    """(per-cell table, summary) as Markdown."""
    names = (*estimators, *BASELINES)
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
    table = "\n".join(lines)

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
    # floors for the default
    worse = []
    for c, e in inside.items():
        best_name = min((b for b in (*BASELINES, "ekf") if b in e and b != default),
                        key=lambda b: e[b]["rmse"])
        if e[default]["rmse"] > e[best_name]["rmse"]:
            worse.append((c, best_name, e[default]["rmse"], e[best_name]["rmse"]))
    cov_bad = [(c, e[default]["coverage"]) for c, e in inside.items()
               if not 0.85 <= e[default]["coverage"] <= 0.99]
    mean_rmse = float(np.nanmean([e[default]["rmse"] for e in inside.values()]))
    s.append("")
    s.append(f"Cells: {len(agg)} ({len(agg) - len(inside)} beyond the limit, left out of the "
             f"floors). Floors for `{default}`:")
    s.append(f"* mean beta RMSE over the grid {mean_rmse:.3f} deg (floor <= 0.10): "
             f"{'holds' if mean_rmse <= 0.10 else 'FAILS'}")
    s.append(f"* never worse than the best baseline (incl. the paper's EKF): "
             f"{'holds' if not worse else f'FAILS on {len(worse)} cells'}")
    for c, b, a, bb in sorted(worse):
        s.append(f"  * {' / '.join(c)}: {a:.3f} vs {b} {bb:.3f}{_paired(agg[c], default, b)}")
    s.append(f"* +-2 sigma coverage in [85, 99] % on every cell: "
             f"{'holds' if not cov_bad else f'FAILS on {len(cov_bad)} cells'}")
    for c, v in sorted(cov_bad):
        s.append(f"  * {' / '.join(c)}: {100 * v:.1f} %")
    beyond = sorted(c for c, e in agg.items() if e["beyond"])
    if beyond:
        s.append("* beyond the limit: " + "; ".join(" / ".join(c) for c in beyond))
    return table, "\n".join(s)


def _pick(value: str | None, allowed: tuple[str, ...], what: str) -> tuple[str, ...]:
    if not value:
        return allowed
    out = []
    for part in (p.strip() for p in value.split(",")):
        hits = [a for a in allowed if a == part] or [a for a in allowed if part in a]
        if not hits:
            raise SystemExit(f"--{what}: {part!r} is none of {', '.join(allowed)}")
        out += [h for h in hits if h not in out]
    return tuple(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=None,
                    help="seeds per cell (default 5; on the structural grid the 10 of its set)")
    ap.add_argument("--grid", choices=("default", "structural"), default="default",
                    help="the file-mismatch grid, or the structural one (module docstring)")
    ap.add_argument("--held-out", action="store_true",
                    help="structural grid: the held-out seeds 10-19 instead of 0-9")
    ap.add_argument("--out", type=Path, help="also write the tables as Markdown to this file")
    ap.add_argument("--first-seed", type=int, default=0,
                    help="seeds first-seed .. first-seed + seeds - 1 (5 with 5: seeds that "
                         "chose no coefficient, docs/robust.md)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="1 seed, punto only")
    ap.add_argument("--with-ukf", action="store_true")
    ap.add_argument("--only", help="comma list of estimators to run/score (the paper's EKF, a "
                                   "baseline of the floors, is always included)")
    ap.add_argument("--maneuvers", help="comma list (substrings match)")
    ap.add_argument("--vehicles", help="comma list")
    ap.add_argument("--mismatches", help="comma list (substrings match: 'friction,nominal')")
    ap.add_argument("--write-docs", action="store_true")
    ap.add_argument("--default", default="robust")
    args = ap.parse_args(argv)

    import sideslip.sim

    maneuvers = _pick(args.maneuvers, tuple(sideslip.sim.MANEUVERS), "maneuvers")
    vehicles = _pick(args.vehicles, ("punto",) if args.quick else VEHICLES, "vehicles")
    structural = args.grid == "structural"
    if (args.held_out and not structural) or (structural and args.first_seed):
        raise SystemExit("--held-out goes with --grid structural, --first-seed with the default")
    grid_mismatches = STRUCTURAL if structural else MISMATCHES
    mismatches = _pick(args.mismatches, grid_mismatches, "mismatches")
    seeds = grid_seeds(args)
    estimators: tuple[str, ...] = (*ESTIMATORS, "ukf") if args.with_ukf else ESTIMATORS
    if args.only:
        estimators = _pick(args.only, tuple(REGISTRY), "only")
    if "ekf" not in estimators:
        estimators = ("ekf", *estimators)
    if args.default not in estimators:
        raise SystemExit(f"--default {args.default!r} is not among {', '.join(estimators)}")
    full = (maneuvers == tuple(sideslip.sim.MANEUVERS) and vehicles == VEHICLES
            and mismatches == grid_mismatches
            and len(seeds) == (10 if structural else 5) and seeds[0] in (0, 10)
            and (structural or seeds[0] == 0) and not args.quick
            and set(ESTIMATORS) <= set(estimators))
    if args.write_docs and not full:
        print("--write-docs needs the full grid (5 seeds, or the 10 of a structural set, every "
              "cell, the default estimators)", file=sys.stderr)
        return 2
    tver = truth_version()
    versions = {n: REGISTRY[n][1]() for n in estimators}
    if structural:  # the estimators' results depend on the truth and the cells' definitions
        tver = source_hash((), tver + structural_version())
        versions = {n: source_hash(("sensor_noise.py",), v + tver)
                    for n, v in versions.items()}
    runs = grid_runs(maneuvers, vehicles, mismatches, seeds)
    jobs = []
    for run in runs:
        todo = tuple((n, versions[n]) for n in estimators
                     if not cache_path(run, n, versions[n]).exists())
        if todo or not cache_path(run, "truth", tver).exists():
            jobs.append((*run, todo, tver))
    print(f"{len(runs)} runs, {len(jobs)} to compute on {args.jobs} processes "
          f"(versions: truth {tver}, " + ", ".join(f"{n} {v}" for n, v in versions.items())
          + ")", flush=True)
    t0 = time.perf_counter()
    if jobs:
        # the longest runs first, so the last worker does not finish alone
        jobs.sort(key=lambda j: (j[0] != "circle", -len(j[4])))
        if args.jobs > 1:  # the runs fill the CPUs already: one thread per robust bank
            os.environ.setdefault("SIDESLIP_BANK_THREADS", "0")
        with mp.get_context("fork").Pool(args.jobs) as pool:
            for i, _ in enumerate(pool.imap_unordered(run_one, jobs, chunksize=1)):
                if (i + 1) % 10 == 0 or i + 1 == len(jobs):
                    print(f"  {i + 1}/{len(jobs)} runs, {time.perf_counter() - t0:.0f} s",
                          flush=True)
    results = [score_run(r, estimators, versions, tver) for r in runs]
    agg = aggregate(results, (*estimators, *BASELINES))
    table, summary = report(agg, args.default, estimators)
    if structural:
        by_cell = structural_summary(agg, args.default, estimators)
        summary = (f"### By truth and sensors\n\n{by_cell}\n\n### Every cell, the default "
                   f"grid's floors\n\n{summary}")
    print(table)
    print()
    print(summary)
    times = {n: sum(r["times"].get(n, 0.0) for r in results if "times" in r) for n in estimators}
    samples = sum(r.get("samples", 0) for r in results)
    print("\nCPU time per estimator [s]: " + ", ".join(f"{n} {t:.0f}" for n, t in times.items())
          + f" ({samples} common samples)")
    command = "python bench/robustness.py " + " ".join(sys.argv[1:] if argv is None else argv)
    body = (f"Generated by `{command.strip()}` ({len(runs)} runs, seeds {seeds[0]}-{seeds[-1]})."
            f"\n\n### Summary\n\n{summary}\n\n### Per cell (mean over seeds; max error: "
            f"worst seed)\n\n{table}\n")
    if args.out:
        args.out.write_text(body)
        print(f"wrote {args.out}")
    if args.write_docs:
        doc = STRUCTURAL_DOC if structural else DOC
        text = doc.read_text()
        start, end = "<!-- grid:start -->", "<!-- grid:end -->"
        if start not in text or end not in text:
            print(f"{doc}: no grid markers, not written", file=sys.stderr)
            return 1
        pre, rest = text.split(start, 1)
        post = rest.split(end, 1)[1]
        doc.write_text(f"{pre}{start}\n\n{body}\n{end}{post}")
        print(f"wrote {doc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
