"""The EKF's process and measurement models: Jacobians, discretisation, agreement with physics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from naive_ekf import continuous_derivative
from sideslip.estimators.ekf_transition import (
    TransitionWork,
    measurement,
    relax_state,
    transition,
)
from sideslip.estimators.paper_model import (
    PaperModel,
    force_matrix,
    model_parameters,
    substep_count,
)
from sideslip.estimators.state import FY, FZ, N_STATES, Input, Output, State
from sideslip.params import load_vehicle
from sideslip.physics import (
    body_forces,
    dugoff_lateral,
    four_wheel_derivatives,
    relaxation_step,
    slip_angles,
    vertical_loads,
)

VEHICLE = load_vehicle("punto")
MODEL = PaperModel.from_vehicle(VEHICLE)
#: Finite-difference steps per state: rad/s, m/s, m/s, N x 5.
EPS = np.array([1e-6, 1e-6, 1e-6, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3])


def _input(steer: float, ax: float = 0.0, ay: float = 0.0) -> np.ndarray:
    return np.concatenate([[steer], vertical_loads(ax, ay, VEHICLE)])


def _random_states(rng: np.random.Generator, n: int):
    """(x, u) pairs: low-ish to high speed, steer up to +-0.3 rad, and states put on either side
    of Dugoff saturation (lambda = 1) for one tire."""
    body = VEHICLE.body
    out = []
    for k in range(n):
        vx = rng.uniform(3.5, 40.0)
        r = rng.uniform(-0.8, 0.8) * min(1.0, 8.0 / vx)
        steer = rng.choice([-0.3, 0.3]) if k % 5 == 0 else rng.uniform(-0.1, 0.1)
        u = _input(steer, rng.uniform(-4, 4), rng.uniform(-7, 7))
        vy = rng.uniform(-1.0, 1.0)
        if k % 3 == 0:  # put tire i at lambda = 1 (1 +- 2 %)
            i = k % 4
            tan_sat = MODEL.friction * u[FZ][i] / (2 * MODEL.cornering_stiffness[i])
            alpha = math.atan(tan_sat * rng.choice([0.98, 1.02])) * rng.choice([-1, 1])
            delta_w = steer if i < 2 else 0.0
            vx_w = vx - MODEL.wheel_y[i] * r
            vy = math.tan(delta_w - alpha) * vx_w - MODEL.wheel_x[i] * r
        fy = rng.uniform(-1, 1, 4) * 0.9 * u[FZ]
        x = np.r_[r, vx, vy, fy, rng.uniform(-3000, 3000)]
        out.append((x, u))
    assert body.cg_to_front_axle > 0
    return out


def _fd_jacobian(fun, x):
    cols = []
    for j in range(N_STATES):
        dx = np.zeros(N_STATES)
        dx[j] = EPS[j]
        cols.append((fun(x + dx) - fun(x - dx)) / (2 * EPS[j]))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize(("dt", "substeps"), [(0.01, 1), (0.05, 5), (0.1, 3)])
def test_transition_jacobian_matches_central_differences(dt: float, substeps: int) -> None:
    rng = np.random.default_rng(int(dt * 1000) + substeps)
    for x, u in _random_states(rng, 60):
        _, a = transition(x, u, dt, MODEL, substeps)
        a_fd = _fd_jacobian(lambda s, u=u: transition(s, u, dt, MODEL, substeps)[0], x)
        scale = np.abs(a_fd).max(axis=1, keepdims=True) + 1e-9  # per output row
        np.testing.assert_allclose(a / scale, a_fd / scale, atol=2e-6)


def test_measurement_jacobian_matches_central_differences() -> None:
    rng = np.random.default_rng(7)
    for x, u in _random_states(rng, 40):
        _, h = measurement(x, u, MODEL)
        h_fd = _fd_jacobian(lambda s, u=u: measurement(s, u, MODEL)[0], x)
        np.testing.assert_allclose(h, h_fd, atol=1e-8)


def test_measurement_is_body_force_over_mass() -> None:
    rng = np.random.default_rng(8)
    for x, u in _random_states(rng, 10):
        y, _ = measurement(x, u, MODEL)
        fx = np.array([x[State.FX_FRONT] / 2] * 2 + [0.0, 0.0])
        fxb, fyb, _ = body_forces(fx, x[FY], u[Input.STEER], VEHICLE)
        assert y[Output.AX] == pytest.approx(fxb / VEHICLE.body.mass)
        assert y[Output.AY] == pytest.approx(fyb / VEHICLE.body.mass)
        assert y[Output.YAW_RATE] == x[State.YAW_RATE]
        assert y[Output.VX] == x[State.VX]


def test_force_matrix_is_eq2() -> None:
    rng = np.random.default_rng(9)
    for _ in range(10):
        steer = rng.uniform(-0.3, 0.3)
        fy, fxf = rng.normal(0, 2000, 4), rng.normal(0, 2000)
        fxb, fyb, mz = body_forces(np.r_[fxf / 2, fxf / 2, 0, 0], fy, steer, VEHICLE)
        np.testing.assert_allclose(force_matrix(steer, MODEL) @ np.r_[fy, fxf], [fxb, fyb, mz])


def test_continuous_model_is_the_four_wheel_model() -> None:
    rng = np.random.default_rng(10)
    for x, u in _random_states(rng, 10):
        dx = continuous_derivative(x, u, MODEL)
        fx = np.array([x[State.FX_FRONT] / 2] * 2 + [0.0, 0.0])
        dvx, dvy, dr, _, _ = four_wheel_derivatives(x[State.VX], x[State.VY],
                                                    x[State.YAW_RATE], fx, x[FY],
                                                    u[Input.STEER], VEHICLE)
        np.testing.assert_allclose(dx[:3], [dr, dvx, dvy], rtol=1e-12, atol=1e-12)
        assert dx[State.FX_FRONT] == 0.0


def test_force_update_is_the_exact_relaxation_step() -> None:
    """The force part of a sub-step (body frozen) is relaxation_step towards the Dugoff force."""
    body = VEHICLE.body
    rng = np.random.default_rng(11)
    work, params = TransitionWork.empty(), model_parameters(MODEL)
    for x, u in _random_states(rng, 10):
        for dt in (0.005, 0.05, 0.1):
            x_new = x.copy()
            relax_state(x_new, math.tan(u[Input.STEER]), u, dt, params, work.cf, work.tan_a,
                        work.dalpha)
            np.testing.assert_array_equal(x_new[:3], x[:3])
            np.testing.assert_array_equal(x_new[State.FX_FRONT], x[State.FX_FRONT])
            alpha = slip_angles(x[State.VX], x[State.VY], x[State.YAW_RATE], u[Input.STEER],
                                body.cg_to_front_axle, body.cg_to_rear_axle, body.track_width)
            fss = dugoff_lateral(alpha, u[FZ], MODEL.cornering_stiffness, MODEL.friction)[0]
            expected = relaxation_step(x[FY], fss, x[State.VX], MODEL.relaxation_length, dt)
            np.testing.assert_allclose(x_new[FY], expected, rtol=1e-12, atol=1e-9)


def _rk4_flow(x, u, duration, steps=4000):
    h = duration / steps
    for _ in range(steps):
        k1 = continuous_derivative(x, u, MODEL)
        k2 = continuous_derivative(x + h / 2 * k1, u, MODEL)
        k3 = continuous_derivative(x + h / 2 * k2, u, MODEL)
        k4 = continuous_derivative(x + h * k3, u, MODEL)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def test_discrete_transition_converges_to_the_continuous_flow() -> None:
    """Over 0.2 s of a turn-in the discrete map approaches RK4 of the ODE, at second order."""
    x = np.r_[0.0, 15.0, 0.0, 0, 0, 0, 0, 200.0]
    u = _input(math.radians(4.0))
    ref = _rk4_flow(x, u, 0.2)
    errors = []
    for n in (20, 40, 80, 160):
        x_end = transition(x, u, 0.2, MODEL, n)[0]
        errors.append(abs(x_end[State.VY] - ref[State.VY]) + abs(x_end[State.YAW_RATE]
                                                                 - ref[State.YAW_RATE]))
    # h = 10 ms (n = 20) is already within 0.1 %, and halving h quarters the error (2nd order)
    assert errors[0] < 1e-3 * (abs(ref[State.VY]) + abs(ref[State.YAW_RATE]))
    assert all(e2 < 0.3 * e1 for e1, e2 in zip(errors[:-1], errors[1:], strict=True))


@pytest.mark.parametrize("rate", [10.0, 20.0, 50.0, 100.0, 200.0])
@pytest.mark.parametrize("speed", [3.0, 15.0, 40.0])
def test_force_decay_factor_is_in_unit_interval_where_euler_is_not(rate: float,
                                                                   speed: float) -> None:
    """Exact exponential: e = exp(-|Vx| dt / sigma) in (0, 1]; Euler's 1 - |Vx| dt / sigma is
    negative (oscillating) for dt Vx / sigma > 1 and below -1 (divergent) for > 2."""
    dt = 1.0 / rate
    k = speed * dt / MODEL.relaxation_length
    x = np.r_[0.0, speed, 0.0, 1000.0, 0, 0, 0, 0]
    u = _input(0.0)
    work = TransitionWork.empty()
    factor = relax_state(x, 0.0, u, dt, model_parameters(MODEL), work.cf, work.tan_a,
                         work.dalpha)
    assert 0.0 < factor <= 1.0
    assert factor == pytest.approx(math.exp(-k))
    euler = 1.0 - k
    if rate == 20.0 and speed == 15.0:
        assert euler < -1.0  # 20 Hz at 15 m/s: explicit Euler diverges


@pytest.mark.parametrize("rate", [10.0, 20.0, 50.0, 100.0, 200.0])
def test_substeps_bound_the_explicit_part(rate: float) -> None:
    dt = 1.0 / rate
    n = substep_count(dt, MODEL, 0.01, 0.5)
    assert dt / n <= 0.01 + 1e-12
    assert dt / n * MODEL.omega_max <= 0.5 + 1e-12


@pytest.mark.parametrize("rate", [10.0, 20.0, 100.0])
def test_free_response_decays_at_any_rate(rate: float) -> None:
    """A perturbed straight-running state returns to rest without oscillating growth."""
    dt = 1.0 / rate
    n = substep_count(dt, MODEL, 0.01, 0.5)
    u = _input(0.0)
    x = np.r_[0.3, 15.0, 1.0, 3000.0, 3000.0, -2000.0, -2000.0, 0.0]
    for _ in range(int(3.0 * rate)):
        x = transition(x, u, dt, MODEL, n)[0]
    assert abs(x[State.VY]) < 1e-3 and abs(x[State.YAW_RATE]) < 1e-3
    assert np.all(np.abs(x[FY]) < 5.0)


def test_left_steer_steady_state_gives_positive_front_forces_and_ay() -> None:
    u = _input(math.radians(2.0))
    x = np.r_[0.0, 15.0, 0.0, 0, 0, 0, 0, 0]
    for _ in range(500):
        x = transition(x, u, 0.01, MODEL, 1)[0]
    y, _ = measurement(x, u, MODEL)
    assert x[State.FY_FL] > 0 and x[State.FY_FR] > 0
    assert x[State.YAW_RATE] > 0 and y[Output.AY] > 0


def test_mirror_symmetry() -> None:
    """delta -> -delta maps r, Vy -> -r, -Vy and Fy_left <-> -Fy_right (loads mirrored too)."""
    rng = np.random.default_rng(12)
    perm = [0, 1, 2, 4, 3, 6, 5, 7]
    sign = np.array([-1.0, 1.0, -1.0, -1.0, -1.0, -1.0, -1.0, 1.0])
    mirror = np.zeros((8, 8))
    mirror[np.arange(8), perm] = sign
    for x, u in _random_states(rng, 10):
        um = u.copy()
        um[Input.STEER] = -u[Input.STEER]
        um[FZ] = u[FZ][[1, 0, 3, 2]]
        xa = transition(x, u, 0.05, MODEL, 5)[0]
        xb = transition(mirror @ x, um, 0.05, MODEL, 5)[0]
        np.testing.assert_allclose(mirror @ xa, xb, rtol=1e-10, atol=1e-8)
