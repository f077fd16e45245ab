"""Checks of the B-mode renderer, for the tests and `needle-gym validate-ultrasound`.

Each function builds its own renderer from a config and measures one property against what the
physics predicts (speckle statistics, PSF widths, reverberation spacing) or against ground truth
(needle contrast, elevation fall-off, speckle tracking, determinism, speed).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from needle_gym.config import MEDIA, SimConfig, load_config
from needle_gym.geometry import ShaftGeometry, axis_direction
from needle_gym.imaging.needle_echo import up_normal
from needle_gym.imaging.renderer import UltrasoundRenderer, axial_fwhm_mm, lateral_fwhm_mm
from needle_gym.physics.needle import InsertionSim
from needle_gym.progress import with_progress

RAYLEIGH_SNR = math.sqrt(math.pi / (4.0 - math.pi))  # 1.91


def straight_shaft(
    cfg: SimConfig, length_mm: float = 20.0, offset_mm: float = 0.0, tilt_deg: float = 0.0
) -> ShaftGeometry:
    """A straight shaft from the entry along the insertion axis; offset/tilt in elevation."""
    g = cfg.geometry
    d = axis_direction(g.insertion_angle_deg)
    base = np.array([g.entry_mm[0], g.entry_mm[1], offset_mm])
    rise = length_mm * math.tan(math.radians(tilt_deg))
    tip = np.array([base[0] + length_mm * d[0], base[1] + length_mm * d[1], offset_mm + rise])
    return ShaftGeometry(base, tip, cfg.needle.diameter_mm)


def _fwhm(profile: np.ndarray, spacing_mm: float) -> float:
    """Full width at half maximum of a single-peaked profile (linear interpolation)."""
    p = np.asarray(profile, dtype=float)
    i = int(np.argmax(p))
    half = p[i] / 2.0
    left = i
    while left > 0 and p[left - 1] > half:
        left -= 1
    right = i
    while right < len(p) - 1 and p[right + 1] > half:
        right += 1
    if left == 0 or right == len(p) - 1:
        raise ValueError("profile does not fall to half maximum inside the window")
    xl = left - (p[left] - half) / (p[left] - p[left - 1])
    xr = right + (p[right] - half) / (p[right] - p[right + 1])
    return (xr - xl) * spacing_mm


def speckle_snr(cfg: SimConfig | None = None, seeds: tuple[int, ...] = (0, 1, 2)) -> float:
    """Mean/std of the envelope in a uniform, needle- and lesion-free region (theory 1.91)."""
    cfg = cfg or load_config()
    h, w = cfg.geometry.image_height_px, cfg.geometry.image_width_px
    rows = slice(int(0.55 * h), int(0.95 * h))  # deep and to the right: clear of the lesion
    cols = slice(int(0.6 * w), int(0.95 * w))
    vals = []
    for s in seeds:
        env = UltrasoundRenderer(cfg, np.random.default_rng(s)).envelope()[rows, cols]
        vals.append(float(env.mean() / env.std()))
    return float(np.mean(vals))


def psf_fwhm_rel_err(
    cfg: SimConfig | None = None, depths_mm: tuple[float, ...] | None = None
) -> tuple[float, float]:
    """Worst relative FWHM error (axial, lateral) of one point scatterer vs the probe model.

    Rendered at 0.01 mm pixels (the model is resolution independent; the 0.08 mm display grid
    under-samples a 0.14 mm pulse too coarsely to measure a width to a few per cent).
    """
    cfg = cfg or load_config()
    us = cfg.ultrasound
    depths = depths_mm or (us.focus_depth_mm, 0.4 * us.focus_depth_mm)
    px = 0.01
    fine = cfg.replace(geometry={"pixel_mm": px, "image_width_px": 256,
                                 "image_height_px": int(max(depths) / px) + 100})
    rend = UltrasoundRenderer(fine, np.random.default_rng(0))
    err_ax, err_lat = 0.0, 0.0
    for depth in depths:
        col, row = 128, int(round(depth / px))
        env = rend.envelope(np.array([[col * px, row * px]]), amplitudes=np.ones(1))
        ax = _fwhm(env[:, col], px)
        lat = _fwhm(env[row, :], px)
        err_ax = max(err_ax, abs(ax / axial_fwhm_mm(us) - 1.0))
        err_lat = max(err_lat, abs(lat / float(lateral_fwhm_mm(us, depth)) - 1.0))
    return err_ax, err_lat


def needle_masks(rend: UltrasoundRenderer, shaft: ShaftGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Pixels on the shaft's front-wall echo, and a background band 1.5-3 mm toward the probe."""
    h, w = rend.shape
    px = rend.px_mm
    yy, xx = np.mgrid[0:h, 0:w] * px
    u = shaft.in_plane_direction()
    n = up_normal(shaft)
    rel_x, rel_y = xx - shaft.base_mm[0], yy - shaft.base_mm[1]
    s = rel_x * u[0] + rel_y * u[1]
    t = rel_x * n[0] + rel_y * n[1]  # toward the probe
    length = float(np.linalg.norm(shaft.tip_mm[:2] - shaft.base_mm[:2]))
    along = (s >= 1.0) & (s <= length - 3.0)
    needle = along & (np.abs(t - shaft.diameter_mm / 2.0) <= px)
    background = along & (t >= 1.5) & (t <= 3.0)
    return needle, background


def cnr(frame: np.ndarray, target: np.ndarray, background: np.ndarray) -> float:
    """Contrast-to-noise ratio ``(mu_t - mu_b) / sqrt(var_t + var_b)``."""
    a, b = frame[target].astype(float), frame[background].astype(float)
    return float((a.mean() - b.mean()) / math.sqrt(a.var() + b.var() + 1e-12))


def needle_cnr(cfg: SimConfig, offsets_mm: tuple[float, ...] = (0.0,), seed: int = 0) -> list:
    """CNR of the 30 deg shaft at each rigid elevation offset (same speckle for all)."""
    rend = UltrasoundRenderer(cfg, np.random.default_rng(seed))
    masks = needle_masks(rend, straight_shaft(cfg))
    out = []
    for off in offsets_mm:
        frame, _ = rend.render(None, straight_shaft(cfg, offset_mm=off))
        out.append(cnr(frame, *masks))
    return out


def needle_cnr_by_medium() -> dict[str, float]:
    """In-plane needle CNR at the default 30 deg insertion, for each medium."""
    return {m: needle_cnr(load_config(medium=m))[0] for m in MEDIA}


def cnr_vs_offset(cfg: SimConfig | None = None, n: int = 13) -> list[list[float]]:
    """[offset mm, CNR] from 0 to 3 slice thicknesses."""
    cfg = cfg or load_config()
    offsets = np.linspace(0.0, 3.0 * cfg.ultrasound.slice_thickness_mm, n)
    vals = needle_cnr(cfg, tuple(float(o) for o in offsets))
    return [[round(float(o), 4), v] for o, v in zip(offsets, vals, strict=True)]


def reverb_spacing_mm(cfg: SimConfig | None = None) -> float:
    """Spacing of the comet-tail echoes: first autocorrelation peak of a column through them."""
    cfg = cfg or load_config(medium="water")
    rend = UltrasoundRenderer(cfg, np.random.default_rng(0))
    shaft = straight_shaft(cfg)
    frame, _ = rend.render(None, shaft)
    px, d = rend.px_mm, shaft.diameter_mm
    mid = shaft.point_at(0.5)[:2] + up_normal(shaft) * d / 2.0
    col, row = int(round(mid[0] / px)), int(round(mid[1] / px))
    n_echo = cfg.ultrasound.reverb_count_n + 1
    prof = frame[max(0, row - int(d / px)): row + int((n_echo + 0.5) * d / px), col].astype(float)
    prof -= prof.mean()
    ac = np.correlate(prof, prof, "full")[len(prof) - 1:]
    lo = max(1, int(0.5 * d / px))
    k = lo + int(np.argmax(ac[lo: int(1.5 * d / px) + 1]))
    a, b, c = ac[k - 1], ac[k], ac[k + 1]
    frac = 0.5 * (a - c) / (a - 2 * b + c) if (a - 2 * b + c) != 0 else 0.0
    return (k + frac) * px


def reverb_spacing_rel_err(cfg: SimConfig | None = None) -> float:
    """|measured reverberation spacing / needle diameter - 1| (water by default)."""
    cfg = cfg or load_config(medium="water")
    return abs(reverb_spacing_mm(cfg) / cfg.needle.diameter_mm - 1.0)


def _ncc(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a.astype(float) - a.mean(), b.astype(float) - b.mean()
    return float((a * b).sum() / math.sqrt((a * a).sum() * (b * b).sum()))


def speckle_shift_ncc(cfg: SimConfig | None = None, shift_mm: float = 1.0) -> float:
    """NCC between the envelope after a rigid tissue shift and the old one shifted alike.

    The worst of a lateral and an axial shift (the axial one also turns the phases 2ky).
    Compared on the envelope before log compression: 1 mm is 12.5 px, and interpolating the
    log image (dark speckle nulls, a ~2 px pulse) by half a pixel alone costs ~0.1 of NCC; at
    a whole-pixel shift the log frames agree to 0.99.
    """
    cfg = cfg or load_config()
    rend = UltrasoundRenderer(cfg, np.random.default_rng(0))
    old = rend.envelope()
    h, w = rend.shape
    m = int(math.ceil(shift_mm / rend.px_mm)) + 20
    worst = 1.0
    for dxy in ((shift_mm, 0.0), (0.0, shift_mm)):
        new = rend.envelope(rend.scatterers_rest_mm + np.array(dxy))
        shift = np.float32([[1, 0, dxy[0] / rend.px_mm], [0, 1, dxy[1] / rend.px_mm]])
        moved = cv2.warpAffine(old, shift, (w, h), flags=cv2.INTER_CUBIC)
        worst = min(worst, _ncc(new[m:h - m, m:w - m], moved[m:h - m, m:w - m]))
    return worst


def is_deterministic(cfg: SimConfig | None = None, seed: int = 7) -> bool:
    """Same seed and state: the same frame, bit for bit (two renderers, and twice from one)."""
    cfg = cfg or load_config()
    a = UltrasoundRenderer(cfg, np.random.default_rng(seed))
    b = UltrasoundRenderer(cfg, np.random.default_rng(seed))
    pos = a.scatterers_rest_mm + np.array([0.3, -0.2])
    shaft = straight_shaft(cfg, offset_mm=0.2, tilt_deg=1.0)
    fa, fb, fc = a.render(pos, shaft)[0], b.render(pos, shaft)[0], a.render(pos, shaft)[0]
    return bool(np.array_equal(fa, fb) and np.array_equal(fa, fc))


def ms_per_frame(cfg: SimConfig | None = None, n: int = 200, subset: bool = False) -> float:
    """Median wall time of a frame in the environment's loop (one OpenCV thread).

    The tissue of an :class:`InsertionSim` stepped at 5 mm/s carries the scatterers (only those
    inside the mesh move), and each frame times ``render(embedding.positions(u), sim.shaft())``,
    the positions included. ``subset`` passes only the inside scatterers with the ``movable``
    mask, as the env does (:mod:`needle_gym.envs.episode`).
    """
    cfg = cfg or load_config()
    cv2.setNumThreads(1)
    rend = UltrasoundRenderer(cfg, np.random.default_rng(0))
    sim = InsertionSim(cfg, np.random.default_rng(1))
    emb = sim.tissue.embed(rend.scatterers_rest_mm)
    inside = emb.inside
    w_in, rest_in = emb.W[inside], emb.rest_mm[inside]
    times = []
    for _ in range(n + 1):
        sim.step(5.0, "velocity")
        t0 = time.perf_counter()
        if subset:
            rend.render(rest_in + w_in @ sim.tissue.u_mm, sim.shaft(), movable=inside)
        else:
            rend.render(emb.positions(sim.tissue.u_mm), sim.shaft())
        times.append(time.perf_counter() - t0)
    return float(np.median(times[1:]) * 1e3)  # the first frame builds the moving set's cache


def ms_per_frame_all_moving(cfg: SimConfig | None = None, n: int = 100) -> float:
    """Median wall time of a frame in which every scatterer moved (a smooth bend), needle too."""
    cfg = cfg or load_config()
    cv2.setNumThreads(1)
    rend = UltrasoundRenderer(cfg, np.random.default_rng(0))
    rest = rend.scatterers_rest_mm
    pos = rest + 0.2 * np.sin(rest[:, ::-1] / 5.0)  # a smooth displacement field, like the mesh's
    shaft = straight_shaft(cfg)
    rend.render(pos, shaft)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        rend.render(pos, shaft)
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def run_checks(frames: int = 200, progress: bool = True) -> tuple[dict[str, Any], dict[str, float]]:
    """Every renderer check, and timing notes that are not part of the results.

    ``ms_per_frame`` is the environment's case (:func:`ms_per_frame` with ``subset=True``: the
    scatterers inside the mesh of a tissue stepped at 5 mm/s, with the ``movable`` mask); the
    notes time the frame when all positions are passed and the moved ones found, and when every
    scatterer moves.

    Args:
        frames: frames timed per speed measurement.
        progress: show a progress bar on stderr.

    Returns:
        ``(results, notes)``: ``speckle_snr``, ``psf_axial_fwhm_rel_err``,
        ``psf_lateral_fwhm_rel_err``, ``needle_cnr_by_medium``, ``cnr_vs_offset``,
        ``cnr_beyond_slice`` (the needle's contrast two slice thicknesses out of plane),
        ``reverb_spacing_rel_err``, ``speckle_shift_ncc``, ``deterministic``, ``ms_per_frame``
        and ``ms_per_frame_by_medium``; and the notes, by description.
    """
    slice_mm = load_config().ultrasound.slice_thickness_mm
    checks: list[tuple[str, Callable[[], Any]]] = [
        ("speckle_snr", speckle_snr),
        ("psf_fwhm_rel_err", psf_fwhm_rel_err),
        ("needle_cnr_by_medium", needle_cnr_by_medium),
        ("cnr_vs_offset", cnr_vs_offset),
        ("cnr_beyond_slice", lambda: needle_cnr(load_config(), (2.0 * slice_mm,))[0]),
        ("reverb_spacing_rel_err", reverb_spacing_rel_err),
        ("speckle_shift_ncc", speckle_shift_ncc),
        ("deterministic", is_deterministic),
        ("ms_per_frame", lambda: ms_per_frame(n=frames, subset=True)),
        ("ms_per_frame_by_medium", lambda: {
            m: ms_per_frame(load_config(medium=m), n=frames, subset=True) for m in MEDIA}),
        ("ms_per_frame, all positions passed, moved ones found", lambda: ms_per_frame(n=frames)),
        ("ms_per_frame, every scatterer moving", lambda: ms_per_frame_all_moving(n=frames)),
    ]
    values = {}
    for key, check in with_progress(checks, desc="validate", disable=not progress):
        values[key] = check()
    out: dict[str, Any] = {}
    for key, value in values.items():
        if key == "psf_fwhm_rel_err":
            out["psf_axial_fwhm_rel_err"], out["psf_lateral_fwhm_rel_err"] = value
        elif not key.startswith("ms_per_frame,"):
            out[key] = value
    notes = {k: v for k, v in values.items() if k.startswith("ms_per_frame,")}
    return out, notes


# The columns of the gallery: a label and the shaft's elevation (straight_shaft's arguments).
GALLERY_CASES = (
    ("in plane", {"offset_mm": 0.0, "tilt_deg": 0.0}),
    ("partly out of plane (tilt 8 deg)", {"offset_mm": 0.0, "tilt_deg": 8.0}),
    ("misaligned (offset -3 mm, tilt 15 deg)", {"offset_mm": -3.0, "tilt_deg": 15.0}),
)


def gallery(scale: float = 0.5, seed: int = 0) -> np.ndarray:
    """The five media (rows) x :data:`GALLERY_CASES` (columns), labelled, as one BGR image.

    Each tile is a frame of :func:`straight_shaft` with the visible tip marked, resized by
    ``scale``; each medium's renderer is seeded with ``seed``.
    """
    rows = []
    for m in MEDIA:
        cfg = load_config(medium=m)
        rend = UltrasoundRenderer(cfg, np.random.default_rng(seed))
        tiles = []
        for label, kw in GALLERY_CASES:
            frame, truth = rend.render(None, straight_shaft(cfg, **kw))
            tile = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
            if truth.visible_tip_px is not None:
                c, r = (int(round(v)) for v in truth.visible_tip_px)
                cv2.drawMarker(tile, (c, r), (0, 200, 255), cv2.MARKER_CROSS, 14, 1)
            cv2.putText(tile, f"{m}: {label}", (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                        (0, 255, 0), 1)
            tiles.append(cv2.resize(tile, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA))
        rows.append(np.hstack(tiles))
    return np.vstack(rows)
