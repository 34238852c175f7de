"""Every filter's inputs and outputs, written once: a recording as the arrays a filter runs on
(Vx source, availability mask, held inputs, interval means), and a filter's per-sample arrays
as :class:`~sideslip.estimates.Estimates` (:func:`estimate_columns`, :func:`ekf_estimates`,
:func:`robust_estimates`). The columns: docs/estimator.md, "Outputs".
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.estimates import Estimates
from sideslip.estimators.beta_budget import BudgetCarry, beta_variance
from sideslip.estimators.ekf_params import LOW_SPEED_BETA_STD, MIN_LOAD, EkfConfig
from sideslip.estimators.ekf_sample import EkfOutputs
from sideslip.estimators.filter_policy import REASON_CODES
from sideslip.estimators.friction_use import friction_use
from sideslip.estimators.gnss import pose_track
from sideslip.estimators.robust_config import BetaTerms, RobustConfig, RobustReason
from sideslip.estimators.robust_model import (
    MU_MAX,
    MU_MIN,
    SCALE_MAX,
    SCALE_MIN,
    YAW_INERTIA_MAX,
    YAW_INERTIA_MIN,
    Layout,
    RobustModel,
    split_exponent,
)
from sideslip.estimators.robust_state import RobustInputs
from sideslip.estimators.sigma_points import SigmaWeights
from sideslip.estimators.state import FY, FY_LEFT, FY_RIGHT, FZ, N_OUTPUTS, N_STATES, Input, State
from sideslip.estimators.ukf_carry import FilterRun
from sideslip.params.noise import NoiseSpec
from sideslip.params.vehicle import VehicleParams
from sideslip.physics.kinematics import sideslip_angle, slip_angles, speed_from_rear_wheels
from sideslip.physics.loads import vertical_loads
from sideslip.physics.wheels import WHEELS
from sideslip.recording import Recording

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

class FilterColumns(Protocol):
    """The per-sample mode of a filter's outputs that every estimate reports."""

    @property
    def active(self) -> BoolArray: ...
    @property
    def valid(self) -> BoolArray: ...
    @property
    def nis(self) -> Array: ...
    @property
    def reason(self) -> NDArray[Any]: ...


#: Availability channels of a recording, in output order (1 = usable, 0 = masked).
AVAILABILITY_CHANNELS: tuple[str, ...] = ("avail_yaw_rate", "avail_vx", "avail_ax", "avail_ay")


def vx_source(recording: Recording) -> str:
    """Where a filter's measured Vx comes from: ``"wheels"`` (Eq 5) or the ``vx`` channel."""
    if recording.has("omega_rl", "omega_rr"):
        return "wheels"
    if recording.has("vx"):
        return "vx"
    raise SideslipError(f"{recording.source}: missing channel 'omega_rl'/'omega_rr' "
                        "(rear wheel speeds) or 'vx' (the filter needs a measured Vx)")


def measured_vx(recording: Recording, source: str, vehicle: VehicleParams) -> Array:
    """The measured Vx [m/s] of ``recording`` from ``source`` (:func:`vx_source`)."""
    if source == "wheels":
        return speed_from_rear_wheels(recording["omega_rl"], recording["omega_rr"],
                                      vehicle.tires.wheel_radius)
    return np.asarray(recording["vx"], dtype=np.float64)


def availability(recording: Recording) -> BoolArray:
    """Mask (n, 4) of the outputs [r, Vx, ax, ay] a recording measures at each sample.

    From the optional channels ``gap`` (> 0.5: nothing available) and ``avail_yaw_rate``,
    ``avail_vx``, ``avail_ax``, ``avail_ay`` (< 0.5: that output masked); all True without them.
    """
    n = len(recording)
    avail = np.ones((n, N_OUTPUTS), dtype=bool)
    for i, name in enumerate(AVAILABILITY_CHANNELS):
        if name in recording:
            avail[:, i] = recording[name] > 0.5
    if "gap" in recording:
        avail &= ~(recording["gap"] > 0.5)[:, None]
    return avail


def interval_mean(values: Array) -> Array:
    """The input over each sample interval (t_(k-1), t_k]: (v_(k-1) + v_k) / 2 (n,), the
    first sample's own value for the first.

    The trapezoid of a first-order hold (Franklin, Powell and Workman, *Digital Control of
    Dynamic Systems*, 3rd ed., 1998, sec. 6.3.2): unlike the end value it does not lead the
    car by half a sample (docs/estimator.md, "Discretisation").
    """
    out = np.array(values, dtype=float)
    if out.size > 1:
        out[1:] = 0.5 * (out[1:] + out[:-1])
    return out


def hold_last(values: Array, ok: BoolArray) -> Array:
    """``values`` with every sample where ``ok`` is False replaced by the last one where it is
    True (samples before the first True keep their own value)."""
    if ok.all():
        return values
    idx = np.where(ok, np.arange(values.size), 0)
    np.maximum.accumulate(idx, out=idx)
    first = int(np.argmax(ok)) if ok.any() else values.size
    idx[:first] = np.arange(first)
    return values[idx]


def input_vector(steer: Any, ax: Any, ay: Any, vehicle: VehicleParams) -> Array:
    """u = [delta, Fz (Eq 1 from the measured ax, ay)], shape (..., 5)."""
    steer = np.asarray(steer, dtype=float)
    fz = vertical_loads(ax, ay, vehicle)
    return np.concatenate([steer[..., None], fz], axis=-1)


def measurement_vector(yaw_rate: Any, vx: Any, ax: Any, ay: Any) -> Array:
    """z = [r, Vx, ax, ay], shape (..., 4)."""
    return np.stack(np.broadcast_arrays(*(np.asarray(v, dtype=float)
                                          for v in (yaw_rate, vx, ax, ay))), axis=-1)


def robust_inputs(recording: Recording, vehicle: VehicleParams, source: str,
                  pose: bool) -> RobustInputs:
    """What the robust filter reads of ``recording``: t, u over each interval and at each
    sample, z, the pose fixes (``pose``; else None) and the availability (n, 4), Vx from
    ``source``; the steer held through a ``gap``, ax, ay and the measurements where masked."""
    vx = measured_vx(recording, source, vehicle)
    track = pose_track(recording) if pose else None
    avail = availability(recording)
    steer = recording["steer"]
    if "gap" in recording:
        steer = hold_last(steer, ~(recording["gap"] > 0.5))
    r, vx = hold_last(recording["yaw_rate"], avail[:, 0]), hold_last(vx, avail[:, 1])
    ax, ay = hold_last(recording["ax"], avail[:, 2]), hold_last(recording["ay"], avail[:, 3])
    return RobustInputs(recording.t,
                        input_vector(interval_mean(steer), interval_mean(ax), interval_mean(ay),
                                     vehicle),
                        input_vector(steer, ax, ay, vehicle), measurement_vector(r, vx, ax, ay),
                        track, avail)


def reported_beta(xs: Array, active: BoolArray, steer: Array, vehicle: VehicleParams) -> Array:
    """beta = atan2(Vy, Vx) of the states (n, >= 3) while running, the kinematic
    atan(b tan(delta)/L) of the steer angle while parked [rad]."""
    body = vehicle.body
    beta_kin = np.arctan(body.cg_to_rear_axle * np.tan(steer) / vehicle.wheelbase)
    return np.asarray(np.where(active, sideslip_angle(xs[:, State.VX], xs[:, State.VY]),
                               beta_kin), dtype=np.float64)


def estimate_columns(t: Array, u: Array, xs: Array, std: Array, fy_cross: Array,
                     beta: Array, beta_std: Array, out: FilterColumns, vehicle: VehicleParams,
                     accel_std: float, min_load: float,
                     split_exponent: float = 0.0) -> dict[str, Array]:
    """The columns every filter's estimates have.

    Parameters
    ----------
    t : ndarray, shape (n,)
    u : ndarray, shape (n, 5)
        The inputs at each sample (the reported loads and slip angles).
    xs, std : ndarray, shape (n, >= 8)
        The states and their standard deviations.
    fy_cross : ndarray, shape (n, 2)
        The covariances of the front and of the rear tires' Fy (left, right) [N^2].
    beta, beta_std : ndarray, shape (n,)
        Reported beta and its std [rad].
    out : FilterColumns
        The per-sample mode: active, valid, NIS, reason.
    vehicle : VehicleParams
    accel_std, min_load : float
        Accelerometer std [m/s^2] and the lifted-wheel load [N] of the friction use.
    split_exponent : float
        The model's left/right split exponent (:func:`.friction_use.friction_use`).
    """
    body = vehicle.body
    active = out.active
    steer = u[:, Input.STEER]
    fz = u[:, FZ]
    r, vx, vy = xs[:, State.YAW_RATE], xs[:, State.VX], xs[:, State.VY]
    fy = xs[:, FY]
    alpha = slip_angles(vx, vy, r, steer, body.cg_to_front_axle, body.cg_to_rear_axle,
                        body.track_width)
    alpha = np.where(active[:, None], alpha, 0.0)
    use = friction_use(fy, std[:, FY] ** 2, fy_cross, fz, vehicle, accel_std, min_load,
                       split_exponent)
    cols: dict[str, Array] = {"t": t, "beta": beta, "beta_std": beta_std, "vx": vx,
                              "vy": vy, "yaw_rate": r}
    for i, w in enumerate(WHEELS):
        cols[f"fy_{w}"] = fy[:, i]
    cols["fx_front"] = xs[:, State.FX_FRONT]
    for i, w in enumerate(WHEELS):
        cols[f"fz_{w}"] = fz[:, i]
    for i, w in enumerate(WHEELS):
        cols[f"alpha_{w}"] = alpha[:, i]
    for w in WHEELS:
        cols[f"mu_y_{w}"] = use.pop(f"mu_y_{w}")
    cols["valid"] = out.valid.astype(float)
    cols["vx_std"] = std[:, State.VX]
    cols["vy_std"] = std[:, State.VY]
    cols["yaw_rate_std"] = std[:, State.YAW_RATE]
    cols["fx_front_std"] = std[:, State.FX_FRONT]
    cols.update(use)  # fy_<w>_std with the left/right split's error, friction use
    cols["nis"] = out.nis
    cols["reason"] = out.reason.astype(float)
    return cols


def ekf_metadata(vehicle: VehicleParams, noise: NoiseSpec, config: EkfConfig, source: str,
                 backend: str) -> dict[str, Any]:
    """The metadata of the EKF's estimates: the method, vehicle, configuration, noise, Vx
    ``source``, ``backend``, reason codes and state names."""
    return {"method": "ekf", "vehicle": vehicle.name, "config": config.as_dict(),
            "noise": dataclasses.asdict(noise), "vx_source": source, "backend": backend,
            "reason_codes": {str(k): v for k, v in REASON_CODES.items()},
            "states": [s.name.lower() for s in State]}


def ekf_estimates(t: Array, u: Array, out: EkfOutputs, vehicle: VehicleParams,
                  noise: NoiseSpec, metadata: dict[str, Any]) -> Estimates:
    """The :class:`~sideslip.estimates.Estimates` of a piece of the EKF: time ``t`` (n,) [s],
    the inputs at each sample ``u`` (n, 5) (the reported loads and slip angles), the piece's
    :class:`.ekf_sample.EkfOutputs`, and the run's :func:`ekf_metadata`.

    beta = atan2(Vy, Vx) with beta_std from P's (Vx, Vy) block while running, the kinematic
    atan(b tan(delta)/L) with :data:`.ekf_params.LOW_SPEED_BETA_STD` while parked.
    """
    active = out.active
    xs, std = out.x, out.std
    vx, vy = xs[:, State.VX], xs[:, State.VY]
    beta = reported_beta(xs, active, u[:, Input.STEER], vehicle)
    v2 = np.maximum(vx**2 + vy**2, 1e-12)
    # d beta / d(Vx, Vy) = (-Vy, Vx) / V^2
    beta_var = (vy**2 * std[:, State.VX] ** 2 - 2.0 * vx * vy * out.cross[:, 0]
                + vx**2 * std[:, State.VY] ** 2) / (v2 * v2)
    beta_std = np.where(active, np.sqrt(np.maximum(beta_var, 0.0)), LOW_SPEED_BETA_STD)
    cols = estimate_columns(t, u, xs, std, out.cross[:, 1:], beta, beta_std, out, vehicle,
                            noise.accel_std, MIN_LOAD)
    extras: dict[str, NDArray[Any]] = {"innovations": out.innovation, "state": xs,
                                       "used": out.used, "rejected": out.rejected}
    if out.covariance.shape[0] == t.size:
        extras["covariance"] = out.covariance
        extras["innovation_cov"] = out.innovation_cov
    return Estimates(columns=cols, metadata=metadata, extras=extras)


def robust_metadata(vehicle: VehicleParams, noise: NoiseSpec, config: RobustConfig,
                    layout: Layout, source: str, terms: BetaTerms,
                    weights: SigmaWeights) -> dict[str, Any]:
    """The metadata of the robust filter's estimates (with the bank, :func:`robust_estimates`
    adds ``model_bank``)."""
    return {"method": config.method, "vehicle": vehicle.name, "config": config.as_dict(),
            "noise": dataclasses.asdict(noise), "vx_source": source, "gnss": layout.has_pose,
            "states": layout.names(),
            "reason_codes": {str(int(r)): r.name.lower() for r in RobustReason},
            "beta_terms": dataclasses.asdict(terms),
            "sigma_weights": {"alpha": weights.alpha, "beta": weights.beta,
                              "kappa": weights.kappa}}


def robust_estimates(run: FilterRun, t_prev: float | None, carry: BudgetCarry, *,
                     vehicle: VehicleParams, noise: NoiseSpec, config: RobustConfig,
                     model: RobustModel, terms: BetaTerms,
                     metadata: dict[str, Any]) -> tuple[Estimates, BudgetCarry]:
    """The :class:`~sideslip.estimates.Estimates` of a piece of the robust filter, beta_std
    from :mod:`.beta_budget` with ``terms``, and the budget's carry to the next piece
    (``t_prev``: the previous piece's last time, None for the first; ``carry``:
    :data:`.beta_budget.BUDGET_START` for the first); ``metadata``: the run's
    :func:`robust_metadata`."""
    veh, cfg, lay = vehicle, config, model.layout
    t, u, xs, ps, active = run.t, run.u, run.xs, run.ps, run.active
    std = np.sqrt(np.maximum(np.einsum("nii->ni", ps), 0.0))
    beta = reported_beta(xs, active, u[:, Input.STEER], veh)
    beta_var, carry = beta_variance(run, beta, t_prev, carry, config=cfg, layout=lay,
                                    terms=terms, mass=model.mass)
    beta_std = np.where(active, np.sqrt(np.maximum(beta_var, 0.0)), LOW_SPEED_BETA_STD)
    cols = estimate_columns(t, u, xs, std, ps[:, FY_LEFT, FY_RIGHT], beta, beta_std, run,
                            veh, noise.accel_std, MIN_LOAD,
                            split_exponent(model.options))
    if lay.adaptive:
        cols["friction_est"] = np.clip(np.exp(xs[:, lay.log_mu]), MU_MIN, MU_MAX)
        cols["stiffness_scale_front"] = np.clip(np.exp(xs[:, lay.log_stiffness_front]),
                                                SCALE_MIN, SCALE_MAX)
        cols["stiffness_scale_rear"] = np.clip(np.exp(xs[:, lay.log_stiffness_rear]),
                                               SCALE_MIN, SCALE_MAX)
    if lay.log_yaw_inertia >= 0:
        cols["yaw_inertia_scale"] = np.clip(np.exp(xs[:, lay.log_yaw_inertia]),
                                            YAW_INERTIA_MIN, YAW_INERTIA_MAX)
    extras = {"innovations": run.innov, "innovation_cov": run.s_all,
              "state": xs[:, :N_STATES], "covariance": ps[:, :N_STATES, :N_STATES],
              "augmented_state": xs, "augmented_covariance": ps,
              "pose_innovations": run.pose_innov, "nis_dof": run.dof,
              "log_likelihood": run.loglik, "excitation": run.exc.astype(float)}
    if run.bank_weight is not None:
        cols["adaptive_probability"] = run.bank_weight
        metadata = {**metadata, "model_bank": True}
    if run.bank_diff is not None:
        # the adaptive filter's (Vx, Vy) less the twin's: with w, the spread of the bank
        extras["bank_difference"] = run.bank_diff
    return Estimates(columns=cols, metadata=metadata, extras=extras), carry
