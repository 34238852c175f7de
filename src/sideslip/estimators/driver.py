"""The batch driver every filter runs through: a sample kernel looped over a piece of a log
(:func:`scan`), and the pieces of a log one after the other with the carry handed on
(:func:`run_pieces`).

A filter is a sample kernel ``sample(mode, state, k, inputs, params, work, out) -> mode``: the
carry after sample k - 1 (``mode``, scalars returned anew; ``state``, arrays updated in place)
-> the carry after sample k, with row k of ``out`` written (dynamax's ``_step(carry, t)`` under
``lax.scan``). ``inputs`` and ``out`` hold one row per sample, ``params`` are the filter's
typed parameters, ``work`` its work arrays. docs/estimator.md has the layout.
"""

from __future__ import annotations

import types as pytypes
from collections.abc import Callable, Iterator
from typing import Any, NamedTuple, TypeVar

import numba
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic, overload

from sideslip._jit import kernel, kernel_nogil
from sideslip.errors import SideslipError

T = TypeVar("T")


def borrowed(arrays: T) -> T:
    """``arrays`` (a nested NamedTuple or tuple of arrays) as views that carry no reference
    count, valid while the caller holds the arrays; the identity in Python.

    numba counts a reference to each array every time an inlined sample binds its NamedTuples
    (~40 % of the EKF's run time with its 36 arrays, docs/estimator.md); on these views the
    counting is a no-op LLVM removes.
    """
    return arrays


@intrinsic
def _borrowed(typingctx, arrays):  # type: ignore[no-untyped-def]  # pragma: no cover
    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        def strip(ty: Any, value: Any) -> Any:
            if isinstance(ty, types.Array):
                ary = context.make_array(ty)(context, builder, value=value)
                ary.meminfo = cgutils.get_null_value(ary.meminfo.type)
                ary.parent = cgutils.get_null_value(ary.parent.type)
                return ary._getvalue()
            if isinstance(ty, types.BaseTuple):
                members: list[Any] = list(ty)  # type: ignore[call-overload]
                items = [strip(t, builder.extract_value(value, i)) for i, t in enumerate(members)]
                return context.make_tuple(builder, ty, items)
            return value
        return strip(sig.args[0], args[0])
    return arrays(arrays), codegen


@overload(borrowed, jit_options={"cache": True})  # type: ignore[typeddict-unknown-key]
def _borrowed_overload(arrays):  # type: ignore[no-untyped-def]  # pragma: no cover
    return lambda arrays: _borrowed(arrays)


def _sample(*args: Any) -> Any:  # pragma: no cover - replaced in every loop of scan()
    raise NotImplementedError("a loop of scan() calls its own sample kernel")


def _loop(n: int, mode: Any, state: Any, inputs: Any, params: Any, work: Any,
          out: Any) -> Any:
    state, inputs, work, out = borrowed(state), borrowed(inputs), borrowed(work), borrowed(out)
    for k in range(n):
        mode = _sample(mode, state, k, inputs, params, work, out)
    return mode


def scan(sample: Callable[..., Any], *, nogil: bool = False) -> Callable[..., Any]:
    """The compiled loop of a sample kernel: ``loop(n, mode, state, inputs, params, work, out)``
    runs samples 0 .. n - 1 and returns the mode after the last.

    A copy of one template whose global ``_sample`` is ``sample``, so numba inlines the sample
    (no call per sample) and caches the loop under its name. ``nogil``: the loop releases the
    GIL (the robust bank runs two on threads).
    """
    name = f"scan_{sample.__name__}"
    loop = pytypes.FunctionType(_loop.__code__, {**_loop.__globals__, "_sample": sample}, name)
    loop.__qualname__ = name
    loop.__doc__ = f"The batch loop of ``{sample.__name__}`` (:func:`scan`)."
    return kernel_nogil(loop) if nogil else kernel(loop)


def run_pieces(loop: Callable[..., Any], mode: Any, state: Any, inputs: NamedTuple,
               params: Any, work: Any, outputs: Callable[[int], Any],
               rows: int) -> Iterator[tuple[slice, Any]]:
    """Run a log through ``loop`` (:func:`scan`) ``rows`` samples at a time, each piece
    starting from the carry the last left: exactly one run, one piece's outputs held at a time.

    ``mode``, ``state``: the carry before the first sample; ``inputs``: one row per sample,
    sliced per piece; ``params``, ``work``: passed through; ``outputs(m)``: fresh outputs for
    a piece of m samples; ``rows`` >= 1. Yields (slice, outputs) per piece.
    """
    carry = Pass(loop, mode, state, params, work, outputs)
    for sl in slices(len(inputs[0]), rows):
        yield sl, carry(type(inputs)(*(a[sl] for a in inputs)))


def slices(n: int, rows: int) -> Iterator[slice]:
    """The pieces of ``rows`` samples (the last may be shorter) of ``n`` samples."""
    for start in range(0, n, rows):
        yield slice(start, min(start + rows, n))


class Pass:
    """One run of a sample kernel's loop (:func:`scan`) over consecutive pieces of a log: the
    carry (``mode``, ``state``) between them. ``carry(inputs)`` runs a piece (one row per
    sample) from where the last left and returns its outputs (``outputs(m)``: fresh outputs
    for m samples); a log run piece by piece, or sample by sample as it arrives
    (:mod:`sideslip.online`), gives the numbers of one whole run."""

    __slots__ = ("loop", "mode", "state", "params", "work", "outputs")

    def __init__(self, loop: Callable[..., Any], mode: Any, state: Any, params: Any,
                 work: Any, outputs: Callable[[int], Any]) -> None:
        self.loop, self.mode, self.state = loop, mode, state
        self.params, self.work, self.outputs = params, work, outputs

    def __call__(self, inputs: NamedTuple) -> Any:
        m = len(inputs[0])
        out = self.outputs(m)
        self.mode = self.loop(m, self.mode, self.state, inputs, self.params, self.work, out)
        return out


def check_rows(rows: int) -> None:
    """A clear error for a piece size that is not a positive integer."""
    if not isinstance(rows, int) or isinstance(rows, bool) or rows < 1:
        raise SideslipError(f"rows must be a positive integer, got {rows!r}")


#: What the robust filter's ``run`` accepts as its ``backend`` (:mod:`.robust_filter`): both
#: the compiled loop; the numpy reference is the tests' (tests/naive_robust.py).
BACKENDS: tuple[str, ...] = ("auto", "numba")


def piece_backend(backend_name: str, rows: int) -> str:
    """:func:`backend`, or a clear error for a ``backend_name`` or ``rows`` it cannot use."""
    if backend_name not in BACKENDS:
        raise SideslipError(f"backend must be one of {', '.join(BACKENDS)}, got "
                            f"{backend_name!r}")
    check_rows(rows)
    return backend()


def backend() -> str:
    """What runs the kernels: ``"numba"``, or ``"python"`` under ``NUMBA_DISABLE_JIT=1``."""
    return "python" if numba.config.DISABLE_JIT else "numba"  # type: ignore[attr-defined]
