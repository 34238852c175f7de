"""The front door takes what users pass: a Recording, a path, a DataFrame; anything else is a
TypeError that says what to pass. ``dir(sideslip)`` lists the lazy public API."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import sideslip
from sideslip.io import read_estimates
from sideslip.io.tables import write_recording


@pytest.fixture(scope="module")
def run() -> sideslip.Recording:
    return sideslip.simulate("paper-sine", duration=3.0, seed=2)


def _same(a: sideslip.Estimates, b: sideslip.Estimates) -> None:
    for name in ("beta", "beta_std", "vx", "fy_fl", "valid"):
        np.testing.assert_array_equal(a[name], b[name])


@pytest.mark.parametrize("kind", ["str", "Path"])
def test_estimate_takes_a_path(run: sideslip.Recording, tmp_path: Path, kind: str) -> None:
    log = tmp_path / "run.parquet"
    write_recording(run, log)
    whole = sideslip.estimate(run, method="ekf")
    _same(sideslip.estimate(str(log) if kind == "str" else log, method="ekf"), whole)


def test_estimate_takes_a_dataframe(run: sideslip.Recording) -> None:
    frame = run.to_pandas()
    _same(sideslip.estimate(frame, method="ekf"), sideslip.estimate(run, method="ekf"))


def test_estimate_to_file_and_evaluate_take_a_path(run: sideslip.Recording,
                                                   tmp_path: Path) -> None:
    log = tmp_path / "run.csv"
    write_recording(run, log)
    written = sideslip.estimate_to_file(log, tmp_path / "est.parquet", method="ekf")
    assert written.rows == len(run)
    est = read_estimates(tmp_path / "est.parquet")
    from_path = sideslip.evaluate(est, log)
    from_frame = sideslip.evaluate(est, run.to_pandas())
    assert from_path["beta_rmse_deg"] == sideslip.evaluate(est, run)["beta_rmse_deg"]
    assert from_frame["beta_rmse_deg"] == from_path["beta_rmse_deg"]


@pytest.mark.parametrize("bad", [[1.0, 2.0], 3, None, {"t": [0.0, 0.01]}])
def test_anything_else_is_a_type_error_that_says_what_to_pass(bad: object,
                                                              run: sideslip.Recording,
                                                              tmp_path: Path) -> None:
    est = sideslip.estimate(run, method="ekf")
    for call in (lambda: sideslip.estimate(bad),  # type: ignore[arg-type]
                 lambda: sideslip.estimate_to_file(bad, tmp_path / "e.csv"),  # type: ignore
                 lambda: sideslip.evaluate(est, bad)):  # type: ignore[arg-type]
        with pytest.raises(TypeError, match="Recording, a path .* or a pandas DataFrame"):
            call()
    assert not (tmp_path / "e.csv").exists()


def test_evaluate_with_the_arguments_swapped_says_so(run: sideslip.Recording) -> None:
    est = sideslip.estimate(run, method="ekf")
    with pytest.raises(TypeError, match=r"evaluate\(estimates, recording\)"):
        sideslip.evaluate(run, est)  # type: ignore[arg-type]


def test_a_missing_path_is_the_readers_one_line_error(tmp_path: Path) -> None:
    with pytest.raises(sideslip.SideslipError, match="file not found"):
        sideslip.estimate(tmp_path / "nope.csv")


def test_progress_is_called_once_per_piece_with_its_samples(run: sideslip.Recording,
                                                            tmp_path: Path) -> None:
    calls: list[int] = []
    out = tmp_path / "est.csv"

    def progress(n: int) -> None:
        assert out.exists() is False  # atomic: the file appears only at the end
        calls.append(n)

    sideslip.estimate_to_file(run, out, method="ekf", rows=128, progress=progress)
    assert sum(calls) == len(run) == 301
    assert calls == [128, 128, 45]
    with pytest.raises(TypeError, match="progress must be a callable"):
        sideslip.estimate_to_file(run, tmp_path / "e2.csv", progress=5)  # type: ignore


def test_dir_lists_the_lazy_public_api() -> None:
    """In a fresh process: the lazy exports are not module globals until used."""
    code = ("import sideslip\n"
            "d = dir(sideslip)\n"
            "print(sorted(set(sideslip.__all__) - set(d)))\n"
            "print('estimate' in d, 'Recording' in d, '__version__' in d)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert proc.stdout.split("\n")[:2] == ["[]", "True True True"]
