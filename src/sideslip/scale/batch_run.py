"""A batch on Dask: one task per log, the summary table of them all.

:func:`batch` is :func:`plan` (which logs, which are done already), :func:`connect` (a
``dask.distributed`` client: a :class:`~distributed.LocalCluster` of one-thread worker
processes, or an existing scheduler) and :func:`run` (submit, collect, write the summary).
``sideslip batch`` calls the three itself to print between them.

Nothing lost, nothing twice: every log gets one summary row; a task whose worker dies is run
again on another worker by the scheduler (up to ``distributed.scheduler.allowed-failures``
times, default 3, after which the row says so); results and manifests are written atomically,
so a task that does run twice (its worker died after writing) leaves the same one file; a
re-run skips the logs whose result is done (:mod:`sideslip.scale.manifest`), so an interrupted
batch resumes where it stopped.
"""

from __future__ import annotations

import dataclasses
import os
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sideslip.errors import SideslipError
from sideslip.methods import DEFAULT_METHOD, DEFAULT_OFFSETS, REGISTRY
from sideslip.params.vehicle import VehicleParams
from sideslip.scale.logs import find_logs, result_path
from sideslip.scale.manifest import Recipe, done_row
from sideslip.scale.task import (
    SUMMARY_COLUMNS,
    LogTask,
    SampleCounter,
    error_line,
    failed_row,
    run_log,
)

if TYPE_CHECKING:
    import pandas as pd
    from distributed import Client

#: The summary table's file, in the output folder.
SUMMARY_NAME = "summary.parquet"
#: Environment of the workers a batch starts: the robust bank's inner threads off (one log per
#: worker thread is the parallelism), and Arrow's memory back to the system after each log.
WORKER_ENV = {"SIDESLIP_BANK_THREADS": "0", "ARROW_DEFAULT_MEMORY_POOL": "system"}


@dataclass(frozen=True)
class Plan:
    """A batch before it runs: every log, what each needs, and the rows of those done.

    Parameters
    ----------
    logs : list of Path
        Every log, sorted; the summary has their rows in this order.
    tasks : list of LogTask
        The logs to estimate.
    done : dict of Path to dict
        The summary rows of the logs whose results are done (status ``skipped``).
    out : Path
        The output folder.
    root : Path
        The folder the results mirror (:func:`~sideslip.scale.logs.find_logs`).
    """

    logs: list[Path]
    tasks: list[LogTask]
    done: dict[Path, dict[str, Any]]
    out: Path
    root: Path


def plan(logs: str | os.PathLike[str] | Iterable[str | os.PathLike[str]],
         out: str | Path, *, vehicle: str | Path | VehicleParams = "punto",
         channels: str | Path | None = None, method: str = DEFAULT_METHOD,
         suffix: str = ".parquet", force: bool = False,
         offsets: str = DEFAULT_OFFSETS) -> Plan:
    """Find the logs and decide which run: the arguments as for :func:`batch`.

    Raises
    ------
    SideslipError
        No log found, an unknown method or result format, a vehicle or a channel map that
        does not load (every log would fail the same way: the batch stops before it starts).
    """
    from sideslip.io.channel_map import load_channel_map
    from sideslip.learned_offsets import check_mode
    from sideslip.params.loader import load_vehicle

    if method not in REGISTRY:
        raise SideslipError(f"unknown method '{method}' (available: {', '.join(REGISTRY)})")
    check_mode(offsets)
    out = Path(out)
    patterns = [logs] if isinstance(logs, (str, os.PathLike)) else list(logs)
    found, root = find_logs(patterns, exclude=out)
    params = load_vehicle(vehicle)
    cmap = None if channels is None else Path(channels).absolute()
    if cmap is not None:
        load_channel_map(cmap)
    recipe = Recipe.of(params, cmap, method, suffix, offsets)
    tasks, done = [], {}
    for log in found:
        result = result_path(log, root, out.absolute(), suffix)
        row = None if force else done_row(result, log, recipe)
        if row is None:
            tasks.append(LogTask(log, result, params, cmap, recipe))
        else:
            done[log] = {**row, "status": "skipped"}
    return Plan(found, tasks, done, out, root)


@contextmanager
def connect(scheduler: str | None = None, workers: int | None = None) -> Iterator[Client]:
    """A ``dask.distributed`` client for a batch, closed (with its cluster) on exit.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:8786``); its workers must have sideslip
        installed and see the logs and the output folder at the same paths.
    workers : int, optional
        Worker processes of the local cluster started otherwise, one thread each (default:
        one per CPU), with :data:`WORKER_ENV`.

    Raises
    ------
    SideslipError
        Dask not installed, both arguments given, ``workers`` < 1, no scheduler at the address.
    """
    check_cluster(scheduler, workers)
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise SideslipError(f"{scheduler}: no Dask scheduler answers "
                                f"({error_line(exc)})") from None
        with client:
            yield client
        return
    import dask

    count = workers if workers is not None else os.cpu_count() or 1
    # the nanny's default MALLOC_TRIM_THRESHOLD_ (64 KiB) fixes glibc's mmap threshold too, so
    # every array of a piece is mapped and unmapped anew: ~1.7x the time per log (docs/scale.md);
    # unset, glibc keeps its adaptive thresholds
    with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}), \
            LocalCluster(n_workers=count, threads_per_worker=1, processes=True,
                         env=dict(WORKER_ENV)) as cluster, Client(cluster) as client:
        yield client


def check_cluster(scheduler: str | None = None, workers: int | None = None) -> None:
    """Check :func:`connect`'s arguments before anything runs.

    Raises
    ------
    SideslipError
        Dask not installed, both arguments given, ``workers`` < 1.
    """
    import importlib.util

    if importlib.util.find_spec("distributed") is None:
        raise SideslipError("batches run on Dask, which is not installed: "
                            "pip install \"sideslip[dask]\"")
    if scheduler is not None and workers is not None:
        raise SideslipError("give a scheduler address or a number of local workers, not both")
    if workers is not None and workers < 1:
        raise SideslipError(f"workers must be at least 1, got {workers}")


def dashboard_link(client: Client) -> str | None:
    """The scheduler's dashboard address, or None when it has no HTTP server (its page asks
    for bokeh where bokeh is not installed)."""
    try:
        link = client.dashboard_link
    except KeyError:  # no "dashboard" service
        return None
    return None if link is None else str(link)


def run(the_plan: Plan, client: Client | None,
        on_result: Callable[[dict[str, Any]], None] | None = None,
        on_samples: Callable[[int], None] | None = None) -> pd.DataFrame:
    """Run a plan's tasks on ``client`` and write the summary of every log.

    Parameters
    ----------
    the_plan : Plan
        From :func:`plan`.
    client : distributed.Client or None
        Where the tasks run (None only when the plan has none).
    on_result : callable, optional
        Called with each log's summary row as it is known: the skipped ones first, then the
        others as they finish (a progress bar).
    on_samples : callable, optional
        Called as ``on_samples(n)`` while the logs run, ``n`` the samples estimated since a
        worker's last report (:func:`~sideslip.scale.task.sample_reporter`), on the client's
        event thread; the reports of a log add up to its samples, once even when its task ran
        again (:class:`~sideslip.scale.task.SampleCounter`).

    Returns
    -------
    pandas.DataFrame
        The summary (:data:`~sideslip.scale.task.SUMMARY_COLUMNS`), one row per log in the
        plan's order, also written to ``out/summary.parquet``.
    """
    rows = dict(the_plan.done)
    if on_result is not None:
        for row in rows.values():
            on_result(row)
    if the_plan.tasks:
        if client is None:
            raise SideslipError("a batch with logs to estimate needs a Dask client")
        for task, row in _submit(client, the_plan.tasks, on_samples):
            rows[task.log] = row
            if on_result is not None:
                on_result(row)
    summary = summary_frame([rows[log] for log in the_plan.logs])
    write_summary(summary, the_plan.out / SUMMARY_NAME)
    return summary


def batch(logs: str | os.PathLike[str] | Iterable[str | os.PathLike[str]],
          out: str | Path, *, vehicle: str | Path | VehicleParams = "punto",
          channels: str | Path | None = None, method: str = DEFAULT_METHOD,
          suffix: str = ".parquet", client: Client | None = None,
          scheduler: str | None = None, workers: int | None = None, force: bool = False,
          on_result: Callable[[dict[str, Any]], None] | None = None,
          on_samples: Callable[[int], None] | None = None,
          offsets: str = DEFAULT_OFFSETS) -> pd.DataFrame:
    """Estimate many logs on Dask, one task per log; return the summary table.

    Each log's estimates go to the file ``sideslip estimate LOG --out RESULT`` writes (same
    values, bit for bit), ``RESULT`` its path below the patterns' root under ``out`` with
    ``suffix`` appended (``logs/day1/drive.mcap`` -> ``out/day1/drive.mcap.parquet``), plus a
    manifest ``RESULT.batch.json`` of what made it. A log that fails gets its one-line error
    in the summary and the others go on; a re-run skips the logs that are done.

    Parameters
    ----------
    logs : str, Path or iterable of them
        Glob patterns (``"logs/**/*.mcap"``, recursive ``**``) and plain paths.
    out : str or Path
        Output folder (created); never searched for logs.
    vehicle : str, Path or VehicleParams
        Preset name or TOML file of the car the estimator assumes (all logs).
    channels : str or Path, optional
        Channel map TOML (``docs/logs.md``), needed for ROS and MDF logs.
    method : str
        A key of :data:`~sideslip.methods.REGISTRY`.
    suffix : str
        Result format: ``.parquet`` (default), ``.csv``, ``.mcap``, ``.mf4``.
    client : distributed.Client, optional
        Run on this client (a notebook's); it is left open.
    scheduler : str, optional
        Else connect to this scheduler (see :func:`connect`).
    workers : int, optional
        Else start a local cluster of this many one-thread worker processes (default: one per
        CPU); it is closed at the end.
    force : bool
        Estimate every log, done or not.
    on_result : callable, optional
        Called with each log's summary row as it is known.
    on_samples : callable, optional
        Called with the samples estimated as the workers report them (:func:`run`).
    offsets : {"online", "off"}
        As for :func:`sideslip.estimate` (all logs); a log done with another mode runs again.

    Returns
    -------
    pandas.DataFrame
        One row per log (:data:`~sideslip.scale.task.SUMMARY_COLUMNS`): ``status`` is
        ``done`` (now), ``skipped`` (done by an earlier run: its row as then) or ``failed``
        (``error`` says why); also written to ``out/summary.parquet``.

    Raises
    ------
    SideslipError
        As for :func:`plan` and :func:`connect` (``client`` with ``scheduler`` or ``workers``
        too); never for one log's failure.

    Examples
    --------
    >>> from distributed import Client  # doctest: +SKIP
    >>> summary = sideslip.batch("logs/**/*.mcap", "results", channels="map.toml",
    ...                          method="ekf", client=Client("tcp://10.0.0.5:8786"))
    """
    if client is not None and (scheduler is not None or workers is not None):
        raise SideslipError("give a client, a scheduler address or a number of workers, "
                            "only one")
    if client is None:
        check_cluster(scheduler, workers)
    the_plan = plan(logs, out, vehicle=vehicle, channels=channels, method=method,
                    suffix=suffix, force=force, offsets=offsets)
    if client is not None or not the_plan.tasks:
        return run(the_plan, client, on_result, on_samples)
    with connect(scheduler, workers) as own:
        return run(the_plan, own, on_result, on_samples)


def summary_frame(rows: Sequence[dict[str, Any]]) -> pd.DataFrame:
    """The summary rows as a table with :data:`~sideslip.scale.task.SUMMARY_COLUMNS`."""
    import pandas as pd

    frame = pd.DataFrame([{k: row.get(k) for k in SUMMARY_COLUMNS} for row in rows],
                         columns=list(SUMMARY_COLUMNS))
    return frame.astype({"samples": "int64", "duration_s": "float64",
                         "valid_fraction": "float64", "beta_abs_mean_deg": "float64",
                         "beta_abs_max_deg": "float64", "beta_abs_p95_deg": "float64",
                         "run_time_s": "float64"})


def write_summary(summary: pd.DataFrame, path: Path) -> None:
    """Write the summary as Parquet, atomically (``warnings`` a list of strings per log)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from sideslip.io.atomic import write_atomic

    text = pa.string()
    types = {"log": text, "result": text, "status": text, "method": text, "error": text,
             "samples": pa.int64(), "warnings": pa.list_(text)}
    schema = pa.schema([(name, types.get(name, pa.float64())) for name in SUMMARY_COLUMNS])
    table = pa.Table.from_pandas(summary, schema=schema, preserve_index=False)

    def write(tmp: Path) -> None:
        pq.write_table(table, tmp)

    write_atomic(path, write)


def _submit(client: Client, tasks: Sequence[LogTask],
            on_samples: Callable[[int], None] | None = None
            ) -> Iterator[tuple[LogTask, dict[str, Any]]]:
    """Each task with its row, in the order they finish; on exit (done or interrupted) no
    task of the batch is left on the cluster, and no subscription to its progress."""
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    token = uuid.uuid4().hex[:8]
    topic = None
    if on_samples is not None:
        topic = f"sideslip-batch-{token}-samples"
        client.subscribe_topic(topic, SampleCounter(on_samples))
        tasks = [dataclasses.replace(task, progress=topic, index=k) for k, task in enumerate(tasks)]
    futures = {client.submit(run_log, task, key=f"sideslip-batch-{token}-{k}-{task.log.name}",
                             pure=False): task for k, task in enumerate(tasks)}
    try:
        for future in as_completed(futures):
            task = futures[future]
            try:
                row = future.result()
            except KilledWorker as exc:
                row = failed_row(task.log, task.recipe.method,
                                 f"every worker that ran it died ({exc.allowed_failures + 1} "
                                 "tries): out of memory or a crash; see the workers' logs")
            except Exception as exc:  # the scheduler lost it, a worker could not unpickle it
                row = failed_row(task.log, task.recipe.method, error_line(exc))
            future.release()
            yield task, row
    finally:
        client.cancel(list(futures))
        if topic is not None:
            client.unsubscribe_topic(topic)
