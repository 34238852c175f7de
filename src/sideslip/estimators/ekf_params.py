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


#: The filter restarts above ``min_speed + SPEED_HYSTERESIS`` [m/s] (docs/estimator.md, "Low
#: speed"): a car crawling at the threshold does not restart on every sample.
SPEED_HYSTERESIS = 0.5

#: Time after a (re)start during which samples are flagged ``valid = 0`` [s]: 25 samples at
#: 100 Hz for the first measurements to settle the unmeasured states (Vy, the forces) from
#: their initial covariance; after a gap, the longest re-acquisition with the gate open.
SETTLE_TIME = 0.25

#: Consecutive rejections of one output lasting longer than this reset the filter [s]
#: (docs/estimator.md, "Measurement availability, gating, gaps"): a spike or a short fault is
#: a few samples, a run of rejections longer than 0.2 s means the filter, not the sensor, is
#: wrong.
MAX_OUTLIER_TIME = 0.2

#: Process noise on each Fy during a gap, as ``tire_force_noise`` [1/sqrt(s)] (20x it): the
#: inputs are held there, so the forces may drift anywhere within the grip (:mod:`.paper_ekf`,
#: "Gaps").
GAP_FORCE_NOISE = 1.0

#: Longest sub-step of the process model [s], and the bound on h omega_max of a sub-step [-]
#: (explicit part stable below 2; :func:`.paper_model.substep_count`).
MAX_SUBSTEP = 0.01
SUBSTEP_STABILITY = 0.5

#: Initial standard deviations of Vy [m/s], of each Fy [N] and (at least) of Fx_front [N]
#: (:mod:`.tuning`, "Initial covariance"): Vy starts from the kinematic relation, the forces
#: from the tire model at that state, both wide enough for the first samples to correct.
INIT_VY_STD = 0.3
INIT_FY_STD = 1000.0
INIT_FX_STD = 500.0

#: beta_std reported for parked samples [rad]: their beta is the kinematic one, which ignores
#: the tires, and they are ``valid = 0``.
LOW_SPEED_BETA_STD = math.radians(2.0)

#: Loads below this give mu_y = 0 (a lifted wheel) [N] (:mod:`.friction_use`).
MIN_LOAD = 50.0


@dataclass(frozen=True, slots=True, kw_only=True)
class EkfConfig:
    """Settings of :class:`PaperEKF`: low-speed threshold, gating, the Q/R budget. What no user
    tunes is a module constant with its reason (:data:`SPEED_HYSTERESIS`,
    :data:`SETTLE_TIME`, :data:`MAX_SUBSTEP`, ...).

    Parameters
    ----------
    min_speed : float
        Measured Vx below which the filter parks [m/s] (docs/estimator.md, "Low speed").
    gate_sigma : float
        Innovation gate: an output with |nu_i|/sqrt(S_ii) above this is rejected for the sample
        [-]; 0 disables the gate (docs/estimator.md: 5 sigma is one false alarm per ~1.2 h at
        4 outputs x 100 Hz).
    max_blind_time : float
        Prediction without any accepted measurement for longer than this parks the filter [s].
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
    full_covariance_max_samples : int
        ``run`` stores the per-sample ``covariance`` (n, 8, 8) and ``innovation_cov`` (n, 4, 4)
        extras only for recordings of at most this many samples (640 B per sample; a 1-hour
        100 Hz log would need 230 MB); longer runs keep the standard deviations and the
        innovations only. 0: never store them.
    """

    min_speed: float = 3.0
    gate_sigma: float = 5.0
    max_blind_time: float = 1.0
    yaw_accel_noise: float = 0.02
    body_accel_noise: float = 0.05
    longitudinal_jerk: float = 2.0
    tire_force_noise: float = 0.05
    yaw_rate_floor: float = math.radians(0.05)
    vx_floor: float = 0.01
    accel_floor: float = 0.05
    full_covariance_max_samples: int = 100_000

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            check_positive("EkfConfig", f.name, getattr(self, f.name), allow_zero=True)
        for name in ("min_speed", "vx_floor", "accel_floor", "yaw_rate_floor"):
            if getattr(self, name) <= 0:
                raise ValueError(f"EkfConfig.{name} must be > 0")
        if not isinstance(self.full_covariance_max_samples, int):
            raise ValueError("EkfConfig.full_covariance_max_samples must be an integer")

    def as_dict(self) -> dict[str, float]:
        """The settings as a plain dict (for metadata)."""
        return {f.name: float(getattr(self, f.name)) for f in dataclasses.fields(self)}


class PolicyParams(NamedTuple):
    """The per-sample policy's settings (:mod:`.filter_policy`; :class:`EkfConfig`).

    Parameters
    ----------
    min_speed : float
        Measured Vx below which a running filter parks [m/s].
    restart_speed : float
        Measured Vx above which a parked filter restarts, ``min_speed`` +
        :data:`SPEED_HYSTERESIS` [m/s].
    settle_time : float
        Time after a (re)start with ``valid = 0`` [s].
    gate_sigma : float
        Innovation gate [-]; 0: no gate.
    max_outlier_time : float
        Rejections of one output lasting longer than this reset the filter [s].
    max_blind_time : float
        Prediction without an accepted measurement for longer than this parks the filter [s].
    """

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
        Longest sub-step h_max [s]: min(:data:`MAX_SUBSTEP`, :data:`SUBSTEP_STABILITY` /
        omega_max).
    q_const : tuple of 8 float
        Process-noise intensities (:func:`.tuning.process_noise_intensity`; Fy entries unused).
    q_load, q_load_gap : float
        Fy intensity per Fz^2 [1/s], while measuring and during a gap (:data:`GAP_FORCE_NOISE`).
    r_diag : tuple of 4 float
        diag R [(rad/s)^2, (m/s)^2, (m/s^2)^2, (m/s^2)^2].
    p0_diag : tuple of 8 float
        diag P_0.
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
                        restart_speed=config.min_speed + SPEED_HYSTERESIS,
                        settle_time=SETTLE_TIME, gate_sigma=config.gate_sigma,
                        max_outlier_time=MAX_OUTLIER_TIME,
                        max_blind_time=config.max_blind_time)


def vx_std(vehicle: VehicleParams, noise: NoiseSpec, vx_source: str) -> float:
    """std of the measured Vx [m/s]: from the wheel speeds (Eq 5) or, for a direct ``vx``
    channel, the noise's ``speed_std``."""
    if vx_source not in VX_SOURCES:
        raise SideslipError(f"vx_source must be 'wheels' or 'vx', got {vx_source!r}")
    return wheel_speed_vx_std(noise, vehicle) if vx_source == "wheels" else noise.speed_std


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
    std = vx_std(vehicle, noise, vx_source)
    r = measurement_noise(noise, std, yaw_rate_floor=cfg.yaw_rate_floor, vx_floor=cfg.vx_floor,
                          accel_floor=cfg.accel_floor)
    p0 = initial_covariance(vehicle, noise, std, yaw_rate_floor=cfg.yaw_rate_floor,
                            vx_floor=cfg.vx_floor, init_vy_std=INIT_VY_STD,
                            init_fy_std=INIT_FY_STD, init_fx_std=INIT_FX_STD)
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
        max_substep=min(MAX_SUBSTEP, SUBSTEP_STABILITY / model.omega_max),
        q_const=tuple(float(v) for v in q_const), q_load=q_load,
        q_load_gap=(GAP_FORCE_NOISE * model.friction) ** 2, r_diag=(r0, r1, r2, r3),
        p0_diag=tuple(float(v) for v in np.diag(p0)), low_speed_beta_std=LOW_SPEED_BETA_STD)
