"""Which logs a batch takes, where their results go, and when a result counts as done
(sideslip.scale.logs and .manifest): no Dask needed."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import pytest

import sideslip
from sideslip.scale.logs import find_logs, result_path
from sideslip.scale.manifest import (
    Recipe,
    done_row,
    forget,
    log_stamp,
    manifest_path,
    write_manifest,
)


def _touch(path: Path, text: str = "x") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    root = tmp_path / "logs"
    for rel in ("a/drive.mcap", "a/drive.csv", "a/drive.csv.json", "a/notes.txt",
                "b/deep/run.parquet", "bag2/metadata.yaml", "bag2/bag2_0.mcap",
                "out/old.parquet"):
        _touch(root / rel)
    return root


def test_a_recursive_pattern_keeps_logs_and_rosbag2_folders(tree: Path) -> None:
    logs, root = find_logs([str(tree / "**" / "*")], exclude=tree / "out")
    names = [p.relative_to(tree).as_posix() for p in logs]
    # no sidecar, no text file, no file inside the rosbag2 folder, nothing from the output
    assert names == ["a/drive.csv", "a/drive.mcap", "b/deep/run.parquet", "bag2"]
    assert root == tree.absolute()
    assert all(p.is_absolute() for p in logs)


def test_a_plain_path_is_kept_as_it_is(tree: Path) -> None:
    """An unsupported or missing plain path is not dropped: its error goes in the summary."""
    logs, root = find_logs([tree / "a" / "notes.txt", tree / "missing.csv"])
    assert [p.relative_to(tree).as_posix() for p in logs] == ["a/notes.txt", "missing.csv"]
    assert root == tree.absolute()


def test_overlapping_patterns_give_each_log_once(tree: Path) -> None:
    logs, root = find_logs([str(tree / "a" / "*.mcap"), str(tree / "**" / "*.mcap"),
                            tree / "a" / "drive.mcap"])
    # *.mcap asks for files: the one in the rosbag2 folder is taken (its folder is not matched)
    assert [p.relative_to(tree).as_posix() for p in logs] == ["a/drive.mcap", "bag2/bag2_0.mcap"]
    assert root == tree.absolute()


def test_no_log_found_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(sideslip.SideslipError, match="no log found") as err:
        find_logs([str(tmp_path / "*.mcap")])
    assert "\n" not in str(err.value)
    with pytest.raises(sideslip.SideslipError, match="no logs given"):
        find_logs([])


def test_results_mirror_the_folders_and_never_collide(tree: Path, tmp_path: Path) -> None:
    logs, root = find_logs([str(tree / "**" / "*")], exclude=tree / "out")
    out = tmp_path / "results"
    results = [result_path(log, root, out, ".parquet") for log in logs]
    assert [r.relative_to(out).as_posix() for r in results] == [
        "a/drive.csv.parquet", "a/drive.mcap.parquet", "b/deep/run.parquet.parquet",
        "bag2.parquet"]
    with pytest.raises(sideslip.SideslipError, match=r"'\.xlsx'"):
        result_path(logs[0], root, out, ".xlsx")


def _recipe(tmp_path: Path, **change: str) -> Recipe:
    cmap = _touch(tmp_path / "map.toml", "[input]\nrate = 100.0\n")
    recipe = Recipe.of(sideslip.load_vehicle("punto"), cmap, "ekf", ".parquet")
    return dataclasses.replace(recipe, **change)


def test_a_result_is_done_only_with_its_log_stamp_and_recipe(tmp_path: Path) -> None:
    log = _touch(tmp_path / "run.csv", "t\n0\n")
    result = _touch(tmp_path / "out" / "run.csv.parquet")
    recipe = _recipe(tmp_path)
    row = {"log": str(log), "samples": 1, "beta_abs_max_deg": float("nan")}
    assert done_row(result, log, recipe) is None  # no manifest yet
    write_manifest(result, log, log_stamp(log), recipe, row)
    stored = done_row(result, log, recipe)
    assert stored is not None and stored["samples"] == 1
    # another method, offsets mode, vehicle, map or format: not done
    assert recipe.offsets == "online"  # the default, sideslip.methods.DEFAULT_OFFSETS
    for change in ({"method": "robust"}, {"offsets": "off"}, {"vehicle_sha256": "0" * 64},
                   {"channels_sha256": "1" * 64}, {"suffix": ".csv"}):
        assert done_row(result, log, _recipe(tmp_path, **change)) is None, change
    # the log rewritten since (a newer modification time): not done
    stat = log.stat()
    os.utime(log, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000_000))
    assert done_row(result, log, recipe) is None
    write_manifest(result, log, log_stamp(log), recipe, row)
    assert done_row(result, log, recipe) is not None
    # the result file removed, or the manifest forgotten: not done
    result.unlink()
    assert done_row(result, log, recipe) is None
    _touch(result)
    forget(result)
    assert not manifest_path(result).exists() and done_row(result, log, recipe) is None


def test_the_recipe_hashes_the_vehicle_and_the_map_by_content(tmp_path: Path) -> None:
    punto = sideslip.load_vehicle("punto")
    cmap = _touch(tmp_path / "map.toml", "[input]\nrate = 100.0\n")
    first = Recipe.of(punto, cmap, "ekf", ".parquet")
    heavier = dataclasses.replace(punto, body=dataclasses.replace(punto.body,
                                                                  mass=punto.body.mass + 1.0))
    assert Recipe.of(heavier, cmap, "ekf", ".parquet").vehicle_sha256 != first.vehicle_sha256
    cmap.write_text("[input]\nrate = 50.0\n")
    assert Recipe.of(punto, cmap, "ekf", ".parquet").channels_sha256 != first.channels_sha256
    cmap.write_text("[input]\nrate = 100.0\n")  # the same bytes again, touched: the same
    assert Recipe.of(punto, cmap, "ekf", ".parquet") == first


def test_a_log_folder_is_stamped_by_all_its_files(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    _touch(bag / "metadata.yaml", "a")
    _touch(bag / "bag_0.mcap", "bcd")
    assert log_stamp(bag)["size"] == 4
    before = log_stamp(bag)
    _touch(bag / "bag_1.mcap", "e")
    assert log_stamp(bag) != before
    assert log_stamp(tmp_path / "missing") == {"size": 0, "mtime_ns": 0}
