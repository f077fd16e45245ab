"""The target in the B-mode frame: a dark lesion (tissue media) or a bright bead (fluid media).

:class:`TargetDetector` finds one disk of about the expected radius in a uint8 frame:

1. the frame is area-averaged down to about ``work_pixel_mm`` (the speckle averages out over a
   few cells per work pixel, and the search is cheap);
2. a matched filter, the mean over a disk of the expected radius against the mean over a ring
   around it (out to ``surround_frac`` radii), gives the contrast everywhere; its best local
   extrema (dark or bright by the polarity) are the candidates, near the prior when one is given;
3. each candidate's surround is taken robustly, the median of eight sectors of the ring, so that
   the needle's bright echo or its shadow on one side does not make or break a target; the
   contrast must beat ``min_contrast_grey`` and its speckle noise ``min_snr`` times;
4. the centre is refined to a fraction of a work pixel by the intensity moments of the soft
   mask ``(surround - pixel) / (surround - disk)`` (dark) inside 1.2 radii, and the radius is
   that mask's area; a radius outside ``radius_range_frac`` of the expected one is no target.

Every problem gives a :class:`TargetDetection` with ``detected=False`` and a ``reason``: an
empty, constant, non-2D or too small frame, no candidate near the prior, too little contrast
(e.g. the target out of the image), a wrong size. :class:`TargetTracker` smooths the detections
over frames (constant position, a chi-square gate, a restart after repeated gated detections).

    det = TargetDetector.for_config(cfg)                  # polarity and pixel from the config
    tracker = TargetTracker(cfg.target_detector, cfg.dt_s)
    d = det.detect(frame, prior_mm=tracker.position_mm, expected_radius_mm=3.0)
    est = tracker.step(d.centre_mm if d.detected else None)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from needle_gym.config import POLARITIES, SimConfig, TargetDetectorConfig

SECTORS_N = 8  # sectors of the surround ring (its median is the robust surround level)
CANDIDATES_N = 6  # best matched-filter extrema scored robustly
MIN_WORK_RADIUS_PX = 3.0  # the work scale keeps the disk at least this many work pixels wide
REFINE_RADIUS_FRAC = 1.2  # the moments are taken inside this many radii of the centre
REFINE_ITERATIONS = 2
NOISE_FLOOR_GREY = 1.0  # speckle noise never taken below this (a noiseless fluid background)
MAX_ELONGATION = 1.6  # axis ratio of the soft mask's moments above which it is no disk
DARK_CLIP_PERCENTILE = 90.0  # dark targets: brighter work pixels (the needle) clipped to this


@dataclass(frozen=True)
class TargetDetection:
    """One frame's target: centre (x, y) in image mm and px (col, row), radius, contrast.

    ``confidence`` is in [0, 1] (the SNR against twice ``min_snr``); ``contrast_grey`` is the
    surround minus the disk (dark) or the disk minus the surround (bright), in grey levels;
    ``reason`` says why not when ``detected`` is False (empty when detected).
    """

    detected: bool
    centre_mm: np.ndarray | None
    centre_px: np.ndarray | None
    radius_mm: float | None
    confidence: float
    contrast_grey: float
    snr: float
    reason: str


def _missed(reason: str, contrast: float = 0.0, snr: float = 0.0) -> TargetDetection:
    return TargetDetection(False, None, None, None, 0.0, float(contrast), float(snr), reason)


def _as_grey(frame: object) -> tuple[np.ndarray | None, str]:
    """A float32 (H, W) grey image of a 2D, (H, W, 1), RGB or RGBA array; or None and why."""
    if not isinstance(frame, np.ndarray):
        return None, f"not an image array ({type(frame).__name__})"
    img = frame
    if img.ndim == 3 and img.shape[2] in (1, 3, 4):
        img = img[..., 0] if img.shape[2] == 1 else img[..., :3].mean(axis=2)
    if img.ndim != 2:
        return None, f"not a 2D frame (shape {frame.shape})"
    if img.size == 0:
        return None, "empty frame"
    if not np.issubdtype(img.dtype, np.number) or np.issubdtype(img.dtype, np.complexfloating):
        return None, f"not a numeric frame (dtype {img.dtype})"
    img = img.astype(np.float32)
    if not np.isfinite(img).all():
        return None, "frame contains NaN or inf"
    return img, ""


def _disk(radius: float) -> np.ndarray:
    """A float32 disk kernel (ones inside ``radius``), side ``2 ceil(radius) + 1``."""
    half = int(math.ceil(radius))
    y, x = np.mgrid[-half:half + 1, -half:half + 1]
    return (np.hypot(x, y) <= radius).astype(np.float32)


def _distance_to_segment(x: np.ndarray, y: np.ndarray, a: np.ndarray, b: np.ndarray
                         ) -> np.ndarray:
    """Distance of the points (x, y) to the segment from ``a`` to ``b``."""
    d = b - a
    t = np.clip(((x - a[0]) * d[0] + (y - a[1]) * d[1]) / max(float(d @ d), 1e-12), 0.0, 1.0)
    return np.hypot(x - (a[0] + t * d[0]), y - (a[1] + t * d[1]))


class TargetDetector:
    """Finds the target disk in a frame (see the module docstring).

    Args:
        cfg: the detector's settings (defaults if None).
        pixel_mm: the frame's pixel spacing (mm/px).
        polarity: ``"dark"`` (a hypoechoic lesion) or ``"bright"`` (a bead in a fluid).
    """

    def __init__(self, cfg: TargetDetectorConfig | None = None, pixel_mm: float = 0.08,
                 polarity: str = "dark") -> None:
        if not (math.isfinite(pixel_mm) and pixel_mm > 0):
            raise ValueError(f"pixel_mm={pixel_mm!r}: expected a positive number")
        if polarity not in POLARITIES:
            raise ValueError(f"polarity={polarity!r}: expected one of {', '.join(POLARITIES)}")
        self.cfg = cfg or TargetDetectorConfig()
        self.pixel_mm = float(pixel_mm)
        self.polarity = polarity
        self._sign = 1.0 if polarity == "dark" else -1.0  # contrast = sign * (ring - disk)

    @classmethod
    def for_config(cls, cfg: SimConfig) -> TargetDetector:
        """The detector of a medium: bright where the config draws a bead, else dark."""
        bright = cfg.ultrasound.bead_density_per_mm2 > 0.0
        return cls(cfg.target_detector, cfg.geometry.pixel_mm, "bright" if bright else "dark")

    # ------------------------------------------------------------------ detect

    def detect(self, frame_u8: np.ndarray, prior_mm: np.ndarray | None = None,
               expected_radius_mm: float | None = None,
               needle_mm: tuple[np.ndarray, np.ndarray] | None = None) -> TargetDetection:
        """The target in one frame, or a clear "not detected" with its reason.

        Args:
            frame_u8: the B-mode frame, uint8 (H, W) (also (H, W, 1), RGB or any numbers).
            prior_mm: where the target is expected (x, y mm); centres are searched only within
                ``search_radius_mm`` of it. None: the whole frame.
            expected_radius_mm: the target's radius; None: ``default_radius_mm``.
            needle_mm: the needle as a segment (entry, tip) in mm, if known: no centre is taken
                within the target's radius plus ``needle_exclusion_mm`` of it, where the
                needle's echo, reverberation and comet tail look like a target; and when the
                prior itself lies that near the needle (the needle has reached the target, and
                its echo hides it) the answer is "not detected", so that a tracker holds on.

        Raises:
            ValueError: a non-positive or non-finite expected radius, or a malformed prior.
        """
        r_mm = self.cfg.default_radius_mm if expected_radius_mm is None else expected_radius_mm
        if not (isinstance(r_mm, int | float) and math.isfinite(r_mm) and r_mm > 0):
            raise ValueError(f"expected_radius_mm={expected_radius_mm!r}: expected a number > 0")
        prior = None
        if prior_mm is not None:
            prior = np.asarray(prior_mm, dtype=float).reshape(-1)
            if prior.shape != (2,) or not np.isfinite(prior).all():
                raise ValueError(f"prior_mm={prior_mm!r}: expected 2 finite numbers (x, y mm)")
        img, why = _as_grey(frame_u8)
        if img is None:
            return _missed(why)
        clear_mm = r_mm + self.cfg.needle_exclusion_mm
        if needle_mm is not None and prior is not None and self.covers(prior, r_mm, needle_mm):
            return _missed("the needle covers the target (its echo hides it)")
        r_px = r_mm / self.pixel_mm
        s = max(1, min(round(self.cfg.work_pixel_mm / self.pixel_mm),
                       int(r_px // MIN_WORK_RADIUS_PX)))
        h, w = img.shape[0] // s, img.shape[1] // s
        r = r_px / s  # the radius in work pixels
        outer = r * self.cfg.surround_frac
        if min(h, w) < 2 * int(math.ceil(r)) + 1:
            return _missed(f"frame {img.shape[1]}x{img.shape[0]} px too small for a target of "
                           f"radius {r_mm:g} mm")
        if float(img.max()) == float(img.min()):
            return _missed("constant frame (no contrast)")
        # with a prior only its neighbourhood is searched: crop it (on the work grid) first
        origin_px = np.zeros(2)
        if prior is not None:
            x0, y0, x1, y1 = self._window(prior, r_px * self.cfg.surround_frac, s, img.shape)
            img, origin_px = img[y0:y1, x0:x1], np.array([x0, y0], float)
            h, w = img.shape[0] // s, img.shape[1] // s
            if min(h, w) < 2 * int(math.ceil(r)) + 1:
                return _missed("the prior is too far outside the frame")
        work = cv2.resize(img[:h * s, :w * s], (w, h), interpolation=cv2.INTER_AREA)
        # work pixel i holds full pixels i s .. i s + s - 1: its centre is (i + 0.5) s - 0.5
        reach = self.cfg.search_radius_mm / (s * self.pixel_mm)
        near = None
        if prior is not None:
            near = (((prior / self.pixel_mm - origin_px) + 0.5) / s - 0.5, reach)
        avoid = None
        if needle_mm is not None:
            ends = (np.asarray(needle_mm, dtype=float) / self.pixel_mm - origin_px + 0.5) / s - 0.5
            avoid = (ends, clear_mm / (s * self.pixel_mm))
        cands = self._candidates(work, r, outer, near, avoid)
        if not cands:
            return _missed("no place for the target near the prior" if prior is not None
                           else "no place for the target in the frame")
        tried = [self._try(work, c, r, outer) for c in cands]
        hits = [t for t in tried if t[0].detected]
        if not hits:  # the reason of the strongest candidate
            return max(tried, key=lambda t: t[1])[0]
        (det, _, centre, radius) = max(hits, key=lambda t: t[1])  # the strongest contrast
        centre_px = (centre + 0.5) * s - 0.5 + origin_px  # work pixel centres -> frame pixels
        return TargetDetection(True, centre_px * self.pixel_mm, centre_px,
                               float(radius * s * self.pixel_mm), det.confidence,
                               det.contrast_grey, det.snr, "")

    def covers(self, prior_mm: np.ndarray, radius_mm: float,
               needle_mm: tuple[np.ndarray, np.ndarray]) -> bool:
        """Whether the needle (entry, tip in mm) lies within the target's radius plus
        ``needle_exclusion_mm`` of the prior: then :meth:`detect` answers "not detected"."""
        (a_x, a_y), (b_x, b_y) = (np.asarray(p, dtype=float).tolist() for p in needle_mm)
        x, y = np.asarray(prior_mm, dtype=float).tolist()
        # _distance_to_segment on floats (every frame asks; numpy's per-call cost is most of
        # it); tests/test_target.py::
        # test_the_needle_covers_a_target_within_its_radius_plus_the_exclusion checks it
        d_x, d_y = b_x - a_x, b_y - a_y
        t = ((x - a_x) * d_x + (y - a_y) * d_y) / max(d_x * d_x + d_y * d_y, 1e-12)
        t = min(max(t, 0.0), 1.0)
        distance = math.hypot(x - (a_x + t * d_x), y - (a_y + t * d_y))
        return distance <= radius_mm + self.cfg.needle_exclusion_mm

    def _window(self, prior_mm: np.ndarray, outer_px: float, s: int,
                shape: tuple[int, ...]) -> tuple[int, int, int, int]:
        """The frame's pixels a search near the prior can use: the reach, the target's ring and
        a margin, on multiples of the work scale ``s``; (x0, y0, x1, y1)."""
        half = self.cfg.search_radius_mm / self.pixel_mm + outer_px + 2 * s
        c = prior_mm / self.pixel_mm
        x0 = max(0, int((c[0] - half) // s) * s)
        y0 = max(0, int((c[1] - half) // s) * s)
        x1 = min(shape[1], int(math.ceil((c[0] + half) / s)) * s)
        y1 = min(shape[0], int(math.ceil((c[1] + half) / s)) * s)
        return x0, y0, max(x0, x1), max(y0, y1)

    def _try(self, work: np.ndarray, c: tuple[int, int], r: float, outer: float
             ) -> tuple[TargetDetection, float, np.ndarray | None, float]:
        """One candidate through the checks: (detection in work px, contrast, centre, radius)."""
        cfg = self.cfg
        contrast, snr, inside, ring = self._score(work, c, r, outer)
        if contrast < cfg.min_contrast_grey:
            why = (f"contrast too low ({contrast:.1f} < {cfg.min_contrast_grey:g} grey levels): "
                   "out of the image, out of plane or shadowed")
            return _missed(why, contrast, snr), contrast, None, 0.0
        if snr < cfg.min_snr:
            why = f"contrast within the speckle (snr {snr:.1f} < {cfg.min_snr:g})"
            return _missed(why, contrast, snr), contrast, None, 0.0
        centre, radius, elong = self._refine(work, np.array(c, float), r, inside, ring)
        lo, hi = cfg.radius_range_frac
        if not lo * r <= radius <= hi * r:
            why = (f"not a target of the expected size (radius {radius / r:.2f} of the expected)")
            return _missed(why, contrast, snr), contrast, None, 0.0
        if elong > MAX_ELONGATION:
            why = f"not a disk (elongation {elong:.2f} > {MAX_ELONGATION:g}): a needle or an edge"
            return _missed(why, contrast, snr), contrast, None, 0.0
        conf = float(min(1.0, snr / (2.0 * cfg.min_snr))) if cfg.min_snr > 0 else 1.0
        det = TargetDetection(True, None, None, None, conf, float(contrast), float(snr), "")
        return det, contrast, centre, radius

    # ------------------------------------------------------------------ steps

    def _candidates(self, work: np.ndarray, r: float, outer: float,
                    near: tuple[np.ndarray, float] | None,
                    avoid: tuple[np.ndarray, float] | None = None) -> list[tuple[int, int]]:
        """The best local extrema (col, row) of the plain disk-vs-ring contrast.

        ``near``: the prior (work px) and the search radius (work px), or None; ``avoid``: a
        segment's two ends (work px) and the distance from it (work px) to keep clear, or None.
        """
        h, w = work.shape
        disk_k, outer_k = _disk(r), _disk(outer)
        ring_k = outer_k.copy()
        pad = (outer_k.shape[0] - disk_k.shape[0]) // 2
        ring_k[pad:pad + disk_k.shape[0], pad:pad + disk_k.shape[1]] -= disk_k
        if self._sign > 0:  # the needle's bright echo would fill a dark disk: clip it
            work = np.minimum(work, np.float32(np.percentile(work, DARK_CLIP_PERCENTILE)))
        ones = np.ones_like(work)
        border = cv2.BORDER_CONSTANT
        disk_m = cv2.filter2D(work, -1, disk_k / disk_k.sum(), borderType=border)
        ring_s = cv2.filter2D(work, -1, ring_k, borderType=border)
        ring_n = cv2.filter2D(ones, -1, ring_k, borderType=border)
        resp = self._sign * (ring_s / np.maximum(ring_n, 1.0) - disk_m)
        # centres where the whole disk lies in the frame
        valid = np.zeros((h, w), bool)
        m = int(math.ceil(r))
        valid[m:h - m, m:w - m] = True
        rows, cols = np.mgrid[0:h, 0:w]
        if near is not None:
            (px, py), reach = near
            valid &= np.hypot(cols - px, rows - py) <= reach
        if avoid is not None:
            (a, b), clear = avoid
            valid &= _distance_to_segment(cols, rows, a, b) > clear
        if not valid.any():
            return []
        resp = np.where(valid, resp, -np.inf).astype(np.float32)
        # local maxima by dilation, then the best few
        peak = resp >= cv2.dilate(resp, _disk(max(1.0, r)).astype(np.uint8))
        ys, xs = np.nonzero(peak & valid)
        order = np.argsort(-resp[ys, xs], kind="stable")[:CANDIDATES_N]
        return [(int(xs[i]), int(ys[i])) for i in order]

    def _score(self, work: np.ndarray, c: tuple[int, int], r: float,
               outer: float) -> tuple[float, float, float, float]:
        """Robust contrast, SNR, disk and ring levels of ``c``: disk median vs median sector."""
        cx, cy = c
        half = int(math.ceil(outer))
        h, w = work.shape
        x0, x1, y0, y1 = max(0, cx - half), min(w, cx + half + 1), max(0, cy - half), min(
            h, cy + half + 1)
        patch = work[y0:y1, x0:x1]
        yy, xx = np.mgrid[y0:y1, x0:x1]
        d = np.hypot(xx - cx, yy - cy)
        in_disk = d <= r
        in_ring = (d > r) & (d <= outer)
        sector = ((np.arctan2(yy - cy, xx - cx) + math.pi) / (2 * math.pi) * SECTORS_N).astype(
            int) % SECTORS_N
        means = []
        for k in range(SECTORS_N):
            sel = patch[in_ring & (sector == k)]
            if sel.size >= 3:
                means.append(float(sel.mean()))
        inside = float(np.median(patch[in_disk]))  # the needle crossing it does not count
        if len(means) < SECTORS_N // 2:  # most of the ring off the frame
            return -math.inf, 0.0, inside, inside
        ring = float(np.median(means))
        contrast = self._sign * (ring - inside)
        ring_px = patch[in_ring]
        noise = max(NOISE_FLOOR_GREY,
                    1.4826 * float(np.median(np.abs(ring_px - np.median(ring_px)))))
        snr = contrast / (noise * math.sqrt(1.0 / in_disk.sum() + 1.0 / max(1, ring_px.size)))
        return contrast, snr, inside, ring

    def _refine(self, work: np.ndarray, c: np.ndarray, r: float, inside: float,
                ring: float) -> tuple[np.ndarray, float, float]:
        """Sub-pixel centre (work px), radius and elongation from the soft mask's moments."""
        h, w = work.shape
        smooth = cv2.GaussianBlur(work, (0, 0), 0.75)
        span = ring - inside
        half = int(math.ceil(REFINE_RADIUS_FRAC * r)) + 1
        area, elong = math.pi * r * r, 1.0
        for _ in range(REFINE_ITERATIONS):
            cx, cy = int(round(c[0])), int(round(c[1]))
            x0, x1, y0, y1 = max(0, cx - half), min(w, cx + half + 1), max(0, cy - half), min(
                h, cy + half + 1)
            yy, xx = np.mgrid[y0:y1, x0:x1]
            near = np.hypot(xx - c[0], yy - c[1]) <= REFINE_RADIUS_FRAC * r
            mask = np.clip((ring - smooth[y0:y1, x0:x1]) / span, 0.0, 1.0) * near
            total = float(mask.sum())
            if total <= 0.0:
                break
            c = np.array([(mask * xx).sum() / total, (mask * yy).sum() / total])
            dx, dy = xx - c[0], yy - c[1]
            cov = np.array([[(mask * dx * dx).sum(), (mask * dx * dy).sum()],
                            [(mask * dx * dy).sum(), (mask * dy * dy).sum()]]) / total
            ev = np.linalg.eigvalsh(cov)
            elong = math.sqrt(ev[1] / ev[0]) if ev[0] > 0 else math.inf
            area = total
        return c, math.sqrt(area / math.pi), elong


# ----------------------------------------------------------------------------- tracking


@dataclass(frozen=True)
class TargetEstimate:
    """One tracker step: the filtered target (x, y mm) and its std, what the detection did.

    ``position_mm`` is None until the first detection; ``frames_since_update`` counts the
    frames since a detection was last used (0: this one).
    """

    position_mm: np.ndarray | None
    std_mm: float | None
    updated: bool
    gated: bool
    mahalanobis2: float | None
    frames_since_update: int


class TargetTracker:
    """Constant-position Kalman filter of the target with a chi-square gate.

    State: the target (x, y) mm, covariance ``P``. Each step predicts (``P += q^2 dt I``: the
    tissue carries the target as a random walk of ``track_process_std_mm_s``), then updates with
    the detection (``R = track_measurement_std_mm^2 I``) unless its squared Mahalanobis distance
    exceeds ``track_gate_chi2`` (an outlier: the estimate is kept). A miss (None) keeps the
    estimate. After ``track_max_rejections_n`` consecutive gated detections the track restarts
    at the detection (the target really is there).

    Args:
        cfg: the detector's config (its ``track_*`` fields); defaults if None.
        dt_s: frame interval.
    """

    def __init__(self, cfg: TargetDetectorConfig | None = None, dt_s: float = 0.05) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"dt_s={dt_s!r}: expected a positive number")
        self.cfg = cfg or TargetDetectorConfig()
        self.dt_s = float(dt_s)
        self._q = self.cfg.track_process_std_mm_s**2 * self.dt_s
        self._r = self.cfg.track_measurement_std_mm**2
        self.reset()

    def reset(self, initial_mm: np.ndarray | None = None,
              initial_std_mm: float | None = None) -> None:
        """Forget the track; start at ``initial_mm`` (e.g. the planned target) if given.

        ``initial_std_mm`` is that start's uncertainty (default: the measurement std).
        """
        self.x: np.ndarray | None = None
        self.p = 0.0  # isotropic: P = p I
        self.rejected_count = 0
        self._consecutive = 0
        self._since = 0
        if initial_mm is not None:
            std = self.cfg.track_measurement_std_mm if initial_std_mm is None else initial_std_mm
            if not (math.isfinite(std) and std > 0):
                raise ValueError(f"initial_std_mm={initial_std_mm!r}: expected a number > 0")
            self._start(self._check(initial_mm), std**2)

    @property
    def position_mm(self) -> np.ndarray | None:
        """The current estimate (a copy), None before the first detection."""
        return None if self.x is None else self.x.copy()

    @staticmethod
    def _check(z: np.ndarray) -> np.ndarray:
        z = np.asarray(z, dtype=float).reshape(-1)
        if z.shape != (2,) or not all(map(math.isfinite, z.tolist())):
            raise ValueError(f"measurement_mm={z!r}: expected 2 finite numbers (x, y in mm)")
        return z

    def _start(self, z: np.ndarray, var: float) -> None:
        self.x, self.p = z.copy(), float(var)

    def _estimate(self, updated: bool, gated: bool, d2: float | None) -> TargetEstimate:
        self._since = 0 if updated else self._since + 1
        std = None if self.x is None else math.sqrt(self.p)
        return TargetEstimate(self.position_mm, std, updated, gated, d2, self._since)

    def step(self, measurement_mm: np.ndarray | None) -> TargetEstimate:
        """Predict one frame, then update with the detected centre (None: a miss)."""
        if self.x is None:
            if measurement_mm is None:
                return self._estimate(False, False, None)
            self._start(self._check(measurement_mm), self._r)
            return self._estimate(True, False, 0.0)
        self.p += self._q
        if measurement_mm is None:
            return self._estimate(False, False, None)
        z = self._check(measurement_mm)
        y = z - self.x
        s = self.p + self._r
        d2 = float(y @ y / s)
        if d2 > self.cfg.track_gate_chi2:
            self.rejected_count += 1
            self._consecutive += 1
            if self._consecutive >= self.cfg.track_max_rejections_n:
                self._consecutive = 0
                self._start(z, self._r)
                return self._estimate(True, True, d2)
            return self._estimate(False, True, d2)
        self._consecutive = 0
        k = self.p / s
        self.x = self.x + k * y
        self.p = (1.0 - k) * self.p
        return self._estimate(True, False, d2)
