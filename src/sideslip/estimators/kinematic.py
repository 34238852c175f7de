"""Model-free sideslip from position and heading (paper Eqs 19-20).

beta_kinematic = nu - psi: the track angle nu = atan2(dY/dt, dX/dt) of the CG position (local
east/north) less the heading psi (the ``heading`` channel, else the yaw of the orientation
quaternion, as the paper does). The position is differentiated, and the unwrapped heading
smoothed, by one centred Savitzky-Golay filter (Savitzky and Golay 1964; cubic, 1.0 s:
:func:`savgol_interior`), so the estimate is offline and zero-phase; the difference is wrapped
to (-pi, pi]. Not valid: a ground speed below ``min_speed``, the first and last half window,
and every window that holds a step of the pose (the heading turning faster than
``max_yaw_rate`` or the position moving faster than ``max_speed`` between two fixes: a
re-initialised INS, a GNSS jump, two logs joined), which the polynomial would spread over a
window of beta. The window's noise/bias trade-off, measured: docs/accuracy.md, "Reading the
table".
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
    """Savitzky-Golay smoothing / derivative of ``x``: ``scipy.signal.savgol_filter(x, window,
    polyorder, deriv, delta)`` except on the first and last ``window // 2`` samples
    (zero-padded; the callers flag them). numpy, as ``scipy.signal`` costs ~2 s to import.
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
        False below ``min_speed``, near the ends and near a step of the pose (module
        docstring).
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
