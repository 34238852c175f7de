"""Channels a log may lack that the estimators can derive: the longitudinal acceleration from
the measured speed.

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
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.recording import Recording

Array = NDArray[np.float64]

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
