"""``read(path, channels=None)``: any supported log -> Recording, through a channel map.

Formats, by path:

=================================  =========================================================
``.csv``, ``.parquet``, ``.pq``    tables; without a map the canonical reader
                                   (:func:`sideslip.io.tables.read_recording`)
``.bag``                           ROS 1 bag (:mod:`sideslip.io.ros`)
folder with ``metadata.yaml``,     ROS 2 bag, sqlite3 or MCAP storage
``.db3``, ``.mcap``
``.mf4``, ``.mdf``, ``.dat``       ASAM MDF (:mod:`sideslip.io.mdf`)
``.blf``, ``.asc``, ``.log``,      raw CAN bus logs decoded with the map's DBC
``.trc``; ``.mf4`` with a DBC      (:mod:`sideslip.io.can`)
=================================  =========================================================

With a map, each channel is converted to SI (``unit``), multiplied by ``scale``, turned into
ISO 8855 axes (``frame``), resampled onto ``[input] rate`` over the overlap of the required
channels, and a ``gap`` channel is added (:mod:`sideslip.io.resample`). ROS times are shifted so
that the recording starts at t = 0; ``metadata["time_offset"]`` holds the Unix time [s] of t = 0
(writers put it back). The plausibility checks (:mod:`sideslip.io.plausibility`) run on every
recording read; their warnings are emitted and kept in ``metadata["warnings"]``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.io.channel_map import (
    DERIVABLE,
    REQUIRED,
    SAE_FLIPPED,
    SPEED_OPTIONS,
    ChannelMap,
    load_channel_map,
    parse_channel_map,
)
from sideslip.io.plausibility import check, check_time, warn_all
from sideslip.io.progress import progress_bar
from sideslip.io.resample import Signal, resample
from sideslip.io.units import UNITS, factor
from sideslip.recording import CHANNEL_UNITS, Recording
from sideslip.timebase import renormalise_quaternion

TABLE_SUFFIXES = (".csv", ".parquet", ".pq")


def log_kind(path: Path, dbc: bool = False) -> str:
    """``"table"``, ``"ros"``, ``"mdf"`` or ``"can"`` for a log path (an ``.mf4`` is a CAN
    bus log when the map names a DBC, ``dbc``); a one-line error otherwise."""
    from sideslip.io.can import CAN_SUFFIXES
    from sideslip.io.mdf import MDF_SUFFIXES
    from sideslip.io.ros import is_ros_path

    suffix = path.suffix.lower()
    if suffix in TABLE_SUFFIXES:
        return "table"
    if suffix in CAN_SUFFIXES or (dbc and suffix == ".mf4"):
        return "can"
    if suffix in MDF_SUFFIXES:
        return "mdf"
    if is_ros_path(path):
        return "ros"
    if not path.exists():
        raise SideslipError(f"{path}: file not found")
    kind = suffix or ("(a folder that is not a rosbag2)" if path.is_dir() else "(no extension)")
    raise SideslipError(f"{path}: unsupported log type '{kind}' (use .csv, .parquet, .bag, "
                        ".db3, .mcap, a rosbag2 folder, .mf4 or .mdf; CAN logs .blf, .asc, "
                        ".log, .trc with a DBC)")


def read(path: str | Path, channels: str | Path | ChannelMap | Mapping[str, Any] | None = None,
         *, progress: bool = False) -> Recording:
    """Read a log into a :class:`Recording` in canonical channels.

    Parameters
    ----------
    path : str or Path
        The log: CSV, Parquet, ROS 1 ``.bag``, ROS 2 bag (folder, ``.db3``, ``.mcap``), MDF.
    channels : str, Path, ChannelMap or dict, optional
        The channel map (TOML file, parsed map, or the TOML as a dict). Needed for ROS and MDF;
        for CSV/Parquet without a map the columns must already be canonical.
    progress : bool
        Draw a progress bar on stderr while reading.

    Returns
    -------
    Recording
        With a map: the mapped channels on a uniform time base at the map's rate plus ``gap``;
        ``metadata`` holds ``source_format``, ``time_offset`` [s], ``input`` (per channel:
        source, samples, rate, gap samples), ``notes`` and ``warnings``.

    Raises
    ------
    SideslipError
        Unreadable log, a bad map, a source the log does not have (the message lists what it
        has), required channels missing or not overlapping.
    """
    path = Path(path)
    cmap = _as_map(channels)
    kind = log_kind(path, dbc=bool(cmap and cmap.dbc))
    if kind == "table" and cmap is None:
        from sideslip.io.tables import read_recording

        return _checked(read_recording(path))
    with progress_bar(progress) as bar:
        if kind == "ros":
            from sideslip.io.ros import read_ros

            signals, info = read_ros(path, cmap, bar)
        elif kind == "mdf":
            from sideslip.io.mdf import read_mdf

            signals, info = read_mdf(path, cmap, bar)
        elif kind == "can":
            from sideslip.io.can import read_can

            signals, info = read_can(path, _can_map(path, cmap), bar)
        else:
            assert cmap is not None
            signals, info = _read_table(path, cmap)
    assert cmap is not None
    return _assemble(path, cmap, signals, info)


def _can_map(path: Path, cmap: ChannelMap | None) -> ChannelMap:
    """The map of a CAN log, which must name its DBC."""
    if cmap is None or not cmap.dbc:
        raise SideslipError(f"{path}: a CAN log needs a channel map with [input] dbc = "
                            "\"car.dbc\" and sources 'MESSAGE.SIGNAL' (--channels map.toml, "
                            "see docs/logs.md)")
    return cmap


def _as_map(channels: str | Path | ChannelMap | Mapping[str, Any] | None) -> ChannelMap | None:
    if channels is None or isinstance(channels, ChannelMap):
        return channels
    if isinstance(channels, Mapping):
        return parse_channel_map(channels)
    return load_channel_map(channels)


def _checked(rec: Recording, extra: list[str] | None = None) -> Recording:
    found = [*(extra or []), *check(rec)]
    warn_all(found, rec.source)
    earlier = list(rec.metadata.get("warnings", []))  # repairs of the canonical reader
    return Recording(t=rec.t, channels=rec.channels, units=rec.units,
                     metadata={**rec.metadata, "warnings": [*earlier, *found]},
                     source=rec.source)


def _read_table(path: Path, cmap: ChannelMap) -> tuple[list[Signal], dict[str, Any]]:
    from sideslip.io.tables import read_frame

    frame, extra = read_frame(path, cmap.separator, cmap.decimal)
    columns = [str(c) for c in frame.columns]
    offers = "columns: " + ", ".join(columns)
    cmap.require_estimator_inputs(offers)
    if cmap.time_column not in frame.columns:
        raise SideslipError(f"{cmap.path}: {cmap.time_entry} '{cmap.time_column}' is not a "
                            f"column of {path.name} ({offers})")
    t = frame[cmap.time_column].to_numpy(dtype=float) * factor(cmap.time_unit, "s",
                                                                f"{cmap.path}: time unit")
    stored_units = dict(extra.get("units", {}))
    signals = []
    for spec in cmap.channels.values():
        if spec.source not in frame.columns:
            raise SideslipError(f"{cmap.path}: {spec.entry} source '{spec.source}': no column "
                                f"'{spec.source}' in {path.name} ({offers})")
        signals.append(Signal(name=spec.name, t=t, values=frame[spec.source].to_numpy(dtype=float),
                              source=spec.source, max_gap=spec.max_gap,
                              interpolation=spec.interpolation))
    units = {spec.name: stored_units[spec.source] for spec in cmap.channels.values()
             if spec.source in stored_units}
    return signals, {"format": path.suffix.lower().lstrip("."), "units": units,
                     "notes": list(extra.get("notes", []))}


def _assemble(path: Path, cmap: ChannelMap, signals: list[Signal],
              info: dict[str, Any]) -> Recording:
    notes: list[str] = list(info.get("notes", []))
    raw_warnings: list[str] = []
    dirt: dict[str, dict[str, int]] = {"backwards": {}, "repeated": {}, "nonfinite": {}}
    file_units: dict[str, str] = info.get("units", {})
    converted: list[Signal] = []
    for sig in signals:
        unit = channel_unit(cmap, sig.name, file_units.get(sig.name, ""), notes)
        values = to_canonical(cmap, sig.name, unit, sig.values)
        raw_warnings += check_time(np.asarray(sig.t), f"{sig.name} ({sig.source}) time")
        _count_dirt(sig.name, np.asarray(sig.t, dtype=float), np.asarray(values, dtype=float),
                    dirt)
        converted.append(Signal(name=sig.name, t=sig.t, values=values, source=sig.source,
                                max_gap=sig.max_gap, interpolation=sig.interpolation))
    required = [*REQUIRED, "steering_wheel", *DERIVABLE,
                *(n for opt in SPEED_OPTIONS for n in opt)]
    res = resample(converted, rate=cmap.rate, max_gap=cmap.max_gap, required=required,
                   where=str(path))
    channels = dict(res.channels)
    renormalise_quaternion(channels)
    t = res.t
    time_offset = 0.0
    if "time_origin_ns" in info:  # ROS: Unix times, start the recording at 0
        time_offset = info["time_origin_ns"] * 1e-9 + float(t[0])
        t = t - t[0]
    # one warning per kind of timing problem is enough
    raw_warnings = list(dict.fromkeys(raw_warnings))[:3] + _dirt_warnings(dirt)
    metadata = {
        "source_format": info.get("format"),
        "time_offset": time_offset,
        "rate": cmap.rate,
        "channel_map": cmap.to_dict(),
        "input": res.info,
        "gap_fraction": float(np.mean(channels["gap"])),
        "notes": notes,
    }
    if info.get("start_time"):
        metadata["start_time"] = info["start_time"]
    wheel = cmap.channels.get("steering_wheel")
    if wheel is not None and wheel.steering_ratio is not None:
        metadata["steering_ratio"] = wheel.steering_ratio
    rec = Recording(t=t, channels=channels, metadata=metadata, source=str(path))
    return _checked(rec, raw_warnings)


def channel_unit(cmap: ChannelMap, name: str, stored: str, notes: list[str]) -> str:
    """The unit of a channel's values as read: the map's ``unit``, else the log's own
    (``stored``, "" when it has none), else the canonical unit; a note in ``notes`` where the
    map and the log disagree."""
    spec = cmap.channels[name]
    stored = stored.strip()
    if spec.unit is None:
        if stored and stored not in UNITS:
            raise SideslipError(f"{cmap.path}: {spec.entry}: the log gives unit '{stored}' for "
                                f"'{spec.source}', which sideslip does not know; set unit in "
                                "the map")
        return stored if stored else CHANNEL_UNITS[name]
    if stored and stored in UNITS and stored != spec.unit and UNITS[stored] != UNITS[spec.unit]:
        notes.append(f"{name}: the map says unit '{spec.unit}', the log says '{stored}'; the "
                     "map is used")
    return spec.unit


def to_canonical(cmap: ChannelMap, name: str, unit: str,
                 values: NDArray[np.float64]) -> NDArray[np.float64]:
    """A channel's values in ``unit`` (:func:`channel_unit`) in SI, times the map's ``scale``,
    in ISO 8855 axes (a ``sae_j670`` map flips the channels of :data:`SAE_FLIPPED`)."""
    spec = cmap.channels[name]
    out = values * factor(unit, CHANNEL_UNITS[name], f"{cmap.path}: {spec.entry} unit for "
                                                     f"'{name}'")
    out = out * spec.scale
    return -out if cmap.frame == "sae_j670" and name in SAE_FLIPPED else out


def _count_dirt(name: str, t: np.ndarray, values: np.ndarray,
                dirt: dict[str, dict[str, int]]) -> None:
    """Count what :func:`sideslip.io.resample.clean` will repair in one signal."""
    finite_t = t[np.isfinite(t)]
    backwards = int(np.sum(np.diff(finite_t) < 0))
    repeated = int(np.sum(np.diff(np.sort(finite_t)) == 0))
    nonfinite = int(np.sum(~(np.isfinite(t) & np.isfinite(values))))
    for kind, count in (("backwards", backwards), ("repeated", repeated),
                        ("nonfinite", nonfinite)):
        if count:
            dirt[kind][name] = count


def _dirt_warnings(dirt: dict[str, dict[str, int]]) -> list[str]:
    """One warning per kind of repair the resampler made, listing the channels."""
    text = {
        "backwards": "time stamps out of order (sorted before resampling)",
        "repeated": "repeated time stamps (the last sample of each kept)",
        "nonfinite": "NaN/inf samples dropped as holes (interpolated across; holes longer than "
                     "the gap threshold are flagged gap = 1)",
    }
    out = []
    for kind, counts in dirt.items():
        if counts:
            listed = ", ".join(f"{name} ({count})" for name, count in counts.items())
            out.append(f"{text[kind]}: {listed}")
    return out
