"""Maneuver registry, the built-in maneuvers' limits, and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sideslip.errors import SideslipError
from sideslip.params import NoiseSpec, load_vehicle
from sideslip.sim import MANEUVERS, get_maneuver, list_maneuvers, simulate

QUIET = NoiseSpec.noiseless()
#: Runs of > 20 simulated seconds take minutes in pure Python; they need the numba extra.
EXPECTED = {"paper-sine", "step", "sine-dwell", "lane-change", "circle", "slalom"}


def test_registry_and_descriptions() -> None:
    assert set(MANEUVERS) == EXPECTED
    listed = dict(list_maneuvers())
    assert set(listed) == EXPECTED
    assert all(desc and "\n" not in desc for desc in listed.values())
    for name, gen in MANEUVERS.items():
        doc = gen.__doc__ or ""
        assert "Source" in doc, name
        for param in get_maneuver(name).params:
            assert param in doc, (name, param)


def test_unknown_maneuver_lists_the_available_ones() -> None:
    with pytest.raises(SideslipError, match=r"unknown maneuver 'x' \(available: paper-sine"):
        get_maneuver("x")
    with pytest.raises(SideslipError, match="unknown maneuver"):
        simulate("figure-eight")


@pytest.mark.parametrize(("params", "match"), [
    ({"sped": 3.0}, "unknown parameter 'sped'"),
    ({"speed": -1.0}, "'speed' must be > 0"),
    ({"speed": float("nan")}, "'speed' must be > 0"),
    ({"speed": "fast"}, "'speed' must be a number"),
    ({"periods": 2.5}, "'periods' must be an integer"),
    ({"mirror": "yes"}, "'mirror' must be true or false"),
])
def test_bad_maneuver_parameters(params: dict, match: str) -> None:
    with pytest.raises(SideslipError, match=match):
        get_maneuver("paper-sine", **params)


def test_paper_sine_shape_and_speed() -> None:
    man = get_maneuver("paper-sine")
    assert 10.0 <= man.duration <= 20.0
    t = np.arange(0.0, man.duration, 0.001)
    steer = man.steer(t)
    assert np.all(steer[t < 1.0] == 0.0)
    assert steer.max() == pytest.approx(math.radians(5.0), rel=1e-4)
    assert steer.min() == pytest.approx(-math.radians(5.0), rel=1e-4)
    rec = simulate("paper-sine", noise=QUIET)
    assert np.all(np.abs(rec["true_vx"] - 15.0) < 0.5)
    assert rec.duration == pytest.approx(man.duration)


def test_sine_dwell_holds_the_second_peak() -> None:
    man = get_maneuver("sine-dwell")
    amp = math.radians(2.0)
    t = np.arange(0.0, man.duration, 0.001)
    steer = man.steer(t)
    t_peak = 1.0 + 0.75 / 0.7
    held = (t > t_peak + 0.01) & (t < t_peak + 0.49)
    np.testing.assert_allclose(steer[held], -amp)
    assert steer.max() == pytest.approx(amp, rel=1e-4)
    assert np.all(steer[t > 1.0 + 1 / 0.7 + 0.5 + 1e-3] == 0.0)
    assert np.abs(np.diff(steer)).max() < 1e-3 * amp * 2 * math.pi * 0.7 * 1.1  # continuous


def test_step_ramps_to_the_amplitude() -> None:
    man = get_maneuver("step", amplitude_deg=2.0, rise_time=0.2)
    assert man.steer(np.array([0.5, 1.1, 1.2, 4.0])) == pytest.approx(
        [0.0, math.radians(1.0), math.radians(2.0), math.radians(2.0)])


def _check_no_spin(preset: str, name: str) -> None:
    vehicle = load_vehicle(preset)
    rec = simulate(name, vehicle=preset, noise=QUIET)
    beta = np.abs(rec["true_beta"])
    vx = rec["true_vx"]
    assert beta.max() < math.radians(10.0), (preset, name)
    # a car that does not spin has r v <= mu g (the yaw rate the friction can sustain)
    assert np.max(np.abs(rec["true_yaw_rate"]) * vx) < 1.1 * vehicle.tires.friction * 9.81
    assert np.abs(rec["true_ay"]).max() <= 0.8 * 9.81 * vehicle.tires.friction
    assert np.all(vx > 0.5 * get_maneuver(name).initial_speed)
    assert min(rec[f"true_fz_{w}"].min() for w in ("fl", "fr", "rl", "rr")) > 0.0


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_no_spin_out_punto(name: str) -> None:
    _check_no_spin("punto", name)


@pytest.mark.parametrize("preset", ["suv", "sports"])
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_no_spin_out_other_presets(preset: str, name: str) -> None:
    _check_no_spin(preset, name)


@pytest.mark.parametrize("name", ["lane-change", "slalom", "circle"])
def test_driver_follows_the_path(name: str) -> None:
    man = get_maneuver(name)
    assert man.path is not None
    rec = simulate(man, noise=QUIET)
    px, py = man.path
    x, y = rec["true_pos_x"], rec["true_pos_y"]
    # distance from the CG to the nearest path point, along the run
    dist = np.array([np.min(np.hypot(px - xi, py - yi))
                     for xi, yi in zip(x[::10], y[::10], strict=True)])
    # the circle's residual is the nonlinear understeer the linear feed-forward misses at 0.65 g
    assert dist.max() < {"lane-change": 0.6, "slalom": 0.6, "circle": 0.8}[name], name


def test_circle_speed_rises_slowly_on_a_constant_radius() -> None:
    man = get_maneuver("circle", radius=40.0)
    t = np.arange(0.0, man.duration, 0.01)
    v = man.target_speed(t)
    assert v[0] == 6.0 and v[-1] == pytest.approx(16.0)
    assert np.all(np.diff(v) >= 0) and np.diff(v).max() / 0.01 < 0.5
