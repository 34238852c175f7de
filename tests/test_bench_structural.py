"""The structural grid of bench/robustness.py (bench/campaigns/structural.toml): each cell
simulates what its name says, and the estimator is told none of it (nominal file, no noise spec
in the recording)."""

from __future__ import annotations

import argparse
import math
from types import ModuleType

import numpy as np
import pytest

from bench_scripts import load_bench
from sideslip.params import NoiseSpec, load_vehicle
from sideslip.scale.campaign import load_campaign, simulate_run


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return load_bench("robustness")


@pytest.fixture(scope="module")
def runs(bench: ModuleType) -> dict[str, tuple]:
    """Each cell of the grid, by the name the report gives it: step, punto, seed 3."""
    plan = load_campaign(bench.CONFIGS["structural"])
    return {s.name if s is not plan.sensors[0] else t.name:
            simulate_run(("step", "punto", t, s, 3)) for t, s in plan.cells()}


def _noise(rec, name: str) -> np.ndarray:
    return np.asarray(rec[name] - rec[f"true_{name}"])


def test_cells_are_their_own_and_nothing_is_told(runs: dict) -> None:
    assert len(runs) == 1 + 6 * 3 + 8
    nominal = load_vehicle("punto")
    for mm, (rec, estimator_file, truth_file) in runs.items():
        assert "noise" not in rec.metadata, mm
        assert estimator_file == nominal, mm
        if mm != "low friction 0.3":
            assert truth_file == nominal, mm
    assert runs["low friction 0.3"][2].tires.friction == 0.3
    assert runs["brush tire"][0].metadata["truth_params"]["tire_family"] == "brush"
    assert runs["nominal"][0].metadata["truth_params"]["tire_family"] == "magic-formula"


@pytest.mark.parametrize(("sensor", "channel"), [
    ("accel", "ay"), ("gyro", "yaw_rate"), ("steer", "steer"), ("wheel speed", "omega_rl"),
    ("position", "pos_x")])
def test_noise_scales_by_the_cells_factor(runs: dict, sensor: str, channel: str) -> None:
    # 516 samples: the std of a std estimate is ~3 %
    base = np.std(_noise(runs["nominal"][0], channel))
    for factor in (0.5, 2.0, 4.0):
        got = np.std(_noise(runs[f"{sensor} noise x{factor:g}"][0], channel))
        assert got == pytest.approx(factor * base, rel=0.15), (sensor, factor)


def test_sensor_and_offset_cells(runs: dict) -> None:
    rel = runs["wheel speed noise 0.5 % of value"][0]
    ratio = rel["omega_rr"] / rel["true_omega_rr"] - 1.0
    assert np.std(ratio) == pytest.approx(0.005, rel=0.15)
    assert "omega_fl" not in runs["rear wheel speeds only"][0]
    imu = runs["imu 0.5 m ahead, gravity"][0]
    g = load_vehicle("punto").gravity
    arm = imu["ay"] - imu["true_ay"] - g * np.sin(imu["true_roll"])
    spec = NoiseSpec()
    assert np.std(arm - 0.5 * imu["true_yaw_acc"]) == pytest.approx(spec.accel_std, rel=0.15)
    for mm, channel, offset in (("steer offset 0.5 deg", "steer", math.radians(0.5)),
                                ("yaw-rate bias 0.5 deg/s", "yaw_rate", math.radians(0.5)),
                                ("ay offset 0.2 m/s^2", "ay", 0.2)):
        err = _noise(runs[mm][0], channel)
        assert abs(np.mean(err) - offset) < 4 * np.std(err) / math.sqrt(err.size), mm


def test_seed_protocol(bench: ModuleType) -> None:
    def seeds(grid: str = "structural", **kw: object) -> tuple[int, ...]:
        args = argparse.Namespace(**{"held_out": False, "quick": False, "seeds": None,
                                     "first_seed": 0, "only": None, "maneuvers": None,
                                     "vehicles": None, "mismatches": None, **kw})
        return bench.subset(load_campaign(bench.CONFIGS[grid]), args).seeds

    assert seeds() == tuple(range(0, 10))
    assert seeds(held_out=True) == tuple(range(10, 20))
    assert seeds(seeds=2) == (0, 1)
    assert seeds("default") == tuple(range(0, 5))
    assert seeds("default", first_seed=5) == tuple(range(5, 10))
