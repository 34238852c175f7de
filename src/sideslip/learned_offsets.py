"""The online offsets (:mod:`sideslip.estimators.offsets`) of a recording: learned over the
whole log once, removed from its channels sample by sample (each sample the value learned up
to it), and said in one note, the estimates' columns and metadata (docs/offsets.md).

``offsets="online"`` learns the steer offset, yaw-rate bias and a_y offset a sensors file does
not give (a given value always wins, 0 included); ``"off"`` learns none.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.estimators.filter_io import availability
from sideslip.estimators.gnss import pose_track
from sideslip.estimators.offset_stream import OffsetStream
from sideslip.estimators.offsets import (
    DETERMINED,
    LIMIT,
    OFFSETS,
    PRIOR_STD,
    LearnedOffsets,
    learn_offsets,
    offset_params,
)
from sideslip.estimators.state import Output
from sideslip.methods import OFFSET_MODES
from sideslip.params.noise import NoiseSpec
from sideslip.params.sensors import Sensors
from sideslip.params.vehicle import VehicleParams
from sideslip.recording import Recording

Array = NDArray[np.float64]

#: The sensors-file key of each offset, in :data:`~sideslip.estimators.offsets.OFFSETS` order.
SENSOR_KEYS = ("steer_bias", "gyro_bias", "accel_bias_y")
#: How each offset is shown in the note: label, unit, scale from SI.
_SHOWN = (("steer offset", "deg", math.degrees(1.0)),
          ("yaw-rate bias", "deg/s", math.degrees(1.0)), ("ay offset", "m/s^2", 1.0))


def check_mode(offsets: str) -> str:
    """``offsets`` if it is a mode of :data:`OFFSET_MODES`; a one-line error otherwise."""
    if offsets not in OFFSET_MODES:
        raise SideslipError(f"offsets must be one of {', '.join(OFFSET_MODES)}, got {offsets!r}")
    return offsets


def usable(recording: Recording) -> NDArray[np.bool_]:
    """The samples whose yaw rate, speed and a_y the filters take as measured
    (:func:`~sideslip.estimators.filter_io.availability`; steer's loss is a ``gap``, which
    masks them all)."""
    outputs = availability(recording)[:, [Output.YAW_RATE, Output.VX, Output.AY]]
    return np.asarray(outputs.all(axis=1))


def wanted(sensors: Sensors | None) -> tuple[bool, bool, bool]:
    """The offsets to learn: those ``sensors`` does not give (a given value always wins)."""
    given = set(sensors.given_biases) if sensors is not None else set()
    steer, gyro, accel = (key not in given for key in SENSOR_KEYS)
    return steer, gyro, accel


def inputs(recording: Recording, speed: Array
           ) -> tuple[Array, Array, Array, Array, Array, NDArray[np.bool_], Array | None,
                      NDArray[np.bool_] | None]:
    """The learner's arrays of ``recording`` (the arguments of
    :func:`~sideslip.estimators.offsets.learn_offsets` but the parameters): t, ``speed``
    [m/s], steer, yaw rate, a_y, the usable samples and the pose's heading and its fresh fixes
    (None without a pose)."""
    track = pose_track(recording)
    return (np.asarray(recording.t), speed, np.asarray(recording["steer"]),
            np.asarray(recording["yaw_rate"]), np.asarray(recording["ay"]), usable(recording),
            None if track is None else track.heading,
            None if track is None else track.heading_fresh)


def learn(recording: Recording, vehicle: VehicleParams, noise: NoiseSpec, speed: Array,
          sensors: Sensors | None) -> LearnedOffsets | None:
    """The learner over ``recording`` (offsets a sensors file gives are not learned); None
    when every offset is given or the log is too short for one window."""
    learned = wanted(sensors)
    if not any(learned) or len(recording) < 2:
        return None
    dt = float(np.median(np.diff(recording.t)))
    return learn_offsets(*inputs(recording, speed), offset_params(vehicle, noise, dt), learned)


def stream(vehicle: VehicleParams, noise: NoiseSpec, dt: float, sensors: Sensors | None
           ) -> OffsetStream | None:
    """The learner sample by sample at step ``dt`` [s] (the live path); None when every
    offset is given."""
    learned = wanted(sensors)
    return OffsetStream(offset_params(vehicle, noise, dt), learned) if any(learned) else None


def push_last(learner: OffsetStream, window: Recording, speed: Array) -> None:
    """Give ``learner`` the last sample of ``window`` (a live step's samples, ``speed`` its
    measured speed [m/s]), taken as :func:`learn` takes a log's."""
    t, v, steer, yaw_rate, ay, ok, heading, fresh = inputs(window, speed)
    learner.push(float(t[-1]), float(v[-1]), float(steer[-1]), float(yaw_rate[-1]),
                 float(ay[-1]), bool(ok[-1]), math.nan if heading is None else float(heading[-1]),
                 False if fresh is None else bool(fresh[-1]))


def subtract(channels: Mapping[str, Any], applied: Array) -> dict[str, Any]:
    """The offset channels of ``channels`` (arrays of a log, or one live sample's floats)
    with the offsets ``applied`` ([..., 3], :data:`OFFSETS` order) subtracted."""
    return {channel: channels[channel] - applied[..., i]
            for i, (_, channel, _) in enumerate(OFFSETS)}


def remove(recording: Recording, found: LearnedOffsets) -> Recording:
    """``recording`` with the applied offsets subtracted from their channels."""
    return recording.with_channels(subtract(recording.channels, found.applied)) \
        if found.applied.any() else recording


def note(found: LearnedOffsets) -> str:
    """One line: each offset's final estimate, its 2-sigma band, its std against the prior's
    (near 100 %: the log did not determine it, and the estimate stays near 0) and whether it
    is applied at the end, or where it left its validity range."""
    parts = []
    for i, (label, unit, scale) in enumerate(_SHOWN):
        if not found.learned[i]:
            parts.append(f"{label} from the sensors file")
            continue
        value, std = found.value[-1, i] * scale, found.std[-1, i] * scale
        text = f"{label} {value:+.3g} +- {2 * std:.2g} {unit} (2 sigma)"
        text += f", std {found.std[-1, i] / PRIOR_STD[i]:.0%} of its prior's"
        text += ", applied" if found.applied[-1, i] else ", not applied"
        if found.stopped == i:
            text += (f": beyond its validity range +-{LIMIT[i] * scale:.3g} {unit} at "
                     f"t = {found.stopped_at:.1f} s, refused")
        parts.append(text)
    if found.stopped >= 0:
        parts.append("the learner stopped there: nothing is applied after it")
    return "offsets learned online: " + "; ".join(parts)


def columns(value: Array, std: Array) -> dict[str, Array]:
    """The estimates' columns of the samples whose offsets' estimates and std after the
    samples up to each are ``value`` and ``std`` ([n, 3], :data:`OFFSETS` order; SI; what is
    applied: :func:`metadata`, the module docstring)."""
    out: dict[str, Array] = {}
    for i, (name, _, _) in enumerate(OFFSETS):
        out[name] = np.array(value[:, i])
        out[f"{name}_std"] = np.array(std[:, i])
    return out


def metadata(found: LearnedOffsets, t: Array) -> dict[str, Any]:
    """The estimates' ``metadata["offsets"]``: per offset the final estimate and std (SI), the
    time from which its std is below :data:`DETERMINED` of its prior's (None: never) and
    whether it was learned; the one-line :func:`note`; the pseudo-measurements taken; where
    the learner stopped."""
    per: dict[str, Any] = {}
    for i, (name, _, unit) in enumerate(OFFSETS):
        sure = np.flatnonzero(found.std[:, i] < DETERMINED * PRIOR_STD[i])
        per[name] = {"value": float(found.value[-1, i]), "std": float(found.std[-1, i]),
                     "unit": unit, "learned": found.learned[i],
                     "determined_from": float(t[sure[0]]) if sure.size else None}
    return {"mode": "online", **per, "note": note(found), "windows_used": found.windows_used,
            "stopped": OFFSETS[found.stopped][0] if found.stopped >= 0 else None,
            "stopped_at": found.stopped_at if found.stopped >= 0 else None}
