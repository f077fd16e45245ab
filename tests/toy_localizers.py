"""Toy localizers for the plug-in tests (``tests.toy_localizers:Name``)."""

from __future__ import annotations

import numpy as np

from needle_gym.localization.plugins import LocalizerPrior, detection
from needle_gym.localization.types import LocalizationResult


class PredictedTip:
    """Reports the Kalman filter's predicted tip at the planned angle; records what it saw."""

    def __init__(self) -> None:
        self.calls: list[tuple[tuple[int, ...], str, float, LocalizerPrior]] = []

    def localize(self, frame, pixel_mm, prior):
        self.calls.append((frame.shape, str(frame.dtype), pixel_mm, prior))
        tip_px = np.asarray(prior.predicted_tip_mm) / pixel_mm
        return detection(tip_px, pixel_mm, prior.planned_angle_deg, confidence=0.5)


class TipOnlyMm:
    """A tip in millimetres only, no angle (the planned one is reported)."""

    def localize(self, frame, pixel_mm, prior):
        tip = np.asarray(prior.planned_entry_mm, dtype=float)
        return LocalizationResult(True, None, tip, None, None, None, None, 0.9, "", {})


class Broken:
    """Raises on every frame."""

    def localize(self, frame, pixel_mm, prior):
        raise RuntimeError("toy failure")


class NaNTip:
    """A detection whose tip is NaN."""

    def localize(self, frame, pixel_mm, prior):
        return detection([np.nan, 1.0], pixel_mm, 30.0)


class WrongType:
    """Returns a dict instead of a LocalizationResult."""

    def localize(self, frame, pixel_mm, prior):
        return {"tip_px": (1.0, 2.0)}


class Scribbler:
    """Tries to draw on the frame it is given (it is read-only)."""

    def localize(self, frame, pixel_mm, prior):
        frame[0, 0] = 255
        return detection((1.0, 1.0), pixel_mm, 30.0)


class NeedsArguments:
    """Cannot be built with no arguments."""

    def __init__(self, model_path: str) -> None:
        self.model_path = model_path

    def localize(self, frame, pixel_mm, prior):
        return detection(None, pixel_mm, None, reason="never")


class NoLocalize:
    """Has no localize method."""


INSTANCE = PredictedTip()  # "tests.toy_localizers:INSTANCE": a ready instance
