"""``sideslip live``: estimating from a CAN bus as the frames arrive.

The loop takes each frame from a python-can bus (``bus.recv``), decodes it into canonical
samples (:class:`sideslip.io.can_frames.FrameDecoder`) and pushes them, with the frame's time
stamp, into a :class:`sideslip.online.OnlineEstimator`; the rows of the filter steps a push
completes are the estimates. Around it:

- a live view (rich) at ~10 Hz on a terminal: beta and beta_std [deg], mu_y per tire, valid
  and the reason, each channel's rate and age, and the frames left out;
- the recording (``out``): the rows written through :class:`sideslip.io.writers.EstimatesWriter`
  in pieces of :data:`PIECE_ROWS`, so the file is complete when the run ends, by its duration,
  the end of the frames, Ctrl-C or SIGTERM (those two stop the loop, they do not abort it);
- the summary: frames, steps, valid fraction, and the latency of the pushes that ran a filter
  step and of the decoding of a frame that gave samples, each measured with
  ``time.perf_counter`` around the call (median and 99th percentile from a fixed-memory
  histogram, :class:`Durations`).

Time: the estimator gets the frame time stamps minus an origin, the first frame's time stamp
rounded down to the second (an exact subtraction for Unix times); the file's ``time_offset``
is that origin, so its rows line up with a log of the same bus.
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sideslip.errors import SideslipError, first_line
from sideslip.estimates import Estimates
from sideslip.io.can_frames import COUNTS, FrameDecoder, live_channel_map
from sideslip.io.channel_map import ChannelMap
from sideslip.io.writers import EstimatesWriter, WrittenEstimates
from sideslip.learned_offsets import note
from sideslip.methods import DEFAULT_OFFSETS
from sideslip.physics.wheels import WHEELS

#: Rows gathered before they are written as one piece (10 s at 100 Hz).
PIECE_ROWS = 1000
#: Seconds between two refreshes of the live view (~10 Hz).
VIEW_PERIOD = 0.1
#: Longest wait [s] in ``bus.recv``: the loop looks at its stop flag this often on a quiet bus.
RECV_TIMEOUT = 0.05


class Durations:
    """Durations [s] in a fixed-memory histogram: 1000 logarithmic bins from 100 ns to 10 s
    (each 1.9 % wide), so a run of any length keeps 8 kB; the quantiles are the bins' geometric
    centres."""

    LOW, HIGH, BINS = 1e-7, 10.0, 1000

    def __init__(self) -> None:
        self.counts = np.zeros(self.BINS, dtype=np.int64)
        self._per_log = self.BINS / math.log(self.HIGH / self.LOW)

    def add(self, seconds: float) -> None:
        """Count one duration (clipped to the histogram's range)."""
        k = int(math.log(max(seconds, self.LOW) / self.LOW) * self._per_log)
        self.counts[min(k, self.BINS - 1)] += 1

    def __len__(self) -> int:
        return int(self.counts.sum())

    def quantile(self, q: float) -> float | None:
        """The ``q`` quantile [s] (0 < q < 1); None before the first duration."""
        total = len(self)
        if not total:
            return None
        k = int(np.searchsorted(np.cumsum(self.counts), q * total))
        return self.LOW * math.exp((k + 0.5) / self._per_log)


@dataclass
class Stop:
    """Why the loop ends: None while it runs, then ``"duration"``, ``"end of frames"``,
    ``"SIGINT"`` or ``"SIGTERM"`` (the first reason given wins)."""

    reason: str | None = None

    def set(self, reason: str) -> None:
        """Ask the loop to end, for ``reason``."""
        if self.reason is None:
            self.reason = reason


@dataclass(frozen=True)
class LiveSummary:
    """What a live run did.

    Parameters
    ----------
    frames : dict of str to int
        The decoder's counts (:data:`sideslip.io.can_frames.COUNTS`).
    estimator : dict of str to int
        The estimator's counts: ticks, late, duplicates, out_of_order, clock_jumps, stale.
    rows, valid : int
        Estimate rows (filter steps) and those with ``valid`` set.
    push_median, push_p99, decode_median, decode_p99 : float or None
        Latency [s] (wall time) of a push that ran a filter step and of decoding a frame that
        gave samples.
    push_cpu_p99 : float or None
        The push's 99th percentile in the thread's CPU time [s]: on a shared machine the wall
        time's tail is other processes'.
    stopped : str
        Why the run ended (:class:`Stop`).
    written : WrittenEstimates or None
        The file of the estimates, when one was asked for and rows came.
    out : Path or None
        The file asked for.
    offsets : str or None
        What the offsets learner found by the end (:func:`sideslip.learned_offsets.note`);
        None with ``--offsets off`` or every offset given.
    """

    frames: dict[str, int]
    estimator: dict[str, int]
    rows: int
    valid: int
    push_median: float | None
    push_p99: float | None
    push_cpu_p99: float | None
    decode_median: float | None
    decode_p99: float | None
    stopped: str
    written: WrittenEstimates | None = None
    out: Path | None = None
    offsets: str | None = None

    def lines(self) -> list[str]:
        """The summary as the CLI prints it."""
        def us(x: float | None) -> str:
            return "-" if x is None else f"{x * 1e6:.1f}"

        left = ", ".join(f"{self.frames[k]} {k}" for k in COUNTS[2:] if self.frames[k])
        share = f"{self.valid / self.rows:.1%}" if self.rows else "-"
        est = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in self.estimator.items()
                        if k != "ticks" and v)
        out = [f"stopped: {self.stopped}",
               f"frames: {self.frames['frames']} ({self.frames['decoded']} decoded"
               + (f"; left out: {left}" if left else "") + ")",
               f"estimates: {self.rows} steps, {share} valid" + (f"; {est}" if est else ""),
               f"latency per step (push): median {us(self.push_median)} us, p99 "
               f"{us(self.push_p99)} us (CPU {us(self.push_cpu_p99)} us); decode per decoded "
               f"frame: median "
               f"{us(self.decode_median)} us, p99 {us(self.decode_p99)} us"]
        if self.offsets is not None:
            out.append(self.offsets)
        if self.written is not None:
            out.append(f"wrote {self.written.path}: {self.written.rows} rows, "
                       f"{self.written.valid} valid")
        elif self.out is not None:
            out.append(f"no estimates: nothing written to {self.out}")
        return out


class LiveSession:
    """Frames in, estimates out: the decoder, the estimator and the recording of one run.

    Parameters
    ----------
    decoder : FrameDecoder
    estimator : sideslip.online.OnlineEstimator
        Fed ``push(t, **samples)`` with ``t`` [s] from the origin (module docstring).
    out : str or Path, optional
        Where the estimates go (``.csv``, ``.parquet``, ``.mcap``, ``.mf4``); None keeps none.

    Attributes
    ----------
    latest : dict of str to float or None
        The last estimate row (column -> value), None before the first.
    metadata : dict
        The estimates' metadata (its reason codes name the view's reason).
    origin : float or None
        The time stamp [s] that is t = 0, None before the first frame with samples.
    rows, valid : int
        Estimate rows so far, and those with ``valid`` set.
    push_times, push_cpu, decode_times : Durations
        Of the pushes that ran a filter step (wall and thread CPU time), and of decoding the
        frames that gave samples.
    """

    def __init__(self, decoder: FrameDecoder, estimator: Any,
                 out: str | Path | None = None) -> None:
        self.decoder = decoder
        self.estimator = estimator
        self.out = None if out is None else Path(out)
        self.latest: dict[str, float] | None = None
        self.metadata: dict[str, Any] = {}
        self.origin: float | None = None
        self.rows = 0
        self.valid = 0
        self.push_times = Durations()
        self.push_cpu = Durations()
        self.decode_times = Durations()
        self._pieces: list[Estimates] = []
        self._buffered = 0
        self._writer: EstimatesWriter | None = None

    def feed(self, frame: Any) -> Estimates | None:
        """Decode one frame and push its samples; the estimate rows it completed, or None."""
        start = time.perf_counter()
        samples = self.decoder.decode(frame)
        if not samples:  # a frame left out or not mapped costs ~1 us, not the figure wanted
            return None
        self.decode_times.add(time.perf_counter() - start)
        if self.origin is None:
            self.origin = float(math.floor(frame.timestamp))
        t = frame.timestamp - self.origin
        start, cpu = time.perf_counter(), time.thread_time()
        rows = self.estimator.push(t, **samples)
        took, cpu = time.perf_counter() - start, time.thread_time() - cpu
        if rows is not None and len(rows):
            self.push_times.add(took)
            self.push_cpu.add(cpu)
            self._keep(rows)
        return rows

    def _keep(self, rows: Estimates) -> None:
        if not self.metadata:
            self.metadata = dict(rows.metadata)
        self.latest = {name: float(col[-1]) for name, col in rows.columns.items()}
        self.rows += len(rows)
        self.valid += int(np.count_nonzero(rows.valid))
        if self.out is None:
            return
        self._pieces.append(rows)
        self._buffered += len(rows)
        if self._buffered >= PIECE_ROWS:
            self._flush()

    def _flush(self) -> None:
        if not self._pieces:
            return
        if self._writer is None:  # opened at the first rows: the origin is known by then
            assert self.out is not None and self.origin is not None
            self._writer = EstimatesWriter(self.out, time_offset=self.origin).__enter__()
        self._writer.write(Estimates.concatenate(self._pieces))
        self._pieces, self._buffered = [], 0

    def close(self, stopped: str) -> LiveSummary:
        """End the run: the estimator closed (a step still waiting for a channel is not
        taken), the file completed; the summary."""
        try:
            rows = self.estimator.close()
            if rows is not None and len(rows):
                self._keep(rows)
            self._flush()
        except BaseException as exc:
            self.abort(exc)
            raise
        if self._writer is not None:
            self._writer.__exit__(None, None, None)
        found = self.estimator.offsets
        return LiveSummary(
            frames=dict(self.decoder.counts), estimator=dict(self.estimator.counts),
            rows=self.rows, valid=self.valid, push_median=self.push_times.quantile(0.5),
            push_p99=self.push_times.quantile(0.99), push_cpu_p99=self.push_cpu.quantile(0.99),
            decode_median=self.decode_times.quantile(0.5),
            decode_p99=self.decode_times.quantile(0.99), stopped=stopped,
            written=None if self._writer is None else self._writer.summary, out=self.out,
            offsets=None if found is None else note(found))

    def abort(self, exc: BaseException) -> None:
        """End the run on ``exc``: the file's temporary is removed, no file is left."""
        if self._writer is not None:
            self._writer.__exit__(type(exc), exc, exc.__traceback__)


def run(frames: Iterable[Any], session: LiveSession, stop: Stop | None = None,
        view: Callable[[LiveSession], None] | None = None) -> LiveSummary:
    """Feed every frame to the session until the frames end or ``stop`` is set.

    Parameters
    ----------
    frames : iterable of can.Message or None
        :func:`bus_frames` (None when the bus was quiet for a while), or any python-can
        reader (``can.BLFReader(path)``).
    session : LiveSession
    stop : Stop, optional
        Set by a signal handler (:func:`stopping_on_signals`) or by :func:`bus_frames`.
    view : callable, optional
        Called with the session every :data:`VIEW_PERIOD` seconds (the live view).

    Returns
    -------
    LiveSummary
    """
    stop = stop or Stop()
    shown = 0.0
    try:
        for frame in frames:
            if frame is not None:
                session.feed(frame)
            if view is not None and time.monotonic() - shown >= VIEW_PERIOD:
                view(session)
                shown = time.monotonic()
            if stop.reason is not None:
                break
        else:
            stop.set("end of frames")
    except BaseException as exc:
        session.abort(exc)
        raise
    summary = session.close(stop.reason or "end of frames")
    if view is not None:
        view(session)
    return summary


def bus_frames(bus: Any, stop: Stop, duration: float | None = None) -> Iterator[Any]:
    """The frames of a python-can bus as they arrive, None after each quiet
    :data:`RECV_TIMEOUT`; ends when ``stop`` is set or after ``duration`` [s] of wall time."""
    end = math.inf if duration is None else time.monotonic() + duration
    while stop.reason is None:
        left = end - time.monotonic()
        if left <= 0:
            stop.set("duration")
            return
        try:
            frame = bus.recv(timeout=min(RECV_TIMEOUT, left))
        except Exception as exc:  # python-can's CanOperationError and the interfaces' own
            raise SideslipError(f"CAN bus {bus.channel_info}: {first_line(exc)}") from None
        yield frame


@contextlib.contextmanager
def stopping_on_signals(stop: Stop) -> Iterator[None]:
    """Ctrl-C (SIGINT) and SIGTERM set ``stop`` instead of unwinding, so the loop ends between
    two frames and the file is completed; a second signal acts as usual (ends at once). Only in
    the main thread (elsewhere the handlers cannot be set, and nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    kinds = (signal.SIGINT, signal.SIGTERM)
    # None: a handler not set from Python, which cannot be put back; the default then
    previous = {kind: signal.getsignal(kind) or signal.SIG_DFL for kind in kinds}

    def on_signal(signum: int, frame: Any) -> None:
        stop.set(signal.Signals(signum).name)
        for kind in kinds:
            signal.signal(kind, previous[kind])

    for kind in kinds:
        signal.signal(kind, on_signal)
    try:
        yield
    finally:
        for kind in kinds:
            signal.signal(kind, previous[kind])


def live(*, interface: str, channel: str, channels: str | Path,
         dbc: Iterable[str | Path] = (), vehicle: str = "punto", method: str = "ekf",
         sensors: str | Path | None = None, out: str | Path | None = None,
         duration: float | None = None, show: bool | None = None,
         offsets: str = DEFAULT_OFFSETS) -> LiveSummary:
    """Estimate from a CAN bus until ``duration`` [s], Ctrl-C or SIGTERM (``sideslip live``).

    Parameters
    ----------
    interface, channel : str
        The python-can bus: ``can.Bus(interface=..., channel=...)`` (``socketcan``/``can0``,
        ``pcan``/``PCAN_USBBUS1``, ``virtual``/any name ...).
    channels : str or Path
        The channel map (TOML) with ``MESSAGE.SIGNAL`` sources.
    dbc : iterable of str or Path
        DBC files; when given they replace the map's ``[input] dbc``.
    vehicle, method, sensors, offsets
        As for :class:`sideslip.online.OnlineEstimator`.
    out : str or Path, optional
        Estimates file, complete when the run ends.
    duration : float, optional
        Wall time [s] to run; None runs until a signal.
    show : bool, optional
        The live view; None shows it when stdout is a terminal.

    Returns
    -------
    LiveSummary

    Raises
    ------
    SideslipError
        A bad map or DBC, an output type not supported, a bus that cannot be opened.
    """
    from rich.console import Console

    from sideslip.io.can import import_can

    if duration is not None and not duration > 0:
        raise SideslipError(f"--duration must be > 0 [s], got {duration}")
    if out is not None:
        EstimatesWriter(out)  # checks the suffix before the bus is opened
    session = live_session(live_channel_map(channels, dbc), vehicle=vehicle, method=method,
                           sensors=sensors, out=out, offsets=offsets)
    can, _ = import_can()
    try:
        bus = can.Bus(interface=interface, channel=channel)
    except Exception as exc:  # python-can raises CanError, ImportError, OSError, ValueError
        raise SideslipError(f"--interface {interface} --channel {channel}: cannot open the "
                            f"bus ({first_line(exc)})") from None
    console = Console()
    show = console.is_terminal if show is None else show
    stop = Stop()
    with contextlib.ExitStack() as stack:
        stack.callback(bus.shutdown)
        stack.enter_context(stopping_on_signals(stop))
        view = None
        if show:
            from rich.live import Live

            screen = stack.enter_context(Live(console=console, auto_refresh=False))

            def view(s: LiveSession) -> None:
                screen.update(live_view(s), refresh=True)

        return run(bus_frames(bus, stop, duration), session, stop, view)


def live_session(cmap: ChannelMap, *, vehicle: str | Path = "punto", method: str = "ekf",
                 sensors: str | Path | None = None, out: str | Path | None = None,
                 offsets: str = DEFAULT_OFFSETS) -> LiveSession:
    """The session of a live bus read through ``cmap``: its decoder (one bus) and an
    :class:`~sideslip.online.OnlineEstimator` at the map's rate, given the map's
    ``steering_ratio`` for a ``steering_wheel`` channel.

    Raises
    ------
    SideslipError
        A bad map or DBC (:class:`FrameDecoder`), a map without ``ax`` (the file reader
        derives it from the speed over a centred window, which looks ahead).
    """
    from sideslip.online import OnlineEstimator

    decoder = FrameDecoder(cmap, one_bus=True)
    if "ax" not in cmap.channels:
        raise SideslipError(f"{cmap.path}: no [channels.ax]: live estimation needs the "
                            "longitudinal acceleration (a log's is derived from the speed "
                            "over a centred window, which looks ahead)")
    wheel = cmap.channels.get("steering_wheel")
    estimator = OnlineEstimator(vehicle, method=method, sensors=sensors, rate=cmap.rate,
                                steering_ratio=None if wheel is None else wheel.steering_ratio,
                                offsets=offsets)
    return LiveSession(decoder, estimator, out)


def live_view(session: LiveSession) -> Any:
    """The live view of a session: a rich renderable (module docstring)."""
    from rich import box
    from rich.console import Group
    from rich.table import Table
    from rich.text import Text

    row = session.latest or {}

    def deg(name: str, spec: str = "+.2f") -> str:
        return f"{math.degrees(row[name]):{spec}} deg" if name in row else "-"

    codes = session.metadata.get("reason_codes", {})
    reason = row.get("reason")
    why = "" if reason is None or not math.isfinite(reason) else \
        f" ({codes.get(str(int(reason)), int(reason))})"
    valid = "-" if "valid" not in row else ("yes" if row["valid"] > 0.5 else "no") + why
    est = Table.grid(padding=(0, 2))
    est.add_row("t", f"{row['t']:.2f} s" if "t" in row else "-", "valid", valid)
    est.add_row("beta", deg("beta"), "beta_std", deg("beta_std", ".2f"))
    est.add_row("mu_y", "  ".join(f"{w} {row[f'mu_y_{w}']:.2f}" if f"mu_y_{w}" in row
                                  else f"{w} -" for w in WHEELS))
    chans = Table(box=box.SIMPLE_HEAD, padding=(0, 1))
    for head in ("channel", "samples", "rate [Hz]", "age [s]", "late", "duplicates"):
        chans.add_column(head, justify="left" if head == "channel" else "right")
    for name, st in session.estimator.status().items():
        chans.add_row(name, str(st.samples), _number(st.rate, ".1f"), _number(st.age, ".3f"),
                      str(st.late), str(st.duplicates))
    counts = {**session.decoder.counts, **session.estimator.counts}
    tail = Text("counts: " + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in counts.items()))
    return Group(Text("sideslip live", style="bold"), est, chans, tail)


def _number(x: float | None, spec: str) -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, spec)
