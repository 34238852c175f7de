"""Online adaptation of friction and cornering stiffness: random walks gated by excitation
(design and measurements: docs/robust.md, section 3).

The robust filter carries ln mu, ln k_f, ln k_r (and, with the pose, ln s_Iz) as states
(:mod:`.robust_model`): the tires use mu = exp(ln mu) and C_i = k_axle C_alpha0,i g(Fz_i), the
yaw equation Iz = s_Iz Iz_file. They are random walks (:data:`STIFFNESS_RATE`,
:data:`FRICTION_RATE`, :data:`YAW_INERTIA_RATE` in ln-space) whose noise is switched on only
while the data can tell them apart from the other states (:func:`excitation_gates`):

* k_f, k_r while the a-priori lateral acceleration |r Vx| >= :data:`MIN_LATERAL_ACCEL` and
  Vx >= :data:`EXCITATION_MIN_SPEED` (driving straight, any k explains zero force at zero slip);
* mu while, also, the largest tire utilisation |Fy_i| / (mu Fz_i) >= :data:`MIN_UTILISATION`
  (mu sets only the peak of the curve);
* s_Iz in yaw transients only, |Mz| / (s_Iz Iz) >= :data:`MIN_YAW_ACCEL` (in steady cornering
  r' = 0 and Iz is unobservable; Wenzel et al. 2006, dual estimation of states and inertial
  parameters);
* :class:`AdaptationConfig` holds what differs with and without the pose: whether s_Iz is a
  state, the quasi-steady gate ``max_yaw_accel`` (k and mu only while |Mz| / Iz is below it)
  and ``max_stiffness_utilisation`` (without the pose only the front/rear balance of k is
  observable in steady cornering, so k adapts only where the tire is near-linear).

Nothing is excited while the filter settles after a (re)start. While not excited a parameter is
*frozen*: the intensity of its random walk is 0 and its rows of the Kalman gain are zeroed (a
Schmidt "consider" update), so neither its mean nor its variance moves on noise-level
information. The priors (:data:`STIFFNESS_PRIOR_STD`, :data:`FRICTION_PRIOR_STD`,
:data:`YAW_INERTIA_PRIOR_STD`, ln-space) put a car's real stiffness at 0.7-1.4 times its file
inside 2 sigma, and a wet road's halved mu inside 2 sigma.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import inline_kernel
from sideslip.estimators.state import State

Array = NDArray[np.float64]


#: Random-walk intensities of ln k (front and rear), ln mu and ln s_Iz while excited
#: [1/sqrt(s)]: a 2 %/sqrt(s) drift, slow against the maneuvers and fast against tire warm-up,
#: wear and a change of road over tens of seconds. Measured on the robustness grid: 0.05 let mu
#: wander in steady turns and widened beta_std without improving beta; 0.01 was worse (mean
#: 0.07 against 0.065 deg on 23 hard cells).
STIFFNESS_RATE = FRICTION_RATE = YAW_INERTIA_RATE = 0.02

#: Initial std of ln k and ln mu [-] (x1.28 and x1.42 at 1 sigma: a car's real stiffness is
#: commonly 0.7-1.4 times its file, inside 2 sigma; a wet road halves mu). A 0.35 stiffness
#: prior let the scales run from 1 where the file is right (k 0.88 on the nominal paper-sine);
#: 0.25 measured better on the grid's hard cells (0.061-0.064 against 0.063-0.065 deg).
STIFFNESS_PRIOR_STD = 0.25
FRICTION_PRIOR_STD = 0.35

#: Initial std of ln s_Iz [-] (x1.22 at 1 sigma: a file's Iz is an estimate itself).
YAW_INERTIA_PRIOR_STD = 0.2

#: |r Vx| of the estimate from which the stiffness scales are excited [m/s^2] (~0.05 g: below
#: it the slip angles are noise-level). 1.0 kept the grid's circle (6 m/s, 0.9 m/s^2) from
#: adapting for 8 s; 0.5 brought the grid's mean from 0.042 to 0.040 deg and its lowest
#: coverage from 86 to 89 % (0.3: as 0.5).
MIN_LATERAL_ACCEL = 0.5

#: Vx below which nothing is excited [m/s].
EXCITATION_MIN_SPEED = 5.0

#: max |Fy| / (mu Fz) of the estimate from which mu is excited [-]: Dugoff's force does not
#: depend on mu up to 0.5 utilisation, and the filter reads the utilisation with its own mu, so
#: on a road of half the file's grip it reads half the real one. 0.55 kept the gate shut on the
#: circle at mu 0.5 until the front axle saturated (mu then collapsed to 0.13, beta 1.8 deg
#: off); 0.45 brought those cells from 0.18 to 0.10 deg and the grid from 0.046 to 0.042 deg.
MIN_UTILISATION = 0.45

#: The quasi-steady gate (``max_yaw_accel``), where it is on, holds mu too: in a yaw transient
#: a wrong Iz is otherwise explained by a wrong grip as well.
FRICTION_STEADY = True

#: |Mz| / (s_Iz Iz) of the estimate from which the yaw-inertia scale is excited [rad/s^2]: in
#: steady cornering r' = 0 and Iz is unobservable.
MIN_YAW_ACCEL = 0.5


@dataclass(frozen=True, slots=True, kw_only=True)
class AdaptationConfig:
    """The excitation gates of the adapted parameters that differ with and without the pose
    (module docstring): the defaults are the robust method's with the pose (the yaw-inertia
    scale adapted, no quasi-steady gate); ``RobustConfig.pose_free`` holds the ones without it.
    The random walks, priors and the other thresholds are module constants
    (:data:`STIFFNESS_RATE`, :data:`MIN_LATERAL_ACCEL`, ...).

    Parameters
    ----------
    max_stiffness_utilisation : float
        Linear-range gate of the stiffness scales: excited only while max |Fy| / (mu Fz) of
        the estimate is at most this [-] (``inf``: no gate, the default with the pose; 0.4-0.5
        was measured worse there, it leaves k too few samples; docs/robust.md).
    max_yaw_accel : float
        Quasi-steady gate of the stiffness scales (and mu, :data:`FRICTION_STEADY`): excited
        only while the yaw acceleration of the estimate, |Mz| / Iz from the force states, is at
        most this [rad/s^2] (``inf``: no gate, the default; module docstring).
    yaw_inertia : bool
        Adapt the yaw-inertia scale s_Iz (a state of the parameter block; module docstring).
    """

    max_stiffness_utilisation: float = math.inf
    max_yaw_accel: float = math.inf
    yaw_inertia: bool = True

    # the constants under the names parameter_noise and parameter_prior read: class
    # attributes, not fields (unannotated), so not settings

    def __post_init__(self) -> None:
        for name in ("max_stiffness_utilisation", "max_yaw_accel"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
                raise ValueError(f"AdaptationConfig.{name} must be a number >= 0 (inf: no "
                                 f"gate), got {value!r}")


@dataclass(frozen=True, slots=True)
class Excitation:
    """Outcome of the excitation test of one sample.

    Parameters
    ----------
    stiffness : bool
        The stiffness scales may move.
    friction : bool
        mu may move.
    lateral_accel : float
        |r Vx| of the estimate [m/s^2].
    utilisation : float
        max |Fy_i| / (mu Fz_i) of the estimate [-].
    yaw_inertia : bool
        The yaw-inertia scale may move.
    """

    stiffness: bool
    friction: bool
    lateral_accel: float
    utilisation: float
    yaw_inertia: bool = False


def excitation(x: Array, fz: Array, mu: float, config: AdaptationConfig,
               yaw_accel: float = 0.0) -> Excitation:
    """The excitation test (module docstring) at the state ``x`` with loads ``fz`` (4,) [N].

    ``yaw_accel`` is the estimate's yaw acceleration [rad/s^2] for the quasi-steady gate.
    """
    vx = float(x[State.VX])
    lat = abs(float(x[State.YAW_RATE]) * vx)
    fy = np.abs(x[int(State.FY_FL):int(State.FY_RR) + 1])
    grip = mu * np.maximum(fz, 1.0)
    util = float(np.max(fy / grip))
    stiff, fric, inertia = excitation_gates(
        vx, lat, util, yaw_accel, EXCITATION_MIN_SPEED, MIN_LATERAL_ACCEL, config.max_yaw_accel,
        config.max_stiffness_utilisation, MIN_UTILISATION, FRICTION_STEADY, MIN_YAW_ACCEL)
    return Excitation(stiffness=stiff, friction=fric, lateral_accel=lat, utilisation=util,
                      yaw_inertia=inertia)


@inline_kernel
def excitation_gates(vx: float, lat: float, util: float, yaw_accel: float, min_speed: float,
                     min_lateral_accel: float, max_yaw_accel: float,
                     max_stiffness_utilisation: float, min_utilisation: float,
                     friction_steady: bool, min_yaw_accel: float) -> tuple[bool, bool, bool]:
    """The gates of the excitation test (module docstring; the thresholds of
    :class:`AdaptationConfig`) for the speed ``vx`` [m/s], the lateral acceleration ``lat``
    [m/s^2], the utilisation ``util`` and the yaw acceleration [rad/s^2]: whether the
    stiffness scales, mu and the yaw-inertia scale may move."""
    moving = vx >= min_speed
    turning = moving and lat >= min_lateral_accel
    steady = abs(yaw_accel) <= max_yaw_accel
    stiff = turning and steady and util <= max_stiffness_utilisation
    fric = turning and util >= min_utilisation and (steady or not friction_steady)
    inertia = moving and abs(yaw_accel) >= min_yaw_accel
    return stiff, fric, inertia
