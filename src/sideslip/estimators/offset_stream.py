"""The offsets learner sample by sample (:mod:`sideslip.estimators.offsets`), for the live path
(:class:`sideslip.OnlineEstimator`): the same windows and kernel as the whole-log call, each
window learned as its last sample arrives, from the carry of the windows before.
"""

from __future__ import annotations

import math

import numpy as np

from sideslip.estimators.offset_windows import WindowCarry, window_size, windows
from sideslip.estimators.offsets import (
    N_OFFSETS,
    LearnedOffsets,
    OffsetParams,
    initial_carry,
    learn_windows,
    learned_prior,
    window_counts,
)

__all__ = ["OffsetStream"]


class OffsetStream:
    """The learner sample by sample (the live path, :class:`sideslip.OnlineEstimator`): the
    windows and kernel of :func:`learn_offsets`, each window learned as its last sample
    arrives, from the carry of the windows before. After each :meth:`push`, ``value``,
    ``std`` and ``applied`` (3, :data:`OFFSETS` order) are what :func:`learn_offsets` gives
    that sample of the whole log; :meth:`so_far` the same as a one-row result.

    Parameters
    ----------
    params : OffsetParams
        From :func:`offset_params` (``dt`` the step interval).
    learned : tuple of 3 bool
        As for :func:`learn_offsets`.
    """

    def __init__(self, params: OffsetParams,
                 learned: tuple[bool, bool, bool] = (True, True, True)) -> None:
        self.params, self.learned = params, learned
        self._size = window_size(params)
        self._carry = initial_carry(learned)
        self._before: WindowCarry | None = None
        self.value, self.applied = np.zeros(N_OFFSETS), np.zeros(N_OFFSETS)
        self.std = learned_prior(learned)
        self.distance = 0.0
        self.count = 0  # windows learned
        # one window's samples: t, speed, steer, yaw rate, a_y, usable, heading, fresh
        self._rows = np.empty((self._size, 8))
        self._filled = 0
        self.stopped, self.stopped_at = -1, math.nan
        self.windows_used = window_counts(np.zeros(0, dtype=np.int64))

    def push(self, t: float, speed: float, steer: float, yaw_rate: float, ay: float,
             usable: bool, heading: float = math.nan, heading_fresh: bool = False) -> None:
        """Take one sample (the arguments of :func:`learn_offsets` at one time; a heading of
        NaN: none)."""
        self._rows[self._filled] = (t, speed, steer, yaw_rate, ay, float(usable), heading,
                                    float(heading_fresh))
        self._filled += 1
        if self._filled < self._size:
            return
        self._filled = 0
        t_, v, d, r, a, ok, psi, fresh = self._rows.T
        w, self._before = windows(t_, v, d, r, a, ok > 0.5, psi, fresh > 0.5, self.params,
                                  self._before)
        out, self._carry = learn_windows(w, self._carry, self.learned, self.params)
        self.value, self.std, self.applied = out.value[-1], out.std[-1], out.applied[-1]
        self.distance = float(out.distance[-1])
        if self.stopped < 0 <= out.stopped[-1]:
            self.stopped, self.stopped_at = int(out.stopped[-1]), float(w.t[-1])
        self.count += 1
        counts = window_counts(out.used)
        self.windows_used = {k: n + counts[k] for k, n in self.windows_used.items()}

    def so_far(self) -> LearnedOffsets:
        """The learner's state after the last sample as a one-row :class:`LearnedOffsets`."""
        return LearnedOffsets(self.value[None, :], self.std[None, :], np.array([self.distance]),
                              self.applied[None, :], self.learned, self.stopped,
                              self.stopped_at, dict(self.windows_used))
