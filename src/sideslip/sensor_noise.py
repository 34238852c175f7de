"""White-noise levels of a log's sensors, estimated from the log itself.

A user's log does not say how noisy its sensors are, and a filter's R taken from a default
that does not fit the car misstates β's uncertainty. Each channel's white-noise standard
deviation is estimated here from the channel alone with a difference-based estimator (Rice
1984; Gasser, Sroka & Jennen-Steinmetz 1986; Hall, Kay & Titterington 1990): for samples
x_k = s(t_k) + e_k with white noise e of variance sigma^2 and a signal s smooth on the scale of
the sample interval, the k-th difference is

    Delta^k x = Delta^k s + Delta^k e,   Var(Delta^k e) = C(2k, k) sigma^2,

and Delta^k s ~ s^(k) dt^k is negligible (at 100 Hz a 10 m/s^2, 1 Hz lateral acceleration
contributes 0.04 m/s^2 to the second difference, against 2.4 m/s^2 of a 1 m/s^2 noise).
The spread of Delta^k x is taken robustly, 1.4826 x its median absolute deviation, so that the
few large differences of a transient, a spike or a dropout do not count. Details that real logs
need:

* held samples (a sensor slower than the log, a bus that repeats the last value) are not noise
  samples: runs of identical values count once;
* a quantised channel whose steps exceed its noise shows mostly zero differences; its noise is
  then at least the quantisation noise q / sqrt(12) of its step q (Widrow & Kollar
  2008, ch. 4), which is the floor;
* a channel a reader resampled onto the estimator's grid is estimated at its own rate, on the
  samples the log holds (the reader stores the level), since interpolated samples are not
  independent: a 50 Hz sensor on a 100 Hz grid would look almost noiseless;
* samples in a ``gap`` or with the channel's ``avail_*`` = 0 are left out, and the heading is
  unwrapped before differencing; a channel the recording's ``metadata["derived"]`` lists
  (:mod:`sideslip.derived_channels`) is no sensor's and is left out too.

What it cannot see: noise correlated over many samples (a low-pass filter in the sensor's ECU)
looks smaller than it is at the filter's rate, and a constant bias not at all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sideslip.params.noise import NoiseSpec
from sideslip.physics.wheels import WHEELS
from sideslip.recording import Recording

#: NoiseSpec field -> the channels that measure it (their variances are pooled).
SPEC_CHANNELS: dict[str, tuple[str, ...]] = {
    "accel_std": ("ax", "ay"),
    "gyro_std": ("yaw_rate",),
    "steer_std": ("steer",),
    "wheel_speed_std": tuple(f"omega_{w}" for w in WHEELS),
    "position_std": ("pos_x", "pos_y"),
    "heading_std": ("heading",),
}
#: Every channel whose noise is estimated (the readers also estimate it at each channel's own
#: rate, before resampling: ``metadata["input"][channel]["noise_std"]``).
NOISE_CHANNELS: frozenset[str] = frozenset(
    {c for chans in SPEC_CHANNELS.values() for c in chans} | {"vx"})
#: Difference order per channel: 2 for the sensors, 3 for the pose, an integral of the motion
#: whose second difference at a 10 Hz fix rate still holds a dt^2 x 10 m/s^2 = 0.1 m of motion.
ORDER: dict[str, int] = {"pos_x": 3, "pos_y": 3, "heading": 3}
#: Fewer distinct samples than this give no estimate (the MAD of a few hundred differences is
#: within ~10 % of sigma).
MIN_SAMPLES = 200
#: Share of a series' steps that must be whole multiples of its smallest for it to count as
#: quantised (a continuous series has almost none).
QUANTISED_SHARE = 0.9
#: 1 / Phi^-1(3/4): the MAD of a Gaussian times this is its standard deviation.
MAD_TO_STD = 1.482602218505602


def white_noise_std(x: ArrayLike, order: int = 2) -> float:
    """The white-noise standard deviation of a uniformly sampled series [unit of x].

    Parameters
    ----------
    x : array_like
        The samples, in time order, without gaps (NaN samples are dropped); runs of identical
        values count once.
    order : int
        Difference order k >= 1.

    Returns
    -------
    float
        max(1.4826 MAD(Delta^k x) / sqrt(C(2k, k)), q / sqrt(12)) with q the series'
        quantisation step (:func:`quantum`, 0 when it is not quantised); NaN with fewer
        than :data:`MIN_SAMPLES` distinct samples.
    """
    if order < 1:
        raise ValueError(f"order must be >= 1, got {order}")
    v = np.asarray(x, dtype=float)
    v = v[np.isfinite(v)]
    if v.size:
        v = v[np.concatenate(([True], np.diff(v) != 0.0))]
    if v.size < max(MIN_SAMPLES, order + 1):
        return math.nan
    d = np.diff(v, order)
    spread = MAD_TO_STD * float(np.median(np.abs(d - np.median(d))))
    return max(spread / math.sqrt(math.comb(2 * order, order)), quantum(v) / math.sqrt(12.0))


def quantum(x: ArrayLike) -> float:
    """The quantisation step of a series [unit of x]: the smallest step between consecutive
    distinct samples when nearly all steps (:data:`QUANTISED_SHARE`) are whole multiples of
    it, else 0 (not quantised on the scale of its steps)."""
    steps = np.abs(np.diff(np.asarray(x, dtype=float)))
    steps = steps[steps > 0.0]
    if steps.size == 0:
        return 0.0
    q = float(steps.min())
    ratio = steps / q
    whole = np.abs(ratio - np.round(ratio)) <= 0.01 * np.maximum(ratio, 1.0)
    return q if float(np.mean(whole)) >= QUANTISED_SHARE else 0.0


def _usable(recording: Recording, channel: str) -> NDArray[np.float64]:
    """The channel's samples outside gaps and its own dropouts (NaN there), heading unwrapped."""
    x = np.array(recording[channel], dtype=float)
    if channel == "heading":
        x = np.unwrap(x)
    bad = np.zeros(x.size, dtype=bool)
    if "gap" in recording:
        bad |= np.asarray(recording["gap"]) > 0.5
    avail = f"avail_{channel}"
    if avail in recording:
        bad |= np.asarray(recording[avail]) < 0.5
    x[bad] = np.nan
    return x


def _pieces_std(x: NDArray[np.float64], order: int) -> float:
    """:func:`white_noise_std` pooled over the stretches between NaN samples (a difference
    never spans a gap)."""
    from sideslip.io.validate import runs  # the io package is not needed to import this one

    var, n = 0.0, 0
    for first, last in runs(np.isfinite(x)):
        s = white_noise_std(x[first:last + 1], order)
        if math.isfinite(s):
            var += s * s * (last + 1 - first)
            n += last + 1 - first
    return math.sqrt(var / n) if n else math.nan


def _channel_std(recording: Recording, channel: str) -> float:
    """The channel's level: at its own rate where a reader resampled it (the samples a linear
    interpolation adds between two readings are their mean, whose second difference vanishes:
    on the grid a 50 Hz sensor read at 100 Hz would look almost noiseless), else on the
    recording's samples."""
    source = recording.metadata.get("input", {}).get(channel, {}).get("noise_std")
    if isinstance(source, float) and math.isfinite(source):
        return source
    return _pieces_std(_usable(recording, channel), ORDER.get(channel, 2))


@dataclass(frozen=True, slots=True)
class LogNoise:
    """The noise levels estimated from a log (:func:`noise_from_log`).

    Parameters
    ----------
    spec : NoiseSpec
        ``base`` with every field the log could estimate replaced.
    channels : dict of str to float
        Each channel's own estimate [its unit], NaN where it had too few samples.
    estimated : tuple of str
        The NoiseSpec fields taken from the log; the others are ``base``'s.
    vx_std : float
        The ``vx`` channel's own noise [m/s] when the log has one, else NaN.
    """

    spec: NoiseSpec
    channels: dict[str, float] = field(default_factory=dict)
    estimated: tuple[str, ...] = ()
    vx_std: float = math.nan

    def as_dict(self) -> dict[str, object]:
        """JSON-ready: the per-channel levels and which spec fields came from the log."""
        return {"method": "difference-based (MAD of k-th differences)",
                "channels": {k: (None if math.isnan(v) else v) for k, v in self.channels.items()},
                "estimated": list(self.estimated),
                "vx_std": None if math.isnan(self.vx_std) else self.vx_std}


def noise_from_log(recording: Recording, base: NoiseSpec | None = None) -> LogNoise:
    """Every sensor's white-noise level from the recording itself.

    Parameters
    ----------
    recording : Recording
        Uniformly sampled (the reader's grid); ``gap`` and ``avail_*`` channels are honoured.
    base : NoiseSpec, optional
        Where the fields the log cannot estimate come from (biases, rates, a sensor the log
        does not have): the paper's defaults if omitted.

    Returns
    -------
    LogNoise
        The spec with the estimated fields, each channel's level, and the ``vx`` channel's.
    """
    base = base or NoiseSpec()
    levels: dict[str, float] = {}
    changes: dict[str, Any] = {}
    derived = set(recording.metadata.get("derived", ()))  # not a sensor's own samples
    for name, channels in SPEC_CHANNELS.items():
        present = [c for c in channels if c in recording and c not in derived]
        for c in present:
            levels[c] = _channel_std(recording, c)
        found = [levels[c] for c in present if math.isfinite(levels[c])]
        if found:
            changes[name] = math.sqrt(sum(s * s for s in found) / len(found))
    vx_std = math.nan
    if "vx" in recording and "vx" not in derived:
        vx_std = levels["vx"] = _channel_std(recording, "vx")
        if math.isfinite(vx_std):
            changes["speed_std"] = vx_std
    return LogNoise(replace(base, **changes), levels, tuple(changes), vx_std)
