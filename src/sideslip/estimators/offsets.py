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
#: Window [s] of the pseudo-measurements, and its sub-windows (steadiness is judged by the
#: spread of the sub-window means).
WINDOW = 1.0
SUB_WINDOWS = 4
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


class Signal(IntEnum):
    """The columns of a window's means (:class:`Windows`): V [m/s], steer [rad], r [rad/s],
    a_y [m/s^2], the steady-state gain g = V / (L + K V^2) [1/s], g steer [rad/s] and V r
    [m/s^2] (means of products, so that the equations hold while the speed changes)."""

    SPEED = 0
    STEER = 1
    YAW_RATE = 2
    AY = 3
    GAIN = 4
    GAIN_STEER = 5
    SPEED_YAW_RATE = 6


class Windows(NamedTuple):
    """A log's windows (:func:`windows`), one row each: the last sample's index and time, the
    sub-window means' mean, spread (max - min) and largest magnitude of each :class:`Signal`
    ([:, signal]), whether every sample is usable, and the last heading fix at the window's
    end: its time [s], value [rad], the measured yaw rate's integral there [rad], and whether
    it is a new fix (NaN/False without a heading)."""

    end: NDArray[np.int64]
    t: Array
    mean: Array
    spread: Array
    peak: Array
    usable: BoolArray
    fix_t: Array
    fix_psi: Array
    fix_integral: Array
    fix_new: BoolArray


def windows(t: Array, speed: Array, steer: Array, yaw_rate: Array, ay: Array,
            usable: BoolArray, heading: Array | None, heading_fresh: BoolArray | None,
            params: OffsetParams) -> Windows:
    """The non-overlapping windows of ``SUB_WINDOWS * params.sub_samples`` samples (a trailing
    part window is not used): causal, each ends at its last sample."""
    n = len(t)
    size = SUB_WINDOWS * params.sub_samples
    count = n // size
    cut = count * size
    v = speed[:cut]
    gain = v / (params.wheelbase + params.understeer * v * v)
    signals = np.stack([v, steer[:cut], yaw_rate[:cut], ay[:cut], gain, gain * steer[:cut],
                        v * yaw_rate[:cut]], axis=1)
    sub = signals.reshape(count, SUB_WINDOWS, params.sub_samples, len(Signal)).mean(axis=2)
    end = np.arange(1, count + 1, dtype=np.int64) * size - 1
    ok = usable[:cut].reshape(count, size).all(axis=1) & np.isfinite(sub).all(axis=(1, 2))
    if heading is None or heading_fresh is None:
        nan = np.full(count, np.nan)
        return Windows(end, t[end], sub.mean(axis=1), np.ptp(sub, axis=1),
                       np.abs(sub).max(axis=1), ok, nan, nan, nan, np.zeros(count, bool))
    integral = np.concatenate(([0.0], np.cumsum(0.5 * (yaw_rate[1:] + yaw_rate[:-1])
                                                * np.diff(t))))
    fresh = heading_fresh & np.isfinite(heading) & np.isfinite(integral)
    last = np.maximum.accumulate(np.where(fresh, np.arange(n), -1))[end]
    has = last >= 0
    prev = np.concatenate(([-1], last[:-1]))
    at = np.where(has, last, 0)
    return Windows(end, t[end], sub.mean(axis=1), np.ptp(sub, axis=1), np.abs(sub).max(axis=1),
                   ok, np.where(has, t[at], np.nan), np.where(has, heading[at], np.nan),
                   np.where(has, integral[at], np.nan), has & (last > prev))


@kernel
def _mul_t(a: Array, b: Array) -> Array:
    """a @ b.T by loops (the compiled loops use no BLAS: cli._numba_without_blas)."""
    out = np.zeros((a.shape[0], b.shape[0]))
    for i in range(a.shape[0]):
        for j in range(b.shape[0]):
            acc = 0.0
            for k in range(a.shape[1]):
                acc += a[i, k] * b[j, k]
            out[i, j] = acc
    return out


@kernel
def _update(x: Array, p: Array, h: Array, innovation: Array, r: Array) -> None:
    """Kalman update of ``x``, ``p`` in place with one or two measurements: rows of ``h``
    (m x 4), ``innovation`` (m), noise covariance ``r`` (m x m), Joseph form."""
    m = innovation.shape[0]
    ph = _mul_t(p, h)  # p symmetric: p @ h.T
    s = _mul_t(h, ph.T.copy()) + r
    s_inv = np.zeros((m, m))
    if m == 1:
        s_inv[0, 0] = 1.0 / s[0, 0]
    else:
        det = s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0]
        s_inv[0, 0], s_inv[1, 1] = s[1, 1] / det, s[0, 0] / det
        s_inv[0, 1], s_inv[1, 0] = -s[0, 1] / det, -s[1, 0] / det
    gain = _mul_t(ph, s_inv)  # s_inv symmetric
    for i in range(4):
        for k in range(m):
            x[i] += gain[i, k] * innovation[k]
    a = np.eye(4) - _mul_t(gain, h.T.copy())
    keep = _mul_t(_mul_t(a, p), a)
    noise = _mul_t(_mul_t(gain, r), gain)
    p[:, :] = keep + noise


@kernel
def _bound(p: Array, prior_var: Array) -> None:
    """No offset's variance beyond its prior's: row and column scaled (stays PSD)."""
    for i in range(N_OFFSETS):
        if p[i, i] > prior_var[i]:
            f = math.sqrt(prior_var[i] / p[i, i])
            p[i, :] *= f
            p[:, i] *= f


@kernel
def _distance(x: Array, p: Array) -> float:
    """x' P^-1 x over the three offsets (one held at 0 with no variance left out), by the
    3 x 3 adjugate."""
    a = np.empty((3, 3))
    for i in range(3):
        for k in range(3):
            a[i, k] = p[i, k]
        if a[i, i] <= 0.0:  # not learned: x_i = 0, row and column 0
            a[i, i] = 1.0
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    inv = np.empty((3, 3))
    inv[0, 0], inv[0, 1], inv[0, 2] = c00, a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2], \
        a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]
    inv[1, 0], inv[1, 1], inv[1, 2] = c01, a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0], \
        a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]
    inv[2, 0], inv[2, 1], inv[2, 2] = c02, a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1], \
        a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    out = 0.0
    for i in range(3):
        for k in range(3):
            out += x[i] * inv[i, k] * x[k]
    return out / det


@kernel
def _learn(t: Array, mean: Array, spread: Array, peak: Array, usable: BoolArray,
           fix_t: Array, fix_psi: Array, fix_integral: Array, fix_new: BoolArray,
           prior_std: Array, walk_var: Array, limit: Array, p_: OffsetParams
           ) -> tuple[Array, Array, Array, NDArray[np.int64], NDArray[np.int64]]:
    """The learner over the windows (module docstring): per window the offsets and their std
    after it, the offsets' squared Mahalanobis distance from 0 (:func:`_distance`), the bits of
    the pseudo-measurements it took, and -1 or, once stopped, the offset that left its
    range."""
    count = t.shape[0]
    values = np.zeros((count, N_OFFSETS))
    stds = np.zeros((count, N_OFFSETS))
    used = np.zeros(count, dtype=np.int64)
    stopped = np.full(count, -1, dtype=np.int64)
    distance = np.zeros(count)
    x = np.zeros(4)
    p = np.zeros((4, 4))
    prior_var = prior_std**2
    for i in range(N_OFFSETS):
        p[i, i] = prior_var[i]
    heading_on = False
    last_t, last_fix_t, last_integral = t[0] if count else 0.0, 0.0, 0.0
    refused = -1
    m_sub = float(p_.sub_samples)
    m_win = m_sub * SUB_WINDOWS
    for j in range(count):
        if refused >= 0:
            values[j] = x[:N_OFFSETS]
            stds[j] = np.sqrt(np.diag(p)[:N_OFFSETS])
            stopped[j] = refused
            continue
        step = t[j] - last_t
        last_t = t[j]
        for i in range(N_OFFSETS):
            p[i, i] += walk_var[i] * step
        v, r, a = mean[j, Signal.SPEED], mean[j, Signal.YAW_RATE], mean[j, Signal.AY]
        d_r = spread[j, Signal.YAW_RATE]
        root = math.sqrt(m_sub)
        steady = (usable[j]
                  and spread[j, Signal.STEER] <= STEADY_STEER + 4.0 * p_.steer_std / root
                  and d_r <= STEADY_YAW_RATE + 4.0 * p_.gyro_std / root
                  and spread[j, Signal.AY] <= STEADY_AY_SPREAD + 4.0 * p_.accel_std / root)
        var_r = p_.gyro_std**2 / m_win
        var_d = p_.steer_std**2 / m_win
        var_a = p_.accel_std**2 / m_win
        if steady and peak[j, Signal.SPEED] < STANDSTILL_SPEED:
            h = np.zeros((2, 4))
            h[0, Offset.YAW_RATE] = 1.0
            h[1, Offset.AY] = 1.0
            rr = np.zeros((2, 2))
            rr[0, 0] = var_r + YAW_FLOOR**2
            rr[1, 1] = var_a + AY_FLOOR**2
            _update(x, p, h, np.array([r - x[1], a - x[2]]), rr)
            used[j] |= USED_STANDSTILL
        elif (steady and v - spread[j, Signal.SPEED] > MIN_SPEED
              and peak[j, Signal.AY] < STEADY_AY):
            straight = (peak[j, Signal.YAW_RATE] < STRAIGHT_YAW_RATE
                        and peak[j, Signal.AY] < STRAIGHT_AY)
            # the a_y equation a_y - V r = a_y0 - V b_r: its noise with V's scale error, roll's
            # gravity and what is left of a transient, dv_y = (b - m a V^2 / (L C_r)) dr
            lever = abs(p_.lever - p_.lever_speed * v * v)
            var_ay = (var_a + v * v * var_r + AY_FLOOR**2 + (AY_FLOOR_SLOPE * a) ** 2
                      + (SPEED_SCALE_STD * v * r) ** 2 + (lever * d_r / WINDOW) ** 2)
            innovation_ay = (a - mean[j, Signal.SPEED_YAW_RATE]) - (x[2] - v * x[1])
            if straight:
                # r = g (steer - delta0) + b_r, g = V / (L + K V^2), averaged over the window
                gain = mean[j, Signal.GAIN]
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
                innovation = np.array([r - (mean[j, Signal.GAIN_STEER] - gain * x[0] + x[1]),
                                       innovation_ay])
                _update(x, p, h, innovation, rr)
                used[j] |= USED_STRAIGHT | USED_STEADY
            else:
                h = np.zeros((1, 4))
                h[0, Offset.YAW_RATE] = -v
                h[0, Offset.AY] = 1.0
                _update(x, p, h, np.array([innovation_ay]), np.array([[var_ay]]))
                used[j] |= USED_STEADY
        if fix_new[j]:
            z = fix_psi[j] - fix_integral[j]
            r_var = p_.heading_std**2
            if heading_on:
                gap = fix_t[j] - last_fix_t
                turned = fix_integral[j] - last_integral
                # s' = s - b_r gap, Q the gyro's integrated white noise and scale error
                x[Offset.HEADING] -= x[Offset.YAW_RATE] * gap
                f = np.eye(4)
                f[Offset.HEADING, Offset.YAW_RATE] = -gap
                p[:, :] = _mul_t(_mul_t(f, p), f)
                p[Offset.HEADING, Offset.HEADING] += (p_.gyro_std**2 * p_.dt * gap
                                                      + (GYRO_SCALE_STD * turned) ** 2)
                innovation = (z - x[Offset.HEADING] + math.pi) % (2.0 * math.pi) - math.pi
                s_var = p[Offset.HEADING, Offset.HEADING] + r_var
                if abs(innovation) <= HEADING_GATE * math.sqrt(s_var):
                    h = np.zeros((1, 4))
                    h[0, Offset.HEADING] = 1.0
                    _update(x, p, h, np.array([innovation]), np.array([[r_var]]))
                    used[j] |= USED_HEADING
                else:
                    heading_on = False
            if not heading_on:  # (re)start s at this fix, uncorrelated with the offsets
                x[Offset.HEADING] = z
                p[Offset.HEADING, :] = 0.0
                p[:, Offset.HEADING] = 0.0
                p[Offset.HEADING, Offset.HEADING] = r_var
                heading_on = True
            last_fix_t, last_integral = fix_t[j], fix_integral[j]
        _bound(p, prior_var)
        for i in range(N_OFFSETS):
            if abs(x[i]) > limit[i]:
                refused = i
        values[j] = x[:N_OFFSETS]
        stds[j] = np.sqrt(np.diag(p)[:N_OFFSETS])
        stopped[j] = refused
        distance[j] = _distance(x, p)
    return values, stds, distance, used, stopped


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
    w = windows(t, speed, steer, yaw_rate, ay, usable, heading, heading_fresh, params)
    prior = np.array([s if on else 0.0 for s, on in zip(PRIOR_STD, learned, strict=True)])
    walk = np.array([q if on else 0.0 for q, on in zip(WALK_VAR, learned, strict=True)])
    limit = np.array(LIMIT)
    values, stds, distance, used, stopped = _learn(w.t, w.mean, w.spread, w.peak, w.usable, w.fix_t,
                                                   w.fix_psi, w.fix_integral, w.fix_new,
                                                   prior, walk, limit, params)
    n = len(t)
    # window j's result holds from its last sample to the next window's last sample
    at = np.searchsorted(w.end, np.arange(n), side="right") - 1
    first = at < 0
    at = np.maximum(at, 0)
    if len(w.end):
        value = np.where(first[:, None], 0.0, values[at])
        std = np.where(first[:, None], prior[None, :], stds[at])
        halted = np.where(first, -1, stopped[at])
        far = np.where(first, 0.0, distance[at])
    else:
        value, std = np.zeros((n, 3)), np.broadcast_to(prior, (n, 3)).copy()
        halted, far = np.full(n, -1), np.zeros(n)
    # where they are jointly away from 0, those the log determines (module docstring)
    found = (far > CHI2_99[sum(learned) - 1]) & (halted < 0)
    sure = std < DETERMINED * np.array(PRIOR_STD)[None, :]
    applied = np.where(found[:, None] & sure & np.array(learned)[None, :], value, 0.0)
    stop = int(stopped[-1]) if len(stopped) else -1
    stop_at = float(w.t[np.argmax(stopped >= 0)]) if stop >= 0 else math.nan
    counts = {name: int(np.count_nonzero(used & bit)) for name, bit in (
        ("straight", USED_STRAIGHT), ("steady", USED_STEADY), ("standstill", USED_STANDSTILL),
        ("heading", USED_HEADING))}
    return LearnedOffsets(value, std, far, applied, learned, stop, stop_at, counts)
