"""The paper's extended Kalman filter (Sec. 2.4): :class:`PaperEKF`, ``step`` and ``run``.

State, input and output of Eqs 16-18; the four-wheel model with Dugoff tires and relaxation
(Eqs 2-10, :mod:`.paper_model`) as process model, the loads of Eq 1 from the measured
accelerations as inputs; the time and measurement updates of Eqs 12-13 (Joseph form), Q and R
from :mod:`.tuning`. The filter is one compiled sample kernel (:func:`.ekf_sample.ekf_sample`)
under the batch driver (:mod:`.driver`), with its parameters from
:func:`.ekf_params.ekf_parameters`; :class:`PaperEKF` configures it, steps it and runs it.
Around the updates: the mask of available outputs, the per-output innovation gate, gaps and
re-acquisition, parking at low speed and one :class:`Reason` per sample (:mod:`.filter_policy`).
Design, figures and tests: docs/estimator.md ("Measurement availability, gating, gaps",
"Reason codes", "Low speed").
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.estimates import Estimates
from sideslip.estimators.driver import (
    BACKENDS,
    Pass,
    backend,
    check_rows,
    piece_backend,
    slices,
)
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
    ekf_metadata,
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
    "ekf_steps", "reason_names", "run_ekf", "run_ekf_pieces", "sample_reason", "vx_source",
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
        S = H P^- H^T + R on the rows and columns of the used outputs, R elsewhere.
    nis : float
        nu^T S^-1 nu over the used outputs (chi-square, ``used.sum()`` dof); 0 if none.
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
    """A writable, C-contiguous copy (one compiled signature: read-only arrays type apart)."""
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
        Measured Vx from the rear wheel speeds (Eq 5) or a ``vx`` channel (sets its R).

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
        """One sample through :meth:`run`'s loop, from a copy of the carry."""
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
        """State, reason and validity of a run's first sample (:func:`.ekf_sample.initialise`
        if its Vx is available and >= ``min_speed``, else parked: LOW_SPEED, or GAP)."""
        state, info = self._one(EkfMode.before_start(), *FilterState.zeros(), u, z, 0.0,
                                available)
        return state, info.reason, info.valid

    def initial_state(self, u: Array, z: Array) -> EkfState:
        """:meth:`start`'s state (initial state and P_0: docs/estimator.md, "Covariance and
        tuning")."""
        return self.start(u, z)[0]

    def step(self, state: EkfState, u: Array, z: Array, dt: float,
             available: Any = None) -> tuple[EkfState, StepInfo]:
        """Advance the filter by one sample: predict over ``dt`` with ``u``, update with ``z``.

        Pure (a new :class:`EkfState`); the same compiled loop as :meth:`run`, so stepping a
        recording gives exactly :meth:`run`'s numbers.

        Parameters
        ----------
        state : EkfState
            State after the previous sample.
        u : ndarray, shape (5,)
            Input held over the interval ending at this sample (:meth:`inputs`, Eq 12;
            :meth:`run` passes :func:`interval_mean`), from the last available ax, ay.
        z : ndarray, shape (4,)
            Measurement of this sample (:meth:`measurements`); masked entries may be NaN.
        dt : float
            Time since the previous sample [s], > 0.
        available : array_like of bool, shape (4,), optional
            Which outputs [r, Vx, ax, ay] hold a real measurement; default all.

        Returns
        -------
        EkfState, StepInfo
        """
        mode = EkfMode(0.0, bool(state.active), float(state.age), float(state.blind),
                       float(state.reacquire), -1.0, 0)
        return self._one(mode, state.x, state.P, state.outlier_time, u, z, dt, available)

    # --- batch ------------------------------------------------------------------------------
    def run(self, recording: Recording) -> Estimates:
        """Filter a whole recording: steer, yaw_rate, ax, ay, omega_rl and omega_rr (Vx by
        Eq 5) or vx, and the optional ``gap``, ``avail_*`` (:func:`availability`)."""
        return next(self.run_pieces(recording, rows=max(len(recording), 1)))

    def run_pieces(self, recording: Recording, *, rows: int = 65_536) -> Iterator[Estimates]:
        """:meth:`run` ``rows`` samples at a time, the carry handed on (:func:`.driver.run_pieces`):
        the pieces, concatenated, are exactly :meth:`run`'s estimates; a piece shorter than the
        log has no covariance extras.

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
        inputs = self.filter_inputs(recording)
        n = inputs[0].size
        step = self.stepper(full=n <= rows and n <= self._config.full_covariance_max_samples)
        for sl in slices(n, rows):
            yield step(tuple(a[sl] for a in inputs))  # type: ignore[arg-type]

    def stepper(self, *, full: bool = False
                ) -> Callable[[tuple[Array, Array, Array, Array, BoolArray]], Estimates]:
        """What :meth:`run_pieces` does to each piece, for pieces given one after the other
        instead of cut from a recording: the loop's pass (:class:`.driver.Pass`) and the
        estimates. Fed a recording's :meth:`filter_inputs` piece by piece, it gives
        :meth:`run`'s numbers (:mod:`sideslip.online` feeds it a sample at a time). ``full``:
        the covariance extras of every sample."""
        carry = Pass(ekf_loop, EkfMode.before_start(), FilterState.zeros(), self._params,
                     EkfWork.empty(), lambda m: EkfOutputs.empty(m, full))
        metadata = ekf_metadata(self._vehicle, self._noise, self._config, self._vx_source,
                                backend())

        def step(inputs: tuple[Array, Array, Array, Array, BoolArray]) -> Estimates:
            t, u_all, u_point, z_all, avail = inputs
            out = carry(EkfInputs(_own(t, np.float64), _own(u_all, np.float64),
                                  _own(z_all, np.float64), _own(avail, np.bool_)))
            return ekf_estimates(t, u_point, out, self._vehicle, self._noise, metadata)

        return step

    def innovations(self, recording: Recording) -> tuple[Array, Array, BoolArray]:
        """The innovations nu (n, 4), their covariances S (n, 4, 4) and the outputs each sample
        used (n, 4) of one run over ``recording``, without the estimates (what a
        prediction-error fit needs, :mod:`sideslip.identification`)."""
        recording.require(("steer", "yaw_rate", "ax", "ay"))
        if vx_source(recording) != self._vx_source:
            return PaperEKF(self._vehicle, self._noise, self._config,
                            vx_source=vx_source(recording)).innovations(recording)
        t, u_all, _, z_all, avail = self.filter_inputs(recording)
        inputs = EkfInputs(_own(t, np.float64), _own(u_all, np.float64),
                           _own(z_all, np.float64), _own(avail, np.bool_))
        # S of every sample, not P: the loop stores what an output array has rows for
        out = EkfOutputs.empty(t.size, True)._replace(covariance=np.empty((0, 8, 8)))
        ekf_loop(t.size, EkfMode.before_start(), FilterState.zeros(), inputs, self._params,
                 EkfWork.empty(), out)
        return out.innovation, out.innovation_cov, out.used

    def filter_inputs(self, recording: Recording
                       ) -> tuple[Array, Array, Array, Array, BoolArray]:
        """t, u over each interval (n, 5), u at each sample (n, 5), z (n, 4) and the
        availability (n, 4) of a recording (:mod:`.filter_io`)."""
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
        The channels of :meth:`PaperEKF.run`.
    vehicle : VehicleParams or str
        The vehicle (preset name or TOML path accepted).
    noise : NoiseSpec, optional
        Sensor specification for R; the paper's values if omitted, never the recording's
        metadata (:func:`sideslip.estimate` passes
        :func:`sideslip.sensor_noise.noise_from_log`).
    config : EkfConfig, optional
        Defaults to ``EkfConfig()``.
    """
    return next(run_ekf_pieces(recording, vehicle, noise, config, rows=max(len(recording), 1)))


def ekf_steps(recording: Recording, vehicle: VehicleParams | str,
              noise: NoiseSpec | None = None, *,
              rate: float = 100.0) -> Callable[[Recording], Estimates]:
    """The EKF a sample at a time (:data:`sideslip.methods.REGISTRY`, ``steps``): a function
    of a window (the newest sample after the one before it) that returns the estimates of
    the newest; ``recording``: a window, for the Vx source; ``rate`` is not needed."""
    ekf = PaperEKF(vehicle, noise or NoiseSpec(), vx_source=vx_source(recording))
    step = ekf.stepper()
    return lambda window: step(tuple(a[-1:] for a in ekf.filter_inputs(window)))  # type: ignore[arg-type]


def run_ekf_pieces(recording: Recording, vehicle: VehicleParams | str,
                   noise: NoiseSpec | None = None, config: EkfConfig | None = None, *,
                   rows: int = 65_536) -> Iterator[Estimates]:
    """:func:`run_ekf` ``rows`` samples at a time (:meth:`PaperEKF.run_pieces`)."""
    return PaperEKF(vehicle, noise or NoiseSpec(), config).run_pieces(recording, rows=rows)
