"""Online adaptation of friction and cornering stiffness: random walks gated by excitation.

The robust filter carries ln mu, ln k_f, ln k_r as states (:mod:`.robust_model`): the tires use
mu = exp(ln mu) and C_i = k_axle C_alpha0,i g(Fz_i). They are random walks whose process noise
is switched on only while the data can tell them apart from the other states.

Observability and the excitation test
-------------------------------------
* **Stiffness scales** k_f, k_r. They set the slip angle a given lateral force needs; driving
  straight every slip angle and force is ~0 and they are unobservable (any k explains zero
  force at zero slip). Excited when the lateral acceleration of the a-priori estimate,
  |r Vx| (the yaw rate and speed states, far less noisy than the raw accelerometer), is at
  least ``min_lateral_accel`` (default 0.5 m/s^2, ~0.05 g) and the speed is above
  ``min_speed`` (5 m/s). The gate only has to keep the scales still on a straight: below it
  the slip angles are noise-level and the unscented update gives k a small gain by itself.
  1.0 m/s^2 (the previous default) kept the circle of the robustness grid, which starts at
  6 m/s and 0.9 m/s^2, from adapting for its first 8 s, while a file with stiffness x0.7 put
  beta 0.15 deg off; 0.5 brought the grid's mean from 0.042 to 0.040 deg and its lowest
  coverage from 86 to 89 % (0.3: 0.040 deg, 89 %; docs/robust.md).
* **Friction** mu. The Dugoff force does not depend on mu at all while 2 C |tan alpha| <= mu Fz
  (lambda >= 1, utilisation |Fy| / (mu Fz) <= 0.5), and the Magic Formula curve of the robust
  default (:mod:`.robust_model`) only weakly (mu sets its curvature, which is small at low
  utilisation): mu is observable only near the limit. Excited when, additionally, the largest
  tire utilisation |Fy_i| / (mu Fz_i) of the estimate is at least ``min_utilisation`` (default
  0.45). The utilisation is computed with the filter's current mu, so on a road of half the
  file's grip it reads half the real one: with 0.55 (just inside Dugoff's nonlinear range) the
  gate stayed closed on the circle at mu 0.5 until the front axle saturated, and mu then
  collapsed to 0.13 to explain the lost force (beta error up to 1.8 deg). 0.45, with mu clipped
  at ``ModelOptions.mu_min`` = 0.3 (packed snow; ice, ~0.1, is outside this default), brings
  those cells from 0.18 to 0.10 deg and the grid's mean from 0.046 to 0.042 deg (seeds 0-1);
  0.7 was measured worse, 0.053 vs 0.047 deg on 29 hard cells.

* **Quasi-steady gate** (``max_yaw_accel``, default 0.5 rad/s^2; ``friction_steady``, default
  on). The stiffness scales and mu are excited only while the yaw acceleration of the estimate,
  |Mz| / Iz from the force states and the file's Iz, is at most ``max_yaw_accel``. In steady
  cornering the axle forces follow from the lateral acceleration and the static moment balance
  alone (Fy_f a = Fy_r b), so the slip angles they need, and with them k_f, k_r, are observable
  without the yaw inertia; in a yaw transient a wrong Iz (or the roll-lagged load transfer
  that Eq 1 lacks) is explained by wrong scales instead. Measured on the robustness grid
  (docs/robust.md): paper-sine with the truth's Iz -20 % 0.130 -> 0.063-0.071 deg (punto,
  seeds 0-1), 0.121 -> 0.067-0.074 deg (suv). 0.1 rad/s^2 starves the adaptation, 0.2-0.4
  are within seed noise of each other; 0.5 adapts a softer truth (stiffness x0.7) faster in
  the sinusoidal maneuvers (slalom, lane-change 0.06-0.09 vs 0.08-0.12 deg at 0.3).

Yaw inertia
-----------
The paper gives no Iz and a file's is an estimate itself. With ``yaw_inertia`` (on in the
robust default with the pose, ``robust_filter.POSE_ADAPTATION``) ln s_Iz is a fourth random
walk, Iz = s_Iz Iz_file in the yaw equation, excited only in yaw transients (the estimate's
|Mz| / (s_Iz Iz) at least ``min_yaw_accel``, 0.5 rad/s^2, and Vx >= ``min_speed``): in steady
cornering r' = 0 and Iz is unobservable. It is the complement of the quasi-steady gate and
replaces it (``POSE_ADAPTATION`` has ``max_yaw_accel = inf``): with the pose fixing beta and the
measured ay the axle forces, what a transient adds is the moment over Iz, and once that has its
own state k may adapt in transients too (Wenzel et al. 2006, dual estimation of states and
inertial parameters). A car 15 % heavier than its file is to this model mostly an Iz error (its
force states are m_file ay, the yaw moment of those forces 13 % short for the truth's Iz).
Measured on the robustness grid (docs/robust.md): mean 0.040 -> 0.038 deg, the cells lost to a
baseline 4 -> 0; with the quasi-steady gate kept 2 were lost (a softer tire's slower moment
build-up read as a larger Iz while k was held). Without the pose it made the grid worse
(0.098 deg, max error 4.75 deg), so ``NO_POSE_ADAPTATION`` leaves it out.

Without the pose
----------------
The gates above are for a filter with the GNSS/INS pose, which anchors beta. Without it only
the front/rear *balance* of the stiffness scales is observable in steady cornering: the axle
forces follow from ay and the moment balance and the slip-angle *difference* from the steer
angle and r L / Vx, but the level of both slip angles (beta) only from how the car responds in
transients, which is where the quasi-steady gate freezes k. On the robustness grid's long
circles the level then ran away near the limit (k_r 2.0, k_f 1.6, mu 0.74 on the suv's
nominal circle, beta 0.5-0.9 deg off). ``RobustConfig.adaptation_without_pose`` (the robust
default ``NO_POSE_ADAPTATION``) therefore drops the quasi-steady gate and excites the scales
only up to 0.5 tire utilisation (``max_stiffness_utilisation``). Measured on the grid without
the pose (``robust-nognss``): mean 0.125 -> 0.096 deg (the paper's EKF 0.181), worst cell
0.68 -> 0.49 deg, coverage band 85 -> 93 of 121 cells; no quasi-steady gate alone 0.113 deg
(worst 0.68), the utilisation gate alone traded cells (circles better, paper-sine x1.4 0.12
-> 0.38 deg on the suv).

Nothing is excited while the filter settles (the ``settle_time`` after a start or restart,
whose samples are not ``valid``): its state is then still the first measurements', and at
22 m/s the first yaw-rate sample's noise alone gave |r Vx| up to 0.7 m/s^2 on a straight.

While not excited the parameter is *frozen*: the intensity of its random walk is exactly 0
and its rows of the Kalman gain are set to 0 (a Schmidt "consider" update,
``robust_filter._update``), so neither its mean nor its variance changes; near-zero slip
angles carry only noise-level information about a stiffness, which would otherwise drift it.
While excited the intensities are ``stiffness_rate`` and ``friction_rate`` [1/sqrt(s)] in
ln-space (default 0.02: a 2 %/sqrt(s) drift, slow against the maneuvers, fast against tire
warm-up, wear and a change of road surface over tens of seconds; 0.05 was measured to let mu
wander in steady turns and inflate beta_std without improving beta; 0.01 was measured worse,
mean 0.07 vs 0.065 deg on 23 hard cells of the grid).

The initial standard deviations are ``stiffness_prior_std`` = 0.25 and ``friction_prior_std``
= 0.35 in ln-space (x1.28 and x1.42 at 1 sigma: a car's real stiffness is commonly 0.7-1.4
times its parameter file, inside 2 sigma; a wet road halves mu). 0.35 for the stiffness let
the scales run further from 1 when the file is right (k -> 0.88 on the nominal paper-sine,
where Dugoff's shape differs from the truth's Magic Formula); 0.25 was measured better on the
grid's hard cells (mean 0.061-0.064 vs 0.063-0.065 deg, fewer cells lost to the EKF).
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
