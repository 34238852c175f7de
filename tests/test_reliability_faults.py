"""Sensor faults: injected with sideslip.sim.faults, caught or masked by the EKF, recovered from.

Spikes are rejected by the EKF's innovation gate (reason ``outlier``) and leave beta at its
fault-free accuracy; dropouts (availability flags) and stuck sensors (found by
``sideslip.io.validate.flag_stuck`` inside ``sideslip.estimate``) are masked (``dropout``) or
predicted through (``gap`` for the steer); after every fault the filter is back at its
fault-free accuracy. Figures of each case: docs/reliability.md.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import sideslip
from sideslip.errors import SideslipError
from sideslip.estimates import Estimates
from sideslip.estimators.paper_ekf import Reason
from sideslip.recording import Recording
from sideslip.sim.faults import KINDS, inject

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def clean() -> Recording:
    return sideslip.simulate("paper-sine", seed=1)


@pytest.fixture(scope="module")
def clean_est(clean: Recording) -> Estimates:
    return sideslip.estimate(clean, method="ekf")


def _err_deg(est: Estimates, rec: Recording) -> np.ndarray:
    return np.degrees(est["beta"] - rec["true_beta"])


def _rmse(err: np.ndarray, mask: np.ndarray) -> float:
    return float(np.sqrt(np.mean(err[mask] ** 2)))


def _run(rec: Recording) -> tuple[Estimates, list[str]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        est = sideslip.estimate(rec, method="ekf")
    assert len(est) == len(rec)
    assert np.all(np.isfinite(est.to_pandas().to_numpy(dtype=float)))
    return est, [str(w.message) for w in caught]


# --- the injector ---------------------------------------------------------------------------
@pytest.mark.parametrize("kind", KINDS)
def test_inject_changes_only_the_window_of_one_channel(clean: Recording, kind: str) -> None:
    out = inject(clean, "yaw_rate", kind, 3.0, 0.5, 0.2, rng=np.random.default_rng(1))
    window = (clean.t >= 3.0) & (clean.t < 3.5)
    changed = out["yaw_rate"] != clean["yaw_rate"]
    assert not changed[~window].any() and changed[window].sum() >= window.sum() - 1
    for name in clean.names:
        if name != "yaw_rate":
            np.testing.assert_array_equal(out[name], clean[name])
    assert out.metadata["faults"][-1] == {"channel": "yaw_rate", "kind": kind, "t_start": 3.0,
                                          "duration": 0.5, "magnitude": 0.2, "samples": 50}
    if kind == "dropout":
        assert np.all(out["avail_yaw_rate"][window] == 0) and np.all(
            out["avail_yaw_rate"][~window] == 1)
        assert np.all(out["yaw_rate"][window] == clean["yaw_rate"][np.argmax(window) - 1])
    else:
        assert "avail_yaw_rate" not in out
    if kind == "stuck":
        assert np.ptp(out["yaw_rate"][window]) == 0.0
    if kind in ("spike", "bias_step"):
        np.testing.assert_allclose((out["yaw_rate"] - clean["yaw_rate"])[window], 0.2)


def test_a_zero_duration_spike_is_one_sample(clean: Recording) -> None:
    out = inject(clean, "ay", "spike", 2.005, 0.0, 5.0)
    diff = out["ay"] - clean["ay"]
    assert np.count_nonzero(diff) == 1 and diff[201] == pytest.approx(5.0)


def test_dropout_of_steer_is_a_gap(clean: Recording) -> None:
    out = inject(clean, "steer", "dropout", 3.0, 0.2)
    assert out["gap"].sum() == 20


@pytest.mark.parametrize(("args", "message"), [
    (("yaw_rate", "melt", 1.0, 1.0), "unknown fault kind 'melt'"),
    (("lidar", "spike", 1.0, 1.0), "missing channel 'lidar'"),
    (("true_beta", "spike", 1.0, 1.0), "'true_beta' is not a sensor"),
    (("yaw_rate", "spike", 100.0, 1.0), "holds no sample"),
    (("yaw_rate", "spike", 1.0, -1.0), "duration must be >= 0"),
    (("yaw_rate", "spike", 1.0, 1.0, math.nan), "magnitude must be finite"),
    (("pos_x", "dropout", 1.0, 1.0), "'pos_x' has no availability flag"),
])
def test_bad_faults_are_one_line_errors(clean: Recording, args: tuple, message: str) -> None:
    with pytest.raises(SideslipError, match=message) as info:
        inject(clean, *args)
    assert "\n" not in str(info.value)


# --- the estimator against each fault ------------------------------------------------------
def test_spikes_are_rejected_and_beta_stays_at_its_fault_free_level(
        clean: Recording, clean_est: Estimates) -> None:
    rec = clean
    times = [2.003 + k for k in range(6)]
    for k, t0 in enumerate(times):
        rec = inject(rec, "yaw_rate" if k % 2 == 0 else "ay", "spike", t0, 0.0,
                     30 * DEG if k % 2 == 0 else 8.0)
    est, _ = _run(rec)
    hit = np.searchsorted(rec.t, times)
    assert np.all(est["reason"][hit] == Reason.OUTLIER) and est.valid[hit].all()
    assert np.all(est.extras["rejected"][hit].sum(axis=1) == 1)
    both = est.valid & clean_est.valid
    base = _rmse(_err_deg(clean_est, clean), both)
    assert _rmse(_err_deg(est, clean), both) <= 1.05 * base + 0.005
    assert np.max(np.abs(_err_deg(est, clean)[both])) <= np.max(
        np.abs(_err_deg(clean_est, clean)[both])) + 0.02


@pytest.mark.parametrize(("channel", "kind", "magnitude", "reasons", "warned"), [
    ("yaw_rate", "dropout", 0.0, {Reason.DROPOUT}, None),
    ("ay", "dropout", 0.0, {Reason.DROPOUT}, None),
    ("omega_rl", "dropout", 0.0, {Reason.DROPOUT}, None),
    ("steer", "dropout", 0.0, {Reason.GAP}, None),
    ("yaw_rate", "stuck", 0.0, {Reason.DROPOUT}, "yaw_rate: exactly constant"),
    ("ay", "stuck", 0.0, {Reason.DROPOUT}, "ay: exactly constant"),
    ("ax", "stuck", 0.0, {Reason.DROPOUT}, "ax: exactly constant"),
    ("omega_rr", "stuck", 0.0, {Reason.DROPOUT}, "omega_rr: exactly constant"),
])
def test_dropouts_and_stuck_sensors_are_flagged_and_the_filter_recovers(
        clean: Recording, clean_est: Estimates, channel: str, kind: str, magnitude: float,
        reasons: set[Reason], warned: str | None) -> None:
    t0, duration = 4.0, (0.5 if channel == "steer" else 1.5)
    rec = inject(clean, channel, kind, t0, duration, magnitude)
    est, caught = _run(rec)
    window = (rec.t >= t0) & (rec.t < t0 + duration)
    assert set(np.unique(est["reason"][window]).astype(int)) <= {int(r) for r in reasons}
    if Reason.GAP in reasons:
        assert not est.valid[window].any()
    if warned is not None:
        assert any(warned in w and "stuck sensor?" in w for w in caught)
        assert any(warned in w for w in est.metadata["warnings"])
    else:
        assert not any("stuck" in w for w in caught)  # an already flagged dropout is not "found"
    err, base = _err_deg(est, clean), _err_deg(clean_est, clean)
    during = window & est.valid & clean_est.valid
    if during.any():
        assert _rmse(err, during) < 0.3  # deg: masked, not corrupted
    after = (rec.t > t0 + duration + 1.0) & est.valid & clean_est.valid
    assert est.valid[rec.t > t0 + duration + 1.0].all()
    assert _rmse(err, after) <= 1.1 * _rmse(base, after) + 0.005


@pytest.mark.parametrize(("channel", "kind", "magnitude"), [
    ("yaw_rate", "bias_step", 2 * DEG),
    ("ay", "bias_step", 0.5),
    ("ay", "noise_burst", 1.0),
    ("yaw_rate", "noise_burst", 3 * DEG),
    ("omega_rl", "bias_step", 1.0),
])
def test_bias_and_noise_bursts_stay_finite_and_the_filter_recovers(
        clean: Recording, clean_est: Estimates, channel: str, kind: str,
        magnitude: float) -> None:
    t0, duration = 4.0, 2.0
    rec = inject(clean, channel, kind, t0, duration, magnitude, rng=np.random.default_rng(3))
    est, _ = _run(rec)
    err, base = _err_deg(est, clean), _err_deg(clean_est, clean)
    during = (rec.t >= t0) & (rec.t < t0 + duration) & est.valid
    assert _rmse(err, during) < 0.5  # deg: degraded at most to this (not detected)
    after = (rec.t > t0 + duration + 1.0) & est.valid & clean_est.valid
    assert _rmse(err, after) <= 1.1 * _rmse(base, after) + 0.01


# --- the stuck detector itself --------------------------------------------------------------
def test_stuck_detector_needs_the_car_moving_and_the_run_long_enough(clean: Recording) -> None:
    from sideslip.io.validate import flag_stuck

    short = inject(clean, "ay", "stuck", 4.0, 0.4)  # 40 samples < 0.5 s
    assert flag_stuck(short) == (short, [])
    long = inject(clean, "ay", "stuck", 4.0, 0.6)
    out, found = flag_stuck(long)
    assert len(found) == 1 and found[0].startswith("ay: exactly constant")
    window = (clean.t >= 3.99) & (clean.t < 4.6)
    np.testing.assert_array_equal(out["avail_ay"] == 0, window)
    parked = long.with_channels({"omega_rl": np.zeros(len(long)),
                                 "omega_rr": np.zeros(len(long))})
    assert flag_stuck(parked)[1] == []  # standing still: a constant sensor is normal
    dead = inject(clean, "omega_rl", "bias_step", 4.0, 1.0, 0.0)
    dead = dead.with_channels({"omega_rl": np.where(window, 0.0, dead["omega_rl"])})
    assert flag_stuck(dead)[1][0].startswith("omega_rl: exactly constant (0)")


def test_a_noise_free_simulation_is_not_stuck() -> None:
    import dataclasses

    from sideslip.params.noise import NoiseSpec

    zero = NoiseSpec(**{f.name: 0.0 for f in dataclasses.fields(NoiseSpec)
                        if f.name.endswith("_std")})
    rec = sideslip.simulate("step", noise=zero)  # exactly 0 yaw rate on the straight
    est, caught = _run(rec)
    assert not any("stuck" in w for w in caught)
    assert not np.any(est["reason"] == Reason.DROPOUT)
