"""CLI conventions: --version, python -m sideslip, completion, a --method choice, one-line usage
errors, `vehicles`, simulate --duration/--speed, demo --method/--vehicle, `-` for stdin/stdout,
--json wherever results are printed, and a --help that starts without the heavy libraries."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import sideslip
from cli_runner import cli_runner
from sideslip.cli import app, main

runner = cli_runner()

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _main(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run the script's entry point in-process: (exit status, stdout, stderr)."""
    with pytest.raises(SystemExit) as stop:
        main(args)
    out, err = capsys.readouterr()
    return int(stop.value.code or 0), out, err


def test_version_is_the_installed_one(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _main(["--version"], capsys)
    assert code == 0 and out == f"sideslip {version('sideslip')}\n"
    assert sideslip.__version__ == version("sideslip")


def test_python_dash_m_sideslip() -> None:
    proc = subprocess.run([sys.executable, "-m", "sideslip", "--version"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == f"sideslip {version('sideslip')}"
    proc = subprocess.run([sys.executable, "-m", "sideslip", "estimate", "missing.csv"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stderr == "error: missing.csv: file not found\n"


def test_shell_completion_script(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _main(["--show-completion", "bash"], capsys)
    assert code == 0 and "_sideslip_completion" in out and "complete " in out, (out, _)


@pytest.mark.parametrize("command", [[], ["estimate"], ["info"], ["simulate"], ["vehicles"]])
def test_help_starts_without_the_heavy_libraries(command: list[str]) -> None:
    code = ("import sys\n"
            "from sideslip.cli import main\n"
            f"try:\n    main({[*command, '--help']!r})\n"
            "except SystemExit as e:\n    assert not e.code, e.code\n"
            "heavy = ('numpy', 'pandas', 'scipy', 'pyarrow', 'matplotlib', 'numba', 'rosbags',"
            " 'asammdf', 'sideslip.api', 'sideslip.io')\n"
            "print(sorted(m for m in heavy if m in sys.modules), file=sys.stderr)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip() == "[]"
    assert "Usage" in proc.stdout


def test_method_is_a_choice_listed_in_help() -> None:
    result = runner.invoke(app, ["estimate", "--help"])
    assert result.exit_code == 0
    assert "|".join(sideslip.METHODS) in " ".join(result.output.split())


def test_offsets_is_one_option_on_every_command_that_estimates() -> None:
    # one definition (cli._OFFSETS_OPTION): the same flag, default, help and choices
    import typer.main

    commands = typer.main.get_command(app).commands  # type: ignore[attr-defined]
    seen = []
    for name in ("estimate", "report", "batch", "live"):
        option = next(p for p in commands[name].params if p.name == "offsets")
        seen.append((option.opts, option.default, option.help))
        shown = " ".join(runner.invoke(app, [name, "--help"]).output.split())
        assert re.search(r"--offsets \S*online\|off", shown), name
    assert seen[0][:2] == (["--offsets"], "online") and "docs/offsets.md" in seen[0][2]
    assert all(s == seen[0] for s in seen), seen


@pytest.mark.parametrize(("args", "message"), [
    (["estimate"], "error: Missing argument"),
    (["estimate", "x.csv", "--metod", "ekf"], "error: No such option: --metod"),
    (["simulate", "--rate", "fast"], "error: Invalid value for '--rate'"),
    (["nonsense"], "error: No such command"),
])
def test_usage_errors_are_one_line(args: list[str], message: str,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _main(args, capsys)
    assert code == 2 and out == ""
    assert err.startswith(message) and err.count("\n") == 1, err
    assert "--help" in err


def test_no_arguments_shows_the_help(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _main([], capsys)
    assert code in (0, 2) and "Usage" in out + err and "estimate" in out + err


def test_vehicles_lists_every_preset_with_its_own_name() -> None:
    presets = Path(sideslip.__file__).parent / "params" / "presets"
    files = {p.stem: tomllib.loads(p.read_text()) for p in sorted(presets.glob("*.toml"))}
    result = runner.invoke(app, ["vehicles"])
    assert result.exit_code == 0
    lines = result.output.splitlines()
    assert len(lines) == len(files) == len(sideslip.available_presets())
    for line, (stem, data) in zip(lines, files.items(), strict=True):
        assert line.split()[0] == stem and data["name"] in line
        assert f"{data['body']['mass']:.0f} kg" in line
        wheelbase = data["body"]["cg_to_front_axle"] + data["body"]["cg_to_rear_axle"]
        assert f"wheelbase {wheelbase:.2f} m" in line
    listed = json.loads(runner.invoke(app, ["vehicles", "--json"]).output)
    assert [v["preset"] for v in listed] == list(files)
    assert [v["body"]["mass"] for v in listed] == [d["body"]["mass"] for d in files.values()]


def test_maneuvers_json() -> None:
    listed = json.loads(runner.invoke(app, ["maneuvers", "--json"]).output)
    names = [m["name"] for m in listed]
    assert names[0] == "paper-sine" and set(names) >= {"step", "lane-change", "circle"}
    sine = listed[0]
    assert sine["parameters"]["speed"] == 15.0 and sine["parameters"]["amplitude_deg"] == 5.0


def test_simulate_takes_duration_and_speed(tmp_path: Path) -> None:
    out = tmp_path / "run.csv"
    result = runner.invoke(app, ["simulate", "--maneuver", "step", "--duration", "4",
                                 "--speed", "12", "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)  # stdout: a first run notes on stderr that it compiles
    assert summary["samples"] == 401 and summary["maneuver_params"]["speed"] == 12.0
    frame = pd.read_csv(out)
    assert len(frame) == 401 and frame["t"].iloc[-1] == pytest.approx(4.0)
    # the speed controller holds the target: the truth runs at 12 m/s, not the default 22.2
    assert abs(frame["true_vx"].iloc[-1] - 12.0) < 0.3


@pytest.mark.parametrize(("args", "message"), [
    (["--duration", "-1"], "error: duration must be > 0 s, got -1.0"),
    (["--maneuver", "circle", "--speed", "10"], "error: maneuver 'circle': unknown parameter "
                                                "'speed'"),
    (["--speed", "-3"], "error: maneuver 'paper-sine': parameter 'speed' must be > 0"),
])
def test_simulate_bad_values_are_one_line(args: list[str], message: str, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _main(["simulate", *args, "--out", str(tmp_path / "r.csv")], capsys)
    assert code == 2 and err.startswith(message) and err.count("\n") == 1, err
    assert not (tmp_path / "r.csv").exists()


def test_demo_takes_method_and_vehicle(tmp_path: Path) -> None:
    result = runner.invoke(app, ["demo", "--method", "ukf", "--vehicle", "suv", "--json",
                                 "--out", str(tmp_path / "d")])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)  # stdout: a first run notes on stderr that it compiles
    assert summary["info"]["method"] == "ukf"
    assert summary["info"]["vehicle"] == sideslip.load_vehicle("suv").name
    assert all(Path(f).is_file() for f in summary["files"]) and len(summary["files"]) >= 9
    run = pd.read_csv(tmp_path / "d" / "run.csv")
    assert len(run) == 1101  # the paper-sine, 11 s at 100 Hz


def test_demo_defaults_are_the_papers_test() -> None:
    import inspect

    from sideslip import cli

    params = inspect.signature(cli.demo).parameters
    assert params["method"].default.default == "ekf"
    assert params["vehicle"].default.default == "punto"
    assert params["out"].default.default == Path("sideslip-demo")


@pytest.fixture(scope="module")
def run_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("stdio") / "run.csv"
    result = runner.invoke(app, ["simulate", "--duration", "3", "--out", str(path), "--quiet"])
    assert result.exit_code == 0
    return path


def test_estimate_reads_stdin_and_writes_stdout(run_csv: Path, tmp_path: Path) -> None:
    """`-` in and out gives, byte for byte, the file the paths give."""
    assert runner.invoke(app, ["estimate", str(run_csv), "--method", "ekf", "--quiet",
                               "--out", str(tmp_path / "e.csv")]).exit_code == 0
    piped = runner.invoke(app, ["estimate", "-", "--method", "ekf", "--quiet", "--out", "-"],
                          input=run_csv.read_bytes())
    assert piped.exit_code == 0, piped.output
    assert piped.stdout_bytes == (tmp_path / "e.csv").read_bytes()
    # nothing else left behind: the CSV and its metadata sidecar
    assert sorted(tmp_path.iterdir()) == [tmp_path / "e.csv", tmp_path / "e.csv.json"]


def test_stdin_parquet_and_stdout_summary_on_stderr(run_csv: Path, tmp_path: Path) -> None:
    pq = tmp_path / "run.parquet"
    pd.read_csv(run_csv).to_parquet(pq)
    piped = runner.invoke(app, ["estimate", "-", "--method", "ekf", "--out", "-"],
                          input=pq.read_bytes())
    assert piped.exit_code == 0, piped.output
    frame = pd.read_csv(io.BytesIO(piped.stdout_bytes))
    assert len(frame) == 301 and np.isfinite(frame["beta"]).all()
    assert "wrote <stdout>: 301 rows" in piped.stderr


def test_simulate_writes_stdout(run_csv: Path) -> None:
    piped = runner.invoke(app, ["simulate", "--duration", "3", "--out", "-", "--quiet"])
    assert piped.exit_code == 0 and piped.stdout_bytes == run_csv.read_bytes()


@pytest.mark.parametrize(("data", "message"), [
    (b"", "error: <stdin>: file is empty"),
    (b"t,steer\n", "error: <stdin>: header only, no samples"),
])
def test_stdin_errors_name_stdin(data: bytes, message: str) -> None:
    result = runner.invoke(app, ["estimate", "-", "--out", "-"], input=data)
    assert result.exit_code == 2 and result.stderr.startswith(message), result.stderr
    assert result.stdout == ""


def test_json_and_stdout_output_exclude_each_other(run_csv: Path) -> None:
    result = runner.invoke(app, ["estimate", str(run_csv), "--out", "-", "--json"])
    assert result.exit_code == 2 and "--json and --out - both print to stdout" in result.stderr


def test_estimate_json_summary(run_csv: Path, tmp_path: Path) -> None:
    out = tmp_path / "e.parquet"
    result = runner.invoke(app, ["estimate", str(run_csv), "--method", "ekf", "--json",
                                 "--out", str(out)])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    frame = pd.read_parquet(out)
    assert summary["rows"] == len(frame) == 301
    assert summary["valid"] == int(frame["valid"].sum())
    assert summary["method"] == "ekf" and summary["vehicle"] == sideslip.load_vehicle("punto").name
    assert summary["warnings"] == []
