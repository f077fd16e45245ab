"""The classical baseline: the needle's axis by the probabilistic Hough transform.

After Ding and Fenster (2003; about 0.5 mm and 1 deg reported): the frame is median filtered,
thresholded to its brightest echoes, and OpenCV's probabilistic Hough transform
(``cv2.HoughLinesP``) finds line segments in that binary map; with a prior angle only segments
within ``angle_window_deg`` of it count. The longest one (with the segments collinear with it)
is the needle; its axis is refitted (``cv2.fitLine``, Huber) on the bright pixels near it and
moved to the front wall (the bright parallel line nearest the probe: reverberation copies lie
beneath it). The tip is the line's distal end where the echo ends: walking along the axis
from the segments' distal end, the last point where the median image's profile stays above
``tip_level`` of the way from the background beside the line to the shaft's level (gaps up to
``tip_gap_mm`` bridged), moved ``wall_offset_mm`` away from the probe (the echo comes from the
needle's front wall, as in the Gabor localizer). A line whose contrast over the band beside it
is below ``min_contrast`` is not reported.

    loc = HoughLocalizer()
    result = loc.localize(frame, 0.08, LocalizerPrior(planned_angle_deg=30.0))

Parameters are the constructor's; :meth:`HoughLocalizer.from_config` takes the shared ones
(angle window, minimum length, gaps, near field, border, wall offset) from a
:class:`~needle_gym.config.LocalizerConfig`.
"""

from __future__ import annotations

import time
from typing import Any

import cv2
import numpy as np

from needle_gym.config import LocalizerConfig
from needle_gym.localization.types import LocalizationResult


def _missed(reason: str, ms: dict[str, float]) -> LocalizationResult:
    return LocalizationResult(False, None, None, None, None, None, None, 0.0, reason, ms)


def _orientation_gap(a_deg: np.ndarray | float, b_deg: float) -> np.ndarray | float:
    """Difference of two line orientations (degrees, modulo 180), in [0, 90]."""
    return np.abs((np.asarray(a_deg) - b_deg + 90.0) % 180.0 - 90.0)


class HoughLocalizer:
    """Needle axis by ``cv2.HoughLinesP``, tip where the echo ends along it.

    Args:
        median_ksize_px: median filter side (odd).
        threshold_sigma: the binary map keeps pixels above the median image's median plus this
            many robust standard deviations (MAD) ...
        bright_frac: ... and above this fraction of its 99.9th percentile (an anechoic
            medium, water, has no spread).
        angle_window_deg: with a prior angle, segments this far from it are ignored.
        theta_step_deg: the Hough accumulator's angle resolution.
        min_length_mm: shortest accepted segment.
        max_gap_mm: gaps bridged along a line by the Hough transform.
        near_field_mm: rows this deep are left out (transducer face, reverberation).
        border_mm: frame-edge band left out.
        wall_frac: the line moves to the parallel line nearest the probe that is this bright
            (relative to the brightest; reverberation copies lie beneath the front wall).
        tip_level: the tip is where the profile falls below this fraction from the background
            beside the line to the shaft's level.
        tip_smooth_mm: the profile's box half-width along the line.
        tip_gap_mm: gaps in the profile bridged walking to the tip.
        tip_search_mm: the walk goes at most this far past the Hough segments' end.
        side_mm: the band toward the probe the contrast is measured against.
        min_contrast: below this contrast (shaft over that band, in robust standard deviations
            of the frame) the line is not reported.
        wall_offset_mm: the tip moved this far away from the probe (front wall to axis).
    """

    def __init__(self, *, median_ksize_px: int = 5, threshold_sigma: float = 2.5,
                 angle_window_deg: float = 10.0, theta_step_deg: float = 0.5,
                 min_length_mm: float = 5.0, max_gap_mm: float = 1.0,
                 near_field_mm: float = 3.5, border_mm: float = 0.5, tip_level: float = 0.5,
                 wall_offset_mm: float = 0.359, tip_search_mm: float = 20.0,
                 tip_smooth_mm: float = 0.3, side_mm: float = 1.0,
                 min_contrast: float = 1.0, bright_frac: float = 0.6,
                 tip_gap_mm: float = 1.0, wall_frac: float = 0.85) -> None:  # fmt: skip
        if median_ksize_px < 3 or median_ksize_px % 2 == 0:
            raise ValueError(f"median_ksize_px={median_ksize_px!r}: expected an odd int >= 3")
        self.median_ksize_px = int(median_ksize_px)
        self.threshold_sigma = float(threshold_sigma)
        self.angle_window_deg = float(angle_window_deg)
        self.theta_step_deg = float(theta_step_deg)
        self.min_length_mm = float(min_length_mm)
        self.max_gap_mm = float(max_gap_mm)
        self.near_field_mm = float(near_field_mm)
        self.border_mm = float(border_mm)
        self.tip_level = float(tip_level)
        self.wall_offset_mm = float(wall_offset_mm)
        self.tip_search_mm = float(tip_search_mm)
        self.tip_smooth_mm = float(tip_smooth_mm)
        self.side_mm = float(side_mm)
        self.min_contrast = float(min_contrast)
        self.bright_frac = float(bright_frac)
        self.tip_gap_mm = float(tip_gap_mm)
        self.wall_frac = float(wall_frac)

    @classmethod
    def from_config(cls, cfg: LocalizerConfig | None = None, **kwargs: Any) -> HoughLocalizer:
        """The shared settings from a localizer config; ``kwargs`` set the others."""
        cfg = cfg or LocalizerConfig()
        shared = {"angle_window_deg": cfg.angle_window_deg, "min_length_mm": cfg.min_length_mm,
                  "max_gap_mm": cfg.max_gap_mm, "near_field_mm": cfg.near_field_mm,
                  "border_mm": cfg.border_mm, "wall_offset_mm": cfg.wall_offset_mm}  # fmt: skip
        return cls(**{**shared, **kwargs})

    # ----------------------------------------------------------------------------- steps

    def binary_map(self, grey: np.ndarray, pixel_mm: float) -> tuple[np.ndarray, np.ndarray]:
        """The median-filtered frame and its brightest echoes (uint8 0/255), edges left out."""
        med = cv2.medianBlur(grey, self.median_ksize_px)
        sample = med[::4, ::4]
        centre = float(np.median(sample))
        spread = 1.4826 * float(np.median(np.abs(sample - centre))) + 1.0
        # in an anechoic medium (water) the spread is nil: the bright tail sets the floor
        floor = self.bright_frac * float(np.percentile(sample, 99.9))
        level = min(254.0, max(centre + self.threshold_sigma * spread, floor))
        _, binary = cv2.threshold(med, level, 255, cv2.THRESH_BINARY)
        h, w = binary.shape
        near = int(round(self.near_field_mm / pixel_mm))
        edge = int(round(self.border_mm / pixel_mm))
        binary[: max(near, edge)] = 0
        if edge:
            binary[h - edge :] = 0
            binary[:, :edge] = 0
            binary[:, w - edge :] = 0
        return med, binary

    def segments(self, binary: np.ndarray, pixel_mm: float,
                 angle_deg: float | None) -> np.ndarray:  # fmt: skip
        """Hough segments (N, 4) as x1, y1, x2, y2, those within the angle window if given."""
        min_len = max(3.0, self.min_length_mm / pixel_mm)
        votes = max(10, int(0.5 * min_len))
        lines = cv2.HoughLinesP(binary, 1.0, np.deg2rad(self.theta_step_deg), votes,
                                minLineLength=min_len,
                                maxLineGap=max(1.0, self.max_gap_mm / pixel_mm))  # fmt: skip
        if lines is None:
            return np.zeros((0, 4))
        seg = lines.reshape(-1, 4).astype(float)
        if angle_deg is not None:
            ori = np.rad2deg(np.arctan2(seg[:, 3] - seg[:, 1], seg[:, 2] - seg[:, 0]))
            seg = seg[_orientation_gap(ori, angle_deg) <= self.angle_window_deg]
        return seg

    @staticmethod
    def _line_of(seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p, q = seg[:2], seg[2:]
        d = (q - p) / max(np.linalg.norm(q - p), 1e-9)
        return p, d

    def axis(self, binary: np.ndarray, seg: np.ndarray,
             pixel_mm: float) -> tuple[np.ndarray, np.ndarray, int]:  # fmt: skip
        """The needle's line: the longest segment, refitted on the bright pixels near it.

        Returns a point, a unit direction and the number of pixels the fit used.
        """
        length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
        p, d = self._line_of(seg[int(np.argmax(length))])
        ys, xs = np.nonzero(binary)
        pts = np.column_stack([xs, ys]).astype(float)
        normal = np.array([-d[1], d[0]])
        near = np.abs((pts - p) @ normal) <= max(2.0, 0.5 / pixel_mm)
        if near.sum() < 5:
            return p, d, int(near.sum())
        vx, vy, x0, y0 = cv2.fitLine(pts[near].astype(np.float32), cv2.DIST_HUBER, 0, 0.01,
                                     0.01).reshape(-1)  # fmt: skip
        d_fit = np.array([vx, vy], dtype=float)
        d_fit = d_fit if d_fit @ d >= 0 else -d_fit
        return np.array([x0, y0], dtype=float), d_fit, int(near.sum())

    def _profile(self, grey: np.ndarray, xy: np.ndarray, offset: np.ndarray) -> np.ndarray:
        """Grey levels along the points ``xy`` shifted by ``offset`` (bilinear)."""
        pts = (xy + offset).astype(np.float32)
        return cv2.remap(grey, pts[None, :, 0], pts[None, :, 1], cv2.INTER_LINEAR)[0]

    def tip(self, med: np.ndarray, seg: np.ndarray, point: np.ndarray, d: np.ndarray,
            pixel_mm: float) -> tuple[np.ndarray | None, float]:  # fmt: skip
        """The distal end of the echo along the line through ``point`` along ``d``.

        The segments on the line give its bright extent; the tip is searched within
        ``tip_search_mm`` of their distal end, where the profile (smoothed over
        ``tip_smooth_mm``) last stays above ``tip_level`` from the background to the shaft.

        Returns the tip (col, row; None when the line holds no shaft) and its contrast: the
        shaft's grey over the band ``side_mm`` toward the probe, in robust standard deviations
        of the frame.
        """
        h, w = med.shape
        normal = np.array([-d[1], d[0]])
        normal = normal if normal[1] >= 0 else -normal  # away from the probe
        # the segments on the line: their extent along it (t from ``point``)
        ends = np.vstack([seg[:, :2], seg[:, 2:]]) - point
        off = np.abs(ends @ normal).reshape(2, -1).max(axis=0)
        on_line = np.tile(off <= max(2.0, 0.3 / pixel_mm), 2)
        t_all = ends @ d
        t0, t1 = float(t_all[on_line].min()), float(t_all[on_line].max())
        step = 0.5
        search = self.tip_search_mm / pixel_mm
        ts = np.arange(t0, t1 + search, step)
        xy = point + ts[:, None] * d
        inside = (xy[:, 0] >= 0) & (xy[:, 0] <= w - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= h - 1)
        ts, xy = ts[inside], xy[inside]
        if ts.size < 8:
            return None, 0.0
        grey = med.astype(np.float32)
        sample = grey[::4, ::4]
        background = float(np.median(sample))
        # the front wall: the echo nearest the probe among the bright lines parallel to this
        # one (reverberation copies lie beneath it)
        shaft_part = ts <= t1
        ks = np.arange(-2.0 * self.side_mm / pixel_mm, 0.5 / pixel_mm + 1.0, 1.0)
        levels = np.array([np.median(self._profile(grey, xy[shaft_part], k * normal))
                           for k in ks])  # fmt: skip
        best = float(levels.max())
        first = np.flatnonzero(levels - background >= self.wall_frac * (best - background))
        shift = ks[int(first[0])] if first.size else 0.0
        xy = xy + shift * normal
        prof = np.mean([self._profile(grey, xy, k * normal) for k in (-1.0, 0.0, 1.0)], axis=0)
        box = max(1, int(round(self.tip_smooth_mm / pixel_mm / step)))
        smooth = np.convolve(prof, np.ones(2 * box + 1) / (2 * box + 1), mode="same")
        shaft = float(np.median(prof[shaft_part]))
        side = self._profile(grey, xy, -normal * (self.side_mm / pixel_mm))
        spread = 1.4826 * float(np.median(np.abs(sample - background))) + 1.0
        contrast = (shaft - float(np.median(side[shaft_part]))) / spread
        floor = max(background, float(np.percentile(side, 90)))
        level = floor + self.tip_level * (shaft - floor)
        # from the segments' distal end, forward while the profile stays up (gaps bridged)
        above = smooth >= level
        gap = max(1, int(round(self.tip_gap_mm / pixel_mm / step)))
        end = int(np.flatnonzero(shaft_part)[-1])
        misses = 0
        for i in range(end + 1, ts.size):
            if above[i]:
                end, misses = i, 0
            elif (misses := misses + 1) > gap:
                break
        tip = xy[end] + normal * (self.wall_offset_mm / pixel_mm)
        return tip, float(contrast)

    # ----------------------------------------------------------------------------- API

    def localize(self, frame: np.ndarray, pixel_mm: float, prior: Any = None) -> LocalizationResult:
        """Find the needle in ``frame`` (uint8 (H, W), or (H, W, 1|3|4)).

        ``prior``: a :class:`~needle_gym.localization.plugins.LocalizerPrior` (its planned
        angle, else the previous detection's angle, sets the angle window and the distal
        direction); None: any orientation, the tip at the deeper end.
        """
        if not (isinstance(pixel_mm, int | float | np.floating) and np.isfinite(pixel_mm)
                and pixel_mm > 0):  # fmt: skip
            raise ValueError(f"pixel_mm={pixel_mm!r}: expected a positive number")
        ms: dict[str, float] = {}
        t0 = time.perf_counter()
        grey = self._grey(frame)
        angle = self._prior_angle(prior)
        med, binary = self.binary_map(grey, pixel_mm)
        t1 = time.perf_counter()
        seg = self.segments(binary, pixel_mm, angle)
        t2 = time.perf_counter()
        ms.update({"threshold": (t1 - t0) * 1e3, "hough": (t2 - t1) * 1e3})
        if seg.shape[0] == 0:
            return _missed("no Hough line" + ("" if angle is None else
                                              f" within {self.angle_window_deg:g} deg of the "
                                              f"prior angle {angle:.1f}"), ms)  # fmt: skip
        point, d, used = self.axis(binary, seg, pixel_mm)
        # distal: along the prior's direction, else deeper (rows grow)
        ref = None if angle is None else np.array([np.cos(np.deg2rad(angle)),
                                                   np.sin(np.deg2rad(angle))])  # fmt: skip
        forward = d @ ref >= 0 if ref is not None else d[1] >= 0
        d = d if forward else -d
        tip, contrast = self.tip(med, seg, point, d, pixel_mm)
        ms["tip"] = (time.perf_counter() - t2) * 1e3
        if tip is None:
            return _missed("no echo along the Hough line", ms)
        if contrast < self.min_contrast:
            return _missed(f"Hough line contrast {contrast:.1f} below {self.min_contrast:g}", ms)
        out_angle = float(np.rad2deg(np.arctan2(d[1], d[0])) % 360.0)
        if angle is not None:  # report the orientation on the prior's side of 180 deg
            out_angle = angle + float((out_angle - angle + 180.0) % 360.0 - 180.0)
        conf = float(np.clip(contrast / (2.0 * max(self.min_contrast, 1e-6)), 0.0, 1.0))
        return LocalizationResult(True, tip, tip * pixel_mm, out_angle, point, d, None, conf,
                                  "", ms)  # fmt: skip

    @staticmethod
    def _grey(frame: np.ndarray) -> np.ndarray:
        if not isinstance(frame, np.ndarray):
            raise TypeError(f"frame: expected a numpy array, got {type(frame).__name__}")
        if frame.ndim == 3 and frame.shape[2] == 1:
            frame = frame[:, :, 0]
        elif frame.ndim == 3 and frame.shape[2] in (3, 4):
            code = cv2.COLOR_BGR2GRAY if frame.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
            frame = cv2.cvtColor(frame, code)
        if frame.ndim != 2:
            raise ValueError(f"frame: expected (H, W) or (H, W, 1|3|4), got {frame.shape}")
        if frame.dtype != np.uint8:
            frame = np.clip(frame, 0, 255).astype(np.uint8)
        return np.ascontiguousarray(frame)

    @staticmethod
    def _prior_angle(prior: Any) -> float | None:
        if prior is None:
            return None
        angle = getattr(prior, "planned_angle_deg", None)
        if angle is None and getattr(prior, "previous", None) is not None:
            angle = prior.previous.angle_deg
        return None if angle is None or not np.isfinite(angle) else float(angle)
