"""Command line: ``sideslip simulate | maneuvers | estimate | report | evaluate | demo``.

Thin by design: parse, call the library, write. Heavy imports live inside the subcommands so that
``sideslip --help`` starts fast. Bad input ends in one line on stderr and exit status 2.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import wraps
from pathlib import Path
from typing import Any, TypeVar

import typer

from sideslip.errors import SideslipError
from sideslip.methods import DEFAULT_METHOD

_METHOD_HELP = ("Estimator: robust (adaptive UKF bank + GNSS, the most accurate; docs/robust.md), "
                "ekf (the paper's EKF, ~5x faster), ukf.")

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Estimate vehicle sideslip, tire forces and friction use; simulate runs.")

F = TypeVar("F", bound=Callable[..., Any])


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
    if path.suffix.lower() not in (".csv", ".parquet", ".pq"):
        raise SideslipError(f"{path}: output must end in .csv or .parquet")


@app.command()
@_one_line_errors
def simulate(
    maneuver: str = typer.Option("paper-sine", help="Maneuver name (see `sideslip maneuvers`)."),
    vehicle: str = typer.Option("punto", help="Preset name or vehicle TOML file."),
    seed: int = typer.Option(0, help="Seed of the sensor noise."),
    rate: float = typer.Option(100.0, help="Recording rate [Hz]."),
    out: Path = typer.Option(Path("run.csv"), help="Output file, .csv or .parquet."),
) -> None:
    """Simulate a maneuver; write sensor and true_* channels."""
    from sideslip.api import simulate as run_sim
    from sideslip.io.tables import write_recording

    _out_kind(out)
    rec = run_sim(maneuver, vehicle=vehicle, seed=seed, rate=rate)
    write_recording(rec, out)
    typer.echo(f"wrote {out}: {len(rec)} samples, {rec.duration:.2f} s, "
               f"{len(rec.names)} channels")


@app.command()
@_one_line_errors
def maneuvers() -> None:
    """List the built-in maneuvers."""
    from sideslip.sim import list_maneuvers

    for name, description in list_maneuvers():
        typer.echo(f"{name:<12} {description}")


@app.command()
@_one_line_errors
def estimate(
    log: Path = typer.Argument(..., help="Input log: .csv, .parquet, .bag, rosbag2 folder, "
                               ".db3, .mcap, .mf4 (ROS/MDF need --channels)."),
    vehicle: str = typer.Option("punto", help="Preset name or vehicle TOML file."),
    method: str = typer.Option(DEFAULT_METHOD, help=_METHOD_HELP),
    out: Path = typer.Option(Path("estimates.csv"), help="Output file: .csv, .parquet, .mcap "
                             "(Foxglove/PlotJuggler) or .mf4."),
    channels: Path | None = typer.Option(None, "--channels",
                                         help="Channel map TOML (docs/logs.md)."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar, warnings or summary."),
) -> None:
    """Estimate sideslip, tire forces and friction use from a log."""
    from functools import partial

    from sideslip.api import estimate_to_file
    from sideslip.io.writers import OUTPUT_SUFFIXES

    if out.suffix.lower() not in OUTPUT_SUFFIXES:
        raise SideslipError(f"{out}: output must end in {', '.join(OUTPUT_SUFFIXES)}")
    # Arrow's default pool (mimalloc) keeps freed pages mapped after release_unused: the
    # system allocator gives them back (~15 MB less peak RSS for 1 hour of 100 Hz, same speed)
    os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")
    rec = _read_log(log, channels, quiet)
    # streamed: the estimates are written piece by piece, never held for the whole log
    run = partial(estimate_to_file, out=out,
                  time_offset=float(rec.metadata.get("time_offset", 0.0)))
    with _numba_without_blas():
        written = _run_estimate(run, rec, vehicle, method, quiet)
    if not quiet:
        typer.echo(f"wrote {out}: {written.rows} rows, {written.valid} valid "
                   f"(method {written.metadata.get('method', method)})")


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
    method: str = typer.Option(DEFAULT_METHOD, help=_METHOD_HELP),
    out: Path = typer.Option(Path("report.html"), help="Output HTML page."),
    channels: Path | None = typer.Option(None, "--channels",
                                         help="Channel map TOML (docs/logs.md)."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar, warnings or summary."),
) -> None:
    """Estimate, then write one self-contained HTML page: summary, figures, metrics."""
    from functools import partial

    from sideslip.report import estimate_report

    if out.suffix.lower() not in (".html", ".htm"):
        raise SideslipError(f"{out}: report must end in .html")
    rec = _read_log(log, channels, quiet)
    # streamed: each piece of the filter is drawn and dropped, never held for the whole log
    _run_estimate(partial(estimate_report, path=out), rec, vehicle, method, quiet)
    if not quiet:
        typer.echo(f"wrote {out}")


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


def _run_estimate(run: Any, rec: Any, vehicle: str, method: str, quiet: bool) -> Any:
    """Estimate (``run`` returns estimates or a written-file summary, either with ``metadata``);
    the estimator's warnings (stuck sensors ...) as ``warning:`` lines on stderr."""
    import warnings

    with warnings.catch_warnings(record=True):
        warnings.simplefilter("ignore")
        if quiet:
            return run(rec, vehicle=vehicle, method=method)
        hint = _slow_backend_hint(method, len(rec))
        if hint:
            typer.echo(hint, err=True)
        from rich.console import Console

        with Console(stderr=True).status(f"estimating ({len(rec)} samples)"):
            est = run(rec, vehicle=vehicle, method=method)
    for text in est.metadata.get("warnings", []):
        typer.echo(f"warning: {text}", err=True)
    return est


def _slow_backend_hint(method: str, samples: int, min_seconds: float = 30.0) -> str | None:
    """A note that numba would help, when it is missing and the log would take more than
    ``min_seconds`` on the numpy reference (the default ``robust`` runs ~560 samples/s there)."""
    from importlib.util import find_spec

    from sideslip.methods import NUMPY_SAMPLES_PER_S

    rate = NUMPY_SAMPLES_PER_S.get(method)
    if rate is None or find_spec("numba") is not None or samples / rate < min_seconds:
        return None
    return (f"note: numba is not installed, so '{method}' runs as numpy (~{rate:,.0f} "
            f"samples/s: ~{samples / rate / 60:.0f} min for these {samples} samples); "
            "pip install 'sideslip[fast]' compiles it (40-800x faster)")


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
        _print_metrics(metrics)


@app.command()
@_one_line_errors
def demo(
    out: Path = typer.Option(Path("sideslip-demo"), help="Folder for the figures and files."),
    seed: int = typer.Option(0, help="Seed of the sensor noise."),
) -> None:
    """The paper's test: paper-sine on the punto, EKF + kinematic beta, metrics and figures."""
    from sideslip.api import estimate as run_estimate
    from sideslip.api import evaluate as run_evaluate
    from sideslip.api import simulate as run_sim
    from sideslip.io.atomic import write_atomic
    from sideslip.io.tables import write_estimates, write_recording
    from sideslip.plots import paper_figures

    rec = run_sim("paper-sine", vehicle="punto", seed=seed, rate=100.0)
    est = run_estimate(rec, vehicle="punto", method="ekf")
    metrics = run_evaluate(est, rec)
    out.mkdir(parents=True, exist_ok=True)
    write_recording(rec, out / "run.csv")
    write_estimates(est, out / "estimates.csv")
    text = json.dumps(metrics.to_dict(), indent=2)

    def write_metrics(tmp: Path) -> None:
        tmp.write_text(text)

    write_atomic(out / "metrics.json", write_metrics)
    _print_metrics(metrics)
    for path in paper_figures(rec, est, out):
        typer.echo(f"wrote {path}")


def _print_metrics(metrics: Any) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    table = Table(title=f"{metrics.info.get('method', '')} on {metrics.info.get('vehicle', '')}: "
                        f"{metrics.info.get('valid')} of {metrics.info.get('samples')} "
                        "samples valid")
    table.add_column("metric")
    table.add_column("value", justify="right")
    for key, value in metrics.values.items():
        table.add_row(key, f"{value:.4g}")
    console.print(table)
    base = Table(title="beta: estimator vs baselines (same samples)")
    base.add_column("beta from")
    base.add_column("RMSE [deg]", justify="right")
    base.add_column("max |error| [deg]", justify="right")
    base.add_row(str(metrics.info.get("method", "estimate")),
                 f"{metrics['beta_rmse_deg']:.3f}", f"{metrics['beta_max_deg']:.3f}")
    for name, b in metrics.baselines.items():
        base.add_row(name, f"{b['beta_rmse_deg']:.3f}", f"{b['beta_max_deg']:.3f}")
    console.print(base)


def main() -> None:
    """Entry point of the ``sideslip`` script."""
    try:
        app()
    except KeyboardInterrupt:  # pragma: no cover
        typer.echo("interrupted", err=True)
        sys.exit(130)


if __name__ == "__main__":  # pragma: no cover
    main()
