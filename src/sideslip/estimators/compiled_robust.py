"""The robust unscented filter as one compiled loop (numba): ``RobustFilter.run`` without Python.

:class:`~sideslip.estimators.robust_filter.RobustFilter` is the readable reference: every sample
goes through ``step`` and ~100 numpy calls on 14 x 14 and 29 x 14 arrays, and nearly all of its
~900 us per sample is interpreter and call overhead (the transition and the moments of 29 points of
14 states and a 7-row update are some 30 k flops and 350 calls of atan, sin and exp). This module
runs the same algorithm for every configuration the class supports (the plain UKF and the robust
estimator; with or without the pose block and the parameter block, of three parameters or four
with the yaw-inertia scale; per-tire or per-axle
load-dependent stiffness; Dugoff or Magic-Formula curve) as a single ``numba.njit(cache=True)``
function over plain float64 arrays: parking at low speed with hysteresis, settling, resets on a
non-finite result or a failed factorisation, the sigma points with the same weights and the same
safe-Cholesky fallbacks, the sub-stepped transition of every point, the weighted moments, Q with
the excitation gate of the parameter random walks, the vehicle measurement (linear H for the
sample's steer; only the outputs available and inside the innovation gate, with the gaps'
re-acquisition and restart) and the asynchronous pose fixes (heading innovation wrapped), the
update with
frozen (Schmidt) gain rows in Joseph form, the projection of the parameters onto their range, the
NIS window with its alarm and covariance inflation, reason codes and excitation flags. It writes
the caller's preallocated per-sample arrays, the ones ``RobustFilter.run`` collects, so that
``RobustFilter._estimates`` builds the same :class:`~sideslip.estimates.Estimates` from either;
nothing is allocated per sample (the work arrays are allocated once per run).
``tests/test_compiled_robust.py`` checks that both give the same estimates to 1e-9 relative.

Where the compiled loop does the same maths differently (round-off level only):

* tan(alpha) of each wheel is (tan(delta) - q) / (1 + tan(delta) q) (front) or -q (rear) with
  q = vy_w / vx_w, the tangent of alpha = delta - atan(q) without evaluating atan and tan (as
  :mod:`.compiled_ekf`); cos, sin and tan of the steer angle and the load factor g(Fz) of each
  tire are computed once per sample, each sigma point's tire constants (C_i, mu, D_i = mu Fz_i,
  B_i = C_i / (C D_i), h / sigma_i) once per sample, not once per sub-step;
* divisions by m, Iz and by C D_i are multiplications by their reciprocals;
* the heading of the pose block enters the two body kicks of a sub-step through cos and sin of
  the point's heading at the start of the interval and of the kicks' small increments (angle
  addition; the increments' cos and sin by their Taylor series, exact to round-off for their
  size, with a fall-back to cos and sin for large ones), not through cos and sin of every
  kick's mid-point heading; the points' start headings, the mean's +- c L[psi, j], get theirs
  from the mean's by angle addition too (one cos/sin pair per column of L at or left of the
  heading's; the columns right of it leave the heading at the mean's);
* P is kept exactly symmetric: the moments and the Joseph update are computed on full rows
  (vectorised) and their upper triangle mirrored, Q, the gathered H P^- H^T and the inflation
  on the upper triangle, so the reference's symmetrisations (which differ from this only at
  round-off) are not needed;
* the Cholesky factor is hand-written (the reference uses LAPACK); it fails, and the jitters
  and the eigenvalue clip of :func:`.ukf.safe_cholesky` follow, on the same test (a pivot that
  is not positive);
* H is used as what it is, two unit rows (r, Vx), two rows over the five force states (ax, ay)
  and up to three unit rows of the pose: H P^- and S = H P^- H^T + R are gathered, never
  multiplied; S is solved by LU with partial pivoting (as LAPACK's gesv: a reset only on an
  exactly singular S); the Joseph form P = (I - K H) P^- (I - K H)^T + K R K^T is evaluated as
  M + N K^T with M = P^- - K (H P^-) and N = K S - (H P^-)^T (an identity for any K, also with
  the frozen rows of K zeroed);
* the log-likelihood of an update (for the two-filter bank, :mod:`.model_bank`) takes ln det S
  from the LU pivots of that solve (numpy's ``slogdet``: LAPACK's LU of S);
* the NIS window's sum is an 8-way (pairwise) sum like numpy's; the chi-square bounds of every
  possible summed dof are tabulated once per run with the reference's own function;
* LLVM may fuse multiply-adds (``_FASTMATH``), nothing else, so the NaN/inf checks keep their
  meaning.

Exact shortcuts (the same numbers, less work): the relaxation factor exp(-|Vx| h / sigma_i) of
a tire is reused for the next one when both have the same h / sigma_i (a constant relaxation
length, or both tires of an axle with ``stiffness_split = "axle"``); without the parameter
block every sigma point has the same tire constants, computed once per sample; the summed dof
of the NIS window (integers) is a running sum.

The configuration enters as flat arrays (:func:`pack_parameters`) and, inside the loop, as
:class:`_Model`, a named tuple of scalars: arrays passed to the helpers of the per-point loop
cost two atomic reference-count operations each per call, measured at a quarter of the run time.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.estimators.compiled_ekf import _inline, njit, njit_nogil
from sideslip.estimators.model_bank import LN_2PI

if TYPE_CHECKING:
    from sideslip.estimators.gnss import PoseTrack
    from sideslip.estimators.robust_filter import RobustFilter

Array = NDArray[np.float64]

#: The largest finite float64.
_FLOAT_MAX = float(np.finfo(np.float64).max)

#: Largest kick increment of the heading [rad] for which cos and sin of the increment are
#: taken from their Taylor series (to the 8th/9th power: the first omitted term is below
#: 1e-22 of the value here, i.e. exact to round-off); larger ones call cos and sin.
_TAYLOR_MAX = 0.05

# Reason codes (sideslip.estimators.robust_filter.RobustReason; checked by the tests).
_OK, _LOW_SPEED, _SETTLING, _RESET, _GAP, _OUTLIER, _DROPOUT, _NIS_ALARM = (
    0, 1, 2, 3, 4, 5, 6, 10)

# --- layout of the integer configuration vector ----------------------------------------------
I_N, I_POSE, I_ADAPT, I_HEAD, I_PX, I_PY, I_LMU, I_LKF, I_LKR = 0, 1, 2, 3, 4, 5, 6, 7, 8
I_MAGIC, I_LOAD, I_AXLE, I_FOLLOW, I_MONITOR, I_WINDOW, I_YAW_GATE, I_FRIC_STEADY = (
    9, 10, 11, 12, 13, 14, 15, 16)
I_LATERAL = 17
I_LIZ = 18  # ln s_Iz (the last of the parameter block), -1 when it is not a state
N_INTS = 19

# --- layout of the scalar parameter vector ---------------------------------------------------
(P_MASS, P_IZ, P_A, P_B, P_L, P_C_REAR_AXLE, P_MU, P_SIGMA, P_GUARD, P_INV_MASS,
 P_INV_IZ) = range(11)
P_MIN_SPEED, P_HYST, P_SETTLE, P_H_MAX = 11, 12, 13, 14
P_Q_LOAD, P_LATERAL, P_Q_HEAD, P_Q_POS, P_Q_STIFF, P_Q_FRIC = 15, 16, 17, 18, 19, 20
P_MIN_LAT, P_AD_MIN_SPEED, P_MIN_UTIL, P_MAX_STIFF_UTIL, P_MAX_YAW = 21, 22, 23, 24, 25
P_EXPONENT, P_PACEJKA, P_PACEJKA_NORM, P_SHAPE, P_CURVATURE = 26, 27, 28, 29, 30
P_SCALE_MIN, P_SCALE_MAX, P_MU_MIN, P_MU_MAX = 31, 32, 33, 34
P_W_SCALE, P_WM0, P_WM1, P_WC0, P_WC1 = 35, 36, 37, 38, 39
P_INFLATION_MAX, P_PRIOR_STIFF, P_PRIOR_FRIC, P_STALE_AGE = 40, 41, 42, 43
P_Q_IZ, P_PRIOR_IZ, P_MIN_YAW, P_IZ_MIN, P_IZ_MAX = 44, 45, 46, 47, 48
P_GATE, P_MAX_OUTLIER, P_MAX_BLIND = 49, 50, 51
N_PARAMS = 52

# --- rows of the vector parameters (columns: wheels, states or the three parameters) ---------
V_WX, V_WY, V_STEERED, V_C0, V_FZ0, V_Q, V_R, V_P0, V_POSE_R, V_POSE_P0 = range(10)
V_LO, V_HI = 10, 11  # bounds of [ln mu, ln k_f, ln k_r(, ln s_Iz)]
N_VECTORS = 12

# --- layout of the carry between pieces of a log ---------------------------------------------
C_T, C_ACTIVE, C_AGE, C_POS, C_COUNT, C_BLIND, C_REACQ = 0, 1, 2, 3, 4, 5, 6
C_OUTLIER = 7  # the gates' memory (9): the rejection times of the four outputs, of the heading
#                and of the position fixes, and the last fresh fixes' innovations
C_X = 16  # then x (n), P row-major (n * n), the window's NIS (w) and dof (w)


def carry_size(n: int, window: int) -> int:
    """Length of the carry of a filter with ``n`` states and a NIS window of ``window``."""
    return C_X + n + n * n + 2 * window


def new_carry(n: int, window: int) -> Array:
    """An empty carry for :func:`run_compiled`: the next run starts afresh (``carry[C_T]`` NaN)."""
    carry = np.zeros(carry_size(n, window))
    carry[C_T] = np.nan
    return carry


def pack_parameters(f: RobustFilter) -> tuple[NDArray[np.int64], Array, Array, Array]:
    """The configuration of ``f`` flattened for the compiled loop.

    Returns
    -------
    ints : ndarray of int64, shape (N_INTS,)
        Layout indices and switches (``I_*``).
    scalars : ndarray, shape (N_PARAMS,)
        ``P_*`` layout, SI units.
    vectors : ndarray, shape (N_VECTORS, max(n, 8))
        ``V_*`` rows.
    bounds : ndarray, shape (7 w + 1,)
        Chi-square bound of the windowed NIS for every summed dof 0 .. 7 w (w the window).
    """
    cfg, model, lay = f.config, f.model, f.layout
    veh, opt, ad, base = f.vehicle, model.options, f.adaptation, cfg.base
    r, p0 = f._r, f._p0
    if np.count_nonzero(r - np.diag(np.diag(r))) or np.count_nonzero(p0 - np.diag(np.diag(p0))):
        raise SideslipError("the compiled filter needs a diagonal R and P0")  # pragma: no cover
    w = f._window
    ints = np.zeros(N_INTS, dtype=np.int64)
    ints[I_N] = lay.n
    ints[I_POSE] = lay.has_pose
    ints[I_ADAPT] = lay.adaptive
    ints[I_HEAD], ints[I_PX], ints[I_PY] = lay.heading, lay.pos_x, lay.pos_y
    ints[I_LMU], ints[I_LKF], ints[I_LKR] = (lay.log_mu, lay.log_stiffness_front,
                                             lay.log_stiffness_rear)
    ints[I_MAGIC] = opt.lateral_curve == "magic"
    ints[I_LOAD] = ("constant", "power", "pacejka").index(opt.stiffness_load)
    ints[I_AXLE] = opt.stiffness_split == "axle"
    ints[I_FOLLOW] = opt.relaxation_follows_stiffness
    ints[I_MONITOR] = cfg.nis_monitor
    ints[I_WINDOW] = w
    ints[I_YAW_GATE] = math.isfinite(ad.max_yaw_accel)
    ints[I_FRIC_STEADY] = ad.friction_steady
    ints[I_LATERAL] = cfg.lateral_model_error > 0.0
    ints[I_LIZ] = lay.log_yaw_inertia
    s = np.zeros(N_PARAMS)
    s[P_MASS] = model.mass
    s[P_IZ] = model.yaw_inertia
    s[P_A] = veh.body.cg_to_front_axle
    s[P_B] = veh.body.cg_to_rear_axle
    s[P_L] = veh.wheelbase
    s[P_C_REAR_AXLE] = 2.0 * veh.tires.cornering_stiffness_rear
    s[P_MU] = model.friction
    s[P_SIGMA] = model.relaxation_length
    s[P_GUARD] = model.speed_guard
    s[P_INV_MASS] = 1.0 / model.mass
    s[P_INV_IZ] = 1.0 / model.yaw_inertia
    s[P_MIN_SPEED] = base.min_speed
    s[P_HYST] = base.speed_hysteresis
    s[P_SETTLE] = base.settle_time
    s[P_H_MAX] = min(base.max_substep, base.substep_stability / model.omega_max)
    s[P_Q_LOAD] = f._q_load
    s[P_LATERAL] = cfg.lateral_model_error
    s[P_Q_HEAD] = cfg.heading_noise ** 2
    s[P_Q_POS] = cfg.position_noise ** 2
    s[P_Q_STIFF] = ad.stiffness_rate ** 2
    s[P_Q_FRIC] = ad.friction_rate ** 2
    s[P_MIN_LAT] = ad.min_lateral_accel
    s[P_AD_MIN_SPEED] = ad.min_speed
    s[P_MIN_UTIL] = ad.min_utilisation
    s[P_MAX_STIFF_UTIL] = ad.max_stiffness_utilisation
    s[P_MAX_YAW] = ad.max_yaw_accel
    s[P_EXPONENT] = opt.stiffness_exponent
    s[P_PACEJKA] = opt.pacejka_load
    s[P_PACEJKA_NORM] = math.sin(2.0 * math.atan(1.0 / opt.pacejka_load))
    s[P_SHAPE] = opt.magic_shape
    s[P_CURVATURE] = opt.magic_curvature
    s[P_SCALE_MIN], s[P_SCALE_MAX] = opt.scale_min, opt.scale_max
    s[P_MU_MIN], s[P_MU_MAX] = opt.mu_min, opt.mu_max
    wts = f.weights
    s[P_W_SCALE] = wts.scale
    s[P_WM0], s[P_WM1] = wts.mean[0], wts.mean[1]
    s[P_WC0], s[P_WC1] = wts.cov[0], wts.cov[1]
    s[P_INFLATION_MAX] = cfg.inflation_max
    s[P_PRIOR_STIFF] = ad.stiffness_prior_std ** 2
    s[P_PRIOR_FRIC] = ad.friction_prior_std ** 2
    s[P_STALE_AGE] = cfg.stale_fix_age
    s[P_Q_IZ] = ad.yaw_inertia_rate ** 2
    s[P_PRIOR_IZ] = ad.yaw_inertia_prior_std ** 2
    s[P_MIN_YAW] = ad.min_yaw_accel
    s[P_IZ_MIN], s[P_IZ_MAX] = opt.yaw_inertia_min, opt.yaw_inertia_max
    s[P_GATE] = base.gate_sigma
    s[P_MAX_OUTLIER] = base.max_outlier_time
    s[P_MAX_BLIND] = base.max_blind_time
    v = np.zeros((N_VECTORS, max(lay.n, 8)))
    v[V_WX, :4] = model.wheel_x
    v[V_WY, :4] = model.wheel_y
    v[V_STEERED, :4] = model.steered
    v[V_C0, :4] = model.cornering_stiffness
    v[V_FZ0, :4] = model.nominal_load
    v[V_Q, :8] = f._q_const
    v[V_R, :4] = np.diag(r)
    v[V_P0, :8] = np.diag(p0)
    v[V_POSE_R, :3] = f._pose_std ** 2
    extra = np.array([cfg.init_heading_std, cfg.init_position_std, cfg.init_position_std])
    v[V_POSE_P0, :3] = f._pose_std ** 2 + extra ** 2
    lo, hi = model.parameter_bounds()
    v[V_LO, :lo.size] = lo
    v[V_HI, :hi.size] = hi
    bounds = np.zeros(7 * w + 1)
    for dof in range(1, bounds.size):
        bounds[dof] = f._chi2_bound(dof)
    return ints, s, v, bounds


def run_compiled(f: RobustFilter, t: Array, u: Array, z: Array, track: PoseTrack | None,
                 out: tuple[Any, ...], carry: Array | None = None, *,
                 available: NDArray[np.bool_] | None = None) -> None:
    """Run the compiled loop over one recording or one piece of it, writing ``out``.

    Parameters
    ----------
    f : RobustFilter
        The filter (its layout must already match the recording: ``RobustFilter.run``).
    t : ndarray, shape (m,)
        Time [s].
    u, z : ndarray, shapes (m, 5), (m, 4)
        Inputs and measurements (``RobustFilter.inputs`` / ``measurements``).
    track : PoseTrack or None
        The pose fixes of these samples (used when the filter has the pose block).
    out : tuple of ndarray
        (xs, ps, innov, s_all, pose_innov, nis, dof, valid, reason, active, exc, loglik) of m
        rows, as ``RobustFilter.run`` collects them (``reason`` float, the flags bool).
    carry : ndarray, optional
        From :func:`new_carry` (updated in place): when it holds the filter after an earlier
        piece (``carry[C_T]`` is that piece's last time), this piece's first sample is an
        ordinary step from it, so pieces run one after the other give exactly the numbers of
        one run over the whole log.
    available : ndarray of bool, shape (m, 4), optional
        Which of [r, Vx, ax, ay] each sample measures (all by default; ``RobustFilter.step``).
    """
    ints, scalars, vectors, bounds = pack_parameters(f)
    n_x, w = int(ints[I_N]), int(ints[I_WINDOW])
    if carry is None:
        carry = new_carry(n_x, w)
    elif carry.shape != (carry_size(n_x, w),) or carry.dtype != np.float64:
        raise SideslipError(f"carry must be a float64 array of shape ({carry_size(n_x, w)},)")
    m = t.size
    pose_z = np.zeros((m, 3))
    fresh = np.zeros((m, 2), dtype=np.bool_)
    if track is not None and f.layout.has_pose:
        pose_z[:, 0], pose_z[:, 1], pose_z[:, 2] = track.heading, track.pos_x, track.pos_y
        fresh[:, 0], fresh[:, 1] = track.heading_fresh, track.position_fresh

    # writable, C-contiguous copies: one compiled signature whatever the caller passes
    def own(a: NDArray[Any], dtype: type) -> NDArray[Any]:
        return np.require(a, dtype=dtype, requirements=["C", "W"])

    avail = np.ones((m, 4), dtype=np.bool_) if available is None else available
    if avail.shape != (m, 4):
        raise SideslipError(f"available must have shape ({m}, 4), got {avail.shape}")
    _run(own(t, np.float64), own(u, np.float64), own(z, np.float64), pose_z, fresh,
         own(avail, np.bool_), ints, scalars, vectors, bounds, carry, *out)


# --- constants of the model, as a value (no reference counting in the hot loop) ---------------

Quad = tuple[float, float, float, float]


class _Model(NamedTuple):
    """The switches and constants the per-point transition needs, as scalars and tuples: an
    array passed to a helper costs two atomic reference-count operations per call, which in
    the loop over the sigma points was measured at a quarter of the run time."""

    pose: bool
    adapt: bool
    magic: bool
    follow: bool
    axle: bool
    load: int
    shape: float
    curvature: float
    guard: float
    sigma: float
    mu: float
    scale_min: float
    scale_max: float
    mu_min: float
    mu_max: float
    exponent: float
    pacejka: float
    pacejka_norm: float
    wx: Quad
    wy: Quad
    c0: Quad
    fz0: Quad


@_inline
def _model(iv: NDArray[np.int64], s: NDArray[np.float64], v: NDArray[np.float64]) -> _Model:
    """The :class:`_Model` of the packed configuration."""
    return _Model(iv[I_POSE] == 1, iv[I_ADAPT] == 1, iv[I_MAGIC] == 1, iv[I_FOLLOW] == 1,
                  iv[I_AXLE] == 1, iv[I_LOAD], s[P_SHAPE], s[P_CURVATURE], s[P_GUARD],
                  s[P_SIGMA], s[P_MU], s[P_SCALE_MIN], s[P_SCALE_MAX], s[P_MU_MIN],
                  s[P_MU_MAX], s[P_EXPONENT], s[P_PACEJKA], s[P_PACEJKA_NORM],
                  (v[V_WX, 0], v[V_WX, 1], v[V_WX, 2], v[V_WX, 3]),
                  (v[V_WY, 0], v[V_WY, 1], v[V_WY, 2], v[V_WY, 3]),
                  (v[V_C0, 0], v[V_C0, 1], v[V_C0, 2], v[V_C0, 3]),
                  (v[V_FZ0, 0], v[V_FZ0, 1], v[V_FZ0, 2], v[V_FZ0, 3]))


# --- pieces of one step --------------------------------------------------------------------------

@_inline
def _clip(x: float, lo: float, hi: float) -> float:
    """np.clip of a scalar: NaN stays NaN."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@_inline
def _positive(x: float) -> float:
    """np.maximum(x, 0) of a scalar: NaN stays NaN."""
    return x if not x < 0.0 else 0.0


@_inline
def _load_factor(fz: float, fz0: float, md: _Model) -> float:
    """g(Fz) = C_alpha(Fz) / C_alpha(Fz0) of one tire (robust_model.stiffness_factor)."""
    x = _positive(fz) / fz0
    if md.load == 0:
        return 1.0
    if md.load == 1:
        return float(x ** md.exponent)
    return math.sin(2.0 * math.atan(x / md.pacejka)) / md.pacejka_norm


@_inline
def _load_factors(fz: Quad, md: _Model) -> Quad:
    """g(Fz) of the four tires, as the axle means with ``stiffness_split = "axle"``."""
    g0 = _load_factor(fz[0], md.fz0[0], md)
    g1 = _load_factor(fz[1], md.fz0[1], md)
    g2 = _load_factor(fz[2], md.fz0[2], md)
    g3 = _load_factor(fz[3], md.fz0[3], md)
    if md.axle:
        front = 0.5 * (g0 + g1)
        rear = 0.5 * (g2 + g3)
        return front, front, rear, rear
    return g0, g1, g2, g3


@_inline
def _scales(lmu: float, lkf: float, lkr: float, md: _Model) -> tuple[float, float, float]:
    """(mu, k_f, k_r) of the tires from ln mu, ln k_f, ln k_r (RobustModel.tire_parameters:
    exp, then clip; the file's mu and 1, 1 without the parameter block)."""
    if not md.adapt:
        return md.mu, 1.0, 1.0
    return (_clip(math.exp(lmu), md.mu_min, md.mu_max),
            _clip(math.exp(lkf), md.scale_min, md.scale_max),
            _clip(math.exp(lkr), md.scale_min, md.scale_max))


@_inline
def _tire_constant(i: int, mu: float, k: float, gl: float, fz: float, h: float,
                   md: _Model) -> tuple[float, float, float]:
    """Tire i's constants over an interval: D_i = mu max(Fz_i, 0), B_i = C_i / (C D_i) (Magic
    Formula; C_i itself for Dugoff) and h / sigma_i."""
    rel = k * gl
    c = md.c0[i] * rel
    sig = md.sigma * (rel if not rel < 0.05 else 0.05) if md.follow else md.sigma
    d = mu * _positive(fz)
    return d, (1.0 / (md.shape * d) * c if md.magic else c), h / sig


@_inline
def _tire_constants(lmu: float, lkf: float, lkr: float, gl: Quad, fz: Quad, h: float,
                    md: _Model) -> tuple[Quad, Quad, Quad]:
    """(D, B, h / sigma) of the four tires (:func:`_tire_constant`) for one state's
    parameters."""
    mu, kf, kr = _scales(lmu, lkf, lkr, md)
    d0, b0, k0 = _tire_constant(0, mu, kf, gl[0], fz[0], h, md)
    d1, b1, k1 = _tire_constant(1, mu, kf, gl[1], fz[1], h, md)
    d2, b2, k2 = _tire_constant(2, mu, kr, gl[2], fz[2], h, md)
    d3, b3, k3 = _tire_constant(3, mu, kr, gl[3], fz[3], h, md)
    return (d0, d1, d2, d3), (b0, b1, b2, b3), (k0, k1, k2, k3)


@_inline
def _magic(t: float, d: float, b: float, shape: float, curvature: float) -> float:
    """Magic-Formula lateral force (robust_model.magic_lateral_force) for t = tan(alpha), with
    D and B of :func:`_tire_constant`."""
    if d <= 0.0:
        return 0.0
    bx = t * b
    if curvature == 0.0 and abs(bx) <= _FLOAT_MAX:
        arg = bx  # = bx - 0 (bx - atan(bx)) for a finite bx
    else:
        arg = bx - curvature * (bx - math.atan(bx))
    return d * math.sin(shape * math.atan(arg))


@_inline
def _dugoff(t: float, mu_fz: float, c: float) -> float:
    """Pure-lateral Dugoff force (robust_model.dugoff_lateral_force) for t = tan(alpha)."""
    abs_t = abs(t)
    if 2.0 * c * abs_t > mu_fz:
        if not mu_fz > 0.0:
            return 0.0
        sign = 1.0 if t > 0.0 else -1.0
        return sign * (mu_fz - mu_fz * mu_fz / (4.0 * (c * abs_t)))
    return c * t


@_inline
def _steady_force(t: float, d: float, b: float, md: _Model) -> float:
    """Steady lateral force of the configured curve for t = tan(alpha)."""
    if md.magic:
        return _magic(t, d, b, md.shape, md.curvature)
    return _dugoff(t, d, b)


@_inline
def _relax_tire(i: int, r: float, vx: float, vy: float, fy: float, tan_d: float,
                tcs: tuple[Quad, Quad, Quad], e: float, md: _Model) -> tuple[float, float]:
    """Lateral force of tire i over a sub-step with the body frozen: the exact solution of
    Eq 10 towards the steady force (robust_model._force_relax). ``e`` is tire i - 1's
    relaxation factor exp(-|Vx| h / sigma), reused when tire i has the same h / sigma (every
    tire with a constant relaxation length, both of an axle with ``stiffness_split = "axle"``):
    the same number, one exp less. Returns the force and tire i's factor."""
    vx_w = vx - md.wy[i] * r
    vy_w = vy + md.wx[i] * r
    q = vy_w / (vx_w if vx_w > md.guard else md.guard)
    tn = (tan_d - q) / (1.0 + tan_d * q) if i < 2 else -q
    fss = _steady_force(tn, tcs[0][i], tcs[1][i], md)
    k = tcs[2][i]
    if i == 0 or k != tcs[2][i - 1]:
        e = math.exp(-abs(vx) * k)
    return fss + (fy - fss) * e, e


@_inline
def _kick(r: float, vx: float, vy: float, f0: float, f1: float, f2: float, f3: float,
          f4: float, tau: float, g: tuple[Quad, Quad, Quad, Quad], inv_siz: float
          ) -> tuple[float, float, float, float]:
    """Body states over ``tau`` with the forces frozen (robust_model._body_kick): (r, Vx, Vy)
    after the kick and the mid-point yaw rate r_m (for the pose). ``g``: the force matrix scaled
    to accelerations, as its rows Fx_body / m, Fy_body / m, Mz / Iz over the four Fy (three
    quads) and the three coefficients of Fx_front (a quad, the last entry unused); the yaw row
    is for the file's Iz, ``inv_siz`` is 1 / s_Iz of the point."""
    gx, gy, gz, gf = g[0], g[1], g[2], g[3]
    mz = (gz[0] * f0 + gz[1] * f1 + gz[2] * f2 + gz[3] * f3 + gf[2] * f4) * inv_siz
    fxb = gx[0] * f0 + gx[1] * f1 + gx[2] * f2 + gx[3] * f3 + gf[0] * f4
    fyb = gy[0] * f0 + gy[1] * f1 + gy[2] * f2 + gy[3] * f3 + gf[1] * f4
    r_m = r + 0.5 * tau * mz
    vx_new = vx + tau * (vy * r_m + fxb)
    vy_new = vy + tau * (-vx * r_m + fyb)
    return r + tau * mz, vx_new, vy_new, r_m


@_inline
def _sincos_step(c0: float, s0: float, d: float) -> tuple[float, float]:
    """cos and sin of (phi + d) from c0 = cos(phi), s0 = sin(phi) (angle addition; cos d and
    sin d by their Taylor series for |d| <= ``_TAYLOR_MAX``)."""
    if abs(d) <= _TAYLOR_MAX:
        d2 = d * d
        cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0 - d2 * (1.0 / 40320.0))))
        sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0
                                                                      - d2 / 362880.0))))
    else:
        cd = math.cos(d)
        sd = math.sin(d)
    return c0 * cd - s0 * sd, s0 * cd + c0 * sd


@_inline
def _pose_kick(psi: float, px: float, py: float, dpsi: float, vx: float, vy: float,
               vx_new: float, vy_new: float, r_m: float, tau: float, cos0: float,
               sin0: float) -> tuple[float, float, float, float]:
    """The pose over a kick (robust_model._body_kick): heading by the mid-point yaw rate r_m,
    position by the mean velocities rotated by the mid-point heading. ``dpsi`` is the heading
    change since the start of the interval, whose heading has cos0, sin0."""
    c, sn = _sincos_step(cos0, sin0, dpsi + 0.5 * tau * r_m)
    vx_m = 0.5 * (vx + vx_new)
    vy_m = 0.5 * (vy + vy_new)
    return (psi + tau * r_m, px + tau * (vx_m * c - vy_m * sn),
            py + tau * (vx_m * sn + vy_m * c), dpsi + tau * r_m)


@_inline
def _propagate(st: tuple[float, ...], nsub: int, h: float, tan_d: float,
               g: tuple[Quad, Quad, Quad, Quad], tcs: tuple[Quad, Quad, Quad],
               md: _Model, cos0: float, sin0: float, inv_siz: float) -> tuple[float, ...]:
    """One sigma point over the interval: ``nsub`` Strang sub-steps (body h/2, forces h, body
    h/2; robust_model.transition_batch). ``st`` = (r, Vx, Vy, Fy x4, Fx_front, psi, X, Y)
    (the pose zeros without the pose block); cos0, sin0: cos and sin of its psi; ``tcs`` its
    tire constants (:func:`_tire_constants`); inv_siz: 1 / its s_Iz."""
    r, vx, vy, f0, f1, f2, f3, f4, psi, px, py = st
    dpsi = 0.0
    tau = 0.5 * h
    for _ in range(nsub):
        r_new, vx_new, vy_new, r_m = _kick(r, vx, vy, f0, f1, f2, f3, f4, tau, g, inv_siz)
        if md.pose:
            psi, px, py, dpsi = _pose_kick(psi, px, py, dpsi, vx, vy, vx_new, vy_new, r_m,
                                           tau, cos0, sin0)
        r, vx, vy = r_new, vx_new, vy_new
        f0, e = _relax_tire(0, r, vx, vy, f0, tan_d, tcs, 0.0, md)
        f1, e = _relax_tire(1, r, vx, vy, f1, tan_d, tcs, e, md)
        f2, e = _relax_tire(2, r, vx, vy, f2, tan_d, tcs, e, md)
        f3, e = _relax_tire(3, r, vx, vy, f3, tan_d, tcs, e, md)
        r_new, vx_new, vy_new, r_m = _kick(r, vx, vy, f0, f1, f2, f3, f4, tau, g, inv_siz)
        if md.pose:
            psi, px, py, dpsi = _pose_kick(psi, px, py, dpsi, vx, vy, vx_new, vy_new, r_m,
                                           tau, cos0, sin0)
        r, vx, vy = r_new, vx_new, vy_new
    return r, vx, vy, f0, f1, f2, f3, f4, psi, px, py


@_inline
def _cholesky(a: NDArray[np.float64], n: int, jitter: float,
              lo: NDArray[np.float64]) -> bool:
    """Lower Cholesky factor of a + jitter I (a symmetric, its lower triangle read) into lo;
    False when a pivot is not positive (or NaN), as LAPACK's potrf."""
    for j in range(n):
        d = a[j, j] + jitter
        for k in range(j):
            d -= lo[j, k] * lo[j, k]
        if not d > 0.0:
            return False
        ljj = math.sqrt(d)
        lo[j, j] = ljj
        inv = 1.0 / ljj
        for i in range(j + 1, n):
            acc = a[i, j]  # the lower triangle, as numpy.linalg.cholesky
            for k in range(j):
                acc -= lo[i, k] * lo[j, k]
            lo[i, j] = acc * inv
        for i in range(j):
            lo[i, j] = 0.0
    return True


@njit
def _jacobi_eigh(a: NDArray[np.float64], n: int) -> tuple[NDArray[np.float64],
                                                         NDArray[np.float64]]:
    """Eigenvalues and eigenvectors (columns) of the symmetric n x n ``a`` (its upper triangle
    read) by cyclic Jacobi rotations, to round-off. Hand-written rather than numpy.linalg.eigh,
    which in compiled code needs scipy's LAPACK at load time (the CLI keeps it unloaded:
    ``cli._numba_without_blas``). For the rare eigenvalue clip only; allocates."""
    m = np.empty((n, n))
    vec = np.zeros((n, n))
    for i in range(n):
        vec[i, i] = 1.0
        for j in range(i, n):
            m[i, j] = a[i, j]
            m[j, i] = a[i, j]
    for _sweep in range(100):
        off = 0.0
        scale = 0.0
        for i in range(n):
            scale += m[i, i] * m[i, i]
            for j in range(i + 1, n):
                off += m[i, j] * m[i, j]
        if not off > 1e-32 * scale:  # converged (or NaN: give up)
            break
        for pi in range(n - 1):
            for qi in range(pi + 1, n):
                apq = m[pi, qi]
                if apq == 0.0:
                    continue
                theta = (m[qi, qi] - m[pi, pi]) / (2.0 * apq)
                tt = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    tt = -tt
                c = 1.0 / math.sqrt(tt * tt + 1.0)
                sn = tt * c
                for k in range(n):  # columns p, q
                    mkp, mkq = m[k, pi], m[k, qi]
                    m[k, pi] = c * mkp - sn * mkq
                    m[k, qi] = sn * mkp + c * mkq
                for k in range(n):  # rows p, q
                    mpk, mqk = m[pi, k], m[qi, k]
                    m[pi, k] = c * mpk - sn * mqk
                    m[qi, k] = sn * mpk + c * mqk
                for k in range(n):
                    vkp, vkq = vec[k, pi], vec[k, qi]
                    vec[k, pi] = c * vkp - sn * vkq
                    vec[k, qi] = sn * vkp + c * vkq
    w = np.empty(n)
    for i in range(n):
        w[i] = m[i, i]
    return w, vec


@njit
def _eigen_clip_cholesky(a: NDArray[np.float64], n: int, floor: float,
                         lo: NDArray[np.float64]) -> bool:
    """The last resort of ukf.safe_cholesky: eigenvalues clipped to ``floor``, then Cholesky.
    A rare path, allowed to allocate."""
    w, vec = _jacobi_eigh(a, n)
    for i in range(n):
        if w[i] < floor:
            w[i] = floor
    rebuilt = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += vec[i, k] * w[k] * vec[j, k]
            rebuilt[i, j] = acc
    return _cholesky(rebuilt, n, 0.0, lo)


@_inline
def _safe_cholesky(a: NDArray[np.float64], n: int, lo: NDArray[np.float64]) -> bool:
    """ukf.safe_cholesky: Cholesky, else with a jitter of 1e-12 ... 1e-6 of the mean diagonal,
    else of the eigenvalue-clipped matrix. False only if even that fails."""
    if _cholesky(a, n, 0.0, lo):
        return True
    tr = 0.0
    for i in range(n):
        tr += a[i, i]
    level = tr / n
    if level < 1e-300:  # max(trace / n, 1e-300)
        level = 1e-300
    for jitter in (1e-12, 1e-10, 1e-8, 1e-6):
        if _cholesky(a, n, jitter * level, lo):
            return True
    return _eigen_clip_cholesky(a, n, 1e-6 * level, lo)


@_inline
def _excitation(x: NDArray[np.float64], fz: Quad, cd: float, sd: float, iv: NDArray[np.int64],
                s: NDArray[np.float64], v: NDArray[np.float64]) -> tuple[bool, bool, bool]:
    """The excitation test of adaptive.excitation at the prior state (stiffness, friction,
    yaw inertia)."""
    mu = math.exp(_clip(x[iv[I_LMU]], v[V_LO, 0], v[V_HI, 0]))  # RobustModel.scales
    yaw_accel = 0.0
    liz = iv[I_LIZ]
    if iv[I_YAW_GATE] == 1 or liz >= 0:
        mz = 0.0
        for i in range(4):
            c = cd if i < 2 else 1.0
            sn = sd if i < 2 else 0.0
            mz += (v[V_WX, i] * c + v[V_WY, i] * sn) * x[3 + i]
        mz += s[P_A] * sd * x[7]
        siz = _clip(math.exp(x[liz]), s[P_IZ_MIN], s[P_IZ_MAX]) if liz >= 0 else 1.0
        yaw_accel = mz / (s[P_IZ] * siz)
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
    moving = vx >= s[P_AD_MIN_SPEED]
    turning = moving and lat >= s[P_MIN_LAT]
    steady = abs(yaw_accel) <= s[P_MAX_YAW]
    stiff = turning and steady and util <= s[P_MAX_STIFF_UTIL]
    fric = turning and util >= s[P_MIN_UTIL] and (steady or iv[I_FRIC_STEADY] == 0)
    inertia = moving and abs(yaw_accel) >= s[P_MIN_YAW]
    return stiff, fric, inertia


@_inline
def _finite(nis: float, x: NDArray[np.float64], p: NDArray[np.float64], n: int) -> bool:
    """Whether nis, x and P (symmetric: its upper triangle) are all finite. One sum per row
    carries any NaN/inf (entries are far below overflow)."""
    chk = nis
    for i in range(n):
        row = x[i]
        for j in range(i, n):
            row += p[i, j]
        chk += row
    return abs(chk) <= _FLOAT_MAX


@_inline
def _lu_solve(a: NDArray[np.float64], m: int, b: NDArray[np.float64], ncol: int) -> bool:
    """a X = b for the m x m ``a`` (overwritten by its LU factors) and the m x ncol ``b``
    (overwritten by X), partial pivoting as LAPACK's gesv; False on an exactly zero pivot."""
    for j in range(m):
        piv = j
        big = abs(a[j, j])
        for i in range(j + 1, m):
            if abs(a[i, j]) > big:
                big = abs(a[i, j])
                piv = i
        if a[piv, j] == 0.0:
            return False
        if piv != j:
            for k in range(m):
                tmp = a[j, k]
                a[j, k] = a[piv, k]
                a[piv, k] = tmp
            for k in range(ncol):
                tmp = b[j, k]
                b[j, k] = b[piv, k]
                b[piv, k] = tmp
        inv = 1.0 / a[j, j]
        for i in range(j + 1, m):
            lij = a[i, j] * inv
            a[i, j] = lij
            for k in range(j + 1, m):
                a[i, k] -= lij * a[j, k]
            for k in range(ncol):
                b[i, k] -= lij * b[j, k]
    for j in range(m - 1, -1, -1):
        for i in range(j + 1, m):
            aji = a[j, i]
            for k in range(ncol):
                b[j, k] -= aji * b[i, k]
        inv = 1.0 / a[j, j]
        for k in range(ncol):
            b[j, k] *= inv
    return True


@_inline
def _window_sum(a: NDArray[np.float64], w: int) -> float:
    """Sum of a[:w] in 8 interleaved partial sums (numpy's pairwise summation for w <= 128)."""
    if w < 8:
        tot = 0.0
        for i in range(w):
            tot += a[i]
        return tot
    r0, r1, r2, r3 = a[0], a[1], a[2], a[3]
    r4, r5, r6, r7 = a[4], a[5], a[6], a[7]
    i = 8
    while i + 8 <= w:
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    tot = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < w:
        tot += a[i]
        i += 1
    return tot


@_inline
def _fresh_window(wn: NDArray[np.float64], wd: NDArray[np.float64],
                  w: int) -> tuple[float, int, int, float]:
    """An empty NIS window (in place); returns (age, position, filled, summed dof) of a fresh
    filter."""
    for i in range(w):
        wn[i] = 0.0
        wd[i] = 0.0
    return 0.0, 0, 0, 0.0


@_inline
def _fresh_timers(otime: NDArray[np.float64]) -> tuple[float, float]:
    """The gates' memory of a fresh filter, in place: the rejection times 0, no last pose
    innovations (NaN); returns (blind, reacquire) of a fresh filter."""
    for i in range(6):
        otime[i] = 0.0
    for i in range(6, 9):
        otime[i] = np.nan
    return 0.0, 0.0


@_inline
def _wrap(a: float) -> float:
    """pi - mod(pi - a, 2 pi) (kinematic.wrap_angle): wrap to (-pi, pi]. Python's float % is
    numpy's mod (fmod, then the sign of the divisor)."""
    return math.pi - (math.pi - a) % (2.0 * math.pi)


@_inline
def _moments(pts: NDArray[np.float64], npts: int, n: int, wm0: float, wm1: float, wc0: float,
             wc1: float, xp: NDArray[np.float64], pp: NDArray[np.float64]) -> None:
    """Weighted mean ``xp`` and covariance ``pp`` (ukf.unscented_moments) of the transformed
    points ``pts`` (left holding their deviations from the mean). Full rows (vectorised), the
    other points four at a time (a quarter of the loads and stores of P), then the upper
    triangle mirrored: P exactly symmetric."""
    for i in range(n):
        xp[i] = wm0 * pts[0, i]
    for ip in range(1, npts):
        for i in range(n):
            xp[i] += wm1 * pts[ip, i]
    for i in range(n):
        for j in range(n):
            pp[i, j] = 0.0
    for ip in range(npts):
        for i in range(n):
            pts[ip, i] -= xp[i]
    for i in range(n):
        a = pts[0, i] * wc0
        for j in range(n):
            pp[i, j] += a * pts[0, j]
    ip = 1
    while ip + 4 <= npts:
        for i in range(n):
            a0, a1 = pts[ip, i] * wc1, pts[ip + 1, i] * wc1
            a2, a3 = pts[ip + 2, i] * wc1, pts[ip + 3, i] * wc1
            for j in range(n):
                pp[i, j] += ((a0 * pts[ip, j] + a1 * pts[ip + 1, j])
                             + (a2 * pts[ip + 2, j] + a3 * pts[ip + 3, j]))
        ip += 4
    while ip < npts:
        for i in range(n):
            a = pts[ip, i] * wc1
            for j in range(n):
                pp[i, j] += a * pts[ip, j]
        ip += 1
    for i in range(n):
        for j in range(i + 1, n):
            pp[j, i] = pp[i, j]


@_inline
def _process_noise(x: NDArray[np.float64], fz: Quad, dt: float, cd: float, sd: float,
                   iv: NDArray[np.int64], s: NDArray[np.float64], v: NDArray[np.float64],
                   qd: NDArray[np.float64], frozen: NDArray[np.bool_],
                   settled: bool) -> tuple[bool, bool, bool]:
    """Diagonal Q_k into ``qd`` (RobustFilter.process_cov at the prior state ``x``), the
    parameters that are not excited (or all, while not ``settled``) marked ``frozen``;
    returns the excitation (stiffness, friction, yaw inertia)."""
    for i in range(8):
        qd[i] = v[V_Q, i] * dt
    for i in range(4):
        f = _positive(fz[i])
        qd[3 + i] = s[P_Q_LOAD] * (f * f) * dt
    if iv[I_LATERAL] == 1:
        lat = s[P_LATERAL] * (x[0] * x[1])
        qd[2] += lat * lat * dt
    if iv[I_POSE] == 1:
        qd[iv[I_HEAD]] = s[P_Q_HEAD] * dt
        qd[iv[I_PX]] = s[P_Q_POS] * dt
        qd[iv[I_PY]] = s[P_Q_POS] * dt
    if iv[I_ADAPT] == 0:
        return False, False, False
    lmu, liz = iv[I_LMU], iv[I_LIZ]
    exc_s, exc_f, exc_i = _excitation(x, fz, cd, sd, iv, s, v)
    if not settled or liz < 0:
        exc_i = False
    if not settled:
        exc_s = exc_f = False
    qd[lmu] = s[P_Q_FRIC] * dt if exc_f else 0.0
    qd[lmu + 1] = s[P_Q_STIFF] * dt if exc_s else 0.0
    qd[lmu + 2] = s[P_Q_STIFF] * dt if exc_s else 0.0
    frozen[lmu] = not exc_f
    frozen[lmu + 1] = not exc_s
    frozen[lmu + 2] = not exc_s
    if liz >= 0:
        qd[liz] = s[P_Q_IZ] * dt if exc_i else 0.0
        frozen[liz] = not exc_i
    return exc_s, exc_f, exc_i


@_inline
def _update(xp: NDArray[np.float64], pp: NDArray[np.float64], hp: NDArray[np.float64],
            s_mat: NDArray[np.float64], nu: NDArray[np.float64], m: int, n: int,
            frozen: NDArray[np.bool_], lu: NDArray[np.float64], rhs: NDArray[np.float64],
            kt: NDArray[np.float64], nt: NDArray[np.float64]) -> tuple[bool, float]:
    """The linear update (robust_filter._update) of x^- = ``xp``, P^- = ``pp`` in place, with
    H P^- = ``hp`` (m, n), S = ``s_mat`` and the innovation ``nu``: K = (S^-1 H P^-)^T with the
    ``frozen`` states' rows zeroed, x = x^- + K nu, P in Joseph form, computed as M + N K^T with
    M = P^- - K (H P^-) and N = K S - (H P^-)^T (full rows, the upper triangle mirrored).
    Returns (False, 0) for a singular S, else (True, NIS). ``lu``, ``rhs``, ``kt``, ``nt``:
    work arrays."""
    for o in range(m):
        for o2 in range(m):
            lu[o, o2] = s_mat[o, o2]
        for j in range(n):
            rhs[o, j] = hp[o, j]
        rhs[o, n] = nu[o]
    if not _lu_solve(lu, m, rhs, n + 1):
        return False, 0.0
    nis = 0.0
    for o in range(m):
        for i in range(n):
            kt[o, i] = 0.0 if frozen[i] else rhs[o, i]
        nis += nu[o] * rhs[o, n]
    for o in range(m):
        nuo = nu[o]
        for i in range(n):
            xp[i] += kt[o, i] * nuo
    for o in range(m):
        for i in range(n):
            nt[o, i] = -hp[o, i]
        for o2 in range(m):
            so = s_mat[o2, o]
            for i in range(n):
                nt[o, i] += kt[o2, i] * so
    for i in range(n):
        for o in range(m):
            ni = nt[o, i]
            ki = kt[o, i]
            for j in range(n):
                pp[i, j] += ni * kt[o, j] - ki * hp[o, j]
    for i in range(n):
        for j in range(i + 1, n):
            pp[j, i] = pp[i, j]
    return True, nis


@njit
def _start(k: int, u_all: NDArray[np.float64], z_all: NDArray[np.float64],
           pose_z: NDArray[np.float64], fresh: NDArray[np.bool_], parked: bool,
           have_prev: bool, iv: NDArray[np.int64], s: NDArray[np.float64],
           v: NDArray[np.float64], x: NDArray[np.float64], p: NDArray[np.float64]) -> bool:
    """RobustFilter.initial_state at sample k (or its parked variant, ``parked``) into x, P in
    place; the parameters and their covariance survive from x, P when ``have_prev``. A held
    (not ``fresh``) fix gets the std of its age. Returns whether the filter runs."""
    n = iv[I_N]
    md = _model(iv, s, v)
    lmu, liz = iv[I_LMU], iv[I_LIZ]
    npar = 4 if liz >= 0 else 3
    keep = np.zeros(4)
    keep_p = np.zeros((4, 4))
    if md.adapt and have_prev:
        for a in range(npar):
            keep[a] = x[lmu + a]
            for b in range(npar):
                keep_p[a, b] = p[lmu + a, lmu + b]
    z0, z1, z2 = z_all[k, 0], z_all[k, 1], z_all[k, 2]
    steer = u_all[k, 0]
    running = (not parked) and z1 >= s[P_MIN_SPEED]
    for i in range(n):
        x[i] = 0.0
        for j in range(n):
            p[i, j] = 0.0
    for i in range(8):
        p[i, i] = v[V_P0, i]
    m = s[P_MASS]
    x[0] = z0
    x[1] = z1
    if running:
        x[2] = z0 * (s[P_B] - m * s[P_A] * z1 ** 2 / (s[P_L] * s[P_C_REAR_AXLE]))
    else:
        x[2] = z1 * s[P_B] * math.tan(steer) / s[P_L]
    x[7] = m * z2
    if md.pose:
        _anchor_pose(k, pose_z, fresh, z0, z1, True, iv[I_HEAD], n, s, v, x, p)
    if md.adapt:
        if have_prev:
            for a in range(npar):
                x[lmu + a] = keep[a]
                for b in range(npar):
                    p[lmu + a, lmu + b] = keep_p[a, b]
        else:
            p[lmu, lmu] = s[P_PRIOR_FRIC]
            p[lmu + 1, lmu + 1] = s[P_PRIOR_STIFF]
            p[lmu + 2, lmu + 2] = s[P_PRIOR_STIFF]
            if liz >= 0:
                p[liz, liz] = s[P_PRIOR_IZ]
    if running:
        # steady forces of the model's curve at this state (robust_model.steady_forces)
        fz = (u_all[k, 1], u_all[k, 2], u_all[k, 3], u_all[k, 4])
        gl = _load_factors(fz, md)
        if md.adapt:
            tcs = _tire_constants(x[lmu], x[lmu + 1], x[lmu + 2], gl, fz, 0.0, md)
        else:
            tcs = _tire_constants(0.0, 0.0, 0.0, gl, fz, 0.0, md)
        for i in range(4):
            vx_w = x[1] - md.wy[i] * x[0]
            vy_w = x[2] + md.wx[i] * x[0]
            gd = vx_w if vx_w > md.guard else md.guard
            alpha = v[V_STEERED, i] * steer - math.atan(vy_w / gd)
            x[3 + i] = _steady_force(math.tan(alpha), tcs[0][i], tcs[1][i], md)
    return running


@_inline
def _anchor_pose(k: int, pose_z: NDArray[np.float64], fresh: NDArray[np.bool_], zr: float,
                 zvx: float, heading: bool, ih: int, n: int, s: NDArray[np.float64],
                 v: NDArray[np.float64], x: NDArray[np.float64], p: NDArray[np.float64]) -> None:
    """RobustFilter._anchor_pose at sample k, in place: the position (and with ``heading`` the
    heading) states set to the fix with the initial pose variance, uncorrelated; a held fix
    gets the std of its age (r, Vx of the sample times ``stale_fix_age``)."""
    age = s[P_STALE_AGE]
    for a in range(0 if heading else 1, 3):
        i = ih + a
        x[i] = pose_z[k, a]
        for j in range(n):
            p[i, j] = 0.0
            p[j, i] = 0.0
        var = v[V_POSE_P0, a]
        if a == 0 and not fresh[k, 0]:
            var += (zr * age) ** 2
        elif a > 0 and not fresh[k, 1]:
            var += (zvx * age) ** 2
        p[i, i] = var


@_inline
def _store_state(k: int, x: NDArray[np.float64], p: NDArray[np.float64], n: int,
                 o_x: NDArray[np.float64], o_p: NDArray[np.float64]) -> None:
    """Row k of the state and covariance outputs."""
    for i in range(n):
        o_x[k, i] = x[i]
        for j in range(n):
            o_p[k, i, j] = p[i, j]


@njit
def _no_update(k: int, reason: int, active: bool, x: NDArray[np.float64],
               p: NDArray[np.float64], n: int, v: NDArray[np.float64],
               o_x: NDArray[np.float64], o_p: NDArray[np.float64],
               o_innov: NDArray[np.float64], o_s: NDArray[np.float64],
               o_pose: NDArray[np.float64], o_nis: NDArray[np.float64],
               o_dof: NDArray[np.float64], o_valid: NDArray[np.bool_],
               o_reason: NDArray[np.float64], o_active: NDArray[np.bool_],
               o_exc: NDArray[np.bool_], o_ll: NDArray[np.float64]) -> None:
    """Sample k without an update (RobustFilter._no_update): the state, zeros, S = R and a
    log-likelihood of 0."""
    for i in range(4):
        o_innov[k, i] = 0.0
        for j in range(4):
            o_s[k, i, j] = 0.0
        o_s[k, i, i] = v[V_R, i]
    for i in range(3):
        o_pose[k, i] = 0.0
    o_nis[k] = 0.0
    o_dof[k] = 0.0
    o_valid[k] = False
    o_reason[k] = reason
    o_active[k] = active
    o_exc[k, 0] = False
    o_exc[k, 1] = False
    o_exc[k, 2] = False
    o_ll[k] = 0.0
    _store_state(k, x, p, n, o_x, o_p)


@njit
def _restart(k: int, parked: bool, reason: int, u_all: NDArray[np.float64],
             z_all: NDArray[np.float64], pose_z: NDArray[np.float64], fresh: NDArray[np.bool_],
             iv: NDArray[np.int64], s: NDArray[np.float64], v: NDArray[np.float64],
             x: NDArray[np.float64], p: NDArray[np.float64], wn: NDArray[np.float64],
             wd: NDArray[np.float64], otime: NDArray[np.float64], o_x: NDArray[np.float64],
             o_p: NDArray[np.float64], o_innov: NDArray[np.float64], o_s: NDArray[np.float64],
             o_pose: NDArray[np.float64], o_nis: NDArray[np.float64], o_dof: NDArray[np.float64],
             o_valid: NDArray[np.bool_], o_reason: NDArray[np.float64],
             o_active: NDArray[np.bool_], o_exc: NDArray[np.bool_], o_ll: NDArray[np.float64]
             ) -> tuple[bool, float, int, int, float, float, float]:
    """A (re)start at sample k (RobustFilter.initial_state with the previous state; parked
    with ``parked``), recorded with ``reason`` and no update; returns the fresh loop state
    (active, age, window position, filled, summed dof, blind, reacquire)."""
    active = _start(k, u_all, z_all, pose_z, fresh, parked, True, iv, s, v, x, p)
    if parked:
        active = False
    age, wpos, filled, dof_sum = _fresh_window(wn, wd, iv[I_WINDOW])
    blind, reacq = _fresh_timers(otime)
    _no_update(k, reason, active, x, p, iv[I_N], v, o_x, o_p, o_innov, o_s, o_pose, o_nis,
               o_dof, o_valid, o_reason, o_active, o_exc, o_ll)
    return active, age, wpos, filled, dof_sum, blind, reacq


# --- the loop ------------------------------------------------------------------------------------

@njit_nogil
def _run(t: NDArray[np.float64], u_all: NDArray[np.float64], z_all: NDArray[np.float64],
         pose_z: NDArray[np.float64], fresh: NDArray[np.bool_], avail: NDArray[np.bool_],
         iv: NDArray[np.int64], s: NDArray[np.float64], v: NDArray[np.float64],
         bounds: NDArray[np.float64], carry: NDArray[np.float64], o_x: NDArray[np.float64],
         o_p: NDArray[np.float64],
         o_innov: NDArray[np.float64], o_s: NDArray[np.float64], o_pose: NDArray[np.float64],
         o_nis: NDArray[np.float64], o_dof: NDArray[np.float64], o_valid: NDArray[np.bool_],
         o_reason: NDArray[np.float64], o_active: NDArray[np.bool_],
         o_exc: NDArray[np.bool_], o_ll: NDArray[np.float64]) -> None:  # pragma: no cover
    n_samples = t.shape[0]
    n = iv[I_N]
    npts = 2 * n + 1
    md = _model(iv, s, v)
    pose, adapt = md.pose, md.adapt
    monitor = iv[I_MONITOR] == 1
    w = iv[I_WINDOW]
    ih, ipx, ipy, lmu, liz = iv[I_HEAD], iv[I_PX], iv[I_PY], iv[I_LMU], iv[I_LIZ]
    npar = 4 if liz >= 0 else 3
    min_speed = s[P_MIN_SPEED]
    restart_speed = s[P_MIN_SPEED] + s[P_HYST]
    settle = s[P_SETTLE]
    mass, inv_m, inv_iz, a_front = s[P_MASS], s[P_INV_MASS], s[P_INV_IZ], s[P_A]
    c_sig = s[P_W_SCALE]
    wm0, wm1, wc0, wc1 = s[P_WM0], s[P_WM1], s[P_WC0], s[P_WC1]
    # work arrays, allocated once
    x = np.zeros(n)
    p = np.zeros((n, n))
    xp = np.zeros(n)
    pp = np.zeros((n, n))
    chol = np.zeros((n, n))
    pts = np.zeros((npts, n))
    hrow = np.zeros((2, 5))   # H's ax, ay rows over the five force states
    urow = np.zeros(7, dtype=np.int64)  # state index of each unit row of H (-1: a force row)
    frow = np.zeros(7, dtype=np.int64)  # hrow of each force row (0: ax, 1: ay)
    hp = np.zeros((7, n))
    s_mat = np.zeros((7, 7))
    lu = np.zeros((7, 7))
    rhs = np.zeros((7, n + 1))
    nu = np.zeros(7)
    r_diag = np.zeros(7)
    kt = np.zeros((7, n))     # K^T
    nt = np.zeros((7, n))     # (K S - (H P^-)^T)^T
    qd = np.zeros(n)
    wn = np.zeros(max(w, 1))
    wd = np.zeros(max(w, 1))
    scale = np.ones(n)
    frozen = np.zeros(n, dtype=np.bool_)
    # the gates' memory (_fresh_timers): how long each output (r, Vx, ax, ay), the heading and
    # the position fixes have been beyond the gate, without a break; then the innovations of
    # the last fresh heading and position fixes (RobustFilter.gate_pose)
    otime = np.zeros(9)
    used = np.zeros(4, dtype=np.bool_)
    gate = s[P_GATE]

    resume = not math.isnan(carry[C_T])
    t_prev = carry[C_T]
    if resume:
        for i in range(n):
            x[i] = carry[C_X + i]
            for j in range(n):
                p[i, j] = carry[C_X + n + n * i + j]
        for i in range(w):
            wn[i] = carry[C_X + n + n * n + i]
            wd[i] = carry[C_X + n + n * n + w + i]
        active = carry[C_ACTIVE] > 0.5
        age = carry[C_AGE]
        blind = carry[C_BLIND]
        reacq = carry[C_REACQ]
        for i in range(9):
            otime[i] = carry[C_OUTLIER + i]
        wpos = int(carry[C_POS])
        filled = int(carry[C_COUNT])
        dof_sum = 0.0
        for i in range(w):
            dof_sum += wd[i]
        k0 = 0
    else:
        # first sample (RobustFilter.run: initial_state without a previous state)
        active = _start(0, u_all, z_all, pose_z, fresh, False, False, iv, s, v, x, p)
        _no_update(0, _SETTLING if active else _LOW_SPEED, active, x, p, n, v, o_x, o_p,
                   o_innov, o_s, o_pose, o_nis, o_dof, o_valid, o_reason, o_active, o_exc, o_ll)
        o_valid[0] = active and settle <= 0.0
        age = 0.0
        blind, reacq = _fresh_timers(otime)
        wpos = 0
        filled = 0
        dof_sum = 0.0
        k0 = 1
    last_dt = -1.0
    nsub = 1

    for k in range(k0, n_samples):
        dt = t[k] - (t[k - 1] if k > 0 else t_prev)
        zr, zvx, zax, zay = z_all[k, 0], z_all[k, 1], z_all[k, 2], z_all[k, 3]
        fz = (u_all[k, 1], u_all[k, 2], u_all[k, 3], u_all[k, 4])
        # --- low speed: park below min_speed (running) / min_speed + hysteresis (parked) ----
        if not zvx >= (min_speed if active else restart_speed):
            active, age, wpos, filled, dof_sum, blind, reacq = _restart(
                k, True, _LOW_SPEED, u_all, z_all, pose_z, fresh, iv, s, v, x, p, wn, wd, otime,
                o_x, o_p, o_innov, o_s, o_pose, o_nis, o_dof, o_valid, o_reason, o_active,
                o_exc, o_ll)
            continue
        if not active:
            active, age, wpos, filled, dof_sum, blind, reacq = _restart(
                k, False, _SETTLING, u_all, z_all, pose_z, fresh, iv, s, v, x, p, wn, wd, otime,
                o_x, o_p, o_innov, o_s, o_pose, o_nis, o_dof, o_valid, o_reason, o_active,
                o_exc, o_ll)
            continue

        # --- per-sample constants: steer, the force matrix, H, load factors --------------------
        if dt != last_dt:
            nsub = max(1, math.ceil(dt / s[P_H_MAX] - 1e-9))
            last_dt = dt
        h = dt / nsub
        steer = u_all[k, 0]
        cd, sd = math.cos(steer), math.sin(steer)
        tan_d = math.tan(steer)
        # force matrix (paper_model.force_matrix) over m, m, Iz: front tires steered
        gz_f = (md.wx[0] * cd + md.wy[0] * sd) * inv_iz
        gz_f1 = (md.wx[1] * cd + md.wy[1] * sd) * inv_iz
        g = ((-sd * inv_m, -sd * inv_m, -0.0 * inv_m, -0.0 * inv_m),
             (cd * inv_m, cd * inv_m, inv_m, inv_m),
             (gz_f, gz_f1, md.wx[2] * inv_iz, md.wx[3] * inv_iz),
             (cd * inv_m, sd * inv_m, a_front * sd * inv_iz, 0.0))
        for i in range(4):
            hrow[0, i] = -(sd if i < 2 else 0.0) / mass
            hrow[1, i] = (cd if i < 2 else 1.0) / mass
        hrow[0, 4] = cd / mass
        hrow[1, 4] = sd / mass
        gl = _load_factors(fz, md)
        any_avail = avail[k, 0] or avail[k, 1] or avail[k, 2] or avail[k, 3]
        all_avail = avail[k, 0] and avail[k, 1] and avail[k, 2] and avail[k, 3]

        # --- predict: sigma points, transition, moments, + Q ---------------------------------
        exc_s = False
        exc_f = False
        exc_i = False
        ok = _safe_cholesky(p, n, chol)
        if ok:
            for i in range(n):
                pts[0, i] = x[i]
            for j in range(n):
                for i in range(n):
                    d = chol[i, j] * c_sig
                    pts[1 + j, i] = x[i] + d
                    pts[1 + n + j, i] = x[i] - d
            # cos, sin of each point's heading: the mean's, by angle addition with the +-c
            # L[psi, j] of the two points of column j (0 for the columns right of the heading's)
            cos_m = math.cos(x[ih]) if pose else 1.0
            sin_m = math.sin(x[ih]) if pose else 0.0
            tcs = _tire_constants(0.0, 0.0, 0.0, gl, fz, h, md)  # the same for every point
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
                    tcs = _tire_constants(pts[ip, lmu], pts[ip, lmu + 1], pts[ip, lmu + 2], gl,
                                          fz, h, md)
                st = (pts[ip, 0], pts[ip, 1], pts[ip, 2], pts[ip, 3], pts[ip, 4], pts[ip, 5],
                      pts[ip, 6], pts[ip, 7], pts[ip, ih] if pose else 0.0,
                      pts[ip, ipx] if pose else 0.0, pts[ip, ipy] if pose else 0.0)
                inv_siz = 1.0
                if liz >= 0:
                    inv_siz = 1.0 / _clip(math.exp(pts[ip, liz]), s[P_IZ_MIN], s[P_IZ_MAX])
                st = _propagate(st, nsub, h, tan_d, g, tcs, md, c0, s0, inv_siz)
                for i in range(8):
                    pts[ip, i] = st[i]
                if pose:
                    pts[ip, ih] = st[8]
                    pts[ip, ipx] = st[9]
                    pts[ip, ipy] = st[10]
            _moments(pts, npts, n, wm0, wm1, wc0, wc1, xp, pp)
            # nothing is adapted in a gap or its re-acquisition: the held inputs are not the car's
            exc_s, exc_f, exc_i = _process_noise(x, fz, dt, cd, sd, iv, s, v, qd, frozen,
                                                 age + dt >= settle and any_avail
                                                 and not reacq > 0.0)
            for i in range(n):
                pp[i, i] += qd[i]
        if not ok:
            active, age, wpos, filled, dof_sum, blind, reacq = _restart(
                k, False, _RESET, u_all, z_all, pose_z, fresh, iv, s, v, x, p, wn, wd, otime,
                o_x, o_p, o_innov, o_s, o_pose, o_nis, o_dof, o_valid, o_reason, o_active,
                o_exc, o_ll)
            continue

        if any_avail and blind > s[P_MAX_BLIND]:
            # the open-loop prediction of a long gap is not trusted: start again
            active, age, wpos, filled, dof_sum, blind, reacq = _restart(
                k, False, _SETTLING, u_all, z_all, pose_z, fresh, iv, s, v, x, p, wn, wd, otime,
                o_x, o_p, o_innov, o_s, o_pose, o_nis, o_dof, o_valid, o_reason, o_active,
                o_exc, o_ll)
            continue

        # --- measurement rows, innovation, S --------------------------------------------------
        use_h = pose and fresh[k, 0]
        use_p = pose and fresh[k, 1]
        yax = 0.0
        yay = 0.0
        for kk in range(5):
            yax += hrow[0, kk] * xp[3 + kk]
            yay += hrow[1, kk] * xp[3 + kk]
        # the innovation gate (paper_ekf, "Innovation gate"), per output: S_ii = (H P^- H^T)_ii
        # + R_ii, open while re-acquiring after a gap
        reacquiring = reacq > 0.0 and any_avail
        rejected_any = False
        for i in range(4):
            out = False
            if avail[k, i] and gate > 0.0 and not reacquiring:
                if i < 2:
                    sii = pp[i, i]
                    nui = (zr - xp[0]) if i == 0 else (zvx - xp[1])
                else:
                    sii = 0.0
                    for kk in range(5):
                        acc = 0.0
                        for jj in range(5):
                            acc += pp[3 + kk, 3 + jj] * hrow[i - 2, jj]
                        sii += hrow[i - 2, kk] * acc
                    nui = (zax - yax) if i == 2 else (zay - yay)
                out = abs(nui) > gate * math.sqrt(sii + v[V_R, i])
            if out:
                otime[i] += dt
            elif avail[k, i]:
                otime[i] = 0.0
            # beyond the gate for longer than a glitch: used again (RobustFilter.step)
            rej = out and otime[i] <= s[P_MAX_OUTLIER]
            used[i] = avail[k, i] and not rej
            rejected_any = rejected_any or rej
        # the pose fixes' step gate, and re-anchoring where the pose's reference jumped
        # (RobustFilter.gate_pose): otime[4], otime[5] the heading's and the position's
        # rejection runs, otime[6:9] the last fresh fixes' innovations
        if pose:
            limit = gate * gate
            open_gate = reacquiring or not limit > 0.0
            for c in range(2):
                fresh_c = fresh[k, c]
                if not fresh_c:
                    otime[4 + c] = otime[4 + c] + dt if otime[4 + c] > 0.0 else 0.0
                    continue
                beyond = False
                step = False
                for a in range(0 if c == 0 else 1, 1 if c == 0 else 3):
                    if a == 0:
                        d = _wrap(pose_z[k, 0] - xp[ih])
                    else:
                        d = pose_z[k, a] - xp[ih + a]
                    bound = limit * (pp[ih + a, ih + a] + v[V_POSE_R, a])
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
            jump_h = rej_h and otime[4] > s[P_MAX_OUTLIER]
            jump_p = rej_p and otime[5] > s[P_MAX_OUTLIER]
            if jump_h or jump_p:
                _anchor_pose(k, pose_z, fresh, zr, zvx, jump_h, ih, n, s, v, xp, pp)
                otime[5] = 0.0
                otime[7] = 0.0
                otime[8] = 0.0
                if jump_h:
                    otime[4] = 0.0
                    otime[6] = 0.0
            suspended = fresh[k, 1] and otime[4] > 0.0
            use_h = use_h and not rej_h
            use_p = use_p and not rej_p and not otime[4] > 0.0 and not (jump_h or jump_p)
            rejected_any = rejected_any or rej_h or rej_p or suspended
        # the used vehicle outputs, in the order r, Vx, ax, ay (RobustFilter.step)
        m = 0
        for i in range(4):
            if used[i]:
                urow[m] = i if i < 2 else -1
                frow[m] = i - 2
                r_diag[m] = v[V_R, i]
                if i == 0:
                    nu[m] = zr - xp[0]
                elif i == 1:
                    nu[m] = zvx - xp[1]
                elif i == 2:
                    nu[m] = zax - yax
                else:
                    nu[m] = zay - yay
                m += 1
        m_veh = m
        if use_h:
            urow[m] = ih
            r_diag[m] = v[V_POSE_R, 0]
            nu[m] = _wrap(pose_z[k, 0] - xp[ih])
            m += 1
        if use_p:
            urow[m] = ipx
            r_diag[m] = v[V_POSE_R, 1]
            nu[m] = pose_z[k, 1] - xp[ipx]
            urow[m + 1] = ipy
            r_diag[m + 1] = v[V_POSE_R, 2]
            nu[m + 1] = pose_z[k, 2] - xp[ipy]
            m += 2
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
                s_mat[o, o2] = sij
                s_mat[o2, o] = sij
            s_mat[o, o] += r_diag[o]

        # --- update: K = (S^-1 H P^-)^T with the frozen rows zeroed, Joseph form -------------
        ok, nis = _update(xp, pp, hp, s_mat, nu, m, n, frozen, lu, rhs, kt, nt)
        ok = ok and _finite(nis, xp, pp, n) and xp[1] > 0.0
        if not ok:
            active, age, wpos, filled, dof_sum, blind, reacq = _restart(
                k, False, _RESET, u_all, z_all, pose_z, fresh, iv, s, v, x, p, wn, wd, otime,
                o_x, o_p, o_innov, o_s, o_pose, o_nis, o_dof, o_valid, o_reason, o_active,
                o_exc, o_ll)
            continue
        if adapt:
            # project the parameters onto the model's range
            for a in range(npar):
                xp[lmu + a] = _clip(xp[lmu + a], v[V_LO, a], v[V_HI, a])
        # the update is accepted: the posterior becomes the state
        x, xp = xp, x
        p, pp = pp, p

        # --- settling, the NIS monitor ---------------------------------------------------------
        age += dt
        blind = 0.0 if m_veh > 0 else blind + dt
        if any_avail:
            reacq = reacq - dt if reacq - dt > 1e-9 else 0.0
        else:
            reacq = min(reacq + dt, settle)
        valid = age >= settle and not reacquiring and any_avail
        if not any_avail:
            reason = _GAP
        elif not valid:
            reason = _SETTLING
        elif rejected_any:
            reason = _OUTLIER
        elif not all_avail:
            reason = _DROPOUT
        else:
            reason = _OK
        if monitor and m > 0:
            wn[wpos] = nis
            dof_sum += m - wd[wpos]  # integers: the running sum is exact
            wd[wpos] = m
            wpos = (wpos + 1) % w
            if filled < w:
                filled += 1
            if filled >= max(1, w // 2):
                total_dof = dof_sum
                total_nis = _window_sum(wn, w)
                if total_nis > bounds[int(total_dof)]:
                    # inflate the body, force and parameter states (not the pose)
                    root = math.sqrt(min(total_nis / total_dof, s[P_INFLATION_MAX]))
                    for i in range(n):
                        scale[i] = root if (i < 8 or (adapt and i >= lmu)) else 1.0
                    for i in range(n):
                        for j in range(i, n):
                            val = p[i, j] * (scale[i] * scale[j])
                            p[i, j] = val
                            p[j, i] = val
                    _, wpos, filled, dof_sum = _fresh_window(wn, wd, w)
                    if valid:
                        reason = _NIS_ALARM

        # --- results of sample k -------------------------------------------------------------
        # the vehicle block of S, R where an output is masked (RobustFilter.step)
        for i in range(4):
            o_innov[k, i] = 0.0
            for j in range(4):
                o_s[k, i, j] = 0.0
            o_s[k, i, i] = v[V_R, i]
        for o in range(m_veh):
            oi = urow[o] if urow[o] >= 0 else 2 + frow[o]
            o_innov[k, oi] = nu[o]
            for o2 in range(m_veh):
                oj = urow[o2] if urow[o2] >= 0 else 2 + frow[o2]
                o_s[k, oi, oj] = s_mat[o, o2]
        o_pose[k, 0] = nu[m_veh] if use_h else 0.0
        first = m_veh + 1 if use_h else m_veh
        o_pose[k, 1] = nu[first] if use_p else 0.0
        o_pose[k, 2] = nu[first + 1] if use_p else 0.0
        o_nis[k] = nis
        o_dof[k] = m
        # ln of the predictive likelihood (model_bank): S is SPD, so ln det S is the sum of the
        # logs of its LU pivots, left in ``lu`` by the update's solve
        logdet = 0.0
        for o in range(m):
            logdet += math.log(abs(lu[o, o]))
        o_ll[k] = -0.5 * (nis + logdet + m * LN_2PI)
        o_valid[k] = valid
        o_reason[k] = reason
        o_active[k] = True
        o_exc[k, 0] = exc_s
        o_exc[k, 1] = exc_f
        o_exc[k, 2] = exc_i
        _store_state(k, x, p, n, o_x, o_p)

    # the filter after the last sample, for the next piece
    if n_samples > 0:
        for i in range(n):
            carry[C_X + i] = x[i]
            for j in range(n):
                carry[C_X + n + n * i + j] = p[i, j]
        for i in range(w):
            carry[C_X + n + n * n + i] = wn[i]
            carry[C_X + n + n * n + w + i] = wd[i]
        carry[C_ACTIVE] = 1.0 if active else 0.0
        carry[C_AGE] = age
        carry[C_BLIND] = blind
        carry[C_REACQ] = reacq
        for i in range(9):
            carry[C_OUTLIER + i] = otime[i]
        carry[C_POS] = wpos
        carry[C_COUNT] = filled
        carry[C_T] = t[n_samples - 1]
