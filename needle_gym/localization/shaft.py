"""The whole shaft along a fitted needle line: where its evidence ends, and which end is the tip.

Stage 1's RANSAC run stops at the first gap longer than ``max_gap_mm``; along a real shaft the
echo fades and returns (tissue interfaces, an acoustic shadow from above, the beam's angle) and
its distal part is dim. :func:`extend_run` follows the line past such gaps while the evidence
returns as a segment of needle response; :func:`entry_end` decides, when no planned angle or
prior says so, which end of the shaft entered the scan area. :func:`grey_per_db` and
:func:`linear_profile` put the tip where the echo amplitude (not its logarithm, the grey level)
falls to half the shaft's: the end of a shaft blurred by any symmetric point spread function,
whatever its width, the pixel size or the display's dynamic range. :func:`step_end` fits that
end as a change point: the least-squares step (shaft level, then background level, both fitted
to the frame's own profile) near the end the tip model picked, and the tip where the profile
crosses half way between the two fitted levels; no level tuned to a renderer.
"""

from __future__ import annotations

import cv2
import numpy as np


def sample_line(img: np.ndarray, to_img: np.ndarray, point: np.ndarray, direction: np.ndarray,
                s: np.ndarray, across_px: float) -> np.ndarray:
    """Maximum of ``img`` across the line at the positions ``point + s direction`` (full px).

    Args:
        img: the image sampled (e.g. the stage-1 median response).
        to_img: 2x3 map from full px to ``img``'s (col, row).
        point, direction: the line (full px, unit direction).
        s: positions along it (full px).
        across_px: the maximum is taken at 0 and +/- this offset across the line (full px).

    Returns:
        One value per position; 0 outside ``img``.
    """
    n = np.array([-direction[1], direction[0]])
    h, w = img.shape
    offsets = np.array([-across_px, 0.0, across_px])
    pts = (point + s[:, None] * direction)[None] + offsets[:, None, None] * n  # (3, n, 2)
    q = np.rint(pts @ to_img[:, :2].T + to_img[:, 2]).astype(np.intp)
    c, r = q[..., 0], q[..., 1]
    ok = (c >= 0) & (c < w) & (r >= 0) & (r < h)
    vals = np.where(ok, img[np.where(ok, r, 0), np.where(ok, c, 0)], 0)
    return vals.max(axis=0).astype(float)


def _segments(on: np.ndarray, bridge: int) -> list[tuple[int, int]]:
    """``[i0, i1]`` (inclusive) of the runs of ``on``, gaps of up to ``bridge`` samples bridged."""
    idx = np.flatnonzero(on)
    if idx.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(idx) > bridge + 1)
    starts, ends = np.r_[0, cuts + 1], np.r_[cuts, idx.size - 1]
    return [(int(idx[a]), int(idx[b])) for a, b in zip(starts, ends, strict=True)]


def extend_run(values: np.ndarray, threshold: float, start: int, bridge: int, max_gap: int,
               min_segment: int, min_level: float) -> int:
    """The last sample of the shaft that continues, forward, from sample ``start``.

    Segments of ``values > threshold`` (gaps of up to ``bridge`` samples inside a segment) are
    joined to the shaft while the gap before each is at most ``max_gap`` samples, it is at least
    ``min_segment`` samples long, and its median is at least ``min_level`` (speckle that passes
    the threshold is short and only just above it). The first segment that fails ends the walk.
    The segment that holds ``start`` is the run itself, whose end the line fit's inliers set
    (the samples here are taken across a wider band and would let speckle lengthen it).

    Args:
        values: the response along the line from the run's end onward (index 0 is ``start``).
        threshold: the binarization threshold, in the units of ``values``.
        start: index of the run's last sample in ``values``.
        bridge: gap bridged inside a segment (samples).
        max_gap: gap bridged between segments (samples).
        min_segment: shortest segment joined (samples).
        min_level: least median value of a joined segment.

    Returns:
        Index of the shaft's last sample (``start`` when nothing is joined).
    """
    end = start
    for i0, i1 in _segments(values > threshold, bridge):
        if i0 <= start + bridge + 1:  # the run itself: its end is the line fit's
            continue
        if i0 - end - 1 > max_gap:
            break
        seg = values[i0:i1 + 1]
        if i1 - i0 + 1 < min_segment or float(np.median(seg)) < min_level:
            break
        end = i1
    return end


ENTRY_RATIO = 3.0  # the entry end is this many times nearer the edge than the tip end


def entry_end(gap_start: float, gap_end: float, entry_gap: float, floor: float) -> int:
    """Which end of a shaft entered the scan area: 0 (its start), 1 (its end) or -1 (unclear).

    A needle is inserted from outside the image and its tip is inside: the end within
    ``entry_gap`` of the scan area's usable border, while the other end is :data:`ENTRY_RATIO`
    times farther from it (and from ``floor``), is the entry.
    """
    if gap_start <= entry_gap and gap_end >= ENTRY_RATIO * max(gap_start, floor):
        return 0
    if gap_end <= entry_gap and gap_start >= ENTRY_RATIO * max(gap_end, floor):
        return 1
    return -1


# Log-compressed fully developed speckle has a standard deviation of 5.57 dB (the log of a
# Rayleigh amplitude: pi / sqrt(6) nepers = 5.57 dB), whatever the scanner: the frame's own
# speckle gives its display gain (grey levels per dB).
SPECKLE_STD_DB = 5.57
SPECKLE_WINDOW_PX = 16  # (on the frame subsampled by 2) windows of about 2.5 mm at 0.08 mm/px
MIN_SPECKLE_WINDOWS = 12
FALLBACK_GREY_PER_DB = 255.0 / 70.0  # no speckle to measure (a water tank): a 70 dB display


def grey_per_db(image: np.ndarray, box: tuple[int, int, int, int]) -> float:
    """The display gain (grey levels per dB) of a log-compressed frame, from its speckle.

    The median standard deviation of windows of speckle (windows that touch black, clipped,
    pixels are not speckle) over :data:`SPECKLE_STD_DB`; :data:`FALLBACK_GREY_PER_DB` when
    fewer than :data:`MIN_SPECKLE_WINDOWS` windows are speckle.

    Args:
        image: the grey frame.
        box: ``(x, y, w, h)`` of the part to measure (the scan area's inner part).
    """
    x, y, w, h = box
    k = SPECKLE_WINDOW_PX
    sub = np.asarray(image[y:y + h:2, x:x + w:2])
    rows, cols = sub.shape[0] // k, sub.shape[1] // k
    if min(rows, cols) < 1:
        return FALLBACK_GREY_PER_DB
    # the k x k windows that tile the subsampled frame (partial edge windows left out): their
    # means by area resampling, one value a window
    sub = sub[:rows * k, :cols * k].astype(np.float32)
    mean = cv2.resize(sub, (cols, rows), interpolation=cv2.INTER_AREA)
    sq = cv2.resize(sub * sub, (cols, rows), interpolation=cv2.INTER_AREA)
    dark = cv2.resize((sub <= 1.0).astype(np.float32), (cols, rows), interpolation=cv2.INTER_AREA)
    std = np.sqrt(np.maximum(sq - mean * mean, 0.0))
    ok = (dark == 0.0) & (std > 0.0)
    if int(ok.sum()) < MIN_SPECKLE_WINDOWS:
        return FALLBACK_GREY_PER_DB
    return float(np.median(std[ok])) / SPECKLE_STD_DB


def linear_profile(profile: np.ndarray, grey_db: float, smooth_px: int) -> np.ndarray:
    """A grey profile back to echo amplitude (up to a factor), smoothed by a box of
    ``2 smooth_px + 1``: the scale on which a symmetric blur puts a shaft's end at half height."""
    k = 2 * max(0, smooth_px) + 1
    p = np.convolve(np.pad(profile.astype(float), k // 2, mode="edge"), np.ones(k) / k, "valid")
    return np.power(10.0, (p - p.max()) / (20.0 * grey_db))


def axis_profile(strip: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Per strip column, the maximum of ``strip`` on the axis row and the rows either side."""
    ri = np.clip(np.round(rows).astype(int), 1, strip.shape[0] - 2)
    cols = np.arange(strip.shape[1])
    return np.max([strip[ri + k, cols] for k in (-1, 0, 1)], axis=0).astype(float)


def step_end(profile: np.ndarray, u0: int, window_px: int) -> float:
    """Where the shaft's evidence ends along ``profile``: a change point fitted by least squares.

    Within ``window_px`` of ``u0`` (the end the tip model picked) the profile is fitted by a
    step: one level up to a column ``c``, another after it, both the means of their samples,
    ``c`` the column of least squared residual (shaft level above background). The tip is the
    sub-pixel column nearest ``c`` where the profile falls through half way between the two
    levels: on an echo-amplitude profile (:func:`linear_profile`) the end of a shaft blurred by
    any symmetric point spread function, measured against the frame's local background rather
    than a fixed fraction of the shaft's height.

    Args:
        profile: the profile along the axis (strip columns, the insertion direction).
        u0: the column the search is centred on.
        window_px: half width of the fitted window (columns).

    Returns:
        The tip's column (``u0`` when no step with the shaft above the background fits).
    """
    n = profile.size
    lo, hi = max(0, u0 - window_px), min(n - 1, u0 + window_px)
    seg = profile[lo:hi + 1].astype(float)
    m = seg.size
    if m < 3:
        return float(u0)
    j = np.arange(1, m)  # samples in the shaft part: seg[:j]
    cs, cs2 = np.cumsum(seg), np.cumsum(seg * seg)
    s1, q1 = cs[j - 1], cs2[j - 1]
    s2, q2 = cs[-1] - s1, cs2[-1] - q1
    mu1, mu2 = s1 / j, s2 / (m - j)
    sse = (q1 - s1 * mu1) + (q2 - s2 * mu2)
    sse = np.where(mu1 > mu2, sse, np.inf)
    if not np.isfinite(sse).any():
        return float(u0)
    k = int(np.argmin(sse))
    c, cut = lo + int(j[k]) - 1, 0.5 * (mu1[k] + mu2[k])
    above = seg >= cut
    falls = lo + np.flatnonzero(above[:-1] & ~above[1:])
    if falls.size == 0:
        return float(c)
    f = int(falls[np.argmin(np.abs(falls - c))])
    return f + float((profile[f] - cut) / max(profile[f] - profile[f + 1], 1e-12))
