"""A typer CliRunner whose result has ``stderr`` apart from ``stdout`` on every click the
project allows: click 8.2 always captures it apart, click 8.1 only with ``mix_stderr=False``
(a keyword 8.2 removed)."""

from __future__ import annotations

import inspect

from typer.testing import CliRunner


def cli_runner() -> CliRunner:
    """A CliRunner with stderr captured apart from stdout."""
    if "mix_stderr" in inspect.signature(CliRunner.__init__).parameters:
        return CliRunner(mix_stderr=False)  # type: ignore[call-arg]
    return CliRunner()
