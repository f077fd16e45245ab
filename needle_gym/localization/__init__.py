"""Localization: the paper's two-stage Gabor needle localizer and the Kalman tip tracker.

- :mod:`.localizer`: :class:`Localizer` (``faithful`` and ``fast`` modes).
- :mod:`.stages`: the twelve steps of Table I; :mod:`.ops`: the image operations they call.
- :mod:`.scan_area`: where a frame holds ultrasound data (margins, text, rulers, edges out).
- :mod:`.shaft`, :mod:`.shaft_steps`: the whole shaft past gaps, the entry end, the tip profile.
- :mod:`.types`: the per-frame result and state types.
- :mod:`.plugins`: the plug-in protocol (:class:`PluginLocalizer`, :class:`LocalizerPrior`)
  and the registry of localizers by name (:func:`make_localizer`).
- :mod:`.hough`: :class:`HoughLocalizer`, the classical Hough-transform baseline.
- :mod:`.tracking`: :class:`KalmanTracker` (constant velocity, optional encoder velocity input).
- :mod:`.target`: :class:`TargetDetector` (the lesion or bead in the frame) and
  :class:`TargetTracker` (constant position, gated).
"""

from __future__ import annotations

from needle_gym.localization.hough import HoughLocalizer
from needle_gym.localization.localizer import Localizer
from needle_gym.localization.plugins import LocalizerPrior, PluginLocalizer, make_localizer
from needle_gym.localization.target import (
    TargetDetection,
    TargetDetector,
    TargetEstimate,
    TargetTracker,
)
from needle_gym.localization.tracking import KalmanTracker, TrackerEstimate
from needle_gym.localization.types import STEP_NAMES, FrameState, LocalizationResult

__all__ = ["STEP_NAMES", "FrameState", "HoughLocalizer", "KalmanTracker", "LocalizationResult",
           "Localizer", "LocalizerPrior", "PluginLocalizer", "TargetDetection", "TargetDetector",
           "TargetEstimate", "TargetTracker", "TrackerEstimate", "make_localizer"]
