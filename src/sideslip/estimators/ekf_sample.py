"""One sample of the paper's EKF as a kernel, :func:`ekf_sample`, and its batch loop
:data:`ekf_loop` (:func:`.driver.scan`).

The carry is an :class:`EkfMode` (scalars, returned anew) and a :class:`FilterState` (arrays,
updated in place). A sample fills the masked measurements from the prior, applies the speed
policy (:mod:`.filter_policy`), predicts (:func:`.ekf_transition.predict`, Eq 12), gates each
output, updates on the used ones (:func:`.small_linalg.joseph_update4`, Eq 13), checks for
NaN/inf and writes its row of the :class:`EkfOutputs`. The rules: docs/estimator.md.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import inline_kernel, kernel
from sideslip.estimators.driver import scan
from sideslip.estimators.ekf_params import EkfParams
from sideslip.estimators.ekf_transition import (
    TransitionWork,
    dugoff,
    innovation_covariance,
    measurement_rows,
    predict,
    slip_tangents,
    substeps,
)
from sideslip.estimators.filter_policy import (
    GAP,
    LOW_SPEED,
    OUTLIER,
    RESET,
    RUN,
    SETTLING,
    advance_timers,
    clear_timers,
    gate,
    reason_code,
    speed_action,
)
from sideslip.estimators.small_linalg import finite, joseph_update4
from sideslip.estimators.state import CROSS_PAIRS, N_OUTPUTS, N_STATES

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_CROSS_I = tuple(i for i, _ in CROSS_PAIRS)
_CROSS_J = tuple(j for _, j in CROSS_PAIRS)


class EkfMode(NamedTuple):
    """The scalar part of the carry after a sample: its time ``t`` [s] (NaN: none yet, the
    next sample starts the filter), ``active`` (False while parked), ``age``, ``blind`` and
    ``reacquire`` (as in :class:`.paper_ekf.EkfState`) [s], and the last interval predicted
    over, ``last_dt`` [s] (-1: none), with its ``nsub`` sub-steps."""

    t: float
    active: bool
    age: float
    blind: float
    reacquire: float
    last_dt: float
    nsub: int

    @classmethod
    def before_start(cls) -> EkfMode:
        """The mode before a run's first sample."""
        return cls(float("nan"), False, 0.0, 0.0, 0.0, -1.0, 0)


class FilterState(NamedTuple):
    """The array part of the carry, updated in place: x (8,), P (8, 8), and the run of
    consecutive rejections of each output [s] (4,)."""

    x: Array
    p: Array
    outlier_time: Array

    @classmethod
    def zeros(cls) -> FilterState:
        """Zeroed arrays (the first sample of a run sets them)."""
        return cls(np.zeros(N_STATES), np.zeros((N_STATES, N_STATES)), np.zeros(N_OUTPUTS))


class EkfInputs(NamedTuple):
    """A piece's inputs, one row a sample: t (n,) [s], u (n, 5) over each interval, z (n, 4),
    the availability mask (n, 4)."""

    t: Array
    u: Array
    z: Array
    avail: BoolArray


class EkfOutputs(NamedTuple):
    """A piece's per-sample results, one row a sample (:meth:`empty`): ``x`` (n, 8), ``std``
    (n, 8; sqrt diag P), ``cross`` (n, 3; P at :data:`.state.CROSS_PAIRS`), ``active``, and
    ``innovation``, ``nis``, ``valid``, ``reason``, ``used``, ``rejected`` as in
    :class:`.paper_ekf.StepInfo`; ``covariance`` (n, 8, 8) and ``innovation_cov`` (n, 4, 4)
    have 0 rows when not stored."""

    x: Array
    std: Array
    cross: Array
    innovation: Array
    nis: Array
    valid: BoolArray
    reason: NDArray[np.int8]
    active: BoolArray
    used: BoolArray
    rejected: BoolArray
    covariance: Array
    innovation_cov: Array

    @classmethod
    def empty(cls, n: int, full: bool) -> EkfOutputs:
        """Arrays for ``n`` samples (``full``: with the covariance extras)."""
        m = n if full else 0
        return cls(x=np.empty((n, N_STATES)), std=np.empty((n, N_STATES)),
                   cross=np.empty((n, len(CROSS_PAIRS))), innovation=np.zeros((n, N_OUTPUTS)),
                   nis=np.zeros(n), valid=np.zeros(n, dtype=bool),
                   reason=np.zeros(n, dtype=np.int8), active=np.zeros(n, dtype=bool),
                   used=np.zeros((n, N_OUTPUTS), dtype=bool),
                   rejected=np.zeros((n, N_OUTPUTS), dtype=bool),
                   covariance=np.empty((m, N_STATES, N_STATES)),
                   innovation_cov=np.empty((m, N_OUTPUTS, N_OUTPUTS)))


class EkfWork(NamedTuple):
    """Work arrays of a sample, allocated once per run (:meth:`empty`)."""

    tr: TransitionWork
    zf: Array
    y: Array
    hp: Array
    s: Array
    nu: Array
    ldl: Array
    dinv: Array
    kg: Array
    used: BoolArray
    rejected: BoolArray

    @classmethod
    def empty(cls) -> EkfWork:
        """Zeroed work arrays."""
        return cls(tr=TransitionWork.empty(), zf=np.zeros(4), y=np.zeros(4),
                   hp=np.zeros((4, 8)), s=np.zeros((4, 4)), nu=np.zeros(4),
                   ldl=np.zeros((4, 4)), dinv=np.zeros(4), kg=np.zeros((8, 4)),
                   used=np.zeros(4, dtype=np.bool_), rejected=np.zeros(4, dtype=np.bool_))


# --- starting and parking --------------------------------------------------------------------

@inline_kernel
def _reset_covariance(prm: EkfParams, p: Array) -> None:
    for i in range(8):
        for j in range(8):
            p[i, j] = 0.0
        p[i, i] = prm.p0_diag[i]


@kernel
def park(u: Array, zf: Array, prm: EkfParams, st: FilterState) -> None:
    """The parked state into ``st`` (``zf``: [r, Vx, ax, ay]): r, Vx measured,
    Vy = Vx b tan(delta)/L, tire forces 0, Fx_front = m ax; P = P_0."""
    mp = prm.model
    x = st.x
    x[0] = zf[0]
    x[1] = zf[1]
    x[2] = zf[1] * mp.cg_to_rear_axle * math.tan(u[0]) / mp.wheelbase
    for i in range(4):
        x[3 + i] = 0.0
    x[7] = mp.mass * zf[2]
    _reset_covariance(prm, st.p)


@kernel
def initialise(u: Array, zf: Array, prm: EkfParams, st: FilterState, tr: TransitionWork) -> bool:
    """The filter (re)started from one sample into ``st``; False (and :func:`park`) below
    ``min_speed``.

    r, Vx measured, Vy = r (b - m a Vx^2 / (L C_r)) with the rear axle's C_r = 2 C_alpha,r
    (the linear single-track steady state at the measured yaw rate), each Fy the Dugoff force
    at that state and load, Fx_front = m ax; P = P_0.
    """
    if not zf[1] >= prm.policy.min_speed:
        park(u, zf, prm, st)
        return False
    mp = prm.model
    x = st.x
    m = mp.mass
    r, vx = zf[0], zf[1]
    x[0] = r
    x[1] = vx
    x[2] = r * (mp.cg_to_rear_axle - m * mp.cg_to_front_axle * vx ** 2
                / (mp.wheelbase * mp.rear_axle_stiffness))
    slip_tangents(x, math.tan(u[0]), mp, tr.tan_a, tr.dalpha)
    for i in range(4):
        x[3 + i] = dugoff(tr.tan_a[i], u[1 + i], mp.cornering_stiffness[i], mp.friction)[0]
    x[7] = m * zf[2]
    _reset_covariance(prm, st.p)
    return True


# --- outputs ---------------------------------------------------------------------------------

def _store_state_py(k: int, st: FilterState, active: bool, out: EkfOutputs) -> None:
    """Sample k's state, standard deviations, cross covariances, mode (and P when stored)."""
    x, p = st.x, st.p
    for i in range(8):
        out.x[k, i] = x[i]
        d = p[i, i]
        out.std[k, i] = math.sqrt(d) if d > 0.0 else 0.0
    for c in range(3):
        out.cross[k, c] = p[_CROSS_I[c], _CROSS_J[c]]
    out.active[k] = active
    if out.covariance.shape[0] > 0:
        for i in range(8):
            for j in range(8):
                out.covariance[k, i, j] = p[i, j]


# Inlined on the filtering path (a call there costs ~5 % of the loop), a call on the rare
# paths (parking, resets), whose inlined copies would only bloat the loop.
_store_state_hot = inline_kernel(_store_state_py)
store_state = kernel(_store_state_py)


@kernel
def store_no_update(k: int, reason: int, prm: EkfParams, out: EkfOutputs) -> None:
    """Sample k's update outputs when it did not update: zeros, ``valid = 0``, ``reason``,
    S = R when stored."""
    for i in range(4):
        out.innovation[k, i] = 0.0
        out.used[k, i] = False
        out.rejected[k, i] = False
    out.nis[k] = 0.0
    out.valid[k] = False
    out.reason[k] = reason
    if out.innovation_cov.shape[0] > 0:
        for i in range(4):
            for j in range(4):
                out.innovation_cov[k, i, j] = 0.0
            out.innovation_cov[k, i, i] = prm.r_diag[i]


@inline_kernel
def _store_update(k: int, reason: int, valid: bool, nis: float, prm: EkfParams, wk: EkfWork,
                  out: EkfOutputs) -> None:
    out.reason[k] = reason
    out.valid[k] = valid
    out.nis[k] = nis
    for i in range(4):
        out.innovation[k, i] = wk.nu[i] if wk.used[i] else 0.0
        out.used[k, i] = wk.used[i]
        out.rejected[k, i] = wk.rejected[i]
    if out.innovation_cov.shape[0] > 0:
        for i in range(4):
            for j in range(4):
                use = wk.used[i] and wk.used[j]
                out.innovation_cov[k, i, j] = wk.s[i, j] if use else 0.0
            if not wk.used[i]:
                out.innovation_cov[k, i, i] = prm.r_diag[i]


# --- the sample ------------------------------------------------------------------------------

@kernel
def _first(k: int, inp: EkfInputs, prm: EkfParams, st: FilterState, wk: EkfWork,
           out: EkfOutputs) -> EkfMode:
    """The first sample of a run: :func:`initialise` if its Vx is available, else parked;
    reason SETTLING, LOW_SPEED, or GAP when nothing is available."""
    any_av = False
    for i in range(4):
        wk.zf[i] = inp.z[k, i]
        any_av = any_av or inp.avail[k, i]
    if inp.avail[k, 1]:
        active = initialise(inp.u[k], wk.zf, prm, st, wk.tr)
    else:
        park(inp.u[k], wk.zf, prm, st)
        active = False
    reason = GAP if not any_av else (SETTLING if active else LOW_SPEED)
    store_no_update(k, reason, prm, out)
    out.valid[k] = active and prm.policy.settle_time <= 0.0 and any_av
    store_state(k, st, active, out)
    age, blind, reacquire = clear_timers(st.outlier_time)
    return EkfMode(inp.t[k], active, age, blind, reacquire, -1.0, 1)


@kernel
def _restart(k: int, reason: int, mode: EkfMode, inp: EkfInputs, prm: EkfParams,
             st: FilterState, wk: EkfWork, out: EkfOutputs) -> EkfMode:
    """A sample that parks (``reason`` LOW_SPEED, GAP, OUTLIER) or restarts (SETTLING,
    RESET) the filter instead of updating it."""
    u = inp.u[k]
    if reason == SETTLING or reason == RESET:
        active = initialise(u, wk.zf, prm, st, wk.tr)
    else:
        park(u, wk.zf, prm, st)
        active = False
    age, blind, reacquire = clear_timers(st.outlier_time)
    store_no_update(k, reason, prm, out)
    store_state(k, st, active, out)
    return EkfMode(inp.t[k], active, age, blind, reacquire, mode.last_dt, mode.nsub)


@inline_kernel
def _filled(k: int, inp: EkfInputs, prm: EkfParams, x: Array, zf: Array) -> tuple[bool, bool]:
    """Sample k's measurements into ``zf``, masked ones from the prior (r, Vx, Fx_front/m,
    ay 0; only parking and restarts read them); returns (any, all) available."""
    any_av = False
    all_av = True
    for i in range(4):
        any_av = any_av or inp.avail[k, i]
        all_av = all_av and inp.avail[k, i]
    zf[0] = inp.z[k, 0] if inp.avail[k, 0] else x[0]
    zf[1] = inp.z[k, 1] if inp.avail[k, 1] else x[1]
    zf[2] = inp.z[k, 2] if inp.avail[k, 2] else x[7] / prm.model.mass
    zf[3] = inp.z[k, 3] if inp.avail[k, 3] else 0.0
    return any_av, all_av


@inline_kernel
def ekf_sample(mode: EkfMode, st: FilterState, k: int, inp: EkfInputs, prm: EkfParams,
               wk: EkfWork, out: EkfOutputs) -> EkfMode:
    """Sample ``k`` of a piece: the carry after sample k - 1 -> the carry after k (``st`` in
    place, the mode returned), row k of ``out`` (module docstring)."""
    t_prev = inp.t[k - 1] if k > 0 else mode.t
    if math.isnan(t_prev):
        return _first(k, inp, prm, st, wk, out)
    dt = inp.t[k] - t_prev
    x, p = st.x, st.p
    any_av, all_av = _filled(k, inp, prm, x, wk.zf)
    action = speed_action(mode.active, any_av, inp.avail[k, 1], wk.zf[1], prm.policy)
    if action != RUN:
        return _restart(k, action, mode, inp, prm, st, wk, out)

    nsub = mode.nsub if dt == mode.last_dt else substeps(dt, prm.max_substep)
    u = inp.u[k]
    predict(x, p, u, dt, nsub, prm.q_load if any_av else prm.q_load_gap, prm.model,
            prm.q_const, wk.tr)
    measurement_rows(x, p, wk.tr.g, wk.y, wk.hp)
    innovation_covariance(wk.hp, wk.tr.g, prm.r_diag, wk.s)
    for i in range(4):
        wk.nu[i] = wk.zf[i] - wk.y[i] if inp.avail[k, i] else 0.0
    reacquiring = mode.reacquire > 0.0 and any_av
    n_used, any_rej, failed = gate(wk.nu, wk.s, inp.avail, k, reacquiring, dt, prm.policy,
                                   st.outlier_time, wk.used, wk.rejected)
    nis = 0.0
    blind = mode.blind
    if not failed and n_used > 0:
        ok, nis = joseph_update4(x, p, wk.hp, wk.s, wk.nu, wk.used, wk.kg, wk.ldl, wk.dinv)
        failed = not ok
        blind = 0.0
    elif not failed:
        blind += dt
        if blind > prm.policy.max_blind_time:  # lost: park until a measured restart
            lost = OUTLIER if any_av else GAP
            return _restart(k, lost, EkfMode(mode.t, mode.active, mode.age, blind,
                                             mode.reacquire, dt, nsub), inp, prm, st, wk, out)
    if not failed:
        failed = not (finite(nis, x, p) and x[1] > 0.0)
    if failed:
        return _restart(k, RESET, EkfMode(mode.t, mode.active, mode.age, blind, mode.reacquire,
                                          dt, nsub), inp, prm, st, wk, out)
    age, reacquire, settled = advance_timers(mode.age, mode.reacquire, dt, any_av, reacquiring,
                                             prm.policy.settle_time)
    _store_update(k, reason_code(any_av, settled, any_rej, all_av), settled and any_av, nis,
                  prm, wk, out)
    _store_state_hot(k, st, True, out)
    return EkfMode(inp.t[k], True, age, blind, reacquire, dt, nsub)


#: The batch loop of :func:`ekf_sample` over a piece: ``ekf_loop(n, mode, st, inp, prm, wk,
#: out) -> mode`` (:func:`.driver.scan`).
ekf_loop = scan(ekf_sample)
