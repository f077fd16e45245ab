"""The shaft's direction read by following its echo: on strips with a known line, and on
rendered frames against the renderer's truth."""

from __future__ import annotations

import numpy as np
import pytest

from needle_gym.localization import cnn
from needle_gym.localization.ridge import MIN_LENGTH_MM, follow_ridge
from needle_gym.paper.localizer_accuracy import make_case, render_case

MM_PER_PX = 0.1
H, W = 21, 200  # the strip refine_axis cuts: 2 mm across, 20 mm along


def strip_with(lines, noise=6.0, seed=0):
    """A strip whose ``lines`` are (slope, row at the last column, brightness, first column)."""
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    img = np.full((H, W), 40.0)
    for slope, row, level, first in lines:
        centre = row + slope * (xx - (W - 1))
        img += level * np.exp(-0.5 * ((yy - centre) / 0.8) ** 2) * (xx >= first)
    return img + np.random.default_rng(seed).normal(0.0, noise, (H, W))


@pytest.mark.parametrize("slope", [-0.08, -0.02, 0.0, 0.03, 0.07])
def test_the_followed_line_has_the_strips_slope(slope):
    ridge = follow_ridge(strip_with([(slope, 10.0, 150.0, 0)]), (MM_PER_PX, MM_PER_PX))
    assert ridge.slope == pytest.approx(slope, abs=0.002)
    assert ridge.length_mm > 7.0  # the steepest lines leave the strip after 8.7 mm


def test_a_brighter_parallel_echo_off_the_shaft_does_not_pull_the_line():
    # a reverberation 0.4 mm below the shaft, brighter and starting 3 mm behind the tip: a
    # fit over the band would tilt toward it, the walk keeps to the line through the tip
    shaft, echo = (0.03, 10.0, 120.0, 0), (0.03, 14.0, 200.0, 0)
    strip = strip_with([shaft, echo])
    strip[:, W - 30:] = strip_with([shaft])[:, W - 30:]
    assert follow_ridge(strip, (MM_PER_PX, MM_PER_PX)).slope == pytest.approx(0.03, abs=0.003)


def test_a_strip_without_a_line_gives_no_correction():
    ridge = follow_ridge(strip_with([]), (MM_PER_PX, MM_PER_PX))
    assert ridge.slope == 0.0 and ridge.length_mm < MIN_LENGTH_MM
    assert ridge.correction_deg == 0.0


@pytest.mark.parametrize("i", [0, 1, 6, 10, 12, 16, 21])  # water, water_ethanol, gelatin, agar...
@pytest.mark.parametrize("off_deg", [-3.0, 2.0])
def test_refine_axis_recovers_a_rendered_shafts_direction(i, off_deg):
    case = make_case(i, 0)
    assert case["kind"] == "in_plane"
    img, truth, pixel_mm = render_case(case)
    ends = truth.visible_segment_mm[:, :2]
    near = np.argmin(np.linalg.norm(ends / pixel_mm - truth.visible_tip_px, axis=1))
    d = ends[near] - ends[1 - near]  # toward the tip
    true_deg = float(np.degrees(np.arctan2(d[1], d[0])))
    grey = cnn.grey_frame(img)
    got, _ = cnn.refine_axis(grey, truth.visible_tip_px, true_deg + off_deg, pixel_mm, 20.0)
    assert abs((got - true_deg + 180.0) % 360.0 - 180.0) < 0.3
