"""The target detector, its tracker, its evaluation and its command (known answers)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from needle_gym.commands.evaluate_target import main
from needle_gym.config import SimConfig, load_config
from needle_gym.localization import TargetDetector, TargetTracker
from needle_gym.paper.target_accuracy import evaluate_target

PX = 0.08


def speckle_disk(centre_px, radius_px, level, background, seed=0, shape=(480, 640)):
    """A log-Rayleigh-like speckle frame with a disk of another mean level (uint8)."""
    rng = np.random.default_rng(seed)
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    inside = np.hypot(xx - centre_px[0], yy - centre_px[1]) <= radius_px
    mean = np.where(inside, level, background).astype(float)
    noise = rng.normal(0.0, 20.0, (h // 2 + 1, w // 2 + 1)).repeat(2, 0).repeat(2, 1)[:h, :w]
    return np.clip(mean + noise * (mean > 0), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("centre_px, radius_mm", [((300.3, 220.7), 3.0), ((150.0, 330.5), 2.0),
                                                  ((420.6, 180.2), 4.0)])
def test_dark_disk_on_speckle_is_found_at_its_centre(centre_px, radius_mm):
    frame = speckle_disk(centre_px, radius_mm / PX, 60.0, 90.0)
    det = TargetDetector(pixel_mm=PX, polarity="dark").detect(frame, expected_radius_mm=radius_mm)
    assert det.detected, det.reason
    assert np.linalg.norm(det.centre_px - centre_px) < 2.5  # px (0.2 mm)
    np.testing.assert_allclose(det.centre_mm, det.centre_px * PX)
    assert abs(det.radius_mm - radius_mm) < 0.3 and 0 < det.confidence <= 1


def test_bright_bead_on_black_is_found_at_its_centre():
    centre = (333.4, 250.6)
    frame = speckle_disk(centre, 2.5 / PX, 120.0, 0.0)
    det = TargetDetector(pixel_mm=PX, polarity="bright").detect(frame, expected_radius_mm=2.5)
    assert det.detected, det.reason
    assert np.linalg.norm(det.centre_px - centre) < 1.5
    # a dark detector finds no dark disk there
    assert not TargetDetector(pixel_mm=PX).detect(frame, expected_radius_mm=2.5).detected


def test_prior_limits_the_search():
    frame = speckle_disk((320.0, 240.0), 3.0 / PX, 60.0, 90.0)
    det = TargetDetector(pixel_mm=PX)
    assert det.detect(frame, prior_mm=[320 * PX + 1.0, 240 * PX - 1.0]).detected
    far = det.detect(frame, prior_mm=[5.0, 5.0])
    assert not far.detected and far.reason


@pytest.mark.parametrize("frame", [np.zeros((0, 0), np.uint8), np.full((480, 640), 77, np.uint8),
                                   np.zeros((7, 5), np.uint8), np.zeros((3, 4, 5), np.uint8),
                                   np.full((481, 641), np.nan), "not a frame",
                                   speckle_disk((0, 0), 0, 90.0, 90.0, shape=(333, 517))])
def test_bad_or_empty_frames_give_not_detected_with_a_reason(frame):
    det = TargetDetector(pixel_mm=PX).detect(frame)
    assert not det.detected and det.reason and det.centre_mm is None


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="expected_radius_mm"):
        TargetDetector().detect(np.zeros((10, 10), np.uint8), expected_radius_mm=-1.0)
    with pytest.raises(ValueError, match="polarity"):
        TargetDetector(polarity="grey")


def test_for_config_picks_the_polarity_of_the_medium():
    assert TargetDetector.for_config(load_config(medium="water")).polarity == "bright"
    assert TargetDetector.for_config(load_config(medium="gelatin")).polarity == "dark"
    assert SimConfig().target_detector.search_radius_mm > 0


def test_tracker_keeps_the_estimate_on_misses_and_rejects_an_outlier():
    tr = TargetTracker(dt_s=0.05)
    assert tr.step(None).position_mm is None
    est = tr.step([10.0, 20.0])
    np.testing.assert_allclose(est.position_mm, [10.0, 20.0])
    for _ in range(3):
        est = tr.step(None)
        np.testing.assert_allclose(est.position_mm, [10.0, 20.0])
    assert est.frames_since_update == 3 and not est.updated
    out = tr.step([18.0, 20.0])
    assert out.gated and not out.updated
    np.testing.assert_allclose(out.position_mm, [10.0, 20.0])
    near = tr.step([10.2, 20.0])
    assert near.updated and 10.0 < near.position_mm[0] < 10.2


def test_tracker_restarts_after_repeated_outliers():
    tr = TargetTracker()
    tr.reset(initial_mm=[0.0, 0.0])
    for _ in range(tr.cfg.track_max_rejections_n):
        est = tr.step([9.0, 9.0])
    np.testing.assert_allclose(est.position_mm, [9.0, 9.0])


def test_renderer_bead_is_found_in_water():
    from needle_gym.imaging import UltrasoundRenderer

    cfg = load_config(medium="water")
    img, _ = UltrasoundRenderer(cfg, np.random.default_rng(0)).render()
    det = TargetDetector.for_config(cfg).detect(img, expected_radius_mm=3.0)
    assert det.detected, det.reason
    assert np.linalg.norm(det.centre_mm - np.array(cfg.geometry.target_mm)) < 0.5


def test_evaluation_is_seeded():
    a, b = evaluate_target(10, seed=3, progress=False), evaluate_target(10, seed=3, progress=False)
    a.pop("ms_per_frame"), b.pop("ms_per_frame")
    assert a == b
    assert set(a["by_medium"]) == {"water", "water_ethanol", "gelatin", "agar", "gelatin_agar"}


def test_command_runs_end_to_end(capsys):
    assert main(["--n", "5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["n_frames"] == 5 and "by_medium" in out and "by_medium_no_prior" in out


def test_the_needle_s_echo_is_no_target():
    centre = np.array([400.0, 260.0])
    frame = speckle_disk(centre, 2.5 / PX, 120.0, 0.0).astype(float)
    # a needle ending 5 mm short of the bead, its bright echo a blob as wide as the bead
    yy, xx = np.mgrid[0:480, 0:640]
    tip = centre - [5.0 / PX, 0.0]
    blob = np.hypot(xx - tip[0], yy - tip[1]) <= 2.5 / PX
    frame = np.clip(frame + 200.0 * blob, 0, 255).astype(np.uint8)
    det = TargetDetector(pixel_mm=PX, polarity="bright")
    prior = (centre + [0.5 / PX, 0.0]) * PX  # both within the 6 mm reach of the prior
    fooled = det.detect(frame, prior_mm=prior, expected_radius_mm=2.5)
    assert np.linalg.norm(fooled.centre_px - centre) > 20  # the brighter needle wins alone
    needle = (np.array([50.0, tip[1]]) * PX, tip * PX)
    found = det.detect(frame, prior_mm=prior, expected_radius_mm=2.5, needle_mm=needle)
    assert found.detected and np.linalg.norm(found.centre_px - centre) < 3.0  # 0.24 mm
    # once the needle reaches the tracked target, its echo hides it: not detected, and why
    inside = (np.array([50.0, centre[1]]) * PX, centre * PX)
    hidden = det.detect(frame, prior_mm=centre * PX, expected_radius_mm=2.5, needle_mm=inside)
    assert not hidden.detected and "needle covers" in hidden.reason


def test_the_needle_covers_a_target_within_its_radius_plus_the_exclusion():
    det = TargetDetector(pixel_mm=PX)
    clear = 2.5 + det.cfg.needle_exclusion_mm
    needle = (np.array([0.0, 10.0]), np.array([20.0, 10.0]))  # entry, tip (mm)
    assert det.covers(np.array([10.0, 10.0 + clear - 0.01]), 2.5, needle)  # beside the shaft
    assert not det.covers(np.array([10.0, 10.0 + clear + 0.01]), 2.5, needle)
    assert det.covers(np.array([20.0 + clear - 0.01, 10.0]), 2.5, needle)  # ahead of the tip
    assert not det.covers(np.array([20.0 + clear + 0.01, 10.0]), 2.5, needle)
    # the float rule is the detector's array distance (the one its search masks with)
    from needle_gym.localization.target import _distance_to_segment

    rng = np.random.default_rng(5)
    for prior in rng.uniform(-10.0, 30.0, (300, 2)):
        far = float(_distance_to_segment(prior[0], prior[1], *needle))
        if abs(far - clear) > 1e-9:
            assert det.covers(prior, 2.5, needle) == (far <= clear)
    point = (np.array([5.0, 5.0]), np.array([5.0, 5.0]))  # a needle of no length: its point
    assert det.covers(np.array([5.0, 5.0 + clear - 0.01]), 2.5, point)
