"""``-`` as a log or output path on the command line: stdin in, stdout out.

The readers and writers work on files (type by suffix, atomic writes), so ``-`` is a
temporary file for the time of the command: the log piped in is copied to one first (CSV, or
Parquet when it starts with Parquet's magic bytes), the output is written to one and then
copied to stdout. Messages name ``<stdin>``/``<stdout>``, not the temporary file.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from sideslip.errors import SideslipError

#: The path that means stdin (as a log) or stdout (as an output).
DASH = Path("-")


def is_dash(path: Path | str | None) -> bool:
    """True for ``-``."""
    return path is not None and str(path) == "-"


@contextmanager
def stdin_log(path: Path) -> Iterator[Path]:
    """``path``, or for ``-`` a temporary copy of stdin (``stdin.csv``/``stdin.parquet``).

    SideslipErrors raised inside name ``<stdin>`` instead of the temporary file.
    """
    if not is_dash(path):
        yield path
        return
    if sys.stdin is None or sys.stdin.isatty():
        raise SideslipError("-: a log on stdin was asked for, but stdin is a terminal (pipe a "
                            "CSV in: cat run.csv | sideslip estimate - ...)")
    with tempfile.TemporaryDirectory(prefix="sideslip-") as tmp:
        raw = Path(tmp) / "stdin"
        with open(raw, "wb") as stream:
            shutil.copyfileobj(sys.stdin.buffer, stream)
        with open(raw, "rb") as stream:
            parquet = stream.read(4) == b"PAR1"
        log = raw.rename(raw.with_name("stdin.parquet" if parquet else "stdin.csv"))
        with _renamed(log, "<stdin>"):
            yield log


@contextmanager
def stdout_output(path: Path, suffix: str = ".csv") -> Iterator[Path]:
    """``path``, or for ``-`` a temporary ``output<suffix>`` copied to stdout at the end (not on
    an error: stdout then gets nothing)."""
    if not is_dash(path):
        yield path
        return
    with tempfile.TemporaryDirectory(prefix="sideslip-") as tmp:
        out = Path(tmp) / f"output{suffix}"
        with _renamed(out, "<stdout>"):
            yield out
        try:
            sys.stdout.flush()
            with open(out, "rb") as stream:
                shutil.copyfileobj(stream, sys.stdout.buffer)
            sys.stdout.buffer.flush()
        except BrokenPipeError:
            # the reader left early (| head): stop quietly, as cat does; Python would report
            # the pipe again when it flushes stdout at exit, so stdout goes to /dev/null
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            raise SystemExit(141) from None  # 128 + SIGPIPE, what a shell reports


@contextmanager
def _renamed(path: Path, name: str) -> Iterator[None]:
    try:
        yield
    except SideslipError as exc:
        raise SideslipError(str(exc).replace(str(path), name).replace(path.name, name)) \
            from None
