"""Output helpers: atomic writes leave no partial files; JSON lines are plain and finite."""

from __future__ import annotations

import json

import numpy as np
import pytest

from needle_gym.io import atomic_write, format_table, json_line, new_run_dir, write_csv


def test_atomic_write_replaces_whole_file_and_leaves_no_temp(tmp_path):
    path = tmp_path / "out.txt"
    atomic_write(path, "first")
    atomic_write(path, "second")
    assert path.read_text() == "second"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_atomic_write_failure_keeps_old_file(tmp_path, monkeypatch):
    path = tmp_path / "out.txt"
    atomic_write(path, "old")

    def boom(*_args):
        raise OSError("disk full")

    monkeypatch.setattr("needle_gym.io.os.replace", boom)
    with pytest.raises(OSError):
        atomic_write(path, "new")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_json_line_converts_numpy_and_non_finite():
    line = json_line({"a": np.float32(1.5), "b": np.arange(3), "c": float("nan"), "d": {"e": 2}})
    assert json.loads(line) == {"a": 1.5, "b": [0, 1, 2], "c": None, "d": {"e": 2}}
    assert "\n" not in line


def test_run_dirs_are_unique(tmp_path):
    a, b = new_run_dir(tmp_path), new_run_dir(tmp_path)
    assert a != b and a.is_dir() and b.is_dir()


def test_write_csv_round_trip_and_empty_is_an_error(tmp_path):
    path = write_csv(tmp_path / "t.csv", [{"x": 1, "y": 2.5}, {"x": 3, "y": 4.0}])
    assert path.read_text().splitlines() == ["x,y", "1,2.5", "3,4.0"]
    with pytest.raises(ValueError, match="no rows"):
        write_csv(tmp_path / "e.csv", [])


def test_format_table_aligns_columns():
    lines = format_table(("name", "v"), [("a", 1.23456), ("long", 2)]).splitlines()
    # the second column starts at the same place on every line
    assert lines[0].index("v") == lines[2].index("1.235") == lines[3].index("2")


def test_written_files_get_the_usual_permissions_not_mkstemps_0600(tmp_path):
    import os

    mask = os.umask(0o022)
    try:
        path = atomic_write(tmp_path / "report.md", "x")
    finally:
        os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o644


def test_atomic_png_round_trip(tmp_path):
    import cv2

    from needle_gym.io import atomic_write_png

    img = (np.arange(12 * 16) % 256).astype(np.uint8).reshape(12, 16)
    path = atomic_write_png(tmp_path / "f.png", img)
    np.testing.assert_array_equal(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE), img)
