"""The whole shaft along a fitted needle line: where its evidence ends, and which end is the tip.

Stage 1's RANSAC run stops at the first gap longer than ``max_gap_mm``; along a real shaft the
echo fades and returns (tissue interfaces, an acoustic shadow from above, the beam's angle) and
its distal part is dim. :func:`extend_run` follows the line past such gaps while the evidence
returns as a segment of needle response; :func:`entry_end` decides, when no planned angle or
prior says so, which end of the shaft entered the scan area.
"""

from __future__ import annotations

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
    out = np.zeros(s.size, float)
    h, w = img.shape
    for off in (-across_px, 0.0, across_px):
        pts = point + s[:, None] * direction + off * n
        q = pts @ to_img[:, :2].T + to_img[:, 2]
        c, r = np.round(q[:, 0]).astype(int), np.round(q[:, 1]).astype(int)
        ok = (c >= 0) & (c < w) & (r >= 0) & (r < h)
        vals = np.zeros(s.size, float)
        vals[ok] = img[r[ok], c[ok]]
        np.maximum(out, vals, out=out)
    return out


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
        if i1 <= end:
            continue
        if i0 <= end + bridge + 1:  # continues the run itself
            end = i1
            continue
        if i0 - end - 1 > max_gap:
            break
        seg = values[i0:i1 + 1]
        if i1 - i0 + 1 < min_segment or float(np.median(seg)) < min_level:
            break
        end = i1
    return end


def entry_end(gap_start: float, gap_end: float, entry_gap: float) -> int:
    """Which end of a shaft entered the scan area: 0 (its start), 1 (its end) or -1 (unclear).

    An end within ``entry_gap`` of the scan area's usable border while the other end is more
    than twice that from it is the entry: a needle is inserted from outside the image, and its
    tip is inside.
    """
    near0, near1 = gap_start <= entry_gap, gap_end <= entry_gap
    if near0 and gap_end > 2.0 * max(entry_gap, gap_start):
        return 0
    if near1 and gap_start > 2.0 * max(entry_gap, gap_end):
        return 1
    return -1
