"""The robust filter's settings: :class:`RobustConfig` (what a user sets), what changes without
the pose (:class:`PoseFree`), the beta_std budget's terms (:class:`BetaTerms`), the reason codes
(:class:`RobustReason`), the robust method's named defaults, and the constants no user tunes,
each with its reason.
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
    """The consider terms of the reported beta_std (:mod:`.beta_budget`): :class:`RobustConfig`'s
    ``beta_terms`` (with the pose) and ``PoseFree.beta_terms`` (without it). The defaults are
    none; the robust method's are :data:`POSE_BETA` and :data:`NO_POSE_BETA`.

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
        low-passed by :data:`BETA_RATE_SMOOTHING`.
    correction : float
        Correction time constant of the filter's beta [s]: (correction <c>)^2 with
        c = d beta_estimate/dt - d beta/dt the rate at which the measurements pull beta away
        from the model's prediction (:func:`.beta_budget.correction_rate`), low-passed by
        :data:`BETA_CORRECTION_SMOOTHING`: a filter that keeps correcting at a rate
        c, and corrects errors with that time constant, is that much behind. Where the model
        fits, what is left is the noise of the corrections that the low-pass does not remove;
        measured on the grid, that noise is most of the term everywhere (docs/robust.md, "The
        default method, and coverage over more seeds").
    parameters : bool
        Report the part of sigma_P that the whole parameter block (mu, k_f, k_r, ...) explains
        at full scale, not the friction state's alone.
    by_hypothesis : bool
        With the bank (``RobustConfig.model_bank``), budget it as the mixture it is (the law
        of total variance over the two hypotheses, :mod:`.beta_budget`): the timing term is the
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


#: The beta_std consider terms of the robust estimator with the pose (``beta_terms``;
#: :mod:`.beta_budget`; docs/robust.md, "The bank budgeted by hypothesis").
POSE_BETA = BetaTerms(rate=0.06, correction=0.8, by_hypothesis=True)

#: The beta_std consider terms of the robust estimator without the pose (no correction term:
#: it needs the pose's corrections of beta; docs/robust.md).
NO_POSE_BETA = BetaTerms(consider=0.025, rate=0.25, correction=0.0, parameters=True)

#: Adaptation of the robust estimator without the pose (:mod:`.adaptive`, "Without the pose"):
#: no yaw-inertia scale, and the stiffness scales excited only up to 0.5 tire utilisation.
NO_POSE_ADAPTATION = AdaptationConfig(yaw_inertia=False, max_stiffness_utilisation=0.5)

#: Time constant [s] of the causal low-pass of the model's d beta/dt before the timing term
#: (:func:`.beta_budget.lowpass`). The force states carry some accelerometer noise, which,
#: squared, is a bias that widens every steady turn (the sports car's circle at 6 m/s: median
#: timing term 0.09 deg unfiltered against a 0.02 deg error); 0.1 s removes it and keeps the
#: 0.15 s steer ramp of ISO 7401.
BETA_RATE_SMOOTHING = 0.1

#: Time constant [s] of the causal low-pass of the correction rate
#: (:func:`.beta_budget.correction_rate`): where the model fits, the corrections are the
#: innovations' white noise and average out in it; the part it leaves is most of the term on
#: every cell of the robustness grid (docs/robust.md, "The beta_std budget").
BETA_CORRECTION_SMOOTHING = 0.3

#: Extra initial std of psi [rad] and of X, Y [m] over a fix's own R when the pose block
#: (re)starts on that fix: a margin, so that the fixes after it still move the pose's start.
INIT_HEADING_STD = math.radians(0.5)
INIT_POSITION_STD = 0.05

#: Age [s] a (re)start assumes for a held fix, one that is not fresh on that sample: the initial
#: variance of psi gets (r STALE_FIX_AGE)^2 and X, Y get (Vx STALE_FIX_AGE)^2 (measured r and
#: Vx), the distance the car can have turned and moved since; 0.2 s covers a 5 Hz GNSS.
#: Measured: beta RMSE in the 2 s after a restart 0.067 deg against 0.071 with the held fix
#: taken at face value (docs/robust.md, "Tried and not kept").
STALE_FIX_AGE = 0.2

#: Scaled sigma-point parameters alpha, beta, kappa (:class:`.ukf.SigmaWeights`): alpha = 1 and
#: kappa = 0 give lambda = 0, so the centre point's mean weight is 0 and every covariance weight
#: positive (the centre's 2, beta = 2 being optimal for a Gaussian prior); the other points lie
#: at sqrt(n) standard deviations.
SIGMA_ALPHA, SIGMA_BETA, SIGMA_KAPPA = 1.0, 2.0, 0.0

#: The NIS divergence monitor (:func:`.robust_policy.nis_monitor`; docs/robust.md, "NIS
#: divergence monitor"): the window [s] its summed NIS is taken over, the chi-square quantile
#: that sum is held against (0.999: one false alarm per ~1000 independent windows) and the
#: largest covariance inflation of one alarm [-]. Measured: +3 m/s^2 on ay for 1 s raises
#: alarms within the break only and beta is within 0.25 deg 2 s after it; the nominal
#: paper-sine raises none.
NIS_WINDOW = 1.0
NIS_QUANTILE = 0.999
INFLATION_MAX = 10.0

#: The bank's Markov switch rate between its two hypotheses [1/s] (:mod:`.model_bank`): a tire
#: that warms up or a road that gets wet moves the weight within ~1/SWITCH_RATE = 30 s, and
#: neither hypothesis locks the other out (0.1 and 0.3 /s measured 0.0002 and 0.0007 deg worse
#: on the grid); and the adaptive hypothesis' probability before the first sample [-].
SWITCH_RATE = 0.03
BANK_PRIOR = 0.5


@dataclass(frozen=True, slots=True, kw_only=True)
class PoseFree:
    """What the robust filter runs, in place of :class:`RobustConfig`'s ``adaptation`` and
    ``beta_terms``, when it has no pose block (a log without position and heading, or
    ``use_gnss=False``): :meth:`RobustConfig.without_pose`.

    Parameters
    ----------
    adaptation : AdaptationConfig
        Without the pose only the front/rear balance of the stiffness scales is observable in
        steady cornering, not their level (:mod:`.adaptive`, "Without the pose"): the robust
        default (:data:`NO_POSE_ADAPTATION`) adapts no yaw-inertia scale and no stiffness above
        0.5 tire utilisation.
    beta_terms : BetaTerms
        Without the pose the measurements barely correct beta, so a correction term cannot see
        the model's error (:mod:`.beta_budget`): the robust default
        (:data:`NO_POSE_BETA`) has a beta and a timing term and the parameter block's part of
        sigma_P at full scale instead.
    """

    adaptation: AdaptationConfig = NO_POSE_ADAPTATION
    beta_terms: BetaTerms = NO_POSE_BETA


@dataclass(frozen=True, slots=True, kw_only=True)
class RobustConfig:
    """Settings of :class:`.robust_filter.RobustFilter`: its defaults are the robust method's
    (``method="robust"``); :meth:`ukf` is the plain UKF's.

    ``adaptation`` and ``beta_terms`` are the settings with the pose block; a filter without it
    runs :meth:`without_pose`, these settings with ``pose_free``'s in their place (the one
    place where the pose changes the settings). What no user tunes is a module constant with
    its reason (:data:`STALE_FIX_AGE`, :data:`NIS_WINDOW`, :data:`SWITCH_RATE`, ...).

    Parameters
    ----------
    base : EkfConfig
        Low-speed policy, the innovation gate, the process-noise budget of the paper's states
        and the R floors, shared with the EKF (:data:`ROBUST_BASE`).
    model : ModelOptions
        Tire-model extensions and the state blocks.
    adaptation : AdaptationConfig
        Excitation gates of the parameter block, with the pose (default: the yaw-inertia scale
        adapted, no quasi-steady gate).
    pose_free : PoseFree
        ``adaptation`` and ``beta_terms`` of a filter without the pose block.
    use_gnss : bool
        Fuse position/heading when the log has them (needs ``model.pose``).
    beta_terms : BetaTerms
        The consider terms of the reported beta_std with the pose (:mod:`.beta_budget`;
        default :data:`POSE_BETA`).
    beta_noise_scale : float
        Factor on the propagated (noise-driven) standard deviation of beta [-] (1: as
        propagated; the robust default 0.1, :mod:`.beta_budget`), on the part that the
        friction state (or with ``BetaTerms.parameters`` the parameter block) does not explain;
        that part is reported at full scale.
    heading_noise, position_noise : float
        Process noise of psi [rad/sqrt(s)] and X, Y [m/sqrt(s)] (what the planar kinematics
        miss: slip of the yaw-rate integration, CG motion from roll).
    heading_floor, position_floor : float
        Floors of the pose R [rad], [m] (:mod:`.gnss`).
    nis_monitor : bool
        Run the divergence monitor (:data:`NIS_WINDOW`).
    input_noise : bool
        Q takes in the white noise of the model's inputs, the steer angle and the
        accelerations of the loads (the sensor noise's ``steer_std``, ``accel_std``),
        propagated through the transition at the prior mean
        (:func:`.robust_transition.input_columns`; docs/robust.md, "Inputs' noise").
    model_bank : bool
        With the parameter block: run a second filter with the parameters fixed at the file's
        values beside the adaptive one and report their probability-weighted mixture
        (:mod:`.model_bank`). Batch only (:meth:`RobustFilter.run`, ``run_pieces``): the online
        :meth:`RobustFilter.step` advances one filter; an online bank runs two filters, the
        second from :meth:`RobustFilter.fixed_twin`, and mixes them with
        :func:`.model_bank.mode_probabilities` and :func:`.model_bank.mixture_moments`.
    method : str
        Name recorded in the estimates' metadata.
    """

    base: EkfConfig = ROBUST_BASE
    model: ModelOptions = field(default_factory=ModelOptions)
    adaptation: AdaptationConfig = field(default_factory=AdaptationConfig)
    pose_free: PoseFree = field(default_factory=PoseFree)
    use_gnss: bool = True
    beta_terms: BetaTerms = POSE_BETA
    beta_noise_scale: float = 0.1
    heading_noise: float = math.radians(0.02)
    position_noise: float = 0.01
    heading_floor: float = HEADING_FLOOR
    position_floor: float = POSITION_FLOOR
    nis_monitor: bool = True
    input_noise: bool = True
    model_bank: bool = True
    method: str = "robust"

    def __post_init__(self) -> None:
        for name in ("beta_noise_scale", "heading_noise", "position_noise", "heading_floor",
                     "position_floor"):
            check_positive("RobustConfig", name, getattr(self, name), allow_zero=True)
        if self.model.adaptive_yaw_inertia:
            # RobustFilter sets it from the adaptation in use (with or without the pose)
            raise ValueError("RobustConfig: the yaw-inertia scale is adapted where "
                             "adaptation.yaw_inertia (AdaptationConfig) says so; leave "
                             "model.adaptive_yaw_inertia False")

    def without_pose(self) -> RobustConfig:
        """The settings a filter without the pose block runs: these, with ``pose_free``'s
        adaptation and beta_std terms in place of ``adaptation`` and ``beta_terms``."""
        return dataclasses.replace(self, adaptation=self.pose_free.adaptation,
                                   beta_terms=self.pose_free.beta_terms)

    @classmethod
    def ukf(cls) -> RobustConfig:
        """The plain UKF: the paper's model, Q and R (no inputs' noise), no GNSS, no
        adaptation, no monitor, no bank, beta_std the propagated P's."""
        none = BetaTerms()
        return cls(model=ModelOptions.paper(), use_gnss=False, nis_monitor=False,
                   input_noise=False, method="ukf", base=EkfConfig(), beta_terms=none,
                   pose_free=PoseFree(adaptation=AdaptationConfig(), beta_terms=none),
                   beta_noise_scale=1.0, model_bank=False)

    def as_dict(self) -> dict[str, Any]:
        """The settings as a plain (JSON-able) dict."""
        return dataclasses.asdict(self)
