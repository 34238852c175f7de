"""The online offsets learner (sideslip.estimators.offsets): hand cases whose truth the test
sets, no excitation, validity, and the truth simulator's offsets."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import sideslip
from cli_runner import cli_runner
from sideslip.cli import app
from sideslip.errors import SideslipError
from sideslip.estimators.baselines import understeer_gradient
from sideslip.estimators.offset_stream import OffsetStream
from sideslip.estimators.offsets import (
    CHI2_99,
    LIMIT,
    PRIOR_STD,
    Offset,
    learn_offsets,
    offset_params,
)
from sideslip.params import NoiseSpec, load_vehicle
from sideslip.params.sensors import Sensors
from sideslip.recording import Recording

PUNTO = load_vehicle("punto")
RATE = 100.0
STEER_STD, GYRO_STD, ACCEL_STD = math.radians(0.1), math.radians(1.0), 1.0
NOISE = replace(NoiseSpec(), steer_std=STEER_STD, gyro_std=GYRO_STD, accel_std=ACCEL_STD)
PARAMS = offset_params(PUNTO, NOISE, 1.0 / RATE)


def _drive(speeds: list[tuple[float, float]], delta0: float, bias: float, ay0: float,
           seed: int = 0) -> tuple[np.ndarray, ...]:
    """A straight drive (no yaw, no lateral motion) at each (speed [m/s], duration [s]), the
    sensors reading the offsets plus white noise."""
    rng = np.random.default_rng(seed)
    speed = np.concatenate([np.full(int(d * RATE), v) for v, d in speeds])
    n = speed.size
    t = np.arange(n) / RATE
    steer = delta0 + STEER_STD * rng.standard_normal(n)
    yaw_rate = bias + GYRO_STD * rng.standard_normal(n)
    ay = ay0 + ACCEL_STD * rng.standard_normal(n)
    return t, speed, steer, yaw_rate, ay


def _learn(t: np.ndarray, speed: np.ndarray, steer: np.ndarray, yaw_rate: np.ndarray,
           ay: np.ndarray):  # type: ignore[no-untyped-def]
    return learn_offsets(t, speed, steer, yaw_rate, ay, np.ones(t.size, bool), None, None,
                         PARAMS)


def _limit_std(speed: float) -> tuple[float, float]:
    """(std of delta0, of b_r) after endless straight driving at one speed: only
    delta0 + c b_r (c = (L + K V^2) / V) and a_y0 - V b_r are seen, so the priors decide along
    that line: 1 / var(b_r) = c^2 / s_d^2 + 1 / s_b^2 + V^2 / s_a^2, std(delta0) = c std(b_r)."""
    s_d, s_b, s_a = PRIOR_STD
    c = (PUNTO.wheelbase + understeer_gradient(PUNTO) * speed**2) / speed
    std_b = 1.0 / math.sqrt(c**2 / s_d**2 + 1.0 / s_b**2 + speed**2 / s_a**2)
    return c * std_b, std_b


def test_two_speeds_separate_steer_offset_and_gyro_bias() -> None:
    delta0, bias, ay0 = math.radians(0.6), math.radians(-0.4), 0.1
    found = _learn(*_drive([(10.0, 30.0), (30.0, 30.0)], delta0, bias, ay0))
    value, std = found.value[-1], found.std[-1]
    assert found.windows_used["straight"] >= 50
    for i, truth in enumerate((delta0, bias, ay0)):
        assert abs(value[i] - truth) <= 3.0 * std[i], (i, value[i], truth, std[i])
    # separated: far below what one speed leaves (the next test)
    assert std[Offset.STEER] < 0.25 * _limit_std(10.0)[0]
    assert std[Offset.YAW_RATE] < 0.25 * _limit_std(10.0)[1]
    # jointly far from 0 at the end: the posterior mean as learned so far is applied
    assert found.distance[-1] > CHI2_99[2]
    assert (found.applied[-1] == value).all()


def test_one_speed_leaves_the_confounded_part_at_the_prior() -> None:
    delta0, bias, ay0, v = math.radians(0.6), math.radians(-0.4), 0.1, 15.0
    found = _learn(*_drive([(v, 60.0)], delta0, bias, ay0))
    value, std = found.value[-1], found.std[-1]
    c = (PUNTO.wheelbase + understeer_gradient(PUNTO) * v**2) / v
    # the sum the straight line sees is learned ...
    seen = value[0] + c * value[1]
    assert seen == pytest.approx(delta0 + c * bias, abs=math.radians(0.03))
    # ... each part only to the hand-computed limit of the priors (a little above: finite data)
    std_d, std_b = _limit_std(v)
    assert std_d <= std[Offset.STEER] <= 1.1 * std_d
    assert std_b <= std[Offset.YAW_RATE] <= 1.1 * std_b
    # along the line the data allow, the mean is where the priors put it: by hand, minimising
    # delta0^2 / s_d^2 + b^2 / s_b^2 + a^2 / s_a^2 with delta0 = k1 - c b, a = k2 + V b
    s_d, s_b, s_a = PRIOR_STD
    k1, k2 = delta0 + c * bias, ay0 - v * bias
    b_mean = (c * k1 / s_d**2 - v * k2 / s_a**2) / (c**2 / s_d**2 + 1 / s_b**2 + v**2 / s_a**2)
    assert value[Offset.YAW_RATE] == pytest.approx(b_mean, abs=0.2 * std_b)


def test_standstill_gives_gyro_bias_and_ay_offset() -> None:
    bias, ay0 = math.radians(0.3), -0.15
    t, speed, steer, yaw_rate, ay = _drive([(0.0, 20.0)], math.radians(0.5), bias, ay0)
    found = _learn(t, speed, steer, yaw_rate, ay)
    value, std = found.value[-1], found.std[-1]
    assert found.windows_used == {"straight": 0, "steady": 0, "standstill": 20, "heading": 0}
    assert abs(value[Offset.YAW_RATE] - bias) <= 3.0 * std[Offset.YAW_RATE]
    assert abs(value[Offset.AY] - ay0) <= 3.0 * std[Offset.AY]
    # the measurement noise over 20 s bounds the std from below (1 deg/s / sqrt(2000) ...)
    assert std[Offset.YAW_RATE] >= GYRO_STD / math.sqrt(t.size)
    assert std[Offset.YAW_RATE] < math.radians(0.05)
    # standing still says nothing of the steer offset
    assert value[Offset.STEER] == 0.0 and std[Offset.STEER] == pytest.approx(PRIOR_STD[0])


def test_no_excitation_leaves_the_prior_and_says_so() -> None:
    # a pure slalom in the linear steady state: never straight, never steady, never standing
    v = 15.0
    t = np.arange(int(30 * RATE)) / RATE
    gain = v / (PUNTO.wheelbase + understeer_gradient(PUNTO) * v**2)
    steer = math.radians(2.0) * np.sin(2 * math.pi * 0.5 * t) + math.radians(0.5)
    yaw_rate = gain * (steer - math.radians(0.5))
    found = _learn(t, np.full(t.size, v), steer, yaw_rate, v * yaw_rate)
    assert sum(found.windows_used.values()) == 0
    assert (found.value == 0.0).all() and (found.applied == 0.0).all()
    np.testing.assert_allclose(found.std[-1], PRIOR_STD)
    from sideslip.learned_offsets import note

    assert note(found).count("std 100% of its prior's") == 3


def test_an_offset_beyond_its_range_is_refused() -> None:
    delta0 = 2.0 * LIMIT[Offset.STEER]  # 6 deg
    t, speed, steer, yaw_rate, ay = _drive([(10.0, 20.0), (30.0, 20.0)], delta0, 0.0, 0.0)
    found = _learn(t, speed, steer, yaw_rate, ay)
    assert found.stopped == Offset.STEER
    assert found.stopped_at < 40.0
    assert (found.applied[t >= found.stopped_at] == 0.0).all()
    from sideslip.learned_offsets import note

    text = note(found)
    assert "refused" in text and "validity range" in text


@pytest.mark.parametrize(("maneuver", "field", "value", "index"), [
    ("paper-sine", "steer_bias", math.radians(0.5), Offset.STEER),
    ("paper-sine", "gyro_bias", math.radians(0.5), Offset.YAW_RATE),
    ("circle", "accel_bias_y", 0.2, Offset.AY)])  # 40 s of steady cornering
def test_simulator_offset_is_learned(maneuver: str, field: str, value: float,
                                     index: int) -> None:
    # the structural grid's offset cells: the learned value converges to the simulator's
    rec = sideslip.simulate(maneuver, seed=3, noise=replace(NoiseSpec(), **{field: value}))
    est = sideslip.estimate(rec, method="ekf")
    name = ("steer_offset", "yaw_rate_bias", "ay_offset")[index]
    learned, std = est[name][-1], est[f"{name}_std"][-1]
    assert abs(learned - value) <= 3.0 * std
    assert std < value / 3.0  # determined, not the prior
    assert est.metadata["offsets"][name]["determined_from"] < rec.duration


def test_the_stream_equals_the_whole_log_sample_by_sample() -> None:
    # the live path's learner: one sample at a time, each window learned from the carry of the
    # ones before, gives every sample what the whole-log call gives it (the same kernel and
    # floats), with a heading (fixes at 10 Hz, one fix jumping 40 deg) and unusable samples
    t, speed, steer, yaw_rate, ay = _drive([(10.0, 20.0), (0.0, 5.0), (30.0, 20.0)],
                                           math.radians(0.6), math.radians(-0.4), 0.1)
    usable = np.ones(t.size, bool)
    usable[1230:1260] = False
    fix = np.arange(t.size) % 10 == 0
    heading = np.zeros(t.size)  # driving straight north: the fixes read 0
    heading[3000:] = math.radians(40.0)
    whole = learn_offsets(t, speed, steer, yaw_rate, ay, usable, heading, fix, PARAMS)
    stream = OffsetStream(PARAMS)
    got = np.empty((3, t.size, 3))
    for k in range(t.size):
        stream.push(t[k], speed[k], steer[k], yaw_rate[k], ay[k], bool(usable[k]), heading[k],
                    bool(fix[k]))
        got[:, k] = stream.value, stream.std, stream.applied
    assert whole.windows_used["heading"] > 0 and whole.applied[-1].all()
    np.testing.assert_array_equal(got[0], whole.value)
    np.testing.assert_array_equal(got[1], whole.std)
    np.testing.assert_array_equal(got[2], whole.applied)
    assert stream.windows_used == whole.windows_used


@pytest.mark.parametrize(("gap", "windows"), [(0.0, 30), (0.5, 30), (0.51, 0), (1.0, 0)])
def test_a_sample_is_usable_as_the_filters_take_it(gap: float, windows: int) -> None:
    # one implementation of which samples measure (estimators.filter_io.availability: a gap
    # above 0.5 masks every output): a window with one sample whose gap channel is `gap`
    from sideslip.learned_offsets import learn

    t, speed, steer, yaw_rate, ay = _drive([(15.0, 30.0)], math.radians(0.6), 0.0, 0.0)
    flag = np.zeros(t.size)
    flag[50::100] = gap  # one sample of every window
    rec = Recording(t, {"steer": steer, "yaw_rate": yaw_rate, "ax": np.zeros(t.size),
                        "ay": ay, "vx": speed, "gap": flag})
    found = learn(rec, PUNTO, NOISE, speed, None)
    assert found is not None and found.windows_used["steady"] == windows
    # a NaN gap cannot reach the learner: a recording refuses non-finite values
    with pytest.raises(SideslipError, match="channel 'gap' has 1 non-finite"):
        Recording(t, {"steer": steer, "gap": np.where(t == 0.0, np.nan, 0.0)})


def _beta_rmse(rec: sideslip.Recording, **kwargs: object) -> float:
    est = sideslip.estimate(rec, method="robust", **kwargs)  # type: ignore[arg-type]
    ok = est.valid.astype(bool)
    return float(np.sqrt(np.mean((est["beta"] - rec["true_beta"])[ok] ** 2)))


def test_beta_better_on_the_steer_offset_and_not_worse_on_nominal() -> None:
    noise = replace(NoiseSpec(), steer_bias=math.radians(0.5))
    for seed in (0, 1):
        rec = sideslip.simulate("lane-change", seed=seed, noise=noise)
        assert _beta_rmse(rec) < 0.5 * _beta_rmse(rec, offsets="off")
        nominal = sideslip.simulate("lane-change", seed=seed)
        assert _beta_rmse(nominal) <= 1.1 * _beta_rmse(nominal, offsets="off")


def test_modes_and_a_sensors_file_that_gives_an_offset() -> None:
    rec = sideslip.simulate("step", seed=0, noise=replace(NoiseSpec(), steer_bias=0.01))
    off = sideslip.estimate(rec, method="ekf", offsets="off")
    assert off.metadata["offsets"] == {"mode": "off"} and "steer_offset" not in off.columns
    # a given steer offset wins (0 included) and is not learned; the others still are
    given = sideslip.estimate(rec, method="ekf", sensors=Sensors(steer_bias=0.0))
    meta = given.metadata["offsets"]
    assert meta["steer_offset"]["learned"] is False and meta["yaw_rate_bias"]["learned"]
    assert (given["steer_offset"] == 0.0).all()
    assert "steer offset from the sensors file" in meta["note"]
    with pytest.raises(SideslipError, match="offsets must be one of online, off"):
        sideslip.estimate(rec, offsets="on")


def test_a_wrong_understeer_gradient_costs_r_v_dk() -> None:
    # a gentle steady curve (r = 0.02 rad/s, below the straight gate) driven by a car whose
    # understeer gradient is the file's and by one whose gradient is 1.5 x the file's: by hand
    # the steer equation infers delta0 + r V (K_true - K_file), so the two learned sums
    # delta0 + c b_r differ by r V dK (the priors shrink both alike, by a few %)
    v, r, delta0 = 20.0, 0.02, math.radians(0.4)
    k_file = understeer_gradient(PUNTO)
    t = np.arange(int(40 * RATE)) / RATE
    c = (PUNTO.wheelbase + k_file * v**2) / v
    seen = []
    for k_true in (k_file, 1.5 * k_file):
        steer = np.full(t.size, r * (PUNTO.wheelbase + k_true * v**2) / v + delta0)
        found = _learn(t, np.full(t.size, v), steer, np.full(t.size, r),
                       np.full(t.size, v * r))
        seen.append(found.value[-1, Offset.STEER] + c * found.value[-1, Offset.YAW_RATE])
    assert seen[0] == pytest.approx(delta0, rel=0.05)
    error = r * v * 0.5 * k_file
    assert seen[1] - seen[0] == pytest.approx(error, rel=0.05)
    assert error < math.radians(0.02)  # punto: 0.016 deg


def test_cli_says_what_it_learned_and_takes_off(tmp_path: Path) -> None:
    log = tmp_path / "log.csv"
    sideslip.simulate("paper-sine", seed=0, noise=replace(NoiseSpec(), steer_bias=0.01)
                      ).without_truth().to_pandas().to_csv(log, index=False)
    runner = cli_runner()
    out = tmp_path / "est.csv"
    result = runner.invoke(app, ["estimate", str(log), "--method", "ekf", "--out", str(out)])
    assert result.exit_code == 0, result.output
    line = next(x for x in result.output.splitlines() if x.startswith("offsets learned online"))
    assert "steer offset +0.57" in line  # 0.01 rad
    off = runner.invoke(app, ["estimate", str(log), "--method", "ekf", "--offsets", "off",
                              "--out", str(out)])
    assert off.exit_code == 0, off.output
    assert "offsets learned" not in off.output
    bad = runner.invoke(app, ["estimate", str(log), "--offsets", "on", "--out", str(out)])
    assert bad.exit_code == 2


def test_report_takes_offsets_as_estimate_does(tmp_path: Path) -> None:
    # `sideslip report --offsets`: the page's estimates are sideslip.estimate's in that mode
    import re

    rec = sideslip.simulate("paper-sine", seed=0, noise=replace(NoiseSpec(), steer_bias=0.01))
    log = tmp_path / "log.csv"
    rec.without_truth().to_pandas().assign(true_beta=rec["true_beta"]).to_csv(log, index=False)
    runner = cli_runner()
    for mode in ("online", "off"):
        page = tmp_path / f"{mode}.html"
        result = runner.invoke(app, ["report", str(log), "--method", "ekf", "--out", str(page),
                                     "--offsets", mode])
        assert result.exit_code == 0, result.output
        assert ("offsets learned online: steer offset +0.57" in result.output) == (mode == "online")
        cells = re.findall(r"<td[^>]*>(.*?)</td>", page.read_text())
        shown = float(cells[cells.index("beta_rmse_deg") + 1])
        want = sideslip.evaluate(sideslip.estimate(sideslip.read(log), method="ekf",
                                                   offsets=mode), rec)["beta_rmse_deg"]
        assert shown == pytest.approx(want, rel=1e-3), mode


def test_bench_paired_table_counts_by_hand() -> None:
    import pandas as pd

    from bench_scripts import load_bench

    bench = load_bench("offsets")
    rows = []
    for seed in range(4):
        for name, value in (("ekf", 0.05 + 0.01 * seed), ("ekf-off", 0.04 + 0.01 * seed)):
            rows.append({"maneuver": "step", "vehicle": "punto", "sensors": "default",
                         "seed": seed, "estimator": name, "beta_rmse_deg": value,
                         "coverage_2sigma": 0.9})
    table, worse = bench.paired_table(pd.DataFrame(rows))
    # online is 0.01 deg worse on every seed: the one run-cell is worse, none better
    assert "| nominal | `ekf` | 0.065 / 0.055 | 90 / 90 % | 0 / 1 of 1 |" in table
    assert worse == ["ekf step / punto / default: 0.065 vs off 0.055 (+0.0100 +- 0.0000 s.e.)"]
