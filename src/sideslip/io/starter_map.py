"""A starter channel map guessed from what a log holds (``sideslip info LOG --write-map``).

Guesses, in order of trust:

1. standard ROS message types by their fields (REP 103 axes and SI units, as ISO 8855):
   ``sensor_msgs/Imu`` -> ``yaw_rate`` = ``angular_velocity.z``, ``ax``/``ay`` =
   ``linear_acceleration.x``/``.y``; ``nav_msgs/Odometry`` -> ``vx``, ``heading``, ``pos_x``,
   ``pos_y`` (and ``yaw_rate`` without an IMU); ``sensor_msgs/NavSatFix`` -> ``pos_x``/``pos_y``
   as ``.east``/``.north``; ``geometry_msgs/TwistStamped``, ``AccelStamped``;
2. names: a canonical name as is, else the words of a column, MDF channel or message field
   (``SWA_deg``, ``YawRate``, ``AccX_g``, ``WheelSpeedRL``, ``wheel_speeds[2]``,
   ``Speed_kph``), with the unit from the name's suffix or the file; a candidate whose unit
   does not fit the channel (a wheel speed in km/h) is passed over.

Every guess carries a comment saying where it came from and what to check; what cannot be
guessed (a steering ratio, the axes of a table, a required channel not found) is a ``TODO``
comment, so the file parses as it is (:func:`sideslip.io.channel_map.load_channel_map`) and
reads the log once the required channels are there.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from sideslip.io.channel_map import DEFAULT_RATE, DERIVABLE, REQUIRED, SPEED_OPTIONS
from sideslip.io.log_info import LogInfo, name_tokens, name_unit, time_column
from sideslip.io.units import dimension
from sideslip.physics.wheels import WHEELS
from sideslip.recording import CHANNEL_UNITS

#: Standard ROS types (without ``/msg/``) -> (channel, field, rank): lower rank wins.
ROS_TYPES: dict[str, tuple[tuple[str, str, int], ...]] = {
    "sensor_msgs/Imu": (("yaw_rate", "angular_velocity.z", 0), ("ax", "linear_acceleration.x", 0),
                        ("ay", "linear_acceleration.y", 0)),
    "nav_msgs/Odometry": (("vx", "twist.twist.linear.x", 0),
                          ("yaw_rate", "twist.twist.angular.z", 1),
                          ("heading", "pose.pose.orientation.yaw", 0),
                          ("pos_x", "pose.pose.position.x", 0),
                          ("pos_y", "pose.pose.position.y", 0)),
    "sensor_msgs/NavSatFix": (("pos_x", "east", 1), ("pos_y", "north", 1)),
    "geometry_msgs/TwistStamped": (("vx", "twist.linear.x", 1),
                                   ("yaw_rate", "twist.angular.z", 2)),
    "geometry_msgs/AccelStamped": (("ax", "accel.linear.x", 1), ("ay", "accel.linear.y", 1)),
}
#: Rank of a guess from a name (after every message-type guess).
_NAME_RANK = 5
#: What each canonical channel is, for the TODO lines.
_MEANING = {"steer": "road-wheel angle", "yaw_rate": "yaw rate", "ax": "longitudinal "
            "acceleration", "ay": "lateral acceleration", "vx": "longitudinal speed"}


@dataclass(frozen=True, slots=True)
class Guess:
    """One canonical channel's guessed source: where it came from, what to check."""

    channel: str
    source: str
    rank: int
    unit: str | None = None
    group: int | None = None
    about: str = ""
    todo: tuple[str, ...] = ()


def starter_map(info: LogInfo) -> str:
    """The text of a starter channel map (TOML) for the log ``info`` describes."""
    guesses = _ros_guesses(info) if info.kind == "ros" else _name_guesses(info)
    best: dict[str, Guess] = {}
    others: dict[str, list[str]] = {}
    for g in sorted(guesses, key=lambda g: g.rank):  # stable: the log's order within a rank
        if g.channel in best:
            others.setdefault(g.channel, []).append(g.source)
        else:
            best[g.channel] = g
    lines = [f"# Starter channel map for {info.path.name} ({info.format}), written by "
             "`sideslip info --write-map`.",
             "# Guessed from message types, names and units: check every entry and the TODO "
             "lines before",
             "# trusting the estimates (docs/logs.md explains each key).", "", "[input]",
             f"rate = {DEFAULT_RATE}             # estimator rate [Hz]"]
    if info.kind == "ros":
        lines.append('time = "header"          # header.stamp ("log": when it was recorded)')
    else:
        if info.kind == "can":
            lines.append(f"dbc = {json.dumps([str(p) for p in info.dbc])}"
                         + ("" if info.dbc else "  # TODO: the car's DBC file(s)"))
        lines.append('frame = "iso8855"        # TODO: "sae_j670" if y points right and z down '
                     "(ay < 0 in a left turn)")
    if info.kind == "table":
        time = time_column([e.name for e in info.entries if e.finite is not None])
        if time is None:
            lines.append('# TODO: time_column = "<the time column>" and time_unit = "s" (or '
                         "ms, us, ns)")
        elif time != ("t", "s"):
            lines += [f"time_column = {json.dumps(time[0])}",
                      f'time_unit = "{time[1]}"         # TODO: check (from the name)']
    for channel in _ordered(best):
        lines += ["", *_entry(best[channel], others.get(channel, []))]
    lines += _missing(best)
    return "\n".join(lines) + "\n"


def _ordered(best: dict[str, Guess]) -> list[str]:
    first = [*REQUIRED, *DERIVABLE, "vx", *(f"omega_{w}" for w in WHEELS)]
    return [c for c in first if c in best] + [c for c in best if c not in first]


def _entry(g: Guess, others: list[str]) -> list[str]:
    lines = [f"[channels.{g.channel}]", f"source = {json.dumps(g.source)}"]
    if g.unit is not None:
        lines.append(f"unit = {json.dumps(g.unit)}")
    if g.group is not None:
        lines.append(f"group = {g.group}")
    if g.about:
        lines.append(f"# {g.about}")
    lines += [f"# TODO: {t}" for t in g.todo]
    if others:
        lines.append(f"# other candidates: {', '.join(others)}")
    return lines


def _missing(best: dict[str, Guess]) -> list[str]:
    lines = []
    for channel in REQUIRED:
        if channel not in best:
            lines += ["", f"# TODO: required, not found: {channel} ({_MEANING[channel]}, "
                      f"{CHANNEL_UNITS[channel]}); give its source and unit:",
                      f"# [channels.{channel}]", '# source = "..."',
                      f'# unit = "{CHANNEL_UNITS[channel]}"']
    for channel in DERIVABLE:
        if channel not in best:
            lines += ["", f"# not found: {channel} ({_MEANING[channel]}, "
                      f"{CHANNEL_UNITS[channel]}); derived from the speed when absent, give its "
                      "source if the log has one:", f"# [channels.{channel}]", '# source = "..."']
    if not any(all(c in best for c in option) for option in SPEED_OPTIONS):
        lines += ["", "# TODO: required, not found: a speed, vx [m/s] or both rear wheel speeds "
                  "omega_rl and omega_rr [rad/s]:", "# [channels.vx]", '# source = "..."',
                  '# unit = "km/h"']
    return lines


def _ros_guesses(info: LogInfo) -> list[Guess]:
    out: list[Guess] = []
    for e in info.entries:
        about = f"{e.type}, {e.count} msgs" + (f", {e.rate:.0f} Hz" if e.rate else "")
        standard = ROS_TYPES.get(e.type.replace("/msg/", "/"))
        if standard is not None:
            out += [Guess(channel, f"{e.name}.{fld}", rank, unit=CHANNEL_UNITS[channel] or None,
                          about=about) for channel, fld, rank in standard
                    if any(f == fld for f, _ in e.fields) or not e.fields]
            continue
        for fld, _ in e.fields:
            name = e.name if fld == "data" else fld  # std_msgs/Float64: the topic says what
            guess = _by_name(name, name_tokens(name))
            if guess is not None:
                channel, todo = guess
                out.append(Guess(channel, e.name if fld == "data" else f"{e.name}.{fld}",
                                 _NAME_RANK, about=f"{about}; guessed from the name",
                                 todo=(*todo, f"unit? (none set means "
                                                f"{CHANNEL_UNITS[channel]}, as ROS has it)")))
    return out


def _name_guesses(info: LogInfo) -> list[Guess]:
    out: list[Guess] = []
    skip = time_column([e.name for e in info.entries]) if info.kind == "table" else None
    names = [e.name for e in info.entries]
    for e in info.entries:
        if (skip and e.name == skip[0]) or (info.kind == "table" and e.finite is None):
            continue
        guess = _by_name(e.name, name_tokens(e.name))
        if guess is None:
            continue
        channel, todo = guess
        want = CHANNEL_UNITS[channel]
        from_name = name_unit(e.name)
        stored = (e.unit or "").strip() or None
        about = [f"{e.count} samples" + (f", {e.rate:.0f} Hz" if e.rate else "")]
        if e.comment:
            about.append(f"group '{e.comment}'")
        unit: str | None = None
        if stored is not None:
            if dimension(stored) is None:
                todo = (*todo, f"unit? (the file says '{stored}', which sideslip does not know)")
            elif dimension(stored) != dimension(want):
                continue  # e.g. a wheel speed in km/h: not an angular speed
            else:
                about.append(f"unit from the file: {stored}")
        elif from_name is not None and dimension(from_name) == dimension(want):
            unit = from_name
            about.append("unit from the name")
        elif channel != e.name:  # a canonical column is SI already
            todo = (*todo, f"unit? (none set means {want})")
        group = e.group if names.count(e.name) > 1 else None
        out.append(Guess(channel, e.name, _NAME_RANK, unit=unit, group=group,
                         about="; ".join(about), todo=todo))
    return out


def _by_name(name: str, words: list[str]) -> tuple[str, tuple[str, ...]] | None:
    """(canonical channel, what to check) for a source name, or None."""
    if name in CHANNEL_UNITS and name != "gap":
        return name, ()
    w = set(words)
    speedy = w & {"speed", "speeds", "omega", "vel", "velocity", "rpm", "rate"}
    accel = any(x.startswith("acc") for x in w)
    if any(x.startswith("steer") for x in w) or "swa" in w:
        if "wheel" in w or "swa" in w:
            return "steer", ("a steering-wheel angle? set scale = 1/steering ratio (0.0625 for "
                             "16:1)",)
        return "steer", ("check it is the road-wheel angle",)
    if ("yaw" in w and w & {"rate", "vel", "velocity"}) or "yawrate" in w or \
            ("gyro" in w and "z" in w):
        return "yaw_rate", ()
    if "ax" in w or (accel and w & {"x", "long", "lon", "longitudinal"}):
        return "ax", ()
    if "ay" in w or (accel and w & {"y", "lat", "lateral"}):
        return "ay", ()
    if "wheel" in w and speedy:
        for k, wheel in enumerate(WHEELS):
            if wheel in w or {("front" if k < 2 else "rear"),
                              ("left" if k % 2 == 0 else "right")} <= w:
                return f"omega_{wheel}", ()
        index = [int(x) for x in words if x.isdigit() and int(x) < len(WHEELS)]
        if index:
            return f"omega_{WHEELS[index[-1]]}", ("element order fl, fr, rl, rr assumed: check",)
        return None
    if ("vx" in w or w & {"speed", "velocity"}) and not w & {"yaw", "angular", "wheel"}:
        return "vx", ()
    if "heading" in w:
        return "heading", ()
    return None
