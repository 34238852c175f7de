"""Raw CAN bus logs decoded with the car's DBC: Vector BLF and ASC, candump ``.log``, PEAK TRC,
and MF4 bus logs, through python-can's readers and cantools' DBC parser.

A log is a CAN log when its map names a DBC (``[input] dbc = "car.dbc"``, one file or a list,
relative to the map). A channel's ``source`` is ``"MESSAGE.SIGNAL"``, the message by its name in
the DBC or by its frame id (``"0x1A0.SIGNAL"`` or decimal); ``channel = 1`` in the channel's
entry takes it from that bus only (python-can's channel of the frame: 1-based for Vector logs,
``can0`` for candump), otherwise from any bus. The DBC's own factor and offset are applied, then
the map's ``unit`` (the DBC's unit when the map gives none) and ``scale``, as for every format.

Decoding is vectorised: the frames come from the reader in chunks whose time stamps, ids,
payloads and flags are read into numpy arrays (a few hundred frames at a time), each needed
message's frames are picked out of a chunk by array masks (per frame, only python-can's own
work and the list comprehensions that read its attributes), and each signal is cut out of all
its frames at once with the DBC's bit layout (start bit, length, Intel or Motorola byte order,
sign, IEEE float), scaled, and, for a multiplexed signal, kept only in the frames whose
multiplexer selects it. cantools' own per-frame decoder is the tests' oracle. Error frames,
frames of ids the DBC does not know, remote frames and frames too short for their message are
counted and reported in the recording's notes, never fatal.
"""

from __future__ import annotations

import io
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from itertools import islice
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError, first_line
from sideslip.io.channel_map import ChannelMap, ChannelSpec
from sideslip.io.progress import Bar
from sideslip.io.resample import Signal

#: Suffixes of the CAN logs python-can reads; ``.mf4`` is a bus log only when the map names a
#: DBC (else it is read as decoded MDF signals).
CAN_SUFFIXES = (".blf", ".asc", ".log", ".trc")
#: python-can's reader of each suffix, and whether it reads text.
_READERS = {".blf": ("BLFReader", False), ".asc": ("ASCReader", True),
            ".log": ("CanutilsLogReader", True), ".trc": ("TRCReader", True),
            ".mf4": ("MF4Reader", False)}
_LIST_MAX = 40


def import_can() -> tuple[Any, Any]:
    """The ``can`` (python-can) and ``cantools`` modules (the ``can`` extra).

    Raises
    ------
    SideslipError
        Either is not installed (the message says how to install them).
    """
    try:
        import can
        import cantools
    except ImportError:  # pragma: no cover - depends on the environment
        raise SideslipError("reading CAN logs needs python-can and cantools "
                            "(pip install 'sideslip[can]')") from None
    return can, cantools


def load_dbc(paths: Iterable[Path], where: str) -> Any:
    """One cantools database of every DBC in ``paths`` (one-line errors)."""
    _, cantools = import_can()
    db = cantools.database.can.Database()
    for path in paths:
        if not path.is_file():
            raise SideslipError(f"{where}: [input] dbc '{path}': file not found")
        try:
            db.add_dbc_file(str(path))
        except Exception as exc:  # cantools raises its ParseError and others
            raise SideslipError(f"{where}: [input] dbc '{path}': not a readable DBC file "
                                f"({first_line(exc)})") from None
    return db


def describe_dbc(db: Any) -> str:
    """``messages: NAME (0x1A0): SIG, SIG; ...`` (the first few) for messages."""
    shown = [f"{m.name} ({m.frame_id:#x}): {', '.join(s.name for s in m.signals)}"
             for m in db.messages[:_LIST_MAX]]
    more = f"; ... ({len(db.messages)} in all)" if len(db.messages) > _LIST_MAX else ""
    return "DBC messages: " + ("; ".join(shown) or "none") + more


def dbc_signal(db: Any, source: str, label: str) -> tuple[Any, Any]:
    """(cantools Message, Signal) of a ``MESSAGE.SIGNAL`` source."""
    name, dot, signal = source.rpartition(".")
    if not dot or not name or not signal:
        raise SideslipError(f"{label}: a CAN source is 'MESSAGE.SIGNAL' (the message by name "
                            f"or frame id); {describe_dbc(db)}")
    try:
        msg = db.get_message_by_name(name)
    except KeyError:
        try:
            msg = db.get_message_by_frame_id(int(name, 0))
        except (KeyError, ValueError):
            raise SideslipError(f"{label}: no message '{name}' in the DBC; "
                                f"{describe_dbc(db)}") from None
    try:
        return msg, msg.get_signal_by_name(signal)
    except KeyError:
        raise SideslipError(f"{label}: message {msg.name} has no signal '{signal}' (it has "
                            f"{', '.join(s.name for s in msg.signals)})") from None


#: Frames filed at a time: the masks and the payload matrix run on numpy arrays this long.
_CHUNK = 16_384
#: Frames (python-can Messages) held at a time while their attributes are read. Few, so that
#: they die young: thousands alive at once reach the GC's oldest generation and make it sweep
#: the whole heap again and again (measured on the bench's BLF hour, 16 384 at a time: the
#: reader's CPU time +50 %).
_PIECE = 512


class _Columns:
    """Frames' attributes as Python lists (floats, ints, bytes: nothing the GC tracks), filled
    a few frames at a time; one comprehension per attribute, whose attribute load CPython
    specialises (several times faster than attrgetter tuples transposed with zip)."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.ids: list[int] = []
        self.data: list[bytes | bytearray] = []
        self.error: list[bool] = []
        self.remote: list[bool] = []
        self.channel: list[Any] = []

    def add(self, frames: list[Any]) -> None:
        """Append the attributes of ``frames``."""
        self.t += [f.timestamp for f in frames]
        self.ids += [f.arbitration_id for f in frames]
        self.data += [f.data for f in frames]
        self.error += [f.is_error_frame for f in frames]
        self.remote += [f.is_remote_frame for f in frames]
        self.channel += [f.channel for f in frames]


class _Chunk:
    """A run of consecutive frames as arrays: times [s], ids, payloads, fault flags, buses."""

    def __init__(self, columns: _Columns) -> None:
        self.size = len(columns.t)
        self.t = np.array(columns.t, dtype=float)
        self.ids = np.array(columns.ids, dtype=np.int64)
        self.data = columns.data
        self.lengths = np.array([len(d) for d in self.data], dtype=np.int64)
        self.error = np.array(columns.error, dtype=bool)
        self.remote = np.array(columns.remote, dtype=bool) & ~self.error
        self.channel = columns.channel
        #: Data frames: neither error nor remote frames.
        self.carries = ~(self.error | self.remote)
        self._buffer: NDArray[np.uint8] | None = None
        self._starts = np.zeros(0, dtype=np.int64)
        self._buses: tuple[NDArray[np.int64], list[Any]] | None = None

    def tally(self, counts: dict[str, int]) -> None:
        """Add the chunk's frames, error frames and remote frames to ``counts``."""
        counts["frames"] += self.size
        counts["error"] += int(np.count_nonzero(self.error))
        counts["remote"] += int(np.count_nonzero(self.remote))

    def on_bus(self, bus: Any) -> NDArray[np.bool_]:
        """The frames on ``bus`` (a map's bus, compared as :func:`bus_key` says)."""
        code, buses = self._bus_codes()
        return np.isin(code, [i for i, b in enumerate(buses) if b == bus])

    def buses(self) -> list[Any]:
        """The distinct buses of the chunk's frames (as :func:`bus_key` gives them)."""
        return list(dict.fromkeys(self._bus_codes()[1]))

    def _bus_codes(self) -> tuple[NDArray[np.int64], list[Any]]:
        """Each frame's index into the chunk's distinct channel values, and those values'
        buses: a chunk holds a few buses, so :func:`bus_key` runs a few times, not per frame."""
        if self._buses is None:
            index = {raw: i for i, raw in enumerate(dict.fromkeys(self.channel))}
            self._buses = (np.array([index[raw] for raw in self.channel], dtype=np.int64),
                           [bus_key(raw) for raw in index])
        return self._buses

    def payloads(self, rows: NDArray[np.intp], length: int
                 ) -> NDArray[np.uint8] | list[bytes]:
        """The payloads of ``rows``: an (n, 8) zero-padded matrix for classic CAN messages
        (``length`` <= 8, the bytes past 8 dropped), the bytes themselves for CAN FD."""
        if length > 8:
            return [bytes(self.data[i]) for i in rows.tolist()]
        if self._buffer is None:
            self._buffer = np.frombuffer(b"".join(self.data) + bytes(8), dtype=np.uint8)
            self._starts = np.cumsum(self.lengths) - self.lengths
        at = self._starts[rows][:, None] + np.arange(8)  # inside the buffer: it has 8 to spare
        inside = np.arange(8) < self.lengths[rows][:, None]
        return np.where(inside, self._buffer[at], np.uint8(0))


@dataclass
class _Frames:
    """The frames of one message (on one bus or all) gathered while the log is read; with
    ``length`` None their times only."""

    length: int | None
    times: list[NDArray[np.float64]] = field(default_factory=list)
    data: list[NDArray[np.uint8] | list[bytes]] = field(default_factory=list)
    short: int = 0

    def add(self, chunk: _Chunk, rows: NDArray[np.intp]) -> None:
        """File the frames ``rows`` of ``chunk``, counting those too short for the message."""
        if self.length is not None:
            whole = chunk.lengths[rows] >= self.length
            self.short += int(rows.size - np.count_nonzero(whole))
            rows = rows[whole]
            self.data.append(chunk.payloads(rows, self.length))
        self.times.append(chunk.t[rows])

    def t(self) -> NDArray[np.float64]:
        """[s] every frame's time stamp."""
        return np.concatenate(self.times) if self.times else np.zeros(0)

    def payloads(self) -> NDArray[np.uint8] | list[bytes]:
        """Every frame's payload, as :meth:`_Chunk.payloads` gives them."""
        if self.length is not None and self.length > 8:
            return [p for part in self.data for p in part]
        return (np.concatenate(self.data) if self.data  # type: ignore[arg-type]
                else np.zeros((0, 8), dtype=np.uint8))


def signal_values(sig: Any, data: NDArray[np.uint8]) -> NDArray[np.float64]:
    """The physical values of one DBC signal in every frame.

    Parameters
    ----------
    sig : cantools Signal
        Its layout: ``start`` (DBC start bit: the LSB for Intel, the MSB in the DBC's sawtooth
        numbering for Motorola), ``length``, ``byte_order``, ``is_signed``, ``is_float``,
        ``scale`` and ``offset``.
    data : ndarray of uint8, shape (n, 8)
        The frames' payloads, zero-padded to 8 bytes.

    Returns
    -------
    ndarray
        raw * scale + offset, one per frame.
    """
    length = int(sig.length)
    if sig.byte_order == "little_endian":
        word = data.view("<u8")[:, 0]
        shift = int(sig.start)
    else:
        word = data.view(">u8")[:, 0]
        msb = 8 * (int(sig.start) // 8) + 7 - int(sig.start) % 8
        shift = 64 - msb - length
    mask = np.uint64((1 << length) - 1) if length < 64 else np.uint64(0xFFFF_FFFF_FFFF_FFFF)
    raw = (word.astype(np.uint64) >> np.uint64(shift)) & mask
    if sig.is_float:
        with np.errstate(invalid="ignore"):  # a NaN payload stays NaN
            values = (raw.astype(np.uint32).view(np.float32) if length == 32
                      else raw.view(np.float64)).astype(np.float64)
    elif sig.is_signed:
        sign = np.uint64(1 << (length - 1))
        values = (raw ^ sign).astype(np.float64) - float(1 << (length - 1))
    else:
        values = raw.astype(np.float64)
    return values * float(sig.scale) + float(sig.offset)


def _selected(msg: Any, sig: Any, data: NDArray[np.uint8]) -> NDArray[np.bool_]:
    """The frames in which a (possibly multiplexed) signal is present."""
    present = np.ones(data.shape[0], dtype=bool)
    while sig.multiplexer_ids is not None and sig.multiplexer_signal is not None:
        mux = msg.get_signal_by_name(sig.multiplexer_signal)
        present &= np.isin(signal_values(mux, data), np.asarray(sig.multiplexer_ids, float))
        sig = mux
    return present


def payload_matrix(payloads: list[bytes]) -> NDArray[np.uint8]:
    """Classic CAN payloads as one (n, 8) array, each zero-padded to 8 bytes."""
    return np.frombuffer(b"".join(p[:8].ljust(8, b"\0") for p in payloads),
                         dtype=np.uint8).reshape(-1, 8)


def decode(msg: Any, sig: Any, payloads: list[bytes] | NDArray[np.uint8]
           ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """One signal of every payload of its message: (physical values, present).

    Classic CAN (up to 8 bytes; ``payloads`` may be their :func:`payload_matrix`) is cut out
    of all frames at once (:func:`signal_values`); longer CAN FD payloads go through cantools'
    own decoder frame by frame.
    """
    if msg.length <= 8:
        data = payload_matrix(payloads) if not isinstance(payloads, np.ndarray) else payloads
        return signal_values(sig, data), _selected(msg, sig, data)
    values = np.full(len(payloads), np.nan)
    for i, payload in enumerate(payloads):
        found = msg.decode(payload, decode_choices=False)
        values[i] = found.get(sig.name, np.nan)
    return values, np.isfinite(values)


def bus_key(value: Any) -> Any:
    """A frame's or a map's bus, comparable: ints as ints, names as text."""
    try:
        return int(value)
    except (TypeError, ValueError):
        return None if value is None else str(value)


def chunks_of(path: Path, bar: Bar) -> Iterator[_Chunk]:
    """The frames of a CAN log, a chunk at a time, the bar advanced by the bytes read; a
    one-line error for a file its reader cannot parse."""
    can, _ = import_can()
    bar.start(path.stat().st_size, f"reading {path.name}", unit="bytes")
    try:
        with path.open("rb") as raw:
            reader_name, text = _READERS[path.suffix.lower()]
            source: Any = io.TextIOWrapper(raw, encoding="utf-8", errors="replace") if text \
                else raw
            frames = iter(getattr(can, reader_name)(source))
            done, columns = 0, _Columns()
            while piece := list(islice(frames, _PIECE)):
                columns.add(piece)
                if len(columns.t) >= _CHUNK:
                    yield _Chunk(columns)
                    columns = _Columns()
                    if not raw.closed:
                        bar.advance(raw.tell() - done)
                        done = raw.tell()
            if columns.t:
                yield _Chunk(columns)
            bar.advance(path.stat().st_size - done)  # the reader may have closed the file
    except SideslipError:
        raise
    except Exception as exc:  # python-can raises ValueError, struct.error, OSError ...
        raise SideslipError(f"{path}: not a readable CAN log ({first_line(exc)})") from None


def _gather(chunk: _Chunk, routes: dict[int, list[tuple[Any, _Frames]]],
            known: NDArray[np.int64], counts: dict[str, int]) -> None:
    """File a chunk's frames under the messages (and buses) that need them; count the rest."""
    chunk.tally(counts)
    counts["unknown"] += int(np.count_nonzero(chunk.carries & ~np.isin(chunk.ids, known)))
    for frame_id, route in routes.items():
        mine = chunk.carries & (chunk.ids == frame_id)
        for bus, got in route:
            got.add(chunk, np.flatnonzero(mine if bus is None else mine & chunk.on_bus(bus)))


def read_can(path: Path, cmap: ChannelMap, bar: Bar) -> tuple[list[Signal], dict[str, Any]]:
    """Read and decode the map's channels from a CAN log.

    Returns
    -------
    signals : list of Signal
        Physical values (the DBC's factor and offset applied), times [s] as the log gives them.
    info : dict
        ``format``, ``units`` (the DBC's unit of each channel), ``notes`` (frames counted and
        left out), ``time_origin_ns`` when the time stamps are Unix times.
    """
    db = load_dbc(cmap.dbc, cmap.path)
    offers = describe_dbc(db)
    cmap.require_estimator_inputs(offers)
    wanted: dict[tuple[int, Any], list[tuple[ChannelSpec, Any, Any]]] = {}
    for spec in cmap.channels.values():
        msg, sig = dbc_signal(db, spec.source, f"{cmap.path}: {spec.entry} source "
                                                f"'{spec.source}'")
        wanted.setdefault((msg.frame_id, bus_key(spec.can_channel)), []).append((spec, msg, sig))
    known = np.array([m.frame_id for m in db.messages], dtype=np.int64)
    frames = {key: _Frames(length=entries[0][1].length) for key, entries in wanted.items()}
    routes: dict[int, list[tuple[Any, _Frames]]] = {}
    for (frame_id, bus), got in frames.items():
        routes.setdefault(frame_id, []).append((bus, got))
    counts = {"frames": 0, "error": 0, "remote": 0, "unknown": 0}
    for chunk in chunks_of(path, bar):
        _gather(chunk, routes, known, counts)
    signals, units, notes = [], {}, []
    for key, entries in wanted.items():
        got = frames[key]
        if got.short:
            notes.append(f"{entries[0][1].name}: {got.short} frames shorter than the DBC's "
                         f"{got.length} bytes left out")
        t, payloads = got.t(), got.payloads()
        for spec, msg, sig in entries:
            if t.size == 0:
                bus = "" if key[1] is None else f" on channel {key[1]}"
                raise SideslipError(f"{cmap.path}: {spec.entry} source '{spec.source}': no "
                                    f"frame of {msg.name} ({msg.frame_id:#x}){bus} in "
                                    f"{path.name}")
            values, keep = decode(msg, sig, payloads)
            signals.append(Signal(name=spec.name, t=t[keep], values=values[keep],
                                  source=spec.source, max_gap=spec.max_gap,
                                  interpolation=spec.interpolation))
            if sig.unit:
                units[spec.name] = str(sig.unit)
    left = {k: v for k, v in counts.items() if k != "frames" and v}
    if left:
        notes.append(f"{counts['frames']} frames read; left out: "
                     + ", ".join(f"{v} {k}" for k, v in left.items()))
    info: dict[str, Any] = {"format": path.suffix.lower().lstrip("."), "units": units,
                            "notes": notes}
    first = min((float(s.t[0]) for s in signals if s.t.size), default=0.0)
    if first > 1e9:  # Unix time stamps: the recording starts at 0, the offset kept
        info["time_origin_ns"] = 0
    return signals, info


def can_log_info(path: Path, dbc: tuple[Path, ...], bar: Bar) -> Any:
    """``sideslip info`` of a CAN log: with a DBC one entry per decoded signal (message.signal,
    frame id and bus, frames, rate, unit, range); without, one per frame id and bus.

    Returns
    -------
    sideslip.io.log_info.LogInfo
    """
    from sideslip.io.log_info import Entry, LogInfo, median_rate

    db = load_dbc(dbc, "--dbc") if dbc else None
    by_id: dict[tuple[int, Any], _Frames] = {}
    counts = {"frames": 0, "error": 0, "remote": 0}
    first, last = np.inf, -np.inf
    for chunk in chunks_of(path, bar):
        chunk.tally(counts)
        t = chunk.t[chunk.carries]
        if t.size:
            first, last = min(first, float(t.min())), max(last, float(t.max()))
        for fid in np.unique(chunk.ids[chunk.carries]).tolist():
            mine = chunk.carries & (chunk.ids == fid)
            for bus in chunk.buses():
                rows = np.flatnonzero(mine & chunk.on_bus(bus))
                if rows.size:
                    msg = _known(db, fid)
                    by_id.setdefault((fid, bus), _Frames(
                        length=None if msg is None else msg.length)).add(chunk, rows)
    entries, notes = [], []
    for (fid, bus), got in sorted(by_id.items(), key=lambda kv: (str(kv[0][1]), kv[0][0])):
        t = got.t()
        where = f"{fid:#x} on channel {bus}"
        msg = _known(db, fid)
        if msg is None:
            entries.append(Entry(name=f"{fid:#x}", type=f"frame on channel {bus}"
                                 + ("" if db is None else ", not in the DBC"),
                                 count=t.size, rate=median_rate(t)))
            continue
        if got.short:
            notes.append(f"{msg.name} ({where}): {got.short} frames shorter than the DBC's "
                         f"{msg.length} bytes left out")
        payloads = got.payloads()
        for sig in msg.signals:
            values, present = decode(msg, sig, payloads)
            ok = values[present & np.isfinite(values)]
            entries.append(Entry(name=f"{msg.name}.{sig.name}", type=where, count=int(ok.size),
                                 rate=median_rate(t[present]), unit=sig.unit or None,
                                 minimum=float(ok.min()) if ok.size else None,
                                 maximum=float(ok.max()) if ok.size else None))
    if db is None:
        notes.append("no DBC: frame ids only (give --dbc car.dbc to list the signals)")
    left = {k: v for k, v in counts.items() if k != "frames" and v}
    if left:
        notes.append(f"{counts['frames']} frames; " + ", ".join(f"{v} {k}" for k, v in
                                                                left.items()))
    duration = float(last - first) if last >= first else None
    return LogInfo(path=path, format=f"can-{path.suffix.lower().lstrip('.')}",
                   entries=tuple(entries), duration=duration, notes=tuple(notes), dbc=dbc)


def _known(db: Any, frame_id: int) -> Any:
    """The DBC's message of a frame id, None when there is no DBC or it has no such id."""
    if db is None:
        return None
    try:
        return db.get_message_by_frame_id(frame_id)
    except KeyError:
        return None
