"""Localization: the paper's two-stage Gabor needle localizer and the Kalman tip tracker.

- :mod:`.localizer`: :class:`Localizer` (``faithful`` and ``fast`` modes).
- :mod:`.stages`: the twelve steps of Table I; :mod:`.ops`: the image operations they call.
- :mod:`.scan_area`: where a frame holds ultrasound data (margins, text, rulers, edges out).
- :mod:`.shaft`, :mod:`.shaft_steps`: the whole shaft past gaps, the entry end, the tip profile.
- :mod:`.types`: the per-frame result and state types.
- :mod:`.tracking`: :class:`KalmanTracker` (constant velocity, optional encoder velocity input).
- :mod:`.target`: :class:`TargetDetector` (the lesion or bead in the frame) and
  :class:`TargetTracker` (constant position, gated).
"""

from __future__ import annotations

from needle_gym.localization.localizer import Localizer
from needle_gym.localization.target import (
    TargetDetection,
    TargetDetector,
    TargetEstimate,
    TargetTracker,
)
from needle_gym.localization.tracking import KalmanTracker, TrackerEstimate
from needle_gym.localization.types import STEP_NAMES, FrameState, LocalizationResult

__all__ = ["STEP_NAMES", "FrameState", "KalmanTracker", "LocalizationResult", "Localizer",
           "TargetDetection", "TargetDetector", "TargetEstimate", "TargetTracker",
           "TrackerEstimate"]
