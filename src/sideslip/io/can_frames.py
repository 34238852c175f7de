"""Single CAN frames to canonical channel samples, for estimating as the frames arrive
(:mod:`sideslip.live`).

The channel map is the one of a CAN log (:mod:`sideslip.io.can`): ``[input] dbc``, each
channel's ``source`` ``"MESSAGE.SIGNAL"`` (by name or frame id), ``channel = N`` for one bus,
the map's ``unit`` and ``scale`` after the DBC's factor and offset. Each frame goes through the
file reader's own steps, one frame at a time: the DBC's bit layout and multiplexing
(:func:`sideslip.io.can.decode`), then the unit, scale and axes
(:func:`sideslip.io.reader.channel_unit`, :func:`sideslip.io.reader.to_canonical`), so a frame
decoded here gives the value ``sideslip.read`` gets from a log of the same frame.

Error frames, remote frames, frames of ids the DBC does not know, frames shorter than their
message and frames that fail to decode are counted in :attr:`FrameDecoder.counts`, never fatal.
Frames of ids the DBC knows but the map does not use are counted as ``unused``; a non-finite
value (a NaN float signal) is counted as ``nonfinite`` and not passed on.

A ``steering_wheel`` channel stays the steering-wheel angle: the estimator converts it with the
map's ``steering_ratio`` at each step's measured speed (:class:`sideslip.OnlineEstimator`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sideslip.errors import SideslipError
from sideslip.io.can import (
    bus_key,
    dbc_signal,
    decode,
    describe_dbc,
    load_dbc,
    payload_matrix,
)
from sideslip.io.channel_map import ChannelMap, load_channel_map
from sideslip.io.reader import channel_unit, to_canonical

#: The counts of :attr:`FrameDecoder.counts`, in the order a summary lists them.
COUNTS = ("frames", "decoded", "error", "remote", "unknown", "unused", "short", "failed",
          "nonfinite")


@dataclass(frozen=True, slots=True)
class _Route:
    """One mapped channel of a message: where it is in the frame and how it becomes SI."""

    name: str
    msg: Any
    sig: Any
    bus: Any
    unit: str


def live_channel_map(path: str | Path, dbc: Iterable[str | Path] = ()) -> ChannelMap:
    """A channel map for a live bus: the map file, its ``[input] dbc`` replaced by ``dbc``
    when given (the ``--dbc`` option); a one-line error when it names no DBC."""
    cmap = load_channel_map(path)
    given = tuple(Path(p) for p in dbc)
    if given:
        cmap = dataclasses.replace(cmap, dbc=given)
    if not cmap.dbc:
        raise SideslipError(f"{cmap.path}: no DBC to decode the bus: give --dbc car.dbc or "
                            "[input] dbc = \"car.dbc\" in the map")
    return cmap


class FrameDecoder:
    """Decode CAN frames one by one into canonical channel samples (module docstring).

    Parameters
    ----------
    cmap : ChannelMap
        A CAN map: its DBC files, ``MESSAGE.SIGNAL`` sources, units, scales and axes.
    one_bus : bool
        The frames come from one bus (a live bus): the map's ``channel = N`` names that bus
        and is not compared with the frames' channel (python-can names a live bus's frames
        by its interface channel, ``can0``); a map that takes channels from two buses is
        refused.

    Raises
    ------
    SideslipError
        A DBC that is missing or unreadable, a source the DBC does not have, an estimator
        input the map does not give, a unit that does not fit, two buses with ``one_bus``.

    Examples
    --------
    >>> decoder = FrameDecoder(load_channel_map("map.toml"))  # doctest: +SKIP
    >>> decoder.decode(frame)  # doctest: +SKIP
    {'yaw_rate': 0.0123, 'ax': 0.41}
    """

    def __init__(self, cmap: ChannelMap, *, one_bus: bool = False) -> None:
        self.cmap = cmap
        buses = {bus_key(c.can_channel) for c in cmap.channels.values()} - {None}
        if one_bus and len(buses) > 1:
            raise SideslipError(f"{cmap.path}: the channels come from {len(buses)} buses "
                                f"(channel = {', '.join(sorted(map(str, buses)))}); live "
                                "estimation reads one bus")
        db = load_dbc(cmap.dbc, cmap.path)
        cmap.require_estimator_inputs(describe_dbc(db))
        self._routes: dict[int, list[_Route]] = {}
        notes: list[str] = []
        for spec in cmap.channels.values():
            msg, sig = dbc_signal(db, spec.source, f"{cmap.path}: {spec.entry} source "
                                                    f"'{spec.source}'")
            unit = channel_unit(cmap, spec.name, str(sig.unit or ""), notes)
            self._routes.setdefault(msg.frame_id, []).append(
                _Route(spec.name, msg, sig, None if one_bus else bus_key(spec.can_channel), unit))
        self._known = {m.frame_id for m in db.messages}
        #: Notes on the map against the DBC (a unit the map overrides).
        self.notes = tuple(notes)
        #: Frames seen and what became of them (:data:`COUNTS`).
        self.counts = dict.fromkeys(COUNTS, 0)

    @property
    def channels(self) -> tuple[str, ...]:
        """The canonical channels the frames give."""
        return tuple(dict.fromkeys(r.name for routes in self._routes.values() for r in routes))

    def decode(self, frame: Any) -> dict[str, float]:
        """The samples one frame carries, by canonical channel, in SI; {} for none.

        Parameters
        ----------
        frame : can.Message
            A python-can message (``arbitration_id``, ``data``, ``channel``, flags).
        """
        counts = self.counts
        counts["frames"] += 1
        if frame.is_error_frame or frame.is_remote_frame:
            counts["error" if frame.is_error_frame else "remote"] += 1
            return {}
        routes = self._routes.get(frame.arbitration_id)
        if routes is None:
            counts["unknown" if frame.arbitration_id not in self._known else "unused"] += 1
            return {}
        data = bytes(frame.data)
        msg = routes[0].msg
        if len(data) < msg.length:
            counts["short"] += 1
            return {}
        out: dict[str, float] = {}
        bus = bus_key(frame.channel)
        payload: Any = payload_matrix([data]) if msg.length <= 8 else [data]
        for route in routes:
            if route.bus is not None and bus != route.bus:
                continue
            try:
                values, present = decode(msg, route.sig, payload)
            except Exception:  # cantools' decoder of a CAN FD frame raises on a bad payload
                counts["failed"] += 1
                return {}
            if not present[0]:
                continue
            out[route.name] = float(to_canonical(self.cmap, route.name, route.unit, values)[0])
        finite = {k: v for k, v in out.items() if np.isfinite(v)}
        counts["nonfinite"] += len(out) - len(finite)
        counts["decoded"] += bool(finite)
        return finite
