"""Multi-rate, jittery, gappy signals onto one uniform time base at the estimator rate.

Time base
    ``t0 + k / rate`` for k = 0, 1, ... over the overlap of the required channels (the latest
    first sample to the earliest last sample of steer, yaw_rate, ax, ay and the speed), so that
    the estimator's inputs are never extrapolated.
Interpolation
    Linear for continuous signals (``interpolation = "linear"``, the default); the previous
    sample for flags (``"previous"``, the default for ``gnss_fresh``). Angles that wrap
    (``heading``) are unwrapped first. Samples are sorted by time, repeated stamps keep the last
    sample, non-finite samples are dropped (they count as holes).
Gaps
    A sample of the time base is a gap of a channel when linear interpolation would bridge more
    than that channel's threshold: the input samples either side of it are more than the
    threshold apart, or, beyond the channel's first or last sample, the nearest one is more than
    half the threshold away. The threshold is the channel's ``max_gap`` when the map gives one,
    else the larger of ``[input] max_gap`` (default 0.1 s) and twice the channel's median sample
    interval (a 10 Hz GNSS is not a gap every 0.1 s). A gap of a filter sensor is flagged where
    the filter looks (:data:`sideslip.recording.SENSOR_FLAGS`): a steer gap sets ``gap`` = 1
    (no input: predict-only, ``valid`` = 0), a gyro, accelerometer or speed gap sets that sensor's
    ``avail_*`` = 0 (the filter goes on with the others). A gap of any other channel (GNSS,
    front wheels) is counted in the channel info only, so a GNSS dropout does not blind the
    filter. Values in a gap are still interpolated, never silently trusted.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sideslip.errors import SideslipError
from sideslip.recording import SENSOR_FLAGS
from sideslip.sensor_noise import NOISE_CHANNELS, ORDER, white_noise_std
from sideslip.timebase import WRAPPING, gap_mask, gap_threshold


@dataclass(frozen=True, slots=True, kw_only=True)
class Signal:
    """One channel as the log has it: its own time stamps, values in SI units.

    Parameters
    ----------
    name : str
        Canonical channel name.
    t, values : array_like, shape (m,)
        Time stamps [s] and values; any order, repeats and NaN allowed (cleaned here).
    source : str
        Where it came from (topic.field, column, MDF channel), for the input summary.
    max_gap : float or None
        Gap threshold [s] for this channel; None for the default (see module docstring).
    interpolation : str
        ``"linear"`` or ``"previous"``.
    """

    name: str
    t: NDArray[np.float64]
    values: NDArray[np.float64]
    source: str = ""
    max_gap: float | None = None
    interpolation: str = "linear"


@dataclass(frozen=True, slots=True, kw_only=True)
class Resampled:
    """Signals on the common time base.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Uniform time base [s].
    channels : dict of str to ndarray
        Every signal, plus ``gap`` (1 where the steer is in a gap) and ``avail_*`` (0 where
        that sensor is).
    info : dict
        Per channel: source, samples, median rate [Hz], gap threshold [s], samples in a gap.
    """

    t: NDArray[np.float64]
    channels: dict[str, NDArray[np.float64]]
    info: dict[str, dict[str, Any]] = field(default_factory=dict)


def clean(t: ArrayLike, values: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sort by time, keep the last of repeated stamps, drop non-finite samples."""
    ts: NDArray[np.float64] = np.asarray(t, dtype=float)
    vs: NDArray[np.float64] = np.asarray(values, dtype=float)
    keep = np.isfinite(ts) & np.isfinite(vs)
    ts, vs = ts[keep], vs[keep]
    order = np.argsort(ts, kind="stable")
    ts, vs = ts[order], vs[order]
    if ts.size > 1:
        last = np.append(np.diff(ts) > 0, True)
        ts, vs = ts[last], vs[last]
    return ts, vs


def resample(signals: Sequence[Signal], *, rate: float, max_gap: float,
             required: Sequence[str], where: str) -> Resampled:
    """Put ``signals`` on a uniform time base at ``rate`` over the overlap of ``required``.

    Raises
    ------
    SideslipError
        A signal with no finite samples, or required channels that do not overlap in time.
    """
    cleaned: dict[str, tuple[Signal, NDArray[np.float64], NDArray[np.float64]]] = {}
    for sig in signals:
        t, v = clean(sig.t, sig.values)
        if t.size == 0:
            raise SideslipError(f"{where}: channel '{sig.name}' ({sig.source}) has no finite "
                                "samples")
        if sig.name in WRAPPING:
            v = np.unwrap(v)
        cleaned[sig.name] = (sig, t, v)
    base = [n for n in required if n in cleaned] or list(cleaned)
    t0 = max(cleaned[n][1][0] for n in base)
    t1 = min(cleaned[n][1][-1] for n in base)
    if t1 < t0:
        spans = ", ".join(f"{n} {cleaned[n][1][0]:.3f}..{cleaned[n][1][-1]:.3f} s" for n in base)
        raise SideslipError(f"{where}: the required channels do not overlap in time ({spans})")
    n = int(np.floor((t1 - t0) * rate + 1e-9)) + 1
    grid = t0 + np.arange(n) / rate
    channels: dict[str, NDArray[np.float64]] = {}
    info: dict[str, dict[str, Any]] = {}
    flags: dict[str, NDArray[np.bool_]] = {"gap": np.zeros(n, dtype=bool)}
    for name, (sig, t, v) in cleaned.items():
        if sig.interpolation == "previous":
            idx = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, t.size - 1)
            channels[name] = v[idx]
        else:
            channels[name] = np.interp(grid, t, v)
        threshold = gap_threshold(t, max_gap, sig.max_gap)
        gaps = gap_mask(t, grid, threshold)
        if name in SENSOR_FLAGS:
            flag = SENSOR_FLAGS[name][0]
            flags[flag] = flags.get(flag, np.zeros(n, dtype=bool)) | gaps
        info[name] = {
            "source": sig.source, "samples": int(t.size),
            "rate_hz": float(1.0 / np.median(np.diff(t))) if t.size > 1 else 0.0,
            "gap_threshold_s": threshold, "gap_samples": int(gaps.sum()),
        }
        if name in NOISE_CHANNELS:  # at the sensor's own rate: interpolation would hide it
            info[name]["noise_std"] = white_noise_std(v, ORDER.get(name, 2))
    for flag, mask in flags.items():
        channels[flag] = (mask if flag == "gap" else ~mask).astype(float)
    return Resampled(t=grid, channels=channels, info=info)
