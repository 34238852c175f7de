"""Lateral forces and friction use mu_y = F_y / F_z (paper Eq 21) per tire and per axle, with
their standard deviations: the columns every estimator shares.

* Axle force: the sum of its two tires, variance from the filter's covariance.
* Tire force: the filter's variance plus the left/right split's consider term (Schmidt 1966).
  To first order in the load transfer, a tire force growing as F_z^p gives tire i the share
  1/2 + p (F_z,i / F_z,axle - 1/2) of its axle's force; with the model's own exponent p_m and
  the real tire's p uniform over :data:`TIRE_LOAD_EXPONENT` (Pacejka 2012, sec. 4.3.2),

      sigma_split,i = |F_y,axle| |F_z,i / F_z,axle - 1/2| sqrt(E[(p - p_m)^2]),

  equal and opposite on the two tires of an axle, so that it cancels in the axle sum.
* Loads: the accelerometer's noise through Eq 1, d F_z,i / d a_x = -+ m h / (2 L) and
  d F_z,i / d a_y = -+ m h b / (E L) (front; a / (E L) rear); the axle load moves with a_x only.
* mu_y: sigma_mu^2 = (sigma_Fy / F_z)^2 + (mu sigma_Fz / F_z)^2, force and load errors
  independent.

Why, and the coverage measured against the truth: docs/accuracy.md, "Friction use".

References
----------
Pacejka, H. B. (2012). *Tire and Vehicle Dynamics*, 3rd ed., Butterworth-Heinemann.
Schmidt, S. F. (1966). Application of state-space methods to navigation problems.
*Advances in Control Systems* 3, 293-340.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import njit
from sideslip.params.vehicle import VehicleParams
from sideslip.physics.wheels import WHEELS

Array = NDArray[np.float64]

#: The axles and the two wheel indices (into fl, fr, rl, rr) of each.
AXLES: dict[str, tuple[int, int]] = {"front": (0, 1), "rear": (2, 3)}

#: Range [-] of the exponent p of the real tire's lateral force over its load, F_y ~ F_z^p
#: (module docstring), taken as uniform.
TIRE_LOAD_EXPONENT: tuple[float, float] = (0.4, 1.0)

#: Columns :func:`friction_use` returns besides ``mu_y_<w>``.
FRICTION_USE_COLUMNS: tuple[str, ...] = (
    *(f"fy_{w}_std" for w in WHEELS), *(f"mu_y_{w}_std" for w in WHEELS),
    *(f"fy_{a}" for a in AXLES), *(f"fy_{a}_std" for a in AXLES),
    *(f"mu_y_{a}" for a in AXLES), *(f"mu_y_{a}_std" for a in AXLES),
)


def load_sensitivity(vehicle: VehicleParams) -> tuple[Array, Array]:
    """d F_z / d a_x and d F_z / d a_y of each tire's load by Eq 1 [kg], shape (4,) each
    (fl, fr, rl, rr)."""
    body = vehicle.body
    m, h, e, wheelbase = body.mass, body.cg_height, body.track_width, body.wheelbase
    pitch = m * h / (2.0 * wheelbase)
    roll_front = m * h * body.cg_to_rear_axle / (e * wheelbase)
    roll_rear = m * h * body.cg_to_front_axle / (e * wheelbase)
    d_ax = np.array([-pitch, -pitch, pitch, pitch])
    d_ay = np.array([-roll_front, roll_front, -roll_rear, roll_rear])
    return d_ax, d_ay


def split_error_factor(model_exponent: float) -> float:
    """sqrt(E[(p - p_m)^2]) [-] for p uniform over :data:`TIRE_LOAD_EXPONENT` (module
    docstring).

    Parameters
    ----------
    model_exponent : float
        p_m, the exponent of the model's own split [-]: 0 for a load-independent cornering
        stiffness.
    """
    lo, hi = TIRE_LOAD_EXPONENT
    cube = (hi - model_exponent) ** 3 - (lo - model_exponent) ** 3
    return math.sqrt(cube / (3.0 * (hi - lo)))


@njit
def _ratio(num: float, den: float, min_load: float) -> float:
    """num / den where den > min_load, else 0 (a lifted or unloaded wheel)."""
    return num / den if den > min_load else 0.0


@njit
def _positive(value: float) -> float:
    """max(value, 0), NaN kept (as np.maximum)."""
    return 0.0 if value < 0.0 else value


@njit
def _friction_rows(fy: Array, fy_var: Array, fy_cross: Array, fz: Array, d_ax: Array,
                   fz_var: Array, accel_std: float, min_load: float, split_factor: float,
                   out: Array) -> None:  # pragma: no cover - compiled; run as Python by the tests
    """The columns of :func:`friction_use` row by row into ``out`` (n, 20): mu_y, fy_std and
    mu_y_std per tire (fl, fr, rl, rr), then per axle (front, rear) the force, its std, mu_y
    and its std."""
    for k in range(fy.shape[0]):
        for a in range(2):
            left, right = 2 * a, 2 * a + 1
            f_axle = fy[k, left] + fy[k, right]
            z_axle = fz[k, left] + fz[k, right]
            var_axle = _positive(fy_var[k, left] + fy_var[k, right] + 2.0 * fy_cross[k, a])
            mu_axle = _ratio(f_axle, z_axle, min_load)
            z_axle_var = (d_ax[left] + d_ax[right]) ** 2 * accel_std**2
            out[k, 12 + a] = f_axle
            out[k, 14 + a] = math.sqrt(var_axle)
            out[k, 16 + a] = mu_axle
            out[k, 18 + a] = _ratio(math.sqrt(var_axle + mu_axle**2 * z_axle_var), z_axle,
                                    min_load)
            for i in (left, right):
                mu = _ratio(fy[k, i], fz[k, i], min_load)
                split = split_factor * f_axle * (_ratio(fz[k, i], z_axle, min_load) - 0.5)
                force_var = _positive(fy_var[k, i]) + split**2
                out[k, i] = mu
                out[k, 4 + i] = math.sqrt(force_var)
                out[k, 8 + i] = _ratio(math.sqrt(force_var + mu**2 * fz_var[i]), fz[k, i],
                                       min_load)


def friction_use(fy: Array, fy_var: Array, fy_cross: Array, fz: Array,
                 vehicle: VehicleParams, accel_std: float, min_load: float,
                 split_exponent: float = 0.0) -> dict[str, Array]:
    """mu_y per tire and per axle, the axle forces, and their standard deviations.

    Parameters
    ----------
    fy : ndarray, shape (n, 4)
        Lateral tire forces fl, fr, rl, rr [N] (the filter's mean).
    fy_var : ndarray, shape (n, 4)
        Their variances [N^2] (the filter's covariance diagonal).
    fy_cross : ndarray, shape (n, 2)
        Covariance of the left and right force of the front and of the rear axle [N^2].
    fz : ndarray, shape (n, 4)
        The loads the filter used (Eq 1 from the measured accelerations) [N].
    vehicle : VehicleParams
        For the loads' sensitivity to the accelerometer (:func:`load_sensitivity`).
    accel_std : float
        White noise of the accelerometer the loads were computed from [m/s^2].
    min_load : float
        Loads at or below this give mu_y = 0 and no band (a lifted wheel) [N].
    split_exponent : float
        The exponent p_m of the model's left/right split (:func:`split_error_factor`): 0 for
        a cornering stiffness independent of the load.

    Returns
    -------
    dict of str to ndarray, shape (n,)
        ``mu_y_<w>`` [-] and :data:`FRICTION_USE_COLUMNS`: ``fy_<w>_std``, ``fy_front``,
        ``fy_rear``, ``fy_front_std``, ``fy_rear_std`` [N]; ``mu_y_<w>_std``,
        ``mu_y_front``, ``mu_y_rear``, ``mu_y_front_std``, ``mu_y_rear_std`` [-].
    """
    d_ax, d_ay = load_sensitivity(vehicle)
    fz_var = (d_ax**2 + d_ay**2) * accel_std**2  # (4,)
    out = np.empty((fy.shape[0], 20))
    _friction_rows(np.ascontiguousarray(fy, dtype=np.float64),
                   np.ascontiguousarray(fy_var, dtype=np.float64),
                   np.ascontiguousarray(fy_cross, dtype=np.float64),
                   np.ascontiguousarray(fz, dtype=np.float64), d_ax, fz_var, float(accel_std),
                   float(min_load), split_error_factor(split_exponent), out)
    # the kernel's column order is mu_y_<w>, then FRICTION_USE_COLUMNS'
    names = (*(f"mu_y_{w}" for w in WHEELS), *FRICTION_USE_COLUMNS)
    return dict(zip(names, out.T, strict=True))
