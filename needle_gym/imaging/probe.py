"""The probe's motion: where the image frame is, and the frame it sees from there.

The world frame is the image frame at reset (robot and tissue do not move with the probe).
With the probe displaced by ``d`` (mm, in the image's x and y), a world point ``p`` appears at
``p - d`` in the image: the rendered world frame is resampled, shifted by ``-d``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np


def probe_offset_mm(
    t_s: float,
    drift_mm_s: Sequence[float],
    amplitude_mm: Sequence[float],
    frequency_hz: float,
    phase_rad: float,
) -> np.ndarray:
    """The probe's displacement at time ``t_s``: a drift plus a breathing-like sine, 0 at t = 0."""
    wave = math.sin(2.0 * math.pi * frequency_hz * t_s + phase_rad) - math.sin(phase_rad)
    return np.asarray(drift_mm_s, dtype=float) * t_s + np.asarray(amplitude_mm, dtype=float) * wave


def shift_frame(frame: np.ndarray, shift_px: Sequence[float]) -> np.ndarray:
    """The frame's content moved by ``shift_px`` (x, y; sub-pixel, bilinear); what comes into
    view from outside the rendered area is black."""
    dx, dy = (float(v) for v in shift_px)
    if dx == 0.0 and dy == 0.0:
        return frame
    m = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]])
    h, w = frame.shape[:2]
    return cv2.warpAffine(frame, m, (w, h), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)  # fmt: skip
