"""Recording: a time base, named channels with units, and metadata, validated once.

Canonical channels (SI units, ISO 8855 axes: x forward, y left, z up, yaw counter-clockwise):

========================  ========  =====================================================
name                      unit      meaning
========================  ========  =====================================================
t                         s         time base, strictly increasing
steer                     rad       road-wheel steer angle (not the steering-wheel angle)
yaw_rate                  rad/s     gyro about z
ax, ay                    m/s^2     accelerometer in body axes
omega_fl ... omega_rr     rad/s     wheel angular speeds
vx                        m/s       direct longitudinal speed (optional)
pos_x, pos_y              m         local east / north position of the CG
heading                   rad       yaw angle psi from east, counter-clockwise
quat_w ... quat_z         -         orientation quaternion (body to local ENU)
gnss_fresh                -         1 where pos/heading carry a new fix, 0 where held
gap                       -         1 where a log's channel had a hole longer than max_gap
avail_yaw_rate ... _ay    -         0 where that sensor's sample is unusable (stuck, dropped);
                                    also avail_vx, avail_ax (read by the EKF's output mask)
true_*                    (as above) truth from a simulator; also true_roll, true_pitch
                                    [rad], true_roll_rate, true_pitch_rate [rad/s],
                                    true_yaw_acc, true_roll_acc, true_pitch_acc [rad/s^2]
========================  ========  =====================================================
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sideslip.errors import SideslipError
from sideslip.physics.wheels import WHEELS

if TYPE_CHECKING:
    import pandas as pd

_BASE_UNITS: dict[str, str] = {
    "steer": "rad",
    "steering_wheel": "rad",
    "yaw_rate": "rad/s",
    "ax": "m/s^2",
    "ay": "m/s^2",
    "vx": "m/s",
    "vy": "m/s",
    "pos_x": "m",
    "pos_y": "m",
    "heading": "rad",
    "quat_w": "-",
    "quat_x": "-",
    "quat_y": "-",
    "quat_z": "-",
    "gnss_fresh": "-",
    "beta": "rad",
    "roll": "rad",
    "pitch": "rad",
    "roll_rate": "rad/s",
    "pitch_rate": "rad/s",
    "yaw_acc": "rad/s^2",
    "roll_acc": "rad/s^2",
    "pitch_acc": "rad/s^2",
    **{f"omega_{w}": "rad/s" for w in WHEELS},
    **{f"fx_{w}": "N" for w in WHEELS},
    **{f"fy_{w}": "N" for w in WHEELS},
    **{f"fz_{w}": "N" for w in WHEELS},
    **{f"alpha_{w}": "rad" for w in WHEELS},
    **{f"kappa_{w}": "-" for w in WHEELS},
}

#: Unit of every canonical channel; ``true_<name>`` carries the unit of ``<name>``.
CHANNEL_UNITS: Mapping[str, str] = MappingProxyType(
    {**_BASE_UNITS, **{f"true_{k}": v for k, v in _BASE_UNITS.items()}, "gap": "-",
     "avail_yaw_rate": "-", "avail_vx": "-", "avail_ax": "-", "avail_ay": "-"}
)

#: Channels an estimator needs in every log.
REQUIRED_CHANNELS: tuple[str, ...] = ("steer", "yaw_rate", "ax", "ay")

#: Where an unusable sample of a sensor channel is marked: ``(flag channel, value)``. ``steer``
#: (or the ``steering_wheel`` angle it is made from) is an input with no measurement of its own,
#: so its loss is a ``gap``; ``vx`` and the rear wheel speeds are the measured Vx.
SENSOR_FLAGS: Mapping[str, tuple[str, float]] = MappingProxyType({
    "steer": ("gap", 1.0),
    "steering_wheel": ("gap", 1.0),
    "yaw_rate": ("avail_yaw_rate", 0.0),
    "ax": ("avail_ax", 0.0),
    "ay": ("avail_ay", 0.0),
    "vx": ("avail_vx", 0.0),
    "omega_rl": ("avail_vx", 0.0),
    "omega_rr": ("avail_vx", 0.0),
})
#: Flag channels and the value that marks a sample unusable.
FLAG_CHANNELS: Mapping[str, float] = MappingProxyType({
    "gap": 1.0, "avail_yaw_rate": 0.0, "avail_vx": 0.0, "avail_ax": 0.0, "avail_ay": 0.0})


@dataclass(frozen=True)
class Recording:
    """Time-stamped channels of one run, validated at construction.

    Parameters
    ----------
    t : array_like, shape (n,)
        Time [s], finite and strictly increasing, n >= 1.
    channels : mapping of str to array_like, shape (n,)
        Channel values in SI units. Canonical names (:data:`CHANNEL_UNITS`) take their canonical
        unit; any other name must be given a unit in ``units``.
    units : mapping of str to str, optional
        Units of non-canonical channels. A unit given for a canonical channel must match it.
    metadata : mapping, optional
        Free-form JSON-able information (vehicle, maneuver, seed, noise ...).
    source : str
        Where the data came from (a file path); named in error messages.

    Raises
    ------
    SideslipError
        One line naming the source, the channel and the problem (length, NaN/inf, time order,
        missing unit).
    """

    t: NDArray[np.float64]
    channels: Mapping[str, NDArray[np.float64]]
    units: Mapping[str, str] = field(default_factory=dict)
    metadata: Mapping[str, Any] = field(default_factory=dict)
    source: str = "recording"

    def __post_init__(self) -> None:
        where = self.source
        t = _as_column(self.t, where, "t")
        if t.size == 0:
            raise SideslipError(f"{where}: no samples")
        dt = np.diff(t)
        if np.any(dt <= 0):
            k = int(np.argmax(dt <= 0)) + 1
            what = "repeats" if dt[k - 1] == 0 else "goes backwards"
            raise SideslipError(f"{where}: channel 't': time {what} at sample {k} "
                                f"({float(t[k - 1])!r} s -> {float(t[k])!r} s)")
        chans: dict[str, NDArray[np.float64]] = {}
        units: dict[str, str] = {}
        for name, values in self.channels.items():
            if name == "t":
                continue
            col = _as_column(values, where, name)
            if col.shape != t.shape:
                raise SideslipError(f"{where}: channel '{name}' has {col.size} samples, "
                                    f"time has {t.size}")
            col.setflags(write=False)
            chans[name] = col
            units[name] = _unit_of(name, self.units, where)
        t.setflags(write=False)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "channels", MappingProxyType(chans))
        object.__setattr__(self, "units", MappingProxyType(units))
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))

    # --- access -----------------------------------------------------------------------------
    def __getitem__(self, name: str) -> NDArray[np.float64]:
        if name == "t":
            return self.t
        try:
            return self.channels[name]
        except KeyError:
            raise SideslipError(f"{self.source}: missing channel '{name}' "
                                f"(has: {', '.join(self.names) or 'none'})") from None

    def __contains__(self, name: object) -> bool:
        return name == "t" or name in self.channels

    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def names(self) -> list[str]:
        """Channel names, in insertion order (without ``t``)."""
        return list(self.channels)

    def has(self, *names: str) -> bool:
        """True when every one of ``names`` is a channel."""
        return all(n in self for n in names)

    def require(self, names: Iterable[str]) -> None:
        """Raise a one-line :class:`SideslipError` naming the first missing channel."""
        for name in names:
            self[name]

    @property
    def duration(self) -> float:
        """t[-1] - t[0] [s]."""
        return float(self.t[-1] - self.t[0])

    @property
    def rate(self) -> float:
        """Median sample rate [Hz] (0 for a single sample)."""
        return float(1.0 / np.median(np.diff(self.t))) if self.t.size > 1 else 0.0

    # --- derived recordings -----------------------------------------------------------------
    def with_channels(self, channels: Mapping[str, ArrayLike],
                      units: Mapping[str, str] | None = None) -> Recording:
        """A new recording with channels added or replaced."""
        return Recording(t=self.t, channels={**self.channels, **_as_float(channels)},
                         units={**self.units, **(units or {})}, metadata=self.metadata,
                         source=self.source)

    def with_checked_channels(self, channels: Mapping[str, NDArray[np.float64]]) -> Recording:
        """A copy with ``channels`` (canonical names of channels it has, finite float arrays
        of its length, checked by the caller) replaced, without the constructor's checks: the
        few-sample windows of :class:`sideslip.online.OnlineEstimator`, as :meth:`of_checked`."""
        for col in channels.values():
            col.setflags(write=False)
        rec = object.__new__(Recording)
        for name in ("t", "units", "metadata", "source"):
            object.__setattr__(rec, name, getattr(self, name))
        object.__setattr__(rec, "channels", MappingProxyType({**self.channels, **channels}))
        return rec

    def select(self, names: Iterable[str]) -> Recording:
        """A new recording with only ``names`` (missing ones are an error)."""
        names = list(names)
        self.require(names)
        return Recording(t=self.t, channels={n: self.channels[n] for n in names},
                         units={n: self.units[n] for n in names}, metadata=self.metadata,
                         source=self.source)

    def without_truth(self) -> Recording:
        """The sensor channels only: what a real car's log would hold."""
        return self.select([n for n in self.names if not n.startswith("true_")])

    def slice(self, t_start: float | None = None, t_stop: float | None = None) -> Recording:
        """Samples with ``t_start <= t < t_stop``."""
        lo = -np.inf if t_start is None else t_start
        hi = np.inf if t_stop is None else t_stop
        keep = (self.t >= lo) & (self.t < hi)
        return Recording(t=self.t[keep], channels={k: v[keep] for k, v in self.channels.items()},
                         units=self.units, metadata=self.metadata, source=self.source)

    def resample(self, rate: float) -> Recording:
        """Linear interpolation onto a uniform time base at ``rate`` [Hz] from t[0]."""
        if not (rate > 0 and np.isfinite(rate)):
            raise SideslipError(f"{self.source}: resample rate must be > 0 Hz, got {rate!r}")
        n = int(np.floor(self.duration * rate + 1e-9)) + 1
        t_new = self.t[0] + np.arange(n) / rate
        chans = {k: np.interp(t_new, self.t, v) for k, v in self.channels.items()}
        return Recording(t=t_new, channels=chans,
                         units=self.units, metadata=self.metadata, source=self.source)

    def to_pandas(self) -> pd.DataFrame:
        """A DataFrame with a ``t`` column first; units and metadata in ``DataFrame.attrs``."""
        import pandas as pd

        frame = pd.DataFrame({"t": self.t, **self.channels})
        frame.attrs["units"] = dict(self.units)
        frame.attrs["metadata"] = dict(self.metadata)
        return frame

    @classmethod
    def of_checked(cls, t: Sequence[float], channels: Mapping[str, Sequence[float]], *,
                   source: str) -> Recording:
        """A recording of canonical channels whose values the caller has checked (finite
        floats, ``t`` strictly increasing), built without the constructor's per-channel
        checks: the few-sample windows :class:`sideslip.online.OnlineEstimator` builds at
        every step, where those checks would cost more than the filter's step."""
        rec = object.__new__(cls)
        arrays = {name: np.array(v, dtype=np.float64) for name, v in channels.items()}
        for col in arrays.values():
            col.setflags(write=False)
        time = np.array(t, dtype=np.float64)
        time.setflags(write=False)
        object.__setattr__(rec, "t", time)
        object.__setattr__(rec, "channels", MappingProxyType(arrays))
        object.__setattr__(rec, "units", MappingProxyType({n: CHANNEL_UNITS[n] for n in arrays}))
        object.__setattr__(rec, "metadata", MappingProxyType({}))
        object.__setattr__(rec, "source", source)
        return rec

    @classmethod
    def from_pandas(cls, frame: pd.DataFrame, *, source: str = "dataframe",
                    units: Mapping[str, str] | None = None,
                    metadata: Mapping[str, Any] | None = None) -> Recording:
        """Build from a DataFrame with a ``t`` column and one column a channel."""
        if "t" not in frame.columns:
            raise SideslipError(f"{source}: missing channel 't' (columns: "
                                f"{', '.join(map(str, frame.columns)) or 'none'})")
        chans = {str(c): frame[c].to_numpy() for c in frame.columns if c != "t"}
        return cls(t=frame["t"].to_numpy(), channels=chans,
                   units={**frame.attrs.get("units", {}), **(units or {})},
                   metadata={**frame.attrs.get("metadata", {}), **(metadata or {})},
                   source=source)


def _as_float(channels: Mapping[str, ArrayLike]) -> dict[str, NDArray[np.float64]]:
    """Channels as float arrays (validation happens in the constructor)."""
    return {k: np.asarray(v, dtype=float) for k, v in channels.items()}


def _is_frozen(values: object) -> bool:
    """A read-only float64 array that owns its memory (another Recording's channel, or what the
    readers hand over): nobody can change it, so it is taken as is, without a copy.

    Only when it is also finite and 1-D (checked by the caller's validation otherwise).
    """
    return (isinstance(values, np.ndarray) and values.dtype == np.float64 and values.ndim == 1
            and values.base is None and not values.flags.writeable
            and values.flags.c_contiguous and bool(np.isfinite(values).all()))


def _as_column(values: ArrayLike, where: str, name: str) -> NDArray[np.float64]:
    if _is_frozen(values):
        return values  # type: ignore[return-value]
    try:
        col = np.array(values, dtype=float)
    except (TypeError, ValueError):
        raise SideslipError(f"{where}: channel '{name}' has non-numeric values") from None
    if col.ndim != 1:
        raise SideslipError(f"{where}: channel '{name}' must be one-dimensional, "
                            f"got shape {col.shape}")
    bad = ~np.isfinite(col)
    if np.any(bad):
        k = int(np.argmax(bad))
        raise SideslipError(f"{where}: channel '{name}' has {int(bad.sum())} non-finite "
                            f"values (first at sample {k}: {float(col[k])!r})")
    return col


def _unit_of(name: str, given: Mapping[str, str], where: str) -> str:
    canonical = CHANNEL_UNITS.get(name)
    unit = given.get(name)
    if canonical is not None:
        if unit is not None and unit != canonical:
            raise SideslipError(f"{where}: channel '{name}' must be in {canonical}, "
                                f"got unit '{unit}'")
        return canonical
    if unit is None:
        raise SideslipError(f"{where}: channel '{name}' is not canonical and has no unit")
    return unit
