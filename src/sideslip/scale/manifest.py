"""What made a batch result, so that a re-run skips the logs that are done.

Beside each result ``R`` the batch writes ``R.batch.json`` once ``R`` is complete (both
atomically, the manifest last): the log's size and modification time when it was read, the
:class:`Recipe` (vehicle parameters, channel map, method, offsets mode, result format,
sideslip version; the first two by content hash) and the log's summary row. A result counts
as done when its file is there and its manifest names the same log, stamp and recipe: a log
written since, an edited vehicle file or map, another method, offsets mode or format, another
sideslip version, each makes the log run again. A log that fails leaves no manifest (a stale
one is removed), so it is tried again on every run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sideslip.io.atomic import write_atomic
from sideslip.methods import DEFAULT_OFFSETS
from sideslip.params.vehicle import VehicleParams

MANIFEST_SUFFIX = ".batch.json"


@dataclass(frozen=True, slots=True, kw_only=True)
class Recipe:
    """Everything besides the log that decides a result's contents.

    Parameters
    ----------
    vehicle : str
        The vehicle's name (for people).
    vehicle_sha256 : str
        Hash of its parameters (:func:`vehicle_digest`): a preset or a file, by content.
    channels : str or None
        The channel map's path, or None.
    channels_sha256 : str or None
        Hash of the map file's bytes.
    method : str
        The estimator.
    offsets : str
        The offsets mode (:data:`~sideslip.methods.OFFSET_MODES`).
    suffix : str
        The result format (``.parquet`` ...).
    version : str
        sideslip's version.
    """

    vehicle: str
    vehicle_sha256: str
    channels: str | None
    channels_sha256: str | None
    method: str
    offsets: str
    suffix: str
    version: str

    @classmethod
    def of(cls, params: VehicleParams, channels: Path | None, method: str,
           suffix: str, offsets: str = DEFAULT_OFFSETS) -> Recipe:
        """The recipe of a batch (the map, when given, must exist)."""
        from sideslip import __version__

        return cls(vehicle=params.name, vehicle_sha256=vehicle_digest(params),
                   channels=None if channels is None else str(channels.absolute()),
                   channels_sha256=None if channels is None else
                   hashlib.sha256(channels.read_bytes()).hexdigest(),
                   method=method, offsets=offsets, suffix=suffix, version=__version__)


def vehicle_digest(params: VehicleParams) -> str:
    """SHA-256 of the vehicle's parameters as sorted JSON."""
    text = json.dumps(dataclasses.asdict(params), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def log_stamp(log: Path) -> dict[str, int]:
    """``{"size": bytes, "mtime_ns": ns}`` of a log file, or of every file in a log folder
    (rosbag2: total size, latest modification). Missing: zeros (never a done log's stamp)."""
    try:
        files = [log] if not log.is_dir() else [p for p in log.rglob("*") if p.is_file()]
        stats = [f.stat() for f in files]
    except OSError:
        return {"size": 0, "mtime_ns": 0}
    return {"size": sum(s.st_size for s in stats),
            "mtime_ns": max((s.st_mtime_ns for s in stats), default=0)}


def manifest_path(result: Path) -> Path:
    """The manifest beside ``result``."""
    return result.with_name(result.name + MANIFEST_SUFFIX)


def done_row(result: Path, log: Path, recipe: Recipe) -> dict[str, Any] | None:
    """The summary row stored with ``result`` when it is complete and was made from ``log``
    as it is now with ``recipe``; None when the log must run."""
    try:
        stored = json.loads(manifest_path(result).read_text(encoding="utf-8"))
        if not result.exists():
            return None
    except (OSError, ValueError):
        return None
    same = (stored.get("log") == str(log) and stored.get("stamp") == log_stamp(log)
            and stored.get("recipe") == dataclasses.asdict(recipe))
    row = stored.get("row")
    return row if same and isinstance(row, dict) else None


def write_manifest(result: Path, log: Path, stamp: dict[str, int], recipe: Recipe,
                   row: dict[str, Any]) -> None:
    """Record what made ``result`` (call once the result is complete)."""
    text = json.dumps({"log": str(log), "stamp": stamp, "recipe": dataclasses.asdict(recipe),
                       "row": row}, indent=1, allow_nan=True)

    def write(tmp: Path) -> None:
        tmp.write_text(text, encoding="utf-8")

    write_atomic(manifest_path(result), write)


def forget(result: Path) -> None:
    """Remove ``result``'s manifest, so it no longer counts as done."""
    try:
        os.unlink(manifest_path(result))
    except FileNotFoundError:
        pass
