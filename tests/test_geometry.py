"""Geometry: unit conversions, the rotated ROI and the 3D shaft against hand-computed values."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from needle_gym.config import GeometryConfig
from needle_gym.geometry import (
    ArcPath,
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


# ----------------------------------------------------------------------------- bent needle


def _arc(sign: int = 1, r_mm: float = 100.0) -> ArcPath:
    return ArcPath(np.array([4.0, 4.0]), axis_direction(30.0), 1.0 / r_mm, sign)


def test_arc_path_known_answers():
    r, path = 100.0, _arc()
    u = axis_direction(30.0)
    n = np.array([-u[1], u[0]])
    for s in (0.0, 1.0, 17.5, 40.0):
        p = path.point(s)
        # the chord 2 R sin(s / 2R); the lateral drift R (1 - cos(s / R)) ~ s^2 / (2R)
        assert np.linalg.norm(p - path.entry_mm) == pytest.approx(2 * r * math.sin(s / (2 * r)),
                                                                  abs=1e-12)
        assert (p - path.entry_mm) @ n == pytest.approx(r * (1 - math.cos(s / r)), abs=1e-12)
        assert path.lateral_mm(s) == pytest.approx(r * (1 - math.cos(s / r)), abs=1e-12)
        t = path.tangent(s)
        assert float(np.linalg.norm(t)) == pytest.approx(1.0, abs=1e-12)
        assert angle_of(t) == pytest.approx(30.0 + math.degrees(s / r), abs=1e-9)
    np.testing.assert_allclose(_arc(-1).point(20.0) - path.entry_mm,
                               (path.point(20.0) - path.entry_mm) - 2 * path.lateral_mm(20.0) * n,
                               atol=1e-12)  # the other side: mirrored about the axis
    # behind the entry, outside the medium: the straight axis
    np.testing.assert_allclose(path.point(-3.0), path.entry_mm - 3.0 * u, atol=1e-12)
    np.testing.assert_allclose(path.tangent(-3.0), u, atol=1e-12)


def test_arc_path_arrays_and_the_straight_case():
    path = _arc()
    s = np.array([[0.0, 5.0], [10.0, 20.0]])
    pts = path.point(s)
    assert pts.shape == (2, 2, 2) and path.tangent(s).shape == (2, 2, 2)
    np.testing.assert_allclose(pts[1, 1], path.point(20.0), atol=0)
    straight = ArcPath(np.array([4.0, 4.0]), axis_direction(30.0))
    for v in (-2.0, 0.0, 13.3):  # entry + s * direction, bit for bit
        assert np.array_equal(straight.point(v), np.array([4.0, 4.0]) + v * axis_direction(30.0))
    assert np.array_equal(straight.lateral_mm(s), np.zeros_like(s))


def _polyline(z0: float = 0.0, z1: float = 0.0, pieces: int = 4) -> ShaftGeometry:
    path = _arc()
    s = np.linspace(0.0, 30.0, pieces + 1)
    xy = path.point(s)
    z = z0 + (z1 - z0) * s / 30.0
    v = np.column_stack([xy, z])
    return ShaftGeometry(v[0], v[-1], 0.7, v[1:-1])


@pytest.mark.parametrize("sign", [1, -1])
def test_arc_path_one_point_is_the_broadcast_form(sign):
    """A scalar arc length takes a float shortcut; the broadcast sums' numbers (to the last
    bit where libm's sine and numpy's agree, as on AVX2 machines; SIMD ones may differ)."""
    path = ArcPath(np.array([3.0, 4.0]), axis_direction(33.0), 1.0 / 150.0, sign)
    for x in np.random.default_rng(1).uniform(-5.0, 80.0, 200):
        s = np.asarray(float(x))
        along, lateral = path._along_lateral(s)
        point = (path.entry_mm + along[..., None] * path.direction
                 + lateral[..., None] * path.normal).reshape(2)  # fmt: skip
        a = path.curvature_per_mm * np.maximum(s, 0.0)
        tangent = np.cos(a)[..., None] * path.direction + np.sin(a)[..., None] * path.normal
        np.testing.assert_allclose(path.point(float(x)), point, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(path.tangent(float(x)), tangent.reshape(2), rtol=0, atol=1e-15)


def test_polyline_shaft_fractions_follow_its_length():
    shaft = _polyline()
    assert not shaft.is_straight and len(shaft.segments()) == 4
    np.testing.assert_allclose(shaft.vertex_fractions(), [0, 0.25, 0.5, 0.75, 1.0], atol=1e-12)
    np.testing.assert_allclose(shaft.point_at(0.5), shaft.vertices_mm()[2], atol=1e-12)
    np.testing.assert_allclose(shaft.point_at(1.0), shaft.tip_mm, atol=1e-12)
    chords = np.linalg.norm(np.diff(shaft.vertices_mm(), axis=0), axis=1)
    assert shaft.length_mm == pytest.approx(chords.sum())
    assert shaft.length_mm < 30.0 < shaft.length_mm + 1e-2  # the polyline hugs the arc
    assert ShaftGeometry(shaft.base_mm, shaft.tip_mm, 0.7, np.zeros((0, 3))).is_straight


def test_polyline_shaft_crosses_the_plane_on_the_path():
    shaft = _polyline(1.0, -1.0)  # crosses z = 0 at half the length
    cross = shaft.plane_crossing_mm()
    np.testing.assert_allclose(cross, [*_arc().point(15.0), 0.0], atol=1e-12)  # a vertex
    f0, f1 = shaft.segment_in_slice(0.5)
    assert (f0, f1) == pytest.approx((0.25, 0.75))
    np.testing.assert_allclose(shaft.visible_tip_mm(0.5)[:2], _arc().point(22.5), atol=1e-12)


def test_trusted_polyline_is_the_checked_shaft():
    shaft = _polyline(1.0, -1.0)
    fast = ShaftGeometry.trusted_polyline(shaft.base_mm, shaft.tip_mm, 0.7, shaft.bends_mm)
    assert fast == shaft and fast.length_mm == shaft.length_mm
    assert np.array_equal(fast.vertices_mm(), shaft.vertices_mm())
    assert np.array_equal(fast.vertex_fractions(), shaft.vertex_fractions())
    f = np.linspace(0.0, 1.0, 13)
    assert np.array_equal(fast.point_at(f), shaft.point_at(f))


@pytest.mark.parametrize("bent", [False, True])
def test_in_plane_point_at_is_point_at_without_z(bent):
    shaft = _polyline(1.0, -1.0) if bent else ShaftGeometry(
        np.array([1.0, 2.0, 0.5]), np.array([20.0, 14.0, -0.7]), 0.7)  # fmt: skip
    f = np.random.default_rng(0).uniform(0.0, 1.0, 50)
    assert np.array_equal(shaft.in_plane_point_at(f), shaft.point_at(f)[:, :2])
    assert np.array_equal(shaft.in_plane_point_at(0.3), shaft.point_at(0.3)[:2])


def test_straight_path_one_point_is_the_array_form_bit_for_bit():
    """A float arc length on a straight path takes a float shortcut; the same numbers."""
    path = ArcPath(np.array([3.0, 4.0]), axis_direction(33.0))
    for x in np.random.default_rng(2).uniform(-5.0, 80.0, 200):
        s = float(x)
        assert np.array_equal(path.point(s), path.entry_mm + s * path.direction)
        assert np.array_equal(path.point(s), path.point(np.array([s]))[0])
        assert np.array_equal(path.tangent(s), path.direction)
    assert path.point(1.0) is not path.point(1.0)  # fresh arrays: a caller may edit one


@pytest.mark.parametrize("bent", [False, True])
def test_in_plane_segment_is_in_plane_point_at(bent):
    shaft = _polyline(1.0, -1.0) if bent else ShaftGeometry(
        np.array([1.0, 2.0, 0.5]), np.array([20.0, 14.0, -0.7]), 0.7)  # fmt: skip
    for f0, f1 in [(0.0, 1.0), *np.random.default_rng(3).uniform(0.0, 1.0, (50, 2))]:
        expected = shaft.in_plane_point_at(np.array([f0, f1]))
        assert np.array_equal(shaft.in_plane_segment(float(f0), float(f1)), expected)
    v = shaft.vertices_mm()
    assert shaft.in_plane_box_mm() == (v[:, 0].min(), v[:, 1].min(), v[:, 0].max(), v[:, 1].max())


def test_polyline_elevation_must_be_linear():
    shaft = _polyline()
    bends = shaft.bends_mm.copy()
    bends[1, 2] = 0.5
    with pytest.raises(ValueError, match="linearly"):
        ShaftGeometry(shaft.base_mm, shaft.tip_mm, 0.7, bends)
    with pytest.raises(ValueError, match=r"\(k, 3\)"):
        ShaftGeometry(shaft.base_mm, shaft.tip_mm, 0.7, bends[:, :2])


def test_angle_of_on_floats_is_numpy_s_formula():
    rng = np.random.default_rng(8)
    for d in rng.normal(size=(2000, 2)) * 10.0 ** rng.uniform(-5.0, 3.0, (2000, 1)):
        expected = float(np.rad2deg(np.arctan2(d[1], d[0])) % 360.0)
        assert angle_of(d) == pytest.approx(expected, rel=0.0, abs=1e-12)
        assert 0.0 <= angle_of(d) < 360.0
    edges = {(1.0, 0.0): 0.0, (0.0, 1.0): 90.0, (-1.0, -0.0): 180.0, (0.0, -1.0): 270.0}
    for d, angle in edges.items():
        assert angle_of(np.array(d)) == angle
