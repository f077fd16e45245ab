"""The localizer on rendered frames made to look like scanners' output, with their truth.

Each case renders a needle (or none) in one of the five media, entering from the left or the
right, going down (from the top corner, as :mod:`.localizer_accuracy` places it) or up (from the
side edge, deep), and puts the frame through a random display chain
(:func:`needle_gym.imaging.scanner_look.random_look`): pixel sizes 0.05-0.15 mm/px, mirroring,
margins with interface text, a depth ruler, bright sector edges, gain, TGC and dynamic range,
a noise floor, flipping up/down (the probe at the bottom), a curved probe's sector fan (only
where it shows the tip and 10 mm of shaft), speckle reduction, spatial compounding (the mean of
three renders of the scene with independent speckle) and an acoustic shadow across the shaft
(its echo fades and returns). The truth (visible tip, insertion angle) goes through the same map
as the pixels. The fast localizer runs with the insertion angle and the probe's side (top, or
bottom when flipped) as seen in the output frame, what a user knows of the display, and without
either.

    from needle_gym.paper.scanner_look_accuracy import evaluate_scanner_look
    out = evaluate_scanner_look(300, seed=0)   # by_medium, no_angle_by_medium, ms_per_frame
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import cv2
import numpy as np

from needle_gym.config import MEDIA, load_config
from needle_gym.geometry import ShaftGeometry, axis_direction
from needle_gym.imaging import UltrasoundRenderer
from needle_gym.imaging.scanner_look import LookedFrame, apply_look, random_look
from needle_gym.localization import Localizer
from needle_gym.localization.plugins import LocalizerPrior, make_localizer
from needle_gym.paper.localizer_accuracy import (
    TIMING_FRAMES,
    TIMING_STATISTIC,
    case_row,
    frame_record,
    stats,
    time_per_frame,
)
from needle_gym.progress import with_progress

UP_FRACTION = 0.3  # of the needles go up (enter deep at the side edge)
COMPOUND_FRACTION = 0.3  # of the frames are spatially compounded
COMPOUND_LOOKS = 3
UP_TIP_MARGIN_MM = 5.0  # tips of needles going up stay this far inside the frame
DOWN_ENTRY_MM = (4.0, 3.0)  # as evaluation.localizer places needles going down
DOWN_TIP_MARGIN_MM = 2.0
FAN_TIP_MARGIN_MM = 2.0  # a fan must show the tip this far inside it
FAN_MIN_SHAFT_MM = 10.0  # and this much of the shaft, else the case has no fan


def make_look_case(i: int, seed: int) -> dict[str, Any]:
    """The i-th scanner-look case (deterministic in ``(i, seed)``).

    Every fifth case is needle-free; the medium changes every five cases.

    Returns:
        ``i``, ``medium``, ``kind`` (``in_plane`` or ``none``), ``angle_deg`` (in the rendered
        frame), ``up``, ``insert_mm``, ``tip_z_mm`` (0), ``compound_n``, ``render_seed`` and
        ``look_seed``.
    """
    rng = np.random.default_rng([seed, 16, i])
    right, up = bool(rng.integers(2)), bool(rng.random() < UP_FRACTION)
    a = float(rng.uniform(15.0, 40.0)) * (-1.0 if up else 1.0)
    return {
        "i": i, "medium": MEDIA[(i // 5) % len(MEDIA)],
        "kind": "none" if i % 5 == 4 else "in_plane",
        "angle_deg": float((180.0 - a if right else a) % 360.0), "up": up,
        "insert_mm": float(rng.uniform(12.0, 35.0)), "tip_z_mm": 0.0,
        "compound_n": COMPOUND_LOOKS if rng.random() < COMPOUND_FRACTION else 1,
        "render_seed": int(rng.integers(2**31)), "look_seed": int(rng.integers(2**31)),
    }


def _shaft(case: Mapping[str, Any], width_mm: float, height_mm: float,
           diameter_mm: float, rng: np.random.Generator) -> ShaftGeometry:
    d = axis_direction(case["angle_deg"])
    left = d[0] > 0
    if case["up"]:
        entry = np.array([0.3 if left else width_mm - 0.3, rng.uniform(0.6, 0.85) * height_mm])
        margin = UP_TIP_MARGIN_MM
        limits = [((width_mm - margin if left else margin) - entry[0]) / d[0],
                  (margin - entry[1]) / d[1]]
    else:
        inset_x, inset_y = DOWN_ENTRY_MM
        entry = np.array([inset_x if left else width_mm - inset_x, inset_y])
        margin = DOWN_TIP_MARGIN_MM
        limits = [((width_mm - margin if left else margin) - entry[0]) / d[0],
                  (height_mm - margin - entry[1]) / d[1]]
    tip = entry + min(case["insert_mm"], *limits) * d
    return ShaftGeometry(np.r_[entry, 0.0], np.r_[tip, 0.0], diameter_mm)


def render_look_case(case: Mapping[str, Any]) -> tuple[LookedFrame, np.ndarray | None]:
    """A case's output frame and its visible tip in output px (None when needle-free)."""
    cfg = load_config(medium=case["medium"])
    g = cfg.geometry
    width_mm, height_mm = g.image_width_px * g.pixel_mm, g.image_height_px * g.pixel_mm
    rng = np.random.default_rng(case["look_seed"])
    shaft = None
    if case["kind"] != "none":
        shaft = _shaft(case, width_mm, height_mm, cfg.needle.diameter_mm, rng)
    xs = None if shaft is None else sorted((shaft.base_mm[0], shaft.tip_mm[0]))
    band = None if xs is None else (xs[0] + 0.3 * (xs[1] - xs[0]), xs[0] + 0.6 * (xs[1] - xs[0]))
    look = random_look(rng, shadow_x_mm=band)
    seeds = np.random.SeedSequence(case["render_seed"]).spawn(case["compound_n"])
    frames, truth = [], None
    for s in seeds:
        img, truth = UltrasoundRenderer(cfg, np.random.default_rng(s)).render(shaft=shaft)
        frames.append(img)
    out = apply_look(frames, look, g.pixel_mm, cfg.ultrasound.dynamic_range_db, rng)
    tip = None if shaft is None or truth.visible_tip_px is None else out.to_output(
        truth.visible_tip_px)
    if out.fan is not None and tip is not None and not _fan_shows(out, shaft, tip, g.pixel_mm):
        out = apply_look(frames, replace(look, fan_deg=0.0), g.pixel_mm,
                         cfg.ultrasound.dynamic_range_db, rng)
    return out, tip


def _fan_shows(out: LookedFrame, shaft: ShaftGeometry, tip: np.ndarray, render_mm: float) -> bool:
    """Whether a fan shows the needle's tip (:data:`FAN_TIP_MARGIN_MM` inside it) and at least
    :data:`FAN_MIN_SHAFT_MM` of its shaft; otherwise the case is drawn without the fan."""
    if not out.in_data(tip, FAN_TIP_MARGIN_MM / out.pixel_mm):
        return False
    t = np.linspace(0.0, 1.0, 64)[:, None]
    pts = out.to_output((shaft.base_mm[:2] + t * (shaft.tip_mm[:2] - shaft.base_mm[:2]))
                        / render_mm)
    seen = np.mean([out.in_data(p) for p in pts])
    length = float(np.hypot(*(shaft.tip_mm[:2] - shaft.base_mm[:2])))
    return bool(seen * length >= FAN_MIN_SHAFT_MM)


def evaluate_scanner_look(n: int, seed: int, records: list[dict[str, Any]] | None = None,
                          progress: bool = True,
                          localizers: Sequence[str] = ()) -> dict[str, Any]:  # fmt: skip
    """The fast localizer (and ``localizers``) on ``n`` scanner-look frames, with and without
    the insertion angle.

    Args:
        n: number of frames (at least 1).
        seed: root seed of the cases.
        records: if given, every frame's record is appended (``mode`` ``fast`` with the angle,
            ``fast_no_angle`` without; ``<name>`` and ``<name>_no_angle`` for the others).
        progress: show a progress bar on stderr.
        localizers: other localizers by name (``cnn``, ``hough``, ``module:Class``; ``fast``
            is always run), through the plug-in protocol: the output frame's pixel size, the
            insertion angle as the planned angle (or none).

    Returns:
        ``by_medium`` and ``no_angle_by_medium`` (:func:`needle_gym.paper.localizer_accuracy.stats`
        per medium), ``ms_per_frame_fast`` (with the angle;
        :func:`needle_gym.paper.localizer_accuracy.time_per_frame` on the first frames,
        ``timing`` says how), ``n_frames`` and ``seed``; with
        ``localizers``, ``by_localizer.<name>``: ``by_medium``, ``no_angle_by_medium`` and
        ``ms_per_frame`` of each.
    """
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    cv2.setNumThreads(1)
    others = {name: make_localizer(name) for name in localizers if name != "fast"}
    rows: dict[str, list[dict[str, Any]]] = {"fast": [], "fast_no_angle": []}
    for name in others:
        rows[name], rows[f"{name}_no_angle"] = [], []
    timed: list[tuple[LookedFrame, Localizer, float]] = []
    for i in with_progress(range(n), desc="scanner look", disable=not progress):
        case = make_look_case(i, seed)
        out, tip = render_look_case(case)
        seen = {**case, "angle_deg": out.angle(case["angle_deg"])}
        side = "bottom" if out.flip else "top"  # the display, as the user who gives the angle
        loc = Localizer(mode="fast", pixel_mm=out.pixel_mm, probe_side=side)
        rows["fast"].append(case_row(seen, loc.localize(out.image, seen["angle_deg"]), tip,
                                     out.pixel_mm))  # fmt: skip
        free = Localizer(mode="fast", pixel_mm=out.pixel_mm).localize(out.image)
        rows["fast_no_angle"].append(case_row(seen, free, tip, out.pixel_mm))
        for name, plugin in others.items():
            res = plugin.localize(out.image, out.pixel_mm,
                                  LocalizerPrior(planned_angle_deg=seen["angle_deg"]))
            rows[name].append(case_row(seen, res, tip, out.pixel_mm))
            res = plugin.localize(out.image, out.pixel_mm, LocalizerPrior())
            rows[f"{name}_no_angle"].append(case_row(seen, res, tip, out.pixel_mm))
        if len(timed) < TIMING_FRAMES:
            timed.append((out, loc, seen["angle_deg"]))
    calls = {"fast": lambda f: f[1].localize(f[0].image, f[2])}
    for name, plugin in others.items():
        calls[name] = lambda f, plugin=plugin: plugin.localize(
            f[0].image, f[0].pixel_mm, LocalizerPrior(planned_angle_deg=f[2]))
    ms = time_per_frame(calls, timed)
    if records is not None:
        records.extend(frame_record(mode, r) for mode in rows for r in rows[mode])
    by = {key: {m: stats(r for r in rows[mode] if r["medium"] == m) for m in MEDIA}
          for key, mode in (("by_medium", "fast"), ("no_angle_by_medium", "fast_no_angle"))}
    out = {"n_frames": n, "seed": seed, **by, "ms_per_frame_fast": ms["fast"],
           "timing": TIMING_STATISTIC}
    if others:
        out["by_localizer"] = {name: {
            "by_medium": {m: stats(r for r in rows[name] if r["medium"] == m) for m in MEDIA},
            "no_angle_by_medium": {m: stats(r for r in rows[f"{name}_no_angle"]
                                            if r["medium"] == m) for m in MEDIA},
            "ms_per_frame": ms[name],
        } for name in others}  # fmt: skip
    return out
