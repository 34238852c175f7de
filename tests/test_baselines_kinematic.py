"""Linear single-track baselines and the kinematic beta (Eqs 19-20) against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

import sideslip
from sideslip.errors import SideslipError
from sideslip.estimators.baselines import (
    beta_linear_from_steer,
    beta_linear_from_yaw_rate,
    understeer_gradient,
    yaw_rate_gain,
)
from sideslip.estimators.kinematic import heading_from_quaternion, kinematic_sideslip
from sideslip.params import load_vehicle
from sideslip.recording import Recording

PUNTO = load_vehicle("punto")


def test_understeer_gradient_and_gains_by_hand() -> None:
    # K = m/L (b/Cf - a/Cr) = 1500/2.8 * (1.5/104000 - 1.3/110000) = 1.39549e-3 s^2/m
    assert understeer_gradient(PUNTO) == pytest.approx(1.39549e-3, rel=1e-4)
    # r/delta = 15 / (2.8 + K 15^2) = 15 / 3.113985 = 4.81698 1/s
    assert yaw_rate_gain(15.0, PUNTO) == pytest.approx(4.81698, rel=1e-4)
    # beta/delta = (1.5 - 1500*1.3*225/(2.8*110000)) / 3.113985 = 0.075487/3.113985
    assert beta_linear_from_steer(1.0, 15.0, PUNTO) == pytest.approx(0.024242, rel=1e-3)


def test_linear_steady_state_solves_the_single_track_balance() -> None:
    """Independent check: solve m V r = Fyf + Fyr, 0 = a Fyf - b Fyr for (beta, r)."""
    m, a, b = PUNTO.body.mass, PUNTO.body.cg_to_front_axle, PUNTO.body.cg_to_rear_axle
    cf, cr = 2 * PUNTO.tires.cornering_stiffness_front, 2 * PUNTO.tires.cornering_stiffness_rear
    for v in (5.0, 15.0, 30.0):
        delta = 0.01
        # alpha_f = delta - beta - a r / V, alpha_r = -beta + b r / V
        lhs = np.array([[cf + cr, (cf * a - cr * b) / v + m * v],
                        [cf * a - cr * b, (cf * a * a + cr * b * b) / v]])
        beta, r = np.linalg.solve(lhs, [cf * delta, cf * a * delta])
        assert beta_linear_from_steer(delta, v, PUNTO) == pytest.approx(beta, rel=1e-9)
        assert yaw_rate_gain(v, PUNTO) * delta == pytest.approx(r, rel=1e-9)
        assert beta_linear_from_yaw_rate(r, v, PUNTO) == pytest.approx(beta, rel=1e-9)


def test_low_speed_limit_is_kinematic() -> None:
    assert beta_linear_from_steer(0.1, 0.0, PUNTO) == pytest.approx(1.5 / 2.8 * 0.1)
    assert np.isfinite(beta_linear_from_yaw_rate(0.2, 0.0, PUNTO))


def _circle(beta0: float, n: int = 1001, rate: float = 100.0, speed: float = 10.0,
            radius: float = 30.0, **extra: np.ndarray) -> Recording:
    t = np.arange(n) / rate
    track = np.pi / 2 + speed / radius * t  # counter-clockwise circle about the origin
    phase = speed / radius * t
    pos_x, pos_y = radius * np.cos(phase), radius * np.sin(phase)
    heading = track - beta0
    return Recording(t=t, channels={"pos_x": pos_x, "pos_y": pos_y,
                                    "heading": np.angle(np.exp(1j * heading)), **extra})


@pytest.mark.parametrize("beta0", [0.0, 0.03, -0.05])
def test_kinematic_beta_on_a_circle_is_the_offset(beta0: float) -> None:
    beta, valid = kinematic_sideslip(_circle(beta0))
    assert valid.mean() > 0.9
    assert not valid[:10].any() and not valid[-10:].any()  # half a window at each end
    # The heading wraps through +-pi on the way round; beta must not jump.
    np.testing.assert_allclose(beta[valid], beta0, atol=1e-6)


def test_kinematic_beta_from_quaternion_only() -> None:
    rec = _circle(0.02)
    yaw = rec["heading"]
    quat = {"quat_w": np.cos(yaw / 2), "quat_x": np.zeros_like(yaw), "quat_y": np.zeros_like(yaw),
            "quat_z": np.sin(yaw / 2)}
    np.testing.assert_allclose(heading_from_quaternion(*quat.values()), yaw, atol=1e-12)
    no_heading = Recording(t=rec.t, channels={"pos_x": rec["pos_x"], "pos_y": rec["pos_y"],
                                              **quat})
    beta, valid = kinematic_sideslip(no_heading)
    np.testing.assert_allclose(beta[valid], 0.02, atol=1e-6)


def test_kinematic_beta_undefined_at_standstill() -> None:
    rec = _circle(0.0, speed=0.0)
    beta, valid = kinematic_sideslip(rec)
    assert not valid.any()
    assert np.all(beta == 0.0)


def test_kinematic_beta_needs_a_pose() -> None:
    rec = Recording(t=[0.0, 1.0], channels={"pos_x": [0.0, 1.0]})
    with pytest.raises(SideslipError, match="needs pos_x, pos_y and heading"):
        kinematic_sideslip(rec)


def test_kinematic_beta_uses_only_fresh_fixes() -> None:
    """Position held between 10 Hz fixes: differentiating the held samples would be wrong."""
    rec = _circle(0.04)
    fresh = (np.arange(len(rec)) % 10 == 0).astype(float)
    idx = np.arange(len(rec)) // 10 * 10
    held = rec.with_channels({"pos_x": rec["pos_x"][idx], "pos_y": rec["pos_y"][idx],
                              "heading": rec["heading"][idx], "gnss_fresh": fresh})
    beta, valid = kinematic_sideslip(held)
    assert valid.mean() > 0.8
    np.testing.assert_allclose(beta[valid], 0.04, atol=1e-5)


def test_a_step_of_the_pose_invalidates_the_kinematic_beta_around_it() -> None:
    """Two runs joined as bench/throughput.py joins them: the heading steps by 41 deg at the
    join (the second run's own start), which the track does not; the window around the step
    is not valid, the rest is as accurate as the runs alone."""
    first = sideslip.simulate("step", vehicle="punto", seed=0)
    second = sideslip.simulate("sine-dwell", vehicle="punto", seed=0)
    t0 = first.t[-1] + 0.01
    channels = {}
    for n in ("pos_x", "pos_y", "heading"):
        b = second[n] - (second[n][0] - first[n][-1] if n != "heading" else 0.0)
        channels[n] = np.concatenate([first[n], b])
    rec = Recording(t=np.concatenate([first.t, second.t - second.t[0] + t0]), channels=channels)
    beta, ok = kinematic_sideslip(rec)
    join = first.t.size
    half = 50  # the 1 s window at 100 Hz
    assert not ok[join - half:join + half].any()
    assert ok[join - 2 * half:join - half - 1].all() and ok[join + half + 1:join + 2 * half].all()
    truth = np.concatenate([first["true_beta"], second["true_beta"]])
    assert np.degrees(np.abs(beta - truth)[ok]).max() < 0.6
