"""Kernels of the paper's process and measurement models: the sub-stepped transition with its
exact Jacobian (Eq 14), and the measurement rows (Eq 18).

Each sub-step is the splitting of :mod:`.paper_model` (docs/estimator.md, "Discretisation"):
a body kick (:func:`kick_state`), the exact relaxation of Eq 10 (:func:`relax_state`), a body
kick. Each part returns the non-zero entries of its Jacobian J, and P <- J P J^T is applied part
by part on the rows and columns J changes (:func:`kick_covariance`, :func:`relax_covariance`;
upper triangles mirrored, so P stays exactly symmetric): the filter never forms A.
:func:`transition` and :func:`measurement` give the model and its Jacobians to numpy callers.
Round-off-level rewrites: tan(alpha) = (tan(delta) - q) / (1 + tan(delta) q) (front) or -q
(rear), q = vy_w / vx_w (Eq 3), so a sub-step's only transcendental is exp(-|Vx| h / sigma).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import inline_kernel, kernel
from sideslip.estimators.paper_model import ModelParams, PaperModel, model_parameters

Array = NDArray[np.float64]


class TransitionWork(NamedTuple):
    """Work arrays of the transition kernels, allocated once per run (:meth:`empty`): ``g``
    (:func:`force_matrix`), a kick's ``e_kick`` and ``w`` (E, E P), a relaxation's ``cf`` and
    ``pa``, and per wheel ``tan_a`` (tan alpha) and ``dalpha`` (d alpha / d(r, Vx, Vy))."""

    g: Array
    e_kick: Array
    w: Array
    cf: Array
    pa: Array
    tan_a: Array
    dalpha: Array

    @classmethod
    def empty(cls) -> TransitionWork:
        """Zeroed work arrays."""
        return cls(g=np.zeros((3, 5)), e_kick=np.zeros((3, 8)), w=np.zeros((3, 8)),
                   cf=np.zeros((4, 3)), pa=np.zeros((3, 4)), tan_a=np.zeros(4),
                   dalpha=np.zeros((4, 3)))


@inline_kernel
def force_matrix(cd: float, sd: float, mp: ModelParams, g: Array) -> None:
    """G (3, 5) over (m, m, Iz) into ``g``: [Fx_body/m, Fy_body/m, Mz/Iz] =
    G @ [Fy_fl, Fy_fr, Fy_rl, Fy_rr, Fx_front] (:func:`.paper_model.force_matrix`, Eq 2), for
    cos and sin of the steer angle ``cd``, ``sd``."""
    inv_m, inv_iz = mp.inv_mass, mp.inv_yaw_inertia
    for i in range(4):
        c = cd if mp.steered[i] else 1.0
        sn = sd if mp.steered[i] else 0.0
        g[0, i] = -sn * inv_m
        g[1, i] = c * inv_m
        g[2, i] = (mp.wheel_x[i] * c + mp.wheel_y[i] * sn) * inv_iz
    g[0, 4] = cd * inv_m
    g[1, 4] = sd * inv_m
    g[2, 4] = mp.cg_to_front_axle * sd * inv_iz


@inline_kernel
def dugoff(t: float, fz: float, c: float, mu: float) -> tuple[float, float]:
    """Pure lateral Dugoff force [N] and dFy/d tan(alpha) [N] at t = tan(alpha), load ``fz``
    [N], stiffness ``c`` [N/rad], friction ``mu`` (:func:`sideslip.physics.dugoff_lateral`)."""
    if fz < 0.0:
        fz = 0.0
    mu_fz = mu * fz
    abs_t = abs(t)
    if mu_fz <= 0.0:
        return 0.0, 0.0
    if 2.0 * c * abs_t > mu_fz:
        sign = 1.0 if t > 0.0 else -1.0
        return (sign * (mu_fz - mu_fz * mu_fz / (4.0 * c * abs_t)),
                mu_fz * mu_fz / (4.0 * c * abs_t * abs_t))
    return c * t, c


@inline_kernel
def slip_tangents(x: Array, tan_steer: float, mp: ModelParams, tan_a: Array,
                  dalpha: Array) -> None:
    """tan(alpha_i) (Eq 3, denominators guarded at ``speed_guard``) into ``tan_a`` (4,) and
    d alpha_i / d(r, Vx, Vy) into ``dalpha`` (4, 3), for the state ``x``."""
    r, vx, vy = x[0], x[1], x[2]
    guard = mp.speed_guard
    for i in range(4):
        vx_w = vx - mp.wheel_y[i] * r
        vy_w = vy + mp.wheel_x[i] * r
        moving = vx_w > guard
        ginv = 1.0 / (vx_w if moving else guard)
        q = vy_w * ginv
        dq_scale = -1.0 / (1.0 + q * q)
        dq_dvx = -q * ginv if moving else 0.0
        dalpha[i, 0] = dq_scale * (mp.wheel_x[i] * ginv - dq_dvx * mp.wheel_y[i])
        dalpha[i, 1] = dq_scale * dq_dvx
        dalpha[i, 2] = dq_scale * ginv
        if mp.steered[i]:
            tan_a[i] = (tan_steer - q) / (1.0 + tan_steer * q)
        else:
            tan_a[i] = -q


@inline_kernel
def kick_state(x: Array, tau: float, g: Array, e: Array) -> tuple[float, float, float, float]:
    """Body states r, Vx, Vy over ``tau`` [s] with the forces frozen (r linear, Vx, Vy with the
    mean yaw rate), in place, and its Jacobian J = I + E: E's force columns into ``e[:, 3:]``,
    its body entries (E[Vx, r], E[Vx, Vy], E[Vy, r], E[Vy, Vx]) returned."""
    r, vx, vy = x[0], x[1], x[2]
    mz = 0.0
    fxb = 0.0
    fyb = 0.0
    for k in range(5):
        f = x[3 + k]
        mz += g[2, k] * f
        fxb += g[0, k] * f
        fyb += g[1, k] * f
    r_m = r + 0.5 * tau * mz
    for k in range(5):
        gm = g[2, k]
        e[0, 3 + k] = tau * gm
        e[1, 3 + k] = tau * (0.5 * tau * vy * gm + g[0, k])
        e[2, 3 + k] = tau * (g[1, k] - 0.5 * tau * vx * gm)
    x[0] = r + tau * mz
    x[1] = vx + tau * (vy * r_m + fxb)
    x[2] = vy + tau * (-vx * r_m + fyb)
    return tau * vy, tau * r_m, -tau * vx, -tau * r_m


@inline_kernel
def kick_covariance(p: Array, e: Array, e10: float, e12: float, e20: float, e21: float,
                    w: Array) -> None:
    """P <- J P J^T = P + W + W^T + W E^T, W = E P (into ``w``), for a body kick
    (:func:`kick_state`'s E), P symmetric (8, 8), in place."""
    _kick_product(p, e, e10, e12, e20, e21, w)  # P symmetric: its rows are read, contiguous
    for a in range(3):  # the 3 x 3 block: P + W + W^T + W E^T
        for b in range(a, 3):
            xab = 0.0
            for k in range(3, 8):
                xab += w[a, k] * e[b, k]
            if b == 1:
                xab += w[a, 0] * e10 + w[a, 2] * e12
            elif b == 2:
                xab += w[a, 0] * e20 + w[a, 1] * e21
            new = p[a, b] + w[a, b] + w[b, a] + xab
            p[a, b] = new
            p[b, a] = new
    for a in range(3):  # rows r, Vx, Vy x the force columns: P + W (W^T, W E^T vanish there)
        for j in range(3, 8):
            new = p[a, j] + w[a, j]
            p[a, j] = new
            p[j, a] = new


@inline_kernel
def _kick_product(m_t: Array, e: Array, e10: float, e12: float, e20: float, e21: float,
                  w: Array) -> None:
    """W = E M (3 x 8) into ``w`` for a body kick's E (:func:`kick_state`), M given transposed:
    ``m_t[j, k]`` = M[k, j]."""
    for j in range(8):
        w0 = 0.0
        w1 = e10 * m_t[j, 0] + e12 * m_t[j, 2]
        w2 = e20 * m_t[j, 0] + e21 * m_t[j, 1]
        for k in range(3, 8):
            mkj = m_t[j, k]
            w0 += e[0, k] * mkj
            w1 += e[1, k] * mkj
            w2 += e[2, k] * mkj
        w[0, j] = w0
        w[1, j] = w1
        w[2, j] = w2


@inline_kernel
def kick_rows(a: Array, e: Array, e10: float, e12: float, e20: float, e21: float,
              w: Array) -> None:
    """A <- J A = A + E A for a body kick (:func:`kick_state`'s E), A (8, 8) in place; ``w``
    (3, 8) work."""
    _kick_product(a.T, e, e10, e12, e20, e21, w)
    for r in range(3):
        for j in range(8):
            a[r, j] += w[r, j]


@inline_kernel
def relax_state(x: Array, tan_steer: float, u: Array, h: float, mp: ModelParams, cf: Array,
                tan_a: Array, dalpha: Array) -> float:
    """Tire forces over ``h`` [s], the exact solution of Eq 10 with the body frozen, in place,
    and the Jacobian of that map: J changes the rows Fy_i only, to e Fy_i + cf_i . (r, Vx, Vy)
    (``cf`` (4, 3)); returns e = exp(-|Vx| h / sigma). Loads are u[1:5] [N]."""
    slip_tangents(x, tan_steer, mp, tan_a, dalpha)
    k = h / mp.relaxation_length
    vx = x[1]
    e = math.exp(-abs(vx) * k)
    dk = -math.copysign(k, vx) * e
    for i in range(4):
        t = tan_a[i]
        fss, dfdt = dugoff(t, u[1 + i], mp.cornering_stiffness[i], mp.friction)
        dfss = dfdt * (1.0 + t * t)
        gap = x[3 + i] - fss
        x[3 + i] = fss + gap * e
        cf[i, 0] = (1.0 - e) * dfss * dalpha[i, 0]
        cf[i, 1] = (1.0 - e) * dfss * dalpha[i, 1] + gap * dk
        cf[i, 2] = (1.0 - e) * dfss * dalpha[i, 2]
    return e


@inline_kernel
def relax_covariance(p: Array, e: float, cf: Array, pa: Array) -> None:
    """P <- J P J^T for a force relaxation (:func:`relax_state`'s e, cf), P symmetric, in place:
    with V = J P, the Fy x Fy block is e V + V[:, :3] cf^T, the rest V's (``pa``: work)."""
    for i in range(4):
        c0, c1, c2 = cf[i, 0], cf[i, 1], cf[i, 2]
        for a in range(3):
            pa[a, i] = e * p[a, 3 + i] + c0 * p[a, 0] + c1 * p[a, 1] + c2 * p[a, 2]
    for i in range(4):
        c0, c1, c2 = cf[i, 0], cf[i, 1], cf[i, 2]
        fi = 3 + i
        for j in range(i, 4):
            fj = 3 + j
            vij = e * p[fi, fj] + c0 * p[0, fj] + c1 * p[1, fj] + c2 * p[2, fj]
            new = e * vij + cf[j, 0] * pa[0, i] + cf[j, 1] * pa[1, i] + cf[j, 2] * pa[2, i]
            p[fi, fj] = new
            p[fj, fi] = new
        new = e * p[fi, 7] + c0 * p[0, 7] + c1 * p[1, 7] + c2 * p[2, 7]
        p[fi, 7] = new
        p[7, fi] = new
    for i in range(4):
        for a in range(3):
            p[a, 3 + i] = pa[a, i]
            p[3 + i, a] = pa[a, i]


@inline_kernel
def relax_rows(a: Array, e: float, cf: Array) -> None:
    """A <- J A for a force relaxation (:func:`relax_state`'s e, cf), A (8, 8) in place."""
    for i in range(4):
        for j in range(8):
            a[3 + i, j] = (e * a[3 + i, j] + cf[i, 0] * a[0, j] + cf[i, 1] * a[1, j]
                           + cf[i, 2] * a[2, j])


@inline_kernel
def substeps(dt: float, h_max: float) -> int:
    """Sub-steps n of a sample interval ``dt`` [s]: h = dt/n <= ``h_max`` [s]
    (:func:`.paper_model.substep_count`)."""
    return max(1, math.ceil(dt / h_max - 1e-9))


@inline_kernel
def predict(x: Array, p: Array, u: Array, dt: float, nsub: int, q_load: float,
            mp: ModelParams, q_const: tuple[float, ...], wk: TransitionWork) -> None:
    """The time update (Eq 12) over ``dt`` [s] in ``nsub`` sub-steps, in place: x <- f(x, u),
    P <- A P A^T + Q dt, Q = diag(q_const) with Fy entries q_load Fz_i^2 (:mod:`.tuning`);
    ``wk.g`` holds the sample's :func:`force_matrix` on return."""
    h = dt / nsub
    steer = u[0]
    cd, sd = math.cos(steer), math.sin(steer)
    tan_steer = sd / cd
    force_matrix(cd, sd, mp, wk.g)
    for _ in range(nsub):
        e10, e12, e20, e21 = kick_state(x, 0.5 * h, wk.g, wk.e_kick)
        kick_covariance(p, wk.e_kick, e10, e12, e20, e21, wk.w)
        decay = relax_state(x, tan_steer, u, h, mp, wk.cf, wk.tan_a, wk.dalpha)
        relax_covariance(p, decay, wk.cf, wk.pa)
        e10, e12, e20, e21 = kick_state(x, 0.5 * h, wk.g, wk.e_kick)
        kick_covariance(p, wk.e_kick, e10, e12, e20, e21, wk.w)
    add_process_noise(p, u, dt, q_load, q_const)


@inline_kernel
def add_process_noise(p: Array, u: Array, dt: float, q_load: float,
                      q_const: tuple[float, ...]) -> None:
    """P <- P + Q dt, Q = diag(q_const) with Fy entries q_load Fz_i^2 (:mod:`.tuning`), in
    place: the Q of :func:`predict`, also the smoother's (:mod:`.ekf_smoother`)."""
    for i in range(8):
        qi = q_const[i]
        if 3 <= i <= 6:
            fzi = 0.0 if u[i - 2] < 0.0 else u[i - 2]  # NaN stays NaN (np.maximum)
            qi = q_load * fzi * fzi
        p[i, i] += qi * dt


@kernel
def transition_jacobian(x: Array, u: Array, dt: float, nsub: int, mp: ModelParams,
                        a: Array, wk: TransitionWork) -> None:
    """x <- f(x, u) over ``dt`` [s] in ``nsub`` sub-steps, in place, and its exact Jacobian
    A = d f / d x into ``a`` (8, 8) (the product of the Jacobians of every part)."""
    h = dt / nsub
    steer = u[0]
    cd, sd = math.cos(steer), math.sin(steer)
    tan_steer = sd / cd
    force_matrix(cd, sd, mp, wk.g)
    for i in range(8):
        for j in range(8):
            a[i, j] = 1.0 if i == j else 0.0
    for _ in range(nsub):
        e10, e12, e20, e21 = kick_state(x, 0.5 * h, wk.g, wk.e_kick)
        kick_rows(a, wk.e_kick, e10, e12, e20, e21, wk.w)
        decay = relax_state(x, tan_steer, u, h, mp, wk.cf, wk.tan_a, wk.dalpha)
        relax_rows(a, decay, wk.cf)
        e10, e12, e20, e21 = kick_state(x, 0.5 * h, wk.g, wk.e_kick)
        kick_rows(a, wk.e_kick, e10, e12, e20, e21, wk.w)


@inline_kernel
def measurement_rows(x: Array, p: Array, g: Array, y: Array, hp: Array) -> None:
    """y = h(x) = [r, Vx, ax, ay] (Eq 18) into ``y`` (4,) and H P into ``hp`` (4, 8); H has
    unit rows r, Vx and rows ax, ay = g[0], g[1] on the forces (:func:`force_matrix`)."""
    yax = 0.0
    yay = 0.0
    for k in range(5):
        yax += g[0, k] * x[3 + k]
        yay += g[1, k] * x[3 + k]
    y[0] = x[0]
    y[1] = x[1]
    y[2] = yax
    y[3] = yay
    for j in range(8):
        hp[0, j] = p[0, j]
        hp[1, j] = p[1, j]
        acc2 = 0.0
        acc3 = 0.0
        for k in range(5):
            pjk = p[j, 3 + k]  # = P[3 + k, j]: rows are contiguous
            acc2 += g[0, k] * pjk
            acc3 += g[1, k] * pjk
        hp[2, j] = acc2
        hp[3, j] = acc3


@inline_kernel
def innovation_covariance(hp: Array, g: Array, r_diag: tuple[float, ...], s: Array) -> None:
    """S = (H P) H^T + R (4, 4) into ``s`` (upper triangle, mirrored)."""
    for i in range(4):
        for j in range(i, 4):
            if j < 2:
                sij = hp[i, j]
            elif i < 2:
                sij = hp[j, i]
            else:
                sij = 0.0
                for k in range(5):
                    sij += hp[i, 3 + k] * g[j - 2, k]
            s[i, j] = sij
            s[j, i] = sij
        s[i, i] += r_diag[i]




def transition(x: Array, u: Array, dt: float, model: PaperModel,
               substeps: int = 1) -> tuple[Array, Array]:
    """The discrete process model x_k = f(x_{k-1}, u_k) over ``dt`` and its Jacobian A.

    Parameters
    ----------
    x : ndarray, shape (8,)
        State at the start of the interval.
    u : ndarray, shape (5,)
        Input held over the interval (the paper's u_k, Eq 12).
    dt : float
        Interval [s], >= 0.
    model : PaperModel
    substeps : int
        Number of equal sub-steps (:func:`.paper_model.substep_count`).

    Returns
    -------
    x_next : ndarray, shape (8,)
    a : ndarray, shape (8, 8)
        d x_next / d x, the exact Jacobian of this map (paper Eq 14).
    """
    x_next = np.array(x, dtype=np.float64)
    a = np.empty((8, 8))
    transition_jacobian(x_next, np.array(u, dtype=np.float64), float(dt), int(substeps),
                        model_parameters(model), a, TransitionWork.empty())
    return x_next, a


def measurement(x: Array, u: Array, model: PaperModel) -> tuple[Array, Array]:
    """Measurement model y = h(x, u) = [r, Vx, ax, ay] (paper Eq 18) and its exact Jacobian
    H (4, 8) (:func:`measurement_rows` with P = I)."""
    steer = float(u[0])
    g = np.empty((3, 5))
    force_matrix(math.cos(steer), math.sin(steer), model_parameters(model), g)
    y, h = np.empty(4), np.empty((4, 8))
    measurement_rows(np.array(x, dtype=np.float64), np.eye(8), g, y, h)
    return y, h
