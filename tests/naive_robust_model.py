"""The robust filter's process model in numpy, vectorised over a batch of states: the
oracle the compiled kernels of :mod:`sideslip.estimators.robust_transition` are tested against
(tests/naive_robust.py, tests/test_robust.py).

The model is :mod:`sideslip.estimators.robust_model`'s: Eq 2 body dynamics, the lateral curve
of ``ModelOptions.lateral_curve`` (Dugoff, Eqs 7-9 with the sign corrected, or the Magic
Formula's shape), the Eq 10 relaxation solved exactly over a sub-step, Strang splitting (body
h/2, forces h, body h/2), the pose integrated in the body half-steps.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sideslip.estimators.paper_model import force_matrix
from sideslip.estimators.robust_model import (
    MAGIC_CURVATURE,
    MAGIC_SHAPE,
    MU_MAX,
    MU_MIN,
    SCALE_MAX,
    SCALE_MIN,
    YAW_INERTIA_MAX,
    YAW_INERTIA_MIN,
    ModelOptions,
    RobustModel,
    stiffness_factor,
)
from sideslip.estimators.state import State

Array = NDArray[np.float64]

_R, _VX, _VY = int(State.YAW_RATE), int(State.VX), int(State.VY)
_FY = slice(int(State.FY_FL), int(State.FY_RR) + 1)
_FORCES = slice(int(State.FY_FL), int(State.FX_FRONT) + 1)


def tire_parameters(model: RobustModel, x: Array, fz: Array) -> tuple[Array, Array, Array]:
    """Per-tire C_i [N/rad], mu [-] and relaxation length [m] for states ``x`` (N, n).

    Returns arrays of shape (N, 4), (N, 1), (N, 4).
    """
    opt, lay = model.options, model.layout
    g = stiffness_factor(fz, model.nominal_load, opt)  # (4,)
    if opt.stiffness_split == "axle":
        g = np.repeat(0.5 * (g[0::2] + g[1::2]), 2)
    n_pts = x.shape[0]
    if lay.adaptive:
        kf = np.clip(np.exp(x[:, lay.log_stiffness_front]), SCALE_MIN, SCALE_MAX)
        kr = np.clip(np.exp(x[:, lay.log_stiffness_rear]), SCALE_MIN, SCALE_MAX)
        scale = np.stack([kf, kf, kr, kr], axis=1)
        mu = np.clip(np.exp(x[:, lay.log_mu]), MU_MIN, MU_MAX)[:, None]
    else:
        scale = np.ones((n_pts, 4))
        mu = np.full((n_pts, 1), model.friction)
    rel = scale * g
    c = model.cornering_stiffness * rel
    if opt.relaxation_follows_stiffness:
        sigma = model.relaxation_length * np.maximum(rel, 0.05)
    else:
        sigma = np.full((n_pts, 4), model.relaxation_length)
    return c, mu, sigma

def scales(model: RobustModel, x: Array) -> tuple[float, float, float]:
    """(mu, k_f, k_r) of one state vector (the file's mu and 1, 1 when not adaptive)."""
    lay = model.layout
    if not lay.adaptive:
        return model.friction, 1.0, 1.0
    lo, hi = model.parameter_bounds()
    v = np.exp(np.clip(x[lay.params], lo, hi))
    return float(v[0]), float(v[1]), float(v[2])

def yaw_inertia_scales(model: RobustModel, x: Array) -> Array:
    """s_Iz (N,) of states ``x`` (N, n), clipped; ones when it is not a state."""
    lay = model.layout
    if lay.log_yaw_inertia < 0:
        return np.ones(x.shape[0])
    return np.clip(np.exp(x[:, lay.log_yaw_inertia]), YAW_INERTIA_MIN,
                   YAW_INERTIA_MAX)


def slip_angles_batch(x: Array, steer: float, model: RobustModel) -> Array:
    """Slip angles (Eq 3 with the low-speed guard of :mod:`.paper_model`), shape (N, 4)."""
    r, vx, vy = x[:, _R:_R + 1], x[:, _VX:_VX + 1], x[:, _VY:_VY + 1]
    vx_w = vx - model.wheel_y * r
    vy_w = vy + model.wheel_x * r
    g = np.where(vx_w > model.speed_guard, vx_w, model.speed_guard)
    return np.asarray(model.steered * steer - np.arctan(vy_w / g), dtype=np.float64)


def dugoff_lateral_force(alpha: Array, fz: Array, c: Array, mu: Array) -> Array:
    """Pure-lateral Dugoff force (Eqs 7-9, sign corrected, sigma_x = 0), broadcast [N].

    The same function as :func:`sideslip.physics.dugoff_lateral` without its derivatives.
    """
    t = np.tan(alpha)
    mu_fz = mu * np.maximum(fz, 0.0)
    abs_t = np.abs(t)
    saturated = 2.0 * c * abs_t > mu_fz
    safe = np.where(saturated & (mu_fz > 0.0), c * abs_t, 1.0)
    fy_sat = np.sign(t) * (mu_fz - mu_fz**2 / (4.0 * safe))
    return np.asarray(np.where(saturated, np.where(mu_fz > 0.0, fy_sat, 0.0), c * t),
                      dtype=np.float64)


def magic_lateral_force(alpha: Array, fz: Array, c: Array, mu: Array, shape: float = 1.3,
                        curvature: float = 0.0) -> Array:
    """Pure-lateral Magic Formula force with B C D = C_alpha and D = mu Fz, broadcast [N].

    Fy = D sin(C atan(B t - E (B t - atan(B t)))), t = tan(alpha), C = ``shape``,
    E = ``curvature``, D = mu max(Fz, 0), B = C_alpha / (C D) (0 force for a lifted tire).
    Odd in alpha, slope C_alpha at 0, peak D (for 1 < C < 2, E < 1).
    """
    t = np.tan(alpha)
    d = mu * np.maximum(fz, 0.0)
    lifted = d <= 0.0
    bx = c * t / (shape * np.where(lifted, 1.0, d))
    arg = bx - curvature * (bx - np.arctan(bx))
    return np.asarray(np.where(lifted, 0.0, d * np.sin(shape * np.arctan(arg))),
                      dtype=np.float64)


def lateral_force(alpha: Array, fz: Array, c: Array, mu: Array, options: ModelOptions) -> Array:
    """The steady lateral force of ``options.lateral_curve`` (Dugoff or Magic Formula) [N]."""
    if options.lateral_curve == "magic":
        return magic_lateral_force(alpha, fz, c, mu, MAGIC_SHAPE,
                                   MAGIC_CURVATURE)
    return dugoff_lateral_force(alpha, fz, c, mu)


def _body_kick(x: Array, tau: float, g: Array, model: RobustModel) -> Array:
    """Body (and pose) states over ``tau`` with the tire forces frozen (batch)."""
    forces = x[:, _FORCES]
    mz = forces @ g[2] / (model.yaw_inertia * yaw_inertia_scales(model, x))
    fxb = forces @ g[0] / model.mass
    fyb = forces @ g[1] / model.mass
    r, vx, vy = x[:, _R], x[:, _VX], x[:, _VY]
    r_m = r + 0.5 * tau * mz
    out = x.copy()
    out[:, _R] = r + tau * mz
    vx_new = vx + tau * (vy * r_m + fxb)
    vy_new = vy + tau * (-vx * r_m + fyb)
    out[:, _VX] = vx_new
    out[:, _VY] = vy_new
    lay = model.layout
    if lay.has_pose:
        psi_m = x[:, lay.heading] + 0.5 * tau * r_m
        vx_m = 0.5 * (vx + vx_new)
        vy_m = 0.5 * (vy + vy_new)
        c, s = np.cos(psi_m), np.sin(psi_m)
        out[:, lay.heading] = x[:, lay.heading] + tau * r_m
        out[:, lay.pos_x] = x[:, lay.pos_x] + tau * (vx_m * c - vy_m * s)
        out[:, lay.pos_y] = x[:, lay.pos_y] + tau * (vx_m * s + vy_m * c)
    return out


def _force_relax(x: Array, steer: float, fz: Array, h: float, model: RobustModel) -> Array:
    """Tire forces over ``h`` with the body frozen: exact solution of Eq 10 (batch)."""
    c, mu, sigma = tire_parameters(model, x, fz)
    alpha = slip_angles_batch(x, steer, model)
    fss = lateral_force(alpha, fz, c, mu, model.options)
    e = np.exp(-np.abs(x[:, _VX:_VX + 1]) * h / sigma)
    out = x.copy()
    out[:, _FY] = fss + (x[:, _FY] - fss) * e
    return out


def transition_batch(x: Array, u: Array, dt: float, model: RobustModel,
                     substeps: int = 1) -> Array:
    """The discrete process model over ``dt`` for a batch of states ``x`` (N, n).

    Parameters
    ----------
    x : ndarray, shape (N, n) or (n,)
        States at the start of the interval (a 1-d state is treated as a batch of one).
    u : ndarray, shape (5,)
        [delta, Fz x4] held over the interval (paper Eq 17).
    dt : float
        Interval [s].
    model : RobustModel
    substeps : int
        Equal sub-steps (:func:`substep_count`); each is body h/2, forces h, body h/2.

    Returns
    -------
    ndarray, same shape as ``x``
        The parameter block is unchanged (random walk: its noise is in Q).
    """
    single = x.ndim == 1
    xb = np.atleast_2d(np.asarray(x, dtype=float))
    steer = float(u[0])
    fz = np.asarray(u[1:5], dtype=float)
    g = force_matrix(steer, model)  # type: ignore[arg-type]
    h = dt / substeps
    for _ in range(substeps):
        xb = _body_kick(xb, 0.5 * h, g, model)
        xb = _force_relax(xb, steer, fz, h, model)
        xb = _body_kick(xb, 0.5 * h, g, model)
    return xb[0] if single else xb


def steady_forces(x: Array, u: Array, model: RobustModel) -> Array:
    """Steady-state forces Fy_ss (4,) of the model's lateral curve at one state (initialisation)."""
    xb = np.atleast_2d(x)
    c, mu, _ = tire_parameters(model, xb, u[1:5])
    alpha = slip_angles_batch(xb, float(u[0]), model)
    return np.asarray(lateral_force(alpha, u[1:5], c, mu, model.options)[0], dtype=np.float64)
