"""The figures: what each line is (against the columns and hand-computed axle sums), the method
in every label, bands only from the estimates' own standard deviations and only where valid,
axes that follow the valid data, and lines whose size does not grow with the log."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import sideslip  # noqa: E402
from sideslip import plots  # noqa: E402
from sideslip.decimate import DEFAULT_BINS  # noqa: E402
from sideslip.estimates import ESTIMATE_COLUMNS, Estimates  # noqa: E402
from sideslip.physics.wheels import WHEELS  # noqa: E402
from sideslip.plots import FigureData  # noqa: E402
from sideslip.recording import Recording  # noqa: E402

FIGURES = [plots.fig_sensors, plots.fig_trajectory, plots.fig_vertical_forces,
           plots.fig_longitudinal_force, plots.fig_slip_angles, plots.fig_lateral_forces,
           plots.fig_sideslip, plots.fig_friction_use, plots.fig_gg]
ESTIMATE_FIGURES = [plots.fig_vertical_forces, plots.fig_longitudinal_force,
                    plots.fig_slip_angles, plots.fig_lateral_forces, plots.fig_sideslip,
                    plots.fig_friction_use]


@pytest.fixture(scope="module")
def sim() -> Recording:
    return sideslip.simulate("paper-sine", vehicle="punto", seed=0, duration=6.0)


@pytest.fixture(scope="module")
def runs(sim: Recording) -> dict[str, Estimates]:
    return {m: sideslip.estimate(sim, vehicle="punto", method=m) for m in ("ekf", "ukf", "robust")}


@pytest.fixture(autouse=True)
def _close() -> None:
    yield
    plt.close("all")


def _lines(ax) -> dict[str, object]:  # type: ignore[no-untyped-def]
    return {line.get_label(): line for line in ax.get_lines()}


def _labels(fig) -> list[str]:  # type: ignore[no-untyped-def]
    found = [t.get_text() for legend in fig.legends for t in legend.get_texts()]
    for ax in fig.axes:
        if ax.get_legend() is not None:
            found += [t.get_text() for t in ax.get_legend().get_texts()]
    return found


@pytest.mark.parametrize("method", ["ekf", "ukf", "robust"])
def test_every_estimate_is_labelled_with_its_method(sim: Recording, runs: dict[str, Estimates],
                                                    method: str) -> None:
    data = FigureData.of(sim, runs[method])
    for draw in ESTIMATE_FIGURES:
        labels = _labels(draw(data))
        estimated = [s for s in labels if "estimate" in s]
        assert estimated, draw.__name__
        assert all(f"({method})" in s or "±2σ" in s for s in estimated), (draw.__name__, labels)
        assert not any("EKF" in s for s in labels), labels


def _panel(fig, title: str):  # type: ignore[no-untyped-def]
    return next(ax for ax in fig.axes if ax.get_title() == title)


def _without_friction_use_columns(est: Estimates) -> Estimates:
    """As an estimates file written before the axle and mu_y std columns existed."""
    new = {*(f"mu_y_{w}_std" for w in WHEELS), "fy_front", "fy_rear", "fy_front_std",
           "fy_rear_std", "mu_y_front", "mu_y_rear", "mu_y_front_std", "mu_y_rear_std"}
    return Estimates(columns={k: v for k, v in est.columns.items() if k not in new},
                     metadata=est.metadata)


def test_friction_use_per_tire_and_per_axle_with_truth_and_limit(
        sim: Recording, runs: dict[str, Estimates]) -> None:
    """Of an estimates file without the axle columns: the axle mu_y from the tires' forces and
    loads, the truth, ±mu, and no band (there is no std to draw one from)."""
    est = _without_friction_use_columns(runs["ekf"])
    fig = plots.fig_friction_use(FigureData.of(sim, est))
    assert len(fig.axes) == 6
    for w, title in zip(WHEELS, ("front left", "front right", "rear left", "rear right"),
                        strict=True):
        lines = _lines(_panel(fig, title))
        np.testing.assert_array_equal(lines["estimate (ekf)"].get_ydata(), est[f"mu_y_{w}"])
        np.testing.assert_allclose(lines["truth"].get_ydata(),
                                   sim[f"true_fy_{w}"] / sim[f"true_fz_{w}"])
    for axle, (a, b) in (("front", ("fl", "fr")), ("rear", ("rl", "rr"))):
        lines = _lines(_panel(fig, f"{axle} axle"))
        by_hand = (est[f"fy_{a}"] + est[f"fy_{b}"]) / (est[f"fz_{a}"] + est[f"fz_{b}"])
        np.testing.assert_allclose(lines["estimate (ekf)"].get_ydata(), by_hand)
        truth = ((sim[f"true_fy_{a}"] + sim[f"true_fy_{b}"])
                 / (sim[f"true_fz_{a}"] + sim[f"true_fz_{b}"]))
        np.testing.assert_allclose(lines["truth"].get_ydata(), truth)
    mu = est.metadata["vehicle_params"]["tires"]["friction"]
    for ax in fig.axes:
        levels = sorted(line.get_ydata()[0] for line in ax.get_lines()
                        if line.get_linestyle() == ":")
        assert levels == pytest.approx([-mu, mu])
        assert all("±2σ" not in c.get_label() for c in ax.collections)


@pytest.mark.parametrize("method", ["ekf", "robust"])
def test_friction_use_bands_are_the_estimates_std(sim: Recording, runs: dict[str, Estimates],
                                                  method: str) -> None:
    """With the estimators' mu_y_*_std and axle columns: mu ± 2 std where valid, the axle
    mu_y as the estimator gives it."""
    est = runs[method]
    fig = plots.fig_friction_use(FigureData.of(sim, est))
    ok = est.valid
    for key, title in (("fl", "front left"), ("rr", "rear right"), ("front", "front axle"),
                       ("rear", "rear axle")):
        band = _band_vertices(_panel(fig, title))
        mu, std = est[f"mu_y_{key}"][ok], est[f"mu_y_{key}_std"][ok]
        assert band[:, 1].max() == pytest.approx((mu + 2 * std).max())
        assert band[:, 1].min() == pytest.approx((mu - 2 * std).min())
    line = _lines(_panel(fig, "front axle"))[f"estimate ({method})"]
    np.testing.assert_array_equal(line.get_ydata(), est["mu_y_front"])


def test_friction_use_draws_the_robust_methods_friction(sim: Recording,
                                                         runs: dict[str, Estimates]) -> None:
    est = runs["robust"]
    assert "friction_est" in est
    ax = plots.fig_friction_use(FigureData.of(sim, est)).axes[0]
    drawn = [line.get_ydata() for line in ax.get_lines() if line.get_color() == "darkred"
             and line.get_linestyle() == "-"]
    assert len(drawn) == 2
    np.testing.assert_allclose(sorted(d[0] for d in drawn),
                               [-est["friction_est"][0], est["friction_est"][0]])


def _band_vertices(ax) -> np.ndarray:  # type: ignore[no-untyped-def]
    band = next(c for c in ax.collections if "±2σ" in c.get_label())
    return np.concatenate([p.vertices for p in band.get_paths()])


def test_bands_and_axle_columns_come_from_the_estimates_when_they_have_them(
        sim: Recording, runs: dict[str, Estimates]) -> None:
    """mu_y_*_std draws a band (mu ± 2 std, only where valid); mu_y_front/_rear are drawn as
    given, not recomputed from the tires."""
    est = runs["ekf"]
    n = len(est)
    extra = {f"mu_y_{w}_std": np.full(n, 0.05) for w in WHEELS}
    extra |= {"mu_y_front": np.full(n, 0.123), "mu_y_rear": np.full(n, -0.321),
              "mu_y_front_std": np.full(n, 0.01), "mu_y_rear_std": np.full(n, 0.01)}
    fig = plots.fig_friction_use(FigureData.of(sim, est.with_columns(extra)))
    band = _band_vertices(_panel(fig, "front left"))
    ok = est.valid
    top = est["mu_y_fl"][ok] + 0.1
    assert np.isclose(band[:, 1].max(), top.max())
    assert band[:, 0].min() >= est.t[ok].min() - 1e-12  # nothing drawn before it settles
    front = _lines(_panel(fig, "front axle"))["estimate (ekf)"].get_ydata()
    np.testing.assert_array_equal(front, 0.123)
    assert "±2σ" in " ".join(c.get_label() for c in _panel(fig, "rear axle").collections)


def test_lateral_forces_per_tire_with_bands_and_axle_sums(sim: Recording,
                                                          runs: dict[str, Estimates]) -> None:
    est = runs["ekf"]
    fig = plots.fig_lateral_forces(FigureData.of(sim, est))
    assert len(fig.axes) == 6
    band = _band_vertices(_panel(fig, "rear right"))
    ok = est.valid
    assert band[:, 1].max() == pytest.approx((est["fy_rr"] + 2 * est["fy_rr_std"])[ok].max())
    lines = _lines(_panel(fig, "front axle"))
    np.testing.assert_allclose(lines["estimate (ekf)"].get_ydata(), est["fy_fl"] + est["fy_fr"])
    np.testing.assert_allclose(lines["truth"].get_ydata(),
                               sim["true_fy_fl"] + sim["true_fy_fr"])
    band = _band_vertices(_panel(fig, "front axle"))
    top = (est["fy_front"] + 2 * est["fy_front_std"])[ok].max()
    assert band[:, 1].max() == pytest.approx(top)
    old = plots.fig_lateral_forces(FigureData.of(sim, _without_friction_use_columns(est)))
    np.testing.assert_allclose(_lines(_panel(old, "front axle"))["estimate (ekf)"].get_ydata(),
                               est["fy_fl"] + est["fy_fr"])
    assert all("±2σ" not in c.get_label() for c in _panel(old, "front axle").collections)


def test_sideslip_band_and_axis_are_the_settled_filters(sim: Recording,
                                                        runs: dict[str, Estimates]) -> None:
    """The ±2σ band of the start-up is far wider than the settled one (the old axis followed
    it); the band is drawn where valid and the axis follows it."""
    est = runs["ekf"]
    beta, two = np.degrees(est["beta"]), 2 * np.degrees(est["beta_std"])
    ok = est.valid
    settled = (float((beta - two)[ok].min()), float((beta + two)[ok].max()))
    assert (beta + two)[~ok].max() > 3 * settled[1]  # what stretched fig09
    ax = plots.fig_sideslip(FigureData.of(sim, est)).axes[0]
    lo, hi = ax.get_ylim()
    span = settled[1] - settled[0]
    assert settled[0] - 0.1 * span <= lo <= settled[0]
    assert settled[1] <= hi <= settled[1] + 0.1 * span
    band = _band_vertices(ax)
    assert band[:, 1].max() == pytest.approx(settled[1])
    assert any(c.get_label() == "not valid" for c in ax.collections)


def _synthetic(n: int, duration: float = 3600.0) -> tuple[Recording, Estimates]:
    """n samples of an hour with wild values on the 2 % of samples marked not valid."""
    t = np.linspace(0.0, duration, n)
    rng = np.random.default_rng(0)
    wave = np.sin(2 * np.pi * t / 20.0)
    cols = {name: np.zeros(n) for name in ESTIMATE_COLUMNS}
    cols |= {"t": t, "beta": np.radians(2.0) * wave, "beta_std": np.full(n, np.radians(0.1)),
             "vx": np.full(n, 20.0), "yaw_rate": 0.2 * wave, "fx_front": 100 * wave}
    for w in WHEELS:
        cols |= {f"fy_{w}": 2000 * wave, f"fy_{w}_std": np.full(n, 50.0),
                 f"fz_{w}": np.full(n, 4000.0), f"mu_y_{w}": 0.5 * wave,
                 f"alpha_{w}": 0.02 * wave}
    bad = rng.random(n) < 0.02
    cols["valid"] = (~bad).astype(float)
    cols["beta"] = np.where(bad, np.radians(400.0) * np.sign(rng.standard_normal(n)),
                            cols["beta"])
    cols["beta_std"] = np.where(bad, np.radians(300.0), cols["beta_std"])
    for w in WHEELS:
        cols[f"fy_{w}"] = np.where(bad, 1e6, cols[f"fy_{w}"])
        cols[f"mu_y_{w}"] = np.where(bad, -50.0, cols[f"mu_y_{w}"])
    params = {"tires": {"friction": 0.9}, "body": {"mass": 1000.0}}
    est = Estimates(columns=cols, metadata={"method": "robust", "vehicle": "punto",
                                            "vehicle_params": params})
    rec = Recording(t=t, channels={"steer": 0.05 * wave, "yaw_rate": 0.2 * wave,
                                   "ax": rng.standard_normal(n), "ay": 4.0 * wave,
                                   "pos_x": 20.0 * t, "pos_y": np.zeros(n)}, source="hour")
    return rec, est


def _points(fig) -> tuple[int, int]:  # type: ignore[no-untyped-def]
    """The most points of one line and of one filled area in the figure."""
    lines = [line.get_xydata().shape[0] for ax in fig.axes for line in ax.get_lines()]
    areas = [sum(p.vertices.shape[0] for p in c.get_paths())
             for ax in fig.axes for c in ax.collections]
    return max(lines, default=0), max(areas, default=0)


@pytest.mark.parametrize("n", [40_000, 400_000])
def test_points_per_line_are_bounded_whatever_the_log_length(n: int) -> None:
    rec, est = _synthetic(n)
    data = FigureData.of(rec, est)
    for draw in FIGURES:
        line, area = _points(draw(data))
        most = plots.GG_CELLS**2 if draw is plots.fig_gg else 2 * DEFAULT_BINS
        assert line <= max(most, 5_001), draw.__name__  # 5 000: a decimated path
        assert area <= 4 * DEFAULT_BINS + 16, draw.__name__
        plt.close("all")


def test_axes_follow_the_valid_data_not_the_wild_invalid_values() -> None:
    rec, est = _synthetic(400_000)
    data = FigureData.of(rec, est)
    lo, hi = plots.fig_sideslip(data).axes[0].get_ylim()
    assert -2.5 < lo < -2.0 and 2.0 < hi < 2.5  # valid beta ±2°, band ±0.2°; invalid ±400°
    fig = plots.fig_lateral_forces(data)
    lo, hi = _panel(fig, "front left").get_ylim()
    assert -2300 < lo < -2000 and 2000 < hi < 2300
    for ax in plots.fig_friction_use(data).axes:
        lo, hi = ax.get_ylim()
        assert -1.1 < lo < -0.9 and 0.9 < hi < 1.1  # the ±0.9 limit, not the invalid -50


def test_valid_values_off_the_axis_are_named_on_it() -> None:
    rec, est = _synthetic(40_000)
    one = np.arange(len(est)) == 1000
    est = est.with_columns({  # one valid wild sample: off the axis, and said so
        "beta": np.where(one, np.radians(89.0), est["beta"]),
        "beta_std": np.where(one, np.radians(0.1), est["beta_std"]),
        "valid": np.where(one, 1.0, est["valid"])})
    ax = plots.fig_sideslip(FigureData.of(rec, est)).axes[0]
    # the fences: the percentiles (±2°) and at most one span (4°) beyond them, plus margins
    assert 6.0 < ax.get_ylim()[1] < 7.0
    notes = " ".join(t.get_text() for t in ax.texts)
    assert "valid values off the axis: 89" in notes


def test_fed_piece_by_piece_is_drawn_as_fed_whole() -> None:
    rec, est = _synthetic(50_000)
    whole = FigureData.of(rec, est)
    pieces = FigureData(rec)
    for a in range(0, len(est), 2_048):
        pieces.add(est.rows(a, a + 2_048), a)
    for draw in (plots.fig_sideslip, plots.fig_friction_use, plots.fig_trajectory):
        for ax_w, ax_p in zip(draw(whole).axes, draw(pieces).axes, strict=True):
            assert ax_w.get_ylim() == pytest.approx(ax_p.get_ylim())
            for lw, lp in zip(ax_w.get_lines(), ax_p.get_lines(), strict=True):
                np.testing.assert_array_equal(lw.get_xydata(), lp.get_xydata())


def test_dead_reckoned_trajectory_without_position(sim: Recording,
                                                   runs: dict[str, Estimates]) -> None:
    """A log without position: the path integrated from the estimated Vx, Vy, yaw rate."""
    rec = sim.select(["steer", "yaw_rate", "ax", "ay", "omega_rl", "omega_rr"])
    est = runs["ekf"]
    ax = plots.fig_trajectory(FigureData.of(rec, est)).axes[0]
    (line,) = ax.get_lines()
    assert "dead-reckoned from the ekf estimates" in line.get_label()
    dt = np.diff(est.t, prepend=est.t[0])
    psi = np.cumsum(est["yaw_rate"] * dt)
    x = np.cumsum((est["vx"] * np.cos(psi) - est["vy"] * np.sin(psi)) * dt)
    np.testing.assert_allclose(line.get_xdata(), x)


def test_paper_figures_keep_their_names(sim: Recording, runs: dict[str, Estimates],
                                        tmp_path: Path) -> None:
    paths = plots.paper_figures(sim, runs["ekf"], tmp_path)
    assert [p.name for p in paths] == [
        "fig04_sensors.png", "fig05_trajectory.png", "fig06_vertical_forces.png",
        "fig07_longitudinal_force.png", "fig08a_slip_angles.png", "fig08b_lateral_forces.png",
        "fig09_sideslip.png", "fig10_friction_use.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)
