"""The offsets learner's windows (:mod:`sideslip.estimators.offsets`): a log cut into
non-overlapping windows of :data:`WINDOW` s, each summed up by its sub-window means, and the
heading fix at its end. Causal, each window ends at its last sample; a log given in parts (the
live path) carries :class:`WindowCarry` from part to part and gets the windows of the whole.
"""

from __future__ import annotations

from enum import IntEnum
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from sideslip.estimators.offsets import OffsetParams

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Window [s] of the pseudo-measurements, and its sub-windows (steadiness is judged by the
#: spread of the sub-window means).
WINDOW = 1.0
SUB_WINDOWS = 4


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


class WindowCarry(NamedTuple):
    """What the windows of a log's next part need of the parts before: the last sample's time
    [s], yaw rate [rad/s] and the yaw rate's integral there [rad], and the last heading fix
    (time [s], value [rad], integral [rad]; NaN before the first)."""

    t: float
    yaw_rate: float
    integral: float
    fix_t: float
    fix_psi: float
    fix_integral: float


def window_size(params: OffsetParams) -> int:
    """Samples per window."""
    return SUB_WINDOWS * params.sub_samples


def windows(t: Array, speed: Array, steer: Array, yaw_rate: Array, ay: Array,
            usable: BoolArray, heading: Array | None, heading_fresh: BoolArray | None,
            params: OffsetParams, before: WindowCarry | None = None
            ) -> tuple[Windows, WindowCarry]:
    """The non-overlapping windows of :func:`window_size` samples (a trailing part window is
    not used), and the carry for the part after these samples. ``before``: the carry of the
    part before (None: these samples start the log)."""
    n = len(t)
    size = window_size(params)
    count = n // size
    cut = count * size
    v = speed[:cut]
    gain = v / (params.wheelbase + params.understeer * v * v)
    signals = np.stack([v, steer[:cut], yaw_rate[:cut], ay[:cut], gain, gain * steer[:cut],
                        v * yaw_rate[:cut]], axis=1)
    sub = signals.reshape(count, SUB_WINDOWS, params.sub_samples, len(Signal)).mean(axis=2)
    end = np.arange(1, count + 1, dtype=np.int64) * size - 1
    ok = usable[:cut].reshape(count, size).all(axis=1) & np.isfinite(sub).all(axis=(1, 2))
    stats = (end, t[end], sub.mean(axis=1), np.ptp(sub, axis=1), np.abs(sub).max(axis=1), ok)
    nan = float("nan")
    if before is None:
        before = WindowCarry(t[0], yaw_rate[0], 0.0, nan, nan, nan) if n else \
            WindowCarry(nan, nan, 0.0, nan, nan, nan)
        start = 0
    else:
        start = 1
    # the measured yaw rate's trapezoid integral, summed in order from the log's first sample
    tt = np.concatenate(([before.t], t)) if start else t
    rr = np.concatenate(([before.yaw_rate], yaw_rate)) if start else yaw_rate
    integral = np.cumsum(np.concatenate(([before.integral],
                                         0.5 * (rr[1:] + rr[:-1]) * np.diff(tt))))[start:]
    if heading is None or heading_fresh is None:
        after = before._replace(t=t[-1], yaw_rate=yaw_rate[-1], integral=integral[-1]) \
            if n else before
        empty = np.full(count, nan)
        return Windows(*stats, empty, empty, empty, np.zeros(count, bool)), after
    fresh = heading_fresh & np.isfinite(heading) & np.isfinite(integral)
    last_all = np.maximum.accumulate(np.where(fresh, np.arange(n), -1))
    last = last_all[end]
    prev = np.concatenate(([-1], last[:-1]))
    has = last >= 0
    at = np.where(has, last, 0)
    fix = (np.where(has, t[at], before.fix_t), np.where(has, heading[at], before.fix_psi),
           np.where(has, integral[at], before.fix_integral))
    after = before
    if n:
        i = int(last_all[-1])
        after = WindowCarry(t[-1], yaw_rate[-1], integral[-1],
                            *((t[i], heading[i], integral[i]) if i >= 0 else
                              (before.fix_t, before.fix_psi, before.fix_integral)))
    return Windows(*stats, *fix, last > prev), after
