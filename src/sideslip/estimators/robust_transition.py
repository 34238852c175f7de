"""Kernels of the robust model's process (:mod:`.robust_model`): the sub-stepped transition of
one sigma point, the tire constants it uses, the sample's force matrix, and the propagation of
all the points of a sample.

A sub-step is the Strang splitting of :mod:`.ekf_transition` (body h/2 with the forces frozen,
the forces over h by the exact solution of the relaxation Eq 10 towards the steady force, body
h/2), on scalars held in registers, with the pose (psi, X, Y) integrated inside the body half
steps and the tire constants of the point's parameters (mu, k_f, k_r, s_Iz). The steady force is
the Magic Formula's or Dugoff's (:func:`.ekf_transition.dugoff`).

Arithmetic that differs from the numpy reference (tests/naive_robust_model.py) at round-off only:

* tan(alpha) of a wheel is (tan(delta) - q) / (1 + tan(delta) q) (front) or -q (rear) with
  q = vy_w / vx_w, as in :mod:`.ekf_transition`; cos, sin and tan of the steer angle and the
  load factor g(Fz) of each tire are computed once per sample, each point's tire constants
  (C_i, mu, D_i = mu Fz_i, B_i = C_i / (C D_i), h / sigma_i) once per sample, not per sub-step;
* divisions by m, Iz and C D_i are multiplications by their reciprocals;
* the heading enters the two body kicks of a sub-step through cos and sin of the point's
  heading at the start of the interval and of the kicks' small increments (angle addition; the
  increments' cos and sin by their Taylor series, exact to round-off for their size, with a
  fall-back to cos and sin for large ones); the points' start headings, the mean's +- c L[psi, j],
  get theirs from the mean's by angle addition too (one cos/sin pair per column of L at or left
  of the heading's; the columns right of it leave the heading at the mean's).

The entry points the sigma-point sample calls (:func:`propagate_points`, :func:`input_columns`,
:func:`steady_state_forces`) are compiled on their own and linked; the helpers below them are
inlined into them. Inlining the entry points too into the sample's loop costs numba twice the
cold compile time for the same machine code speed (docs/performance.md).

Exact shortcuts (the same numbers, less work): the relaxation factor exp(-|Vx| h / sigma_i) of
a tire is reused for the next one when both have the same h / sigma_i; without the parameter
block every point has the same tire constants, computed once per sample.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import inline_kernel, kernel
from sideslip.estimators.ekf_transition import dugoff
from sideslip.estimators.paper_model import ModelParams
from sideslip.estimators.robust_params import RobustParams, TireParams
from sideslip.estimators.small_linalg import FLOAT_MAX

Array = NDArray[np.float64]
Quad = tuple[float, float, float, float]
#: A sample's force matrix over (m, m, Iz): rows Fx_body / m, Fy_body / m, Mz / Iz over the
#: four Fy, then the three coefficients of Fx_front (the last entry unused).
ForceRows = tuple[Quad, Quad, Quad, Quad]
#: The tire constants of one point: (D, B, h / sigma) of each tire.
TireConstants = tuple[Quad, Quad, Quad]

#: Largest kick increment of the heading [rad] whose cos and sin are taken from their Taylor
#: series (to the 8th/9th power: the first omitted term is below 1e-22 of the value here, i.e.
#: exact to round-off); larger ones call cos and sin.
TAYLOR_MAX = 0.05


@inline_kernel
def clip(x: float, lo: float, hi: float) -> float:
    """np.clip of a scalar: NaN stays NaN."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@inline_kernel
def positive(x: float) -> float:
    """np.maximum(x, 0) of a scalar: NaN stays NaN."""
    return x if not x < 0.0 else 0.0


@inline_kernel
def _load_factor(fz: float, fz0: float, tp: TireParams) -> float:
    """g(Fz) = C_alpha(Fz) / C_alpha(Fz0) of one tire (:func:`.robust_model.stiffness_factor`)."""
    x = positive(fz) / fz0
    if tp.load == 0:
        return 1.0
    if tp.load == 1:
        return float(x ** tp.exponent)
    return math.sin(2.0 * math.atan(x / tp.pacejka)) / tp.pacejka_norm


@inline_kernel
def load_factors(fz: Quad, tp: TireParams) -> Quad:
    """g(Fz) of the four tires, as the axle means with ``stiffness_split = "axle"``."""
    fz0 = tp.nominal_load
    g0 = _load_factor(fz[0], fz0[0], tp)
    g1 = _load_factor(fz[1], fz0[1], tp)
    g2 = _load_factor(fz[2], fz0[2], tp)
    g3 = _load_factor(fz[3], fz0[3], tp)
    if tp.axle:
        front = 0.5 * (g0 + g1)
        rear = 0.5 * (g2 + g3)
        return front, front, rear, rear
    return g0, g1, g2, g3


@inline_kernel
def _scales(lmu: float, lkf: float, lkr: float, adapt: bool, mp: ModelParams,
            tp: TireParams) -> tuple[float, float, float]:
    """(mu, k_f, k_r) from ln mu, ln k_f, ln k_r (exp, then clip; the file's mu and 1, 1
    without the parameter block)."""
    if not adapt:
        return mp.friction, 1.0, 1.0
    return (clip(math.exp(lmu), tp.mu_min, tp.mu_max),
            clip(math.exp(lkf), tp.scale_min, tp.scale_max),
            clip(math.exp(lkr), tp.scale_min, tp.scale_max))


@inline_kernel
def _tire_constant(i: int, mu: float, k: float, gl: float, fz: float, h: float,
                   mp: ModelParams, tp: TireParams) -> tuple[float, float, float]:
    """Tire i's constants over an interval: D_i = mu max(Fz_i, 0), B_i = C_i / (C D_i) (Magic
    Formula; C_i itself for Dugoff) and h / sigma_i."""
    rel = k * gl
    c = mp.cornering_stiffness[i] * rel
    sig = mp.relaxation_length
    if tp.follow:
        sig = sig * (rel if not rel < 0.05 else 0.05)
    d = mu * positive(fz)
    return d, (1.0 / (tp.shape * d) * c if tp.magic else c), h / sig


@inline_kernel
def tire_constants(lmu: float, lkf: float, lkr: float, adapt: bool, gl: Quad, fz: Quad,
                   h: float, mp: ModelParams, tp: TireParams) -> TireConstants:
    """(D, B, h / sigma) of the four tires (:func:`_tire_constant`) for one point's
    parameters."""
    mu, kf, kr = _scales(lmu, lkf, lkr, adapt, mp, tp)
    d0, b0, k0 = _tire_constant(0, mu, kf, gl[0], fz[0], h, mp, tp)
    d1, b1, k1 = _tire_constant(1, mu, kf, gl[1], fz[1], h, mp, tp)
    d2, b2, k2 = _tire_constant(2, mu, kr, gl[2], fz[2], h, mp, tp)
    d3, b3, k3 = _tire_constant(3, mu, kr, gl[3], fz[3], h, mp, tp)
    return (d0, d1, d2, d3), (b0, b1, b2, b3), (k0, k1, k2, k3)


@inline_kernel
def _magic(t: float, d: float, b: float, shape: float, curvature: float) -> float:
    """Magic-Formula lateral force Fy = D sin(C atan(B t - E (B t - atan(B t)))) at
    t = tan(alpha), with D and B of :func:`_tire_constant`."""
    if d <= 0.0:
        return 0.0
    bx = t * b
    if curvature == 0.0 and abs(bx) <= FLOAT_MAX:
        arg = bx  # = bx - 0 (bx - atan(bx)) for a finite bx
    else:
        arg = bx - curvature * (bx - math.atan(bx))
    return d * math.sin(shape * math.atan(arg))


@inline_kernel
def steady_force(t: float, d: float, b: float, tp: TireParams) -> float:
    """Steady lateral force of the configured curve at t = tan(alpha)."""
    if tp.magic:
        return _magic(t, d, b, tp.shape, tp.curvature)
    return dugoff(t, d, b, 1.0)[0]


@inline_kernel
def _relax_tire(i: int, r: float, vx: float, vy: float, fy: float, tan_d: float,
                tcs: TireConstants, e: float, mp: ModelParams,
                tp: TireParams) -> tuple[float, float]:
    """Lateral force of tire i over a sub-step with the body frozen (Eq 10, exact). ``e`` is
    tire i - 1's relaxation factor exp(-|Vx| h / sigma), reused when tire i has the same
    h / sigma (module docstring). Returns the force and tire i's factor."""
    vx_w = vx - mp.wheel_y[i] * r
    vy_w = vy + mp.wheel_x[i] * r
    q = vy_w / (vx_w if vx_w > mp.speed_guard else mp.speed_guard)
    tn = (tan_d - q) / (1.0 + tan_d * q) if i < 2 else -q
    fss = steady_force(tn, tcs[0][i], tcs[1][i], tp)
    k = tcs[2][i]
    if i == 0 or k != tcs[2][i - 1]:
        e = math.exp(-abs(vx) * k)
    return fss + (fy - fss) * e, e


@inline_kernel
def force_rows(cd: float, sd: float, mp: ModelParams) -> ForceRows:
    """The force matrix (:func:`.paper_model.force_matrix`) over m, m, Iz for cos and sin of
    the steer angle ``cd``, ``sd``, as :data:`ForceRows` (front tires steered)."""
    inv_m, inv_iz = mp.inv_mass, mp.inv_yaw_inertia
    wx, wy = mp.wheel_x, mp.wheel_y
    return ((-sd * inv_m, -sd * inv_m, -0.0 * inv_m, -0.0 * inv_m),
            (cd * inv_m, cd * inv_m, inv_m, inv_m),
            ((wx[0] * cd + wy[0] * sd) * inv_iz, (wx[1] * cd + wy[1] * sd) * inv_iz,
             wx[2] * inv_iz, wx[3] * inv_iz),
            (cd * inv_m, sd * inv_m, mp.cg_to_front_axle * sd * inv_iz, 0.0))


@inline_kernel
def _kick(r: float, vx: float, vy: float, f0: float, f1: float, f2: float, f3: float,
          f4: float, tau: float, g: ForceRows, inv_siz: float
          ) -> tuple[float, float, float, float]:
    """Body states over ``tau`` with the forces frozen (:func:`.ekf_transition.kick_state`):
    (r, Vx, Vy) after the kick and the mid-point yaw rate r_m (for the pose); ``inv_siz`` is
    1 / s_Iz of the point."""
    gx, gy, gz, gf = g[0], g[1], g[2], g[3]
    mz = (gz[0] * f0 + gz[1] * f1 + gz[2] * f2 + gz[3] * f3 + gf[2] * f4) * inv_siz
    fxb = gx[0] * f0 + gx[1] * f1 + gx[2] * f2 + gx[3] * f3 + gf[0] * f4
    fyb = gy[0] * f0 + gy[1] * f1 + gy[2] * f2 + gy[3] * f3 + gf[1] * f4
    r_m = r + 0.5 * tau * mz
    vx_new = vx + tau * (vy * r_m + fxb)
    vy_new = vy + tau * (-vx * r_m + fyb)
    return r + tau * mz, vx_new, vy_new, r_m


@inline_kernel
def _sincos_step(c0: float, s0: float, d: float) -> tuple[float, float]:
    """cos and sin of (phi + d) from c0 = cos(phi), s0 = sin(phi) (angle addition; cos d and
    sin d by their Taylor series for |d| <= :data:`TAYLOR_MAX`)."""
    if abs(d) <= TAYLOR_MAX:
        d2 = d * d
        cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0 - d2 * (1.0 / 40320.0))))
        sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0
                                                                      - d2 / 362880.0))))
    else:
        cd = math.cos(d)
        sd = math.sin(d)
    return c0 * cd - s0 * sd, s0 * cd + c0 * sd


@inline_kernel
def _pose_kick(psi: float, px: float, py: float, dpsi: float, vx: float, vy: float,
               vx_new: float, vy_new: float, r_m: float, tau: float, cos0: float,
               sin0: float) -> tuple[float, float, float, float]:
    """The pose over a kick: heading by the mid-point yaw rate r_m, position by the mean
    velocities rotated by the mid-point heading. ``dpsi`` is the heading change since the start
    of the interval, whose heading has cos0, sin0."""
    c, sn = _sincos_step(cos0, sin0, dpsi + 0.5 * tau * r_m)
    vx_m = 0.5 * (vx + vx_new)
    vy_m = 0.5 * (vy + vy_new)
    return (psi + tau * r_m, px + tau * (vx_m * c - vy_m * sn),
            py + tau * (vx_m * sn + vy_m * c), dpsi + tau * r_m)


@inline_kernel
def propagate(st: tuple[float, ...], nsub: int, h: float, tan_d: float, g: ForceRows,
              tcs: TireConstants, pose: bool, mp: ModelParams, tp: TireParams, cos0: float,
              sin0: float, inv_siz: float) -> tuple[float, ...]:
    """One sigma point over the interval: ``nsub`` Strang sub-steps (body h/2, forces h, body
    h/2). ``st`` = (r, Vx, Vy, Fy x4, Fx_front, psi, X, Y) (the pose zeros without the pose
    block); cos0, sin0: cos and sin of its psi; ``tcs`` its tire constants
    (:func:`tire_constants`); ``inv_siz``: 1 / its s_Iz."""
    r, vx, vy, f0, f1, f2, f3, f4, psi, px, py = st
    dpsi = 0.0
    tau = 0.5 * h
    for _ in range(nsub):
        r_new, vx_new, vy_new, r_m = _kick(r, vx, vy, f0, f1, f2, f3, f4, tau, g, inv_siz)
        if pose:
            psi, px, py, dpsi = _pose_kick(psi, px, py, dpsi, vx, vy, vx_new, vy_new, r_m,
                                           tau, cos0, sin0)
        r, vx, vy = r_new, vx_new, vy_new
        f0, e = _relax_tire(0, r, vx, vy, f0, tan_d, tcs, 0.0, mp, tp)
        f1, e = _relax_tire(1, r, vx, vy, f1, tan_d, tcs, e, mp, tp)
        f2, e = _relax_tire(2, r, vx, vy, f2, tan_d, tcs, e, mp, tp)
        f3, e = _relax_tire(3, r, vx, vy, f3, tan_d, tcs, e, mp, tp)
        r_new, vx_new, vy_new, r_m = _kick(r, vx, vy, f0, f1, f2, f3, f4, tau, g, inv_siz)
        if pose:
            psi, px, py, dpsi = _pose_kick(psi, px, py, dpsi, vx, vy, vx_new, vy_new, r_m,
                                           tau, cos0, sin0)
        r, vx, vy = r_new, vx_new, vy_new
    return r, vx, vy, f0, f1, f2, f3, f4, psi, px, py


@inline_kernel
def yaw_inertia_scale(lsiz: float, tp: TireParams) -> float:
    """s_Iz from ln s_Iz (exp, then clip)."""
    return clip(math.exp(lsiz), tp.yaw_inertia_min, tp.yaw_inertia_max)


@kernel
def propagate_points(pts: Array, chol: Array, npts: int, nsub: int, h: float, steer: float,
                     fz: Quad, g: ForceRows, prm: RobustParams) -> None:
    """Every sigma point (rows of ``pts``) over the interval, in place; ``chol`` the factor
    they were drawn with (for their start headings: module docstring)."""
    lay, mp, tp = prm.layout, prm.model, prm.tire
    n, ih, lmu, liz = lay.n, lay.heading, lay.log_mu, lay.log_yaw_inertia
    pose, adapt = lay.pose, lay.adapt
    c_sig = prm.sigma.scale
    tan_d = math.tan(steer)
    gl = load_factors(fz, tp)
    cos_m = math.cos(pts[0, ih]) if pose else 1.0
    sin_m = math.sin(pts[0, ih]) if pose else 0.0
    tcs = tire_constants(0.0, 0.0, 0.0, adapt, gl, fz, h, mp, tp)  # the same for every point
    for ip in range(npts):
        c0, s0 = cos_m, sin_m
        if pose and 0 < ip:
            j = (ip - 1) % n
            if j <= ih:
                dj = chol[ih, j] * c_sig
                cdj, sdj = math.cos(dj), math.sin(dj)
                sgn = 1.0 if ip <= n else -1.0
                c0 = cos_m * cdj - sgn * sin_m * sdj
                s0 = sin_m * cdj + sgn * cos_m * sdj
        if adapt:
            tcs = tire_constants(pts[ip, lmu], pts[ip, lmu + 1], pts[ip, lmu + 2], adapt, gl,
                                 fz, h, mp, tp)
        start = (pts[ip, 0], pts[ip, 1], pts[ip, 2], pts[ip, 3], pts[ip, 4], pts[ip, 5],
                 pts[ip, 6], pts[ip, 7], pts[ip, ih] if pose else 0.0,
                 pts[ip, ih + 1] if pose else 0.0, pts[ip, ih + 2] if pose else 0.0)
        inv_siz = 1.0
        if liz >= 0:
            inv_siz = 1.0 / yaw_inertia_scale(pts[ip, liz], tp)
        end = propagate(start, nsub, h, tan_d, g, tcs, pose, mp, tp, c0, s0, inv_siz)
        for i in range(8):
            pts[ip, i] = end[i]
        if pose:
            pts[ip, ih] = end[8]
            pts[ip, ih + 1] = end[9]
            pts[ip, ih + 2] = end[10]


@kernel
def input_columns(x: Array, chol: Array, nsub: int, h: float, steer: float, fz: Quad,
                  g: ForceRows, prm: RobustParams, work: Array, cols: Array) -> None:
    """The transition's sensitivity to the noise of its inputs at the prior mean ``x``, as the
    rows of ``cols`` (3, n): g_c = (f(x, u + s_c) - f(x, u - s_c)) / 2 for the steer angle at
    +- its noise std, and the loads Fz of a_x and of a_y at +- the accelerometers' noise std
    (``prm.noise.input_std``, ``load_per_accel``), f the mean's propagation over the interval
    (:func:`propagate_points` of one point, whose start heading is its own); ``g`` the force
    rows of ``steer``, ``work`` (2, 1, n) scratch. A row of a zero std is zero. Q_k plus
    sum_c g_c g_c^T is the prediction's covariance with the inputs' noise propagated
    (docs/robust.md, "Inputs' noise")."""
    n = prm.layout.n
    nz = prm.noise
    for c in range(3):
        s = nz.input_std[c]
        if s == 0.0:
            for i in range(n):
                cols[c, i] = 0.0
            continue
        for side in range(2):
            d = s if side == 0 else -s
            pt = work[side]
            for i in range(n):
                pt[0, i] = x[i]
            if c == 0:
                st = steer + d
                propagate_points(pt, chol, 1, nsub, h, st, fz,
                                 force_rows(math.cos(st), math.sin(st), prm.model), prm)
            else:
                dfz = nz.load_per_accel[c - 1]
                fzc = (fz[0] + d * dfz[0], fz[1] + d * dfz[1], fz[2] + d * dfz[2],
                       fz[3] + d * dfz[3])
                propagate_points(pt, chol, 1, nsub, h, steer, fzc, g, prm)
        for i in range(n):
            cols[c, i] = 0.5 * (work[0, 0, i] - work[1, 0, i])


@kernel
def steady_state_forces(x: Array, u: Array, prm: RobustParams) -> None:
    """Each Fy of ``x`` (in place) the steady force of the model's curve at the state, the
    sample's input ``u`` (steer, Fz x4) and the state's parameters
    (the filter's initialisation)."""
    lay, mp, tp = prm.layout, prm.model, prm.tire
    lmu, adapt = lay.log_mu, lay.adapt
    steer = u[0]
    fz = (u[1], u[2], u[3], u[4])
    gl = load_factors(fz, tp)
    if adapt:
        tcs = tire_constants(x[lmu], x[lmu + 1], x[lmu + 2], adapt, gl, fz, 0.0, mp, tp)
    else:
        tcs = tire_constants(0.0, 0.0, 0.0, adapt, gl, fz, 0.0, mp, tp)
    for i in range(4):
        vx_w = x[1] - mp.wheel_y[i] * x[0]
        vy_w = x[2] + mp.wheel_x[i] * x[0]
        gd = vx_w if vx_w > mp.speed_guard else mp.speed_guard
        alpha = (1.0 if mp.steered[i] else 0.0) * steer - math.atan(vy_w / gd)
        x[3 + i] = steady_force(math.tan(alpha), tcs[0][i], tcs[1][i], tp)
