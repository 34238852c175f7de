"""The paper's model for the EKF: its constants, the continuous model and its discretisation.

State, input and output are those of the paper (Eqs 16-18, indices in
:mod:`sideslip.estimators.state`)::

    x = [r, Vx, Vy, Fy_fl, Fy_fr, Fy_rl, Fy_rr, Fx_front]
    u = [delta, Fz_fl, Fz_fr, Fz_rl, Fz_rr]
    y = [r, Vx, ax, ay]

Continuous-time model (Eq 2 with Eq 10 as the force dynamics)::

    dr/dt  = Mz / Iz
    dVx/dt = Vy r + Fx_body / m
    dVy/dt = -Vx r + Fy_body / m
    dFy_i/dt = |Vx| / sigma (Fy_dugoff(alpha_i, Fz_i) - Fy_i)      (Eq 10, alpha_i by Eq 3)
    dFx_front/dt = 0 (+ white noise: a random walk)

with the body force and moment of :func:`sideslip.physics.body_forces` for wheel forces
Fx = [Fx_front/2, Fx_front/2, 0, 0] and Fy from the state, the pure-lateral Dugoff force
(sigma_x = 0, :func:`sideslip.physics.dugoff_lateral`), and outputs y = [r, Vx, Fx_body/m,
Fy_body/m] (an ideal accelerometer at the CG).

Discretisation (kernels in :mod:`.ekf_transition`): n equal sub-steps h = dt/n <=
min(max_substep, stability / omega_max) (:func:`substep_count`), each a Strang splitting
B(h/2) F(h) B(h/2) of the body (forces frozen) and the exact solution of Eq 10 (body frozen),
with omega_max^2 = sum C_i / (m sigma) + sum x_i^2 C_i / (Iz sigma), the trace bound of
M^-1 K of the linearised (Vy, r) system. Why, its order and its stability: docs/estimator.md,
"Discretisation".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sideslip.estimators.state import State
from sideslip.params.vehicle import VehicleParams
from sideslip.physics.kinematics import LOW_SPEED_GUARD
from sideslip.physics.wheels import FRONT, SIDE

Array = NDArray[np.float64]

_R, _VX, _VY, _FX = int(State.YAW_RATE), int(State.VX), int(State.VY), int(State.FX_FRONT)


@dataclass(frozen=True, slots=True, kw_only=True)
class PaperModel:
    """Constants of the estimator's model, precomputed once from a :class:`VehicleParams`.

    Parameters
    ----------
    vehicle : VehicleParams
        The vehicle file the constants come from.
    mass, yaw_inertia : float
        m [kg], Iz [kg m^2].
    cg_to_front_axle, track_width : float
        a, E [m].
    wheel_x, wheel_y : ndarray, shape (4,)
        Wheel positions from the CG in body axes [m]: (a, a, -b, -b), (E/2, -E/2, E/2, -E/2).
    steered : ndarray, shape (4,)
        1 for the front wheels, 0 for the rear.
    cornering_stiffness : ndarray, shape (4,)
        C_alpha of each tire [N/rad] (front, front, rear, rear from the vehicle file).
    friction : float
        mu [-].
    relaxation_length : float
        sigma [m].
    speed_guard : float
        Low-speed guard of the slip-angle denominators [m/s] (Eq 3).
    omega_max : float
        Upper bound of the body/tire-force oscillation frequency [rad/s] (module docstring).
    """

    vehicle: VehicleParams
    mass: float
    yaw_inertia: float
    cg_to_front_axle: float
    track_width: float
    wheel_x: Array
    wheel_y: Array
    steered: Array
    cornering_stiffness: Array
    friction: float
    relaxation_length: float
    speed_guard: float
    omega_max: float

    @classmethod
    def from_vehicle(cls, vehicle: VehicleParams,
                     speed_guard: float = LOW_SPEED_GUARD) -> PaperModel:
        """Precompute the model constants of ``vehicle``."""
        body, tires = vehicle.body, vehicle.tires
        a, b, e = body.cg_to_front_axle, body.cg_to_rear_axle, body.track_width
        wheel_x = np.array([a, a, -b, -b])
        c = np.array([tires.cornering_stiffness_front] * 2 + [tires.cornering_stiffness_rear] * 2)
        sigma = tires.relaxation_length
        omega2 = (c.sum() / (body.mass * sigma)
                  + float(np.sum(wheel_x**2 * c)) / (body.yaw_inertia * sigma))
        return cls(vehicle=vehicle, mass=body.mass, yaw_inertia=body.yaw_inertia,
                   cg_to_front_axle=a, track_width=e, wheel_x=wheel_x,
                   wheel_y=SIDE * e / 2, steered=FRONT.astype(float),
                   cornering_stiffness=c, friction=tires.friction,
                   relaxation_length=sigma, speed_guard=speed_guard,
                   omega_max=math.sqrt(omega2))


class ModelParams(NamedTuple):
    """A :class:`PaperModel`'s constants as the kernels read them (:func:`model_parameters`):
    scalars and 4-tuples (fl, fr, rl, rr), same names and units, ``steered`` as bools, plus
    1/m, 1/Iz (``inv_mass``, ``inv_yaw_inertia``), b, L [m] and ``rear_axle_stiffness``
    2 C_alpha,rear [N/rad] (the initial Vy)."""

    mass: float
    inv_mass: float
    yaw_inertia: float
    inv_yaw_inertia: float
    cg_to_front_axle: float
    cg_to_rear_axle: float
    wheelbase: float
    rear_axle_stiffness: float
    friction: float
    relaxation_length: float
    speed_guard: float
    wheel_x: tuple[float, float, float, float]
    wheel_y: tuple[float, float, float, float]
    steered: tuple[bool, bool, bool, bool]
    cornering_stiffness: tuple[float, float, float, float]


def model_parameters(model: PaperModel) -> ModelParams:
    """The kernels' constants of a :class:`.paper_model.PaperModel`."""
    veh = model.vehicle

    def four(values: np.ndarray) -> tuple[float, float, float, float]:
        a, b, c, d = (float(v) for v in values)
        return a, b, c, d

    fl, fr, rl, rr = (bool(s > 0.5) for s in model.steered)
    return ModelParams(
        mass=model.mass, inv_mass=1.0 / model.mass, yaw_inertia=model.yaw_inertia,
        inv_yaw_inertia=1.0 / model.yaw_inertia, cg_to_front_axle=model.cg_to_front_axle,
        cg_to_rear_axle=veh.body.cg_to_rear_axle, wheelbase=veh.wheelbase,
        rear_axle_stiffness=2.0 * veh.tires.cornering_stiffness_rear, friction=model.friction,
        relaxation_length=model.relaxation_length, speed_guard=model.speed_guard,
        wheel_x=four(model.wheel_x), wheel_y=four(model.wheel_y), steered=(fl, fr, rl, rr),
        cornering_stiffness=four(model.cornering_stiffness))



def substep_count(dt: float, model: PaperModel, max_substep: float,
                  stability: float = 0.5) -> int:
    """Number of sub-steps n of a sample interval ``dt`` [s]: h = dt / n <= min(max_substep,
    stability / omega_max)."""
    h_max = min(max_substep, stability / model.omega_max)
    return max(1, math.ceil(dt / h_max - 1e-9))


def force_matrix(steer: float, model: PaperModel) -> Array:
    """G (3, 5) with [Fx_body, Fy_body, Mz] = G @ [Fy_fl, Fy_fr, Fy_rl, Fy_rr, Fx_front]: Eq 2
    (:mod:`sideslip.physics.four_wheel`), linear in the forces for a given steer angle."""
    cd, sd = math.cos(steer), math.sin(steer)
    c = np.array([cd, cd, 1.0, 1.0])
    s = np.array([sd, sd, 0.0, 0.0])
    g = np.empty((3, 5))
    g[0, :4] = -s
    g[1, :4] = c
    g[2, :4] = model.wheel_x * c + model.wheel_y * s
    g[0, 4] = cd
    g[1, 4] = sd
    g[2, 4] = model.cg_to_front_axle * sd
    return g
