"""Progress: a bar with samples done, %, rate and time left for `estimate` and `simulate`,
driven by the library's ``progress`` callbacks; `--quiet` draws nothing; simulating in pieces
(to report progress) gives the whole run's recording to the bit."""

from __future__ import annotations

import io
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rich.console import Console

import sideslip
from cli_runner import cli_runner
from sideslip.cli import app
from sideslip.io import progress as bars

runner = cli_runner()


@pytest.fixture()
def screen(monkeypatch: pytest.MonkeyPatch) -> list[Console]:
    """Bars drawn on recorded 80-column terminals instead of stderr (one per bar)."""
    made: list[Console] = []

    def console() -> Console:
        made.append(Console(record=True, force_terminal=True, width=80, file=io.StringIO()))
        return made[-1]

    monkeypatch.setattr(bars, "stderr_console", console)
    return made


def _last_frame(console: Console, label: str) -> str:
    """The last drawn state of the bar labelled ``label`` (the recording holds every frame)."""
    text = console.export_text(clear=False)
    return label + text.split(label)[-1].split("\n")[0] if label in text else ""


def test_the_bar_shows_samples_percent_rate_and_time_left(screen: list[Console]) -> None:
    with bars.sample_progress(360_001, "estimating (ekf)") as progress:
        for _ in range(3):
            progress(20_000)
    frame = _last_frame(screen[0], "estimating (ekf)").rstrip()
    assert "60,000/360,001" in frame and " 17%" in frame
    rate = frame.split("%")[1].split()
    assert rate[1] == "samples/s" and float(rate[0].replace(",", "")) > 0
    hours, minutes, seconds = (int(x) for x in frame.split()[-1].split(":"))  # time left
    assert hours >= 0 and 0 <= minutes < 60 and 0 <= seconds < 60
    assert len(frame) <= 80  # one line on an 80-column terminal


def test_a_bar_of_unknown_total_shows_the_count_and_rate_below_the_first(
        screen: list[Console]) -> None:
    with bars.progress_bar(True) as logs:
        logs.start(8, "estimating logs", unit="logs")
        samples = logs.another()
        samples.start(None, "samples estimated", unit="samples")
        logs.advance(2)
        samples.advance(120_000)
    text = screen[0].export_text(clear=False)
    first = _last_frame(screen[0], "estimating logs")
    assert "2/8" in first and " 25%" in first
    frame = _last_frame(screen[0], "samples estimated").rstrip()
    assert "120,000" in frame and "%" not in frame and "/s" in frame
    assert ":" not in frame.split("samples/s")[-1]  # no time left without a total
    assert text.rfind("estimating logs") < text.rfind("samples estimated")  # below it


def test_disabled_bar_draws_nothing_and_takes_counts(screen: list[Console]) -> None:
    with bars.sample_progress(10, "x", enabled=False) as progress:
        progress(5)
    assert screen == []


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("progress") / "run.parquet"
    from sideslip.io.tables import write_recording

    write_recording(sideslip.simulate("paper-sine", duration=20.0).without_truth(), path)
    return path


def test_estimate_draws_a_sample_bar(log: Path, tmp_path: Path, screen: list[Console]) -> None:
    result = runner.invoke(app, ["estimate", str(log), "--method", "ekf",
                                 "--out", str(tmp_path / "e.csv")])
    assert result.exit_code == 0, result.output
    frames = [f for c in screen if (f := _last_frame(c, "estimating (ekf)"))]
    assert frames and "2,001/2,001" in frames[0] and "100%" in frames[0]
    assert "samples/s" in frames[0]
    assert "━" not in result.stdout  # the bar is not on stdout


def test_quiet_estimate_draws_nothing(log: Path, tmp_path: Path,
                                      screen: list[Console]) -> None:
    result = runner.invoke(app, ["estimate", str(log), "--method", "ekf", "--quiet",
                                 "--out", str(tmp_path / "e.csv")])
    assert result.exit_code == 0 and result.output == ""
    assert screen == []


def test_simulate_draws_a_bar_over_the_integration(tmp_path: Path,
                                                   screen: list[Console]) -> None:
    result = runner.invoke(app, ["simulate", "--maneuver", "paper-sine",
                                 "--out", str(tmp_path / "run.csv")])
    assert result.exit_code == 0, result.output
    frames = [f for c in screen if (f := _last_frame(c, "simulating paper-sine"))]
    assert frames and "1,101/1,101" in frames[0] and "100%" in frames[0]


def _sim_module() -> Any:
    import sideslip.sim.simulate  # noqa: F401  (the package exports the function's name)

    return sys.modules["sideslip.sim.simulate"]


@pytest.mark.parametrize("maneuver", ["paper-sine", "lane-change", "circle"])
@pytest.mark.parametrize("samples", [1, 3, 50])
def test_simulating_in_pieces_is_the_whole_run_to_the_bit(
        maneuver: str, samples: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Pieces continue from the last recorded state and the driver's path indices: every
    channel equals the one-call run exactly (open loop and the path-following driver)."""
    whole = sideslip.simulate(maneuver, duration=4.0, rate=50.0, seed=3)
    stride = 1000 // 50
    monkeypatch.setattr(_sim_module(), "PIECE_STEPS", samples * stride)
    calls: list[int] = []
    pieces = sideslip.simulate(maneuver, duration=4.0, rate=50.0, seed=3,
                               progress=calls.append)
    assert sum(calls) == len(whole) == 201
    assert len(calls) == -(-200 // samples)
    for name in whole.names:
        np.testing.assert_array_equal(pieces[name], whole[name], err_msg=name)
