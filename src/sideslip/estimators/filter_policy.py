"""The per-sample policy every filter's sample kernel applies around its predict and update:
parking at low speed with hysteresis, the per-output innovation gate and its outlier runs,
settling and re-acquisition after a gap, and the reason codes (:class:`Reason`; the kernels use
the plain ints below, which numba reads at compile time). Settings: a
:class:`.ekf_params.PolicyParams`. The rules and their figures: docs/estimator.md,
"Measurement availability, gating, gaps", "Reason codes", "Low speed".
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from sideslip._jit import inline_kernel
from sideslip.estimators.ekf_params import PolicyParams
from sideslip.estimators.state import N_OUTPUTS

if TYPE_CHECKING:
    from sideslip.estimates import Estimates


class Reason(IntEnum):
    """Why a sample is (in)valid: the ``reason`` column of the estimates.

    In order of precedence, ``valid = 0``: GAP, LOW_SPEED, RESET, SETTLING; ``valid = 1``:
    OUTLIER, DROPOUT, OK (meanings: docs/estimator.md, "Reason codes"). IMPLAUSIBLE
    (``valid = 0``) is set by :func:`sideslip.estimate`'s guard (:mod:`.guard`), never by a
    filter.
    """

    OK = 0
    LOW_SPEED = 1
    SETTLING = 2
    RESET = 3
    GAP = 4
    OUTLIER = 5
    DROPOUT = 6
    IMPLAUSIBLE = 7


#: Code -> lower-case name of every :class:`Reason` (in the estimates' metadata).
REASON_CODES: dict[int, str] = {int(r): r.name.lower() for r in Reason}

OK, LOW_SPEED, SETTLING, RESET = int(Reason.OK), int(Reason.LOW_SPEED), int(Reason.SETTLING), \
    int(Reason.RESET)
GAP, OUTLIER, DROPOUT = int(Reason.GAP), int(Reason.OUTLIER), int(Reason.DROPOUT)
#: :func:`speed_action`: keep filtering.
RUN = -1


@inline_kernel
def reason_code(any_available: bool, settled: bool, rejected: bool,
                all_available: bool) -> int:
    """The reason of an updated sample, the first that applies of GAP (nothing measured),
    SETTLING, OUTLIER (an output rejected), DROPOUT (an output masked), OK."""
    if not any_available:
        return GAP
    if not settled:
        return SETTLING
    if rejected:
        return OUTLIER
    if not all_available:
        return DROPOUT
    return OK


def sample_reason(any_available: bool, settled: bool, rejected: bool,
                  all_available: bool) -> Reason:
    """:func:`reason_code` as a :class:`Reason`, for filters written in Python."""
    return Reason(reason_code(any_available, settled, rejected, all_available))


@inline_kernel
def speed_action(active: bool, any_available: bool, vx_available: bool, vx: float,
                 policy: PolicyParams) -> int:
    """What a sample does before its predict, from ``vx`` [m/s] (the prior's Vx where
    masked): :data:`RUN`; SETTLING, restart here; LOW_SPEED or GAP (nothing available), park.

    A running filter parks below ``min_speed`` (also on a NaN speed); a parked one restarts
    only on a measured Vx of at least ``restart_speed``.
    """
    if active:
        if vx >= policy.min_speed:
            return RUN
    elif vx_available and vx >= policy.restart_speed:
        return SETTLING
    return LOW_SPEED if any_available else GAP


@inline_kernel
def gate(nu: NDArray[np.float64], s: NDArray[np.float64], avail: NDArray[np.bool_], k: int,
         gate_open: bool, dt: float, policy: PolicyParams, outlier_time: NDArray[np.float64],
         used: NDArray[np.bool_], rejected: NDArray[np.bool_]) -> tuple[int, bool, bool]:
    """The innovation gate of sample ``k``, per output, and the outlier runs.

    Available output i is rejected when |nu_i| > gate_sigma sqrt(S_ii), unless ``gate_open``
    or ``gate_sigma`` is 0; the other available ones are ``used``. ``outlier_time`` (4,) [s]
    grows by ``dt`` on a rejection, is 0 after a use, and stays on a masked sample.

    Returns
    -------
    n_used : int
    any_rejected : bool
    persistent : bool
        An output's run of rejections is longer than ``max_outlier_time`` (the filter resets).
    """
    g = policy.gate_sigma
    n_used = 0
    any_rej = False
    worst = 0.0
    for i in range(N_OUTPUTS):
        av = avail[k, i]
        rej = g > 0.0 and not gate_open and av and abs(nu[i]) > g * math.sqrt(s[i, i])
        use = av and not rej
        rejected[i] = rej
        used[i] = use
        if rej:
            outlier_time[i] += dt
            any_rej = True
        elif use:
            outlier_time[i] = 0.0
        if outlier_time[i] > worst:
            worst = outlier_time[i]
        if use:
            n_used += 1
    return n_used, any_rej, worst > policy.max_outlier_time


@inline_kernel
def advance_timers(age: float, reacquire: float, dt: float, any_available: bool,
                   reacquiring: bool, settle_time: float) -> tuple[float, float, bool]:
    """(age, reacquire, settled) after an updated sample of ``dt`` [s]: a gap adds ``dt`` to
    the re-acquisition time (at most ``settle_time``), a measured sample takes it off; settled
    once the filter has run ``settle_time`` and is not re-acquiring."""
    age += dt
    if not any_available:
        reacquire = reacquire + dt if reacquire + dt < settle_time else settle_time
    else:
        reacquire = reacquire - dt if reacquire - dt > 1e-9 else 0.0
    return age, reacquire, age >= settle_time and not reacquiring


@inline_kernel
def clear_timers(outlier_time: NDArray[np.float64]) -> tuple[float, float, float]:
    """Zero the outlier runs (in place); returns (age, blind, reacquire) = 0."""
    for i in range(outlier_time.shape[0]):
        outlier_time[i] = 0.0
    return 0.0, 0.0, 0.0


def reason_names(estimates: Estimates) -> NDArray[np.str_]:
    """The reason name (``"ok"``, ...) of every sample: from ``metadata["reason_codes"]``,
    else :data:`REASON_CODES`; ``"unknown"`` for a code not listed."""
    given = estimates.metadata.get("reason_codes")
    codes = {int(k): str(v) for k, v in given.items()} if given else REASON_CODES
    reason = np.asarray(estimates["reason"], dtype=np.int64)
    table = np.full(max(max(codes), int(reason.max(initial=0))) + 1, "unknown", dtype=object)
    for code, name in codes.items():
        table[code] = name
    return np.asarray(table[reason], dtype=np.str_)
