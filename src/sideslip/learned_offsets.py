"""The online offsets (:mod:`sideslip.estimators.offsets`) of a recording: learned over the
whole log once, removed from its channels sample by sample (each sample the value learned up
to it), and said in one note, the estimates' columns and metadata (docs/offsets.md).

``offsets="online"`` learns the steer offset, yaw-rate bias and a_y offset a sensors file does
not give (a given value always wins, 0 included); ``"off"`` learns none.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sideslip.errors import SideslipError
from sideslip.estimators.filter_io import availability
from sideslip.estimators.gnss import pose_track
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
    return availability(recording)[:, [Output.YAW_RATE, Output.VX, Output.AY]].all(axis=1)


def learn(recording: Recording, vehicle: VehicleParams, noise: NoiseSpec, speed: Array,
          sensors: Sensors | None) -> LearnedOffsets | None:
    """The learner over ``recording`` (offsets a sensors file gives are not learned); None
    when every offset is given or the log is too short for one window."""
    given = set(sensors.given_biases) if sensors is not None else set()
    wanted = tuple(key not in given for key in SENSOR_KEYS)
    if not any(wanted) or len(recording) < 2:
        return None
    t = np.asarray(recording.t)
    dt = float(np.median(np.diff(t)))
    track = pose_track(recording)
    return learn_offsets(t, speed, np.asarray(recording["steer"]),
                         np.asarray(recording["yaw_rate"]), np.asarray(recording["ay"]),
                         usable(recording), None if track is None else track.heading,
                         None if track is None else track.heading_fresh,
                         offset_params(vehicle, noise, dt),
                         (wanted[0], wanted[1], wanted[2]))


def remove(recording: Recording, found: LearnedOffsets) -> Recording:
    """``recording`` with the applied offsets subtracted from their channels."""
    changed = {channel: np.asarray(recording[channel]) - found.applied[:, i]
               for i, (_, channel, _) in enumerate(OFFSETS) if found.applied[:, i].any()}
    return recording.with_channels(changed) if changed else recording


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


def columns(found: LearnedOffsets, rows: slice) -> dict[str, Array]:
    """The estimates' columns of samples ``rows``: each offset's estimate and its std after
    the samples up to each (SI; what is applied: :func:`metadata`, the module docstring)."""
    out: dict[str, Array] = {}
    for i, (name, _, _) in enumerate(OFFSETS):
        out[name] = found.value[rows, i]
        out[f"{name}_std"] = found.std[rows, i]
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
