"""sideslip identify: the prediction-error fit of stiffness, relaxation length and steer offset,
against the own simulator's truth (its Magic Formula tires, not the EKF's Dugoff)."""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

import sideslip
from cli_runner import cli_runner
from sideslip.cli import app
from sideslip.estimators import PaperEKF
from sideslip.identification import Identified, identify, innovation_cost
from sideslip.params import NoiseSpec, load_vehicle

PUNTO = load_vehicle("punto")
runner = cli_runner()


def _off(vehicle: sideslip.VehicleParams, front: float, rear: float) -> sideslip.VehicleParams:
    t = vehicle.tires
    return dataclasses.replace(vehicle, tires=dataclasses.replace(
        t, cornering_stiffness_front=front * t.cornering_stiffness_front,
        cornering_stiffness_rear=rear * t.cornering_stiffness_rear))


def _textbook_cost(nu: np.ndarray, s: np.ndarray, used: np.ndarray) -> tuple[float, int]:
    """J = 1/2 sum (nu_u^T S_uu^-1 nu_u + ln det S_uu), each sample's used block gathered and
    solved with numpy."""
    total, rows = 0.0, 0
    for k in range(nu.shape[0]):
        u = used[k]
        if not u.any() or not (np.isfinite(nu[k]).all() and np.isfinite(s[k]).all()):
            continue
        rows += 1
        block = s[k][np.ix_(u, u)]
        sign, logdet = np.linalg.slogdet(block)
        if sign <= 0:
            return math.inf, rows
        total += float(nu[k, u] @ np.linalg.solve(block, nu[k, u])) + logdet
    return 0.5 * total, rows


def test_the_compiled_cost_is_the_textbook_one_on_a_run() -> None:
    rec = sideslip.simulate("slalom", duration=20.0, seed=3)
    nu, s, used = PaperEKF(PUNTO, NoiseSpec()).innovations(rec)
    assert used.any(axis=1).mean() > 0.9 and not used.all()  # gated and masked rows in it
    j, m = innovation_cost(nu, s, used)
    j_ref, m_ref = _textbook_cost(nu, s, used)
    assert m == m_ref and j == pytest.approx(j_ref, rel=1e-12)
    s_bad = s.copy()
    k = int(np.flatnonzero(used[:, 0])[10])
    s_bad[k, 0, 0] = -1.0  # a used block that is not positive definite
    assert innovation_cost(nu, s_bad, used)[0] == math.inf


def test_innovation_cost_by_hand() -> None:
    s = np.diag([1.0, 4.0, 1.0, 1.0])
    nu = np.array([1.0, 2.0, 0.5, 0.0])
    used = np.array([[True, True, True, True], [True, True, False, False],
                     [False, False, False, False]])
    j, m = innovation_cost(np.stack([nu, nu, nu]), np.stack([s, s, s]), used)
    # sample 0: 1 + 1 + 0.25 + 0 and ln 4; sample 1 (r, Vx only): 1 + 1 and ln 4; sample 2 out
    assert m == 2
    assert j == pytest.approx(0.5 * (2.25 + math.log(4.0) + 2.0 + math.log(4.0)))


@pytest.fixture(scope="module")
def lane_change() -> sideslip.Recording:
    return sideslip.simulate("lane-change", seed=0)


@pytest.fixture(scope="module")
def fit_off(lane_change) -> Identified:  # type: ignore[no-untyped-def]
    """identify on the lane change from a start file front +30 %, rear -30 %."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return identify(lane_change, _off(PUNTO, 1.3, 0.7))


def test_stiffness_recovered_from_a_start_30_percent_off(lane_change, fit_off) -> None:
    found = fit_off
    t = PUNTO.tires
    assert found.determined["cornering_stiffness_front"]
    assert found.determined["cornering_stiffness_rear"]
    # the truth's Magic Formula stiffness at the static load is the file's (docs/simulator.md)
    assert found.values["cornering_stiffness_front"] == pytest.approx(
        t.cornering_stiffness_front, rel=0.05)
    assert found.values["cornering_stiffness_rear"] == pytest.approx(
        t.cornering_stiffness_rear, rel=0.05)
    assert found.cost < found.cost_given
    # a lane change at 15 m/s says little about the relaxation length: refused, kept
    assert not found.determined["relaxation_length"]
    assert "does not determine it" in found.reasons["relaxation_length"]
    assert found.vehicle.tires.relaxation_length == t.relaxation_length
    # the identified file estimates a run it was not fitted on (another seed) better
    held_out = sideslip.simulate("lane-change", seed=7)
    truth = held_out["true_beta"]

    def rmse(vehicle: sideslip.VehicleParams) -> float:
        e = sideslip.estimate(held_out, vehicle=vehicle, method="ekf")
        return float(np.sqrt(np.mean((e["beta"][e.valid] - truth[e.valid]) ** 2)))

    assert rmse(found.vehicle) < 0.7 * rmse(_off(PUNTO, 1.3, 0.7))


def test_a_steering_offset_is_found() -> None:
    bias = math.radians(0.5)
    rec = sideslip.simulate("slalom", seed=1, noise=dataclasses.replace(NoiseSpec(),
                                                                        steer_bias=bias))
    found = identify(rec, PUNTO)
    assert found.determined["steer_offset"]
    assert found.steer_offset == pytest.approx(bias, abs=math.radians(0.05))


def test_a_straight_drive_determines_no_stiffness() -> None:
    rec = sideslip.simulate("step", seed=0, amplitude_deg=0.01)  # 0.01 deg: a straight
    found = identify(rec, PUNTO)
    assert not found.determined["cornering_stiffness_front"]
    assert not found.determined["cornering_stiffness_rear"]
    assert found.vehicle.tires == PUNTO.tires


def test_cli_writes_a_vehicle_file_that_loads(tmp_path: Path, lane_change) -> None:
    log = tmp_path / "log.csv"
    lane_change.without_truth().to_pandas().to_csv(log, index=False)
    out = tmp_path / "car.toml"
    result = runner.invoke(app, ["identify", str(log), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "cornering_stiffness_front:" in result.output
    assert "relaxation_length:" in result.output and "not identified" in result.output
    car = load_vehicle(out)
    assert car.tires.cornering_stiffness_front == pytest.approx(
        PUNTO.tires.cornering_stiffness_front, rel=0.05)
    bad = runner.invoke(app, ["identify", str(log), "--out", str(tmp_path / "car.json")])
    assert bad.exit_code == 2 and "must end in .toml" in bad.output


def test_the_innovations_are_the_runs(lane_change) -> None:
    from sideslip.estimators import PaperEKF, run_ekf

    est = run_ekf(lane_change, PUNTO)
    nu, s, used = PaperEKF(PUNTO).innovations(lane_change)
    np.testing.assert_array_equal(nu, est.extras["innovations"])
    np.testing.assert_array_equal(s, est.extras["innovation_cov"])
    np.testing.assert_array_equal(used, est.extras["used"])


def test_the_report_of_a_fit_shows_the_values_and_both_files_beta(
        tmp_path: Path, lane_change, fit_off) -> None:  # type: ignore[no-untyped-def]
    import base64
    import re

    from sideslip.identify_report import identify_report

    start = _off(PUNTO, 1.3, 0.7)
    page = identify_report(lane_change, start, fit_off, tmp_path / "fit.html").read_text()
    cells = re.findall(r"<td[^>]*>(.*?)</td>", page)
    row = cells[cells.index("C_α front"):][:6]
    assert float(row[2]) == pytest.approx(start.tires.cornering_stiffness_front, rel=1e-3)
    assert float(row[3].split(" ± ")[0]) == pytest.approx(
        fit_off.values["cornering_stiffness_front"], rel=1e-3)
    assert row[5] == "determined"
    relax = cells[cells.index("relaxation length σ"):][:6]
    assert relax[5].startswith("not determined: ")
    # the scores: each file's beta RMSE as the test computes it from sideslip.estimate
    truth = lane_change["true_beta"]
    given = sideslip.estimate(lane_change, vehicle=start, method="ekf")
    fitted = sideslip.estimate(lane_change.with_channels(
        {"steer": lane_change["steer"] - fit_off.steer_offset}), vehicle=fit_off.vehicle,
        method="ekf")
    both = given.valid & fitted.valid

    def rmse(e: sideslip.Estimates) -> float:
        return float(np.degrees(np.sqrt(np.mean((e["beta"][both] - truth[both]) ** 2))))

    shown = {cells[i]: float(cells[i + 1]) for i, c in enumerate(cells)
             if c in ("given file", "identified file")}
    assert shown["given file"] == pytest.approx(rmse(given), abs=1e-3)
    assert shown["identified file"] == pytest.approx(rmse(fitted), abs=1e-3)
    assert shown["identified file"] < shown["given file"]
    images = re.findall(r'src="data:image/png;base64,([^"]+)"', page)
    assert len(images) == 1 and base64.b64decode(images[0])[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_cli_report_must_be_html(tmp_path: Path, lane_change) -> None:
    log = tmp_path / "log.csv"
    lane_change.without_truth().to_pandas().to_csv(log, index=False)
    bad = runner.invoke(app, ["identify", str(log), "--out", str(tmp_path / "car.toml"),
                              "--report", str(tmp_path / "fit.pdf")])
    assert bad.exit_code == 2 and "must end in .html" in bad.output
    assert not (tmp_path / "car.toml").exists()  # refused before anything runs
