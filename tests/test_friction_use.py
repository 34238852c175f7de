"""Friction use per tire and per axle (estimators.friction_use): its sensitivities, its split
term by hand, and its band against the truth simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest

import sideslip
from sideslip.estimators.friction_use import (
    FRICTION_USE_COLUMNS,
    friction_use,
    load_sensitivity,
    split_error_factor,
)
from sideslip.estimators.robust_model import (
    PACEJKA_LOAD,
    STIFFNESS_EXPONENT,
    ModelOptions,
    split_exponent,
)
from sideslip.params.loader import load_vehicle
from sideslip.physics.loads import vertical_loads

PUNTO = load_vehicle("punto")


def test_load_sensitivity_is_the_finite_difference_of_eq_1() -> None:
    d_ax, d_ay = load_sensitivity(PUNTO)
    h = 1e-3
    fd_ax = (vertical_loads(0.3 + h, -1.0, PUNTO) - vertical_loads(0.3 - h, -1.0, PUNTO)) / (2 * h)
    fd_ay = (vertical_loads(0.3, -1.0 + h, PUNTO) - vertical_loads(0.3, -1.0 - h, PUNTO)) / (2 * h)
    np.testing.assert_allclose(d_ax, fd_ax, rtol=1e-9)
    np.testing.assert_allclose(d_ay, fd_ay, rtol=1e-9)
    # Table 1: m h / (2 L) = 1500 * 0.54 / 5.6; m h b / (E L) = 1500 * 0.54 * 1.5 / (1.5 * 2.8)
    assert d_ax[0] == pytest.approx(-1500 * 0.54 / 5.6)
    assert d_ay[1] == pytest.approx(1500 * 0.54 * 1.5 / (1.5 * 2.8))


def test_split_error_factor_is_the_rms_distance_to_a_uniform_exponent() -> None:
    # p uniform on [0.4, 1]: E[p^2] = (1 - 0.064) / 1.8; E[(p - 0.7)^2] = 0.6^2 / 12
    assert split_error_factor(0.0) == pytest.approx(math.sqrt(0.936 / 1.8))
    assert split_error_factor(0.7) == pytest.approx(math.sqrt(0.36 / 12.0))
    rng = np.random.default_rng(0)
    p = rng.uniform(0.4, 1.0, 400_000)
    assert split_error_factor(0.25) == pytest.approx(np.sqrt(np.mean((p - 0.25) ** 2)), rel=2e-3)


def test_split_exponent_of_the_model_options() -> None:
    assert split_exponent(ModelOptions.paper()) == 0.0
    assert split_exponent(ModelOptions()) == STIFFNESS_EXPONENT == 0.7
    assert split_exponent(ModelOptions(stiffness_split="axle")) == 0.0
    # the sin-atan form's local exponent at Fz0 for p_Ky2 = 2 (robust_model: 0.60)
    assert PACEJKA_LOAD == 2.0
    assert split_exponent(ModelOptions(stiffness_load="pacejka")) == pytest.approx(0.6)


def test_one_sample_by_hand() -> None:
    """A left turn: forces and loads chosen, every output recomputed from the docstring."""
    fy = np.array([[3000.0, 2000.0, 2500.0, 1500.0]])
    fy_var = np.array([[100.0**2, 120.0**2, 90.0**2, 80.0**2]])
    cross = np.array([[5000.0, -2000.0]])
    fz = np.array([[3000.0, 5000.0, 2600.0, 4200.0]])
    accel = 0.5
    out = friction_use(fy, fy_var, cross, fz, PUNTO, accel, 50.0, split_exponent=0.0)
    assert set(out) == {*FRICTION_USE_COLUMNS, "mu_y_fl", "mu_y_fr", "mu_y_rl", "mu_y_rr"}
    d_ax, d_ay = load_sensitivity(PUNTO)
    factor = split_error_factor(0.0)
    # front axle
    f_axle, z_axle = 5000.0, 8000.0
    var_axle = 100.0**2 + 120.0**2 + 2 * 5000.0
    assert out["fy_front"][0] == f_axle
    assert out["fy_front_std"][0] == pytest.approx(math.sqrt(var_axle))
    mu_axle = f_axle / z_axle
    z_var = (2 * d_ax[0] * accel) ** 2
    assert out["mu_y_front_std"][0] == pytest.approx(math.sqrt(var_axle + mu_axle**2 * z_var)
                                                     / z_axle)
    # the front left tire
    split = factor * f_axle * (3000.0 / 8000.0 - 0.5)
    mu = 3000.0 / 3000.0
    fz_var = (d_ax[0] ** 2 + d_ay[0] ** 2) * accel**2
    expect = math.sqrt(100.0**2 + split**2 + mu**2 * fz_var) / 3000.0
    assert out["mu_y_fl"][0] == pytest.approx(mu)
    assert out["mu_y_fl_std"][0] == pytest.approx(expect)
    assert out["fy_fl_std"][0] == pytest.approx(math.sqrt(100.0**2 + split**2))
    # rear axle: its own cross covariance
    assert out["fy_rear_std"][0] == pytest.approx(math.sqrt(90.0**2 + 80.0**2 - 4000.0))


def test_a_lifted_wheel_has_no_friction_use_and_no_band() -> None:
    out = friction_use(np.array([[100.0, 2000.0, 0.0, 0.0]]), np.ones((1, 4)),
                       np.zeros((1, 2)), np.array([[20.0, 6000.0, 3000.0, 3000.0]]), PUNTO,
                       1.0, 50.0)
    assert out["mu_y_fl"][0] == 0.0 and out["mu_y_fl_std"][0] == 0.0
    assert out["mu_y_fr"][0] > 0.0 and out["mu_y_fr_std"][0] > 0.0


@pytest.mark.parametrize("method", ["ekf", "robust"])
def test_the_axle_is_better_known_than_the_tire_and_both_bands_cover_the_truth(
        method: str) -> None:
    """Against the truth simulator (Magic Formula tires with load-dependent stiffness, roll
    dynamics: not the estimators' model), on a held-out seed of the lane change."""
    rec = sideslip.simulate("lane-change", vehicle="punto", seed=12)
    est = sideslip.estimate(rec, vehicle="punto", method=method)
    ok = est.valid
    rmse = {}
    for place, pair in (("fl", ("fl",)), ("rr", ("rr",)), ("front", ("fl", "fr")),
                        ("rear", ("rl", "rr"))):
        truth = sum(rec[f"true_fy_{w}"] for w in pair) / sum(rec[f"true_fz_{w}"] for w in pair)
        err = (est[f"mu_y_{place}"] - truth)[ok]
        inside = np.mean(np.abs(err) <= 2.0 * est[f"mu_y_{place}_std"][ok])
        assert 0.8 <= inside <= 1.0, (place, inside)
        rmse[place] = float(np.sqrt(np.mean(err**2)))
    assert rmse["front"] < 0.6 * rmse["fl"]
    assert rmse["rear"] < 0.6 * rmse["rr"]
    for w in ("fl", "fr", "rl", "rr"):  # the per-tire force's band holds the split's error
        err = (est[f"fy_{w}"] - rec[f"true_fy_{w}"])[ok]
        assert 0.8 <= np.mean(np.abs(err) <= 2.0 * est[f"fy_{w}_std"][ok]) <= 1.0, w
