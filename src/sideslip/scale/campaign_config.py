"""A campaign's TOML file: what it runs (:func:`load_campaign`) and each run's setup
(:func:`setup`); the file's keys are documented in :mod:`sideslip.scale.campaign`."""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sideslip.errors import SideslipError
from sideslip.methods import DEFAULT_OFFSETS

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

#: The baselines a run is scored with (:func:`sideslip.metrics.baseline_betas`; ``kinematic``
#: where the recording has a pose).
BASELINES = ("zero", "linear_steer", "linear_yaw_rate", "kinematic")
#: How truths and sensors combine into cells: every pair, or each variant alone beside the
#: first (reference) truth or sensors.
COMBINE = ("product", "one-at-a-time")
#: The sections of a vehicle file a truth may change.
SECTIONS = ("body", "tires")


@dataclass(frozen=True, slots=True)
class Variant:
    """A named change of the truth or of the sensors.

    Parameters
    ----------
    name : str
        Its name in the table.
    factors : dict
        Per section (``body``, ``tires``; ``scale`` for sensors), field -> factor on its value.
    values : dict
        Values that replace the fields' (SI): per section for a truth, field -> value for sensors.
    simulator : dict
        Fields of :class:`sideslip.sim.TruthParams` for the truth simulator (a truth only).
    """

    name: str
    factors: dict[str, dict[str, float]] = field(default_factory=dict)
    values: dict[str, Any] = field(default_factory=dict)
    simulator: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class MethodRun:
    """An estimator of the campaign: a method of :data:`sideslip.methods.REGISTRY` run on the
    recording without the channels ``drop`` (e.g. the pose, for a car without GNSS), with
    its smoother when ``smooth`` (``sideslip.estimate(..., smooth=True)``), the online
    offsets ``offsets`` (``sideslip.estimate(..., offsets=...)``), and given the run's sensors
    as a sensors file describes them when ``told``
    (:func:`sideslip.scale.campaign.told_sensors`)."""

    name: str
    method: str
    drop: tuple[str, ...] = ()
    smooth: bool = False
    told: bool = False
    offsets: str = DEFAULT_OFFSETS


#: One run: (maneuver, vehicle, truth, sensors, seed).
Run = tuple[str, str, Variant, Variant, int]


@dataclass(frozen=True, slots=True)
class Campaign:
    """A campaign (:mod:`sideslip.scale.campaign`)."""

    maneuvers: tuple[str, ...]
    vehicles: tuple[str, ...]
    seeds: tuple[int, ...]
    methods: tuple[MethodRun, ...]
    truths: tuple[Variant, ...]
    sensors: tuple[Variant, ...]
    combine: str = "product"
    baselines: tuple[str, ...] = BASELINES

    def cells(self) -> list[tuple[Variant, Variant]]:
        """The (truth, sensors) pairs that are run, in table order (:data:`COMBINE`)."""
        if self.combine == "product":
            return [(t, s) for t in self.truths for s in self.sensors]
        t0, s0 = self.truths[0], self.sensors[0]
        return [(t0, s0), *((t, s0) for t in self.truths[1:]),
                *((t0, s) for s in self.sensors[1:])]

    def runs(self) -> list[Run]:
        """Every (maneuver, vehicle, truth, sensors, seed), in table order."""
        return [(m, v, t, s, seed) for m in self.maneuvers for v in self.vehicles
                for t, s in self.cells() for seed in self.seeds]


def _names(value: Any, key: str, where: str, known: Sequence[str] = (),
           what: str = "") -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise SideslipError(f"{where}: {key} must be a non-empty list of names")
    for name in value if known else ():
        if name not in known:
            raise SideslipError(f"{where}: {key}: unknown {what} '{name}' (known: "
                                f"{', '.join(known)})")
    return tuple(value)


def _table(value: Any, what: str, where: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise SideslipError(f"{where}: {what} must be a table")
    return value


def _keys(table: Any, what: str, allowed: Sequence[str], where: str) -> dict[str, Any]:
    extra = sorted(set(_table(table, what, where)) - set(allowed))
    if extra:
        raise SideslipError(f"{where}: {what} unknown key '{extra[0]}' (known: "
                            f"{', '.join(allowed)})")
    return table


def _factors(table: dict[str, Any], name: str, allowed: Sequence[str], where: str
             ) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for section in allowed:
        given = _table(table.get(section, {}), f"[{name}] {section}", where)
        for key, factor in given.items():
            if isinstance(factor, bool) or not isinstance(factor, (int, float)) or \
                    not math.isfinite(factor) or factor <= 0:
                raise SideslipError(f"{where}: [{name}] {section}.{key} must be a factor > 0, "
                                    f"got {factor!r}")
        out[section] = {k: float(v) for k, v in given.items()}
    return out


def _truth(name: str, table: Any, where: str) -> Variant:
    what = f"[truth.{name}]"
    table = _keys(table, what, (*SECTIONS, "set", "simulator"), where)
    values = _keys(table.get("set", {}), f"{what} set", SECTIONS, where)
    return Variant(name, _factors(table, f"truth.{name}", SECTIONS, where),
                   {s: dict(_table(v, f"{what} set.{s}", where)) for s, v in values.items()},
                   dict(_table(table.get("simulator", {}), f"{what} simulator", where)))


def _method(name: str, table: Any, where: str, registry: Sequence[str]) -> MethodRun:
    from sideslip.sim.sensors import SENSOR_CHANNELS

    what = f"[method.{name}]"
    table = _keys(table, what, ("method", "drop", "smooth", "told", "offsets"), where)
    method = table.get("method")
    if method not in registry:
        raise SideslipError(f"{where}: {what} method must be one of {', '.join(registry)}, "
                            f"got {method!r}")
    smooth, told = table.get("smooth", False), table.get("told", False)
    for key, value in (("smooth", smooth), ("told", told)):
        if not isinstance(value, bool):
            raise SideslipError(f"{where}: {what} {key} must be true or false, got {value!r}")
    if smooth:
        from sideslip.methods import check_smoother

        try:
            check_smoother(method)
        except SideslipError as exc:
            raise SideslipError(f"{where}: {what} {exc}") from None
    drop = _names(table["drop"], f"{what} drop", where) if "drop" in table else ()
    for channel in drop:
        if channel not in SENSOR_CHANNELS:
            raise SideslipError(f"{where}: {what} drop: '{channel}' is not a sensor channel "
                                f"of the simulator (known: {', '.join(SENSOR_CHANNELS)})")
    offsets = table.get("offsets", DEFAULT_OFFSETS)
    from sideslip.learned_offsets import check_mode

    try:
        check_mode(offsets)
    except SideslipError as exc:
        raise SideslipError(f"{where}: {what} {exc}") from None
    return MethodRun(name, method, drop, smooth, told, offsets)


def load_campaign(path: str | Path) -> Campaign:
    """Read a campaign file (:mod:`sideslip.scale.campaign`); a one-line error names the file
    and the key."""
    import sideslip.sim
    from sideslip.methods import REGISTRY

    where = str(path)
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise SideslipError(f"{where}: cannot read the campaign ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SideslipError(f"{where}: not valid TOML ({exc})") from None
    unknown = sorted(set(data) - {"campaign", "truth", "sensors", "method"})
    if unknown:
        raise SideslipError(f"{where}: unknown table [{unknown[0]}] (known: campaign, truth, "
                            "sensors, method)")
    head = _keys(data.get("campaign", {}), "[campaign]",
                 ("maneuvers", "vehicles", "seeds", "methods", "combine", "baselines"), where)
    maneuvers = _names(head.get("maneuvers", list(sideslip.sim.MANEUVERS)),
                       "[campaign] maneuvers", where, tuple(sideslip.sim.MANEUVERS), "maneuver")
    variants = {name: _method(name, t, where, tuple(REGISTRY))
                for name, t in _table(data.get("method", {}), "[method]", where).items()}
    known = {**{m: MethodRun(m, m) for m in REGISTRY}, **variants}
    methods = _names(head.get("methods", list(known)), "[campaign] methods", where,
                     tuple(known), "method")
    seeds_given = head.get("seeds", 1)
    if isinstance(seeds_given, int) and not isinstance(seeds_given, bool) and seeds_given > 0:
        seeds = tuple(range(seeds_given))
    elif isinstance(seeds_given, list) and seeds_given and all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds_given):
        seeds = tuple(seeds_given)
    else:
        raise SideslipError(f"{where}: [campaign] seeds must be a count > 0 or a list of "
                            f"seeds >= 0, got {seeds_given!r}")
    combine = head.get("combine", "product")
    if combine not in COMBINE:
        raise SideslipError(f"{where}: [campaign] combine must be one of {', '.join(COMBINE)}, "
                            f"got {combine!r}")
    truths = tuple(_truth(name, t, where) for name, t in
                   _table(data.get("truth", {"nominal": {}}), "[truth]", where).items())
    sensors = []
    for name, s in _table(data.get("sensors", {"default": {}}), "[sensors]", where).items():
        s = _keys(s, f"[sensors.{name}]", ("scale", "set"), where)
        sensors.append(Variant(name, _factors(s, f"sensors.{name}", ("scale",), where),
                               dict(_table(s.get("set", {}), f"[sensors.{name}] set", where))))
    if not truths or not sensors:
        raise SideslipError(f"{where}: [truth] and [sensors] need a variant each, or none")
    campaign_ = Campaign(
        maneuvers, _names(head.get("vehicles", ["punto"]), "[campaign] vehicles", where),
        seeds, tuple(known[m] for m in methods), truths, tuple(sensors), combine,
        _names(head.get("baselines", list(BASELINES)), "[campaign] baselines", where,
               BASELINES, "baseline"))
    # every vehicle and cell is checked once before anything is submitted
    for vehicle in campaign_.vehicles:
        for truth, sensor in campaign_.cells():
            setup((campaign_.maneuvers[0], vehicle, truth, sensor, 0))
    return campaign_


def _replace(obj: Any, changes: dict[str, Any], what: str) -> Any:
    try:
        return dataclasses.replace(obj, **changes)
    except (TypeError, ValueError) as exc:
        raise SideslipError(f"{what}: {exc}") from None


def setup(run: Run) -> tuple[Any, Any, Any, Any]:
    """(nominal vehicle, truth vehicle, truth simulator parameters or None for their
    defaults, NoiseSpec) of a run, with a one-line error for a field that does not exist or a
    value it refuses."""
    from sideslip.params import NoiseSpec, load_vehicle
    from sideslip.sim import TruthParams

    _, vname, truth, sensors, _ = run
    nominal = load_vehicle(vname)
    sections = {}
    for section in SECTIONS:
        part = getattr(nominal, section)
        factors = truth.factors.get(section, {})
        where = f"truth '{truth.name}': {section}"
        try:
            scaled = {k: getattr(part, k) * f for k, f in factors.items()}
        except AttributeError as exc:
            raise SideslipError(f"{where}: {exc}") from None
        sections[section] = _replace(part, {**scaled, **truth.values.get(section, {})}, where)
    true_vehicle = dataclasses.replace(nominal, **sections)
    params = None
    if truth.simulator:
        params = _replace(TruthParams.for_vehicle(true_vehicle), truth.simulator,
                          f"truth '{truth.name}': simulator")
    noise = NoiseSpec()
    try:
        scaled = {k: getattr(noise, k) * f for k, f in sensors.factors.get("scale", {}).items()}
    except AttributeError as exc:
        raise SideslipError(f"sensors '{sensors.name}': {exc}") from None
    noise = _replace(noise, {**scaled, **sensors.values}, f"sensors '{sensors.name}'")
    return nominal, true_vehicle, params, noise
