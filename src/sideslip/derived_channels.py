"""Channels a log may lack that the estimators can derive: the longitudinal acceleration from
the measured speed, and the road-wheel angle from the steering-wheel angle and a steering ratio.

A car's own CAN bus often gives only steer, yaw rate, a_y and a speed. The filters need a_x
for the loads (Eq 1) and as the measurement of the front drive force. Without an accelerometer
channel it is taken as the derivative of the measured speed (the rear wheels' mean x the wheel
radius, Eq 5, or the ``vx`` channel), fitted by a local quadratic over :data:`AX_WINDOW`
(Savitzky and Golay 1964: the least-squares polynomial's derivative, centred, so without lag).

What it misses, against an accelerometer at the CG: the body-axis a_x = dVx/dt - r Vy, so the
derivative lacks -r Vy = -beta r V, about beta a_y (0.17 m/s^2 at 0.5 g and beta = 2 deg);
and wheel speeds read the wheels, not the body, under longitudinal slip (hard braking or
traction). Both are small against the 1 m/s^2 accelerometer noise the paper assumes, and the
result carries none of an accelerometer's offset or gravity through pitch.

A car's bus gives the steering-wheel angle, not the road-wheel angle of the model (Eq 3): the
road-wheel angle is delta = delta_sw / i(V) with the steering ratio i, a constant or a table
over the speed (a variable-ratio or speed-dependent steering; the speed is the measured Vx),
linear between its rows and held beyond them. What it misses: the steering's compliance (the
road wheels turn less than the ratio says under a large aligning torque) and Ackermann
geometry (the filters take one angle for both front wheels, as the paper does).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.recording import Recording

Array = NDArray[np.float64]

#: A steering ratio: a constant, or rows (speed [m/s], ratio [-]) with the speeds increasing.
SteeringRatio = float | tuple[tuple[float, float], ...]

#: Length of the quadratic fit [s]: a 0.25 s window passes the 0.5-2 Hz of a driver's speed
#: changes and averages 25 samples of wheel-speed noise at 100 Hz.
AX_WINDOW = 0.25


def speed_derivative(t: Array, speed: Array, window: float = AX_WINDOW) -> Array:
    """d speed / dt [m/s^2] by a centred quadratic least-squares fit over ``window`` [s].

    Parameters
    ----------
    t : ndarray, shape (n,)
        Uniform sample times [s].
    speed : ndarray, shape (n,)
        Speed [m/s], finite (a recording's channels are).
    window : float
        Fit length [s]; at least 5 samples are used.

    Returns
    -------
    ndarray, shape (n,)
        Exact for a speed that is a polynomial of degree <= 2 over each window.
    """
    from scipy.signal import savgol_filter

    n = t.size
    v = np.asarray(speed, dtype=np.float64)
    if n < 5:
        raise SideslipError("ax: too few samples to derive it from the speed (at least 5)")
    dt = float(np.median(np.diff(t)))
    width = max(5, int(round(window / dt)) | 1)
    width = min(width, n if n % 2 else n - 1)
    return np.asarray(savgol_filter(v, width, 2, deriv=1, delta=dt, mode="interp"),
                      dtype=np.float64)


def with_derived_ax(recording: Recording, speed: Array, source: str) -> tuple[Recording, str]:
    """``recording`` with an ``ax`` channel derived from ``speed`` (module docstring), and the
    warning that says so.

    Samples whose speed is not usable (a ``gap``, ``avail_vx`` = 0) get ``avail_ax`` = 0: the
    filters then hold the last usable ax, as for a dropped accelerometer sample.
    The recording's ``metadata["derived"]`` lists the channel.
    """
    if "ax" in recording:
        return recording, ""
    t = recording.t
    ax = speed_derivative(t, speed)
    usable = np.ones(t.size, dtype=bool)
    for flag in ("gap", "avail_vx"):
        if flag in recording:
            bad = recording[flag] > 0.5 if flag == "gap" else recording[flag] < 0.5
            usable &= ~bad
    channels = {"ax": ax}
    if not usable.all():
        channels["avail_ax"] = usable.astype(np.float64)
    out = recording.with_channels(channels, {"ax": "m/s^2"})
    derived = [*out.metadata.get("derived", ()), "ax"]
    out = dataclasses.replace(out, metadata={**out.metadata, "derived": derived})
    note = (f"ax: no accelerometer channel; derived as the derivative of the {source} "
            f"(a {1000.0 * AX_WINDOW:.0f} ms quadratic fit), which lacks the "
            "accelerometer's -r Vy (about beta a_y: 0.17 m/s^2 at 0.5 g and beta 2 deg)")
    return out, note


def check_steering_ratio(ratio: object, where: str) -> SteeringRatio:
    """``ratio`` as a :data:`SteeringRatio`, or a :class:`SideslipError` naming ``where``.

    A number > 0, or a list of at least two ``[speed, ratio]`` rows with the speeds [m/s]
    increasing and every ratio > 0.
    """
    def number(x: object) -> float | None:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            return None
        return float(x)

    single = number(ratio)
    if single is not None:
        if single <= 0.0:
            raise SideslipError(f"{where}: steering_ratio must be > 0, got {single:g}")
        return single
    rows: list[tuple[float, float]] = []
    if isinstance(ratio, (list, tuple)):
        for row in ratio:
            pair = [number(x) for x in row] if isinstance(row, (list, tuple)) else []
            if len(pair) != 2 or pair[0] is None or pair[1] is None:
                rows = []
                break
            rows.append((pair[0], pair[1]))
    if len(rows) < 2:
        raise SideslipError(f"{where}: steering_ratio must be a number or a table of at least "
                            f"two [speed m/s, ratio] rows, e.g. [[0, 16.0], [30, 14.5]]; got "
                            f"{ratio!r}")
    speeds = [r[0] for r in rows]
    if any(b <= a for a, b in zip(speeds, speeds[1:], strict=False)):
        raise SideslipError(f"{where}: steering_ratio: the speeds must increase, got {speeds}")
    if any(r[1] <= 0.0 for r in rows):
        raise SideslipError(f"{where}: steering_ratio: every ratio must be > 0")
    return tuple(rows)


def road_wheel_angle(steering_wheel: Array, speed: Array, ratio: SteeringRatio) -> Array:
    """delta = delta_sw / i(V) [rad] (module docstring): ``ratio`` a constant or a table over
    ``speed`` [m/s], linear between its rows and held beyond them."""
    sw = np.asarray(steering_wheel, dtype=np.float64)
    if isinstance(ratio, float):
        return sw / ratio
    table = np.asarray(ratio, dtype=np.float64)
    return np.asarray(sw / np.interp(speed, table[:, 0], table[:, 1]), dtype=np.float64)


def with_road_wheel_angle(recording: Recording, speed: Array) -> tuple[Recording, str]:
    """``recording`` with ``steer`` from its ``steering_wheel`` and the steering ratio in
    ``metadata["steering_ratio"]`` (a channel map's ``steering_ratio``), and the note that
    says so. A recording with ``steer`` is returned as it is."""
    if "steer" in recording or "steering_wheel" not in recording:
        return recording, ""
    given = recording.metadata.get("steering_ratio")
    if given is None:
        raise SideslipError(f"{recording.source}: channel 'steering_wheel' has no steering "
                            "ratio: give steering_ratio (a number, or [[speed m/s, ratio], "
                            "...]) in the map's [channels.steering_wheel], or a 'steer' "
                            "channel (road-wheel angle)")
    ratio = check_steering_ratio(given if isinstance(given, (int, float)) else
                                 tuple(tuple(r) for r in given),
                                 f"{recording.source}: metadata")
    steer = road_wheel_angle(recording["steering_wheel"], speed, ratio)
    out = recording.with_channels({"steer": steer}, {"steer": "rad"})
    how = (f"the ratio {ratio:g}" if isinstance(ratio, float) else
           f"a ratio of {ratio[0][1]:g}-{ratio[-1][1]:g} over {ratio[0][0]:g}-{ratio[-1][0]:g} "
           "m/s")
    return out, f"steer: the road-wheel angle from steering_wheel with {how}"
