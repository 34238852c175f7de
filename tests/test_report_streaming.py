"""The streamed report: ``estimate_report`` (what ``sideslip report`` runs) makes the page of
``write_report`` without holding the whole-log estimates, in memory that does not grow with
them."""

from __future__ import annotations

import re
import tracemalloc
import warnings
import weakref
from pathlib import Path

import numpy as np
import pytest

import sideslip
from cli_runner import cli_runner
from sideslip import api
from sideslip.cli import app
from sideslip.estimates import Estimates
from sideslip.io.tables import write_recording
from sideslip.recording import Recording
from sideslip.report import estimate_report, write_report

ROWS = 173  # pieces that do not divide the log


@pytest.fixture(scope="module")
def sim() -> Recording:
    return sideslip.simulate("paper-sine", vehicle="punto", seed=3, duration=5.0)


def _metric_rows(page: str) -> dict[str, str]:
    return dict(re.findall(r"<tr><td>(\w+)</td><td class=n>([^<]+)</td></tr>", page))


def test_streamed_report_is_the_whole_runs_page(sim: Recording, tmp_path: Path) -> None:
    done: list[int] = []
    written = estimate_report(sim, tmp_path / "s.html", "punto", "robust", rows=ROWS,
                              progress=done.append)
    assert sum(done) == len(sim) and len(done) == -(-len(sim) // ROWS)
    est = sideslip.estimate(sim, vehicle="punto", method="robust")
    whole = write_report(sim, est, tmp_path / "w.html").read_text()
    streamed = written.path.read_text()
    assert written.rows == len(sim) and written.valid == int(est.valid.sum())
    assert written.metadata["method"] == "robust"
    rows = _metric_rows(streamed)
    assert "beta_rmse_deg" in rows and "nees_mean" in rows
    assert rows == _metric_rows(whole)
    assert "Estimated with the <b>robust</b> method" in streamed


def _long_log(n: int, rate: float = 100.0) -> Recording:
    """n samples of smooth cornering at 15 m/s (no pose, no truth): what a long car log has."""
    t = np.arange(n) / rate
    vx = 15.0 + np.sin(2 * np.pi * 0.01 * t)
    steer = 0.03 * np.sin(2 * np.pi * 0.3 * t)
    r = vx * steer / 2.46
    return Recording(t=t, channels={"steer": steer, "yaw_rate": r, "ax": np.gradient(vx, t),
                                    "ay": r * vx, "omega_rl": vx / 0.29, "omega_rr": vx / 0.29},
                     source="long")


def test_the_report_holds_at_most_one_piece(monkeypatch: pytest.MonkeyPatch,
                                            tmp_path: Path) -> None:
    """While the filter makes a piece, every earlier piece is gone (nothing keeps them)."""
    real = api.estimate_pieces
    alive: list[weakref.ref[Estimates]] = []
    most = [0]

    def watched(*args: object, **kwargs: object):  # type: ignore[no-untyped-def]
        for piece in real(*args, **kwargs):  # type: ignore[arg-type]
            most[0] = max(most[0], sum(r() is not None for r in alive))
            alive.append(weakref.ref(piece))
            yield piece
            del piece

    monkeypatch.setattr(api, "estimate_pieces", watched)
    estimate_report(_long_log(3_000), tmp_path / "r.html", "punto", "ekf", rows=256)
    assert len(alive) == 12 and most[0] == 0


def test_cli_report_memory_does_not_grow_with_the_estimates(tmp_path: Path) -> None:
    """`sideslip report` on a long log: Python-allocated peak (tracemalloc counts numpy's
    buffers) within 600 B a sample, the recording and the filter's inputs included. Holding
    the whole-log estimates took ~1.8 kB a sample with the EKF (~6.4 kB with robust)."""
    n = 100_000
    log = tmp_path / "long.parquet"
    write_recording(_long_log(n), log)
    small = tmp_path / "small.parquet"
    write_recording(_long_log(3_000), small)
    runner = cli_runner()
    args = ["--method", "ekf", "--quiet", "--out", str(tmp_path / "r.html")]
    assert runner.invoke(app, ["report", str(small), *args]).exit_code == 0  # imports, JIT
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tracemalloc.start()
        try:
            base = tracemalloc.get_traced_memory()[0]
            result = runner.invoke(app, ["report", str(log), *args])
            peak = tracemalloc.get_traced_memory()[1] - base
        finally:
            tracemalloc.stop()
    assert result.exit_code == 0, result.output
    assert peak < 600 * n, f"{peak / n:.0f} B a sample"


def test_streamed_report_of_an_irregular_log(sim: Recording, tmp_path: Path) -> None:
    """A log with a hole: the filter runs on a grid and its pieces are mapped back, one row
    per input sample, and the page's metrics are the whole run's."""
    keep = np.ones(len(sim), bool)
    keep[200:260] = False  # a 0.6 s hole
    holed = Recording(t=sim.t[keep], channels={k: v[keep] for k, v in sim.channels.items()},
                      units=sim.units, metadata=sim.metadata, source="holed")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        written = estimate_report(holed, tmp_path / "s.html", "punto", "robust", rows=ROWS)
        est = sideslip.estimate(holed, vehicle="punto", method="robust")
    assert written.rows == len(holed) == len(est)
    whole = write_report(holed, est, tmp_path / "w.html").read_text()
    assert _metric_rows(written.path.read_text()) == _metric_rows(whole)


def test_a_simulated_run_longer_than_a_piece_keeps_the_full_consistency(tmp_path: Path) -> None:
    """An EKF run of 12 000 samples (more than its 8 192-row pieces): estimated in one piece,
    so the page has the NEES of the full state that evaluate() gives."""
    from sideslip.report import estimate_report

    rec = sideslip.simulate("step", vehicle="punto", seed=3, duration=120.0)
    assert len(rec) > 8_192
    out = tmp_path / "r.html"
    estimate_report(rec, out, method="ekf")
    nees = sideslip.evaluate(sideslip.estimate(rec, method="ekf"), rec)["nees_mean"]
    page = out.read_text()
    assert "nees_mean" in page and f"{nees:.4g}" in page
