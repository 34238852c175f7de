"""numba compilation of the hot loops, and the note that the first run compiles them.

numba is a core dependency: every hot loop has one implementation, compiled with numba and
cached on disk (``cache=True``); under ``NUMBA_DISABLE_JIT=1`` the same functions run as plain
Python (the tests run a subset of the suite that way).

The estimators' kernels (:func:`kernel`, :func:`inline_kernel`) are inlined into loops of other
modules, while numba keys a function's disk cache by its own source file only: a loop would
keep the compiled code of a kernel edited in another file. So their cache names carry a hash of
every compiled module (:data:`COMPILED_MODULES`): a change to any of them recompiles them all.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numba as _numba

F = TypeVar("F", bound=Callable[..., Any])

#: The estimators' compiled modules: the kernels' cache names and the first-run note's marker
#: follow them (the simulator compiles in seconds and gets no note).
COMPILED_MODULES: tuple[str, ...] = (
    "_jit.py", "estimators/state.py", "estimators/paper_model.py", "estimators/ekf_params.py",
    "estimators/ekf_transition.py", "estimators/small_linalg.py",
    "estimators/filter_policy.py", "estimators/ekf_sample.py", "estimators/driver.py",
    "estimators/adaptive.py", "estimators/robust_params.py", "estimators/robust_transition.py",
    "estimators/sigma_points.py", "estimators/robust_policy.py", "estimators/ukf_carry.py",
    "estimators/ukf_sample.py",
    "estimators/guard.py",
    "estimators/beta_budget.py",
    "estimators/rts.py", "estimators/ekf_smoother.py", "estimators/offset_kalman.py",
    "estimators/offsets.py",
)

#: LLVM may fuse a * b + c into one FMA (round-off only). No other fast-math licence: "arcp" and
#: "reassoc" bought nothing measurable in the EKF, "nnan"/"ninf" would void the NaN/inf checks,
#: and "nsz" with "reassoc" lets LLVM fold (a + b) - (a + b) to 0, which is how numba implements
#: math.isfinite.
_FASTMATH = {"contract"}


def _sources_key() -> str:
    """A short hash of the contents of :data:`COMPILED_MODULES`."""
    root = Path(__file__).resolve().parent
    key = hashlib.sha256()
    for name in COMPILED_MODULES:
        key.update(name.encode())
        with contextlib.suppress(OSError):
            key.update((root / name).read_bytes())
    return key.hexdigest()[:12]


SOURCES_KEY = _sources_key()


def njit(func: F) -> F:
    """``numba.njit(cache=True)``."""
    return _numba.njit(cache=True)(func)  # type: ignore[no-any-return, return-value]


def _keyed(func: F) -> F:
    """``func`` with its cache name keyed by :data:`SOURCES_KEY` (module docstring)."""
    if not func.__qualname__.endswith(SOURCES_KEY):
        func.__qualname__ = f"{func.__qualname__}__{SOURCES_KEY}"
    return func


def kernel(func: F) -> F:
    """An estimator kernel: ``numba.njit(cache=True, error_model="numpy")`` with FMA
    contraction, its cache keyed by every compiled module. With the numpy error model a float
    division by zero gives inf/nan (checked for explicitly) instead of raising, so a loop has
    no per-division branch."""
    jit = _numba.njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
    return jit(_keyed(func))  # type: ignore[no-any-return, return-value]


def inline_kernel(func: F) -> F:
    """:func:`kernel` inlined into its callers at compile time (no call, no reference counting
    of its array arguments): the helpers of a hot loop."""
    jit = _numba.njit(cache=True, error_model="numpy", fastmath=_FASTMATH, inline="always")
    return jit(_keyed(func))  # type: ignore[no-any-return, return-value]


def kernel_nogil(func: F) -> F:
    """:func:`kernel` that releases the GIL while it runs, so that two loops can run on two
    threads at once (the robust bank's two filters)."""
    jit = _numba.njit(cache=True, error_model="numpy", fastmath=_FASTMATH, nogil=True)
    return jit(_keyed(func))  # type: ignore[no-any-return, return-value]


def _marker() -> Path:
    """A file that says this install's loops have been compiled once: named by the package
    and numba versions and the compiled modules' contents (what the kernels' caches are keyed
    by), in numba's cache folder or the user's cache."""
    from sideslip import __version__

    key = hashlib.sha256(f"{__version__} {_numba.__version__} {SOURCES_KEY}".encode())
    base = os.environ.get("NUMBA_CACHE_DIR") or os.environ.get("XDG_CACHE_HOME") \
        or str(Path.home() / ".cache")
    return Path(base) / "sideslip" / f"compiled-{key.hexdigest()[:16]}"


def compiles_first() -> bool:
    """True when this run will compile the loops (the first run of an install, and after an
    upgrade): nothing is compiled under ``NUMBA_DISABLE_JIT=1``."""
    if _numba.config.DISABLE_JIT:  # type: ignore[attr-defined]
        return False
    try:
        return not _marker().exists()
    except OSError:
        return False


def compiled() -> None:
    """Remember that the loops are compiled (after a run that used them)."""
    try:
        path = _marker()
        path.parent.mkdir(parents=True, exist_ok=True)
        path.touch()
    except OSError:
        pass  # a read-only home: the note is shown again, nothing else changes
