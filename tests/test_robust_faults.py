"""The robust estimator on faulty sensors (sideslip.sim.faults): the EKF's availability masks,
innovation gate and gap policies (paper_ekf), measured against the truth.

The paper's sine (punto, seed 1, the faults of docs/reliability.md). Before these policies the
robust filter used a dropped-out (held) ay as a measurement, 2.3 deg off with ``valid = 1``,
and a 0.1 s gyro spike put beta 1 deg off.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

import sideslip
from sideslip.estimates import Estimates
from sideslip.estimators.robust_filter import RobustReason, run_robust
from sideslip.recording import Recording
from sideslip.sim.faults import inject


@functools.cache
def _clean() -> Recording:
    return sideslip.simulate("paper-sine", vehicle="punto", seed=1)


def _errors(rec: Recording) -> tuple[Estimates, np.ndarray]:
    est = run_robust(rec, "punto")
    return est, np.degrees(np.asarray(est["beta"]) - np.asarray(_clean()["true_beta"]))


def _rmse(est: Estimates, err: np.ndarray) -> float:
    return float(np.sqrt(np.mean(err[est.valid] ** 2)))


def test_spikes_are_rejected_and_cost_nothing() -> None:
    rec = _clean()
    times = np.arange(2.0, 8.0, 1.0)
    for i, t0 in enumerate(times):
        rec = inject(rec, *(("yaw_rate", "spike", float(t0), 0.0, math.radians(30.0)) if i % 2 == 0
                            else ("ay", "spike", float(t0), 0.0, 8.0)))
    est, err = _errors(rec)
    clean, clean_err = _errors(_clean())
    spikes = np.searchsorted(rec.t, times)
    assert np.all(est["reason"][spikes] == RobustReason.OUTLIER)
    assert np.all(est.valid[spikes])
    assert _rmse(est, err) == pytest.approx(_rmse(clean, clean_err), abs=0.002)  # 0.027 deg
    assert np.abs(err[est.valid]).max() < 0.1  # measured 0.075; 0.31 deg without the gate


def test_a_long_spike_is_rejected_for_a_glitch_time_then_used() -> None:
    """Beyond the gate for longer than MAX_OUTLIER_TIME (0.2 s) an output is used again: this
    filter expects its model to be wrong, so persistent large innovations are the model's."""
    short, err = _errors(inject(_clean(), "yaw_rate", "spike", 4.0, 0.1, math.radians(20.0)))
    window = (_clean().t >= 4.0) & (_clean().t < 4.1)
    assert np.all(short["reason"][window] == RobustReason.OUTLIER)
    assert np.abs(err[short.valid]).max() < 0.1  # measured 0.075; 0.98 deg without the gate
    long, _ = _errors(inject(_clean(), "yaw_rate", "spike", 4.0, 0.5, math.radians(20.0)))
    window = (_clean().t >= 4.0) & (_clean().t < 4.5)
    rejected = long["reason"][window] == RobustReason.OUTLIER
    assert 0.3 < rejected.mean() < 0.5  # the first 0.2 s of the 0.5 s


@pytest.mark.parametrize("channel", ["yaw_rate", "ay", "omega_rl"])
def test_a_dropout_is_masked_and_flagged(channel: str) -> None:
    rec = inject(_clean(), channel, "dropout", 4.0, 1.5, 0.0)
    est, err = _errors(rec)
    window = (rec.t >= 4.0) & (rec.t < 5.5)
    assert np.all(est["reason"][window] == RobustReason.DROPOUT)
    assert np.all(est.valid[window])
    clean, clean_err = _errors(_clean())
    assert _rmse(est, err) < _rmse(clean, clean_err) + 0.01  # measured +0.000-0.001 deg


@pytest.mark.parametrize(("duration", "after_max"), [(0.1, 0.1), (0.5, 0.15), (2.0, 0.25)])
def test_a_steer_gap_is_a_prediction_then_reacquired_or_restarted(duration: float,
                                                                  after_max: float) -> None:
    """A gap is ``valid = 0`` (GAP); up to 0.2 s without a measurement the filter re-acquires
    (SETTLING for as long as the gap lasted, at most SETTLE_TIME), beyond it restarts with the
    learned parameters. Measured max |error| after the gap: 0.077 / 0.076 / 0.181 deg (a
    0.5 s gap re-acquired instead of restarted: 0.39 deg)."""
    rec = inject(_clean(), "steer", "dropout", 4.0, duration, 0.0)
    est, err = _errors(rec)
    gap = (rec.t >= 4.0) & (rec.t < 4.0 + duration - 1e-9)
    assert np.all(est["reason"][gap] == RobustReason.GAP)
    assert not est.valid[gap].any()
    after = est.valid & (rec.t >= 4.0 + duration)
    assert after.sum() > 300
    assert np.abs(err[after]).max() < after_max


def test_reason_names_of_the_robust_estimates() -> None:
    from sideslip.estimators.paper_ekf import reason_names

    rec = inject(_clean(), "ay", "dropout", 4.0, 1.0, 0.0)
    rec = inject(rec, "yaw_rate", "spike", 6.0, 0.0, math.radians(30.0))
    rec = inject(rec, "steer", "dropout", 7.0, 0.1, 0.0)
    est = run_robust(rec, "punto")
    names = reason_names(est)
    assert {"ok", "settling", "dropout", "outlier", "gap"} <= set(names)
    assert est.metadata["reason_codes"]["10"] == "nis_alarm"
    np.testing.assert_array_equal(names == "dropout", est["reason"] == RobustReason.DROPOUT)


def _joined(first: Recording, second: Recording) -> Recording:
    """Two runs end to end as bench/throughput.py joins them: time and position continue, the
    heading starts again from the second run's own (a jump of the pose's reference)."""
    t0 = first.t[-1] + 0.01
    x0, y0 = first["pos_x"][-1], first["pos_y"][-1]
    names = [n for n in first.names if n in second.names]
    channels = {}
    for n in names:
        b = second[n]
        if n == "pos_x":
            b = b - b[0] + x0
        elif n == "pos_y":
            b = b - b[0] + y0
        channels[n] = np.concatenate([first[n], b])
    return Recording(t=np.concatenate([first.t, second.t - second.t[0] + t0]), channels=channels)


def test_a_jump_of_the_pose_reference_is_re_anchored_not_fused() -> None:
    """At the join the heading steps by the first run's final heading (41 deg here) while the
    gyro saw no turn: the step gate rejects the fix, then re-anchors the pose block on it;
    without it the heading was fused and beta reached 89 deg with valid = 1."""
    first = sideslip.simulate("step", vehicle="punto", seed=0)  # ends in a steady turn
    second = sideslip.simulate("sine-dwell", vehicle="punto", seed=0)
    rec = _joined(first, second)
    jump = np.degrees(abs(float(first["heading"][-1]) - float(second["heading"][0])))
    assert jump > 20.0
    est = run_robust(rec, "punto")
    truth = np.concatenate([first["true_beta"], second["true_beta"]])
    err = np.degrees(np.abs(est["beta"] - truth))
    join = first.t.size
    window = slice(join, join + 50)
    assert np.all(est["reason"][window][:20] == RobustReason.OUTLIER)  # the run's 0.2 s
    # measured 0.95 deg, right after the join, where the truth itself steps by 0.9 deg (the
    # car leaves a steady turn for a straight in one sample); 89 deg before the gate
    assert err[est.valid].max() < 1.5
    assert est.valid[join:].mean() > 0.97
