"""sideslip campaign: a declarative Monte Carlo grid, serially and on a LocalCluster."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from cli_runner import cli_runner
from sideslip.cli import app
from sideslip.errors import SideslipError
from sideslip.scale.campaign import campaign, load_campaign, summary

runner = cli_runner()

CONFIG = """
[campaign]
maneuvers = ["lane-change"]
vehicles = ["punto"]
seeds = [0]
methods = ["ekf"]

[truth.nominal]
[truth."stiffness x0.7"]
tires = { cornering_stiffness_front = 0.7, cornering_stiffness_rear = 0.7 }

[sensors.default]
[sensors."accel x4"]
scale = { accel_std = 4.0 }
"""


@pytest.fixture(scope="module")
def config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("campaign") / "campaign.toml"
    path.write_text(CONFIG)
    return path


@pytest.fixture(scope="module")
def serial(config: Path) -> pd.DataFrame:
    return campaign(config)


def test_the_table_has_a_row_per_run_and_estimator(serial: pd.DataFrame) -> None:
    # 2 truths x 2 sensors = 4 runs; the method and the four baselines each
    assert len(serial) == 20
    assert set(serial["estimator"]) == {"ekf", "zero", "linear_steer", "linear_yaw_rate",
                                        "kinematic"}
    assert (serial["error"] == "").all()
    ekf = serial[serial["estimator"] == "ekf"].set_index(["truth", "sensors"])
    zero = serial[serial["estimator"] == "zero"].set_index(["truth", "sensors"])
    # on the nominal truth the filter beats beta = 0; a file 30 % too stiff costs the paper's
    # EKF more than that (the robust method's reason to exist, docs/robust.md)
    assert (ekf.loc["nominal", "beta_rmse_deg"] < zero.loc["nominal", "beta_rmse_deg"]).all()
    assert (ekf.loc[("stiffness x0.7", "default"), "beta_rmse_deg"]
            > 1.5 * ekf.loc[("nominal", "default"), "beta_rmse_deg"])
    assert ekf["coverage_2sigma"].between(0.0, 1.0).all()
    table = summary(serial)
    assert len(table) == 20 and "beta_rmse_deg" in table


def test_a_local_cluster_gives_the_serial_table(config: Path, serial: pd.DataFrame) -> None:
    pytest.importorskip("distributed")
    from sideslip.scale.batch_run import connect

    with connect(workers=2) as client:
        parallel = campaign(config, client=client)
    pd.testing.assert_frame_equal(parallel.drop(columns="seconds"),
                                  serial.drop(columns="seconds"))


@pytest.mark.parametrize(("text", "message"), [
    ("[campaign]\nmaneuvers = ['nope']\n", "unknown maneuver 'nope'"),
    ("[campaign]\nmethods = ['kalman']\n", "unknown method 'kalman'"),
    ("[campaign]\nseeds = 0\n", "seeds must be a count > 0"),
    ("[campaign]\nspeed = 3\n", "unknown key 'speed'"),
    ("[grid]\n", "unknown table \\[grid\\]"),
    ("[truth.x]\ntires = { cornering_stiffness_front = -1 }\n", "must be a factor > 0"),
    ("[truth.x]\ntires = { grip = 0.5 }\n", "truth 'x': tires"),
    ("[sensors.x]\nscale = { accel = 2.0 }\n", "sensors 'x'"),
    ("[truth.x]\nset = { tires = { grip = 0.5 } }\n", "truth 'x': tires"),
    ("[truth.x]\nset = { tires = { friction = -0.5 } }\n", "truth 'x': tires"),
    ("[truth.x]\nset = { wheels = { radius = 0.3 } }\n", "set unknown key 'wheels'"),
    ("[truth.x]\nsimulator = { tyre = 'brush' }\n", "truth 'x': simulator"),
    ("[truth.x]\nsimulator = { tire_family = 'fiala' }\n", "tire_family must be one of"),
    ("[truth.x]\ncolour = 1\n", "\\[truth.x\\] unknown key 'colour'"),
    ("[method.x]\nmethod = 'kalman'\n", "\\[method.x\\] method must be one of"),
    ("[method.x]\nmethod = 'robust'\ndrop = ['speed']\n", "'speed' is not a sensor channel"),
    ("[method.x]\nmethod = 'robust'\nkeep = ['ay']\n", "unknown key 'keep'"),
    ("[method.x]\nmethod = 'ekf'\nsmooth = 'yes'\n", "smooth must be true or false"),
    ("[method.x]\nmethod = 'ekf'\ntold = 1\n", "told must be true or false"),
    ("[campaign]\nmethods = ['x']\n", "unknown method 'x'"),
    ("[campaign]\ncombine = 'all'\n", "combine must be one of"),
    ("[campaign]\nbaselines = ['mean']\n", "unknown baseline 'mean'"),
])
def test_bad_campaigns_are_named_on_one_line(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(SideslipError, match=message) as caught:
        load_campaign(path)
    assert "\n" not in str(caught.value)


def test_a_smoothed_variant_of_a_method_without_a_smoother_is_named_on_one_line(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import dataclasses

    from sideslip import methods

    registry = dict(methods.REGISTRY)
    registry["robust"] = dataclasses.replace(registry["robust"], smoothed=None)
    monkeypatch.setattr(methods, "REGISTRY", registry)
    path = tmp_path / "c.toml"
    path.write_text("[method.x]\nmethod = 'robust'\nsmooth = true\n")
    with pytest.raises(SideslipError, match="'robust' has no smoother") as caught:
        load_campaign(path)
    assert "\n" not in str(caught.value)


def test_cli_runs_a_campaign_here(tmp_path: Path, config: Path, serial: pd.DataFrame) -> None:
    out = tmp_path / "out"
    result = runner.invoke(app, ["campaign", str(config), "--out", str(out), "--workers", "0"])
    assert result.exit_code == 0, result.output
    assert "4 runs, 20 rows" in result.output
    written = pd.read_parquet(out / "campaign.parquet")
    pd.testing.assert_frame_equal(written.drop(columns="seconds"),
                                  serial.drop(columns="seconds"), check_dtype=False)


# --- the keys the robustness grids need (bench/campaigns/) --------------------------------------

POSE = ["pos_x", "pos_y", "heading", "quat_w", "quat_x", "quat_y", "quat_z", "gnss_fresh"]
GRID = f"""
[campaign]
maneuvers = ["lane-change"]
vehicles = ["punto"]
seeds = [3]
methods = ["robust", "nopose"]
combine = "one-at-a-time"

[method.nopose]
method = "robust"
drop = {POSE!r}

[truth.nominal]
[truth."friction 0.3"]
tires = {{ cornering_stiffness_front = 0.9 }}
set = {{ tires = {{ friction = 0.3 }} }}
[truth.brush]
simulator = {{ tire_family = "brush" }}

[sensors.default]
[sensors."steer offset"]
set = {{ steer_bias = 0.01 }}
"""


@pytest.fixture(scope="module")
def grid(tmp_path_factory: pytest.TempPathFactory) -> pd.DataFrame:
    path = tmp_path_factory.mktemp("grid") / "grid.toml"
    path.write_text(GRID)
    return campaign(path)


def _run(grid: pd.DataFrame, truth: str, sensors: str = "default") -> pd.DataFrame:
    rows = grid[(grid["truth"] == truth) & (grid["sensors"] == sensors)]
    return rows.set_index("estimator")


def _untold(rec):  # type: ignore[no-untyped-def]
    import dataclasses

    return dataclasses.replace(rec, metadata={k: v for k, v in rec.metadata.items()
                                              if k != "noise"})


def test_one_at_a_time_runs_each_variant_beside_the_reference(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text(GRID)
    plan = load_campaign(path)
    assert [(t.name, s.name) for t, s in plan.cells()] == [
        ("nominal", "default"), ("friction 0.3", "default"), ("brush", "default"),
        ("nominal", "steer offset")]
    path.write_text(GRID.replace('combine = "one-at-a-time"', ""))
    assert len(load_campaign(path).cells()) == 3 * 2  # the product, by default


def test_truth_values_and_simulator_options_simulate_that_truth(grid: pd.DataFrame) -> None:
    import dataclasses

    import numpy as np

    import sideslip
    from sideslip.params import NoiseSpec, load_vehicle
    from sideslip.sim import TruthParams

    punto = load_vehicle("punto")
    # set replaces the value, the factor still scales its own field
    low = dataclasses.replace(punto, tires=dataclasses.replace(
        punto.tires, friction=0.3,
        cornering_stiffness_front=0.9 * punto.tires.cornering_stiffness_front))
    brush = dataclasses.replace(TruthParams.for_vehicle(punto), tire_family="brush")
    for name, kwargs in (("friction 0.3", {"vehicle": low}),
                         ("brush", {"vehicle": punto, "truth": brush}),
                         ("nominal", {"vehicle": punto})):
        rec = sideslip.simulate("lane-change", seed=3, noise=NoiseSpec(), **kwargs)
        peak = np.degrees(np.max(np.abs(rec["true_beta"])))
        assert _run(grid, name)["peak_beta_deg"].iloc[0] == pytest.approx(peak, rel=1e-12)
    peaks = {n: _run(grid, n)["peak_beta_deg"].iloc[0] for n in ("nominal", "brush",
                                                                  "friction 0.3")}
    assert len(set(peaks.values())) == 3  # three different truths
    # mu = 0.3 takes the lane change beyond the grip; the nominal truth stays inside
    assert _run(grid, "friction 0.3")["beyond_limit"].all()
    assert not _run(grid, "nominal")["beyond_limit"].any()


def test_a_method_variant_is_the_method_on_the_log_without_its_channels(
        grid: pd.DataFrame) -> None:
    import warnings

    import numpy as np

    import sideslip
    from sideslip.estimators.kinematic import kinematic_sideslip

    rec = _untold(sideslip.simulate("lane-change", seed=3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        full = sideslip.estimate(rec, "punto", "robust")
        bare = sideslip.estimate(rec.select(n for n in rec.names if n not in POSE), "punto",
                                 "robust")
    assert "gnss_fresh" in rec and "beta_kinematic" in full and "beta_kinematic" not in bare
    common = full.valid & bare.valid
    truth = rec["true_beta"]
    run = _run(grid, "nominal")
    for name, est in (("robust", full), ("nopose", bare)):
        err = (est["beta"] - truth)[common]
        assert run.loc[name, "samples"] == common.sum()
        assert run.loc[name, "beta_rmse_deg"] == pytest.approx(
            np.degrees(np.sqrt(np.mean(err**2))), rel=1e-9)
        inside = np.abs(err) <= 2.0 * est["beta_std"][common]
        assert run.loc[name, "coverage_2sigma"] == pytest.approx(np.mean(inside))
    assert run.loc["nopose", "beta_rmse_deg"] != run.loc["robust", "beta_rmse_deg"]
    # the kinematic baseline (paper Eqs 19-20) of the whole log, where it is defined too
    kin, defined = kinematic_sideslip(rec)
    err = (kin - truth)[common & defined]
    assert run.loc["kinematic", "samples"] == (common & defined).sum() > 0.5 * len(rec)
    assert run.loc["kinematic", "beta_rmse_deg"] == pytest.approx(
        np.degrees(np.sqrt(np.mean(err**2))), rel=1e-9)


def test_a_smoothed_variant_is_the_methods_smoother(tmp_path: Path) -> None:
    import warnings

    import sideslip

    path = tmp_path / "smooth.toml"
    path.write_text('[campaign]\nmaneuvers = ["lane-change"]\nseeds = [3]\n'
                    'methods = ["ekf", "smoothed"]\nbaselines = ["zero"]\n'
                    '[method.smoothed]\nmethod = "ekf"\nsmooth = true\n')
    run = campaign(path).set_index("estimator")
    rec = _untold(sideslip.simulate("lane-change", seed=3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        causal = sideslip.estimate(rec, "punto", "ekf")
        smoothed = sideslip.estimate(rec, "punto", "ekf", smooth=True)
    _assert_scored_on_common_samples(run, rec, {"ekf": causal, "smoothed": smoothed})
    assert run.loc["smoothed", "beta_rmse_deg"] != run.loc["ekf", "beta_rmse_deg"]


def _assert_scored_on_common_samples(run: pd.DataFrame, rec: Any,
                                     estimates: dict[str, Any]) -> None:
    """Each estimator's beta RMSE in the table ``run`` is its RMSE on the samples where all of
    ``estimates`` are valid, computed here."""
    import numpy as np

    common = np.logical_and.reduce([est.valid for est in estimates.values()])
    for name, est in estimates.items():
        err = (est["beta"] - rec["true_beta"])[common]
        assert run.loc[name, "beta_rmse_deg"] == pytest.approx(
            np.degrees(np.sqrt(np.mean(err**2))), rel=1e-9)


def test_told_sensors_say_what_a_sensors_file_would() -> None:
    from sideslip.params import NoiseSpec
    from sideslip.scale.campaign import told_sensors

    noise = NoiseSpec(accel_std=0.5, gyro_std=0.003, steer_bias=0.01, gyro_bias=-0.002,
                      accel_bias_y=0.2, imu_position_x=0.5, gravity_in_accel=True)
    told = told_sensors(noise)
    assert (told.accel_std, told.gyro_std, told.steer_std) == (0.5, 0.003, noise.steer_std)
    assert (told.wheel_speed_std, told.position_std, told.heading_std) == (
        0.05, 0.02, noise.heading_std)
    assert (told.steer_bias, told.gyro_bias, told.accel_bias_x, told.accel_bias_y) == (
        0.01, -0.002, 0.0, 0.2)
    assert told.imu_position == (0.5, 0.0, 0.0) and told.gravity_in_accel
    # a sensors file has no noise level proportional to the wheel speed: left to the log
    relative = told_sensors(NoiseSpec(wheel_speed_std=0.0, wheel_speed_relative_std=0.005))
    assert relative.wheel_speed_std is None


def test_a_told_variant_is_given_the_runs_sensors(tmp_path: Path) -> None:
    """On a 0.5 deg steering offset the told EKF is the EKF given a sensors file with that
    offset, no other, and the simulator's levels (written out here), and it is the more
    accurate: the untold one steers the model by the offset until it has learned it."""
    import math
    import warnings

    import sideslip
    from sideslip.params import NoiseSpec
    from sideslip.params.sensors import Sensors

    path = tmp_path / "told.toml"
    path.write_text('[campaign]\nmaneuvers = ["paper-sine"]\nseeds = [1]\n'
                    'methods = ["ekf", "told"]\nbaselines = ["zero"]\n'
                    '[method.told]\nmethod = "ekf"\ntold = true\n'
                    '[truth.nominal]\n[sensors."steer offset"]\n'
                    'set = { steer_bias = 0.008726646259971648 }\n')
    run = campaign(path).set_index("estimator")
    offset = math.radians(0.5)
    rec = _untold(sideslip.simulate("paper-sine", seed=1, noise=NoiseSpec(steer_bias=offset)))
    d = NoiseSpec()
    given = Sensors(accel_std=d.accel_std, gyro_std=d.gyro_std, steer_std=d.steer_std,
                    wheel_speed_std=d.wheel_speed_std, position_std=d.position_std,
                    heading_std=d.heading_std, steer_bias=offset, gyro_bias=0.0,
                    accel_bias_x=0.0, accel_bias_y=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        untold = sideslip.estimate(rec, "punto", "ekf")
        told = sideslip.estimate(rec, "punto", "ekf", sensors=given)
    _assert_scored_on_common_samples(run, rec, {"ekf": untold, "told": told})
    assert run.loc["told", "beta_rmse_deg"] < 0.7 * run.loc["ekf", "beta_rmse_deg"]


def _limit_rec(beta_deg: float, use: float, seconds: float):  # type: ignore[no-untyped-def]
    import numpy as np

    from sideslip.recording import Recording

    t = np.arange(0.0, 2.0, 0.01)
    fz = np.full(t.size, 4000.0)
    fy = np.where(t < seconds, use * fz, 0.0)  # each front wheel at use x mu x its load
    channels = {"true_beta": np.where(t < 0.5, np.radians(beta_deg), 0.0),
                **{f"true_fz_{w}": fz for w in ("fl", "fr", "rl", "rr")},
                "true_fy_fl": fy, "true_fy_fr": fy,
                "true_fy_rl": np.zeros(t.size), "true_fy_rr": np.zeros(t.size)}
    return Recording(t=t, channels=channels)  # canonical units


@pytest.mark.parametrize(("beta_deg", "use", "seconds", "beyond"), [
    (9.0, 0.5, 2.0, False),    # inside on every count
    (11.0, 0.5, 2.0, True),    # |beta| > 10 deg
    (2.0, 0.96, 0.3, True),    # the front axle at 96 % of mu Fz for 0.3 s
    (2.0, 0.96, 0.15, False),  # ... for 0.15 s only
    (2.0, 0.94, 2.0, False),   # ... at 94 %
])
def test_beyond_the_limit_by_hand(beta_deg: float, use: float, seconds: float,
                                  beyond: bool) -> None:
    from sideslip.scale.campaign import beyond_limit

    assert beyond_limit(_limit_rec(beta_deg, use, seconds), friction=1.0) is beyond


def test_the_benchmark_grids_load() -> None:
    bench = Path(__file__).resolve().parents[1] / "bench" / "campaigns"
    default, structural = (load_campaign(bench / f"{n}.toml") for n in ("robustness",
                                                                        "structural"))
    # 7 truths; the reference, 2 truths and 24 sensors, one at a time (docs/structural.md)
    assert (len(default.cells()), len(structural.cells())) == (7, 27)
    assert [m.name for m in structural.methods] == ["ekf", "robust", "robust-nognss",
                                                    "robust-told"]
    assert [m.told for m in structural.methods] == [False, False, False, True]
    assert [m.name for m in default.methods] == ["ekf", "robust", "robust-nognss",
                                                 "ekf-smoothed"]
    assert default.seeds == tuple(range(5)) and structural.seeds == tuple(range(10))
