"""Estimating as the samples arrive: :class:`OnlineEstimator` takes each channel's samples as
they come (any subset, any order, each at its own rate) and runs the filter a step at a time.

Time base
    The filter steps on ``t0 + k / rate``, ``t0`` the time by which every channel the filter
    needs (steer, yaw_rate, ax, ay and a speed: ``omega_rl`` and ``omega_rr``, else ``vx``) has
    a sample, as :mod:`sideslip.io.resample` puts a log on its grid. A ``steering_wheel``
    channel stands for ``steer`` when given its ``steering_ratio``: converted at each step at
    the speed measured then, as :func:`sideslip.estimate` converts a log's. The channels of the run
    are those seen by then; a pose (``pos_x``, ``pos_y`` and ``heading`` or ``quat_*``) makes
    the robust filter fuse it. A step is taken once every needed channel has a sample at or
    after its time, or has gone silent (below): a needed channel's value is interpolated
    linearly between the samples either side, as the resampler does, and flagged as the
    resampler flags it where those are more than its gap threshold apart
    (:func:`sideslip.timebase.gap_threshold`, from the channel's recent intervals: steer sets
    ``gap``, a sensor its ``avail_*``). Pose channels are not waited for: their newest sample
    at or before the step is taken, and ``gnss_fresh``, when pushed, is 1 on the step after a
    fresh fix. The estimates equal :func:`sideslip.estimate`'s on the same samples for the
    same noise (tested), without ``beta_kinematic`` (a differentiation over a window) and the
    stuck-sensor repair of :func:`sideslip.io.validate.prepare`, which look ahead.
Faults
    * A sample older than one already stepped past is late: dropped and counted (``late``).
    * A sample at the time of one still waiting replaces it (``duplicates``), as the
      resampler keeps the last of repeated stamps; one older than the channel's newest but
      not yet stepped past is sorted in (``out_of_order``).
    * A needed channel whose newest sample is more than its ``watchdog`` [s] behind the
      estimator's clock (the newest time pushed) is silent: the steps go on without it (its
      last value held, flagged as in a gap), and are ``valid = 0`` with reason ``stale``
      (:data:`STALE`) until it speaks again.
    * A sample more than ``clock_jump`` [s] ahead of the clock or behind it is a clock jump:
      the run so far is closed (as :meth:`OnlineEstimator.close` closes it) and a new run
      starts at the new time, the filter from its start (``clock_jumps``).
Noise
    The filter's R is the ``noise`` given, else the ``sensors`` description's levels over the
    paper's (:class:`~sideslip.params.NoiseSpec`); a live estimator cannot measure the log's
    noise ahead of time. A sensor description's offsets and gravity are removed from each
    sample as it arrives (:mod:`sideslip.sensor_frame`); an IMU lever arm needs angular
    accelerations and is refused.
Offsets
    With ``offsets="online"`` (the default) each step's sample also goes to the offsets
    learner of :func:`sideslip.estimate` (:class:`~sideslip.estimators.offset_stream.OffsetStream`:
    the same windows and kernel, a window learned when its last sample arrives, from the carry
    of the windows before), and the offsets it applies at that sample are removed before the
    filter's step, so the rows equal the batch's with its offsets learned (tested, to 1e-9);
    each row carries the six offset columns. ``"off"``: only a sensors file's offsets.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from importlib import import_module
from pathlib import Path
from typing import Any

import numpy as np

from sideslip.derived_channels import check_steering_ratio, road_wheel_angle
from sideslip.errors import SideslipError
from sideslip.estimates import Estimates
from sideslip.estimators.filter_io import measured_vx, vx_source
from sideslip.estimators.filter_policy import Reason
from sideslip.estimators.guard import guard_start, implausible, measured_for_guard
from sideslip.estimators.offsets import LearnedOffsets
from sideslip.learned_offsets import check_mode, push_last, stream, subtract
from sideslip.learned_offsets import columns as offset_columns
from sideslip.methods import DEFAULT_METHOD, DEFAULT_OFFSETS, REGISTRY
from sideslip.online_channels import ChannelSamples
from sideslip.params.loader import load_vehicle
from sideslip.params.noise import NoiseSpec
from sideslip.params.sensors import Sensors, load_sensors
from sideslip.params.vehicle import VehicleParams
from sideslip.physics.kinematics import speed_from_rear_wheels
from sideslip.recording import CHANNEL_UNITS, SENSOR_FLAGS, Recording
from sideslip.sensor_frame import to_model_frame

__all__ = ["STALE", "ChannelStatus", "OnlineEstimator"]

#: ``reason`` of a step taken while a needed channel is silent (``valid = 0``); the filters'
#: own codes are below it (:class:`~sideslip.estimators.paper_ekf.Reason`).
STALE = 8
#: Channels whose last value is held through a loss (the window's earlier sample carries the
#: held value), as the filters hold them (:func:`sideslip.estimators.filter_io.hold_last`).
HELD = ("steer", "yaw_rate", "ax", "ay", "omega_rl", "omega_rr", "vx")
POSE = ("pos_x", "pos_y", "heading", "quat_w", "quat_x", "quat_y", "quat_z")
#: The flag channels of a step and their "lost" value (:data:`sideslip.recording.SENSOR_FLAGS`),
#: and the held channels each flag holds.
_FLAGS = {flag: off for flag, off in SENSOR_FLAGS.values()}
_HELD_BY = {flag: tuple(n for n in HELD if SENSOR_FLAGS[n][0] == flag) for flag in _FLAGS}
IMPLAUSIBLE = int(Reason.IMPLAUSIBLE)
#: [s] a needed channel may be silent before the steps go on without it (TUM's state
#: estimator watches its topics for 500 ms), unless the estimator is given its own.
WATCHDOG = 0.5
#: A sample this fraction of a step interval from a step's time is at it (a logger's
#: t0 + k dt and the grid's t0 + k / rate differ in their last bits).
AT_STEP = 1e-6


@dataclasses.dataclass(frozen=True, slots=True)
class ChannelStatus:
    """What :meth:`OnlineEstimator.status` reports of one channel: samples taken, recent rate
    [Hz] (0 before two), age [s] of its newest sample on the estimator's clock, samples late
    and duplicated."""

    samples: int
    rate: float
    age: float
    late: int
    duplicates: int


class OnlineEstimator:
    """A filter run sample by sample on channels that arrive as they come (module docstring).

    Parameters
    ----------
    vehicle : str, Path or VehicleParams
        Preset name or TOML file of the car the estimator assumes.
    method : str
        A key of :data:`~sideslip.methods.REGISTRY` (all are causal filters).
    noise : NoiseSpec, optional
        The sensor noise the filter assumes; default the sensor description's, else the
        paper's values.
    sensors : str, Path or Sensors, optional
        A sensor description (:mod:`sideslip.params.sensors`): noise levels, offsets, gravity.
    rate : float
        [Hz] of the filter's steps.
    watchdog : float or mapping of str to float
        [s] after which a silent needed channel makes the steps stale: one for all, or per
        channel (the others :data:`WATCHDOG`).
    clock_jump : float
        [s] a sample's time may be ahead of the clock or behind it before it is a clock jump.
    steering_ratio : float or sequence of (speed, ratio), optional
        For a ``steering_wheel`` channel instead of ``steer``: the ratio, constant or over
        the speed [m/s] (:func:`sideslip.derived_channels.road_wheel_angle`).
    offsets : {"online", "off"}
        ``"online"`` (default): the steer offset, yaw-rate bias and a_y offset a sensors file
        does not give are learned from the samples as they arrive and removed, as
        :func:`sideslip.estimate` learns them over a log (module docstring, "Offsets"); the
        rows carry their columns. ``"off"``: only a sensors file's offsets are removed.

    Examples
    --------
    >>> est = OnlineEstimator("punto", method="ekf")
    >>> for k in range(3):
    ...     rows = est.push(0.01 * k, steer=0.0, yaw_rate=0.0, ax=0.0, ay=0.0,
    ...                     omega_rl=50.0, omega_rr=50.0)
    >>> len(rows), round(float(rows["vx"][0]), 2)
    (1, 16.0)
    """

    def __init__(self, vehicle: str | Path | VehicleParams = "punto",
                 method: str = DEFAULT_METHOD, *, noise: NoiseSpec | None = None,
                 sensors: str | Path | Sensors | None = None, rate: float = 100.0,
                 watchdog: float | Mapping[str, float] = WATCHDOG, clock_jump: float = 1.0,
                 steering_ratio: float | Sequence[Sequence[float]] | None = None,
                 offsets: str = DEFAULT_OFFSETS) -> None:
        if method not in REGISTRY:
            raise SideslipError(f"unknown method '{method}' (available: {', '.join(REGISTRY)})")
        if not (math.isfinite(rate) and rate > 0):
            raise SideslipError(f"rate must be a positive number of Hz, got {rate!r}")
        self.method, self.rate = method, float(rate)
        self.offset_mode = check_mode(offsets)
        self.steering_ratio = None if steering_ratio is None else check_steering_ratio(
            steering_ratio if isinstance(steering_ratio, (int, float)) else
            tuple(tuple(r) for r in steering_ratio), "OnlineEstimator: steering_ratio")
        self.vehicle = load_vehicle(vehicle)
        self.sensors = None if sensors is None else load_sensors(sensors)
        if self.sensors is not None and any(self.sensors.imu_position):
            raise SideslipError(f"{self.sensors.source}: an IMU lever arm needs the angular "
                                "accelerations, which the online estimator does not "
                                "differentiate; move the accelerations to the CG before "
                                "pushing them, or estimate the log offline")
        given = NoiseSpec() if noise is None else noise
        self.noise = given if self.sensors is None or noise is not None else \
            self.sensors.noise(given)
        self._watchdog = ({_known(n): float(w) for n, w in watchdog.items()}
                          if isinstance(watchdog, Mapping) else {"": float(watchdog)})
        for name, limit in (*self._watchdog.items(), ("clock_jump", clock_jump)):
            if not (math.isfinite(limit) and limit > 0):
                what = "clock_jump" if name == "clock_jump" else f"watchdog of '{name or 'all'}'"
                raise SideslipError(f"OnlineEstimator: {what} must be a positive number of "
                                    f"seconds, got {limit!r}")
        self.clock_jump = float(clock_jump)
        self.counts = {"ticks": 0, "late": 0, "duplicates": 0, "out_of_order": 0,
                       "clock_jumps": 0, "stale": 0}
        self._closed = False
        self.clock: float = -math.inf  # the newest time pushed [s]
        self._stepped: float = -math.inf  # the time of the last step [s]
        self._start_run()

    # --- the public loop --------------------------------------------------------------------
    def push(self, t: float, **channels: float) -> Estimates | None:
        """Take the samples of ``channels`` (canonical names, SI units) at time ``t`` [s].

        Returns
        -------
        Estimates or None
            The rows of the steps this sample completed, in time order; None while the
            filter waits.

        Raises
        ------
        SideslipError
            A channel the estimator does not know, a value that is not a finite number, a
            non-finite time, or a push after :meth:`close`.
        """
        if self._closed:
            raise SideslipError("OnlineEstimator: push after close()")
        t = float(t)
        if not math.isfinite(t):
            raise SideslipError(f"OnlineEstimator: time {t!r} s is not finite")
        done: list[Estimates] = []
        if self.clock > -math.inf and abs(t - self.clock) > self.clock_jump:
            done += self._due()
            self.counts["clock_jumps"] += 1
            self._start_run()
        samples = {_known(name): float(value) for name, value in channels.items()}
        for name, v in samples.items():  # all checked before any is taken
            if not math.isfinite(v):
                raise SideslipError(f"OnlineEstimator: channel '{name}' at {t!r} s is {v!r}")
        for name, v in samples.items():
            ch = self._channels.get(name)
            if ch is None:
                ch = self._channels[name] = ChannelSamples()
            ch.add(t, v, self._stepped, self.counts)
        self.clock = max(self.clock, t)
        done += self._due()
        return self._joined(done)

    def close(self) -> Estimates | None:
        """End the run; later pushes are refused. A step still waiting for a channel is not
        taken (the resampler's grid ends at the earliest last sample of the needed channels
        too), so this returns None unless a watchdog ran out since the last push."""
        done = self._due()
        self._closed = True
        return self._joined(done)

    def status(self) -> dict[str, ChannelStatus]:
        """Per channel: samples, recent rate, age and counts (:class:`ChannelStatus`)."""
        out = {}
        for name, ch in self._channels.items():
            r = ch.recent
            rate = (len(r) - 1) / (r[-1] - r[0]) if len(r) > 1 and r[-1] > r[0] else 0.0
            out[name] = ChannelStatus(ch.samples, rate, self.clock - ch.newest, ch.late,
                                      ch.duplicates)
        return out

    def __enter__(self) -> OnlineEstimator:
        return self

    def __exit__(self, *exc: object) -> None:
        if not self._closed:
            self.close()

    # --- the run ----------------------------------------------------------------------------
    def _start_run(self) -> None:
        self.clock = -math.inf
        self._channels: dict[str, ChannelSamples] = {}
        self._stepped = -math.inf  # time of the last step
        self._t0: float | None = None
        self._k = 0
        self._needed: tuple[str, ...] = ()
        self._previous: dict[str, float] | None = None  # the window's earlier sample
        self._step: Callable[[Recording], Estimates] | None = None
        self._metadata: dict[str, Any] | None = None
        self._guard = guard_start()
        self._offsets = (stream(self.vehicle, self.noise, 1.0 / self.rate, self.sensors)
                         if self.offset_mode == "online" else None)
        self._offset_columns: tuple[int, dict[str, np.ndarray]] = (-1, {})

    @property
    def offsets(self) -> LearnedOffsets | None:
        """What the run's offsets learner has found after its last step, as a one-row
        :class:`~sideslip.estimators.offsets.LearnedOffsets` (its ``note``:
        :func:`sideslip.learned_offsets.note`); None with ``offsets="off"`` or every offset
        given."""
        return None if self._offsets is None else self._offsets.so_far()

    def _watch(self, name: str) -> float:
        return self._watchdog.get(name, self._watchdog.get("", WATCHDOG))

    def _due(self) -> list[Estimates]:
        """The steps the samples so far complete."""
        if self._t0 is None and not self._begin():
            return []
        done: list[Estimates] = []
        tol = AT_STEP / self.rate
        while True:
            t = self._t0 + self._k / self.rate  # type: ignore[operator]
            if t > self.clock + tol:
                return done
            stale = []
            for name in self._needed:
                ch = self._channels[name]
                if ch.newest >= t - tol:
                    continue
                if self.clock - ch.newest > self._watch(name):
                    stale.append(name)
                else:
                    return done
            done.append(self._tick(t, stale))
            self._k += 1

    def _begin(self) -> bool:
        """Fix the run's channels and start time once every needed channel has a sample."""
        have = set(self._channels)
        speed = (("omega_rl", "omega_rr") if {"omega_rl", "omega_rr"} <= have else
                 ("vx",) if "vx" in have else None)
        steer = "steer" if "steer" in have or "steering_wheel" not in have else "steering_wheel"
        needed = (steer, "yaw_rate", "ax", "ay")
        if speed is None or not set(needed) <= have:
            return False
        if steer == "steering_wheel" and self.steering_ratio is None:
            raise SideslipError("OnlineEstimator: channel 'steering_wheel' needs the steering "
                                "ratio (steering_ratio=, a number or [[speed m/s, ratio], ...]),"
                                " or push 'steer' (the road-wheel angle)")
        self._needed = needed + speed
        self._t0 = max(self._channels[n].t[0] for n in self._needed)
        return True

    def _tick(self, t: float, stale: list[str]) -> Estimates:
        """One step of the filter at ``t``: the window of this sample after the previous."""
        row: dict[str, float] = {}
        flags: dict[str, float] = {}
        tol = AT_STEP / self.rate
        for name in self._needed:
            ch = self._channels[name]
            if name in stale:
                value, lost = ch.v[-1], True
                del ch.t[:-1], ch.v[:-1]
            else:
                value, lost = ch.at(t)
            row[name] = value
            if lost:
                flag, off = SENSOR_FLAGS[name]
                flags[flag] = off
        if "steering_wheel" in row:  # as sideslip.estimate: from the speed measured now
            speed = (np.array([row["vx"]]) if "vx" in row else
                     speed_from_rear_wheels(np.array([row["omega_rl"]]),
                                            np.array([row["omega_rr"]]),
                                            self.vehicle.tires.wheel_radius))
            wheel = np.array([row.pop("steering_wheel")])
            ratio = self.steering_ratio
            assert ratio is not None  # _begin refuses a steering wheel without one
            row["steer"] = float(road_wheel_angle(wheel, speed, ratio)[0])
        for name in POSE:
            if name in self._channels:
                newest = self._channels[name].last(t + tol)
                if newest is not None:
                    row[name] = newest
        if "gnss_fresh" in self._channels:  # 1 if a fix came since the last step
            fix = self._channels["gnss_fresh"]
            n = bisect.bisect_right(fix.t, t + tol)
            row["gnss_fresh"] = float(any(v > 0.5 for v in fix.v[:n]))
            del fix.t[:n], fix.v[:n]
        now = self._model_frame(t, {**row, **{f: flags.get(f, 1.0 - off)
                                               for f, off in _FLAGS.items()}})
        window = self._window(t, now)
        if self._offsets is not None:
            window = self._learn_offsets(window, now)
        est = self._run(window)
        if self._offsets is not None:
            est = self._with_offset_columns(est)
        self._remember(now)
        self._stepped = t
        self.counts["ticks"] += 1
        if stale:
            self.counts["stale"] += 1
            est = est.with_columns({"valid": [0.0], "reason": [float(STALE)]})
        return est

    def _learn_offsets(self, window: Recording, now: dict[str, float]) -> Recording:
        """The step's sample to the offsets learner (module docstring, "Offsets"), and
        ``window`` with the offsets applied at it removed from its last sample (the one before
        has its own removed already); ``now`` corrected alike."""
        learner = self._offsets
        assert learner is not None
        push_last(learner, window, measured_vx(window, vx_source(window), self.vehicle))
        if not learner.applied.any():  # x - 0.0 is x
            return window
        applied = np.zeros((len(window), len(learner.applied)))
        applied[-1] = learner.applied
        removed = subtract(window.channels, applied)
        now.update({name: float(col[-1]) for name, col in removed.items()})
        return window.with_checked_channels(removed)

    def _with_offset_columns(self, est: Estimates) -> Estimates:
        """``est`` with the learner's offsets and std after this step, built once a window
        (they change only when one is learned)."""
        learner = self._offsets
        assert learner is not None
        if self._offset_columns[0] != learner.count:
            self._offset_columns = (learner.count, offset_columns(learner.value[None, :],
                                                                  learner.std[None, :]))
        return est.with_checked_columns(self._offset_columns[1])

    def _model_frame(self, t: float, now: dict[str, float]) -> dict[str, float]:
        """The sample ``now`` with a sensor description's offsets and gravity removed
        (:func:`sideslip.sensor_frame.to_model_frame`): each sample once, as it arrives."""
        if self.sensors is None:
            return now
        one = Recording.of_checked([t], {n: [v] for n, v in now.items()}, source="online")
        model = to_model_frame(one, self.sensors, self.vehicle.gravity)[0]
        return {n: float(model[n][0]) for n in now}

    def _window(self, t: float, now: dict[str, float]) -> Recording:
        """The step's samples: the one before (as held, :meth:`_remember`) and ``now``."""
        rows = [now] if self._previous is None else [self._previous, now]
        names = [n for n in now if all(n in r for r in rows)]
        times = [t] if self._previous is None else [self._stepped, t]
        return Recording.of_checked(times, {n: [r[n] for r in rows] for n in names},
                                    source="online")

    def _run(self, window: Recording) -> Estimates:
        """The filter's step on ``window`` and the plausibility guard."""
        if self._step is None:
            found = REGISTRY[self.method]
            steps = getattr(import_module(found.module), found.steps)
            self._step = steps(window, self.vehicle, self.noise, rate=self.rate)
        est = self._step(window)
        if self._metadata is None:
            codes = {**est.metadata.get("reason_codes", {}), str(IMPLAUSIBLE): "implausible",
                     str(STALE): "stale"}
            self._metadata = {**est.metadata, "method": self.method,
                              "vehicle": self.vehicle.name,
                              "vehicle_params": dataclasses.asdict(self.vehicle),
                              "reason_codes": codes,
                              "noise": dataclasses.asdict(self.noise),
                              "offsets": {"mode": self.offset_mode},
                              "online": {"rate": self.rate, "clock_jump": self.clock_jump,
                                         "watchdog": self._watchdog}}
        measured = measured_for_guard(window, self.vehicle).rows(slice(-1, None))
        bad, self._guard = implausible(est.t, est["beta"], est["vx"], est.valid, measured,
                                       self.vehicle, self._guard)
        if bad[0]:
            est = est.with_columns({"valid": [0.0], "reason": [float(IMPLAUSIBLE)]})
        return est

    def _joined(self, done: list[Estimates]) -> Estimates | None:
        """The steps as one :class:`~sideslip.estimates.Estimates` with the run's metadata
        (None: no step)."""
        if not done:
            return None
        joined = done[0] if len(done) == 1 else Estimates.concatenate(done, extras=True)
        return joined.with_metadata(self._metadata or {})

    def _remember(self, now: dict[str, float]) -> None:
        """The window's earlier sample for the next step, as the filters hold a lost input
        (:func:`sideslip.estimators.filter_io.hold_last`): a held channel lost now keeps the
        last value it had when available, and its flag says whether it ever was (a gap
        masks every output: :func:`sideslip.estimators.filter_io.availability`)."""
        old, prev = self._previous, dict(now)
        gap = now["gap"] > 0.5
        for flag, off in _FLAGS.items():
            ok = not gap if flag == "gap" else now[flag] > 0.5 and not gap
            was = old is not None and old[flag] != off
            prev[flag] = 1.0 - off if ok or was else off
            for name in _HELD_BY[flag]:
                if name in now and not ok and was:
                    prev[name] = old[name]  # type: ignore[index]
        self._previous = prev


def _known(name: str) -> str:
    """``name`` if it is a canonical sensor channel, else a one-line error."""
    if name not in CHANNEL_UNITS or name.startswith("true_"):
        raise SideslipError(f"OnlineEstimator: unknown channel '{name}' (canonical names "
                            "only, as sideslip.recording.CHANNEL_UNITS lists them)")
    return name
