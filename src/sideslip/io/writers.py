"""Estimates out, in the forms users' tools open: CSV, Parquet, MCAP, MF4; and back in.

=================  ===========================================================================
``.csv``           :func:`sideslip.io.tables.write_estimates` (one row per sample, SI units);
                   the metadata in a sidecar ``<name>.csv.json`` (:mod:`sideslip.io.tables`)
``.parquet``       the same, with the metadata in the schema
``.mcap``          one JSON message per row on ``/sideslip/estimates`` with a JSON Schema
                   (encoding ``jsonschema``): Foxglove and PlotJuggler open it. Log and publish
                   time are the input's time base (``time_offset + t``, Unix ns for ROS logs),
                   so the estimates line up with the original bag. The metadata is an MCAP
                   metadata record named ``sideslip``: each entry as text for viewers (strings
                   as they are, the rest as JSON) and under ``json`` all of it as one JSON
                   object, which :func:`read_estimates_mcap` reads back.
``.mf4``           ASAM MDF 4.10 through asammdf (optional extra), one channel per column with
                   its unit, on one master time channel [s] (``t``); the measurement start time
                   is ``time_offset`` when it is a Unix time; the metadata as JSON in the file
                   comment (the header block's ``<TX>``).
=================  ===========================================================================

Every format carries the same metadata: the estimates' own (``method``, ``vehicle``,
``vehicle_params``, ``source``, the estimator's ``config``, ``warnings`` ...) plus
``time_offset`` [s] when it is not 0, so that :func:`sideslip.evaluate` can put the rows on
the recording's clock. :func:`read_estimates` reads any of the four back, metadata included.

All writes are atomic (:mod:`sideslip.io.atomic`): an interrupted run leaves no half file.
:class:`EstimatesWriter` writes the same files piece by piece (a long log in bounded memory);
:func:`save_estimates` is its one-piece use. MF4 is the exception: asammdf writes a file from
whole signals, so the MF4 writer collects the pieces and writes them when it closes.
"""

from __future__ import annotations

import json
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from sideslip import termination
from sideslip.errors import SideslipError
from sideslip.estimates import ESTIMATE_COLUMNS, ESTIMATE_UNITS, Estimates
from sideslip.io.atomic import atomic_path, write_atomic

#: Topic of the estimates in an MCAP file.
MCAP_TOPIC = "/sideslip/estimates"
#: Schema name of one estimates message.
MCAP_SCHEMA = "sideslip.Estimates"
#: Output suffixes :func:`save_estimates` understands.
OUTPUT_SUFFIXES = (".csv", ".parquet", ".pq", ".mcap", ".mf4")
_UNIX_LIKE = 1e8  # [s]: a time_offset above ~1973 is taken as a Unix time


def save_estimates(estimates: Estimates, path: str | Path, *, time_offset: float = 0.0) -> None:
    """Write estimates by extension (see the module docstring), atomically.

    Parameters
    ----------
    estimates : Estimates
    path : str or Path
        ``.csv``, ``.parquet``/``.pq``, ``.mcap`` or ``.mf4``.
    time_offset : float
        [s] added to ``t`` for MCAP and MF4 time stamps (``recording.metadata["time_offset"]``).
    """
    with EstimatesWriter(path, time_offset=time_offset) as writer:
        writer.write(estimates)


@dataclass(frozen=True)
class WrittenEstimates:
    """What an :class:`EstimatesWriter` wrote.

    Parameters
    ----------
    path : Path
        The file.
    rows : int
        Samples written.
    valid : int
        Samples with ``valid`` set.
    metadata : mapping
        The estimates' metadata (of the first piece), incl. ``warnings``.
    """

    path: Path
    rows: int
    valid: int
    metadata: Mapping[str, Any]


class EstimatesWriter:
    """Write estimates to one file piece by piece, atomically (a context manager).

    The first piece fixes the columns and the metadata; every later piece must have the same
    columns. The file appears under ``path`` only when the ``with`` block ends without an
    exception (:func:`sideslip.io.atomic.atomic_path`); otherwise nothing is left behind. The
    pieces written in order give exactly the file :func:`save_estimates` writes for them
    concatenated (MF4: collected in memory, written at the end).

    Parameters
    ----------
    path : str or Path
        ``.csv``, ``.parquet``/``.pq``, ``.mcap`` or ``.mf4``.
    time_offset : float
        [s] added to ``t`` for MCAP and MF4 time stamps (``recording.metadata["time_offset"]``).

    Examples
    --------
    >>> with EstimatesWriter("est.parquet") as out:  # doctest: +SKIP
    ...     for piece in pieces:
    ...         out.write(piece)
    """

    def __init__(self, path: str | Path, *, time_offset: float = 0.0) -> None:
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        if suffix not in OUTPUT_SUFFIXES:
            raise SideslipError(f"{self.path}: output must end in {', '.join(OUTPUT_SUFFIXES)}")
        self._suffix = suffix
        self._time_offset = float(time_offset)
        self._atomic: Any = None
        self._tmp: Path | None = None
        self._sink: _Sink | None = None
        self._rows = 0
        self._valid = 0
        self._metadata: Mapping[str, Any] = {}
        self._names: list[str] = []

    def __enter__(self) -> EstimatesWriter:
        self._atomic = atomic_path(self.path)
        self._tmp = self._atomic.__enter__()
        return self

    def write(self, piece: Estimates) -> None:
        """Append the rows of ``piece`` (the first piece also fixes columns and metadata)."""
        if self._tmp is None:
            raise SideslipError(f"{self.path}: EstimatesWriter used outside its 'with' block")
        if self._sink is None:
            self._metadata = piece.metadata
            self._sink = self._open_sink(self._tmp, piece)
            self._names = list(piece.columns)
        elif list(piece.columns) != self._names:
            raise SideslipError(f"{self.path}: a piece with columns other than the first's")
        self._sink.write(piece)
        self._rows += len(piece)
        self._valid += int(np.count_nonzero(piece.valid))
        termination.check()  # a SIGTERM a finaliser swallowed stops the run here

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> bool:
        atomic, self._atomic, self._tmp = self._atomic, None, None
        sink, self._sink = self._sink, None
        if exc_type is None:
            try:
                if sink is None:
                    raise SideslipError(f"{self.path}: no estimates written")
                sink.finish()
            except BaseException as error:
                if sink is not None:
                    sink.abort()
                atomic.__exit__(type(error), error, error.__traceback__)
                raise
        elif sink is not None:
            sink.abort()
        return bool(atomic.__exit__(exc_type, exc, tb))

    @property
    def summary(self) -> WrittenEstimates:
        """Path, rows and valid rows written so far, and the metadata of the first piece."""
        return WrittenEstimates(self.path, self._rows, self._valid, self._metadata)

    def _open_sink(self, tmp: Path, first: Estimates) -> _Sink:
        meta = file_metadata(first.metadata, self._time_offset)
        if self._suffix == ".mcap":
            return _McapSink(tmp, first, self._time_offset, meta)
        if self._suffix == ".mf4":
            return _Mf4Sink(tmp, self._time_offset, meta)
        return _TableSink(tmp, self.path, meta, "csv" if self._suffix == ".csv" else "parquet")


def file_metadata(metadata: Mapping[str, Any], time_offset: float) -> dict[str, Any]:
    """What every estimates file records: the estimates' metadata as JSON types, plus
    ``time_offset`` [s] when it is not 0 (a file without it is on the recording's clock)."""
    from sideslip.io.tables import jsonable

    meta: dict[str, Any] = jsonable(dict(metadata))
    meta.pop("time_offset", None)
    if time_offset:
        meta["time_offset"] = float(time_offset)
    return meta


class _Sink:
    """One format's incremental writer to the temporary file."""

    def write(self, piece: Estimates) -> None:
        raise NotImplementedError

    def finish(self) -> None:
        """Complete the file (success)."""

    def abort(self) -> None:
        """Release the file handles (the temporary is removed by the caller)."""


class _TableSink(_Sink):
    """CSV or Parquet; a CSV's sidecar is written when it finishes, before the CSV's rename."""

    def __init__(self, tmp: Path, path: Path, meta: dict[str, Any], kind: str) -> None:
        from sideslip.io.tables import TableSink

        self._path, self._kind, self._rows = path, kind, 0
        self._meta = {"metadata": meta}
        self._table = TableSink(tmp, kind, self._meta)

    def write(self, piece: Estimates) -> None:
        from sideslip.io.tables import estimates_table_columns

        self._table.write(estimates_table_columns(piece))
        self._rows += len(piece)

    def finish(self) -> None:
        from sideslip.io.tables import write_sidecar

        self._table.close()
        if self._kind == "csv":
            write_sidecar(self._path, self._meta, self._rows)

    def abort(self) -> None:
        self._table.close()


def estimates_json_schema(estimates: Estimates) -> dict[str, Any]:
    """JSON Schema of one row: ``timestamp`` {sec, nsec} and each column (number or null)."""
    props: dict[str, Any] = {
        "timestamp": {"type": "object", "title": "time (time_offset + t)",
                      "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
    }
    for name in estimates.columns:
        unit = ESTIMATE_UNITS.get(name, "")
        props[name] = {"type": ["number", "null"], "description": f"{name} [{unit}]"}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": MCAP_SCHEMA,
            "type": "object", "properties": props}


def _rows(estimates: Estimates, stamps_ns: np.ndarray) -> Iterator[bytes]:
    names = list(estimates.columns)
    cols = [estimates.columns[n] for n in names]
    for k in range(len(estimates)):
        ns = int(stamps_ns[k])
        row: dict[str, Any] = {"timestamp": {"sec": ns // 1_000_000_000,
                                             "nsec": ns % 1_000_000_000}}
        for name, col in zip(names, cols, strict=True):
            v = float(col[k])
            row[name] = v if math.isfinite(v) else None
        yield json.dumps(row, separators=(",", ":")).encode()


def _stamps_ns(estimates: Estimates, time_offset: float) -> np.ndarray:
    whole = math.floor(time_offset)
    frac = time_offset - whole
    ns = np.round((np.asarray(estimates.t) + frac) * 1e9).astype(np.int64) + whole * 1_000_000_000
    if ns.size and ns[0] < 0:
        raise SideslipError(f"estimates start at a negative time ({ns[0] * 1e-9:.3f} s); MCAP "
                            "needs time >= 0")
    return ns


def write_estimates_mcap(estimates: Estimates, path: str | Path, *, time_offset: float = 0.0,
                         topic: str = MCAP_TOPIC) -> None:
    """Write estimates as JSON messages with a JSON Schema to an MCAP file, atomically."""
    def write(tmp: Path) -> None:
        sink = _McapSink(tmp, estimates, time_offset, file_metadata(estimates.metadata,
                                                                    time_offset), topic=topic)
        try:
            sink.write(estimates)
            sink.finish()
        finally:
            sink.abort()

    write_atomic(path, write)


class _McapSink(_Sink):
    """Schema and channel from the first piece; messages as they come; metadata at the end."""

    def __init__(self, tmp: Path, first: Estimates, time_offset: float, meta: dict[str, Any],
                 *, topic: str = MCAP_TOPIC) -> None:
        try:
            from mcap.writer import CompressionType, Writer
        except ImportError:  # pragma: no cover - depends on the environment
            raise SideslipError("writing MCAP needs mcap (pip install 'sideslip[ros]')") from None
        try:
            import zstandard  # noqa: F401

            compression = CompressionType.ZSTD
        except ImportError:  # pragma: no cover
            compression = CompressionType.NONE
        self._time_offset = time_offset
        self._meta = {k: v if isinstance(v, str) else json.dumps(v) for k, v in meta.items()}
        self._meta["time_offset"] = repr(float(time_offset))
        self._meta[_MCAP_JSON_KEY] = json.dumps(meta)
        self._seq = 0
        self._stream: Any = open(tmp, "wb")  # noqa: SIM115 - closed by finish/abort
        self._writer = Writer(self._stream, compression=compression)
        self._writer.start(profile="", library="sideslip")
        schema = json.dumps(estimates_json_schema(first)).encode()
        sid = self._writer.register_schema(name=MCAP_SCHEMA, encoding="jsonschema", data=schema)
        self._cid = self._writer.register_channel(topic=topic, message_encoding="json",
                                                  schema_id=sid)

    def write(self, piece: Estimates) -> None:
        stamps = _stamps_ns(piece, self._time_offset)
        for data, ns in zip(_rows(piece, stamps), stamps, strict=True):
            self._writer.add_message(channel_id=self._cid, log_time=int(ns),
                                     publish_time=int(ns), data=data, sequence=self._seq)
            self._seq += 1

    def finish(self) -> None:
        self._writer.add_metadata("sideslip", self._meta)
        self._writer.finish()
        self._stream.close()

    def abort(self) -> None:
        self._stream.close()


#: Key of the metadata record ``sideslip`` that holds the whole metadata as one JSON object.
_MCAP_JSON_KEY = "json"


def read_estimates_mcap(path: str | Path, topic: str = MCAP_TOPIC) -> tuple[Estimates, float]:
    """Read back an MCAP file written by :func:`write_estimates_mcap` (or ``estimate``).

    Returns the estimates, with the metadata of the record ``sideslip`` (empty when the file
    has none), and the time offset [s]: the first log time minus the first ``t``.
    """
    from mcap.reader import make_reader

    path = Path(path)
    if not path.is_file():
        raise SideslipError(f"{path}: file not found")
    rows: list[dict[str, Any]] = []
    first_ns: int | None = None
    record: dict[str, str] = {}
    with open(path, "rb") as stream:
        try:
            reader = make_reader(stream)
            for _schema, _channel, message in reader.iter_messages(topics=[topic]):
                rows.append(json.loads(message.data))
                if first_ns is None:
                    first_ns = message.log_time
            for item in reader.iter_metadata():
                if item.name == "sideslip":
                    record = dict(item.metadata)
        except Exception as exc:
            raise SideslipError(f"{path}: not a readable MCAP file ({exc})") from None
    if not rows:
        raise SideslipError(f"{path}: no messages on '{topic}'")
    names = [k for k in rows[0] if k != "timestamp"]
    if "t" not in names:
        raise SideslipError(f"{path}: not an estimates file, missing column 't' on '{topic}'")
    cols = {n: np.array([np.nan if r.get(n) is None else r[n] for r in rows], dtype=float)
            for n in names}
    est = _estimates(cols, _mcap_metadata(record, path), path)
    offset = (first_ns or 0) * 1e-9 - float(cols["t"][0])
    return est, offset


def _mcap_metadata(record: Mapping[str, str], path: Path) -> dict[str, Any]:
    """The metadata of a ``sideslip`` record: its ``json`` entry; a record without one (an
    older file) entry by entry, each JSON where it parses and text where not."""
    if _MCAP_JSON_KEY in record:
        try:
            whole = json.loads(record[_MCAP_JSON_KEY])
        except ValueError:
            raise SideslipError(f"{path}: the metadata record 'sideslip' is not valid "
                                "JSON") from None
        return dict(whole) if isinstance(whole, dict) else {}
    meta: dict[str, Any] = {}
    for key, text in record.items():
        try:
            meta[key] = json.loads(text)
        except ValueError:
            meta[key] = text
    if not meta.get("time_offset"):
        meta.pop("time_offset", None)
    return meta


def _estimates(cols: dict[str, np.ndarray], metadata: dict[str, Any], path: Path) -> Estimates:
    missing = [c for c in ESTIMATE_COLUMNS if c not in cols]
    if missing:
        raise SideslipError(f"{path}: not an estimates file, missing column '{missing[0]}'")
    return Estimates(columns=cols, metadata=metadata)


def read_estimates(path: str | Path) -> Estimates:
    """Read an estimates file of any output format, by suffix, with its metadata.

    ``.csv`` (metadata from its sidecar), ``.parquet``/``.pq``, ``.mcap``, ``.mf4``: what
    ``sideslip estimate`` and :class:`EstimatesWriter` write. A file without metadata (an
    older CSV, a file another tool wrote) reads with empty metadata; its ``time_offset``, when
    there is one, is in ``metadata["time_offset"]``.

    Raises
    ------
    SideslipError
        Missing file, another suffix, not an estimates file (a column missing), unreadable.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in OUTPUT_SUFFIXES:
        raise SideslipError(f"{path}: not an estimates file type '{suffix or '(none)'}' (use "
                            f"{', '.join(OUTPUT_SUFFIXES)})")
    if suffix == ".mcap":
        est, offset = read_estimates_mcap(path)
        if "time_offset" not in est.metadata and abs(offset) > 1e-6:
            est = Estimates(columns=est.columns, metadata={**est.metadata, "time_offset": offset})
        return est
    if suffix == ".mf4":
        return read_estimates_mf4(path)
    from sideslip.io.tables import read_estimates_table

    return read_estimates_table(path)


def write_estimates_mf4(estimates: Estimates, path: str | Path, *,
                        time_offset: float = 0.0) -> None:
    """Write estimates to an ASAM MDF 4.10 file, one channel per column, atomically."""
    meta = file_metadata(estimates.metadata, time_offset)
    write_atomic(path, lambda tmp: _write_mf4(estimates, tmp, time_offset, meta))


def _write_mf4(estimates: Estimates, tmp: Path, time_offset: float,
               meta: Mapping[str, Any]) -> None:
    from sideslip.io.mdf import import_asammdf

    asammdf = import_asammdf()
    t = np.asarray(estimates.t, dtype=float)
    signals = [asammdf.Signal(samples=np.asarray(col, dtype=float), timestamps=t, name=name,
                              unit=ESTIMATE_UNITS.get(name, ""),
                              comment=f"sideslip estimate {name}")
               for name, col in estimates.columns.items() if name != "t"]
    mdf = asammdf.MDF(version="4.10")
    side = tmp.with_suffix(".mf4")  # asammdf insists on the suffix: a second temporary
    try:
        if time_offset > _UNIX_LIKE:
            mdf.header.start_time = datetime.fromtimestamp(time_offset, tz=timezone.utc)
        method = meta.get("method", "estimate")
        vehicle = meta.get("vehicle", "")
        mdf.header.comment = json.dumps(meta)  # asammdf puts it in <HDcomment><TX>
        mdf.append(signals, comment=f"sideslip {method} on {vehicle}".strip())
        saved = Path(mdf.save(side, overwrite=True))
        os.replace(saved, tmp)
    finally:
        mdf.close()
        side.unlink(missing_ok=True)  # an interrupted save leaves no half .mf4 behind


class _Mf4Sink(_Sink):
    """asammdf writes whole signals: the pieces are collected and written on success."""

    def __init__(self, tmp: Path, time_offset: float, meta: dict[str, Any]) -> None:
        self._tmp, self._time_offset, self._meta = tmp, time_offset, meta
        self._pieces: list[Estimates] = []

    def write(self, piece: Estimates) -> None:
        # own copies of the columns: a piece's views would keep its estimator arrays alive
        self._pieces.append(Estimates(columns={k: np.array(v) for k, v in piece.columns.items()},
                                      metadata=piece.metadata))

    def finish(self) -> None:
        pieces, self._pieces = self._pieces, []
        _write_mf4(Estimates.concatenate(pieces), self._tmp, self._time_offset, self._meta)

    def abort(self) -> None:
        self._pieces = []


def read_estimates_mf4(path: str | Path) -> Estimates:
    """Read back an MF4 file written by :func:`write_estimates_mf4` (or ``estimate``).

    Every channel of the file on the master time channel (``t``), with the metadata of the
    file comment (empty when it is not sideslip's JSON).
    """
    from sideslip.io.mdf import open_mdf

    path = Path(path)
    with open_mdf(path) as mdf:
        cols: dict[str, np.ndarray] = {}
        for index, group in enumerate(mdf.groups):
            master = mdf.masters_db.get(index)
            for number, channel in enumerate(group.channels):
                if number == master or channel.name in cols:
                    continue
                sig = mdf.get(channel.name, group=index, index=number)
                if "t" not in cols:
                    cols["t"] = np.asarray(sig.timestamps, dtype=float)
                if len(sig.samples) != len(cols["t"]):
                    raise SideslipError(f"{path}: channel '{channel.name}' has "
                                        f"{len(sig.samples)} samples, 't' has {len(cols['t'])}")
                cols[channel.name] = np.asarray(sig.samples, dtype=float)
        comment = str(mdf.header.comment or "")
    return _estimates(cols, _mf4_metadata(comment), path)


def _mf4_metadata(comment: str) -> dict[str, Any]:
    """The JSON of the MF4 file comment (the ``<TX>`` of ``<HDcomment>``), {} when it is none."""
    text = comment.strip()
    if text.startswith("<"):
        try:
            text = (ET.fromstring(text).findtext("TX") or "").strip()
        except ET.ParseError:
            return {}
    try:
        meta = json.loads(text)
    except ValueError:
        return {}
    return dict(meta) if isinstance(meta, dict) else {}
