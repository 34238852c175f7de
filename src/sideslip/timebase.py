"""Irregular time bases: the uniform grid the estimators run on, and their estimates mapped back
onto the recording's own time stamps, so that every input sample gets one output row.

A logger's time stamps jitter, and it may stop for a while. The filters integrate the model
over each sample interval and could take jitter, but their restart, gap and re-acquisition
policies are written in sample times of a steady rate, and a hole must be flagged as one.
So a recording whose time base is irregular (:func:`irregular`: an interval off the nominal
one by more than :data:`IRREGULAR_FRACTION`) is estimated on a grid (:func:`to_grid`): the
nominal rate (:func:`nominal_rate`) from its first sample, each channel interpolated linearly
(angles unwrapped, flags conservatively, the GNSS freshness held); grid samples that bridge a
hole longer than :func:`gap_threshold` get ``gap = 1``. :class:`TimeMap` maps the grid's
estimates back onto the recording's time stamps, piece by piece: linear interpolation between
the two grid samples around each time stamp, a row valid only if both are (its reason the
invalid one's), the extras from the nearer one. The time stamps after a hole are thus not
valid while the filter re-acquires or restarts (reason gap or settling). Channel-map logs (ROS,
MDF) are resampled onto the map's rate when read (:mod:`sideslip.io.resample`): their time
base is that grid.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.estimates import Estimates
from sideslip.recording import FLAG_CHANNELS, Recording

Array = NDArray[np.float64]

#: An interval off the nominal one by more than this fraction makes the time base irregular.
IRREGULAR_FRACTION = 0.25
#: Default gap threshold [s] (as ``[input] max_gap`` of a channel map).
DEFAULT_MAX_GAP = 0.1
#: A grid may have at most MAX_GROWTH x n + MAX_EXTRA_SAMPLES samples (an hour-long hole at
#: 100 Hz fits; a stray time stamp 30 years off does not).
MAX_GROWTH = 10
MAX_EXTRA_SAMPLES = 1_000_000
#: Channels unwrapped before interpolation (angles that jump by 2 pi).
WRAPPING: frozenset[str] = frozenset({"heading", "true_heading"})
#: Estimate columns that are codes, not quantities: not interpolated (:class:`TimeMap`).
CODE_COLUMNS: frozenset[str] = frozenset({"valid", "reason", "beta_kinematic_valid"})


def nominal_interval(t: Array) -> float:
    """The logger's nominal sample interval [s]: the median of (t[k+m] - t[k]) / m.

    Over m = 10 intervals time-stamp jitter averages out (the median of single intervals of a
    jittered 100 Hz log is off by a few per cent); windows across a hole are outliers the
    median ignores.
    """
    m = max(1, min(10, (t.size - 1) // 3))
    return float(np.median((t[m:] - t[:-m]) / m))


def irregular(t: Array) -> bool:
    """True when an interval of ``t`` is off the nominal one by more than
    :data:`IRREGULAR_FRACTION` (jitter, holes)."""
    if t.size < 3:
        return False
    med = nominal_interval(t)
    return bool(np.any(np.abs(np.diff(t) - med) > IRREGULAR_FRACTION * med))


def nominal_rate(t: Array) -> float:
    """1 / :func:`nominal_interval` [Hz], snapped to a whole Hz within 0.5 % (loggers run at
    whole rates), else to 4 significant digits."""
    rate = 1.0 / nominal_interval(t)
    if rate >= 1.0 and abs(rate - round(rate)) < 0.005 * rate:
        return float(round(rate))
    return float(f"{rate:.4g}")


def gap_threshold(t: Array, max_gap: float, override: float | None) -> float:
    """A channel's gap threshold [s]: ``override`` when given, else the larger of
    ``max_gap`` and twice its median sample interval (a 10 Hz GNSS is not a gap every 0.1 s)."""
    if override is not None:
        return override
    median_dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    return max(max_gap, 2.0 * median_dt)


def gap_mask(t_samples: Array, t_grid: Array, threshold: float) -> NDArray[np.bool_]:
    """True where interpolating ``t_samples`` at ``t_grid`` bridges more than ``threshold``:
    the samples either side are more than ``threshold`` apart, or, beyond the first or last
    sample, the nearest one is more than half of it away."""
    right = np.searchsorted(t_samples, t_grid, side="left")  # first sample >= t
    exact = (right < t_samples.size) & (t_samples[np.minimum(right, t_samples.size - 1)]
                                        == t_grid)
    nxt = np.where(right < t_samples.size, t_samples[np.minimum(right, t_samples.size - 1)],
                   np.inf)
    prv = np.where(right > 0, t_samples[np.maximum(right - 1, 0)], -np.inf)
    d_next = nxt - t_grid
    d_prev = t_grid - prv
    inside = np.isfinite(d_next) & np.isfinite(d_prev)
    with np.errstate(invalid="ignore"):
        gap = np.where(inside, d_next + d_prev > threshold,
                       np.minimum(d_next, d_prev) > threshold / 2.0)
    return gap & ~exact


def renormalise_quaternion(channels: dict[str, Array]) -> None:
    """Scale ``quat_w..quat_z`` (when all four are present) back to unit norm, in place.

    Interpolating a quaternion component by component shortens it between samples; an all-zero
    sample is left as it is.
    """
    quat = ("quat_w", "quat_x", "quat_y", "quat_z")
    if all(q in channels for q in quat):
        norm = np.sqrt(sum(channels[q] ** 2 for q in quat))
        norm = np.where(norm > 0, norm, 1.0)
        for q in quat:
            channels[q] = channels[q] / norm


def to_grid(recording: Recording) -> tuple[Recording, dict[str, Any]]:
    """The recording on a uniform grid at its nominal rate (module docstring).

    Returns
    -------
    Recording
        From ``t[0]`` at :func:`nominal_rate` up to the first grid time at or after ``t[-1]``,
        with ``gap = 1`` where a hole longer than :func:`gap_threshold` (of
        :data:`DEFAULT_MAX_GAP`) is bridged.
    dict
        ``rate``, ``input_samples``, ``samples``, ``gap_threshold_s``, ``gap_samples``, and
        ``holes``: the first hole's (start, end) time [s] or None.

    Raises
    ------
    SideslipError
        A grid that would need more than MAX_GROWTH x n + MAX_EXTRA_SAMPLES samples (a stray
        time stamp, not a hole).
    """
    t = recording.t
    dt = np.diff(t)
    rate = nominal_rate(t)
    span = (t[-1] - t[0]) * rate
    if not span < MAX_GROWTH * t.size + MAX_EXTRA_SAMPLES:
        k = int(np.argmax(dt))
        raise SideslipError(f"{recording.source}: channel 't': time jumps by {float(dt[k]):g} s "
                            f"at sample {k + 1} ({float(t[k])!r} s -> {float(t[k + 1])!r} s): "
                            f"estimating on a {rate:g} Hz grid would need {span:.3g} samples "
                            f"for {t.size}; a wrong time stamp, or split the log there")
    n = int(np.ceil(span - 1e-6)) + 1
    grid = t[0] + np.arange(n) / rate
    threshold = gap_threshold(t, DEFAULT_MAX_GAP, None)
    holes = gap_mask(t, grid, threshold)
    right = np.clip(np.searchsorted(t, grid, side="left"), 0, t.size - 1)
    left = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, t.size - 1)
    out: dict[str, Array] = {}
    for name, col in recording.channels.items():
        if name in FLAG_CHANNELS:
            bad = FLAG_CHANNELS[name]
            unusable = col > 0.5 if bad == 1.0 else col < 0.5
            out[name] = np.where(unusable[left] | unusable[right], bad, 1.0 - bad)
        elif name == "gnss_fresh":
            out[name] = col[left]
        elif name in WRAPPING:
            out[name] = np.interp(grid, t, np.unwrap(col))
        else:
            out[name] = np.interp(grid, t, col)
    renormalise_quaternion(out)
    out["gap"] = np.maximum(out.get("gap", np.zeros(n)), holes.astype(float))
    first_hole = None
    if holes.any():
        k = int(np.argmax(holes))
        stop = k + int(np.argmax(~holes[k:])) if (~holes[k:]).any() else n
        first_hole = (float(grid[k]), float(grid[stop - 1]))
    info = {"rate": rate, "input_samples": int(t.size), "samples": n,
            "gap_threshold_s": threshold, "gap_samples": int(holes.sum()), "holes": first_hole}
    on_grid = Recording(t=grid, channels=out, units=recording.units,
                        metadata={**recording.metadata, "grid": info}, source=recording.source)
    return on_grid, info


def describe(t: Array, info: Mapping[str, Any]) -> str:
    """The warning that a time base is irregular and how it is estimated (:func:`to_grid`)."""
    dt = np.diff(t)
    text = (f"t: irregular time base (intervals {dt.min():.4g}..{dt.max():.4g} s, nominal "
            f"{nominal_interval(t):.4g} s): estimated on a {info['rate']:g} Hz grid "
            f"({info['samples']} samples) and mapped back to the {info['input_samples']} "
            "time stamps")
    if info["holes"] is not None:
        a, b = info["holes"]
        text += (f"; {info['gap_samples']} grid samples bridge holes longer than "
                 f"{info['gap_threshold_s']:g} s (the first t = {a:.3f}..{b:.3f} s): the time "
                 "stamps after a hole are not valid until the filter has re-acquired")
    return text


class TimeMap:
    """Estimates on the grid of :func:`to_grid` mapped onto the recording's own time stamps,
    piece by piece (module docstring).

    Parameters
    ----------
    grid : ndarray, shape (m,)
        The grid's times [s].
    times : ndarray, shape (n,)
        The recording's time stamps [s], within ``grid[0]..grid[-1]``.
    """

    def __init__(self, grid: Array, times: Array) -> None:
        self._grid = np.asarray(grid, dtype=float)
        self._times = np.asarray(times, dtype=float)
        self._done = 0  # grid samples seen
        self._out = 0  # time stamps mapped
        self._last: Estimates | None = None  # the previous piece's last grid row

    def map(self, piece: Estimates) -> Estimates:
        """The rows of the time stamps that fall up to the last grid sample of ``piece`` (the
        grid pieces in order)."""
        first, self._done = self._done, self._done + len(piece)
        if self._last is not None:
            piece = Estimates.concatenate([self._last, piece], extras=True)
            first -= 1
        g = self._grid[first:self._done]
        stop = int(np.searchsorted(self._times, g[-1], side="right"))
        if self._done == self._grid.size:
            stop = self._times.size
        times = self._times[self._out:stop]
        self._out = stop
        self._last = piece.rows(len(piece) - 1, len(piece), extras=True)
        left = np.clip(np.searchsorted(g, times, side="right") - 1, 0, g.size - 1)
        right = np.minimum(left + 1, g.size - 1)
        span = np.where(right > left, g[right] - g[left], 1.0)
        w = np.clip((times - g[left]) / span, 0.0, 1.0)
        w = np.where(w < 1e-9, 0.0, w)
        cols: dict[str, Array] = {}
        valid_l, valid_r = piece["valid"][left] > 0.5, piece["valid"][right] > 0.5
        both = np.where(w > 0.0, valid_l & valid_r, valid_l)
        for name, col in piece.columns.items():
            if name == "t":
                cols[name] = times
            elif name == "valid":
                cols[name] = both.astype(float)
            elif name == "reason":
                # the reason of the row that is not valid (the left one first), else the nearer
                pick = np.where(~valid_l | (w == 0.0), left,
                                np.where(~valid_r, right, np.where(w < 0.5, left, right)))
                cols[name] = col[pick]
            elif name in CODE_COLUMNS:
                cols[name] = np.where(w > 0.0, np.minimum(col[left], col[right]), col[left])
            else:
                cols[name] = (1.0 - w) * col[left] + w * col[right]
        nearer = np.where(w < 0.5, left, right)
        extras = {k: v[nearer] for k, v in piece.extras.items()}
        return Estimates(columns=cols, metadata=piece.metadata, extras=extras)
