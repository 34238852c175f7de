"""Baselines every estimator must beat: zero, linear steady state from steer or yaw rate.

Linear single-track steady state (Rajamani 2012, sec. 3.4; Gillespie 1992, ch. 6), axle
cornering stiffness C_f = 2 C_alpha,f and C_r = 2 C_alpha,r, understeer gradient
K = (m / L)(b / C_f - a / C_r) [s^2/m]:

    r / delta    = V / (L + K V^2)
    beta / delta = (b - m a V^2 / (L C_r)) / (L + K V^2)
    beta / r     = (b - m a V^2 / (L C_r)) / V

At V -> 0 both reduce to the kinematic beta = b delta / L.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sideslip.params.vehicle import VehicleParams
from sideslip.physics.kinematics import guard_speed

BASELINES: tuple[str, ...] = ("zero", "linear_steer", "linear_yaw_rate")


def understeer_gradient(vehicle: VehicleParams) -> float:
    """K = (m / L)(b / C_f - a / C_r) [s^2/m] with axle stiffness 2 C_alpha per axle."""
    b = vehicle.body
    cf = 2.0 * vehicle.tires.cornering_stiffness_front
    cr = 2.0 * vehicle.tires.cornering_stiffness_rear
    return b.mass / b.wheelbase * (b.cg_to_rear_axle / cf - b.cg_to_front_axle / cr)


def _beta_numerator(speed: NDArray[np.float64], vehicle: VehicleParams) -> NDArray[np.float64]:
    b = vehicle.body
    cr = 2.0 * vehicle.tires.cornering_stiffness_rear
    return b.cg_to_rear_axle - b.mass * b.cg_to_front_axle * speed**2 / (b.wheelbase * cr)


def beta_linear_from_steer(steer: ArrayLike, speed: ArrayLike,
                           vehicle: VehicleParams) -> NDArray[np.float64]:
    """Steady-state beta of the linear single-track model from steer and speed [rad]."""
    v = np.abs(np.asarray(speed, dtype=float))
    den = vehicle.wheelbase + understeer_gradient(vehicle) * v**2
    return _beta_numerator(v, vehicle) / den * np.asarray(steer, dtype=float)


def beta_linear_from_yaw_rate(yaw_rate: ArrayLike, speed: ArrayLike,
                              vehicle: VehicleParams) -> NDArray[np.float64]:
    """Steady-state beta of the linear single-track model from yaw rate and speed [rad], with
    the guarded speed (:func:`sideslip.physics.guard_speed`) in the 1/V term."""
    v = np.abs(np.asarray(speed, dtype=float))
    return _beta_numerator(v, vehicle) * np.asarray(yaw_rate, dtype=float) / guard_speed(v)


def yaw_rate_gain(speed: ArrayLike, vehicle: VehicleParams) -> NDArray[np.float64]:
    """Steady-state r / delta of the linear single-track model [1/s]."""
    v = np.asarray(speed, dtype=float)
    return v / (vehicle.wheelbase + understeer_gradient(vehicle) * v**2)
