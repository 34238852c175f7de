"""The bad-input catalogue: every case through the real CLI, answered by one line or flagged rows.

Each case builds a log (and maybe a vehicle file or channel map), runs ``sideslip estimate`` via
typer's CliRunner (a few also in a fresh process), and checks the answer:

* ``error``: exit status 2, exactly one ``error:`` line on stderr naming the file and the
  channel/key and the problem; nothing else but ``warning:`` lines; no traceback; no output file.
* ``ok``: exit status 0, the expected ``warning:`` lines; the estimates file has exactly one row
  per sample of the recording, in order (the input's own samples when no resampling was
  needed), no NaN in any column, and the flagged samples carry a reason code (``valid`` = 0
  where nothing usable was measured).

The table of cases and what each gets is in docs/reliability.md.
"""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import sideslip
from cli_runner import cli_runner
from sideslip.cli import app
from sideslip.estimators.paper_ekf import Reason

runner = cli_runner()
#: What the first CLI run of an install prints before it compiles (sideslip.cli).
FIRST_RUN_NOTE = "note: compiling the filters for this machine"
SENSORS = ["steer", "yaw_rate", "ax", "ay", "omega_fl", "omega_fr", "omega_rl", "omega_rr"]
PUNTO = (Path(sideslip.__file__).parent / "params" / "presets" / "punto.toml").read_text()


@dataclass
class Case:
    """What a catalogue case runs and what it must get."""

    args: list[str]
    expect: str  # "error" or "ok"
    messages: list[str] = field(default_factory=list)  # substrings of stderr
    rows: int | None = None  # rows of the estimates file
    same_times: np.ndarray | None = None  # output t must equal these
    flagged: list[tuple[float, float]] = field(default_factory=list)  # reason != OK there
    invalid: list[tuple[float, float]] = field(default_factory=list)  # valid == 0 there
    reasons: set[int] | None = None  # allowed reason codes in the flagged ranges


@pytest.fixture(scope="module")
def base() -> pd.DataFrame:
    """5 s of the paper's sine steer at 15 m/s: canonical sensor channels, 100 Hz."""
    rec = sideslip.simulate("paper-sine", seed=4, duration=5.0)
    return rec.select(SENSORS).to_pandas()


def _csv(tmp: Path, frame: pd.DataFrame, name: str = "log.csv") -> Path:
    path = tmp / name
    frame.to_csv(path, index=False)
    return path


def _est(log: Path, tmp: Path, *extra: str) -> list[str]:
    return ["estimate", str(log), "--out", str(tmp / "est.csv"), "--quiet", *extra]


def _loud(log: Path, tmp: Path, *extra: str) -> list[str]:
    """Without --quiet: the warnings are printed."""
    return ["estimate", str(log), "--out", str(tmp / "est.csv"), *extra]


def _vehicle(tmp: Path, old: str, new: str) -> Path:
    assert old in PUNTO
    path = tmp / "car.toml"
    path.write_text(PUNTO.replace(old, new, 1))
    return path


# --- the cases ------------------------------------------------------------------------------
def empty_file(tmp: Path, b: pd.DataFrame) -> Case:
    (tmp / "log.csv").write_text("")
    return Case(_est(tmp / "log.csv", tmp), "error", ["log.csv: file is empty"])


def header_only(tmp: Path, b: pd.DataFrame) -> Case:
    (tmp / "log.csv").write_text(",".join(b.columns) + "\n")
    return Case(_est(tmp / "log.csv", tmp), "error", ["log.csv: header only, no samples"])


def missing_required_channel(tmp: Path, b: pd.DataFrame) -> Case:
    log = _csv(tmp, b.drop(columns=["yaw_rate"]))
    return Case(_est(log, tmp), "error", ["log.csv: missing channel 'yaw_rate' (has: steer"])


def unknown_column_only(tmp: Path, b: pd.DataFrame) -> Case:
    log = _csv(tmp, pd.DataFrame({"foo": [1.0, 2.0, 3.0]}))
    return Case(_est(log, tmp), "error", ["log.csv: missing channel 't' (columns: foo)"])


def time_and_unknown_columns(tmp: Path, b: pd.DataFrame) -> Case:
    log = _csv(tmp, pd.DataFrame({"t": b.t, "Speed_kph": 50.0}))
    return Case(_est(log, tmp), "error", ["log.csv: missing channel 'steer' (has: Speed_kph)"])


def no_speed_channel(tmp: Path, b: pd.DataFrame) -> Case:
    log = _csv(tmp, b.drop(columns=["omega_rl", "omega_rr"]))
    return Case(_est(log, tmp), "error", ["log.csv: missing channel 'omega_rl'/'omega_rr'"])


def non_numeric_cell(tmp: Path, b: pd.DataFrame) -> Case:
    frame = b.astype({"ay": object})
    frame.loc[123, "ay"] = "abc"
    log = _csv(tmp, frame)
    return Case(_est(log, tmp), "error",
                ["log.csv: channel 'ay' has a non-numeric value 'abc' at row 124"])


def nan_run_in_yaw_rate(tmp: Path, b: pd.DataFrame) -> Case:
    frame = b.copy()
    frame.loc[200:249, "yaw_rate"] = np.nan
    log = _csv(tmp, frame)
    return Case(_loud(log, tmp), "ok",
                ["warning: yaw_rate: 50 non-finite values in 1 run, samples 200..249 "
                 "(t = 2.000..2.490 s): filled by interpolation and flagged avail_yaw_rate = 0"],
                rows=len(b), same_times=b.t.to_numpy(), flagged=[(2.0, 2.49)],
                reasons={Reason.DROPOUT, Reason.OUTLIER})


def inf_run_in_ax(tmp: Path, b: pd.DataFrame) -> Case:
    frame = b.copy()
    frame.loc[300:310, "ax"] = np.inf
    frame.loc[311:320, "ax"] = -np.inf
    log = _csv(tmp, frame)
    return Case(_loud(log, tmp), "ok",
                ["warning: ax: 21 non-finite values in 1 run, samples 300..320",
                 "flagged avail_ax = 0"],
                rows=len(b), same_times=b.t.to_numpy(), flagged=[(3.0, 3.2)],
                reasons={Reason.DROPOUT, Reason.OUTLIER})


def nan_run_in_steer(tmp: Path, b: pd.DataFrame) -> Case:
    frame = b.copy()
    frame.loc[250:279, "steer"] = np.nan
    log = _csv(tmp, frame)
    return Case(_loud(log, tmp), "ok",
                ["warning: steer: 30 non-finite values in 1 run, samples 250..279",
                 "flagged gap = 1"],
                rows=len(b), same_times=b.t.to_numpy(), flagged=[(2.5, 2.79)],
                invalid=[(2.5, 2.79)], reasons={Reason.GAP})


def nan_in_wheel_speeds(tmp: Path, b: pd.DataFrame) -> Case:
    frame = b.copy()
    frame.loc[100:129, ["omega_rl", "omega_rr"]] = np.nan
    log = _csv(tmp, frame)
    return Case(_loud(log, tmp), "ok", ["warning: omega_rl: 30 non-finite values",
                                        "flagged avail_vx = 0"],
                rows=len(b), same_times=b.t.to_numpy(), flagged=[(1.0, 1.29)],
                reasons={Reason.DROPOUT, Reason.OUTLIER})


def nan_in_time(tmp: Path, b: pd.DataFrame) -> Case:
    frame = b.copy()
    frame.loc[42, "t"] = np.nan
    log = _csv(tmp, frame)
    return Case(_est(log, tmp), "error",
                ["log.csv: channel 't' has 1 non-finite values (first at sample 42: nan)"])


def channel_all_nan(tmp: Path, b: pd.DataFrame) -> Case:
    frame = b.copy()
    frame["ay"] = np.nan
    log = _csv(tmp, frame)
    return Case(_est(log, tmp), "error", ["log.csv: channel 'ay' has no finite value"])


def duplicated_rows(tmp: Path, b: pd.DataFrame) -> Case:
    frame = pd.concat([b, b.iloc[[100, 101, 300]]]).sort_values("t", kind="stable")
    log = _csv(tmp, frame)
    return Case(_loud(log, tmp), "ok", ["warning: t: 3 duplicated rows (same time, same "
                                        "values) in 3 runs", "dropped"],
                rows=len(b), same_times=b.t.to_numpy())


def duplicated_time_other_values(tmp: Path, b: pd.DataFrame) -> Case:
    extra = b.iloc[[200]].copy()
    extra["ay"] += 0.5
    frame = pd.concat([b.iloc[:201], extra, b.iloc[201:]])
    log = _csv(tmp, frame)
    return Case(_est(log, tmp), "error",
                ["log.csv: channel 't': time repeats at sample 201 (2.0 s) with different "
                 "values of 'ay'"])


def time_goes_backwards(tmp: Path, b: pd.DataFrame) -> Case:
    frame = b.copy()
    frame.loc[300:, "t"] -= 1.5
    log = _csv(tmp, frame)
    return Case(_est(log, tmp), "error",
                ["log.csv: channel 't': time goes backwards at sample 300"])


def five_second_gap(tmp: Path, b: pd.DataFrame) -> Case:
    frame = b.copy()
    frame.loc[250:, "t"] += 5.0  # the logger stopped for 5 s
    log = _csv(tmp, frame)
    # one row per input row, at its own time; the rows after the hole while re-acquiring
    return Case(_loud(log, tmp), "ok",
                ["warning: t: irregular time base", "estimated on a 100 Hz grid (1001 samples) "
                 "and mapped back to the 501 time stamps; 500 grid samples bridge holes longer "
                 "than 0.1 s (the first t = 2.500..7.490 s)"],
                rows=501, same_times=frame.t.to_numpy(), flagged=[(7.5, 7.74)],
                invalid=[(7.5, 7.74)], reasons={Reason.GAP, Reason.SETTLING})


def irregular_sampling(tmp: Path, b: pd.DataFrame) -> Case:
    frame = b.copy()
    jitter = np.random.default_rng(0).uniform(-0.004, 0.004, len(frame))
    jitter[[0, -1]] = 0.0
    frame["t"] = frame["t"] + jitter
    log = _csv(tmp, frame)
    return Case(_loud(log, tmp), "ok",
                ["warning: t: irregular time base", "estimated on a 100 Hz grid (501 samples) "
                 "and mapped back to the 501 time stamps"],
                rows=501, same_times=frame.t.to_numpy())


def steer_in_degrees(tmp: Path, b: pd.DataFrame) -> Case:
    frame = b.copy()
    frame["steer"] = np.degrees(frame["steer"])
    return Case(_loud(_csv(tmp, frame), tmp), "ok",
                ["warning: steer: |steer| exceeds 1 rad for over 0.5 s"], rows=len(b))


def yaw_rate_wrong_sign(tmp: Path, b: pd.DataFrame) -> Case:
    frame = b.copy()
    frame["yaw_rate"] = -frame["yaw_rate"]
    return Case(_loud(_csv(tmp, frame), tmp), "ok",
                ["warning: yaw_rate: sign looks flipped relative to ay"], rows=len(b))


def accelerations_in_g(tmp: Path, b: pd.DataFrame) -> Case:
    frame = b.copy()
    frame[["ax", "ay"]] = frame[["ax", "ay"]] / 9.80665
    return Case(_loud(_csv(tmp, frame), tmp), "ok",
                ["warning: ay: ay ~ 0.10", "accelerations look like g"], rows=len(b))


def time_in_ms(tmp: Path, b: pd.DataFrame) -> Case:
    frame = b.copy()
    frame["t"] = frame["t"] * 1000.0
    return Case(_loud(_csv(tmp, frame), tmp), "error",
                ["warning: t: median sample interval is 10 s",
                 "log.csv: channel 't': median sample interval 10 s is too coarse",
                 "time in milliseconds?"])


def vehicle_typo(tmp: Path, b: pd.DataFrame) -> Case:
    car = _vehicle(tmp, "mass =", "mas =")
    return Case(_est(_csv(tmp, b), tmp, "--vehicle", str(car)), "error",
                ["car.toml: unknown key 'body.mas'"])


def vehicle_missing_key(tmp: Path, b: pd.DataFrame) -> Case:
    lines = [ln for ln in PUNTO.splitlines() if not ln.startswith("yaw_inertia")]
    (tmp / "car.toml").write_text("\n".join(lines))
    return Case(_est(_csv(tmp, b), tmp, "--vehicle", str(tmp / "car.toml")), "error",
                ["car.toml: missing key 'body.yaw_inertia'"])


def vehicle_negative_value(tmp: Path, b: pd.DataFrame) -> Case:
    car = _vehicle(tmp, "cg_height = 0.54", "cg_height = -0.54")
    return Case(_est(_csv(tmp, b), tmp, "--vehicle", str(car)), "error",
                ["car.toml: body.cg_height must be > 0"])


def vehicle_mass_15_kg(tmp: Path, b: pd.DataFrame) -> Case:
    car = _vehicle(tmp, "mass = 1500.0", "mass = 15.0")
    return Case(_est(_csv(tmp, b), tmp, "--vehicle", str(car)), "error",
                ["car.toml: body.mass = 15.0 kg is outside the plausible range"])


def vehicle_track_15_m(tmp: Path, b: pd.DataFrame) -> Case:
    car = _vehicle(tmp, "track_width = 1.5 ", "track_width = 15.0 ")
    return Case(_est(_csv(tmp, b), tmp, "--vehicle", str(car)), "error",
                ["car.toml: body.track_width = 15.0 m is outside the plausible range"])


def vehicle_not_toml(tmp: Path, b: pd.DataFrame) -> Case:
    (tmp / "car.toml").write_text("[body\nmass = 1000\n")
    return Case(_est(_csv(tmp, b), tmp, "--vehicle", str(tmp / "car.toml")), "error",
                ["car.toml: not valid TOML"])


def vehicle_string_value(tmp: Path, b: pd.DataFrame) -> Case:
    car = _vehicle(tmp, "mass = 1500.0", 'mass = "1150 kg"')
    return Case(_est(_csv(tmp, b), tmp, "--vehicle", str(car)), "error",
                ["car.toml: 'body.mass' must be a number, got '1150 kg'"])


def truncated_parquet(tmp: Path, b: pd.DataFrame) -> Case:
    whole = tmp / "whole.parquet"
    b.to_parquet(whole)
    data = whole.read_bytes()
    (tmp / "log.parquet").write_bytes(data[: len(data) // 2])
    return Case(_est(tmp / "log.parquet", tmp), "error",
                ["log.parquet: not a readable Parquet file"])


def csv_named_parquet(tmp: Path, b: pd.DataFrame) -> Case:
    b.to_csv(tmp / "log.parquet", index=False)
    return Case(_est(tmp / "log.parquet", tmp), "error",
                ["log.parquet: not a readable Parquet file"])


def parquet_named_csv(tmp: Path, b: pd.DataFrame) -> Case:
    b.to_parquet(tmp / "log.csv")
    return Case(_est(tmp / "log.csv", tmp), "error", ["log.csv: "])


def text_named_mf4(tmp: Path, b: pd.DataFrame) -> Case:
    b.to_csv(tmp / "log.mf4", index=False)
    _map(tmp)
    return Case(_est(tmp / "log.mf4", tmp, "--channels", str(tmp / "map.toml")), "error",
                ["log.mf4: not a readable MDF file"])


def text_named_bag(tmp: Path, b: pd.DataFrame) -> Case:
    b.to_csv(tmp / "log.bag", index=False)
    _map(tmp)
    return Case(_est(tmp / "log.bag", tmp, "--channels", str(tmp / "map.toml")), "error",
                ["log.bag: not a readable ROS 1 bag"])


def channel_map_not_found(tmp: Path, b: pd.DataFrame) -> Case:
    return Case(_est(_csv(tmp, b), tmp, "--channels", str(tmp / "nomap.toml")), "error",
                ["nomap.toml: channel map not found"])


def channel_map_points_at_nothing(tmp: Path, b: pd.DataFrame) -> Case:
    _map(tmp, yaw_source="YawRate")
    return Case(_est(_csv(tmp, b), tmp, "--channels", str(tmp / "map.toml")), "error",
                ["map.toml: [channels.yaw_rate] source 'YawRate': no column 'YawRate' in "
                 "log.csv (columns: t, steer"])


def log_not_found(tmp: Path, b: pd.DataFrame) -> Case:
    return Case(_est(tmp / "nope.csv", tmp), "error", ["nope.csv: file not found"])


def standstill_for_minutes(tmp: Path, b: pd.DataFrame) -> Case:
    n = 120 * 100 + 1
    rng = np.random.default_rng(1)
    frame = pd.DataFrame({"t": np.arange(n) / 100.0, "steer": 0.02,
                          **{c: rng.normal(0.0, 0.01, n) for c in ("yaw_rate", "ax", "ay")},
                          **{f"omega_{w}": 0.0 for w in ("fl", "fr", "rl", "rr")}})
    return Case(_loud(_csv(tmp, frame), tmp), "ok", [], rows=n, same_times=frame.t.to_numpy(),
                flagged=[(0.0, 120.0)], invalid=[(0.0, 120.0)], reasons={Reason.LOW_SPEED})


def reversing(tmp: Path, b: pd.DataFrame) -> Case:
    n = 501
    rng = np.random.default_rng(2)
    frame = pd.DataFrame({"t": np.arange(n) / 100.0, "steer": 0.05,
                          **{c: rng.normal(0.0, 0.02, n) for c in ("yaw_rate", "ax", "ay")},
                          **{f"omega_{w}": -5.0 / 0.3 for w in ("fl", "fr", "rl", "rr")}})
    return Case(_loud(_csv(tmp, frame), tmp), "ok", ["warning: speed: negative for 5.01 s: "
                                                     "reversing"],
                rows=n, flagged=[(0.0, 5.0)], invalid=[(0.0, 5.0)], reasons={Reason.LOW_SPEED})


def speed_80_m_s(tmp: Path, b: pd.DataFrame) -> Case:
    rec = sideslip.simulate("paper-sine", seed=4, duration=4.0, speed=80.0)
    frame = rec.select(SENSORS).to_pandas()
    return Case(_loud(_csv(tmp, frame), tmp), "ok",
                ["warning: speed: reaches 7", "beyond a plausible passenger-car speed"],
                rows=len(frame), same_times=frame.t.to_numpy())


def single_sample(tmp: Path, b: pd.DataFrame) -> Case:
    log = _csv(tmp, b.iloc[[150]])
    return Case(_loud(log, tmp), "ok", [], rows=1, same_times=b.t.to_numpy()[[150]],
                flagged=[(0.0, 5.0)], invalid=[(0.0, 5.0)], reasons={Reason.SETTLING})


def stuck_gyro_while_moving(tmp: Path, b: pd.DataFrame) -> Case:
    frame = b.copy()
    frame.loc[200:349, "yaw_rate"] = frame.loc[199, "yaw_rate"]
    return Case(_loud(_csv(tmp, frame), tmp), "ok",
                ["warning: yaw_rate: exactly constant", "stuck sensor? flagged "
                 "avail_yaw_rate = 0"],
                rows=len(b), same_times=b.t.to_numpy(), flagged=[(1.99, 3.49)],
                reasons={Reason.DROPOUT, Reason.OUTLIER})


def mapped_log_out_of_order(tmp: Path, b: pd.DataFrame) -> Case:
    """Through a channel map: shuffled rows, a repeated stamp and a NaN run are repaired by the
    resampler, and now said so."""
    frame = b.copy()
    frame.loc[300:319, "ay"] = np.nan
    frame = pd.concat([frame, frame.iloc[[50]].assign(ay=0.0)])
    frame = frame.sample(frac=1.0, random_state=0)
    _map(tmp)
    return Case(_loud(_csv(tmp, frame), tmp, "--channels", str(tmp / "map.toml")), "ok",
                ["warning: time stamps out of order (sorted before resampling): steer (",
                 "warning: repeated time stamps (the last sample of each kept): steer (1)",
                 "warning: NaN/inf samples dropped as holes", "ay (20)"],
                rows=len(b), same_times=b.t.to_numpy())


def _map(tmp: Path, yaw_source: str = "yaw_rate") -> None:
    text = "[input]\nrate = 100.0\n" + "".join(
        f'[channels.{c}]\nsource = "{yaw_source if c == "yaw_rate" else c}"\n' for c in SENSORS)
    (tmp / "map.toml").write_text(text)


CASES: list[Callable[[Path, pd.DataFrame], Case]] = [
    empty_file, header_only, missing_required_channel, unknown_column_only,
    time_and_unknown_columns, no_speed_channel, non_numeric_cell, nan_run_in_yaw_rate,
    inf_run_in_ax, nan_run_in_steer, nan_in_wheel_speeds, nan_in_time, channel_all_nan,
    duplicated_rows, duplicated_time_other_values, time_goes_backwards, five_second_gap,
    irregular_sampling, steer_in_degrees, yaw_rate_wrong_sign, accelerations_in_g, time_in_ms,
    vehicle_typo, vehicle_missing_key, vehicle_negative_value, vehicle_mass_15_kg,
    vehicle_track_15_m, vehicle_not_toml, vehicle_string_value, truncated_parquet,
    csv_named_parquet, parquet_named_csv, text_named_mf4, text_named_bag,
    channel_map_not_found, channel_map_points_at_nothing, log_not_found,
    standstill_for_minutes, reversing, speed_80_m_s, single_sample, stuck_gyro_while_moving,
    mapped_log_out_of_order,
]


def _in(t: np.ndarray, ranges: list[tuple[float, float]]) -> np.ndarray:
    mask = np.zeros(t.size, dtype=bool)
    for lo, hi in ranges:
        mask |= (t >= lo - 1e-9) & (t <= hi + 1e-9)
    return mask


def check(case: Case, code: int, stderr: str, tmp: Path) -> None:
    """The assertions every case gets (module docstring)."""
    assert "Traceback" not in stderr, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    for msg in case.messages:
        assert msg in stderr, f"{msg!r} not in {stderr!r}"
    out = tmp / "est.csv"
    if case.expect == "error":
        assert code == 2, stderr
        errors = [ln for ln in lines if ln.startswith("error: ")]
        assert len(errors) == 1, lines
        assert all(ln.startswith(("error: ", "warning: ", FIRST_RUN_NOTE)) for ln in lines), \
            lines
        assert not out.exists()
        return
    assert code == 0, stderr
    # the first CLI run of an install also says that it compiles (whichever test runs first)
    assert all(ln.startswith(("warning: ", "wrote ", FIRST_RUN_NOTE)) for ln in lines), lines
    frame = pd.read_csv(out)
    assert not frame.isna().any().any(), frame.columns[frame.isna().any()].tolist()
    t = frame["t"].to_numpy()
    if case.rows is not None:
        assert len(frame) == case.rows
    assert np.all(np.diff(t) > 0)
    if case.same_times is not None:
        np.testing.assert_allclose(t, case.same_times, atol=1e-6)
    flagged = _in(t, case.flagged)
    assert np.all(frame["reason"][flagged] != Reason.OK)
    if case.reasons is not None:
        assert set(np.unique(frame["reason"][flagged]).astype(int)) <= {int(r) for r in
                                                                       case.reasons}
    assert np.all(frame["valid"][_in(t, case.invalid)] == 0)


@pytest.mark.parametrize("make", CASES, ids=[c.__name__ for c in CASES])
def test_catalogue_case(make: Callable[[Path, pd.DataFrame], Case], base: pd.DataFrame,
                        tmp_path: Path) -> None:
    case = make(tmp_path, base)
    result = runner.invoke(app, case.args)
    assert result.exception is None or isinstance(result.exception, SystemExit), \
        repr(result.exception)
    check(case, result.exit_code, result.stderr, tmp_path)


@pytest.mark.parametrize("make", [empty_file, nan_run_in_yaw_rate, five_second_gap, time_in_ms],
                         ids=lambda c: c.__name__)
def test_catalogue_case_in_a_fresh_process(make: Callable[[Path, pd.DataFrame], Case],
                                           base: pd.DataFrame, tmp_path: Path) -> None:
    """The console entry point itself: exit status, one line, no traceback."""
    case = make(tmp_path, base)
    proc = subprocess.run([sys.executable, "-m", "sideslip.cli", *case.args],
                          capture_output=True, text=True, timeout=120)
    check(case, proc.returncode, proc.stderr, tmp_path)


def test_the_catalogue_has_at_least_25_cases() -> None:
    assert len(CASES) >= 25
    assert math.isfinite(len(CASES))
