"""A scanner's display chain over rendered frames: what a screen grab of a real scanner shows.

The renderer makes the B-mode image itself; a frame a user localizes comes from a scanner's
screen or video output: resampled to the display's pixel size, maybe mirrored, with the
scanner's own gain, TGC and dynamic range, speckle reduction or spatial compounding, a visible
noise floor, bright probe line and sector edges, inside black margins that carry interface
text, a grey bar and a depth ruler; flipped up/down (the probe at the bottom), and cut to a
curved probe's sector fan (black outside it). :func:`apply_look` applies a
:class:`ScannerLook` to one rendered frame (or to several looks of it, for compounding) and
returns where the renderer's pixels went, so that the truth follows; :func:`random_look` draws
a look from a generator.

    look = random_look(rng)
    out = apply_look([frame], look, render_pixel_mm=0.08, render_dr_db=70.0, rng=rng)
    tip_out = out.to_output(truth.visible_tip_px)

Levels: the renderer's grey ``g`` is ``g / (255 / render_dr_db)`` dB above display black; the
look's gain and TGC add dB, and ``dynamic_range_db`` maps the result back to grey, centred on
the renderer's mid level (a look with gain 0, no TGC and the renderer's range is the identity).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

INTERFACE_LINES = ("LOGIQ  11L  MI 0.9  TIs 0.2", "B  Gn 48  DR 66  FR 25 Hz",
                   "Frq 10.0  D 3.8 cm  AO 100%", "Needle  In-plane")

FLIP_FRACTION = 0.25  # of the random looks are flipped up/down
FAN_FRACTION = 0.3  # of the random looks are a curved probe's sector fan
FAN_DEG = (50.0, 80.0)  # its full angle
FAN_NEAR_FRAC = 0.04  # the fan's near arc (the probe face) this fraction of the height down


@dataclass(frozen=True)
class ScannerLook:
    """One display-chain setting (pixel sizes in mm, levels in dB, margins in output px).

    Attributes:
        pixel_mm: the output frame's pixel size (the rendered frame is resampled to it).
        mirror: flip left-right (the scanner's L/R invert).
        margins_px: black margins (left, top, right, bottom).
        text: interface text in the margins (and a grey bar in a wide right margin).
        ruler: a depth ruler (ticks every mm, long every 5 mm) beside the scan area.
        sector_edges: bright lines on the scan area's edges (the probe line on top).
        edge_grey: their grey level.
        gain_db: gain added everywhere.
        tgc_db: gain added at the top and at the bottom of the image (linear in depth between).
        dynamic_range_db: the display's dynamic range.
        noise_grey: a visible electronic noise floor (Rayleigh, this scale in grey levels).
        speckle_reduction: 0 (off) to 1: an edge-preserving (bilateral) smoothing, blended in.
        shadow_db: echo loss in a vertical band (an acoustic shadow from above), 0: none.
        shadow_mm: the band's (x0, x1) in the rendered image's mm.
        flip: flip up/down (the probe at the bottom of the frame).
        fan_deg: a curved probe's sector: the image is cut to a fan of this full angle whose
            apex is above its top centre and whose side edges meet the image's sides half way
            down (0: a linear probe's rectangle).
    """

    pixel_mm: float = 0.08
    mirror: bool = False
    margins_px: tuple[int, int, int, int] = (0, 0, 0, 0)
    text: bool = False
    ruler: bool = False
    sector_edges: bool = False
    edge_grey: int = 200
    gain_db: float = 0.0
    tgc_db: tuple[float, float] = (0.0, 0.0)
    dynamic_range_db: float = 70.0
    noise_grey: float = 0.0
    speckle_reduction: float = 0.0
    shadow_db: float = 0.0
    shadow_mm: tuple[float, float] = (0.0, 0.0)
    flip: bool = False
    fan_deg: float = 0.0


@dataclass(frozen=True)
class LookedFrame:
    """A frame after the display chain.

    Attributes:
        image: the uint8 output frame.
        matrix: 2x3 map from the rendered frame's px (col, row) to the output's.
        pixel_mm: the output's pixel size.
        scan_rect: ``(x, y, w, h)`` of the ultrasound data in the output.
        mirror: whether left and right were swapped (angles map as ``180 - a``).
        flip: whether top and bottom were swapped (angles map as ``-a``).
        fan: for a sector fan, the (H, W) uint8 mask of the output's data pixels (else None).
    """

    image: np.ndarray
    matrix: np.ndarray
    pixel_mm: float
    scan_rect: tuple[int, int, int, int]
    mirror: bool
    flip: bool = False
    fan: np.ndarray | None = field(default=None, compare=False, repr=False)

    def to_output(self, points_px: np.ndarray | None) -> np.ndarray | None:
        """Rendered-frame px (col, row), one point (2,) or many (n, 2), to output px."""
        if points_px is None:
            return None
        p = np.asarray(points_px, float)
        return p @ self.matrix[:, :2].T + self.matrix[:, 2]

    def angle(self, angle_deg: float) -> float:
        """A rendered-frame angle (degrees from +x toward +y) as seen in the output."""
        a = 180.0 - angle_deg if self.mirror else angle_deg
        return float((-a if self.flip else a) % 360.0)

    def in_data(self, point_px: np.ndarray, margin_px: float = 0.0) -> bool:
        """Whether an output point (col, row) lies in the ultrasound data, ``margin_px`` inside
        its edges (the scan rectangle's, and the fan's when there is one)."""
        x, y, w, h = self.scan_rect
        c, r = float(point_px[0]), float(point_px[1])
        if not (x + margin_px <= c <= x + w - 1 - margin_px
                and y + margin_px <= r <= y + h - 1 - margin_px):
            return False
        if self.fan is None:
            return True
        k = int(np.ceil(margin_px))
        ci, ri = int(round(c)), int(round(r))
        win = self.fan[max(0, ri - k): ri + k + 1, max(0, ci - k): ci + k + 1]
        return bool(win.size and win.all())


def random_look(rng: np.random.Generator, pixel_mm_range: tuple[float, float] = (0.05, 0.15),
                shadow_x_mm: tuple[float, float] | None = None) -> ScannerLook:
    """A look drawn from ``rng``: each option on about half the time, a pixel size in range.

    Args:
        rng: the generator.
        pixel_mm_range: the output pixel sizes drawn from (uniform).
        shadow_x_mm: where a shadow band may cross (x range in the rendered image's mm, e.g.
            the middle of the shaft); None: no shadow.
    """
    margins = tuple(int(v) for v in rng.integers(20, 90, 4)) if rng.random() < 0.7 else (0,) * 4
    shadow_db, shadow = 0.0, (0.0, 0.0)
    if shadow_x_mm is not None and rng.random() < 0.4:
        x = float(rng.uniform(*shadow_x_mm))
        shadow_db, shadow = float(rng.uniform(10.0, 20.0)), (x, x + float(rng.uniform(2.5, 5.0)))
    return ScannerLook(
        pixel_mm=float(rng.uniform(*pixel_mm_range)), mirror=bool(rng.random() < 0.5),
        margins_px=margins, text=bool(rng.random() < 0.8) and margins[1] > 0,
        ruler=bool(rng.random() < 0.6) and margins[2] > 0,
        sector_edges=bool(rng.random() < 0.5), edge_grey=int(rng.integers(140, 255)),
        gain_db=float(rng.uniform(-6.0, 8.0)),
        tgc_db=(float(rng.uniform(-4.0, 4.0)), float(rng.uniform(-4.0, 6.0))),
        dynamic_range_db=float(rng.uniform(45.0, 80.0)),
        noise_grey=float(rng.uniform(3.0, 12.0)) if rng.random() < 0.6 else 0.0,
        speckle_reduction=float(rng.uniform(0.3, 1.0)) if rng.random() < 0.4 else 0.0,
        shadow_db=shadow_db, shadow_mm=shadow,
        flip=bool(rng.random() < FLIP_FRACTION),
        fan_deg=float(rng.uniform(*FAN_DEG)) if rng.random() < FAN_FRACTION else 0.0,
    )


def _levels(frame: np.ndarray, look: ScannerLook, render_pixel_mm: float,
            render_dr_db: float) -> np.ndarray:
    """dB above display black after the shadow, gain and TGC (float32)."""
    db = frame.astype(np.float32) * (render_dr_db / 255.0)
    h, w = db.shape
    if look.shadow_db > 0.0:
        x = np.arange(w) * render_pixel_mm
        x0, x1 = look.shadow_mm
        soft = 0.8  # mm of soft edge (a shadow's edge is blurred by the beam)
        band = np.clip(np.minimum(x - x0, x1 - x) / soft + 0.5, 0.0, 1.0).astype(np.float32)
        db -= look.shadow_db * band[None, :]
    tgc = np.linspace(look.tgc_db[0], look.tgc_db[1], h, dtype=np.float32)[:, None]
    return db + look.gain_db + tgc


def _to_grey(db: np.ndarray, look: ScannerLook, render_dr_db: float) -> np.ndarray:
    mid = 0.5 * render_dr_db
    grey = 127.5 + (db - mid) * (255.0 / look.dynamic_range_db)
    return np.clip(grey, 0.0, 255.0).astype(np.float32)


def _display(frames: Sequence[np.ndarray], look: ScannerLook, render_pixel_mm: float,
             render_dr_db: float, rng: np.random.Generator) -> np.ndarray:
    """The image part: levels, compounding (mean of the looks), noise, speckle reduction."""
    grey = np.mean([_to_grey(_levels(f, look, render_pixel_mm, render_dr_db), look,
                             render_dr_db) for f in frames], axis=0).astype(np.float32)
    if look.noise_grey > 0.0:
        np.maximum(grey, rng.rayleigh(look.noise_grey, grey.shape).astype(np.float32), out=grey)
    if look.speckle_reduction > 0.0:
        smooth = cv2.bilateralFilter(grey, 5, 25.0 + 25.0 * look.speckle_reduction, 2.5)
        grey = cv2.addWeighted(grey, 1.0 - look.speckle_reduction, smooth,
                               look.speckle_reduction, 0.0)
    return np.clip(grey, 0.0, 255.0)


def fan_mask(width: int, height: int, fan_deg: float) -> np.ndarray:
    """A curved probe's sector in a ``height`` x ``width`` image: 1 inside, 0 outside.

    The apex is above the top centre, the side edges are ``fan_deg / 2`` from the vertical and
    meet the image's sides half way down (the apex at least a tenth of the height up), the near
    arc (the probe face) is :data:`FAN_NEAR_FRAC` of the height down at the centre and the far
    arc touches the bottom there.
    """
    half = np.radians(0.5 * fan_deg)
    apex = max(0.1 * height, 0.5 * width / np.tan(half) - 0.5 * height)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    dx, dy = xx - 0.5 * (width - 1), yy + apex
    r, ang = np.hypot(dx, dy), np.abs(np.arctan2(dx, dy))
    inside = (ang <= half) & (r >= apex + FAN_NEAR_FRAC * height) & (r <= apex + height - 1)
    return inside.astype(np.uint8)


def _draw_fan_edges(out: np.ndarray, mask: np.ndarray, grey: int) -> None:
    """Bright lines on the fan's boundary (its edges, the probe face's arc and the far arc)."""
    edge = mask - cv2.erode(mask, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT,
                            borderValue=0)
    out[edge > 0] = grey


def _draw_interface(out: np.ndarray, rect: tuple[int, int, int, int], look: ScannerLook,
                    fan: np.ndarray | None = None) -> None:
    x, y, w, h = rect
    left, top, right, _ = look.margins_px
    if look.sector_edges and fan is not None:
        _draw_fan_edges(out, fan, int(look.edge_grey))
    elif look.sector_edges:
        g = int(look.edge_grey)
        cv2.line(out, (x, y), (x + w - 1, y), g, 2)  # the probe line
        for xx in (x, x + w - 1):
            cv2.line(out, (xx, y), (xx, y + h - 1), g, 1)
        cv2.line(out, (x, y + h - 1), (x + w - 1, y + h - 1), g, 1)
    if look.text:
        for i, line in enumerate(INTERFACE_LINES[: max(1, top // 14)]):
            cv2.putText(out, line, (4, 12 + 14 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.4, 230, 1,
                        cv2.LINE_AA)
        if left >= 40:
            for i, word in enumerate(("B", "Gn", "48", "DR", "66", "F", "10")):
                cv2.putText(out, word, (3, y + 20 + 18 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.4, 200,
                            1, cv2.LINE_AA)
        if right >= 40:  # a grey bar
            bar = np.linspace(255, 0, max(2, h // 2)).astype(np.uint8)
            out[y + 10: y + 10 + bar.size, x + w + 24: x + w + 34] = bar[:, None]
    if look.ruler:
        mm = 1.0 / look.pixel_mm
        col = x + w + 4
        for k in range(int(h / mm) + 1):
            r = int(round(y + k * mm))
            length = 7 if k % 5 == 0 else 3
            cv2.line(out, (col, r), (col + length, r), 220, 1)
            if k % 10 == 0 and right >= 30:
                cv2.putText(out, str(k // 10), (col + 10, r + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                            220, 1, cv2.LINE_AA)


def apply_look(frames: Sequence[np.ndarray], look: ScannerLook, render_pixel_mm: float,
               render_dr_db: float, rng: np.random.Generator) -> LookedFrame:
    """The display chain on rendered frames (one, or several looks of the same scene).

    Args:
        frames: uint8 (H, W) frames of the same scene; more than one are compounded (their
            mean after log compression, as spatial compounding averages steered looks).
        look: the display setting.
        render_pixel_mm: the rendered frames' pixel size.
        render_dr_db: the renderer's dynamic range (its grey per dB).
        rng: the noise floor's generator.

    Returns:
        The :class:`LookedFrame`.

    Raises:
        ValueError: no frames, frames of different shapes, or a bad pixel size.
    """
    if not frames or any(f.shape != frames[0].shape or f.ndim != 2 for f in frames):
        raise ValueError("frames: expected one or more 2D frames of one shape")
    if not (look.pixel_mm > 0 and render_pixel_mm > 0):
        raise ValueError(f"pixel sizes must be positive: {look.pixel_mm}, {render_pixel_mm}")
    grey = _display(frames, look, render_pixel_mm, render_dr_db, rng)
    h, w = grey.shape
    s = render_pixel_mm / look.pixel_mm
    size = (max(2, int(round(w * s))), max(2, int(round(h * s))))
    sx, sy = size[0] / w, size[1] / h
    interp = cv2.INTER_AREA if s < 1.0 else cv2.INTER_LINEAR
    img = cv2.resize(grey, size, interpolation=interp)
    m = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5]])
    fan = fan_mask(size[0], size[1], look.fan_deg) if look.fan_deg > 0.0 else None
    if fan is not None:
        img = img * fan
    if look.mirror:
        img = img[:, ::-1]
        m = np.array([[-1.0, 0.0, size[0] - 1.0], [0.0, 1.0, 0.0]]) @ np.vstack([m, [0, 0, 1]])
    if look.flip:  # the fan (symmetric left-right) flips with the image
        img, fan = img[::-1], None if fan is None else fan[::-1]
        m = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, size[1] - 1.0]]) @ np.vstack([m, [0, 0, 1]])
    left, top, right, bottom = look.margins_px
    out = np.zeros((size[1] + top + bottom, size[0] + left + right), np.uint8)
    out[top:top + size[1], left:left + size[0]] = np.clip(np.round(img), 0, 255).astype(np.uint8)
    m = m.copy()
    m[:, 2] += (left, top)
    rect = (left, top, size[0], size[1])
    full = None
    if fan is not None:
        full = np.zeros_like(out)
        full[top:top + size[1], left:left + size[0]] = fan
    _draw_interface(out, rect, look, full)
    return LookedFrame(out, m, look.pixel_mm, rect, look.mirror, look.flip, full)
