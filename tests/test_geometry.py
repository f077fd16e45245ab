"""Geometry: unit conversions, the rotated ROI and the 3D shaft against hand-computed values."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from needle_gym.config import GeometryConfig
from needle_gym.geometry import (
    ShaftGeometry,
    angle_of,
    axis_direction,
    insertion_roi,
    mm_to_px,
    px_to_mm,
    tissue_roi,
)


@pytest.mark.parametrize("angle", [15.0, 30.0, 45.0, 135.0, 172.0])
def test_axis_direction_round_trips_through_angle_of(angle):
    d = axis_direction(angle)
    assert np.linalg.norm(d) == pytest.approx(1.0)
    assert angle_of(d) == pytest.approx(angle)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_axis_direction_of_an_array_stacks_the_vectors(dtype):
    angles = np.array([15.0, 30.0, 90.0, 172.0], dtype)
    batch = axis_direction(angles)
    assert batch.shape == (4, 2) and batch.dtype == dtype
    for row, angle in zip(batch, angles, strict=True):
        np.testing.assert_allclose(row, axis_direction(angle), rtol=0, atol=4 * np.finfo(dtype).eps)
    assert axis_direction(angles.reshape(2, 2)).shape == (2, 2, 2)


def test_deeper_is_positive_y_for_both_sides():
    assert axis_direction(30.0)[1] > 0 and axis_direction(30.0)[0] > 0
    assert axis_direction(150.0)[1] > 0 and axis_direction(150.0)[0] < 0


def test_pixel_mm_round_trip():
    pts = np.array([[0.0, 0.0], [51.12, 38.32]])
    px = mm_to_px(pts, 0.08)
    np.testing.assert_allclose(px, [[0, 0], [639, 479]])
    np.testing.assert_allclose(px_to_mm(px, 0.08), pts)


def test_insertion_roi_reaches_past_target_and_contains_axis():
    geom = GeometryConfig()
    roi = insertion_roi(geom)
    along = np.linalg.norm(np.subtract(geom.target_mm, geom.entry_mm))
    assert roi.length_mm == pytest.approx(along + geom.roi_margin_mm, rel=1e-3)
    assert roi.contains(np.array([geom.target_mm]))[0]
    st = roi.to_local(np.array([geom.target_mm]))[0]
    assert abs(st[1]) < 0.01  # the default target lies on the axis
    np.testing.assert_allclose(roi.to_image(roi.to_local(roi.corners_mm())), roi.corners_mm())


def test_tissue_roi_is_twice_as_wide():
    geom = GeometryConfig()
    assert tissue_roi(geom).width_mm == pytest.approx(2 * insertion_roi(geom).width_mm)


def test_target_behind_entry_is_a_clear_error():
    geom = dataclasses.replace(GeometryConfig(), target_mm=(0.0, 0.0))
    with pytest.raises(ValueError, match="behind the entry"):
        insertion_roi(geom)


def test_shaft_in_plane_is_wholly_visible_with_the_tip_visible():
    shaft = ShaftGeometry(np.array([0.0, 0.0, 0.0]), np.array([10.0, 5.0, 0.0]), 0.7)
    assert shaft.segment_in_slice(0.5) == (0.0, 1.0)
    np.testing.assert_allclose(shaft.visible_tip_mm(0.5), shaft.tip_mm)


def test_tilted_shaft_crossing_point_and_visible_part():
    # z goes from +1 at the base to -1 at the tip: crosses the plane half way
    shaft = ShaftGeometry(np.array([0.0, 0.0, 1.0]), np.array([10.0, 0.0, -1.0]), 0.7)
    np.testing.assert_allclose(shaft.plane_crossing_mm(), [5.0, 0.0, 0.0])
    f0, f1 = shaft.segment_in_slice(0.5)
    assert (f0, f1) == pytest.approx((0.25, 0.75))
    np.testing.assert_allclose(shaft.visible_tip_mm(0.5), [7.5, 0.0, -0.5])


def test_offset_shaft_vanishes():
    shaft = ShaftGeometry(np.array([0.0, 0.0, 3.0]), np.array([10.0, 0.0, 3.0]), 0.7)
    assert shaft.plane_crossing_mm() is None
    assert shaft.segment_in_slice(0.5) is None
    assert shaft.visible_tip_mm(0.5) is None
