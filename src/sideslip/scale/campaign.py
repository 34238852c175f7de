"""A Monte Carlo campaign on Dask: maneuvers x vehicles x truths x sensors x seeds, every run
simulated and estimated by every method, scored against its truth (``sideslip campaign``,
:func:`campaign`).

A campaign is a TOML file (docs/scale.md, "Campaigns"; bench/campaigns/ has two grids)::

    [campaign]
    maneuvers = ["paper-sine", "lane-change"]   # default: every built-in maneuver
    vehicles = ["punto", "suv"]                 # presets or vehicle files
    seeds = 5                                   # 0..4, or a list [0, 3, 7]
    methods = ["ekf", "robust", "robust-nognss"]  # default: every method and variant
    combine = "product"                         # or "one-at-a-time" (below)
    baselines = ["zero", "kinematic"]           # default: all four (BASELINES)

    [method."robust-nognss"]                    # a method on the log without some channels
    method = "robust"
    drop = ["pos_x", "pos_y", "heading"]

    [method."ekf-smoothed"]                     # a method's smoother (docs/smoother.md)
    method = "ekf"
    smooth = true

    [method."robust-told"]                      # given the run's sensors as a sensors
    method = "robust"                           # file says them (told_sensors)
    told = true

    [method."robust-nooffsets"]                 # without the online offsets (docs/offsets.md)
    method = "robust"
    offsets = "off"

    [truth.nominal]                             # the truth is the vehicle file itself

    [truth."stiffness x0.7"]                    # factors on the file's values
    tires = { cornering_stiffness_front = 0.7, cornering_stiffness_rear = 0.7 }

    [truth."friction 0.5"]                      # values of the file's fields (SI)
    set = { tires = { friction = 0.5 } }

    [truth."brush tire"]                        # the truth simulator's own options
    simulator = { tire_family = "brush" }       # (TruthParams fields)

    [sensors.default]                           # the simulator's default sensors

    [sensors."accel x4"]
    scale = { accel_std = 4.0 }                 # factors on NoiseSpec fields
    set = { steer_bias = 0.0087 }               # values of NoiseSpec fields (SI)

``combine = "product"`` runs every truth with every sensors variant; ``"one-at-a-time"`` runs
the first truth with the first sensors (the reference), then each other truth with the first
sensors and each other sensors variant with the first truth.

Each run simulates the truth (the vehicle with the truth's factors and values, the simulator
options on :meth:`sideslip.sim.TruthParams.for_vehicle`, the sensors' NoiseSpec), strips the
recording's noise metadata (a user's log does not carry it) and estimates it with
:func:`sideslip.estimate` given the *nominal* file, as a user would. Every method and baseline
(:data:`BASELINES`) is scored on the samples where every method is valid (a baseline also
where it is defined itself): beta RMSE and max error [deg], the share inside +-2 beta_std and
the NEES. Per run the table also holds the truth's peak |beta| [deg] and whether it went
beyond the limit of grip (:func:`beyond_limit`). The result is one tidy table, a row per run
and estimator.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sideslip.errors import SideslipError
from sideslip.scale.campaign_config import (
    BASELINES,
    Campaign,
    MethodRun,
    Run,
    Variant,
    load_campaign,
    setup,
)

if TYPE_CHECKING:
    import pandas as pd
    from distributed import Client

    from sideslip.estimates import Estimates
    from sideslip.params import NoiseSpec, VehicleParams
    from sideslip.params.sensors import Sensors
    from sideslip.recording import Recording

#: The columns of the tidy table.
COLUMNS = ("maneuver", "vehicle", "truth", "sensors", "seed", "peak_beta_deg", "beyond_limit",
           "estimator", "samples", "beta_rmse_deg", "beta_max_deg", "coverage_2sigma", "nees",
           "valid_fraction", "seconds", "error")
#: The table's file in the output folder.
TABLE_NAME = "campaign.parquet"
#: Beyond the limit of grip: the truth's |beta| above this [rad] ...
LIMIT_BETA = math.radians(10.0)
#: ... or an axle's lateral force at this share of mu times its load ...
LIMIT_FRICTION_USE = 0.95
#: ... for longer than this in total [s].
LIMIT_TIME = 0.2


def beyond_limit(rec: Recording, friction: float) -> bool:
    """True when the truth of ``rec`` left the grip: its |beta| exceeds :data:`LIMIT_BETA`, or
    an axle's |Fy| reaches :data:`LIMIT_FRICTION_USE` of ``friction`` (the truth's mu) times
    its load for more than :data:`LIMIT_TIME` in total."""
    if np.max(np.abs(rec["true_beta"])) > LIMIT_BETA:
        return True
    dt = float(np.median(np.diff(rec.t)))
    for pair in (("fl", "fr"), ("rl", "rr")):
        fy = np.abs(sum(rec[f"true_fy_{w}"] for w in pair))
        fz = sum(rec[f"true_fz_{w}"] for w in pair)
        if np.sum(fy >= LIMIT_FRICTION_USE * friction * fz) * dt > LIMIT_TIME:
            return True
    return False


def _score(err: np.ndarray, std: np.ndarray | None) -> dict[str, float]:
    """RMSE and max of a beta error [rad -> deg]; coverage and NEES given its std [rad]."""
    if not err.size:
        return {}
    out = {"beta_rmse_deg": float(np.degrees(np.sqrt(np.mean(err**2)))),
           "beta_max_deg": float(np.degrees(np.max(np.abs(err))))}
    if std is not None:
        std = np.maximum(std, 1e-12)  # a zero std is a sample outside any interval
        out["coverage_2sigma"] = float(np.mean(np.abs(err) <= 2.0 * std))
        out["nees"] = float(np.mean((err / std) ** 2))
    return out


def simulate_run(run: Run) -> tuple[Recording, VehicleParams, VehicleParams]:
    """(recording, nominal vehicle, truth vehicle) of one run: the truth simulated, the
    recording without the simulator's noise metadata (a user's log does not carry it).

    Raises
    ------
    SideslipError
        The truth diverged.
    """
    import sideslip

    maneuver, _, _, _, seed = run
    nominal, true_vehicle, params, noise = setup(run)
    rec = sideslip.simulate(maneuver, vehicle=true_vehicle, truth=params, noise=noise, seed=seed)
    return (dataclasses.replace(rec, metadata={k: v for k, v in rec.metadata.items()
                                               if k != "noise"}), nominal, true_vehicle)


def told_sensors(noise: NoiseSpec) -> Sensors:
    """The simulated sensors ``noise`` as a user's sensors file describes them
    (:mod:`sideslip.params.sensors`): white-noise levels, constant offsets, the IMU's position
    and whether its accelerations hold gravity. A sensors file has no level proportional to the
    wheel speed: where the simulator adds one, the wheel speeds' level is left to the log
    (:func:`sideslip.sensor_noise.noise_from_log`), as is every level a file does not give."""
    from sideslip.params.sensors import Sensors

    wheels = noise.wheel_speed_std if noise.wheel_speed_relative_std == 0.0 else None
    return Sensors(accel_std=noise.accel_std, gyro_std=noise.gyro_std,
                   steer_std=noise.steer_std, wheel_speed_std=wheels,
                   position_std=noise.position_std, heading_std=noise.heading_std,
                   steer_bias=noise.steer_bias, gyro_bias=noise.gyro_bias,
                   accel_bias_x=noise.accel_bias_x, accel_bias_y=noise.accel_bias_y,
                   imu_position=(noise.imu_position_x, noise.imu_position_y,
                                 noise.imu_position_z),
                   gravity_in_accel=noise.gravity_in_accel, source="the run's sensors")


def estimate_with(rec: Recording, nominal: VehicleParams, method: MethodRun,
                  sensors: Sensors | None = None) -> Estimates:
    """:func:`sideslip.estimate` of ``method`` on ``rec`` without the method's dropped
    channels, given the nominal vehicle, and ``sensors`` when the method is ``told``."""
    import sideslip

    kept = rec.select(n for n in rec.names if n not in method.drop) if method.drop else rec
    return sideslip.estimate(kept, vehicle=nominal, method=method.method, smooth=method.smooth,
                             sensors=sensors if method.told else None, offsets=method.offsets)


def run_one(run: Run, methods: Sequence[MethodRun], baselines: Sequence[str] = BASELINES
            ) -> list[dict[str, Any]]:
    """Simulate one run, estimate it with every method, score methods and baselines."""
    import warnings

    from sideslip.metrics import baseline_betas

    maneuver, vname, truth, sensors, seed = run
    key: dict[str, Any] = {"maneuver": maneuver, "vehicle": vname, "truth": truth.name,
                           "sensors": sensors.name, "seed": seed}
    try:
        rec, nominal, true_vehicle = simulate_run(run)
    except SideslipError as exc:  # a diverged truth is a result
        return [{**key, "estimator": "truth", "error": str(exc)}]
    beta = rec["true_beta"]
    key["peak_beta_deg"] = float(np.degrees(np.max(np.abs(beta))))
    key["beyond_limit"] = beyond_limit(rec, true_vehicle.tires.friction)
    estimates, seconds = {}, {}
    told = told_sensors(setup(run)[3]) if any(m.told for m in methods) else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for m in methods:
            start = time.perf_counter()
            estimates[m.name] = estimate_with(rec, nominal, m, told)
            seconds[m.name] = time.perf_counter() - start
    common = np.logical_and.reduce([e.valid for e in estimates.values()])
    base, defined = baseline_betas(rec, nominal)
    rows = []
    for name in (*estimates, *(b for b in baselines if b in base)):
        est = estimates.get(name)
        mask = common & (defined[name] if est is None else True)
        err = ((est["beta"] if est is not None else base[name]) - beta)[mask]
        row = {**key, "estimator": name, "samples": int(mask.sum()),
               "beta_rmse_deg": math.nan, "beta_max_deg": math.nan,
               "coverage_2sigma": math.nan, "nees": math.nan,
               "valid_fraction": math.nan if est is None else float(np.mean(est.valid)),
               "seconds": seconds.get(name, math.nan), "error": "",
               **_score(err, None if est is None else est["beta_std"][mask])}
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
            rows += run_one(run, plan.methods, plan.baselines)
    else:
        futures = [client.submit(run_one, run, plan.methods, plan.baselines, pure=False)
                   for run in runs]
        for future in futures:  # in table order: the same table as the serial path
            rows += future.result()
    frame = pd.DataFrame(rows, columns=list(COLUMNS))
    frame = frame.astype({"seed": "int64", "samples": "Int64", "beyond_limit": "boolean",
                          "error": "string"})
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


__all__ = ["BASELINES", "COLUMNS", "TABLE_NAME", "Campaign", "MethodRun", "Variant",
           "beyond_limit", "campaign", "estimate_with", "load_campaign", "run_one",
           "simulate_run", "summary", "told_sensors"]
