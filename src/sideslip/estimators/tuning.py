"""Q, R and P_0 of the paper's EKF: R from the sensor specification, Q from a model-error budget.

* R = diag(gyro_std^2, std(Vx)^2, accel_std^2, accel_std^2) for y = [r, Vx, ax, ay], each plus
  a model-output floor squared; std(Vx) = R_w wheel_speed_std / sqrt(2) for the mean of the two
  rear wheels (Eq 5), or a ``vx`` channel's std.
* Q_k = diag(q) dt with q = ``yaw_accel_noise``^2 (r), ``body_accel_noise``^2 (Vx, Vy),
  (``tire_force_noise`` mu Fz_i)^2 (Fy_i, at the input's load) and (m ``longitudinal_jerk``)^2
  (Fx_front, a random walk).
* P_0 = diag(std^2), std: r's and Vx's as in R (sensor and floor in quadrature),
  ``init_vy_std``, ``init_fy_std`` per Fy, max(m accel_std, ``init_fx_std``) for Fx_front.

The budget and its reasoning: docs/estimator.md, "Covariance and tuning".
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sideslip.estimators.state import FY, N_STATES, Output, State
from sideslip.params.noise import NoiseSpec
from sideslip.params.vehicle import VehicleParams

Array = NDArray[np.float64]


def wheel_speed_vx_std(noise: NoiseSpec, vehicle: VehicleParams) -> float:
    """std of Vx from the mean of the two rear wheels (Eq 5): R_w wheel_speed_std / sqrt(2)."""
    return vehicle.tires.wheel_radius * noise.wheel_speed_std / math.sqrt(2.0)


def measurement_noise(noise: NoiseSpec, vx_std: float, *, yaw_rate_floor: float,
                      vx_floor: float, accel_floor: float) -> Array:
    """Measurement-noise covariance R (4, 4) for y = [r, Vx, ax, ay] (module docstring).

    Parameters
    ----------
    noise : NoiseSpec
        Sensor specification: gyro_std [rad/s], accel_std [m/s^2].
    vx_std : float
        std of the measured Vx [m/s] (:func:`wheel_speed_vx_std` for wheel speeds).
    yaw_rate_floor, vx_floor, accel_floor : float
        Model-output floors added in quadrature [rad/s], [m/s], [m/s^2].
    """
    r = np.zeros((4, 4))
    r[Output.YAW_RATE, Output.YAW_RATE] = noise.gyro_std**2 + yaw_rate_floor**2
    r[Output.VX, Output.VX] = vx_std**2 + vx_floor**2
    r[Output.AX, Output.AX] = noise.accel_std**2 + accel_floor**2
    r[Output.AY, Output.AY] = noise.accel_std**2 + accel_floor**2
    return r


def process_noise_intensity(vehicle: VehicleParams, *, yaw_accel_noise: float,
                            body_accel_noise: float, longitudinal_jerk: float,
                            tire_force_noise: float) -> tuple[Array, float]:
    """Continuous-time process-noise intensities (module docstring): a constant and a load part.

    Returns
    -------
    q_const : ndarray, shape (8,)
        Intensities of r [rad^2/s^3], Vx, Vy [m^2/s^3] and Fx_front [N^2/s]; 0 for the forces.
    q_load : float
        Coefficient (tire_force_noise mu)^2 [1/s]: the Fy_i intensity is q_load Fz_i^2.
    """
    q = np.zeros(N_STATES)
    q[State.YAW_RATE] = yaw_accel_noise**2
    q[State.VX] = body_accel_noise**2
    q[State.VY] = body_accel_noise**2
    q[State.FX_FRONT] = (vehicle.body.mass * longitudinal_jerk) ** 2
    return q, (tire_force_noise * vehicle.tires.friction) ** 2


def process_noise(q_const: Array, q_load: float, fz: Array, dt: float) -> Array:
    """Discrete Q_k = diag(q) dt (8, 8) for loads ``fz`` (4,) [N]; negative loads count as 0."""
    q = q_const.copy()
    q[FY] = q_load * np.maximum(fz, 0.0) ** 2
    return np.diag(q * dt)


def initial_covariance(vehicle: VehicleParams, noise: NoiseSpec, vx_std: float, *,
                       yaw_rate_floor: float, vx_floor: float, init_vy_std: float,
                       init_fy_std: float, init_fx_std: float) -> Array:
    """Diagonal P_0 (8, 8) for a state initialised from one sample (module docstring)."""
    std = np.zeros(N_STATES)
    std[State.YAW_RATE] = math.hypot(noise.gyro_std, yaw_rate_floor)
    std[State.VX] = math.hypot(vx_std, vx_floor)
    std[State.VY] = init_vy_std
    std[FY] = init_fy_std
    std[State.FX_FRONT] = max(vehicle.body.mass * noise.accel_std, init_fx_std)
    return np.diag(std**2)
