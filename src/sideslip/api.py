"""The library's front door: simulate, read, estimate (to a file), evaluate."""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from sideslip.derived_channels import with_derived_ax, with_road_wheel_angle
from sideslip.errors import SideslipError
from sideslip.estimates import Estimates
from sideslip.estimators.filter_io import measured_vx, vx_source
from sideslip.estimators.guard import Measured, guard_start, implausible, measured_for_guard
from sideslip.estimators.offsets import LearnedOffsets
from sideslip.estimators.paper_ekf import Reason
from sideslip.learned_offsets import check_mode, learn, remove
from sideslip.learned_offsets import columns as offset_columns
from sideslip.learned_offsets import metadata as offsets_metadata
from sideslip.methods import (
    DEFAULT_METHOD,
    DEFAULT_OFFSETS,
    MIN_VALIDATED_RATE,
    REGISTRY,
    check_smoother,
)
from sideslip.methods import METHODS as METHODS  # re-exported: sideslip.api.METHODS
from sideslip.metrics import Metrics
from sideslip.params.loader import load_vehicle, vehicle_from_dict
from sideslip.params.noise import NoiseSpec
from sideslip.params.sensors import Sensors, load_sensors
from sideslip.params.vehicle import VehicleParams
from sideslip.recording import REQUIRED_CHANNELS, Recording
from sideslip.sensor_frame import to_model_frame
from sideslip.sensor_noise import LogNoise, noise_from_log
from sideslip.timebase import TimeMap, describe, irregular, nominal_rate, to_grid

if TYPE_CHECKING:
    import pandas as pd

    from sideslip.io.writers import WrittenEstimates
    from sideslip.sim.maneuvers import Maneuver



def simulate(maneuver: str | Maneuver = "paper-sine",
             vehicle: str | Path | VehicleParams = "punto",
             seed: int = 0, rate: float = 100.0, noise: NoiseSpec | None = None,
             **kwargs: Any) -> Recording:
    """Simulate a maneuver with the truth simulator: sensor channels plus ``true_*`` truth.

    See :func:`sideslip.sim.simulate` for every option.
    """
    from sideslip.sim import simulate as _simulate

    return _simulate(maneuver, vehicle=vehicle, seed=seed, rate=rate, noise=noise, **kwargs)


def read(path: str | Path, channels: str | Path | None = None, *,
         progress: bool = False) -> Recording:
    """Read a log into a recording in canonical channels.

    CSV and Parquet without ``channels`` must already have canonical columns. With a channel
    map (TOML, see ``docs/logs.md``) also ROS 1/2 bags and MDF4, in their own names, units and
    axes, resampled onto the map's rate with a ``gap`` channel. See
    :func:`sideslip.io.reader.read`.
    """
    from sideslip.io.reader import read as _read

    return _read(path, channels, progress=progress)


def estimate(recording: Recording | str | os.PathLike[str] | pd.DataFrame,
             vehicle: str | Path | VehicleParams = "punto",
             method: str = DEFAULT_METHOD, noise: NoiseSpec | None = None, *,
             sensors: str | Path | Sensors | None = None, smooth: bool = False,
             offsets: str = DEFAULT_OFFSETS) -> Estimates:
    """Estimate sideslip, tire forces and friction use from a recording.

    Parameters
    ----------
    recording : Recording, str, Path or pandas.DataFrame
        Needs ``steer`` (or ``steering_wheel`` with a steering ratio), ``yaw_rate``, ``ay`` and
        a speed (``omega_rl``/``omega_rr`` or ``vx``); ``ax`` is derived from the speed when
        absent (:mod:`sideslip.derived_channels`); ``beta_kinematic`` is added when it also
        has position and heading. A path is
        read with :func:`read` (canonical CSV/Parquet; other logs need ``read`` with a channel
        map), a DataFrame with :meth:`Recording.from_pandas` (a ``t`` column [s], one column
        a channel).
    vehicle : str, Path or VehicleParams
        Preset name or TOML file of the car the estimator assumes.
    method : str
        A key of :data:`~sideslip.methods.REGISTRY`, default :data:`DEFAULT_METHOD`
        (``"robust"``); ``"ekf"`` is the paper's extended Kalman filter (README, "Which method
        to use when").
    noise : NoiseSpec, optional
        Sensor noise the filter assumes (its R matrix). Default: each sensor's white-noise
        level estimated from the log itself (:func:`sideslip.sensor_noise.noise_from_log`),
        the paper's values for what the log cannot tell (biases, a sensor it does not have).
        ``metadata["noise"]`` records what was assumed and ``metadata["noise_from_log"]``
        what the log gave.
    sensors : str, Path or Sensors, optional
        A sensor description (:mod:`sideslip.params.sensors`): its noise levels replace the
        log's own estimates (``noise`` given replaces both), its offsets are removed and the
        accelerometers moved to the CG before the filter (:mod:`sideslip.sensor_frame`).
    smooth : bool
        Offline best estimate: the filter's fixed-interval smoother (Rauch-Tung-Striebel over
        the EKF, the unscented RTS smoother over the UKF and over each filter of the robust
        bank, mixed with the probabilities given the whole log; in chunks of bounded memory;
        docs/smoother.md), which also uses the samples after each one. beta, the forces, mu_y
        and their standard deviations are smoothed; ``metadata["smoother"]`` says which ran
        (with its chunking). Default: the causal filter (the online path).
    offsets : {"online", "off"}
        ``"online"`` (default): the steer offset, yaw-rate bias and a_y offset a sensors file
        does not give are learned from the log (:mod:`sideslip.estimators.offsets`: a gated
        Kalman filter, causal) and removed sample by sample as learned so far; the estimates
        carry them as columns (``steer_offset``, ``yaw_rate_bias``, ``ay_offset`` and their
        ``_std``) and ``metadata["offsets"]``, and a note says what was learned
        (docs/offsets.md). ``"off"``: only a sensors file's offsets are removed.

    Returns
    -------
    Estimates
        One row per input sample, at its own time stamp (an irregular time base is estimated
        on a grid and mapped back: :mod:`sideslip.timebase`); a sample the filter calls valid
        but the measurements forbid is not (reason ``implausible``:
        :mod:`sideslip.estimators.guard`). ``metadata`` records the method and the vehicle,
        and ``warnings`` what :func:`sideslip.io.validate.prepare` found (stuck sensors,
        masked through ``avail_*``), an irregular time base and a rate below
        :data:`~sideslip.methods.MIN_VALIDATED_RATE`, also emitted as warnings.

    Raises
    ------
    SideslipError
        Unknown method or vehicle, a missing channel, a time base the estimator cannot use
        (:func:`sideslip.io.validate.check_time_base`), ``smooth`` for a method without a
        smoother.
    TypeError
        ``recording`` is none of the above.

    See Also
    --------
    estimate_to_file : the same estimates written to a file piece by piece (bounded memory).
    """
    job = _Job.start(as_recording(recording), vehicle, method, noise, sensors, smooth, offsets)
    est = job.finish(job.run_whole(), 0, guard_start())[0]
    return est if job.times is None else TimeMap(job.recording.t, job.times).map(est)


def estimate_to_file(recording: Recording | str | os.PathLike[str] | pd.DataFrame,
                     out: str | Path,
                     vehicle: str | Path | VehicleParams = "punto", method: str = DEFAULT_METHOD,
                     noise: NoiseSpec | None = None, *, rows: int | None = None,
                     sensors: str | Path | Sensors | None = None, time_offset: float = 0.0,
                     progress: Callable[[int], None] | None = None,
                     smooth: bool = False, offsets: str = DEFAULT_OFFSETS) -> WrittenEstimates:
    """Estimate as :func:`estimate` does and write the estimates to ``out``, piece by piece.

    The file is the one ``save_estimates(estimate(recording, ...), out)`` writes (same
    columns, values and metadata), but the whole-log estimates are never held: the filter runs
    ``rows`` samples at a time with its state carried over
    (:meth:`~sideslip.estimators.paper_ekf.PaperEKF.run_pieces`,
    :meth:`~sideslip.estimators.robust_filter.RobustFilter.run_pieces`) and each piece is
    written as it comes (:class:`~sideslip.io.writers.EstimatesWriter`). Atomic: an error
    leaves no file.

    Parameters
    ----------
    recording : Recording, str, Path or pandas.DataFrame
        As for :func:`estimate`.
    out : str or Path
        ``.csv``, ``.parquet``/``.pq``, ``.mcap`` or ``.mf4`` (MF4: collected, written at the
        end).
    vehicle : str, Path or VehicleParams
        As for :func:`estimate`.
    method : str
        As for :func:`estimate`.
    noise : NoiseSpec, optional
        As for :func:`estimate`.
    rows : int, optional
        Samples per piece (>= 1). Memory grows with it: ~0.5 kB per sample of a piece for the
        EKF, ~18 kB for ``robust`` (two filters' 14 x 14 and 11 x 11 covariances and their
        mixture). Default 8 192 for ``ekf``, 2 048 for ``ukf`` and ``robust``: a 1-hour 100 Hz
        log stays near 1 kB per sample in all (measured: ekf 0.83 kB; robust 1.02 kB, against
        1.33 kB with 8 192), at no measurable cost in time. Parquet: one row group per piece.
    time_offset : float
        [s] added to ``t`` for MCAP and MF4 time stamps (``recording.metadata["time_offset"]``).
    progress : callable, optional
        Called as ``progress(n)`` after each piece is written, ``n`` the samples of that piece
        (they add up to ``len(recording)``), e.g. to drive a progress bar.
    smooth : bool
        As for :func:`estimate` (the smoother's chunks are the pieces).
    offsets : {"online", "off"}
        As for :func:`estimate`.

    Returns
    -------
    WrittenEstimates
        The path, the rows and valid rows written, and the metadata (incl. ``warnings``).

    Raises
    ------
    SideslipError
        As for :func:`estimate`; an unsupported output suffix (before estimating).
    TypeError
        As for :func:`estimate`; ``progress`` not callable.
    """
    from sideslip.io.writers import EstimatesWriter

    if progress is not None and not callable(progress):
        raise TypeError(f"progress must be a callable taking a sample count, got "
                        f"{type(progress).__name__}")
    writer = EstimatesWriter(out, time_offset=time_offset)  # checks the suffix first
    pieces = estimate_pieces(recording, vehicle, method, noise, rows=rows, sensors=sensors,
                             smooth=smooth, offsets=offsets)
    with writer:
        for piece in pieces:
            writer.write(piece)
            if progress is not None:
                progress(len(piece))
            del piece  # the next piece's arrays are allocated while this one's are freed
    return writer.summary


def estimate_pieces(recording: Recording | str | os.PathLike[str] | pd.DataFrame,
                    vehicle: str | Path | VehicleParams = "punto",
                    method: str = DEFAULT_METHOD, noise: NoiseSpec | None = None, *,
                    rows: int | None = None,
                    sensors: str | Path | Sensors | None = None,
                    smooth: bool = False, offsets: str = DEFAULT_OFFSETS) -> Iterator[Estimates]:
    """The estimates of :func:`estimate`, ``rows`` samples at a time, in bounded memory.

    The inputs are checked and prepared now (errors and warnings as for :func:`estimate`);
    the filter then runs as the pieces are taken, its state carried from one to the next, so
    only one piece's results (with its extras) are held at a time. Each piece has the
    plausibility guard applied, the kinematic beta of its rows and the metadata, and is mapped
    back to the input's own time stamps where those are irregular (a piece is then the input
    rows of ``rows`` grid samples); concatenated, the pieces' columns are exactly
    :func:`estimate`'s, one row per input sample. :func:`estimate_to_file` writes them; a
    report draws them (:func:`sideslip.report.estimate_report`).

    Parameters
    ----------
    recording : Recording, str, Path or pandas.DataFrame
        As for :func:`estimate`.
    vehicle : str, Path or VehicleParams
        As for :func:`estimate`.
    method : str
        As for :func:`estimate`.
    noise : NoiseSpec, optional
        As for :func:`estimate`.
    rows : int, optional
        Samples per piece (>= 1), default the method's (:data:`~sideslip.methods.REGISTRY`; see
        :func:`estimate_to_file` for the memory it takes).
    sensors : str, Path or Sensors, optional
        As for :func:`estimate`.
    smooth : bool
        As for :func:`estimate`; the smoother's chunks are the pieces, so ``rows`` also sets
        how far apart its backward passes start (docs/smoother.md, "Chunks").
    offsets : {"online", "off"}
        As for :func:`estimate`: learned over the whole log now, before the first piece.

    Returns
    -------
    iterator of Estimates
        The pieces in time order; the first starts at the recording's row 0.

    Raises
    ------
    SideslipError
        As for :func:`estimate`; ``rows`` not a positive integer.
    TypeError
        As for :func:`estimate`.
    """
    recording = as_recording(recording)
    if rows is None:
        rows = REGISTRY[method].rows if method in REGISTRY else 1
    if not isinstance(rows, int) or isinstance(rows, bool) or rows < 1:
        raise SideslipError(f"rows must be a positive integer, got {rows!r}")
    job = _Job.start(recording, vehicle, method, noise, sensors, smooth, offsets)
    mapper = None if job.times is None else TimeMap(job.recording.t, job.times)

    def pieces() -> Iterator[Estimates]:
        start, carry = 0, guard_start()
        for piece in job.run_pieces(rows):
            n = len(piece)
            done, carry = job.finish(piece, start, carry)
            del piece  # held by neither name while the filter makes the next piece
            yield done if mapper is None else mapper.map(done)
            del done
            start += n

    return pieces()


def as_recording(recording: Recording | str | os.PathLike[str] | pd.DataFrame) -> Recording:
    """``recording`` as a :class:`Recording`: a path read with :func:`read`, a DataFrame through
    :meth:`Recording.from_pandas`; anything else a TypeError saying what to pass."""
    if isinstance(recording, Recording):
        return recording
    if isinstance(recording, (str, os.PathLike)):
        return read(os.fspath(recording))
    pandas = sys.modules.get("pandas")  # a DataFrame means pandas is loaded already
    if pandas is not None and isinstance(recording, pandas.DataFrame):
        return Recording.from_pandas(recording)
    raise TypeError("recording must be a sideslip.Recording, a path to a log (str or Path, "
                    "read with sideslip.read) or a pandas DataFrame with a 't' column [s] and "
                    f"one column per channel, got {type(recording).__name__}")


@dataclasses.dataclass(frozen=True)
class _Job:
    """One estimation: the checked inputs every way of running it shares."""

    method: str
    params: VehicleParams
    recording: Recording  # prepared (stuck sensors masked), on its grid if irregular
    found: list[str]
    kinematic: tuple[NDArray[np.float64], NDArray[np.bool_]] | None
    measured: Measured  # what the plausibility guard checks the estimates against
    times: NDArray[np.float64] | None  # the input's own time stamps where it was irregular
    noise: NoiseSpec  # what the filter assumes: the caller's, else estimated from the log
    log_noise: LogNoise
    sensors: Sensors | None = None  # the user's sensor description, if any
    smooth: bool = False  # the method's smoother instead of its causal filter
    offsets: LearnedOffsets | None = None  # learned online (None: off, or all given)
    offset_mode: str = DEFAULT_OFFSETS

    @classmethod
    def start(cls, recording: Recording, vehicle: str | Path | VehicleParams,
              method: str, noise: NoiseSpec | None,
              sensors: str | Path | Sensors | None = None, smooth: bool = False,
              offsets: str = DEFAULT_OFFSETS) -> _Job:
        """Check, prepare (warnings emitted), estimate the sensors' noise, learn the offsets
        and compute the kinematic beta of the whole log."""
        check_mode(offsets)
        if method not in REGISTRY:
            raise SideslipError(f"unknown method '{method}' (available: {', '.join(REGISTRY)})")
        if smooth:
            check_smoother(method)
        params = load_vehicle(vehicle)
        # derivable: ax from the speed, steer from the steering wheel (derived_channels)
        wheel = "steering_wheel" in recording
        recording.require(ch for ch in REQUIRED_CHANNELS
                          if ch != "ax" and not (ch == "steer" and wheel))
        speed_source = vx_source(recording)
        steer_note = ""
        if wheel:  # the speed only where the ratio needs it
            recording, steer_note = with_road_wheel_angle(
                recording, measured_vx(recording, speed_source, params))
        from sideslip.estimators.kinematic import has_pose, kinematic_sideslip
        from sideslip.io.plausibility import warn_all
        from sideslip.io.validate import RepairWarning, check_time_base, prepare

        check_time_base(recording)
        times, found = None, [steer_note] if steer_note else []
        if irregular(recording.t):  # estimated on a grid, mapped back (sideslip.timebase)
            times = recording.t
            recording, info = to_grid(recording)
            found.append(describe(times, info))
        rate = nominal_rate(recording.t) if len(recording) > 2 else math.inf
        if rate < MIN_VALIDATED_RATE:
            found.append(f"t: the log's rate, {rate:g} Hz, is below the {MIN_VALIDATED_RATE:g} Hz "
                         "the estimators are validated at: expect larger beta errors (2-8x at "
                         "5 Hz on the simulated sine maneuvers; docs/accuracy.md, \"Log rate\")")
        recording, stuck = prepare(recording)
        found += stuck
        if "ax" not in recording:
            recording, note = with_derived_ax(
                recording, measured_vx(recording, speed_source, params),
                "rear wheel speeds" if speed_source == "wheels" else "vx channel")
            found.append(note)
        warn_all(found, recording.source, RepairWarning)
        kinematic = kinematic_sideslip(recording) if has_pose(recording) else None
        log_noise = noise_from_log(recording)  # of the sensors as they are
        assumed, described = log_noise.spec, None
        if sensors is not None:
            described = load_sensors(sensors)
            recording, frame_notes = to_model_frame(recording, described,
                                                    params.gravity)
            warn_all(frame_notes, recording.source, RepairWarning)
            found += frame_notes
            assumed = described.noise(assumed)
        assumed = assumed if noise is None else noise
        learned = None
        if offsets == "online":
            learned = learn(recording, params, assumed,
                            measured_vx(recording, speed_source, params), described)
            if learned is not None:
                recording = remove(recording, learned)
        return cls(method, params, recording, found, kinematic,
                   measured_for_guard(recording, params), times, assumed, log_noise, described,
                   bool(smooth), learned, offsets)

    def run_whole(self) -> Estimates:
        """The method's estimates of the whole recording: one piece of the filter; the
        smoother's chunks (the pieces :func:`estimate_pieces` gives) joined."""
        if self.smooth:
            return Estimates.concatenate(list(self.run_pieces(REGISTRY[self.method].rows)),
                                         extras=True)
        return next(self.run_pieces(max(len(self.recording), 1)))

    def run_pieces(self, rows: int) -> Iterator[Estimates]:
        """The method's estimates ``rows`` samples at a time: the filter runs piece by piece
        with its state carried over (the smoother: chunk by chunk)."""
        from importlib import import_module

        found = REGISTRY[self.method]
        module, name = (found.smoothed.rsplit(".", 1) if self.smooth and found.smoothed
                        else (found.module, found.pieces))
        run = getattr(import_module(module), name)
        yield from run(self.recording, self.params, self.noise, rows=rows)

    def finish(self, est: Estimates, start: int, carry: NDArray[np.float64]
               ) -> tuple[Estimates, NDArray[np.float64]]:
        """Samples ``start:start + len(est)`` with the plausibility guard applied
        (:mod:`sideslip.estimators.guard`: a valid sample the measurements forbid becomes
        ``valid = 0``, reason IMPLAUSIBLE), the kinematic beta and the metadata; and the
        guard's carry for the next piece."""
        sl = slice(start, start + len(est))
        bad, carry = implausible(est.t, est["beta"], est["vx"], est.valid,
                                 self.measured.rows(sl), self.params, carry)
        columns: dict[str, Any] = {}
        if bad.any():
            columns["valid"] = np.where(bad, 0.0, est["valid"])
            columns["reason"] = np.where(bad, float(Reason.IMPLAUSIBLE), est["reason"])
        if self.kinematic is not None:
            beta_k, ok = self.kinematic
            columns.update({"beta_kinematic": beta_k[sl], "beta_kinematic_valid": ok[sl]})
        if self.offsets is not None:
            columns.update(offset_columns(self.offsets.value[sl], self.offsets.std[sl]))
        if columns:
            est = est.with_columns(columns)
        codes = {**est.metadata.get("reason_codes", {}),
                 str(int(Reason.IMPLAUSIBLE)): Reason.IMPLAUSIBLE.name.lower()}
        meta = {**est.metadata, "method": self.method, "vehicle": self.params.name,
                "vehicle_params": dataclasses.asdict(self.params),
                "source": self.recording.source, "warnings": self.found,
                "reason_codes": codes, "noise": dataclasses.asdict(self.noise),
                "noise_from_log": {**self.log_noise.as_dict(),
                                   "used": self.noise == self.log_noise.spec},
                **({"sensors": dataclasses.asdict(self.sensors)} if self.sensors else {}),
                "offsets": (offsets_metadata(self.offsets, self.recording.t)
                            if self.offsets is not None else {"mode": self.offset_mode})}
        return Estimates(columns=est.columns, metadata=meta, extras=est.extras), carry


def evaluate(estimates: Estimates | str | os.PathLike[str],
             recording: Recording | str | os.PathLike[str] | pd.DataFrame,
             vehicle: str | Path | VehicleParams | None = None) -> Metrics:
    """Score estimates against the recording's ``true_*`` channels (see :mod:`sideslip.metrics`).

    Parameters
    ----------
    estimates : Estimates, str or Path
        The estimates, or their file in any output format (:func:`sideslip.io.read_estimates`).
        Rows are matched to the recording by time (:func:`sideslip.metrics.match_times`), so a
        file at another rate or over a part of the recording is scored on its own samples.
    recording : Recording, str, Path or DataFrame
        With ``true_beta``; a path or a DataFrame as for :func:`estimate`.
    vehicle : str, Path or VehicleParams, optional
        For the baselines; default the one recorded in the estimates' metadata
        (``vehicle_params``).

    Raises
    ------
    SideslipError
        No vehicle given and none recorded (an older estimates file, or one another tool
        wrote: say which), no truth, no time overlap.
    TypeError
        ``estimates`` or ``recording`` of another type (the arguments swapped, say).
    """
    from sideslip.metrics import evaluate as _evaluate

    name = "estimates"
    if isinstance(estimates, (str, os.PathLike)):
        from sideslip.io.writers import read_estimates

        name, estimates = str(estimates), read_estimates(Path(estimates))
    if not isinstance(estimates, Estimates):
        hint = (" (the arguments are evaluate(estimates, recording))"
                if isinstance(estimates, Recording) else "")
        raise TypeError(f"estimates must be sideslip.Estimates (from sideslip.estimate) or an "
                        f"estimates file's path, got {type(estimates).__name__}{hint}")
    recording = as_recording(recording)
    params = load_vehicle(vehicle) if vehicle is not None else _recorded_vehicle(estimates, name)
    return _evaluate(estimates, recording, params, name=name)


def _recorded_vehicle(estimates: Estimates, name: str) -> VehicleParams:
    """The vehicle the estimates' metadata records; a one-line error when it records none."""
    stored = estimates.metadata.get("vehicle_params")
    ask = ("pass the vehicle they were made with (--vehicle NAME or FILE; vehicle= in "
           "sideslip.evaluate)")
    if not stored:
        named = estimates.metadata.get("vehicle")
        what = (f"name the vehicle {named!r} but not its parameters" if named else
                "do not say which vehicle made them (no sideslip metadata: an older file or "
                "one another tool wrote)")
        raise SideslipError(f"{name}: the estimates {what}; {ask}")
    try:
        return vehicle_from_dict(_toml_shape(stored), f"{name}: vehicle_params")
    except (KeyError, TypeError):
        raise SideslipError(f"{name}: the recorded vehicle_params are incomplete; {ask}") \
            from None


def _toml_shape(stored: dict[str, Any]) -> dict[str, Any]:
    """``dataclasses.asdict(VehicleParams)`` back into the vehicle-file layout."""
    return {"name": stored["name"], "body": stored["body"], "tires": stored["tires"],
            "environment": {"gravity": stored["gravity"]}}
