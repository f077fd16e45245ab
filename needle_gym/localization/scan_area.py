"""The scan area of a frame: the rectangle that holds ultrasound data.

Frames from scanners come as screen grabs and recordings: the B-mode image sits in black
margins that carry interface text, a depth ruler or a grey bar, and its edges can be a bright
probe line or sector edge. :func:`find_scan_area` finds the data rectangle without any flag, and
an *inner* rectangle the localizer's line fit and tip stay inside (the data rectangle shrunk past
bright edge lines and by the Gabor kernel's half size on every side that borders a margin).

How, on a copy downscaled by :data:`SCALE` (cheap enough for every frame):

1. *Active* pixels are brighter than the frame's margin level (a low percentile of its outer
   ring) by :data:`DARK_DELTA` grey levels; a coarse cell is data when most of its pixels are
   (:data:`ACTIVE_FRACTION`). Speckle and the noise floor fill their cells; margins, and the
   thin strokes of text, rulers and bars on black, do not.
   A dark medium (water, a water-ethanol tank) shows as sparse bright scatterers on black, so
   few of its cells are mostly bright and the largest region of such cells can be the needle's
   echo band alone, or the part that time-gain compensation brightens. When cells of a sparse
   texture (at least :data:`SPARSE_FRACTION` of the pixels within :data:`SPARSE_WINDOW_MM`
   above the margin level) are :data:`SPARSE_GAIN` times more, and their largest region is
   shaped like a scan area (it fills :data:`SPARSE_FILL` of its bounding box, as a rectangle
   or a fan does and a band of echoes along a needle does not), the medium is dark and the
   frame is taken as a black medium's (below): its outline, its long lines or the whole frame.
   (The texture's own region is no bound: its window merges a ruler beside the data into it.)
2. A closing fills dark speckle cells; an opening by a square of about 5 mm (at least
   :data:`OPEN_PX` px at the coarse scale) removes text glyphs, ruler ticks and thin lines.
3. The data rectangle bounds the largest connected region of data cells (and any region at
   least :data:`PART_FRACTION` of its size: data split by a dark band); text blocks, bars and
   rulers that survive the opening are separate, smaller regions in the margins.
4. Each side that ends inside the frame is moved inward past bright lines parallel to it in
   its outer band (a probe line, a sector edge): lines whose mean is :data:`EDGE_RATIO` times
   the interior's. (At the frame's own edge the localizer's border band and near field apply.)

5. A curved probe's sector (the data's rows span less than :data:`FAN_FILL` of its rectangle
   on average, and :data:`FAN_RATIO` times more at one quarter of its height than at the
   other, on both sides alike) keeps its shape:
   ``region``, the data cells eroded like ``inner``, bounds the needle too, and the narrow end
   is the probe's side (``probe_bottom``: a frame flipped up/down has it at the bottom).

A black medium's fan shows only by its bright outline: the largest closed outline bounds it.
When the active region is too small to be the data (a frame whose medium is black, as a water
tank at low gain), long bright lines near the frame's sides (a probe line, sector edges) bound
it if there are any; otherwise, and for a frame that is all data, the whole frame is the scan
area (``source`` ``"frame"``): the localizer then behaves as on the renderer's own frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np

SCALE = 4  # full px per coarse px
DARK_DELTA = 3.0  # grey levels above the margin level that count as data
EDGE_DATA_FRACTION = 0.8  # edge rows / columns this much above black: the data reaches them
PART_FRACTION = 0.25  # regions of data cells this large beside the largest are data too
TRIM_FRACTION = 0.5  # outer rows / columns of the data box less filled than this (x median) go
LINE_FRACTION = 0.5  # a row / column this much covered by bright pixels is a long line
LINE_SIDE_FRAC = 0.3  # long lines bound the scan area when they lie this near the frame's side
ACTIVE_FRACTION = 0.6  # a coarse cell is data when this fraction of its pixels is
OPEN_PX = 3  # opening square (coarse px), at least
MIN_FRACTION = 0.3  # the data rectangle spans at least this fraction of each side of the frame
EDGE_BAND_FRAC = 0.08  # outer band of each side searched for bright edge lines
EDGE_RATIO = 1.8  # a bright edge line's mean over the interior's median line mean
EDGE_MIN_GREY = 40.0  # and at least this many grey levels above the margin level
SPARSE_WINDOW_MM = 2.0  # a dark medium's scatterers: their density over this window
SPARSE_FRACTION = 0.04  # this fraction of its pixels above the margin level: data
SPARSE_GAIN = 1.5  # the medium is dark when they are this many times the mostly-bright cells
SPARSE_FILL = 0.6  # and its largest region fills this much of its bounding box (a fan: 0.65-0.9)
FAN_FILL = 0.97  # data spanning less of its rectangle than this may be a sector fan
FAN_RATIO = 1.1  # a fan is this many times wider at 3/4 of its height than at 1/4
OUTLINE_FILL = 0.2  # an outline's bright pixels are at most this fraction of what it encloses
FAN_SYMMETRY = 0.5  # and narrows on its left by at least this fraction of its right, or back


@dataclass(frozen=True)
class ScanArea:
    """Where the ultrasound data is, in full-resolution pixels.

    Attributes:
        rect: ``(x, y, w, h)`` of the data.
        inner: ``(x, y, w, h)`` inside which a needle may be reported.
        margins: per side (left, top, right, bottom), whether the data rectangle ends there
            short of the frame's edge (the filter response outside ``inner`` on such a side is
            not needle evidence).
        source: ``"found"``, ``"frame"`` (nothing better found: the whole frame) or ``"given"``.
        frame: ``(H, W)`` of the frame it was found in.
        probe_bottom: the probe's side: True at the bottom (a frame flipped up/down), False at
            the top, None when the scan area does not tell (a rectangle).
        region: for a sector fan, the (H, W) uint8 mask (1) of its inner part; else None.
    """

    rect: tuple[int, int, int, int]
    inner: tuple[int, int, int, int]
    margins: tuple[bool, bool, bool, bool]
    source: str
    frame: tuple[int, int]
    probe_bottom: bool | None = None
    region: np.ndarray | None = field(default=None, compare=False, repr=False)

    def contains(self, point: np.ndarray, pad_px: float = 0.0) -> bool:
        """Whether ``point`` (col, row) lies inside ``inner`` (and the fan's ``region``),
        ``pad_px`` from its edges."""
        x, y, w, h = self.inner
        px, py = float(point[0]), float(point[1])
        inside_x = x + pad_px <= px <= x + w - 1 - pad_px
        inside = bool(inside_x and y + pad_px <= py <= y + h - 1 - pad_px)
        if not inside or self.region is None:
            return inside
        return bool(self.region[int(round(py)), int(round(px))])


def parse_roi(text: str) -> tuple[int, int, int, int]:
    """``"x,y,w,h"`` (pixels) as a tuple of ints.

    Raises:
        ValueError: not four comma-separated integers, or a negative origin or empty size.
    """
    parts = [p.strip() for p in str(text).split(",")]
    try:
        x, y, w, h = (int(p) for p in parts)
    except ValueError as exc:
        raise ValueError(f"roi {text!r}: expected four integers x,y,w,h") from exc
    if x < 0 or y < 0 or w <= 0 or h <= 0:
        raise ValueError(f"roi {text!r}: expected x, y >= 0 and w, h > 0")
    return x, y, w, h


def given_area(rect: tuple[int, int, int, int], shape: tuple[int, int],
               shrink_px: int) -> ScanArea:
    """A user's ``(x, y, w, h)``, clipped to the frame; every side is treated as a margin.

    Raises:
        ValueError: the rectangle does not overlap the frame, or is too small to hold a needle.
    """
    h_img, w_img = shape
    x, y, w, h = rect
    x0, y0, x1, y1 = max(0, x), max(0, y), min(w_img, x + w), min(h_img, y + h)
    if x1 - x0 <= 2 * shrink_px + 2 or y1 - y0 <= 2 * shrink_px + 2:
        raise ValueError(f"roi {rect} holds no usable part of the {w_img}x{h_img} frame")
    box = (x0, y0, x1 - x0, y1 - y0)
    return ScanArea(box, _shrink(box, (shrink_px,) * 4), (True,) * 4, "given", (h_img, w_img))


def whole_frame(shape: tuple[int, int]) -> ScanArea:
    """The whole frame as the scan area (no margins)."""
    box = (0, 0, int(shape[1]), int(shape[0]))
    return ScanArea(box, box, (False,) * 4, "frame", (int(shape[0]), int(shape[1])))


def _shrink(rect: tuple[int, int, int, int], by: tuple[int, int, int, int]):
    x, y, w, h = rect
    left, top, right, bottom = by
    return (x + left, y + top, max(1, w - left - right), max(1, h - top - bottom))


def _data_box(active: np.ndarray) -> tuple[int, int, int, int] | None:
    """``(c0, r0, c1, r1)`` (coarse px, ends exclusive) around the largest region of data cells
    and the regions at least :data:`PART_FRACTION` of its size (data split by a dark band)."""
    n, _, box, _ = cv2.connectedComponentsWithStats(active, connectivity=4)
    if n <= 1:
        return None
    areas = box[1:, cv2.CC_STAT_AREA]
    keep = box[1:][areas >= PART_FRACTION * areas.max()]
    x, y = keep[:, cv2.CC_STAT_LEFT], keep[:, cv2.CC_STAT_TOP]
    x1, y1 = x + keep[:, cv2.CC_STAT_WIDTH], y + keep[:, cv2.CC_STAT_HEIGHT]
    return int(x.min()), int(y.min()), int(x1.max()), int(y1.max())


def margin_level(grey: np.ndarray) -> float:
    """The grey level of the frame's margins: a low percentile of its outer ring (margins are
    black; data that reaches an edge is brighter)."""
    ring = np.concatenate([grey[0], grey[-1], grey[:, 0], grey[:, -1]])
    return float(np.partition(ring, ring.size // 10)[ring.size // 10])


def _coarse_active(grey: np.ndarray, pixel_mm: float) -> tuple[np.ndarray, float, bool]:
    """Coarse cells (1) that are data (most of their pixels above the margin level), the margin
    level, and whether the medium is dark: its sparse scatterers show the data to be much more
    than those cells (module docstring, step 1)."""
    h, w = grey.shape
    if grey.dtype != np.uint8:
        grey = cv2.convertScaleAbs(grey)  # grey levels; the frame's own range saturates at 255
    level = margin_level(grey)
    above = cv2.threshold(grey, level + DARK_DELTA, 255, cv2.THRESH_BINARY)[1]
    frac = cv2.resize(above, (max(1, w // SCALE), max(1, h // SCALE)),
                      interpolation=cv2.INTER_AREA)
    # text, rulers and bars are sparse strokes on black; speckle and noise fill their cells
    active = _clean(cv2.threshold(frac, int(255 * ACTIVE_FRACTION), 1, cv2.THRESH_BINARY)[1],
                    pixel_mm)
    shown = _data_area(_regions(active))
    if shown == 0:
        return active, level, False  # nothing mostly bright: the black-medium paths anyway
    # a dark medium's sparse scatterers: the density of bright pixels around each cell, from
    # the cells' own fractions (a sixteenth of the pixels to filter)
    k = max(3, int(round(SPARSE_WINDOW_MM / (pixel_mm * SCALE))) | 1)
    density = cv2.boxFilter(frac, cv2.CV_32F, (k, k), normalize=True,
                            borderType=cv2.BORDER_REPLICATE)
    sparse = _clean((density >= 255.0 * SPARSE_FRACTION).astype(np.uint8), pixel_mm)
    regions = _regions(sparse)
    dark = _data_area(regions) >= SPARSE_GAIN * shown and _fills_its_box(regions)
    return active, level, dark


def _clean(cells: np.ndarray, pixel_mm: float) -> np.ndarray:
    """Data cells closed (dark speckle cells filled) and opened by a square of about 5 mm
    (text glyphs, ruler ticks and thin lines removed)."""
    k = max(OPEN_PX, int(round(5.0 / (pixel_mm * SCALE))) | 1)
    cells = cv2.morphologyEx(cells, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    return cv2.morphologyEx(cells, cv2.MORPH_OPEN, np.ones((k, k), np.uint8))


def _regions(cells: np.ndarray) -> np.ndarray:
    """``cv2.connectedComponentsWithStats``' rows of the 4-connected regions of data cells
    (the background's left out): labelled once, read by :func:`_data_area` and
    :func:`_fills_its_box`."""
    return cv2.connectedComponentsWithStats(cells, connectivity=4)[2][1:]


def _data_area(regions: np.ndarray) -> int:
    """The cells :func:`_data_box` bounds: the largest region of data cells and those at least
    :data:`PART_FRACTION` of its size; 0 when there is none."""
    if len(regions) == 0:
        return 0
    areas = regions[:, cv2.CC_STAT_AREA]
    return int(areas[areas >= PART_FRACTION * areas.max()].sum())


def _fills_its_box(regions: np.ndarray) -> bool:
    """Whether the largest region of data cells fills :data:`SPARSE_FILL` of its bounding box:
    a rectangle or a sector fan does, the band of a needle's reverberation copies does not."""
    if len(regions) == 0:
        return False
    big = regions[int(np.argmax(regions[:, cv2.CC_STAT_AREA]))]
    box = int(big[cv2.CC_STAT_WIDTH]) * int(big[cv2.CC_STAT_HEIGHT])
    return bool(big[cv2.CC_STAT_AREA] >= SPARSE_FILL * box)


def _edge_lines(grey: np.ndarray, rect: tuple[int, int, int, int], level: float,
                max_px: int) -> tuple[int, int, int, int]:
    """How far (px) each side of ``rect`` must move inward to pass its bright edge lines."""
    x, y, w, h = rect
    crop = grey[y:y + h, x:x + w]
    rows = cv2.reduce(crop, 1, cv2.REDUCE_AVG, dtype=cv2.CV_32F).ravel()  # one mean per row
    cols = cv2.reduce(crop, 0, cv2.REDUCE_AVG, dtype=cv2.CV_32F).ravel()
    out = []
    for prof, from_end in ((cols, False), (rows, False), (cols, True), (rows, True)):
        p = prof[::-1] if from_end else prof
        band = max(2, min(max_px, int(EDGE_BAND_FRAC * p.size)))
        interior = float(np.median(p[band:])) if p.size > 2 * band else float(np.median(p))
        bright = (p[:band] > max(EDGE_RATIO * max(interior - level, 1.0) + level,
                                 level + EDGE_MIN_GREY))
        hits = np.flatnonzero(bright)
        out.append(int(hits[-1]) + 1 if hits.size else 0)
    return out[0], out[1], out[2], out[3]


def _trim(active: np.ndarray, box: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
    """``box`` without its outer rows and columns that are mostly empty (a block of text that
    touches the data), kept where their occupancy reaches :data:`TRIM_FRACTION` of the median."""
    c0, r0, c1, r1 = box
    sub = active[r0:r1, c0:c1].astype(np.float32)
    out = []
    for prof in (sub.mean(1), sub.mean(0)):
        keep = np.flatnonzero(prof >= TRIM_FRACTION * float(np.median(prof)))
        out.append((int(keep[0]), int(keep[-1]) + 1) if keep.size else (0, prof.size))
    (a0, a1), (b0, b1) = out
    return c0 + b0, r0 + a0, c0 + b1, r0 + a1


def _line_box(grey: np.ndarray, level: float) -> tuple[int, int, int, int] | None:
    """``(x0, y0, x1, y1)`` bounded by long bright lines (a probe line, sector edges) near the
    frame's sides, for frames whose data is black; None when there are none."""
    h, w = grey.shape
    if grey.dtype != np.uint8:
        grey = cv2.convertScaleAbs(grey)
    bright = cv2.threshold(grey, min(254.0, level + EDGE_MIN_GREY), 1, cv2.THRESH_BINARY)[1]
    out = []
    for axis, n in ((1, h), (0, w)):  # rows (mean along each row), then columns
        frac = cv2.reduce(bright, axis, cv2.REDUCE_AVG, dtype=cv2.CV_32F).ravel()
        hits = np.flatnonzero(frac >= LINE_FRACTION)
        lo, hi = hits[hits < LINE_SIDE_FRAC * n], hits[hits >= (1.0 - LINE_SIDE_FRAC) * n]
        out.append((int(lo.min()) if lo.size else 0, int(hi.max()) + 1 if hi.size else n,
                    bool(lo.size or hi.size)))
    (y0, y1, rows_found), (x0, x1, cols_found) = out
    return (x0, y0, x1, y1) if rows_found or cols_found else None


def _data_rect(grey: np.ndarray, pixel_mm: float):
    """The data rectangle ``(x, y, w, h)`` from the data cells, else from bright lines, the
    margin level, and the coarse data cells (None when the lines bound the rectangle)."""
    h, w = grey.shape
    u8 = grey if grey.dtype == np.uint8 else cv2.convertScaleAbs(grey)
    if cv2.countNonZero(cv2.threshold(u8, DARK_DELTA, 1, cv2.THRESH_BINARY)[1]) < (
            MIN_FRACTION**2 * h * w):  # too little above black to fill a data rectangle
        return _lines_rect(u8, 0.0), 0.0, None
    active, level, dark = _coarse_active(u8, pixel_mm)
    ch, cw = active.shape
    box = None if dark else _data_box(active)  # a dark medium: as a black one
    if box is not None:
        b = _trim(active, box)
        c0, r0 = b[0] * SCALE, b[1] * SCALE
        c1 = w if b[2] >= cw else b[2] * SCALE  # the last coarse cell covers the remainder
        r1 = h if b[3] >= ch else b[3] * SCALE
        if c1 - c0 >= MIN_FRACTION * w and r1 - r0 >= MIN_FRACTION * h:
            return (c0, r0, c1 - c0, r1 - r0), level, active
    return _lines_rect(u8, level), level, None


def _outline(grey: np.ndarray, level: float):
    """``(rect, coarse cells)`` inside the largest closed bright outline (a sector fan's edges
    drawn around a black medium), or None when no outline encloses :data:`MIN_FRACTION` squared
    of the frame."""
    h, w = grey.shape
    u8 = grey if grey.dtype == np.uint8 else cv2.convertScaleAbs(grey)
    bright = cv2.threshold(u8, min(254.0, level + EDGE_MIN_GREY), 255, cv2.THRESH_BINARY)[1]
    contours, _ = cv2.findContours(bright, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    best = max(contours, key=cv2.contourArea)
    if cv2.contourArea(best) < MIN_FRACTION**2 * h * w:
        return None
    filled = np.zeros((h, w), np.uint8)
    cv2.drawContours(filled, [best], -1, 255, thickness=cv2.FILLED)
    active = cv2.threshold(cv2.resize(filled, (max(1, w // SCALE), max(1, h // SCALE)),
                                      interpolation=cv2.INTER_AREA),
                           int(255 * ACTIVE_FRACTION), 1, cv2.THRESH_BINARY)[1]
    if cv2.countNonZero(cv2.bitwise_and(bright, filled)) > OUTLINE_FILL * cv2.countNonZero(filled):
        return None  # bright inside, not an outline (a needle's echoes and the bead's speckle)
    x, y, bw, bh = cv2.boundingRect(best)
    return (int(x), int(y), int(bw), int(bh)), active


def _fan(active: np.ndarray, rect: tuple[int, int, int, int], shape: tuple[int, int],
         erode_px: int) -> tuple[bool | None, np.ndarray | None]:
    """``(probe_bottom, region)`` of a sector fan in ``rect`` (full px) from the coarse data
    cells; ``(None, None)`` when the data is not fan-shaped (see the module's docstring).

    Per coarse row, the span from the first to the last data cell. A fan's sides slope in over
    its probe's half (its far arc trims only its last rows): the spans a quarter of the height
    from either end differ by :data:`FAN_RATIO`, the narrower at the probe.
    """
    x, y, w, h = rect
    sub = active[y // SCALE:(y + h) // SCALE, x // SCALE:(x + w) // SCALE]
    if sub.shape[0] < 8 or sub.shape[1] < 4:
        return None, None
    any_row = sub.any(axis=1)
    first = np.argmax(sub, axis=1)
    last = sub.shape[1] - 1 - np.argmax(sub[:, ::-1], axis=1)
    span = np.where(any_row, last - first + 1, 0).astype(float)
    if span.mean() >= FAN_FILL * span.max():
        return None, None
    n, k = span.size, max(1, span.size // 16)
    rows = [slice(n // 4 - k, n // 4 + k + 1), slice(3 * n // 4 - k, 3 * n // 4 + k + 1)]
    top, bottom = (float(np.median(span[r])) for r in rows)
    if max(top, bottom) < FAN_RATIO * max(min(top, bottom), 1.0):
        return None, None
    narrow = rows[0] if top < bottom else rows[1]  # a fan narrows on both sides alike
    left = float(np.median(first[narrow])) - float(first[any_row].min())
    right = float(last[any_row].max()) - float(np.median(last[narrow]))
    if min(left, right) < FAN_SYMMETRY * max(left, right):
        return None, None
    full = cv2.resize(active, (shape[1] // SCALE * SCALE, shape[0] // SCALE * SCALE),
                      interpolation=cv2.INTER_NEAREST)
    region = np.zeros(shape, np.uint8)
    region[:full.shape[0], :full.shape[1]] = full
    k = 2 * erode_px + 1
    region = cv2.erode(region, np.ones((k, k), np.uint8), borderType=cv2.BORDER_CONSTANT,
                       borderValue=0)
    region.setflags(write=False)
    return top > bottom, region


def _lines_rect(grey: np.ndarray, level: float) -> tuple[int, int, int, int] | None:
    """The ``(x, y, w, h)`` that long bright lines bound (:func:`_line_box`), if large enough."""
    h, w = grey.shape
    lines = _line_box(grey, level)
    if lines is None:
        return None
    x0, y0, x1, y1 = lines
    ok = x1 - x0 >= MIN_FRACTION * w and y1 - y0 >= MIN_FRACTION * h
    return (x0, y0, x1 - x0, y1 - y0) if ok else None


def _data_on_every_side(grey: np.ndarray) -> bool:
    """Whether the data reaches all four edges (no black margin anywhere): most pixels of every
    edge row and column are above black."""
    sides = (grey[0], grey[-1], grey[:, 0], grey[:, -1])
    return all(np.count_nonzero(s > DARK_DELTA) >= EDGE_DATA_FRACTION * s.size for s in sides)


def find_scan_area(grey: np.ndarray, pixel_mm: float, shrink_px: int) -> ScanArea:
    """The scan area of a grey frame (see the module's docstring).

    Args:
        grey: (H, W) grey frame, uint8 or float32.
        pixel_mm: its pixel spacing (sets the opening's size).
        shrink_px: how far ``inner`` stays inside each side that borders a margin or a bright
            edge (the localizer passes its Gabor kernel's half size plus its border band).

    Returns:
        The :class:`ScanArea`; the whole frame when no data rectangle is found.
    """
    h, w = grey.shape
    if _data_on_every_side(grey):
        return whole_frame(grey.shape)
    rect, level, active = _data_rect(grey, pixel_mm)
    erode = shrink_px + int(round(1.0 / pixel_mm))
    probe_bottom, region = (None, None)
    if active is not None:
        probe_bottom, region = _fan(active, rect, (h, w), erode)
    else:  # a black medium: a sector fan's bright outline may still bound it
        outline = _outline(grey, level)
        fan = (None, None) if outline is None else _fan(outline[1], outline[0], (h, w), erode)
        if fan[1] is not None:  # only a fan's outline: not a blob of bright echoes
            rect, (probe_bottom, region) = outline[0], fan
    if rect is None:
        return whole_frame(grey.shape)
    c0, r0, c1, r1 = rect[0], rect[1], rect[0] + rect[2], rect[1] + rect[3]
    at_frame = (c0 <= SCALE, r0 <= SCALE, c1 >= w - SCALE, r1 >= h - SCALE)
    # bright edge lines only where the data ends inside the frame: at the frame's own edge the
    # border band and the near field already apply (and a bright near field is not a line)
    edges = tuple(0 if f else e for e, f in zip(
        _edge_lines(grey, rect, level, int(round(3.0 / pixel_mm))), at_frame, strict=True))
    margins = tuple(not f for f in at_frame)
    by = tuple(e + (shrink_px if m else 0) for e, m in zip(edges, margins, strict=True))
    if not any(margins):
        if region is None:  # all data: as a frame without margins
            return whole_frame(grey.shape)
        rect = (0, 0, w, h)
    inner = _shrink(rect, by)
    if inner[2] < MIN_FRACTION * w or inner[3] < MIN_FRACTION * h:
        return whole_frame(grey.shape)
    if region is not None:  # the fan's inner part, and its rectangle's
        region = region * _area_mask((h, w), (inner[0], inner[1], inner[0] + inner[2],
                                              inner[1] + inner[3]))
        region.setflags(write=False)
        margins = (True,) * 4
    return ScanArea(rect, inner, margins, "found", (h, w), probe_bottom, region)


@lru_cache(maxsize=64)
def _area_mask(shape: tuple[int, int], box: tuple[int, int, int, int]) -> np.ndarray:
    mask = np.zeros(shape, np.uint8)
    x0, y0, x1, y1 = box
    mask[y0:y1, x0:x1] = 1
    mask.setflags(write=False)
    return mask


def fit_mask(shape: tuple[int, int], area: ScanArea, scale: int, border_px: int,
             near_px: int) -> np.ndarray:
    """Pixels (1) of a frame downscaled by ``scale`` (to ``shape``) the line fit may use.

    Inside ``area.inner``, ``border_px`` (full px) from the frame's edges and ``near_px`` below
    the scan area's top (the probe face: transducer ringing and reverberation). Cached and
    read-only.
    """
    x0, y0, x1, y1 = fit_box((shape[0] * scale, shape[1] * scale), area, border_px, near_px)
    box = (-(-x0 // scale), -(-y0 // scale), x1 // scale, y1 // scale)
    return _with_region(_area_mask(tuple(shape), box), area)


def _with_region(mask: np.ndarray, area: ScanArea) -> np.ndarray:
    """``mask`` and, for a fan, its region resampled to the mask's size."""
    if area.region is None:
        return mask
    h, w = mask.shape
    region = area.region if area.region.shape == (h, w) else cv2.resize(
        area.region, (w, h), interpolation=cv2.INTER_NEAREST)
    return mask * region


def fit_box(full_shape: tuple[int, int], area: ScanArea, border_px: int,
            near_px: int) -> tuple[int, int, int, int]:
    """``(x0, y0, x1, y1)`` (full px, ends exclusive) of :func:`fit_mask`'s pixels (the near
    field on the probe's side: the bottom for a flipped frame)."""
    x, y, w, h = area.inner
    x0, y0 = max(x, border_px), max(y, border_px)
    x1, y1 = min(x + w, full_shape[1] - border_px), min(y + h, full_shape[0] - border_px)
    if area.probe_bottom:
        y1 = min(y1, area.rect[1] + area.rect[3] - near_px)
    else:
        y0 = max(y0, area.rect[1] + near_px)
    return x0, y0, x1, y1


def data_mask(shape: tuple[int, int], area: ScanArea, scale: int) -> np.ndarray | None:
    """Pixels (1) of a frame downscaled by ``scale`` whose filter response may be needle
    evidence: inside ``inner`` on the sides that border a margin (and inside a fan's region);
    None when no side does."""
    if not any(area.margins):
        return None
    x, y, w, h = area.inner
    box = (int(np.ceil(x / scale)), int(np.ceil(y / scale)), (x + w) // scale, (y + h) // scale)
    return _with_region(_area_mask(tuple(shape), box), area)
