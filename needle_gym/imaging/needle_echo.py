"""The needle in the B-mode frame: elevation profile, specular echo, comet tail and shadow.

The shaft is a coherent line reflector (its front wall) sampled finely, with reverberation
echoes repeating one diameter below it and a brighter bevel tip; the elevation beam profile
weights every part by its offset from the image plane. The acoustic shadow is drawn in grey
levels beneath the back wall, column by column. A bent shaft (a polyline of short straight
pieces, :class:`~needle_gym.geometry.ShaftGeometry`) is drawn piece by piece with the same
straight-segment machinery: each piece's echo at its own beam angle, one tip, one shadow whose
wall follows the pieces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from needle_gym.config import UltrasoundConfig
from needle_gym.geometry import ShaftGeometry
from needle_gym.imaging.field import FieldGrid, Splat

ELEVATION_CUT = 1e-3  # elevation weights below this (-60 dB) are dropped: beyond the slice
NEEDLE_STEP_PX = 0.5  # sampling of the shaft's coherent line reflector
SHADOW_BLUR_PX = 9  # lateral softness of the shadow (the beam width)
SHADOW_RAMP_MIN_PX = 3.0  # the shadow fades in below the back wall over at least this depth


def elevation_weight(us: UltrasoundConfig, z_mm: np.ndarray | float) -> np.ndarray:
    """Amplitude weight of the elevation beam profile (Gaussian, FWHM = slice thickness)."""
    z = np.asarray(z_mm, dtype=float)
    w = np.exp(-4.0 * math.log(2.0) * (z / us.slice_thickness_mm) ** 2)
    return np.where(w >= ELEVATION_CUT, w, 0.0)


def _elevation_weight_scalar(us: UltrasoundConfig, z_mm: float) -> float:
    """:func:`elevation_weight` of one offset, in scalar math (the same value)."""
    w = math.exp(-4.0 * math.log(2.0) * (z_mm / us.slice_thickness_mm) ** 2)
    return w if w >= ELEVATION_CUT else 0.0


def needle_echo_amplitude(us: UltrasoundConfig, beam_shaft_deg: float) -> float:
    """Linear peak echo of the shaft line: specular lobe plus a diffuse part; steeper is dimmer."""
    lobe = math.exp(-0.5 * (beam_shaft_deg / us.needle_specular_width_deg) ** 2)
    mix = (1.0 - us.needle_diffuse_frac) * lobe + us.needle_diffuse_frac
    return 10.0 ** (us.needle_echo_db / 20.0) * mix


@dataclass
class Shadow:
    """The acoustic shadow in grey levels over image columns [c0, c1), per column.

    Beneath the back wall (row ``start`` of each column, a straight line) it fades in over
    ``ramp_px`` rows to ``full`` (<= 0); ``r0`` is the first row with any shadow. A bent wall
    (a polyline) lists the columns (from ``c0``) where it bends in ``knots``.
    """

    c0: int
    c1: int
    start: np.ndarray
    ramp_px: float
    full: np.ndarray
    r0: int
    knots: np.ndarray | None = None

    def value_at(self, col: np.ndarray, row: np.ndarray) -> np.ndarray:
        """The shadow (grey levels) at pixel positions (floats)."""
        # minimum/maximum rather than np.clip: the same values, a fraction of the overhead
        c = np.rint(col).astype(np.intp)
        c -= self.c0
        np.minimum(np.maximum(c, 0, out=c), self.c1 - self.c0 - 1, out=c)
        inside = (col >= self.c0 - 0.5) & (col < self.c1 - 0.5)
        fade = np.subtract(row, self.start[c])
        fade /= self.ramp_px
        np.minimum(np.maximum(fade, 0.0, out=fade), 1.0, out=fade)
        fade *= self.full[c]
        fade[~inside] = 0.0
        return fade

    def fade_at(self, rows: np.ndarray, cols: slice) -> np.ndarray:
        """Shadow depth (grey levels, float32, rounded, >= 0) at integer ``rows`` of ``cols``.

        ``rows`` broadcasts against the columns (e.g. (n, 1) or (n, k)); ``cols`` indexes the
        shadow's own columns (0 = image column ``c0``).
        """
        fade = (rows - self.start[cols]) * np.float32(1.0 / self.ramp_px)
        np.minimum(np.maximum(fade, 0.0, out=fade), 1.0, out=fade)
        fade *= -self.full[cols]
        return np.rint(fade, out=fade)

    def draw(self, frame: np.ndarray, buf: np.ndarray | None = None) -> np.ndarray:
        """Darken ``frame`` (uint8, in place) by the shadow, rounded to whole grey levels.

        The map (rows [r0, H) x [c0, c1), in ``buf``) equals :meth:`fade_at` everywhere, built
        without evaluating it everywhere: below its fade-in, a column is shadowed by its full
        depth down to the bottom, so one filled polygon (its upper edge parallel to the straight
        wall) capped by each column's depth covers that; then the fade-in band (a few rows per
        column) is written exactly over the polygon's upper edge. A few passes over the region
        instead of a per-pixel map.

        Args:
            frame: the uint8 (H, W) frame.
            buf: a uint8 work buffer of at least (2 H + 3, W), reused between calls (one is
                allocated when missing or too small).

        Returns:
            The work buffer (to pass again next time).
        """
        h, w = frame.shape
        n_cols = self.c1 - self.c0
        band = min(int(math.ceil(self.ramp_px)), h) + 3  # rows per column from floor(start)
        if buf is None or buf.shape[0] < 2 * h + 3 or buf.shape[1] < w:
            buf = np.empty((2 * h + 3, w), np.uint8)  # the band may run past the bottom
        sub = buf[:h - self.r0, :n_cols]
        sub.fill(0)
        if band <= h:  # else the band reaches the bottom in every column: no polygon
            # the upper edge runs mid-band: rasterised to +-1 column, i.e. +-(1 + |slope|) rows
            # (the slope is at most ramp / SHADOW_BLUR_PX), the band covers it. Not clamped to
            # the image (a clamped edge would no longer follow the wall): the fill clips.
            bottom = h - self.r0 - 1  # the last row of ``sub``
            if self.knots is None:
                e0, e1 = (float(self.start[i]) + band / 2.0 - self.r0 for i in (0, -1))
                poly = np.array([[0, e0], [n_cols - 1, e1], [n_cols - 1, max(e1, bottom)],
                                 [0, max(e0, bottom)]]) * 16.0
                cv2.fillConvexPoly(sub, np.rint(poly).astype(np.int32), 255,
                                   lineType=cv2.LINE_8, shift=4)
            else:  # the upper edge bends with the wall (not convex in general)
                cols = np.concatenate([[0], self.knots, [n_cols - 1]])
                edge = self.start[cols].astype(float) + band / 2.0 - self.r0
                poly = np.concatenate([np.column_stack([cols, edge]),
                                       [[n_cols - 1, max(edge[-1], bottom)],
                                        [0, max(edge[0], bottom)]]]) * 16.0
                cv2.fillPoly(sub, [np.rint(poly).astype(np.int32)], 255, lineType=cv2.LINE_8,
                             shift=4)
            np.minimum(sub, np.rint(-self.full).astype(np.uint8), out=sub)
        # the band, from each column's first row inside (rows below the frame land in the
        # buffer's spare rows, never copied)
        top = np.clip(np.floor(self.start), np.float32(self.r0), np.float32(h))
        rows = top + np.arange(band, dtype=np.float32)[:, None]  # (band, n_cols)
        flat = (top - self.r0).astype(np.intp) * buf.shape[1] + np.arange(n_cols)
        flat = flat + (np.arange(band) * buf.shape[1])[:, None]
        buf.reshape(-1)[flat] = self.fade_at(rows, slice(None))
        view = frame[self.r0:, self.c0:self.c1]
        cv2.subtract(view, sub, dst=view)  # in place: no temporary frame block
        return buf


def beam_shaft_deg(shaft: ShaftGeometry) -> float:
    """Angle between the beam (the image y axis) and the shaft, in the plane."""
    d = shaft.tip_mm[:2] - shaft.base_mm[:2]
    if not d.any():
        return 90.0
    return math.degrees(math.atan2(abs(d[1]), abs(d[0])))


def up_normal(shaft: ShaftGeometry) -> np.ndarray:
    """In-plane unit normal of the shaft pointing toward the probe (negative y)."""
    dx, dy = float(shaft.tip_mm[0] - shaft.base_mm[0]), float(shaft.tip_mm[1] - shaft.base_mm[1])
    n = math.hypot(dx, dy)
    if n == 0.0:
        return np.array([0.0, -1.0])
    nx, ny = -dy / n, dx / n  # scalar math: called every frame for a 2-vector
    return np.array([nx, ny]) if ny <= 0.0 else np.array([-nx, -ny])


def _line_samples(
    us: UltrasoundConfig, shaft: ShaftGeometry, n_s: int
) -> tuple[np.ndarray, np.ndarray | float]:
    """Fractions along the shaft of its samples inside the slice, and their elevation weights.

    An in-plane (or parallel-offset) shaft has one weight for all: no per-sample profile.
    """
    f = np.linspace(0.0, 1.0, n_s)
    z0, z1 = float(shaft.base_mm[2]), float(shaft.tip_mm[2])
    if z0 == z1:
        w = _elevation_weight_scalar(us, z0)
        return (f, w) if w > 0.0 else (f[:0], 0.0)
    w_el = elevation_weight(us, z0 + f * (z1 - z0))
    keep = w_el > 0.0
    return f[keep], w_el[keep]


def _front_wall(
    us: UltrasoundConfig, fg: FieldGrid, shaft: ShaftGeometry
) -> tuple[np.ndarray, np.ndarray | float, float]:
    """The front-wall samples inside the slice: positions (n, 2), their line weights (before the
    line gain; one scalar when all share it), and the echo amplitude at the tip.

    A bent shaft is sampled piece by piece, as the straight one, in one pass: each piece at its
    own beam angle and normal, without its end sample (the next piece starts there).
    """
    if shaft.is_straight:
        base2, tip2 = shaft.base_mm[:2], shaft.tip_mm[:2]
        length_px = math.hypot(*(tip2 - base2)) / fg.px_mm
        n_s = max(2, int(math.ceil(length_px / NEEDLE_STEP_PX)) + 1)
        frac, w_el = _line_samples(us, shaft, n_s) if length_px > 0.0 else (np.zeros(0), 0.0)
        amp_line = needle_echo_amplitude(us, beam_shaft_deg(shaft))
        front = frac[:, None] * (tip2 - base2)
        front += base2 + up_normal(shaft) * (shaft.diameter_mm / 2.0)
        return front, w_el * (amp_line * length_px / (n_s - 1)), amp_line
    v = shaft.vertices_mm()
    pieces = shaft.segments()  # a handful: per-piece scalars in plain math
    n_s = [max(2, int(math.ceil(p.length_mm / fg.px_mm / NEEDLE_STEP_PX)) + 1) for p in pieces]
    amps = [needle_echo_amplitude(us, beam_shaft_deg(p)) for p in pieces]
    w_piece = [a * math.hypot(*(p.tip_mm[:2] - p.base_mm[:2])) / fg.px_mm / (n - 1)
               for a, p, n in zip(amps, pieces, n_s, strict=True)]
    ups = np.array([up_normal(p) for p in pieces]) * (shaft.diameter_mm / 2.0)
    count = np.array(n_s) - 1
    count[-1] += 1  # the last piece keeps its end: the tip
    piece = np.repeat(np.arange(len(pieces)), count)
    frac = np.arange(len(piece), dtype=float)
    frac -= np.repeat(np.cumsum(count) - count, count)
    frac /= (np.array(n_s) - 1)[piece]
    w_line = np.repeat(w_piece, count)
    z = v[:, 2]
    if z[0] == z[-1]:  # z is linear along the shaft: all at one offset
        w_el = _elevation_weight_scalar(us, float(z[0]))
        keep = slice(None) if w_el > 0.0 else slice(0)
        w_line *= w_el
    else:
        el = elevation_weight(us, z[piece] + frac * (z[piece + 1] - z[piece]))
        keep = el > 0.0
        w_line = (w_line * el)[keep]
    piece, frac = piece[keep], frac[keep]
    xy = v[:, :2]
    front = xy[piece] + frac[:, None] * (xy[piece + 1] - xy[piece])
    front += ups[piece]
    return front, w_line, amps[-1]


def needle_splat(
    us: UltrasoundConfig, fg: FieldGrid, shaft: ShaftGeometry, shadow: Shadow | None,
    grey_per_db: float,
) -> Splat | None:
    """The shaft's front-wall echo, its reverberations, and the bevel tip, as reflectors.

    A bent shaft's pieces each echo at their own beam angle; the tip echoes once, at the
    last piece's angle.

    Args:
        us: probe and needle echo settings.
        fg: the grid to splat on.
        shaft: the needle.
        shadow: the shadow that will be drawn (the echoes are lifted out of it), or None.
        grey_per_db: display grey levels per dB.
    """
    px = fg.px_mm
    hp = fg.grid_shape[0]
    front, w_line, amp_line = _front_wall(us, fg, shaft)
    n_line, n_echo = len(front), us.reverb_count_n + 1
    w_tip = _elevation_weight_scalar(us, float(shaft.tip_mm[2]))
    n_all = n_line * n_echo + (w_tip > 0.0)
    if n_all == 0:
        return None
    pos, amp = np.empty((n_all, 2)), np.empty(n_all)
    if n_line:
        d = shaft.diameter_mm
        rows = np.rint(front[:, 1] * (1.0 / px)).astype(np.intp)
        rows += fg.pad_y
        np.minimum(np.maximum(rows, 0, out=rows), hp - 1, out=rows)
        base = fg.line_gain[rows]
        np.divide(w_line, base, out=base)
        # the comet tail: echoes one diameter apart below the front wall, decaying
        loss = 10.0 ** (-np.arange(n_echo) * us.reverb_decay_db / 20.0)
        line_pos = pos[:n_line * n_echo].reshape(n_echo, n_line, 2)
        line_pos[:] = front
        line_pos[:, :, 1] += (np.arange(n_echo) * d)[:, None]
        np.multiply(loss[:, None], base, out=amp[:n_line * n_echo].reshape(n_echo, n_line))
    if w_tip > 0.0:
        row = min(max(round(shaft.tip_mm[1] / px) + fg.pad_y, 0), hp - 1)
        pos[-1] = shaft.tip_mm[:2]
        amp[-1] = amp_line * 10.0 ** (us.tip_echo_db / 20.0) * w_tip / fg.point_gain[row]
    if shadow is not None and n_echo > 1:
        # the echoes ring inside the needle: the shadow drawn below must not dim them. The
        # front wall (and the tip, on the axis) lie above the back wall: only the comet tail
        # can fall in the shadow.
        tail = slice(n_line, n_line * n_echo)
        sh = shadow.value_at(pos[tail, 0] * (1.0 / px), pos[tail, 1] * (1.0 / px))
        sh *= -math.log(10.0) / (20.0 * grey_per_db)
        amp[tail] *= np.exp(sh, out=sh)
    amp *= fg.ax_peak
    return fg.entries(pos, amp)


def _extrapolate(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Piecewise-linear ``fp(xp)`` at ``x`` (``xp`` increasing), extended by its end pieces."""
    y = np.interp(x, xp, fp)
    lo, hi = x < xp[0], x > xp[-1]
    y[lo] = fp[0] + (x[lo] - xp[0]) * (fp[1] - fp[0]) / (xp[1] - xp[0])
    y[hi] = fp[-1] + (x[hi] - xp[-1]) * (fp[-1] - fp[-2]) / (xp[-1] - xp[-2])
    return y


def _wall(shaft: ShaftGeometry, px: float, cols: np.ndarray) -> tuple | None:
    """The back wall's row, the elevation and "under the shaft" at image columns ``cols``.

    Returns ``(start, z, on, slope, knots)`` (``knots``: the columns where a bent wall bends,
    None when straight), or None for a wall that does not advance across the columns (a
    vertical shaft, or a bent one that turns back).
    """
    back = -up_normal(shaft) * (shaft.diameter_mm / 2.0)
    if shaft.is_straight:
        a, b = (shaft.base_mm[:2] + back) / px, (shaft.tip_mm[:2] + back) / px  # (col, row)
        dx, dy = float(b[0] - a[0]), float(b[1] - a[1])
        frac = (cols - a[0]) / dx
        z = shaft.base_mm[2] + frac * (shaft.tip_mm[2] - shaft.base_mm[2])
        on = (frac >= 0.0) & (frac <= 1.0)
        return a[1] + frac * dy, z, on, abs(dy / dx), None
    # the pieces' back walls, offset along the chord's normal (the pieces turn by a few
    # degrees at most: the offset differs by far less than a pixel)
    v = shaft.vertices_mm()
    wall = (v[:, :2] + back) / px
    if wall[-1, 0] < wall[0, 0]:
        wall, v = wall[::-1], v[::-1]
    step = np.diff(wall[:, 0])
    if np.any(step < 1e-6):
        return None
    start = _extrapolate(cols, wall[:, 0], wall[:, 1])
    z = np.interp(cols, wall[:, 0], v[:, 2])
    on = (cols >= wall[0, 0]) & (cols <= wall[-1, 0])
    slope = float(np.max(np.abs(np.diff(wall[:, 1]) / step)))
    return start, z, on, slope, np.rint(wall[1:-1, 0])


def shadow_of(
    us: UltrasoundConfig, shape_px: tuple[int, int], pixel_mm: float, shaft: ShaftGeometry,
    grey_per_db: float,
) -> Shadow | None:
    """The shadow beneath the shaft, column by column, weighted by the elevation profile."""
    px = pixel_mm
    h, w = shape_px
    if us.shadow_db <= 0.0:
        return None
    back = -up_normal(shaft) * (shaft.diameter_mm / 2.0)
    a, b = (shaft.base_mm[:2] + back) / px, (shaft.tip_mm[:2] + back) / px  # (col, row)
    if abs(float(b[0] - a[0])) < 1e-6:
        return None  # a vertical shaft shadows (nearly) nothing beside itself
    half = SHADOW_BLUR_PX // 2
    lo, hi = math.ceil(min(a[0], b[0])), math.floor(max(a[0], b[0]))
    c0, c1 = max(0, lo - half), min(w, hi + half + 1)
    if c0 >= c1:
        return None
    cols = np.arange(lo - half, hi + half + 1, dtype=float)
    wall = _wall(shaft, px, cols)
    if wall is None:  # a bent shaft that turns back across the beam: its chord's shadow
        return shadow_of(us, shape_px, px, ShaftGeometry(shaft.base_mm, shaft.tip_mm,
                                                         shaft.diameter_mm), grey_per_db)
    start, z, on, slope, knots = wall
    v = np.where(on, -us.shadow_db * grey_per_db * elevation_weight(us, z), 0.0)
    if not v.any():
        return None
    # the beam has a finite width: the shadow's lateral edges are soft, not a cut
    full = np.convolve(v, np.full(SHADOW_BLUR_PX, 1.0 / SHADOW_BLUR_PX), mode="same")
    sel = slice(c0 - (lo - half), c1 - (lo - half))
    start = start[sel]
    full = full[sel].astype(np.float32)
    # the same softness across a sloped wall fades the shadow in with depth
    ramp_px = max(SHADOW_RAMP_MIN_PX, SHADOW_BLUR_PX * slope)
    r0 = max(0, math.floor(start.min()))
    if r0 >= h:
        return None
    if knots is not None:
        knots = knots.astype(np.intp) - c0
        knots = np.unique(knots[(knots > 0) & (knots < c1 - c0 - 1)])
    return Shadow(c0, c1, start.astype(np.float32), ramp_px, full, r0, knots)
