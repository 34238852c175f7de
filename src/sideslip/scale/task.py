"""One log of a batch, as a worker runs it: read, estimate, write, summarise.

:func:`run_log` never raises: whatever stops a log (a corrupt file, a missing channel, a map
that does not fit it) becomes the ``error`` of its summary row, so one bad log never stops a
batch. The result is the file ``sideslip estimate LOG --out RESULT`` writes, with the same
calls (:func:`sideslip.api.read`, :func:`sideslip.api.estimate_pieces` into an
:class:`~sideslip.io.writers.EstimatesWriter`, as :func:`sideslip.estimate_to_file` does),
written atomically; its manifest follows (:mod:`sideslip.scale.manifest`).
"""

from __future__ import annotations

import math
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from sideslip.errors import SideslipError, first_line
from sideslip.estimates import Estimates
from sideslip.params.vehicle import VehicleParams
from sideslip.scale.manifest import Recipe, forget, log_stamp, write_manifest

#: Seconds between a task's progress events (the samples it has estimated so far): a bar's
#: refresh, not a message per piece.
PROGRESS_INTERVAL = 0.25

#: The columns of a batch's summary table, in order (the summary is a report: beta in degrees).
SUMMARY_COLUMNS: tuple[str, ...] = (
    "log", "result", "status", "duration_s", "samples", "valid_fraction",
    "beta_abs_mean_deg", "beta_abs_max_deg", "beta_abs_p95_deg", "method", "run_time_s",
    "warnings", "error",
)


@dataclass(frozen=True, slots=True)
class LogTask:
    """What a worker needs to estimate one log.

    Parameters
    ----------
    log : Path
        The log (absolute).
    result : Path
        The estimates file to write; its suffix is the format.
    vehicle : VehicleParams
        The vehicle the estimator assumes.
    channels : Path or None
        The channel map, read by the worker (a parsed map does not pickle).
    recipe : Recipe
        What the manifest records besides the log.
    progress : str or None
        The Dask event topic the worker reports the samples it estimated under
        (:func:`sample_reporter`); None: no reports.
    index : int
        The task's place in its batch, which its reports carry (a retried task's reports
        start again from 0: :class:`SampleCounter` counts each sample once).
    """

    log: Path
    result: Path
    vehicle: VehicleParams
    channels: Path | None
    recipe: Recipe
    progress: str | None = None
    index: int = 0


def run_log(task: LogTask) -> dict[str, Any]:
    """Estimate one log into its result file and return its summary row (never raises).

    The robust bank's two inner threads are turned off (``SIDESLIP_BANK_THREADS=0``): a
    batch's parallelism is one log per worker thread. A log that fails has its manifest
    removed, so a re-run tries it again.
    """
    os.environ["SIDESLIP_BANK_THREADS"] = "0"
    start = time.perf_counter()
    stamp = log_stamp(task.log)  # before reading: a log rewritten meanwhile runs again
    report = sample_reporter(task.progress, task.index)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # every warning is kept in the metadata
            row = _estimate(task, report)
        row["run_time_s"] = time.perf_counter() - start
        write_manifest(task.result, task.log, stamp, task.recipe, row)
    except Exception as exc:  # any failure is this log's, not the batch's
        forget(task.result)
        return failed_row(task.log, task.recipe.method, error_line(exc),
                          time.perf_counter() - start)
    finally:
        report(0, flush=True)
    return row


class SampleReporter(Protocol):
    """``report(n)``: ``n`` more samples estimated; ``flush=True`` sends what is pending."""

    def __call__(self, n: int, flush: bool = False) -> None: ...


def sample_reporter(topic: str | None, index: int = 0) -> SampleReporter:
    """What a task calls after each piece it wrote: the samples of the piece. The task's
    total so far goes to the client as a Dask event ``[index, samples]`` under ``topic``, at
    most every :data:`PROGRESS_INTERVAL` seconds and once at the end (``Worker.log_event``;
    the client subscribes to the topic, :class:`SampleCounter`). Outside a worker, or without
    a topic, it does nothing."""
    if topic is None:
        return lambda n, flush=False: None
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):  # not in a worker: nobody to report to
        return lambda n, flush=False: None
    total, sent = [0], [0]
    last = [time.monotonic()]

    def report(n: int, flush: bool = False) -> None:
        total[0] += n
        now = time.monotonic()
        if total[0] > sent[0] and (flush or now - last[0] >= PROGRESS_INTERVAL):
            worker.log_event(topic, [index, total[0]])
            sent[0], last[0] = total[0], now

    return report


class SampleCounter:
    """The client's side of :func:`sample_reporter`: calls ``on_samples(n)`` with the samples
    each event adds. A task's events carry its total so far, and a retried task (its worker
    died) starts again from 0, so only what goes beyond the most a task has reported counts:
    every sample once."""

    def __init__(self, on_samples: Callable[[int], None]) -> None:
        self._on_samples = on_samples
        self._most: dict[int, int] = {}

    def __call__(self, event: tuple[float, Any]) -> None:
        """A Dask event ``(timestamp, [index, samples])``."""
        index, samples = (int(v) for v in event[1])
        added = samples - self._most.get(index, 0)
        if added > 0:
            self._most[index] = samples
            self._on_samples(added)


def failed_row(log: Path, method: str, error: str, run_time: float = math.nan
               ) -> dict[str, Any]:
    """The summary row of a log that has no result: ``error`` says why."""
    return {**_empty_row(log, method), "status": "failed", "run_time_s": run_time,
            "error": error}


def error_line(exc: BaseException) -> str:
    """``exc`` as one line: a :class:`SideslipError`'s message as it is (it names the file and
    the problem), anything else prefixed with its type."""
    if isinstance(exc, SideslipError):
        return " ".join(str(exc).split())
    return f"{type(exc).__name__}: {first_line(exc)}"


def _estimate(task: LogTask, report: SampleReporter) -> dict[str, Any]:
    from sideslip.api import estimate_pieces, read
    from sideslip.io.writers import EstimatesWriter

    rec = read(task.log, channels=task.channels)
    stats = _BetaStats()
    writer = EstimatesWriter(task.result, time_offset=float(rec.metadata.get("time_offset", 0.0)))
    pieces = estimate_pieces(rec, task.vehicle, task.recipe.method,
                             offsets=task.recipe.offsets)
    with writer:
        for piece in pieces:
            writer.write(piece)
            stats.add(piece)
            report(len(piece))
            del piece  # as in estimate_to_file: one piece held at a time
    written = writer.summary
    found = [*rec.metadata.get("warnings", []), *written.metadata.get("warnings", [])]
    return {**_empty_row(task.log, task.recipe.method), **stats.row(),
            "result": str(task.result), "status": "done",
            "duration_s": rec.duration if len(rec) else 0.0, "samples": written.rows,
            "valid_fraction": written.valid / written.rows if written.rows else math.nan,
            "warnings": list(dict.fromkeys(found))}


def _empty_row(log: Path, method: str) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(SUMMARY_COLUMNS, math.nan)
    row.update(log=str(log), result="", status="", samples=0, method=method, warnings=[],
               error="")
    return row


class _BetaStats:
    """|beta| over the valid samples, gathered piece by piece (8 bytes per valid sample)."""

    def __init__(self) -> None:
        self._parts: list[np.ndarray] = []

    def add(self, piece: Estimates) -> None:
        self._parts.append(np.abs(piece["beta"][piece.valid]))

    def row(self) -> dict[str, float]:
        beta = np.degrees(np.concatenate(self._parts)) if self._parts else np.empty(0)
        if not beta.size:
            return {}
        return {"beta_abs_mean_deg": float(beta.mean()), "beta_abs_max_deg": float(beta.max()),
                "beta_abs_p95_deg": float(np.percentile(beta, 95.0))}
