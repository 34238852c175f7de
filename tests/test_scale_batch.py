"""`sideslip batch` / sideslip.batch on Dask: the results are the serial path's, bit for bit,
on a LocalCluster of 2 workers and on a real `dask scheduler` + `dask worker` pair on
loopback; a corrupt log and a missing channel fail alone; a worker killed mid-batch has its
task run again; an interrupted batch resumes; a re-run skips what is done.

The logs are short simulated runs (4 s at 100 Hz) and the method the EKF, the fastest; the
serial references are computed first, in this process, so the workers find the compiled
filters in numba's cache.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import sideslip
from sideslip.io import read_estimates
from sideslip.io.tables import write_recording

distributed = pytest.importorskip("distributed")

from channel_maps import ROS_MAP  # noqa: E402
from cli_runner import cli_runner  # noqa: E402
from sample_logs import write_bag  # noqa: E402
from waiting import wait_for  # noqa: E402

METHOD = "ekf"
GOOD = ("day1/run0.parquet", "day1/run1.csv", "day2/run2.parquet", "day2/run3.parquet",
        "day2/deep/run4.parquet", "day2/deep/run5.csv")
CORRUPT = "day1/corrupt.parquet"
NO_YAW = "day2/no_yaw.csv"


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Six good logs in nested folders (Parquet and CSV), a corrupt file and a log without
    yaw rate; beside them ``reference/``: each good log estimated by the serial path."""
    base = tmp_path_factory.mktemp("batch")
    root = base / "logs"
    for k, rel in enumerate(GOOD):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        rec = sideslip.simulate("paper-sine", duration=4.0, seed=k).without_truth()
        write_recording(rec, root / rel)
    (root / CORRUPT).write_bytes(b"PAR1 this is not a parquet file")
    no_yaw = sideslip.simulate("paper-sine", duration=2.0, seed=9).without_truth()
    frame = no_yaw.to_pandas().drop(columns=["yaw_rate"])
    frame.to_csv(root / NO_YAW, index=False)
    for rel in GOOD:
        sideslip.estimate_to_file(str(root / rel), _reference(root, rel), method=METHOD)
    return root


def _reference(root: Path, rel: str) -> Path:
    return root.parent / "reference" / f"{rel}.parquet"


@pytest.fixture(scope="module")
def client():  # type: ignore[no-untyped-def]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cluster, \
            distributed.Client(cluster) as dask_client:
        yield dask_client


def _pattern(root: Path) -> str:
    return str(root / "**" / "*")


def _by_log(summary: pd.DataFrame, root: Path) -> dict[str, pd.Series]:
    return {Path(row["log"]).relative_to(root).as_posix(): row for _, row in summary.iterrows()}


def _assert_equals_serial(root: Path, out: Path) -> None:
    """Every good log's result is its serial reference, byte for byte."""
    for rel in GOOD:
        result = out / f"{rel}.parquet"
        assert result.read_bytes() == _reference(root, rel).read_bytes(), rel


def test_two_workers_give_the_serial_results_and_a_complete_summary(
        logs: Path, client, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "results"
    summary = sideslip.batch(_pattern(logs), out, method=METHOD, client=client)
    assert len(summary) == len(GOOD) + 2
    rows = _by_log(summary, logs)
    assert sorted(rows) == sorted([*GOOD, CORRUPT, NO_YAW])
    _assert_equals_serial(logs, out)
    for rel in GOOD:
        row = rows[rel]
        est = read_estimates(_reference(logs, rel))
        beta = np.degrees(np.abs(est["beta"][est.valid]))
        assert row["status"] == "done" and row["error"] == "", rel
        assert row["samples"] == len(est) == 401
        assert row["duration_s"] == pytest.approx(4.0)
        assert row["valid_fraction"] == pytest.approx(est.valid.mean())
        assert row["beta_abs_mean_deg"] == pytest.approx(beta.mean())
        assert row["beta_abs_max_deg"] == pytest.approx(beta.max())
        assert row["beta_abs_p95_deg"] == pytest.approx(np.percentile(beta, 95))
        assert row["method"] == METHOD and row["run_time_s"] > 0
    for rel, problem in ((CORRUPT, "corrupt.parquet"), (NO_YAW, "missing channel 'yaw_rate'")):
        row = rows[rel]
        assert row["status"] == "failed" and problem in row["error"], row["error"]
        assert "\n" not in row["error"] and row["samples"] == 0
        assert not (out / f"{rel}.parquet").exists()
        assert not (out / f"{rel}.parquet.batch.json").exists()
    stored = pd.read_parquet(out / "summary.parquet")
    assert list(stored.columns) == list(summary.columns)
    assert stored["log"].tolist() == summary["log"].tolist()
    assert [list(w) for w in stored["warnings"]] == [list(w) for w in summary["warnings"]]


def test_the_workers_report_every_sample_they_estimate(
        logs: Path, client, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    reports: list[int] = []
    out = tmp_path / "results"
    summary = sideslip.batch(_pattern(logs), out, method=METHOD, client=client,
                             on_samples=reports.append)
    done = int(summary.loc[summary["status"] == "done", "samples"].sum())
    assert done == len(GOOD) * 401
    # the events travel worker -> scheduler -> client on their own: wait for the last ones
    assert wait_for(lambda: sum(reports) >= done, 10.0), (sum(reports), done)
    assert sum(reports) == done and min(reports) > 0
    _assert_equals_serial(logs, out)  # reporting changes no result


def test_a_retried_tasks_samples_count_once() -> None:
    from sideslip.scale.task import SampleCounter

    added: list[int] = []
    count = SampleCounter(added.append)
    # log 0 reports 100 then 250; its worker dies, the retry reports 50, 250, 300; log 1: 10
    for index, samples in ((0, 100), (0, 250), (0, 50), (0, 250), (1, 10), (0, 300)):
        count((0.0, [index, samples]))
    assert added == [100, 150, 10, 50] and sum(added) == 300 + 10


def test_a_rerun_skips_the_done_logs_and_redoes_what_changed(
        logs: Path, client, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "results"
    first = sideslip.batch(_pattern(logs), out, method=METHOD, client=client)
    stamps = {rel: (out / f"{rel}.parquet").stat().st_mtime_ns for rel in GOOD}
    again = sideslip.batch(_pattern(logs), out, method=METHOD, client=client)
    rows = _by_log(again, logs)
    assert all(rows[rel]["status"] == "skipped" for rel in GOOD)
    assert rows[CORRUPT]["status"] == "failed"  # a failed log is tried every time
    assert {rel: (out / f"{rel}.parquet").stat().st_mtime_ns for rel in GOOD} == stamps
    # a skipped log's row is the one of the run that made it
    cols = ["samples", "valid_fraction", "beta_abs_max_deg", "run_time_s"]
    good = first["status"] == "done"
    pd.testing.assert_frame_equal(first.loc[good, cols], again.loc[good, cols])
    # a log written since runs again, alone
    log = logs / GOOD[2]
    stat = log.stat()
    os.utime(log, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000_000))
    rows = _by_log(sideslip.batch(_pattern(logs), out, method=METHOD, client=client), logs)
    assert [rel for rel in GOOD if rows[rel]["status"] == "done"] == [GOOD[2]]
    # another vehicle: every log runs again
    rows = _by_log(sideslip.batch(_pattern(logs), out, method=METHOD, vehicle="sports",
                                  client=client), logs)
    assert all(rows[rel]["status"] == "done" for rel in GOOD)
    assert "steer_offset" in read_estimates(out / f"{GOOD[0]}.parquet").columns
    # another offsets mode: every log runs again, as sideslip estimate --offsets off
    rows = _by_log(sideslip.batch(_pattern(logs), out, method=METHOD, vehicle="sports",
                                  offsets="off", client=client), logs)
    assert all(rows[rel]["status"] == "done" for rel in GOOD)
    result = out / f"{GOOD[0]}.parquet"
    sideslip.estimate_to_file(str(logs / GOOD[0]), tmp_path / "off.parquet", method=METHOD,
                              vehicle="sports", offsets="off")
    assert "steer_offset" not in read_estimates(result).columns
    assert result.read_bytes() == (tmp_path / "off.parquet").read_bytes()


def test_an_interrupted_batch_resumes_where_it_stopped(
        client, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """Stopped (KeyboardInterrupt) at its first result, a batch of 16 logs leaves its other
    tasks cancelled and no summary; the re-run skips what was done and does the rest."""
    rec = sideslip.simulate("paper-sine", duration=20.0, seed=0).without_truth()
    for k in range(16):
        write_recording(rec, tmp_path / "logs" / f"run{k:02d}.parquet")
    out = tmp_path / "results"
    finished: list[str] = []

    def stop_at_the_first(row: dict) -> None:  # type: ignore[type-arg]
        finished.append(row["log"])
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sideslip.batch(str(tmp_path / "logs" / "*.parquet"), out, method=METHOD, client=client,
                       on_result=stop_at_the_first)
    assert not (out / "summary.parquet").exists()
    # the batch's other tasks are cancelled: none is left on the cluster
    assert wait_for(lambda: not any(client.processing().values()), 10.0)
    resumed = sideslip.batch(str(tmp_path / "logs" / "*.parquet"), out, method=METHOD,
                             client=client)
    status = dict(zip(resumed["log"], resumed["status"], strict=True))
    assert len(status) == 16 and set(status.values()) == {"done", "skipped"}
    assert status[finished[0]] == "skipped"
    assert sum(s == "done" for s in status.values()) >= 8  # it had stopped well before the end
    first = read_estimates(out / "run00.parquet.parquet")  # the same recording in each log
    for k in range(1, 16):
        est = read_estimates(out / f"run{k:02d}.parquet.parquet")
        assert all(np.array_equal(est[c], first[c], equal_nan=True) for c in first.columns)


def test_a_worker_killed_mid_batch_has_its_task_run_again(
        logs: Path, tmp_path: Path) -> None:
    """SIGKILL the worker running a log (its first task loads the compiled filters: ~1 s);
    the scheduler runs the task on another worker, the summary is complete and the results
    are the serial ones."""
    out = tmp_path / "results"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cluster, \
            distributed.Client(cluster) as dask_client:
        pids = dask_client.run(os.getpid)
        done: dict[str, pd.DataFrame] = {}
        runner = threading.Thread(target=lambda: done.setdefault("summary", sideslip.batch(
            _pattern(logs), out, method=METHOD, client=dask_client)))
        runner.start()
        busy: list[str] = []
        assert wait_for(lambda: busy.extend(_busy_workers(dask_client)) or busy, 30.0)
        os.kill(pids[busy[0]], signal.SIGKILL)
        runner.join(120.0)
        assert not runner.is_alive()
        processing = dask_client.run_on_scheduler(_processing_counts)
    summary = done["summary"]
    rows = _by_log(summary, logs)
    assert all(rows[rel]["status"] == "done" for rel in GOOD)
    assert max(processing.values()) >= 2  # a task went to a worker a second time
    _assert_equals_serial(logs, out)


def _busy_workers(dask_client) -> list[str]:  # type: ignore[no-untyped-def]
    """The workers running a task of the batch."""
    return [worker for worker, keys in dask_client.processing().items()
            if any(str(key).startswith("sideslip-batch") for key in keys)]


def _processing_counts(dask_scheduler) -> dict[str, int]:  # type: ignore[no-untyped-def]
    """How often each batch task was sent to a worker (runs on the scheduler)."""
    counts: dict[str, int] = {}
    for entry in dask_scheduler.transition_log:
        key, finish = str(entry.key), entry.finish
        if key.startswith("sideslip-batch") and finish == "processing":
            counts[key] = counts.get(key, 0) + 1
    return counts


def test_the_cli_on_a_real_scheduler_and_worker_on_loopback(logs: Path, tmp_path: Path) -> None:
    """`dask scheduler` and `dask worker` as the cluster's own commands, on 127.0.0.1; then
    `sideslip batch --scheduler`: exit 1 (two logs failed), the table and the results."""
    info = tmp_path / "scheduler.json"
    scheduler = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
         "--port", "0", "--no-dashboard", "--scheduler-file", str(info)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = None
    try:
        assert wait_for(info.exists, 60.0)
        worker = subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file", str(info),
             "--nthreads", "1", "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        with distributed.Client(scheduler_file=str(info)) as probe:
            probe.wait_for_workers(1, timeout=60)
            address = probe.scheduler.address
        out = tmp_path / "results"
        run = subprocess.run(
            [sys.executable, "-m", "sideslip", "batch", _pattern(logs), "--out", str(out),
             "--method", METHOD, "--scheduler", address],
            capture_output=True, text=True, timeout=300)
        assert run.returncode == 1, run.stderr
        assert f"wrote {out / 'summary.parquet'}: 8 logs, 6 estimated, 0 done before, " \
               "2 failed" in run.stdout
        assert "failed: " in run.stdout and "missing channel 'yaw_rate'" in run.stdout
        _assert_equals_serial(logs, out)
    finally:
        for proc in (worker, scheduler):
            if proc is not None:
                proc.terminate()
        for proc in (worker, scheduler):
            if proc is not None:
                try:
                    proc.wait(30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


def test_a_map_that_does_not_fit_a_log_fails_that_log_alone(
        logs: Path, client, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """A ROS 2 bag (MCAP storage) read through its channel map, beside a Parquet log the map
    does not fit: the bag's result is `read` + `estimate_to_file`'s, the other log fails."""
    pytest.importorskip("rosbags")
    bag = tmp_path / "logs" / "drive"
    write_bag(bag, "mcap", np.random.default_rng(3))
    cmap = tmp_path / "ros.toml"
    cmap.write_text(ROS_MAP)
    other = logs / GOOD[0]
    summary = sideslip.batch([bag, other], tmp_path / "results", channels=cmap, method=METHOD,
                             client=client)
    status = dict(zip(summary["log"], summary["status"], strict=True))
    assert status == {str(bag): "done", str(other): "failed"}
    error = summary.loc[summary["log"] == str(other), "error"].item()
    assert error.startswith(f"{cmap}: [channels.yaw_rate] source") and "\n" not in error
    rec = sideslip.read(bag, channels=cmap)
    reference = tmp_path / "drive.parquet"
    sideslip.estimate_to_file(rec, reference, method=METHOD,
                              time_offset=float(rec.metadata.get("time_offset", 0.0)))
    result = Path(summary.loc[summary["log"] == str(bag), "result"].item())
    assert result.read_bytes() == reference.read_bytes()


def test_usage_errors_are_one_line_and_start_no_cluster(logs: Path, tmp_path: Path) -> None:
    from sideslip.cli import app

    runner = cli_runner()
    for args, problem in (
            ([str(tmp_path / "*.mcap")], "no log found"),
            ([str(logs / GOOD[0]), "--format", "xlsx"], "'.xlsx'"),
            ([str(logs / GOOD[0]), "--vehicle", "no-such-car"], "no-such-car"),
            ([str(logs / GOOD[0]), "--scheduler", "tcp://127.0.0.1:9", "--workers", "2"],
             "not both")):
        result = runner.invoke(app, ["batch", *args, "--out", str(tmp_path / "out"),
                                     "--method", METHOD])
        assert result.exit_code == 2, (args, result.output)
        assert result.stderr.startswith("error: ") and problem in result.stderr, result.stderr
        assert result.stderr.count("\n") == 1
    with pytest.raises(sideslip.SideslipError, match="only one"):
        sideslip.batch(str(logs / GOOD[0]), tmp_path / "out", client=object(), workers=2)



def test_the_local_cluster_workers_run_one_log_per_thread_with_glibc_defaults(
        tmp_path: Path) -> None:
    """`sideslip batch`'s own cluster (in a fresh process, as the CLI starts it): one thread
    per worker, the robust bank's threads off, and no MALLOC_TRIM_THRESHOLD_ (Dask's nanny
    sets one by default, which made each log ~1.7x slower: docs/scale.md)."""
    code = ("import json, os\n"
            "from sideslip.scale.batch_run import connect\n"
            "if __name__ == '__main__':\n"
            "    with connect(workers=1) as client:\n"
            "        names = ('SIDESLIP_BANK_THREADS', 'MALLOC_TRIM_THRESHOLD_',\n"
            "                 'ARROW_DEFAULT_MEMORY_POOL')\n"
            "        env = client.run(lambda: {n: os.environ.get(n) for n in names})\n"
            "        threads = list(client.nthreads().values())\n"
            "    print(json.dumps({'env': list(env.values()), 'threads': threads}))\n")
    script = tmp_path / "workers.py"
    script.write_text(code)
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_TRIM_THRESHOLD_"}
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120, env=env)
    assert run.returncode == 0, run.stderr
    found = json.loads(run.stdout.strip().splitlines()[-1])
    assert found == {"env": [{"SIDESLIP_BANK_THREADS": "0", "MALLOC_TRIM_THRESHOLD_": None,
                              "ARROW_DEFAULT_MEMORY_POOL": "system"}], "threads": [1]}
