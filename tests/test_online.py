"""The online estimator (sideslip.online): the batch estimate on the same samples, and each
fault of its module docstring (late, duplicate, out of order, a silent channel, clock jumps).

The references are sideslip.estimate on the same samples (a canonical recording, or the
resampler's grid of multi-rate signals, sideslip.io.resample), with the noise given to both,
since a live estimator cannot measure the log's noise ahead of time; both learn the offsets
online (the default, docs/offsets.md).
"""

from __future__ import annotations

import dataclasses
import doctest
import math

import numpy as np
import pytest

import sideslip
import sideslip.online
from sideslip import NoiseSpec, SideslipError
from sideslip.estimates import Estimates
from sideslip.io.resample import Signal, resample
from sideslip.learned_offsets import note
from sideslip.online import STALE, OnlineEstimator
from sideslip.params.sensors import Sensors
from sideslip.recording import Recording

NOISE = NoiseSpec()
SENSORS = ("steer", "yaw_rate", "ax", "ay", "omega_rl", "omega_rr")
POSE = ("pos_x", "pos_y", "heading", "gnss_fresh")


@pytest.fixture(scope="module")
def run() -> Recording:
    return sideslip.simulate("paper-sine", seed=3, duration=8.0)


def online(rec: Recording, names: tuple[str, ...], **kwargs) -> tuple[Estimates, OnlineEstimator]:
    """Every sample of ``names`` pushed at its time stamp, then close()."""
    est = OnlineEstimator("punto", noise=NOISE, **kwargs)
    rows = [est.push(float(t), **{n: float(rec[n][k]) for n in names})
            for k, t in enumerate(rec.t)]
    rows.append(est.close())
    return Estimates.concatenate([r for r in rows if r is not None]), est


def assert_equal_estimates(got: Estimates, want: Estimates, tol: float = 1e-9) -> None:
    assert len(got) == len(want)
    np.testing.assert_allclose(got.t, want.t, rtol=0, atol=1e-9)
    for name in got.columns:
        if name != "t":
            np.testing.assert_allclose(got[name], want[name], rtol=tol, atol=tol, err_msg=name)
    missing = set(want.columns) - set(got.columns)
    assert missing <= {"beta_kinematic", "beta_kinematic_valid"}


@pytest.mark.parametrize("method", ["ekf", "ukf", "robust"])
def test_equals_the_batch_estimate_on_the_same_samples(run, method):
    got, est = online(run, SENSORS + POSE, method=method)
    want = sideslip.estimate(run, method=method, noise=NOISE)
    assert_equal_estimates(got, want)
    # the vehicle recorded as the batch estimates record it: evaluate finds it
    assert got.metadata["vehicle_params"] == want.metadata["vehicle_params"]
    assert sideslip.evaluate(got, run).values["beta_rmse_deg"] == pytest.approx(
        sideslip.evaluate(want, run).values["beta_rmse_deg"], rel=1e-6)
    assert est.counts["ticks"] == len(run)
    assert got.valid.mean() > 0.8
    assert got.metadata.get("gnss", False) == (method == "robust")  # the pose fused


def test_robust_without_pose_equals_the_batch_estimate(run):
    got, _ = online(run, SENSORS, method="robust")
    channels = {n: run[n] for n in SENSORS}
    want = sideslip.estimate(Recording(run.t, channels), method="robust", noise=NOISE)
    assert_equal_estimates(got, want)
    assert not got.metadata["gnss"]


def multirate_signals(rec: Recording, rng: np.random.Generator) -> list[Signal]:
    """The run's sensors at their own rates, with jittered stamps: steer 50 Hz, IMU 200 Hz
    (interpolated from the 100 Hz run), wheels 100 Hz."""
    rates = {"steer": 50.0, "yaw_rate": 200.0, "ax": 200.0, "ay": 200.0,
             "omega_rl": 100.0, "omega_rr": 100.0}
    out = []
    for name, rate in rates.items():
        n = int(rec.duration * rate)
        t = 0.003 + np.arange(n) / rate + rng.uniform(-0.1, 0.1, n) / rate
        out.append(Signal(name=name, t=t, values=np.interp(t, rec.t, rec[name])))
    return out


def push_signals(est: OnlineEstimator, arrivals: list[tuple[float, str, float]]) -> Estimates:
    rows = [est.push(t, **{name: v}) for t, name, v in arrivals]
    rows.append(est.close())
    return Estimates.concatenate([r for r in rows if r is not None])


def test_multirate_channels_equal_the_resampled_batch_estimate(run):
    """Each channel at its own rate and jitter, the arrivals shuffled within 5 ms (out of
    order, never late): the estimates of the resampler's grid of the same samples."""
    rng = np.random.default_rng(0)
    signals = multirate_signals(run, rng)
    grid = resample(signals, rate=100.0, max_gap=0.1, required=SENSORS, where="test")
    want = sideslip.estimate(Recording(grid.t, grid.channels), method="ekf", noise=NOISE)
    arrivals = [(float(t), s.name, float(v))
                for s in signals for t, v in zip(s.t, s.values, strict=True)]
    arrival_time = np.array([a[0] for a in arrivals]) + rng.uniform(0, 0.005, len(arrivals))
    arrivals = [arrivals[i] for i in np.argsort(arrival_time)]
    est = OnlineEstimator("punto", method="ekf", noise=NOISE)
    got = push_signals(est, arrivals)
    assert_equal_estimates(got, want)  # the grid's end too: the earliest last sample
    assert est.counts["out_of_order"] > 5 and est.counts["late"] == 0


def test_a_duplicate_replaces_the_waiting_sample_and_a_late_one_is_dropped(run):
    names = SENSORS
    clean, _ = online(run, names, method="ekf")
    est = OnlineEstimator("punto", method="ekf", noise=NOISE)
    rows = []
    for k, t in enumerate(run.t):
        sample = {n: float(run[n][k]) for n in names}
        if k == 300:  # a wrong yaw rate, then the right one at the same stamp: the last counts
            assert est.push(float(t), yaw_rate=1.0) is None
            rows.append(est.push(float(t), **sample))
        elif k == 400:  # a sample of a step already taken: dropped
            rows.append(est.push(float(t), **sample))
            rows.append(est.push(float(run.t[k - 5]), yaw_rate=5.0))
        else:
            rows.append(est.push(float(t), **sample))
    rows.append(est.close())
    got = Estimates.concatenate([r for r in rows if r is not None])
    assert_equal_estimates(got, clean, tol=0.0)
    assert est.counts["duplicates"] == 1 and est.counts["late"] == 1
    assert est.status()["yaw_rate"].late == 1


def test_a_silent_channel_makes_the_steps_stale_after_its_watchdog(run):
    """The yaw rate stops for 2 s: the other channels' steps wait for it up to the watchdog,
    then go on, not valid and reason stale, one row per step; it speaks again and the steps
    are valid again."""
    est = OnlineEstimator("punto", method="ekf", noise=NOISE, watchdog=0.3)
    silent = (run.t >= 3.0) & (run.t < 5.0)
    got, waited = [], []
    for k, t in enumerate(run.t):
        sample = {n: float(run[n][k]) for n in SENSORS if not (silent[k] and n == "yaw_rate")}
        rows = est.push(float(t), **sample)
        if rows is not None:
            got.append(rows)
            waited.append(float(t) - rows.t[0])
    got.append(est.close())
    out = Estimates.concatenate([r for r in got if r is not None])
    assert len(out) == len(run)  # every step, none twice
    np.testing.assert_allclose(out.t, run.t, atol=1e-9)
    lost = out["reason"] == STALE
    # stale from the watchdog on (a 0.1 s gap threshold's worth of steps interpolate across)
    assert lost[(run.t > 3.35) & (run.t < 5.0)].all()
    assert not lost[run.t < 3.0].any() and not lost[run.t > 5.05].any()
    assert (out.valid[lost] == 0).all()
    assert max(waited) == pytest.approx(0.3, abs=0.02)  # nothing waited longer than the watchdog
    assert out.valid[run.t > 6.5].all()
    assert est.counts["stale"] == int(lost.sum())
    assert est.status()["yaw_rate"].age == pytest.approx(0.0, abs=1e-9)


def test_a_silent_steer_is_a_gap_and_stale(run):
    est = OnlineEstimator("punto", method="ekf", noise=NOISE, watchdog={"steer": 0.2})
    rows = []
    for k, t in enumerate(run.t):
        names = [n for n in SENSORS if not (n == "steer" and 3.0 <= t < 4.0)]
        rows.append(est.push(float(t), **{n: float(run[n][k]) for n in names}))
    out = Estimates.concatenate([r for r in rows if r is not None])
    window = (out.t > 3.3) & (out.t < 4.0)
    assert (out["reason"][window] == STALE).all() and (out.valid[window] == 0).all()
    assert np.isfinite(out["beta"]).all()


def test_a_clock_jump_restarts_the_run_without_a_flood_of_steps(run):
    """openpilot once saw a 472 000 s jump: the run so far is closed and a new one starts at
    the new time, from the filter's start; no step is made for the jumped time."""
    jump = 472_000.0
    est = OnlineEstimator("punto", method="ekf", noise=NOISE)
    rows = []
    for k, t in enumerate(run.t):
        shifted = float(t) + (jump if t >= 4.0 else 0.0)
        rows.append(est.push(shifted, **{n: float(run[n][k]) for n in SENSORS}))
    rows.append(est.close())
    out = Estimates.concatenate([r for r in rows if r is not None])
    assert len(out) == len(run) and est.counts["clock_jumps"] == 1
    after = out.t >= jump
    assert after.sum() == (run.t >= 4.0).sum()
    # the new run starts afresh: its first steps settle (not valid), then it is valid again
    assert out.valid[after][0] == 0 and out.valid[after][-100:].all()
    part = run.t >= 4.0
    alone = sideslip.estimate(Recording(run.t[part] + jump, {n: run[n][part] for n in SENSORS}),
                              method="ekf", noise=NOISE)
    np.testing.assert_allclose(out["beta"][after], alone["beta"], rtol=0, atol=1e-9)


def test_a_backward_clock_jump_also_restarts(run):
    est = OnlineEstimator("punto", method="ekf", noise=NOISE)
    n = 0
    for k, t in enumerate(run.t):
        shifted = float(t) - (3.0 if t >= 4.0 else 0.0)
        rows = est.push(shifted, **{c: float(run[c][k]) for c in SENSORS})
        n += 0 if rows is None else len(rows)
    assert est.counts["clock_jumps"] == 1 and est.counts["late"] == 0
    assert n >= len(run) - 2


def test_sensor_offsets_are_removed_as_estimate_removes_them(run):
    biased = run.with_channels({"yaw_rate": run["yaw_rate"] + math.radians(0.8),
                                "ay": run["ay"] + 0.3})
    sensors = Sensors(gyro_bias=math.radians(0.8), accel_bias_y=0.3)
    got, _ = online(biased, SENSORS, method="ekf", sensors=sensors)
    channels = {n: biased[n] for n in SENSORS}
    with pytest.warns(UserWarning, match="offsets of sensors removed"):
        want = sideslip.estimate(Recording(run.t, channels), method="ekf", noise=NOISE,
                                 sensors=sensors)
    assert_equal_estimates(got, want)


@pytest.fixture(scope="module")
def steer_offset_run() -> Recording:
    """tests/test_offsets.py's steer-offset cell: paper-sine with a 0.5 deg steer offset."""
    return sideslip.simulate("paper-sine", seed=3,
                             noise=dataclasses.replace(NoiseSpec(), steer_bias=math.radians(0.5)))


@pytest.mark.parametrize("names", [SENSORS, SENSORS + POSE])
def test_the_offsets_are_learned_as_the_batch_learns_them(steer_offset_run, names):
    """The live path learns the offsets with the batch's kernel, window by window as the
    samples arrive: the same rows, offset columns included, to 1e-9 (the grid's times,
    t0 + k / rate, differ from the log's in their last bits), the learned steer offset
    applied; off, none learned, as the batch's off."""
    got, est = online(steer_offset_run, names, method="ekf")
    want = sideslip.estimate(steer_offset_run.select(names), method="ekf", noise=NOISE)
    assert_equal_estimates(got, want)
    assert set(got.columns) >= {"steer_offset", "steer_offset_std", "yaw_rate_bias",
                                "yaw_rate_bias_std", "ay_offset", "ay_offset_std"}
    truth = math.radians(0.5)
    assert abs(got["steer_offset"][-1] - truth) < 3.0 * got["steer_offset_std"][-1]
    found = est.offsets
    assert found is not None and found.applied[-1, 0] == got["steer_offset"][-1]
    assert note(found) == want.metadata["offsets"]["note"]
    assert got.metadata["offsets"] == {"mode": "online"}
    off, est_off = online(steer_offset_run, names, method="ekf", offsets="off")
    assert "steer_offset" not in off.columns and est_off.offsets is None
    assert off.metadata["offsets"] == {"mode": "off"}
    assert_equal_estimates(off, sideslip.estimate(steer_offset_run.select(names), method="ekf",
                                                  noise=NOISE, offsets="off"))
    # the offset learned is what takes beta back: off, the 0.5 deg steer offset costs beta
    assert (sideslip.evaluate(got, steer_offset_run).values["beta_rmse_deg"]
            < sideslip.evaluate(off, steer_offset_run).values["beta_rmse_deg"])


def test_a_sensors_file_offset_is_not_learned_live(steer_offset_run):
    """An offset a sensors file gives wins (0 included), as in the batch: not learned, its
    column 0; the others still are."""
    sensors = Sensors(steer_bias=math.radians(0.5))
    got, est = online(steer_offset_run, SENSORS, method="ekf", sensors=sensors)
    with pytest.warns(UserWarning, match="offsets of sensors removed"):
        want = sideslip.estimate(steer_offset_run.select(SENSORS), method="ekf", noise=NOISE,
                                 sensors=sensors)
    assert_equal_estimates(got, want)
    assert (got["steer_offset"] == 0.0).all() and est.offsets is not None
    assert est.offsets.learned == (False, True, True)


@pytest.mark.parametrize("ratio", [15.0, [[5.0, 18.0], [30.0, 14.0]]])
def test_a_steering_wheel_angle_with_its_ratio_equals_the_batch_estimate(run, ratio):
    """A car's bus gives the steering-wheel angle: converted with the ratio at the speed
    measured at each step, as sideslip.estimate converts a log's."""
    channels = {n: run[n] for n in SENSORS if n != "steer"}
    channels["steering_wheel"] = 15.0 * run["steer"]
    rec = Recording(run.t, channels, metadata={"steering_ratio": ratio})
    got, _ = online(rec, tuple(channels), method="ekf", steering_ratio=ratio)
    with pytest.warns(UserWarning, match="road-wheel angle from steering_wheel"):
        want = sideslip.estimate(rec, method="ekf", noise=NOISE)
    assert_equal_estimates(got, want)


def test_a_steering_wheel_angle_without_a_ratio_is_a_one_line_error(run):
    est = OnlineEstimator("punto", method="ekf")
    with pytest.raises(SideslipError, match="'steering_wheel' needs the steering ratio"):
        est.push(0.0, steering_wheel=0.1, yaw_rate=0.0, ax=0.0, ay=0.0, vx=15.0)


@pytest.mark.parametrize(("kwargs", "push", "message"), [
    ({}, {"yawrate": 0.1}, "unknown channel 'yawrate'"),
    ({}, {"true_beta": 0.1}, "unknown channel 'true_beta'"),
    ({}, {"ay": math.nan}, "channel 'ay' at 0.0 s is nan"),
])
def test_bad_samples_are_one_line_errors(kwargs, push, message):
    est = OnlineEstimator("punto", method="ekf", **kwargs)
    with pytest.raises(SideslipError, match=message):
        est.push(0.0, steer=0.0, **push)
    assert "steer" not in est.status()  # nothing of a refused push is taken


def test_bad_settings_and_use_after_close_are_one_line_errors():
    with pytest.raises(SideslipError, match="unknown method 'kalman'"):
        OnlineEstimator("punto", method="kalman")
    with pytest.raises(SideslipError, match="rate must be a positive"):
        OnlineEstimator("punto", rate=0.0)
    with pytest.raises(SideslipError, match="watchdog of 'steer' must be a positive"):
        OnlineEstimator("punto", watchdog={"steer": 0.0})
    with pytest.raises(SideslipError, match="unknown channel 'stear'"):
        OnlineEstimator("punto", watchdog={"stear": 0.2})
    with pytest.raises(SideslipError, match="clock_jump must be a positive"):
        OnlineEstimator("punto", clock_jump=math.nan)
    with pytest.raises(SideslipError, match="IMU lever arm"):
        OnlineEstimator("punto", sensors=Sensors(imu_position=(0.5, 0.0, 0.2)))
    est = OnlineEstimator("punto", method="ekf")
    with pytest.raises(SideslipError, match="not finite"):
        est.push(math.inf, ay=0.0)
    assert est.close() is None
    with pytest.raises(SideslipError, match="push after close"):
        est.push(0.0, ay=0.0)


def test_nothing_before_every_needed_channel_has_spoken():
    est = OnlineEstimator("punto", method="ekf")
    assert est.push(0.0, steer=0.0, yaw_rate=0.0, ax=0.0, ay=0.0) is None
    assert est.push(0.01, steer=0.0, yaw_rate=0.0, ax=0.0, ay=0.0, omega_rl=50.0) is None
    rows = est.push(0.02, steer=0.0, yaw_rate=0.0, ax=0.0, ay=0.0, omega_rl=50.0,
                    omega_rr=50.0)
    assert rows is not None and rows.t[0] == pytest.approx(0.02)
    assert est.status()["steer"].rate == pytest.approx(100.0)


def test_the_docstring_example_runs():
    assert doctest.testmod(sideslip.online, raise_on_error=True).attempted >= 1
