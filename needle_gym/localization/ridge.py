"""The shaft's direction read at full resolution by following its echo back from the tip.

A learned localizer's direction comes from a coarse map: a few tenths of a degree to a few
degrees off, and biased where parallel reverberation lines widen the shaft's band on one side.
Given a strip cut along that direction with the tip at its right end (the shaft along +x, see
:func:`needle_gym.localization.cnn.crop_along`), :func:`follow_ridge` walks from the tip toward
the shaft's base, column by column, keeping to the brightest row within a narrow window about
the line fitted so far. Reverberation copies run parallel to the shaft a few tenths of a
millimetre off it; the narrow window keeps the walk on the line it started on (the shaft, which
passes through the tip), where a moment fit over the band would be pulled toward them. The
slope of a weighted line through the points it kept is the direction's correction.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass

import cv2
import numpy as np

WINDOW_PX = 1.2  # the walk looks this far (strip rows) either side of the line fitted so far
EDGE_PX = 3  # the walk stops where the line comes this close to the strip's side (rows)
START_FIT_MM = 1.0  # walked before the prediction follows the fitted line, not the last point
START_SEARCH_MM = 0.4  # the walk starts on the brightest row this far either side of the axis
GAP_MM = 1.5  # the walk ends where the echo has faded over this length (the shaft's base)
TIP_SKIP_MM = 0.5  # the tip's own echo (a bright spot, often off the line) is left out
BLUR_MM = (0.2, 0.1)  # Gaussian sigma along and across the strip
KEEP_FRACTION = 1.0 / 3.0  # points fainter than this share of the first mm's echo are dropped
MIN_LENGTH_MM = 1.5  # fewer kept points than this length: no correction
MIN_CONTRAST = 1.0  # the first mm's echo over the background, in units of the strip's speckle
MIN_SPECKLE = 2.0  # grey levels: the grain of a black strip (water) is not zero


@dataclass(frozen=True)
class Ridge:
    """What :func:`follow_ridge` found: the slope (mm across per mm along the strip; 0 when
    nothing was followed), the length of echo kept (mm) and how far from the strip's tip end
    the farthest kept point lies (mm): where the followed shaft's other end is."""

    slope: float
    length_mm: float
    reach_mm: float = 0.0

    @property
    def correction_deg(self) -> float:
        """The angle to add to the strip's direction (degrees, image convention: +y down)."""
        return float(np.degrees(np.arctan(self.slope)))


def speckle(strip: np.ndarray) -> float:
    """The strip's grain: the spread of its differences along the shaft (where a line along
    the strip adds none), per pixel."""
    diff = np.diff(np.asarray(strip, np.float32), axis=1)
    return max(float(1.4826 * np.median(np.abs(diff)) / np.sqrt(2.0)), MIN_SPECKLE)


def follow_ridge(strip: np.ndarray, mm_per_px: tuple[float, float]) -> Ridge:
    """Follow the bright line that ends at the right end of ``strip``'s middle row.

    The walk starts on the brightest row within :data:`START_SEARCH_MM` of the middle; column
    by column from the tip, it takes the brightest row within :data:`WINDOW_PX` of where the
    line fitted through every point so far predicts it (over the first :data:`START_FIT_MM`:
    of the last point), and ends where the echo has faded for :data:`GAP_MM`.

    Args:
        strip: grey strip (rows across the shaft, columns along it; the tip at the last column,
            the shaft's line through the middle row there).
        mm_per_px: the strip's scale along (its columns) and across the shaft (its rows).

    Returns:
        The slope of the followed line (mm across per mm along) and its length; a slope of 0
        when less than :data:`MIN_LENGTH_MM` of line was kept, and a length of 0 too when its
        echo is too faint (:data:`MIN_CONTRAST`).
    """
    h, w = strip.shape
    along, across = float(mm_per_px[0]), float(mm_per_px[1])
    v = cv2.GaussianBlur(np.asarray(strip, np.float32), (0, 0), sigmaX=BLUR_MM[0] / along,
                         sigmaY=BLUR_MM[1] / across)  # fmt: skip
    background = v.mean(axis=0)  # the strip is mostly not shaft: its mean is near the background
    start = w - 1 - int(round(TIP_SKIP_MM / along))
    first = max(1, int(round(1.0 / along)))  # columns in the first mm behind the tip
    fit_after = max(2, int(round(START_FIT_MM / along)))
    max_gap = max(1, int(round(GAP_MM / along)))
    cols = v.T.tolist()  # plain floats: the walk is sequential, numpy's per-call cost dominates
    us: list[int] = []
    rows: list[float] = []
    peaks: list[float] = []
    # the brightest row near the middle over the first mm: a thick needle's echo is its walls',
    # a few tenths of a millimetre either side of the axis through the tip
    c, reach = (h - 1) // 2, int(round(START_SEARCH_MM / across))
    profile = v[max(0, c - reach):c + reach + 1, max(0, start - first):start + 1].mean(axis=1)
    pred = float(max(0, c - reach) + int(np.argmax(profile)))
    n = gap = 0
    ref = None
    su = sr = suu = sur = 0.0  # running sums of the line fit that predicts the next row
    for u in range(start, -1, -1):
        if not EDGE_PX <= pred <= h - 1 - EDGE_PX:  # the line is leaving the strip
            break
        lo, hi = math.floor(pred - WINDOW_PX), math.ceil(pred + WINDOW_PX)
        col = cols[u]
        r = max(range(lo, hi + 1), key=col.__getitem__)
        a0, a1, a2 = col[r - 1], col[r], col[r + 1]
        den = a0 - 2.0 * a1 + a2
        off = min(max(0.5 * (a0 - a2) / den, -0.5), 0.5) if den < -1e-6 else 0.0
        row = r + off
        us.append(u)
        rows.append(row)
        peaks.append(a1)
        n += 1
        su, sr, suu, sur = su + u, sr + row, suu + u * u, sur + u * row
        if n >= fit_after:
            k = (n * sur - su * sr) / (n * suu - su * su)
            pred = k * (u - 1) + (sr - k * su) / n
        else:
            pred = row
        if n == first:
            edge = background[start - first + 1:start + 1][::-1].tolist()
            ref = statistics.median([p - b for p, b in zip(peaks, edge, strict=True)])
        elif ref is not None:  # past the first mm: the walk ends where the echo has faded
            gap = gap + 1 if a1 - background[u] <= KEEP_FRACTION * ref else 0
            if gap >= max_gap:
                del us[-gap:], rows[-gap:], peaks[-gap:]
                break
    if not us:
        return Ridge(0.0, 0.0)
    u_arr, r_arr = np.array(us, np.float64), np.array(rows)
    weight = np.maximum(np.array(peaks) - background[u_arr.astype(np.intp)], 0.0)
    ref = statistics.median(weight[:first].tolist())  # a few values: numpy's call costs more
    kept = weight > KEEP_FRACTION * ref
    length_mm = float(kept.sum() * along)
    if ref <= MIN_CONTRAST * speckle(strip):  # no echo to speak of: nothing was followed
        return Ridge(0.0, 0.0)
    reach_mm = float((w - 1 - u_arr[kept].min()) * along) if kept.any() else 0.0
    if length_mm < MIN_LENGTH_MM:
        return Ridge(0.0, length_mm, reach_mm)
    sw = np.sqrt(weight[kept])
    a = np.stack([u_arr[kept], np.ones(int(kept.sum()))], axis=1) * sw[:, None]
    slope, _ = np.linalg.lstsq(a, r_arr[kept] * sw, rcond=None)[0]
    return Ridge(float(slope) * across / along, length_mm, reach_mm)
