"""The robust filter's per-sample policy beyond the EKF's (:mod:`.filter_policy`): Q with the
excitation gate of the parameter random walks, the vehicle outputs' gate (an output beyond it
for longer than a glitch is used again), the pose fixes' step gate and re-anchoring, the NIS
divergence monitor, and angle wrapping.

The gates' memory is one array ``otime`` (9,): how long each output (r, Vx, ax, ay), the heading
and the position fixes have been beyond their gate, without a break [s]; then the innovations
of the last fresh heading and position fixes [rad], [m] (:func:`pose_gate`).

The NIS divergence monitor (:func:`nis_monitor`): every update's NIS and its degrees of freedom (4,
or 7 with a pose fix) enter a sliding window of ``NIS_WINDOW`` seconds. When the window is at least
half full and its summed NIS exceeds the ``NIS_QUANTILE`` quantile of chi-square with the summed dof
(Wilson-Hilferty approximation), the filter is diverging from its model: the sample is flagged
``reason = 10`` (``NIS_ALARM``; it stays ``valid`` so that scores count it), the covariance of the
body, force and parameter states is inflated by the ratio of the window's mean NIS per dof to 1 (at
most ``INFLATION_MAX``), and the window restarts. Inflation lets the measurements pull the state
back (recovery) without a reset that would throw away the adapted parameters.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import inline_kernel
from sideslip.estimators.adaptive import excitation_gates
from sideslip.estimators.robust_params import RobustParams
from sideslip.estimators.robust_transition import Quad, clip, positive, yaw_inertia_scale
from sideslip.estimators.sigma_points import window_sum

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@inline_kernel
def wrap(a: float) -> float:
    """pi - mod(pi - a, 2 pi) (:func:`.kinematic.wrap_angle`): wrap to (-pi, pi]. Python's
    float % is numpy's mod (fmod, then the sign of the divisor)."""
    return math.pi - (math.pi - a) % (2.0 * math.pi)


@inline_kernel
def fresh_gates(otime: Array) -> tuple[float, float]:
    """The gates' memory of a fresh filter, in place: the rejection times 0, no last pose
    innovations (NaN); returns (blind, reacquire) of a fresh filter."""
    for i in range(6):
        otime[i] = 0.0
    for i in range(6, 9):
        otime[i] = np.nan
    return 0.0, 0.0


@inline_kernel
def _excitation(x: Array, fz: Quad, cd: float, sd: float,
                prm: RobustParams) -> tuple[bool, bool, bool]:
    """The excitation test of :func:`.adaptive.excitation` at the prior state (stiffness,
    friction, yaw inertia)."""
    lay, ad, mp = prm.layout, prm.adapt, prm.model
    mu = math.exp(clip(x[lay.log_mu], ad.lo[0], ad.hi[0]))  # RobustModel.scales
    yaw_accel = 0.0
    liz = lay.log_yaw_inertia
    if ad.yaw_gate or liz >= 0:
        mz = 0.0
        for i in range(4):
            c = cd if i < 2 else 1.0
            sn = sd if i < 2 else 0.0
            mz += (mp.wheel_x[i] * c + mp.wheel_y[i] * sn) * x[3 + i]
        mz += mp.cg_to_front_axle * sd * x[7]
        siz = yaw_inertia_scale(x[liz], prm.tire) if liz >= 0 else 1.0
        yaw_accel = mz / (mp.yaw_inertia * siz)
    vx = x[1]
    lat = abs(x[0] * vx)
    util = 0.0
    nan = False
    for i in range(4):
        grip = mu * (fz[i] if not fz[i] < 1.0 else 1.0)  # np.maximum(fz, 1): NaN stays
        ui = abs(x[3 + i]) / grip
        if ui != ui:
            nan = True
        elif i == 0 or ui > util:
            util = ui
    if nan:
        util = math.nan  # np.max propagates NaN
    return excitation_gates(vx, lat, util, yaw_accel, ad.min_speed, ad.min_lateral_accel,
                            ad.max_yaw_accel, ad.max_stiffness_utilisation,
                            ad.min_utilisation, ad.friction_steady, ad.min_yaw_accel)


@inline_kernel
def process_noise(x: Array, fz: Quad, dt: float, cd: float, sd: float, prm: RobustParams,
                  qd: Array, frozen: BoolArray, settled: bool) -> tuple[bool, bool, bool]:
    """Diagonal Q_k into ``qd`` (at the prior state ``x``: the paper's Q of :mod:`.tuning`, the
    lateral model error, the pose's random walks, the parameters' random walks where excited),
    the parameters that are not excited (or all, while not ``settled``) marked ``frozen``;
    returns the excitation (stiffness, friction, yaw inertia)."""
    lay, nz, ad = prm.layout, prm.noise, prm.adapt
    for i in range(8):
        qd[i] = nz.q_const[i] * dt
    for i in range(4):
        f = positive(fz[i])
        qd[3 + i] = nz.q_load * (f * f) * dt
    if lay.pose:
        qd[lay.heading] = nz.q_heading * dt
        qd[lay.heading + 1] = nz.q_position * dt
        qd[lay.heading + 2] = nz.q_position * dt
    if not lay.adapt:
        return False, False, False
    lmu, liz = lay.log_mu, lay.log_yaw_inertia
    exc_s, exc_f, exc_i = _excitation(x, fz, cd, sd, prm)
    if not settled or liz < 0:
        exc_i = False
    if not settled:
        exc_s = exc_f = False
    qd[lmu] = ad.q_friction * dt if exc_f else 0.0
    qd[lmu + 1] = ad.q_stiffness * dt if exc_s else 0.0
    qd[lmu + 2] = ad.q_stiffness * dt if exc_s else 0.0
    frozen[lmu] = not exc_f
    frozen[lmu + 1] = not exc_s
    frozen[lmu + 2] = not exc_s
    if liz >= 0:
        qd[liz] = ad.q_yaw_inertia * dt if exc_i else 0.0
        frozen[liz] = not exc_i
    return exc_s, exc_f, exc_i


@inline_kernel
def anchor_pose(pose_z: Array, fresh: BoolArray, k: int, zr: float, zvx: float, heading: bool,
                prm: RobustParams, x: Array, p: Array) -> None:
    """The position (and with ``heading`` the heading) states of ``x``, ``p`` set to sample
    k's fix with the initial pose variance, uncorrelated; a held fix gets the std of its age
    (r, Vx of the sample times ``STALE_FIX_AGE``): the pose block starts afresh on this fix, at
    a (re)start and where the pose's reference jumped."""
    nz = prm.noise
    ih, n = prm.layout.heading, prm.layout.n
    age = nz.stale_age
    for a in range(0 if heading else 1, 3):
        i = ih + a
        x[i] = pose_z[k, a]
        for j in range(n):
            p[i, j] = 0.0
            p[j, i] = 0.0
        var = nz.pose_p0[a]
        if a == 0 and not fresh[k, 0]:
            var += (zr * age) ** 2
        elif a > 0 and not fresh[k, 1]:
            var += (zvx * age) ** 2
        p[i, i] = var


@inline_kernel
def vehicle_gate(k: int, z: Array, avail: BoolArray, xp: Array, pp: Array, yax: float,
                 yay: float, hrow: Array, reacquiring: bool, dt: float, prm: RobustParams,
                 otime: Array, used: BoolArray) -> bool:
    """The innovation gate of the vehicle outputs (:mod:`.filter_policy`, per output:
    S_ii = (H P^- H^T)_ii + R_ii, open while re-acquiring after a gap) into ``used``; an output
    beyond the gate for longer than ``MAX_OUTLIER_TIME`` is used again (this filter expects
    its model to be wrong). Returns whether an output was rejected."""
    gate = prm.policy.gate_sigma
    rejected_any = False
    for i in range(4):
        out = False
        if avail[k, i] and gate > 0.0 and not reacquiring:
            if i < 2:
                sii = pp[i, i]
                nui = z[k, i] - xp[i]
            else:
                sii = 0.0
                for kk in range(5):
                    acc = 0.0
                    for jj in range(5):
                        acc += pp[3 + kk, 3 + jj] * hrow[i - 2, jj]
                    sii += hrow[i - 2, kk] * acc
                nui = (z[k, 2] - yax) if i == 2 else (z[k, 3] - yay)
            out = abs(nui) > gate * math.sqrt(sii + prm.noise.r_diag[i])
        if out:
            otime[i] += dt
        elif avail[k, i]:
            otime[i] = 0.0
        rej = out and otime[i] <= prm.policy.max_outlier_time
        used[i] = avail[k, i] and not rej
        rejected_any = rejected_any or rej
    return rejected_any


@inline_kernel
def pose_gate(k: int, pose_z: Array, fresh: BoolArray, z: Array, xp: Array, pp: Array,
              reacquiring: bool, dt: float, prm: RobustParams,
              otime: Array) -> tuple[bool, bool, bool]:
    """The pose fixes' step gate of sample k, and re-anchoring where the pose's reference
    jumped (``otime``: module docstring).

    The pose is what tells the filter that a vehicle sensor is wrong (a gyro that drifts makes
    the heading innovation grow), so a fix is not rejected for being far from the prediction:
    only for *stepping* there. A fresh heading (position) fix starts a rejection run when its
    innovation exceeds ``gate_sigma`` sqrt(S_ii) (for the position: either coordinate) and also
    differs from the previous fresh fix's innovation by more than that: the pose moved by more
    than the gate between two fixes, which no body motion between two samples explains (a GNSS
    jump, an INS heading re-initialised, a new datum, two logs joined). The run's fixes are
    rejected (OUTLIER) while they stay beyond the gate; a fix back inside ends it. A run longer
    than ``MAX_OUTLIER_TIME`` is a jump of the pose's reference: the block is re-anchored on the
    fix (:func:`anchor_pose`, in ``xp``, ``pp``; a heading jump re-anchors the position too,
    one frame) and the fix is not used. While the heading is in a run the position fixes are
    not used either: track minus a stale heading is a wrong beta. Samples without a fresh fix
    neither break a run nor start one; its time runs on. The gate is open while
    ``reacquiring`` after a gap.

    Returns
    -------
    use_heading, use_position : bool
        Whether the fresh heading and position fixes enter the update.
    rejected : bool
        A fix was rejected or suspended, or the block re-anchored (reason OUTLIER).
    """
    ih = prm.layout.heading
    gate = prm.policy.gate_sigma
    limit = gate * gate
    open_gate = reacquiring or not limit > 0.0
    for c in range(2):
        if not fresh[k, c]:
            otime[4 + c] = otime[4 + c] + dt if otime[4 + c] > 0.0 else 0.0
            continue
        beyond = False
        step = False
        for a in range(0 if c == 0 else 1, 1 if c == 0 else 3):
            d = pose_z[k, a] - xp[ih + a]
            if a == 0:
                d = wrap(d)
            bound = limit * (pp[ih + a, ih + a] + prm.noise.pose_r[a])
            beyond = beyond or d * d > bound
            step = step or (d - otime[6 + a]) ** 2 > bound
            otime[6 + a] = d
        if open_gate:
            otime[4 + c] = 0.0
        elif otime[4 + c] > 0.0:
            otime[4 + c] = otime[4 + c] + dt if beyond else 0.0
        else:
            otime[4 + c] = dt if beyond and step else 0.0
    rej_h = fresh[k, 0] and otime[4] > 0.0
    rej_p = fresh[k, 1] and otime[5] > 0.0
    jump_h = rej_h and otime[4] > prm.policy.max_outlier_time
    jump_p = rej_p and otime[5] > prm.policy.max_outlier_time
    if jump_h or jump_p:
        anchor_pose(pose_z, fresh, k, z[k, 0], z[k, 1], jump_h, prm, xp, pp)
        otime[5] = 0.0
        otime[7] = 0.0
        otime[8] = 0.0
        if jump_h:
            otime[4] = 0.0
            otime[6] = 0.0
    suspended = fresh[k, 1] and otime[4] > 0.0
    use_h = fresh[k, 0] and not rej_h
    use_p = fresh[k, 1] and not rej_p and not otime[4] > 0.0 and not (jump_h or jump_p)
    return use_h, use_p, rej_h or rej_p or suspended


@inline_kernel
def fresh_window(wn: Array, wd: Array, w: int) -> tuple[int, int, float]:
    """An empty NIS window (in place); returns (position, filled, summed dof) of a fresh
    filter."""
    for i in range(w):
        wn[i] = 0.0
        wd[i] = 0.0
    return 0, 0, 0.0


@inline_kernel
def nis_monitor(nis: float, m: int, wpos: int, filled: int, dof_sum: float, adapt_from: int,
                prm: RobustParams, wn: Array, wd: Array, scale: Array,
                p: Array) -> tuple[bool, int, int, float]:
    """The NIS divergence monitor after an update of ``m`` outputs: the window (``wn``,
    ``wd`` at ``wpos``) takes the update's NIS and dof; when it is at least half full and its
    summed NIS exceeds the chi-square bound of its summed dof, the covariance of the body, force
    and parameter states (index >= ``adapt_from``; not the pose) is inflated by the window's
    mean NIS per dof (at most ``INFLATION_MAX``) and the window restarts. Returns (alarm,
    wpos, filled, dof_sum)."""
    mon = prm.monitor
    w = mon.window
    n = prm.layout.n
    wn[wpos] = nis
    dof_sum += m - wd[wpos]  # integers: the running sum is exact
    wd[wpos] = m
    wpos = (wpos + 1) % w
    if filled < w:
        filled += 1
    if filled >= max(1, w // 2):
        total_nis = window_sum(wn, w)
        if total_nis > mon.bounds[int(dof_sum)]:
            root = math.sqrt(min(total_nis / dof_sum, mon.inflation_max))
            for i in range(n):
                scale[i] = root if (i < 8 or i >= adapt_from) else 1.0
            for i in range(n):
                for j in range(i, n):
                    val = p[i, j] * (scale[i] * scale[j])
                    p[i, j] = val
                    p[j, i] = val
            wpos, filled, dof_sum = fresh_window(wn, wd, w)
            return True, wpos, filled, dof_sum
    return False, wpos, filled, dof_sum
