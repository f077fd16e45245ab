"""Drawing in the style of the paper's Fig. 3 on a B-mode frame, in one picture language.

Every overlay of the project (the env's ``render()``, ``needle-gym localize``'s overlays) draws
the same thing with the same mark and colour (:data:`MARKS`) and a small legend: ROI dashed
yellow, needle axis green, true tip red '+', localizer tip cyan '*', Kalman tip white 'o',
target magenta 'x' inside its lesion circle; a "misaligned" label; optionally the tissue mesh.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from needle_gym.geometry import axis_direction, mm_to_px

GREEN, YELLOW, CYAN, RED, MAGENTA, WHITE = (
    (0, 220, 0), (255, 220, 0), (0, 220, 255), (255, 40, 40), (255, 0, 255), (255, 255, 255),
)  # fmt: skip  (RGB)


@dataclass(frozen=True)
class Mark:
    """How one thing is drawn: its legend label, colour (RGB) and shape."""

    label: str
    colour: tuple[int, int, int]
    shape: str  # "dashed", "line", "cross", "star", "circle" or "x"


MARKS: dict[str, Mark] = {
    "roi": Mark("ROI", YELLOW, "dashed"),
    "axis": Mark("needle axis", GREEN, "line"),
    "true_tip": Mark("true tip", RED, "cross"),
    "estimate": Mark("localizer tip", CYAN, "star"),
    "kalman": Mark("Kalman tip", WHITE, "circle"),
    "target": Mark("target", MAGENTA, "x"),
}
_MARK_PX = 6  # half size of a point mark


def _px(points_mm: np.ndarray, pixel_mm: float) -> np.ndarray:
    """Integer pixel coordinates for drawing."""
    return np.round(mm_to_px(points_mm, pixel_mm)).astype(np.int32)


def dashed_polygon(img: np.ndarray, corners_px: np.ndarray, color, dash_px: int = 8) -> None:
    """A closed polygon drawn with dashes (cv2 has no dashed lines)."""
    for a, b in zip(corners_px, np.roll(corners_px, -1, axis=0), strict=True):
        _dashed_line(img, a, b, color, dash_px)


def _dashed_line(img: np.ndarray, a: np.ndarray, b: np.ndarray, color, dash_px: int = 8) -> None:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n = max(1, int(float(np.linalg.norm(b - a)) // dash_px))
    for i in range(0, n, 2):
        p = a + (b - a) * (i / n)
        q = a + (b - a) * (min(i + 1, n) / n)
        cv2.line(img, tuple(np.round(p).astype(int)), tuple(np.round(q).astype(int)), color, 1)


def draw_mark(img: np.ndarray, kind: str, xy: Sequence[float], r: int = _MARK_PX) -> None:
    """Draw the point mark of ``kind`` (a key of :data:`MARKS`) centred at pixel ``xy``.

    Drawn without anti-aliasing, so that the mark's pixels carry exactly its colour.
    """
    m = MARKS[kind]
    c = np.asarray(xy, dtype=float)
    centre = tuple(np.round(c).astype(int))
    if m.shape == "cross":
        cv2.drawMarker(img, centre, m.colour, cv2.MARKER_CROSS, 2 * r, 2)
    elif m.shape == "x":
        cv2.drawMarker(img, centre, m.colour, cv2.MARKER_TILTED_CROSS, 2 * r, 1)
    elif m.shape == "circle":
        cv2.circle(img, centre, r, m.colour, 1)
    elif m.shape == "star":
        for d in axis_direction(np.array([0.0, 60.0, 120.0])) * r:
            p, q = np.round(c - d).astype(int), np.round(c + d).astype(int)
            cv2.line(img, tuple(p), tuple(q), m.colour, 1)
    else:
        raise ValueError(f"{kind!r} is not a point mark")


def draw_legend(img: np.ndarray, kinds: Sequence[str]) -> None:
    """A small legend of ``kinds`` in the top-right corner, on a darkened box."""
    row_px, pad = 14, 4
    width = 18 + max(cv2.getTextSize(MARKS[k].label, cv2.FONT_HERSHEY_SIMPLEX, 0.35, 1)[0][0]
                     for k in kinds) + 2 * pad  # fmt: skip
    x0, y0 = img.shape[1] - width - 2, 2
    box = img[y0 : y0 + len(kinds) * row_px + 2 * pad, x0 : x0 + width]
    box[:] = (box * 0.35).astype(img.dtype)
    for i, kind in enumerate(kinds):
        m, cy = MARKS[kind], y0 + pad + i * row_px + row_px // 2
        sample = (np.array([x0 + pad, cy]), np.array([x0 + pad + 12, cy]))
        if m.shape == "dashed":
            _dashed_line(img, *sample, m.colour, dash_px=4)
        elif m.shape == "line":
            cv2.line(img, tuple(sample[0]), tuple(sample[1]), m.colour, 1, cv2.LINE_AA)
        else:
            draw_mark(img, kind, (x0 + pad + 6, cy), r=4)
        cv2.putText(img, m.label, (x0 + pad + 18, cy + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                    WHITE, 1, cv2.LINE_AA)  # fmt: skip


def draw_overlay(data: dict[str, Any], show_mesh: bool = False) -> np.ndarray:
    """Return an RGB uint8 image: the frame with the Fig. 3 marks (see module docstring)."""
    frame = np.asarray(data["frame"])
    img = cv2.cvtColor(frame, cv2.COLOR_GRAY2RGB)
    s = data["pixel_mm"]
    if show_mesh and data.get("mesh_nodes_mm") is not None:
        nodes = _px(data["mesh_nodes_mm"], s)
        for tri in data["mesh_triangles"]:
            cv2.polylines(img, [nodes[tri]], True, (90, 90, 90), 1)
    dashed_polygon(img, _px(data["roi_corners_mm"], s), MARKS["roi"].colour)
    est = data.get("estimate")
    if est is not None and est.detected:
        # the estimated needle: along the estimated axis, from the entry's level to the tip
        tip = np.asarray(est.tip_px, dtype=float)
        d = np.asarray(est.axis_direction, dtype=float)
        d = d if d @ (tip - _px(data["entry_mm"], s)) >= 0 else -d
        back = float(np.linalg.norm(tip - _px(data["entry_mm"], s)))
        start = np.round(tip - back * d).astype(int)
        cv2.line(img, tuple(start), tuple(np.round(tip).astype(int)), MARKS["axis"].colour, 1,
                 cv2.LINE_AA)  # fmt: skip
        draw_mark(img, "estimate", tip)
    target = _px(data["target_mm"], s)
    radius = max(1, int(round(data["lesion_radius_mm"] / s)))
    cv2.circle(img, tuple(target), radius, MARKS["target"].colour, 1, cv2.LINE_AA)
    draw_mark(img, "target", target)
    draw_mark(img, "true_tip", _px(data["true_tip_mm"], s))
    draw_mark(img, "kalman", _px(data["kalman_mm"], s))
    if data.get("misaligned"):
        cv2.putText(img, "misaligned", (10, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, RED, 2)
    draw_legend(img, ("roi", "axis", "true_tip", "estimate", "kalman", "target"))
    return img


class HumanWindow:
    """A matplotlib window for ``render_mode="human"``; a clear error when there is no display."""

    def __init__(self, title: str) -> None:
        if os.name != "nt" and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise RuntimeError(
                'render_mode="human" needs a display (DISPLAY is not set); use '
                'render_mode="rgb_array" and save the frames instead'
            )
        import matplotlib.pyplot as plt

        self._plt = plt
        plt.ion()
        self.fig, self.ax = plt.subplots(num=title)
        self.ax.set_axis_off()
        self.image = None

    def show(self, rgb: np.ndarray) -> None:
        if self.image is None:
            self.image = self.ax.imshow(rgb)
        else:
            self.image.set_data(rgb)
        self.fig.canvas.draw_idle()
        self._plt.pause(0.001)

    def close(self) -> None:
        self._plt.close(self.fig)
