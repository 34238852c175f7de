"""Irregular time bases (sideslip.timebase): the grid, the map back, and one output row per input
sample through estimate and estimate_to_file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import sideslip
from sideslip.estimates import ESTIMATE_COLUMNS, Estimates
from sideslip.estimators.paper_ekf import Reason
from sideslip.recording import Recording
from sideslip.timebase import TimeMap, irregular, nominal_rate, to_grid


def test_irregular_time_bases_are_told_from_regular_ones() -> None:
    t = np.arange(200) * 0.01
    assert not irregular(t)
    assert not irregular(t + np.random.default_rng(0).uniform(-1e-3, 1e-3, t.size))  # 10 %
    assert irregular(np.concatenate([t[:100], t[100:] + 2.0]))  # a hole
    jitter = t + np.random.default_rng(0).uniform(-4e-3, 4e-3, t.size)
    assert irregular(jitter)
    assert nominal_rate(jitter) == 100.0


def test_the_grid_flags_the_hole_and_covers_the_last_sample() -> None:
    t = np.concatenate([np.arange(100) * 0.01, 3.0 + np.arange(100) * 0.01])
    rec = Recording(t=t, channels={"steer": np.sin(t), "avail_ay": np.where(t > 3.5, 0.0, 1.0)})
    grid, info = to_grid(rec)
    assert grid.t[0] == t[0] and grid.t[-1] >= t[-1] - 1e-12
    hole = (grid.t > 0.99 + 0.05) & (grid.t < 3.0 - 0.05)
    assert np.all(grid["gap"][hole] == 1.0) and np.all(grid["gap"][grid.t <= 0.99] == 0.0)
    np.testing.assert_allclose(grid["steer"][grid.t < 0.99], np.sin(grid.t[grid.t < 0.99]),
                               atol=2e-5)
    # a flag is conservative: a grid sample next to an unusable input sample is unusable
    assert np.all(grid["avail_ay"][grid.t > 3.5] == 0.0)
    assert info["holes"] is not None and info["samples"] == grid.t.size


def _grid_estimates(g: np.ndarray) -> Estimates:
    cols = {name: np.zeros(g.size) for name in ESTIMATE_COLUMNS}
    cols["t"] = g
    cols["beta"] = 2.0 * g + 1.0  # linear: interpolation is exact
    cols["valid"] = np.where((g > 0.5) & (g < 0.6), 0.0, 1.0)
    cols["reason"] = np.where((g > 0.5) & (g < 0.6), float(Reason.GAP), float(Reason.OK))
    return Estimates(columns=cols, extras={"state": np.stack([g, -g], axis=1)})


def test_the_map_back_interpolates_and_is_valid_only_between_valid_samples() -> None:
    g = np.arange(101) * 0.01
    times = np.sort(np.random.default_rng(2).uniform(0.0, 1.0, 80))
    out = TimeMap(g, times).map(_grid_estimates(g))
    np.testing.assert_array_equal(out.t, times)
    np.testing.assert_allclose(out["beta"], 2.0 * times + 1.0, rtol=1e-12)
    # valid where both neighbouring grid samples are: outside [0.5, 0.6] (0.50 and 0.60 valid)
    left = np.floor(times / 0.01 + 1e-9) * 0.01
    expect = ~((left + 0.01 > 0.5 + 1e-9) & (left < 0.6 - 1e-9))
    np.testing.assert_array_equal(out.valid, expect)
    assert np.all(out["reason"][~out.valid] == Reason.GAP)
    assert out.extras["state"].shape == (80, 2)


def test_the_map_back_in_pieces_is_the_whole() -> None:
    g = np.arange(1001) * 0.01
    times = np.sort(np.random.default_rng(3).uniform(0.0, 10.0, 700))
    whole = TimeMap(g, times).map(_grid_estimates(g))
    est = _grid_estimates(g)
    mapper = TimeMap(g, times)
    pieces = [mapper.map(est.rows(a, a + 97, extras=True)) for a in range(0, g.size, 97)]
    joined = Estimates.concatenate(pieces, extras=True)
    for name in whole.columns:
        np.testing.assert_array_equal(joined[name], whole[name], err_msg=name)
    np.testing.assert_array_equal(joined.extras["state"], whole.extras["state"])


@pytest.fixture(scope="module")
def holey() -> Recording:
    """A simulated run whose logger stopped for 2 s and whose stamps jitter."""
    rec = sideslip.simulate("lane-change", seed=3).without_truth()
    frame = rec.to_pandas()
    frame = frame[(frame.t < 3.0) | (frame.t >= 5.0)].reset_index(drop=True)
    frame["t"] = frame["t"] + np.random.default_rng(4).uniform(-3e-3, 3e-3, len(frame))
    return Recording.from_pandas(frame, source="holey")


@pytest.mark.filterwarnings("ignore:.*irregular time base")
@pytest.mark.parametrize("method", ["ekf", "robust"])
def test_every_input_sample_gets_one_row_at_its_own_time(holey: Recording, method: str,
                                                         tmp_path: Path) -> None:
    est = sideslip.estimate(holey, method=method)
    assert len(est) == len(holey)
    np.testing.assert_array_equal(est.t, holey.t)
    after = np.searchsorted(holey.t, 5.0 - 3e-3)
    assert not est.valid[after]  # the sample after the hole
    assert est.valid[holey.t < 2.9].mean() > 0.9
    assert any("irregular time base" in w for w in est.metadata["warnings"])
    out = tmp_path / "est.csv"
    sideslip.estimate_to_file(holey, out, method=method, rows=100)
    frame = pd.read_csv(out, comment="#")
    np.testing.assert_allclose(frame["t"], est.t, rtol=0, atol=0)
    np.testing.assert_allclose(frame["beta"], est["beta"], rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(frame["valid"], est["valid"])
