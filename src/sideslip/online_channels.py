"""One channel's samples as :class:`sideslip.online.OnlineEstimator` holds them: those not
yet stepped past, sorted, with the counts and the gap threshold of its recent intervals (the
module docstring of :mod:`sideslip.online`, "Time base" and "Faults").
"""

from __future__ import annotations

import bisect
import math
from collections import deque

import numpy as np

from sideslip.timebase import DEFAULT_MAX_GAP, gap_threshold

__all__ = ["RECENT", "ChannelSamples", "interp"]

#: Intervals a channel's rate and gap threshold are taken over.
RECENT = 64


class ChannelSamples:
    """One channel's samples not yet stepped past (sorted), and its counts."""

    __slots__ = ("t", "v", "newest", "recent", "samples", "late", "duplicates", "gap",
                 "renewed")

    def __init__(self) -> None:
        self.t: list[float] = []
        self.v: list[float] = []
        self.newest = -math.inf
        self.recent: deque[float] = deque(maxlen=RECENT + 1)
        self.samples = self.late = self.duplicates = self.renewed = 0
        self.gap = DEFAULT_MAX_GAP

    def add(self, t: float, value: float, stepped: float, counts: dict[str, int]) -> None:
        """Take a sample (:mod:`sideslip.online`, "Faults"); ``stepped``: the last step's
        time."""
        if t <= stepped and self.t and self.t[0] <= stepped:
            self.late += 1
            counts["late"] += 1
            return
        self.samples += 1
        i = bisect.bisect_left(self.t, t)
        if i < len(self.t) and self.t[i] == t:
            self.v[i] = value
            self.duplicates += 1
            counts["duplicates"] += 1
            return
        if t < self.newest:
            counts["out_of_order"] += 1
        else:
            self.newest = t
            self.recent.append(t)
        self.t.insert(i, t)
        self.v.insert(i, value)

    def threshold(self) -> float:
        """The gap threshold [s] from the recent intervals, renewed every :data:`RECENT`
        samples (:func:`sideslip.timebase.gap_threshold`)."""
        if self.samples >= self.renewed + RECENT or self.renewed < RECENT:
            self.gap = gap_threshold(np.asarray(self.recent), DEFAULT_MAX_GAP, None)
            self.renewed = self.samples
        return self.gap

    def at(self, t: float) -> tuple[float, bool]:
        """The value at ``t`` (linear between the samples either side) and whether it
        bridges a gap (:func:`sideslip.timebase.gap_mask`); samples before the one at or
        before ``t`` are dropped."""
        ts, vs = self.t, self.v
        i = bisect.bisect_left(ts, t)  # the first sample at or after t
        exact = i < len(ts) and ts[i] == t
        value = vs[i] if exact else interp(t, ts, vs, i)
        gap = False
        if not exact:
            after = ts[i] - t if i < len(ts) else math.inf
            before = t - ts[i - 1] if i > 0 else math.inf
            limit = self.threshold()
            gap = (after + before > limit if math.isfinite(after + before)
                   else min(after, before) > limit / 2.0)
        keep = max(bisect.bisect_right(ts, t) - 1, 0)
        del ts[:keep], self.v[:keep]
        return value, gap

    def last(self, t: float) -> float | None:
        """The newest value at or before ``t`` (None: none yet)."""
        i = bisect.bisect_right(self.t, t) - 1
        if i < 0:
            return None
        value = self.v[i]
        del self.t[:i], self.v[:i]
        return value


def interp(t: float, ts: list[float], vs: list[float], i: int) -> float:
    """``np.interp(t, ts, vs)`` for ``t`` not a sample time, ``i`` the first sample after it:
    numpy's formula and order of operations, so the same float (the resampler's)."""
    if i == 0:
        return vs[0]
    if i == len(ts):
        return vs[-1]
    j = i - 1
    slope = (vs[i] - vs[j]) / (ts[i] - ts[j])
    value = slope * (t - ts[j]) + vs[j]
    if math.isnan(value):  # numpy tries the other end, then a flat segment
        value = slope * (t - ts[i]) + vs[i]
        if math.isnan(value) and vs[j] == vs[i]:
            value = vs[j]
    return value
