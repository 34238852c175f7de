"""Low log rates: the inputs over each sample interval (paper_ekf.interval_mean), the accuracy
down to the validated rate, and the warning below it."""

from __future__ import annotations

import numpy as np
import pytest

import sideslip
from sideslip.estimators.paper_ekf import interval_mean
from sideslip.methods import MIN_VALIDATED_RATE


def test_interval_mean_by_hand() -> None:
    np.testing.assert_array_equal(interval_mean(np.array([1.0, 3.0, 7.0, 7.0])),
                                  [1.0, 2.0, 5.0, 7.0])
    np.testing.assert_array_equal(interval_mean(np.array([2.0])), [2.0])


def test_interval_mean_of_a_ramp_has_no_lead() -> None:
    """Held over (t_(k-1), t_k], the interval mean of a sampled ramp is the ramp at the
    interval's midpoint: what the time update integrates, exactly, for a linear input."""
    t = np.arange(10) * 0.1
    ramp = 3.0 * t
    np.testing.assert_allclose(interval_mean(ramp)[1:], 3.0 * (t[1:] - 0.05), rtol=1e-12)


@pytest.mark.parametrize("maneuver", ["paper-sine", "slalom"])
def test_at_the_validated_rate_every_method_beats_the_steady_state(maneuver: str) -> None:
    """At 10 Hz (a held-out seed) every method keeps beta RMSE under 0.1 deg (the grid's
    floor on the mean) and below both linear steady-state baselines; the default ``robust``
    was 0.2 deg on these, behind the steer baseline, while its inputs led the car by half a
    sample."""
    rec = sideslip.simulate(maneuver, vehicle="punto", seed=13, rate=MIN_VALIDATED_RATE)
    for method in sideslip.METHODS:
        metrics = sideslip.evaluate(sideslip.estimate(rec, method=method), rec)
        assert metrics["beta_rmse_deg"] < 0.1, method
        for baseline in ("linear_steer", "linear_yaw_rate"):
            assert metrics["beta_rmse_deg"] < metrics.baselines[baseline]["beta_rmse_deg"], \
                (method, baseline)


def test_below_the_validated_rate_the_estimate_warns() -> None:
    slow = sideslip.simulate("lane-change", rate=5.0)
    with pytest.warns(UserWarning, match="below the 10 Hz the estimators are validated at"):
        est = sideslip.estimate(slow, method="ekf")
    assert any("5 Hz" in w for w in est.metadata["warnings"])
    fast = sideslip.estimate(sideslip.simulate("lane-change", rate=10.0), method="ekf")
    assert not any("validated" in w for w in fast.metadata["warnings"])
