"""The carry, inputs, outputs and work arrays of the robust filter's sample kernel
(:mod:`.ukf_sample`), the inputs built from a log's arrays (:func:`ukf_inputs`), and a pass's
per-sample arrays as the bank and the estimates read them (:class:`FilterRun`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.estimators.gnss import PoseTrack

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

#: Most rows of H: r, Vx, ax, ay and the three of a pose fix.
MAX_ROWS = 7


class UkfMode(NamedTuple):
    """The scalar part of the carry after a sample: its time ``t`` [s] (NaN before the first:
    the next sample starts the filter), ``active`` (False while parked), the timers ``age``
    (since the (re)start), ``blind`` (since the last update on a vehicle output) and
    ``reacquire`` (re-acquisition time left after a gap) [s], the NIS window's next slot
    ``wpos``, its entries ``filled`` and their summed dof ``dof_sum``, and the last interval
    predicted over ``last_dt`` [s] (-1: none) with its sub-steps ``nsub``."""

    t: float
    active: bool
    age: float
    blind: float
    reacquire: float
    wpos: int
    filled: int
    dof_sum: float
    last_dt: float
    nsub: int

    @classmethod
    def before_start(cls) -> UkfMode:
        """The mode before a run's first sample."""
        return cls(float("nan"), False, 0.0, 0.0, 0.0, 0, 0, 0.0, -1.0, 1)


class UkfState(NamedTuple):
    """The array part of the carry, updated in place: x (n,), P (n, n), the NIS window's NIS
    and dof (w,) and the gates' memory ``otime`` (9,) (:mod:`.robust_policy`)."""

    x: Array
    p: Array
    wn: Array
    wd: Array
    otime: Array

    @classmethod
    def zeros(cls, n: int, window: int) -> UkfState:
        """Zeroed arrays for ``n`` states and a NIS window of ``window`` samples."""
        return cls(np.zeros(n), np.zeros((n, n)), np.zeros(max(window, 1)),
                   np.zeros(max(window, 1)), np.zeros(9))


class UkfInputs(NamedTuple):
    """A piece's inputs, one row a sample: time t (n,) [s], u (n, 5) over each interval,
    z (n, 4), the pose fixes [psi, X, Y] (n, 3), whether the heading and the position fixes
    are fresh (n, 2), and the availability of [r, Vx, ax, ay] (n, 4)."""

    t: Array
    u: Array
    z: Array
    pose_z: Array
    fresh: BoolArray
    avail: BoolArray


class UkfOutputs(NamedTuple):
    """A piece's per-sample results (:meth:`empty`): the state (n, nx) and covariance
    (n, nx, nx), the vehicle innovations (n, 4) and their S (R where unused) (n, 4, 4), the
    pose innovations (n, 3), NIS, dof, valid, reason (float), active, the excitation flags
    (stiffness, friction, yaw inertia) (n, 3), the update's log-likelihood, whether the
    sample was predicted from the one before (``linked``; False where the filter started,
    restarted or parked), and for the smoother (:mod:`.ukf_smoother`; no rows otherwise) the
    prediction into each sample x^- (n, nx), P^- (n, nx, nx) and its cross covariance
    ``ct`` = cov(x_k, x_k-1) (n, nx, nx), row k over the interval from k - 1 to k."""

    x: Array
    p: Array
    innov: Array
    s: Array
    pose_innov: Array
    nis: Array
    dof: Array
    valid: BoolArray
    reason: Array
    active: BoolArray
    exc: BoolArray
    loglik: Array
    linked: BoolArray
    xp: Array
    pp: Array
    ct: Array

    @classmethod
    def empty(cls, n: int, nx: int, transitions: bool = False) -> UkfOutputs:
        """Arrays for ``n`` samples of ``nx`` states; with ``transitions`` the predictions
        too (the smoother's)."""
        m = n if transitions else 0
        return cls(x=np.empty((n, nx)), p=np.empty((n, nx, nx)), innov=np.zeros((n, 4)),
                   s=np.empty((n, 4, 4)), pose_innov=np.zeros((n, 3)), nis=np.zeros(n),
                   dof=np.zeros(n), valid=np.zeros(n, dtype=bool), reason=np.empty(n),
                   active=np.empty(n, dtype=bool), exc=np.zeros((n, 3), dtype=bool),
                   loglik=np.zeros(n), linked=np.zeros(n, dtype=bool),
                   xp=np.zeros((m, nx)), pp=np.zeros((m, nx, nx)), ct=np.zeros((m, nx, nx)))


class UkfWork(NamedTuple):
    """Work arrays of a sample, allocated once per run (:meth:`empty`): the prediction
    (x^-, P^-, the Cholesky factor, the points, Q's diagonal, the frozen states), the rows of
    H (ax, ay over the five force states; the state of each unit row, -1 for a force row; the
    force row of each), H P^-, S, the LU work, nu, R's diagonal, K^T and N^T of the update,
    the inflation's scale, the used vehicle outputs and the kept parameter block, the inputs'
    noise columns of Q and their two propagated points
    (:func:`.robust_transition.input_columns`)."""

    xp: Array
    pp: Array
    chol: Array
    pts: Array
    qd: Array
    frozen: BoolArray
    hrow: Array
    urow: IntArray
    frow: IntArray
    hp: Array
    s: Array
    lu: Array
    rhs: Array
    nu: Array
    r_diag: Array
    kt: Array
    nt: Array
    scale: Array
    used: BoolArray
    keep: Array
    keep_p: Array
    gu: Array
    upts: Array

    @classmethod
    def empty(cls, n: int) -> UkfWork:
        """Zeroed work arrays for ``n`` states."""
        m = MAX_ROWS
        return cls(xp=np.zeros(n), pp=np.zeros((n, n)), chol=np.zeros((n, n)),
                   pts=np.zeros((2 * n + 1, n)), qd=np.zeros(n),
                   frozen=np.zeros(n, dtype=np.bool_), hrow=np.zeros((2, 5)),
                   urow=np.zeros(m, dtype=np.int64), frow=np.zeros(m, dtype=np.int64),
                   hp=np.zeros((m, n)), s=np.zeros((m, m)), lu=np.zeros((m, m)),
                   rhs=np.zeros((m, n + 1)), nu=np.zeros(m), r_diag=np.zeros(m),
                   kt=np.zeros((m, n)), nt=np.zeros((m, n)), scale=np.ones(n),
                   used=np.zeros(4, dtype=np.bool_), keep=np.zeros(4),
                   keep_p=np.zeros((4, 4)), gu=np.zeros((3, n)), upts=np.zeros((2, 1, n)))


def ukf_inputs(t: Array, u: Array, z: Array, track: PoseTrack | None,
               avail: BoolArray) -> UkfInputs:
    """The loop's inputs: t (n,), u (n, 5), z (n, 4), the pose fixes (None: none, or no pose
    block) and the availability (n, 4), as C-contiguous arrays (one compiled signature)."""
    n = t.size
    pose_z = np.zeros((n, 3))
    fresh = np.zeros((n, 2), dtype=np.bool_)
    if track is not None:
        pose_z[:, 0], pose_z[:, 1], pose_z[:, 2] = track.heading, track.pos_x, track.pos_y
        fresh[:, 0], fresh[:, 1] = track.heading_fresh, track.position_fresh
    if avail.shape != (n, 4):
        raise SideslipError(f"available must have shape ({n}, 4), got {avail.shape}")
    own = np.ascontiguousarray
    return UkfInputs(own(t, dtype=np.float64), own(u, dtype=np.float64),
                     own(z, dtype=np.float64), pose_z, fresh, own(avail, dtype=np.bool_))


@dataclass(frozen=True, slots=True, kw_only=True)
class FilterRun:
    """Per-sample arrays of one pass (or piece) of a sigma-point filter (N samples, n states):
    time, the inputs at each sample (N, 5), the :class:`.ukf_carry.UkfOutputs`, the Vx source,
    and with the bank (:mod:`.robust_bank`) the adaptive hypothesis' probability and its
    (Vx, Vy) less the fixed twin's (N, 2)."""

    t: Array
    u: Array
    xs: Array
    ps: Array
    innov: Array
    s_all: Array
    pose_innov: Array
    nis: Array
    dof: Array
    loglik: Array
    valid: BoolArray
    reason: Array
    active: BoolArray
    exc: BoolArray
    source: str
    bank_weight: Array | None = None
    bank_diff: Array | None = None

    @classmethod
    def of(cls, t: Array, u: Array, out: UkfOutputs, source: str) -> FilterRun:
        """The run of a piece of the compiled loop's outputs."""
        return cls(t=t, u=u, xs=out.x, ps=out.p, innov=out.innov, s_all=out.s,
                   pose_innov=out.pose_innov, nis=out.nis, dof=out.dof, loglik=out.loglik,
                   valid=out.valid, reason=out.reason, active=out.active, exc=out.exc,
                   source=source)
