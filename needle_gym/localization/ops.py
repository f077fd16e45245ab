"""Pure image and geometry operations of the needle localizer (:mod:`.localizer`).

Filters (Gabor kernels, their separable and direct-convolution forms), thresholds (Otsu, and
Kapur's entropy criterion that tunes alpha), the RANSAC line fit, the tip probability model and
the strip geometry (an axis-aligned resampling of a band around a line). No state: every
function depends only on its arguments, so the steps can run in threads.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import cv2
import numpy as np

from needle_gym.config import LocalizerConfig
from needle_gym.geometry import axis_direction

# OpenCV's filter2D switches from direct convolution to a DFT at this many float32 taps; for the
# stage-1 kernels on a half-size frame the DFT is slower than the direct path.
_DFT_TAPS = 130
# The orientation bank's downscale keeps at least this many pixels per Gabor wavelength (coarser,
# the kernel aliases and its orientations blur into each other).
BANK_PX_PER_WAVELENGTH = 3.0

# ----------------------------------------------------------------------------- filters


def odd_size(n: float, lo: int = 3) -> int:
    """The odd kernel size nearest to ``n``, at least ``lo`` (OpenCV filters need odd sizes)."""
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
    k = odd_size((cfg.gabor_ksize_mm if ksize_mm is None else ksize_mm) / px_mm)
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


def gabor_response_0(image: np.ndarray, cfg: LocalizerConfig, px_mm: float,
                     ksize_mm: float | None = None) -> np.ndarray:
    """:func:`gabor_response` with ``gabor_kernel(cfg, 0, px_mm, ksize_mm)``, separably.

    Equal to the 2D convolution up to float rounding, and several times cheaper (fast mode).
    """
    k = odd_size((cfg.gabor_ksize_mm if ksize_mm is None else ksize_mm) / px_mm)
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


@lru_cache(maxsize=512)
def _halves(kernel_bytes: bytes, k: int) -> tuple[np.ndarray, np.ndarray]:
    ker = np.frombuffer(kernel_bytes, np.float32).reshape(k, k)
    c = k // 2
    top = np.ascontiguousarray(ker[: c + 1])  # rows 0..c, anchor on its last row
    bottom = np.ascontiguousarray(ker[c:]).copy()  # rows c..k-1, anchor on its first row
    bottom[0] = 0.0  # row c is in ``top`` already
    return top, bottom


def gabor_response_direct(image: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """:func:`gabor_response` computed by direct convolution, whatever the kernel's size.

    OpenCV convolves float kernels of ``_DFT_TAPS`` taps or more through a DFT, which for a
    13x13 kernel on a 320x240 frame costs more than the direct sum. Here such a kernel is split
    into its upper and lower halves (each under the limit), convolved directly and summed: the
    same response up to float rounding.
    """
    k = kernel.shape[0]
    if kernel.size < _DFT_TAPS or (k // 2 + 1) * k >= _DFT_TAPS or kernel.shape[1] != k:
        return gabor_response(image, kernel)
    img = image.astype(np.float32, copy=False)
    top, bottom = _halves(np.ascontiguousarray(kernel, np.float32).tobytes(), k)
    c = k // 2
    resp = cv2.filter2D(img, cv2.CV_32F, top, anchor=(c, c), borderType=cv2.BORDER_REFLECT)
    resp += cv2.filter2D(img, cv2.CV_32F, bottom, anchor=(c, 0), borderType=cv2.BORDER_REFLECT)
    return np.maximum(resp, 0.0, out=resp)


def to_u8(resp: np.ndarray) -> np.ndarray | None:
    """Scale a non-negative response to uint8 by its maximum (None when it is flat)."""
    top = float(resp.max()) if resp.size else 0.0
    if not np.isfinite(top) or top <= 1e-6:
        return None
    return cv2.convertScaleAbs(resp, alpha=255.0 / top)


def line_element(angle_deg: float) -> np.ndarray:
    """The 3x3 line-shaped structuring element along ``angle_deg`` (centre and two neighbours)."""
    d = axis_direction(angle_deg)
    dx, dy = int(round(d[0])), int(round(d[1]))
    el = np.zeros((3, 3), np.uint8)
    el[1, 1] = el[1 + dy, 1 + dx] = el[1 - dy, 1 - dx] = 1
    return el


# ----------------------------------------------------------------------------- thresholds


def histogram(img_u8: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """256-bin histogram of a uint8 image without its zero bin (optionally under ``mask``).

    Zero response (negative Gabor output, or outside the frame) is never a needle candidate.
    """
    hist = cv2.calcHist([img_u8], [0], mask, [256], [0, 256]).ravel().astype(float)
    hist[0] = 0.0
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


# ----------------------------------------------------------------------------- line fit


def angle_diff(a: np.ndarray | float, b: float) -> np.ndarray:
    """Unsigned difference of line orientations (period 180 deg)."""
    return np.abs((np.asarray(a) - b + 90.0) % 180.0 - 90.0)


def _pca_line(pts: np.ndarray):
    centre = pts.mean(0)
    d = pts - centre
    vals, vecs = np.linalg.eigh(d.T @ d)
    return centre, vecs[:, np.argmax(vals)]


def ransac_line(pts: np.ndarray, ref_deg: float, window_deg: float, n_iter: int, tol_px: float,
                rng: np.random.Generator, min_pair_px: float = 0.0, preselect_n: int = 0):
    """Vectorized RANSAC line fit with the orientation within ``window_deg`` of ``ref_deg``.

    Hypotheses are point pairs at least ``max(2 tol_px, min_pair_px)`` apart whose orientation
    lies in the window (pairs far apart fix the angle better, and most random pairs of speckle
    points fail the window, so few hypotheses suffice). With ``preselect_n`` > 0 (fast mode) every
    hypothesis is first scored on an even subsample of ``16 preselect_n`` points and only the
    best ``preselect_n`` are scored on all of them (preemptive RANSAC). Returns ``(centre,
    direction, inlier_mask)`` after a least-squares refit, or None.
    """
    n = len(pts)
    if n < 2:
        return None
    i, j = rng.integers(0, n, 4 * n_iter), rng.integers(0, n, 4 * n_iter)
    d = pts[j] - pts[i]
    length = np.hypot(d[:, 0], d[:, 1])
    ang = np.rad2deg(np.arctan2(d[:, 1], d[:, 0])) % 180.0
    good = (length > max(2 * tol_px, min_pair_px)) & (angle_diff(ang, ref_deg) <= window_deg)
    ok = np.flatnonzero(good)[:n_iter]
    if ok.size == 0:
        return None
    p0, u = pts[i[ok]], d[ok] / length[ok, None]
    normals = np.stack([-u[:, 1], u[:, 0]], axis=1)
    offset = (p0 * normals).sum(1)
    if 0 < preselect_n < ok.size and n > 16 * preselect_n:
        sub = pts[:: n // (16 * preselect_n)].astype(np.float32)
        score = (np.abs(sub @ normals.T.astype(np.float32) - offset.astype(np.float32))
                 < tol_px).sum(0)
        best = np.argsort(-score, kind="stable")[:preselect_n]
        p0, u, normals, offset = p0[best], u[best], normals[best], offset[best]
    dist = np.abs(pts @ normals.T - offset)  # (n, hypotheses)
    inl = dist[:, np.argmax((dist < tol_px).sum(0))] < tol_px
    centre, direction = p0[0], u[0]
    for _ in range(2):  # least-squares refit on the inliers, kept inside the window
        c, dvec = _pca_line(pts[inl])
        if angle_diff(np.rad2deg(np.arctan2(dvec[1], dvec[0])), ref_deg) > window_deg:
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


# ----------------------------------------------------------------------------- tip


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
    needle = strip_bin.astype(bool)
    on = (needle & (near > np.exp(-2.0))).any(axis=0).astype(float)
    cum = np.r_[0.0, np.cumsum(on)]
    u = np.arange(on.size)
    lo, hi = np.clip(u - window_px, 0, on.size), np.clip(u + 1 + window_px, 0, on.size)
    behind = (cum[u] - cum[lo]) / window_px
    ahead = (cum[hi] - cum[u + 1]) / window_px
    end = on * behind * (1.0 - ahead)
    end[:max(0, first_col)] = 0.0
    prob = np.where(needle, near, 0.0)
    prob *= (end * (1.0 + 1e-6 * u))[None, :]
    total = prob.sum()
    return (prob / total if total > 0 else prob), end


def level_crossing(profile: np.ndarray, u0: int, window_px: int, level: float = 0.5) -> float:
    """Sub-pixel column where the axis profile falls to ``level`` of the way from background
    up to the shaft's plateau, searched within ``window_px / 2`` of ``u0``.

    A symmetric blur of a step puts the end at level 0.5; on rendered B-mode frames the log
    compression and the clipped Gabor response put the true end lower (``tip_level`` in the
    config, calibrated with ``needle-gym evaluate-localizer``).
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


# ----------------------------------------------------------------------------- geometry


def as_grey(raw: np.ndarray, keep_u8: bool = False) -> np.ndarray:
    """float32 grey; RGB(A) converted, non-finite pixels set to the mean of the finite ones.

    With ``keep_u8`` a 2D uint8 frame (the renderer's) is returned as it is, without a copy.
    """
    if raw.dtype == np.uint8 and raw.ndim == 2:  # the renderer's frames: nothing to repair
        return raw if keep_u8 else raw.astype(np.float32)
    img = raw.astype(np.float32, copy=True)
    if img.ndim == 3:
        code = cv2.COLOR_RGBA2GRAY if img.shape[2] == 4 else cv2.COLOR_RGB2GRAY
        img = img[..., 0].copy() if img.shape[2] == 1 else cv2.cvtColor(img, code)
    bad = ~np.isfinite(img)
    if bad.any():
        img[bad] = float(img[~bad].mean()) if (~bad).any() else 0.0
    return img


@lru_cache(maxsize=64)
def _mask(shape: tuple[int, int], border_px: int, top_px: int) -> np.ndarray:
    mask = np.zeros(shape, np.uint8)
    mask[top_px:shape[0] - border_px, border_px:shape[1] - border_px] = 1
    mask.setflags(write=False)
    return mask


def frame_mask(shape: tuple[int, int], cfg: LocalizerConfig, px_mm: float) -> np.ndarray:
    """Pixels (1) the line fit may use at ``px_mm`` mm/px: not the ``border_mm`` band at the
    frame's edges, not the ``near_field_mm`` under the probe. Cached and read-only."""
    b = int(np.ceil(cfg.border_mm / px_mm))
    return _mask(shape, b, max(b, int(np.ceil(cfg.near_field_mm / px_mm))))


def bank_orientation(image: np.ndarray, cfg: LocalizerConfig, pixel_mm: float,
                     mask_of: Callable[[tuple[int, int], int], np.ndarray] | None = None,
                     max_steepness_deg: float = 90.0) -> float:
    """Orientation (deg, [0, 180)) from a bank of Gabor kernels on a ~120-px-high frame (less
    downscaled when that would leave fewer than :data:`BANK_PX_PER_WAVELENGTH` px a wavelength).

    Each orientation scores the mean of its strongest 0.25 % responses (a needle is a small
    part of the frame) inside the mask ``mask_of(shape, scale)`` (default: :func:`frame_mask`);
    orientations steeper than ``max_steepness_deg`` from the horizontal are not candidates; the
    best one is refined by a parabola through its neighbours.
    """
    h, w = image.shape
    f = max(2, min(h, w) // 120)
    f = max(1, min(f, int(cfg.gabor_wavelength_mm / (BANK_PX_PER_WAVELENGTH * pixel_mm) + 1e-9)))
    while f > 1 and min(h, w) // f < odd_size(cfg.gabor_ksize_mm / (pixel_mm * f)):
        f -= 1
    img = cv2.resize(image, (w // f, h // f), interpolation=cv2.INTER_AREA)
    img = img.astype(np.float32, copy=False)
    mask = frame_mask(img.shape, cfg, pixel_mm * f) if mask_of is None else mask_of(img.shape, f)
    n = cfg.bank_orientations_n
    k = max(20, img.size // 400)
    scores = np.empty(n)
    for i in range(n):
        resp = gabor_response(img, gabor_kernel(cfg, i * 180.0 / n, pixel_mm * f))
        top = (resp * mask).ravel()
        scores[i] = np.partition(top, top.size - k)[-k:].mean()
    steep = angle_diff(np.arange(n) * 180.0 / n, 90.0) < 90.0 - max_steepness_deg
    scores[steep] = scores.min()
    i = int(np.argmax(scores))
    y0, y1, y2 = scores[i - 1], scores[i], scores[(i + 1) % n]
    den = y0 - 2 * y1 + y2
    off = 0.5 * (y0 - y2) / den if den < 0 else 0.0
    return float(((i + off) * 180.0 / n) % 180.0)


def roi_corners(roi: tuple) -> np.ndarray:
    """The four corners (px) of an ROI ``(origin, direction, length, width)``."""
    origin, d, length, width = roi
    n = np.array([-d[1], d[0]])
    h = width / 2.0
    return np.array([origin - h * n, origin + length * d - h * n,
                     origin + length * d + h * n, origin + h * n])


def strip_matrix(roi: tuple, pad: float, step: float = 1.0) -> np.ndarray:
    """2x3 map from strip (col, row) to image px: col along the axis, row across it.

    ``step`` image px per strip px; ``pad`` strip px of margin on every side.
    """
    origin, d, _, width = roi
    n = np.array([-d[1], d[0]])
    o = origin - pad * step * d - (pad * step + width / 2.0) * n
    return np.array([[step * d[0], step * n[0], o[0]], [step * d[1], step * n[1], o[1]]])


def line_in_frame(point: np.ndarray, direction: np.ndarray, width: float,
                  height: float) -> tuple[float, float] | None:
    """Parameters ``(s0, s1)`` of the part of ``point + s direction`` inside the frame
    ``[0, width] x [0, height]`` (Liang-Barsky), or None when the line misses it."""
    s0, s1 = -np.inf, np.inf
    for p, d, hi in ((point[0], direction[0], width), (point[1], direction[1], height)):
        if abs(d) < 1e-12:
            if not 0.0 <= p <= hi:
                return None
            continue
        a, b = (0.0 - p) / d, (hi - p) / d
        s0, s1 = max(s0, min(a, b)), min(s1, max(a, b))
    return (float(s0), float(s1)) if s1 > s0 else None


def compose(outer: np.ndarray, inner: np.ndarray) -> np.ndarray:
    """The 2x3 affine map ``outer(inner(x))``."""
    out = outer[:, :2] @ inner
    out[:, 2] += outer[:, 2]
    return out


def nonzero_points(binary: np.ndarray) -> np.ndarray:
    """(col, row) of the non-zero pixels of a uint8 image, row-major order, as an (n, 2) array.

    The order and values of ``np.nonzero``, through the much faster ``cv2.findNonZero``.
    """
    pts = cv2.findNonZero(binary)
    return np.empty((0, 2), np.int32) if pts is None else pts.reshape(-1, 2)


def band_maps(point: np.ndarray, direction: np.ndarray, frame_shape: tuple[int, int],
              half_px: float, pad: int, scale: int, min_length_px: float):
    """The strip along the line ``point + s direction`` across the frame, ``half_px`` full px
    either side, at ``scale`` full px per strip px with ``pad`` strip px of margin.

    Returns ``(strip -> full px, strip -> stage-1 px, (cols, rows), pad)`` as 2x3 maps, or None
    when the line's part inside the frame is shorter than ``min_length_px``.
    """
    h, w = frame_shape
    span = line_in_frame(point, direction, w - 1.0, h - 1.0)
    if span is None or span[1] - span[0] < min_length_px:
        return None
    f = float(scale)
    roi = (point + span[0] * direction, direction, span[1] - span[0], 2.0 * half_px)
    to_full = strip_matrix(roi, pad, f)
    full_to_work = np.array([[1.0 / f, 0.0, -(f - 1) / (2.0 * f)],
                             [0.0, 1.0 / f, -(f - 1) / (2.0 * f)]])
    size = (int(np.ceil((span[1] - span[0]) / f)) + 1 + 2 * pad,
            int(np.ceil(2.0 * half_px / f)) + 1 + 2 * pad)
    return to_full, compose(full_to_work, to_full), size, pad
