"""A small CNN needle localizer: a tip heat map, the shaft's direction, a "needle present" score.

The frame's scan area (:func:`~needle_gym.localization.scan_area.find_scan_area`) is cut out and
fitted, aspect kept, into a fixed input (:class:`Letterbox`, 160 x 120 px by default, grey
standardised per frame: :func:`standardize`). Where nothing is found in a scan area whose data
is a noise floor (:func:`dim_data`: a black medium, of which time-gain compensation may lift
only the deep part above black, so that the area found can leave the needle out), the whole
frame is read once more, and a needle found there only when the network is sure of it.

The network (:func:`build_net`, a three-level encoder-decoder of a few thousand parameters per
level) gives at half (or a quarter of) the input's resolution

- a tip heat map, trained toward a Gaussian at the tip: its peak is read to a fraction of a
  cell by a parabola through the log of the three values about it on each axis
  (:func:`subpixel_peak`; exact for a Gaussian peak);
- a shaft map, trained toward a band along the visible shaft: its weighted second moments give
  the axis (:func:`axis_from_map`), the tip's side of the shaft's centre gives its sense;

and from its deepest features a presence logit and the direction regressed as
``(cos 2a, sin 2a, cos a, sin a)`` (:func:`encode_angle`, :func:`decode_angle`), used when the
shaft map holds too little to fit an axis to.

The heat map's cells are several frame pixels wide, so a second, smaller network (the
*refiner*, :func:`build_refiner`) reads the tip at the frame's own resolution: a crop about the
first network's tip, turned so that the shaft points along +x and resampled to
:data:`REFINER_MM_PER_PX` (:func:`crop_along`), in; a tip heat map of the crop, out. It is
trained on crops about the true tip, jittered as far as the first network errs. Weights without
a refiner run without it. The direction is read at full resolution too, without a network: a
strip along the shaft map's axis, back from the tip, in which the shaft's echo is followed
(:func:`refine_axis`, :mod:`needle_gym.localization.ridge`); the length of echo followed there
backs the network's presence when that is in doubt (:data:`PRESENT_SURE`, :data:`PRESENT_MIN`,
:data:`ECHO_MIN_MM`) where it is a line (:func:`line_contrast`), and a vertical line is no needle
(:data:`STEEPEST_DEG`).

:class:`CNNLocalizer` is the plug-in (``localizer="cnn"``): it loads the shipped weights
(:data:`WEIGHTS_FILE`, with their metadata in :data:`META_FILE`), made by
``needle-gym train-localizer``; without them, choosing it raises :class:`WeightsMissing`, whose
message names that command. torch is imported only when a network is built, so that importing
the localizers needs no torch.

``localizer="cnn_onnx"`` runs the same network with onnxruntime (the ``onnx`` extra) from
:data:`ONNX_FILE`, which :func:`export_onnx` writes beside the weights with their SHA-256 in
its metadata; a file exported from other weights is refused. Both give the same read-out.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from needle_gym.io import atomic_write
from needle_gym.localization.ridge import Ridge, follow_ridge
from needle_gym.localization.scan_area import (
    SCALE,
    ScanArea,
    find_scan_area,
    margin_level,
    whole_frame,
)
from needle_gym.localization.types import LocalizationResult

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
WEIGHTS_FILE = WEIGHTS_DIR / "cnn.pt"
META_FILE = WEIGHTS_DIR / "cnn.json"
ONNX_FILE = WEIGHTS_DIR / "cnn.onnx"
TRAIN_COMMAND = "needle-gym train-localizer"
EXPORT_COMMAND = "needle-gym export-localizer"
BACKENDS = ("torch", "onnx")
ONNX_OPSET = 18
ONNX_OUTPUTS = ("maps", "present", "code")
# maps_stride: input px per heat-map cell (2: a decoder level at half resolution; 4: none, the
# first level a single strided block, fewer operations at the largest sizes: the refiner reads
# the tip). resize: how the scan area is shrunk into the input (part of the model: a network
# runs on the input it was trained on): ``area`` (cv2.INTER_AREA, slow at ratios that are not
# whole), or ``pyramid`` (halved by cv2.pyrDown while it stays twice the input, then one
# bilinear warp)
DEFAULT_ARCH: dict[str, Any] = {"input_wh": [160, 120], "channels": [12, 24, 40],
                                "maps_stride": 2, "resize": "area"}
MAPS_STRIDES = (2, 4)
RESIZES = ("area", "pyramid")
MIN_FRAME_PX = 16  # a frame smaller than this on a side holds no needle to find
PRESENT_THRESHOLD = 0.5  # the network's own presence threshold (its training's validation)
# The localizer's decision (chosen on tune-split scanner-look frames: the network alone at 0.5
# missed weak needles in speckle and took scanners' grey bars for needles): a needle is
# reported when the network is sure, or fairly sure and an echo is followed back from its tip.
PRESENT_SURE = 0.9  # presence at and above which the network's word suffices
PRESENT_MIN = 0.2  # presence below which nothing is reported
ECHO_MIN_MM = 3.0  # the echo followed back from the tip that backs a presence in between
# ... when it is a line: a textured disk (a lesion, a fluid's bead) gives as long an echo, but
# flat across; the line's contrast over its sides (:func:`line_contrast`) on tune frames: at
# least 2.1 behind true tips of a doubtful presence, at most 1.1 behind false ones
LINE_MIN_CONTRAST = 1.5
LINE_MM = (0.5, 3.0)  # the stretch behind the tip it is read over: skipped, then averaged
LINE_CORE_MM, LINE_SIDE_MM = 0.3, 0.7  # the line's half width; its sides from here to the edge
LINE_MM_PER_PX = (0.4, 0.1)  # the strip it is read in: its scale along and across the shaft
LINE_HALF_WIDTH_MM = 1.5  # the strip's half width across the shaft
STEEPEST_DEG = 88.0  # a line steeper than this from the horizontal is no needle (one inserted
# beside the probe is never vertical in its image) but a display's grey bar or ruler; the
# robustness sweep's steepest insertion is 85 deg
# A scan area found whose data is this little above the margins' grey may be a black medium's
# noise floor, of which only the deep part shows (the whole frame is then read once more): the
# found data's median on tune frames, water and water-ethanol about 10-13, gelatin and agar
# above 35 in 19 of 20
DIM_GREY = 16.0
WHOLE_FRAME_MIN_CONTRAST = 2.0  # the line a needle found on that whole frame needs: true tips'
# lines have at least 2.1 (above), a line of a display's text about 1.7
SHAFT_LEVEL = 0.5  # shaft-map cells at or above this probability carry the axis fit
MIN_SHAFT_CELLS = 6  # fewer such cells: the regressed direction is used instead
PEAK_MIN = 0.05  # a tip heat-map peak below this is no tip
DEFAULT_REFINER: dict[str, Any] = {"crop_px": 48, "mm_per_px": 0.1, "channels": [12, 16]}
REFINER_MM_PER_PX = DEFAULT_REFINER["mm_per_px"]
REFINER_PEAK_MIN = 0.1  # a refiner peak below this: the first network's tip is kept
AXIS_MM_PER_PX = (0.4, 0.1)  # the strip the direction is refined in (refine_axis): its scale
# along and across the shaft (across it the line's row is read to a fraction of this),
AXIS_HALF_WIDTH_MM = 1.0  # its half width across the shaft,
AXIS_STRIP_MM = 20.0  # its length back from the tip (the walk ends where the echo does)
AXIS_MAX_CORRECTION_DEG = 10.0  # a larger correction is a walk that left the shaft: not used
AXIS_PASSES = 2  # strips cut, the second along the first's correction ...
AXIS_SECOND_PASS_DEG = 0.5  # ... when that was at least this large
AXIS_CANDIDATE_DEG = 5.0  # the regressed direction is tried too when this far from the map's


class WeightsMissing(FileNotFoundError, ValueError):
    """The CNN localizer's weights (or their metadata) are not where they are looked for (a
    ValueError too: choosing ``cnn`` without them is a bad choice, reported as the others)."""


class BadFrame(ValueError):
    """A frame the localizer cannot read (empty, wrong dtype or shape, not finite)."""


# ----------------------------------------------------------------------------- encodings


def encode_angle(angle_deg: float) -> np.ndarray:
    """A direction (degrees from +x toward +y) as ``(cos 2a, sin 2a, cos a, sin a)``: the axis
    without its sense (continuous across 180 deg), then the sense."""
    a = np.deg2rad(float(angle_deg))
    return np.array([np.cos(2 * a), np.sin(2 * a), np.cos(a), np.sin(a)], np.float32)


def decode_angle(code: Sequence[float]) -> float:
    """The direction in [0, 360) of :func:`encode_angle`'s four numbers (or a network's
    estimate of them): the axis from the first two, its sense the one nearer the last two."""
    c2, s2, c1, s1 = (float(v) for v in code)
    axis = 0.5 * np.arctan2(s2, c2)
    d = np.array([np.cos(axis), np.sin(axis)])
    if d @ np.array([c1, s1]) < 0.0:
        axis += np.pi
    return float(np.rad2deg(axis) % 360.0)


def subpixel_peak(heat: np.ndarray) -> tuple[float, float, float]:
    """The peak of a (H, W) map to a fraction of a cell: ``(col, row, value at the maximum)``.

    On each axis a parabola through the log of the maximum and its two neighbours (a Gaussian
    peak's log is a parabola, so its centre is recovered exactly); at the map's edge, or where
    the three do not make a peak, that axis keeps the whole cell.
    """
    h = np.asarray(heat, dtype=np.float64)
    r, c = np.unravel_index(int(np.argmax(h)), h.shape)
    peak = float(h[r, c])

    def offset(lo: float, mid: float, hi: float) -> float:
        la, lb, lc = (np.log(max(v, 1e-12)) for v in (lo, mid, hi))
        den = la - 2.0 * lb + lc
        return 0.0 if den >= -1e-12 else float(np.clip(0.5 * (la - lc) / den, -0.5, 0.5))

    dc = offset(h[r, c - 1], peak, h[r, c + 1]) if 0 < c < h.shape[1] - 1 else 0.0
    dr = offset(h[r - 1, c], peak, h[r + 1, c]) if 0 < r < h.shape[0] - 1 else 0.0
    return float(c + dc), float(r + dr), peak


def axis_from_map(prob: np.ndarray, level: float = SHAFT_LEVEL,
                  min_cells: int = MIN_SHAFT_CELLS) -> tuple[float, np.ndarray] | None:  # fmt: skip
    """The axis of a shaft probability map: ``(angle in [0, 180), centre (col, row))`` from the
    weighted second moments of the cells at or above ``level``; None when fewer than
    ``min_cells`` are."""
    rows, cols = np.nonzero(prob >= level)
    if rows.size < min_cells:
        return None
    w = prob[rows, cols].astype(np.float64)
    cx, cy = np.average(cols, weights=w), np.average(rows, weights=w)
    dx, dy = cols - cx, rows - cy
    sxx, syy, sxy = np.average(dx * dx, weights=w), np.average(dy * dy, weights=w), np.average(
        dx * dy, weights=w)
    angle = 0.5 * np.degrees(np.arctan2(2.0 * sxy, sxx - syy))
    return float(angle % 180.0), np.array([cx, cy])


def to_cells(points_in: np.ndarray, stride: int = 2) -> np.ndarray:
    """Input px (col, row) to heat-map cells of ``stride`` input px (half-pixel centres, as a
    strided resize)."""
    return (np.asarray(points_in, float) + 0.5) / stride - 0.5


def from_cells(points_cells: np.ndarray, stride: int = 2) -> np.ndarray:
    """Heat-map cells back to input px (the inverse of :func:`to_cells`)."""
    return (np.asarray(points_cells, float) + 0.5) * stride - 0.5


# ----------------------------------------------------------------------------- the input


@dataclass(frozen=True)
class Letterbox:
    """Where a frame's crop went in the network's input: input = (frame - origin) * scale + pad.

    Attributes:
        origin: the crop's top-left corner in frame px (col, row).
        scale: input px per frame px (the same on both axes: angles are kept).
        pad: where the crop's corner lies in the input (col, row).
        size: the input's (width, height).
    """

    origin: tuple[float, float]
    scale: float
    pad: tuple[float, float]
    size: tuple[int, int]

    def to_input(self, points: np.ndarray) -> np.ndarray:
        """Frame px (col, row), one point or many, to input px (pixel centres map to centres)."""
        p = np.asarray(points, float)
        return (p - self.origin + 0.5) * self.scale - 0.5 + self.pad

    def to_frame(self, points: np.ndarray) -> np.ndarray:
        """Input px back to frame px."""
        p = np.asarray(points, float)
        return (p - self.pad + 0.5) / self.scale - 0.5 + self.origin


def grey_frame(frame: Any) -> np.ndarray:
    """The frame as uint8 (H, W): a grey, (H, W, 1), RGB or RGBA uint8 array.

    Raises:
        BadFrame: anything else (another dtype, an empty or tiny frame, another shape).
    """
    if not isinstance(frame, np.ndarray):
        raise BadFrame(f"expected a numpy array, got {type(frame).__name__}")
    if frame.dtype != np.uint8:
        raise BadFrame(f"expected a uint8 frame, got dtype {frame.dtype}")
    img = frame
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[..., 0]
    elif img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(np.ascontiguousarray(img[..., :3]), cv2.COLOR_RGB2GRAY)
    if img.ndim != 2:
        raise BadFrame(f"expected a (H, W) frame, got shape {frame.shape}")
    if min(img.shape) < MIN_FRAME_PX:
        raise BadFrame(f"frame {img.shape[1]}x{img.shape[0]} is smaller than "
                       f"{MIN_FRAME_PX} px on a side")  # fmt: skip
    return np.ascontiguousarray(img)


def shrink(img: np.ndarray, size: tuple[int, int], resize: str = "area") -> np.ndarray:
    """``img`` resized to ``size`` (W, H) by the method ``resize`` names (:data:`RESIZES`)."""
    nw, nh = size
    if resize == "pyramid":
        sx, sy = nw / img.shape[1], nh / img.shape[0]  # output px per input px
        f = 1  # a pyramid level's pixel i lies on the input's pixel f * i (cv2.pyrDown)
        while img.shape[1] >= 2 * nw and img.shape[0] >= 2 * nh:
            img, f = cv2.pyrDown(img), 2 * f
        # output pixel centres on the input's as cv2.resize puts them, (o + 0.5) / s - 0.5
        m = np.array([[1.0 / (sx * f), 0.0, (0.5 / sx - 0.5) / f],
                      [0.0, 1.0 / (sy * f), (0.5 / sy - 0.5) / f]])  # fmt: skip
        return cv2.warpAffine(img, m, (nw, nh), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REPLICATE)  # fmt: skip
    if resize != "area":
        raise ValueError(f"resize={resize!r}: expected one of {', '.join(RESIZES)}")
    interp = cv2.INTER_AREA if nw < img.shape[1] else cv2.INTER_LINEAR
    return cv2.resize(img, (nw, nh), interpolation=interp)


def letterbox(grey: np.ndarray, rect: tuple[int, int, int, int],
              size: tuple[int, int], resize: str = "area") -> tuple[np.ndarray, Letterbox]:
    """The frame's ``rect`` (x, y, w, h) fitted into a black ``size`` (W, H) input, centred,
    aspect kept, shrunk by ``resize`` (:func:`shrink`)."""
    x, y, w, h = (int(v) for v in rect)
    width, height = size
    scale = min(width / w, height / h)
    nw, nh = max(1, min(width, int(round(w * scale)))), max(1, min(height, int(round(h * scale))))
    small = shrink(grey[y:y + h, x:x + w], (nw, nh), resize)
    px, py = (width - nw) // 2, (height - nh) // 2
    out = np.zeros((height, width), np.uint8)
    out[py:py + nh, px:px + nw] = small
    box = Letterbox((float(x), float(y)), float(scale), (float(px), float(py)), (width, height))
    return out, box


def prepare(frame: Any, pixel_mm: float, size: tuple[int, int], resize: str = "area",
            area: ScanArea | None = None) -> tuple[np.ndarray, Letterbox, ScanArea]:
    """A frame as the network's input: its scan area (``area``, else the one found) cut out and
    letterboxed (shrunk by ``resize``, :func:`shrink`).

    Raises:
        BadFrame: a frame :func:`grey_frame` refuses, or a pixel size that is not positive.
    """
    if not (np.isfinite(pixel_mm) and pixel_mm > 0):
        raise BadFrame(f"pixel_mm={pixel_mm!r}: expected a positive number")
    grey = grey_frame(frame)
    if area is None:
        area = find_scan_area(grey, pixel_mm, 0)
    img, box = letterbox(grey, area.rect, size, resize)
    return img, box, area


def standardize(images: np.ndarray) -> np.ndarray:
    """uint8 inputs (..., H, W) as float32, each image to zero mean and unit spread over its
    non-black pixels (a scanner's gain and dynamic range matter less; margins stay low)."""
    x = np.asarray(images, np.float32)
    flat = x.reshape(-1, x.shape[-2] * x.shape[-1])
    data = flat > 0
    n = np.maximum(data.sum(axis=1, keepdims=True), 1)
    mean = (flat * data).sum(axis=1, keepdims=True) / n
    var = (((flat - mean) * data) ** 2).sum(axis=1, keepdims=True) / n
    out = (flat - mean) / np.sqrt(var + 1.0)
    return out.reshape(x.shape).astype(np.float32)


# ----------------------------------------------------------------------------- the network


def require_torch() -> Any:
    try:
        import torch
    except ImportError as exc:  # an optional extra: say which
        raise ImportError("the cnn localizer needs torch (pip install 'needle_gym[rl]')") from exc
    return torch


@lru_cache(maxsize=1)
def _net_class() -> type:
    torch = require_torch()
    nn = torch.nn

    def block(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> Any:
        return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, dilation, dilation, bias=False),
                             nn.BatchNorm2d(cout), nn.ReLU(inplace=True))  # fmt: skip

    class TipNet(nn.Module):
        """Encoder (three strided levels, dilated context at the deepest), a decoder with skip
        connections back to half resolution, and the heads (module docstring)."""

        def __init__(self, channels: Sequence[int], maps_stride: int = 2) -> None:
            super().__init__()
            c1, c2, c3 = (int(c) for c in channels)
            self.half = maps_stride == 2  # a decoder level at half resolution
            self.enc1 = nn.Sequential(block(1, c1, 2), *([block(c1, c1)] if self.half else []))
            self.enc2 = nn.Sequential(block(c1, c2, 2), block(c2, c2))
            self.enc3 = nn.Sequential(block(c2, c3, 2), block(c3, c3, 1, 2), block(c3, c3, 1, 4))
            self.lat3, self.dec2 = nn.Conv2d(c3, c2, 1), block(c2, c2)
            if self.half:
                self.lat2, self.dec1 = nn.Conv2d(c2, c1, 1), block(c1, c1)
            self.maps = nn.Conv2d(c1 if self.half else c2, 2, 1)  # tip, shaft
            self.glob = nn.Linear(2 * c3, 5)  # presence, then (cos 2a, sin 2a, cos a, sin a)

        def forward(self, x: Any) -> tuple[Any, Any, Any]:
            f1 = self.enc1(x)
            f2 = self.enc2(f1)
            f3 = self.enc3(f2)
            up = nn.functional.interpolate
            d = self.dec2(f2 + up(self.lat3(f3), size=f2.shape[-2:], mode="bilinear"))
            if self.half:
                d = self.dec1(f1 + up(self.lat2(d), size=f1.shape[-2:], mode="bilinear"))
            pooled = torch.cat([f3.mean(dim=(2, 3)), f3.amax(dim=(2, 3))], dim=1)
            g = self.glob(pooled)
            return self.maps(d), g[:, 0], g[:, 1:]

    return TipNet


def build_net(arch: Mapping[str, Any] | None = None) -> Any:
    """A fresh network for ``arch`` (``channels``: three widths, ``maps_stride``; default
    :data:`DEFAULT_ARCH`)."""
    arch = {**DEFAULT_ARCH, **(arch or {})}
    w, h = arch["input_wh"]
    if w % 8 or h % 8:
        raise ValueError(f"input_wh={arch['input_wh']}: both must be multiples of 8")
    if arch["resize"] not in RESIZES:
        raise ValueError(f"resize={arch['resize']!r}: expected one of {', '.join(RESIZES)}")
    if arch["maps_stride"] not in MAPS_STRIDES:
        raise ValueError(f"maps_stride={arch['maps_stride']!r}: expected one of "
                         f"{', '.join(map(str, MAPS_STRIDES))}")  # fmt: skip
    return _net_class()(arch["channels"], int(arch["maps_stride"]))


@lru_cache(maxsize=1)
def _refiner_class() -> type:
    torch = require_torch()
    nn = torch.nn

    class TipRefiner(nn.Module):
        """Full-resolution convolutions, dilated to see about 3.5 mm, to one tip heat map."""

        def __init__(self, channels: Sequence[int]) -> None:
            super().__init__()
            c1, c2 = (int(c) for c in channels)

            def block(cin: int, cout: int, dilation: int) -> Any:
                return nn.Sequential(nn.Conv2d(cin, cout, 3, 1, dilation, dilation, bias=False),
                                     nn.BatchNorm2d(cout), nn.ReLU(inplace=True))  # fmt: skip

            self.body = nn.Sequential(block(1, c1, 1), block(c1, c1, 2), block(c1, c2, 4),
                                      block(c2, c2, 8), block(c2, c1, 2))  # fmt: skip
            self.head = nn.Conv2d(c1, 1, 1)

        def forward(self, x: Any) -> Any:
            return self.head(self.body(x))[:, 0]

    return TipRefiner


def build_refiner(arch: Mapping[str, Any] | None = None) -> Any:
    """A fresh refiner for ``arch`` (``channels``: two widths; default :data:`DEFAULT_REFINER`)."""
    arch = {**DEFAULT_REFINER, **(arch or {})}
    return _refiner_class()(arch["channels"])


def crop_along(grey: np.ndarray, centre_px: np.ndarray, angle_deg: float, pixel_mm: float,
               size: int | tuple[int, int] = DEFAULT_REFINER["crop_px"],
               mm_per_px: float | tuple[float, float] = REFINER_MM_PER_PX,
               border: int = cv2.BORDER_CONSTANT) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """A crop of ``grey`` centred on ``centre_px``, its +x along ``angle_deg``, at ``mm_per_px``
    (or (along x, along y)); and the 2 x 3 affine from crop px to frame px. ``size``: the
    side, or (width, height)."""
    w, h = (size, size) if isinstance(size, int | np.integer) else (int(size[0]), int(size[1]))
    sx, sy = np.broadcast_to(np.asarray(mm_per_px, float), (2,)) / pixel_mm  # frame px per crop px
    a = np.radians(angle_deg)
    d, n = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
    c = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    lin = np.stack([sx * d, sy * n], axis=1)  # columns: where crop +x and +y go in the frame
    affine = np.hstack([lin, (np.asarray(centre_px, float) - lin @ c)[:, None]])
    crop = cv2.warpAffine(grey, affine, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=border)  # fmt: skip
    return crop, affine


def refine_axis(grey: np.ndarray, tip: np.ndarray, angle_deg: float, pixel_mm: float,
                length_mm: float = AXIS_STRIP_MM) -> tuple[float, Ridge]:  # fmt: skip
    """The shaft's direction (degrees) read by following its echo back from ``tip`` along
    ``angle_deg`` over ``length_mm`` (:func:`~needle_gym.localization.ridge.follow_ridge`), and
    what was followed; ``angle_deg`` itself, with nothing followed, where no line is followed
    or the correction is implausibly large."""
    along, across = AXIS_MM_PER_PX
    length_px = max(2, int(round(length_mm / along)))
    height_px = 2 * int(round(AXIS_HALF_WIDTH_MM / across)) + 1
    angle, ridge = float(angle_deg), Ridge(0.0, 0.0)
    for _ in range(AXIS_PASSES):  # a second strip along the first correction: a shaft far off
        d = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])  # the first leaves
        centre = np.asarray(tip, float) - d * (length_px - 1) / 2.0 * along / pixel_mm
        strip, _ = crop_along(grey, centre, angle, pixel_mm, (length_px, height_px),
                              AXIS_MM_PER_PX, cv2.BORDER_REPLICATE)  # fmt: skip
        ridge = follow_ridge(strip, AXIS_MM_PER_PX)
        angle += ridge.correction_deg
        if abs(ridge.correction_deg) < AXIS_SECOND_PASS_DEG:
            break
    if abs((angle - angle_deg + 180.0) % 360.0 - 180.0) > AXIS_MAX_CORRECTION_DEG:
        return float(angle_deg), Ridge(0.0, 0.0)
    return float(angle % 360.0), ridge


def line_contrast(grey: np.ndarray, tip: np.ndarray, angle_deg: float, pixel_mm: float) -> float:
    """How line-like the echo behind ``tip`` is: the strip behind it along ``angle_deg``
    (:data:`LINE_MM`) averaged along, the brightest row within :data:`LINE_CORE_MM` of the axis
    over the median of the rows beyond :data:`LINE_SIDE_MM`, in units of those sides' spread.
    A shaft stands out of its sides; a textured disk or a band as wide as the strip does not."""
    along, across = LINE_MM_PER_PX
    skip_mm, length_mm = LINE_MM
    length_px = max(2, int(round(length_mm / along)))
    height_px = 2 * int(round(LINE_HALF_WIDTH_MM / across)) + 1
    d = np.array([np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))])
    back_mm = skip_mm + (length_px - 1) / 2.0 * along
    strip, _ = crop_along(grey, np.asarray(tip, float) - d * back_mm / pixel_mm, angle_deg,
                          pixel_mm, (length_px, height_px), LINE_MM_PER_PX,
                          cv2.BORDER_REPLICATE)  # fmt: skip
    rows = strip.astype(np.float32)
    profile = rows.mean(axis=1)
    c = height_px // 2
    core, side = int(round(LINE_CORE_MM / across)), int(round(LINE_SIDE_MM / across))
    sides = np.r_[0:c - side, c + side + 1:height_px]
    spread = float(rows[sides].std()) + 1.0  # grey levels: a black fluid's sides are not zero
    return float((profile[c - core:c + core + 1].max() - np.median(profile[sides])) / spread)


def best_axis(grey: np.ndarray, tip: np.ndarray, candidates_deg: Sequence[float],
              pixel_mm: float) -> tuple[float, Ridge]:  # fmt: skip
    """Of the candidate directions, refined (:func:`refine_axis`), the one along which the
    longest echo was followed (the first on a tie), and what was followed there; candidates
    within :data:`AXIS_CANDIDATE_DEG` of an earlier one are not tried again."""
    best: tuple[float, Ridge] | None = None
    tried: list[float] = []
    for cand in candidates_deg:
        if any(abs((cand - t + 180.0) % 360.0 - 180.0) < AXIS_CANDIDATE_DEG for t in tried):
            continue
        tried.append(float(cand))
        angle, ridge = refine_axis(grey, tip, cand, pixel_mm)
        if best is None or ridge.length_mm > best[1].length_mm:
            best = (angle, ridge)
    assert best is not None, "no candidate direction"
    return best


def crop_to_frame(affine: np.ndarray, points: np.ndarray) -> np.ndarray:
    return np.asarray(points, float) @ affine[:, :2].T + affine[:, 2]


def frame_to_crop(affine: np.ndarray, points: np.ndarray) -> np.ndarray:
    return (np.asarray(points, float) - affine[:, 2]) @ np.linalg.inv(affine[:, :2]).T


def parameter_count(net: Any) -> int:
    """The network's trainable parameters."""
    return int(sum(p.numel() for p in net.parameters() if p.requires_grad))


@dataclass(frozen=True)
class Reading:
    """One input's read-out, in input px (None where nothing is found)."""

    present: float  # the presence probability
    tip_in: np.ndarray | None
    angle_deg: float | None  # the direction from the shaft toward the tip
    axis_point_in: np.ndarray | None  # the shaft map's centre (or the tip)
    peak: float  # the tip heat map's maximum
    code_deg: float | None = None  # the regressed direction (the shaft map's may differ)


def read_out(maps: np.ndarray, present_logit: float, code: np.ndarray,
             threshold: float = PRESENT_THRESHOLD, stride: int = 2) -> Reading:  # fmt: skip
    """The tip, direction and presence from one input's network outputs (numpy): ``maps`` the
    (2, h, w) tip and shaft logits in cells of ``stride`` input px, ``present_logit``, ``code``
    the regressed direction."""
    present = float(1.0 / (1.0 + np.exp(-float(present_logit))))
    probs = 1.0 / (1.0 + np.exp(-np.asarray(maps, np.float64)))
    cx, cy, peak = subpixel_peak(probs[0])
    if present < threshold or peak < PEAK_MIN or not np.all(np.isfinite(code)):
        return Reading(present, None, None, None, peak)
    tip = from_cells(np.array([cx, cy]), stride)
    code_deg = decode_angle(code)
    fitted = axis_from_map(probs[1])
    if fitted is None:
        return Reading(present, tip, code_deg, tip, peak, code_deg)
    axis_deg, centre_cells = fitted
    centre = from_cells(centre_cells, stride)
    d = np.array([np.cos(np.radians(axis_deg)), np.sin(np.radians(axis_deg))])
    toward = tip - centre
    if np.hypot(*toward) < 1.0:  # the tip on the centre (a short shaft): the regressed sense
        toward = np.array([code[2], code[3]], float)
    if d @ toward < 0.0:
        d = -d
    return Reading(present, tip, float(np.degrees(np.arctan2(d[1], d[0])) % 360.0), centre, peak,
                   code_deg)  # fmt: skip


# ----------------------------------------------------------------------------- the plug-in


def _missed(reason: str, step_ms: dict[str, float], area: ScanArea | None = None
            ) -> LocalizationResult:  # fmt: skip
    return LocalizationResult(False, None, None, None, None, None, None, 0.0, reason, step_ms,
                              area)  # fmt: skip


def load_meta(meta_path: str | Path = META_FILE) -> dict[str, Any]:
    """The weights' metadata (architecture, training config hash, figures).

    Raises:
        WeightsMissing: no file there (the message names the command that makes it).
    """
    path = Path(meta_path)
    if not path.is_file():
        raise WeightsMissing(f"the cnn localizer's metadata {path} is missing: train it with "
                             f"`{TRAIN_COMMAND}` (configs/localizer/cnn.yaml)")  # fmt: skip
    return json.loads(path.read_text())


def file_sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def export_onnx(weights: str | Path = WEIGHTS_FILE, out: str | Path | None = None,
                meta: str | Path | None = None) -> Path:
    """Export the network of ``weights`` to ONNX (default: beside them, ``.onnx``), with the
    weights' SHA-256 in the model's metadata, written atomically; returns the file.

    Raises:
        WeightsMissing: no weights or metadata at ``weights``.
        ImportError: torch's exporter lacks ``onnx``/``onnxscript`` (the ``onnx`` extra).
    """
    weights = Path(weights)
    out = Path(out) if out is not None else weights.with_suffix(".onnx")
    loc = CNNLocalizer(weights, meta)
    try:
        import onnx  # noqa: F401  (torch's exporter needs both)
        import onnxscript  # noqa: F401
    except ImportError as exc:
        raise ImportError(f"exporting to ONNX needs onnx and onnxscript: pip install "
                          f"'needle-gym[onnx]' ({exc})") from exc  # fmt: skip
    w, h = loc.size
    _export_one(loc.net, (h, w), list(ONNX_OUTPUTS), weights, out)
    if loc.refiner is not None:
        side = int(loc.refiner_arch["crop_px"])
        _export_one(loc.refiner, (side, side), ["tip"], weights, refiner_onnx_path(out))
    return out


def refiner_onnx_path(onnx_path: Path) -> Path:
    """Where the refiner's export goes beside the first network's."""
    return onnx_path.with_name(f"{onnx_path.stem}_refiner.onnx")


def _export_one(net: Any, hw: tuple[int, int], outputs: list[str], weights: Path,
                out: Path) -> None:  # fmt: skip
    torch = require_torch()
    logging.getLogger("torch.onnx").setLevel(logging.ERROR)  # its per-op registry chatter
    with warnings.catch_warnings():  # torch's own deprecations inside its exporter
        warnings.simplefilter("ignore", FutureWarning)
        program = torch.onnx.export(net, (torch.zeros(1, 1, *hw),), input_names=["image"],
                                    output_names=outputs, opset_version=ONNX_OPSET,
                                    dynamic_shapes=({0: torch.export.Dim("batch")},),
                                    dynamo=True, verbose=False)  # fmt: skip
    model = program.model_proto
    entry = model.metadata_props.add()
    entry.key, entry.value = "weights_sha256", file_sha256(weights)
    atomic_write(out, model.SerializeToString())


class _OnnxNet:
    """The exported network in an onnxruntime session (``threads`` intra-op threads)."""

    def __init__(self, path: Path, weights: Path, threads: int,
                 outputs: Sequence[str] = ONNX_OUTPUTS) -> None:  # fmt: skip
        self.outputs = list(outputs)
        try:
            import onnxruntime as ort
        except ImportError as exc:
            raise ImportError("localizer cnn_onnx needs onnxruntime: pip install "
                              "'needle-gym[onnx]'") from exc  # fmt: skip
        if not path.is_file():
            raise WeightsMissing(f"the cnn localizer's ONNX export {path} is missing: make it "
                                 f"with `{EXPORT_COMMAND}`")  # fmt: skip
        opts = ort.SessionOptions()
        opts.intra_op_num_threads, opts.inter_op_num_threads = threads, 1
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        made_from = self.session.get_modelmeta().custom_metadata_map.get("weights_sha256")
        if made_from != file_sha256(weights):
            raise ValueError(f"{path} was exported from other weights than {weights}: export "
                             f"it again with `{EXPORT_COMMAND}`")  # fmt: skip

    def __call__(self, x: np.ndarray) -> list[np.ndarray]:
        return self.session.run(self.outputs, {"image": x})


class CNNLocalizer:
    """The CNN localizer behind the plug-in protocol.

    The network finds the needle's direction itself, so that it works with and without the
    planned angle alike; of the prior, only the planned angle's sense is used: where the
    direction found points against it, the network took the shaft's far end for the tip, and
    the tip is moved to where the echo followed back from there ends (:meth:`other_end`).

    Args:
        weights: the state dict file (default :data:`WEIGHTS_FILE`): the first network's, or
            ``{"net": ..., "refiner": ...}``.
        meta: its metadata JSON (default: beside it, the weights' name with ``.json``).
        threads: intra-op threads for inference (default 1: one core's share, as the env's
            other stages).
        backend: ``torch`` or ``onnx`` (onnxruntime on the export beside the weights).

    Raises:
        WeightsMissing: the weights, their metadata or (``onnx``) their export are missing;
            the message names the command that makes them.
        ValueError: an unknown backend, or an ONNX export of other weights.
        ImportError: torch (or, for ``onnx``, onnxruntime) is not installed.
    """

    def __init__(self, weights: str | Path | None = None, meta: str | Path | None = None,
                 threads: int = 1, backend: str = "torch") -> None:  # fmt: skip
        if backend not in BACKENDS:
            raise ValueError(f"backend={backend!r}: expected one of {', '.join(BACKENDS)}")
        path = Path(weights) if weights is not None else WEIGHTS_FILE
        if not path.is_file():
            raise WeightsMissing(f"the cnn localizer's weights {path} are missing: train them "
                                 f"with `{TRAIN_COMMAND}` (configs/localizer/cnn.yaml), or "
                                 "choose another localizer")  # fmt: skip
        self.meta = load_meta(meta if meta is not None else path.with_suffix(".json"))
        torch = require_torch()
        self.arch = {**DEFAULT_ARCH, **self.meta.get("arch", {})}
        self.size = (int(self.arch["input_wh"][0]), int(self.arch["input_wh"][1]))
        self.stride = int(self.arch["maps_stride"])
        self.threads = int(threads)
        self.net = build_net(self.arch)
        state = torch.load(path, map_location="cpu", weights_only=True)
        nets = state if "net" in state else {"net": state}  # the first network alone, or both
        self.net.load_state_dict(nets["net"])
        self.net.eval()
        self.refiner_arch = {**DEFAULT_REFINER, **self.meta.get("refiner", {})}
        self.refiner = None
        if nets.get("refiner") is not None:
            self.refiner = build_refiner(self.refiner_arch)
            self.refiner.load_state_dict(nets["refiner"])
            self.refiner.eval()
        self.backend = backend
        self.onnx = self.onnx_refiner = None
        if backend == "onnx":
            self.onnx = _OnnxNet(path.with_suffix(".onnx"), path, self.threads)
            if self.refiner is not None:
                self.onnx_refiner = _OnnxNet(refiner_onnx_path(path.with_suffix(".onnx")), path,
                                             self.threads, ["tip"])  # fmt: skip

    def run(self, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The network on uint8 inputs (N, H, W): maps (N, 2, h, w), presence logits (N,),
        direction codes (N, 4), as numpy."""
        if self.onnx is not None:
            maps, present, code = self.onnx(standardize(inputs)[:, None])
            return maps, present, code
        torch = require_torch()
        if torch.get_num_threads() != self.threads:
            torch.set_num_threads(self.threads)
        x = torch.from_numpy(standardize(inputs)[:, None])
        with torch.inference_mode():
            maps, present, code = self.net(x)
        return maps.numpy(), present.numpy(), code.numpy()

    def run_refiner(self, crops: np.ndarray) -> np.ndarray:
        """The refiner on uint8 crops (N, S, S): tip logits (N, S, S), as numpy."""
        if self.onnx_refiner is not None:
            return self.onnx_refiner(standardize(crops)[:, None])[0]
        torch = require_torch()
        with torch.inference_mode():
            return self.refiner(torch.from_numpy(standardize(crops)[:, None])).numpy()

    def refine(self, grey: np.ndarray, tip: np.ndarray, angle_deg: float,
               pixel_mm: float) -> np.ndarray:  # fmt: skip
        """The tip read by the refiner about the first network's ``tip`` (frame px); that tip
        itself where the refiner finds none."""
        crop, affine = crop_along(grey, tip, angle_deg, pixel_mm,
                                  int(self.refiner_arch["crop_px"]),
                                  float(self.refiner_arch["mm_per_px"]))  # fmt: skip
        heat = 1.0 / (1.0 + np.exp(-self.run_refiner(crop[None])[0].astype(np.float64)))
        cx, cy, peak = subpixel_peak(heat)
        return tip if peak < REFINER_PEAK_MIN else crop_to_frame(affine, np.array([cx, cy]))

    def other_end(self, grey: np.ndarray, start: np.ndarray, angle_deg: float,
                  pixel_mm: float, area: ScanArea) -> tuple[np.ndarray, float, Ridge] | None:
        """The shaft's other end as the tip, where the planned direction says the network took
        the shaft's far end (its entry into the frame) for the tip: the echo is followed back
        from the first network's ``start`` (the refiner, trained about tips, is no guide at an
        entry) as far as it goes, and where it ends is refined, the direction turned. None when
        no echo is followed that far or none is followed back from there."""
        whole_mm = float(np.hypot(*grey.shape)) * pixel_mm
        angle_deg, ridge = refine_axis(grey, start, angle_deg, pixel_mm, whole_mm)
        if ridge.reach_mm < ECHO_MIN_MM:
            return None
        d = np.array([np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))])
        far, back = start - d * ridge.reach_mm / pixel_mm, (angle_deg + 180.0) % 360.0
        if self.refiner is not None:
            far = self.refine(grey, far, back, pixel_mm)
        if not (np.all(np.isfinite(far)) and area.contains(far)):
            return None
        angle, behind = refine_axis(grey, far, back, pixel_mm)
        return None if behind.length_mm < ECHO_MIN_MM else (far, angle, behind)

    def localize(self, frame: np.ndarray, pixel_mm: float, prior: Any = None
                 ) -> LocalizationResult:  # fmt: skip
        """Find the tip in ``frame`` (see :class:`~needle_gym.localization.plugins.
        PluginLocalizer`); a frame it cannot read is a miss with the reason."""
        t0 = time.perf_counter()
        try:
            grey = grey_frame(frame)  # once: the refiner reads the same grey frame
            img, box, area = prepare(grey, float(pixel_mm), self.size, self.arch["resize"])
        except (BadFrame, TypeError, ValueError) as exc:
            return _missed(f"cnn: {exc}", {})
        found = self._read(grey, float(pixel_mm), prior, img, box, area, t0)
        t0 = time.perf_counter()
        if found.detected or area.source != "found" or not dim_data(grey, area):
            return found
        # a black medium whose only grey is the deep part that time-gain compensation lifts
        # out of the noise floor has its scan area found there alone, the needle above it: the
        # whole frame once more, margins and all, so a needle found there is believed only when
        # the network is sure of it and a clear line of echo runs back from its tip (a display's
        # grey bar or a line of text is not one)
        area = whole_frame(grey.shape)
        img, box, _ = prepare(grey, float(pixel_mm), self.size, self.arch["resize"], area)
        again = self._read(grey, float(pixel_mm), prior, img, box, area, t0)
        believed = (again.detected and again.confidence >= PRESENT_SURE
                    and echo_is_a_line(grey, again.tip_px, again.angle_deg, float(pixel_mm),
                                       WHOLE_FRAME_MIN_CONTRAST))  # fmt: skip
        kept, other, label = (again, found, "first") if believed else (found, again, "retry")
        kept.step_ms.update({f"{label}_{k}": v for k, v in other.step_ms.items()})
        return kept

    def _read(self, grey: np.ndarray, pixel_mm: float, prior: Any, img: np.ndarray,
              box: Letterbox, area: ScanArea, t0: float) -> LocalizationResult:
        """:meth:`localize` on the network's input ``img`` cut from ``area`` of ``grey``."""
        t1 = time.perf_counter()
        maps, present, code = self.run(img[None])
        t2 = time.perf_counter()
        r = read_out(maps[0], float(present[0]), code[0], PRESENT_MIN, self.stride)
        ms = {"prepare": (t1 - t0) * 1e3, "network": (t2 - t1) * 1e3,
              "read_out": (time.perf_counter() - t2) * 1e3}
        if r.tip_in is None:
            return _missed(f"cnn: no needle (presence {r.present:.2f}, peak {r.peak:.2f})", ms,
                           area)  # fmt: skip
        tip = first = box.to_frame(r.tip_in)
        if self.refiner is not None and np.all(np.isfinite(tip)):
            t3 = time.perf_counter()
            tip = self.refine(grey, tip, r.angle_deg, float(pixel_mm))
            ms["refine"] = (time.perf_counter() - t3) * 1e3
        t4 = time.perf_counter()
        planned = getattr(prior, "planned_angle_deg", None)
        if not (np.all(np.isfinite(tip)) and area.contains(tip)):
            # sure of a needle, the network took the shaft's end where it enters the scan
            # area (its near field, an edge) for the tip: the tip is the echo's other end
            other = None
            if r.present >= PRESENT_SURE and np.all(np.isfinite(first)):
                other = self.other_end(grey, first, r.angle_deg, float(pixel_mm), area)
            if other is None or (planned is not None and np.cos(
                    np.radians(other[1] - float(planned))) < 0.0):  # fmt: skip
                return _missed("cnn: the tip found lies outside the scan area", ms, area)
            (tip, angle, ridge), turned = other, True
        else:
            # the shaft map's axis, the regressed direction and the plan's: a bright edge in
            # the map (a scanner's grey bar, a reverberation's band) can turn its axis far off
            # the shaft's, and on a faint steep shaft both of the network's directions can be
            # tens of degrees off while its tip is right (the plan is what the Gabor localizer
            # is given)
            candidates = [r.angle_deg, r.code_deg] + ([] if planned is None else [float(planned)])
            angle, ridge = best_axis(grey, tip, candidates, float(pixel_mm))
            turned = False
        if not turned and planned is not None and np.cos(
                np.radians(angle - float(planned))) < 0.0:  # fmt: skip
            # against the plan: either the network took the shaft's far end for the tip, or
            # the sense of a short shaft's map is a guess; the end with the longer echo behind
            # it along the planned sense is the tip, and the sense is the plan's either way
            kept = (tip, *refine_axis(grey, tip, (angle + 180.0) % 360.0, float(pixel_mm)))
            other = self.other_end(grey, first, angle, float(pixel_mm), area)
            better = other is not None and other[2].length_mm > kept[2].length_mm
            tip, angle, ridge = other if better else kept
        ms["axis"] = (time.perf_counter() - t4) * 1e3
        if r.present < PRESENT_SURE:
            if ridge.length_mm < ECHO_MIN_MM:
                return _missed(f"cnn: no needle (presence {r.present:.2f}, "
                               f"{ridge.length_mm:.1f} mm of echo behind the tip)", ms, area)
            contrast = line_contrast(grey, tip, angle, float(pixel_mm))
            if contrast < LINE_MIN_CONTRAST:
                return _missed(f"cnn: no needle (presence {r.present:.2f}; the echo behind the "
                               f"tip is no line: contrast {contrast:.1f})", ms, area)  # fmt: skip
        if abs(np.sin(np.radians(angle))) > np.sin(np.radians(STEEPEST_DEG)):
            return _missed(f"cnn: a vertical line ({angle:.0f} deg), no needle", ms, area)
        d = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
        # on the refined axis, as far behind the tip as the shaft map's centre
        axis_point = tip - d * float(np.hypot(*(tip - box.to_frame(r.axis_point_in))))
        return LocalizationResult(True, tip, tip * float(pixel_mm), angle, axis_point, d, None,
                                  r.present, "", ms, area)  # fmt: skip


def echo_is_a_line(grey: np.ndarray, tip: np.ndarray, angle_deg: float, pixel_mm: float,
                   min_contrast: float = LINE_MIN_CONTRAST) -> bool:
    """Whether at least :data:`ECHO_MIN_MM` of echo is followed back from ``tip`` along
    ``angle_deg`` and it is a line of at least ``min_contrast`` (:func:`line_contrast`)."""
    _, ridge = refine_axis(grey, tip, angle_deg, pixel_mm)
    return (ridge.length_mm >= ECHO_MIN_MM
            and line_contrast(grey, tip, angle_deg, pixel_mm) >= min_contrast)


def dim_data(grey: np.ndarray, area: ScanArea) -> bool:
    """Whether the data in ``area`` is a black medium's noise floor: its median grey (every
    :data:`~needle_gym.localization.scan_area.SCALE`-th pixel) at most :data:`DIM_GREY` above
    the margins'."""
    x, y, w, h = area.rect
    sample = grey[y:y + h:SCALE, x:x + w:SCALE]
    return bool(sample.size) and float(np.median(sample)) <= margin_level(grey) + DIM_GREY


@lru_cache(maxsize=4)
def _shared(weights: str, backend: str) -> CNNLocalizer:
    return CNNLocalizer(weights, backend=backend)


def shipped_localizer(backend: str = "torch") -> CNNLocalizer:
    """The localizer of the shipped weights, loaded once per process and shared (it keeps no
    state between frames): what ``localizer="cnn"`` (``"cnn_onnx"``: ``backend="onnx"``) builds.

    Raises:
        WeightsMissing: the weights (or their export) are missing; the message names the
            command that makes them.
    """
    return _shared(str(WEIGHTS_FILE), backend)
