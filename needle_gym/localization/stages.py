"""The twelve steps of the two-stage Gabor localizer (Table I) and their helpers.

:class:`LocalizerStages` is the step half of :class:`.localizer.Localizer`: stage 1
(``_image_read`` .. ``_ransac_1``: the needle axis and ROI) and stage 2 (``_gabor_2`` ..
``_tip_estimation``: the tip), each a method mutating only the :class:`FrameState` it is given.
It is a mixin with no state of its own; ``Localizer`` supplies the configuration and the public
API. Kept separate so that the API reads on its own and the image processing has room.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from needle_gym.config import LocalizerConfig
from needle_gym.geometry import axis_direction
from needle_gym.localization.ops import (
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
    line_element,
    longest_run,
    nonzero_points,
    odd_size,
    otsu_threshold,
    ransac_line,
    strip_matrix,
    tip_probability,
    to_u8,
    tuned_alpha,
)
from needle_gym.localization.scan_area import (
    data_mask,
    find_scan_area,
    fit_mask,
    given_area,
    whole_frame,
)
from needle_gym.localization.shaft_steps import ShaftSteps
from needle_gym.localization.types import FrameState

BRIGHT_REGION_RATIO = 3.0  # beside the run this many times the frame's response: a bright region
DOMINANT_FRACTION = 0.5  # there a needle's response is at least this of the frame's strongest
# the probe's side unknown, the quieter side of a line counts when the line is this dominant
# (needles in water frames 0.66-0.96 of the frame's strongest, a bead's speckle chain 0.50-0.54)
UNKNOWN_SIDE_DOMINANT = 0.65


class LocalizerStages(ShaftSteps):
    """The steps over a :class:`FrameState`; mixed into ``Localizer``, which sets the fields."""

    cfg: LocalizerConfig
    mode: str
    pixel_mm: float
    kernel_px: int
    scan_rect: tuple[int, int, int, int] | None
    probe_side: str | None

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
        return cv2.medianBlur(img, odd_size(k // scale) if scale > 1 else k)  # never wider

    def _binarize(self, st: FrameState) -> None:
        st.img = cv2.threshold(st.img, st.threshold, 1, cv2.THRESH_BINARY)[1]  # img > threshold

    def _valid_mask(self, st: FrameState, shape: tuple[int, int], scale: int) -> np.ndarray:
        """Pixels the line fit may use: the scan area's inner part, not the frame-edge band,
        not the near field below the scan area's top."""
        if st.scan is None or st.scan.source == "frame":
            return frame_mask(tuple(shape), self.cfg, self.pixel_mm * scale)
        b = int(np.ceil(self.cfg.border_mm / self.pixel_mm))
        near = int(np.ceil(self.cfg.near_field_mm / self.pixel_mm))
        return fit_mask(tuple(shape), st.scan, scale, b, near)

    def _scan_area(self, st: FrameState, img: np.ndarray) -> None:
        """The scan area: the one given (``scan_rect``), else the prior's (fast mode, a frame of
        the same size: the same scanner's next frame), else found in the frame."""
        shrink = self.kernel_px // 2 + int(np.ceil(self.cfg.border_mm / self.pixel_mm))
        if self.scan_rect is None:
            pr = st.prior.scan_area if self._prior_ok(st) else None
            same = pr is not None and pr.frame == img.shape and pr.source != "given"
            st.scan = pr if same else find_scan_area(img, self.pixel_mm, shrink)
        else:
            try:
                st.scan = given_area(self.scan_rect, img.shape, shrink)
            except ValueError as exc:
                st.scan, st.reason = whole_frame(img.shape), str(exc)
        if self.probe_side is not None:  # given: it overrides what the scan area suggests
            st.scan = replace(st.scan, probe_bottom=self.probe_side == "bottom")
        st.probe_bottom = st.scan.probe_bottom

    def _mask_response(self, st: FrameState, scale: int) -> None:
        """Zero the filter response outside the scan area's inner part (margins, edges)."""
        dm = data_mask(st.img.shape, st.scan, scale)
        if dm is not None:
            st.img *= dm

    # ------------------------------------------------------------------ stage 1

    def _stage_1_scale(self) -> int:
        """Fast mode's stage-1 downscale: ``fast_scale``, less for coarse pixels."""
        if not self._fast:
            return 1
        return max(1, min(self.cfg.fast_scale, int(self.cfg.fast_max_pixel_mm / self.pixel_mm
                                                   + 1e-9)))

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
        self._scan_area(st, img)
        if st.reason:
            return
        f = self._stage_1_scale()
        f = f if min(h, w) // f >= odd_size(self.cfg.gabor_ksize_mm / (self.pixel_mm * f)) else 1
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
            st.angle_deg = bank_orientation(st.image, self.cfg, self.pixel_mm,
                                            lambda shape, f: self._valid_mask(st, shape, f),
                                            self.cfg.max_steepness_deg)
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
        self._mask_response(st, st.scale)
        st.mask = self._valid_mask(st, st.img.shape, st.scale)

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
        k = odd_size(cfg.fast_gabor_ksize_mm / (self.pixel_mm * f))
        maps = band_maps(np.asarray(pr.axis_point_px, float), d, st.image.shape,
                         cfg.prior_window_mm / self.pixel_mm, k // 2 + 1, f,
                         cfg.min_length_mm / self.pixel_mm)
        if maps is None:
            return False
        to_full, to_work, size, pad = maps
        flags = cv2.WARP_INVERSE_MAP
        strip = cv2.warpAffine(st.work, to_work, size, flags=cv2.INTER_LINEAR | flags,
                               borderMode=cv2.BORDER_REPLICATE)
        mask = cv2.warpAffine(np.asarray(self._valid_mask(st, st.work.shape, f)), to_work, size,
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
        min_pair = 0.5 * self._shortest_mm(st) / self.pixel_mm if self._fast else 0.0
        return self._fit_run(st, pts, window, tol, rng, n_iter, min_pair)

    def _shortest_mm(self, st: FrameState) -> float:
        """The shortest line this frame may accept anywhere: ``entry_min_length_mm`` when the
        planned entry is known and the option is on, else ``min_length_mm``."""
        cfg = self.cfg
        if st.entry_px is not None and 0.0 < cfg.entry_min_length_mm < cfg.min_length_mm:
            return cfg.entry_min_length_mm
        return cfg.min_length_mm

    def _min_length_px(self, st: FrameState, start: np.ndarray) -> float:
        """The shortest run accepted from ``start``: a short needle is a short line that
        begins where the robot entered, a speckle chain of that length begins anywhere."""
        cfg = self.cfg
        shortest = self._shortest_mm(st)
        if shortest < cfg.min_length_mm and np.hypot(*(start - st.entry_px)) \
                <= cfg.entry_tolerance_mm / self.pixel_mm:  # fmt: skip
            return shortest / self.pixel_mm
        return cfg.min_length_mm / self.pixel_mm

    def _orient(self, st: FrameState, direction: np.ndarray) -> np.ndarray:
        """Insertion direction: along the reference, else going deeper (away from the probe:
        +y, or -y when the probe is at the bottom)."""
        ref = st.reference_angle_deg
        if ref is None and self._prior_ok(st):
            ref = st.prior.angle_deg
        deeper = np.array([0.0, -1.0 if st.probe_bottom else 1.0])
        want = axis_direction(ref) if ref is not None else deeper
        return direction if direction @ want >= 0 else -direction

    def _line_contrast(self, st: FrameState, start: np.ndarray, direction: np.ndarray,
                       length: float) -> float:
        """Median filtered response along the run over the median positive Gabor response, or
        over the median positive filtered response beside the run when that is several times
        higher (a bright region in a dark frame).

        Scale-free: a needle is a coherent line, tens of times the speckle's response; a chain of
        speckle blobs that RANSAC strings together is only a few times it. Beside: on lines a
        quarter and half the ROI's width toward the probe (above a shaft: no comet tail), so
        that a chain inside a bright region of a dark frame (a water tank's bead) is measured
        against that region's speckle, not against the dark; with the probe's side unknown, on
        the upper side, or the quieter side for a line at least :data:`UNKNOWN_SIDE_DOMINANT`
        of the frame's strongest response (a flipped frame's needle). There the line must also
        be the frame's dominant oriented structure (its median response at least
        :data:`DOMINANT_FRACTION` of the frame's strongest: a needle's specular echo is, a chain
        of the region's speckle blobs is not); -1 when it is not.
        """
        med, inv = st.med, cv2.invertAffineTransform(st.work_m)
        pts = start + np.arange(0.0, length + 1e-9, st.scale)[:, None] * direction
        w = pts @ inv[:, :2].T + inv[:, 2]
        c = np.clip(np.round(w[:, 0]).astype(int), 0, med.shape[1] - 1)
        r = np.clip(np.round(w[:, 1]).astype(int), 0, med.shape[0] - 1)
        levels = self._beside_levels(st, pts)  # the probe's side, or (unknown) up and down
        run, bright = float(np.median(med[r, c])), BRIGHT_REGION_RATIO * st.background
        if max(levels) <= bright:
            return run / max(st.background, 1e-9)
        dominance = run / max(float(med.max()), 1e-9)
        if dominance < DOMINANT_FRACTION:  # a chain of the region's speckle
            return -1.0
        contrasts = [run / max(v if v > bright else st.background, 1e-9) for v in levels]
        # the probe's side unknown: a frame flipped up/down has the comet tail above the shaft,
        # so a line dominant enough is measured on its quieter side
        if dominance >= UNKNOWN_SIDE_DOMINANT:
            return max(contrasts)
        return contrasts[0]

    def _fit_run(self, st: FrameState, pts: np.ndarray, window: float, tol: float,
                 rng: np.random.Generator, n_iter: int, min_pair: float):
        cfg = self.cfg
        res = ransac_line(pts, st.angle_deg % 180.0, window, n_iter, tol, rng, min_pair,
                          cfg.fast_ransac_preselect_n if self._fast else 0)
        if res is None:
            st.reason = "RANSAC found no line in the angle window"
            return None
        centre, direction, inl = res
        if self._too_steep(st, direction):
            return None
        direction = self._orient(st, direction)
        s = (pts[inl] - centre) @ direction
        gap = max(cfg.max_gap_mm / self.pixel_mm, 1.5 * st.scale)
        s0, s1, _ = longest_run(s, gap, float(st.scale))
        shortest = self._min_length_px(st, centre + s0 * direction)
        if s1 - s0 < shortest:  # speckle chains are short
            what = "min_length_mm" if shortest * self.pixel_mm >= cfg.min_length_mm - 1e-9 \
                else "entry_min_length_mm"  # fmt: skip
            st.reason = (f"no needle: line {(s1 - s0) * self.pixel_mm:.1f} mm < "
                         f"{what}={shortest * self.pixel_mm:g}")
            return None
        contrast = self._line_contrast(st, centre + s0 * direction, direction, s1 - s0)
        if contrast < 0.0:
            st.reason = (f"no needle: the line lies in a bright region and its response is "
                         f"under {DOMINANT_FRACTION} of the frame's strongest")
            return None
        # a run shorter than min_length_mm has fewer samples in its median, so a speckle chain
        # that short reaches a given contrast more often: the entry rule asks for more
        short = s1 - s0 < cfg.min_length_mm / self.pixel_mm
        need, what = cfg.min_line_contrast, "min_line_contrast"
        if short and cfg.entry_min_line_contrast > need:
            need, what = cfg.entry_min_line_contrast, "entry_min_line_contrast"
        if contrast < need:
            st.reason = f"no needle: line contrast {contrast:.1f} < {what}={need}"
            return None
        st.contrast = contrast
        s0, s1 = self._whole_shaft(st, centre, direction, s0, s1, gap)
        if self._free_direction(st):
            direction, s0, s1 = self._entry_first(st, centre, direction, s0, s1)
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
            st.raw_strip = strip
            dm = data_mask(st.image.shape, st.scan, 1)
            if dm is not None:
                st.img *= cv2.warpAffine(dm, strip_matrix(st.roi, pad), size,
                                         flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP)
        else:
            st.img = gabor_response(st.image, gabor_kernel(self.cfg, st.angle_deg, self.pixel_mm))
            self._mask_response(st, 1)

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
        u_best = self._best_end(st, prob, end, int(margin + st.run_length_px) + window)
        st.confidence = float(end[u_best]) * self._contrast_factor(st)
        if st.confidence < cfg.min_confidence:
            st.reason = (f"no clear needle end (confidence {st.confidence:.2f} < "
                         f"min_confidence={cfg.min_confidence})")
            return
        u_tip = self._tip_column(st, rows, med, u_best, window)
        cols = np.arange(med.shape[1])
        m = strip_matrix(st.roi, 0)
        row_tip = np.interp(u_tip, cols, rows)
        st.tip_px = m @ np.array([u_tip, row_tip, 1.0]) + self._wall_shift(st, m)
        if not st.scan.contains(st.tip_px):
            x, y, w, h = st.scan.inner
            st.reason = (f"tip ({st.tip_px[0]:.0f}, {st.tip_px[1]:.0f}) px is outside the scan "
                         f"area's inner part x,y,w,h={x},{y},{w},{h}")
            st.tip_px = None
            return
        if self._fast:  # the re-fitted axis gives the angle and the axis
            p0, p1 = m @ np.array([0.0, rows[0], 1.0]), m @ np.array([cols[-1], rows[-1], 1.0])
            d = (p1 - p0) / max(np.linalg.norm(p1 - p0), 1e-9)
            st.axis_dir = d
            st.out_angle_deg = float(np.rad2deg(np.arctan2(d[1], d[0])))
        st.axis_point = st.axis_point + self._wall_shift(st, m)

    def _contrast_factor(self, st: FrameState) -> float:
        """How much of the end score the line's contrast lets through into the confidence."""
        return min(1.0, st.contrast / (2 * self.cfg.min_line_contrast))

    def _best_end(self, st: FrameState, prob: np.ndarray, end: np.ndarray, last: int) -> int:
        """The strip column of the most probable tip, preferring ends near stage 1's.

        Ties in the end score go to the deepest end, so a fragment of speckle on the axis past the
        tip (a dim, steep needle) can win over the shaft's own end; stage 1's line ends near the
        tip. An end within a window past it is taken when its end score alone would pass
        ``min_confidence`` (a faint one may then still be reported as not detected: better than
        a confident tip millimetres off); otherwise (stage 1 stopped short) the most probable end
        anywhere.
        """
        near = end[:last + 1]
        if near.size and near.max() >= self.cfg.min_confidence:
            prob = prob[:, :last + 1]
        return int(np.unravel_index(np.argmax(prob), prob.shape)[1])

    def _wall_shift(self, st: FrameState, m: np.ndarray) -> np.ndarray:
        """From the bright front wall to the needle's axis: ``wall_offset_mm`` away from the probe
        (down, or up when the probe is at the bottom).

        The echo comes from the wall facing the transducer, half a diameter above the axis.
        """
        n = m[:, 1]  # the strip's across-axis direction in the image
        n = n if (n[1] >= 0) != bool(st.probe_bottom) else -n
        return n * (self.cfg.wall_offset_mm / self.pixel_mm)
