"""Localizing your own frames: files, folders, ground truth, a video through the pipeline."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from needle_gym.config import load_config
from needle_gym.imaging import UltrasoundRenderer
from needle_gym.localization import Localizer
from needle_gym.paper.localizer_accuracy import make_case, render_case
from needle_gym.physics import InsertionSim
from needle_gym.pipeline.frames import (
    InputError,
    collect_images,
    localize_files,
    localize_video,
    read_ground_truth,
    read_image,
    score,
)


def rendered_video(path: Path, n_frames: int = 16) -> None:
    """A short MJPG video of an insertion, from the renderer (no real data in tests)."""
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


def write_frames(folder: Path, n: int = 3) -> dict[str, tuple[np.ndarray, float]]:
    """In-plane rendered frames as PNGs and a ground-truth CSV; returns tip and angle by name."""
    folder.mkdir()
    truth = {}
    cases = [c for c in (make_case(i, seed=0) for i in range(10)) if c["kind"] == "in_plane"]
    for case in cases[:n]:
        img, t, _ = render_case(case)
        name = f"frame{case['i']:02d}.png"
        cv2.imwrite(str(folder / name), img)
        truth[name] = (t.visible_tip_px, case["angle_deg"])
    (folder / "notes.txt").write_text("not an image")
    lines = ["image,tip_x_px,tip_y_px"] + [f"{k},{v[0][0]},{v[0][1]}" for k, v in truth.items()]
    (folder.parent / "truth.csv").write_text("\n".join(lines) + "\n")
    return truth


def test_collect_images_takes_files_and_the_images_of_folders(tmp_path):
    write_frames(tmp_path / "f")
    extra = tmp_path / "b.jpg"
    extra.write_bytes(b"")
    files = collect_images([tmp_path / "f", extra])
    assert [f.name for f in files] == ["frame00.png", "frame01.png", "frame02.png", "b.jpg"]
    with pytest.raises(InputError, match="no such file"):
        collect_images([tmp_path / "missing"])


def test_read_image_returns_none_for_what_opencv_cannot_decode(tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png")
    assert read_image(bad) is None
    rgb = np.zeros((4, 5, 3), np.uint8)
    rgb[..., 0] = 255  # red in RGB
    cv2.imwrite(str(tmp_path / "red.png"), rgb[..., ::-1])
    np.testing.assert_array_equal(read_image(tmp_path / "red.png"), rgb)


def test_ground_truth_csv_is_read_and_checked(tmp_path):
    good = tmp_path / "gt.csv"
    good.write_text("image,tip_x_px,tip_y_px,comment\na.png,1.5,2,x\n")
    gt = read_ground_truth(good)
    assert list(gt) == ["a.png"]
    np.testing.assert_array_equal(gt["a.png"], [1.5, 2.0])
    bad = tmp_path / "bad.csv"
    bad.write_text("image,x,y\na.png,1,2\n")
    with pytest.raises(InputError, match="tip_x_px"):
        read_ground_truth(bad)
    bad.write_text("image,tip_x_px,tip_y_px\na.png,one,2\n")
    with pytest.raises(InputError):
        read_ground_truth(bad)
    with pytest.raises(InputError, match="no such"):
        read_ground_truth(tmp_path / "missing.csv")


def test_score_of_known_rows():
    rows = [{"file": "a", "detected": True, "error_px": 1.0},
            {"file": "b", "detected": True, "error_px": 3.0},
            {"file": "c", "detected": True, "error_px": 11.0},
            {"file": "d", "detected": False},
            {"file": "not scored", "detected": True, "error_px": 100.0}]
    s = score(rows, {"a": 0, "b": 0, "c": 0, "d": 0})
    assert s == {"tip_error_px_median": 3.0, "tip_error_px_p90": 9.4,  # 3 + 0.8 * (11 - 3)
                 "detected": 3, "total": 4}
    assert score(rows[3:4], {"d": 0})["tip_error_px_median"] is None


def test_localize_files_scores_rendered_frames_against_their_truth(tmp_path):
    truth = write_frames(tmp_path / "f")
    (tmp_path / "f" / "broken.png").write_bytes(b"garbage")
    gt = read_ground_truth(tmp_path / "truth.csv")
    loc = Localizer(mode="fast", pixel_mm=load_config().geometry.pixel_mm)
    files = collect_images([tmp_path / "f"])
    out = {f.name: f for f in localize_files(files, loc, None, gt)}
    assert out["broken.png"].row["error"] == "unreadable file" and out["broken.png"].result is None
    for name, (tip, angle) in truth.items():
        row = out[name].row
        assert row["detected"], row
        assert row["error_px"] == pytest.approx(np.linalg.norm(np.array(row["tip_px"]) - tip),
                                                abs=0.02)
        assert row["error_px"] < 10.0  # 0.8 mm
        assert abs((row["angle_deg"] - angle + 90.0) % 180.0 - 90.0) < 3.0
    assert score([f.row for f in out.values()], gt)["total"] == len(truth)


def test_localize_video_runs_through_the_pipeline_in_order(tmp_path):
    video = tmp_path / "insertion.avi"
    rendered_video(video)
    loc = Localizer(mode="fast", pixel_mm=load_config().geometry.pixel_mm)
    rows, stats = localize_video(video, loc, reference_angle_deg=30.0, n_bins=3, progress=False)
    assert [r["file"] for r in rows] == [f"insertion.avi#{i:05d}" for i in range(16)]
    assert stats["fps"] > 0 and len(stats["bins"]) == 3 and stats["frames"] == 16
    detected = [r for r in rows if r["detected"]]
    assert len(detected) >= 14
    # the needle advances: the tip moves right and down over the video
    assert detected[-1]["tip_px"][0] > detected[0]["tip_px"][0]


def test_localize_video_rejects_what_is_not_a_video(tmp_path):
    loc = Localizer(mode="fast")
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"no video here")
    with pytest.raises(InputError):
        localize_video(junk, loc)
    with pytest.raises(ValueError, match="n_bins"):
        localize_video(junk, loc, n_bins=0)
