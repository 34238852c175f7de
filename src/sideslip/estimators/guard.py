"""A physical plausibility guard on every method's estimates: a valid sample whose beta the
measurements forbid is set ``valid = 0``, reason ``IMPLAUSIBLE`` (:class:`.filter_policy.Reason`).

The checks use model-free bounds, not fitted to an estimator, above :data:`MIN_SPEED`:

* speed (Vx measured): |Vx - V| > max(:data:`SPEED_FLOOR`, :data:`SPEED_TOLERANCE` V);
* kinematics (every measurement available): beta has left the planar kinematics
  d beta / dt = (a_y cos beta - a_x sin beta) / V - r carried from a reference by more than
  :data:`BASE_TOLERANCE` + (:data:`BANK_ACCEL` / V + :data:`GYRO_BIAS`) x the reference's age.
  The reference is a plausible sample :data:`WINDOW` to 2 WINDOW old, renewed every WINDOW
  while the estimate is plausible and kept for up to :data:`REFERENCE_AGE` while it is not; a
  sample that is not valid or has a measurement masked drops it;
* rear slip (every measurement available): |tan beta - b r / V| > 3 mu_g F_zr / C_r, the
  brush model's full-sliding angle (Pacejka 2012, sec. 3.2.2) at mu_g = :data:`FRICTION_MARGIN`
  times the file's mu, unless |a_y| low-passed over WINDOW exceeds :data:`SLIDING_FRICTION` g.

Why these bounds and what they catch: docs/estimator.md, "Reason codes".

References
----------
Pacejka, H. B. (2012). *Tire and Vehicle Dynamics*, 3rd ed., Butterworth-Heinemann.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import njit
from sideslip.params.vehicle import VehicleParams
from sideslip.physics.kinematics import speed_from_rear_wheels
from sideslip.recording import Recording

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Relative and absolute tolerance of the estimate's Vx against the measured speed.
SPEED_TOLERANCE = 0.25
SPEED_FLOOR = 2.0  # [m/s]
#: Friction of the rear-slip bound, as a multiple of the file's (a file's mu is a guess).
FRICTION_MARGIN = 1.5
#: Friction [-] of the slowest slide the rear-slip bound allows.
SLIDING_FRICTION = 0.3
#: The kinematic check: the youngest age of its reference and the low-pass of |a_y| [s]; the
#: oldest reference [s] (at 15 m/s the tolerance is 11 deg there, far below a lost filter's
#: tens of degrees); and the tolerance: a constant [rad], a lateral acceleration that is not the
#: body's (a road bank or roll, g sin 6 deg) [m/s^2] and a gyro bias [rad/s].
WINDOW = 0.2
REFERENCE_AGE = 2.0
BASE_TOLERANCE = math.radians(2.0)
BANK_ACCEL = 9.81 * math.sin(math.radians(6.0))
GYRO_BIAS = math.radians(0.5)
#: Below this measured speed [m/s] nothing is judged (the estimators park below 3 m/s).
MIN_SPEED = 3.0


class Measured(NamedTuple):
    """The measurements the guard compares with, per sample (n,): yaw rate [rad/s], a_x, a_y
    [m/s^2], speed [m/s] (the estimators' measured Vx), and whether each of r, Vx, a_x, a_y is
    available (n, 4)."""

    yaw_rate: Array
    ax: Array
    ay: Array
    speed: Array
    available: BoolArray

    def rows(self, rows: slice) -> Measured:
        """The measurements of ``rows`` (views)."""
        return Measured(self.yaw_rate[rows], self.ax[rows], self.ay[rows], self.speed[rows],
                        self.available[rows])


#: Slots of the guard's carry (:data:`GUARD_START`): the time, the running integral of the
#: kinematics, the low-passed |a_y|, the reference (time, beta, integral; time NaN: none) and
#: the pending reference, the newest plausible sample that is not yet WINDOW old.
(G_T, G_INTEGRAL, G_AY, G_REF_T, G_REF_BETA, G_REF_INT, G_NEW_T, G_NEW_BETA,
 G_NEW_INT) = range(9)


def guard_start() -> Array:
    """The guard's carry at the start of a run (nothing seen yet)."""
    carry = np.full(9, np.nan)
    carry[G_INTEGRAL] = 0.0
    return carry


def measured_for_guard(recording: Recording, vehicle: VehicleParams) -> Measured:
    """The guard's measurements of a recording: the gyro, the accelerometer, the speed the
    estimators measure (the rear wheels by Eq 5, else ``vx``) and their availability
    (:func:`.filter_io.availability`)."""
    from sideslip.estimators.paper_ekf import availability, vx_source

    if vx_source(recording) == "wheels":
        speed = speed_from_rear_wheels(recording["omega_rl"], recording["omega_rr"],
                                       vehicle.tires.wheel_radius)
    else:
        speed = np.asarray(recording["vx"], dtype=float)
    return Measured(yaw_rate=recording["yaw_rate"], ax=recording["ax"], ay=recording["ay"],
                    speed=speed, available=availability(recording))


def rear_slip_limit(vehicle: VehicleParams) -> float:
    """tan of the rear tires' full-sliding slip angle at mu_g: 3 mu_g F_zr / C_r [-] (static
    load and stiffness of one rear tire)."""
    _, rear_load = vehicle.static_loads()
    mu = FRICTION_MARGIN * vehicle.tires.friction
    return 3.0 * mu * rear_load / vehicle.tires.cornering_stiffness_rear


def implausible(t: Array, beta: Array, vx: Array, valid: BoolArray, measured: Measured,
                vehicle: VehicleParams, carry: Array | None = None) -> tuple[BoolArray, Array]:
    """The valid samples that break a check of the module docstring.

    Parameters
    ----------
    t, beta, vx : ndarray, shape (n,)
        Time [s], the estimate's beta [rad] and Vx [m/s].
    valid : ndarray of bool, shape (n,)
        The estimator's validity.
    measured : Measured
        The measurements of the same samples.
    vehicle : VehicleParams
        The file the estimator assumed (b, the rear tires' stiffness and load, mu).
    carry : ndarray, optional
        The guard after the previous piece of the run (:func:`guard_start` for the first,
        the default); it is not modified.

    Returns
    -------
    mask : ndarray of bool, shape (n,)
        Valid samples that are not plausible.
    carry : ndarray
        The guard after the last sample, for the next piece.
    """
    state = guard_start() if carry is None else carry.copy()
    bad = np.zeros(t.size, dtype=np.bool_)
    limits = np.array([rear_slip_limit(vehicle), vehicle.body.cg_to_rear_axle,
                       SLIDING_FRICTION * vehicle.gravity])
    _judge(np.asarray(t, dtype=np.float64), np.asarray(beta, dtype=np.float64),
           np.asarray(vx, dtype=np.float64), np.asarray(valid, dtype=np.bool_),
           np.asarray(measured.yaw_rate, dtype=np.float64),
           np.asarray(measured.ax, dtype=np.float64), np.asarray(measured.ay, dtype=np.float64),
           np.asarray(measured.speed, dtype=np.float64),
           np.asarray(measured.available, dtype=np.bool_), limits, state, bad)
    return bad, state


@njit
def _judge(t: Array, beta: Array, vx: Array, valid: BoolArray, r: Array, ax: Array, ay: Array,
           speed: Array, avail: BoolArray, limits: Array, state: Array,
           bad: BoolArray) -> None:  # pragma: no cover - compiled; run as Python by the tests
    """The checks of the module docstring, sample by sample; ``state`` (the slots of
    :func:`guard_start`) updated in place, ``bad`` filled."""
    slip_limit, rear_arm, sliding_ay = limits[0], limits[1], limits[2]
    for k in range(t.shape[0]):
        dt = t[k] - state[G_T] if not math.isnan(state[G_T]) else 0.0
        state[G_T] = t[k]
        usable = avail[k, 0] and avail[k, 1] and avail[k, 2] and avail[k, 3]
        moving = speed[k] > MIN_SPEED
        if not (valid[k] and moving and usable):
            # nothing to judge, and the kinematics cannot be carried across: start afresh
            state[G_REF_T] = np.nan
            state[G_NEW_T] = np.nan
            state[G_AY] = np.nan
            if valid[k] and moving and avail[k, 1]:
                bad[k] = abs(vx[k] - speed[k]) > max(SPEED_FLOOR, SPEED_TOLERANCE * speed[k])
            continue
        v = speed[k]
        state[G_INTEGRAL] += ((ay[k] * math.cos(beta[k]) - ax[k] * math.sin(beta[k])) / v
                              - r[k]) * dt
        a = abs(ay[k])
        if math.isnan(state[G_AY]):
            state[G_AY] = a
        else:
            state[G_AY] += (1.0 - math.exp(-dt / WINDOW)) * (a - state[G_AY])
        # the pending reference becomes the reference once it is WINDOW old
        if not math.isnan(state[G_NEW_T]) and t[k] - state[G_NEW_T] >= WINDOW:
            state[G_REF_T] = state[G_NEW_T]
            state[G_REF_BETA] = state[G_NEW_BETA]
            state[G_REF_INT] = state[G_NEW_INT]
            state[G_NEW_T] = np.nan
        if not math.isnan(state[G_REF_T]) and t[k] - state[G_REF_T] > REFERENCE_AGE:
            state[G_REF_T] = np.nan  # too old to carry the kinematics: a new one is taken
        out = abs(vx[k] - speed[k]) > max(SPEED_FLOOR, SPEED_TOLERANCE * speed[k])
        slip = math.tan(beta[k]) - rear_arm * r[k] / v
        out = out or (state[G_AY] <= sliding_ay and abs(slip) > slip_limit)
        if not math.isnan(state[G_REF_T]):
            age = t[k] - state[G_REF_T]
            moved = beta[k] - state[G_REF_BETA] - (state[G_INTEGRAL] - state[G_REF_INT])
            out = out or abs(moved) > BASE_TOLERANCE + (BANK_ACCEL / v + GYRO_BIAS) * age
        bad[k] = out
        if not out and math.isnan(state[G_NEW_T]):
            state[G_NEW_T] = t[k]
            state[G_NEW_BETA] = beta[k]
            state[G_NEW_INT] = state[G_INTEGRAL]
