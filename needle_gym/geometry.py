"""Frames, units and shapes shared by every stage.

Conventions: image millimetres with x to the right (columns) and y down (rows, depth); z is
the elevation, out of the image plane (z = 0 is the plane). Angles in degrees from +x toward +y.
Pixel ``(col, row)`` has its centre at ``(col * pixel_mm, row * pixel_mm)``: pixels appear only
at the image boundary, through :func:`mm_to_px` and :func:`px_to_mm`.
"""

from __future__ import annotations

import functools
import math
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


def vector_norm(v: np.ndarray) -> float:
    """The Euclidean length of a 1-D float vector: ``np.linalg.norm``'s arithmetic (its dot
    product, then the square root), the same number, without its per-call overhead (the step
    loop takes several every frame)."""
    d = np.asarray(v, dtype=float)
    return math.sqrt(d.dot(d))


def rigid_transform(
    points_mm: np.ndarray, rotation_deg: float, offset_mm: np.ndarray | tuple[float, float]
) -> np.ndarray:
    """Points (..., 2) rotated about the image origin by ``rotation_deg`` (from +x toward +y),
    then shifted by ``offset_mm``: how a calibration error maps a frame onto another."""
    c, s = axis_direction(rotation_deg)
    p = np.asarray(points_mm, dtype=float)
    rotated = np.stack([c * p[..., 0] - s * p[..., 1], s * p[..., 0] + c * p[..., 1]], axis=-1)
    return rotated + np.asarray(offset_mm, dtype=float)


_DEG_PER_RAD = 180.0 / math.pi  # np.rad2deg's factor (math.degrees divides by pi / 180)


def angle_of(direction: np.ndarray) -> float:
    """Angle in degrees, in [0, 360), of a 2D direction (on floats: every frame asks)."""
    return math.atan2(float(direction[1]), float(direction[0])) * _DEG_PER_RAD % 360.0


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
class ArcPath:
    """The needle's path in the image plane: a circular arc from the entry, constant curvature.

    The kinematic model of a bevel-tip needle (Webster et al., IJRR 2006, "follow the leader"):
    the tip moves along a circle of radius ``1 / curvature_per_mm`` that leaves the entry
    tangent to ``direction`` (the planned insertion axis) and bends toward ``sign * normal``
    (``normal`` is ``direction`` rotated +90 deg, as :attr:`RotatedRect.normal`); the shaft
    follows the tip's path, so a retraction goes back along it. ``s`` is the arc length from
    the entry (the encoder depth); behind the entry (``s < 0``, outside the medium) the needle
    is on the straight axis. ``curvature_per_mm == 0`` is the straight needle, computed as
    ``entry + s * direction`` exactly.
    """

    entry_mm: np.ndarray
    direction: np.ndarray
    curvature_per_mm: float = 0.0
    sign: int = 1

    @functools.cached_property
    def normal(self) -> np.ndarray:
        """The side the bevel pushes toward: ``sign`` times ``direction`` rotated +90 deg
        (read-only: made once, read every frame)."""
        n = self.sign * np.array([-self.direction[1], self.direction[0]])
        n.flags.writeable = False
        return n

    def _along_lateral(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = self.curvature_per_mm
        a = k * np.maximum(s, 0.0)
        # 2 sin^2(a/2) = 1 - cos(a), without its cancellation at small a
        return np.sin(a) / k + np.minimum(s, 0.0), 2.0 * np.sin(0.5 * a) ** 2 / k

    @functools.cached_property
    def _frame_xy(self) -> tuple[float, float, float, float, float, float]:
        """The entry, the direction and the bevel's normal as floats (the one-point paths)."""
        return (*np.asarray(self.entry_mm, float).tolist(),
                *np.asarray(self.direction, float).tolist(), *self.normal.tolist())  # fmt: skip

    def point(self, s_mm: np.ndarray | float) -> np.ndarray:
        """The path at arc lengths ``s_mm``: (2,) for a scalar, (..., 2) for an array."""
        if isinstance(s_mm, float):  # one point (every step): the array form's sums, on floats
            e_x, e_y, d_x, d_y, n_x, n_y = self._frame_xy
            s, k = float(s_mm), self.curvature_per_mm
            if k == 0.0:
                return np.array([e_x + s * d_x, e_y + s * d_y])
            a = k * max(s, 0.0)
            half = math.sin(0.5 * a)
            along, lateral = math.sin(a) / k + min(s, 0.0), 2.0 * (half * half) / k
            return np.array([e_x + along * d_x + lateral * n_x, e_y + along * d_y + lateral * n_y])
        s = np.asarray(s_mm, dtype=float)
        if self.curvature_per_mm == 0.0:
            return self.entry_mm + s[..., None] * self.direction
        along, lateral = self._along_lateral(s)
        return (self.entry_mm + along[..., None] * self.direction
                + lateral[..., None] * self.normal).reshape(*s.shape, 2)

    def lateral_mm(self, s_mm: np.ndarray | float) -> np.ndarray:
        """The drift from the planned axis toward the bevel side, ``(1 - cos(k s)) / k`` (>= 0).

        To first order ``s^2 / (2 R)``: the lateral error the insertion axis cannot correct.
        """
        s = np.asarray(s_mm, dtype=float)
        if self.curvature_per_mm == 0.0:
            return np.zeros_like(s)
        return self._along_lateral(s)[1]

    def tangent(self, s_mm: np.ndarray | float) -> np.ndarray:
        """Unit tangents (direction of travel) at arc lengths ``s_mm``, shaped as :meth:`point`."""
        if isinstance(s_mm, float):  # one tangent (every step), on floats
            _, _, d_x, d_y, n_x, n_y = self._frame_xy
            if self.curvature_per_mm == 0.0:
                return np.array([d_x, d_y])
            a = self.curvature_per_mm * max(float(s_mm), 0.0)
            c, sn = math.cos(a), math.sin(a)
            return np.array([c * d_x + sn * n_x, c * d_y + sn * n_y])
        s = np.asarray(s_mm, dtype=float)
        if self.curvature_per_mm == 0.0:
            return np.broadcast_to(self.direction, (*s.shape, 2)).copy()
        a = self.curvature_per_mm * np.maximum(s, 0.0)
        return np.cos(a)[..., None] * self.direction + np.sin(a)[..., None] * self.normal


@dataclass(frozen=True)
class ShaftGeometry:
    """The inserted needle as a 3D segment or polyline (x, y in the image, z the elevation, mm).

    ``base_mm`` is where the shaft enters the tissue (the entry point, at the needle's elevation
    offset), ``tip_mm`` the true tip. A bent needle (:class:`ArcPath`) is a polyline: its
    interior vertices ``bends_mm`` (k, 3), from base to tip, each straight piece short enough
    that it stays far within a pixel of the arc; None (or k = 0) is the straight segment.
    The elevation varies linearly along the shaft's length (the needle's tilt is one angle), so
    every method that works with fractions of the length (0 = base, 1 = tip) holds for both.
    A bent shaft is a value: its vertices are read once, at construction (make a new one
    rather than editing its arrays in place). Made by the needle carriage
    (:mod:`needle_gym.physics.needle`), drawn by the renderer.
    """

    base_mm: np.ndarray
    tip_mm: np.ndarray
    diameter_mm: float
    bends_mm: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.bends_mm is None:
            return
        bends = np.asarray(self.bends_mm, dtype=float)
        if bends.size == 0:
            object.__setattr__(self, "bends_mm", None)
            return
        if bends.ndim != 2 or bends.shape[1] != 3:
            raise ValueError(f"bends_mm must be (k, 3) points, got shape {bends.shape}")
        object.__setattr__(self, "bends_mm", bends)
        v = np.vstack([self.base_mm, bends, self.tip_mm]).astype(float)
        f = self._set_vertices(v)
        z0, z1 = v[0, 2], v[-1, 2]
        if np.max(np.abs(v[:, 2] - (z0 + f * (z1 - z0)))) > 1e-6:
            raise ValueError("bends_mm: the elevation z must vary linearly along the shaft")

    def _set_vertices(self, v: np.ndarray) -> np.ndarray:
        """Keep the polyline ``v`` (k + 2, 3), its vertex fractions and length; the fractions."""
        # the piece lengths' running sum from 0, on floats (a polyline has a few pieces, made
        # every frame): the numbers of np.cumsum(np.sqrt((np.diff(v, axis=0) ** 2).sum(1)))
        rows, run, sums = v.tolist(), 0.0, [0.0]
        for (x0, y0, z0), (x1, y1, z1) in zip(rows[:-1], rows[1:], strict=True):
            dx, dy, dz = x1 - x0, y1 - y0, z1 - z0
            run += math.sqrt(dx * dx + dy * dy + dz * dz)
            sums.append(run)
        cum = np.array(sums)
        f = cum / cum[-1] if cum[-1] > 0 else np.linspace(0.0, 1.0, len(cum))
        object.__setattr__(self, "_vertices", v)
        object.__setattr__(self, "_fractions", f)
        object.__setattr__(self, "_length", float(cum[-1]))
        return f

    @classmethod
    def trusted_polyline(
        cls, base_mm: np.ndarray, tip_mm: np.ndarray, diameter_mm: float, bends_mm: np.ndarray
    ) -> ShaftGeometry:
        """A bent shaft without the checks, from a maker that guarantees them: float arrays,
        ``bends_mm`` (k >= 1, 3), the elevation linear along the shaft (the needle carriage,
        every frame). The same shaft as the checked constructor makes."""
        self = object.__new__(cls)
        object.__setattr__(self, "base_mm", base_mm)
        object.__setattr__(self, "tip_mm", tip_mm)
        object.__setattr__(self, "diameter_mm", diameter_mm)
        object.__setattr__(self, "bends_mm", bends_mm)
        self._set_vertices(np.vstack([base_mm, bends_mm, tip_mm]))
        return self

    @property
    def is_straight(self) -> bool:
        return self.bends_mm is None

    def vertices_mm(self) -> np.ndarray:
        """(k + 2, 3): base, the bends, tip."""
        if self.bends_mm is None:
            return np.stack([self.base_mm, self.tip_mm]).astype(float)
        return self._vertices.copy()

    def vertex_fractions(self) -> np.ndarray:
        """The fraction of the shaft's length at each vertex (0 at the base, 1 at the tip)."""
        if self.bends_mm is None:
            return np.array([0.0, 1.0])
        return self._fractions.copy()

    def segments(self) -> list[ShaftGeometry]:
        """The straight pieces, base to tip (a straight shaft is its only piece)."""
        if self.bends_mm is None:
            return [self]
        v = self._vertices
        return [ShaftGeometry(v[i], v[i + 1], self.diameter_mm) for i in range(len(v) - 1)]

    @property
    def length_mm(self) -> float:
        if self.bends_mm is None:
            return float(np.linalg.norm(self.tip_mm - self.base_mm))
        return self._length

    def in_plane_direction(self) -> np.ndarray:
        """Unit direction of the chord, base to tip, in the plane."""
        d = (self.tip_mm - self.base_mm)[:2]
        n = np.linalg.norm(d)
        return d / n if n > 0 else d

    def point_at(self, fraction: np.ndarray | float) -> np.ndarray:
        """Points on the shaft at fractions of its length (0 = base, 1 = tip)."""
        if self.bends_mm is None:
            f = np.asarray(fraction, dtype=float)[..., None]
            return self.base_mm + f * (self.tip_mm - self.base_mm)
        f = np.asarray(fraction, dtype=float)
        fv, v = self._fractions, self._vertices
        return np.stack([np.interp(f, fv, v[:, i]) for i in range(3)], axis=-1)

    def in_plane_point_at(self, fraction: np.ndarray | float) -> np.ndarray:
        """``point_at(fraction)[..., :2]``, the same numbers, without the elevation's work."""
        if self.bends_mm is None:
            f = np.asarray(fraction, dtype=float)[..., None]
            return self.base_mm[:2] + f * (self.tip_mm[:2] - self.base_mm[:2])
        f = np.asarray(fraction, dtype=float)
        fv, v = self._fractions, self._vertices
        return np.stack([np.interp(f, fv, v[:, 0]), np.interp(f, fv, v[:, 1])], axis=-1)

    def in_plane_box_mm(self) -> tuple[float, float, float, float]:
        """The in-plane bounding box of the vertices: (x_min, y_min, x_max, y_max)."""
        v = self._vertices if self.bends_mm is not None else np.stack([self.base_mm, self.tip_mm])
        xs, ys = v[:, 0].tolist(), v[:, 1].tolist()
        return min(xs), min(ys), max(xs), max(ys)

    def in_plane_segment(self, f0: float, f1: float) -> np.ndarray:
        """(2, 2): ``in_plane_point_at([f0, f1])``, the same numbers (a straight shaft's on
        floats, a bent one's whole length its end vertices: the renderer asks every frame)."""
        if self.bends_mm is not None:
            if f0 == 0.0 and f1 == 1.0:  # np.interp at the end fractions: the end vertices
                return np.array([self.base_mm[:2], self.tip_mm[:2]], dtype=float)
            return self.in_plane_point_at(np.array([f0, f1], dtype=float))
        (b_x, b_y), (t_x, t_y) = self.base_mm[:2].tolist(), self.tip_mm[:2].tolist()
        d_x, d_y = t_x - b_x, t_y - b_y
        return np.array([[b_x + f0 * d_x, b_y + f0 * d_y], [b_x + f1 * d_x, b_y + f1 * d_y]])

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
