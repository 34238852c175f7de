"""Resampling: time base over the overlap, linear interpolation, gaps flagged, never bridged."""

from __future__ import annotations

import numpy as np
import pytest

from sideslip.errors import SideslipError
from sideslip.io.resample import Signal, clean, gap_mask, resample


def _lin(name: str, t: np.ndarray, slope: float = 2.0) -> Signal:
    return Signal(name=name, t=t, values=slope * t + 1.0, source=name)


def test_overlap_of_required_and_exact_linear() -> None:
    a = _lin("yaw_rate", np.arange(0.0, 5.0, 0.005))
    b = _lin("steer", np.arange(0.33, 6.0, 0.02))  # starts later, slower
    c = _lin("pos_x", np.arange(-1.0, 7.0, 0.1))  # optional, wider
    res = resample([a, b, c], rate=100.0, max_gap=0.1, required=["yaw_rate", "steer"], where="x")
    assert res.t[0] == pytest.approx(0.33) and res.t[-1] <= a.t[-1] + 1e-12
    np.testing.assert_allclose(np.diff(res.t), 0.01, atol=1e-12)
    for name in ("yaw_rate", "steer", "pos_x"):  # linear in t: interpolation is exact
        np.testing.assert_allclose(res.channels[name], 2.0 * res.t + 1.0, atol=1e-9)
    assert not res.channels["gap"].any()
    assert res.info["steer"]["rate_hz"] == pytest.approx(50.0)


def test_jitter_is_harmless() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 3.0, 0.01) + rng.uniform(-0.003, 0.003, 300)
    res = resample([Signal(name="ax", t=t, values=np.sin(t))], rate=100.0, max_gap=0.1,
                   required=["ax"], where="x")
    np.testing.assert_allclose(res.channels["ax"], np.sin(res.t), atol=2e-5)
    assert not res.channels["gap"].any()


def test_gap_mask_golden() -> None:
    samples = np.array([0.0, 0.1, 0.2, 0.6, 0.7])
    grid = np.array([0.0, 0.05, 0.2, 0.3, 0.5, 0.6, 0.65, 0.72, 0.8])
    # inside (0.2, 0.6) the bracket is 0.4 s > 0.15; beyond 0.7 gap when > 0.075 s away
    expected = [False, False, False, True, True, False, False, False, True]
    assert gap_mask(samples, grid, 0.15).tolist() == expected


def test_gap_flag_and_threshold_rules() -> None:
    t = np.concatenate([np.arange(0.0, 2.0, 0.01), np.arange(2.3, 4.0, 0.01)])
    slow = np.arange(0.0, 4.0, 0.2)  # 5 Hz: its own period is no gap
    sigs = [_lin("yaw_rate", t), _lin("pos_x", slow)]
    res = resample(sigs, rate=100.0, max_gap=0.1, required=["yaw_rate"], where="x")
    # A gyro hole flags the gyro (avail_yaw_rate = 0), not the whole filter input (gap).
    gap = res.channels["avail_yaw_rate"] < 0.5
    assert gap[(res.t > 2.0) & (res.t < 2.3)].all()
    assert not gap[(res.t < 1.99) | (res.t > 2.31)].any()
    assert not res.channels["gap"].any()
    assert res.info["pos_x"]["gap_threshold_s"] == pytest.approx(0.4)
    strict = [sigs[0], Signal(name="pos_x", t=slow, values=slow, max_gap=0.05)]
    res2 = resample(strict, rate=100.0, max_gap=0.1, required=["yaw_rate"], where="x")
    assert res2.info["pos_x"]["gap_samples"] > 300
    # A GNSS hole is counted but does not blind the filter.
    assert not res2.channels["gap"].any()
    steer = [_lin("steer", t), _lin("yaw_rate", np.arange(0.0, 4.0, 0.01))]
    res3 = resample(steer, rate=100.0, max_gap=0.1, required=["steer"], where="x")
    assert (res3.channels["gap"] > 0.5)[(res3.t > 2.0) & (res3.t < 2.3)].all()
    # the steering-wheel angle the steer is made from: its hole is the filter's gap too
    wheel = [_lin("steering_wheel", t), _lin("yaw_rate", np.arange(0.0, 4.0, 0.01))]
    res4 = resample(wheel, rate=100.0, max_gap=0.1, required=["steering_wheel"], where="x")
    lost = res4.channels["gap"] > 0.5
    assert lost[(res4.t > 2.0) & (res4.t < 2.3)].all() and not lost[res4.t < 1.99].any()


def test_previous_interpolation_and_unwrap() -> None:
    t = np.arange(0.0, 1.0, 0.1)
    flags = Signal(name="gnss_fresh", t=t, values=(np.arange(10) % 2).astype(float),
                   interpolation="previous")
    heading = Signal(name="heading", t=t, values=np.angle(np.exp(1j * (3.0 + 2.0 * t))))
    base = _lin("yaw_rate", np.arange(0.0, 1.0, 0.01))
    res = resample([base, flags, heading], rate=100.0, max_gap=0.1, required=["yaw_rate"],
                   where="x")
    assert set(np.unique(res.channels["gnss_fresh"])) == {0.0, 1.0}
    assert res.channels["gnss_fresh"][15] == 1.0  # t = 0.15 holds the sample at 0.1
    np.testing.assert_allclose(res.channels["heading"][res.t <= 0.9], 3.0 + 2.0 * res.t[
        res.t <= 0.9] - 0.0, atol=1e-9)  # no jump through +-pi


def test_clean_sorts_dedups_and_drops_nan() -> None:
    t, v = clean([0.2, 0.0, 0.1, 0.1, 0.3], [2.0, 0.0, 1.0, 1.5, np.nan])
    assert t.tolist() == [0.0, 0.1, 0.2] and v.tolist() == [0.0, 1.5, 2.0]


def test_no_overlap_and_empty() -> None:
    a, b = _lin("steer", np.arange(0.0, 1.0, 0.01)), _lin("ax", np.arange(2.0, 3.0, 0.01))
    with pytest.raises(SideslipError, match=r"x: the required channels do not overlap in time "
                                            r"\(steer 0.000..0.990 s, ax 2.000..2.990 s\)"):
        resample([a, b], rate=100.0, max_gap=0.1, required=["steer", "ax"], where="x")
    nan = Signal(name="ay", t=np.arange(3.0), values=np.full(3, np.nan), source="AccY")
    with pytest.raises(SideslipError, match=r"channel 'ay' \(AccY\) has no finite samples"):
        resample([nan], rate=100.0, max_gap=0.1, required=["ay"], where="x")


def test_renormalise_quaternion_restores_unit_norm_and_leaves_zeros() -> None:
    from sideslip.timebase import renormalise_quaternion

    # halfway between yaw 0 and yaw 90 deg, interpolated component-wise: norm cos(pi/8)-ish
    h = np.sqrt(0.5)
    ch = {"quat_w": np.array([1.0, (1.0 + h) / 2, 0.0]), "quat_x": np.zeros(3),
          "quat_y": np.zeros(3), "quat_z": np.array([0.0, h / 2, 0.0]), "ax": np.ones(3)}
    renormalise_quaternion(ch)
    norm = np.sqrt(sum(ch[q] ** 2 for q in ("quat_w", "quat_x", "quat_y", "quat_z")))
    np.testing.assert_allclose(norm[:2], 1.0, rtol=1e-15)
    assert norm[2] == 0.0                           # an all-zero sample stays zero
    np.testing.assert_allclose(2 * np.arctan2(ch["quat_z"][1], ch["quat_w"][1]), np.pi / 4)
    np.testing.assert_array_equal(ch["ax"], 1.0)    # other channels untouched
    partial = {"quat_w": np.array([2.0])}
    renormalise_quaternion(partial)                 # not all four: nothing to do
    assert partial["quat_w"][0] == 2.0
