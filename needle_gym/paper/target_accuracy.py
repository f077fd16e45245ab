"""The target detector on seeded rendered frames, per medium: detection, centre error, misses.

Cases reuse the localizer evaluation's (:func:`needle_gym.paper.localizer_accuracy.make_case`: the
medium cycling every five cases, the insertion angle from the left or the right, the needle in
plane, misaligned or absent, the render seed); on top, from the env's ranges
(:class:`needle_gym.config.EnvConfig`): the target's depth along the axis and lateral offset,
the lesion radius, and the needle inserted to 0.3-1.2 of the target depth, so that its shadow
sometimes covers the lesion. The tissue media are deformed by a smooth push along the axis
around the tip (up to 1.5 mm, the target moving with it). One case in ten puts the target out of
the image: a detection there is a false one. The detector gets the true radius, and either no
prior or a prior off by a calibration-like error (``prior_std_mm`` per axis).

    from needle_gym.paper.target_accuracy import evaluate_target
    report = evaluate_target(200, seed=0)     # report["by_medium"]["gelatin"]["detection_rate"]

A frame's *kind*: ``visible`` (the disk inside the image, not shadowed), ``shadowed`` (at
least :data:`SHADOWED_FRAC` of the disk beneath the in-plane shaft), ``edge`` (partly out of the
image: not scored) and ``absent`` (out of the image). Everything is deterministic in
``(n, seed, prior_std_mm)`` except ``ms_per_frame``.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping
from typing import Any

import cv2
import numpy as np

from needle_gym.config import MEDIA, EnvConfig, load_config
from needle_gym.geometry import ShaftGeometry, axis_direction
from needle_gym.imaging import UltrasoundRenderer
from needle_gym.localization.target import TargetDetector
from needle_gym.paper.localizer_accuracy import make_case
from needle_gym.progress import with_progress

KINDS = ("visible", "shadowed", "edge", "absent")
SHADOWED_FRAC = 0.3  # this much of the lesion beneath the in-plane shaft: shadowed
INSERT_FRAC = (0.3, 1.2)  # the needle inserted to this fraction of the target depth
PUSH_MM = (0.0, 1.5)  # tissue media: the tip's push along the axis (Gaussian, PUSH_SIGMA_MM)
PUSH_SIGMA_MM = 6.0
ABSENT_EVERY = 10  # one case in ten: the target out of the image


def make_target_case(i: int, seed: int, prior_std_mm: float = 1.0) -> dict[str, Any]:
    """The i-th case: :func:`make_case`'s needle and medium plus the target's draws."""
    case = make_case(i, seed)
    env = EnvConfig()
    rng = np.random.default_rng([seed, i, 1])
    case.update({
        "target_depth_mm": float(rng.uniform(*env.target_depth_range_mm)),
        "target_lateral_mm": float(rng.uniform(*env.target_lateral_range_mm)),
        "radius_mm": float(rng.uniform(*env.lesion_radius_range_mm)),
        "insert_frac": float(rng.uniform(*INSERT_FRAC)),
        "push_mm": float(rng.uniform(*PUSH_MM)),
        "prior_error_mm": (rng.normal(0.0, 1.0, 2) * prior_std_mm).tolist(),
        "absent": i % ABSENT_EVERY == ABSENT_EVERY - 1,
    })
    return case


def _shadowed_frac(target: np.ndarray, r: float, shaft: ShaftGeometry, slice_mm: float) -> float:
    """The fraction of the disk beneath the part of the shaft within half the slice."""
    a, b = shaft.base_mm, shaft.tip_mm
    ys, xs = np.mgrid[-1:1:41j, -1:1:41j]
    on = np.hypot(xs, ys) <= 1.0
    px, py = target[0] + r * xs[on], target[1] + r * ys[on]
    frac = (px - a[0]) / (b[0] - a[0])
    z = a[2] + frac * (b[2] - a[2])
    under = (frac >= 0) & (frac <= 1) & (py > a[1] + frac * (b[1] - a[1])) & (
        np.abs(z) <= slice_mm / 2)
    return float(under.mean())


def render_target_case(case: Mapping[str, Any]) -> tuple[np.ndarray, dict[str, Any]]:
    """The frame of a case and its truth: ``target_mm``, ``kind``, ``pixel_mm``, ``polarity``."""
    base = load_config(medium=case["medium"])
    g = base.geometry
    width_mm, height_mm = (g.image_width_px - 1) * g.pixel_mm, (g.image_height_px - 1) * g.pixel_mm
    d = axis_direction(case["angle_deg"])
    entry = np.array(g.entry_mm, float)
    if d[0] < 0:
        entry[0] = width_mm - entry[0]
    normal = np.array([-d[1], d[0]])
    r = case["radius_mm"]
    target = entry + case["target_depth_mm"] * d + case["target_lateral_mm"] * normal
    if case["absent"]:
        target = np.array([target[0], height_mm + 2.0 * r + 2.0])  # below the image
    cfg = base.replace(geometry={"target_mm": target.tolist()},
                       ultrasound={"lesion_radius_mm": r})
    tip = entry + case["insert_frac"] * case["target_depth_mm"] * d
    tip_z = case["tip_z_mm"] if case["kind"] == "misaligned" else 0.0
    shaft = ShaftGeometry(np.r_[entry, 0.0], np.r_[tip, tip_z], cfg.needle.diameter_mm)
    renderer = UltrasoundRenderer(cfg, np.random.default_rng(case["render_seed"]))
    rest = renderer.scatterers_rest_mm
    moved_target = target.copy()
    kwargs: dict[str, Any] = {}
    if cfg.tissue.material == "elastic" and case["push_mm"] > 0 and len(rest):
        # a smooth push along the axis around the tip: the tissue (and the target) deform
        dist2 = ((rest - tip) ** 2).sum(axis=1)
        movable = dist2 <= (4.0 * PUSH_SIGMA_MM) ** 2
        shift = case["push_mm"] * np.exp(-dist2[movable] / (2.0 * PUSH_SIGMA_MM**2))
        kwargs = {"scatterers_mm": rest[movable] + shift[:, None] * d, "movable": movable}
        moved_target = target + case["push_mm"] * np.exp(
            -((target - tip) ** 2).sum() / (2.0 * PUSH_SIGMA_MM**2)) * d
    img, _ = renderer.render(shaft=None if case["kind"] == "none" else shaft, **kwargs)
    inside = (r <= moved_target[0] <= width_mm - r) and (r <= moved_target[1] <= height_mm - r)
    overlap = (-r < moved_target[0] < width_mm + r) and (-r < moved_target[1] < height_mm + r)
    shadow = 0.0 if case["kind"] == "none" else _shadowed_frac(
        moved_target, r, shaft, cfg.ultrasound.slice_thickness_mm)
    kind = ("absent" if not overlap else "edge" if not inside
            else "shadowed" if shadow >= SHADOWED_FRAC else "visible")
    bright = cfg.ultrasound.bead_density_per_mm2 > 0
    return img, {"target_mm": moved_target, "kind": kind, "pixel_mm": g.pixel_mm,
                 "polarity": "bright" if bright else "dark", "shadow_frac": shadow}


def target_stats(rows: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Detection rate (visible and shadowed), centre error (mm), false detections of rows.

    A false detection is one on an absent target, or farther than the radius from the truth.
    """
    rows = list(rows)

    def rnd(x: Any) -> float | None:
        return None if x is None else round(float(x), 4)

    def rate(group: list[Mapping[str, Any]]) -> float | None:
        return rnd(np.mean([r["detected"] and not r["false"] for r in group])) if group else None

    vis = [r for r in rows if r["target_kind"] == "visible"]
    sha = [r for r in rows if r["target_kind"] == "shadowed"]
    err = np.array([r["error_mm"] for r in vis + sha if r["detected"] and not r["false"]])
    rad = np.array([r["radius_error_mm"] for r in vis + sha if r["detected"] and not r["false"]])
    absent = [r for r in rows if r["target_kind"] == "absent"]
    return {
        "frames_visible": len(vis), "frames_shadowed": len(sha), "frames_absent": len(absent),
        "detection_rate": rate(vis), "detection_rate_shadowed": rate(sha),
        "centre_median_mm": rnd(np.median(err)) if err.size else None,
        "centre_p95_mm": rnd(np.percentile(err, 95)) if err.size else None,
        "radius_median_abs_err_mm": rnd(np.median(np.abs(rad))) if rad.size else None,
        "false_detections": int(sum(r["false"] for r in rows)),
        "false_rate_absent": rnd(np.mean([r["detected"] for r in absent])) if absent else None,
    }


def evaluate_target(n: int, seed: int = 0, prior_std_mm: float = 1.0,
                    progress: bool = True) -> dict[str, Any]:
    """The detector on ``n`` seeded frames, without and with a prior, per medium.

    Args:
        n: number of frames (at least 1); the medium changes every five.
        seed: root seed of the cases.
        prior_std_mm: the prior's error per axis (as a robot-to-image calibration's, about 1 mm).
        progress: show a progress bar on stderr.

    Returns:
        ``n_frames``, ``seed``, ``prior_std_mm``; ``by_medium`` (with the prior) and
        ``by_medium_no_prior``, one :func:`target_stats` per medium; ``ms_per_frame`` (mean
        detection time with the prior).
    """
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    cv2.setNumThreads(1)
    rows: dict[str, list[dict[str, Any]]] = {"prior": [], "no_prior": []}
    ms = []
    for i in with_progress(range(n), desc="evaluate target", disable=not progress):
        case = make_target_case(i, seed, prior_std_mm)
        img, truth = render_target_case(case)
        det = TargetDetector(pixel_mm=truth["pixel_mm"], polarity=truth["polarity"])
        prior = truth["target_mm"] + np.asarray(case["prior_error_mm"])
        for key, p in (("no_prior", None), ("prior", prior)):
            t0 = time.perf_counter()
            res = det.detect(img, prior_mm=p, expected_radius_mm=case["radius_mm"])
            if key == "prior":
                ms.append((time.perf_counter() - t0) * 1e3)
            err = (None if not res.detected
                   else float(np.linalg.norm(res.centre_mm - truth["target_mm"])))
            wrong = res.detected and (truth["kind"] == "absent" or err > case["radius_mm"])
            rows[key].append({
                "medium": case["medium"], "target_kind": truth["kind"],
                "detected": res.detected, "error_mm": err, "false": bool(wrong),
                "radius_error_mm": None if not res.detected else res.radius_mm - case["radius_mm"],
            })
    out: dict[str, Any] = {"n_frames": n, "seed": seed, "prior_std_mm": prior_std_mm}
    for key, name in (("prior", "by_medium"), ("no_prior", "by_medium_no_prior")):
        out[name] = {m: target_stats(r for r in rows[key] if r["medium"] == m) for m in MEDIA}
    out["ms_per_frame"] = round(float(np.mean(ms)), 3)
    return out
