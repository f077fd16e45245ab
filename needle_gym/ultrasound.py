"""B-mode ultrasound renderer: the linear convolution model (Field II / COLE style).

Point scatterers with random amplitudes, fixed to the tissue, are splatted as complex phasors
``a exp(2jkz)`` onto a grid and convolved with a separable, depth-dependent PSF envelope: the
modulus of that complex baseband field *is* the IQ envelope. Depth gain (attenuation, TGC), log
compression and the needle's echoes (specular shaft, bevel tip, comet-tail reverberation,
acoustic shadow, elevation beam profile) complete the frame.

Levels are in dB relative to the rms envelope of 0 dB tissue (``echogenicity_db = 0``).
Depth is the image y (the probe face is the top row).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from needle_gym.config import SimConfig, UltrasoundConfig
from needle_gym.geometry import ShaftGeometry, mm_to_px

FWHM_PER_SIGMA = 2.0 * math.sqrt(2.0 * math.log(2.0))
ELEVATION_CUT = 1e-3  # elevation weights below this (-60 dB) are dropped: beyond the slice
BAND_ROWS = 24  # rows sharing one lateral kernel (the beam width changes slowly with depth)
NEEDLE_STEP_PX = 0.5  # sampling of the shaft's coherent line reflector
SHADOW_PIECES = 8
SHADOW_BLUR_PX = 9
MOTION_MARGIN_MM = 1.0  # grid room for scatterers moved past the edges (else dropped)
MOVED_FRAC_MAX = 0.4  # above this fraction of moved scatterers, splat all afresh


# ----------------------------------------------------------------------------- probe model


def wavelength_mm(us: UltrasoundConfig) -> float:
    """Acoustic wavelength at the centre frequency."""
    return us.speed_of_sound_m_s / (us.center_frequency_mhz * 1e3)


def axial_fwhm_mm(us: UltrasoundConfig) -> float:
    """Envelope FWHM of a Gaussian pulse whose -6 dB bandwidth is ``bandwidth_frac * f0``.

    A Gaussian envelope of time FWHM ``4 ln2 / (pi B)`` maps to depth through ``c t / 2``.
    """
    bandwidth_mhz = us.bandwidth_frac * us.center_frequency_mhz
    return us.speed_of_sound_m_s * 1e-3 * 2.0 * math.log(2.0) / (math.pi * bandwidth_mhz)


def lateral_fwhm_mm(us: UltrasoundConfig, depth_mm: np.ndarray | float) -> np.ndarray:
    """Pulse-echo beam width: ``lambda F/D`` at the focus, widening as a Gaussian beam.

    ``depth_of_field_mm`` is the distance from the focus at which the width grows by sqrt(2)
    (a long focal zone, as multi-zone transmit and dynamic receive focusing give).
    """
    focal = wavelength_mm(us) * us.focus_depth_mm / us.aperture_mm
    rel = (np.asarray(depth_mm, dtype=float) - us.focus_depth_mm) / us.depth_of_field_mm
    return focal * np.sqrt(1.0 + rel**2)


def elevation_weight(us: UltrasoundConfig, z_mm: np.ndarray | float) -> np.ndarray:
    """Amplitude weight of the elevation beam profile (Gaussian, FWHM = slice thickness)."""
    z = np.asarray(z_mm, dtype=float)
    w = np.exp(-4.0 * math.log(2.0) * (z / us.slice_thickness_mm) ** 2)
    return np.where(w >= ELEVATION_CUT, w, 0.0)


def needle_echo_amplitude(us: UltrasoundConfig, beam_shaft_deg: float) -> float:
    """Linear peak echo of the shaft line: specular lobe plus a diffuse part; steeper is dimmer."""
    lobe = math.exp(-0.5 * (beam_shaft_deg / us.needle_specular_width_deg) ** 2)
    mix = (1.0 - us.needle_diffuse_frac) * lobe + us.needle_diffuse_frac
    return 10.0 ** (us.needle_echo_db / 20.0) * mix


def _gaussian(sigma_px: float, half_px: int) -> np.ndarray:
    x = np.arange(-half_px, half_px + 1, dtype=float)
    return np.exp(-0.5 * (x / sigma_px) ** 2)


# ----------------------------------------------------------------------------- ground truth


@dataclass(frozen=True)
class RenderTruth:
    """What the frame shows, from the renderer's geometry (image mm and pixels (col, row)).

    ``visible_*`` is the part of the shaft whose echo beats the background by
    ``visibility_db`` inside the elevation profile, clipped to the image: its deepest point is
    the tip when in plane and the plane-crossing end when misaligned.
    """

    true_tip_mm: np.ndarray | None
    true_tip_px: np.ndarray | None
    visible_tip_mm: np.ndarray | None
    visible_tip_px: np.ndarray | None
    visible_segment_mm: np.ndarray | None
    tip_visible: bool
    needle_visible: bool
    misaligned: bool


# ----------------------------------------------------------------------------- renderer


class UltrasoundRenderer:
    """Renders B-mode frames; everything that does not move is precomputed once.

    Args:
        cfg: the full configuration (geometry for the frame, ultrasound for probe and medium,
            needle for the diameter).
        rng: draws the scatterer set (positions, amplitudes) once.
    """

    def __init__(self, cfg: SimConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.us = us = cfg.ultrasound
        g = cfg.geometry
        self.px_mm = g.pixel_mm
        self.shape = (g.image_height_px, g.image_width_px)
        self.k2_per_mm = 4.0 * math.pi / wavelength_mm(us)  # round-trip wavenumber 2k
        self._build_kernels()
        self._build_display()
        self._build_scatterers(rng)

    # ------------------------------------------------------------------ precomputation

    def _build_kernels(self) -> None:
        us, px = self.us, self.px_mm
        h, w = self.shape
        sig_ax = axial_fwhm_mm(us) / FWHM_PER_SIGMA / px
        depths = np.arange(h) * px
        sig_lat_max = float(lateral_fwhm_mm(us, depths).max()) / FWHM_PER_SIGMA / px
        # scatterers are splatted with their exact axial pulse samples over n_taps rows (no
        # axial convolution): sub-pixel depth matters for a pulse only ~2 px long
        self.n_taps = max(4, 2 * int(math.ceil(2.0 * sig_ax)))
        self.tap_pad = self.n_taps // 2 + 1  # rows the taps need beyond the image
        # the grid also holds the scatterer margin and the tissue's motion near the edges: no
        # bounds masking in the common case
        margin_px = int(math.ceil((us.scatterer_margin_mm + MOTION_MARGIN_MM) / px)) + 1
        self.lat_half_px = int(math.ceil(3.0 * sig_lat_max)) + 1
        self.pad_x = max(self.lat_half_px, margin_px)
        self.pad_y = max(self.tap_pad, margin_px)
        hp, wp = h + 2 * self.pad_y, w + 2 * self.pad_x
        self.grid_shape = (hp, wp)
        self.ax_peak = 1.0 / math.sqrt(math.sqrt(math.pi) * sig_ax)  # unit axial energy
        self.ax_inv2var = np.float32(0.5 / sig_ax**2)
        # one energy-normalised lateral kernel per band of rows: unit-variance speckle anywhere
        self.bands: list[tuple[int, int, np.ndarray]] = []
        line_gain = np.empty(hp)
        point_gain = np.empty(hp)
        # bands start tap_pad rows above the image (image rows -tap_pad, -tap_pad + BAND_ROWS, ..);
        # the first and last also cover the extra padding rows
        edges = list(range(-self.tap_pad, h + self.tap_pad, BAND_ROWS)) + [h + self.tap_pad]
        for i, (e0, e1) in enumerate(zip(edges, edges[1:], strict=False)):
            depth = ((e0 + e1 - 1) / 2.0) * px
            r0 = 0 if i == 0 else e0 + self.pad_y
            r1 = hp if i == len(edges) - 2 else e1 + self.pad_y
            sig = float(lateral_fwhm_mm(us, max(depth, 0.0))) / FWHM_PER_SIGMA / px
            k = _gaussian(sig, int(math.ceil(3.0 * sig)))
            k /= math.sqrt((k**2).sum())
            self.bands.append((r0, r1, k.astype(np.float32)[None, :]))
            line_gain[r0:r1] = k.sum() * self.ax_peak
            point_gain[r0:r1] = k.max() * self.ax_peak
        self.line_gain = line_gain
        self.point_gain = point_gain
        self.sigma_ax_px = sig_ax
        # only the image rows are filtered (the padding rows only receive pulse tails)
        self._filter_bands = [(max(r0, self.pad_y), min(r1, self.pad_y + h), k)
                              for r0, r1, k in self.bands
                              if max(r0, self.pad_y) < min(r1, self.pad_y + h)]
        self._tap_offsets = np.arange(self.n_taps, dtype=np.float32)[:, None]
        self._tap_strides = (wp * np.arange(self.n_taps, dtype=np.intp))[:, None]
        self._lat = np.empty((h, w + 2 * self.lat_half_px, 2), np.float32)
        self._grid = np.empty(hp * wp, np.complex64)
        self._buf_idx = np.empty(0, np.intp)
        self._buf_w = np.empty(0, np.complex64)
        self._buf_tap = np.empty(0, np.float32)

    def _build_display(self) -> None:
        us = self.us
        h, w = self.shape
        depth_cm = np.arange(h) * self.px_mm / 10.0
        loss_db = 2.0 * us.attenuation_db_cm_mhz * us.center_frequency_mhz * depth_cm
        self.depth_gain_db = -(1.0 - us.tgc_compensation_frac) * loss_db
        # grey = scale * ln(env) + offset(row): log compression folded into one multiply-add
        self.grey_per_db = 255.0 / us.dynamic_range_db
        self.log_scale = float(self.grey_per_db * 20.0 / math.log(10.0))
        offset = self.grey_per_db * (us.gain_db + self.depth_gain_db)
        self.offset_map = np.repeat(offset.astype(np.float32)[:, None], w, axis=1)
        self.noise_env = float(10.0 ** (us.noise_floor_db / 20.0))

    def _build_scatterers(self, rng: np.random.Generator) -> None:
        us, g = self.us, self.cfg.geometry
        h, w = self.shape
        m = us.scatterer_margin_mm
        x0, x1 = -m, (w - 1) * self.px_mm + m
        y0, y1 = 0.0, (h + self.tap_pad - 3) * self.px_mm  # probe face at y = 0
        dens = us.scatterer_density_per_mm2
        if dens <= 0.0:
            self.scatterers_rest_mm = np.zeros((0, 2))
            self.amplitudes = np.zeros(0)
            self.phases = np.zeros(0, np.float32)
            self._finish_scatterers()
            return
        # stratified: one scatterer at a random place in each cell (2:1 like the PSF), so the
        # speckle is fully developed at a few scatterers per resolution cell
        dy = math.sqrt(1.0 / (2.0 * dens))
        dx = 2.0 * dy
        nx, ny = int(math.ceil((x1 - x0) / dx)), int(math.ceil((y1 - y0) / dy))
        cx, cy = np.meshgrid(np.arange(nx), np.arange(ny))
        pos = np.stack([x0 + (cx.ravel() + rng.random(cx.size)) * dx,
                        y0 + (cy.ravel() + rng.random(cy.size)) * dy], axis=1)
        # circular complex Gaussian strengths (Rayleigh modulus, a phase of their own: each is an
        # unresolved cluster), on top of the round-trip phase 2ky. With one per cell this gives
        # exactly second-order Rayleigh statistics (<I^2>/<I>^2 = 2, Jakeman) at a few per
        # resolution cell; real Gaussian strengths would need ~10 per cell, too many to splat.
        self.phases = rng.uniform(0.0, 2.0 * math.pi, len(pos)).astype(np.float32)
        power = 10.0 ** (us.echogenicity_db / 10.0) * dx * dy / self.px_mm**2
        amp = np.sqrt(rng.exponential(power, len(pos)))
        if us.lesion_radius_mm > 0.0:
            inside = np.hypot(*(pos - np.asarray(g.target_mm)).T) <= us.lesion_radius_mm
            amp[inside] *= 10.0 ** (us.lesion_echogenicity_db / 20.0)
        self.scatterers_rest_mm = pos
        self.amplitudes = amp
        self._finish_scatterers()

    def _finish_scatterers(self) -> None:
        """Per-scatterer constants, the rest grid and the rest entries (to take moved ones off)."""
        self._amp_peak = (self.amplitudes * self.ax_peak).astype(np.float32)
        idx, w = self._entries(self.scatterers_rest_mm, self._amp_peak, self.phases)
        idx, w = idx.copy(), w.copy()  # the entry buffers are reused
        if idx.size != self.n_taps * len(self._amp_peak):
            raise ValueError("scatterer set does not fit the grid")  # the margins guarantee it
        self._rest_idx = idx.reshape(self.n_taps, -1)
        self._rest_neg_w = -w.reshape(self.n_taps, -1)
        self._rest_grid = np.zeros(self.grid_shape[0] * self.grid_shape[1], np.complex64)
        np.add.at(self._rest_grid, idx, w)

    # ------------------------------------------------------------------ field

    def _entries(
        self, pos_mm: np.ndarray, amp_peak: np.ndarray, phase0: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Flat grid indices and complex weights, both (n_taps, k): nearest column, exact rows.

        Phasors ``amp_peak exp(j(2ky + phase0))`` for scatterers (``amp_peak`` already holds the
        axial peak gain); ``phase0=None`` is a coherent, zero-phase (specular) reflector.
        Float32 throughout: float64 cos/sin and exp cost several ms for 10^5 points.
        """
        hp, wp = self.grid_shape
        p32 = np.asarray(pos_mm, dtype=np.float32)
        inv_px = np.float32(1.0 / self.px_mm)
        col_f = p32[:, 0] * inv_px + np.float32(self.pad_x + 0.5)  # + 0.5: truncation rounds
        row_f = p32[:, 1] * inv_px + np.float32(self.pad_y)
        amp32 = np.asarray(amp_peak, dtype=np.float32)
        top_f = np.floor(row_f) - np.float32(self.n_taps // 2 - 1)
        if len(col_f) and (min(col_f.min(), top_f.min()) < 0.0 or col_f.max() >= wp
                           or top_f.max() > hp - self.n_taps):
            ok = (col_f >= 0) & (col_f < wp) & (top_f >= 0) & (top_f <= hp - self.n_taps)
            col_f, row_f, top_f, amp32, p32 = col_f[ok], row_f[ok], top_f[ok], amp32[ok], p32[ok]
            phase0 = None if phase0 is None else phase0[ok]
        if phase0 is None or not len(amp32):
            z = amp32.astype(np.complex64)
        else:
            phase = p32[:, 1] * np.float32(self.k2_per_mm) + phase0
            re, im = cv2.polarToCart(amp32, phase)
            z = cv2.merge((re, im)).view(np.complex64).ravel()
        k, nt = len(z), self.n_taps
        if k * nt > len(self._buf_idx):  # reused buffers: fresh large arrays page-fault
            self._buf_idx = np.empty(k * nt, np.intp)
            self._buf_w = np.empty(k * nt, np.complex64)
            self._buf_tap = np.empty(k * nt, np.float32)
        idx = self._buf_idx[:k * nt]
        w = self._buf_w[:k * nt]
        taps = self._buf_tap[:k * nt].reshape(nt, k)
        np.subtract(top_f, row_f, out=taps[0])
        np.add(taps[0], self._tap_offsets, out=taps)  # (n_taps, k): distance to each row
        np.square(taps, out=taps)
        taps *= -self.ax_inv2var
        np.exp(taps, out=taps)
        flat = top_f.astype(np.intp)
        flat *= wp
        flat += col_f.astype(np.intp)
        np.add(flat, self._tap_strides, out=idx.reshape(nt, k))
        np.multiply(taps, z, out=w.reshape(nt, k))
        # 1-D index and weight arrays: np.add.at only takes its fast path for those
        return idx, w

    def _splat_into(self, grid: np.ndarray, pos_mm: np.ndarray) -> None:
        """The scatterers at ``pos_mm`` into ``grid``; only the moved ones when few moved.

        Moved scatterers are those not exactly at rest (the caller passes all positions: those
        outside the mesh never move). Their rest contribution is taken off a copy of the rest
        grid and the new one added, so the frame depends only on the positions: deterministic.
        """
        moved = np.flatnonzero((pos_mm != self.scatterers_rest_mm).view(np.uint16).ravel())
        if len(moved) > MOVED_FRAC_MAX * len(pos_mm):
            grid.fill(0.0)
            np.add.at(grid, *self._entries(pos_mm, self._amp_peak, self.phases))
            return
        grid[:] = self._rest_grid
        if len(moved):
            np.add.at(grid, self._rest_idx[:, moved].ravel(), self._rest_neg_w[:, moved].ravel())
            np.add.at(grid, *self._entries(pos_mm[moved], self._amp_peak[moved],
                                           self.phases[moved]))

    def _splat(self, pos_mm: np.ndarray, amp: np.ndarray, phase0: np.ndarray) -> np.ndarray:
        """Scatterers into a fresh flat complex64 grid of hp*wp."""
        grid = np.zeros(self.grid_shape[0] * self.grid_shape[1], np.complex64)
        np.add.at(grid, *self._entries(pos_mm, np.asarray(amp) * self.ax_peak, phase0))
        return grid

    def _envelope(self, grid: np.ndarray) -> np.ndarray:
        """Convolve the complex grid with the lateral PSF; its modulus over the image."""
        hp, wp = self.grid_shape
        h, w = self.shape
        m = self.lat_half_px  # the columns the kernels reach: beyond them the grid is unused
        src = grid.view(np.float32).reshape(hp, wp, 2)[:, self.pad_x - m:self.pad_x + w + m]
        lat = self._lat
        for r0, r1, k in self._filter_bands:  # rows are independent for a lateral filter
            cv2.filter2D(src[r0:r1], cv2.CV_32F, k, dst=lat[r0 - self.pad_y:r1 - self.pad_y],
                         borderType=cv2.BORDER_CONSTANT)
        crop = lat[:, m:m + w]
        return np.abs(crop.view(np.complex64)[..., 0])

    # ------------------------------------------------------------------ needle

    def _beam_shaft_deg(self, shaft: ShaftGeometry) -> float:
        d = shaft.tip_mm[:2] - shaft.base_mm[:2]
        if not np.any(d):
            return 90.0
        return math.degrees(math.atan2(abs(d[1]), abs(d[0])))

    def _up_normal(self, shaft: ShaftGeometry) -> np.ndarray:
        """In-plane unit normal of the shaft pointing toward the probe (negative y)."""
        u = shaft.in_plane_direction()
        if not np.any(u):
            return np.array([0.0, -1.0])
        n = np.array([-u[1], u[0]])
        return n if n[1] <= 0 else -n

    def _add_needle(self, grid: np.ndarray, shaft: ShaftGeometry) -> None:
        """The shaft's front-wall echo, its reverberations, and the bevel tip, as reflectors."""
        us, px = self.us, self.px_mm
        hp = self.grid_shape[0]
        length_px = float(np.linalg.norm(shaft.tip_mm[:2] - shaft.base_mm[:2])) / px
        n_s = max(2, int(math.ceil(length_px / NEEDLE_STEP_PX)) + 1)
        f = np.linspace(0.0, 1.0, n_s)
        pts = shaft.point_at(f)
        w_el = elevation_weight(us, pts[:, 2])
        keep = w_el > 0.0
        amp_line = needle_echo_amplitude(us, self._beam_shaft_deg(shaft))
        pos_list, amp_list = [], []
        if keep.any() and length_px > 0.0:
            d = shaft.diameter_mm
            front = pts[keep, :2] + self._up_normal(shaft) * (d / 2.0)
            rows = np.clip(np.rint(front[:, 1] / px).astype(np.intp) + self.pad_y, 0, hp - 1)
            base = amp_line * w_el[keep] * (length_px / (n_s - 1)) / self.line_gain[rows]
            # the echoes ring inside the needle: the shadow below must not dim them
            unshadow = 10.0 ** (us.shadow_db * w_el[keep] / 20.0)
            for k in range(us.reverb_count_n + 1):
                loss = 10.0 ** (-k * us.reverb_decay_db / 20.0)
                pos_list.append(front + np.array([0.0, k * d]))
                amp_list.append(base * loss * (unshadow if k else 1.0))
        w_tip = float(elevation_weight(us, shaft.tip_mm[2]))
        if w_tip > 0.0:
            row = int(np.clip(round(shaft.tip_mm[1] / px) + self.pad_y, 0, hp - 1))
            tip_amp = amp_line * 10.0 ** (us.tip_echo_db / 20.0) * w_tip / self.point_gain[row]
            pos_list.append(shaft.tip_mm[None, :2])
            amp_list.append(np.array([tip_amp]))
        if pos_list:
            amp = np.concatenate(amp_list) * self.ax_peak
            np.add.at(grid, *self._entries(np.concatenate(pos_list), amp))

    def _shadow(self, grey: np.ndarray, shaft: ShaftGeometry) -> None:
        """Darken what lies beneath the shaft, weighted by the elevation profile (in place)."""
        us, px = self.us, self.px_mm
        h, w = self.shape
        if us.shadow_db <= 0.0 or not np.any(shaft.tip_mm[:2] - shaft.base_mm[:2]):
            return
        back = -self._up_normal(shaft) * (shaft.diameter_mm / 2.0)
        f = np.linspace(0.0, 1.0, SHADOW_PIECES + 1)
        pts = shaft.point_at(f)
        wall = (pts[:, :2] + back) / px
        w_el = elevation_weight(us, shaft.point_at((f[:-1] + f[1:]) / 2.0)[:, 2])
        if not w_el.any():
            return
        c0 = int(max(0, math.floor(wall[:, 0].min())))
        c1 = int(min(w, math.ceil(wall[:, 0].max()) + 1))
        r0 = int(max(0, math.floor(wall[:, 1].min())))
        if c0 >= c1 or r0 >= h:
            return
        sub = np.zeros((h - r0, c1 - c0), np.float32)
        for i in np.flatnonzero(w_el):
            (xa, ya), (xb, yb) = wall[i] - (c0, r0), wall[i + 1] - (c0, r0)
            quad = np.array([[xa, ya], [xb, yb], [xb, h - r0], [xa, h - r0]]) * 16.0
            value = -us.shadow_db * float(w_el[i]) * self.grey_per_db
            cv2.fillConvexPoly(sub, np.rint(quad).astype(np.int32), value, shift=4)
        # the beam has a finite width: the shadow edges are soft, not a cut
        grey[r0:, c0:c1] += cv2.blur(sub, (SHADOW_BLUR_PX, 1), borderType=cv2.BORDER_CONSTANT)

    # ------------------------------------------------------------------ truth

    def visibility_half_thickness_mm(self, shaft: ShaftGeometry) -> float | None:
        """Largest elevation offset at which the shaft still beats the background, or None."""
        us = self.us
        bg = 10.0 ** (us.echogenicity_db / 20.0) if us.scatterer_density_per_mm2 > 0 else 0.0
        thr = max(bg, self.noise_env) * 10.0 ** (us.visibility_db / 20.0)
        a = math.radians(self._beam_shaft_deg(shaft))
        depth = float((shaft.base_mm[1] + shaft.tip_mm[1]) / 2.0)
        sx = float(lateral_fwhm_mm(us, max(depth, 0.0))) / FWHM_PER_SIGMA / self.px_mm
        sy = self.sigma_ax_px
        tilt = 1.0 / math.sqrt((math.cos(a) / sx) ** 2 + (math.sin(a) / sy) ** 2) / sx
        ratio = thr / (needle_echo_amplitude(us, math.degrees(a)) * tilt)
        if ratio >= 1.0:
            return None
        k = 4.0 * math.log(2.0)
        cut = us.slice_thickness_mm * math.sqrt(math.log(1.0 / ELEVATION_CUT) / k)
        return min(cut, us.slice_thickness_mm * math.sqrt(math.log(1.0 / ratio) / k))

    def _clip_to_image(self, shaft: ShaftGeometry, f0: float, f1: float) -> tuple | None:
        """Liang-Barsky clip of the shaft fractions [f0, f1] to the image rectangle."""
        h, w = self.shape
        p0, p1 = shaft.base_mm[:2], shaft.tip_mm[:2]
        d = p1 - p0
        hi = np.array([w - 1, h - 1]) * self.px_mm
        for axis in (0, 1):
            if d[axis] == 0.0:
                if not 0.0 <= p0[axis] <= hi[axis]:
                    return None
                continue
            ta, tb = (0.0 - p0[axis]) / d[axis], (hi[axis] - p0[axis]) / d[axis]
            f0, f1 = max(f0, min(ta, tb)), min(f1, max(ta, tb))
        return (f0, f1) if f0 <= f1 else None

    def truth(self, shaft: ShaftGeometry | None) -> RenderTruth:
        """Ground truth of a frame with this shaft (see :class:`RenderTruth`)."""
        if shaft is None:
            return RenderTruth(None, None, None, None, None, False, False, False)
        tip = shaft.tip_mm[:2].copy()
        h_vis = self.visibility_half_thickness_mm(shaft)
        seg = None if h_vis is None else shaft.segment_in_slice(h_vis)
        misaligned = seg is None or seg[0] > 1e-9 or seg[1] < 1.0 - 1e-9
        clip = None if seg is None else self._clip_to_image(shaft, *seg)
        if clip is None:
            return RenderTruth(tip, mm_to_px(tip, self.px_mm), None, None, None, False, False,
                               misaligned)
        segment = shaft.point_at(np.array(clip))[:, :2]
        vis = segment[1].copy()
        return RenderTruth(tip, mm_to_px(tip, self.px_mm), vis, mm_to_px(vis, self.px_mm),
                           segment, bool(clip[1] >= 1.0 - 1e-9), True, misaligned)

    # ------------------------------------------------------------------ public

    def _check(self, scatterers_mm: np.ndarray | None, shaft: ShaftGeometry | None) -> None:
        if scatterers_mm is not None:
            if scatterers_mm.shape != self.scatterers_rest_mm.shape:
                raise ValueError(f"scatterers_mm has shape {scatterers_mm.shape}, expected "
                                 f"{self.scatterers_rest_mm.shape} (one row per scatterer)")
            if not np.isfinite(scatterers_mm).all():
                raise ValueError("scatterers_mm contains NaN or inf")
        if shaft is not None:
            vals = np.concatenate([np.ravel(shaft.base_mm), np.ravel(shaft.tip_mm)])
            if vals.size != 6 or not np.isfinite(vals).all():
                raise ValueError(f"shaft base/tip must be finite 3D points, got {vals}")
            if not (math.isfinite(shaft.diameter_mm) and shaft.diameter_mm > 0):
                raise ValueError(f"shaft diameter_mm={shaft.diameter_mm!r} must be > 0")

    def envelope(
        self, scatterers_mm: np.ndarray | None = None, shaft: ShaftGeometry | None = None,
        amplitudes: np.ndarray | None = None,
    ) -> np.ndarray:
        """The IQ envelope (linear, 0 dB tissue = 1, before depth gain and log), float32 (H, W).

        ``amplitudes`` replaces the scatterers' own (then any positions/count are allowed).
        """
        if amplitudes is not None:
            pos = np.asarray(scatterers_mm, dtype=float).reshape(-1, 2)
            if not (np.isfinite(pos).all() and np.isfinite(amplitudes).all()):
                raise ValueError("scatterers_mm / amplitudes contain NaN or inf")
            amp = np.asarray(amplitudes, dtype=float)
            grid = self._splat(pos, amp, np.zeros(len(amp), np.float32))
        else:
            if scatterers_mm is not None:
                scatterers_mm = np.asarray(scatterers_mm, dtype=float)
            self._check(scatterers_mm, shaft)
            grid = self._grid
            if scatterers_mm is None:
                grid[:] = self._rest_grid
            else:
                self._splat_into(grid, scatterers_mm)
        if shaft is not None:
            self._add_needle(grid, shaft)
        return self._envelope(grid)

    def render(
        self, scatterers_mm: np.ndarray | None = None, shaft: ShaftGeometry | None = None
    ) -> tuple[np.ndarray, RenderTruth]:
        """One B-mode frame and its ground truth.

        Args:
            scatterers_mm: (N, 2) current scatterer positions (the rest set moved with the
                tissue), or None for the rest positions.
            shaft: the inserted needle, or None for no needle.

        Returns:
            The uint8 (H, W) frame and its :class:`RenderTruth`.

        Raises:
            ValueError: NaN/inf or a wrong shape in the scatterers or the shaft.
        """
        env = self.envelope(scatterers_mm, shaft)
        cv2.max(env, self.noise_env, dst=env)
        cv2.log(env, dst=env)
        grey = cv2.scaleAdd(env, self.log_scale, self.offset_map)
        if shaft is not None:
            self._shadow(grey, shaft)
        cv2.threshold(grey, 0.0, 0.0, cv2.THRESH_TOZERO, dst=grey)
        return cv2.convertScaleAbs(grey), self.truth(shaft)
