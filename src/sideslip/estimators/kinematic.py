"""Model-free sideslip from position and heading (paper Eqs 19-20).

beta_kinematic = nu - psi, with the track angle nu = atan2(dY/dt, dX/dt) from the derivative of
the CG position (local east/north) and the heading psi from the ``heading`` channel or, failing
that, the yaw of the orientation quaternion (as the paper does).

Differentiation
---------------
The position is differentiated with a Savitzky-Golay filter (cubic, window 1.0 s by default;
Savitzky and Golay 1964; :func:`savgol_interior`, equal to scipy.signal.savgol_filter away from
the ends). The window is centred, so the derivative
has no lag inside the record (it is an offline, zero-phase estimate; an online version would lag
by half a window, 0.5 s). The heading is smoothed by the same filter (order 0) so that both
angles see the same bandwidth; it is unwrapped first and the difference wrapped to (-pi, pi].
The window trades noise against bias: on paper-sine (punto, seed 0, 2 cm / 0.1 deg noise,
100 Hz) the kinematic beta RMSE against the truth is 0.38 / 0.20 / 0.094 / 0.091 deg for cubic
windows of 0.3 / 0.5 / 0.8 / 1.0 s, and 0.18 / 0.25 / 0.58 deg for quadratic windows of
0.3 / 0.5 / 0.8 s (the quadratic's bias grows with the window). A longer window flattens
faster maneuvers; the baseline is the model-free reference, not the estimator.

Validity
--------
The track angle is undefined at standstill: samples whose ground speed from the derivative is
below ``min_speed`` (default 2 m/s), and the first and last half window, are flagged invalid.
So is every sample whose window holds a step of the pose that no car makes between two fixes,
the heading turning faster than ``max_yaw_rate`` (3 rad/s) or the position moving faster
than ``max_speed`` (100 m/s): a re-initialised INS, a GNSS jump or two logs joined; the
window's polynomial would spread the step over a whole window of beta.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.recording import Recording


@dataclass(frozen=True, slots=True, kw_only=True)
class KinematicConfig:
    """Settings of the kinematic sideslip.

    Parameters
    ----------
    window : float
        Savitzky-Golay window length [s].
    polyorder : int
        Savitzky-Golay polynomial order.
    min_speed : float
        Ground speed below which the track angle is undefined [m/s].
    max_yaw_rate, max_speed : float
        A heading [rad/s] or position [m/s] that changes faster between two fixes is a step
        of the pose, not motion (module docstring).
    """

    window: float = 1.0
    polyorder: int = 3
    min_speed: float = 2.0
    max_yaw_rate: float = 3.0
    max_speed: float = 100.0


def heading_from_quaternion(w: NDArray[np.float64], x: NDArray[np.float64],
                            y: NDArray[np.float64], z: NDArray[np.float64]) -> NDArray[np.float64]:
    """Yaw angle of a body-to-ENU quaternion (ZYX Euler convention) [rad]."""
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def wrap_angle(angle: NDArray[np.float64]) -> NDArray[np.float64]:
    """Wrap to (-pi, pi] [rad]."""
    return np.pi - np.mod(np.pi - angle, 2.0 * np.pi)


def savgol_interior(x: NDArray[np.float64], window: int, polyorder: int, deriv: int = 0,
                    delta: float = 1.0) -> NDArray[np.float64]:
    """Savitzky-Golay smoothing / derivative of ``x``, valid at least half a window from the ends.

    Equal to ``scipy.signal.savgol_filter(x, window, polyorder, deriv, delta)`` away from the
    ends (the least-squares polynomial of the centred window, evaluated at its centre); the first
    and last ``window // 2`` samples are not (they are zero-padded here), and the callers flag
    them invalid. Written with numpy because importing ``scipy.signal`` costs ~2 s at start-up.
    """
    half = window // 2
    z = np.arange(-half, half + 1, dtype=float)
    vander = z[:, None] ** np.arange(polyorder + 1)[None, :]
    coeffs = np.linalg.pinv(vander)[deriv] * math.factorial(deriv) / delta**deriv
    # y[k] = sum_i coeffs[i] x[k + z_i]: a correlation, i.e. a convolution with reversed taps
    return np.convolve(x, coeffs[::-1], mode="same")


def has_pose(recording: Recording) -> bool:
    """True when the recording has position and a heading (channel or quaternion)."""
    return recording.has("pos_x", "pos_y") and (
        "heading" in recording or recording.has("quat_w", "quat_x", "quat_y", "quat_z"))


def kinematic_sideslip(
    recording: Recording, config: KinematicConfig | None = None
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """beta_kinematic = track angle - heading (paper Eqs 19-20).

    Parameters
    ----------
    recording : Recording
        Needs ``pos_x``, ``pos_y`` and ``heading`` (or ``quat_*``); uses ``gnss_fresh`` when
        present to differentiate the fixes only (held samples carry no new information).
    config : KinematicConfig, optional

    Returns
    -------
    beta : ndarray, shape (n,)
        Kinematic sideslip [rad]; 0 where invalid.
    valid : ndarray of bool, shape (n,)
        False at standstill / below ``min_speed`` and within half a window of the ends.
    """
    cfg = config or KinematicConfig()
    if not has_pose(recording):
        raise SideslipError(f"{recording.source}: kinematic sideslip needs pos_x, pos_y and "
                            "heading or quat_w..quat_z")
    t = recording.t
    if "heading" in recording:
        psi = recording["heading"]
    else:
        psi = heading_from_quaternion(recording["quat_w"], recording["quat_x"],
                                      recording["quat_y"], recording["quat_z"])
    fixes = np.ones(t.size, dtype=bool)
    if "gnss_fresh" in recording and np.any(recording["gnss_fresh"] < 0.5):
        fixes = recording["gnss_fresh"] > 0.5
    tf = t[fixes]
    beta = np.zeros(t.size)
    valid = np.zeros(t.size, dtype=bool)
    if tf.size < 3:
        return beta, valid
    dt = float(np.median(np.diff(tf)))
    n_win = max(int(round(cfg.window / dt)) | 1, cfg.polyorder + 2 | 1)
    if tf.size < n_win:
        return beta, valid
    px, py = recording["pos_x"][fixes], recording["pos_y"][fixes]
    vxg = savgol_interior(px, n_win, cfg.polyorder, deriv=1, delta=dt)
    vyg = savgol_interior(py, n_win, cfg.polyorder, deriv=1, delta=dt)
    psi_s = savgol_interior(np.unwrap(psi[fixes]), n_win, cfg.polyorder)
    beta_f = wrap_angle(np.arctan2(vyg, vxg) - psi_s)
    speed = np.hypot(vxg, vyg)
    ok = speed >= cfg.min_speed
    half = n_win // 2
    ok[:half] = False
    ok[-half:] = False
    dtf = np.diff(tf)
    step = (np.abs(np.diff(np.unwrap(psi[fixes]))) > cfg.max_yaw_rate * dtf) | \
        (np.hypot(np.diff(px), np.diff(py)) > cfg.max_speed * dtf)
    if step.any():  # every window that holds a step, i.e. within half a window of one
        near = np.convolve(np.concatenate(([False], step)).astype(float), np.ones(n_win),
                           mode="same") > 0
        ok &= ~near
    if fixes.all():
        beta_all, valid = beta_f, ok
    else:
        # Carry each fix's value to the samples up to the next fix (no interpolation across
        # gaps, so nothing is invented between fixes).
        idx = np.maximum(np.searchsorted(tf, t, side="right") - 1, 0)
        beta_all, valid = beta_f[idx], ok[idx]
    return np.where(valid, beta_all, 0.0), valid
