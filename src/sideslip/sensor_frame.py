"""The log's sensors brought to what the model measures: offsets removed, the accelerometers
moved to the CG, gravity taken out, from a sensor description (:mod:`sideslip.params.sensors`).

The four-wheel model's outputs are the yaw rate and the CG's planar body-axis acceleration
(Eq 2, Eq 18). An IMU at rho = (x, y, z) from the CG reads, as a rigid body's point,

    a_P = a_CG + omega' x rho + omega x (omega x rho),   omega = (p, q, r),

(Greenwood 1988, *Principles of Dynamics*, sec. 2.4), so
a_CG = a_P - omega' x rho - omega x (omega x rho), with r from the (offset-free) yaw rate and p, q
from the log's ``roll_rate``, ``pitch_rate`` where it has them (0 otherwise: then the terms of
the roll and pitch motion, e.g. -p' z on y, stay in the reading). The angular accelerations are
the rates' derivatives by a centred quadratic fit over 0.25 s
(:func:`sideslip.derived_channels.speed_derivative`). A strapdown accelerometer also reads
gravity through roll phi and pitch theta (+g sin phi on y, -g sin theta on x, ISO 8855): it is
removed where the log has ``roll`` and ``pitch`` (an INS), and otherwise stays (said in a
note). Known constant offsets are subtracted first.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sideslip.derived_channels import speed_derivative
from sideslip.params.sensors import Sensors
from sideslip.recording import Recording

Array = NDArray[np.float64]


def cg_acceleration(ax: Array, ay: Array, rates: tuple[Array, Array, Array],
                    accels: tuple[Array, Array, Array],
                    rho: tuple[float, float, float]) -> tuple[Array, Array]:
    """The CG's body-axis (ax, ay) [m/s^2] from an accelerometer at ``rho`` [m] (module
    docstring): a_P - omega' x rho - omega x (omega x rho), x and y components.

    Parameters
    ----------
    ax, ay : ndarray
        The accelerometer's readings [m/s^2].
    rates, accels : tuple of 3 ndarray
        (p, q, r) [rad/s] and (p', q', r') [rad/s^2].
    rho : tuple of 3 float
        The accelerometer relative to the CG, body axes [m].
    """
    p, q, r = rates
    dp, dq, dr = accels
    x, y, z = rho
    # omega' x rho
    ex = dq * z - dr * y
    ey = dr * x - dp * z
    # omega x (omega x rho) = omega (omega . rho) - rho |omega|^2
    dot = p * x + q * y + r * z
    w2 = p * p + q * q + r * r
    cx = p * dot - x * w2
    cy = q * dot - y * w2
    return ax - ex - cx, ay - ey - cy


def to_model_frame(recording: Recording, sensors: Sensors, gravity: float
                   ) -> tuple[Recording, list[str]]:
    """``recording`` with the offsets ``sensors`` gives removed and the accelerometers moved to
    the CG (module docstring), and the notes that say what was done and what could not be.
    A channel the recording's ``metadata["derived"]`` lists (an ``ax`` from the speed) is no
    accelerometer's and is left as it is."""
    notes: list[str] = []
    changed: dict[str, Array] = {}
    derived = set(recording.metadata.get("derived", ()))  # no sensor's: nothing to correct
    for channel, bias in (("steer", sensors.steer_bias), ("yaw_rate", sensors.gyro_bias),
                          ("ax", sensors.accel_bias_x), ("ay", sensors.accel_bias_y)):
        if bias and channel in recording and channel not in derived:
            changed[channel] = recording[channel] - bias
    if changed:
        notes.append(f"{', '.join(changed)}: the offsets of {sensors.source} removed")

    def current(name: str) -> Array:
        return changed.get(name, recording[name] if name in recording
                           else np.zeros(len(recording)))

    if any(sensors.imu_position) and recording.has("ax", "ay"):
        t = recording.t
        rates = (current("roll_rate"), current("pitch_rate"), current("yaw_rate"))
        accels = (speed_derivative(t, rates[0]), speed_derivative(t, rates[1]),
                  speed_derivative(t, rates[2]))
        ax, ay = cg_acceleration(current("ax"), current("ay"), rates, accels,
                                 sensors.imu_position)
        changed["ay"] = ay
        if "ax" not in derived:
            changed["ax"] = ax
        missing = [c for c in ("roll_rate", "pitch_rate") if c not in recording]
        notes.append("ax, ay: moved from the IMU at "
                     f"({', '.join(f'{c:g}' for c in sensors.imu_position)}) m to the CG"
                     + (f" (no {' or '.join(missing)} channel: those terms stay)"
                        if missing else ""))
    if sensors.gravity_in_accel and recording.has("ax", "ay"):
        if recording.has("roll", "pitch"):
            if "ax" not in derived:
                changed["ax"] = current("ax") + gravity * np.sin(recording["pitch"])
            changed["ay"] = current("ay") - gravity * np.sin(recording["roll"])
            notes.append("ax, ay: gravity through roll and pitch removed")
        else:
            notes.append("ax, ay: the accelerometers read gravity through roll and pitch, and "
                         "the log has no roll and pitch channels to remove it")
    if not changed:
        return recording, notes
    return recording.with_channels(changed), notes
