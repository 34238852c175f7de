"""The inputs' noise in the robust filter's Q (:func:`.robust_transition.input_columns`):
the columns against the numpy model's finite differences and against a Monte Carlo of the
transition with noisy inputs; zero input noise leaves the filter as without the term."""

from __future__ import annotations

import functools

import numpy as np
import pytest

import sideslip
from naive_robust_model import transition_batch
from sideslip.estimators import robust_transition as rt
from sideslip.estimators.ekf_transition import substeps
from sideslip.estimators.robust_config import RobustConfig
from sideslip.estimators.robust_filter import RobustFilter, run_robust
from sideslip.estimators.robust_model import ModelOptions
from sideslip.params import NoiseSpec, load_vehicle
from sideslip.physics.loads import vertical_loads

VEHICLE = load_vehicle("punto")
DT = 0.01
#: A steady left turn at 20 m/s, a_y 6 m/s^2, 2.5 deg of road-wheel steer, light braking.
STEER, AX, AY, VX = 0.045, -1.0, 6.0, 20.0


@functools.cache
def _case(noise: NoiseSpec, adaptive: bool) -> tuple[RobustFilter, np.ndarray, np.ndarray]:
    """(filter without the pose block, its state in the turn, the sample's input)."""
    cfg = RobustConfig(model=ModelOptions(adaptive=adaptive), model_bank=False)
    f = RobustFilter(VEHICLE, noise, cfg, with_pose=False)
    u = f.inputs(STEER, AX, AY)
    x = f.initial_state(u, f.measurements(AY / VX, VX, AX, AY)).x.copy()
    if adaptive:
        x[f.layout.log_mu] = np.log(0.9)  # parameters away from the file's
        x[f.layout.log_stiffness_front] = np.log(1.1)
    return f, x, u


def _columns(f: RobustFilter, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The kernel's columns (3, n) at ``x``, ``u`` over one sample."""
    prm = f.parameters()
    n = f.layout.n
    cols = np.zeros((3, n))
    nsub = substeps(DT, prm.max_substep)
    g = rt.force_rows(np.cos(u[0]), np.sin(u[0]), prm.model)
    rt.input_columns(x, np.eye(n), nsub, DT / nsub, float(u[0]),
                     tuple(float(v) for v in u[1:5]), g, prm, np.zeros((2, 1, n)), cols)
    return cols


def _load_step(ax: float, ay: float) -> np.ndarray:
    """The change of u = [delta, Fz] for a change (ax, ay) of the accelerations (Eq 1)."""
    return np.concatenate([[0.0], vertical_loads(ax, ay, VEHICLE)
                           - vertical_loads(0.0, 0.0, VEHICLE)])


@pytest.mark.parametrize("adaptive", [False, True])
def test_columns_are_the_numpy_models_central_differences(adaptive: bool) -> None:
    noise = NoiseSpec(steer_std=np.radians(0.4), accel_std=2.0)
    f, x, u = _case(noise, adaptive)
    cols = _columns(f, x, u)
    nsub = substeps(DT, f.parameters().max_substep)
    steps = [np.array([noise.steer_std, 0, 0, 0, 0]), _load_step(noise.accel_std, 0.0),
             _load_step(0.0, noise.accel_std)]
    for c, du in enumerate(steps):
        ref = 0.5 * (transition_batch(x, u + du, DT, f.model, nsub)
                     - transition_batch(x, u - du, DT, f.model, nsub))
        scale = np.abs(ref).max()
        assert scale > 0.0
        np.testing.assert_allclose(cols[c], ref, rtol=0.0, atol=1e-9 * scale)
    # the steer moves the front tires' forces together, both the same sign; the parameters
    # (random walks) do not see the inputs
    fl, fr = cols[0, 3], cols[0, 4]
    assert fl * fr > 0.0 and min(abs(fl), abs(fr)) > 10.0 * abs(cols[0, 5])
    np.testing.assert_array_equal(cols[:, 8:], 0.0)


def test_columns_match_a_monte_carlo_of_noisy_inputs() -> None:
    """G Sigma G^T against the sample covariance of f(x, u + noise) at the default noise."""
    noise = NoiseSpec()
    f, x, u = _case(noise, False)
    cols = _columns(f, x, u)
    nsub = substeps(DT, f.parameters().max_substep)
    rng = np.random.default_rng(7)
    draws = 4000
    per_ax, per_ay = _load_step(1.0, 0.0), _load_step(0.0, 1.0)
    moved = np.empty((draws, x.size))
    for k in range(draws):
        ds, dax, day = rng.standard_normal(3) * (noise.steer_std, noise.accel_std,
                                                 noise.accel_std)
        du = np.array([ds, 0, 0, 0, 0]) + dax * per_ax + day * per_ay
        moved[k] = transition_batch(x, u + du, DT, f.model, nsub)
    mc = np.cov(moved[:, :8], rowvar=False)
    lin = (cols.T @ cols)[:8, :8]
    # 4000 draws: the sample covariance is within a few % of the true one
    assert np.linalg.norm(mc - lin) <= 0.08 * np.linalg.norm(lin)
    for i in range(8):
        if lin[i, i] > 1e-6 * lin.diagonal().max():
            assert mc[i, i] == pytest.approx(lin[i, i], rel=0.1), i
    # the front tires' errors are correlated (the steer moves both one way, the load transfer
    # of a_y them apart), as the full term keeps them and a diagonal Q would not
    corr = lin[3, 4] / np.sqrt(lin[3, 3] * lin[4, 4])
    assert abs(corr) > 0.2
    assert mc[3, 4] / np.sqrt(mc[3, 3] * mc[4, 4]) == pytest.approx(corr, abs=0.05)


def test_zero_input_noise_leaves_the_filter_as_without_the_term() -> None:
    rec = sideslip.simulate("lane-change", vehicle="punto", seed=2)
    quiet = NoiseSpec(steer_std=0.0, accel_std=0.0)
    on = run_robust(rec, VEHICLE, quiet, RobustConfig(input_noise=True))
    off = run_robust(rec, VEHICLE, quiet, RobustConfig(input_noise=False))
    for name in ("beta", "beta_std", "vy", "fy_fl"):
        np.testing.assert_array_equal(on[name], off[name], err_msg=name)
    # with the sensors' noise the term is there: the front forces' and V_y's covariance grow
    # (the reported beta_std is a budget whose propagated part is scaled down: not this test's)
    noisy_on = run_robust(rec, VEHICLE, NoiseSpec(), RobustConfig(input_noise=True))
    noisy_off = run_robust(rec, VEHICLE, NoiseSpec(), RobustConfig(input_noise=False))
    assert np.nanmean(noisy_on["fy_fl_std"]) > 1.2 * np.nanmean(noisy_off["fy_fl_std"])
    assert np.nanmean(noisy_on["vy_std"]) > np.nanmean(noisy_off["vy_std"])


def test_ukf_keeps_the_papers_q() -> None:
    assert not RobustConfig.ukf().input_noise
    prm = RobustFilter(VEHICLE, NoiseSpec(), RobustConfig.ukf(), with_pose=False).parameters()
    assert prm.noise.input_std == (0.0, 0.0, 0.0)
