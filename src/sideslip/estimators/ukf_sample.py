"""One sample of the robust (sigma-point) filter as a kernel: (carry, the sample's inputs,
parameters) -> the new carry and the sample's outputs; and its batch loop (:func:`.driver.scan`).

The carry is a :class:`UkfMode` (scalars, returned anew by every sample) and a :class:`UkfState`
(x, P, the NIS window and the gates' memory, updated in place: nothing is allocated per
sample). A sample (:func:`ukf_sample`) applies the speed policy (parking, restart:
:func:`.filter_policy.speed_action`), predicts (sigma points of (x, P), each propagated by
:func:`.robust_transition.propagate_points`, the weighted moments, Q with the excitation gate:
:mod:`.robust_policy`), gates the vehicle outputs and the pose fixes, updates on the used ones
with the frozen parameters' gain rows zeroed (:func:`.sigma_points.schmidt_update`), projects
the parameters onto their range, runs the NIS monitor, advances the timers
(:func:`.filter_policy.advance_timers`) and writes its row of the :class:`UkfOutputs`. The first
sample of a run (the mode's time NaN) starts the filter. The rules are
:mod:`.robust_filter`'s module docstring.

H is used as what it is, two unit rows (r, Vx), two rows over the five force states (ax, ay) and
up to three unit rows of the pose: H P^- and S = H P^- H^T + R are gathered, never multiplied.
The log-likelihood of an update (for the bank, :mod:`.model_bank`) takes ln det S from the LU
pivots of the update's solve.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import inline_kernel, kernel
from sideslip.estimators import filter_policy as fp
from sideslip.estimators import robust_policy as policy
from sideslip.estimators import robust_transition as rt
from sideslip.estimators.driver import scan
from sideslip.estimators.ekf_transition import substeps
from sideslip.estimators.model_bank import LN_2PI
from sideslip.estimators.robust_config import RobustReason
from sideslip.estimators.robust_params import RobustParams
from sideslip.estimators.sigma_points import (
    cross_covariance,
    moments,
    safe_cholesky,
    schmidt_update,
    sigma_set,
)
from sideslip.estimators.small_linalg import finite_n
from sideslip.estimators.ukf_carry import UkfInputs, UkfMode, UkfOutputs, UkfState, UkfWork

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

NIS_ALARM = int(RobustReason.NIS_ALARM)


# --- starting, parking, outputs --------------------------------------------------------------

@kernel
def start(k: int, inp: UkfInputs, parked: bool, have_prev: bool, prm: RobustParams,
          st: UkfState, wk: UkfWork) -> bool:
    """The filter (re)started at sample k (:meth:`.RobustFilter.initial_state`; its parked
    variant with ``parked``) into ``st.x``, ``st.p``; the parameter block and its covariance
    survive from them when ``have_prev``. Returns whether the filter runs."""
    lay, mp, nz, ad = prm.layout, prm.model, prm.noise, prm.adapt
    n, lmu, liz, npar = lay.n, lay.log_mu, lay.log_yaw_inertia, lay.n_params
    x, p, keep, keep_p = st.x, st.p, wk.keep, wk.keep_p
    if lay.adapt and have_prev:
        for a in range(npar):
            keep[a] = x[lmu + a]
            for b in range(npar):
                keep_p[a, b] = p[lmu + a, lmu + b]
    z0, z1, z2 = inp.z[k, 0], inp.z[k, 1], inp.z[k, 2]
    running = (not parked) and z1 >= prm.policy.min_speed
    for i in range(n):
        x[i] = 0.0
        for j in range(n):
            p[i, j] = 0.0
    for i in range(8):
        p[i, i] = nz.p0_diag[i]
    m = mp.mass
    x[0] = z0
    x[1] = z1
    if running:
        x[2] = z0 * (mp.cg_to_rear_axle - m * mp.cg_to_front_axle * z1 ** 2
                     / (mp.wheelbase * mp.rear_axle_stiffness))
    else:
        x[2] = z1 * mp.cg_to_rear_axle * math.tan(inp.u[k, 0]) / mp.wheelbase
    x[7] = m * z2
    if lay.pose:
        policy.anchor_pose(inp.pose_z, inp.fresh, k, z0, z1, True, prm, x, p)
    if lay.adapt:
        if have_prev:
            for a in range(npar):
                x[lmu + a] = keep[a]
                for b in range(npar):
                    p[lmu + a, lmu + b] = keep_p[a, b]
        else:
            p[lmu, lmu] = ad.prior_friction
            p[lmu + 1, lmu + 1] = ad.prior_stiffness
            p[lmu + 2, lmu + 2] = ad.prior_stiffness
            if liz >= 0:
                p[liz, liz] = ad.prior_yaw_inertia
    if running:
        rt.steady_state_forces(x, inp.u[k], prm)
    return running


def _store_state_py(k: int, st: UkfState, n: int, out: UkfOutputs) -> None:
    """Row k of the state and covariance outputs."""
    for i in range(n):
        out.x[k, i] = st.x[i]
        for j in range(n):
            out.p[k, i, j] = st.p[i, j]


# Inlined on the filtering path, a call on the rare ones (as :mod:`.ekf_sample`).
_store_state_hot = inline_kernel(_store_state_py)
store_state = kernel(_store_state_py)


@kernel
def store_no_update(k: int, reason: int, active: bool, st: UkfState, prm: RobustParams,
                    out: UkfOutputs) -> None:
    """Sample k without an update: the state, zeros, S = R and a log-likelihood of 0."""
    for i in range(4):
        out.innov[k, i] = 0.0
        for j in range(4):
            out.s[k, i, j] = 0.0
        out.s[k, i, i] = prm.noise.r_diag[i]
    for i in range(3):
        out.pose_innov[k, i] = 0.0
        out.exc[k, i] = False
    out.nis[k] = 0.0
    out.dof[k] = 0.0
    out.valid[k] = False
    out.reason[k] = reason
    out.active[k] = active
    out.loglik[k] = 0.0
    out.linked[k] = False
    store_state(k, st, prm.layout.n, out)


@kernel
def _restart(k: int, parked: bool, reason: int, mode: UkfMode, inp: UkfInputs,
             prm: RobustParams, st: UkfState, wk: UkfWork, out: UkfOutputs) -> UkfMode:
    """A (re)start at sample k from the previous state (parked with ``parked``), recorded with
    ``reason`` and no update."""
    active = start(k, inp, parked, True, prm, st, wk) and not parked
    wpos, filled, dof_sum = policy.fresh_window(st.wn, st.wd, prm.monitor.window)
    blind, reacquire = policy.fresh_gates(st.otime)
    store_no_update(k, reason, active, st, prm, out)
    return UkfMode(inp.t[k], active, 0.0, blind, reacquire, wpos, filled, dof_sum,
                   mode.last_dt, mode.nsub)


@kernel
def _first(k: int, inp: UkfInputs, prm: RobustParams, st: UkfState, wk: UkfWork,
           out: UkfOutputs) -> UkfMode:
    """The first sample of a run: running from it if its Vx is >= ``min_speed`` (settling),
    parked otherwise."""
    active = start(k, inp, False, False, prm, st, wk)
    store_no_update(k, fp.SETTLING if active else fp.LOW_SPEED, active, st, prm, out)
    out.valid[k] = active and prm.policy.settle_time <= 0.0
    wpos, filled, dof_sum = policy.fresh_window(st.wn, st.wd, prm.monitor.window)
    blind, reacquire = policy.fresh_gates(st.otime)
    return UkfMode(inp.t[k], active, 0.0, blind, reacquire, wpos, filled, dof_sum, -1.0, 1)


# --- predict, measure ------------------------------------------------------------------------

@inline_kernel
def _predict(k: int, dt: float, nsub: int, cd: float, sd: float, settled: bool,
             inp: UkfInputs, prm: RobustParams, st: UkfState,
             wk: UkfWork) -> tuple[bool, bool, bool, bool]:
    """x^-, P^- into ``wk.xp``, ``wk.pp``: the sigma points of (x, P), each over the interval,
    their moments, + Q (:func:`.robust_policy.process_noise`, nothing excited unless
    ``settled``; with the inputs' noise its full term G_u Sigma_u G_u^T,
    :func:`.robust_transition.input_columns`); ``cd``, ``sd``: cos and sin of the steer
    angle. Returns (ok: the factor of P exists, the excitation flags)."""
    n = prm.layout.n
    npts = 2 * n + 1
    x, pts, chol = st.x, wk.pts, wk.chol
    if not safe_cholesky(st.p, n, chol):
        return False, False, False, False
    sigma_set(x, chol, n, prm.sigma.scale, pts)
    u = inp.u[k]
    fz = (u[1], u[2], u[3], u[4])
    g = rt.force_rows(cd, sd, prm.model)
    rt.propagate_points(pts, chol, npts, nsub, dt / nsub, u[0], fz, g, prm)
    sg = prm.sigma
    moments(pts, npts, n, sg.wm0, sg.wm1, sg.wc0, sg.wc1, wk.xp, wk.pp)
    exc_s, exc_f, exc_i = policy.process_noise(x, fz, dt, cd, sd, prm, wk.qd, wk.frozen, settled)
    for i in range(n):
        wk.pp[i, i] += wk.qd[i]
    std = prm.noise.input_std
    if std[0] > 0.0 or std[1] > 0.0 or std[2] > 0.0:
        rt.input_columns(x, chol, nsub, dt / nsub, u[0], fz, g, prm, wk.upts, wk.gu)
        gu = wk.gu
        for c in range(3):
            for i in range(n):
                for j in range(n):
                    wk.pp[i, j] += gu[c, i] * gu[c, j]
    return True, exc_s, exc_f, exc_i


@inline_kernel
def _store_prediction(k: int, n: int, prm: RobustParams, wk: UkfWork, out: UkfOutputs) -> None:
    """Row k of the smoother's outputs (:class:`.ukf_carry.UkfOutputs`) after :func:`_predict`:
    x^-, P^- and the points' cross covariance C (:func:`.sigma_points.cross_covariance`)."""
    cross_covariance(wk.pts, wk.chol, n, prm.sigma.scale, prm.sigma.wc1, out.ct[k])
    for i in range(n):
        out.xp[k, i] = wk.xp[i]
        for j in range(n):
            out.pp[k, i, j] = wk.pp[i, j]


@inline_kernel
def _rows(k: int, inp: UkfInputs, use_h: bool, use_p: bool, yax: float, yay: float,
          prm: RobustParams, wk: UkfWork) -> tuple[int, int]:
    """The used outputs' rows of H (r, Vx, ax, ay, then the pose fix's), their innovations,
    H P^- and S; returns (rows, vehicle rows)."""
    n, ih = prm.layout.n, prm.layout.heading
    z, xp, pp, hrow, urow, frow, nu, hp = (inp.z, wk.xp, wk.pp, wk.hrow, wk.urow, wk.frow,
                                           wk.nu, wk.hp)
    m = 0
    for i in range(4):
        if wk.used[i]:
            urow[m] = i if i < 2 else -1
            frow[m] = i - 2
            wk.r_diag[m] = prm.noise.r_diag[i]
            nu[m] = z[k, i] - (xp[i] if i < 2 else (yax if i == 2 else yay))
            m += 1
    m_veh = m
    if use_h:
        urow[m] = ih
        wk.r_diag[m] = prm.noise.pose_r[0]
        nu[m] = policy.wrap(inp.pose_z[k, 0] - xp[ih])
        m += 1
    if use_p:
        for a in (1, 2):
            urow[m] = ih + a
            wk.r_diag[m] = prm.noise.pose_r[a]
            nu[m] = inp.pose_z[k, a] - xp[ih + a]
            m += 1
    for o in range(m):
        ui = urow[o]
        if ui >= 0:
            for j in range(n):
                hp[o, j] = pp[ui, j]
        else:
            row = frow[o]
            for j in range(n):
                hp[o, j] = 0.0
            for kk in range(5):
                hk = hrow[row, kk]
                for j in range(n):
                    hp[o, j] += hk * pp[3 + kk, j]
    for o in range(m):
        for o2 in range(o, m):
            ui = urow[o2]
            if ui >= 0:
                sij = hp[o, ui]
            else:
                sij = 0.0
                for kk in range(5):
                    sij += hp[o, 3 + kk] * hrow[frow[o2], kk]
            wk.s[o, o2] = sij
            wk.s[o2, o] = sij
        wk.s[o, o] += wk.r_diag[o]
    return m, m_veh


# --- update, outputs -------------------------------------------------------------------------

@inline_kernel
def _store_update(k: int, m: int, m_veh: int, use_h: bool, use_p: bool, nis: float,
                  valid: bool, reason: int, exc: tuple[bool, bool, bool], prm: RobustParams,
                  st: UkfState, wk: UkfWork, out: UkfOutputs) -> None:
    """Row k of the outputs after an update of ``m`` rows (``m_veh`` of the vehicle): the
    vehicle block of S (R where an output is unused), the innovations, and the
    log-likelihood, whose ln det S is the sum of the logs of the LU pivots the update's solve
    left in ``wk.lu`` (S is SPD)."""
    urow, frow, nu = wk.urow, wk.frow, wk.nu
    for i in range(4):
        out.innov[k, i] = 0.0
        for j in range(4):
            out.s[k, i, j] = 0.0
        out.s[k, i, i] = prm.noise.r_diag[i]
    for o in range(m_veh):
        oi = urow[o] if urow[o] >= 0 else 2 + frow[o]
        out.innov[k, oi] = nu[o]
        for o2 in range(m_veh):
            oj = urow[o2] if urow[o2] >= 0 else 2 + frow[o2]
            out.s[k, oi, oj] = wk.s[o, o2]
    out.pose_innov[k, 0] = nu[m_veh] if use_h else 0.0
    first = m_veh + 1 if use_h else m_veh
    out.pose_innov[k, 1] = nu[first] if use_p else 0.0
    out.pose_innov[k, 2] = nu[first + 1] if use_p else 0.0
    out.nis[k] = nis
    out.dof[k] = m
    logdet = 0.0
    for o in range(m):
        logdet += math.log(abs(wk.lu[o, o]))
    out.loglik[k] = -0.5 * (nis + logdet + m * LN_2PI)
    out.valid[k] = valid
    out.reason[k] = reason
    out.active[k] = True
    out.linked[k] = True
    out.exc[k, 0] = exc[0]
    out.exc[k, 1] = exc[1]
    out.exc[k, 2] = exc[2]
    _store_state_hot(k, st, prm.layout.n, out)


@inline_kernel
def _measurement_rows(cd: float, sd: float, mass: float, hrow: Array) -> None:
    """H's ax and ay rows over the five force states (:func:`.paper_model.force_matrix` / m)
    for cos and sin of the steer angle."""
    for i in range(4):
        hrow[0, i] = -(sd if i < 2 else 0.0) / mass
        hrow[1, i] = (cd if i < 2 else 1.0) / mass
    hrow[0, 4] = cd / mass
    hrow[1, 4] = sd / mass


@inline_kernel
def _accelerations(xp: Array, hrow: Array) -> tuple[float, float]:
    """The model's ax, ay at the prior."""
    yax = 0.0
    yay = 0.0
    for kk in range(5):
        yax += hrow[0, kk] * xp[3 + kk]
        yay += hrow[1, kk] * xp[3 + kk]
    return yax, yay


@inline_kernel
def _accept(prm: RobustParams, st: UkfState, wk: UkfWork) -> None:
    """The posterior becomes the state, its parameters projected onto the model's range."""
    lay, ad = prm.layout, prm.adapt
    n, xp = lay.n, wk.xp
    if lay.adapt:
        for a in range(lay.n_params):
            xp[lay.log_mu + a] = rt.clip(xp[lay.log_mu + a], ad.lo[a], ad.hi[a])
    for i in range(n):
        st.x[i] = xp[i]
        for j in range(n):
            st.p[i, j] = wk.pp[i, j]


@inline_kernel
def ukf_sample(mode: UkfMode, st: UkfState, k: int, inp: UkfInputs, prm: RobustParams,
               wk: UkfWork, out: UkfOutputs) -> UkfMode:
    """Sample ``k`` of a piece: the carry (``mode``, ``st``) after the previous sample -> the
    carry after this one (``st`` in place, the new mode returned), row k of ``out``
    (module docstring)."""
    t_prev = inp.t[k - 1] if k > 0 else mode.t
    if math.isnan(t_prev):
        return _first(k, inp, prm, st, wk, out)
    dt = inp.t[k] - t_prev
    action = fp.speed_action(mode.active, True, True, inp.z[k, 1], prm.policy)
    if action != fp.RUN:
        return _restart(k, action == fp.LOW_SPEED, action, mode, inp, prm, st, wk, out)
    nsub = mode.nsub if dt == mode.last_dt else substeps(dt, prm.max_substep)
    mode = UkfMode(mode.t, mode.active, mode.age, mode.blind, mode.reacquire, mode.wpos,
                   mode.filled, mode.dof_sum, dt, nsub)
    avail = inp.avail
    any_av = avail[k, 0] or avail[k, 1] or avail[k, 2] or avail[k, 3]
    all_av = avail[k, 0] and avail[k, 1] and avail[k, 2] and avail[k, 3]
    steer = inp.u[k, 0]
    cd, sd = math.cos(steer), math.sin(steer)
    _measurement_rows(cd, sd, prm.model.mass, wk.hrow)
    settle = prm.policy.settle_time
    # nothing is adapted in a gap or its re-acquisition: the held inputs are not the car's
    ok, exc_s, exc_f, exc_i = _predict(
        k, dt, nsub, cd, sd, mode.age + dt >= settle and any_av and not mode.reacquire > 0.0,
        inp, prm, st, wk)
    if not ok:
        return _restart(k, False, fp.RESET, mode, inp, prm, st, wk, out)
    if out.xp.shape[0] > 0:
        _store_prediction(k, prm.layout.n, prm, wk, out)
    if any_av and mode.blind > prm.policy.max_blind_time:
        # the open-loop prediction of a long gap is not trusted: start again
        return _restart(k, False, fp.SETTLING, mode, inp, prm, st, wk, out)

    reacquiring = mode.reacquire > 0.0 and any_av
    yax, yay = _accelerations(wk.xp, wk.hrow)
    rejected = policy.vehicle_gate(k, inp.z, avail, wk.xp, wk.pp, yax, yay, wk.hrow,
                                   reacquiring, dt, prm, st.otime, wk.used)
    use_h = False
    use_p = False
    if prm.layout.pose:
        use_h, use_p, pose_rejected = policy.pose_gate(k, inp.pose_z, inp.fresh, inp.z, wk.xp,
                                                       wk.pp, reacquiring, dt, prm, st.otime)
        rejected = rejected or pose_rejected
    m, m_veh = _rows(k, inp, use_h, use_p, yax, yay, prm, wk)
    n = prm.layout.n
    ok, nis = schmidt_update(wk.xp, wk.pp, wk.hp, wk.s, wk.nu, m, n, wk.frozen, wk.lu, wk.rhs,
                             wk.kt, wk.nt)
    if not (ok and finite_n(nis, wk.xp, wk.pp, n) and wk.xp[1] > 0.0):
        return _restart(k, False, fp.RESET, mode, inp, prm, st, wk, out)
    _accept(prm, st, wk)

    blind = 0.0 if m_veh > 0 else mode.blind + dt
    age, reacquire, settled = fp.advance_timers(mode.age, mode.reacquire, dt, any_av,
                                                reacquiring, settle)
    valid = settled and any_av
    reason = fp.reason_code(any_av, settled, rejected, all_av)
    wpos, filled, dof_sum = mode.wpos, mode.filled, mode.dof_sum
    if prm.monitor.on and m > 0:
        adapt_from = prm.layout.log_mu if prm.layout.adapt else n
        alarm, wpos, filled, dof_sum = policy.nis_monitor(nis, m, wpos, filled, dof_sum,
                                                          adapt_from, prm, st.wn, st.wd,
                                                          wk.scale, st.p)
        if alarm and valid:
            reason = NIS_ALARM
    _store_update(k, m, m_veh, use_h, use_p, nis, valid, reason, (exc_s, exc_f, exc_i), prm,
                  st, wk, out)
    return UkfMode(inp.t[k], True, age, blind, reacquire, wpos, filled, dof_sum, dt, nsub)


#: The batch loop of :func:`ukf_sample` over a piece: ``ukf_loop(n, mode, st, inp, prm, wk,
#: out) -> mode`` (:func:`.driver.scan`).
ukf_loop = scan(ukf_sample, nogil=True)


def filter_arrays(prm: RobustParams, inputs: UkfInputs,
                  carry: tuple[UkfMode, UkfState] | None = None
                  ) -> tuple[UkfOutputs, tuple[UkfMode, UkfState]]:
    """Run the loop over ``inputs`` (:func:`ukf_inputs`) with parameters ``prm``
    (:func:`.robust_params.robust_parameters`), from ``carry`` (the filter after an earlier
    piece) or afresh; returns the outputs and the carry after the last sample."""
    n_x = prm.layout.n
    mode, state = (UkfMode.before_start(), UkfState.zeros(n_x, prm.monitor.window)) \
        if carry is None else carry
    out = UkfOutputs.empty(len(inputs.t), n_x)
    mode = ukf_loop(len(inputs.t), mode, state, inputs, prm, UkfWork.empty(n_x), out)
    return out, (mode, state)
