"""The paper's extended Kalman filter (Sec. 2.4): online ``step`` and batch ``run``.

The filter follows the paper's design exactly: state, input and output of Eqs 16-18, the
four-wheel model with Dugoff tires and relaxation (Eqs 2-10) as process model
(:mod:`sideslip.estimators.paper_model`), loads from the measured accelerations (Eq 1) as
inputs, the time and measurement updates of Eqs 12-13 (Joseph form) and Q, R from
:mod:`.tuning`. Around it: which measurements a sample has, an innovation gate, and the
low-speed, gap and failure logic below. The filter is written once, as compiled kernels: one
sample (:func:`.ekf_sample.ekf_sample`, over :mod:`.ekf_transition`, :mod:`.small_linalg` and
the policy of :mod:`.filter_policy`) under the batch driver (:mod:`.driver`), with its
parameters from :func:`.ekf_params.ekf_parameters`; :class:`PaperEKF` configures it, steps it
one sample at a time (:meth:`PaperEKF.step`) and runs it over a recording
(:meth:`PaperEKF.run`, :meth:`PaperEKF.run_pieces`).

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
its prediction uses the process noise ``GAP_FORCE_NOISE`` mu Fz per sqrt(s) on each tire force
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

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.estimates import Estimates
from sideslip.estimators.driver import BACKENDS, backend, check_rows, piece_backend, run_pieces
from sideslip.estimators.ekf_params import (
    MAX_SUBSTEP,
    SUBSTEP_STABILITY,
    EkfConfig,
    EkfParams,
    NoiseMatrices,
    ekf_parameters,
    noise_matrices,
)
from sideslip.estimators.ekf_sample import (
    EkfInputs,
    EkfMode,
    EkfOutputs,
    EkfWork,
    FilterState,
    ekf_loop,
)
from sideslip.estimators.filter_io import (
    AVAILABILITY_CHANNELS,
    availability,
    ekf_estimates,
    hold_last,
    input_vector,
    interval_mean,
    measured_vx,
    measurement_vector,
    vx_source,
)
from sideslip.estimators.filter_policy import REASON_CODES, Reason, reason_names, sample_reason
from sideslip.estimators.paper_model import PaperModel, substep_count
from sideslip.estimators.state import FZ, N_OUTPUTS, Output
from sideslip.estimators.tuning import process_noise
from sideslip.params.loader import load_vehicle
from sideslip.params.noise import NoiseSpec
from sideslip.params.vehicle import VehicleParams
from sideslip.recording import Recording

__all__ = [
    "AVAILABILITY_CHANNELS", "BACKENDS", "REASON_CODES", "EkfConfig", "EkfState", "PaperEKF",
    "Reason", "StepInfo", "availability", "hold_last", "interval_mean", "piece_backend",
    "reason_names", "run_ekf", "run_ekf_pieces", "sample_reason", "vx_source",
]

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_NO_OUTLIERS = (0.0, 0.0, 0.0, 0.0)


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


def _own(a: Any, dtype: type) -> NDArray[Any]:
    """A writable, C-contiguous copy: one compiled signature whatever the caller passes (a
    Recording's arrays are read-only, a different numba type)."""
    return np.array(a, dtype=dtype, order="C", copy=True)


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

    __slots__ = ("_vehicle", "_noise", "_config", "_vx_source", "_model", "_params")

    def __init__(self, vehicle: VehicleParams | str, noise: NoiseSpec | None = None,
                 config: EkfConfig | None = None, *, vx_source: str = "wheels") -> None:
        self._vehicle = load_vehicle(vehicle)
        self._noise = NoiseSpec() if noise is None else noise
        self._config = EkfConfig() if config is None else config
        self._params = ekf_parameters(self._vehicle, self._noise, self._config, vx_source)
        self._vx_source = vx_source
        self._model = PaperModel.from_vehicle(self._vehicle)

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
    def params(self) -> EkfParams:
        """The kernels' parameters (:func:`.ekf_params.ekf_parameters`)."""
        return self._params

    @property
    def measurement_cov(self) -> Array:
        """R (4, 4)."""
        return self._matrices().r

    @property
    def initial_cov(self) -> Array:
        """P_0 (8, 8)."""
        return self._matrices().p0

    @property
    def process_noise_intensity(self) -> tuple[Array, float]:
        """(q_const (8,), q_load) of :func:`.tuning.process_noise_intensity`."""
        m = self._matrices()
        return m.q_const, m.q_load

    def process_cov(self, u: Array, dt: float) -> Array:
        """Q_k (8, 8) for input ``u`` over ``dt`` [s]."""
        m = self._matrices()
        return process_noise(m.q_const, m.q_load, np.asarray(u, float)[FZ], dt)

    def _matrices(self) -> NoiseMatrices:
        return noise_matrices(self._vehicle, self._noise, self._config, self._vx_source)

    # --- building u and z -------------------------------------------------------------------
    def inputs(self, steer: Any, ax: Any, ay: Any) -> Array:
        """u = [delta, Fz (Eq 1 from the measured ax, ay)], shape (..., 5)."""
        return input_vector(steer, ax, ay, self._vehicle)

    def measurements(self, yaw_rate: Any, vx: Any, ax: Any, ay: Any) -> Array:
        """z = [r, Vx, ax, ay], shape (..., 4)."""
        return measurement_vector(yaw_rate, vx, ax, ay)

    def substeps(self, dt: float) -> int:
        """Sub-steps of the process model for a sample interval ``dt`` [s]."""
        return substep_count(dt, self._model, MAX_SUBSTEP, SUBSTEP_STABILITY)

    # --- the filter, one sample at a time ---------------------------------------------------
    def _one(self, mode: EkfMode, x: Any, p: Any, outlier_time: Any, u: Any, z: Any, dt: float,
             available: Any) -> tuple[EkfState, StepInfo]:
        """One sample through the batch loop (the code :meth:`run` runs) from a copy of the
        carry: the caller's arrays are never written."""
        avail = np.ones(N_OUTPUTS, dtype=bool) if available is None else \
            np.asarray(available, dtype=bool)
        if avail.shape != (N_OUTPUTS,):
            raise SideslipError(f"available must have shape ({N_OUTPUTS},), got {avail.shape}")
        st = FilterState(_own(x, np.float64), _own(p, np.float64), _own(outlier_time, np.float64))
        inp = EkfInputs(np.array([float(dt)]), _own(u, np.float64).reshape(1, 5),
                        _own(z, np.float64).reshape(1, N_OUTPUTS), avail.reshape(1, N_OUTPUTS))
        out = EkfOutputs.empty(1, True)
        new = ekf_loop(1, mode, st, inp, self._params, EkfWork.empty(), out)
        state = EkfState(x=st.x, P=st.p, active=bool(new.active), age=float(new.age),
                         blind=float(new.blind), reacquire=float(new.reacquire),
                         outlier_time=tuple(float(v) for v in st.outlier_time))  # type: ignore[arg-type]
        info = StepInfo(innovation=out.innovation[0], innovation_cov=out.innovation_cov[0],
                        nis=float(out.nis[0]), valid=bool(out.valid[0]),
                        reason=Reason(int(out.reason[0])), substeps=int(new.nsub),
                        used=out.used[0], rejected=out.rejected[0])
        return state, info

    def start(self, u: Array, z: Array, available: Any = None) -> tuple[EkfState, Reason, bool]:
        """State, reason and validity of the first sample of a run.

        Running from the sample if its Vx is available and >= ``min_speed`` (settling),
        parked otherwise (reason LOW_SPEED, or GAP when nothing is available).
        """
        state, info = self._one(EkfMode.before_start(), *FilterState.zeros(), u, z, 0.0,
                                available)
        return state, info.reason, info.valid

    def initial_state(self, u: Array, z: Array) -> EkfState:
        """State from one sample: running if its Vx >= ``min_speed``, parked otherwise.

        Running: r from the gyro, Vx measured, Vy = r (b - m a Vx^2 / (L C_r)) (the linear
        single-track model's steady state at the measured yaw rate, 0 when driving straight),
        each Fy from the Dugoff tire at that state and load, Fx_front = m ax; covariance P_0.
        Parked: the kinematic state (module docstring, "Low speed").
        """
        return self.start(u, z)[0]

    def step(self, state: EkfState, u: Array, z: Array, dt: float,
             available: Any = None) -> tuple[EkfState, StepInfo]:
        """Advance the filter by one sample: predict over ``dt`` with ``u``, update with ``z``.

        Pure: ``state`` is not modified; a new :class:`EkfState` is returned. The sample runs
        through the same compiled loop as :meth:`run`, so stepping a recording gives exactly
        :meth:`run`'s numbers.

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
        mode = EkfMode(0.0, bool(state.active), float(state.age), float(state.blind),
                       float(state.reacquire), -1.0, 0)
        return self._one(mode, state.x, state.P, state.outlier_time, u, z, dt, available)

    # --- batch ------------------------------------------------------------------------------
    def run(self, recording: Recording) -> Estimates:
        """Filter a whole recording; returns an :class:`Estimates`.

        Uses the channels steer, yaw_rate, ax, ay and either omega_rl, omega_rr (Vx by Eq 5) or
        vx, and the optional ``gap`` and ``avail_*`` channels (module docstring). The first
        sample initialises the filter (:meth:`start`).
        """
        return next(self.run_pieces(recording, rows=max(len(recording), 1)))

    def run_pieces(self, recording: Recording, *, rows: int = 65_536) -> Iterator[Estimates]:
        """Filter a recording piece by piece: yields the estimates of ``rows`` samples at a time.

        The filter carries over from one piece to the next (:func:`.driver.run_pieces`), so the
        pieces, concatenated, are exactly the estimates of :meth:`run` (same numbers, not just
        close), while only one piece's results are held at a time: a long log can be estimated
        and written in bounded memory. Pieces are never stored with the full covariance extras.

        Parameters
        ----------
        recording : Recording
            As for :meth:`run`.
        rows : int
            Samples per piece (the last piece may be shorter), >= 1.
        """
        check_rows(rows)
        recording.require(("steer", "yaw_rate", "ax", "ay"))
        source = vx_source(recording)
        if source != self._vx_source:
            yield from PaperEKF(self._vehicle, self._noise, self._config,
                                vx_source=source).run_pieces(recording, rows=rows)
            return
        t, u_all, u_point, z_all, avail = self.filter_inputs(recording)
        n = t.size
        full = n <= rows and n <= self._config.full_covariance_max_samples
        inputs = EkfInputs(_own(t, np.float64), _own(u_all, np.float64),
                           _own(z_all, np.float64), _own(avail, np.bool_))
        for sl, out in run_pieces(ekf_loop, EkfMode.before_start(), FilterState.zeros(), inputs,
                                  self._params, EkfWork.empty(),
                                  lambda m: EkfOutputs.empty(m, full), rows):
            yield ekf_estimates(t[sl], u_point[sl], out, self._vehicle, self._noise,
                                self._config, source, backend())

    def filter_inputs(self, recording: Recording
                       ) -> tuple[Array, Array, Array, Array, BoolArray]:
        """Time, the inputs over each sample interval (n, 5; :func:`interval_mean`), the inputs
        at each sample (n, 5; for the reported loads and slip angles), measurements (n, 4)
        and availability (n, 4) of a recording."""
        vx = measured_vx(recording, self._vx_source, self._vehicle)
        avail = availability(recording)
        steer, ax, ay = recording["steer"], recording["ax"], recording["ay"]
        z_all = self.measurements(recording["yaw_rate"], vx, ax, ay)
        gap: BoolArray = np.logical_not(avail.any(axis=1))
        held = (hold_last(steer, ~gap), hold_last(ax, avail[:, Output.AX]),
                hold_last(ay, avail[:, Output.AY]))
        u_point = self.inputs(*held)
        return (recording.t, self.inputs(*(interval_mean(v) for v in held)), u_point, z_all,
                avail)


def run_ekf(recording: Recording, vehicle: VehicleParams | str,
            noise: NoiseSpec | None = None, config: EkfConfig | None = None) -> Estimates:
    """Run the paper's EKF over a recording.

    Parameters
    ----------
    recording : Recording
        Needs steer, yaw_rate, ax, ay and rear wheel speeds (or vx); optional ``gap`` and
        ``avail_*`` channels mask outputs (:mod:`.paper_ekf`).
    vehicle : VehicleParams or str
        The vehicle (preset name or TOML path accepted).
    noise : NoiseSpec, optional
        Sensor specification for R; the paper's values if omitted. The filter never reads a
        recording's metadata for it (a simulated log's noise is not what a user's log can
        tell); :func:`sideslip.estimate` passes the noise the log itself shows
        (:func:`sideslip.sensor_noise.noise_from_log`).
    config : EkfConfig, optional
        Defaults to ``EkfConfig()``.
    """
    return next(run_ekf_pieces(recording, vehicle, noise, config, rows=max(len(recording), 1)))


def run_ekf_pieces(recording: Recording, vehicle: VehicleParams | str,
                   noise: NoiseSpec | None = None, config: EkfConfig | None = None, *,
                   rows: int = 65_536) -> Iterator[Estimates]:
    """:func:`run_ekf` a piece of ``rows`` samples at a time (:meth:`PaperEKF.run_pieces`):
    the same arguments and defaults; the pieces, concatenated, are exactly :func:`run_ekf`'s
    estimates."""
    return PaperEKF(vehicle, noise or NoiseSpec(), config).run_pieces(recording, rows=rows)
