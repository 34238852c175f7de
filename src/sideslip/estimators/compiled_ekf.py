"""The paper's EKF as one compiled loop (numba): the whole of ``PaperEKF.run`` without Python.

The numpy :class:`~sideslip.estimators.paper_ekf.PaperEKF` is the readable reference: every
sample goes through ``step`` and a few dozen numpy calls on 8 x 8 arrays, and nearly all of its
~400 us per sample is interpreter and call overhead (an 8-state, 4-output EKF step is a few
thousand flops). This module runs the same algorithm -- the same sub-stepped Strang transition and
its exact Jacobian, Q, the output mask, the innovation gate, the Joseph-form update, parking,
restarts, re-acquisition and reason codes -- as a single ``numba.njit(cache=True)`` function over
plain float64 arrays, writing the caller's preallocated output arrays; nothing is allocated per
sample (the work arrays are allocated once per run). ``tests/test_compiled_ekf.py`` checks that
both give the same estimates to 1e-9 relative.

Where the compiled loop does the same maths differently (round-off level only):

* tan(alpha) of each wheel is (tan(delta) - q) / (1 + tan(delta) q) (front) or -q (rear) with
  q = vy_w / vx_w, the tangent of alpha = delta - atan(q) (Eq 3) without evaluating atan and tan:
  per sub-step the only transcendental left is the relaxation factor exp(-|Vx| h / sigma);
  cos/sin of the steer angle are computed once per sample;
* A is never formed: P^- = A P A^T is built by applying each factor of the splitting to the
  rows and columns of P it changes. A body kick B(h/2) is J = I + E with E non-zero in the rows
  r, Vx, Vy only: J P J^T = P + W + W^T + W E^T with W = E P (3 x 8). The force relaxation F(h)
  changes only the rows Fy_i, each of which depends on r, Vx, Vy and its own Fy_i (Fx_front, a
  random walk, is never changed: the last row of A is the unit row);
* P is kept exactly symmetric throughout: the kicks, the relaxation and the update compute the
  upper triangle only and mirror it, so the reference's symmetrisations (P + P^T) / 2 (which
  differ from this only at round-off) are not needed, and the NaN/inf check reads the upper
  triangle;
* H has two unit rows (r, Vx) and two rows over the five forces (ax, ay), used as such in
  H P and S = H P H^T + R (its upper triangle); the Joseph form
  P = (I - K H) P^- (I - K H)^T + K R K^T = M + N K^T with M = P^- - K (H P^-) and
  N = K R - M H^T, where N is evaluated as K S - (H P^-)^T (the same matrix for any K,
  S = H P^- H^T + R), so that neither M nor N is stored and only the upper triangle of P is
  computed;
* S is factored as L D L^T (the reference uses LU): no square roots and one division per pivot;
  a non-positive pivot resets the filter, as the reference does on a singular S;
* LLVM may fuse multiply-adds (``_FASTMATH``), nothing else, so the NaN/inf checks keep their
  meaning.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError

if TYPE_CHECKING:
    from sideslip.estimators.paper_ekf import PaperEKF, RunArrays

#: LLVM may fuse a * b + c into one FMA (round-off only). No other fast-math licence: "arcp" and
#: "reassoc" bought nothing measurable here, "nnan"/"ninf" would void the NaN/inf checks, and
#: "nsz" with "reassoc" lets LLVM fold (a + b) - (a + b) to 0, which is how numba implements
#: math.isfinite.
_FASTMATH = {"contract"}


def njit(func):  # type: ignore[no-untyped-def]
    """``numba.njit(cache=True, error_model="numpy")``: float division by zero gives inf/nan
    (checked for explicitly) instead of a Python exception, so the loop has no per-division
    branch."""
    return numba.njit(cache=True, error_model="numpy", fastmath=_FASTMATH)(func)


def njit_nogil(func):  # type: ignore[no-untyped-def]
    """:func:`njit` that releases the GIL while it runs, so that two loops can run on two
    threads at once (the robust bank's two filters)."""
    return numba.njit(cache=True, error_model="numpy", fastmath=_FASTMATH, nogil=True)(func)


def _inline(func):  # type: ignore[no-untyped-def]
    """A helper of the loop, inlined into it at compile time (no call, no reference counting
    of its array arguments)."""
    return numba.njit(cache=True, error_model="numpy", fastmath=_FASTMATH,
                      inline="always")(func)


#: The largest finite float64.
_FLOAT_MAX = float(np.finfo(np.float64).max)

# Reason codes (sideslip.estimators.paper_ekf.Reason; checked by the tests).
_OK, _LOW_SPEED, _SETTLING, _RESET, _GAP, _OUTLIER, _DROPOUT = 0, 1, 2, 3, 4, 5, 6

# The off-diagonal entries of P stored per sample (sideslip.estimators.state.CROSS_PAIRS; checked
# by the tests): P[Vx, Vy], P[Fy_fl, Fy_fr], P[Fy_rl, Fy_rr].
_CROSS_I = (1, 3, 5)
_CROSS_J = (2, 4, 6)

# Layout of the scalar parameter vector.
P_MASS, P_IZ, P_A, P_B, P_L, P_C_REAR_AXLE, P_MU, P_SIGMA, P_GUARD = 0, 1, 2, 3, 4, 5, 6, 7, 8
P_MIN_SPEED, P_HYST, P_SETTLE, P_GATE, P_MAX_OUTLIER, P_MAX_BLIND = 9, 10, 11, 12, 13, 14
P_H_MAX, P_Q_LOAD, P_Q_LOAD_GAP, P_INV_MASS, P_INV_IZ = 15, 16, 17, 18, 19
N_PARAMS = 20

# Layout of the carry between pieces of a log: the filter after the last sample of a piece.
C_X, C_P = 0, 8                         # x (8), P row-major (64)
C_ACTIVE, C_AGE, C_BLIND, C_REACQUIRE = 72, 73, 74, 75
C_OUTLIER = 76                          # outlier_time (4)
C_T = 80                                # time of that sample; NaN: nothing carried
N_CARRY = 81


def pack_parameters(ekf: PaperEKF) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The scalar parameters (``P_*`` layout) and the per-wheel/per-state vectors of ``ekf``.

    Returns
    -------
    scalars : ndarray, shape (N_PARAMS,)
    vectors : ndarray, shape (8, 8)
        Rows: wheel_x, wheel_y, steered, C_alpha (first 4 columns), q_const (8), diag R (4),
        diag P0 (8), unused.
    """
    model, cfg, veh = ekf.model, ekf.config, ekf.vehicle
    r, p0 = ekf.measurement_cov, ekf.initial_cov
    if np.count_nonzero(r - np.diag(np.diag(r))) or np.count_nonzero(p0 - np.diag(np.diag(p0))):
        raise SideslipError("the compiled EKF needs a diagonal R and P0")  # pragma: no cover
    q_const, q_load = ekf.process_noise_intensity
    s = np.zeros(N_PARAMS)
    s[P_MASS] = model.mass
    s[P_IZ] = model.yaw_inertia
    s[P_A] = model.cg_to_front_axle
    s[P_B] = veh.body.cg_to_rear_axle
    s[P_L] = veh.wheelbase
    s[P_C_REAR_AXLE] = 2.0 * veh.tires.cornering_stiffness_rear
    s[P_MU] = model.friction
    s[P_SIGMA] = model.relaxation_length
    s[P_GUARD] = model.speed_guard
    s[P_MIN_SPEED] = cfg.min_speed
    s[P_HYST] = cfg.speed_hysteresis
    s[P_SETTLE] = cfg.settle_time
    s[P_GATE] = cfg.gate_sigma
    s[P_MAX_OUTLIER] = cfg.max_outlier_time
    s[P_MAX_BLIND] = cfg.max_blind_time
    s[P_H_MAX] = min(cfg.max_substep, cfg.substep_stability / model.omega_max)
    s[P_Q_LOAD] = q_load
    s[P_Q_LOAD_GAP] = (cfg.gap_force_noise * model.friction) ** 2
    s[P_INV_MASS] = 1.0 / model.mass
    s[P_INV_IZ] = 1.0 / model.yaw_inertia
    v = np.zeros((8, 8))
    v[0, :4] = model.wheel_x
    v[1, :4] = model.wheel_y
    v[2, :4] = model.steered
    v[3, :4] = model.cornering_stiffness
    v[4] = q_const
    v[5, :4] = np.diag(r)
    v[6] = np.diag(p0)
    return s, v


def new_carry() -> NDArray[np.float64]:
    """An empty carry (``C_*`` layout) for :func:`run_compiled`: the next run starts afresh."""
    carry = np.zeros(N_CARRY)
    carry[C_T] = np.nan
    return carry


def run_compiled(ekf: PaperEKF, t: NDArray[np.float64], u: NDArray[np.float64],
                 z: NDArray[np.float64], avail: NDArray[np.bool_], out: RunArrays,
                 carry: NDArray[np.float64] | None = None) -> None:
    """Run the compiled loop over one recording or one piece of it, writing ``out``.

    Same arguments as ``PaperEKF._run_numpy``: time (n,), inputs (n, 5), measurements (n, 4),
    availability mask (n, 4), and the :class:`RunArrays` to fill.

    ``carry`` (from :func:`new_carry`, updated in place) makes a long log run piece by piece:
    when it holds the filter after an earlier piece (``carry[C_T]`` is that piece's last time),
    this piece's first sample is an ordinary step from it, so pieces run one after the other
    give exactly the numbers of one run over the whole log.
    """
    scalars, vectors = pack_parameters(ekf)
    full = out.covariance.shape[0] == t.size
    if carry is None:
        carry = new_carry()
    elif carry.shape != (N_CARRY,) or carry.dtype != np.float64:
        raise SideslipError(f"carry must be a float64 array of shape ({N_CARRY},)")
    # writable, C-contiguous copies: one compiled signature whatever the caller passes
    # (a Recording's arrays are read-only, a different numba type)
    def own(a: NDArray[Any], dtype: type) -> NDArray[Any]:
        return np.require(a, dtype=dtype, requirements=["C", "W"])

    _run(own(t, np.float64), own(u, np.float64), own(z, np.float64), own(avail, np.bool_),
         scalars, vectors, full, carry, out.x, out.std, out.cross, out.innovation, out.nis,
         out.valid, out.reason, out.active, out.used, out.rejected, out.covariance,
         out.innovation_cov)


# --- pieces of one step (all in place on work arrays) ------------------------------------------

@_inline
def _force_matrix(cd: float, sd: float, s: NDArray[np.float64], v: NDArray[np.float64],
                  g: NDArray[np.float64]) -> None:
    """G (3, 5) with rows scaled to accelerations: [Fx_body/m, Fy_body/m, Mz/Iz] =
    G @ [Fy_fl, Fy_fr, Fy_rl, Fy_rr, Fx_front] (paper_model.force_matrix over m, m, Iz)."""
    inv_m, inv_iz = s[P_INV_MASS], s[P_INV_IZ]
    for i in range(4):
        c = cd if v[2, i] > 0.5 else 1.0
        sn = sd if v[2, i] > 0.5 else 0.0
        g[0, i] = -sn * inv_m
        g[1, i] = c * inv_m
        g[2, i] = (v[0, i] * c + v[1, i] * sn) * inv_iz
    g[0, 4] = cd * inv_m
    g[1, 4] = sd * inv_m
    g[2, 4] = s[P_A] * sd * inv_iz


@_inline
def _dugoff(t: float, fz: float, c: float, mu: float) -> tuple[float, float]:
    """Pure lateral Dugoff force and dFy/d tan(alpha) for t = tan(alpha) (physics.dugoff)."""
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


@_inline
def _slip_tan(x: NDArray[np.float64], tan_steer: float, s: NDArray[np.float64],
              v: NDArray[np.float64], tan_a: NDArray[np.float64],
              dalpha: NDArray[np.float64]) -> None:
    """tan(alpha_i) (Eq 3, guarded) and d alpha_i / d(r, Vx, Vy) (4, 3), as paper_model._slip."""
    r, vx, vy = x[0], x[1], x[2]
    guard = s[P_GUARD]
    for i in range(4):
        vx_w = vx - v[1, i] * r
        vy_w = vy + v[0, i] * r
        moving = vx_w > guard
        ginv = 1.0 / (vx_w if moving else guard)
        q = vy_w * ginv
        dq_scale = -1.0 / (1.0 + q * q)
        dq_dvx = -q * ginv if moving else 0.0
        dalpha[i, 0] = dq_scale * (v[0, i] * ginv - dq_dvx * v[1, i])
        dalpha[i, 1] = dq_scale * dq_dvx
        dalpha[i, 2] = dq_scale * ginv
        if v[2, i] > 0.5:
            tan_a[i] = (tan_steer - q) / (1.0 + tan_steer * q)
        else:
            tan_a[i] = -q


@_inline
def _kick(x: NDArray[np.float64], tau: float, g: NDArray[np.float64], p: NDArray[np.float64],
          w: NDArray[np.float64], e: NDArray[np.float64]) -> None:
    """Body states over ``tau`` with the forces frozen (in place) and P <- J P J^T (g: the
    scaled force matrix of :func:`_force_matrix`; P symmetric, both triangles kept).

    J = I + E with E non-zero in the rows r, Vx, Vy only (paper_model._body_kick), so
    J P J^T = P + W + W^T + W E^T with W = E P (3 x 8): only rows and columns r, Vx, Vy change,
    and W E^T is needed on its upper triangle only. ``e`` receives E's force columns
    (``e[:, 3:]``); its body columns, five non-zeros, are scalars here.
    """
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
    e10, e12 = tau * vy, tau * r_m
    e20, e21 = -tau * vx, -tau * r_m
    x[0] = r + tau * mz
    x[1] = vx + tau * (vy * r_m + fxb)
    x[2] = vy + tau * (-vx * r_m + fyb)
    # W[a, j] = E[a] . P[j] (P symmetric: rows are read, contiguous)
    for j in range(8):
        w0 = 0.0
        w1 = e10 * p[j, 0] + e12 * p[j, 2]
        w2 = e20 * p[j, 0] + e21 * p[j, 1]
        for k in range(3, 8):
            pjk = p[j, k]
            w0 += e[0, k] * pjk
            w1 += e[1, k] * pjk
            w2 += e[2, k] * pjk
        w[0, j] = w0
        w[1, j] = w1
        w[2, j] = w2
    # the 3 x 3 block: P + W + W^T + W E^T
    for a in range(3):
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
    # rows r, Vx, Vy x the force columns: P + W (W^T and W E^T vanish there)
    for a in range(3):
        for j in range(3, 8):
            new = p[a, j] + w[a, j]
            p[a, j] = new
            p[j, a] = new


@_inline
def _relax(x: NDArray[np.float64], tan_steer: float, u: NDArray[np.float64], h: float,
           s: NDArray[np.float64], v: NDArray[np.float64], p: NDArray[np.float64],
           cf: NDArray[np.float64], pa: NDArray[np.float64], tan_a: NDArray[np.float64],
           dalpha: NDArray[np.float64]) -> None:
    """Tire forces over ``h``, exact solution of Eq 10 with the body frozen (in place), and
    P <- J P J^T: J changes the rows Fy_i only, each by e Fy_i + c_i . (r, Vx, Vy)
    (paper_model._force_relax). Loads are u[1:5]. P symmetric, both triangles kept.

    With V = J P (rows Fy_i change) the new P is V J^T; V's block Fy x (r, Vx, Vy) is the new
    P's block (r, Vx, Vy) x Fy transposed (``pa``), so the Fy x Fy block is e V + V[:, :3] c^T
    on its upper triangle, and the column Fx_front is V's.
    """
    _slip_tan(x, tan_steer, s, v, tan_a, dalpha)
    k = h / s[P_SIGMA]
    vx = x[1]
    e = math.exp(-abs(vx) * k)
    dk = -math.copysign(k, vx) * e
    for i in range(4):
        t = tan_a[i]
        fss, dfdt = _dugoff(t, u[1 + i], v[3, i], s[P_MU])
        dfss = dfdt * (1.0 + t * t)
        gap = x[3 + i] - fss
        x[3 + i] = fss + gap * e
        cf[i, 0] = (1.0 - e) * dfss * dalpha[i, 0]
        cf[i, 1] = (1.0 - e) * dfss * dalpha[i, 1] + gap * dk
        cf[i, 2] = (1.0 - e) * dfss * dalpha[i, 2]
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


@_inline
def _finite(nis: float, x: NDArray[np.float64], p: NDArray[np.float64]) -> bool:
    """Whether nis, x and P are all finite. P is exactly symmetric, so its upper triangle
    suffices; one sum per row (independent chains, not one long one) carries any NaN/inf
    (entries are far below overflow)."""
    chk = nis
    for i in range(8):
        row = x[i]
        for j in range(i, 8):
            row += p[i, j]
        chk += row
    # a comparison, false for NaN and +-inf (not v - v, which fast-math may simplify)
    return abs(chk) <= _FLOAT_MAX


@_inline
def _ldl(a: NDArray[np.float64], dinv: NDArray[np.float64]) -> bool:
    """S = L D L^T of the symmetric 4 x 4 ``a`` in place: unit lower L below the diagonal,
    L_ij D_j above it (at [j, i]); 1 / D into ``dinv``. False on a non-positive (or NaN) pivot,
    which is then taken as 1. No square roots and one division per pivot: the factorisation
    is on the critical path of the update."""
    ok = True
    for i in range(4):
        for j in range(i):
            t = a[i, j]
            for kk in range(j):
                t -= a[i, kk] * a[kk, j]
            a[j, i] = t
            a[i, j] = t * dinv[j]
        d = a[i, i]
        for kk in range(i):
            d -= a[i, kk] * a[kk, i]
        if not d > 0.0:
            ok = False
            d = 1.0
        dinv[i] = 1.0 / d
    return ok


@_inline
def _ldl_solve(lo: tuple[float, float, float, float, float, float],
               di: tuple[float, float, float, float], b0: float, b1: float, b2: float,
               b3: float) -> tuple[float, float, float, float]:
    """S^-1 b for S = L D L^T (:func:`_ldl`): ``lo`` = L's (1,0), (2,0), (2,1), (3,0), (3,1),
    (3,2), ``di`` = 1 / D. L y = b, then L^T x = D^-1 y, all in registers."""
    l10, l20, l21, l30, l31, l32 = lo
    y1 = b1 - l10 * b0
    y2 = b2 - (l20 * b0 + l21 * y1)
    y3 = b3 - (l30 * b0 + (l31 * y1 + l32 * y2))
    x3 = y3 * di[3]
    x2 = y2 * di[2] - l32 * x3
    x1 = y1 * di[1] - (l21 * x2 + l31 * x3)
    x0 = b0 * di[0] - (l10 * x1 + (l20 * x2 + l30 * x3))
    return x0, x1, x2, x3


@njit
def _initial(u: NDArray[np.float64], zf: NDArray[np.float64], s: NDArray[np.float64],
             v: NDArray[np.float64], x: NDArray[np.float64], p: NDArray[np.float64],
             tan_a: NDArray[np.float64], dalpha: NDArray[np.float64]) -> bool:
    """PaperEKF.initial_state into x, P; returns whether the filter runs (else parked)."""
    if not zf[1] >= s[P_MIN_SPEED]:
        _parked(u, zf, s, v, x, p)
        return False
    m = s[P_MASS]
    r, vx = zf[0], zf[1]
    vy = r * (s[P_B] - m * s[P_A] * vx ** 2 / (s[P_L] * s[P_C_REAR_AXLE]))
    x[0] = r
    x[1] = vx
    x[2] = vy
    _slip_tan(x, math.tan(u[0]), s, v, tan_a, dalpha)
    for i in range(4):
        x[3 + i] = _dugoff(tan_a[i], u[1 + i], v[3, i], s[P_MU])[0]
    x[7] = m * zf[2]
    _reset_cov(v, p)
    return True


@njit
def _parked(u: NDArray[np.float64], zf: NDArray[np.float64], s: NDArray[np.float64],
            v: NDArray[np.float64], x: NDArray[np.float64], p: NDArray[np.float64]) -> None:
    """PaperEKF._parked into x, P."""
    x[0] = zf[0]
    x[1] = zf[1]
    x[2] = zf[1] * s[P_B] * math.tan(u[0]) / s[P_L]
    for i in range(4):
        x[3 + i] = 0.0
    x[7] = s[P_MASS] * zf[2]
    _reset_cov(v, p)


@njit
def _reset_cov(v: NDArray[np.float64], p: NDArray[np.float64]) -> None:
    for i in range(8):
        for j in range(8):
            p[i, j] = 0.0
        p[i, i] = v[6, i]


@_inline
def _fresh_timers(otime: NDArray[np.float64]) -> tuple[float, float, float]:
    """A (re)started or parked filter's timers: the outlier runs (``otime``, in place) and
    (age, blind, reacquire), all 0."""
    for i in range(4):
        otime[i] = 0.0
    return 0.0, 0.0, 0.0


def _store_results(k: int, x: NDArray[np.float64], p: NDArray[np.float64], active: bool,
                   full: bool, o_x: NDArray[np.float64], o_std: NDArray[np.float64],
                   o_cov: NDArray[np.float64], o_active: NDArray[np.bool_],
                   o_p: NDArray[np.float64]) -> None:
    """Sample k's state, standard deviations, the cross covariances (``_CROSS_I``,
    ``_CROSS_J``), mode (and P when ``full``)."""
    for i in range(8):
        o_x[k, i] = x[i]
        d = p[i, i]
        o_std[k, i] = math.sqrt(d) if d > 0.0 else 0.0
    for c in range(3):  # state.CROSS_PAIRS
        o_cov[k, c] = p[_CROSS_I[c], _CROSS_J[c]]
    o_active[k] = active
    if full:
        for i in range(8):
            for j in range(8):
                o_p[k, i, j] = p[i, j]


# Inlined on the filtering path (a call there cost ~5 % of the loop), a call on the rare
# paths (parking, resets), whose inlined copies would only bloat the loop.
_store_hot = _inline(_store_results)
_store = njit(_store_results)


@njit
def _no_update(k: int, reason: int, full: bool, v: NDArray[np.float64],
               o_innov: NDArray[np.float64], o_nis: NDArray[np.float64],
               o_valid: NDArray[np.bool_], o_reason: NDArray[np.int8],
               o_used: NDArray[np.bool_], o_rej: NDArray[np.bool_],
               o_s: NDArray[np.float64]) -> None:
    for i in range(4):
        o_innov[k, i] = 0.0
        o_used[k, i] = False
        o_rej[k, i] = False
    o_nis[k] = 0.0
    o_valid[k] = False
    o_reason[k] = reason
    if full:
        for i in range(4):
            for j in range(4):
                o_s[k, i, j] = 0.0
            o_s[k, i, i] = v[5, i]


# --- the loop ------------------------------------------------------------------------------------

@njit
def _run(t: NDArray[np.float64], u_all: NDArray[np.float64], z_all: NDArray[np.float64],
         avail: NDArray[np.bool_], s: NDArray[np.float64], v: NDArray[np.float64], full: bool,
         carry: NDArray[np.float64], o_x: NDArray[np.float64], o_std: NDArray[np.float64],
         o_cov: NDArray[np.float64],
         o_innov: NDArray[np.float64], o_nis: NDArray[np.float64], o_valid: NDArray[np.bool_],
         o_reason: NDArray[np.int8], o_active: NDArray[np.bool_], o_used: NDArray[np.bool_],
         o_rej: NDArray[np.bool_], o_p: NDArray[np.float64],
         o_s: NDArray[np.float64]) -> None:  # pragma: no cover - compiled
    n = t.shape[0]
    m = s[P_MASS]
    min_speed, restart_speed = s[P_MIN_SPEED], s[P_MIN_SPEED] + s[P_HYST]
    settle, gate = s[P_SETTLE], s[P_GATE]
    # work arrays, allocated once
    x = np.zeros(8)
    p = np.zeros((8, 8))
    e_kick = np.zeros((3, 8))  # E of _kick (its force columns)
    w = np.zeros((3, 8))
    cf = np.zeros((4, 3))
    pa = np.zeros((3, 4))
    g = np.zeros((3, 5))
    tan_a = np.zeros(4)
    dalpha = np.zeros((4, 3))
    zf = np.zeros(4)
    y = np.zeros(4)
    hp = np.zeros((4, 8))
    s_full = np.zeros((4, 4))
    nu = np.zeros(4)
    ldl = np.zeros((4, 4))
    dinv = np.zeros(4)
    kg = np.zeros((8, 4))
    otime = np.zeros(4)
    used = np.zeros(4, dtype=np.bool_)
    rej = np.zeros(4, dtype=np.bool_)

    resume = not math.isnan(carry[C_T])
    t_prev = carry[C_T]
    if resume:
        # the filter after the previous piece; its first sample is an ordinary step
        for i in range(8):
            x[i] = carry[C_X + i]
            for j in range(8):
                p[i, j] = carry[C_P + 8 * i + j]
        active = carry[C_ACTIVE] > 0.5
        age = carry[C_AGE]
        blind = carry[C_BLIND]
        reacquire = carry[C_REACQUIRE]
        for i in range(4):
            otime[i] = carry[C_OUTLIER + i]
        k0 = 0
    else:
        # first sample (PaperEKF.start)
        any0 = False
        for i in range(4):
            zf[i] = z_all[0, i]
            any0 = any0 or avail[0, i]
        if avail[0, 1]:
            active = _initial(u_all[0], zf, s, v, x, p, tan_a, dalpha)
        else:
            _parked(u_all[0], zf, s, v, x, p)
            active = False
        if not any0:
            r0 = _GAP
        else:
            r0 = _SETTLING if active else _LOW_SPEED
        _no_update(0, r0, full, v, o_innov, o_nis, o_valid, o_reason, o_used, o_rej, o_s)
        o_valid[0] = active and settle <= 0.0 and any0
        _store(0, x, p, active, full, o_x, o_std, o_cov, o_active, o_p)
        age = 0.0
        blind = 0.0
        reacquire = 0.0
        k0 = 1
    last_dt = -1.0
    nsub = 1

    for k in range(k0, n):
        dt = t[k] - (t[k - 1] if k > 0 else t_prev)
        u = u_all[k]
        any_av = False
        all_av = True
        for i in range(4):
            any_av = any_av or avail[k, i]
            all_av = all_av and avail[k, i]
        # masked measurements -> the prior's r, Vx, Fx_front/m (only parking/restarts read them)
        zf[0] = z_all[k, 0] if avail[k, 0] else x[0]
        zf[1] = z_all[k, 1] if avail[k, 1] else x[1]
        zf[2] = z_all[k, 2] if avail[k, 2] else x[7] / m
        zf[3] = z_all[k, 3] if avail[k, 3] else 0.0
        reason = -1
        if active:
            if not zf[1] >= min_speed:
                reason = _LOW_SPEED if any_av else _GAP
        elif avail[k, 1] and zf[1] >= restart_speed:
            active = _initial(u, zf, s, v, x, p, tan_a, dalpha)
            reason = _SETTLING
        else:
            reason = _LOW_SPEED if any_av else _GAP
        if reason >= 0:
            if reason != _SETTLING:
                _parked(u, zf, s, v, x, p)
                active = False
            age, blind, reacquire = _fresh_timers(otime)
            _no_update(k, reason, full, v, o_innov, o_nis, o_valid, o_reason, o_used, o_rej,
                       o_s)
            _store(k, x, p, active, full, o_x, o_std, o_cov, o_active, o_p)
            continue

        # --- predict: x, A over dt in nsub Strang sub-steps --------------------------------
        if dt != last_dt:
            nsub = max(1, math.ceil(dt / s[P_H_MAX] - 1e-9))
            last_dt = dt
        h = dt / nsub
        steer = u[0]
        cd, sd = math.cos(steer), math.sin(steer)
        tan_steer = sd / cd
        _force_matrix(cd, sd, s, v, g)
        # P is propagated factor by factor: P- = A P A^T with A = prod(J3 J2 J1), each J
        # applied to the rows/columns it changes, P kept exactly symmetric; then + Q.
        for _ in range(nsub):
            _kick(x, 0.5 * h, g, p, w, e_kick)
            _relax(x, tan_steer, u, h, s, v, p, cf, pa, tan_a, dalpha)
            _kick(x, 0.5 * h, g, p, w, e_kick)
        q_load = s[P_Q_LOAD] if any_av else s[P_Q_LOAD_GAP]
        for i in range(8):
            qi = v[4, i]
            if 3 <= i <= 6:
                fzi = 0.0 if u[i - 2] < 0.0 else u[i - 2]  # NaN stays NaN (np.maximum)
                qi = q_load * fzi * fzi
            p[i, i] += qi * dt

        # --- measurement model, S, gate -----------------------------------------------------
        # H: unit rows r, Vx; rows ax, ay = g[0], g[1] over the forces
        yax = 0.0
        yay = 0.0
        for kk in range(5):
            yax += g[0, kk] * x[3 + kk]
            yay += g[1, kk] * x[3 + kk]
        y[0] = x[0]
        y[1] = x[1]
        y[2] = yax
        y[3] = yay
        for j in range(8):
            hp[0, j] = p[0, j]
            hp[1, j] = p[1, j]
            acc2 = 0.0
            acc3 = 0.0
            for kk in range(5):
                pjk = p[j, 3 + kk]  # = P[3 + kk, j]: rows are contiguous
                acc2 += g[0, kk] * pjk
                acc3 += g[1, kk] * pjk
            hp[2, j] = acc2
            hp[3, j] = acc3
        # S = (H P-) H^T + R on its upper triangle, mirrored; S[i, j] for j < 2 and (by
        # symmetry) for i < 2 is an entry of H P-, the three others are dot products
        for i in range(4):
            for j in range(i, 4):
                if j < 2:
                    sij = hp[i, j]
                elif i < 2:
                    sij = hp[j, i]
                else:
                    sij = 0.0
                    for kk in range(5):
                        sij += hp[i, 3 + kk] * g[j - 2, kk]
                s_full[i, j] = sij
                s_full[j, i] = sij
            s_full[i, i] += v[5, i]
        reacquiring = reacquire > 0.0 and any_av
        n_used = 0
        any_rej = False
        worst = 0.0
        for i in range(4):
            nu[i] = zf[i] - y[i] if avail[k, i] else 0.0
            rej[i] = (gate > 0.0 and not reacquiring and avail[k, i]
                      and abs(nu[i]) > gate * math.sqrt(s_full[i, i]))
            used[i] = avail[k, i] and not rej[i]
            if rej[i]:
                otime[i] += dt
                any_rej = True
            elif used[i]:
                otime[i] = 0.0
            if otime[i] > worst:
                worst = otime[i]
            if used[i]:
                n_used += 1
        failed = worst > s[P_MAX_OUTLIER]

        # --- update (Joseph form on the used rows) -------------------------------------------
        # Unused outputs are handled without gathering: their row of H P and their innovation
        # are zeroed and their row/column of S replaced by the identity, so S^-1 [H P | nu] is
        # zero there, K has a zero column and the update is exactly the one on the used rows.
        nis = 0.0
        if not failed and n_used > 0:
            for i in range(4):
                for j in range(4):
                    ldl[i, j] = s_full[i, j] if (used[i] and used[j]) else 0.0
                if not used[i]:
                    ldl[i, i] = 1.0
            failed = not _ldl(ldl, dinv)
        if not failed and n_used > 0:
            # K^T = S^-1 H P- column by column, and S^-1 nu, with the factors in registers
            lo = (ldl[1, 0], ldl[2, 0], ldl[2, 1], ldl[3, 0], ldl[3, 1], ldl[3, 2])
            di = (dinv[0], dinv[1], dinv[2], dinv[3])
            u0, u1, u2, u3 = used[0], used[1], used[2], used[3]
            for c in range(8):
                k0, k1, k2, k3 = _ldl_solve(lo, di, hp[0, c] if u0 else 0.0,
                                            hp[1, c] if u1 else 0.0, hp[2, c] if u2 else 0.0,
                                            hp[3, c] if u3 else 0.0)
                kg[c, 0] = k0
                kg[c, 1] = k1
                kg[c, 2] = k2
                kg[c, 3] = k3
            b0 = nu[0] if u0 else 0.0
            b1 = nu[1] if u1 else 0.0
            b2 = nu[2] if u2 else 0.0
            b3 = nu[3] if u3 else 0.0
            s0, s1, s2, s3 = _ldl_solve(lo, di, b0, b1, b2, b3)
            for i in range(8):
                x[i] += (kg[i, 0] * nu[0] + kg[i, 1] * nu[1]) + (kg[i, 2] * nu[2]
                                                                 + kg[i, 3] * nu[3])
            nis = (b0 * s0 + b1 * s1) + (b2 * s2 + b3 * s3)
            # Joseph form P = M + N K^T with M = P- - K (H P-) and N = K R - M H^T, which is
            # K S - (H P-)^T (an identity for any K): neither M nor N is stored, and only the
            # upper triangle is computed.
            for i in range(8):
                k0, k1, k2, k3 = kg[i, 0], kg[i, 1], kg[i, 2], kg[i, 3]
                n0, n1, n2, n3 = -hp[0, i], -hp[1, i], -hp[2, i], -hp[3, i]
                for o in range(4):
                    ko = kg[i, o]
                    n0 += ko * s_full[o, 0]
                    n1 += ko * s_full[o, 1]
                    n2 += ko * s_full[o, 2]
                    n3 += ko * s_full[o, 3]
                for j in range(i, 8):
                    mij = p[i, j] - (k0 * hp[0, j] + k1 * hp[1, j] + k2 * hp[2, j]
                                     + k3 * hp[3, j])
                    new = mij + (n0 * kg[j, 0] + n1 * kg[j, 1] + n2 * kg[j, 2] + n3 * kg[j, 3])
                    p[i, j] = new
                    p[j, i] = new
            blind = 0.0
        elif not failed:
            blind += dt
            if blind > s[P_MAX_BLIND]:
                _parked(u, zf, s, v, x, p)
                active = False
                age, blind, reacquire = _fresh_timers(otime)
                _no_update(k, _GAP if not any_av else _OUTLIER, full, v, o_innov, o_nis,
                           o_valid, o_reason, o_used, o_rej, o_s)
                _store(k, x, p, active, full, o_x, o_std, o_cov, o_active, o_p)
                continue
        if not failed:
            failed = not (_finite(nis, x, p) and x[1] > 0.0)
        if failed:
            active = _initial(u, zf, s, v, x, p, tan_a, dalpha)
            age, blind, reacquire = _fresh_timers(otime)
            _no_update(k, _RESET, full, v, o_innov, o_nis, o_valid, o_reason, o_used, o_rej,
                       o_s)
            _store(k, x, p, active, full, o_x, o_std, o_cov, o_active, o_p)
            continue

        age += dt
        if not any_av:
            reacquire = reacquire + dt if reacquire + dt < settle else settle
        else:
            reacquire = reacquire - dt if reacquire - dt > 1e-9 else 0.0
        settled = age >= settle and not reacquiring
        if not any_av:
            reason = _GAP
        elif not settled:
            reason = _SETTLING
        elif any_rej:
            reason = _OUTLIER
        elif not all_av:
            reason = _DROPOUT
        else:
            reason = _OK
        o_reason[k] = reason
        o_valid[k] = settled and any_av
        o_nis[k] = nis
        for i in range(4):
            o_innov[k, i] = nu[i] if used[i] else 0.0
            o_used[k, i] = used[i]
            o_rej[k, i] = rej[i]
        if full:
            for i in range(4):
                for j in range(4):
                    o_s[k, i, j] = s_full[i, j] if (used[i] and used[j]) else 0.0
                if not used[i]:
                    o_s[k, i, i] = v[5, i]
        _store_hot(k, x, p, True, full, o_x, o_std, o_cov, o_active, o_p)

    # the filter after the last sample, for the next piece
    if n > 0:
        for i in range(8):
            carry[C_X + i] = x[i]
            for j in range(8):
                carry[C_P + 8 * i + j] = p[i, j]
        carry[C_ACTIVE] = 1.0 if active else 0.0
        carry[C_AGE] = age
        carry[C_BLIND] = blind
        carry[C_REACQUIRE] = reacquire
        for i in range(4):
            carry[C_OUTLIER + i] = otime[i]
        carry[C_T] = t[n - 1]
