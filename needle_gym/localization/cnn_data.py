"""Training frames for the CNN localizer, rendered with their truth (configs/localizer/cnn.yaml).

One frame from one seed (:func:`make_sample`): a medium and renderer settings drawn from the
config's ranges, a needle in plane, leaving the plane (its visible end is the tip), wholly off
the plane, or none; entering at the top from the left or the right and going down, or deep at
the side and going up, at shallow to steep angles, from a millimetre or two inside the tissue
to most of the frame; the target (a lesion, in a fluid a bead) on the needle's line ahead of
its tip or anywhere, where the config asks (``data.targets``); bright interfaces and
echogenicity steps drawn over the tissue, some at the needle's angle; sometimes compounded,
cut to part of the field of view, and put through a random scanner display chain
(:func:`~needle_gym.imaging.scanner_look.random_look`: pixel size, mirroring, flips, fans,
margins, text, rulers, gain, TGC, noise, speckle reduction, shadow).
The labels are the renderer's truth mapped through every one of those steps, then through the
input's letterbox (:func:`needle_gym.localization.cnn.prepare`, as at inference).

Seeds come from the ``train`` split (training) and the ``tune`` split (validation); the
``test`` split is refused (:func:`sample_seeds`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import cv2
import numpy as np

from needle_gym.config import load_config
from needle_gym.geometry import ShaftGeometry, axis_direction
from needle_gym.imaging import UltrasoundRenderer
from needle_gym.imaging.scanner_look import apply_look, random_look
from needle_gym.localization.cnn import crop_along, frame_to_crop, grey_frame, prepare
from needle_gym.seeds import check_split, split_seed

DATA_SPLITS = ("train", "tune")  # training, validation; never the test split
TIP_LABELS = ("visible_end", "in_plane")
COMPOUND_LOOKS = 3
FAN_TIP_MARGIN_MM = 2.0  # a fan must show the tip this far inside it, else the frame has none
INT_KEYS = ("reverb_count_n",)
MIN_SCALED = 5.0  # medium_scales act on preset values at least this large (tissue, not fluid)


@dataclass(frozen=True)
class Sample:
    """One training frame as the network sees it, with its labels (input px, NaN when none).

    Attributes:
        image: the letterboxed uint8 input (H, W).
        present: a needle is visible (its tip inside the scan area).
        tip: the visible tip (col, row).
        segment: the visible shaft's two ends (2, 2), the tip's end last.
        angle_deg: the insertion direction in the input (degrees from +x toward +y).
        mm_per_px: millimetres per input px (for errors in mm).
        kind: ``in_plane``, ``misaligned`` (the tip leaves the plane), ``entering`` (the
            shaft enters the plane on its way to the tip: only its end near the tip shows),
            ``out_of_plane`` or ``none``.
        seed: the seed it was made from.
        crop: the refiner's input (:func:`~needle_gym.localization.cnn.crop_along` about the
            tip, jittered), None without a needle or without a refiner config.
        crop_tip: the tip in ``crop`` px (NaN without a crop).
    """

    image: np.ndarray
    present: bool
    tip: np.ndarray
    segment: np.ndarray
    angle_deg: float
    mm_per_px: float
    kind: str
    seed: int
    crop: np.ndarray | None = None
    crop_tip: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))


def sample_seeds(split: str, block: int, n: int) -> list[int]:
    """The seeds of frames ``0..n-1`` of ``block`` of ``split`` (train or tune).

    Raises:
        ValueError: the test split (kept for the reported evaluation), or a bad block.
    """
    check_split(split, DATA_SPLITS, "the CNN localizer's training data")
    return [split_seed(split, block, i) for i in range(n)]


def _uniform(rng: np.random.Generator, lo_hi: Sequence[float]) -> float:
    lo, hi = (float(v) for v in lo_hi)
    return float(rng.uniform(lo, hi))


def _kind(rng: np.random.Generator, fractions: Mapping[str, float]) -> str:
    u, acc = rng.random(), 0.0
    # new kinds go last: a config without them draws the kinds it did
    for kind in ("none", "misaligned", "out_of_plane", "entering"):
        acc += float(fractions.get(kind, 0.0))
        if u < acc:
            return kind
    return "in_plane"


def scene_config(data: Mapping[str, Any], rng: np.random.Generator) -> Any:
    """The medium and renderer settings of one frame, drawn from the config's ranges."""
    medium = str(rng.choice(list(data["media"])))
    preset = load_config(medium=medium).ultrasound
    us: dict[str, Any] = {}
    for key, rng_range in data["ultrasound"].items():
        v = _uniform(rng, rng_range)
        us[key] = int(round(v)) if key in INT_KEYS else v
    bounds = {f.name: (f.metadata.get("lo"), f.metadata.get("hi")) for f in fields(preset)}
    for key, rng_range in data.get("medium_offsets", {}).items():
        lo, hi = bounds[key]  # a black fluid's level may sit at its field's bound
        us[key] = float(np.clip(float(getattr(preset, key)) + _uniform(rng, rng_range), lo, hi))
    for key, rng_range in data.get("medium_scales", {}).items():
        scale = _uniform(rng, rng_range)
        if float(getattr(preset, key)) >= MIN_SCALED:  # a fluid's few particles stay as they are
            us[key] = float(getattr(preset, key)) * scale
    pixel_mm = _uniform(rng, data["pixel_mm"])
    # a sparse medium's scatterer cells (mm wide) fit the renderer's grid margins only at its
    # own pixel size: there the field of view varies by the zoom and the display chain alone
    sparse = preset.scatterer_density_per_mm2 < MIN_SCALED
    geometry = {} if sparse else {"pixel_mm": pixel_mm}
    return load_config(medium=medium, ultrasound=us, geometry=geometry)


def place_shaft(data: Mapping[str, Any], kind: str, size_mm: tuple[float, float],
                diameter_mm: float, rng: np.random.Generator,
                long_rng: np.random.Generator | None = None,
                ) -> tuple[ShaftGeometry, float]:  # fmt: skip
    """A needle's shaft in the rendered frame and its direction (degrees).

    With ``data.long_shafts`` (``fraction``, ``insert_mm``) that fraction of the shafts, drawn
    from ``long_rng``, has its length inside the frame drawn uniformly from that range instead
    (still cut at the frame): a shaft across much of the field, as an in-plane insertion shows
    it, which the log-uniform lengths seldom give."""
    width, height = size_mm
    right, up = bool(rng.integers(2)), bool(rng.random() < float(data["up_fraction"]))
    a = _uniform(rng, data["angle_deg"]) * (-1.0 if up else 1.0)
    angle = float((180.0 - a if right else a) % 360.0)
    d = axis_direction(angle)
    ex = _uniform(rng, data["entry_x_mm"])
    ey = rng.uniform(0.55, 0.9) * height if up else _uniform(rng, data["entry_y_mm"])
    entry = np.array([ex if d[0] > 0 else width - ex, ey])
    m = float(data["tip_margin_mm"])
    limits = [((width - m if d[0] > 0 else m) - entry[0]) / d[0],
              ((m if up else height - m) - entry[1]) / d[1]]
    lo, hi = (float(v) for v in data["insert_mm"])
    inside = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    long = data.get("long_shafts")
    if long is not None and long_rng is not None and long_rng.random() < float(long["fraction"]):
        inside = _uniform(long_rng, long["insert_mm"])
    outside = max(0.0, -ex / abs(d[0]))  # the length before the shaft enters the frame
    length = max(0.5, min(inside + outside, *limits))
    tip = entry + length * d
    z0 = z1 = 0.0
    if kind == "misaligned":
        z1 = _uniform(rng, data["misaligned_tip_z_mm"]) * float(rng.choice([-1.0, 1.0]))
    elif kind == "out_of_plane":
        z0 = z1 = _uniform(rng, data["out_of_plane_z_mm"]) * float(rng.choice([-1.0, 1.0]))
    elif kind == "entering":  # tilted in elevation the other way: in the beam only near the tip
        z0 = _uniform(rng, data["entering_base_z_mm"]) * float(rng.choice([-1.0, 1.0]))
    return ShaftGeometry(np.r_[entry, z0], np.r_[tip, z1], diameter_mm), angle


def place_target(spec: Mapping[str, Any], cfg: Any, shaft: ShaftGeometry | None,
                 size_mm: tuple[float, float], rng: np.random.Generator) -> Any:  # fmt: skip
    """``cfg`` with its target (a lesion in tissue, a bead in a fluid) drawn from ``spec``: on
    the needle's line ahead of its tip (as the env's target lies, a bright or dark disk the tip
    runs into) in ``ahead_fraction`` of the frames with a needle, elsewhere anywhere."""
    width, height = size_mm
    radius = _uniform(rng, spec["radius_mm"])
    if shaft is not None and rng.random() < float(spec["ahead_fraction"]):
        d = shaft.tip_mm[:2] - shaft.base_mm[:2]
        d = d / max(float(np.hypot(*d)), 1e-9)
        # from the tip to the disk's near edge; negative: the tip inside it, at most at its
        # centre (where the env's task ends)
        ahead = max(_uniform(rng, spec["gap_mm"]) + radius, 0.0)
        across = _uniform(rng, spec["across_mm"])
        centre = shaft.tip_mm[:2] + ahead * d + across * np.array([-d[1], d[0]])
    else:
        centre = np.array([rng.uniform(0.0, width), rng.uniform(0.0, height)])
    us = cfg.ultrasound
    if us.bead_density_per_mm2 > 0.0:  # a fluid: the env marks its target with a bead
        look = {"bead_echogenicity_db": _uniform(rng, spec["bead_echogenicity_db"])}
    else:
        look = {"lesion_echogenicity_db": _uniform(rng, spec["lesion_echogenicity_db"])}
    return replace(cfg, geometry=replace(cfg.geometry, target_mm=(float(centre[0]),
                                                                  float(centre[1]))),
                   ultrasound=replace(us, lesion_radius_mm=radius, **look))  # fmt: skip


def _stroke(shape: tuple[int, int], p0: np.ndarray, d: np.ndarray, length_px: float,
            thick_px: float, curve: float) -> np.ndarray:  # fmt: skip
    """A soft bright line (0..1): a gentle arc from ``p0`` along ``d``, Gaussian across."""
    n = max(2, int(length_px))
    t = np.linspace(0.0, length_px, n)
    normal = np.array([-d[1], d[0]])
    pts = p0 + t[:, None] * d + (curve * t**2)[:, None] * normal
    canvas = np.zeros(shape, np.float32)
    cv2.polylines(canvas, [np.round(pts * 4).astype(np.int32)], False, 1.0, 1, cv2.LINE_AA, 2)
    sigma = max(0.5, 0.5 * thick_px)
    blurred = cv2.GaussianBlur(canvas, (0, 0), sigma)
    return blurred / max(float(blurred.max()), 1e-6)


def add_distractors(frames: list[np.ndarray], cfg: Any, spec: Mapping[str, Any],
                    needle_deg: float | None, rng: np.random.Generator) -> None:  # fmt: skip
    """Bright interfaces (soft lines, gently curved) and echogenicity steps in place on the
    rendered frames (the same in each look of a compounded frame), in dB over the speckle so
    that its texture stays."""
    if rng.random() >= float(spec["fraction"]):
        return
    px = cfg.geometry.pixel_mm
    grey_per_db = 255.0 / cfg.ultrasound.dynamic_range_db
    h, w = frames[0].shape
    lo, hi = (int(v) for v in spec["count"])
    add_db = np.zeros((h, w), np.float32)
    for _ in range(int(rng.integers(lo, hi + 1))):
        if needle_deg is not None and rng.random() < float(spec["near_needle_fraction"]):
            ang = needle_deg + rng.uniform(-8.0, 8.0)
        else:  # layers lie mostly across the beam
            ang = rng.uniform(-25.0, 25.0) if rng.random() < 0.7 else rng.uniform(0.0, 180.0)
        d = axis_direction(float(ang))
        centre = np.array([rng.uniform(0.1, 0.9) * w, rng.uniform(0.1, 0.95) * h])
        if rng.random() < float(spec["boundary_fraction"]):  # a step: one side brighter
            yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
            side = (xx - centre[0]) * -d[1] + (yy - centre[1]) * d[0]
            add_db += _uniform(rng, spec["boundary_db"]) / (1.0 + np.exp(-side / 3.0))
            continue
        length = _uniform(rng, spec["length_mm"]) / px
        start = centre - 0.5 * length * d
        curve = _uniform(rng, spec["curvature_per_mm"]) * px
        line = _stroke((h, w), start, d, length, _uniform(rng, spec["thickness_mm"]) / px, curve)
        add_db += _uniform(rng, spec["level_db"]) * line
    for f in frames:
        f[:] = np.clip(f.astype(np.float32) + add_db * grey_per_db, 0, 255).astype(np.uint8)


def _zoom(data: Mapping[str, Any], shape: tuple[int, int], tip_px: np.ndarray | None,
          margin_px: float, rng: np.random.Generator
          ) -> tuple[int, int, int, int] | None:  # fmt: skip
    """A sub-window (x, y, w, h) of the rendered frame that keeps the tip ``margin_px`` inside."""
    if rng.random() >= float(data["zoom_fraction"]):
        return None
    h, w = shape
    cw, ch = (int(_uniform(rng, data["zoom_size"]) * s) for s in (w, h))
    lo_x, hi_x, lo_y, hi_y = 0, w - cw, 0, h - ch
    if tip_px is not None:
        tx, ty = float(tip_px[0]), float(tip_px[1])
        lo_x, hi_x = max(lo_x, int(tx + margin_px) - cw + 1), min(hi_x, int(tx - margin_px))
        lo_y, hi_y = max(lo_y, int(ty + margin_px) - ch + 1), min(hi_y, int(ty - margin_px))
    if lo_x > hi_x or lo_y > hi_y:
        return None
    return int(rng.integers(lo_x, hi_x + 1)), int(rng.integers(lo_y, hi_y + 1)), cw, ch


def tip_label(data: Mapping[str, Any]) -> str:
    """``data.tip_label``: what a frame's tip label is when the shaft leaves the plane before
    its tip. ``visible_end`` (the default): the deepest point of the visible shaft, where it
    leaves the plane; ``in_plane``: nothing (the frame has no tip to find), so that a network
    reports only a tip that lies in the plane, not the plane crossing that a controller would
    take for the tip and push past.

    Raises:
        ValueError: another value.
    """
    value = str(data.get("tip_label", "visible_end"))
    if value not in TIP_LABELS:
        raise ValueError(f"data.tip_label {value!r}: expected one of {', '.join(TIP_LABELS)}")
    return value


def render_sample(seed: int, data: Mapping[str, Any]) -> dict[str, Any]:
    """The frame of ``seed`` before the letterbox: ``image``, ``pixel_mm``, the visible tip and
    segment in its px (None when no needle shows), ``angle_deg`` (in it) and ``kind``."""
    ss = np.random.SeedSequence(seed)
    # streams added later come last, so that a config without them draws the frames it did
    scene_ss, render_ss, look_ss, target_ss, shaft_ss = ss.spawn(5)
    scene_rng, look_rng = np.random.default_rng(scene_ss), np.random.default_rng(look_ss)
    cfg = scene_config(data, scene_rng)
    g = cfg.geometry
    size_mm = (g.image_width_px * g.pixel_mm, g.image_height_px * g.pixel_mm)
    kind = _kind(scene_rng, data["kinds"])
    shaft, angle = None, None
    if kind != "none":
        shaft, angle = place_shaft(data, kind, size_mm, cfg.needle.diameter_mm, scene_rng,
                                   np.random.default_rng(shaft_ss))
    if "targets" in data:  # a stream of its own: the rest of the scene is drawn as without
        cfg = place_target(data["targets"], cfg, shaft, size_mm, np.random.default_rng(target_ss))
    n = COMPOUND_LOOKS if scene_rng.random() < float(data["compound_fraction"]) else 1
    frames, truth = [], None
    for s in render_ss.spawn(n):
        img, truth = UltrasoundRenderer(cfg, np.random.default_rng(s)).render(shaft=shaft)
        frames.append(img)
    add_distractors(frames, cfg, data["distractors"], angle, scene_rng)
    tip = truth.visible_tip_px if truth is not None and truth.needle_visible else None
    if tip_label(data) == "in_plane" and tip is not None and not truth.tip_visible:
        tip = None  # the shaft leaves the plane before its tip: the end it shows is no tip
    seg = None if tip is None else truth.visible_segment_mm / g.pixel_mm
    crop = _zoom(data, frames[0].shape, tip, 2.0 / g.pixel_mm, scene_rng)
    if crop is not None:
        x, y, cw, ch = crop
        frames = [f[y:y + ch, x:x + cw].copy() for f in frames]
        tip = None if tip is None else tip - (x, y)
        seg = None if seg is None else seg - (x, y)
    image, pixel_mm = frames[0], g.pixel_mm
    if look_rng.random() < float(data["look_fraction"]):
        band = None
        if seg is not None:
            xs = sorted(seg[:, 0] * g.pixel_mm)
            band = (xs[0] + 0.3 * (xs[1] - xs[0]), xs[0] + 0.6 * (xs[1] - xs[0]))
        look = random_look(look_rng, tuple(data["look_pixel_mm"]), shadow_x_mm=band)
        dr = cfg.ultrasound.dynamic_range_db
        out = apply_look(frames, look, g.pixel_mm, dr, look_rng)
        if out.fan is not None and tip is not None and not out.in_data(
                out.to_output(tip), FAN_TIP_MARGIN_MM / out.pixel_mm):
            out = apply_look(frames, replace(look, fan_deg=0.0), g.pixel_mm, dr, look_rng)
        image, pixel_mm = out.image, out.pixel_mm
        tip, seg = out.to_output(tip), out.to_output(seg)
        angle = None if angle is None else out.angle(angle)
    return {"image": image, "pixel_mm": pixel_mm, "tip": tip, "segment": seg,
            "angle_deg": angle, "kind": kind}


def refiner_crop(r: Mapping[str, Any], refiner: Mapping[str, Any], seed: int
                 ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The refiner's crop of a rendered frame ``r`` (:func:`render_sample`) about its tip,
    moved and turned by the jitter of ``refiner`` (``jitter_mm``, ``jitter_deg``: standard
    deviations, cut at 2.5 of them), and the tip in the crop's px."""
    rng = np.random.default_rng([int(seed), 2])  # apart from the frame's own streams
    mm, deg = float(refiner["jitter_mm"]), float(refiner["jitter_deg"])
    shift = np.clip(rng.normal(0.0, mm, 2), -2.5 * mm, 2.5 * mm) / r["pixel_mm"]
    turn = float(np.clip(rng.normal(0.0, deg), -2.5 * deg, 2.5 * deg))
    grey = grey_frame(r["image"])
    crop, affine = crop_along(grey, r["tip"] + shift, r["angle_deg"] + turn, r["pixel_mm"],
                              int(refiner["crop_px"]), float(refiner["mm_per_px"]))  # fmt: skip
    return crop, frame_to_crop(affine, r["tip"])


def make_sample(seed: int, data: Mapping[str, Any], size: tuple[int, int],
                refiner: Mapping[str, Any] | None = None, resize: str = "area") -> Sample:
    """The training frame of ``seed`` (deterministic in it and the config), letterboxed into
    ``size`` (W, H) and shrunk by ``resize`` as :func:`needle_gym.localization.cnn.prepare`
    does at inference; a tip
    that the scan area leaves out makes a needle-free frame. With ``refiner`` (the config's
    section) a needle's frame carries the refiner's crop too (:func:`refiner_crop`)."""
    r = render_sample(seed, data)
    img, box, area = prepare(r["image"], r["pixel_mm"], size, resize)
    nan2 = np.full(2, np.nan)
    present = r["tip"] is not None and area.contains(r["tip"])
    tip = box.to_input(r["tip"]) if present else nan2
    seg = np.full((2, 2), np.nan)
    if present:
        ends = box.to_input(r["segment"])
        far = np.argmax(np.linalg.norm(ends - tip, axis=1))  # the entry end first
        seg = np.stack([ends[far], ends[1 - far]])
    angle = float(r["angle_deg"]) if present else float("nan")
    crop, crop_tip = refiner_crop(r, refiner, seed) if present and refiner else (None, nan2)
    return Sample(img, bool(present), tip, seg, angle, r["pixel_mm"] / box.scale, r["kind"],
                  int(seed), crop, crop_tip)  # fmt: skip


def make_samples(seeds: Sequence[int], data: Mapping[str, Any], size: tuple[int, int],
                 refiner: Mapping[str, Any] | None = None,
                 resize: str = "area") -> list[Sample]:  # fmt: skip
    """:func:`make_sample` for each seed, in order (what a worker process runs on a chunk)."""
    return [make_sample(s, data, size, refiner, resize) for s in seeds]
