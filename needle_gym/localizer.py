"""The paper's two-stage Gabor needle localizer (section III, Fig. 1, Table I).

Stage 1 finds the needle axis: Gabor filter at the reference insertion angle, 7x7 median, Otsu,
threshold tuning (alpha x Otsu), erosion by a 3x3 line element, RANSAC line fit, needle ROI.
Stage 2 finds the tip: Gabor filter at the estimated angle, 7x7 median, Otsu, tuning (threshold =
mean of Otsu's and the tuned one), crop of the ROI, a probability per pixel of being the tip, and
its maximum. The twelve steps (:data:`STEP_NAMES`, Table I) are separate callables so that the
pipeline can pack them into bins; each mutates only the :class:`FrameState` it is given.

Two modes: ``faithful`` runs every step on full frames as the paper does; ``fast`` runs stage 1
on a frame downscaled by ``fast_scale`` (median scaled to match), and stage 2 only inside the ROI,
resampled to an axis-aligned strip (so its Gabor and median touch a few thousand pixels), and it
re-fits the axis on the stage-2 pixels. A temporal prior (the previous result) is only ever an
explicit argument: fast mode then skips the orientation bank and searches near the prior first.

Choices the paper leaves open (see :func:`kapur_threshold` and :func:`tip_probability`):
alpha is the ratio of Kapur's maximum-entropy threshold to Otsu's; the tip probability is the
product of needle evidence, closeness to the axis and an end-of-run score along the axis.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np

from needle_gym.config import LocalizerConfig
from needle_gym.geometry import axis_direction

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
    image: np.ndarray | None = None  # float32 grey, full resolution
    work: np.ndarray | None = None  # stage-1 image (downscaled in fast mode)
    scale: int = 1  # full px per stage-1 px
    angle_deg: float | None = None  # reference or estimated orientation of the needle
    img: np.ndarray | None = None  # the current stage's filtered / binary image
    med: np.ndarray | None = None  # stage-2 median-filtered response (uint8)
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


# ----------------------------------------------------------------------------- pure helpers


def _odd(n: float, lo: int = 3) -> int:
    k = max(lo, int(round(n)))
    return k if k % 2 else k + 1


@lru_cache(maxsize=512)
def _gabor(angle_q: float, wavelength_px: float, sigma_px: float, gamma: float, k: int):
    # theta is the normal to the stripes: across the needle. Zero mean, so flat regions give 0.
    theta = np.deg2rad(angle_q + 90.0)
    ker = cv2.getGaborKernel((k, k), sigma_px, theta, wavelength_px, gamma, 0.0, cv2.CV_32F)
    ker = ker - ker.mean()
    ker /= max(float(ker[ker > 0].sum()), 1e-12)
    ker.setflags(write=False)
    return ker


def gabor_kernel(cfg: LocalizerConfig, angle_deg: float, px_mm: float,
                 ksize_mm: float | None = None) -> np.ndarray:
    """The zero-mean Gabor kernel whose stripes run along ``angle_deg``, at ``px_mm`` mm/px.

    ``ksize_mm`` overrides ``cfg.gabor_ksize_mm`` (the fast mode's smaller stage-1 kernel).
    """
    k = _odd((cfg.gabor_ksize_mm if ksize_mm is None else ksize_mm) / px_mm)
    return _gabor(round(float(angle_deg) % 180.0, 1), cfg.gabor_wavelength_mm / px_mm,
                  cfg.gabor_sigma_mm / px_mm, cfg.gabor_gamma, k)


@lru_cache(maxsize=32)
def _gabor_0_parts(wavelength_px: float, sigma_px: float, gamma: float, k: int):
    # the 0-deg kernel is outer(ky, kx) - mean: a separable filter minus a box (rank 2)
    x = np.arange(k, dtype=np.float64) - k // 2
    kx = np.exp(-0.5 * (gamma * x / sigma_px) ** 2)
    ky = np.exp(-0.5 * (x / sigma_px) ** 2) * np.cos(2.0 * np.pi * x / wavelength_px)
    full = np.outer(ky, kx)
    mean = full.mean()
    scale = 1.0 / max(float((full - mean)[full - mean > 0].sum()), 1e-12)
    return (kx * scale).astype(np.float32), ky.astype(np.float32), float(mean * scale)


def gabor_response_0(image: np.ndarray, cfg: LocalizerConfig, px_mm: float) -> np.ndarray:
    """:func:`gabor_response` with ``gabor_kernel(cfg, 0, px_mm)``, as separable passes.

    Equal to the 2D convolution up to float rounding, and several times cheaper (fast mode).
    """
    k = _odd(cfg.gabor_ksize_mm / px_mm)
    kx, ky, box = _gabor_0_parts(cfg.gabor_wavelength_mm / px_mm, cfg.gabor_sigma_mm / px_mm,
                                 cfg.gabor_gamma, k)
    img = image.astype(np.float32, copy=False)
    resp = cv2.sepFilter2D(img, cv2.CV_32F, kx, ky, borderType=cv2.BORDER_REFLECT)
    resp -= box * cv2.boxFilter(img, cv2.CV_32F, (k, k), normalize=False,
                                borderType=cv2.BORDER_REFLECT)
    return np.maximum(resp, 0.0, out=resp)


def gabor_response(image: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """Positive part of the Gabor response (the needle is bright), float32."""
    resp = cv2.filter2D(image, cv2.CV_32F, kernel, borderType=cv2.BORDER_REFLECT)
    return np.maximum(resp, 0.0, out=resp)


def to_u8(resp: np.ndarray) -> np.ndarray | None:
    """Scale a non-negative response to uint8 by its maximum (None when it is flat)."""
    top = float(resp.max()) if resp.size else 0.0
    if not np.isfinite(top) or top <= 1e-6:
        return None
    return cv2.convertScaleAbs(resp, alpha=255.0 / top)


def _histogram(img_u8: np.ndarray) -> np.ndarray:
    hist = cv2.calcHist([img_u8], [0], None, [256], [0, 256]).ravel().astype(float)
    hist[0] = 0.0  # zero response (negative Gabor output) is never a needle candidate
    return hist


def otsu_threshold(hist: np.ndarray) -> float:
    """Otsu's threshold of a 256-bin histogram (foreground is ``> t``); 0 if it is empty."""
    total = hist.sum()
    if total <= 0:
        return 0.0
    p = hist / total
    levels = np.arange(hist.size)
    omega = np.cumsum(p)
    mu = np.cumsum(p * levels)
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (mu[-1] * omega - mu) ** 2 / (omega * (1.0 - omega))
    between[~np.isfinite(between)] = -1.0
    return float(np.argmax(between))


def kapur_threshold(hist: np.ndarray) -> float:
    """Kapur's maximum-entropy threshold: the ``t`` maximizing H(below) + H(above).

    This is the entropy criterion used to tune alpha (alpha = Kapur / Otsu, clipped to
    ``alpha_range``). Why Kapur: after the Gabor filter the needle is a few hundred pixels
    against tens of thousands of speckle pixels. Otsu maximizes the between-class variance, which
    favours two classes of similar size and so cuts into the speckle; Kapur maximizes the
    information of the two class distributions and is known to place the cut at the tail of such
    small-foreground histograms. It needs no training and adapts per frame and per medium.
    """
    total = hist.sum()
    if total <= 0:
        return 0.0
    p = hist / total
    cum = np.cumsum(p)
    plogp = np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0)), 0.0)
    h_cum = -np.cumsum(plogp)
    ok = (cum > 1e-12) & (cum < 1.0 - 1e-12)
    if not ok.any():
        return 0.0
    c, hc = cum[ok], h_cum[ok]
    ent = np.log(c) + hc / c + np.log(1.0 - c) + (h_cum[-1] - hc) / (1.0 - c)
    return float(np.flatnonzero(ok)[np.argmax(ent)])


def tuned_alpha(hist: np.ndarray, otsu: float, alpha_range: tuple[float, float]) -> float:
    """alpha = Kapur / Otsu, clipped; 1 when Otsu is 0."""
    if otsu <= 0:
        return 1.0
    return float(np.clip(kapur_threshold(hist) / otsu, *alpha_range))


def line_element(angle_deg: float) -> np.ndarray:
    """The 3x3 line-shaped structuring element along ``angle_deg`` (centre and two neighbours)."""
    d = axis_direction(angle_deg)
    dx, dy = int(round(d[0])), int(round(d[1]))
    el = np.zeros((3, 3), np.uint8)
    el[1, 1] = el[1 + dy, 1 + dx] = el[1 - dy, 1 - dx] = 1
    return el


def _angle_diff(a: np.ndarray | float, b: float) -> np.ndarray:
    """Unsigned difference of line orientations (period 180 deg)."""
    return np.abs((np.asarray(a) - b + 90.0) % 180.0 - 90.0)


def _pca_line(pts: np.ndarray, weights: np.ndarray | None = None):
    w = np.ones(len(pts)) if weights is None else weights
    centre = (pts * w[:, None]).sum(0) / w.sum()
    d = pts - centre
    cov = (d * w[:, None]).T @ d
    vals, vecs = np.linalg.eigh(cov)
    return centre, vecs[:, np.argmax(vals)]


def ransac_line(pts: np.ndarray, ref_deg: float, window_deg: float, n_iter: int, tol_px: float,
                rng: np.random.Generator):
    """Vectorized RANSAC line fit with the orientation within ``window_deg`` of ``ref_deg``.

    Returns ``(centre, direction, inlier_mask)`` after a least-squares refit, or None.
    """
    n = len(pts)
    if n < 2:
        return None
    i, j = rng.integers(0, n, 4 * n_iter), rng.integers(0, n, 4 * n_iter)
    d = pts[j] - pts[i]
    length = np.hypot(d[:, 0], d[:, 1])
    ang = np.rad2deg(np.arctan2(d[:, 1], d[:, 0])) % 180.0
    ok = np.flatnonzero((length > 2 * tol_px) & (_angle_diff(ang, ref_deg) <= window_deg))[:n_iter]
    if ok.size == 0:
        return None
    p0, u = pts[i[ok]], d[ok] / length[ok, None]
    normals = np.stack([-u[:, 1], u[:, 0]], axis=1)
    dist = np.abs(pts @ normals.T - (p0 * normals).sum(1))  # (n, hypotheses)
    inl = dist[:, np.argmax((dist < tol_px).sum(0))] < tol_px
    centre, direction = p0[0], u[0]
    for _ in range(2):  # least-squares refit on the inliers, kept inside the window
        c, dvec = _pca_line(pts[inl])
        if _angle_diff(np.rad2deg(np.arctan2(dvec[1], dvec[0])), ref_deg) > window_deg:
            break
        centre, direction = c, dvec
        new = np.abs((pts - c) @ np.array([-dvec[1], dvec[0]])) < tol_px
        if new.sum() < 2:
            break
        inl = new
    return centre, direction, inl


def longest_run(s: np.ndarray, max_gap: float, step: float) -> tuple[float, float, float]:
    """The run of positions with gaps <= ``max_gap`` holding most points.

    Returns ``(s0, s1, coverage)``: its ends and the fraction of its ``step``-long bins holding
    a point (about 1 along a needle, low along a chain of speckle blobs).
    """
    s = np.sort(s)
    cuts = np.flatnonzero(np.diff(s) > max_gap)
    starts = np.r_[0, cuts + 1]
    ends = np.r_[cuts, s.size - 1]
    k = int(np.argmax(ends - starts))
    run = s[starts[k]: ends[k] + 1]
    bins = np.floor((run - run[0]) / step).astype(int)
    coverage = np.unique(bins).size / (bins[-1] + 1)
    return float(run[0]), float(run[-1]), float(coverage)


def tip_probability(strip_bin: np.ndarray, axis_row: np.ndarray, sigma_px: float,
                    window_px: int, first_col: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel tip probability in the ROI strip (columns along the insertion direction).

    Model: P(tip at pixel) is proportional to N x A x E, independent pieces of evidence:
    N = the pixel is a needle pixel (stage-2 binary); A = exp(-d^2 / 2 sigma^2), d its distance
    to the axis (the tip lies on the shaft's centre line); E = the end-of-run score of its
    column, b(u) (1 - a(u)), with b and a the fractions of needle columns in the ``window_px``
    columns behind and ahead of it. E is about 1 where the shaft ends and about 0 along it,
    before it, or at a short gap (a long gap ahead scores as an end, which is what it is in
    the image). Columns before ``first_col`` score 0: the tip is the distal end of the shaft,
    and clutter at the entry (near field, frame edge) can look like an end too. Ties go to the
    deepest column. Returns the normalized map and E per column.
    """
    rows = np.arange(strip_bin.shape[0], dtype=float)[:, None]
    near = np.exp(-0.5 * ((rows - axis_row[None, :]) / sigma_px) ** 2)
    on = (strip_bin.astype(bool) & (near > np.exp(-2.0))).any(axis=0).astype(float)
    cum = np.r_[0.0, np.cumsum(on)]
    u = np.arange(on.size)
    lo, hi = np.clip(u - window_px, 0, on.size), np.clip(u + 1 + window_px, 0, on.size)
    behind = (cum[u] - cum[lo]) / window_px
    ahead = (cum[hi] - cum[u + 1]) / window_px
    end = on * behind * (1.0 - ahead)
    end[:max(0, first_col)] = 0.0
    prob = strip_bin.astype(float) * near * (end * (1.0 + 1e-6 * u))[None, :]
    total = prob.sum()
    return (prob / total if total > 0 else prob), end


def level_crossing(profile: np.ndarray, u0: int, window_px: int, level: float = 0.5) -> float:
    """Sub-pixel column where the axis profile falls to ``level`` of the way from background
    up to the shaft's plateau, searched within ``window_px / 2`` of ``u0``.

    A symmetric blur of a step puts the end at level 0.5; on rendered B-mode frames the log
    compression and the clipped Gabor response put the true end lower (``tip_level`` in the
    config, calibrated by scripts/evaluate_localizer.py).
    """
    n = profile.size
    shaft = profile[max(0, u0 - window_px): u0 + 1]
    back = profile[min(n, u0 + 2): min(n, u0 + 2 + window_px)]
    plateau, bg = float(np.median(shaft)), float(np.median(back)) if back.size else 0.0
    if plateau <= bg:
        return float(u0)
    cut = bg + level * (plateau - bg)
    lo, hi = max(0, u0 - window_px // 2), min(n - 1, u0 + window_px // 2)
    above = profile[lo:hi + 1] >= cut
    falls = np.flatnonzero(above[:-1] & ~above[1:])
    if falls.size == 0:
        return float(u0)
    k = lo + int(falls[-1])
    return k + (profile[k] - cut) / max(profile[k] - profile[k + 1], 1e-9)


def _as_grey(raw: np.ndarray) -> np.ndarray:
    """float32 grey; RGB(A) converted, non-finite pixels set to the mean of the finite ones."""
    if raw.dtype == np.uint8 and raw.ndim == 2:  # the renderer's frames: nothing to repair
        return raw.astype(np.float32)
    img = raw.astype(np.float32, copy=True)
    if img.ndim == 3:
        code = cv2.COLOR_RGBA2GRAY if img.shape[2] == 4 else cv2.COLOR_RGB2GRAY
        img = img[..., 0].copy() if img.shape[2] == 1 else cv2.cvtColor(img, code)
    bad = ~np.isfinite(img)
    if bad.any():
        img[bad] = float(img[~bad].mean()) if (~bad).any() else 0.0
    return img


def _roi_corners(roi: tuple) -> np.ndarray:
    origin, d, length, width = roi
    n = np.array([-d[1], d[0]])
    h = width / 2.0
    return np.array([origin - h * n, origin + length * d - h * n,
                     origin + length * d + h * n, origin + h * n])


def _strip_matrix(roi: tuple, pad: int) -> np.ndarray:
    """2x3 map from strip (col, row) to image px: col along the axis, row across it."""
    origin, d, _, width = roi
    n = np.array([-d[1], d[0]])
    o = origin - pad * d - (pad + width / 2.0) * n
    return np.array([[d[0], n[0], o[0]], [d[1], n[1], o[1]]], dtype=np.float64)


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
            TypeError: ``image`` is not a numpy array.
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
        """Run all steps on one frame, timing each (ms) into ``result.step_ms``."""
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
        roi = None if state.roi is None else _roi_corners(state.roi)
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
        return self._fast and st.prior is not None and st.prior.detected

    def _median(self, img: np.ndarray, scale: int) -> np.ndarray:
        k = self.cfg.fast_median_ksize_px if self._fast else self.cfg.median_ksize_px
        return cv2.medianBlur(img, _odd(k // scale) if scale > 1 else k)  # never wider

    def _binarize(self, st: FrameState) -> None:
        st.img = (st.img > st.threshold).astype(np.uint8)

    # ------------------------------------------------------------------ stage 1

    def _image_read(self, st: FrameState) -> None:
        img = _as_grey(st.raw)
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
        st.work = img if f == 1 else cv2.resize(img, (w // f, h // f),
                                                interpolation=cv2.INTER_AREA)

    def _estimate_orientation(self, st: FrameState) -> float:
        """Orientation (deg, [0, 180)) from a bank of Gabor kernels on a ~120-px-high frame.

        Each orientation scores the mean of its strongest 0.25 % responses (a needle is a small
        part of the frame); the best one is refined by a parabola through its neighbours.
        """
        h, w = st.image.shape
        f = max(2, min(h, w) // 120)
        while f > 1 and min(h, w) // f < _odd(self.cfg.gabor_ksize_mm / (self.pixel_mm * f)):
            f -= 1
        img = cv2.resize(st.image, (w // f, h // f), interpolation=cv2.INTER_AREA)
        mask = self._valid_mask(img.shape, f)
        n = self.cfg.bank_orientations_n
        k = max(20, img.size // 400)
        scores = np.empty(n)
        for i in range(n):
            resp = gabor_response(img, gabor_kernel(self.cfg, i * 180.0 / n, self.pixel_mm * f))
            top = (resp * mask).ravel()
            scores[i] = np.partition(top, top.size - k)[-k:].mean()
        i = int(np.argmax(scores))
        y0, y1, y2 = scores[i - 1], scores[i], scores[(i + 1) % n]
        den = y0 - 2 * y1 + y2
        off = 0.5 * (y0 - y2) / den if den < 0 else 0.0
        return float(((i + off) * 180.0 / n) % 180.0)

    def _gabor_1(self, st: FrameState) -> None:
        if st.reason:
            return
        if st.reference_angle_deg is not None:
            st.angle_deg = st.reference_angle_deg
        elif self._prior_ok(st) and st.prior.angle_deg is not None:
            st.angle_deg = st.prior.angle_deg
        else:
            st.angle_deg = self._estimate_orientation(st)
        size = self.cfg.fast_gabor_ksize_mm if self._fast else None
        ker = gabor_kernel(self.cfg, st.angle_deg, self.pixel_mm * st.scale, size)
        st.img = gabor_response(st.work, ker)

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
        st.img = self._median(u8, scale)

    def _median_1(self, st: FrameState) -> None:
        self._median_step(st, st.scale)
        st.med = st.img

    def _otsu(self, st: FrameState) -> None:
        if st.reason:
            return
        st.otsu = otsu_threshold(_histogram(st.img))
        if st.otsu <= 0:
            st.reason = "no oriented structure (empty Otsu split)"

    _otsu_1 = _otsu

    def _tuning_1(self, st: FrameState) -> None:
        if st.reason:
            return
        st.threshold = tuned_alpha(_histogram(st.img), st.otsu, self.cfg.alpha_range) * st.otsu
        self._binarize(st)

    def _erosion_1(self, st: FrameState) -> None:
        if st.reason:
            return
        st.img = cv2.erode(st.img, line_element(st.angle_deg)) * self._valid_mask(st.img.shape,
                                                                                  st.scale)

    def _valid_mask(self, shape: tuple[int, int], scale: int) -> np.ndarray:
        """Pixels the line fit may use: not the frame-edge band, not the near field."""
        mask = np.zeros(shape, np.uint8)
        px = self.pixel_mm * scale
        b = int(np.ceil(self.cfg.border_mm / px))
        top = max(b, int(np.ceil(self.cfg.near_field_mm / px)))
        mask[top:shape[0] - b, b:shape[1] - b] = 1
        return mask

    def _ransac_1(self, st: FrameState) -> None:
        if st.reason:
            return
        cfg, f = self.cfg, st.scale
        rows, cols = np.nonzero(st.img)
        pts = np.stack([cols, rows], axis=1).astype(float) * f + (f - 1) / 2.0
        rng = np.random.default_rng(cfg.ransac_seed)
        cap = cfg.ransac_max_points_n // (2 if self._fast else 1)
        if len(pts) > cap:
            pts = pts[np.sort(rng.choice(len(pts), cap, replace=False))]
        window = cfg.angle_window_deg
        if st.reference_angle_deg is None and not self._prior_ok(st):
            window = max(window, 180.0 / cfg.bank_orientations_n)
        tol = max(cfg.ransac_inlier_px, 0.75 * f)
        fit = None
        if self._prior_ok(st):
            pr = st.prior
            nrm = np.array([-pr.axis_direction[1], pr.axis_direction[0]])
            near = np.abs((pts - pr.axis_point_px) @ nrm) < cfg.prior_window_mm / self.pixel_mm
            fit = self._fit_run(st, pts[near], window, tol, rng)
        if fit is None:
            fit = self._fit_run(st, pts, window, tol, rng)
        if fit is None:
            st.reason = st.reason or "RANSAC found no needle line"
            return
        st.reason = ""
        start, direction, length = fit
        st.axis_point, st.axis_dir, st.run_length_px = start, direction, length
        st.angle_deg = float(np.rad2deg(np.arctan2(direction[1], direction[0])))
        st.out_angle_deg = st.angle_deg
        margin = cfg.roi_margin_mm / self.pixel_mm
        st.roi = (start - margin * direction, direction, length + 2 * margin,
                  cfg.roi_width_mm / self.pixel_mm)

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
        f, med = st.scale, st.med
        pts = start + np.arange(0.0, length + 1e-9, f)[:, None] * direction
        c = np.clip(np.round((pts[:, 0] - (f - 1) / 2) / f).astype(int), 0, med.shape[1] - 1)
        r = np.clip(np.round((pts[:, 1] - (f - 1) / 2) / f).astype(int), 0, med.shape[0] - 1)
        return float(np.median(med[r, c])) / max(st.background, 1e-9)

    def _fit_run(self, st: FrameState, pts: np.ndarray, window: float, tol: float,
                 rng: np.random.Generator):
        cfg = self.cfg
        res = ransac_line(pts, st.angle_deg % 180.0, window, cfg.ransac_iterations_n, tol, rng)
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
            strip = cv2.warpAffine(st.image, _strip_matrix(st.roi, pad), size,
                                   flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_REPLICATE)
            st.img = gabor_response_0(strip, self.cfg, self.pixel_mm)
        else:
            st.img = gabor_response(st.image, gabor_kernel(self.cfg, st.angle_deg, self.pixel_mm))

    def _median_2(self, st: FrameState) -> None:
        self._median_step(st, 1)
        if not st.reason:
            st.med = st.img

    _otsu_2 = _otsu

    def _tuning_2(self, st: FrameState) -> None:
        if st.reason:
            return
        alpha = tuned_alpha(_histogram(st.img), st.otsu, self.cfg.alpha_range)
        st.threshold = 0.5 * (st.otsu + alpha * st.otsu)
        self._binarize(st)

    def _crop_roi(self, st: FrameState) -> tuple[np.ndarray, np.ndarray]:
        if self._fast:
            p = st.strip_pad
            return st.img[p:-p, p:-p], st.med[p:-p, p:-p]
        _, _, length, width = st.roi
        size = (int(np.ceil(length)) + 1, int(np.ceil(width)) + 1)
        m = _strip_matrix(st.roi, 0)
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
        r, c = np.nonzero(binary)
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
        m = _strip_matrix(st.roi, 0)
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
