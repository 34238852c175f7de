"""Metrics against hand-computed values on synthetic estimates."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import norm

from sideslip.errors import SideslipError
from sideslip.estimates import ESTIMATE_COLUMNS, Estimates
from sideslip.metrics import chi2_mean_bounds, evaluate, max_abs, rmse
from sideslip.params import load_vehicle
from sideslip.recording import Recording

PUNTO = load_vehicle("punto")


def _pair(n: int = 2000, err: float = 0.01, std: float = 0.01, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    true_beta = 0.02 * np.sin(t)
    rec = Recording(t=t, channels={
        "steer": 0.05 * np.sin(t), "yaw_rate": 0.1 * np.sin(t), "ax": np.zeros(n),
        "ay": np.zeros(n), "vx": np.full(n, 15.0), "true_beta": true_beta,
        "true_vy": 15.0 * np.tan(true_beta)})
    cols = {c: np.zeros(n) for c in ESTIMATE_COLUMNS}
    cols.update(t=t, beta=true_beta + err * rng.standard_normal(n), beta_std=np.full(n, std),
                vx=np.full(n, 15.0), valid=np.ones(n))
    cols["vy"] = 15.0 * np.tan(cols["beta"])
    return Estimates(columns=cols, metadata={"method": "synthetic"}), rec


def test_rmse_and_max_by_hand() -> None:
    assert rmse(np.array([3.0, -4.0])) == pytest.approx(np.sqrt(12.5))
    assert max_abs(np.array([3.0, -4.0])) == 4.0
    assert np.isnan(rmse(np.array([])))


def test_chi2_mean_bounds_approach_the_normal_limit() -> None:
    # mean of N chi2(n) ~ n +- 1.96 sqrt(2 n / N) for large N
    lo, hi = chi2_mean_bounds(8, 100000)
    half = norm.ppf(0.975) * np.sqrt(2 * 8 / 100000)
    assert lo == pytest.approx(8 - half, rel=1e-3)
    assert hi == pytest.approx(8 + half, rel=1e-3)


def test_consistent_gaussian_error_scores_as_consistent() -> None:
    est, rec = _pair(n=20000, err=0.01, std=0.01)
    m = evaluate(est, rec, PUNTO)
    assert m["beta_rmse_deg"] == pytest.approx(np.degrees(0.01), rel=0.03)
    # P(|e| <= 2 sigma) = 0.9545 for a Gaussian
    assert m["beta_coverage_2sigma"] == pytest.approx(0.9545, abs=0.01)
    assert m["beta_nees_mean"] == pytest.approx(1.0, abs=0.05)


def test_overconfident_filter_is_caught() -> None:
    est, rec = _pair(err=0.01, std=0.002)
    m = evaluate(est, rec, PUNTO)
    assert m["beta_coverage_2sigma"] < 0.5
    assert m["beta_nees_mean"] > 10


def test_baselines_scored_on_the_same_samples() -> None:
    est, rec = _pair()
    m = evaluate(est, rec, PUNTO)
    # zero baseline RMSE = RMS of the truth = 0.02 / sqrt(2) rad over whole periods (~3 here)
    expected = np.degrees(rmse(rec["true_beta"]))
    assert m.baselines["zero"]["beta_rmse_deg"] == pytest.approx(expected, rel=1e-9)
    assert set(m.baselines) == {"zero", "linear_steer", "linear_yaw_rate"}
    assert "RMSE deg" in m.table()


def test_invalid_samples_are_excluded() -> None:
    est, rec = _pair(err=0.0)
    beta = est["beta"].copy()
    beta[:100] += 1.0
    valid = np.ones(len(est))
    valid[:100] = 0
    m = evaluate(est.with_columns({"beta": beta, "valid": valid}), rec, PUNTO)
    assert m["beta_max_deg"] < 1e-9
    assert m["valid_fraction"] == pytest.approx(0.95)


def test_errors() -> None:
    est, rec = _pair()
    with pytest.raises(SideslipError, match="missing channel 'true_beta'"):
        evaluate(est, rec.select(["steer", "yaw_rate", "ax", "ay", "vx"]), PUNTO)
    later = Recording(t=rec.t + 100.0, channels=rec.channels, source="later.csv")
    with pytest.raises(SideslipError, match=r"^est.csv and later.csv do not overlap in time: "
                                            r"the estimates span 0.000..19.990 s, the recording "
                                            r"100.000..119.990 s: not the same run") as info:
        evaluate(est, later, PUNTO, name="est.csv")
    assert "\n" not in str(info.value)


# --- matching by time, not by row count ----------------------------------------------------
def _ramp(n: int = 1000, slope: float = 0.02):
    """A recording at 100 Hz whose true beta is a ramp (linear interpolation is exact on it),
    and a function giving estimates at any times whose error is known: +err before 4 s,
    -3 err after."""
    t = np.arange(n) * 0.01
    rec = Recording(t=t, channels={
        "steer": 0.01 * t, "yaw_rate": 0.02 * t, "ax": np.zeros(n), "ay": np.zeros(n),
        "vx": np.full(n, 15.0), "true_beta": slope * t}, source="run.csv")

    def estimates_at(times: np.ndarray, err: float = 0.001, shift: float = 0.0,
                     **meta: object) -> Estimates:
        """Rows at ``times``; on the recording's clock they are at ``times + shift``."""
        clock = times + shift
        error = np.where(clock < 4.0, err, -3.0 * err)
        cols = {c: np.zeros(times.size) for c in ESTIMATE_COLUMNS}
        cols.update(t=times, beta=slope * clock + error, beta_std=np.full(times.size, 0.01),
                    vx=np.full(times.size, 15.0), valid=np.ones(times.size))
        return Estimates(columns=cols, metadata={"method": "synthetic", **meta})

    return rec, estimates_at


def _rms_deg(x: np.ndarray) -> float:
    return float(np.degrees(np.sqrt(np.mean(np.square(x)))))


def test_a_sub_range_is_scored_on_its_own_samples() -> None:
    rec, at = _ramp()
    t = rec.t[300:700]  # 3.00 .. 6.99 s: 100 rows at +1 mrad, 300 at -3 mrad
    m = evaluate(at(t), rec, PUNTO)
    expected = np.sqrt((100 * 0.001**2 + 300 * 0.003**2) / 400)
    assert m["beta_rmse_deg"] == pytest.approx(np.degrees(expected), rel=1e-9)
    assert m.info["samples"] == 400 and m.info["unmatched_rows"] == 0
    # the zero baseline on the same 400 samples: the RMS of the truth there
    assert m.baselines["zero"]["beta_rmse_deg"] == pytest.approx(_rms_deg(0.02 * t), rel=1e-9)


def test_half_the_rate_is_scored_at_its_own_times() -> None:
    rec, at = _ramp()
    t = rec.t[::2]  # 50 Hz on the same clock: 200 rows before 4 s, 300 after
    m = evaluate(at(t), rec, PUNTO)
    expected = np.sqrt((200 * 0.001**2 + 300 * 0.003**2) / 500)
    assert m["beta_rmse_deg"] == pytest.approx(np.degrees(expected), rel=1e-9)
    assert m.info["samples"] == m.info["valid"] == 500
    assert m["valid_fraction"] == 1.0


def test_off_grid_estimates_get_the_interpolated_truth() -> None:
    """50 Hz half a 100 Hz sample off the recording's grid, with no error: interpolating the
    ramp is exact; the nearest sample would be 5 ms = 0.1 mrad off, a count match far worse."""
    rec, at = _ramp()
    t = rec.t[:-1:2] + 0.005
    m = evaluate(at(t, err=0.0), rec, PUNTO)
    assert m["beta_rmse_deg"] < 1e-9
    assert m.info["samples"] == t.size


def test_rows_outside_the_recording_or_in_a_hole_are_not_scored() -> None:
    rec, at = _ramp()
    keep = (rec.t < 5.0) | (rec.t >= 6.0)  # a 1 s hole in the recording
    holed = Recording(t=rec.t[keep], channels={k: v[keep] for k, v in rec.channels.items()},
                      source="run.csv")
    t = np.arange(200, 1200) * 0.01  # 2 .. 12 s; the recording ends at 9.99 s
    m = evaluate(at(t), holed, PUNTO)
    inside = (t <= 4.99 + 1e-9) | ((t >= 6.0 - 1e-9) & (t <= 9.99 + 1e-9))
    assert m.info["samples"] == int(inside.sum()) == 700
    assert m.info["unmatched_rows"] == 300
    err = np.where(t[inside] < 4.0, 0.001, -0.003)
    assert m["beta_rmse_deg"] == pytest.approx(_rms_deg(err), rel=1e-9)


def test_time_offsets_put_the_estimates_on_the_recording_clock() -> None:
    """Estimates of a ROS log (t from 0, time_offset the Unix time of t = 0) against a truth
    whose t is the Unix time, and against one read from the same log (the same offset)."""
    rec, at = _ramp()
    unix = 1_700_000_000.0
    # its t = 0 is the truth's 2 s
    est = at(rec.t[200:900] - 2.0, shift=2.0, time_offset=unix + 2.0)
    on_unix = Recording(t=rec.t + unix, channels=rec.channels, source="unix.csv")
    m = evaluate(est, on_unix, PUNTO)
    t = rec.t[200:900]
    expected = _rms_deg(np.where(t < 4.0, 0.001, -0.003))
    assert m["beta_rmse_deg"] == pytest.approx(expected, rel=1e-6)
    assert m.info["samples"] == 700 and m.info["time_shift_s"] == pytest.approx(unix + 2.0)
    # the truth read from the same log: t from 0 with its own time_offset
    same = Recording(t=rec.t, channels=rec.channels, source="same.parquet",
                     metadata={"time_offset": unix})
    m2 = evaluate(est, same, PUNTO)
    assert m2["beta_rmse_deg"] == pytest.approx(expected, rel=1e-6)
    assert m2.info["time_shift_s"] == pytest.approx(2.0)
    # estimates without an offset are on the recording's own clock
    m3 = evaluate(at(rec.t), same, PUNTO)
    assert m3.info["time_shift_s"] == 0.0 and m3.info["samples"] == len(rec)


def test_method_unknown_is_said() -> None:
    rec, at = _ramp()
    est = at(rec.t)
    bare = Estimates(columns=est.columns, metadata={})
    assert evaluate(bare, rec, PUNTO).info["method"] == "unknown method"
