"""B-mode ultrasound renderer: the linear convolution model (Field II / COLE style).

Point scatterers with random amplitudes, fixed to the tissue, are splatted as complex phasors
``a exp(2jkz)`` onto a grid and convolved with a separable, depth-dependent PSF envelope: the
modulus of that complex baseband field *is* the IQ envelope. Depth gain (attenuation, TGC), log
compression and the needle's echoes (specular shaft, bevel tip, comet-tail reverberation,
acoustic shadow, elevation beam profile) complete the frame.

Speed: a frame only recomputes the bands of rows and spans of columns that the moving
scatterers, the needle and its shadow reach; the rest is copied from a cached frame of the
scatterers that stay put (see :mod:`needle_gym.imaging.field`). The frame is a function of
the positions (and ``movable``) alone: the caches never carry state from frame to frame.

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
from needle_gym.imaging.field import (
    FWHM_PER_SIGMA,
    FieldGrid,
    Spans,
    Splat,
    axial_fwhm_mm,
    axial_sigma_px,
    lateral_fwhm_mm,
    wavelength_mm,
)
from needle_gym.imaging.needle_echo import (
    ELEVATION_CUT,
    Shadow,
    elevation_weight,
    needle_echo_amplitude,
    needle_splat,
    shadow_of,
)
from needle_gym.imaging.scatterers import bead_scatterers, medium_scatterers

__all__ = [
    "RenderTruth", "UltrasoundRenderer", "axial_fwhm_mm", "elevation_weight", "lateral_fwhm_mm",
    "needle_echo_amplitude", "wavelength_mm",
]

MOVED_FRAC_MAX = 0.4  # above this fraction of moving scatterers, splat all afresh
GROUP_BANDS = 3  # bands per display pass
SUBSET_CACHES = 2  # caches kept for sets of moving scatterers (e.g. found, and given)
STATIC_CHUNK = 8192  # scatterers splatted per pass when building a cache


def noise_envelope(us: UltrasoundConfig) -> float:
    """The noise floor as an envelope amplitude."""
    return float(10.0 ** (us.noise_floor_db / 20.0))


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


# ----------------------------------------------------------------------------- caches


@dataclass
class _Static:
    """The scatterers splatted every frame (``idx``) and a cache of all the others at rest."""

    idx: np.ndarray  # indices of the per-frame scatterers
    amp_peak: np.ndarray  # their amplitudes (with the axial peak gain) and phases
    phase: np.ndarray
    chunks: np.ndarray  # where each row of cells starts in ``idx`` (for the spans)
    grid: np.ndarray  # flat complex64: the other scatterers, at rest
    frame: np.ndarray  # uint8 (H, W): the frame of ``grid`` alone


# ----------------------------------------------------------------------------- renderer


class UltrasoundRenderer:
    """Renders B-mode frames; everything that does not move is precomputed once.

    Args:
        cfg: the full configuration (geometry for the frame, ultrasound for probe and medium,
            needle for the diameter).
        rng: draws the scatterer set (positions, amplitudes) once.
    """

    def __init__(self, cfg: SimConfig, rng: np.random.Generator) -> None:
        self._build_geometry(cfg)
        self._build_scatterers(rng)
        self._rest_st: _Static | None = None  # nothing moves (built on first use)
        self._all: _Static | None = None  # everything moves (built on first use)
        self._buffers()

    def _buffers(self) -> None:
        """Per-frame work buffers and the caches of moving sets (rebuilt, never pickled)."""
        n_grid = self.grid_shape[0] * self.grid_shape[1]
        self._work = np.empty(n_grid, np.complex64)  # mirrors one cache's grid between frames
        self._work_of: _Static | None = None
        self._shadow_buf: np.ndarray | None = None  # Shadow.draw's work buffer
        self._needle_key: tuple | None = None  # the last shaft, and its needle work
        self._needle_val: tuple = (None, None, None)
        self._some: list[tuple[np.ndarray, _Static]] = []  # (mask, cache) of recent subsets
        n = len(self._amp_peak)
        self._ne2, self._ne1 = np.empty((n, 2), bool), np.empty(n, bool)

    def __getstate__(self) -> dict:
        drop = ("_work", "_work_of", "_shadow_buf", "_some", "_ne2", "_ne1", "_all", "_rest_st",
                "_needle_key", "_needle_val")
        return {k: v for k, v in self.__dict__.items() if k not in drop}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._all = self._rest_st = None
        self._buffers()

    @property
    def _rest(self) -> _Static:
        """The cache where nothing moves; an env passing ``movable`` never needs it."""
        if self._rest_st is None:
            self._rest_st = self._static(np.zeros(0, np.intp))
        return self._rest_st

    @classmethod
    def geometry_only(cls, cfg: SimConfig) -> UltrasoundRenderer:
        """A renderer that tells what a frame would show of a shaft (:meth:`truth`) but makes
        no frame: no scatterers are drawn (what the surrogate sensing needs, at a fraction of
        the cost)."""
        self = cls.__new__(cls)
        self._frame_geometry(cfg)
        # the two numbers truth() needs; no field grid, no display maps (rendering only)
        self.sigma_ax_px = axial_sigma_px(self.us, self.px_mm)
        self.noise_env = noise_envelope(self.us)
        return self

    # ------------------------------------------------------------------ precomputation

    def _frame_geometry(self, cfg: SimConfig) -> None:
        self.cfg = cfg
        self.us = cfg.ultrasound
        g = cfg.geometry
        self.px_mm = g.pixel_mm
        self.shape = (g.image_height_px, g.image_width_px)

    def _build_geometry(self, cfg: SimConfig) -> None:
        self._frame_geometry(cfg)
        self.field = FieldGrid(self.us, self.shape, self.px_mm)
        self.grid_shape = self.field.grid_shape
        self.sigma_ax_px = self.field.sigma_ax_px
        self._build_display()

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
        self.noise_env = noise_envelope(us)
        # the envelope is clamped at the noise floor and where it would turn grey negative
        floor = np.maximum(self.noise_env, np.exp(-offset / self.log_scale)).astype(np.float32)
        self.floor_map = np.repeat(floor[:, None], w, axis=1)

    def _build_scatterers(self, rng: np.random.Generator) -> None:
        us = self.us
        h, w = self.shape
        m = us.scatterer_margin_mm
        x0, x1 = -m, (w - 1) * self.px_mm + m
        y0, y1 = 0.0, (h + self.field.tap_pad - 3) * self.px_mm  # probe face at y = 0
        box, target = (x0, x1, y0, y1), self.cfg.geometry.target_mm
        pos, amp, phases, nx = medium_scatterers(us, target, self.px_mm, rng, box)
        if us.bead_density_per_mm2 > 0.0 and us.lesion_radius_mm > 0.0:
            # drawn after the medium's: the medium's stream, and so its speckle, is unchanged
            b_pos, b_amp, b_phases = bead_scatterers(us, target, self.px_mm, rng, box)
            pos, amp = np.concatenate([pos, b_pos]), np.concatenate([amp, b_amp])
            phases = np.concatenate([phases, b_phases])
        self._cells_x = nx
        self.scatterers_rest_mm = pos
        self.amplitudes = amp
        self.phases = phases
        self._amp_peak = (amp * self.field.ax_peak).astype(np.float32)

    def _static(self, idx: np.ndarray) -> _Static:
        """The cache for per-frame scatterers ``idx``: the others splatted at rest, their frame."""
        amp = self._amp_peak.copy()
        amp[idx] = 0.0  # the per-frame ones add zeros: no gathering of the others
        grid = np.zeros(self.grid_shape[0] * self.grid_shape[1], np.complex64)
        # in chunks that stay in cache (one pass over 1e5 scatterers page-faults and misses)
        for i in range(0, len(amp), STATIC_CHUNK):
            sel = slice(i, i + STATIC_CHUNK)
            s = self.field.entries(self.scatterers_rest_mm[sel], amp[sel], self.phases[sel])
            if not s.complete:
                raise ValueError("scatterer set does not fit the grid")  # the margins guarantee it
            np.add.at(grid, s.idx, s.w)
        cell_row = idx // self._cells_x  # scatterers are made row of cells by row of cells
        chunks = np.flatnonzero(np.diff(cell_row, prepend=-1))
        frame = np.empty(self.shape, np.uint8)
        groups = [b for b, (_, _, i0, i1, _) in enumerate(self.field.bands) if i0 < i1]
        for g in range(0, len(groups), GROUP_BANDS):
            bands = groups[g:g + GROUP_BANDS]
            i0, i1 = self.field.bands[bands[0]][2], self.field.bands[bands[-1]][3]
            frame[i0:i1] = cv2.convertScaleAbs(self._grey(grid, bands, 0, self.shape[1]))
        return _Static(idx, self._amp_peak[idx], self.phases[idx], chunks, grid, frame)

    def _moved(self, pos: np.ndarray) -> np.ndarray:
        """Which scatterers are not exactly at rest (NaN counts as moved: it gets checked)."""
        np.not_equal(pos, self.scatterers_rest_mm, out=self._ne2)
        return np.not_equal(self._ne2.view(np.uint16).ravel(), 0, out=self._ne1)

    def _select(self, mask: np.ndarray) -> _Static:
        """The cache whose per-frame set is ``mask`` (all scatterers when most are in it)."""
        for i, (key, st) in enumerate(self._some):
            if np.array_equal(mask, key):
                self._some.insert(0, self._some.pop(i))  # most recent first
                return st
        n, count = len(mask), int(np.count_nonzero(mask))
        if count == 0:
            return self._rest
        if count > MOVED_FRAC_MAX * n:
            if self._all is None:
                self._all = self._static(np.arange(n))
            return self._all
        self._some = [(mask.copy(), self._static(np.flatnonzero(mask)))] + self._some
        del self._some[SUBSET_CACHES:]
        return self._some[0][1]

    # ------------------------------------------------------------------ frame

    def _grey(self, grid: np.ndarray, bands: list[int], c0: int, c1: int) -> np.ndarray:
        """Grey levels (float32, >= 0) of the field of ``grid`` over consecutive bands."""
        i0, i1 = self.field.bands[bands[0]][2], self.field.bands[bands[-1]][3]
        env = self.field.modulus(grid, bands, c0, c1)
        cv2.max(env, self.floor_map[i0:i1, c0:c1], dst=env)
        cv2.log(env, dst=env)
        return cv2.scaleAdd(env, self.log_scale, self.offset_map[i0:i1, c0:c1], dst=env)

    def _compose(
        self, st: _Static, splats: list[Splat], spans: Spans, shadow: Shadow | None
    ) -> np.ndarray:
        """The frame: cache ``st`` plus ``splats``, re-filtered over ``spans``, and the shadow.

        The work grid mirrors the cache's grid between frames: what a frame adds to it is
        taken back before it returns.
        """
        f = self.field
        hp, wp = self.grid_shape
        if self._work_of is not st:
            self._work[:] = st.grid
            self._work_of = st
        for s in splats:
            np.add.at(self._work, s.idx, s.w)
        c0s, c1s = f.out_cols(spans)
        g0s, g1s = spans.g0.tolist(), spans.g1.tolist()
        work2, rest2 = self._work.reshape(hp, wp), st.grid.reshape(hp, wp)
        frame = st.frame.copy()
        # consecutive bands share one display pass over the union of their columns: fewer
        # calls for a little more area
        groups: list[list[int]] = []
        for b, (_, _, i0, i1, _) in enumerate(f.bands):
            if i0 < i1 and c0s[b] < c1s[b]:
                if groups and len(groups[-1]) < GROUP_BANDS and groups[-1][-1] == b - 1:
                    groups[-1].append(b)
                else:
                    groups.append([b])
        for bands in groups:
            c0, c1 = min(c0s[b] for b in bands), max(c1s[b] for b in bands)
            i0, i1 = f.bands[bands[0]][2], f.bands[bands[-1]][3]
            view = frame[i0:i1, c0:c1]
            cv2.convertScaleAbs(self._grey(self._work, bands, c0, c1), dst=view)
        for b, (r0, r1, _, _, _) in enumerate(f.bands):
            if g0s[b] < g1s[b]:  # undo this frame's entries: the work grid mirrors the cache
                work2[r0:r1, g0s[b]:g1s[b]] = rest2[r0:r1, g0s[b]:g1s[b]]
        if shadow is not None:
            self._shadow_buf = shadow.draw(frame, self._shadow_buf)
        return frame

    # ------------------------------------------------------------------ needle

    def _needle(self, shaft: ShaftGeometry) -> tuple[Shadow | None, Splat | None, Spans | None]:
        """The shaft's shadow, echoes and spans: reused while its vertices stay exactly put."""
        bends = b"" if shaft.bends_mm is None else np.asarray(shaft.bends_mm, float).tobytes()
        key = (np.asarray(shaft.base_mm, float).tobytes(),
               np.asarray(shaft.tip_mm, float).tobytes(), bends, float(shaft.diameter_mm))
        if self._needle_key != key:
            shadow = shadow_of(self.us, self.shape, self.px_mm, shaft, self.grey_per_db)
            needle = needle_splat(self.us, self.field, shaft, shadow, self.grey_per_db)
            ns = None if needle is None else self.field.spans(needle)
            self._needle_key, self._needle_val = key, (shadow, needle, ns)
        return self._needle_val

    # ------------------------------------------------------------------ truth

    def visibility_half_thickness_mm(self, shaft: ShaftGeometry) -> float | None:
        """Largest elevation offset at which the shaft still beats the background, or None.

        On floats (every frame of every sensing asks): the same arithmetic as the array
        helpers :func:`beam_shaft_deg` and :func:`lateral_fwhm_mm`."""
        us = self.us
        thr, k, cut, focal_mm = self._visibility_constants()
        (b_x, b_y), (t_x, t_y) = shaft.base_mm[:2].tolist(), shaft.tip_mm[:2].tolist()
        d_x, d_y = t_x - b_x, t_y - b_y
        a = math.radians(90.0 if d_x == 0.0 and d_y == 0.0 else
                         math.degrees(math.atan2(abs(d_y), abs(d_x))))  # fmt: skip
        rel = (max((b_y + t_y) / 2.0, 0.0) - us.focus_depth_mm) / us.depth_of_field_mm
        sx = focal_mm * math.sqrt(1.0 + rel * rel) / FWHM_PER_SIGMA / self.px_mm
        sy = self.sigma_ax_px
        tilt = 1.0 / math.sqrt((math.cos(a) / sx) ** 2 + (math.sin(a) / sy) ** 2) / sx
        ratio = thr / (needle_echo_amplitude(us, math.degrees(a)) * tilt)
        if ratio >= 1.0:
            return None
        return min(cut, us.slice_thickness_mm * math.sqrt(math.log(1.0 / ratio) / k))

    def _visibility_constants(self) -> tuple[float, float, float, float]:
        """The echo threshold, ``4 ln 2``, the elevation cut of
        :meth:`visibility_half_thickness_mm` and the beam width at the focus
        (:func:`lateral_fwhm_mm`'s): the probe's, made once."""
        consts = self.__dict__.get("_visibility")
        if consts is None:
            us = self.us
            bg = 10.0 ** (us.echogenicity_db / 20.0) if us.scatterer_density_per_mm2 > 0 else 0.0
            thr = max(bg, self.noise_env) * 10.0 ** (us.visibility_db / 20.0)
            k = 4.0 * math.log(2.0)
            cut = us.slice_thickness_mm * math.sqrt(math.log(1.0 / ELEVATION_CUT) / k)
            focal = float(lateral_fwhm_mm(us, us.focus_depth_mm))
            consts = self._visibility = (thr, k, cut, focal)
        return consts

    def _image_max_mm(self) -> np.ndarray:
        """The last pixel centre's (x, y), mm (read-only: made once)."""
        hi = self.__dict__.get("_hi_mm")
        if hi is None:
            hi = self._hi_mm = (np.array(self.shape[::-1]) - 1) * self.px_mm
            hi.flags.writeable = False
        return hi

    def _clip_to_image(self, shaft: ShaftGeometry, f0: float, f1: float) -> tuple | None:
        """Clip the shaft fractions [f0, f1] to the image rectangle (a bent shaft piece by piece:
        the span from the first to the last fraction inside)."""
        if shaft.is_straight:
            return self._clip_segment(shaft.base_mm[:2], shaft.tip_mm[:2], f0, f1)
        x_lo, y_lo, x_hi, y_hi = shaft.in_plane_box_mm()
        hi_x, hi_y = self._image_max_mm().tolist()
        if x_lo >= 0.0 and y_lo >= 0.0 and x_hi <= hi_x and y_hi <= hi_y:  # all in the image
            return (f0, f1) if f0 <= f1 else None  # (convex): nothing to clip
        fv, v = shaft.vertex_fractions(), shaft.vertices_mm()[:, :2]
        inside = []
        for i in range(len(fv) - 1):
            lo, hi = max(f0, fv[i]), min(f1, fv[i + 1])
            span = fv[i + 1] - fv[i]
            if lo > hi or span <= 0.0:
                continue
            clip = self._clip_segment(v[i], v[i + 1], (lo - fv[i]) / span, (hi - fv[i]) / span)
            if clip is not None:
                inside += [fv[i] + clip[0] * span, fv[i] + clip[1] * span]
        return (min(inside), max(inside)) if inside else None

    def _clip_segment(self, p0: np.ndarray, p1: np.ndarray, f0: float, f1: float) -> tuple | None:
        """Liang-Barsky clip of the segment fractions [f0, f1] to the image rectangle (on
        floats: called every frame)."""
        p0, p1 = p0.tolist(), p1.tolist()
        hi = self._image_max_mm().tolist()
        for axis in (0, 1):
            p, d = p0[axis], p1[axis] - p0[axis]
            if d == 0.0:
                if not 0.0 <= p <= hi[axis]:
                    return None
                continue
            ta, tb = (0.0 - p) / d, (hi[axis] - p) / d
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
        segment = shaft.in_plane_segment(*clip)
        vis = segment[1].copy()
        return RenderTruth(tip, mm_to_px(tip, self.px_mm), vis, mm_to_px(vis, self.px_mm),
                           segment, bool(clip[1] >= 1.0 - 1e-9), True, misaligned)

    # ------------------------------------------------------------------ public

    def _check_shaft(self, shaft: ShaftGeometry | None) -> None:
        if shaft is not None:
            vals = np.concatenate([np.ravel(shaft.base_mm), np.ravel(shaft.tip_mm)])
            if vals.size != 6 or not np.isfinite(vals).all():
                raise ValueError(f"shaft base/tip must be finite 3D points, got {vals}")
            if shaft.bends_mm is not None and not np.isfinite(shaft.bends_mm).all():
                raise ValueError("shaft bends_mm must be finite 3D points")
            if not (math.isfinite(shaft.diameter_mm) and shaft.diameter_mm > 0):
                raise ValueError(f"shaft diameter_mm={shaft.diameter_mm!r} must be > 0")

    def _positions(
        self, scatterers_mm: np.ndarray | None, mask: np.ndarray | None
    ) -> np.ndarray | None:
        """As float (N, 2); or (M, 2), the M scatterers of ``mask`` only, in index order."""
        if scatterers_mm is None:
            return None
        pos = np.asarray(scatterers_mm, dtype=float)
        n = len(self._amp_peak)
        if pos.shape == (n, 2):
            return pos
        m = None if mask is None else int(np.count_nonzero(mask))
        if m is None or pos.shape != (m, 2):
            alt = "" if m is None else f" or ({m}, 2) (the movable ones)"
            raise ValueError(f"scatterers_mm has shape {pos.shape}, expected ({n}, 2){alt}")
        if m > MOVED_FRAC_MAX * n:  # the all-moving cache takes every position
            full = self.scatterers_rest_mm.copy()
            full[mask] = pos
            return full
        return pos

    def _movable(self, movable: np.ndarray | None) -> np.ndarray | None:
        if movable is None:
            return None
        mask = np.asarray(movable)
        if mask.dtype != bool or mask.shape != (len(self._amp_peak),):
            raise ValueError(f"movable must be a bool array of shape ({len(self._amp_peak)},), "
                             f"got {mask.dtype} {mask.shape}")
        return mask

    def envelope(
        self, scatterers_mm: np.ndarray | None = None, shaft: ShaftGeometry | None = None,
        amplitudes: np.ndarray | None = None,
    ) -> np.ndarray:
        """The IQ envelope (linear, 0 dB tissue = 1, before depth gain and log), float32 (H, W).

        Computed afresh over the whole image (for measurements; :meth:`render` is the fast
        path). ``amplitudes`` replaces the scatterers' own (then any positions/count are
        allowed, with zero phases).
        """
        if amplitudes is not None:
            pos = np.asarray(scatterers_mm, dtype=float).reshape(-1, 2)
            amp = np.asarray(amplitudes, dtype=float).ravel()
            if not (np.isfinite(pos).all() and np.isfinite(amp).all()):
                raise ValueError("scatterers_mm / amplitudes contain NaN or inf")
            if len(amp) != len(pos):
                raise ValueError(f"{len(amp)} amplitudes for {len(pos)} scatterers")
            amp_peak, phases = amp * self.field.ax_peak, np.zeros(len(amp), np.float32)
        else:
            pos = self._positions(scatterers_mm, None)
            if pos is None:
                pos = self.scatterers_rest_mm
            elif not np.isfinite(pos).all():
                raise ValueError("scatterers_mm contains NaN or inf")
            amp_peak, phases = self._amp_peak, self.phases
        self._check_shaft(shaft)
        grid = np.zeros(self.grid_shape[0] * self.grid_shape[1], np.complex64)
        splats = [self.field.entries(pos, amp_peak, phases)]
        if shaft is not None:
            shadow = shadow_of(self.us, self.shape, self.px_mm, shaft, self.grey_per_db)
            needle = needle_splat(self.us, self.field, shaft, shadow, self.grey_per_db)
            splats += [needle] if needle is not None else []
        for s in splats:
            np.add.at(grid, s.idx, s.w)
        return self.field.envelope(grid)

    def render(
        self, scatterers_mm: np.ndarray | None = None, shaft: ShaftGeometry | None = None,
        movable: np.ndarray | None = None,
    ) -> tuple[np.ndarray, RenderTruth]:
        """One B-mode frame and its ground truth.

        Args:
            scatterers_mm: (N, 2) current scatterer positions (the rest set moved with the
                tissue), or None for the rest positions.
            shaft: the inserted needle, or None for no needle.
            movable: optional (N,) bool, the scatterers that may move (e.g. the embedding's
                ``inside``). Only their positions are read: the others are taken at rest, not
                checked, and ``scatterers_mm`` may then hold just those M rows, (M, 2) in index
                order. Without it the moved ones are found by comparing with the rest set
                (every frame). Pass the same mask every frame: it keys a cache whose build
                costs about as much as rendering a frame.

        Returns:
            The uint8 (H, W) frame and its :class:`RenderTruth`.

        Raises:
            ValueError: NaN/inf or a wrong shape in the scatterers, the mask or the shaft.
        """
        mask = self._movable(movable)
        pos = self._positions(scatterers_mm, mask)
        self._check_shaft(shaft)
        splats, spans = [], None
        if pos is not None and len(self._amp_peak):
            st = self._select(self._moved(pos) if mask is None else mask)
            if len(st.idx):
                moving = pos if len(pos) == len(st.idx) else np.take(pos, st.idx, axis=0)
                if not np.isfinite(moving).all():
                    raise ValueError("scatterers_mm contains NaN or inf")
                splats.append(self.field.entries(moving, st.amp_peak, st.phase))
                spans = self.field.chunk_spans(splats[0], st.chunks)
        else:
            st = self._rest
        shadow = None
        if shaft is not None:
            shadow, needle, ns = self._needle(shaft)
            if needle is not None:
                splats.append(needle)
                spans = ns if spans is None else spans.union(ns)
        if spans is None:
            spans = self.field.empty_spans()
        return self._compose(st, splats, spans, shadow), self.truth(shaft)
