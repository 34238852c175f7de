"""Unscented Kalman filters on the four-wheel model: the plain UKF and the robust estimator.

Two configurations of one filter (:class:`RobustFilter`):

* ``method="ukf"`` (:func:`run_ukf`, :meth:`RobustConfig.ukf`): the paper's model, state, Q and R
  exactly (:mod:`.paper_model`, :mod:`.tuning`), with the EKF's linearisation replaced by the
  unscented transform (:mod:`.sigma_points`). On a near-linear run it agrees with the EKF (tested).
* ``method="robust"`` (:func:`run_robust`, ``RobustConfig()``): the estimator for a car
  that does not match its parameter file. On top of the UKF:

  - load-dependent cornering stiffness C_alpha(Fz) = C_alpha0 (Fz/Fz0)^0.7 (per tire, or
    averaged per axle), with the relaxation length following it (:mod:`.robust_model`);
  - adaptive friction and front/rear stiffness scales, random walks gated by excitation and
    by quasi-steadiness (:mod:`.adaptive`), projected onto the model's range after each
    update;
  - GNSS/INS fusion when the log has position and heading (:mod:`.gnss`): psi, X, Y are states
    and each fix is a linear measurement, asynchronous (only on new fixes); without a pose in
    the log the same filter runs without the pose block;
  - a reported beta_std with a model-error budget (:mod:`.beta_budget`);
  - a NIS divergence monitor (:func:`.robust_policy.nis_monitor`);
  - a bank of two such filters, the adaptive one and a twin with the parameters fixed at the
    file's values, mixed by their predictive likelihoods (:mod:`.robust_bank`,
    :mod:`.model_bank`): the adaptation is used as far as the data show the file to be wrong
    (``model_bank``).

Time update: sigma points of (x, P) (:class:`.sigma_points.SigmaWeights`, alpha = 1, beta = 2,
kappa = 0, all covariance weights positive; :data:`.robust_config.SIGMA_ALPHA`), each
propagated by the sub-stepped transition (:mod:`.robust_transition`), mean and covariance from
the weights (:mod:`.sigma_points`), plus
Q_k = diag(q) dt (:func:`.robust_policy.process_noise`) and, with ``input_noise``, the inputs'
noise propagated through the transition, sum_c g_c g_c^T
(:func:`.robust_transition.input_columns`). Measurement update: y = [r, Vx, ax, ay]
and the pose are *linear* in the state for a given input (H exact), so the update is the exact
linear one in Joseph form, with the gain rows of the parameters the excitation test froze
zeroed (Schmidt); the unscented update would give the same numbers at more cost. One sample is
:func:`.ukf_sample.ukf_sample` under the EKF's driver (:mod:`.driver`); :meth:`RobustFilter.step`
runs one sample of that loop, :meth:`RobustFilter.run` a log.

Sensor faults and low speed: the EKF's policies (:mod:`.filter_policy`; docs/estimator.md,
"Measurement availability, gating, gaps", "Low speed"), except that an output beyond the gate
for longer than :data:`.ekf_params.MAX_OUTLIER_TIME` is used again instead of resetting the
filter (this filter expects its model to be wrong), and that the adapted parameters survive a
restart and parking (docs/robust.md, "Sensor faults").
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.estimates import Estimates
from sideslip.estimators.adaptive import AdaptationConfig
from sideslip.estimators.beta_budget import BUDGET_START
from sideslip.estimators.driver import Pass, slices
from sideslip.estimators.ekf_params import noise_matrices
from sideslip.estimators.filter_io import (
    input_vector,
    measurement_vector,
    robust_estimates,
    robust_inputs,
    robust_metadata,
    vx_source,
)
from sideslip.estimators.gnss import pose_noise
from sideslip.estimators.kinematic import has_pose
from sideslip.estimators.paper_ekf import piece_backend
from sideslip.estimators.robust_bank import RobustBank
from sideslip.estimators.robust_config import (
    BANK_PRIOR,
    SIGMA_ALPHA,
    SIGMA_BETA,
    SIGMA_KAPPA,
    SWITCH_RATE,
    BetaTerms,
    RobustConfig,
    RobustReason,
)
from sideslip.estimators.robust_model import Layout, RobustModel
from sideslip.estimators.robust_params import RobustParams, resolved_model, robust_parameters
from sideslip.estimators.robust_state import (
    PoseSample,
    RobustInputs,
    RobustState,
    RobustStepInfo,
    carry_of,
    sample_inputs,
    state_of,
    step_info,
)
from sideslip.estimators.sigma_points import SigmaWeights
from sideslip.estimators.ukf_carry import (
    FilterRun,
    UkfMode,
    UkfOutputs,
    UkfState,
    UkfWork,
    ukf_inputs,
)
from sideslip.estimators.ukf_sample import start, ukf_loop
from sideslip.params.loader import load_vehicle
from sideslip.params.noise import NoiseSpec
from sideslip.params.vehicle import VehicleParams
from sideslip.recording import Recording

__all__ = ["PoseSample", "RobustConfig", "RobustFilter", "RobustReason", "RobustState",
           "RobustStepInfo", "robust_steps", "run_robust", "run_robust_pieces", "run_ukf",
           "run_ukf_pieces", "ukf_steps"]

Array = NDArray[np.float64]




class RobustFilter:
    """Unscented Kalman filter on the four-wheel model (module docstring).

    Parameters
    ----------
    vehicle : VehicleParams or str
        The vehicle file the filter assumes.
    noise : NoiseSpec, optional
        Sensor noise (R of the vehicle and pose measurements).
    config : RobustConfig, optional
        Default ``RobustConfig()``, the robust method.
    vx_source : {"wheels", "vx"}
        Source of the measured Vx (sets its R).
    with_pose : bool
        Carry the pose block (set by :meth:`run` from the recording; requires
        ``config.model.pose`` and ``config.use_gnss``).

    Examples
    --------
    >>> f = RobustFilter("punto", with_pose=False)
    >>> u = f.inputs(0.0, 0.0, 0.0)
    >>> z = f.measurements(0.0, 15.0, 0.0, 0.0)
    >>> state = f.initial_state(u, z)
    >>> state, info = f.step(state, u, z, 0.01)
    """

    def __init__(self, vehicle: VehicleParams | str, noise: NoiseSpec | None = None,
                 config: RobustConfig | None = None, *, vx_source: str = "wheels",
                 with_pose: bool = True) -> None:
        self._vehicle = load_vehicle(vehicle)
        self._noise = NoiseSpec() if noise is None else noise
        self._config = RobustConfig() if config is None else config
        cfg = self._config
        # the settings this filter runs: cfg, or without the pose block cfg.without_pose()
        self._model, running = resolved_model(self._vehicle, cfg, with_pose)
        self._layout = self._model.layout
        self._adaptation, self._beta_terms = running.adaptation, running.beta_terms
        if vx_source not in ("wheels", "vx"):
            raise SideslipError(f"vx_source must be 'wheels' or 'vx', got {vx_source!r}")
        self._vx_source = vx_source
        self._r, self._p0, self._q_const, self._q_load = noise_matrices(
            self._vehicle, self._noise, cfg.base, vx_source)
        self._pose_std = pose_noise(self._noise, heading_floor=cfg.heading_floor,
                                    position_floor=cfg.position_floor)
        self._weights = SigmaWeights.merwe(self._layout.n, SIGMA_ALPHA, SIGMA_BETA, SIGMA_KAPPA)
        # the sample rate sizes the NIS window; :meth:`run` sets it from the log's rate, online
        # users get 100 Hz unless they call :meth:`set_rate`
        self._rate = 100.0
        self._params: RobustParams | None = None

    # --- properties -------------------------------------------------------------------------
    @property
    def vehicle(self) -> VehicleParams:
        """The vehicle file the filter assumes."""
        return self._vehicle

    @property
    def config(self) -> RobustConfig:
        """The configuration."""
        return self._config

    @property
    def model(self) -> RobustModel:
        """The process model (constants, options and layout)."""
        return self._model

    @property
    def layout(self) -> Layout:
        """Named indices of the state vector."""
        return self._layout

    @property
    def adaptation(self) -> AdaptationConfig:
        """The adaptation this filter runs: ``config.adaptation``, or without the pose block
        ``config.pose_free.adaptation`` (:meth:`RobustConfig.without_pose`)."""
        return self._adaptation

    @property
    def beta_terms(self) -> BetaTerms:
        """The beta_std consider terms this filter reports with: ``config.beta_terms``, or
        without the pose block ``config.pose_free.beta_terms``."""
        return self._beta_terms

    @property
    def weights(self) -> SigmaWeights:
        """The sigma-point weights."""
        return self._weights

    @property
    def noise(self) -> NoiseSpec:
        """The sensor noise the filter assumes."""
        return self._noise

    @property
    def vx_source(self) -> str:
        """Where the measured Vx comes from: ``"wheels"`` or ``"vx"``."""
        return self._vx_source

    def set_rate(self, rate: float) -> None:
        """Size the NIS window for samples arriving at ``rate`` [Hz]."""
        self._rate = float(rate)
        self._params = None

    def parameters(self) -> RobustParams:
        """The kernels' parameters of this filter (:func:`.robust_params.robust_parameters`)."""
        return robust_parameters(self._vehicle, self._noise, self._config,
                                 vx_source=self._vx_source, with_pose=self._layout.has_pose,
                                 rate=self._rate)

    def _kernel_params(self) -> RobustParams:
        """:meth:`parameters`, built once per rate."""
        if self._params is None:
            self._params = self.parameters()
        return self._params

    # --- building u and z -------------------------------------------------------------------
    def inputs(self, steer: Any, ax: Any, ay: Any) -> Array:
        """u = [delta, Fz (Eq 1 from the measured ax, ay)], shape (..., 5)."""
        return input_vector(steer, ax, ay, self._vehicle)

    def measurements(self, yaw_rate: Any, vx: Any, ax: Any, ay: Any) -> Array:
        """z = [r, Vx, ax, ay], shape (..., 4)."""
        return measurement_vector(yaw_rate, vx, ax, ay)

    # --- one sample -----------------------------------------------------------------------
    def _one(self, mode: UkfMode, st: UkfState, u: Any, z: Any, dt: float,
             pose: PoseSample | None, available: Any) -> tuple[RobustState, RobustStepInfo]:
        """One sample through the batch loop (the code :meth:`run` runs) from the carry
        (``mode``, ``st``: the caller's copies, updated in place)."""
        n = self._layout.n
        inp = sample_inputs(st.x, u, z, dt, pose, available, self._layout.heading)
        out = UkfOutputs.empty(1, n)
        new = ukf_loop(1, mode, st, inp, self._kernel_params(), UkfWork.empty(n), out)
        return state_of(new, st), step_info(out)

    def initial_state(self, u: Array, z: Array, pose: PoseSample | None = None,
                      previous: RobustState | None = None) -> RobustState:
        """State from one sample (running above ``min_speed``, else parked).

        The paper's states as :meth:`.PaperEKF.initial_state`: r from the gyro, Vx measured,
        Vy = r (b - m a Vx^2 / (L C_r)) (the linear single-track steady state), each Fy from the
        model's tire at that state, Fx_front = m ax, covariance P_0 of :mod:`.tuning`; parked
        (the EKF's low-speed state) below ``min_speed``. psi, X, Y from the fix; the parameters
        from ``previous`` when given (their adapted values survive a restart), else ln 1 = 0
        with the prior of :class:`AdaptationConfig` (:func:`.ukf_sample.start`).
        """
        n = self._layout.n
        prm = self._kernel_params()
        if previous is None:
            st = UkfState.zeros(n, prm.monitor.window)
            return self._one(UkfMode.before_start(), st, u, z, 0.0, pose, None)[0]
        _, st = carry_of(previous, prm.monitor.window)
        inp = sample_inputs(st.x, u, z, 0.0, pose, None, self._layout.heading)
        running = start(0, inp, False, True, prm, st, UkfWork.empty(n))
        w = prm.monitor.window
        return RobustState(x=st.x, P=st.p, active=bool(running), age=0.0,
                           window_nis=np.zeros(w), window_dof=np.zeros(w), window_pos=0)

    def step(self, state: RobustState, u: Array, z: Array, dt: float,
             pose: PoseSample | None = None,
             available: Any = None) -> tuple[RobustState, RobustStepInfo]:
        """Advance by one sample: predict over ``dt`` with ``u``, update with ``z`` and ``pose``.

        Pure: ``state`` is not modified. The sample runs through the same compiled loop as
        :meth:`run` (:mod:`.ukf_sample`), so stepping a recording gives :meth:`run`'s numbers.

        Parameters
        ----------
        state : RobustState
        u : ndarray, shape (5,)
            Input (:meth:`inputs`) over the interval, held: :meth:`run` passes the mean of
            the interval's two samples (:func:`.paper_ekf.interval_mean`).
        z : ndarray, shape (4,)
            [r, Vx, ax, ay] (:meth:`measurements`).
        dt : float
            Time since the previous sample [s], > 0.
        pose : PoseSample, optional
            A GNSS/INS pose of this sample (ignored without the pose block).
        available : array_like of bool, shape (4,), optional
            Which of [r, Vx, ax, ay] hold a real measurement (all, by default): only those
            update, and of them only those inside the innovation gate (OUTLIER; module
            docstring, "Sensor faults"); none available is a GAP (prediction only, with the
            pose fix if any, ``valid = 0``), some masked a DROPOUT. A masked entry of ``z`` is
            not used as a measurement; the low-speed test and a (re)start take ``z`` as given
            (``run`` holds the last available value there).
        """
        mode, st = carry_of(state, self._kernel_params().monitor.window)
        return self._one(mode, st, u, z, dt, pose, available)

    # --- batch ------------------------------------------------------------------------------
    def run(self, recording: Recording, *, backend: str = "auto") -> Estimates:
        """Filter a whole recording; returns an :class:`Estimates`.

        Channels as :meth:`PaperEKF.run`, plus ``pos_x``, ``pos_y``, ``heading`` (or
        ``quat_*``) and ``gnss_fresh`` when present and ``config.use_gnss``. With
        ``config.model_bank`` (and the parameter block) the result is the mixture of this
        filter and its fixed-parameter twin (:mod:`.model_bank`).

        Parameters
        ----------
        recording : Recording
        backend : {"auto", "numba"}
            The compiled loop (:mod:`.ukf_sample`) either way; ``metadata["backend"]`` says
            what ran it: ``"numba"``, or ``"python"`` under ``NUMBA_DISABLE_JIT=1``.
        """
        return next(self.run_pieces(recording, rows=max(len(recording), 1), backend=backend))

    def run_pieces(self, recording: Recording, *, rows: int = 65_536,
                   backend: str = "auto") -> Iterator[Estimates]:
        """Filter a recording piece by piece: yields the estimates of ``rows`` samples at a time.

        The filter (and the bank's probability) carries over from one piece to the next, so the
        pieces, concatenated, are exactly the estimates of :meth:`run` (same numbers, not just
        close), while only one piece's results are held at a time (the augmented covariance
        alone is 1.6 kB per sample): a long log can be estimated and written in bounded memory.

        With the bank and the compiled backend, the two filters run on two threads when the
        process may use more than one CPU, unless the environment sets
        ``SIDESLIP_BANK_THREADS=0`` (the numbers are the same either way).

        Parameters
        ----------
        recording : Recording
            As for :meth:`run`.
        rows : int
            Samples per piece (the last piece may be shorter), >= 1.
        backend : {"auto", "numba"}
            As for :meth:`run`.
        """
        backend = piece_backend(backend, rows)
        flt = self.for_recording(recording)
        inputs = flt.loop_inputs(recording)
        bank = flt.bank()
        runs = (flt.passes(inputs, rows) if bank is None else
                bank.passes(inputs, rows, threads=backend == "numba"))
        report = flt.reporter()
        for run in runs:
            est = report(run)
            yield Estimates(columns=est.columns, metadata={**est.metadata, "backend": backend},
                            extras=est.extras)

    def stepper(self, rate: float) -> Callable[[RobustInputs], Estimates]:
        """What :meth:`run_pieces` does to each piece, for pieces given one after the other
        (samples at ``rate`` [Hz]) instead of cut from a recording: the filter's pass (with the
        bank, both filters' and their mixture) and the estimates, every carry handed on. Fed
        a recording's :meth:`loop_inputs` piece by piece, it gives :meth:`run`'s numbers
        (:mod:`sideslip.online` feeds it a sample at a time)."""
        bank = self.bank()
        report = self.reporter()
        if bank is None:
            one = self.start_pass(rate)
            return lambda inputs: report(one(inputs))
        adaptive, fixed = bank.adaptive.start_pass(rate), bank.fixed.start_pass(rate)
        mixed = bank.mixer()
        return lambda inputs: report(mixed(adaptive(inputs), fixed(inputs)))

    def bank(self) -> RobustBank | None:
        """The bank of this filter and its fixed twin (:mod:`.robust_bank`), or None when
        this filter runs alone (no ``model_bank``, or no parameter block to adapt)."""
        if not (self._config.model_bank and self._layout.adaptive):
            return None
        # the twin has the same vehicle, Vx source and pose block: the same inputs
        return RobustBank(self, self.fixed_twin(), friction=self._model.friction,
                          prior=BANK_PRIOR, switch_rate=SWITCH_RATE)

    def reporter(self) -> Callable[[FilterRun], Estimates]:
        """The estimates of consecutive pieces of a run (:func:`.filter_io.robust_estimates`),
        the beta_std budget's carry handed on."""
        t_prev, carry = None, BUDGET_START
        metadata = robust_metadata(self._vehicle, self._noise, self._config, self._layout,
                                   self._vx_source, self._beta_terms, self._weights)

        def report(run: FilterRun) -> Estimates:
            nonlocal t_prev, carry
            est, carry = robust_estimates(run, t_prev, carry, vehicle=self._vehicle,
                                          noise=self._noise, config=self._config,
                                          model=self._model, terms=self._beta_terms,
                                          metadata=metadata)
            t_prev = float(run.t[-1])
            return est

        return report

    def for_recording(self, recording: Recording) -> RobustFilter:
        """This filter, or one like it with the recording's Vx source and pose channels (what
        :meth:`run` filters the recording with)."""
        recording.require(("steer", "yaw_rate", "ax", "ay"))
        source = vx_source(recording)
        want_pose = self._config.use_gnss and self._config.model.pose and has_pose(recording)
        if source == self._vx_source and want_pose == self._layout.has_pose:
            return self
        return RobustFilter(self._vehicle, self._noise, self._config, vx_source=source,
                            with_pose=want_pose)

    def fixed_twin(self) -> RobustFilter:
        """The same filter with the parameters fixed at the file's values (no block)."""
        cfg = self._config
        twin = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, adaptive=False),
                                   model_bank=False)
        return RobustFilter(self._vehicle, self._noise, twin, vx_source=self._vx_source,
                            with_pose=self._layout.has_pose)

    def loop_inputs(self, recording: Recording) -> RobustInputs:
        """What this filter reads of ``recording`` (:func:`.filter_io.robust_inputs`)."""
        return robust_inputs(recording, self._vehicle, self._vx_source, self._layout.has_pose)

    def passes(self, inputs: RobustInputs, rows: int) -> Iterator[FilterRun]:
        """One pass of this filter over ``inputs`` (:meth:`loop_inputs`) through the compiled
        loop (:mod:`.ukf_sample`), as the per-sample arrays of ``rows`` samples at a time."""
        run = self.start_pass(self.log_rate(inputs))
        for sl in slices(inputs.t.size, rows):
            yield run(inputs.rows(sl))

    def start_pass(self, rate: float) -> Callable[[RobustInputs], FilterRun]:
        """A pass of this filter for samples at ``rate`` [Hz] (:meth:`set_rate`): called on
        consecutive pieces of its inputs (:meth:`loop_inputs`, one sample or many), it returns
        each piece's per-sample arrays, the loop's carry handed on (:class:`.driver.Pass`)."""
        outputs = self.output_pass(rate)
        source = self._vx_source

        def piece(inputs: RobustInputs) -> FilterRun:
            return FilterRun.of(inputs.t, inputs.u_point, outputs(inputs), source)

        return piece

    def output_pass(self, rate: float, *,
                    transitions: bool = False) -> Callable[[RobustInputs], UkfOutputs]:
        """:meth:`start_pass` returning the compiled loop's outputs themselves; with
        ``transitions`` also each sample's prediction (what :mod:`.ukf_smoother` reads)."""
        self.set_rate(rate)
        prm = self._kernel_params()
        n_x, pose = self._layout.n, self._layout.has_pose
        carry = Pass(ukf_loop, UkfMode.before_start(), UkfState.zeros(n_x, prm.monitor.window),
                     prm, UkfWork.empty(n_x), lambda m: UkfOutputs.empty(m, n_x, transitions))

        def piece(inputs: RobustInputs) -> UkfOutputs:
            t, u_all, _, z_all, track, avail = inputs
            out: UkfOutputs = carry(ukf_inputs(t, u_all, z_all, track if pose else None, avail))
            return out

        return piece

    def log_rate(self, inputs: RobustInputs) -> float:
        """The rate [Hz] a pass over ``inputs`` runs at: the median of its intervals (this
        filter's when it has one sample)."""
        t = inputs.t
        return 1.0 / float(np.median(np.diff(t))) if t.size > 1 else self._rate


def run_ukf(recording: Recording, vehicle: VehicleParams | str,
            noise: NoiseSpec | None = None, config: RobustConfig | None = None, *,
            backend: str = "auto") -> Estimates:
    """The plain UKF on the paper's model over a recording (``method="ukf"``).

    Parameters
    ----------
    recording : Recording
        As for :func:`sideslip.estimators.run_ekf`.
    vehicle : VehicleParams or str
    noise : NoiseSpec, optional
        Default: the paper's (never the recording's metadata; :func:`sideslip.estimate`
        passes the noise the log itself shows).
    config : RobustConfig, optional
        Default :meth:`RobustConfig.ukf`.
    backend : {"auto", "numba"}
        As for :meth:`RobustFilter.run`.
    """
    cfg = RobustConfig.ukf() if config is None else config
    return RobustFilter(vehicle, noise or NoiseSpec(), cfg,
                        with_pose=False).run(recording, backend=backend)


def run_robust(recording: Recording, vehicle: VehicleParams | str,
               noise: NoiseSpec | None = None, config: RobustConfig | None = None, *,
               backend: str = "auto") -> Estimates:
    """The robust estimator over a recording (``method="robust"``; module docstring): uses
    position and heading when the recording has them, works without. The arguments are
    :func:`run_ukf`'s; ``config`` defaults to ``RobustConfig()``."""
    cfg = RobustConfig() if config is None else config
    return RobustFilter(vehicle, noise or NoiseSpec(), cfg).run(recording, backend=backend)


def ukf_steps(recording: Recording, vehicle: VehicleParams | str,
              noise: NoiseSpec | None = None, *,
              rate: float = 100.0) -> Callable[[Recording], Estimates]:
    """:func:`run_ukf` a sample at a time (:data:`sideslip.methods.REGISTRY`, ``steps``): a
    function of a window (the newest sample after the one before it) that returns the
    estimates of the newest; ``recording``: a window, for the Vx source; ``rate`` [Hz] of the
    samples (:meth:`RobustFilter.stepper`)."""
    flt = RobustFilter(vehicle, noise or NoiseSpec(), RobustConfig.ukf(), with_pose=False)
    return _steps(flt.for_recording(recording), rate)


def robust_steps(recording: Recording, vehicle: VehicleParams | str,
                 noise: NoiseSpec | None = None, *,
                 rate: float = 100.0) -> Callable[[Recording], Estimates]:
    """:func:`run_robust` a sample at a time, as :func:`ukf_steps`; ``recording`` also says
    whether the windows have a pose."""
    return _steps(RobustFilter(vehicle, noise or NoiseSpec()).for_recording(recording), rate)


def _steps(flt: RobustFilter, rate: float) -> Callable[[Recording], Estimates]:
    step = flt.stepper(rate)
    return lambda window: step(flt.loop_inputs(window).rows(slice(-1, None)))


def run_ukf_pieces(recording: Recording, vehicle: VehicleParams | str,
                   noise: NoiseSpec | None = None, config: RobustConfig | None = None, *,
                   rows: int = 65_536, backend: str = "auto") -> Iterator[Estimates]:
    """:func:`run_ukf` a piece of ``rows`` samples at a time (:meth:`RobustFilter.run_pieces`):
    the pieces, concatenated, are exactly its estimates."""
    cfg = RobustConfig.ukf() if config is None else config
    return RobustFilter(vehicle, noise or NoiseSpec(), cfg,
                        with_pose=False).run_pieces(recording, rows=rows, backend=backend)


def run_robust_pieces(recording: Recording, vehicle: VehicleParams | str,
                      noise: NoiseSpec | None = None, config: RobustConfig | None = None, *,
                      rows: int = 65_536, backend: str = "auto") -> Iterator[Estimates]:
    """:func:`run_robust` a piece of ``rows`` samples at a time
    (:meth:`RobustFilter.run_pieces`): the pieces, concatenated, are exactly its estimates."""
    cfg = RobustConfig() if config is None else config
    return RobustFilter(vehicle, noise or NoiseSpec(), cfg).run_pieces(recording, rows=rows,
                                                                            backend=backend)
