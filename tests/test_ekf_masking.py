"""Measurement availability, the innovation gate, gaps and reason codes of the paper's EKF.

Model-matched synthetic truth (``test_ekf_synthetic``): without faults the filter's beta error
stays below ~0.05 deg, so anything a fault leaves behind is visible. ``test_ekf_kernels.py``
checks that the kernels give the numbers of the numpy reference (``naive_ekf.py``).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from recordings import synthetic_recording
from sideslip.estimators import EkfConfig, PaperEKF, Reason, run_ekf
from sideslip.estimators.ekf_params import MAX_OUTLIER_TIME, SETTLE_TIME
from sideslip.estimators.paper_ekf import (
    REASON_CODES,
    availability,
    hold_last,
    reason_names,
)
from sideslip.metrics import chi2_mean_bounds
from sideslip.params import load_vehicle
from sideslip.recording import CHANNEL_UNITS, Recording

VEHICLE = load_vehicle("punto")


@functools.cache
def _sine() -> Recording:
    return synthetic_recording(rate=100.0, duration=8.0, seed=0)


@functools.cache
def _clean():
    return run_ekf(_sine(), VEHICLE)


def _beta_err_deg(est, rec: Recording) -> np.ndarray:
    return np.degrees(est["beta"] - rec["true_beta"])


def test_gyro_and_accelerometer_spikes_are_rejected() -> None:
    """+50 deg/s on the gyro for one sample (50 sigma) and +10 m/s^2 on ay (10 sigma)."""
    rec = _sine()
    k_r, k_ay = 300, 500
    yaw_rate = rec["yaw_rate"].copy()
    yaw_rate[k_r] += math.radians(50.0)
    ay = rec["ay"].copy()
    ay[k_ay] += 10.0
    spiked = rec.with_channels({"yaw_rate": yaw_rate, "ay": ay})
    est = run_ekf(spiked, VEHICLE)
    clean = _clean()
    names = reason_names(est)
    assert names[k_r] == "outlier" and names[k_ay] == "outlier"
    assert est["reason"][k_r] == Reason.OUTLIER and est.valid[k_r] and est.valid[k_ay]
    rejected = est.extras["rejected"]
    np.testing.assert_array_equal(rejected[k_r], [True, False, False, False])
    np.testing.assert_array_equal(rejected[k_ay], [False, False, False, True])
    assert rejected.sum() == 2  # nothing else rejected
    np.testing.assert_array_equal(est.extras["used"][k_r], [False, True, True, True])
    # the other outputs of a spiked sample are still used; beta stays within its normal error
    assert np.abs(_beta_err_deg(est, rec)[est.valid]).max() < 0.06
    assert np.abs(np.degrees(est["beta"] - clean["beta"])).max() < 0.02
    # without the gate the gyro spike alone moves beta by ~0.1 deg
    ungated = run_ekf(spiked, VEHICLE, config=EkfConfig(gate_sigma=0.0))
    assert np.abs(np.degrees(ungated["beta"] - clean["beta"])).max() > 0.05


def test_gap_is_prediction_only_and_recovers() -> None:
    rec = _sine()
    gap = np.zeros(len(rec))
    gap[400:450] = 1.0  # 0.5 s of nothing
    est = run_ekf(rec.with_channels({"gap": gap}), VEHICLE)
    inside = slice(400, 450)
    assert np.all(est["reason"][inside] == Reason.GAP)
    assert not est.valid[inside].any()
    assert not est.extras["used"][inside].any()
    assert np.all(est["nis"][inside] == 0.0) and np.all(est.extras["innovations"][inside] == 0.0)
    # prediction only: the uncertainty grows through the gap
    assert est["vy_std"][449] > 1.5 * est["vy_std"][399]
    assert est["fy_fl_std"][449] > 2.0 * est["fy_fl_std"][399]
    assert np.all(np.diff(est["fy_fl_std"][inside]) > 0.0)
    # re-acquisition as long as the gap, at most SETTLE_TIME; then valid and accurate again
    settle = int(round(SETTLE_TIME * 100))
    after = slice(450, 450 + settle)
    assert np.all(est["reason"][after] == Reason.SETTLING) and not est.valid[after].any()
    assert est.valid[450 + settle:].all()
    assert not est.extras["rejected"].any()
    assert np.abs(_beta_err_deg(est, rec)[450 + settle:]).max() < 0.06
    # a one-sample dropout costs one sample
    gap1 = np.zeros(len(rec))
    gap1[600] = 1.0
    one = run_ekf(rec.with_channels({"gap": gap1}), VEHICLE)
    assert one["reason"][600] == Reason.GAP and one["reason"][601] == Reason.SETTLING
    assert one.valid[602:].all()


def test_long_gap_parks_then_restarts() -> None:
    rec = _sine()
    gap = np.zeros(len(rec))
    gap[300:500] = 1.0  # 2 s > max_blind_time
    est = run_ekf(rec.with_channels({"gap": gap}), VEHICLE)
    assert np.all(est["reason"][300:500] == Reason.GAP) and not est.valid[300:500].any()
    # parked once blind for max_blind_time: kinematic beta, covariance P0
    assert est["fy_fl"][450] == 0.0
    assert est["reason"][500] == Reason.SETTLING
    assert est.valid[530:].all()
    assert np.abs(_beta_err_deg(est, rec)[530:]).max() < 0.06


def test_dropped_outputs_keep_the_filter_valid_and_consistent() -> None:
    """20 % of the samples of each output masked at random: the rest are used, valid, and the
    NIS per degree of freedom of the used outputs is what it is without masking."""
    rec = _sine()
    rng = np.random.default_rng(1)
    avail = rng.random((len(rec), 4)) > 0.2
    channels = {name: avail[:, i].astype(float) for i, name in
                enumerate(("avail_yaw_rate", "avail_vx", "avail_ax", "avail_ay"))}
    masked = rec.with_channels(channels)
    assert all(CHANNEL_UNITS[name] == "-" for name in channels)
    np.testing.assert_array_equal(availability(masked), avail)
    est = run_ekf(masked, VEHICLE)
    v = est.valid
    assert v[50:].all()
    used = est.extras["used"]
    np.testing.assert_array_equal(used[v], avail[v])  # nothing gated
    partial = v & ~avail.all(axis=1) & avail.any(axis=1)
    assert np.all(est["reason"][partial] == Reason.DROPOUT)
    assert np.sqrt(np.mean(_beta_err_deg(est, rec)[v] ** 2)) < 0.05
    # NIS: chi-square with (number of used outputs) dof; compare per dof with the clean run
    dof = used[v].sum()
    nis_per_dof = est["nis"][v].sum() / dof
    clean = _clean()
    clean_per_dof = clean["nis"][clean.valid].mean() / 4.0
    lo, hi = chi2_mean_bounds(int(dof), 1)
    assert lo / dof < nis_per_dof < hi / dof or abs(nis_per_dof - clean_per_dof) < 0.05
    assert abs(nis_per_dof - clean_per_dof) < 0.05
    # the stored innovations and S reproduce the NIS column (masked rows: nu = 0, S = R)
    nu, s = est.extras["innovations"][v], est.extras["innovation_cov"][v]
    nis = np.einsum("ni,ni->n", nu, np.linalg.solve(s, nu[..., None])[..., 0])
    np.testing.assert_allclose(nis, est["nis"][v], rtol=1e-9, atol=1e-12)


def test_masked_accelerations_do_not_reach_the_loads() -> None:
    rec = _sine()
    ay = rec["ay"].copy()
    ay[200:220] = 50.0  # a stuck, absurd sensor, flagged as such
    avail = np.ones(len(rec))
    avail[200:220] = 0.0
    est = run_ekf(rec.with_channels({"ay": ay, "avail_ay": avail}), VEHICLE)
    lateral_transfer = est["fz_fr"] - est["fz_fl"]  # Eq 1: a function of ay only
    np.testing.assert_allclose(lateral_transfer[200:220], lateral_transfer[199], rtol=1e-12)
    assert np.all(est["reason"][200:220] == Reason.DROPOUT)
    assert np.abs(_beta_err_deg(est, rec)[est.valid]).max() < 0.06


def test_persistent_rejection_resets() -> None:
    """A gyro that jumps by 20 deg/s and stays: rejected for MAX_OUTLIER_TIME, then the filter
    resets from the current sample instead of ignoring the gyro forever."""
    rec = _sine()
    yaw_rate = rec["yaw_rate"].copy()
    yaw_rate[300:] += math.radians(20.0)
    est = run_ekf(rec.with_channels({"yaw_rate": yaw_rate}), VEHICLE)
    n_rej = int(MAX_OUTLIER_TIME * 100)
    assert np.all(est["reason"][300:300 + n_rej] == Reason.OUTLIER)
    resets = np.flatnonzero(est["reason"] == Reason.RESET)
    assert resets.size >= 1 and 300 + n_rej <= resets[0] <= 300 + n_rej + 1
    for col in est.columns.values():
        assert np.all(np.isfinite(col))


def test_step_ignores_masked_values_even_nan() -> None:
    ekf = PaperEKF(VEHICLE)
    u = ekf.inputs(0.02, 0.0, 1.0)
    z = ekf.measurements(0.05, 15.0, 0.0, 1.0)
    state = ekf.initial_state(u, z)
    z_nan = z.copy()
    z_nan[[0, 2]] = np.nan
    mask = np.array([False, True, False, True])
    a, info = ekf.step(state, u, z_nan, 0.01, available=mask)
    b, _ = ekf.step(state, u, z * np.array([7.0, 1.0, -3.0, 1.0]), 0.01, available=mask)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(info.used, mask)
    assert np.all(np.isfinite(a.x)) and info.reason == Reason.SETTLING
    none, info = ekf.step(state, u, np.full(4, np.nan), 0.01, available=np.zeros(4, bool))
    assert info.reason == Reason.GAP and not info.valid and info.nis == 0.0
    assert np.all(np.isfinite(none.x)) and none.active
    with pytest.raises(Exception, match="shape"):
        ekf.step(state, u, z, 0.01, available=[True, True])


def test_reason_codes_documented_in_metadata() -> None:
    est = _clean()
    assert est.metadata["reason_codes"] == {str(int(r)): r.name.lower() for r in Reason}
    assert (REASON_CODES[4], REASON_CODES[5], REASON_CODES[6]) == ("gap", "outlier", "dropout")
    names = reason_names(est)
    assert names.shape == (len(est),) and names[0] == "settling" and names[-1] == "ok"
    assert [int(r) for r in Reason] == [0, 1, 2, 3, 4, 5, 6, 7]  # stable codes in files


def test_hold_last() -> None:
    values = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    np.testing.assert_array_equal(hold_last(values, np.array([0, 1, 0, 0, 1], bool)),
                                  [1.0, 2.0, 2.0, 2.0, 5.0])
    np.testing.assert_array_equal(hold_last(values, np.zeros(5, bool)), values)


def test_covariance_extras_only_for_short_runs() -> None:
    rec = _sine()
    short = _clean()
    long_cfg = EkfConfig(full_covariance_max_samples=len(rec) - 1)
    lean = run_ekf(rec, VEHICLE, config=long_cfg)
    assert "covariance" in short.extras and "innovation_cov" in short.extras
    assert "covariance" not in lean.extras and "innovation_cov" not in lean.extras
    for name in short.columns:
        np.testing.assert_array_equal(lean[name], short[name])
