"""SIGTERM (a scheduler's kill, `timeout`, systemd) cleans up as Ctrl-C does: no hidden
``.<name>.part`` file and no output are left, and the exit status is 143 (128 + SIGTERM)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import sideslip
from sideslip.io.tables import write_recording
from waiting import wait_for

pytestmark = pytest.mark.skipif(os.name != "posix", reason="POSIX signals")


@pytest.fixture(scope="module")
def long_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """~67 min of 100 Hz (20 s of the paper's sine, repeated): `robust` takes tens of seconds,
    so the signal always comes while it runs, on an idle machine too (a 17 min log was done
    0.3 s after its first piece there)."""
    part = sideslip.simulate("paper-sine", duration=20.0, seed=1).without_truth()
    n, reps = len(part), 200
    t = np.arange(n * reps) / 100.0
    channels = {name: np.tile(part[name], reps) for name in part.names}
    path = tmp_path_factory.mktemp("sigterm") / "long.parquet"
    write_recording(sideslip.Recording(t=t, channels=channels), path)
    return path


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_sigterm_leaves_no_part_file_and_no_output(long_log: Path, tmp_path: Path,
                                                   suffix: str) -> None:
    out = tmp_path / f"est{suffix}"
    proc = subprocess.Popen([sys.executable, "-m", "sideslip", "estimate", str(long_log),
                             "--out", str(out), "--quiet"], stderr=subprocess.PIPE, text=True)
    try:
        started = wait_for(lambda: any(tmp_path.glob(".*.part")) or proc.poll() is not None,
                           timeout=120)
        assert started and proc.poll() is None, "the estimate ended before it could be stopped"
        time.sleep(0.3)  # well into the pieces
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:  # pragma: no cover - only if the handler failed
            proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM == 143, err  # stderr says what happened
    assert err.strip().splitlines()[-1] == "terminated"
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # no .part, no half output


def test_main_restores_the_previous_sigterm_handler(capsys: pytest.CaptureFixture[str]) -> None:
    from sideslip.cli import main

    def mine(signum: int, frame: object) -> None:  # pragma: no cover - never called
        pass

    before = signal.signal(signal.SIGTERM, mine)
    try:
        with pytest.raises(SystemExit):
            main(["--version"])
        assert signal.getsignal(signal.SIGTERM) is mine
    finally:
        signal.signal(signal.SIGTERM, before)
    capsys.readouterr()


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # on purpose
def test_a_termination_a_finaliser_swallowed_still_stops_the_run(tmp_path: Path) -> None:
    """Python runs a signal handler wherever the main thread is, also inside a finaliser,
    whose exception it prints and drops: the request is raised again at the next piece, and
    no output is left."""
    import gc

    from sideslip import termination
    from sideslip.io.writers import EstimatesWriter

    class Finalised:
        def __del__(self) -> None:
            termination.request(143)  # as the SIGTERM handler does, here swallowed

    est = sideslip.estimate(sideslip.simulate("paper-sine", duration=2.0, seed=1),
                            method="ekf")
    out = tmp_path / "est.parquet"
    try:
        with pytest.raises(termination.Terminated) as stopped:
            with EstimatesWriter(out) as writer:
                Finalised()  # dropped at once: its __del__ runs, its exception is ignored
                gc.collect()
                writer.write(est)
                pytest.fail("the run went on after the termination request")
    finally:
        termination.clear()
    assert stopped.value.code == 143
    assert list(tmp_path.iterdir()) == []  # no .part, no output
