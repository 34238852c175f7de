"""The robust filter's settings: :class:`RobustConfig` (what a user sets), the beta_std budget's
terms (:class:`BetaTerms`), the reason codes (:class:`RobustReason`) and the robust method's
named defaults.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

from sideslip.estimators.adaptive import AdaptationConfig
from sideslip.estimators.ekf_params import EkfConfig
from sideslip.estimators.filter_policy import Reason
from sideslip.estimators.gnss import HEADING_FLOOR, POSITION_FLOOR
from sideslip.estimators.robust_model import ModelOptions
from sideslip.params._checks import check_positive

#: Process-noise budget of the robust estimator: the paper's, except 0.02 m/s^2 per sqrt(s)
#: on Vx, Vy (0.05 in the paper's EKF): with the pose anchoring Vy a smaller random walk keeps
#: beta_std honest on straights (measured: coverage 94-99 % instead of 100 %, same RMSE).
#: Larger Vy or tire-force noise was measured to make beta worse (docs/robust.md).
#: It restarts after 0.2 s without an accepted vehicle measurement (the EKF after 1 s): with
#: the pose, the open-loop prediction through a longer gap (held steer) and the fixes it kept
#: taking left beta 0.39 deg off for a second after a 0.5 s steer dropout (paper-sine, punto,
#: seed 1), a restart (the learned parameters kept) 0.08 deg.
ROBUST_BASE = EkfConfig(body_accel_noise=0.02, max_blind_time=0.2)


class RobustReason(IntEnum):
    """The ``reason`` column: the EKF's codes (:class:`.paper_ekf.Reason`) plus the NIS alarm.

    GAP (no vehicle output available: a prediction, with the pose fix if there is one;
    ``valid = 0``), OUTLIER (at least one output rejected by the innovation gate; ``valid``) and
    DROPOUT (some vehicle outputs masked by an ``avail_*`` channel; the others update;
    ``valid``) as in the EKF, with its policies (:mod:`.paper_ekf`): the innovation gate at
    ``gate_sigma``, re-acquisition after a gap, a restart after ``max_blind_time`` without an
    accepted measurement; but an output beyond the gate for longer than ``max_outlier_time``
    is used again (this filter expects its model to be wrong) where the EKF resets. NIS_ALARM
    (10, a code the EKF does not use) marks a sample where the divergence monitor fired and
    inflated the covariance; the sample stays ``valid``. IMPLAUSIBLE (``valid = 0``) is
    :func:`sideslip.estimate`'s physical plausibility guard (:mod:`.guard`), as for the EKF.
    """

    OK = int(Reason.OK)
    LOW_SPEED = int(Reason.LOW_SPEED)
    SETTLING = int(Reason.SETTLING)
    RESET = int(Reason.RESET)
    GAP = int(Reason.GAP)
    OUTLIER = int(Reason.OUTLIER)
    DROPOUT = int(Reason.DROPOUT)
    IMPLAUSIBLE = int(Reason.IMPLAUSIBLE)
    NIS_ALARM = 10


@dataclass(frozen=True, slots=True, kw_only=True)
class BetaTerms:
    """The consider terms of the reported beta_std (module docstring, "Reported beta_std"):
    :class:`RobustConfig`'s ``beta_terms`` (with the pose) and ``beta_terms_without_pose``.

    They widen the reported band without driving the gain ("consider" terms, Schmidt 1966).

    Parameters
    ----------
    consider : float
        Relative model error of beta [-]: (consider beta)^2 in the variance. It stands for the
        steady error of the tire shape (the model's curve vs the real one) in cornering.
    rate : float
        Timing error of the model's beta [s]: (rate <d beta/dt>)^2, the first-order error of a
        beta that is right but shifted in time by that much (roll-lagged load transfer and tire
        relaxation that Eq 1 and Eq 10 get wrong). d beta/dt is the filter's own, from its
        states: ay_model / Vx - r, with ay_model the force states' lateral acceleration (the
        model's prediction of the ay measurement), smoother than the accelerometer's,
        low-passed by ``RobustConfig.beta_rate_smoothing``.
    correction : float
        Correction time constant of the filter's beta [s]: (correction <c>)^2 with
        c = d beta_estimate/dt - d beta/dt the rate at which the measurements pull beta away
        from the model's prediction (:func:`.beta_budget.correction_rate`), low-passed by
        ``RobustConfig.beta_correction_smoothing``: a filter that keeps correcting at a rate
        c, and corrects errors with that time constant, is that much behind. Where the model
        fits, what is left is the noise of the corrections that the low-pass does not remove;
        measured on the grid, that noise is most of the term everywhere (docs/robust.md, "The
        default method, and coverage over more seeds").
    parameters : bool
        Report the part of sigma_P that the whole parameter block (mu, k_f, k_r, ...) explains
        at ``beta_friction_scale`` (full scale by default), not the friction state's alone.
    by_hypothesis : bool
        With the bank (``RobustConfig.model_bank``), budget it as the mixture it is (the law
        of total variance over the two hypotheses, module docstring): the timing term is the
        adaptive hypothesis' and enters weighted by its probability w, and the hypotheses'
        disagreement w (1 - w) (d beta . (x_a - x_f))^2, a spread between two estimates and
        not the propagation of a Q budgeted for mismatch, is taken out of sigma_P's scaled part
        and reported at full scale. Without a bank it changes nothing.
    """

    consider: float = 0.0
    rate: float = 0.0
    correction: float = 0.0
    parameters: bool = False
    by_hypothesis: bool = False

    def __post_init__(self) -> None:
        for name in ("consider", "rate", "correction"):
            check_positive("BetaTerms", name, getattr(self, name), allow_zero=True)


#: Adaptation of the robust estimator without the pose (``adaptation_without_pose``;
#: :mod:`.adaptive`, "Without the pose").
NO_POSE_ADAPTATION = AdaptationConfig(max_yaw_accel=math.inf, max_stiffness_utilisation=0.5)

#: The beta_std consider terms of the robust estimator with the pose (``beta_terms``;
#: :mod:`.beta_budget`; docs/robust.md, "The bank budgeted by hypothesis").
POSE_BETA = BetaTerms(rate=0.06, correction=0.8, by_hypothesis=True)

#: The beta_std consider terms of the robust estimator without the pose (no correction term:
#: it needs the pose's corrections of beta; docs/robust.md).
NO_POSE_BETA = BetaTerms(consider=0.025, rate=0.25, correction=0.0, parameters=True)

#: Adaptation of the robust estimator with the pose: the yaw-inertia scale too.
POSE_ADAPTATION = AdaptationConfig(yaw_inertia=True, max_yaw_accel=math.inf)


@dataclass(frozen=True, slots=True, kw_only=True)
class RobustConfig:
    """Settings of :class:`.robust_filter.RobustFilter`: its defaults are the robust method's
    (:meth:`robust`, ``method="robust"``); :meth:`ukf` is the plain UKF's. Where the pose
    changes the settings, the ``*_without_pose`` fields say so.

    Parameters
    ----------
    base : EkfConfig
        Low-speed policy, sub-stepping, the process-noise budget of the paper's states and the
        R floors, shared with the EKF.
    model : ModelOptions
        Tire-model extensions and the state blocks.
    adaptation : AdaptationConfig
        Parameter random walks and the excitation test.
    adaptation_without_pose : AdaptationConfig or None
        The same for a filter without the pose block (a log without position and heading, or
        ``use_gnss=False``); None: ``adaptation``. Without the pose only the front/rear balance
        of the stiffness scales is observable in steady cornering, not their level
        (:mod:`.adaptive`), so the robust default gates them the other way round: no
        quasi-steady gate, and no adaptation above 0.5 tire utilisation.
    use_gnss : bool
        Fuse position/heading when the log has them (needs ``model.pose``).
    lateral_model_error : float
        Model error of the lateral dynamics as a fraction of the estimated lateral acceleration
        |r Vx| [1/sqrt(s)]: Vy gets the extra process noise (lateral_model_error |r Vx|)^2 dt.
        The four-wheel model's error grows with how hard the tires work (transient slip, roll
        load transfer, tire shape), so its noise does too; 0 for the paper's budget.
        Measured on the robustness grid it makes beta *worse* (Vy then follows the GNSS more
        than the model deserves), so the robust default is 0 and the model error goes into
        the reported band instead (``beta_terms``).
    beta_terms : BetaTerms
        The consider terms of the reported beta_std (module docstring, "Reported beta_std");
        none by default, the robust default's :data:`POSE_BETA`.
    beta_rate_smoothing : float
        Time constant [s] of the causal first-order low-pass applied to that d beta/dt before
        it enters the timing term (0: none; :func:`.beta_budget.lowpass`). The force states
        still carry some accelerometer noise, which, squared, widened every steady turn.
    beta_correction_smoothing : float
        Time constant [s] of the causal low-pass of the correction rate (> 0).
    beta_terms_without_pose : BetaTerms or None
        The consider terms of a filter without the pose block (None: ``beta_terms``).
        Without the pose the measurements barely correct beta, so the correction term cannot
        see the model's error there (module docstring, "Reported beta_std").
    beta_noise_scale : float
        Factor on the propagated (noise-driven) standard deviation of beta [-] (1: as
        propagated; the robust default 0.1, module docstring), on the part that the friction
        state does not explain (``beta_friction_scale``).
    beta_friction_scale : float
        Factor on the part of the propagated beta variance that the friction state's
        uncertainty explains (:func:`.beta_budget.explained_variance`; with the parameter
        block only) [-]. Equal to ``beta_noise_scale`` it changes nothing; the robust default
        is 1, full scale (module docstring).
    beta_std_floor : float
        Constant model-error floor of beta_std in quadrature [rad].
    heading_noise, position_noise : float
        Process noise of psi [rad/sqrt(s)] and X, Y [m/sqrt(s)] (what the planar kinematics
        miss: slip of the yaw-rate integration, CG motion from roll).
    heading_floor, position_floor : float
        Floors of the pose R [rad], [m] (:mod:`.gnss`).
    init_heading_std, init_position_std : float
        Extra initial std of psi [rad] and X, Y [m] over the fix's own R.
    stale_fix_age : float
        Age [s] a (re)start assumes for a held fix, one that is not fresh on that sample: the
        initial variance of psi gets (r stale_fix_age)^2 and X, Y get (Vx stale_fix_age)^2
        (measured r and Vx), the distance the car can have turned and moved since. 0.2 s
        covers a 5 Hz GNSS. 0 takes the held fix at face value (the previous behaviour: at
        10 Hz and 15 m/s that is a fix up to 1.5 m behind with a 5 cm std, and the first fresh
        fix then pulls the whole state; measured beta RMSE in the 2 s after a restart 0.071
        deg against 0.067 with 0.1 or 0.2 s, docs/robust.md).
    sigma_alpha, sigma_beta, sigma_kappa : float
        Scaled sigma-point parameters (:mod:`.sigma_points`).
    nis_monitor : bool
        Run the divergence monitor.
    nis_window : float
        Length of the NIS window [s].
    nis_quantile : float
        Quantile of the chi-square bound of the windowed NIS [-].
    inflation_max : float
        Largest covariance inflation factor of one alarm [-].
    model_bank : bool
        With the parameter block: run a second filter with the parameters fixed at the file's
        values beside the adaptive one and report their probability-weighted mixture
        (:mod:`.model_bank`). Batch only (:meth:`RobustFilter.run`, ``run_pieces``): the online
        :meth:`RobustFilter.step` advances one filter; an online bank runs two filters, the
        second from :meth:`RobustFilter.fixed_twin`, and mixes them with
        :func:`.model_bank.mode_probabilities` and :func:`.model_bank.mixture_moments`.
    switch_rate : float
        Markov switch rate between the two hypotheses of the bank [1/s].
    bank_prior : float
        Probability of the adaptive hypothesis before the first sample [-].
    method : str
        Name recorded in the estimates' metadata.
    """

    base: EkfConfig = ROBUST_BASE
    model: ModelOptions = field(default_factory=ModelOptions)
    adaptation: AdaptationConfig = POSE_ADAPTATION
    adaptation_without_pose: AdaptationConfig | None = NO_POSE_ADAPTATION
    use_gnss: bool = True
    lateral_model_error: float = 0.0
    beta_terms: BetaTerms = POSE_BETA
    beta_rate_smoothing: float = 0.1
    beta_correction_smoothing: float = 0.3
    beta_terms_without_pose: BetaTerms | None = NO_POSE_BETA
    beta_noise_scale: float = 0.1
    beta_friction_scale: float = 1.0
    beta_std_floor: float = 0.0
    heading_noise: float = math.radians(0.02)
    position_noise: float = 0.01
    heading_floor: float = HEADING_FLOOR
    position_floor: float = POSITION_FLOOR
    init_heading_std: float = math.radians(0.5)
    init_position_std: float = 0.05
    stale_fix_age: float = 0.2
    sigma_alpha: float = 1.0
    sigma_beta: float = 2.0
    sigma_kappa: float = 0.0
    nis_monitor: bool = True
    nis_window: float = 1.0
    nis_quantile: float = 0.999
    inflation_max: float = 10.0
    model_bank: bool = True
    switch_rate: float = 0.03
    bank_prior: float = 0.5
    method: str = "robust"

    def __post_init__(self) -> None:
        for name in ("lateral_model_error", "beta_rate_smoothing", "beta_noise_scale",
                     "beta_friction_scale",
                     "beta_std_floor", "heading_noise", "position_noise",
                     "heading_floor", "position_floor", "init_heading_std", "init_position_std",
                     "stale_fix_age",
                     "nis_window", "inflation_max"):
            check_positive("RobustConfig", name, getattr(self, name), allow_zero=True)
        if not 0.5 < self.nis_quantile < 1.0:
            raise ValueError("RobustConfig.nis_quantile must be in (0.5, 1)")
        if self.inflation_max < 1.0:
            raise ValueError("RobustConfig.inflation_max must be >= 1")
        check_positive("RobustConfig", "switch_rate", self.switch_rate, allow_zero=True)
        check_positive("RobustConfig", "beta_correction_smoothing",
                       self.beta_correction_smoothing)
        if not 0.0 < self.bank_prior < 1.0:
            raise ValueError("RobustConfig.bank_prior must be in (0, 1)")
        if self.model.adaptive_yaw_inertia:
            # RobustFilter sets it from the adaptation in use (with or without the pose)
            raise ValueError("RobustConfig: the yaw-inertia scale is adapted where "
                             "adaptation.yaw_inertia (AdaptationConfig) says so; leave "
                             "model.adaptive_yaw_inertia False")

    @classmethod
    def ukf(cls) -> RobustConfig:
        """The plain UKF: the paper's model, Q and R, no GNSS, no adaptation, no monitor, no
        bank, beta_std the propagated P's."""
        return cls(model=ModelOptions.paper(), use_gnss=False, nis_monitor=False,
                   method="ukf", base=EkfConfig(), adaptation=AdaptationConfig(),
                   adaptation_without_pose=None, beta_terms=BetaTerms(),
                   beta_rate_smoothing=0.0, beta_terms_without_pose=None,
                   beta_noise_scale=1.0, model_bank=False)

    @classmethod
    def robust(cls, **changes: Any) -> RobustConfig:
        """The robust estimator's settings (the defaults) with ``changes`` applied."""
        return cls(**changes)

    def as_dict(self) -> dict[str, Any]:
        """The settings as a plain (JSON-able) dict."""
        return dataclasses.asdict(self)
