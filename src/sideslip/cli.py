"""Command line: ``sideslip simulate | maneuvers | vehicles | info | estimate | report |
identify | live | batch | campaign | evaluate | demo``.

Thin by design: parse, call the library, write. Heavy imports live inside the subcommands so that
``sideslip --help`` starts fast. Bad input ends in one line on stderr and exit status 2 (usage
errors too, through :func:`main`); SIGTERM unwinds like Ctrl-C, so no partial output is left.
"""

from __future__ import annotations

import contextlib
import enum
import json
import math
import os
import signal
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import wraps
from pathlib import Path
from typing import Any, TypeVar

import typer

from sideslip import termination
from sideslip.errors import SideslipError
from sideslip.methods import DEFAULT_METHOD, DEFAULT_OFFSETS, OFFSET_MODES, REGISTRY

#: The ``--method`` choices, from :data:`sideslip.methods.REGISTRY`.
Method = enum.Enum("Method", {name: name for name in REGISTRY}, type=str)  # type: ignore[misc]
OffsetMode = enum.Enum("OffsetMode", {m: m for m in OFFSET_MODES}, type=str)  # type: ignore[misc]

_METHOD_HELP = ("Estimator: robust (adaptive UKF bank + GNSS, the most accurate; docs/robust.md), "
                "ekf (the paper's EKF, ~5x faster), ukf (unscented KF on the paper's model).")
_JSON_HELP = "Print the result as JSON on stdout instead of text."
#: ``--offsets`` of every command that estimates (estimate, report, batch, live).
_OFFSETS_OPTION = typer.Option(DEFAULT_OFFSETS, "--offsets",
                               help="online: learn the steer offset, yaw-rate bias and ay "
                               "offset a sensors file does not give, where the log excites "
                               "them (docs/offsets.md); off: none.")

app = typer.Typer(add_completion=True, no_args_is_help=True,
                  help="Estimate vehicle sideslip, tire forces and friction use; simulate runs.")

F = TypeVar("F", bound=Callable[..., Any])


def _version(value: bool) -> None:
    if value:
        from sideslip import __version__

        typer.echo(f"sideslip {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """Estimate vehicle sideslip, tire forces and friction use; simulate runs.

    A log or output of `-` is stdin/stdout (CSV). `sideslip COMMAND --help` for each command.
    """


def _one_line_errors(func: F) -> F:
    """Turn expected failures into ``error: <one line>`` and exit status 2."""

    @wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except SideslipError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        except (OSError, MemoryError) as exc:
            typer.echo(f"error: {exc.__class__.__name__}: {exc}", err=True)
            raise typer.Exit(2) from None

    return wrapper  # type: ignore[return-value]


def _out_kind(path: Path) -> None:
    if str(path) != "-" and path.suffix.lower() not in (".csv", ".parquet", ".pq"):
        raise SideslipError(f"{path}: output must end in .csv or .parquet (or be - for stdout)")


def _print_json(value: Any) -> None:
    typer.echo(json.dumps(value, indent=2, default=str))


def _stdout_and_json(out: Path, as_json: bool) -> None:
    if as_json and str(out) == "-":
        raise SideslipError("--json and --out - both print to stdout: pick one")


@app.command()
@_one_line_errors
def simulate(
    maneuver: str = typer.Option("paper-sine", help="Maneuver name (see `sideslip maneuvers`)."),
    vehicle: str = typer.Option("punto", help="Preset name (see `sideslip vehicles`) or "
                                "vehicle TOML file."),
    seed: int = typer.Option(0, help="Seed of the sensor noise."),
    rate: float = typer.Option(100.0, help="Recording rate [Hz]; must divide 1000."),
    duration: float | None = typer.Option(None, help="Length of the run [s] (default: the "
                                          "maneuver's own)."),
    speed: float | None = typer.Option(None, help="Target speed [m/s] of the maneuvers that "
                                       "have one (all but circle)."),
    out: Path = typer.Option(Path("run.csv"), help="Output file, .csv or .parquet; - for CSV "
                             "on stdout."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar or summary."),
    as_json: bool = typer.Option(False, "--json", help=_JSON_HELP),
) -> None:
    """Simulate a maneuver; write sensor and true_* channels."""
    from sideslip.api import simulate as run_sim
    from sideslip.io.progress import sample_progress, status
    from sideslip.io.stdio import stdout_output
    from sideslip.io.tables import write_recording
    from sideslip.sim.maneuvers import get_maneuver
    from sideslip.sim.simulate import sample_count

    _out_kind(out)
    _stdout_and_json(out, as_json)
    man = get_maneuver(maneuver, **({} if speed is None else {"speed": speed}))
    length = man.duration if duration is None else duration
    total = sample_count(length, rate) if min(length, rate) > 0 and \
        math.isfinite(length * rate) else 1
    with sample_progress(total, f"simulating {man.name}", enabled=not quiet) as progress:
        rec = run_sim(man, vehicle=vehicle, seed=seed, rate=rate, duration=duration,
                      progress=progress)
    with stdout_output(out) as target, status(f"writing {out}", enabled=not quiet):
        write_recording(rec, target)
    if as_json:
        _print_json({"out": str(out), "samples": len(rec), "duration": rec.duration,
                     "channels": list(rec.names), "maneuver": man.name,
                     "maneuver_params": dict(man.params),
                     "vehicle": rec.metadata["vehicle"], "seed": seed, "rate": rate})
    elif not quiet:
        typer.echo(f"wrote {'<stdout>' if str(out) == '-' else out}: {len(rec)} samples, "
                   f"{rec.duration:.2f} s, {len(rec.names)} channels", err=str(out) == "-")


@app.command()
@_one_line_errors
def maneuvers(as_json: bool = typer.Option(False, "--json", help=_JSON_HELP)) -> None:
    """List the built-in maneuvers."""
    from sideslip.sim import list_maneuvers
    from sideslip.sim.maneuvers import maneuver_parameters

    if as_json:
        _print_json([{"name": n, "description": d, "parameters": maneuver_parameters(n)}
                     for n, d in list_maneuvers()])
        return
    for name, description in list_maneuvers():
        typer.echo(f"{name:<12} {description}")


@app.command()
@_one_line_errors
def vehicles(as_json: bool = typer.Option(False, "--json", help=_JSON_HELP)) -> None:
    """List the vehicle presets (for --vehicle), one line each."""
    import dataclasses

    from sideslip.params.loader import available_presets, load_vehicle

    cars = {name: load_vehicle(name) for name in available_presets()}
    if as_json:
        _print_json([{"preset": name, "wheelbase": car.wheelbase, **dataclasses.asdict(car)}
                     for name, car in cars.items()])
        return
    for name, car in cars.items():
        typer.echo(f"{name:<8} {car.name}: {car.body.mass:.0f} kg, wheelbase "
                   f"{car.wheelbase:.2f} m, CG height {car.body.cg_height:.2f} m, "
                   f"mu {car.tires.friction:g}")


@app.command()
@_one_line_errors
def info(
    log: Path = typer.Argument(..., help="Log: .csv, .parquet, .bag, rosbag2 folder, .db3, "
                               ".mcap, .mf4; CAN logs .blf, .asc, .log, .trc."),
    dbc: list[Path] = typer.Option([], "--dbc", help="DBC file that decodes a CAN log "
                                   "(repeat for several); an .mf4 with --dbc is a bus log."),
    write_map: Path | None = typer.Option(None, "--write-map", help="Also write a starter "
                                          "channel map (TOML) guessed from the log; check its "
                                          "TODO lines."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
    as_json: bool = typer.Option(False, "--json", help=_JSON_HELP),
) -> None:
    """List a log's columns, topics or channels with types, counts and rates."""
    from sideslip.io.atomic import write_atomic
    from sideslip.io.log_info import log_info
    from sideslip.io.starter_map import starter_map

    found = log_info(log, progress=not quiet, dbc=tuple(dbc))
    if write_map is not None:
        text = starter_map(found)

        def write(tmp: Path) -> None:
            tmp.write_text(text, encoding="utf-8")

        write_atomic(write_map, write)
    if as_json:
        _print_json({**found.to_dict(), "map": None if write_map is None else str(write_map)})
        return
    from sideslip._console import print_info

    print_info(found)
    if write_map is not None:
        typer.echo(f"wrote {write_map}: a starter channel map; check its TODO lines, then "
                   f"sideslip estimate {log} --channels {write_map}")


@app.command()
@_one_line_errors
def estimate(
    log: Path = typer.Argument(..., help="Input log: .csv, .parquet, .bag, rosbag2 folder, "
                               ".db3, .mcap, .mf4 (ROS/MDF need --channels); - reads a CSV "
                               "(or Parquet) from stdin."),
    vehicle: str = typer.Option("punto", help="Preset name (see `sideslip vehicles`) or "
                                "vehicle TOML file."),
    method: Method = typer.Option(DEFAULT_METHOD, help=_METHOD_HELP),
    out: Path = typer.Option(Path("estimates.csv"), help="Output file: .csv, .parquet, .mcap "
                             "(Foxglove/PlotJuggler) or .mf4; - writes CSV to stdout."),
    channels: Path | None = typer.Option(None, "--channels",
                                         help="Channel map TOML (docs/logs.md; `sideslip info "
                                         "LOG --write-map` writes a starter)."),
    sensors: Path | None = typer.Option(None, "--sensors",
                                        help="Sensors TOML: noise levels, offsets, IMU position "
                                        "(default: the noise the log shows; docs/logs.md)."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar, warnings or summary."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary (rows, valid rows, "
                                 "method, vehicle, warnings) as JSON on stdout."),
    smooth: bool = typer.Option(False, "--smooth", help="Offline best estimate: the method's "
                                "RTS smoother (uses the samples after each one; "
                                "docs/smoother.md). Default: the causal filter."),
    offsets: OffsetMode = _OFFSETS_OPTION,
) -> None:
    """Estimate sideslip, tire forces and friction use from a log."""
    from functools import partial

    from sideslip.api import estimate_to_file
    from sideslip.io.stdio import stdin_log, stdout_output
    from sideslip.io.writers import OUTPUT_SUFFIXES

    if str(out) != "-" and out.suffix.lower() not in OUTPUT_SUFFIXES:
        raise SideslipError(f"{out}: output must end in {', '.join(OUTPUT_SUFFIXES)} "
                            "(or be - for CSV on stdout)")
    _stdout_and_json(out, as_json)
    # Arrow's default pool (mimalloc) keeps freed pages mapped after release_unused: the
    # system allocator gives them back (~15 MB less peak RSS for 1 hour of 100 Hz, same speed)
    os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")
    with stdin_log(log) as source, stdout_output(out) as target:
        rec = _read_log(source, channels, quiet)
        # streamed: the estimates are written piece by piece, never held for the whole log
        run = partial(estimate_to_file, out=target, sensors=sensors, smooth=smooth,
                      offsets=offsets.value,
                      time_offset=float(rec.metadata.get("time_offset", 0.0)))
        with _numba_without_blas():
            written = _run_estimate(run, rec, vehicle, method.value, quiet, streamed=True)
    meta = written.metadata
    if as_json:
        _print_json({"out": str(out), "rows": written.rows, "valid": written.valid,
                     "method": meta.get("method", method.value), "vehicle": meta.get("vehicle"),
                     "smoother": meta.get("smoother"),
                     "warnings": list(meta.get("warnings", [])),
                     "noise_from_log": meta.get("noise_from_log"),
                     "offsets": meta.get("offsets")})
    elif not quiet:
        typer.echo(f"wrote {'<stdout>' if str(out) == '-' else out}: {written.rows} rows, "
                   f"{written.valid} valid (method {meta.get('method', method.value)}"
                   f"{', ' + str(meta['smoother']) + ' smoother' if meta.get('smoother') else ''})",
                   err=str(out) == "-")
        levels = _noise_levels(meta.get("noise_from_log") or {})
        if levels:
            typer.echo(f"sensor noise from the log: {levels}", err=str(out) == "-")
        learned = (meta.get("offsets") or {}).get("note")
        if learned:
            typer.echo(learned, err=str(out) == "-")


def _noise_levels(found: dict[str, Any]) -> str:
    """The white-noise levels a log gave, in the units a user reads (degrees at the edge)."""
    shown = []
    for channel, unit, scale in (("ax", "m/s^2", 1.0), ("ay", "m/s^2", 1.0),
                                 ("yaw_rate", "deg/s", math.degrees(1.0)),
                                 ("steer", "deg", math.degrees(1.0)),
                                 ("omega_rl", "rad/s", 1.0), ("vx", "m/s", 1.0),
                                 ("pos_x", "m", 1.0), ("heading", "deg", math.degrees(1.0))):
        value = found.get("channels", {}).get(channel)
        if value is not None:
            shown.append(f"{channel} {value * scale:.3g} {unit}")
    return ", ".join(shown)


@contextmanager
def _numba_without_blas() -> Iterator[None]:
    """Let numba find no BLAS while it sets up its CPU target in this process.

    The first compiled function a process loads makes numba import ``scipy.linalg`` only to
    learn whether ``np.dot``/``np.linalg`` can be compiled (0.2-0.6 s and ~8 MB, measured on
    the 1-hour log, of the 3 s budget of docs/performance.md). sideslip's compiled loops use
    neither, so ``estimate`` hides ``scipy.linalg.cython_blas`` for that moment; the name is
    importable again afterwards. Skipped where scipy.linalg or numba's array maths are already
    loaded (nothing to save).
    """
    name = "scipy.linalg.cython_blas"
    if "scipy.linalg" in sys.modules or "numba.np.arraymath" in sys.modules:
        yield
        return
    sys.modules[name] = None  # type: ignore[assignment]  # makes 'import' raise ImportError
    try:
        yield
    finally:
        if name in sys.modules and sys.modules[name] is None:
            del sys.modules[name]


@app.command()
@_one_line_errors
def report(
    log: Path = typer.Argument(..., help="Input log (as for `estimate`)."),
    vehicle: str = typer.Option("punto", help="Preset name or vehicle TOML file."),
    method: Method = typer.Option(DEFAULT_METHOD, help=_METHOD_HELP),
    out: Path = typer.Option(Path("report.html"), help="Output HTML page."),
    channels: Path | None = typer.Option(None, "--channels",
                                         help="Channel map TOML (docs/logs.md)."),
    smooth: bool = typer.Option(False, "--smooth", help="Also the method's smoother: its "
                                "beta and band beside the causal filter's ("
                                "docs/smoother.md)."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar, warnings or summary."),
    offsets: OffsetMode = _OFFSETS_OPTION,
) -> None:
    """Estimate, then write one self-contained HTML page: summary, figures, metrics."""
    from functools import partial

    from sideslip.report import estimate_report

    if out.suffix.lower() not in (".html", ".htm"):
        raise SideslipError(f"{out}: report must end in .html")
    rec = _read_log(log, channels, quiet)
    # streamed: each piece of the filter is drawn and dropped, never held for the whole log
    written = _run_estimate(partial(estimate_report, path=out, smooth=smooth,
                                    offsets=offsets.value), rec, vehicle, method.value, quiet,
                            streamed=True)
    if not quiet:
        typer.echo(f"wrote {out}")
        learned = (written.metadata.get("offsets") or {}).get("note")
        if learned:
            typer.echo(learned)


@app.command()
@_one_line_errors
def identify(
    log: Path = typer.Argument(..., help="Input log (as for `estimate`)."),
    vehicle: str = typer.Option("punto", help="The start: preset name or vehicle TOML file."),
    out: Path = typer.Option(Path("identified.toml"), help="The identified vehicle TOML."),
    channels: Path | None = typer.Option(None, "--channels",
                                         help="Channel map TOML (docs/logs.md)."),
    report: Path | None = typer.Option(None, "--report", help="Also an HTML page of the fit: "
                                       "the values with their intervals, beta with the given "
                                       "and the identified file."),
    quiet: bool = typer.Option(False, "--quiet", help="No summary."),
) -> None:
    """Fit cornering stiffness, relaxation length and steer offset to a log (docs/identify.md)."""
    import math

    from sideslip.identification import PARAMETERS
    from sideslip.identification import identify as fit
    from sideslip.io.atomic import write_atomic
    from sideslip.params.loader import load_vehicle

    if out.suffix.lower() != ".toml":
        raise SideslipError(f"{out}: the identified vehicle file must end in .toml")
    if report is not None and report.suffix.lower() not in (".html", ".htm"):
        raise SideslipError(f"{report}: report must end in .html")
    rec = _read_log(log, channels, quiet)
    start = load_vehicle(vehicle)
    with _numba_without_blas():
        found = fit(rec, start)
    text = found.to_toml()

    def write(path: Path) -> None:
        path.write_text(text, encoding="utf-8")

    write_atomic(out, write)
    if report is not None:
        from sideslip.identify_report import identify_report

        identify_report(rec, start, found, report)
    if quiet:
        return
    for name in PARAMETERS:
        value, std = found.values[name], found.std[name]
        shown = (f"{math.degrees(value):+.3f} +- {math.degrees(2 * std):.3f} deg"
                 if name == "steer_offset" else f"{value:.4g} +- {2 * std:.2g}")
        typer.echo(f"{name}: {shown}" + ("" if found.determined[name] else
                                          f"  (not identified: {found.reasons[name]})"))
    typer.echo(f"wrote {out}" + (f" and {report}" if report is not None else ""))


def _read_log(log: Path, channels: Path | None, quiet: bool) -> Any:
    """Read through the channel map; plausibility warnings as ``warning:`` lines on stderr."""
    import warnings

    from sideslip.api import read

    with warnings.catch_warnings(record=True):
        warnings.simplefilter("ignore")
        rec = read(log, channels=channels, progress=not quiet)
    if not quiet:
        for text in rec.metadata.get("warnings", []):
            typer.echo(f"warning: {text}", err=True)
    return rec


def _run_estimate(run: Any, rec: Any, vehicle: str, method: str, quiet: bool,
                  streamed: bool = False) -> Any:
    """Estimate (``run`` returns estimates or a written-file summary, either with ``metadata``);
    the estimator's warnings (stuck sensors ...) as ``warning:`` lines on stderr.

    ``streamed``: ``run`` takes ``progress=`` (called with the samples of each piece done), and
    a progress bar shows samples, rate and time left; otherwise a spinner.
    """
    import warnings

    from sideslip.io.progress import sample_progress, status

    with warnings.catch_warnings(record=True):
        warnings.simplefilter("ignore")
        if quiet:
            return run(rec, vehicle=vehicle, method=method)
        _note_first_compile()
        if streamed:
            with sample_progress(len(rec), f"estimating ({method})") as progress:
                est = run(rec, vehicle=vehicle, method=method, progress=progress)
        else:
            with status(f"estimating ({len(rec)} samples)"):
                est = run(rec, vehicle=vehicle, method=method)
    for text in est.metadata.get("warnings", []):
        typer.echo(f"warning: {text}", err=True)
    return est


def _note_first_compile() -> None:
    """Say, once per install (and after an upgrade), that this run compiles the loops."""
    from sideslip._jit import compiled, compiles_first

    if compiles_first():
        typer.echo("note: compiling the filters for this machine, once (a few minutes); later "
                   "runs start in seconds", err=True)
        compiled()


@app.command()
@_one_line_errors
def live(
    interface: str = typer.Option("socketcan", help="python-can interface: socketcan, pcan, "
                                  "kvaser, vector, virtual (no hardware) ..."),
    channel: str = typer.Option("can0", help="The interface's channel (can0, PCAN_USBBUS1, "
                                "0; any name for virtual)."),
    dbc: list[Path] = typer.Option([], "--dbc", help="DBC file that decodes the bus (repeat "
                                   "for several); replaces the dbc of the map's input table."),
    channels: Path = typer.Option(..., "--channels", help="Channel map TOML with "
                                  "'MESSAGE.SIGNAL' sources (docs/logs.md)."),
    vehicle: str = typer.Option("punto", help="Preset name (see `sideslip vehicles`) or "
                                "vehicle TOML file."),
    method: Method = typer.Option("ekf", help="Estimator (a causal one; default the paper's "
                                  "EKF). " + _METHOD_HELP),
    sensors: Path | None = typer.Option(None, "--sensors", help="Sensors TOML: noise levels, "
                                        "offsets, IMU position (docs/logs.md)."),
    out: Path | None = typer.Option(None, help="Record the estimates: .csv, .parquet, .mcap or "
                                    ".mf4, complete after Ctrl-C or SIGTERM."),
    duration: float | None = typer.Option(None, help="Stop after this many seconds (default: "
                                          "at Ctrl-C or SIGTERM)."),
    offsets: OffsetMode = _OFFSETS_OPTION,
) -> None:
    """Estimate live from a CAN bus: a live view on a terminal, a summary at the end.

    Ctrl-C and SIGTERM end the run (exit status 0): the estimates so far are written.
    """
    from sideslip.live import live as run_live

    summary = run_live(interface=interface, channel=channel, channels=channels, dbc=dbc,
                       vehicle=vehicle, method=method.value, sensors=sensors, out=out,
                       duration=duration, offsets=offsets.value)
    for line in summary.lines():
        typer.echo(line)


@app.command()
@_one_line_errors
def batch(
    logs: list[str] = typer.Argument(..., help="Logs: glob patterns (quote them: "
                                     "'logs/**/*.mcap', ** for any depth) or paths."),
    out: Path = typer.Option(..., "--out", help="Output folder: one estimates file per log "
                             "(its path below the patterns' root), summary.parquet."),
    vehicle: str = typer.Option("punto", help="Preset name (see `sideslip vehicles`) or "
                                "vehicle TOML file."),
    method: Method = typer.Option(DEFAULT_METHOD, help=_METHOD_HELP),
    channels: Path | None = typer.Option(None, "--channels",
                                         help="Channel map TOML (docs/logs.md), for all logs."),
    result_format: str = typer.Option("parquet", "--format", help="Estimates format: parquet, "
                                      "csv, mcap or mf4."),
    scheduler: str | None = typer.Option(None, "--scheduler", help="Address of a running Dask "
                                         "scheduler (tcp://host:8786); default: a local "
                                         "cluster."),
    workers: int | None = typer.Option(None, "--workers", help="Worker processes of the local "
                                       "cluster (default: one per CPU)."),
    force: bool = typer.Option(False, "--force", help="Estimate every log again, also those "
                               "whose results are done."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar or table; the "
                               "summary line only."),
    offsets: OffsetMode = _OFFSETS_OPTION,
) -> None:
    """Estimate many logs on Dask, one task per log; a summary table of all (docs/scale.md).

    A re-run skips the logs whose results are done and newer than the log, the vehicle, the
    map, the method and the offsets mode; a log that fails gets its error in the summary, the
    others go on (exit status 1 when any failed).
    """
    from sideslip.io.progress import progress_bar
    from sideslip.scale.batch_run import check_cluster, connect, dashboard_link, plan, run

    check_cluster(scheduler, workers)
    the_plan = plan(logs, out, vehicle=vehicle, channels=channels, method=method.value,
                    suffix=f".{result_format.lower().lstrip('.')}", force=force,
                    offsets=offsets.value)
    if not quiet:
        typer.echo(f"logs: {len(the_plan.logs)}, done before: {len(the_plan.done)}", err=True)
    with contextlib.ExitStack() as stack:
        client = None
        if the_plan.tasks:
            client = stack.enter_context(connect(scheduler, workers))
            link = dashboard_link(client)
            if not quiet and link:
                typer.echo(f"dashboard: {link}", err=True)
        bar = stack.enter_context(progress_bar(not quiet))
        bar.start(len(the_plan.logs), "estimating logs", unit="logs")
        samples = bar.another()
        samples.start(None, "samples estimated", unit="samples")
        summary = run(the_plan, client, on_result=lambda row: bar.advance(1),
                      on_samples=samples.advance)
    if not quiet:
        from sideslip._console import print_batch

        print_batch(summary, the_plan.root)
    counts = summary["status"].value_counts()
    typer.echo(f"wrote {out / 'summary.parquet'}: {len(summary)} logs, "
               f"{counts.get('done', 0)} estimated, {counts.get('skipped', 0)} done before, "
               f"{counts.get('failed', 0)} failed")
    if counts.get("failed", 0):
        raise typer.Exit(1)


@app.command()
@_one_line_errors
def campaign(
    config: Path = typer.Argument(..., help="Campaign TOML (docs/scale.md, \"Campaigns\")."),
    out: Path = typer.Option(Path("campaign"), help="Output folder: campaign.parquet."),
    scheduler: str | None = typer.Option(None, "--scheduler", help="Address of a running Dask "
                                         "scheduler; default: a local cluster."),
    workers: int | None = typer.Option(None, "--workers", help="Worker processes of the local "
                                       "cluster (default: one per CPU); 0 runs here, serially."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Simulate and estimate a Monte Carlo campaign on Dask; one tidy table of scores."""
    from sideslip.scale.batch_run import check_cluster, connect
    from sideslip.scale.campaign import TABLE_NAME, load_campaign, summary
    from sideslip.scale.campaign import campaign as run_campaign

    plan = load_campaign(config)
    local = workers == 0
    if not local:
        check_cluster(scheduler, workers)
    with contextlib.ExitStack() as stack:
        client = None if local else stack.enter_context(connect(scheduler, workers))
        frame = run_campaign(plan, client=client, out=out)
    table = summary(frame)
    if as_json:
        _print_json(table.to_dict(orient="records"))
    else:
        typer.echo(table.to_string(index=False, float_format=lambda x: f"{x:.4f}"))
    failed = int((frame["error"] != "").sum())
    typer.echo(f"wrote {out / TABLE_NAME}: {len(plan.runs())} runs, {len(frame)} rows"
               + (f", {failed} failed" if failed else ""), err=as_json)


@app.command()
@_one_line_errors
def evaluate(
    log: Path = typer.Argument(..., help="Recording with true_* channels."),
    estimates: Path = typer.Argument(..., help="Estimates file of that recording."),
    vehicle: str = typer.Option(None, help="Vehicle for the baselines (default: the one the "
                                "estimates were made with)."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of a table."),
) -> None:
    """Score estimates against the truth of a simulated log."""
    from sideslip._console import print_metrics
    from sideslip.api import evaluate as run_evaluate

    # any output format; rows matched to the recording by time, not by count
    metrics = run_evaluate(estimates, log, vehicle=vehicle)
    unmatched = metrics.info.get("unmatched_rows", 0)
    if unmatched:
        typer.echo(f"note: {unmatched} of {metrics.info['estimate_rows']} rows of {estimates} "
                   f"are outside {log}'s time range (or in a hole in it): not scored", err=True)
    if as_json:
        typer.echo(json.dumps(metrics.to_dict(), indent=2))
    else:
        print_metrics(metrics)


@app.command()
@_one_line_errors
def demo(
    out: Path = typer.Option(Path("sideslip-demo"), help="Folder for the figures and files."),
    seed: int = typer.Option(0, help="Seed of the sensor noise."),
    method: Method = typer.Option("ekf", help="Estimator (default the paper's EKF). "
                                  + _METHOD_HELP),
    vehicle: str = typer.Option("punto", help="Preset name (see `sideslip vehicles`) or "
                                "vehicle TOML file, simulated and assumed."),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics and the files "
                                 "written as JSON instead of tables."),
) -> None:
    """The paper's test: paper-sine, estimate + kinematic beta, metrics and figures
    (default: the EKF on the punto, as in the paper)."""
    from sideslip._console import print_metrics
    from sideslip.api import estimate as run_estimate
    from sideslip.api import evaluate as run_evaluate
    from sideslip.api import simulate as run_sim
    from sideslip.io.atomic import write_atomic
    from sideslip.io.tables import write_estimates, write_recording
    from sideslip.plots import paper_figures

    rec = run_sim("paper-sine", vehicle=vehicle, seed=seed, rate=100.0)
    _note_first_compile()
    est = run_estimate(rec, vehicle=vehicle, method=method.value)
    metrics = run_evaluate(est, rec)
    out.mkdir(parents=True, exist_ok=True)
    write_recording(rec, out / "run.csv")
    write_estimates(est, out / "estimates.csv")
    text = json.dumps(metrics.to_dict(), indent=2)

    def write_metrics(tmp: Path) -> None:
        tmp.write_text(text)

    write_atomic(out / "metrics.json", write_metrics)
    if not as_json:
        print_metrics(metrics)
    files = [out / "run.csv", out / "estimates.csv", out / "metrics.json"]
    for path in paper_figures(rec, est, out):
        files.append(path)
        if not as_json:
            typer.echo(f"wrote {path}")
    if as_json:
        _print_json({**metrics.to_dict(), "files": [str(f) for f in files]})


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``sideslip`` script (and ``python -m sideslip``).

    Usage errors (a bad option value, a missing argument) are one ``error:`` line too, exit
    status 2. SIGTERM raises inside the command, so outputs in progress are removed; exit
    status 143 (128 + 15), as a process killed by SIGTERM reports. Ctrl-C: 130.
    """
    import threading
    from importlib import import_module

    import typer.core

    # the click typer runs on: typer >= 0.26 vendors it as typer._click and exports no
    # UsageError (a separately installed click's classes would not match); older typer
    # depends on click itself
    click: Any = getattr(typer.core, "_click", None) or import_module("click")
    previous: Any = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.getsignal(signal.SIGTERM)

        def on_sigterm(signum: int, frame: Any) -> None:
            # a second SIGTERM during the clean-up ends the process at once
            signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)
            termination.request(128 + signum)  # raised here, and again after the next piece

        signal.signal(signal.SIGTERM, on_sigterm)
    no_args = getattr(click.exceptions, "NoArgsIsHelpError", ())
    try:
        code = app(args=argv, prog_name="sideslip", standalone_mode=False)
    except termination.Terminated as exc:
        typer.echo("terminated", err=True)
        code = exc.code
    except no_args as exc:  # `sideslip` alone: the help
        exc.show()
        code = exc.exit_code
    except click.exceptions.UsageError as exc:
        hint = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
        typer.echo(f"error: {' '.join(exc.format_message().split())}{hint}", err=True)
        code = 2
    except click.exceptions.ClickException as exc:  # pragma: no cover - no other kind raised
        exc.show()
        code = exc.exit_code
    except typer.Abort:  # Ctrl-C (older typer), EOF on a prompt
        typer.echo("interrupted", err=True)
        code = 130
    finally:
        termination.clear()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
