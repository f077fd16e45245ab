"""The Hough baseline on rendered frames with ground truth, and on frames without a needle."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from needle_gym.localization.hough import HoughLocalizer
from needle_gym.localization.plugins import LocalizerPrior
from needle_gym.paper.localizer_accuracy import make_case, render_case

# Measured on 120 in-plane gelatin frames (evaluate-localizer --localizers hough --n 1000):
# tip error median 0.27 mm, p95 0.41 mm, angle error mean 0.18 deg. The tolerances leave
# a margin of more than 2x.
TIP_TOLERANCE_MM = 1.0
ANGLE_TOLERANCE_DEG = 1.0
GELATIN_IN_PLANE = (10, 11, 12, 35, 36, 37)  # make_case(i, 0): gelatin, in plane


def angle_error(a: float, b: float) -> float:
    return abs((a - b + 90.0) % 180.0 - 90.0)


@pytest.mark.parametrize("i", GELATIN_IN_PLANE)
def test_hough_finds_the_tip_and_the_angle_on_a_rendered_gelatin_frame(i):
    case = make_case(i, 0)
    assert case["medium"] == "gelatin" and case["kind"] == "in_plane"
    img, truth, pixel_mm = render_case(case)
    res = HoughLocalizer().localize(img, pixel_mm, LocalizerPrior(case["angle_deg"]))
    assert res.detected, res.reason
    err_mm = np.linalg.norm(res.tip_px - truth.visible_tip_px) * pixel_mm
    assert err_mm < TIP_TOLERANCE_MM
    np.testing.assert_allclose(res.tip_mm, res.tip_px * pixel_mm)
    assert angle_error(res.angle_deg, case["angle_deg"]) < ANGLE_TOLERANCE_DEG
    assert 0.0 < res.confidence <= 1.0 and set(res.step_ms) == {"threshold", "hough", "tip"}


def test_without_a_prior_the_tip_is_the_deeper_end():
    case = make_case(10, 0)
    img, truth, pixel_mm = render_case(case)
    res = HoughLocalizer().localize(img, pixel_mm, None)
    assert res.detected
    assert np.linalg.norm(res.tip_px - truth.visible_tip_px) * pixel_mm < TIP_TOLERANCE_MM


def test_a_colour_frame_gives_the_grey_frame_s_answer():
    case = make_case(11, 0)
    img, _, pixel_mm = render_case(case)
    loc, prior = HoughLocalizer(), LocalizerPrior(case["angle_deg"])
    grey = loc.localize(img, pixel_mm, prior)
    colour = loc.localize(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), pixel_mm, prior)
    np.testing.assert_allclose(grey.tip_px, colour.tip_px)


def test_a_needle_free_gelatin_frame_is_not_detected_with_a_reason():
    case = make_case(14, 0)
    assert case["medium"] == "gelatin" and case["kind"] == "none"
    img, _, pixel_mm = render_case(case)
    res = HoughLocalizer().localize(img, pixel_mm, LocalizerPrior(case["angle_deg"]))
    assert not res.detected and res.tip_px is None and "Hough" in res.reason


def test_a_prior_angle_far_from_the_needle_finds_no_line():
    case = make_case(10, 0)
    img, _, pixel_mm = render_case(case)
    res = HoughLocalizer().localize(img, pixel_mm, LocalizerPrior(case["angle_deg"] + 60.0))
    assert not res.detected and "within 10 deg" in res.reason


@pytest.mark.parametrize("frame", [np.zeros((480, 640), np.uint8), np.full((480, 640), 255,
                                   np.uint8), np.zeros((5, 7), np.uint8),
                                   np.full((60, 80), 300.0)])  # fmt: skip
def test_blank_tiny_and_float_frames_give_not_detected(frame):
    res = HoughLocalizer().localize(frame, 0.08, LocalizerPrior(30.0))
    assert not res.detected and res.reason


def test_bad_input_raises_a_clear_error():
    with pytest.raises(TypeError, match="numpy array"):
        HoughLocalizer().localize("not a frame", 0.08)
    with pytest.raises(ValueError, match="expected"):
        HoughLocalizer().localize(np.zeros((4, 4, 2), np.uint8), 0.08)
    with pytest.raises(ValueError, match="pixel_mm"):
        HoughLocalizer().localize(np.zeros((40, 40), np.uint8), 0.0)
    with pytest.raises(ValueError, match="median_ksize_px"):
        HoughLocalizer(median_ksize_px=4)
