"""The programs people run: they write what they say, and end with one JSON line."""

from __future__ import annotations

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


def rendered_video(path: Path, n_frames: int = 16) -> None:
    """A short MJPG video of an insertion, from the renderer (no real data in tests)."""
    import cv2
    import numpy as np

    from needle_gym.config import load_config
    from needle_gym.imaging.renderer import UltrasoundRenderer
    from needle_gym.physics.needle import InsertionSim

    cfg = load_config()
    sim = InsertionSim(cfg, np.random.default_rng(0))
    renderer = UltrasoundRenderer(cfg, np.random.default_rng(0))
    embedding = sim.tissue.embed(renderer.scatterers_rest_mm)
    for _ in range(30):  # start with the needle well inside
        sim.step(10.0, "velocity")
    size = (cfg.geometry.image_width_px, cfg.geometry.image_height_px)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 20, size, True)
    for _ in range(n_frames):
        sim.step(5.0, "velocity")
        frame, _ = renderer.render(embedding.positions(sim.tissue.u_mm), sim.shaft())
        writer.write(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR))
    writer.release()


def test_localize_video_runs_through_the_pipeline_in_order(tmp_path):
    video = tmp_path / "insertion.avi"
    rendered_video(video)
    summary = last_json(run_script("localize.py", "--video", str(video), "--angle", "30",
                                   "--bins", "3", "--json"))  # fmt: skip
    names = [r["file"] for r in summary["results"]]
    assert names == [f"insertion.avi#{i:05d}" for i in range(16)]
    assert summary["video"]["fps"] > 0 and len(summary["video"]["bins"]) == 3
    detected = [r for r in summary["results"] if r["detected"]]
    assert len(detected) >= 14
    # the needle advances: the tip moves right and down over the video
    assert detected[-1]["tip_px"][0] > detected[0]["tip_px"][0]


def test_localize_missing_path_exits_2():
    proc = run_script("localize.py", "/no/such/folder", check=False)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1


def test_ultrasound_gallery_is_a_grid_of_the_five_media(tmp_path):
    import importlib.util

    import cv2

    spec = importlib.util.spec_from_file_location("vu", ROOT / "scripts" / "validate_ultrasound.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    path = tmp_path / "gallery.png"
    module.gallery(path, scale=0.25)
    img = cv2.imread(str(path))
    # five media as rows, three needle states as columns, each tile a quarter of 640 x 480
    assert img.shape[:2] == (5 * 120, 3 * 160)
    rows = img.reshape(5, 120, 3 * 160, 3).mean(axis=(1, 2, 3))
    assert rows[0] < rows[2]  # water is anechoic, gelatin is not
