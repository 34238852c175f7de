"""Suite-wide setup."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session", autouse=True)
def _compiled_once() -> None:
    """No CLI run of the suite is an install's first: the first-run note ("compiling the
    filters ...", :func:`sideslip._jit.compiles_first`) would otherwise reach the stderr of
    whichever test runs the CLI first, which depends on the order the tests run in (two
    processes, pytest-xdist). tests/test_cli.py checks the note with caches of its own."""
    from sideslip._jit import compiled

    compiled()
