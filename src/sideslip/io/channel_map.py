"""The channel map: a TOML file that says where each canonical channel is in a log.

::

    [input]
    time = "header"        # ROS: "header" (default) or "log"
    frame = "iso8855"      # or "sae_j670" (y right, z down)
    rate = 100.0           # estimator rate [Hz]
    max_gap = 0.1          # [s], longer holes are flagged in the `gap` channel

    [channels.yaw_rate]
    source = "/imu/data.angular_velocity.z"
    unit = "rad/s"

The full reference, with an example for each log format, is ``docs/logs.md``. Parsing checks
the map on its own (keys, channel names, units); whether the sources exist is checked against
the log by the format readers.
"""

from __future__ import annotations

import difflib
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from sideslip.derived_channels import SteeringRatio, check_steering_ratio
from sideslip.errors import SideslipError
from sideslip.io.dialect import DECIMALS, SEPARATORS
from sideslip.io.units import factor
from sideslip.recording import CHANNEL_UNITS

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: Default estimator rate [Hz].
DEFAULT_RATE = 100.0
#: Default longest hole [s] that linear interpolation may bridge without flagging a gap.
DEFAULT_MAX_GAP = 0.1

#: Channels a map must give: the estimator's inputs (a speed is also needed, see SPEED_OPTIONS).
REQUIRED: tuple[str, ...] = ("steer", "yaw_rate", "ay")
#: Inputs a map may leave out: :func:`sideslip.estimate` derives them (ax from the speed,
#: :mod:`sideslip.derived_channels`).
DERIVABLE: tuple[str, ...] = ("ax",)
#: Ways of giving the longitudinal speed: both rear wheel speeds, or vx.
SPEED_OPTIONS: tuple[tuple[str, ...], ...] = (("omega_rl", "omega_rr"), ("vx",))

#: Channels whose sign flips from SAE J670 (x forward, y right, z down) to ISO 8855 axes:
#: the lateral (y) and vertical (z) components and the rotations about them.
SAE_FLIPPED: frozenset[str] = frozenset(
    {"steer", "steering_wheel", "yaw_rate", "ay", "vy", "pitch", "beta"}
    | {f"true_{n}" for n in ("steer", "yaw_rate", "ay", "vy", "pitch", "beta")}
)

TIME_SOURCES = ("header", "log")
FRAMES = ("iso8855", "sae_j670")
INTERPOLATIONS = ("linear", "previous")
_INPUT_KEYS = ("time", "frame", "rate", "max_gap", "msg_paths", "msg_types", "time_column",
               "time_unit", "separator", "decimal", "dbc")
_CHANNEL_KEYS = ("source", "unit", "scale", "group", "time", "max_gap", "interpolation",
                 "channel", "steering_ratio")
#: Map keys of a channel whose ChannelSpec field has another name.
_FIELDS = {"channel": "can_channel"}
#: Channels a map may not give because the reader makes them.
_DERIVED = ("gap",)
#: ``[channels.t]``: the time column of a CSV/Parquet log, the same as ``[input] time_column``
#: (``source``) and ``time_unit`` (``unit``).
TIME_CHANNEL = "t"
_TIME_KEYS = ("source", "unit")


@dataclass(frozen=True, slots=True, kw_only=True)
class ChannelSpec:
    """Where one canonical channel comes from.

    Parameters
    ----------
    name : str
        Canonical channel name (``yaw_rate``).
    source : str
        ROS: ``topic.field.path`` (``/imu/data.angular_velocity.z``); CSV/Parquet: column;
        MDF: channel name.
    unit : str or None
        Unit of the source; None means "as the log says" (MDF, Parquet written by sideslip) or
        else the canonical SI unit.
    scale : float
        Multiplies the value after unit conversion (a steering ratio, -1 for a flipped sensor).
    group : int or None
        MDF data group (0-based), needed only where the channel name repeats.
    time : str or None
        ``"header"`` or ``"log"`` for this channel; None uses ``[input] time``.
    max_gap : float or None
        Longest hole [s] bridged without a gap flag; None uses the input default.
    interpolation : str
        ``"linear"`` (continuous signals) or ``"previous"`` (flags, held values).
    can_channel : int, str or None
        CAN logs: the bus the frames come from (the map's ``channel``: python-can's channel of
        a frame, 1-based in Vector logs, ``can0`` in candump); None takes any bus.
    steering_ratio : float, tuple of (speed, ratio) rows, or None
        ``steering_wheel`` only: the steering ratio, a constant or a table over the speed
        [m/s] (:mod:`sideslip.derived_channels`); :func:`sideslip.estimate` divides by it.
    """

    name: str
    source: str
    unit: str | None = None
    scale: float = 1.0
    group: int | None = None
    time: str | None = None
    max_gap: float | None = None
    interpolation: str = "linear"
    can_channel: int | str | None = None
    steering_ratio: SteeringRatio | None = None

    @property
    def entry(self) -> str:
        """How the map names this entry in messages: ``[channels.yaw_rate]``."""
        return f"[channels.{self.name}]"


@dataclass(frozen=True, slots=True, kw_only=True)
class ChannelMap:
    """A parsed, checked channel map.

    Parameters
    ----------
    channels : mapping of str to ChannelSpec
        By canonical name, in the map's order.
    time : str
        ROS time stamps: ``"header"`` (``header.stamp``, log time for messages without a
        header) or ``"log"`` (when the message was recorded).
    frame : str
        Axes of the log: ``"iso8855"`` (x forward, y left, z up) or ``"sae_j670"`` (y right,
        z down: the channels in :data:`SAE_FLIPPED` change sign).
    rate : float
        Estimator rate [Hz] the signals are resampled onto.
    max_gap : float
        Longest hole [s] in a channel that interpolation bridges without flagging ``gap``.
    msg_paths : tuple of Path
        Folders or ``.msg`` files of custom ROS message types.
    msg_types : mapping of str to str
        Message type name -> ``.msg`` file path or the definition text itself.
    time_column : str
        CSV/Parquet: the column holding time.
    time_unit : str
        CSV/Parquet: unit of ``time_column`` (s, ms, us, ns).
    separator, decimal : str or None
        CSV: the field separator (',', ';', tab) and the decimal mark ('.', ','); None sniffs
        them (:mod:`sideslip.io.dialect`).
    dbc : tuple of Path
        CAN logs: the DBC files that decode the frames (``[input] dbc``); a log whose map
        names one is read as a CAN log (:mod:`sideslip.io.can`).
    time_entry : str
        Where the map gives the time column (``[input] time_column`` or ``[channels.t]
        source``), for messages.
    path : str
        The map's file, named in every error message.
    """

    channels: Mapping[str, ChannelSpec]
    time: str = "header"
    frame: str = "iso8855"
    rate: float = DEFAULT_RATE
    max_gap: float = DEFAULT_MAX_GAP
    msg_paths: tuple[Path, ...] = ()
    msg_types: Mapping[str, str] = field(default_factory=dict)
    time_column: str = "t"
    time_unit: str = "s"
    separator: str | None = None
    decimal: str | None = None
    dbc: tuple[Path, ...] = ()
    time_entry: str = "[input] time_column"
    path: str = "channel map"

    def require_estimator_inputs(self, offers: str) -> None:
        """Raise unless the map gives every estimator input; ``offers`` lists the log."""
        given = set(self.channels) | ({"steer"} if "steering_wheel" in self.channels else set())
        missing = [n for n in REQUIRED if n not in given]
        if not any(all(n in self.channels for n in opt) for opt in SPEED_OPTIONS):
            missing.append("omega_rl+omega_rr or vx")
        if missing:
            raise SideslipError(f"{self.path}: no [channels.{missing[0]}] (required: "
                                f"{', '.join(missing)}); the log offers {offers}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form, kept in the recording's metadata."""
        return {
            "path": self.path, "time": self.time, "frame": self.frame, "rate": self.rate,
            "max_gap": self.max_gap,
            "channels": {n: {k: getattr(c, _FIELDS.get(k, k)) for k in _CHANNEL_KEYS
                             if getattr(c, _FIELDS.get(k, k)) is not None}
                         for n, c in self.channels.items()},
            **({"dbc": [str(p) for p in self.dbc]} if self.dbc else {}),
        }


def load_channel_map(path: str | Path) -> ChannelMap:
    """Read and check a channel-map TOML file.

    Raises
    ------
    SideslipError
        Missing file, bad TOML, unknown key or channel, a unit that does not fit the channel,
        a bad value: one line naming the file and the entry.
    """
    path = Path(path)
    if not path.is_file():
        raise SideslipError(f"{path}: channel map not found")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise SideslipError(f"{path}: channel map is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise SideslipError(f"{path}: not valid TOML ({exc})") from None
    return parse_channel_map(data, where=str(path), base=path.parent)


def parse_channel_map(data: Mapping[str, Any], *, where: str = "channel map",
                      base: Path | None = None) -> ChannelMap:
    """Check a channel map given as a dict (the parsed TOML); see :func:`load_channel_map`.

    ``base`` resolves relative ``msg_paths`` and ``msg_types`` files (the map's folder).
    """
    base = base or Path.cwd()
    _no_unknown(data, ("input", "channels"), where, "")
    inp = data.get("input", {})
    _table(inp, where, "[input]")
    _no_unknown(inp, _INPUT_KEYS, where, "[input] ")
    time = _choice(inp.get("time", "header"), TIME_SOURCES, where, "[input] time")
    frame = _choice(inp.get("frame", "iso8855"), FRAMES, where, "[input] frame")
    rate = _positive(inp.get("rate", DEFAULT_RATE), where, "[input] rate")
    max_gap = _positive(inp.get("max_gap", DEFAULT_MAX_GAP), where, "[input] max_gap")
    raw_paths = inp.get("msg_paths", [])
    if isinstance(raw_paths, str):
        raw_paths = [raw_paths]
    if not isinstance(raw_paths, list) or not all(isinstance(p, str) for p in raw_paths):
        raise SideslipError(f"{where}: [input] msg_paths must be a list of folder or file paths")
    msg_paths = tuple(_resolve(base, p) for p in raw_paths)
    raw_dbc = inp.get("dbc", [])
    if isinstance(raw_dbc, str):
        raw_dbc = [raw_dbc]
    if not isinstance(raw_dbc, list) or not all(isinstance(p, str) and p for p in raw_dbc):
        raise SideslipError(f"{where}: [input] dbc must be a DBC file path or a list of them")
    dbc = tuple(_resolve(base, p) for p in raw_dbc)
    msg_types_raw = inp.get("msg_types", {})
    _table(msg_types_raw, where, "[input.msg_types]")
    msg_types: dict[str, str] = {}
    for name, value in msg_types_raw.items():
        if not isinstance(value, str):
            raise SideslipError(f"{where}: [input.msg_types] '{name}' must be a .msg file path "
                                "or the definition text")
        msg_types[name] = value if "\n" in value or not value.strip().endswith(".msg") \
            else str(_resolve(base, value.strip()))
    time_column = inp.get("time_column", "t")
    if not isinstance(time_column, str) or not time_column:
        raise SideslipError(f"{where}: [input] time_column must be a column name")
    time_unit = inp.get("time_unit", "s")
    if not isinstance(time_unit, str):
        raise SideslipError(f"{where}: [input] time_unit must be a string such as \"ms\"")
    factor(time_unit, "s", f"{where}: [input] time_unit")
    separator = inp.get("separator")
    separator = "\t" if separator == "tab" else separator
    if separator is not None and separator not in SEPARATORS:
        raise SideslipError(f"{where}: [input] separator must be one of ',', ';', \"\\t\" (or "
                            f"\"tab\"), got {separator!r}")
    decimal = inp.get("decimal")
    if decimal is not None and decimal not in DECIMALS:
        raise SideslipError(f"{where}: [input] decimal must be '.' or ',', got {decimal!r}")

    chans_raw = data.get("channels", {})
    _table(chans_raw, where, "[channels]")
    if not chans_raw:
        raise SideslipError(f"{where}: no [channels.<name>] tables (e.g. [channels.yaw_rate] "
                            "with source and unit)")
    time_entry = "[input] time_column"
    if TIME_CHANNEL in chans_raw:
        time_column, time_unit = _time_channel(chans_raw[TIME_CHANNEL], inp, where)
        time_entry = "[channels.t] source"
    channels: dict[str, ChannelSpec] = {}
    for name, entry in chans_raw.items():
        if name != TIME_CHANNEL:
            channels[name] = _channel(name, entry, where)
    return ChannelMap(channels=MappingProxyType(channels), time=time, frame=frame, rate=rate,
                      max_gap=max_gap, msg_paths=msg_paths, msg_types=MappingProxyType(msg_types),
                      time_column=time_column, time_unit=time_unit, separator=separator,
                      decimal=decimal, dbc=dbc, time_entry=time_entry, path=where)


def _time_channel(entry: Any, inp: Mapping[str, Any], where: str) -> tuple[str, str]:
    """``[channels.t]``: (time column, time unit); it must agree with ``[input]`` where both
    give one."""
    label = f"[channels.{TIME_CHANNEL}]"
    if not isinstance(entry, Mapping):
        raise SideslipError(f"{where}: {label} must be a table with 'source' (the time column)")
    _no_unknown(entry, _TIME_KEYS, where, f"{label} ")
    column = entry.get("source")
    if not isinstance(column, str) or not column.strip():
        raise SideslipError(f"{where}: {label}: missing 'source' (the time column)")
    column = column.strip()
    if "time_column" in inp and inp["time_column"] != column:
        raise SideslipError(f"{where}: {label} source '{column}' and [input] time_column "
                            f"'{inp['time_column']}' disagree: give the time column once")
    unit = entry.get("unit", inp.get("time_unit", "s"))
    if not isinstance(unit, str):
        raise SideslipError(f"{where}: {label} unit must be a string such as \"ms\"")
    to_s = factor(unit, "s", f"{where}: {label} unit")
    if "unit" in entry and "time_unit" in inp and \
            factor(inp["time_unit"], "s", f"{where}: [input] time_unit") != to_s:
        raise SideslipError(f"{where}: {label} unit '{unit}' and [input] time_unit "
                            f"'{inp['time_unit']}' disagree: give the time unit once")
    return column, unit


def _channel(name: str, entry: Any, where: str) -> ChannelSpec:
    label = f"[channels.{name}]"
    if name in _DERIVED:
        raise SideslipError(f"{where}: {label}: '{name}' is made by the reader, not read")
    if name not in CHANNEL_UNITS:
        close = difflib.get_close_matches(name, list(CHANNEL_UNITS), n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise SideslipError(f"{where}: {label}: unknown channel '{name}' ({hint}canonical: "
                            f"steer, yaw_rate, ax, ay, vx, omega_fl, omega_fr, omega_rl, "
                            f"omega_rr, pos_x, pos_y, heading, quat_w..quat_z, gnss_fresh, ...)")
    if not isinstance(entry, Mapping):
        raise SideslipError(f"{where}: {label} must be a table with at least 'source'")
    _no_unknown(entry, _CHANNEL_KEYS, where, f"{label} ")
    source = entry.get("source")
    if not isinstance(source, str) or not source.strip():
        raise SideslipError(f"{where}: {label}: missing 'source' (topic.field, column or "
                            "channel name)")
    unit = entry.get("unit")
    if unit is not None:
        if not isinstance(unit, str):
            raise SideslipError(f"{where}: {label} unit must be a string such as \"deg\"")
        factor(unit, CHANNEL_UNITS[name], f"{where}: {label} unit for '{name}'")
    scale = entry.get("scale", 1.0)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or \
            not math.isfinite(scale) or scale == 0:
        raise SideslipError(f"{where}: {label} scale must be a finite non-zero number, "
                            f"got {scale!r}")
    group = entry.get("group")
    if group is not None and (isinstance(group, bool) or not isinstance(group, int)
                              or group < 0):
        raise SideslipError(f"{where}: {label} group must be an integer >= 0 (MDF data group), "
                            f"got {group!r}")
    time = entry.get("time")
    if time is not None:
        time = _choice(time, TIME_SOURCES, where, f"{label} time")
    max_gap = entry.get("max_gap")
    if max_gap is not None:
        max_gap = _positive(max_gap, where, f"{label} max_gap")
    can_channel = entry.get("channel")
    if can_channel is not None and (isinstance(can_channel, bool)
                                    or not isinstance(can_channel, (int, str))):
        raise SideslipError(f"{where}: {label} channel must be a CAN bus number or name "
                            f"(1, \"can0\"), got {can_channel!r}")
    ratio = entry.get("steering_ratio")
    if ratio is not None:
        if name != "steering_wheel":
            raise SideslipError(f"{where}: {label}: steering_ratio belongs to "
                                "[channels.steering_wheel] (the steering-wheel angle)")
        ratio = check_steering_ratio(ratio, f"{where}: {label}")
    default_interp = "previous" if name.endswith("gnss_fresh") else "linear"
    interpolation = _choice(entry.get("interpolation", default_interp), INTERPOLATIONS, where,
                            f"{label} interpolation")
    return ChannelSpec(name=name, source=source.strip(), unit=unit, scale=float(scale),
                       group=group, time=time, max_gap=max_gap, interpolation=interpolation,
                       can_channel=can_channel, steering_ratio=ratio)


def _no_unknown(table: Mapping[str, Any], known: tuple[str, ...], where: str,
                label: str) -> None:
    for key in table:
        if key not in known:
            close = difflib.get_close_matches(key, known, n=1)
            hint = f"did you mean '{close[0]}'? " if close else ""
            raise SideslipError(f"{where}: {label}unknown key '{key}' ({hint}known: "
                                f"{', '.join(known)})")


def _table(value: Any, where: str, label: str) -> None:
    if not isinstance(value, Mapping):
        raise SideslipError(f"{where}: {label} must be a table")


def _choice(value: Any, options: tuple[str, ...], where: str, label: str) -> str:
    if value not in options:
        raise SideslipError(f"{where}: {label} must be one of "
                            f"{', '.join(repr(o) for o in options)}, got {value!r}")
    return str(value)


def _positive(value: Any, where: str, label: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not (math.isfinite(value) and value > 0):
        raise SideslipError(f"{where}: {label} must be a number > 0, got {value!r}")
    return float(value)


def _resolve(base: Path, value: str) -> Path:
    p = Path(value).expanduser()
    return p if p.is_absolute() else base / p
