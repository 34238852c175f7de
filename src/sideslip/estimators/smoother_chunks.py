"""The chunked fixed-interval smoother's driver, one for every filter (:mod:`.ekf_smoother`,
:mod:`.ukf_smoother`): the log is smoothed ``rows`` samples at a time, chunk [a, b) as part of
[a, b + lag), whose backward pass (:mod:`.rts`) starts from the filtered state at b + lag; the
filter runs ``lag`` samples ahead of what has been handed out, so the memory grows with
``rows + lag``, not with the log. Its difference from one backward pass over the whole log:
docs/smoother.md, "Chunks".
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import numpy as np

from sideslip.estimators.driver import check_rows

#: Per-sample outputs of a filter: a NamedTuple of arrays whose first axis is the sample (or of
#: such NamedTuples, e.g. one per filter of a bank).
Rows = TypeVar("Rows", bound=tuple[Any, ...])
Out = TypeVar("Out")

#: Samples the chunked smoother runs past a chunk's end (5 s at 100 Hz); its difference from
#: the whole-log smoother: docs/smoother.md, "Chunks".
SMOOTHER_LAG = 500


def check_lag(lag: int) -> None:
    """A clear error for a lag that is not a non-negative integer."""
    if not isinstance(lag, int) or isinstance(lag, bool) or lag < 0:
        raise ValueError(f"lag must be a non-negative integer, got {lag!r}")


def _is_rows(f: Any) -> bool:
    return isinstance(f, tuple)


def sample_rows(out: Rows, sl: slice) -> Rows:
    """Rows ``sl`` of every array of ``out`` (views; nested NamedTuples row by row too)."""
    return type(out)._make(  # type: ignore[attr-defined, no-any-return]
        sample_rows(f, sl) if _is_rows(f) else f[sl] for f in out)


def _joined(a: Rows | None, b: Rows) -> Rows:
    if a is None:
        return b
    return type(b)._make(  # type: ignore[attr-defined, no-any-return]
        _joined(p, q) if _is_rows(q) else np.concatenate([p, q])
        for p, q in zip(a, b, strict=True))


def _after(out: Rows, m: int) -> Rows:
    """Rows m .. of ``out`` as copies: the rows before them are freed."""
    return type(out)._make(  # type: ignore[attr-defined, no-any-return]
        _after(f, m) if _is_rows(f) else np.ascontiguousarray(f[m:]) for f in out)


def chunked(n: int, rows: int, lag: int, forward: Callable[[slice], Rows],
            emit: Callable[[Rows, slice, int], Out]) -> Iterator[Out]:
    """The chunked smoother of a log of ``n`` samples (module docstring), a chunk at a time.

    Parameters
    ----------
    n : int
        Samples of the log.
    rows : int
        Samples per chunk, >= 1; >= ``n``: one backward pass over the whole log.
    lag : int
        Samples each chunk's backward pass starts past its end, >= 0.
    forward : callable
        ``forward(sl)``: the filter run on over samples ``sl`` (consecutive slices, each from
        where the last ended), its per-sample outputs (:data:`Rows`).
    emit : callable
        ``emit(held, span, m)``: ``held``, the filter's outputs of the samples ``span`` (a
        chunk and the ``lag`` after it), smoothed from its last sample back; returns what the
        chunk's first ``m`` samples give (their estimates).
    """
    check_rows(rows)
    check_lag(lag)
    held = None  # the filter's outputs from a on
    a = done = 0
    while a < n:
        b = min(a + rows, n)
        e = min(b + lag, n)
        if e > done:
            held = _joined(held, forward(slice(done, e)))
            done = e
        assert held is not None
        yield emit(held, slice(a, e), b - a)
        held = _after(held, b - a)
        a = b
