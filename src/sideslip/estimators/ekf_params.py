"""The EKF's settings and the typed parameters its kernels take.

:class:`EkfConfig` is what a user sets; :func:`ekf_parameters` resolves it, the vehicle and the
sensor specification into an :class:`EkfParams` for the kernels (:mod:`.ekf_sample`): the model
constants (:class:`.paper_model.ModelParams`), the per-sample policy (:class:`PolicyParams`,
:mod:`.filter_policy`), and Q, R, P_0 (:mod:`.tuning`; R and P_0 diagonal). What the settings
do and why their defaults: docs/estimator.md ("Covariance and tuning", "Measurement
availability, gating, gaps", "Low speed").
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from sideslip.errors import SideslipError
from sideslip.estimators.paper_model import ModelParams, PaperModel, model_parameters
from sideslip.estimators.tuning import (
    initial_covariance,
    measurement_noise,
    process_noise_intensity,
    wheel_speed_vx_std,
)
from sideslip.params._checks import check_positive
from sideslip.params.noise import NoiseSpec
from sideslip.params.vehicle import VehicleParams

#: Where the EKF's measured Vx comes from: the rear wheel speeds (Eq 5) or a ``vx`` channel.
VX_SOURCES: tuple[str, ...] = ("wheels", "vx")


@dataclass(frozen=True, slots=True, kw_only=True)
class EkfConfig:
    """Settings of :class:`PaperEKF`: low-speed handling, gating, discretisation, Q/R budget.

    Parameters
    ----------
    min_speed : float
        Measured Vx below which the filter parks [m/s] (module docstring).
    speed_hysteresis : float
        The filter restarts above ``min_speed + speed_hysteresis`` [m/s].
    settle_time : float
        Time after a (re)start during which samples are flagged ``valid = 0`` [s].
    gate_sigma : float
        Innovation gate: an output with |nu_i|/sqrt(S_ii) above this is rejected for the sample
        [-]; 0 disables the gate (module docstring: 5 sigma is one false alarm per ~1.2 h at
        4 outputs x 100 Hz).
    max_outlier_time : float
        Consecutive rejections of one output lasting longer than this reset the filter [s].
    max_blind_time : float
        Prediction without any accepted measurement for longer than this parks the filter [s].
    gap_force_noise : float
        Process noise on each Fy during a gap, as ``tire_force_noise`` [1/sqrt(s)]: the inputs
        are held there, so the forces may drift anywhere within the grip (module docstring).
    max_substep : float
        Longest sub-step of the process model [s] (:func:`.paper_model.substep_count`).
    substep_stability : float
        Bound on h * omega_max of a sub-step [-] (explicit part stable below 2).
    yaw_accel_noise : float
        Process noise on r [rad/s^2 per sqrt(Hz)] (:mod:`.tuning`).
    body_accel_noise : float
        Process noise on Vx and Vy [m/s^2 per sqrt(Hz)].
    longitudinal_jerk : float
        Random-walk intensity of Fx_front as an acceleration drift [m/s^3 per sqrt(Hz)]
        (times the mass).
    tire_force_noise : float
        Process noise on each Fy as a fraction of mu Fz per sqrt(s) [1/sqrt(s)].
    yaw_rate_floor, vx_floor, accel_floor : float
        Model-output floors added in quadrature to the sensor noise in R [rad/s], [m/s], [m/s^2].
    vx_channel_std : float
        std of a direct ``vx`` channel, used when the log has no wheel speeds [m/s].
    init_vy_std, init_fy_std, init_fx_std : float
        Initial standard deviations of Vy [m/s], each Fy [N] and Fx_front [N].
    low_speed_beta_std : float
        beta_std reported for parked samples [rad].
    min_load : float
        Loads below this give mu_y = 0 (a lifted wheel) [N].
    full_covariance_max_samples : int
        ``run`` stores the per-sample ``covariance`` (n, 8, 8) and ``innovation_cov`` (n, 4, 4)
        extras only for recordings of at most this many samples (640 B per sample; a 1-hour
        100 Hz log would need 230 MB); longer runs keep the standard deviations and the
        innovations only. 0: never store them.
    """

    min_speed: float = 3.0
    speed_hysteresis: float = 0.5
    settle_time: float = 0.25
    gate_sigma: float = 5.0
    max_outlier_time: float = 0.2
    max_blind_time: float = 1.0
    gap_force_noise: float = 1.0
    max_substep: float = 0.01
    substep_stability: float = 0.5
    yaw_accel_noise: float = 0.02
    body_accel_noise: float = 0.05
    longitudinal_jerk: float = 2.0
    tire_force_noise: float = 0.05
    yaw_rate_floor: float = math.radians(0.05)
    vx_floor: float = 0.01
    accel_floor: float = 0.05
    vx_channel_std: float = 0.05
    init_vy_std: float = 0.3
    init_fy_std: float = 1000.0
    init_fx_std: float = 500.0
    low_speed_beta_std: float = math.radians(2.0)
    min_load: float = 50.0
    full_covariance_max_samples: int = 100_000

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            check_positive("EkfConfig", f.name, getattr(self, f.name), allow_zero=True)
        for name in ("min_speed", "max_substep", "substep_stability", "vx_floor",
                     "accel_floor", "yaw_rate_floor"):
            if getattr(self, name) <= 0:
                raise ValueError(f"EkfConfig.{name} must be > 0")
        if self.substep_stability >= 2.0:
            raise ValueError("EkfConfig.substep_stability must be < 2 (explicit part unstable)")
        if not isinstance(self.full_covariance_max_samples, int):
            raise ValueError("EkfConfig.full_covariance_max_samples must be an integer")

    def as_dict(self) -> dict[str, float]:
        """The settings as a plain dict (for metadata)."""
        return {f.name: float(getattr(self, f.name)) for f in dataclasses.fields(self)}


class PolicyParams(NamedTuple):
    """The per-sample policy's settings (:mod:`.filter_policy`): the :class:`EkfConfig`
    fields of the same names [m/s, s, -], and ``restart_speed`` = ``min_speed +
    speed_hysteresis`` [m/s]."""

    min_speed: float
    restart_speed: float
    settle_time: float
    gate_sigma: float
    max_outlier_time: float
    max_blind_time: float


class EkfParams(NamedTuple):
    """Everything the EKF's kernels read (:func:`ekf_parameters`).

    Parameters
    ----------
    model : ModelParams
    policy : PolicyParams
    max_substep : float
        Longest sub-step h_max [s]: min(``max_substep``, ``substep_stability`` / omega_max).
    q_const : tuple of 8 float
        Process-noise intensities (:func:`.tuning.process_noise_intensity`; Fy entries unused).
    q_load, q_load_gap : float
        Fy intensity per Fz^2 [1/s], while measuring and during a gap (``gap_force_noise``).
    r_diag, p0_diag : tuple of 4, 8 float
        diag R, diag P_0 (SI units squared).
    low_speed_beta_std : float
        beta_std of a parked sample [rad].
    """

    model: ModelParams
    policy: PolicyParams
    max_substep: float
    q_const: tuple[float, ...]
    q_load: float
    q_load_gap: float
    r_diag: tuple[float, float, float, float]
    p0_diag: tuple[float, ...]
    low_speed_beta_std: float


def policy_parameters(config: EkfConfig) -> PolicyParams:
    """The policy settings of an :class:`EkfConfig`."""
    return PolicyParams(min_speed=config.min_speed,
                        restart_speed=config.min_speed + config.speed_hysteresis,
                        settle_time=config.settle_time, gate_sigma=config.gate_sigma,
                        max_outlier_time=config.max_outlier_time,
                        max_blind_time=config.max_blind_time)


def vx_std(vehicle: VehicleParams, noise: NoiseSpec, config: EkfConfig, vx_source: str) -> float:
    """std of the measured Vx [m/s]: from the wheel speeds (Eq 5) or ``vx_channel_std``."""
    if vx_source not in VX_SOURCES:
        raise SideslipError(f"vx_source must be 'wheels' or 'vx', got {vx_source!r}")
    return wheel_speed_vx_std(noise, vehicle) if vx_source == "wheels" else config.vx_channel_std


class NoiseMatrices(NamedTuple):
    """R (4, 4), P_0 (8, 8) and Q's intensities (q_const (8,), q_load) (:mod:`.tuning`)."""

    r: np.ndarray
    p0: np.ndarray
    q_const: np.ndarray
    q_load: float


def noise_matrices(vehicle: VehicleParams, noise: NoiseSpec, config: EkfConfig,
                   vx_source: str = "wheels") -> NoiseMatrices:
    """R, P_0 and Q's intensities for a vehicle, sensor specification and configuration."""
    cfg = config
    std = vx_std(vehicle, noise, cfg, vx_source)
    r = measurement_noise(noise, std, yaw_rate_floor=cfg.yaw_rate_floor, vx_floor=cfg.vx_floor,
                          accel_floor=cfg.accel_floor)
    p0 = initial_covariance(vehicle, noise, std, yaw_rate_floor=cfg.yaw_rate_floor,
                            vx_floor=cfg.vx_floor, init_vy_std=cfg.init_vy_std,
                            init_fy_std=cfg.init_fy_std, init_fx_std=cfg.init_fx_std)
    q_const, q_load = process_noise_intensity(
        vehicle, yaw_accel_noise=cfg.yaw_accel_noise, body_accel_noise=cfg.body_accel_noise,
        longitudinal_jerk=cfg.longitudinal_jerk, tire_force_noise=cfg.tire_force_noise)
    return NoiseMatrices(r=r, p0=p0, q_const=q_const, q_load=float(q_load))


def ekf_parameters(vehicle: VehicleParams, noise: NoiseSpec | None = None,
                   config: EkfConfig | None = None, vx_source: str = "wheels") -> EkfParams:
    """The EKF kernels' parameters for a vehicle, sensor specification and configuration.

    Parameters
    ----------
    vehicle : VehicleParams
    noise : NoiseSpec, optional
        Sensor noise, the source of R; default ``NoiseSpec()``.
    config : EkfConfig, optional
        Default ``EkfConfig()``.
    vx_source : {"wheels", "vx"}
        Where the measured Vx comes from (sets its R).
    """
    noise = NoiseSpec() if noise is None else noise
    cfg = EkfConfig() if config is None else config
    model = PaperModel.from_vehicle(vehicle)
    r, p0, q_const, q_load = noise_matrices(vehicle, noise, cfg, vx_source)
    if np.count_nonzero(r - np.diag(np.diag(r))) or np.count_nonzero(p0 - np.diag(np.diag(p0))):
        raise SideslipError("the EKF needs a diagonal R and P0")  # pragma: no cover
    r0, r1, r2, r3 = (float(v) for v in np.diag(r))
    return EkfParams(
        model=model_parameters(model), policy=policy_parameters(cfg),
        max_substep=min(cfg.max_substep, cfg.substep_stability / model.omega_max),
        q_const=tuple(float(v) for v in q_const), q_load=q_load,
        q_load_gap=(cfg.gap_force_noise * model.friction) ** 2, r_diag=(r0, r1, r2, r3),
        p0_diag=tuple(float(v) for v in np.diag(p0)), low_speed_beta_std=cfg.low_speed_beta_std)
