"""The paper's extended Kalman filter (Sec. 2.4): online ``step`` and batch ``run``.

The filter follows the paper's design exactly: state, input and output of Eqs 16-18, the
four-wheel model with Dugoff tires and relaxation (Eqs 2-10) as process model
(:mod:`sideslip.estimators.paper_model`), loads from the measured accelerations (Eq 1) as
inputs, the time and measurement updates of Eqs 12-13 (Joseph form, :mod:`.kalman`) and Q, R from
:mod:`.tuning`. Around it: which measurements a sample has, an innovation gate, and the
low-speed, gap and failure logic below. ``run`` has two backends that give the same numbers
(to round-off): this module's numpy loop over :meth:`PaperEKF.step`, the readable reference, and
the compiled loop of :mod:`sideslip.estimators.compiled_ekf` (numba).

Measurement availability
------------------------
Every sample carries a mask ``available`` (4,) of the outputs [r, Vx, ax, ay] that hold a real
measurement. Only available outputs enter the update (the rows of H, R and the innovation are
taken for them); with none available the sample is a prediction only. Masked measurements are
never used as measurements; where parking or a restart needs a value (r, Vx, Fx_front = m ax)
the prior state's own value stands in. ``run`` builds the mask from the recording's optional
channels ``gap`` (1: no real data at this sample, everything masked) and ``avail_yaw_rate``,
``avail_vx``, ``avail_ax``, ``avail_ay`` (0: that sensor's sample is unusable, e.g. stuck or
dropped), and holds the inputs (steer during gaps, ax/ay where masked) at their last available
value, so that no invented acceleration reaches the loads of Eq 1.

Innovation gate
---------------
Each available output i is tested on its own before the update: if
|nu_i| / sqrt(S_ii) > ``gate_sigma`` (S = H P^- H^T + R) the output is rejected for that sample
and the sample's reason is ``OUTLIER`` (it stays valid). A scalar test per output rather than one
chi-square test of the whole vector, so that a spike on one sensor does not discard the other
three. The default 5 sigma: for a consistent filter a Gaussian innovation exceeds it with
probability 5.7e-7, i.e. at 4 outputs x 100 Hz one false rejection per ~1.2 h of driving (and
at 4 sigma, 6.3e-5, one every 40 s), while a +50 deg/s gyro spike is 50 sigma and a 10 m/s^2
accelerometer spike 10 sigma. A rejected sample's loads (Eq 1, inputs) still use its
accelerations, because the prediction precedes the test; a one-sample load error only changes
the saturated part of the tire model for 1/rate s.

Policy for persistent rejection: rejections of one output on consecutive samples (samples where
it is masked neither count nor break the run) that last longer than ``max_outlier_time`` mean
that the filter, not the sensor, is wrong (a diverged state would otherwise reject the truth
forever). The filter then resets from the current sample (reason ``RESET``, ``valid = 0``,
settling again). A sensor known to be broken must be masked through ``avail_*``, not gated.

Gaps
----
A sample with no available output (``gap``, or every ``avail_*`` 0) is a prediction only, with
``valid = 0`` and reason ``GAP``. The inputs of a gap are unknown (held at their last value), so
its prediction uses the process noise ``gap_force_noise`` mu Fz per sqrt(s) on each tire force
instead of ``tire_force_noise`` (20x). Even so a held steer angle makes the prediction biased
(half a second of a 0.5 Hz, 3 deg sine steer puts r off by ~14 deg/s, 15 sigma): gating the first
measurements against it would reject the truth. So after a gap the filter *re-acquires*: for as
long as the gap lasted (at most ``settle_time``) the gate is open and samples are ``valid = 0``
with reason ``SETTLING``; a one-sample dropout costs one sample. After more than
``max_blind_time`` without any accepted measurement the open-loop prediction is not trusted at
all: the filter parks (as at low speed) and restarts from the next measured Vx above
``min_speed + speed_hysteresis``, settling again.

Low speed
---------
Slip angles and beta are 0/0 at standstill and the relaxation rate |Vx|/sigma vanishes, so the
filter only runs above ``min_speed`` (measured Vx). Below it ("parked") the state is the
steady no-slip kinematic one (r from the gyro, Vx measured, Vy = Vx b tan(delta)/L, tire forces
0, Fx_front = m ax), beta is reported as atan(b tan(delta)/L), samples are flagged
``valid = 0`` and the covariance is the initial one. The filter restarts from the current sample
once the speed exceeds ``min_speed + speed_hysteresis`` and reports ``valid = 1`` after
``settle_time``. Reversing (negative wheel speeds) is "parked" too. With Vx masked the running
filter decides on its own Vx; a parked one stays parked.

Reason codes
------------
The ``reason`` column holds a :class:`Reason` (an int). One code per sample, the first that
applies of: GAP, LOW_SPEED, RESET, SETTLING (these are the ``valid = 0`` ones), OUTLIER,
DROPOUT, OK; :func:`sideslip.estimate` then sets IMPLAUSIBLE (``valid = 0``) on a valid sample
that its physical plausibility guard rejects (:mod:`.guard`).
``Estimates.metadata["reason_codes"]`` maps code to name and :func:`reason_names` gives the
name per sample.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.estimates import Estimates
from sideslip.estimators import kalman
from sideslip.estimators.friction_use import friction_use
from sideslip.estimators.paper_model import (
    PaperModel,
    measurement,
    substep_count,
    transition,
)
from sideslip.estimators.state import (
    CROSS_PAIRS,
    FY,
    FZ,
    N_OUTPUTS,
    N_STATES,
    Input,
    Output,
    State,
)
from sideslip.estimators.tuning import (
    initial_covariance,
    measurement_noise,
    process_noise,
    process_noise_intensity,
    wheel_speed_vx_std,
)
from sideslip.params._checks import check_positive
from sideslip.params.loader import load_vehicle
from sideslip.params.noise import NoiseSpec
from sideslip.params.vehicle import VehicleParams
from sideslip.physics.dugoff import dugoff_lateral
from sideslip.physics.kinematics import sideslip_angle, slip_angles, speed_from_rear_wheels
from sideslip.physics.loads import vertical_loads
from sideslip.physics.wheels import WHEELS
from sideslip.recording import Recording

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Availability channels of a recording, in output order (1 = usable, 0 = masked).
AVAILABILITY_CHANNELS: tuple[str, ...] = ("avail_yaw_rate", "avail_vx", "avail_ax", "avail_ay")
#: Backends of :meth:`PaperEKF.run`.
BACKENDS: tuple[str, ...] = ("auto", "numpy", "numba")


def piece_backend(backend: str, rows: int) -> str:
    """The backend ``run_pieces`` runs (``"auto"``: the compiled loop), with a
    clear error for a ``backend`` or piece size ``rows`` it cannot use."""
    if backend not in BACKENDS:
        raise SideslipError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if not isinstance(rows, int) or isinstance(rows, bool) or rows < 1:
        raise SideslipError(f"rows must be a positive integer, got {rows!r}")
    return "numba" if backend == "auto" else backend


_ALL = np.ones(N_OUTPUTS, dtype=bool)
_ALL.setflags(write=False)
_NO_OUTLIERS = (0.0, 0.0, 0.0, 0.0)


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


class Reason(IntEnum):
    """Why a sample is (in)valid: the ``reason`` column of the estimates (module docstring).

    ``valid = 0``: GAP (no measurement at all in this sample: prediction only, or parked),
    LOW_SPEED (parked below ``min_speed``), RESET (numerical failure or persistent rejection:
    restarted from this sample), SETTLING (within ``settle_time`` of a (re)start).
    ``valid = 1``: OUTLIER (at least one output rejected by the gate), DROPOUT (at least one
    output masked by an ``avail_*`` channel), OK. IMPLAUSIBLE (``valid = 0``) is set on a valid
    sample that the measurements forbid by :func:`sideslip.estimate`'s guard
    (:mod:`.guard`), whatever the method; the filters never set it.
    """

    OK = 0
    LOW_SPEED = 1
    SETTLING = 2
    RESET = 3
    GAP = 4
    OUTLIER = 5
    DROPOUT = 6
    IMPLAUSIBLE = 7


#: Code -> lower-case name of every :class:`Reason` (in the estimates' metadata).
REASON_CODES: dict[int, str] = {int(r): r.name.lower() for r in Reason}


def sample_reason(any_available: bool, settled: bool, rejected: bool,
                  all_available: bool) -> Reason:
    """The reason of an updated sample, the first that applies of GAP (nothing measured),
    SETTLING, OUTLIER, DROPOUT, OK (module docstring, "Reason codes"); the robust filter's too."""
    if not any_available:
        return Reason.GAP
    if not settled:
        return Reason.SETTLING
    if rejected:
        return Reason.OUTLIER
    if not all_available:
        return Reason.DROPOUT
    return Reason.OK


def reason_names(estimates: Estimates) -> NDArray[np.str_]:
    """The reason name (``"ok"``, ``"outlier"``, ...) of every sample of ``estimates``: from
    their ``metadata["reason_codes"]`` (the robust filter's has ``"nis_alarm"`` too), else
    :data:`REASON_CODES`; ``"unknown"`` for a code neither lists."""
    given = estimates.metadata.get("reason_codes")
    codes = {int(k): str(v) for k, v in given.items()} if given else REASON_CODES
    reason = np.asarray(estimates["reason"], dtype=np.int64)
    table = np.full(max(max(codes), int(reason.max(initial=0))) + 1, "unknown", dtype=object)
    for code, name in codes.items():
        table[code] = name
    return np.asarray(table[reason], dtype=np.str_)


@dataclass(frozen=True, slots=True)
class EkfState:
    """Filter state after a sample: mean, covariance and the mode.

    Parameters
    ----------
    x : ndarray, shape (8,)
        State mean (:class:`State` indices).
    P : ndarray, shape (8, 8)
        State covariance.
    active : bool
        False while parked (low speed, or lost after a long gap).
    age : float
        Time since the filter (re)started [s].
    blind : float
        Time since the last sample with an accepted measurement [s].
    reacquire : float
        Re-acquisition time left after a gap (gate open, ``valid = 0``) [s].
    outlier_time : tuple of 4 float
        Duration of the current run of consecutive rejections of each output [s].
    """

    x: Array
    P: Array
    active: bool = True
    age: float = 0.0
    blind: float = 0.0
    reacquire: float = 0.0
    outlier_time: tuple[float, float, float, float] = field(default=_NO_OUTLIERS)


@dataclass(frozen=True, slots=True)
class StepInfo:
    """Diagnostics of one :meth:`PaperEKF.step`.

    Parameters
    ----------
    innovation : ndarray, shape (4,)
        z - h(x^-) for the outputs used in the update; 0 for masked and rejected ones.
    innovation_cov : ndarray, shape (4, 4)
        S = H P^- H^T + R on the rows and columns of the used outputs, R elsewhere (so
        ``innovation @ inv(innovation_cov) @ innovation == nis``).
    nis : float
        nu^T S^-1 nu over the used outputs (chi-square with ``used.sum()`` dof); 0 where none
        was used.
    valid : bool
        The estimate is trustworthy.
    reason : Reason
        Why it is or is not.
    substeps : int
        Sub-steps of the process model used (0 when not run).
    used : ndarray of bool, shape (4,)
        Outputs that entered the update.
    rejected : ndarray of bool, shape (4,)
        Outputs rejected by the innovation gate.
    """

    innovation: Array
    innovation_cov: Array
    nis: float
    valid: bool
    reason: Reason
    substeps: int
    used: BoolArray = field(default_factory=lambda: np.zeros(N_OUTPUTS, dtype=bool))
    rejected: BoolArray = field(default_factory=lambda: np.zeros(N_OUTPUTS, dtype=bool))


@dataclass(frozen=True, slots=True)
class RunArrays:
    """Per-sample results of a batch run, as the backends write them (one row per sample).

    Parameters
    ----------
    x : ndarray, shape (n, 8)
        State mean.
    std : ndarray, shape (n, 8)
        sqrt of the diagonal of P.
    cross : ndarray, shape (n, 3)
        The off-diagonal entries of P the outputs need, :data:`.state.CROSS_PAIRS`:
        P[Vx, Vy] (for beta_std) and P[Fy_fl, Fy_fr], P[Fy_rl, Fy_rr] (for the axle forces).
    innovation : ndarray, shape (n, 4)
    nis : ndarray, shape (n,)
    valid : ndarray of bool, shape (n,)
    reason : ndarray of int8, shape (n,)
    active : ndarray of bool, shape (n,)
    used : ndarray of bool, shape (n, 4)
        Outputs used in each sample's update.
    rejected : ndarray of bool, shape (n, 4)
        Outputs rejected by the innovation gate.
    covariance : ndarray, shape (n, 8, 8) or (0, 8, 8)
        P, when stored (``EkfConfig.full_covariance_max_samples``).
    innovation_cov : ndarray, shape (n, 4, 4) or (0, 4, 4)
        S, when stored.
    """

    x: Array
    std: Array
    cross: Array
    innovation: Array
    nis: Array
    valid: BoolArray
    reason: NDArray[np.int8]
    active: BoolArray
    used: BoolArray
    rejected: BoolArray
    covariance: Array
    innovation_cov: Array

    @classmethod
    def empty(cls, n: int, full: bool) -> RunArrays:
        """Preallocated arrays for ``n`` samples (``full``: with the covariance extras)."""
        m = n if full else 0
        return cls(x=np.empty((n, N_STATES)), std=np.empty((n, N_STATES)),
                   cross=np.empty((n, len(CROSS_PAIRS))), innovation=np.zeros((n, N_OUTPUTS)),
                   nis=np.zeros(n), valid=np.zeros(n, dtype=bool),
                   reason=np.zeros(n, dtype=np.int8), active=np.zeros(n, dtype=bool),
                   used=np.zeros((n, N_OUTPUTS), dtype=bool),
                   rejected=np.zeros((n, N_OUTPUTS), dtype=bool),
                   covariance=np.empty((m, N_STATES, N_STATES)),
                   innovation_cov=np.empty((m, N_OUTPUTS, N_OUTPUTS)))


class PaperEKF:
    """The paper's EKF for one vehicle, sensor specification and configuration.

    Parameters
    ----------
    vehicle : VehicleParams or str
        The vehicle (or a preset name / TOML path for :func:`sideslip.params.load_vehicle`).
    noise : NoiseSpec
        Sensor noise; the source of R (:mod:`.tuning`).
    config : EkfConfig
        Low-speed handling, gating, discretisation, process-noise budget.
    vx_source : {"wheels", "vx"}
        Whether measured Vx comes from the rear wheel speeds (Eq 5) or a direct channel (sets R).

    Examples
    --------
    >>> ekf = PaperEKF("punto")
    >>> u = ekf.inputs(0.0, 0.0, 0.0)
    >>> z = ekf.measurements(0.0, 15.0, 0.0, 0.0)
    >>> state = ekf.initial_state(u, z)
    >>> state, info = ekf.step(state, u, z, 0.01)
    >>> state, info = ekf.step(state, u, z, 0.01, available=[True, True, False, True])
    """

    __slots__ = ("_vehicle", "_noise", "_config", "_vx_source", "_model", "_r", "_p0",
                 "_q_const", "_q_load", "_q_load_gap", "_substeps")

    def __init__(self, vehicle: VehicleParams | str, noise: NoiseSpec | None = None,
                 config: EkfConfig | None = None, *, vx_source: str = "wheels") -> None:
        self._vehicle = load_vehicle(vehicle)
        self._noise = NoiseSpec() if noise is None else noise
        self._config = EkfConfig() if config is None else config
        if vx_source not in ("wheels", "vx"):
            raise SideslipError(f"vx_source must be 'wheels' or 'vx', got {vx_source!r}")
        self._vx_source = vx_source
        cfg, veh, nse = self._config, self._vehicle, self._noise
        self._model = PaperModel.from_vehicle(veh)
        vx_std = wheel_speed_vx_std(nse, veh) if vx_source == "wheels" else cfg.vx_channel_std
        self._r = measurement_noise(nse, vx_std, yaw_rate_floor=cfg.yaw_rate_floor,
                                    vx_floor=cfg.vx_floor, accel_floor=cfg.accel_floor)
        self._p0 = initial_covariance(veh, nse, vx_std, yaw_rate_floor=cfg.yaw_rate_floor,
                                      vx_floor=cfg.vx_floor, init_vy_std=cfg.init_vy_std,
                                      init_fy_std=cfg.init_fy_std, init_fx_std=cfg.init_fx_std)
        self._q_const, self._q_load = process_noise_intensity(
            veh, yaw_accel_noise=cfg.yaw_accel_noise, body_accel_noise=cfg.body_accel_noise,
            longitudinal_jerk=cfg.longitudinal_jerk, tire_force_noise=cfg.tire_force_noise)
        self._q_load_gap = (cfg.gap_force_noise * veh.tires.friction) ** 2
        self._substeps: dict[float, int] = {}

    # --- properties -------------------------------------------------------------------------
    @property
    def vehicle(self) -> VehicleParams:
        """The vehicle."""
        return self._vehicle

    @property
    def noise(self) -> NoiseSpec:
        """The sensor specification R is built from."""
        return self._noise

    @property
    def config(self) -> EkfConfig:
        """The configuration."""
        return self._config

    @property
    def vx_source(self) -> str:
        """Where measured Vx comes from: ``"wheels"`` or ``"vx"``."""
        return self._vx_source

    @property
    def model(self) -> PaperModel:
        """The precomputed process/measurement model constants."""
        return self._model

    @property
    def measurement_cov(self) -> Array:
        """R (4, 4) (a copy)."""
        return self._r.copy()

    @property
    def initial_cov(self) -> Array:
        """P_0 (8, 8) (a copy)."""
        return self._p0.copy()

    @property
    def process_noise_intensity(self) -> tuple[Array, float]:
        """(q_const (8,), q_load) of :func:`.tuning.process_noise_intensity` (a copy)."""
        return self._q_const.copy(), self._q_load

    def process_cov(self, u: Array, dt: float) -> Array:
        """Q_k (8, 8) for input ``u`` over ``dt`` [s]."""
        return process_noise(self._q_const, self._q_load, np.asarray(u, float)[FZ], dt)

    # --- building u and z -------------------------------------------------------------------
    def inputs(self, steer: Any, ax: Any, ay: Any) -> Array:
        """u = [delta, Fz (Eq 1 from the measured ax, ay)], shape (..., 5)."""
        steer = np.asarray(steer, dtype=float)
        fz = vertical_loads(ax, ay, self._vehicle)
        return np.concatenate([steer[..., None], fz], axis=-1)

    def measurements(self, yaw_rate: Any, vx: Any, ax: Any, ay: Any) -> Array:
        """z = [r, Vx, ax, ay], shape (..., 4)."""
        return np.stack(np.broadcast_arrays(*(np.asarray(v, dtype=float)
                                              for v in (yaw_rate, vx, ax, ay))), axis=-1)

    # --- the filter -------------------------------------------------------------------------
    def initial_state(self, u: Array, z: Array) -> EkfState:
        """State from one sample: running if its Vx >= ``min_speed``, parked otherwise.

        Running: r from the gyro, Vx measured, Vy = r (b - m a Vx^2 / (L C_r)) (the linear
        single-track model's steady state at the measured yaw rate, 0 when driving straight),
        each Fy from the Dugoff tire at that state and load, Fx_front = m ax; covariance P_0.
        """
        if not z[Output.VX] >= self._config.min_speed:
            return self._parked(u, z)
        veh, model = self._vehicle, self._model
        body = veh.body
        r, vx = float(z[Output.YAW_RATE]), float(z[Output.VX])
        c_rear_axle = 2.0 * veh.tires.cornering_stiffness_rear
        vy = r * (body.cg_to_rear_axle
                  - body.mass * body.cg_to_front_axle * vx**2 / (veh.wheelbase * c_rear_axle))
        x = np.zeros(N_STATES)
        x[State.YAW_RATE] = r
        x[State.VX] = vx
        x[State.VY] = vy
        alpha = slip_angles(vx, vy, r, float(u[Input.STEER]), body.cg_to_front_axle,
                            body.cg_to_rear_axle, body.track_width)
        x[FY] = dugoff_lateral(alpha, u[FZ], model.cornering_stiffness, model.friction)[0]
        x[State.FX_FRONT] = body.mass * float(z[Output.AX])
        return EkfState(x=x, P=self._p0.copy(), active=True, age=0.0)

    def _parked(self, u: Array, z: Array) -> EkfState:
        veh = self._vehicle
        x = np.zeros(N_STATES)
        x[State.YAW_RATE] = z[Output.YAW_RATE]
        x[State.VX] = z[Output.VX]
        x[State.VY] = (z[Output.VX] * veh.body.cg_to_rear_axle
                       * math.tan(float(u[Input.STEER])) / veh.wheelbase)
        x[State.FX_FRONT] = veh.body.mass * z[Output.AX]
        return EkfState(x=x, P=self._p0.copy(), active=False, age=0.0)

    def _no_update(self, reason: Reason, valid: bool = False) -> StepInfo:
        return StepInfo(innovation=np.zeros(N_OUTPUTS), innovation_cov=self._r.copy(), nis=0.0,
                        valid=valid, reason=reason, substeps=0)

    def _filled(self, state: EkfState, z: Array, avail: BoolArray) -> Array:
        """z with masked entries replaced by the prior's r, Vx, Fx_front/m (ay: 0).

        Only parking and restarts read these values; the update never does.
        """
        if avail.all():
            return z
        prior = np.array([state.x[State.YAW_RATE], state.x[State.VX],
                          state.x[State.FX_FRONT] / self._model.mass, 0.0])
        return np.where(avail, z, prior)

    def substeps(self, dt: float) -> int:
        """Sub-steps of the process model for a sample interval ``dt`` [s]."""
        n = self._substeps.get(dt)
        if n is None:
            n = substep_count(dt, self._model, self._config.max_substep,
                              self._config.substep_stability)
            if len(self._substeps) < 64:  # a cache for the few intervals a log has
                self._substeps[dt] = n
        return n

    def step(self, state: EkfState, u: Array, z: Array, dt: float,
             available: Any = None) -> tuple[EkfState, StepInfo]:
        """Advance the filter by one sample: predict over ``dt`` with ``u``, update with ``z``.

        Pure: ``state`` is not modified; a new :class:`EkfState` is returned.

        Parameters
        ----------
        state : EkfState
            State after the previous sample.
        u : ndarray, shape (5,)
            Input over the interval ending at this sample (:meth:`inputs`), held (paper Eq 12):
            :meth:`run` passes the mean of the interval's two samples (:func:`interval_mean`).
            Build it from the last *available* accelerations when ax or ay is masked.
        z : ndarray, shape (4,)
            Measurement of this sample (:meth:`measurements`); masked entries are ignored (they
            may be NaN).
        dt : float
            Time since the previous sample [s], > 0.
        available : array_like of bool, shape (4,), optional
            Which outputs [r, Vx, ax, ay] hold a real measurement (module docstring); default
            all.

        Returns
        -------
        EkfState, StepInfo
        """
        cfg = self._config
        avail = _ALL if available is None else np.asarray(available, dtype=bool)
        if avail.shape != (N_OUTPUTS,):
            raise SideslipError(f"available must have shape ({N_OUTPUTS},), got {avail.shape}")
        any_avail = bool(avail.any())
        z = self._filled(state, np.asarray(z, dtype=float), avail)
        vx_meas = z[Output.VX]
        if state.active:
            if not vx_meas >= cfg.min_speed:
                return self._parked(u, z), self._no_update(
                    Reason.LOW_SPEED if any_avail else Reason.GAP)
        else:
            if avail[Output.VX] and vx_meas >= cfg.min_speed + cfg.speed_hysteresis:
                return self.initial_state(u, z), self._no_update(Reason.SETTLING)
            return self._parked(u, z), self._no_update(
                Reason.LOW_SPEED if any_avail else Reason.GAP)
        n = self.substeps(dt)
        model = self._model
        x_pred, a = transition(state.x, u, dt, model, n)
        q = process_noise(self._q_const, self._q_load if any_avail else self._q_load_gap,
                          u[FZ], dt)
        p_pred = kalman.predict_covariance(state.P, a, q)
        y_pred, h = measurement(x_pred, u, model)
        nu = np.where(avail, z - y_pred, 0.0)
        s_full = kalman.innovation_covariance(p_pred, h, self._r)
        reacquiring = state.reacquire > 0.0 and any_avail
        if cfg.gate_sigma > 0.0 and not reacquiring:
            rejected = avail & (np.abs(nu) > cfg.gate_sigma * np.sqrt(np.diag(s_full)))
        else:
            rejected = np.zeros(N_OUTPUTS, dtype=bool)
        used = avail & ~rejected
        innovation = np.where(used, nu, 0.0)
        s_out = np.where(np.outer(used, used), s_full, self._r)
        outlier_time = tuple(t + dt if rej else (0.0 if use else t)
                             for t, rej, use in zip(state.outlier_time, rejected, used,
                                                    strict=True))
        if max(outlier_time) > cfg.max_outlier_time:
            return self.initial_state(u, z), self._no_update(Reason.RESET)
        if used.any():
            try:
                if used.all():
                    x, p, _, nis = kalman.update(x_pred, p_pred, innovation, h, self._r)
                else:
                    x, p, _, nis = kalman.update(x_pred, p_pred, innovation[used], h[used],
                                                 self._r[np.ix_(used, used)])
            except np.linalg.LinAlgError:
                return self.initial_state(u, z), self._no_update(Reason.RESET)
            blind = 0.0
        else:
            x, p, nis = x_pred, p_pred, 0.0
            blind = state.blind + dt
            if blind > cfg.max_blind_time:
                lost = self._parked(u, z)
                return lost, self._no_update(Reason.GAP if not any_avail else Reason.OUTLIER)
        if (not math.isfinite(nis) or not np.all(np.isfinite(x)) or not np.all(np.isfinite(p))
                or not x[State.VX] > 0.0):
            return self.initial_state(u, z), self._no_update(Reason.RESET)
        age = state.age + dt
        if not any_avail:
            reacquire = min(state.reacquire + dt, cfg.settle_time)
        else:
            reacquire = state.reacquire - dt if state.reacquire - dt > 1e-9 else 0.0
        settled = age >= cfg.settle_time and not reacquiring
        reason = sample_reason(any_avail, settled, bool(rejected.any()), bool(avail.all()))
        valid = settled and any_avail
        info = StepInfo(innovation=innovation, innovation_cov=s_out, nis=nis, valid=valid,
                        reason=reason, substeps=n, used=used, rejected=rejected)
        return EkfState(x=x, P=p, active=True, age=age, blind=blind, reacquire=reacquire,
                        outlier_time=outlier_time), info  # type: ignore[arg-type]

    # --- batch ------------------------------------------------------------------------------
    def run(self, recording: Recording, *, backend: str = "auto") -> Estimates:
        """Filter a whole recording; returns an :class:`Estimates`.

        Uses the channels steer, yaw_rate, ax, ay and either omega_rl, omega_rr (Vx by Eq 5) or
        vx, and the optional ``gap`` and ``avail_*`` channels (module docstring). The first
        sample initialises the filter (:meth:`initial_state`).

        Parameters
        ----------
        recording : Recording
        backend : {"auto", "numpy", "numba"}
            ``"numpy"`` drives :meth:`step` (the reference); ``"numba"`` the compiled loop of
            :mod:`.compiled_ekf`, also ``"auto"``. Both give the same numbers to round-off.
        """
        return next(self.run_pieces(recording, rows=max(len(recording), 1), backend=backend))

    def run_pieces(self, recording: Recording, *, rows: int = 65_536,
                   backend: str = "auto") -> Iterator[Estimates]:
        """Filter a recording piece by piece: yields the estimates of ``rows`` samples at a time.

        The filter carries over from one piece to the next, so the pieces, concatenated, are
        exactly the estimates of :meth:`run` (same numbers, not just close), while only one
        piece's results are held at a time: a long log can be estimated and written in
        bounded memory. Pieces are never stored with the full covariance extras.

        Parameters
        ----------
        recording : Recording
            As for :meth:`run`.
        rows : int
            Samples per piece (the last piece may be shorter), >= 1.
        backend : {"auto", "numpy", "numba"}
            As for :meth:`run`.
        """
        backend = piece_backend(backend, rows)
        recording.require(("steer", "yaw_rate", "ax", "ay"))
        source = vx_source(recording)
        if source != self._vx_source:
            yield from PaperEKF(self._vehicle, self._noise, self._config,
                                vx_source=source).run_pieces(recording, rows=rows,
                                                             backend=backend)
            return
        t, u_all, u_point, z_all, avail = self._filter_inputs(recording)
        n = t.size
        full = n <= rows and n <= self._config.full_covariance_max_samples
        carry: Any = None
        state: EkfState | None = None
        if backend == "numba":
            from sideslip.estimators.compiled_ekf import new_carry, run_compiled

            carry = new_carry()
        for start in range(0, n, rows):
            sl = slice(start, min(start + rows, n))
            out = RunArrays.empty(sl.stop - sl.start, full)
            if backend == "numba":
                run_compiled(self, t[sl], u_all[sl], z_all[sl], avail[sl], out, carry)
            else:
                t_prev = float(t[start - 1]) if start else None
                state = self._run_numpy(t[sl], u_all[sl], z_all[sl], avail[sl], out,
                                        state, t_prev)
            yield self._estimates(t[sl], u_point[sl], out, source, backend)

    def _filter_inputs(self, recording: Recording
                       ) -> tuple[Array, Array, Array, Array, BoolArray]:
        """Time, the inputs over each sample interval (n, 5; :func:`interval_mean`), the inputs
        at each sample (n, 5; for the reported loads and slip angles), measurements (n, 4)
        and availability (n, 4) of a recording."""
        if self._vx_source == "wheels":
            vx = speed_from_rear_wheels(recording["omega_rl"], recording["omega_rr"],
                                        self._vehicle.tires.wheel_radius)
        else:
            vx = recording["vx"]
        avail = availability(recording)
        steer, ax, ay = recording["steer"], recording["ax"], recording["ay"]
        z_all = self.measurements(recording["yaw_rate"], vx, ax, ay)
        gap: BoolArray = np.logical_not(avail.any(axis=1))
        held = (hold_last(steer, ~gap), hold_last(ax, avail[:, Output.AX]),
                hold_last(ay, avail[:, Output.AY]))
        u_point = self.inputs(*held)
        return (recording.t, self.inputs(*(interval_mean(v) for v in held)), u_point, z_all,
                avail)

    def start(self, u: Array, z: Array, available: BoolArray) -> tuple[EkfState, Reason, bool]:
        """State, reason and validity of the first sample of a run.

        Running from the sample if its Vx is available and >= ``min_speed`` (settling),
        parked otherwise (reason LOW_SPEED, or GAP when nothing is available).
        """
        if available[Output.VX]:
            state = self.initial_state(u, z)
        else:
            state = self._parked(u, z)
        if not available.any():
            reason = Reason.GAP
        else:
            reason = Reason.SETTLING if state.active else Reason.LOW_SPEED
        valid = state.active and self._config.settle_time <= 0.0 and bool(available.any())
        return state, reason, valid

    def _run_numpy(self, t: Array, u_all: Array, z_all: Array, avail: BoolArray,
                   out: RunArrays, state: EkfState | None = None,
                   t_prev: float | None = None) -> EkfState:
        """The reference loop: :meth:`step` per sample, results into ``out``; returns the state
        after the last sample. With ``state`` (the filter at time ``t_prev``, after an earlier
        piece) the first sample is an ordinary step from it."""
        n = t.size
        full = out.covariance.shape[0] == n
        step = self.step
        if state is None or t_prev is None:
            state, reason0, valid0 = self.start(u_all[0], z_all[0], avail[0])
            _store(out, 0, state, None, full, self._r)
            out.reason[0] = reason0
            out.valid[0] = valid0
        else:
            state, info = step(state, u_all[0], z_all[0], float(t[0] - t_prev), avail[0])
            _store(out, 0, state, info, full, self._r)
        dts = np.diff(t)
        for k in range(1, n):
            state, info = step(state, u_all[k], z_all[k], float(dts[k - 1]), avail[k])
            _store(out, k, state, info, full, self._r)
        return state

    def _estimates(self, t: Array, u: Array, out: RunArrays, source: str,
                   backend: str) -> Estimates:
        veh, cfg = self._vehicle, self._config
        body = veh.body
        active = out.active
        steer = u[:, Input.STEER]
        fz = u[:, FZ]
        xs, std = out.x, out.std
        r, vx, vy = xs[:, State.YAW_RATE], xs[:, State.VX], xs[:, State.VY]
        fy = xs[:, FY]

        beta_kin = np.arctan(body.cg_to_rear_axle * np.tan(steer) / veh.wheelbase)
        beta = np.where(active, sideslip_angle(vx, vy), beta_kin)
        v2 = np.maximum(vx**2 + vy**2, 1e-12)
        # d beta / d(Vx, Vy) = (-Vy, Vx) / V^2
        beta_var = (vy**2 * std[:, State.VX] ** 2 - 2.0 * vx * vy * out.cross[:, 0]
                    + vx**2 * std[:, State.VY] ** 2) / (v2 * v2)
        beta_std = np.where(active, np.sqrt(np.maximum(beta_var, 0.0)), cfg.low_speed_beta_std)

        alpha = slip_angles(vx, vy, r, steer, body.cg_to_front_axle, body.cg_to_rear_axle,
                            body.track_width)
        alpha = np.where(active[:, None], alpha, 0.0)
        use = friction_use(fy, std[:, FY] ** 2, out.cross[:, 1:], fz, veh,
                           self._noise.accel_std, cfg.min_load)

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
        metadata = {"method": "ekf", "vehicle": veh.name, "config": cfg.as_dict(),
                    "noise": {f.name: getattr(self._noise, f.name)
                              for f in dataclasses.fields(self._noise)},
                    "vx_source": source, "backend": backend,
                    "reason_codes": {str(k): v for k, v in REASON_CODES.items()},
                    "states": [s.name.lower() for s in State]}
        extras: dict[str, NDArray[Any]] = {"innovations": out.innovation, "state": xs,
                                           "used": out.used, "rejected": out.rejected}
        if out.covariance.shape[0] == t.size:
            extras["covariance"] = out.covariance
            extras["innovation_cov"] = out.innovation_cov
        return Estimates(columns=cols, metadata=metadata, extras=extras)


def _store(out: RunArrays, k: int, state: EkfState, info: StepInfo | None, full: bool,
           r: Array) -> None:
    p = state.P
    out.x[k] = state.x
    out.std[k] = np.sqrt(np.maximum(np.diag(p), 0.0))
    for c, (i, j) in enumerate(CROSS_PAIRS):
        out.cross[k, c] = p[i, j]
    out.active[k] = state.active
    if full:
        out.covariance[k] = p
        out.innovation_cov[k] = r if info is None else info.innovation_cov
    if info is not None:
        out.innovation[k] = info.innovation
        out.nis[k] = info.nis
        out.valid[k] = info.valid
        out.reason[k] = info.reason
        out.used[k] = info.used
        out.rejected[k] = info.rejected


def vx_source(recording: Recording) -> str:
    """Where the EKF's measured Vx comes from: ``"wheels"`` (Eq 5) or the ``vx`` channel."""
    if recording.has("omega_rl", "omega_rr"):
        return "wheels"
    if recording.has("vx"):
        return "vx"
    raise SideslipError(f"{recording.source}: missing channel 'omega_rl'/'omega_rr' "
                        "(rear wheel speeds) or 'vx' (the EKF needs a measured Vx)")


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
    """The input over each sample interval (t_(k-1), t_k]: (v_(k-1) + v_k) / 2, the first
    sample's own value for the first (n,).

    The time update integrates the model over the interval with the input held; a
    point-sampled input held from the interval's end leads the car by half a sample, which an
    adaptive filter explains with wrong stiffness scales (at 10 Hz the robust default's beta
    error quadrupled). The interval's mean (the trapezoid of a first-order hold, Franklin,
    Powell and Workman, *Digital Control of Dynamic Systems*, 3rd ed., 1998, sec. 6.3.2)
    has no lead.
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


def _noise_from_metadata(recording: Recording) -> NoiseSpec | None:
    meta = recording.metadata.get("noise")
    if not isinstance(meta, dict):
        return None
    names = {f.name for f in dataclasses.fields(NoiseSpec)}
    try:
        return NoiseSpec(**{k: v for k, v in meta.items() if k in names})
    except (TypeError, ValueError):
        return None


def run_ekf(recording: Recording, vehicle: VehicleParams | str,
            noise: NoiseSpec | None = None, config: EkfConfig | None = None, *,
            backend: str = "auto") -> Estimates:
    """Run the paper's EKF over a recording.

    Parameters
    ----------
    recording : Recording
        Needs steer, yaw_rate, ax, ay and rear wheel speeds (or vx); optional ``gap`` and
        ``avail_*`` channels mask outputs (:mod:`.paper_ekf`).
    vehicle : VehicleParams or str
        The vehicle (preset name or TOML path accepted).
    noise : NoiseSpec, optional
        Sensor specification for R. If omitted, taken from ``recording.metadata["noise"]`` when
        that holds NoiseSpec fields (as the simulator writes), else the paper's defaults.
    config : EkfConfig, optional
        Defaults to ``EkfConfig()``.
    backend : {"auto", "numpy", "numba"}
        See :meth:`PaperEKF.run`; ``"auto"`` is the compiled loop.
    """
    return next(run_ekf_pieces(recording, vehicle, noise, config, rows=max(len(recording), 1),
                               backend=backend))


def run_ekf_pieces(recording: Recording, vehicle: VehicleParams | str,
                   noise: NoiseSpec | None = None, config: EkfConfig | None = None, *,
                   rows: int = 65_536, backend: str = "auto") -> Iterator[Estimates]:
    """:func:`run_ekf` a piece of ``rows`` samples at a time (:meth:`PaperEKF.run_pieces`):
    the same arguments and defaults; the pieces, concatenated, are exactly :func:`run_ekf`'s
    estimates."""
    if noise is None:
        noise = _noise_from_metadata(recording) or NoiseSpec()
    return PaperEKF(vehicle, noise, config).run_pieces(recording, rows=rows, backend=backend)
