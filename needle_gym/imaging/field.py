"""The renderer's complex field: splatting scatterers onto a padded grid, band-wise lateral PSF.

The lateral filter is linear and works row by row, so a frame only needs the field where the
grid changed: the rows and columns the moved scatterers and the needle reach. The grid is cut
into bands of rows sharing one lateral kernel; per band, a coarse occupancy of the splatted
entries (blocks of columns) gives the span to filter, and everything else is copied from a
cached frame of the scatterers that stay put.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from needle_gym.config import UltrasoundConfig

FWHM_PER_SIGMA = 2.0 * math.sqrt(2.0 * math.log(2.0))
BAND_ROWS = 24  # rows sharing one lateral kernel (the beam width changes slowly with depth)
BLOCK_SHIFT = 3  # occupancy in blocks of 2**3 = 8 grid columns
MOTION_MARGIN_MM = 1.0  # grid room for scatterers moved past the edges (else dropped)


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


def _gaussian(sigma_px: float, half_px: int) -> np.ndarray:
    x = np.arange(-half_px, half_px + 1, dtype=float)
    return np.exp(-0.5 * (x / sigma_px) ** 2)


@dataclass
class Splat:
    """Entries of some reflectors: flat grid indices and complex64 weights (n_taps each).

    ``top_f`` / ``col_f`` are each reflector's first tap row and column (grid, float32);
    ``complete`` is False when reflectors off the grid were dropped.
    """

    idx: np.ndarray
    w: np.ndarray
    top_f: np.ndarray
    col_f: np.ndarray
    complete: bool


EMPTY = 1 << 30  # g0 of a band without entries


@dataclass
class Spans:
    """Per band: grid columns [g0, g1) holding entries (none: g0 = EMPTY, g1 = 0)."""

    g0: np.ndarray
    g1: np.ndarray

    def union(self, other: Spans) -> Spans:
        return Spans(np.minimum(self.g0, other.g0), np.maximum(self.g1, other.g1))


def axial_sigma_px(us: UltrasoundConfig, pixel_mm: float) -> float:
    """The axial pulse's standard deviation in pixels."""
    return axial_fwhm_mm(us) / FWHM_PER_SIGMA / pixel_mm


class FieldGrid:
    """The padded complex grid, its axial taps and its bands of lateral kernels.

    Args:
        us: probe and medium.
        shape_px: image (rows, cols).
        pixel_mm: pixel spacing.
    """

    def __init__(self, us: UltrasoundConfig, shape_px: tuple[int, int], pixel_mm: float) -> None:
        self.us, self.shape, self.px_mm = us, shape_px, pixel_mm
        h, w = shape_px
        px = pixel_mm
        self.k2_per_mm = 4.0 * math.pi / wavelength_mm(us)  # round-trip wavenumber 2k
        sig_ax = axial_sigma_px(us, px)
        sig_lat_max = float(lateral_fwhm_mm(us, np.arange(h) * px).max()) / FWHM_PER_SIGMA / px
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
        self.sigma_ax_px = sig_ax
        self.ax_peak = 1.0 / math.sqrt(math.sqrt(math.pi) * sig_ax)  # unit axial energy
        self.ax_inv2var = np.float32(0.5 / sig_ax**2)
        self._build_bands()
        self._tap_offsets = np.arange(self.n_taps, dtype=np.float32)[:, None]
        self._tap_strides = (wp * np.arange(self.n_taps, dtype=np.intp))[:, None]
        self.n_blocks = (wp >> BLOCK_SHIFT) + 1
        self._field_buf = np.empty(0, np.float32)
        self._env_buf = np.empty(0, np.float32)
        # occupancy key of a tap row: band * n_blocks (a table: integer // is slow)
        band_of_row = (np.arange(hp) - self.band_base_row) // BAND_ROWS
        self._row_band = np.clip(band_of_row, 0, len(self.bands) - 1)
        self._row_key = self._row_band * self.n_blocks
        self._halves = [k.shape[1] // 2 for *_, k in self.bands]
        self._out_reach = self.pad_x + np.array(self._halves)  # grid column -> image column

    def _build_bands(self) -> None:
        """One energy-normalised lateral kernel per band of rows: unit-variance speckle anywhere.

        Bands start tap_pad rows above the image (image rows -tap_pad, -tap_pad + BAND_ROWS, ..);
        the first and last also cover the extra padding rows.
        """
        us, px = self.us, self.px_mm
        h = self.shape[0]
        hp = self.grid_shape[0]
        edges = list(range(-self.tap_pad, h + self.tap_pad, BAND_ROWS)) + [h + self.tap_pad]
        self.band_base_row = self.pad_y - self.tap_pad  # grid row of the first band edge
        self.bands: list[tuple[int, int, int, int, np.ndarray]] = []  # grid rows, image rows, k
        line_gain, point_gain = np.empty(hp), np.empty(hp)
        n = len(edges) - 1
        for i, (e0, e1) in enumerate(zip(edges, edges[1:], strict=False)):
            depth = ((e0 + e1 - 1) / 2.0) * px
            r0 = 0 if i == 0 else e0 + self.pad_y
            r1 = hp if i == n - 1 else e1 + self.pad_y
            sig = float(lateral_fwhm_mm(us, max(depth, 0.0))) / FWHM_PER_SIGMA / px
            k = _gaussian(sig, int(math.ceil(3.0 * sig)))
            k /= math.sqrt((k**2).sum())
            # only the image rows are filtered (the padding rows only receive pulse tails)
            i0, i1 = max(e0, 0), min(e1, h)
            self.bands.append((r0, r1, i0, max(i0, i1), k.astype(np.float32)[None, :]))
            line_gain[r0:r1] = k.sum() * self.ax_peak
            point_gain[r0:r1] = k.max() * self.ax_peak
        self.line_gain, self.point_gain = line_gain, point_gain

    # ------------------------------------------------------------------ splat

    def entries(
        self, pos_mm: np.ndarray, amp_peak: np.ndarray, phase0: np.ndarray | None = None
    ) -> Splat:
        """Flat grid indices and complex weights (n_taps per reflector): nearest column, exact rows.

        Phasors ``amp_peak exp(j(2ky + phase0))`` for scatterers (``amp_peak`` already holds the
        axial peak gain); ``phase0=None`` is a coherent, zero-phase (specular) reflector.
        Reflectors whose taps fall off the padded grid are dropped. Float32 throughout.
        """
        hp, wp = self.grid_shape
        nt = self.n_taps
        pos = np.reshape(pos_mm, (-1, 2))
        n_in = len(pos)
        inv_px = np.float32(1.0 / self.px_mm)
        col_f = np.multiply(pos[:, 0], inv_px, dtype=np.float32)  # cast to float32, then scale
        col_f += np.float32(self.pad_x + 0.5)  # + 0.5: truncation rounds
        y = pos[:, 1].astype(np.float32)
        row_f = y * inv_px
        row_f += np.float32(self.pad_y)
        amp32 = np.asarray(amp_peak, dtype=np.float32)
        top_f = np.floor(row_f)
        top_f -= np.float32(nt // 2 - 1)
        if len(col_f) and (min(col_f.min(), top_f.min()) < 0.0 or col_f.max() >= wp
                           or top_f.max() > hp - nt):
            ok = (col_f >= 0) & (col_f < wp) & (top_f >= 0) & (top_f <= hp - nt)
            col_f, row_f, top_f, amp32, y = col_f[ok], row_f[ok], top_f[ok], amp32[ok], y[ok]
            phase0 = None if phase0 is None else phase0[ok]
        k = len(amp32)
        taps = np.subtract(top_f, row_f)[None, :] + self._tap_offsets  # (n_taps, k): distance
        np.square(taps, out=taps)
        taps *= -self.ax_inv2var
        cv2.exp(taps, dst=taps)
        if phase0 is None or not k:
            w = np.multiply(taps, amp32).astype(np.complex64).ravel()
        else:
            phase = y * np.float32(self.k2_per_mm)
            phase += phase0
            re, im = cv2.polarToCart(amp32, phase)
            # real and imaginary parts as two real products, interleaved by one merge: cheaper
            # than a complex product with real taps (and the same values)
            w = cv2.merge((taps * re.ravel(), taps * im.ravel())).view(np.complex64).ravel()
        flat = top_f.astype(np.intp)
        flat *= wp
        flat += col_f.astype(np.intp)
        idx = flat[None, :] + self._tap_strides
        # 1-D index and weight arrays: np.add.at only takes its fast path for those
        return Splat(idx.ravel(), w, top_f, col_f, k == n_in)

    def empty_spans(self) -> Spans:
        nb = len(self.bands)
        return Spans(np.full(nb, EMPTY, np.intp), np.zeros(nb, np.intp))

    def spans(self, s: Splat) -> Spans:
        """Per band, the grid columns the entries of ``s`` occupy (block granularity)."""
        nb, nblk = len(self.bands), self.n_blocks
        if not len(s.top_f):
            return self.empty_spans()
        top = s.top_f.astype(np.intp)
        blk = s.col_f.astype(np.intp) >> BLOCK_SHIFT
        # the bands of each reflector's first and last tap row
        keys = np.concatenate((self._row_key[top] + blk,
                               self._row_key[top + (self.n_taps - 1)] + blk))
        occ = np.bincount(keys, minlength=nb * nblk).astype(bool).reshape(nb, nblk)
        has = occ.any(axis=1)
        g0 = np.where(has, occ.argmax(axis=1) << BLOCK_SHIFT, EMPTY)
        g1 = np.where(has, (nblk - occ[:, ::-1].argmax(axis=1)) << BLOCK_SHIFT, 0)
        return Spans(g0, np.minimum(g1, self.grid_shape[1]))

    def chunk_spans(self, s: Splat, starts: np.ndarray) -> Spans:
        """Spans of ``s`` from chunks of nearby reflectors (``starts`` into its order).

        Each chunk (scatterers of one row of cells) adds its column range to the bands its
        rows reach: exact to a chunk, and far cheaper than per-entry occupancy.
        """
        if not s.complete or not len(s.top_f):
            return self.spans(s)
        lo = np.minimum.reduceat(s.col_f, starts).astype(np.intp)
        hi = np.maximum.reduceat(s.col_f, starts).astype(np.intp) + 1
        b0 = self._row_band[np.minimum.reduceat(s.top_f, starts).astype(np.intp)]
        b1 = self._row_band[np.maximum.reduceat(s.top_f, starts).astype(np.intp)
                            + (self.n_taps - 1)]
        sp = self.empty_spans()
        for shift in range(int((b1 - b0).max()) + 1):
            on = b0 + shift <= b1
            np.minimum.at(sp.g0, b0[on] + shift, lo[on])
            np.maximum.at(sp.g1, b0[on] + shift, hi[on])
        return sp

    def out_cols(self, spans: Spans) -> tuple[list[int], list[int]]:
        """Per band, image columns [c0, c1) its entries reach through its lateral kernel."""
        c0 = np.maximum(spans.g0 - self._out_reach, 0)
        c1 = np.minimum(spans.g1 + self._out_reach - 2 * self.pad_x, self.shape[1])
        return c0.tolist(), c1.tolist()

    # ------------------------------------------------------------------ filter

    def field(self, grid: np.ndarray, bands: list[int], c0: int, c1: int) -> np.ndarray:
        """Lateral PSF over image columns [c0, c1) of consecutive ``bands``, each its kernel.

        ``grid`` is the flat complex64 grid; returns complex64 (rows, c1 - c0).
        """
        hp, wp = self.grid_shape
        src = grid.view(np.float32).reshape(hp, wp, 2)
        half = max(self._halves[b] for b in bands)
        s0, s1 = c0 + self.pad_x - half, c1 + self.pad_x + half  # the columns the kernels read
        r0, r1 = self.bands[bands[0]][2], self.bands[bands[-1]][3]
        size = (r1 - r0) * (s1 - s0) * 2
        if size > len(self._field_buf):  # reused: fresh large arrays page-fault
            self._field_buf = np.empty(size, np.float32)
        out = self._field_buf[:size].reshape(r1 - r0, s1 - s0, 2)
        for b in bands:
            _, _, i0, i1, k = self.bands[b]
            cv2.filter2D(src[i0 + self.pad_y:i1 + self.pad_y, s0:s1], cv2.CV_32F, k,
                         dst=out[i0 - r0:i1 - r0], borderType=cv2.BORDER_CONSTANT)
        return out.view(np.complex64)[:, half:half + c1 - c0, 0]

    def modulus(self, grid: np.ndarray, bands: list[int], c0: int, c1: int) -> np.ndarray:
        """``abs(field(...))`` into a reused float32 buffer (valid until the next call)."""
        i0, i1 = self.bands[bands[0]][2], self.bands[bands[-1]][3]
        size = (i1 - i0) * (c1 - c0)
        if size > len(self._env_buf):  # reused: fresh large arrays page-fault
            self._env_buf = np.empty(size, np.float32)
        env = self._env_buf[:size].reshape(i1 - i0, c1 - c0)
        return np.abs(self.field(grid, bands, c0, c1), out=env)

    def envelope(self, grid: np.ndarray) -> np.ndarray:
        """The modulus of the whole filtered field over the image, float32 (H, W)."""
        h, w = self.shape
        env = np.zeros((h, w), np.float32)
        for b, (_, _, i0, i1, _) in enumerate(self.bands):
            if i0 < i1:
                env[i0:i1] = np.abs(self.field(grid, [b], 0, w))
        return env
