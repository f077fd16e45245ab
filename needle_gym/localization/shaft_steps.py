"""The localizer's steps that follow the whole shaft and read its end.

:class:`ShaftSteps` is a mixin of :class:`.stages.LocalizerStages`: the stage-1 run extended
along the line past gaps (:func:`.shaft.extend_run`), the direction of insertion when no angle
is given (:func:`.shaft.entry_end`), and the profile whose fall is the tip.
"""

from __future__ import annotations

import cv2
import numpy as np

from needle_gym.config import LocalizerConfig
from needle_gym.localization.ops import level_crossing, line_in_frame, strip_matrix
from needle_gym.localization.scan_area import fit_box
from needle_gym.localization.shaft import (
    axis_profile,
    entry_end,
    extend_run,
    grey_per_db,
    linear_profile,
    sample_line,
    step_end,
)
from needle_gym.localization.types import FrameState


class ShaftSteps:
    """Whole-shaft helpers over a :class:`FrameState` (no state of their own)."""

    cfg: LocalizerConfig
    pixel_mm: float
    _fast: bool

    def _prior_ok(self, st: FrameState) -> bool:
        """Whether the prior may guide this frame (LocalizerStages defines it)."""
        raise NotImplementedError

    def _too_steep(self, st: FrameState, direction: np.ndarray) -> bool:
        """No angle given: a line steeper than ``max_steepness_deg`` is no in-plane needle (a
        ruler, a grey bar, a sector edge); sets the reason."""
        steep = float(np.degrees(np.arctan2(abs(direction[1]), abs(direction[0]))))
        if not self._free_direction(st) or steep <= self.cfg.max_steepness_deg:
            return False
        st.reason = (f"no needle: line {steep:.0f} deg from the horizontal > "
                     f"max_steepness_deg={self.cfg.max_steepness_deg}")
        return True

    def _beside_levels(self, st: FrameState, pts: np.ndarray) -> list[float]:
        """Median positive stage-1 filtered response on the lines a quarter and half the ROI's
        width from the points ``pts`` (full px, along a run) toward the probe (up, or down when
        the probe is at the bottom); 0 if none. With the probe's side unknown (a linear frame and
        no ``probe_side``: a flipped one looks the same) both sides, up first."""
        d = pts[-1] - pts[0]
        d = d / max(float(np.hypot(*d)), 1e-9)
        n = np.array([-d[1], d[0]])
        up = n if n[1] < 0 else -n
        sides = [up, -up] if st.probe_bottom is None else [-up if st.probe_bottom else up]
        to_work = cv2.invertAffineTransform(st.work_m)
        s = np.arange(len(pts), dtype=float) * st.scale
        width = self.cfg.roi_width_mm / self.pixel_mm
        levels = []
        for side in sides:
            vals = np.concatenate([sample_line(st.med, to_work, pts[0] + f * width * side, d, s,
                                               0.0) for f in (0.25, 0.5)])  # fmt: skip
            pos = vals[vals > 0]
            levels.append(float(np.median(pos)) if pos.size else 0.0)
        return levels

    def _free_direction(self, st: FrameState) -> bool:
        return st.reference_angle_deg is None and not self._prior_ok(st)

    def _whole_shaft(self, st: FrameState, centre: np.ndarray, direction: np.ndarray,
                     s0: float, s1: float, gap: float) -> tuple[float, float]:
        """The run ``[s0, s1]`` extended both ways along the line while shaft evidence returns
        (see :func:`needle_gym.localization.shaft.extend_run`)."""
        cfg, step = self.cfg, float(st.scale)
        span = self._usable_span(st, centre, direction)
        if span is None:
            return s0, s1
        to_work = cv2.invertAffineTransform(st.work_m)
        walk = {"threshold": st.threshold, "start": 0, "bridge": int(gap / step),
                "max_gap": int(cfg.shaft_gap_mm / self.pixel_mm / step),
                "min_segment": max(1, int(cfg.shaft_segment_mm / self.pixel_mm / step)),
                "min_level": 0.5 * cfg.min_line_contrast * st.background}
        out = []
        for a, sign in ((s1, 1.0), (s0, -1.0)):
            lim = span[1] if sign > 0 else -span[0]
            s = np.arange(0.0, max(0.0, lim - sign * a) + step, step)
            vals = sample_line(st.med, to_work, centre + a * direction, sign * direction, s, step)
            out.append(a + sign * s[extend_run(vals, **walk)] if s.size else a)
        return min(s0, out[1]), max(s1, out[0])

    def _usable_span(self, st: FrameState, centre: np.ndarray,
                     direction: np.ndarray) -> tuple[float, float] | None:
        """Positions (full px, from ``centre``) where the line is inside the fit mask's box."""
        b = int(np.ceil(self.cfg.border_mm / self.pixel_mm))
        near = max(b, int(np.ceil(self.cfg.near_field_mm / self.pixel_mm)))
        x0, y0, x1, y1 = fit_box(st.image.shape, st.scan, b, near)
        if x1 - x0 < 2 or y1 - y0 < 2:
            return None
        return line_in_frame(centre - np.array([x0, y0], float), direction, x1 - 1.0 - x0,
                             y1 - 1.0 - y0)

    def _entry_first(self, st: FrameState, centre: np.ndarray, direction: np.ndarray,
                     s0: float, s1: float) -> tuple[np.ndarray, float, float]:
        """No angle given: point ``direction`` away from the end that entered the scan area
        (see :func:`needle_gym.localization.shaft.entry_end`), else keep it (going deeper)."""
        span = self._usable_span(st, centre, direction)
        if span is None:
            return direction, s0, s1
        # the whole frame as the scan area (its data is black): its edge may lie beyond margins,
        # so only the ratio of the two gaps tells
        near = np.inf if st.scan.source == "frame" else self.cfg.entry_gap_mm / self.pixel_mm
        which = entry_end(s0 - span[0], span[1] - s1, near, 0.5 / self.pixel_mm)
        if which == 1:
            return -direction, -s1, -s0
        return direction, s0, s1

    def _tip_column(self, st: FrameState, rows: np.ndarray, med: np.ndarray, u_best: int,
                    window: int) -> float:
        """The tip's strip column near ``u_best``: the change point of the echo amplitude
        (``tip_profile`` ``step``, :func:`.shaft.step_end`), else the fall of the profile to
        ``tip_level`` of the shaft's height (``amplitude`` or ``response``)."""
        profile = self._end_profile(st, rows, med)
        if self.cfg.tip_profile == "step":
            return step_end(profile, u_best, window)
        return level_crossing(profile, u_best, window, self.cfg.tip_level)

    def _end_profile(self, st: FrameState, rows: np.ndarray, med: np.ndarray) -> np.ndarray:
        """The profile along the axis whose end is the tip: the echo amplitude (``tip_profile``
        ``step`` or ``amplitude``) or the stage-2 median response (``response``)."""
        if self.cfg.tip_profile == "response":
            return axis_profile(med, rows)
        if self._fast:
            p = st.strip_pad
            raw = st.raw_strip[p:-p, p:-p]
        else:
            size = (med.shape[1], med.shape[0])
            raw = cv2.warpAffine(st.image, strip_matrix(st.roi, 0), size,
                                 flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                 borderMode=cv2.BORDER_REPLICATE)
        gain = grey_per_db(st.image, st.scan.inner)
        smooth = int(round(self.cfg.tip_smooth_mm / self.pixel_mm))
        return linear_profile(axis_profile(raw, rows), gain, smooth)
