"""Online sensor offsets: a small Kalman filter on the three constant offsets a log carries,
updated only when the data excite them (docs/offsets.md).

States x = [delta0, b_r, a_y0, s]: the steer channel's offset [rad], the yaw-rate bias [rad/s],
the lateral-acceleration offset [m/s^2] (an IMU's mounting and a road's bank read the same) and,
with a heading channel, s = psi - integral of the measured yaw rate [rad], the heading's
integration constant. The offsets are a random walk with a small Q, from a prior of 0 with the
standard deviation a car's offsets have (:data:`PRIOR_STD`). The log is cut into windows of
:data:`WINDOW` s; at the end of each window the filter is updated with the pseudo-measurements
whose gate the window meets (each window's means, its noise the sensors' white noise over the
window's samples plus a model floor):

* straight and steady (speed above :data:`MIN_SPEED`, |r| and |a_y| small, steer, r and a_y
  steady across the window's sub-windows): the linear single-track steady-state yaw rate
  ``r_m = V (delta_m - delta0) / (L + K V^2) + b_r`` (K the vehicle file's understeer gradient;
  Gillespie 1992, eq. 6-15; Rajamani 2012, sec. 3.4);
* steady (straight or cornering, |a_y| below :data:`STEADY_AY`): ``a_y,m - V r_m = a_y0 - V b_r``
  (the body's a_y = dv_y/dt + V r with dv_y/dt ~ 0 when steady);
* standstill (speed below :data:`STANDSTILL_SPEED`, steer steady): ``r_m = b_r``,
  ``a_y,m = a_y0``;
* a new heading fix psi_m: ``psi_m - integral r_m dt = s``, s carried from fix to fix as
  ``s' = s - b_r dt`` with the gyro's integrated white noise as its Q.

delta0 and b_r enter the first as ``delta0 + (L + K V^2) / V b_r``: at one speed only that sum is
seen, and speed changes, standstill or a heading separate them. The offsets applied
(subtracted from their channels, at each sample the values learned up to that sample: causal)
are their posterior means where two conditions hold, 0 elsewhere: the offsets are jointly away
from 0 (x' P^-1 x above the 99 % chi-square quantile, :data:`CHI2_99`: a noisy estimate of
offsets that are not there costs beta as an offset does), and the offset is determined (its std
below :data:`DETERMINED` of its prior's: where the data see only delta0 + c b_r or
a_y0 - V b_r, the mean of a part they do not determine is the priors' split of the sum, not a
measurement of it). Why these two: docs/offsets.md, "What is applied". An estimate beyond
:data:`LIMIT` stops the learner (nothing is applied from there on) and says so. As in
openpilot's ``paramsd`` (selfdrive/locationd/paramsd.py: the angle offset learned by a Kalman
filter only while driving in the linear range, with validity ranges), the covariance is kept
bounded: no variance grows beyond its prior's.

References
----------
Gillespie, T. D. (1992). *Fundamentals of Vehicle Dynamics*, SAE, ch. 6.
Rajamani, R. (2012). *Vehicle Dynamics and Control*, 2nd ed., Springer, sec. 3.4.
comma.ai openpilot, ``selfdrive/locationd/paramsd.py`` (MIT licence).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import kernel
from sideslip.estimators.baselines import understeer_gradient
from sideslip.estimators.gnss import HEADING_FLOOR
from sideslip.estimators.offset_kalman import bound, distance_from_zero, mul_t, update
from sideslip.estimators.offset_windows import (
    SUB_WINDOWS,
    WINDOW,
    Signal,
    Windows,
    windows,
)
from sideslip.params.noise import NoiseSpec
from sideslip.params.vehicle import VehicleParams

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class Offset(IntEnum):
    """The learner's states (module docstring)."""

    STEER = 0
    YAW_RATE = 1
    AY = 2
    HEADING = 3


#: The offsets, in state order: (name in the estimates' columns, recording channel, unit).
OFFSETS: tuple[tuple[str, str, str], ...] = (
    ("steer_offset", "steer", "rad"), ("yaw_rate_bias", "yaw_rate", "rad/s"),
    ("ay_offset", "ay", "m/s^2"))
N_OFFSETS = 3
#: Prior standard deviation of each offset: a car's steering zero within 1 deg, an automotive
#: gyro's bias within 1 deg/s, an IMU mounted within ~2 deg of level or a road banked ~2 deg
#: (g sin 1.75 deg = 0.3 m/s^2).
PRIOR_STD = (math.radians(1.0), math.radians(1.0), 0.3)
#: Validity: an estimate beyond this stops the learner (3 prior standard deviations).
LIMIT = tuple(3.0 * s for s in PRIOR_STD)
#: Random walk: over 1000 s an offset drifts by a tenth of its prior std (temperature drift of a
#: gyro, a load change); variance rate [unit^2/s].
WALK_TIME = 1000.0
WALK_VAR = tuple((0.1 * s) ** 2 / WALK_TIME for s in PRIOR_STD)
#: The 99 % quantiles of chi-square with 1, 2, 3 degrees of freedom: the offsets are applied
#: where x' P^-1 x over the offsets learned exceeds it (jointly away from 0).
CHI2_99 = (6.635, 9.210, 11.345)
#: An offset is determined where its std is below this share of its prior's: only a determined
#: offset is applied.
DETERMINED = 0.5
#: Gates: speed [m/s] above which the steady-state equations hold, below which the car stands.
MIN_SPEED = 5.0
STANDSTILL_SPEED = 0.1
#: Straight: |r| [rad/s] (2 deg/s) and |a_y| [m/s^2] of every sub-window mean.
STRAIGHT_YAW_RATE = math.radians(2.0)
STRAIGHT_AY = 1.0
#: Steady cornering: |a_y| [m/s^2] below which the a_y equation is used (roll's gravity term
#: grows with a_y: :data:`AY_FLOOR_SLOPE`).
STEADY_AY = 4.0
#: Steadiness: the spread of the sub-window means of steer [rad], r [rad/s] and a_y [m/s^2] at
#: most this plus 4 times the noise of a sub-window mean. What is left of a transient enters
#: the noise of each window (:data:`YAW_LAG`, the a_y equation's lever).
STEADY_STEER = math.radians(0.3)
STEADY_YAW_RATE = math.radians(1.0)
STEADY_AY_SPREAD = 1.0
#: The yaw rate's lag behind its steady state [s] (|2 zeta / omega_n - T_z| of the linear
#: single-track model's yaw response, 0.05-0.15 s for cars; Gillespie 1992, ch. 6): a window
#: whose r changes by dr has its mean r that lag times dr / WINDOW off the steady state.
YAW_LAG = 0.2
#: Model floors of the pseudo-measurements: yaw rate [rad/s] (tire relaxation, road crown,
#: wind); a_y [m/s^2] plus a share of |a_y| (gravity through body roll, ~0.5 deg per m/s^2 of
#: a_y: g sin 0.5 deg ~ 0.09) and of |V r| (wheel-speed scale error, 1 %).
YAW_FLOOR = math.radians(0.1)
AY_FLOOR = 0.05
AY_FLOOR_SLOPE = 0.1
SPEED_SCALE_STD = 0.01
#: The understeer gradient's uncertainty: this share of |K| plus :data:`UNDERSTEER_ABS`
#: [s^2/m]; its error on the straight-line equation is |r| V^2 dK / (L + K V^2).
UNDERSTEER_REL = 0.5
UNDERSTEER_ABS = 5e-4
#: Gyro scale-factor error [-] in the heading state's Q (|delta psi| times it).
GYRO_SCALE_STD = 0.005
#: A heading innovation beyond this many std restarts the heading state (a jump of the fix).
HEADING_GATE = 5.0

#: Bits of a window's ``used`` output: which pseudo-measurements it took.
USED_STRAIGHT, USED_STEADY, USED_STANDSTILL, USED_HEADING = 1, 2, 4, 8


class OffsetParams(NamedTuple):
    """What the learner's kernel reads (:func:`offset_params`): vehicle (wheelbase [m],
    understeer gradient K and its std [s^2/m], the steady-state v_y / r lever
    b - m a V^2 / (L C_r) as b [m] and m a / (L C_r) [s^2/m]), the sensors' white noise per
    sample [rad], [rad/s], [m/s^2], [rad], the sample interval [s], samples per sub-window."""

    wheelbase: float
    understeer: float
    understeer_std: float
    lever: float
    lever_speed: float
    steer_std: float
    gyro_std: float
    accel_std: float
    heading_std: float
    dt: float
    sub_samples: int


def offset_params(vehicle: VehicleParams, noise: NoiseSpec, dt: float) -> OffsetParams:
    """The kernel's parameters from the vehicle file, the noise the filter assumes and the
    sample interval ``dt`` [s]."""
    k = understeer_gradient(vehicle)
    sub = max(1, round(WINDOW / (SUB_WINDOWS * dt)))
    body = vehicle.body
    c_r = 2.0 * vehicle.tires.cornering_stiffness_rear
    return OffsetParams(vehicle.wheelbase, k, UNDERSTEER_REL * abs(k) + UNDERSTEER_ABS,
                        body.cg_to_rear_axle,
                        body.mass * body.cg_to_front_axle / (body.wheelbase * c_r),
                        noise.steer_std, noise.gyro_std, noise.accel_std,
                        math.hypot(noise.heading_std, HEADING_FLOOR), dt, sub)


class Carry(IntEnum):
    """The learner's scalars carried from window to window (:class:`LearnerCarry`): whether
    the heading state runs (1.0), the last window's time [s], the last heading fix's time [s]
    and yaw-rate integral [rad], and the offset that left its range (-1: none)."""

    HEADING_ON = 0
    LAST_T = 1
    LAST_FIX_T = 2
    LAST_INTEGRAL = 3
    REFUSED = 4


class LearnerCarry(NamedTuple):
    """The learner after the windows so far: states x (4, :class:`Offset` order), their
    covariance P (4 x 4) and the scalars of :class:`Carry`."""

    x: Array
    p: Array
    clock: Array


def learned_prior(learned: tuple[bool, bool, bool]) -> Array:
    """The prior std of each offset, 0 for one not learned (held at 0)."""
    return np.array([s if on else 0.0 for s, on in zip(PRIOR_STD, learned, strict=True)])


def initial_carry(learned: tuple[bool, bool, bool] = (True, True, True)) -> LearnerCarry:
    """The learner before a log's first window: the prior, no heading, not stopped."""
    p = np.zeros((4, 4))
    p[:N_OFFSETS, :N_OFFSETS] = np.diag(learned_prior(learned) ** 2)
    clock = np.zeros(len(Carry))
    clock[Carry.LAST_T] = math.nan  # the first window takes no random-walk step
    clock[Carry.REFUSED] = -1.0
    return LearnerCarry(np.zeros(4), p, clock)


@kernel
def _drive_update(x: Array, p: Array, mean: Array, spread: Array, peak: Array, usable: bool,
                  p_: OffsetParams) -> int:
    """The pseudo-measurements of one window whose gates hold (module docstring: standstill,
    straight and steady, steady), ``x`` and ``p`` updated in place; the bits taken."""
    m_sub = float(p_.sub_samples)
    m_win = m_sub * SUB_WINDOWS
    v, r, a = mean[Signal.SPEED], mean[Signal.YAW_RATE], mean[Signal.AY]
    d_r = spread[Signal.YAW_RATE]
    root = math.sqrt(m_sub)
    steady = (usable
              and spread[Signal.STEER] <= STEADY_STEER + 4.0 * p_.steer_std / root
              and d_r <= STEADY_YAW_RATE + 4.0 * p_.gyro_std / root
              and spread[Signal.AY] <= STEADY_AY_SPREAD + 4.0 * p_.accel_std / root)
    var_r = p_.gyro_std**2 / m_win
    var_d = p_.steer_std**2 / m_win
    var_a = p_.accel_std**2 / m_win
    if steady and peak[Signal.SPEED] < STANDSTILL_SPEED:
        h = np.zeros((2, 4))
        h[0, Offset.YAW_RATE] = 1.0
        h[1, Offset.AY] = 1.0
        rr = np.zeros((2, 2))
        rr[0, 0] = var_r + YAW_FLOOR**2
        rr[1, 1] = var_a + AY_FLOOR**2
        update(x, p, h, np.array([r - x[1], a - x[2]]), rr)
        return USED_STANDSTILL
    if not (steady and v - spread[Signal.SPEED] > MIN_SPEED and peak[Signal.AY] < STEADY_AY):
        return 0
    # the a_y equation a_y - V r = a_y0 - V b_r: its noise with V's scale error, roll's
    # gravity and what is left of a transient, dv_y = (b - m a V^2 / (L C_r)) dr
    lever = abs(p_.lever - p_.lever_speed * v * v)
    var_ay = (var_a + v * v * var_r + AY_FLOOR**2 + (AY_FLOOR_SLOPE * a) ** 2
              + (SPEED_SCALE_STD * v * r) ** 2 + (lever * d_r / WINDOW) ** 2)
    innovation_ay = (a - mean[Signal.SPEED_YAW_RATE]) - (x[2] - v * x[1])
    if not (peak[Signal.YAW_RATE] < STRAIGHT_YAW_RATE and peak[Signal.AY] < STRAIGHT_AY):
        h = np.zeros((1, 4))
        h[0, Offset.YAW_RATE] = -v
        h[0, Offset.AY] = 1.0
        update(x, p, h, np.array([innovation_ay]), np.array([[var_ay]]))
        return USED_STEADY
    # straight: r = g (steer - delta0) + b_r, g = V / (L + K V^2), averaged over the window
    gain = mean[Signal.GAIN]
    den = p_.wheelbase + p_.understeer * v * v
    model = abs(r) * v * v * p_.understeer_std / den
    var_yaw = (var_r + gain * gain * var_d + YAW_FLOOR**2 + model * model
               + (YAW_LAG * d_r / WINDOW) ** 2)
    h = np.zeros((2, 4))
    h[0, Offset.STEER] = -gain
    h[0, Offset.YAW_RATE] = 1.0
    h[1, Offset.YAW_RATE] = -v
    h[1, Offset.AY] = 1.0
    rr = np.zeros((2, 2))
    rr[0, 0] = var_yaw
    rr[1, 1] = var_ay
    rr[0, 1] = rr[1, 0] = -v * var_r  # both read the same mean yaw rate
    innovation = np.array([r - (mean[Signal.GAIN_STEER] - gain * x[0] + x[1]), innovation_ay])
    update(x, p, h, innovation, rr)
    return USED_STRAIGHT | USED_STEADY


@kernel
def _heading_update(x: Array, p: Array, clock: Array, fix_t: float, fix_psi: float,
                    fix_integral: float, p_: OffsetParams) -> int:
    """A new heading fix (module docstring): ``x``, ``p`` and ``clock`` updated in place; the
    bits taken."""
    used = 0
    z = fix_psi - fix_integral
    r_var = p_.heading_std**2
    if clock[Carry.HEADING_ON] > 0.5:
        gap = fix_t - clock[Carry.LAST_FIX_T]
        turned = fix_integral - clock[Carry.LAST_INTEGRAL]
        # s' = s - b_r gap, Q the gyro's integrated white noise and scale error
        x[Offset.HEADING] -= x[Offset.YAW_RATE] * gap
        f = np.eye(4)
        f[Offset.HEADING, Offset.YAW_RATE] = -gap
        p[:, :] = mul_t(mul_t(f, p), f)
        p[Offset.HEADING, Offset.HEADING] += (p_.gyro_std**2 * p_.dt * gap
                                              + (GYRO_SCALE_STD * turned) ** 2)
        innovation = (z - x[Offset.HEADING] + math.pi) % (2.0 * math.pi) - math.pi
        s_var = p[Offset.HEADING, Offset.HEADING] + r_var
        if abs(innovation) <= HEADING_GATE * math.sqrt(s_var):
            h = np.zeros((1, 4))
            h[0, Offset.HEADING] = 1.0
            update(x, p, h, np.array([innovation]), np.array([[r_var]]))
            used = USED_HEADING
        else:
            clock[Carry.HEADING_ON] = 0.0
    if clock[Carry.HEADING_ON] < 0.5:  # (re)start s at this fix, uncorrelated with the offsets
        x[Offset.HEADING] = z
        p[Offset.HEADING, :] = 0.0
        p[:, Offset.HEADING] = 0.0
        p[Offset.HEADING, Offset.HEADING] = r_var
        clock[Carry.HEADING_ON] = 1.0
    clock[Carry.LAST_FIX_T], clock[Carry.LAST_INTEGRAL] = fix_t, fix_integral
    return used


@kernel
def _learn(x_in: Array, p_in: Array, clock_in: Array, t: Array, mean: Array, spread: Array,
           peak: Array, usable: BoolArray, fix_t: Array, fix_psi: Array, fix_integral: Array,
           fix_new: BoolArray, prior_std: Array, walk_var: Array, limit: Array,
           p_: OffsetParams) -> tuple[Array, Array, Array, NDArray[np.int64], NDArray[np.int64],
                                      Array, Array, Array]:
    """The learner over the windows (module docstring), from the carry (x, P, clock) of the
    windows before: per window the offsets and their std after it, the offsets' squared
    Mahalanobis distance from 0 (:func:`~.offset_kalman.distance_from_zero`), the bits of the
    pseudo-measurements it took, and -1 or, once stopped, the offset that left its range;
    then the carry after the last window."""
    count = t.shape[0]
    values = np.zeros((count, N_OFFSETS))
    stds = np.zeros((count, N_OFFSETS))
    used = np.zeros(count, dtype=np.int64)
    stopped = np.full(count, -1, dtype=np.int64)
    distance = np.zeros(count)
    x, p, clock = x_in.copy(), p_in.copy(), clock_in.copy()
    prior_var = prior_std**2
    for j in range(count):
        refused = int(clock[Carry.REFUSED])
        if refused < 0:
            last_t = clock[Carry.LAST_T]
            step = 0.0 if math.isnan(last_t) else t[j] - last_t
            clock[Carry.LAST_T] = t[j]
            for i in range(N_OFFSETS):
                p[i, i] += walk_var[i] * step
            used[j] = _drive_update(x, p, mean[j], spread[j], peak[j], usable[j], p_)
            if fix_new[j]:
                used[j] |= _heading_update(x, p, clock, fix_t[j], fix_psi[j], fix_integral[j],
                                           p_)
            bound(p, prior_var)
            for i in range(N_OFFSETS):
                if abs(x[i]) > limit[i]:
                    refused = i
            clock[Carry.REFUSED] = refused
            distance[j] = distance_from_zero(x, p)
        values[j] = x[:N_OFFSETS]
        stds[j] = np.sqrt(np.diag(p)[:N_OFFSETS])
        stopped[j] = refused
    return values, stds, distance, used, stopped, x, p, clock


class WindowsLearned(NamedTuple):
    """The learner's outputs per window (:func:`_learn`), with what is applied after each."""

    value: Array
    std: Array
    distance: Array
    used: NDArray[np.int64]
    stopped: NDArray[np.int64]
    applied: Array


def learn_windows(w: Windows, carry: LearnerCarry, learned: tuple[bool, bool, bool],
                  params: OffsetParams) -> tuple[WindowsLearned, LearnerCarry]:
    """:func:`_learn` over windows ``w`` from ``carry``, and what is applied after each
    window: where the offsets are jointly away from 0, those the log determines (module
    docstring)."""
    walk = np.array([q if on else 0.0 for q, on in zip(WALK_VAR, learned, strict=True)])
    values, stds, distance, used, stopped, x, p, clock = _learn(
        carry.x, carry.p, carry.clock, w.t, w.mean, w.spread, w.peak, w.usable, w.fix_t,
        w.fix_psi, w.fix_integral, w.fix_new, learned_prior(learned), walk, np.array(LIMIT), params)
    found = (distance > CHI2_99[sum(learned) - 1]) & (stopped < 0)
    sure = stds < DETERMINED * np.array(PRIOR_STD)[None, :]
    applied = np.where(found[:, None] & sure & np.array(learned)[None, :], values, 0.0)
    return (WindowsLearned(values, stds, distance, used, stopped, applied),
            LearnerCarry(x, p, clock))


def window_counts(used: NDArray[np.int64]) -> dict[str, int]:
    """The windows each pseudo-measurement took."""
    return {name: int(np.count_nonzero(used & bit)) for name, bit in (
        ("straight", USED_STRAIGHT), ("steady", USED_STEADY), ("standstill", USED_STANDSTILL),
        ("heading", USED_HEADING))}


@dataclass(frozen=True, slots=True)
class LearnedOffsets:
    """The learner's result over a log (:func:`learn_offsets`), per sample: the offsets'
    estimates and std after the samples up to it (the prior before the first window ends),
    [n, 3] in :data:`OFFSETS` order, their squared Mahalanobis distance from 0 [n], and the
    offsets applied there (the estimate where that distance exceeds :data:`CHI2_99` and the
    offset is determined; 0 elsewhere, where not learned, and after the learner stopped);
    ``learned`` the offsets it was asked to learn (the others are a sensors file's),
    ``stopped`` the offset that left its range (-1: none) and the time [s], ``windows_used``
    the windows each pseudo-measurement took."""

    value: Array
    std: Array
    distance: Array
    applied: Array
    learned: tuple[bool, bool, bool]
    stopped: int
    stopped_at: float
    windows_used: dict[str, int]


def learn_offsets(t: Array, speed: Array, steer: Array, yaw_rate: Array, ay: Array,
                  usable: BoolArray, heading: Array | None, heading_fresh: BoolArray | None,
                  params: OffsetParams, learned: tuple[bool, bool, bool] = (True, True, True)
                  ) -> LearnedOffsets:
    """Run the learner (module docstring) over a log's arrays on a regular time base.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Time [s], regular (interval ``params.dt``).
    speed, steer, yaw_rate, ay : ndarray, shape (n,)
        Measured speed [m/s], road-wheel angle [rad], yaw rate [rad/s], lateral acceleration
        [m/s^2].
    usable : ndarray of bool, shape (n,)
        Samples whose measurements are available (a window with one that is not is skipped).
    heading, heading_fresh : ndarray, optional
        Heading [rad] (held between fixes) and where a new fix arrives; None without.
    params : OffsetParams
        From :func:`offset_params`.
    learned : tuple of 3 bool
        The offsets to learn; one not learned is held at 0 with no uncertainty (a sensors file
        gives it: it is removed already).
    """
    w, _ = windows(t, speed, steer, yaw_rate, ay, usable, heading, heading_fresh, params)
    out, _ = learn_windows(w, initial_carry(learned), learned, params)
    # window j's result holds from its last sample to the next window's last sample; before
    # the first window ends, the prior and nothing applied
    at = np.searchsorted(w.end, np.arange(len(t)), side="right") - 1
    first = (at < 0)[:, None]
    at = np.maximum(at, 0)
    prior = learned_prior(learned)
    if len(w.end):
        value = np.where(first, 0.0, out.value[at])
        std = np.where(first, prior[None, :], out.std[at])
        far = np.where(first[:, 0], 0.0, out.distance[at])
        applied = np.where(first, 0.0, out.applied[at])
    else:
        value, applied = np.zeros((len(t), 3)), np.zeros((len(t), 3))
        std, far = np.broadcast_to(prior, (len(t), 3)).copy(), np.zeros(len(t))
    stop = int(out.stopped[-1]) if len(out.stopped) else -1
    stop_at = float(w.t[np.argmax(out.stopped >= 0)]) if stop >= 0 else math.nan
    return LearnedOffsets(value, std, far, applied, learned, stop, stop_at, window_counts(out.used))
