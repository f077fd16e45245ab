"""Drawing in the style of the paper's Fig. 3 on a B-mode frame.

ROI dashed, needle axis as a line, true tip '+', localizer estimate '*', Kalman output 'o',
target '+' inside its lesion circle, a "misaligned" label, and optionally the tissue mesh.
"""

from __future__ import annotations

import os
from typing import Any

import cv2
import numpy as np

from needle_gym.geometry import mm_to_px

GREEN, YELLOW, CYAN, RED, MAGENTA, WHITE = (
    (0, 220, 0), (255, 220, 0), (0, 220, 255), (255, 40, 40), (255, 0, 255), (255, 255, 255),
)  # fmt: skip  (RGB)


def _px(points_mm: np.ndarray, pixel_mm: float) -> np.ndarray:
    """Integer pixel coordinates for drawing."""
    return np.round(mm_to_px(points_mm, pixel_mm)).astype(np.int32)


def dashed_polygon(img: np.ndarray, corners_px: np.ndarray, color, dash_px: int = 8) -> None:
    """A closed polygon drawn with dashes (cv2 has no dashed lines)."""
    for a, b in zip(corners_px, np.roll(corners_px, -1, axis=0), strict=True):
        length = float(np.linalg.norm(b - a))
        n = max(1, int(length // dash_px))
        for i in range(0, n, 2):
            p = a + (b - a) * (i / n)
            q = a + (b - a) * (min(i + 1, n) / n)
            cv2.line(img, tuple(np.round(p).astype(int)), tuple(np.round(q).astype(int)), color, 1)


def _star(img: np.ndarray, c: tuple[int, int], color, r: int = 6) -> None:
    for angle in (0, 60, 120):
        d = np.array([np.cos(np.deg2rad(angle)), np.sin(np.deg2rad(angle))]) * r
        p, q = np.round(c - d).astype(int), np.round(c + d).astype(int)
        cv2.line(img, tuple(p), tuple(q), color, 1, cv2.LINE_AA)


def draw_overlay(data: dict[str, Any], show_mesh: bool = False) -> np.ndarray:
    """Return an RGB uint8 image: the frame with the Fig. 3 markers (see module docstring)."""
    frame = np.asarray(data["frame"])
    img = cv2.cvtColor(frame, cv2.COLOR_GRAY2RGB)
    s = data["pixel_mm"]
    if show_mesh and data.get("mesh_nodes_mm") is not None:
        nodes = _px(data["mesh_nodes_mm"], s)
        for tri in data["mesh_triangles"]:
            cv2.polylines(img, [nodes[tri]], True, (90, 90, 90), 1)
    dashed_polygon(img, _px(data["roi_corners_mm"], s), YELLOW)
    est = data.get("estimate")
    if est is not None and est.detected:
        # the estimated needle: along the estimated axis, from the entry's level to the tip
        tip = np.asarray(est.tip_px, dtype=float)
        d = np.asarray(est.axis_direction, dtype=float)
        d = d if d @ (tip - _px(data["entry_mm"], s)) >= 0 else -d
        back = float(np.linalg.norm(tip - _px(data["entry_mm"], s)))
        start = np.round(tip - back * d).astype(int)
        cv2.line(img, tuple(start), tuple(np.round(tip).astype(int)), GREEN, 1, cv2.LINE_AA)
        _star(img, tuple(np.round(tip).astype(int)), CYAN)
    target = _px(data["target_mm"], s)
    radius = max(1, int(round(data["lesion_radius_mm"] / s)))
    cv2.circle(img, tuple(target), radius, MAGENTA, 1, cv2.LINE_AA)
    cv2.drawMarker(img, tuple(target), MAGENTA, cv2.MARKER_CROSS, 10, 1)
    cv2.drawMarker(img, tuple(_px(data["true_tip_mm"], s)), RED, cv2.MARKER_CROSS, 12, 2)
    cv2.circle(img, tuple(_px(data["kalman_mm"], s)), 6, WHITE, 1, cv2.LINE_AA)
    if data.get("misaligned"):
        cv2.putText(img, "misaligned", (10, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, RED, 2)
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
