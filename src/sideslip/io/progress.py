"""Progress bars (rich, on stderr) for long reads, estimates and simulations, or nothing at all.

A bar shows what is done of how much (``120,832/360,001 samples``), the percentage, the rate
(``12,301 samples/s``) and the time left. :func:`sample_progress` hands out the callback that
the library's long calls take (``estimate_to_file(..., progress=)``,
``simulate(..., progress=)``): ``progress(n)`` with the samples just finished.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any


class Bar:
    """Counts work done; draws a rich progress bar when enabled, else does nothing."""

    def __init__(self, progress: Any | None) -> None:
        self._progress = progress
        self._task: Any = None

    def start(self, total: float | None, label: str, unit: str = "items") -> None:
        """Begin a task of ``total`` units, named ``unit`` (plural) on the bar; ``total`` None:
        not known beforehand (a count and its rate, no percentage or time left)."""
        if self._progress is not None:
            self._task = self._progress.add_task(
                label, total=None if total is None else max(total, 1), unit=unit)

    def another(self) -> Bar:
        """A second bar drawn with this one (below it), to :meth:`start` on its own."""
        return Bar(self._progress)

    def advance(self, amount: float = 1.0) -> None:
        """Record ``amount`` units done."""
        if self._progress is not None and self._task is not None:
            self._progress.advance(self._task, amount)


def stderr_console() -> Any:
    """The rich console bars and spinners are drawn on: stderr (stdout may carry data,
    ``--out -``). Called for every bar, so a test can draw them on a recorded console."""
    from rich.console import Console

    return Console(stderr=True)


@contextmanager
def progress_bar(enabled: bool) -> Iterator[Bar]:
    """A :class:`Bar`; with ``enabled`` a rich bar on stderr that vanishes when done (drawn
    only on a terminal: a log file or a pipe gets nothing, not even a blank line)."""
    console = stderr_console() if enabled else None
    if console is None or not console.is_terminal:
        yield Bar(None)
        return
    from rich.progress import BarColumn, Progress, ProgressColumn, TextColumn
    from rich.table import Column
    from rich.text import Text

    def rate(task: Any) -> float | None:
        """Units per second since the start: steadier than a recent window for pieces that
        take seconds each (and defined after the first)."""
        elapsed = task.elapsed
        return task.completed / elapsed if task.completed and elapsed else None

    class Rate(ProgressColumn):
        def render(self, task: Any) -> Text:
            speed = rate(task)
            text = "" if speed is None else f"{speed:,.0f} {task.fields['unit']}/s"
            return Text(text, style="progress.data.speed")

    class TimeLeft(ProgressColumn):
        """h:mm:ss still to go at that rate; the time taken once done."""

        def render(self, task: Any) -> Text:
            speed = rate(task)
            if task.total is None:
                return Text("")
            if task.finished:
                seconds = task.finished_time or task.elapsed or 0.0
            elif speed:
                seconds = (task.total - task.completed) / speed
            else:
                return Text("-:--:--", style="progress.remaining")
            minutes, sec = divmod(int(round(seconds)), 60)
            return Text(f"{minutes // 60}:{minutes % 60:02d}:{sec:02d}",
                        style="progress.remaining")

    class Count(ProgressColumn):
        """``done/total``, or ``done`` alone when the total is not known."""

        def render(self, task: Any) -> Text:
            if task.total is None:
                return Text(f"{task.completed:,.0f}")
            return Text(f"{task.completed:,.0f}/{task.total:,.0f}")

    class Percent(ProgressColumn):
        def render(self, task: Any) -> Text:
            return Text("" if task.total is None else f"{task.percentage:>3.0f}%")

    nowrap = Column(no_wrap=True)
    columns = (TextColumn("{task.description}"), BarColumn(bar_width=None), Count(),
               Percent(), Rate(table_column=nowrap), TimeLeft(table_column=nowrap))
    # expand: the bar takes what the other columns leave, so all fits on one line at 80
    with Progress(*columns, console=console, transient=True, expand=True) as prog:
        yield Bar(prog)


@contextmanager
def sample_progress(total: int, label: str,
                    enabled: bool = True) -> Iterator[Callable[[int], None]]:
    """A bar of ``total`` samples and its callback ``progress(n)`` (n samples just done).

    Disabled (``--quiet``), the callback does nothing and nothing is drawn.
    """
    with progress_bar(enabled) as bar:
        bar.start(total, label, unit="samples")
        yield bar.advance


@contextmanager
def status(text: str, enabled: bool = True) -> Iterator[None]:
    """A spinner with ``text`` on stderr while a step of unknown length runs (a whole-file
    write); nothing when disabled."""
    console = stderr_console() if enabled else None
    if console is None or not console.is_terminal:
        yield
        return
    with console.status(text):
        yield
