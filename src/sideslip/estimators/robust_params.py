"""The typed parameters the robust filter's kernels take, and the public function that builds them.

:func:`robust_parameters` resolves a vehicle, a sensor specification and a
:class:`.robust_config.RobustConfig` (with the pose block or without it) into a
:class:`RobustParams`: NamedTuples of scalars and small tuples (and the NIS bounds' table), read
by the kernels of :mod:`.robust_transition`, :mod:`.sigma_points`, :mod:`.robust_policy` and
:mod:`.ukf_sample`. The vehicle constants are the EKF's :class:`.paper_model.ModelParams` (the
robust model's constants beyond the paper's are :class:`TireParams`); R,
P_0 and the process-noise intensities are the EKF's (:func:`.ekf_params.noise_matrices` of the
config's ``base``), as are the policy settings (:class:`.ekf_params.PolicyParams`).
"""

from __future__ import annotations

import dataclasses
import math
from statistics import NormalDist
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.estimators.adaptive import (
    EXCITATION_MIN_SPEED,
    FRICTION_PRIOR_STD,
    FRICTION_RATE,
    FRICTION_STEADY,
    MIN_LATERAL_ACCEL,
    MIN_UTILISATION,
    MIN_YAW_ACCEL,
    STIFFNESS_PRIOR_STD,
    STIFFNESS_RATE,
    YAW_INERTIA_PRIOR_STD,
    YAW_INERTIA_RATE,
    AdaptationConfig,
)
from sideslip.estimators.ekf_params import (
    MAX_SUBSTEP,
    SUBSTEP_STABILITY,
    PolicyParams,
    noise_matrices,
    policy_parameters,
)
from sideslip.estimators.gnss import pose_noise
from sideslip.estimators.paper_model import ModelParams, PaperModel, model_parameters
from sideslip.estimators.robust_config import (
    INFLATION_MAX,
    INIT_HEADING_STD,
    INIT_POSITION_STD,
    NIS_QUANTILE,
    NIS_WINDOW,
    SIGMA_ALPHA,
    SIGMA_BETA,
    SIGMA_KAPPA,
    STALE_FIX_AGE,
    RobustConfig,
)
from sideslip.estimators.robust_model import (
    MAGIC_CURVATURE,
    MAGIC_SHAPE,
    MU_MAX,
    MU_MIN,
    PACEJKA_LOAD,
    SCALE_MAX,
    SCALE_MIN,
    STIFFNESS_EXPONENT,
    YAW_INERTIA_MAX,
    YAW_INERTIA_MIN,
    RobustModel,
)
from sideslip.estimators.sigma_points import SigmaWeights
from sideslip.params.noise import NoiseSpec
from sideslip.params.vehicle import VehicleParams
from sideslip.physics.loads import vertical_loads

Quad = tuple[float, float, float, float]
Triple = tuple[float, float, float]


class TireParams(NamedTuple):
    """The robust model's tire options (:class:`.robust_model.ModelOptions` and the constants
    of :mod:`.robust_model`) as scalars.

    ``magic``: the Magic-Formula curve (else Dugoff's) with ``shape`` and ``curvature``;
    ``load``: 0 constant, 1 power law of ``exponent``, 2 sin-atan of ``pacejka`` (normalised by
    ``pacejka_norm`` = sin(2 atan(1 / pacejka))); ``axle``: the axle mean of the load factors;
    ``follow``: the relaxation length follows the stiffness; the clips of the stiffness scales,
    of mu and of the yaw-inertia scale; ``nominal_load`` Fz0 per tire [N].
    """

    magic: bool
    shape: float
    curvature: float
    load: int
    exponent: float
    pacejka: float
    pacejka_norm: float
    axle: bool
    follow: bool
    scale_min: float
    scale_max: float
    mu_min: float
    mu_max: float
    yaw_inertia_min: float
    yaw_inertia_max: float
    nominal_load: Quad


class LayoutParams(NamedTuple):
    """The state layout (:class:`.robust_model.Layout`): size ``n``, whether the pose and the
    parameter blocks are states, the indices of psi (X, Y follow), of ln mu (ln k_f, ln k_r
    follow) and of ln s_Iz (-1: absent), and the parameter block's size."""

    n: int
    pose: bool
    adapt: bool
    heading: int
    log_mu: int
    log_yaw_inertia: int
    n_params: int


class AdaptParams(NamedTuple):
    """The parameter block's random walks, priors, bounds and excitation gates
    (:class:`.adaptive.AdaptationConfig` and the constants of :mod:`.adaptive`): intensities
    squared [1/s], prior variances, the bounds of [ln mu, ln k_f, ln k_r, ln s_Iz], and the
    gates' thresholds (SI units)."""

    q_stiffness: float
    q_friction: float
    q_yaw_inertia: float
    prior_stiffness: float
    prior_friction: float
    prior_yaw_inertia: float
    lo: Quad
    hi: Quad
    min_speed: float
    min_lateral_accel: float
    min_utilisation: float
    max_stiffness_utilisation: float
    yaw_gate: bool
    max_yaw_accel: float
    friction_steady: bool
    min_yaw_accel: float


class NoiseParams(NamedTuple):
    """Q's intensities (``q_const`` (8,), ``q_load`` per Fz^2 and the pose's random walks,
    squared), diag R (4,) and P_0 (8,), the pose fixes' R and P_0 (3,), the age [s] of a
    held fix's extra variance (:data:`.robust_config.STALE_FIX_AGE`), and the inputs' noise
    that Q takes in (:func:`.robust_transition.input_columns`): ``input_std`` the white noise
    of the steer angle [rad], a_x and a_y [m/s^2] (zeros: none), ``load_per_accel`` dFz/da_x
    and dFz/da_y of the four tires [kg] (paper Eq 1, :func:`.physics.loads.vertical_loads`)."""

    q_const: tuple[float, ...]
    q_load: float
    q_heading: float
    q_position: float
    r_diag: Quad
    p0_diag: tuple[float, ...]
    pose_r: Triple
    pose_p0: Triple
    stale_age: float
    input_std: Triple
    load_per_accel: tuple[Quad, Quad]


class SigmaParams(NamedTuple):
    """The sigma points' scale and weights (:class:`.sigma_points.SigmaWeights`): centre and other
    points' mean and covariance weights."""

    scale: float
    wm0: float
    wm1: float
    wc0: float
    wc1: float


class MonitorParams(NamedTuple):
    """The NIS divergence monitor: on/off, the window [samples], the largest inflation, and
    the chi-square bound of every summed dof 0 .. 7 window (``bounds``;
    :data:`.robust_config.NIS_WINDOW`)."""

    on: bool
    window: int
    inflation_max: float
    bounds: NDArray[np.float64]


class RobustParams(NamedTuple):
    """Everything the robust filter's kernels read (:func:`robust_parameters`)."""

    model: ModelParams
    tire: TireParams
    layout: LayoutParams
    adapt: AdaptParams
    noise: NoiseParams
    sigma: SigmaParams
    monitor: MonitorParams
    policy: PolicyParams
    max_substep: float


def chi2_quantile(dof: float, quantile: float) -> float:
    """The ``quantile`` of chi-square with ``dof`` degrees of freedom (Wilson-Hilferty)."""
    zq = NormalDist().inv_cdf(quantile)
    c = 2.0 / (9.0 * dof)
    return dof * (1.0 - c + zq * math.sqrt(c)) ** 3


def nis_window(rate: float) -> int:
    """The NIS window [samples] at ``rate`` [Hz]: :data:`.robust_config.NIS_WINDOW` seconds, at
    least 5."""
    return max(5, int(round(NIS_WINDOW * rate)))


def resolved_model(vehicle: VehicleParams, config: RobustConfig,
                   with_pose: bool) -> tuple[RobustModel, RobustConfig]:
    """The model a filter of ``config`` runs and the settings it runs with: with the pose block
    when ``with_pose`` (and ``config`` uses it) ``config`` itself, else
    :meth:`.RobustConfig.without_pose`."""
    pose = bool(with_pose and config.use_gnss and config.model.pose)
    cfg = config if pose else config.without_pose()
    options = dataclasses.replace(cfg.model, pose=pose, adaptive_yaw_inertia=bool(
        cfg.model.adaptive and cfg.adaptation.yaw_inertia))
    return RobustModel.build(vehicle, options), cfg


def _quad(values: NDArray[np.float64] | list[float]) -> Quad:
    a, b, c, d = (float(v) for v in values)
    return a, b, c, d


def _tire(model: RobustModel) -> TireParams:
    opt = model.options
    return TireParams(
        magic=opt.lateral_curve == "magic", shape=MAGIC_SHAPE, curvature=MAGIC_CURVATURE,
        load=("constant", "power", "pacejka").index(opt.stiffness_load),
        exponent=STIFFNESS_EXPONENT, pacejka=PACEJKA_LOAD,
        pacejka_norm=math.sin(2.0 * math.atan(1.0 / PACEJKA_LOAD)),
        axle=opt.stiffness_split == "axle", follow=opt.relaxation_follows_stiffness,
        scale_min=SCALE_MIN, scale_max=SCALE_MAX, mu_min=MU_MIN, mu_max=MU_MAX,
        yaw_inertia_min=YAW_INERTIA_MIN, yaw_inertia_max=YAW_INERTIA_MAX,
        nominal_load=_quad(model.nominal_load))


def _adapt(model: RobustModel, ad: AdaptationConfig) -> AdaptParams:
    lo, hi = model.parameter_bounds()
    pad = [0.0] * (4 - lo.size)
    return AdaptParams(
        q_stiffness=STIFFNESS_RATE ** 2, q_friction=FRICTION_RATE ** 2,
        q_yaw_inertia=YAW_INERTIA_RATE ** 2, prior_stiffness=STIFFNESS_PRIOR_STD ** 2,
        prior_friction=FRICTION_PRIOR_STD ** 2, prior_yaw_inertia=YAW_INERTIA_PRIOR_STD ** 2,
        lo=_quad([*lo, *pad]), hi=_quad([*hi, *pad]), min_speed=EXCITATION_MIN_SPEED,
        min_lateral_accel=MIN_LATERAL_ACCEL, min_utilisation=MIN_UTILISATION,
        max_stiffness_utilisation=ad.max_stiffness_utilisation,
        yaw_gate=math.isfinite(ad.max_yaw_accel), max_yaw_accel=ad.max_yaw_accel,
        friction_steady=FRICTION_STEADY, min_yaw_accel=MIN_YAW_ACCEL)


def input_noise(vehicle: VehicleParams, noise: NoiseSpec,
                on: bool) -> tuple[Triple, tuple[Quad, Quad]]:
    """The inputs' noise of :class:`NoiseParams`: the std of the steer angle, a_x and a_y
    (``noise``'s white noise; zeros unless ``on``) and dFz/da_x, dFz/da_y (Eq 1 is linear in
    the accelerations: the difference of the loads at a unit acceleration and at rest)."""
    rest = vertical_loads(0.0, 0.0, vehicle)
    per_ax = _quad(vertical_loads(1.0, 0.0, vehicle) - rest)
    per_ay = _quad(vertical_loads(0.0, 1.0, vehicle) - rest)
    std = (float(noise.steer_std), float(noise.accel_std), float(noise.accel_std)) if on \
        else (0.0, 0.0, 0.0)
    return std, (per_ax, per_ay)


def robust_parameters(vehicle: VehicleParams, noise: NoiseSpec | None = None,
                      config: RobustConfig | None = None, *, vx_source: str = "wheels",
                      with_pose: bool = True, rate: float = 100.0) -> RobustParams:
    """The robust filter's kernel parameters.

    Parameters
    ----------
    vehicle : VehicleParams
    noise : NoiseSpec, optional
        Sensor noise (R of the vehicle outputs and of the pose fixes); default ``NoiseSpec()``.
    config : RobustConfig, optional
        Default ``RobustConfig()``.
    vx_source : {"wheels", "vx"}
        Where the measured Vx comes from (sets its R).
    with_pose : bool
        The pose block, when ``config`` uses it (:func:`resolved_model`).
    rate : float
        Sample rate [Hz], which sizes the NIS window.
    """
    noise = NoiseSpec() if noise is None else noise
    model, cfg = resolved_model(vehicle, RobustConfig() if config is None else config, with_pose)
    lay, base = model.layout, cfg.base
    r, p0, q_const, q_load = noise_matrices(vehicle, noise, base, vx_source)
    if np.count_nonzero(r - np.diag(np.diag(r))) or np.count_nonzero(p0 - np.diag(np.diag(p0))):
        raise SideslipError("the robust filter needs a diagonal R and P0")  # pragma: no cover
    pose_var = pose_noise(noise, heading_floor=cfg.heading_floor,
                          position_floor=cfg.position_floor) ** 2
    extra = np.array([INIT_HEADING_STD, INIT_POSITION_STD, INIT_POSITION_STD])
    hv, xv, yv = (float(v) for v in pose_var)
    h0, x0, y0 = (float(v) for v in pose_var + extra ** 2)
    weights = SigmaWeights.merwe(lay.n, SIGMA_ALPHA, SIGMA_BETA, SIGMA_KAPPA)
    input_std, load_per_accel = input_noise(vehicle, noise, cfg.input_noise)
    w = nis_window(rate)
    bounds = np.zeros(7 * w + 1)
    for dof in range(1, bounds.size):
        bounds[dof] = chi2_quantile(float(dof), NIS_QUANTILE)
    return RobustParams(
        model=model_parameters(PaperModel.from_vehicle(vehicle)), tire=_tire(model),
        layout=LayoutParams(n=lay.n, pose=lay.has_pose, adapt=lay.adaptive,
                            heading=lay.heading, log_mu=lay.log_mu,
                            log_yaw_inertia=lay.log_yaw_inertia, n_params=lay.n_params),
        adapt=_adapt(model, cfg.adaptation),
        noise=NoiseParams(
            q_const=tuple(float(v) for v in q_const), q_load=q_load,
            q_heading=cfg.heading_noise ** 2, q_position=cfg.position_noise ** 2,
            r_diag=_quad(np.diag(r)), p0_diag=tuple(float(v) for v in np.diag(p0)),
            pose_r=(hv, xv, yv), pose_p0=(h0, x0, y0), stale_age=STALE_FIX_AGE,
            input_std=input_std, load_per_accel=load_per_accel),
        sigma=SigmaParams(scale=weights.scale, wm0=float(weights.mean[0]),
                          wm1=float(weights.mean[1]), wc0=float(weights.cov[0]),
                          wc1=float(weights.cov[1])),
        monitor=MonitorParams(on=cfg.nis_monitor, window=w, inflation_max=INFLATION_MAX,
                              bounds=bounds),
        policy=policy_parameters(base),
        max_substep=min(MAX_SUBSTEP, SUBSTEP_STABILITY / model.omega_max))
