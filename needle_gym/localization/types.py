"""The localizer's data: the step names of Table I, the per-frame state, the result.

Kept apart from :mod:`.localizer` (the API) and :mod:`.stages`
(the steps), which both build on them, so that neither has to import the other for its types.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from needle_gym.localization.scan_area import ScanArea

STEP_NAMES = ("image_read", "gabor_1", "median_1", "otsu_1", "tuning_1", "erosion_1",
              "ransac_1", "gabor_2", "median_2", "otsu_2", "tuning_2", "tip_estimation")


@dataclass(frozen=True)
class LocalizationResult:
    """What the localizer found in one frame (pixels are (col, row) of the input frame)."""

    detected: bool
    tip_px: np.ndarray | None
    tip_mm: np.ndarray | None
    angle_deg: float | None
    axis_point_px: np.ndarray | None
    axis_direction: np.ndarray | None
    roi_polygon_px: np.ndarray | None
    confidence: float
    reason: str
    step_ms: dict[str, float]
    scan_area: ScanArea | None = None  # where the frame's ultrasound data was taken to be


@dataclass
class FrameState:
    """Everything one frame's steps produce; the Localizer itself keeps no per-frame data."""

    raw: np.ndarray
    reference_angle_deg: float | None
    prior: LocalizationResult | None
    entry_px: np.ndarray | None = None  # the planned entry point (full px), when known
    step_ms: dict[str, float] = field(default_factory=dict)
    reason: str = ""
    scan: ScanArea | None = None  # where the frame holds ultrasound data
    probe_bottom: bool | None = None  # the probe at the bottom (flipped), top; None: top
    image: np.ndarray | None = None  # grey, full resolution (uint8 or float32)
    work: np.ndarray | None = None  # stage-1 frame, float32 (downscaled in fast mode)
    scale: int = 1  # full px per stage-1 px
    band: bool = False  # stage 1 runs in the strip around the prior's axis
    work_m: np.ndarray | None = None  # 2x3: stage-1 image px (col, row) -> full px
    work_angle_deg: float = 0.0  # the needle's orientation in the stage-1 image
    mask: np.ndarray | None = None  # stage-1 pixels the line fit may use
    angle_deg: float | None = None  # reference or estimated orientation of the needle
    img: np.ndarray | None = None  # the current stage's filtered / binary image
    med: np.ndarray | None = None  # the current stage's median-filtered response (uint8)
    hist: np.ndarray | None = None  # histogram of ``med`` (Otsu and tuning share it)
    otsu: float = 0.0
    threshold: float = 0.0
    axis_point: np.ndarray | None = None  # entry-side end of the stage-1 run, full px
    axis_dir: np.ndarray | None = None
    run_length_px: float = 0.0
    roi: tuple | None = None  # (origin, direction, length, width) in full px
    strip_pad: int = 0
    raw_strip: np.ndarray | None = None  # fast mode: the frame resampled to the ROI strip
    tip_px: np.ndarray | None = None
    confidence: float = 0.0
    contrast: float = 0.0
    background: float = 0.0  # median positive stage-1 response (uint8 units)
    out_angle_deg: float | None = None
