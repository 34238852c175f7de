"""CSV and Parquet with the canonical channel names, for recordings and estimates.

CSV files are plain tables: one header row of channel names, one row per sample, SI units.
Parquet files carry the same table plus the units and metadata as JSON in the schema metadata
(key ``sideslip``), so a simulated run keeps its vehicle, maneuver and seed.

An estimates CSV keeps its metadata (method, vehicle and its parameters, source, the
estimator's settings) in a sidecar beside it, ``<name>.csv.json`` (:func:`sidecar_path`), not
in comment lines inside it: a header on the first line is what every tool expects. PlotJuggler
takes the first line as the header (a "skip lines" option only arrived in 2026, PlotJuggler
pull request #1338), Excel would show a comment as a row of cut-up JSON, and ``pd.read_csv``
would need ``comment="#"``. The sidecar names its CSV and the number of rows, so a CSV replaced
by another one with a different length is caught on reading instead of getting the old
metadata. A CSV without a sidecar reads with empty metadata.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError, first_line
from sideslip.estimates import ESTIMATE_COLUMNS, Estimates
from sideslip.io.atomic import write_atomic
from sideslip.io.dialect import PLAIN, Dialect, decimal_comma, sniff
from sideslip.recording import CHANNEL_UNITS, Recording

if TYPE_CHECKING:
    import pandas as pd

#: Key of sideslip's JSON (units, metadata) in a Parquet file's schema metadata.
META_KEY = b"sideslip"
_SUFFIXES = (".csv", ".parquet", ".pq")


def table_kind(path: Path) -> str:
    """``"csv"`` or ``"parquet"`` by the suffix of ``path``.

    Raises
    ------
    SideslipError
        Any other suffix (the message lists the ones read).
    """
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return "csv"
    if suffix in (".parquet", ".pq"):
        return "parquet"
    raise SideslipError(f"{path}: unsupported file type '{suffix or '(none)'}' "
                        f"(use {', '.join(_SUFFIXES)})")


def _check_file(path: Path) -> str:
    kind = table_kind(path)
    if not path.is_file():
        raise SideslipError(f"{path}: file not found")
    if path.stat().st_size == 0:
        raise SideslipError(f"{path}: file is empty")
    return kind


def read_columns(path: str | Path, separator: str | None = None, decimal: str | None = None
                 ) -> tuple[dict[str, NDArray[np.float64]], dict[str, Any]]:
    """The columns of a CSV or Parquet file as float64 arrays (owned, writeable), and the
    Parquet metadata (with ``notes``: the CSV dialect when it is not the plain one).

    A CSV's separator and decimal mark are sniffed (:func:`sideslip.io.dialect.sniff`) unless
    ``separator`` / ``decimal`` say them.

    The fast path reads with pyarrow (multi-threaded CSV parser; Parquet column by column, no
    pandas); any table it cannot take as plainly numeric (non-numeric cells, duplicated or
    empty column names, no rows, '#' comments other than leading comment lines, pandas index
    columns ...) goes through the pandas reader (:func:`read_frame_pandas`), which owns the
    one-line error messages.

    Raises
    ------
    SideslipError
        Missing, empty or unreadable file, a type other than CSV or Parquet, a CSV dialect that
        cannot be sniffed, non-numeric cells, repeated column names, no rows: one line naming
        the file (and the column).
    """
    path = Path(path)
    kind = _check_file(path)
    dialect = PLAIN
    table: Any = None
    extra: dict[str, Any] = {}
    if kind == "csv":
        dialect = sniff(path, separator, decimal)
        cols = arrow_csv_columns(path, dialect)
    else:
        cols, table, extra = _parquet_columns(path)
    if dialect.note:
        extra = {**extra, "notes": [dialect.note]}
    if cols is None:
        frame = _frame_checks(_pandas_frame(path, kind, table, dialect), path)
        del table
        cols = {str(c): np.array(frame[c].to_numpy(dtype=float), dtype=np.float64)
                for c in frame.columns}
        del frame
    _release_arrow_memory()
    return cols, extra


def read_frame(path: str | Path, separator: str | None = None, decimal: str | None = None
               ) -> tuple[pd.DataFrame, dict[str, Any]]:
    """:func:`read_columns` as a numeric DataFrame (for the channel-map reader), and the
    metadata."""
    import pandas as pd

    cols, extra = read_columns(path, separator, decimal)
    return pd.DataFrame(cols, copy=False), extra


def _release_arrow_memory() -> None:
    """Give Arrow's freed buffers back to the system (its pool keeps them otherwise)."""
    import sys

    pa = sys.modules.get("pyarrow")
    if pa is not None:
        pa.default_memory_pool().release_unused()


#: What pandas reads as a missing value (its default ``na_values``), for the Arrow CSV reader.
_NULL_VALUES = ["", "#N/A", "#N/A N/A", "#NA", "-1.#IND", "-1.#QNAN", "-NaN", "-nan", "1.#IND",
                "1.#QNAN", "<NA>", "N/A", "NA", "NULL", "NaN", "None", "n/a", "nan", "null"]


def _arrow_csv(path: Path, dialect: Dialect) -> Any:
    """The CSV as an Arrow table of float64 columns, or None where pandas must decide."""
    import pyarrow as pa
    import pyarrow.csv as pcsv

    head = _csv_head(path, dialect.separator)
    if head is None:
        return None
    start, names = head
    # Arrow's own memory map, not a Python buffer: the parser's threads may drop their
    # references after read_csv returns, which made releasing a Python mmap export fail
    with pa.memory_map(str(path), "r") as source:
        data = source.read_buffer()
        try:
            table = pcsv.read_csv(
                pa.BufferReader(data.slice(start)),
                parse_options=pcsv.ParseOptions(delimiter=dialect.separator),
                convert_options=pcsv.ConvertOptions(
                    column_types={n: pa.float64() for n in names}, null_values=_NULL_VALUES,
                    strings_can_be_null=True, decimal_point=dialect.decimal))
        except (pa.ArrowException, ValueError, TypeError):
            table = None
        del data
    if table is None or table.column_names != names:
        return None
    return table


def _csv_head(path: Path, separator: str = ",") -> tuple[int, list[str]] | None:
    """Byte offset of the header row (after a BOM and leading comment/blank lines) and the
    column names, or None where pandas must decide (comments further down, bad names)."""
    import csv
    import io
    import mmap

    with open(path, "rb") as stream, mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        start = 3 if mm[:3] == b"\xef\xbb\xbf" else 0
        while start < len(mm) and mm[start:start + 1] in (b"#", b"\n", b"\r"):
            nl = mm.find(b"\n", start)  # a leading comment or blank line
            start = len(mm) if nl < 0 else nl + 1
        if mm.find(b"#", start) >= 0:
            return None  # comments further down: pandas' comment="#" semantics
        nl = mm.find(b"\n", start)
        head = mm[start:len(mm) if nl < 0 else nl]
    try:
        names = next(csv.reader(io.StringIO(head.decode("utf-8")), delimiter=separator), [])
    except (UnicodeDecodeError, csv.Error):
        return None
    stripped = [n.strip() for n in names]
    if not names or "" in stripped or len(set(stripped)) != len(stripped) \
            or len(set(names)) != len(names):
        return None
    return start, names


def arrow_csv_columns(path: Path, dialect: Dialect) -> dict[str, NDArray[np.float64]] | None:
    """The columns of a plainly numeric CSV read by Arrow's parser, or None for a table that
    the pandas reader must take (see :func:`read_columns`).

    Parameters
    ----------
    path : Path
        The CSV file.
    dialect : Dialect
        Its separator and decimal mark (:func:`sideslip.io.dialect.sniff`).

    Returns
    -------
    dict of str to ndarray, or None
        Float64 columns (owned, writeable) by header name; None where pandas decides.
    """
    holder = [_arrow_csv(path, dialect)]
    if holder[0] is None or not _plain_numeric(holder[0].schema, holder[0].num_rows):
        return None
    return _consume(holder)


def _parquet_columns(path: Path) -> tuple[dict[str, NDArray[np.float64]] | None, Any,
                                          dict[str, Any]]:
    """(columns, None, metadata) read column by column (the decoding transient is one column,
    not the table), or (None, table, metadata) for the pandas reader."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:  # ParquetFile, not read_table: the dataset layer would import pandas (~0.3 s, 50 MB)
        with pq.ParquetFile(path, memory_map=True) as pfile:
            schema = pfile.schema_arrow
            raw = (schema.metadata or {}).get(META_KEY)
            extra = json.loads(raw) if raw else {}
            if not _plain_numeric(schema, pfile.metadata.num_rows):
                return None, pfile.read(), extra
            cols: dict[str, NDArray[np.float64]] = {}
            for name in schema.names:
                holder = [pfile.read(columns=[name])]
                cols[name.strip()] = _consume(holder)[name.strip()]
            return cols, None, extra
    except (pa.ArrowInvalid, OSError) as exc:
        raise SideslipError(f"{path}: not a readable Parquet file ({first_line(exc)})") \
            from None


def _plain_numeric(schema: Any, num_rows: int) -> bool:
    """True for a table the Arrow path takes as is: rows, unique non-empty names, integer,
    float or null columns only, no pandas index columns or renamed columns."""
    import pyarrow as pa

    if num_rows == 0:
        return False
    stripped = [str(n).strip() for n in schema.names]
    if "" in stripped or len(set(stripped)) != len(stripped):
        return False
    for field in schema:
        t = field.type
        if not (pa.types.is_integer(t) or pa.types.is_floating(t) or pa.types.is_null(t)):
            return False
    pandas_meta = (schema.metadata or {}).get(b"pandas")
    if pandas_meta:  # a file pandas wrote: its index columns and renamed columns are pandas'
        try:
            info = json.loads(pandas_meta)
            if any(not isinstance(i, dict) for i in info.get("index_columns", [])):
                return False
            if any(str(c.get("name")) != c.get("field_name") for c in info.get("columns", [])):
                return False
        except (ValueError, AttributeError, TypeError):
            return False
    return True


def _consume(holder: list[Any]) -> dict[str, NDArray[np.float64]]:
    """Float64 numpy columns (owned by numpy) of the Arrow table in ``holder``; the table is
    taken out of ``holder`` and each Arrow column freed once converted."""
    import pyarrow as pa

    table = holder.pop()
    cols: dict[str, NDArray[np.float64]] = {}
    for name in [str(n).strip() for n in table.column_names]:
        col = table.column(0)
        if col.type != pa.float64():
            col = col.cast(pa.float64(), safe=False)
        out = np.empty(len(col), dtype=np.float64)
        pos = 0
        for chunk in col.chunks:
            _fill_from_arrow(out[pos:pos + len(chunk)], chunk)
            pos += len(chunk)
        cols[name] = out
        del col
        table = table.remove_column(0)
    return cols


def _fill_from_arrow(out: NDArray[np.float64], chunk: Any) -> None:
    """Copy a float64 Arrow array into ``out``, nulls as NaN, from its buffers (pyarrow's own
    ``to_numpy``/``pa.array`` go through its pandas shim and import pandas: ~0.3 s, 50 MB)."""
    n, offset = len(chunk), chunk.offset
    if n == 0:
        return
    validity, data = chunk.buffers()[:2]
    if data is None:  # all null
        out[:] = np.nan
        return
    out[:] = np.frombuffer(data, dtype=np.float64, count=offset + n)[offset:]
    if chunk.null_count:
        bits = np.unpackbits(np.frombuffer(validity, dtype=np.uint8), count=offset + n,
                             bitorder="little")[offset:]
        out[bits == 0] = np.nan


def _pandas_frame(path: Path, kind: str, table: Any, dialect: Dialect = PLAIN) -> pd.DataFrame:
    """The pandas reader: the CSV read by pandas, or the Arrow table converted."""
    import pandas as pd

    if kind == "csv":
        try:
            # pandas < 3: its default float parser is 1 ulp off on some values (2.0),
            # "round_trip" is correctly rounded, as Arrow's fast path and pandas 3's default
            exact = {"float_precision": "round_trip"} if int(pd.__version__.split(".")[0]) < 3 \
                else {}
            return pd.read_csv(path, comment="#", skipinitialspace=True,
                               sep=dialect.separator, decimal=dialect.decimal, **exact)
        except UnicodeDecodeError:
            raise SideslipError(f"{path}: not a text CSV file (binary content)") from None
        except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError) as exc:
            raise SideslipError(f"{path}: cannot parse CSV ({first_line(exc)})") from None
    frame = table.to_pandas()
    frame.attrs = {}  # pyarrow may fill attrs with its own metadata
    return frame


def read_table_unchecked(path: str | Path, dialect: Dialect | None = None
                         ) -> tuple[pd.DataFrame, dict[str, Any]]:
    """A CSV or Parquet file as pandas reads it, before the checks of the numeric readers
    (any column types, repeated names and no rows allowed), and a Parquet file's sideslip
    metadata (``{}`` for a CSV).

    Parameters
    ----------
    path : str or Path
        The file.
    dialect : Dialect, optional
        The CSV's separator and decimal mark; sniffed when not given.

    Raises
    ------
    SideslipError
        Missing, empty or unreadable file, or a type other than CSV or Parquet (one line).
    """
    path = Path(path)
    kind = _check_file(path)
    if kind == "csv":
        return _pandas_frame(path, kind, None, sniff(path) if dialect is None else dialect), {}
    import pyarrow.parquet as pq

    try:
        with pq.ParquetFile(path) as pfile:
            table = pfile.read()
    except Exception as exc:  # pyarrow raises ArrowInvalid, OSError ...
        raise SideslipError(f"{path}: not a readable Parquet file ({first_line(exc)})") \
            from None
    raw = (table.schema.metadata or {}).get(META_KEY)
    return _pandas_frame(path, kind, table), json.loads(raw) if raw else {}


def read_frame_pandas(path: str | Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    """:func:`read_columns` through pandas alone, as a DataFrame: the reference the Arrow
    fast path agrees with, value for value and error message for error message."""
    path = Path(path)
    frame, extra = read_table_unchecked(path)
    return _frame_checks(frame, path), extra


def _frame_checks(frame: pd.DataFrame, path: Path) -> pd.DataFrame:
    import pandas as pd

    frame.columns = [str(c).strip() for c in frame.columns]
    seen: set[str] = set()
    for col in frame.columns:
        if col in seen:
            raise SideslipError(f"{path}: column '{col}' appears more than once")
        seen.add(col)
    if frame.shape[0] == 0:
        raise SideslipError(f"{path}: header only, no samples")
    for col in frame.columns:
        if not pd.api.types.is_numeric_dtype(frame[col].dtype) or pd.api.types.is_bool_dtype(
                frame[col].dtype):
            bad = pd.to_numeric(frame[col], errors="coerce").isna() & frame[col].notna()
            if bad.any():
                k = int(np.argmax(bad.to_numpy()))
                value = frame[col].iloc[k]
                hint = (" (a decimal comma: set [input] decimal = \",\" in a channel map)"
                        if isinstance(value, str) and decimal_comma(value) else "")
                raise SideslipError(f"{path}: channel '{col}' has a non-numeric value "
                                    f"{value!r} at row {k + 1}{hint}")
            frame[col] = pd.to_numeric(frame[col], errors="coerce")
    return frame


def read_recording(path: str | Path) -> Recording:
    """Read a recording in canonical channels from CSV or Parquet.

    Columns whose names are not canonical (:data:`sideslip.recording.CHANNEL_UNITS`) are kept
    with the unit recorded in the Parquet metadata, or ``"unknown"`` for CSV. A CSV with ';'
    between the fields or decimal commas (a European Excel export) is sniffed
    (:mod:`sideslip.io.dialect`) and said so in ``metadata["notes"]``.

    Dirty tables are repaired and flagged, never silently (:func:`sideslip.io.validate.
    repair_table`): identical duplicate rows dropped, NaN/inf runs filled and flagged through
    ``gap`` / ``avail_*``. Each repair is emitted as a
    :class:`~sideslip.io.validate.RepairWarning` and kept in ``metadata["warnings"]``. The
    time stamps are the file's own, irregular or not (:mod:`sideslip.timebase`).

    Raises
    ------
    SideslipError
        Missing or empty file, wrong type, no ``t`` column, non-numeric cells, non-finite time,
        time going backwards, a repeated time with different values, a channel without a finite
        value: one line naming the file and the channel.
    """
    from sideslip.io.plausibility import warn_all
    from sideslip.io.validate import RepairWarning, repair_table

    cols, extra = read_columns(path)
    if "t" not in cols:
        raise SideslipError(f"{path}: missing channel 't' (columns: "
                            f"{', '.join(cols) or 'none'})")
    units = dict(extra.get("units", {}))
    for col in cols:
        if col != "t" and col not in CHANNEL_UNITS:
            units.setdefault(col, "unknown")
    units = {k: v for k, v in units.items() if k in cols and k not in CHANNEL_UNITS}
    t, channels, found = repair_table(cols.pop("t"), cols, str(path))
    del cols
    warn_all(found, str(path), RepairWarning)
    metadata = {**extra.get("metadata", {}), "warnings": found}
    if extra.get("notes"):  # the CSV dialect, when sniffed
        metadata["notes"] = [*metadata.get("notes", []), *extra["notes"]]
    # The arrays are this reader's own: read-only, the Recording takes them without a copy.
    t = _frozen(t)
    channels = {k: _frozen(v) for k, v in channels.items()}
    return Recording(t=t, channels=channels, units=units, metadata=metadata, source=str(path))


def _frozen(values: NDArray[np.float64]) -> NDArray[np.float64]:
    col = np.asarray(values, dtype=np.float64)
    if col.base is not None or not col.flags.c_contiguous:
        col = col.copy()
    col.setflags(write=False)
    return col


def write_recording(recording: Recording, path: str | Path) -> None:
    """Write a recording to CSV or Parquet (by extension), atomically."""
    path = Path(path)
    kind = table_kind(path)
    columns = {"t": recording.t, **recording.channels}
    meta = {"units": dict(recording.units), "metadata": jsonable(recording.metadata)}
    write_atomic(path, lambda tmp: _write_columns(columns, tmp, kind, meta))


def read_estimates_table(path: str | Path) -> Estimates:
    """Read an estimates CSV or Parquet file written by :func:`write_estimates`, with its
    metadata (Parquet schema metadata, or the CSV's sidecar :func:`sidecar_path` when there is
    one). :func:`sideslip.io.read_estimates` reads every estimates format.

    Raises
    ------
    SideslipError
        Not an estimates table (a column missing), or a sidecar that is not this CSV's.
    """
    path = Path(path)
    cols, extra = read_columns(path)
    missing = [c for c in ESTIMATE_COLUMNS if c not in cols]
    if missing:
        raise SideslipError(f"{path}: not an estimates file, missing column '{missing[0]}'")
    if table_kind(path) == "csv":
        extra = read_sidecar(path, len(cols["t"]))
    return Estimates(columns=cols, metadata=dict(extra.get("metadata", {})))


def write_estimates(estimates: Estimates, path: str | Path) -> None:
    """Write estimates to CSV or Parquet (by extension), atomically; one row per sample.

    ``valid`` is written as an integer (0/1), every other column as float64; NaN as an empty
    CSV cell (a Parquet null). CSV floats carry the shortest text that reads back to the same
    float64 (up to 17 significant digits). The metadata goes into the Parquet schema, or into
    the CSV's sidecar (module docstring). :class:`sideslip.io.writers.EstimatesWriter` writes
    the same file piece by piece.
    """
    path = Path(path)
    kind = table_kind(path)
    meta = estimates_table_meta(estimates)

    def write(tmp: Path) -> None:
        _write_columns(estimates_table_columns(estimates), tmp, kind, meta)
        if kind == "csv":  # the sidecar first: the CSV's rename is the last step
            write_sidecar(path, meta, len(estimates))

    write_atomic(path, write)


def sidecar_path(path: str | Path) -> Path:
    """The metadata sidecar of an estimates CSV: ``est.csv`` -> ``est.csv.json``."""
    path = Path(path)
    return path.with_name(path.name + ".json")


#: What a sidecar says it is (its key ``sideslip``).
_SIDECAR_KIND = "estimates metadata"


def write_sidecar(path: Path, meta: Mapping[str, Any], rows: int) -> None:
    """Write the sidecar of the estimates CSV ``path`` (``rows`` samples), atomically."""
    text = json.dumps({"sideslip": _SIDECAR_KIND, "file": path.name, "rows": int(rows), **meta},
                      indent=1)

    def write(tmp: Path) -> None:
        tmp.write_text(text + "\n", encoding="utf-8")

    write_atomic(sidecar_path(path), write)


def read_sidecar(path: Path, rows: int) -> dict[str, Any]:
    """The sidecar of the estimates CSV ``path`` as written (``{"metadata": ...}``), ``{}``
    when there is none.

    Raises
    ------
    SideslipError
        A sidecar that is not JSON, not a sideslip sidecar, or for another number of rows.
    """
    side = sidecar_path(path)
    if not side.is_file():
        return {}
    try:
        data = json.loads(side.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise SideslipError(f"{side}: not a readable metadata sidecar ({first_line(exc)}); "
                            f"delete it to read {path.name} without metadata") from None
    if not isinstance(data, dict) or data.get("sideslip") != _SIDECAR_KIND \
            or not isinstance(data.get("metadata", {}), dict):
        raise SideslipError(f"{side}: not a sideslip metadata sidecar; delete or rename it to "
                            f"read {path.name} without metadata")
    if data.get("rows") != rows:
        raise SideslipError(f"{side}: describes {data.get('rows')} rows, {path.name} has {rows}: "
                            f"the sidecar is not this file's (delete it, or write the "
                            "estimates again)")
    return data


def estimates_table_columns(estimates: Estimates) -> dict[str, NDArray[Any]]:
    """The columns as a CSV/Parquet table holds them: ``valid`` as int8, the rest float64."""
    columns: dict[str, Any] = dict(estimates.columns)
    columns["valid"] = columns["valid"].astype(np.int8)
    return columns


def estimates_table_meta(estimates: Estimates) -> dict[str, Any]:
    """What the Parquet schema metadata (key ``sideslip``) of an estimates file holds."""
    return {"metadata": jsonable(estimates.metadata)}


def _arrow_table(columns: Mapping[str, NDArray[Any]]) -> Any:
    """An Arrow table on the numpy buffers (no copy); NaN as null, as pandas writes it.

    Built from the buffers: ``pa.array``/``pa.table`` on numpy would import pandas."""
    import pyarrow as pa

    arrays = []
    for col in columns.values():
        col = np.ascontiguousarray(col)
        validity, nulls = None, 0
        if col.dtype.kind == "f":
            nan = np.isnan(col)
            nulls = int(np.count_nonzero(nan))
            if nulls:
                validity = pa.py_buffer(np.packbits(~nan, bitorder="little"))
            del nan
        arrays.append(pa.Array.from_buffers(pa.from_numpy_dtype(col.dtype), col.size,
                                            [validity, pa.py_buffer(col)], null_count=nulls))
    return pa.Table.from_arrays(arrays, names=list(columns))


#: Rows per Parquet row group / CSV write: the strided estimate columns are copied to
#: contiguous memory one chunk at a time, not all at once (~50 MB at one hour of 100 Hz).
_CHUNK_ROWS = 131_072


def _write_columns(columns: Mapping[str, NDArray[Any]], tmp: Path, kind: str,
                   meta: dict[str, Any]) -> None:
    sink = TableSink(tmp, kind, meta)
    try:
        sink.write(columns)
    finally:
        sink.close()


class TableSink:
    """One CSV or Parquet table written piece by piece to ``tmp`` (not atomic by itself).

    The columns of the first piece fix the header (CSV) or the schema (Parquet, with ``meta``
    as JSON under the key ``sideslip``); each piece is written in chunks of at most
    :data:`_CHUNK_ROWS` rows (one Parquet row group each), so a piece's strided columns are
    copied to contiguous memory one chunk at a time. The file is the same whatever the pieces:
    CSV text is per value, Parquet content per column (only the row-group boundaries move).

    Parameters
    ----------
    tmp : Path
        File to write (truncated).
    kind : {"csv", "parquet"}
    meta : dict
        JSON-able; Parquet only.
    """

    def __init__(self, tmp: Path, kind: str, meta: dict[str, Any]) -> None:
        self._tmp, self._kind = tmp, kind
        self._meta = {META_KEY: json.dumps(meta).encode()}
        self._names: list[str] | None = None
        self._writer: Any = None

    def write(self, columns: Mapping[str, NDArray[Any]]) -> None:
        """Append rows: ``columns`` of equal length, the same names as the first piece's."""
        names = list(columns)
        if self._names is None:
            self._open(names)
        elif names != self._names:
            raise SideslipError(f"{self._tmp}: a piece with columns other than the first's")
        n = len(next(iter(columns.values()))) if columns else 0
        # an empty first piece still writes the Parquet schema; later empty pieces nothing
        starts = range(0, n, _CHUNK_ROWS) if n else [0] if self._writer is None else []
        for a in starts:
            table = _arrow_table({k: v[a:a + _CHUNK_ROWS] for k, v in columns.items()})
            self._write_table(table)
            del table

    def close(self) -> None:
        """Finish the file (Parquet footer); a sink nothing was written to leaves it empty.

        Arrow's freed buffers go back to the system here, once: the pieces before reuse each
        other's (releasing after each piece trims the whole heap, glibc's ``malloc_trim``
        under the system pool, so the next piece faults its pages in again: 105 k against
        67 k minor faults for an hour of 100 Hz, the same peak RSS; docs/performance.md).
        """
        writer, self._writer = self._writer, None
        try:
            if writer is not None:
                writer.close()
        finally:
            _release_arrow_memory()

    def _open(self, names: list[str]) -> None:
        import csv
        import io

        import pyarrow as pa

        self._names = names
        if self._kind == "csv":
            header = io.StringIO()  # quoted only where needed, as pandas does
            csv.writer(header, lineterminator="\n").writerow(names)
            self._writer = pa.OSFile(str(self._tmp), "wb")
            self._writer.write(header.getvalue().encode())

    def _write_table(self, table: Any) -> None:
        if self._kind == "csv":
            import pyarrow.csv as pcsv

            # Arrow's CSV writer: shortest float text that reads back to the same float64
            pcsv.write_csv(table, self._writer, pcsv.WriteOptions(include_header=False))
            return
        import pyarrow.parquet as pq

        table = table.replace_schema_metadata(self._meta)
        if self._writer is None:
            self._writer = pq.ParquetWriter(self._tmp, table.schema, use_dictionary=False)
        self._writer.write_table(table)


def jsonable(value: Any) -> Any:
    """``value`` as plain JSON types: numpy scalars and arrays, tuples, sets and mappings
    converted, anything else as its ``str``."""
    return json.loads(json.dumps(value, default=_default))


def _default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Mapping):
        return dict(obj)
    if isinstance(obj, (tuple, set, frozenset)):
        return list(obj)
    return str(obj)
