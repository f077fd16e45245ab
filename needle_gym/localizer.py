"""The paper's two-stage Gabor needle localizer (section III, Fig. 1, Table I).

Stage 1 finds the needle axis: Gabor filter at the reference insertion angle, 7x7 median, Otsu,
threshold tuning (alpha x Otsu), erosion by a 3x3 line element, RANSAC line fit, needle ROI.
Stage 2 finds the tip: Gabor filter at the estimated angle, 7x7 median, Otsu, tuning (threshold =
mean of Otsu's and the tuned one), crop of the ROI, a probability per pixel of being the tip, and
its maximum. The twelve steps (:data:`STEP_NAMES`, Table I) are separate callables so that the
pipeline can pack them into bins; each mutates only the :class:`FrameState` it is given. The
pure operations are in :mod:`needle_gym.localizer_ops`.

Two modes: ``faithful`` runs every step on full frames as the paper does. ``fast`` runs stage 1
on a frame downscaled by ``fast_scale`` (median scaled to match, the Gabor by direct convolution,
fewer RANSAC hypotheses), and stage 2 only inside the ROI, resampled to an axis-aligned strip
(so its Gabor and median touch a few thousand pixels), and it re-fits the axis on the stage-2
pixels. A temporal prior (the previous frame's result) is only ever an explicit argument; with
one, fast mode runs stage 1 only in a band of ``prior_window_mm`` around the prior's axis,
resampled to an axis-aligned strip along the whole frame (the needle is rigid and advances
along its axis), and falls back to the full frame inside ``ransac_1`` when the band holds no
needle line. Without a reference angle the prior's angle replaces the orientation bank.

Choices the paper leaves open (see :func:`kapur_threshold` and :func:`tip_probability`):
alpha is the ratio of Kapur's maximum-entropy threshold to Otsu's; the tip probability is the
product of needle evidence, closeness to the axis and an end-of-run score along the axis.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from needle_gym.config import LocalizerConfig
from needle_gym.geometry import axis_direction
from needle_gym.localizer_ops import (
    _odd,
    angle_diff,
    as_grey,
    band_maps,
    bank_orientation,
    frame_mask,
    gabor_kernel,
    gabor_response,
    gabor_response_0,
    gabor_response_direct,
    histogram,
    kapur_threshold,
    level_crossing,
    line_element,
    longest_run,
    nonzero_points,
    otsu_threshold,
    ransac_line,
    roi_corners,
    strip_matrix,
    tip_probability,
    to_u8,
    tuned_alpha,
)

__all__ = ["STEP_NAMES", "FrameState", "LocalizationResult", "Localizer", "gabor_kernel",
           "gabor_response", "gabor_response_0", "gabor_response_direct", "kapur_threshold",
           "level_crossing", "otsu_threshold", "tip_probability"]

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


@dataclass
class FrameState:
    """Everything one frame's steps produce; the Localizer itself keeps no per-frame data."""

    raw: np.ndarray
    reference_angle_deg: float | None
    prior: LocalizationResult | None
    step_ms: dict[str, float] = field(default_factory=dict)
    reason: str = ""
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
    tip_px: np.ndarray | None = None
    confidence: float = 0.0
    contrast: float = 0.0
    background: float = 0.0  # median positive stage-1 response (uint8 units)
    out_angle_deg: float | None = None


class Localizer:
    """The two-stage Gabor localizer, as twelve steps over a :class:`FrameState`.

    Args:
        cfg: localizer settings (defaults if None).
        pixel_mm: pixel spacing of the frames; the filter sizes are set in mm.
        reference_angle_deg: default reference insertion angle (None: estimate it per frame).
        mode: ``"fast"`` or ``"faithful"``; overrides ``cfg.mode``.
    """

    def __init__(self, cfg: LocalizerConfig | None = None, *, pixel_mm: float = 0.08,
                 reference_angle_deg: float | None = None, mode: str | None = None) -> None:
        self.cfg = cfg or LocalizerConfig()
        self.mode = mode or self.cfg.mode
        if self.mode not in ("fast", "faithful"):
            raise ValueError(f"mode={self.mode!r}: expected 'fast' or 'faithful'")
        if not (np.isfinite(pixel_mm) and pixel_mm > 0):
            raise ValueError(f"pixel_mm={pixel_mm!r}: expected a positive number")
        self.pixel_mm = float(pixel_mm)
        self.reference_angle_deg = self._check_angle(reference_angle_deg)
        self.kernel_px = _odd(self.cfg.gabor_ksize_mm / self.pixel_mm)

    @staticmethod
    def _check_angle(angle: float | None) -> float | None:
        if angle is None:
            return None
        if not isinstance(angle, int | float | np.floating | np.integer) or not np.isfinite(angle):
            raise ValueError(f"reference_angle_deg={angle!r}: expected a finite number or None")
        return float(angle)

    # ------------------------------------------------------------------ public API

    def start(self, image: np.ndarray, reference_angle_deg: float | None = None,
              prior: LocalizationResult | None = None) -> FrameState:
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
        return FrameState(raw=image, reference_angle_deg=ref, prior=prior)

    def steps(self) -> list[tuple[str, Callable[[FrameState], None]]]:
        """The twelve steps of Table I, in order, as (name, callable(state))."""
        return [(name, getattr(self, f"_{name}")) for name in STEP_NAMES]

    def localize(self, image: np.ndarray, reference_angle_deg: float | None = None,
                 prior: LocalizationResult | None = None) -> LocalizationResult:
        """Run all steps on one frame, timing each (ms) into ``result.step_ms``.

        ``prior``: the previous frame's result (fast mode searches near its axis first).
        """
        state = self.start(image, reference_angle_deg, prior)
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
        )

    # ------------------------------------------------------------------ helpers

    @property
    def _fast(self) -> bool:
        return self.mode == "fast"

    def _prior_ok(self, st: FrameState) -> bool:
        pr = st.prior
        return (self._fast and pr is not None and pr.detected and pr.axis_point_px is not None
                and pr.axis_direction is not None)

    def _median(self, img: np.ndarray, scale: int) -> np.ndarray:
        k = self.cfg.fast_median_ksize_px if self._fast else self.cfg.median_ksize_px
        return cv2.medianBlur(img, _odd(k // scale) if scale > 1 else k)  # never wider

    def _binarize(self, st: FrameState) -> None:
        st.img = cv2.threshold(st.img, st.threshold, 1, cv2.THRESH_BINARY)[1]  # img > threshold

    def _valid_mask(self, shape: tuple[int, int], scale: int) -> np.ndarray:
        """Pixels the line fit may use: not the frame-edge band, not the near field."""
        return frame_mask(tuple(shape), self.cfg, self.pixel_mm * scale)

    # ------------------------------------------------------------------ stage 1

    def _image_read(self, st: FrameState) -> None:
        img = as_grey(st.raw, keep_u8=self._fast)
        h, w = img.shape
        if min(h, w) < self.kernel_px:
            st.reason = f"image {h}x{w} px is smaller than the Gabor kernel ({self.kernel_px} px)"
            return
        lo, hi, _, _ = cv2.minMaxLoc(img)
        if hi - lo <= 1e-9 * max(1.0, abs(hi)):
            st.reason = "constant image: no needle"
            return
        st.image = img
        f = self.cfg.fast_scale if self._fast else 1
        f = f if min(h, w) // f >= _odd(self.cfg.gabor_ksize_mm / (self.pixel_mm * f)) else 1
        st.scale = f
        work = img if f == 1 else cv2.resize(img, (w // f, h // f), interpolation=cv2.INTER_AREA)
        st.work = work.astype(np.float32, copy=False)
        st.work_m = np.array([[f, 0.0, (f - 1) / 2.0], [0.0, f, (f - 1) / 2.0]])

    def _gabor_1(self, st: FrameState) -> None:
        if st.reason:
            return
        if st.reference_angle_deg is not None:
            st.angle_deg = st.reference_angle_deg
        elif self._prior_ok(st) and st.prior.angle_deg is not None:
            st.angle_deg = st.prior.angle_deg
        else:
            st.angle_deg = bank_orientation(st.image, self.cfg, self.pixel_mm)
        if not (self._prior_ok(st) and self._band_gabor(st)):
            self._frame_gabor(st)

    def _frame_gabor(self, st: FrameState) -> None:
        """Stage-1 Gabor on the whole (downscaled) frame."""
        st.band, st.work_angle_deg = False, st.angle_deg
        st.work_m = np.array([[st.scale, 0.0, (st.scale - 1) / 2.0],
                              [0.0, st.scale, (st.scale - 1) / 2.0]])
        if self._fast:
            ker = gabor_kernel(self.cfg, st.angle_deg, self.pixel_mm * st.scale,
                               self.cfg.fast_gabor_ksize_mm)
            st.img = gabor_response_direct(st.work, ker)
        else:
            st.img = gabor_response(st.work, gabor_kernel(self.cfg, st.angle_deg, self.pixel_mm))
        st.mask = self._valid_mask(st.img.shape, st.scale)

    def _band_gabor(self, st: FrameState) -> bool:
        """Stage-1 Gabor in the strip along the prior's axis; False when there is no band.

        The strip (stage-1 resolution, columns along the prior's axis across the whole frame,
        rows across it) makes the needle horizontal, so the Gabor is the separable 0-deg one.
        """
        cfg, pr, f = self.cfg, st.prior, st.scale
        d = np.asarray(pr.axis_direction, float)
        d = d / max(float(np.hypot(*d)), 1e-12)
        band_deg = float(np.rad2deg(np.arctan2(d[1], d[0])))
        if angle_diff(band_deg, st.angle_deg % 180.0) > cfg.angle_window_deg:
            return False  # the prior disagrees with the reference: not this needle's axis
        k = _odd(cfg.fast_gabor_ksize_mm / (self.pixel_mm * f))
        maps = band_maps(np.asarray(pr.axis_point_px, float), d, st.image.shape,
                         cfg.prior_window_mm / self.pixel_mm, k // 2 + 1, f,
                         cfg.min_length_mm / self.pixel_mm)
        if maps is None:
            return False
        to_full, to_work, size, pad = maps
        flags = cv2.WARP_INVERSE_MAP
        strip = cv2.warpAffine(st.work, to_work, size, flags=cv2.INTER_LINEAR | flags,
                               borderMode=cv2.BORDER_REPLICATE)
        mask = cv2.warpAffine(np.asarray(self._valid_mask(st.work.shape, f)), to_work, size,
                              flags=cv2.INTER_NEAREST | flags, borderMode=cv2.BORDER_CONSTANT)
        mask[:pad], mask[size[1] - pad:] = 0, 0  # only within prior_window_mm of the axis
        resp = gabor_response_0(strip, cfg, self.pixel_mm * f, cfg.fast_gabor_ksize_mm)
        st.img = cv2.multiply(resp, mask, dtype=cv2.CV_32F)
        st.band, st.mask, st.work_m = True, mask, to_full
        st.work_angle_deg = st.angle_deg - band_deg
        return True

    def _median_step(self, st: FrameState, scale: int) -> None:
        if st.reason:
            return
        u8 = to_u8(st.img)
        if u8 is None:
            st.reason = "no oriented structure (flat Gabor response)"
            return
        sub = st.img[::3, ::3]
        positive = sub[sub > 0]  # the speckle's typical response, in the uint8 units
        st.background = float(np.median(positive)) * 255.0 / float(st.img.max())
        st.img = st.med = self._median(u8, scale)

    def _median_1(self, st: FrameState) -> None:
        self._median_step(st, st.scale)

    def _otsu(self, st: FrameState) -> None:
        if st.reason:
            return
        st.hist = histogram(st.img)
        st.otsu = otsu_threshold(st.hist)
        if st.otsu <= 0:
            st.reason = "no oriented structure (empty Otsu split)"

    _otsu_1 = _otsu

    def _tuning_1(self, st: FrameState) -> None:
        if st.reason:
            return
        st.threshold = tuned_alpha(st.hist, st.otsu, self.cfg.alpha_range) * st.otsu
        self._binarize(st)

    def _erosion_1(self, st: FrameState) -> None:
        if st.reason:
            return
        st.img = cv2.erode(st.img, line_element(st.work_angle_deg))
        np.multiply(st.img, st.mask, out=st.img)

    def _ransac_1(self, st: FrameState) -> None:
        if st.reason:
            return
        fit = self._fit_stage_1(st)
        if fit is None and st.band:  # the needle left the prior's band: search the frame
            reason = st.reason
            st.reason = ""
            for step in (self._frame_gabor, self._median_1, self._otsu_1, self._tuning_1,
                         self._erosion_1):
                step(st)
            fit = None if st.reason else self._fit_stage_1(st)
            st.reason = st.reason or reason
        if fit is None:
            st.reason = st.reason or "RANSAC found no needle line"
            return
        st.reason = ""
        start, direction, length = fit
        st.axis_point, st.axis_dir, st.run_length_px = start, direction, length
        st.angle_deg = float(np.rad2deg(np.arctan2(direction[1], direction[0])))
        st.out_angle_deg = st.angle_deg
        margin = self.cfg.roi_margin_mm / self.pixel_mm
        st.roi = (start - margin * direction, direction, length + 2 * margin,
                  self.cfg.roi_width_mm / self.pixel_mm)

    def _fit_stage_1(self, st: FrameState):
        """RANSAC on the stage-1 pixels (mapped to full px), as ``(start, direction, length)``."""
        cfg = self.cfg
        pix = nonzero_points(st.img)
        rng = np.random.default_rng(cfg.ransac_seed)
        if self._fast:
            cap, n_iter = cfg.fast_ransac_max_points_n, cfg.fast_ransac_iterations_n
            if len(pix) > cap:  # an even subsample keeps the needle's coverage along its length
                pix = pix[np.linspace(0, len(pix) - 1, cap).astype(int)]
        else:
            cap, n_iter = cfg.ransac_max_points_n, cfg.ransac_iterations_n
        pts = pix @ st.work_m[:, :2].T + st.work_m[:, 2]
        if not self._fast and len(pts) > cap:
            pts = pts[np.sort(rng.choice(len(pts), cap, replace=False))]
        window = cfg.angle_window_deg
        if st.reference_angle_deg is None and not self._prior_ok(st):
            window = max(window, 180.0 / cfg.bank_orientations_n)
        tol = max(cfg.ransac_inlier_px, 0.75 * st.scale)
        min_pair = 0.5 * cfg.min_length_mm / self.pixel_mm if self._fast else 0.0
        return self._fit_run(st, pts, window, tol, rng, n_iter, min_pair)

    def _orient(self, st: FrameState, direction: np.ndarray) -> np.ndarray:
        """Insertion direction: along the reference, else going deeper (+y)."""
        ref = st.reference_angle_deg
        if ref is None and self._prior_ok(st):
            ref = st.prior.angle_deg
        want = axis_direction(ref) if ref is not None else np.array([0.0, 1.0])
        return direction if direction @ want >= 0 else -direction

    def _line_contrast(self, st: FrameState, start: np.ndarray, direction: np.ndarray,
                       length: float) -> float:
        """Median filtered response along the run over the median positive Gabor response.

        Scale-free: a needle is a coherent line, tens of times the speckle's response; a chain of
        speckle blobs that RANSAC strings together is only a few times it.
        """
        med, inv = st.med, cv2.invertAffineTransform(st.work_m)
        pts = start + np.arange(0.0, length + 1e-9, st.scale)[:, None] * direction
        w = pts @ inv[:, :2].T + inv[:, 2]
        c = np.clip(np.round(w[:, 0]).astype(int), 0, med.shape[1] - 1)
        r = np.clip(np.round(w[:, 1]).astype(int), 0, med.shape[0] - 1)
        return float(np.median(med[r, c])) / max(st.background, 1e-9)

    def _fit_run(self, st: FrameState, pts: np.ndarray, window: float, tol: float,
                 rng: np.random.Generator, n_iter: int, min_pair: float):
        cfg = self.cfg
        res = ransac_line(pts, st.angle_deg % 180.0, window, n_iter, tol, rng, min_pair,
                          cfg.fast_ransac_preselect_n if self._fast else 0)
        if res is None:
            st.reason = "RANSAC found no line in the angle window"
            return None
        centre, direction, inl = res
        direction = self._orient(st, direction)
        s = (pts[inl] - centre) @ direction
        gap = max(cfg.max_gap_mm / self.pixel_mm, 1.5 * st.scale)
        s0, s1, _ = longest_run(s, gap, float(st.scale))
        if s1 - s0 < cfg.min_length_mm / self.pixel_mm:  # speckle chains are short
            st.reason = (f"no needle: line {(s1 - s0) * self.pixel_mm:.1f} mm < "
                         f"min_length_mm={cfg.min_length_mm}")
            return None
        contrast = self._line_contrast(st, centre + s0 * direction, direction, s1 - s0)
        if contrast < cfg.min_line_contrast:
            st.reason = (f"no needle: line contrast {contrast:.1f} < "
                         f"min_line_contrast={cfg.min_line_contrast}")
            return None
        st.contrast = contrast
        return centre + s0 * direction, direction, s1 - s0

    # ------------------------------------------------------------------ stage 2

    def _gabor_2(self, st: FrameState) -> None:
        if st.reason:
            return
        if self._fast:  # only the ROI, resampled to an axis-aligned strip: the needle is at 0 deg
            st.strip_pad = self.kernel_px // 2 + self.cfg.median_ksize_px
            pad, (_, _, length, width) = st.strip_pad, st.roi
            size = (int(np.ceil(length)) + 1 + 2 * pad, int(np.ceil(width)) + 1 + 2 * pad)
            strip = cv2.warpAffine(st.image, strip_matrix(st.roi, pad), size,
                                   flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_REPLICATE)
            st.img = gabor_response_0(strip, self.cfg, self.pixel_mm)
        else:
            st.img = gabor_response(st.image, gabor_kernel(self.cfg, st.angle_deg, self.pixel_mm))

    def _median_2(self, st: FrameState) -> None:
        self._median_step(st, 1)

    _otsu_2 = _otsu

    def _tuning_2(self, st: FrameState) -> None:
        if st.reason:
            return
        alpha = tuned_alpha(st.hist, st.otsu, self.cfg.alpha_range)
        st.threshold = 0.5 * (st.otsu + alpha * st.otsu)
        self._binarize(st)

    def _crop_roi(self, st: FrameState) -> tuple[np.ndarray, np.ndarray]:
        if self._fast:
            p = st.strip_pad
            return st.img[p:-p, p:-p], st.med[p:-p, p:-p]
        _, _, length, width = st.roi
        size = (int(np.ceil(length)) + 1, int(np.ceil(width)) + 1)
        m = strip_matrix(st.roi, 0)
        flags = cv2.WARP_INVERSE_MAP
        binary = cv2.warpAffine(st.img, m, size, flags=cv2.INTER_NEAREST | flags)
        med = cv2.warpAffine(st.med, m, size, flags=cv2.INTER_LINEAR | flags)
        return binary, med

    def _axis_rows(self, st: FrameState, binary: np.ndarray, med: np.ndarray) -> np.ndarray:
        """Row of the axis in each strip column: the stage-1 axis, re-fitted in fast mode."""
        centre = st.roi[3] / 2.0
        cols = np.arange(binary.shape[1], dtype=float)
        if not self._fast:
            return np.full(cols.size, centre)
        c, r = nonzero_points(binary).T
        near = np.abs(r - centre) <= 3.0 * self.cfg.tip_sigma_mm / self.pixel_mm
        if near.sum() < 10:
            return np.full(cols.size, centre)
        w = med[r[near], c[near]].astype(float) + 1.0
        slope, icpt = np.polyfit(c[near].astype(float), r[near].astype(float), 1, w=np.sqrt(w))
        return icpt + slope * cols

    def _tip_estimation(self, st: FrameState) -> None:
        if st.reason:
            return
        cfg = self.cfg
        binary, med = self._crop_roi(st)
        rows = self._axis_rows(st, binary, med)
        window = max(2, int(round(cfg.tip_window_mm / self.pixel_mm)))
        margin = cfg.roi_margin_mm / self.pixel_mm
        first = int(margin + 0.5 * st.run_length_px)  # distal half of the stage-1 run onward
        prob, end = tip_probability(binary, rows, cfg.tip_sigma_mm / self.pixel_mm, window, first)
        if not prob.any():
            st.reason = "no needle pixels in the ROI after stage 2"
            return
        u_best = int(np.unravel_index(np.argmax(prob), prob.shape)[1])
        st.confidence = float(end[u_best]) * min(1.0, st.contrast / (2 * cfg.min_line_contrast))
        if st.confidence < cfg.min_confidence:
            st.reason = (f"no clear needle end (confidence {st.confidence:.2f} < "
                         f"min_confidence={cfg.min_confidence})")
            return
        ri = np.clip(np.round(rows).astype(int), 1, med.shape[0] - 2)
        cols = np.arange(med.shape[1])
        profile = np.max([med[ri + k, cols] for k in (-1, 0, 1)], axis=0).astype(float)
        u_tip = level_crossing(profile, u_best, window, cfg.tip_level)
        m = strip_matrix(st.roi, 0)
        row_tip = np.interp(u_tip, cols, rows)
        st.tip_px = m @ np.array([u_tip, row_tip, 1.0]) + self._wall_shift(m)
        if self._fast:  # the re-fitted axis gives the angle and the axis
            p0, p1 = m @ np.array([0.0, rows[0], 1.0]), m @ np.array([cols[-1], rows[-1], 1.0])
            d = (p1 - p0) / max(np.linalg.norm(p1 - p0), 1e-9)
            st.axis_dir = d
            st.out_angle_deg = float(np.rad2deg(np.arctan2(d[1], d[0])))
        st.axis_point = st.axis_point + self._wall_shift(m)

    def _wall_shift(self, m: np.ndarray) -> np.ndarray:
        """From the bright front wall to the needle's axis: ``wall_offset_mm`` away from the probe.

        The echo comes from the wall facing the transducer, half a diameter above the axis.
        """
        n = m[:, 1]  # the strip's across-axis direction in the image
        n = n if n[1] >= 0 else -n
        return n * (self.cfg.wall_offset_mm / self.pixel_mm)
