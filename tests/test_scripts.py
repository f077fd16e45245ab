"""The programs people run: they write what they say, and end with one JSON line."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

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
