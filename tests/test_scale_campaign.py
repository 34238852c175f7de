"""sideslip campaign: a declarative Monte Carlo grid, serially and on a LocalCluster."""

from __future__ import annotations

from pathlib import Path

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
])
def test_bad_campaigns_are_named(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(SideslipError, match=message):
        load_campaign(path)


def test_cli_runs_a_campaign_here(tmp_path: Path, config: Path, serial: pd.DataFrame) -> None:
    out = tmp_path / "out"
    result = runner.invoke(app, ["campaign", str(config), "--out", str(out), "--workers", "0"])
    assert result.exit_code == 0, result.output
    assert "4 runs, 20 rows" in result.output
    written = pd.read_parquet(out / "campaign.parquet")
    pd.testing.assert_frame_equal(written.drop(columns="seconds"),
                                  serial.drop(columns="seconds"), check_dtype=False)
