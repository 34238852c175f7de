"""Decimation for plotting: the per-bin min/max envelope against a brute-force loop, fed in
pieces or whole; robust axis limits against hand-computed percentiles; paths and scatters."""

from __future__ import annotations

import numpy as np
import pytest

from sideslip.decimate import (
    Envelope,
    occupied_cells,
    path_stride,
    robust_limits,
    strided,
)


def _signal(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, 100.0, n))  # irregular time base
    return t, np.sin(0.3 * t) + 0.1 * rng.standard_normal(n)


def test_envelope_is_each_bins_min_and_max_whatever_the_pieces() -> None:
    t, y = _signal(20_000)
    bins = 50
    y[777] = 40.0  # a one-sample spike must survive
    y[1234:1240] = np.nan  # holes are skipped, not propagated
    whole = Envelope(0.0, 100.0, samples=t.size, bins=bins)
    whole.add(t, {"y": y})
    cut = Envelope(0.0, 100.0, samples=t.size, bins=bins)
    for a in range(0, t.size, 3_001):  # pieces that split bins
        cut.add(t[a:a + 3_001], {"y": y[a:a + 3_001]})
    width = 100.0 / bins
    for k in range(bins):
        inside = (t >= k * width) & (t < (k + 1) * width) & np.isfinite(y)
        lo, hi = y[inside].min(), y[inside].max()
        for env in (whole, cut):
            _, values = env.line("y")
            assert sorted(values[2 * k:2 * k + 2]) == [lo, hi]
    assert whole.line("y")[1].max() == 40.0


def test_envelope_orders_each_bin_as_the_signal_goes() -> None:
    """A rising bin gives min then max, a falling one max then min: no artificial zig-zag."""
    t = np.linspace(0.0, 10.0, 10_001)
    env = Envelope(0.0, 10.0, samples=t.size, bins=10)
    env.add(t, {"up": t, "down": -t})
    _, up = env.line("up")
    _, down = env.line("down")
    assert np.all(np.diff(up) >= 0) and np.all(np.diff(down) <= 0)


@pytest.mark.parametrize("n", [10_000, 1_000_000])
def test_points_per_line_do_not_grow_with_the_log(n: int) -> None:
    t = np.linspace(0.0, 3600.0, n)
    env = Envelope(t[0], t[-1], samples=n, bins=1_500)
    env.add(t, {"y": np.sin(t), "lo": np.sin(t) - 1, "hi": np.sin(t) + 1,
                "bad": (np.arange(n) % 997 == 0).astype(float)})
    assert env.line("y")[0].size == 3_000
    assert env.band("lo", "hi")[0].size == 3_000
    t_flag, flag = env.flag("bad")
    assert t_flag.size == 3_000 and flag.any()


def test_a_short_log_is_kept_as_it_is() -> None:
    t, y = _signal(1_000)
    env = Envelope(t[0], t[-1], samples=t.size, bins=1_500)
    env.add(t[:400], {"y": y[:400]})
    env.add(t[400:], {"y": y[400:]})
    t_line, y_line = env.line("y")
    np.testing.assert_array_equal(t_line, t)
    np.testing.assert_array_equal(y_line, y)


def test_samples_outside_the_window_are_ignored() -> None:
    t = np.linspace(0.0, 10.0, 10_001)
    env = Envelope(0.0, 2.0, samples=2_001, bins=100)
    env.add(t, {"y": t})
    t_line, y_line = env.line("y")
    assert t_line.max() <= 2.0 and y_line.max() == 2.0


@pytest.mark.parametrize("whole", [True, False])
def test_valid_values_and_extremes_leave_out_invalid_samples(whole: bool) -> None:
    n = 2_000 if whole else 200_000
    t = np.linspace(0.0, 100.0, n)
    y = np.sin(t)
    valid = np.ones(n, bool)
    valid[: n // 100] = False
    y[: n // 100] = 400.0  # a start-up transient, marked not valid
    env = Envelope(0.0, 100.0, samples=n, bins=1_000)
    for a in range(0, n, 4_096):
        env.add(t[a:a + 4_096], {"y": y[a:a + 4_096]}, valid[a:a + 4_096])
    lo, hi = env.extremes("y")
    assert lo == pytest.approx(y[valid].min()) and hi == pytest.approx(y[valid].max())
    sample = env.valid_values("y")
    assert sample.max() < 1.0 + 1e-12
    if whole:
        assert sample.size == valid.sum()
    else:  # every k-th valid value: enough for percentiles, bounded
        assert 4_000 <= sample.size <= 8_192
    assert env.line("y")[1].max() == 400.0  # drawn all the same


def test_robust_limits_show_noise_and_leave_out_a_few_wild_values() -> None:
    rng = np.random.default_rng(1)
    noise = rng.standard_normal(100_000)
    lo, hi = robust_limits([noise])  # every sample of a Gaussian stays on the axis
    assert lo <= noise.min() and hi >= noise.max()
    wild = noise.copy()
    wild[:50] = 1e4  # 0.05 % of the samples
    lo, hi = robust_limits([wild])
    p1, p99 = np.percentile(wild, [1, 99])
    reach = p99 - p1  # the fences: one 1st-99th percentile span beyond them
    top, bottom = p99 + reach, max(wild.min(), p1 - reach)
    span = top - bottom
    assert (lo, hi) == pytest.approx((bottom - 0.05 * span, top + 0.05 * span))
    assert hi < 8.0  # ~7 sigma, not 1e4
    assert robust_limits([[np.nan, np.inf]]) is None


def test_robust_limits_of_a_constant_are_not_empty() -> None:
    lo, hi = robust_limits([np.full(10, 3.0)])
    assert lo < 3.0 < hi


def test_robust_limits_reach_the_given_extremes_of_a_sample() -> None:
    lo, hi = robust_limits([np.linspace(-1.0, 1.0, 101)], extremes=(-1.5, 1.2))
    assert lo == pytest.approx(-1.5 - 0.05 * 2.7) and hi == pytest.approx(1.2 + 0.05 * 2.7)


def test_paths_keep_every_kth_point_and_the_last() -> None:
    assert path_stride(10, 5_000) == 1 and path_stride(360_001, 5_000) == 73
    x = np.arange(11.0)
    np.testing.assert_array_equal(strided(x, 3), [0, 3, 6, 9, 10])
    np.testing.assert_array_equal(strided(x, 5), [0, 5, 10])


def test_occupied_cells_keep_the_outline_and_bound_the_points() -> None:
    rng = np.random.default_rng(2)
    x, y = rng.standard_normal((2, 500_000))
    x[10], y[10] = 9.0, 0.0  # an outlier must survive
    cx, cy = occupied_cells(x, y, cells=100)
    assert cx.size <= 100 * 100
    assert cx.max() == 9.0 and cx.min() == x.min() and cy.max() == y.max()
    small_x, small_y = occupied_cells(x[:50], y[:50], cells=100)
    np.testing.assert_array_equal(small_x, x[:50])
