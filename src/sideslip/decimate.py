"""Long series reduced to what a figure can show, fed piece by piece in bounded memory.

A figure 8 inches wide at 96-110 dpi has ~700-900 pixels across its axes: an hour of 100 Hz
(360 000 samples per line) cannot be seen, only drawn slowly and held in memory. The reductions
here keep what the eye would see at full resolution:

* :class:`Envelope`: per time bin (a fixed grid over the log's time window, ~2 bins per pixel)
  the minimum and the maximum of each series, so a one-sample spike stays visible (the min/max
  or "M4" decimation of Jugel et al. 2014, without its first/last points). Fed piece by piece, it
  holds O(bins) per series whatever the log length; a log of at most ``2 * bins`` samples is
  kept whole (nothing to reduce). For the axes it also keeps the extremes over the samples
  marked valid and every k-th valid value (at most :data:`SAMPLE_VALUES`), from which
  :func:`robust_limits` takes percentiles of the samples, not of the bins' extremes (which
  overweight a rare outlier: one wild sample makes its whole bin's maximum wild).
* :func:`path_stride`: every k-th point of an x-y path (a trajectory), at most a few thousand.
* :func:`occupied_cells`: one point per occupied cell of a grid over a scatter (a g-g diagram):
  the outline and every outlier survive, the density does not.

References
----------
U. Jugel, Z. Jerzak, G. Hackenbroich, V. Markl, "M4: a visualization-oriented time series data
aggregation", Proc. VLDB Endowment 7(10), 2014.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

#: Time bins of a figure's time axis: two per pixel of an 8-inch axes at 110 dpi, so a line has
#: at most 3 000 points (two per bin) whatever the log length.
DEFAULT_BINS = 1_500
#: Points of a decimated x-y path.
PATH_POINTS = 5_000
#: Valid values of a series kept (every k-th) for the percentiles of its axis.
SAMPLE_VALUES = 8_192
#: Samples of small pieces collected before they are folded in (the per-call cost of numpy
#: dominates pieces of a few thousand samples): ~9 MB for 70 series.
FOLD_ROWS = 16_384


@dataclass
class _Bins:
    """One series' per-bin state: extremes of all samples and of the valid ones, and the value
    of the bin's first sample (which of min and max comes first in the bin)."""

    lo: Array
    hi: Array
    first: Array
    valid_lo: Array
    valid_hi: Array
    sample: list[Array]  # every k-th valid value
    seen: int = 0  # samples folded in

    @classmethod
    def empty(cls, bins: int) -> _Bins:
        lo, hi, first, valid_lo, valid_hi = (np.full(bins, np.nan) for _ in range(5))
        return cls(lo, hi, first, valid_lo, valid_hi, sample=[])


class Envelope:
    """Per-bin minimum and maximum of named series on a fixed time grid, fed piece by piece.

    Parameters
    ----------
    t_start, t_stop : float
        [s] the time window; samples outside it are ignored.
    samples : int
        Samples the whole log has in the window (known before the first piece): at most
        ``2 * bins`` are kept as they are.
    bins : int
        Equal-width time bins over the window.

    Examples
    --------
    >>> env = Envelope(0.0, 10.0, samples=10_000, bins=100)
    >>> t = np.linspace(0.0, 10.0, 10_000)
    >>> env.add(t, {"y": np.sin(t)})
    >>> t_line, y_line = env.line("y")
    >>> t_line.size
    200
    """

    def __init__(self, t_start: float, t_stop: float, samples: int,
                 bins: int = DEFAULT_BINS) -> None:
        if bins < 1:
            raise ValueError(f"bins must be >= 1, got {bins}")
        self.t_start, self.t_stop = float(t_start), float(t_stop)
        self.bins = int(bins)
        self.whole = samples <= 2 * bins
        self._every = max(1, -(-samples // SAMPLE_VALUES))
        self._width = max(self.t_stop - self.t_start, 1e-12) / self.bins
        self._state: dict[str, _Bins] = {}
        self._raw: dict[str, list[tuple[Array, Array, NDArray[np.bool_]]]] = {}
        self._pending: dict[tuple[str, ...], list[tuple[Array, list[Array], NDArray[np.bool_]]]]
        self._pending = {}

    def __contains__(self, name: object) -> bool:
        self._fold_all()
        return name in self._state or name in self._raw

    def add(self, t: ArrayLike, series: Mapping[str, ArrayLike],
            valid: ArrayLike | None = None) -> None:
        """Fold one piece of samples in (pieces in time order).

        Parameters
        ----------
        t : array_like, shape (n,)
            [s] increasing.
        series : mapping of str to array_like, shape (n,)
            Values; NaN is a hole (a bin of holes breaks the line).
        valid : array_like of bool, shape (n,), optional
            The samples :func:`robust_limits` may scale an axis to (default: all).
        """
        t = np.asarray(t, dtype=float)
        inside = (t >= self.t_start) & (t <= self.t_stop)
        sel: slice | NDArray[np.bool_] = slice(None) if inside.all() else inside
        ok = (np.ones(t.shape, bool) if valid is None else np.asarray(valid, bool))[sel]
        t = t[sel]
        if t.size == 0:
            return
        if self.whole:
            for name, y in series.items():
                self._raw.setdefault(name, []).append((t, np.asarray(y, dtype=float)[sel], ok))
            return
        key = tuple(series)
        pending = self._pending.setdefault(key, [])
        # copies: a column of a filter's piece is a view that would keep the whole piece alive
        pending.append((t, [np.array(series[n], dtype=float)[sel] for n in key], ok))
        if sum(p[0].size for p in pending) >= FOLD_ROWS:
            self._fold(key)

    def _fold_all(self) -> None:
        for key in list(self._pending):
            self._fold(key)

    def _fold(self, key: tuple[str, ...]) -> None:
        pending = self._pending.pop(key, [])
        if not pending:
            return
        t = np.concatenate([p[0] for p in pending])
        ok = np.concatenate([p[2] for p in pending])
        b = np.minimum(((t - self.t_start) / self._width).astype(np.int64), self.bins - 1)
        starts = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])
        at = b[starts]
        for k, name in enumerate(key):
            y = np.concatenate([p[1][k] for p in pending])
            s = self._state.get(name)
            if s is None:
                s = self._state[name] = _Bins.empty(self.bins)
            s.lo[at] = np.fmin(s.lo[at], np.fmin.reduceat(y, starts))
            s.hi[at] = np.fmax(s.hi[at], np.fmax.reduceat(y, starts))
            s.first[at] = np.where(np.isnan(s.first[at]), y[starts], s.first[at])
            yv = np.where(ok, y, np.nan)
            s.valid_lo[at] = np.fmin(s.valid_lo[at], np.fmin.reduceat(yv, starts))
            s.valid_hi[at] = np.fmax(s.valid_hi[at], np.fmax.reduceat(yv, starts))
            picked = yv[(s.seen + np.arange(y.size)) % self._every == 0]
            s.sample.append(picked[np.isfinite(picked)])
            s.seen += y.size

    def _raw_of(self, name: str) -> tuple[Array, Array, NDArray[np.bool_]]:
        parts = self._raw.get(name)
        if not parts:
            raise KeyError(name)
        return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]))

    def _bins(self, name: str) -> _Bins:
        self._fold_all()
        return self._state[name]

    def _left(self) -> Array:
        return self.t_start + self._width * np.arange(self.bins)

    def line(self, name: str) -> tuple[Array, Array]:
        """The series to draw as a line: (t, y), at most ``2 * bins`` points.

        Each bin gives its minimum and its maximum, in the order the bin's first sample
        suggests (a rising bin min first), at a quarter and three quarters of its width.
        """
        if self.whole:
            t, y, _ = self._raw_of(name)
            return t, y
        s = self._bins(name)
        min_first = np.abs(s.first - s.lo) <= np.abs(s.first - s.hi)
        a = np.where(min_first, s.lo, s.hi)
        b = np.where(min_first, s.hi, s.lo)
        left = self._left()
        t = np.column_stack([left + 0.25 * self._width, left + 0.75 * self._width]).ravel()
        return t, np.column_stack([a, b]).ravel()

    def band(self, lower: str, upper: str) -> tuple[Array, Array, Array]:
        """A band to fill: (t, lo, hi), the per-bin minimum of ``lower`` and maximum of
        ``upper`` held over each bin (a step)."""
        if self.whole:
            t, lo, _ = self._raw_of(lower)
            return t, lo, self._raw_of(upper)[1]
        left = self._left()
        t = np.column_stack([left, left + self._width]).ravel()
        return (t, np.repeat(self._bins(lower).lo, 2), np.repeat(self._bins(upper).hi, 2))

    def flag(self, name: str) -> tuple[Array, NDArray[np.bool_]]:
        """Where a 0/1 series is ever 1: (t, mask), a bin wide in a reduced log."""
        if self.whole:
            t, y, _ = self._raw_of(name)
            return t, y > 0.5
        left = self._left()
        t = np.column_stack([left, left + self._width]).ravel()
        return t, np.repeat(self._bins(name).hi > 0.5, 2)

    def valid_values(self, name: str) -> Array:
        """The finite values ``name`` took on valid samples: all of them in a log kept whole,
        else every k-th (at most ~:data:`SAMPLE_VALUES`, for percentiles)."""
        if self.whole:
            _, y, ok = self._raw_of(name)
            y = y[ok]
            return y[np.isfinite(y)]
        return np.concatenate(self._bins(name).sample)

    def extremes(self, name: str) -> tuple[float, float]:
        """(min, max) over the valid samples of ``name`` (nan, nan when there is none)."""
        if self.whole:
            y = self.valid_values(name)
            return (float(y.min()), float(y.max())) if y.size else (np.nan, np.nan)
        s = self._bins(name)
        if np.all(np.isnan(s.valid_lo)):
            return (np.nan, np.nan)
        return float(np.nanmin(s.valid_lo)), float(np.nanmax(s.valid_hi))


def robust_limits(values: Iterable[ArrayLike], q: float = 1.0, fence: float = 1.0,
                  margin: float = 0.05,
                  extremes: tuple[float, float] | None = None) -> tuple[float, float] | None:
    """Axis limits that show all of the values unless a few are wild; None when none is finite.

    The ``q`` and ``100 - q`` percentiles span the bulk; the limits reach out to the extreme
    values, but no further than ``fence`` times that span beyond it (Tukey's fences, on
    percentiles), and are widened by ``margin`` of their span. Noise stays on the axis (the
    1st-99th percentiles of a Gaussian span 4.7 sigma, the fences reach 7 sigma); a filter's
    start-up or a glitch at 100 times the signal does not squash it. The caller says what
    falls outside.

    Parameters
    ----------
    values : iterable of array_like
        The values (or a sample of them: :meth:`Envelope.valid_values`); NaN ignored.
    q, fence, margin : float
        Percentile [%], reach beyond the percentiles and widening, as above.
    extremes : (float, float), optional
        The true (min, max) when ``values`` is a sample; default the values' own.
    """
    parts = [np.asarray(v, dtype=float).ravel() for v in values]
    y = np.concatenate(parts) if parts else np.empty(0)
    y = y[np.isfinite(y)]
    if y.size == 0:
        return None
    lo_q, hi_q = (float(v) for v in np.percentile(y, [q, 100.0 - q]))
    low, high = extremes if extremes is not None else (float(y.min()), float(y.max()))
    reach = fence * (hi_q - lo_q)
    lo, hi = max(min(low, lo_q), lo_q - reach), min(max(high, hi_q), hi_q + reach)
    span = max(hi - lo, 1e-3 * max(abs(lo), abs(hi)), 1e-9)
    return lo - margin * span, hi + margin * span


def path_stride(n: int, points: int = PATH_POINTS) -> int:
    """The step k of an x-y path of ``n`` samples drawn as every k-th point (and the last)."""
    return max(1, -(-n // max(points, 1)))


def strided(values: ArrayLike, step: int) -> Array:
    """Every ``step``-th value and the last one."""
    y = np.asarray(values, dtype=float)
    if step <= 1 or y.size == 0:
        return y
    out = y[::step]
    return out if (y.size - 1) % step == 0 else np.append(out, y[-1])


def occupied_cells(x: ArrayLike, y: ArrayLike, cells: int = 400) -> tuple[Array, Array]:
    """One point per occupied cell of a ``cells`` x ``cells`` grid over the finite points,
    at the cell's first point; the points as they are when there are fewer than the cells."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size <= cells:
        return x, y
    ix = _cell(x, cells)
    iy = _cell(y, cells)
    _, first = np.unique(ix * cells + iy, return_index=True)
    first.sort()
    return x[first], y[first]


def _cell(v: Array, cells: int) -> NDArray[np.int64]:
    lo, hi = float(v.min()), float(v.max())
    scale = cells / max(hi - lo, 1e-12)
    return np.minimum(((v - lo) * scale).astype(np.int64), cells - 1)
