"""A car's sensor description (``--sensors FILE``): what a user knows about the sensors and the
log does not say.

A TOML file with one ``[sensors]`` table, every key optional, SI units (radians)::

    [sensors]
    accel_std = 0.3              # white noise of ax, ay [m/s^2]
    gyro_std = 0.002             # of the yaw rate [rad/s]
    steer_std = 0.001            # of the road-wheel angle [rad]
    wheel_speed_std = 0.05       # of each wheel speed [rad/s]
    position_std = 0.02          # of the GNSS position [m]
    heading_std = 0.002          # of the heading [rad]
    steer_bias = 0.0087          # constant offsets the log carries, subtracted before the
    gyro_bias = 0.0              # filter: [rad], [rad/s], [m/s^2]
    accel_bias_x = 0.0
    accel_bias_y = 0.2
    imu_position = [0.5, 0.0, 0.3]   # accelerometers relative to the CG, body axes [m]
    gravity_in_accel = true      # the accelerometers feel gravity through roll and pitch

A noise level given here is used as it is; one not given is estimated from the log
(:func:`sideslip.sensor_noise.noise_from_log`). An offset given here (0 included) is removed as
it is; a steer, yaw-rate or a_y offset not given is learned online
(:mod:`sideslip.estimators.offsets`, unless ``offsets="off"``). What the estimator does with the
rest: :mod:`sideslip.sensor_frame`.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from sideslip.errors import SideslipError
from sideslip.params.noise import NoiseSpec

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

#: The noise levels a sensors file may give (the NoiseSpec fields of the same name).
NOISE_KEYS = ("accel_std", "gyro_std", "steer_std", "wheel_speed_std", "position_std",
              "heading_std")
#: The constant offsets a sensors file may give.
BIAS_KEYS = ("steer_bias", "gyro_bias", "accel_bias_x", "accel_bias_y")


@dataclass(frozen=True, slots=True, kw_only=True)
class Sensors:
    """A sensor description (module docstring). None: not given.

    Parameters
    ----------
    accel_std, gyro_std, steer_std, wheel_speed_std, position_std, heading_std : float or None
        White-noise standard deviations [m/s^2], [rad/s], [rad], [rad/s], [m], [rad].
    steer_bias, gyro_bias, accel_bias_x, accel_bias_y : float or None
        Constant offsets in the log's channels [rad], [rad/s], [m/s^2]. Not given: 0 for
        ``accel_bias_x``; the others learned online where the estimate is asked to
        (:mod:`sideslip.estimators.offsets`), 0 otherwise.
    imu_position : tuple of 3 float
        The accelerometers' position relative to the CG in body axes (x forward, y left, z up)
        [m] (default: at the CG).
    gravity_in_accel : bool
        The accelerometers read gravity through body roll and pitch (a strapdown IMU).
    source : str
        Where the description came from (for messages).
    """

    accel_std: float | None = None
    gyro_std: float | None = None
    steer_std: float | None = None
    wheel_speed_std: float | None = None
    position_std: float | None = None
    heading_std: float | None = None
    steer_bias: float | None = None
    gyro_bias: float | None = None
    accel_bias_x: float | None = None
    accel_bias_y: float | None = None
    imu_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gravity_in_accel: bool = False
    source: str = "sensors"

    def noise(self, estimated: NoiseSpec) -> NoiseSpec:
        """``estimated`` (the log's own levels) with the levels this description gives."""
        given = {k: getattr(self, k) for k in NOISE_KEYS if getattr(self, k) is not None}
        return replace(estimated, **given)

    @property
    def given_biases(self) -> tuple[str, ...]:
        """The offsets this description gives (a given 0 included)."""
        return tuple(k for k in BIAS_KEYS if getattr(self, k) is not None)

    @property
    def given_noise(self) -> tuple[str, ...]:
        """The noise levels this description gives."""
        return tuple(k for k in NOISE_KEYS if getattr(self, k) is not None)


def _number(value: Any, key: str, where: str, *, positive: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SideslipError(f"{where}: [sensors] {key} must be a finite number, got {value!r}")
    if positive and value < 0:
        raise SideslipError(f"{where}: [sensors] {key} must be >= 0, got {value!r}")
    return float(value)


def sensors_from_dict(data: dict[str, Any], where: str = "sensors") -> Sensors:
    """A :class:`Sensors` from the parsed TOML ``data`` (a ``[sensors]`` table)."""
    if set(data) != {"sensors"} or not isinstance(data["sensors"], dict):
        raise SideslipError(f"{where}: expected one [sensors] table, got "
                            f"{', '.join(map(str, data)) or 'nothing'}")
    table = data["sensors"]
    known = {f.name for f in fields(Sensors)} - {"source"}
    unknown = sorted(set(table) - known)
    if unknown:
        raise SideslipError(f"{where}: [sensors] unknown key '{unknown[0]}' (known: "
                            f"{', '.join(sorted(known))})")
    values: dict[str, Any] = {"source": where}
    for key in NOISE_KEYS:
        if key in table:
            values[key] = _number(table[key], key, where, positive=True)
    for key in BIAS_KEYS:
        if key in table:
            values[key] = _number(table[key], key, where, positive=False)
    if "imu_position" in table:
        pos = table["imu_position"]
        if not isinstance(pos, list) or len(pos) != 3:
            raise SideslipError(f"{where}: [sensors] imu_position must be [x, y, z] in metres "
                                f"from the CG, got {pos!r}")
        values["imu_position"] = tuple(_number(p, "imu_position", where, positive=False)
                                       for p in pos)
    if "gravity_in_accel" in table:
        if not isinstance(table["gravity_in_accel"], bool):
            raise SideslipError(f"{where}: [sensors] gravity_in_accel must be true or false")
        values["gravity_in_accel"] = table["gravity_in_accel"]
    return Sensors(**values)


def load_sensors(source: str | Path | Sensors) -> Sensors:
    """Read a sensors file (module docstring); a :class:`Sensors` is returned unchanged.

    Raises
    ------
    SideslipError
        One line naming the file and the key.
    """
    if isinstance(source, Sensors):
        return source
    path = Path(source)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SideslipError(f"{path}: cannot read the sensors file ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SideslipError(f"{path}: not valid TOML ({exc})") from None
    return sensors_from_dict(data, str(path))
