"""numba compilation of the hot loops, and the note that the first run compiles them.

numba is a core dependency: every hot loop has one implementation, compiled with numba and
cached on disk (``cache=True``); under ``NUMBA_DISABLE_JIT=1`` the same functions run as plain
Python (the tests run a subset of the suite that way).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numba as _numba

F = TypeVar("F", bound=Callable[..., Any])

#: The estimators' compiled modules: the first-run note's marker follows them (the simulator
#: compiles in seconds and gets no note).
COMPILED_MODULES: tuple[str, ...] = (
    "estimators/compiled_ekf.py", "estimators/compiled_robust.py", "estimators/guard.py",
    "estimators/beta_budget.py",
)


def njit(func: F) -> F:
    """``numba.njit(cache=True)``."""
    return _numba.njit(cache=True)(func)  # type: ignore[no-any-return, return-value]


def _marker() -> Path:
    """A file that says this install's loops have been compiled once: named by the package
    and numba versions and the compiled modules' sizes and times (what numba's own cache is
    keyed by), in numba's cache folder or the user's cache."""
    from sideslip import __version__

    root = Path(__file__).resolve().parent
    key = hashlib.sha256()
    key.update(f"{__version__} {_numba.__version__}".encode())
    for name in COMPILED_MODULES:
        st = (root / name).stat()
        key.update(f"{name} {st.st_size} {st.st_mtime_ns}".encode())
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
