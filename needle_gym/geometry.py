"""Frames, units and shapes shared by every stage.

Conventions: image millimetres with x to the right (columns) and y down (rows, depth); z is
the elevation, out of the image plane (z = 0 is the plane). Angles in degrees from +x toward +y.
Pixel ``(col, row)`` has its centre at ``(col * pixel_mm, row * pixel_mm)``: pixels appear only
at the image boundary, through :func:`mm_to_px` and :func:`px_to_mm`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from needle_gym.config import GeometryConfig


def axis_direction(angle_deg: float | np.ndarray) -> np.ndarray:
    """Unit vector of an insertion angle (degrees from +x toward +y).

    A scalar angle gives a (2,) vector; an array of angles, shape (...), gives (..., 2), in
    the angles' float dtype.
    """
    a = np.deg2rad(angle_deg)
    if np.ndim(a) == 0:
        return np.array([np.cos(a), np.sin(a)])
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def rigid_transform(
    points_mm: np.ndarray, rotation_deg: float, offset_mm: np.ndarray | tuple[float, float]
) -> np.ndarray:
    """Points (..., 2) rotated about the image origin by ``rotation_deg`` (from +x toward +y),
    then shifted by ``offset_mm``: how a calibration error maps a frame onto another."""
    c, s = axis_direction(rotation_deg)
    p = np.asarray(points_mm, dtype=float)
    rotated = np.stack([c * p[..., 0] - s * p[..., 1], s * p[..., 0] + c * p[..., 1]], axis=-1)
    return rotated + np.asarray(offset_mm, dtype=float)


def angle_of(direction: np.ndarray) -> float:
    """Angle in degrees, in [0, 360), of a 2D direction."""
    return float(np.rad2deg(np.arctan2(direction[1], direction[0])) % 360.0)


def mm_to_px(points_mm: np.ndarray, pixel_mm: float) -> np.ndarray:
    """Image millimetres to pixel coordinates (col, row), floating point."""
    return np.asarray(points_mm, dtype=float) / pixel_mm


def px_to_mm(points_px: np.ndarray, pixel_mm: float) -> np.ndarray:
    """Pixel coordinates (col, row) to image millimetres."""
    return np.asarray(points_px, dtype=float) * pixel_mm


@dataclass(frozen=True)
class RotatedRect:
    """A rectangle along a direction: ``origin`` is the middle of its near edge.

    Local coordinates: ``s`` along ``direction`` in [0, length_mm], ``t`` along the normal
    (direction rotated +90°) in [-width_mm/2, width_mm/2].
    """

    origin_mm: np.ndarray
    direction: np.ndarray
    length_mm: float
    width_mm: float

    @property
    def normal(self) -> np.ndarray:
        return np.array([-self.direction[1], self.direction[0]])

    def to_local(self, points_mm: np.ndarray) -> np.ndarray:
        """(N, 2) image mm -> (N, 2) local (s, t)."""
        d = np.asarray(points_mm, dtype=float) - self.origin_mm
        return np.stack([d @ self.direction, d @ self.normal], axis=-1)

    def to_image(self, local: np.ndarray) -> np.ndarray:
        """(N, 2) local (s, t) -> (N, 2) image mm."""
        local = np.asarray(local, dtype=float)
        return self.origin_mm + local[..., :1] * self.direction + local[..., 1:2] * self.normal

    def contains(self, points_mm: np.ndarray, tol_mm: float = 1e-9) -> np.ndarray:
        st = self.to_local(np.atleast_2d(points_mm))
        return (
            (st[:, 0] >= -tol_mm)
            & (st[:, 0] <= self.length_mm + tol_mm)
            & (np.abs(st[:, 1]) <= self.width_mm / 2 + tol_mm)
        )

    def corners_mm(self) -> np.ndarray:
        """(4, 2) corners: near-left, far-left, far-right, near-right."""
        h = self.width_mm / 2
        local = np.array([[0, -h], [self.length_mm, -h], [self.length_mm, h], [0, h]])
        return self.to_image(local)


def insertion_roi(geom: GeometryConfig, width_mm: float | None = None) -> RotatedRect:
    """The needle ROI: from the entry along the insertion axis to past the target.

    Its length is the target's distance along the axis plus ``roi_margin_mm``; its width is
    ``needle_roi_width_mm`` unless given (the tissue mesh uses twice that, as in the paper).
    """
    direction = axis_direction(geom.insertion_angle_deg)
    entry = np.asarray(geom.entry_mm, dtype=float)
    along = float((np.asarray(geom.target_mm) - entry) @ direction)
    if along <= 0:
        raise ValueError(
            f"geometry.target_mm={geom.target_mm} lies behind the entry {geom.entry_mm} "
            f"for insertion_angle_deg={geom.insertion_angle_deg}"
        )
    width = geom.needle_roi_width_mm if width_mm is None else width_mm
    return RotatedRect(entry, direction, along + geom.roi_margin_mm, width)


def tissue_roi(geom: GeometryConfig) -> RotatedRect:
    """The meshed tissue region: the insertion ROI at twice the needle ROI width (Fig. 3)."""
    return insertion_roi(geom, width_mm=2.0 * geom.needle_roi_width_mm)


@dataclass(frozen=True)
class ShaftGeometry:
    """The inserted needle as a 3D segment (x, y in the image, z the elevation, all mm).

    ``base_mm`` is where the shaft enters the tissue (the entry point, at the needle's elevation
    offset), ``tip_mm`` the true tip. Made by the needle carriage
    (:mod:`needle_gym.physics.needle`), drawn by the renderer.
    """

    base_mm: np.ndarray
    tip_mm: np.ndarray
    diameter_mm: float

    @property
    def length_mm(self) -> float:
        return float(np.linalg.norm(self.tip_mm - self.base_mm))

    def in_plane_direction(self) -> np.ndarray:
        d = (self.tip_mm - self.base_mm)[:2]
        n = np.linalg.norm(d)
        return d / n if n > 0 else d

    def point_at(self, fraction: np.ndarray | float) -> np.ndarray:
        """Points on the shaft at fractions of its length (0 = base, 1 = tip)."""
        f = np.asarray(fraction, dtype=float)[..., None]
        return self.base_mm + f * (self.tip_mm - self.base_mm)

    def plane_crossing_mm(self) -> np.ndarray | None:
        """Where the shaft crosses the image plane z = 0, or None if it does not."""
        z0, z1 = self.base_mm[2], self.tip_mm[2]
        if z0 == z1:
            return None if z0 != 0 else self.tip_mm.copy()
        f = z0 / (z0 - z1)
        return self.point_at(f) if 0.0 <= f <= 1.0 else None

    def segment_in_slice(self, half_thickness_mm: float) -> tuple[float, float] | None:
        """The fractions [f0, f1] of the shaft with |z| <= half_thickness, or None."""
        z0, z1 = float(self.base_mm[2]), float(self.tip_mm[2])
        if z0 == z1:
            return (0.0, 1.0) if abs(z0) <= half_thickness_mm else None
        fa = (half_thickness_mm - z0) / (z1 - z0)
        fb = (-half_thickness_mm - z0) / (z1 - z0)
        f0, f1 = max(0.0, min(fa, fb)), min(1.0, max(fa, fb))
        return (f0, f1) if f0 <= f1 else None

    def visible_tip_mm(self, half_thickness_mm: float) -> np.ndarray | None:
        """The deepest shaft point inside the slice: the tip, or the crossing when misaligned."""
        seg = self.segment_in_slice(half_thickness_mm)
        return None if seg is None else self.point_at(seg[1])
