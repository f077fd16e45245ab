"""What a frame tells without the image loop: the results the episode's sensing modes build.

``env.sensing`` chooses how the trackers are fed:

- ``image`` (the default): the renderer makes the frame, the localizer finds the needle, the
  target detector the target (:class:`~needle_gym.envs.episode.Episode`).
- ``oracle``: no frame is made; the tip measurement is the true tip plus Gaussian noise of
  ``env.oracle_noise_mm`` per axis, always "detected" (out of plane too: the oracle is not a
  localizer), its angle the shaft's true direction at the tip; the target is the truth plus
  ``env.target_noise_mm``. The Kalman filters, the latency and the faults (lost frames, misses)
  stay: what it measures is the controller and the tracker without the localizer's errors.
"""

from __future__ import annotations

import numpy as np

from needle_gym.geometry import axis_direction, mm_to_px
from needle_gym.localization.types import LocalizationResult


def not_detected(reason: str) -> LocalizationResult:
    """A localizer result that found nothing, for ``reason``."""
    return LocalizationResult(False, None, None, None, None, None, None, 0.0, reason, {})


def oracle_detection(
    tip_mm: np.ndarray,
    angle_deg: float,
    noise_mm: float,
    rng: np.random.Generator,
    pixel_mm: float,
) -> LocalizationResult:
    """The true tip (image frame, mm) with Gaussian noise, as a detection of full confidence.

    The noise is drawn every frame, whatever ``noise_mm`` (0: the truth), so that changing it
    leaves the other draws of ``rng`` as they were. The axis passes through the noisy tip along
    ``angle_deg`` (what the overlay draws).
    """
    noisy = np.asarray(tip_mm, dtype=float) + noise_mm * rng.standard_normal(2)
    tip_px = mm_to_px(noisy, pixel_mm)
    return LocalizationResult(True, tip_px, noisy, float(angle_deg), tip_px,
                              axis_direction(angle_deg), None, 1.0, "", {})  # fmt: skip


FALSE_DETECTION = "false detection (env.false_detection_prob)"


def false_detection(point_mm: np.ndarray, angle_deg: float, pixel_mm: float) -> LocalizationResult:
    """An injected outlier: a detection at ``point_mm`` (image frame) along ``angle_deg``, of
    half confidence; its ``reason`` says what it is (a real detection's is empty)."""
    point = np.asarray(point_mm, dtype=float)
    tip_px = mm_to_px(point, pixel_mm)
    axis = axis_direction(angle_deg)
    return LocalizationResult(True, tip_px, point, float(angle_deg), tip_px, axis, None, 0.5,
                              FALSE_DETECTION, {})  # fmt: skip
