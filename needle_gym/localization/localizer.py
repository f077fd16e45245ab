"""The paper's two-stage Gabor needle localizer (section III, Fig. 1, Table I).

Stage 1 finds the needle axis: Gabor filter at the reference insertion angle, 7x7 median, Otsu,
threshold tuning (alpha x Otsu), erosion by a 3x3 line element, RANSAC line fit, needle ROI.
Stage 2 finds the tip: Gabor filter at the estimated angle, 7x7 median, Otsu, tuning (threshold =
mean of Otsu's and the tuned one), crop of the ROI, a probability per pixel of being the tip, and
its maximum. The twelve steps (:data:`STEP_NAMES`, Table I) are separate callables so that the
pipeline can pack them into bins; each mutates only the :class:`FrameState` it is given.

This module is the public face: :class:`Localizer` (configuration, input checks, ``start`` /
``steps`` / ``finish`` / ``localize``), and it re-exports the types and the ops other code uses.
The per-frame types are in :mod:`needle_gym.localization.types`, the twelve step implementations
in :mod:`needle_gym.localization.stages`, the pure operations they call in
:mod:`needle_gym.localization.ops`.

Two modes: ``faithful`` runs every step on full frames as the paper does. ``fast`` runs stage 1
on a frame downscaled by ``fast_scale`` (median scaled to match, the Gabor by direct convolution,
fewer RANSAC hypotheses), and stage 2 only inside the ROI, resampled to an axis-aligned strip
(so its Gabor and median touch a few thousand pixels), and it re-fits the axis on the stage-2
pixels. A temporal prior (the previous frame's result) is only ever an explicit argument; with
one, fast mode runs stage 1 only in a band of ``prior_window_mm`` around the prior's axis,
resampled to an axis-aligned strip along the whole frame (the needle is rigid and advances
along its axis), and falls back to the full frame inside ``ransac_1`` when the band holds no
needle line. Without a reference angle the prior's angle replaces the orientation bank.

Frames from scanners: ``image_read`` finds the scan area
(:mod:`needle_gym.localization.scan_area`; ``scan_rect`` gives it), the filter responses and
the line fit stay inside it and a tip outside it is not reported; the stage-1 run is followed
past gaps along the line (:mod:`needle_gym.localization.shaft_steps`); without a reference
angle or prior the orientation bank covers every direction short of ``max_steepness_deg`` and
the tip is the end away from the one that entered the scan area (else the deeper end). A
curved probe's sector fan bounds the needle by its own shape, and its narrow end is the probe's
side; a frame flipped up/down (the probe at the bottom) is told by the fan or by
``probe_side`` (a linear probe's frame does not tell: neither the shadow and comet tail beside
the shaft nor the depth gain separated flipped from upright frames), and the near field, the
wall offset, "deeper" and the beside-the-shaft contrast follow it. The tip
is the least-squares change point of the echo amplitude near the shaft's end
(``tip_profile`` ``step``, :func:`needle_gym.localization.shaft.step_end`).

Choices the paper leaves open (see :func:`kapur_threshold` and :func:`tip_probability`):
alpha is the ratio of Kapur's maximum-entropy threshold to Otsu's; the tip probability is the
product of needle evidence, closeness to the axis and an end-of-run score along the axis.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from needle_gym.config import LOCALIZER_MODES, LocalizerConfig
from needle_gym.localization.ops import (
    gabor_kernel,
    gabor_response,
    gabor_response_0,
    gabor_response_direct,
    kapur_threshold,
    level_crossing,
    odd_size,
    otsu_threshold,
    roi_corners,
    tip_probability,
)
from needle_gym.localization.stages import LocalizerStages
from needle_gym.localization.types import STEP_NAMES, FrameState, LocalizationResult

__all__ = ["STEP_NAMES", "FrameState", "LocalizationResult", "Localizer", "gabor_kernel",
           "gabor_response", "gabor_response_0", "gabor_response_direct", "kapur_threshold",
           "level_crossing", "otsu_threshold", "tip_probability"]


PROBE_SIDES = (None, "top", "bottom")


class Localizer(LocalizerStages):
    """The two-stage Gabor localizer, as twelve steps over a :class:`FrameState`.

    Args:
        cfg: localizer settings (defaults if None).
        pixel_mm: pixel spacing of the frames; the filter sizes are set in mm.
        reference_angle_deg: default reference insertion angle (None: estimate it per frame).
        mode: ``"fast"`` or ``"faithful"``; overrides ``cfg.mode``.
        scan_rect: ``(x, y, w, h)`` px of the frames' ultrasound data (None: found per frame,
            see :mod:`needle_gym.localization.scan_area`).
        probe_side: ``"top"`` or ``"bottom"`` (a frame flipped up/down); None: a sector fan's
            narrow end, else the top (a linear probe's frame does not tell).

    Raises:
        ValueError: a bad mode, pixel spacing, reference angle, ``scan_rect`` or ``probe_side``.
    """

    def __init__(self, cfg: LocalizerConfig | None = None, *, pixel_mm: float = 0.08,
                 reference_angle_deg: float | None = None, mode: str | None = None,
                 scan_rect: tuple[int, int, int, int] | None = None,
                 probe_side: str | None = None) -> None:
        self.cfg = cfg or LocalizerConfig()
        self.mode = mode or self.cfg.mode
        if self.mode not in LOCALIZER_MODES:
            raise ValueError(f"mode={self.mode!r}: expected one of {', '.join(LOCALIZER_MODES)}")
        if not (np.isfinite(pixel_mm) and pixel_mm > 0):
            raise ValueError(f"pixel_mm={pixel_mm!r}: expected a positive number")
        self.pixel_mm = float(pixel_mm)
        self.reference_angle_deg = self._check_angle(reference_angle_deg)
        self.kernel_px = odd_size(self.cfg.gabor_ksize_mm / self.pixel_mm)
        self.scan_rect = None if scan_rect is None else self._check_rect(scan_rect)
        if probe_side not in PROBE_SIDES:
            raise ValueError(f"probe_side={probe_side!r}: expected 'top', 'bottom' or None")
        self.probe_side = probe_side

    @staticmethod
    def _check_rect(rect: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
        vals = tuple(rect)
        if len(vals) != 4 or not all(isinstance(v, int | np.integer) for v in vals):
            raise ValueError(f"scan_rect={rect!r}: expected four integers (x, y, w, h)")
        x, y, w, h = (int(v) for v in vals)
        if x < 0 or y < 0 or w <= 0 or h <= 0:
            raise ValueError(f"scan_rect={rect!r}: expected x, y >= 0 and w, h > 0")
        return x, y, w, h

    @staticmethod
    def _check_angle(angle: float | None) -> float | None:
        if angle is None:
            return None
        if not isinstance(angle, int | float | np.floating | np.integer) or not np.isfinite(angle):
            raise ValueError(f"reference_angle_deg={angle!r}: expected a finite number or None")
        return float(angle)

    # ------------------------------------------------------------------ public API

    def start(self, image: np.ndarray, reference_angle_deg: float | None = None,
              prior: LocalizationResult | None = None,
              entry_px: np.ndarray | None = None) -> FrameState:  # fmt: skip
        """Check the input (cheap) and make the state the steps will fill.

        Raises:
            TypeError: ``image`` is not a numpy array, or ``prior`` not a LocalizationResult.
            ValueError: it is not 2D or 3D with 1, 3 or 4 channels.
        """
        if not isinstance(image, np.ndarray):
            raise TypeError(f"image: expected a numpy array, got {type(image).__name__}")
        if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3, 4)):
            raise ValueError(f"image: expected (H, W) or (H, W, 1|3|4), got shape {image.shape}")
        ref = self._check_angle(reference_angle_deg)
        ref = self.reference_angle_deg if ref is None else ref
        if prior is not None and not isinstance(prior, LocalizationResult):
            raise TypeError(f"prior: expected a LocalizationResult, got {type(prior).__name__}")
        entry = None if entry_px is None else np.asarray(entry_px, float).reshape(2)
        if entry is not None and not np.all(np.isfinite(entry)):
            entry = None
        return FrameState(raw=image, reference_angle_deg=ref, prior=prior, entry_px=entry)

    def steps(self) -> list[tuple[str, Callable[[FrameState], None]]]:
        """The twelve steps of Table I, in order, as (name, callable(state))."""
        return [(name, getattr(self, f"_{name}")) for name in STEP_NAMES]

    def localize(self, image: np.ndarray, reference_angle_deg: float | None = None,
                 prior: LocalizationResult | None = None,
                 entry_px: np.ndarray | None = None) -> LocalizationResult:  # fmt: skip
        """Run all steps on one frame, timing each (ms) into ``result.step_ms``.

        ``prior``: the previous frame's result (fast mode searches near its axis first).
        ``entry_px``: the planned entry point (full px); with ``entry_min_length_mm`` set, a
        line that starts there may be that short.
        """
        state = self.start(image, reference_angle_deg, prior, entry_px)
        for name, step in self.steps():
            t0 = time.perf_counter()
            step(state)
            state.step_ms[name] = (time.perf_counter() - t0) * 1e3
        return self.finish(state)

    def finish(self, state: FrameState) -> LocalizationResult:
        """The result of a state whose steps have all run."""
        ok = not state.reason and state.tip_px is not None
        reason = state.reason or ("" if ok else "the steps have not all run")
        roi = None if state.roi is None else roi_corners(state.roi)
        return LocalizationResult(
            detected=ok,
            tip_px=state.tip_px if ok else None,
            tip_mm=state.tip_px * self.pixel_mm if ok else None,
            angle_deg=state.out_angle_deg if ok else None,
            axis_point_px=state.axis_point,
            axis_direction=state.axis_dir,
            roi_polygon_px=roi,
            confidence=float(state.confidence) if ok else 0.0,
            reason=reason,
            step_ms=dict(state.step_ms),
            scan_area=state.scan,
        )
