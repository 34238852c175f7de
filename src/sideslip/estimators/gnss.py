"""GNSS/INS pose as measurements of the robust filter: position and heading of the CG.

The filter carries the heading psi and the CG position X, Y (local east/north) as states
(:mod:`.robust_model`), driven by the body velocities: X' = Vx cos psi - Vy sin psi,
Y' = Vx sin psi + Vy cos psi, psi' = r. A pose fix z = [psi, X, Y] is then a *linear*
measurement of the state. The lateral velocity Vy, and with it beta, is anchored by how the
position moves across the heading: the same information as the paper's kinematic beta
(Eqs 19-20, track angle minus heading), used inside the filter instead of by differentiation, so
no differentiation window, no lag and a proper weighting against the model.

Asynchronous fixes
------------------
A fix is used only on the samples that carry a new one: where ``gnss_fresh`` = 1 when the log
has that channel; otherwise where pos_x, pos_y or the heading changed from the previous sample
(a receiver slower than the log is sample-and-held); the first sample counts as a fix. The
heading comes from the ``heading`` channel or, failing that, from the yaw of ``quat_*``; a
quaternion-only heading is an INS output and is used on every sample.

Noise
-----
R = diag(heading_std^2 + heading_floor^2, position_std^2 + position_floor^2 (x2)) from
:class:`sideslip.params.NoiseSpec` (``heading_std``, ``position_std``); the floors (0.02 deg,
5 mm) keep R positive definite on noiseless logs and stand for what the planar model misses
(antenna lever arm, body roll moving the CG). The heading innovation is wrapped to (-pi, pi].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sideslip.estimators.kinematic import has_pose, heading_from_quaternion, wrap_angle
from sideslip.estimators.robust_model import Layout
from sideslip.params.noise import NoiseSpec
from sideslip.recording import Recording

Array = NDArray[np.float64]

#: Default floors added in quadrature to the GNSS noise: heading [rad], position [m].
HEADING_FLOOR = math.radians(0.02)
POSITION_FLOOR = 0.005


@dataclass(frozen=True, slots=True)
class PoseTrack:
    """Pose measurements of a recording on its time base.

    Parameters
    ----------
    heading : ndarray, shape (n,)
        psi [rad] (wrapped, as logged).
    pos_x, pos_y : ndarray, shape (n,)
        CG position east, north [m].
    position_fresh : ndarray of bool, shape (n,)
        A new position fix at this sample.
    heading_fresh : ndarray of bool, shape (n,)
        A new heading at this sample.
    """

    heading: Array
    pos_x: Array
    pos_y: Array
    position_fresh: NDArray[np.bool_]
    heading_fresh: NDArray[np.bool_]

    def rows(self, rows: slice) -> PoseTrack:
        """The fixes of samples ``rows`` (views)."""
        return PoseTrack(heading=self.heading[rows], pos_x=self.pos_x[rows],
                         pos_y=self.pos_y[rows], position_fresh=self.position_fresh[rows],
                         heading_fresh=self.heading_fresh[rows])


def pose_track(recording: Recording) -> PoseTrack | None:
    """The pose measurements of ``recording``, or None when it has no position and heading."""
    if not has_pose(recording):
        return None
    px = np.asarray(recording["pos_x"], dtype=float)
    py = np.asarray(recording["pos_y"], dtype=float)
    from_quat = "heading" not in recording
    if from_quat:
        psi = heading_from_quaternion(recording["quat_w"], recording["quat_x"],
                                      recording["quat_y"], recording["quat_z"])
    else:
        psi = np.asarray(recording["heading"], dtype=float)
    n = px.size
    if "gnss_fresh" in recording:
        fresh = np.asarray(recording["gnss_fresh"]) > 0.5
        fresh = fresh.copy()
        fresh[0] = True
    else:
        fresh = np.ones(n, dtype=bool)
        changed = (np.diff(px) != 0) | (np.diff(py) != 0)
        if not from_quat:
            changed |= np.diff(psi) != 0
        fresh[1:] = changed
    heading_fresh = np.ones(n, dtype=bool) if from_quat else fresh
    return PoseTrack(heading=psi, pos_x=px, pos_y=py, position_fresh=fresh,
                     heading_fresh=heading_fresh)


def pose_noise(noise: NoiseSpec, *, heading_floor: float = HEADING_FLOOR,
               position_floor: float = POSITION_FLOOR) -> Array:
    """Standard deviations [psi, X, Y] of a pose fix: the sensor's plus a floor in quadrature."""
    return np.array([math.hypot(noise.heading_std, heading_floor),
                     math.hypot(noise.position_std, position_floor),
                     math.hypot(noise.position_std, position_floor)])


def pose_innovation(z_heading: float, z_x: float, z_y: float, x: Array, layout: Layout,
                    use_heading: bool, use_position: bool) -> Array:
    """z - h(x) for the selected pose rows; the heading difference wrapped to (-pi, pi]."""
    out = []
    if use_heading:
        out.append(float(wrap_angle(np.asarray(z_heading - x[layout.heading]))))
    if use_position:
        out += [z_x - x[layout.pos_x], z_y - x[layout.pos_y]]
    return np.asarray(out, dtype=np.float64)
