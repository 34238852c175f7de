"""The robust filter's online state and diagnostics (:meth:`.RobustFilter.step`), their
conversion to and from the compiled loop's carry, inputs and outputs (:mod:`.ukf_carry`), and
a log's inputs to the filter (:meth:`.RobustFilter.loop_inputs`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.estimators.gnss import PoseTrack
from sideslip.estimators.robust_config import RobustReason
from sideslip.estimators.state import N_OUTPUTS
from sideslip.estimators.ukf_carry import UkfInputs, UkfMode, UkfOutputs, UkfState

Array = NDArray[np.float64]


class RobustInputs(NamedTuple):
    """What one pass of a filter over a recording reads (:meth:`RobustFilter.loop_inputs`): u
    over each sample interval (:func:`.paper_ekf.interval_mean`), u at each sample (for the
    reported loads and slip angles)."""

    t: Array
    u: Array
    u_point: Array
    z: Array
    track: PoseTrack | None
    avail: NDArray[np.bool_]

    def rows(self, rows: slice) -> RobustInputs:
        """The inputs of samples ``rows`` (views)."""
        return RobustInputs(self.t[rows], self.u[rows], self.u_point[rows], self.z[rows],
                            None if self.track is None else self.track.rows(rows),
                            self.avail[rows])


class PoseGate(NamedTuple):
    """What the pose fixes' step gate remembers (:meth:`RobustFilter.gate_pose`): the time
    [s] of the current rejection run of the heading and of the position fixes (0: none), and
    the innovation [psi, X, Y] of the last fresh fix of each (NaN: none yet) [rad], [m]."""

    time: tuple[float, float]
    innovation: tuple[float, float, float]


#: The pose gate of a (re)started filter.
POSE_GATE_START = PoseGate((0.0, 0.0), (math.nan, math.nan, math.nan))


@dataclass(frozen=True, slots=True)
class RobustState:
    """Filter state after a sample (immutable; :meth:`RobustFilter.step` returns a new one).

    Parameters
    ----------
    x : ndarray, shape (n,)
        Mean (:class:`.robust_model.Layout` indices).
    P : ndarray, shape (n, n)
        Covariance.
    active : bool
        False while parked at low speed.
    age : float
        Time since the filter (re)started [s].
    window_nis, window_dof : ndarray, shape (w,)
        The NIS monitor's ring buffer of NIS values and their degrees of freedom.
    window_pos : int
        Next slot of the ring buffer.
    blind : float
        Time without an accepted vehicle measurement [s].
    reacquire : float
        Re-acquisition time left after a gap (gate open, ``valid = 0``) [s].
    outlier_time : tuple of 4 float
        How long each of [r, Vx, ax, ay] has been beyond the gate without a break [s] (it is
        rejected for the first :data:`.ekf_params.MAX_OUTLIER_TIME` of that).
    pose_gate : PoseGate
        The pose fixes' rejection runs (:meth:`RobustFilter.gate_pose`).
    """

    x: Array
    P: Array
    active: bool = True
    age: float = 0.0
    window_nis: Array = field(default_factory=lambda: np.zeros(0))
    window_dof: Array = field(default_factory=lambda: np.zeros(0))
    window_pos: int = 0
    blind: float = 0.0
    reacquire: float = 0.0
    outlier_time: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    pose_gate: PoseGate = field(default_factory=lambda: POSE_GATE_START)


@dataclass(frozen=True, slots=True)
class RobustStepInfo:
    """Diagnostics of one step.

    Parameters
    ----------
    innovation : ndarray, shape (4,)
        z - h(x^-) of [r, Vx, ax, ay]; zeros without an update.
    innovation_cov : ndarray, shape (4, 4)
        Its S (R without an update).
    pose_innovation : ndarray, shape (3,)
        [psi, X, Y] innovation; zeros without a fix.
    nis : float
        NIS of the whole update (vehicle and pose).
    dof : int
        Its degrees of freedom.
    valid : bool
    reason : RobustReason
    excited_stiffness, excited_friction, excited_yaw_inertia : bool
        Outcome of the excitation test.
    loglik : float
        ln of the predictive likelihood of the update's measurements,
        -(nu^T S^-1 nu + ln det(2 pi S)) / 2 (0 without an update; :mod:`.model_bank`).
    """

    innovation: Array
    innovation_cov: Array
    pose_innovation: Array
    nis: float
    dof: int
    valid: bool
    reason: RobustReason
    excited_stiffness: bool = False
    excited_friction: bool = False
    excited_yaw_inertia: bool = False
    loglik: float = 0.0


@dataclass(frozen=True, slots=True)
class PoseSample:
    """One sample's pose measurement: [psi, X, Y] and which parts are new.

    Parameters
    ----------
    z : ndarray, shape (3,)
        psi [rad], X, Y [m].
    heading : bool
        psi is a new measurement.
    position : bool
        X, Y are a new fix.
    """

    z: Array
    heading: bool
    position: bool


def state_of(mode: UkfMode, st: UkfState) -> RobustState:
    """The online state of the loop's carry after a sample."""
    otime = st.otime
    return RobustState(x=st.x, P=st.p, active=bool(mode.active), age=float(mode.age),
                       window_nis=st.wn, window_dof=st.wd, window_pos=int(mode.wpos),
                       blind=float(mode.blind), reacquire=float(mode.reacquire),
                       outlier_time=(otime[0], otime[1], otime[2], otime[3]),
                       pose_gate=PoseGate((otime[4], otime[5]), (otime[6], otime[7], otime[8])))


def carry_of(state: RobustState, window: int) -> tuple[UkfMode, UkfState]:
    """The loop's carry of ``state`` (copies), with a NIS window of ``window`` samples."""
    wn, wd = state.window_nis, state.window_dof
    if wn.size != window:  # a state of another rate's window: start it afresh
        wn, wd = np.zeros(window), np.zeros(window)
    gate = state.pose_gate
    otime = np.array([*state.outlier_time, *gate.time, *gate.innovation], dtype=float)
    mode = UkfMode(0.0, bool(state.active), float(state.age), float(state.blind),
                   float(state.reacquire), int(state.window_pos) % window,
                   int(np.count_nonzero(wd)), float(wd.sum()), -1.0, 0)
    return mode, UkfState(np.array(state.x, dtype=float), np.array(state.P, dtype=float),
                          np.array(wn, dtype=float), np.array(wd, dtype=float), otime)


def sample_inputs(x: Array, u: Any, z: Any, dt: float, pose: PoseSample | None,
                  available: Any, heading: int) -> UkfInputs:
    """One sample as the loop's inputs (``heading``: the index of psi, -1 without the pose
    block); without a fix the pose of ``x`` stands in for one (not fresh: used only where a
    restart anchors the pose)."""
    avail = np.ones(N_OUTPUTS, dtype=bool) if available is None else \
        np.asarray(available, dtype=bool)
    if avail.shape != (N_OUTPUTS,):
        raise SideslipError(f"available must have shape ({N_OUTPUTS},), got {avail.shape}")
    pose_z = np.zeros((1, 3))
    fresh = np.zeros((1, 2), dtype=np.bool_)
    if heading >= 0:
        if pose is None:
            pose_z[0] = x[heading:heading + 3]
        else:
            pose_z[0] = pose.z
            fresh[0] = pose.heading, pose.position
    own = np.ascontiguousarray
    return UkfInputs(np.array([float(dt)]), own(u, dtype=np.float64).reshape(1, 5),
                     own(z, dtype=np.float64).reshape(1, N_OUTPUTS), pose_z, fresh,
                     avail.reshape(1, N_OUTPUTS))


def step_info(out: UkfOutputs) -> RobustStepInfo:
    """The diagnostics of a one-sample run of the loop."""
    exc = out.exc[0]
    return RobustStepInfo(innovation=out.innov[0], innovation_cov=out.s[0],
                          pose_innovation=out.pose_innov[0], nis=float(out.nis[0]),
                          dof=int(out.dof[0]), valid=bool(out.valid[0]),
                          reason=RobustReason(int(out.reason[0])),
                          excited_stiffness=bool(exc[0]), excited_friction=bool(exc[1]),
                          excited_yaw_inertia=bool(exc[2]), loglik=float(out.loglik[0]))
