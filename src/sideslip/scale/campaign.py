"""A Monte Carlo campaign on Dask: maneuvers x vehicles x truths x sensors x seeds, every run
simulated and estimated by every method, scored against its truth (``sideslip campaign``,
:func:`campaign`).

A campaign is a TOML file::

    [campaign]
    maneuvers = ["paper-sine", "lane-change"]   # default: every built-in maneuver
    vehicles = ["punto", "suv"]                 # presets or vehicle files
    seeds = 5                                   # 0..4, or a list [0, 3, 7]
    methods = ["ekf", "robust"]                 # default: every method

    [truth.nominal]                             # the truth is the vehicle file itself

    [truth."stiffness x0.7"]                    # factors on the file's values
    tires = { cornering_stiffness_front = 0.7, cornering_stiffness_rear = 0.7 }

    [truth."heavier"]
    body = { mass = 1.15, yaw_inertia = 1.15 }

    [sensors.default]                           # the simulator's default sensors

    [sensors."accel x4"]
    scale = { accel_std = 4.0 }                 # factors on NoiseSpec fields
    set = { steer_bias = 0.0087 }               # values of NoiseSpec fields (SI)

Each run simulates the truth (the vehicle with the truth's factors, the sensors' NoiseSpec),
strips the recording's noise metadata (a user's log does not carry it) and estimates it with
:func:`sideslip.estimate` given the *nominal* file, as a user would. Every method and baseline
(beta = 0, the linear steady state from steer and from yaw rate) is scored on the samples
where every method is valid: beta RMSE and max error [deg], the share inside +-2 beta_std and
the NEES. The result is one tidy table, a row per run and estimator.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sideslip.errors import SideslipError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

if TYPE_CHECKING:
    import pandas as pd
    from distributed import Client

#: The baselines every run is scored with (:func:`sideslip.metrics.baseline_betas`).
BASELINES = ("zero", "linear_steer", "linear_yaw_rate")
#: The columns of the tidy table.
COLUMNS = ("maneuver", "vehicle", "truth", "sensors", "seed", "estimator", "samples",
           "beta_rmse_deg", "beta_max_deg", "coverage_2sigma", "nees", "valid_fraction",
           "seconds", "error")
#: The table's file in the output folder.
TABLE_NAME = "campaign.parquet"


@dataclass(frozen=True, slots=True)
class Variant:
    """A named change of the truth's vehicle (factors per section) or of the sensors."""

    name: str
    factors: dict[str, dict[str, float]] = field(default_factory=dict)
    values: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Campaign:
    """A campaign (module docstring)."""

    maneuvers: tuple[str, ...]
    vehicles: tuple[str, ...]
    seeds: tuple[int, ...]
    methods: tuple[str, ...]
    truths: tuple[Variant, ...]
    sensors: tuple[Variant, ...]

    def runs(self) -> list[tuple[str, str, Variant, Variant, int]]:
        """Every (maneuver, vehicle, truth, sensors, seed), in table order."""
        return [(m, v, t, s, seed) for m in self.maneuvers for v in self.vehicles
                for t in self.truths for s in self.sensors for seed in self.seeds]


def _names(value: Any, key: str, where: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise SideslipError(f"{where}: [campaign] {key} must be a non-empty list of names")
    return tuple(value)


def _factors(table: Any, name: str, allowed: Sequence[str], where: str
             ) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for section in allowed:
        given = table.get(section, {})
        if not isinstance(given, dict):
            raise SideslipError(f"{where}: [{name}] {section} must be a table of factors")
        for key, factor in given.items():
            if isinstance(factor, bool) or not isinstance(factor, (int, float)) or \
                    not math.isfinite(factor) or factor <= 0:
                raise SideslipError(f"{where}: [{name}] {section}.{key} must be a factor > 0, "
                                    f"got {factor!r}")
        out[section] = {k: float(v) for k, v in given.items()}
    return out


def load_campaign(path: str | Path) -> Campaign:
    """Read a campaign file (module docstring); a one-line error names the file and the key."""
    import sideslip.sim
    from sideslip.methods import REGISTRY

    where = str(path)
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise SideslipError(f"{where}: cannot read the campaign ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SideslipError(f"{where}: not valid TOML ({exc})") from None
    unknown = sorted(set(data) - {"campaign", "truth", "sensors"})
    if unknown:
        raise SideslipError(f"{where}: unknown table [{unknown[0]}] (known: campaign, truth, "
                            "sensors)")
    head = data.get("campaign", {})
    bad = sorted(set(head) - {"maneuvers", "vehicles", "seeds", "methods"})
    if bad:
        raise SideslipError(f"{where}: [campaign] unknown key '{bad[0]}'")
    maneuvers = _names(head.get("maneuvers", list(sideslip.sim.MANEUVERS)), "maneuvers", where)
    for m in maneuvers:
        if m not in sideslip.sim.MANEUVERS:
            raise SideslipError(f"{where}: [campaign] unknown maneuver '{m}' (known: "
                                f"{', '.join(sideslip.sim.MANEUVERS)})")
    methods = _names(head.get("methods", list(REGISTRY)), "methods", where)
    for m in methods:
        if m not in REGISTRY:
            raise SideslipError(f"{where}: [campaign] unknown method '{m}' (known: "
                                f"{', '.join(REGISTRY)})")
    seeds_given = head.get("seeds", 1)
    if isinstance(seeds_given, int) and not isinstance(seeds_given, bool) and seeds_given > 0:
        seeds = tuple(range(seeds_given))
    elif isinstance(seeds_given, list) and seeds_given and all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds_given):
        seeds = tuple(seeds_given)
    else:
        raise SideslipError(f"{where}: [campaign] seeds must be a count > 0 or a list of "
                            f"seeds >= 0, got {seeds_given!r}")
    truths = tuple(Variant(name, _factors(t, f"truth.{name}", ("body", "tires"), where))
                   for name, t in data.get("truth", {"nominal": {}}).items())
    sensors = []
    for name, s in data.get("sensors", {"default": {}}).items():
        extra = sorted(set(s) - {"scale", "set"})
        if extra:
            raise SideslipError(f"{where}: [sensors.{name}] unknown key '{extra[0]}' (known: "
                                "scale, set)")
        values = s.get("set", {})
        if not isinstance(values, dict):
            raise SideslipError(f"{where}: [sensors.{name}] set must be a table of values")
        sensors.append(Variant(name, _factors(s, f"sensors.{name}", ("scale",), where),
                               dict(values)))
    campaign_ = Campaign(maneuvers, _names(head.get("vehicles", ["punto"]), "vehicles", where),
                         seeds, methods, truths, tuple(sensors))
    # every vehicle and variant is checked once before anything is submitted
    for vehicle in campaign_.vehicles:
        for truth in campaign_.truths:
            for sensor in campaign_.sensors:
                _setup((campaign_.maneuvers[0], vehicle, truth, sensor, 0))
    return campaign_


def _setup(run: tuple[str, str, Variant, Variant, int]) -> tuple[Any, Any, Any]:
    """(nominal vehicle, truth vehicle, NoiseSpec) of a run, with a clear error for a field
    that does not exist."""
    from sideslip.params import NoiseSpec, load_vehicle

    _, vname, truth, sensors, _ = run
    nominal = load_vehicle(vname)
    sections = {}
    for section, factors in truth.factors.items():
        part = getattr(nominal, section)
        try:
            sections[section] = dataclasses.replace(
                part, **{k: getattr(part, k) * f for k, f in factors.items()})
        except (AttributeError, TypeError, ValueError) as exc:
            raise SideslipError(f"truth '{truth.name}': {section}: {exc}") from None
    true_vehicle = dataclasses.replace(nominal, **sections)
    noise = NoiseSpec()
    try:
        scaled = {k: getattr(noise, k) * f for k, f in sensors.factors.get("scale", {}).items()}
        noise = dataclasses.replace(noise, **scaled, **sensors.values)
    except (AttributeError, TypeError, ValueError) as exc:
        raise SideslipError(f"sensors '{sensors.name}': {exc}") from None
    return nominal, true_vehicle, noise


def run_one(run: tuple[str, str, Variant, Variant, int], methods: Sequence[str]
            ) -> list[dict[str, Any]]:
    """Simulate one run, estimate it with every method, score methods and baselines."""
    import warnings

    import sideslip
    from sideslip.metrics import baseline_betas

    maneuver, vname, truth, sensors, seed = run
    key = {"maneuver": maneuver, "vehicle": vname, "truth": truth.name,
           "sensors": sensors.name, "seed": seed}
    nominal, true_vehicle, noise = _setup(run)
    try:
        rec = sideslip.simulate(maneuver, vehicle=true_vehicle, noise=noise, seed=seed)
    except SideslipError as exc:  # a diverged truth is a result
        return [{**key, "estimator": "truth", "error": str(exc)}]
    rec = dataclasses.replace(rec, metadata={k: v for k, v in rec.metadata.items()
                                             if k != "noise"})
    beta = rec["true_beta"]
    estimates, seconds = {}, {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for method in methods:
            start = time.perf_counter()
            estimates[method] = sideslip.estimate(rec, vehicle=nominal, method=method)
            seconds[method] = time.perf_counter() - start
    common = np.logical_and.reduce([e.valid for e in estimates.values()])
    base, defined = baseline_betas(rec, nominal)
    rows = []
    for name in (*methods, *BASELINES):
        est = estimates.get(name)
        mask = common & (defined[name] if est is None else True)
        value = (est["beta"] if est is not None else base[name])[mask]
        err = value - beta[mask]
        row = {**key, "estimator": name, "samples": int(mask.sum()),
               "beta_rmse_deg": float(np.degrees(np.sqrt(np.mean(err**2))))
               if err.size else math.nan,
               "beta_max_deg": float(np.degrees(np.max(np.abs(err)))) if err.size else math.nan,
               "coverage_2sigma": math.nan, "nees": math.nan, "valid_fraction": math.nan,
               "seconds": seconds.get(name, math.nan), "error": ""}
        if est is not None and err.size:
            std = est["beta_std"][mask]
            row["coverage_2sigma"] = float(np.mean(np.abs(err) <= 2.0 * std))
            row["nees"] = float(np.mean((err / std) ** 2))
            row["valid_fraction"] = float(np.mean(est.valid))
        rows.append(row)
    return rows


def campaign(config: str | Path | Campaign, *, client: Client | None = None,
             out: str | Path | None = None) -> pd.DataFrame:
    """Run a campaign and return its tidy table (module docstring).

    Parameters
    ----------
    config : str, Path or Campaign
        A campaign file or a loaded :class:`Campaign`.
    client : distributed.Client, optional
        Where the runs go, one task each (:func:`sideslip.scale.batch_run.connect` makes one);
        None runs them here, one after the other.
    out : str or Path, optional
        A folder for :data:`TABLE_NAME` (written atomically).
    """
    import pandas as pd

    plan = config if isinstance(config, Campaign) else load_campaign(config)
    runs = plan.runs()
    rows: list[dict[str, Any]] = []
    if client is None:
        for run in runs:
            rows += run_one(run, plan.methods)
    else:
        futures = [client.submit(run_one, run, plan.methods, pure=False) for run in runs]
        for future in futures:  # in table order: the same table as the serial path
            rows += future.result()
    frame = pd.DataFrame(rows, columns=list(COLUMNS))
    frame = frame.astype({"seed": "int64", "samples": "Int64", "error": "string"})
    frame["error"] = frame["error"].fillna("")
    if out is not None:
        from sideslip.io.atomic import write_atomic

        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)

        def write(tmp: Path) -> None:
            frame.to_parquet(tmp, index=False)

        write_atomic(folder / TABLE_NAME, write)
    return frame


def summary(frame: pd.DataFrame) -> pd.DataFrame:
    """Mean beta RMSE and coverage per truth, sensors and estimator, over maneuvers, vehicles
    and seeds (the runs that did not fail)."""
    ok = frame[frame["error"] == ""]
    return (ok.groupby(["truth", "sensors", "estimator"], sort=False)
            [["beta_rmse_deg", "beta_max_deg", "coverage_2sigma"]].mean().reset_index())
