"""The physical plausibility guard (estimators.guard) by hand, and every method on logs whose
channels step abruptly: beta that the measurements forbid is never marked valid."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

import sideslip
from sideslip.estimators.guard import (
    REFERENCE_AGE,
    WINDOW,
    Measured,
    guard_start,
    implausible,
    rear_slip_limit,
)
from sideslip.estimators.paper_ekf import Reason
from sideslip.params.loader import load_vehicle
from sideslip.recording import Recording
from sideslip.sim.faults import inject

PUNTO = load_vehicle("punto")
RATE = 100.0


def test_rear_slip_limit_is_the_brush_sliding_angle_by_hand() -> None:
    # Table 1, per rear tire: load m g a / (2 L) = 1500 * 9.8 * 1.3 / 5.6; C = 55 000 N/rad;
    # mu 0.9, times the margin 1.5: tan 14.1 deg
    load = 1500 * 9.8 * 1.3 / 5.6
    assert rear_slip_limit(PUNTO) == pytest.approx(3 * 1.5 * 0.9 * load / 55_000.0)


def _straight(n: int = 300, speed: float = 15.0) -> tuple[np.ndarray, Measured]:
    t = np.arange(n) / RATE
    zeros = np.zeros(n)
    return t, Measured(yaw_rate=zeros, ax=zeros, ay=zeros, speed=np.full(n, speed),
                       available=np.ones((n, 4), dtype=bool))


def test_a_plausible_estimate_passes() -> None:
    t, m = _straight()
    bad, _ = implausible(t, np.full(t.size, math.radians(0.5)), m.speed, np.ones(t.size, bool),
                         m, PUNTO)
    assert not bad.any()


def test_a_beta_step_the_kinematics_do_not_allow_is_flagged_until_the_reference_expires(
        ) -> None:
    """12 deg in one sample, within the rear-slip bound (14.1 deg): flagged from the step
    for as long as the reference, the last plausible beta WINDOW to 2 WINDOW before it, carries
    the kinematics (its tolerance, 2 deg + (g sin 6 deg / 15 m/s + 0.5 deg/s) x age, stays
    below 12 deg up to REFERENCE_AGE), then judged afresh."""
    t, m = _straight(n=500)
    beta = np.where(t >= 1.0, math.radians(12.0), 0.0)
    bad, _ = implausible(t, beta, m.speed, np.ones(t.size, bool), m, PUNTO)
    assert not bad[t < 1.0].any()
    assert bad[(t >= 1.0) & (t < 1.0 + REFERENCE_AGE - 2 * WINDOW)].all()
    assert not bad[t > 1.0 + REFERENCE_AGE + 0.05].any()


def test_an_estimate_back_on_the_kinematics_is_plausible_again() -> None:
    t, m = _straight(n=400)
    beta = np.where((t >= 1.0) & (t < 1.3), math.radians(8.0), 0.0)
    bad, _ = implausible(t, beta, m.speed, np.ones(t.size, bool), m, PUNTO)
    assert bad[(t >= 1.0) & (t < 1.3)].all()
    assert not bad[t >= 1.3].any()


def test_beta_the_kinematics_explain_passes() -> None:
    """A yaw rate without lateral acceleration turns the velocity away from the heading:
    d beta / dt = -r, integrated, is what a real skid does, not a failure."""
    t, m = _straight()
    r = np.where((t >= 1.0) & (t < 1.3), 0.2, 0.0)
    m = m._replace(yaw_rate=r)
    beta = -np.cumsum(r) / RATE
    bad, _ = implausible(t, beta, m.speed, np.ones(t.size, bool), m, PUNTO)
    assert not bad.any()


def test_a_beta_beyond_the_rear_sliding_angle_is_flagged_unless_ay_says_it_slides() -> None:
    t, m = _straight()
    beta = np.full(t.size, math.radians(40.0))  # constant: the kinematics check is silent
    bad, _ = implausible(t, beta, m.speed, np.ones(t.size, bool), m, PUNTO)
    assert bad.all()
    # a steady slide on snow: 3.5 m/s^2 > 0.3 g, and the yaw rate that keeps beta constant
    ay = np.full(t.size, 3.5)
    sliding = m._replace(ay=ay, yaw_rate=ay * math.cos(math.radians(40.0)) / m.speed)
    bad, _ = implausible(t, beta, m.speed, np.ones(t.size, bool), sliding, PUNTO)
    assert not bad.any()


def test_an_estimate_that_lost_the_measured_speed_is_flagged() -> None:
    t, m = _straight()
    bad, _ = implausible(t, np.zeros(t.size), 0.6 * m.speed, np.ones(t.size, bool), m, PUNTO)
    assert bad.all()


def test_only_valid_moving_samples_are_judged() -> None:
    t, m = _straight()
    beta = np.full(t.size, math.radians(40.0))
    valid = t >= 2.0
    bad, _ = implausible(t, beta, m.speed, valid, m, PUNTO)
    np.testing.assert_array_equal(bad, valid)
    slow = m._replace(speed=np.full(t.size, 2.0))
    bad, _ = implausible(t, beta, slow.speed, np.ones(t.size, bool), slow, PUNTO)
    assert not bad.any()


def test_in_pieces_the_guard_is_the_whole() -> None:
    rng = np.random.default_rng(1)
    t, m = _straight(n=1000)
    m = m._replace(yaw_rate=rng.normal(0.0, 0.05, t.size), ay=rng.normal(0.0, 1.0, t.size))
    beta = np.cumsum(rng.normal(0.0, 0.002, t.size))
    beta[300:340] += 0.2  # two excursions the kinematics do not explain
    beta[700:] -= 0.3
    valid = rng.uniform(size=t.size) > 0.02
    whole, _ = implausible(t, beta, m.speed, valid, m, PUNTO)
    assert whole.any() and not whole.all()
    carry, pieces = guard_start(), []
    for a in range(0, t.size, 37):
        sl = slice(a, a + 37)
        mask, carry = implausible(t[sl], beta[sl], m.speed[sl], valid[sl], m.rows(sl), PUNTO,
                                  carry)
        pieces.append(mask)
    np.testing.assert_array_equal(np.concatenate(pieces), whole)


# --- every method on abrupt steps of every channel --------------------------------------------

@functools.cache
def _clean() -> Recording:
    return sideslip.simulate("lane-change", vehicle="punto", seed=11, rate=RATE)


#: A persistent step of each sensor channel at t = 3 s: (channels, magnitude [SI]).
STEPS: dict[str, tuple[tuple[str, ...], float]] = {
    "steer": (("steer",), math.radians(3.0)),
    "yaw_rate": (("yaw_rate",), 0.2),
    "ax": (("ax",), 3.0),
    "ay": (("ay",), 3.0),
    "speed": (("omega_fl", "omega_fr", "omega_rl", "omega_rr"), 7.0 / PUNTO.tires.wheel_radius),
    "heading": (("heading",), math.radians(40.0)),
    "position": (("pos_x",), 20.0),
}


@pytest.mark.parametrize("step", sorted(STEPS))
@pytest.mark.parametrize("method", sideslip.METHODS)
def test_an_abrupt_step_of_any_channel_never_gives_a_valid_beta_far_off(method: str,
                                                                         step: str) -> None:
    """15 -> 22 m/s in one sample, a heading that jumps 40 deg, offsets that appear at once:
    whatever the filter makes of it, beta more than 5 deg from the truth (whose |beta| stays
    under 1.5 deg here) is not valid; and the estimate does not give up on the rest (with ay
    3 m/s^2 off, half the log: the kinematics then disagree with any beta)."""
    rec = _clean()
    channels, magnitude = STEPS[step]
    for name in channels:
        rec = inject(rec, name, "bias_step", 3.0, 1e3, magnitude)
    est = sideslip.estimate(rec, vehicle="punto", method=method)
    truth = np.asarray(rec["true_beta"])
    assert np.max(np.abs(truth)) < math.radians(1.5)
    err = np.degrees(np.abs(est["beta"] - truth))
    assert err[est.valid].max() < 5.0, (err[est.valid].max(), step)
    assert est.valid.mean() > 0.4
    assert est.metadata["reason_codes"][str(int(Reason.IMPLAUSIBLE))] == "implausible"
