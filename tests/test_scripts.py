"""The programs people run: they write what they say, and end with one JSON line."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def run_script(name: str, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "scripts" / name), *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
        check=check,
    )


def last_json(proc: subprocess.CompletedProcess) -> dict:
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_simulate_insertion_writes_plots_and_trajectory(tmp_path):
    proc = run_script("simulate_insertion.py", "--out", str(tmp_path), "--speed", "8", "--json")
    summary = last_json(proc)
    run_dir = Path(summary["run_dir"])
    for name in ("mesh_snapshots.png", "forces.png", "trajectory.csv"):
        assert (run_dir / name).stat().st_size > 0
        assert f"wrote {run_dir / name}" in proc.stdout
    rows = list(csv.DictReader((run_dir / "trajectory.csv").open()))
    assert len(rows) == summary["steps"]
    depths = [float(r["depth_mm"]) for r in rows]
    # to the target (25 mm along the default axis) and back out
    assert max(depths) > 24.0 and depths[-1] < 1.0
    assert {r["phase"] for r in rows} == {"insert", "retract"}
    assert not list(run_dir.glob(".*tmp*"))  # no temp files left behind


def test_simulate_insertion_rejects_a_bad_speed(tmp_path):
    proc = run_script("simulate_insertion.py", "--out", str(tmp_path), "--speed", "-3", check=False)
    assert proc.returncode == 2
    assert "--speed" in proc.stderr
    assert not any(tmp_path.iterdir())


def test_tracking_study_tunes_and_writes_its_outputs(tmp_path):
    summary = last_json(run_script("tracking_study.py", "--runs", "1", "--out", str(tmp_path),
                                   "--json"))  # fmt: skip
    run_dir = Path(summary["run_dir"])
    for name in ("tracking_grid.png", "tracker_tuned.yaml", "study.json"):
        assert (run_dir / name).stat().st_size > 0
    grid = summary["grid_rmse_mm"]
    assert summary["best_rmse_mm"] == min(min(row) for row in grid)
    assert summary["frames"] > 50 and summary["runs"] == 1


def test_benchmark_writes_its_report_and_one_json_line(tmp_path):
    proc = run_script("benchmark.py", "--episodes", "1", "--media", "water", "--out",
                      str(tmp_path), "--json")
    result = last_json(proc)
    assert set(result["by_medium"]) == {"water"}
    assert 0.0 <= result["overall"]["success_rate"] <= 1.0
    run = Path(result["run_dir"])
    for name in ("report.md", "tip_error_vs_time.png", "force_vs_depth.png", "episode.gif"):
        assert (run / name).stat().st_size > 0, name
    assert "water" in (run / "report.md").read_text()


def test_benchmark_speed_reports_single_and_both_vector_rates():
    result = last_json(run_script("benchmark.py", "--speed", "--speed-steps", "6",
                                  "--speed-rounds", "2", "--json"))
    assert len(result["rounds"]) == 2
    for key in ("steps_per_s", "steps_per_s_vec2", "steps_per_s_vec2_plain", "reset_ms"):
        assert result[key] > 0.0, key
    single, hot = (np.array(result["rounds"])[:, i] for i in (0, 1))
    assert result["vec2_ratio"] == pytest.approx(np.median(hot / single), rel=0.01)
    assert set(result["stage_ms"]) == {"physics", "render", "localize", "track"}
