"""The tip estimate's bias across the renderer's probe settings and pixel sizes.

The tip is where a profile along the axis falls to ``tip_level`` of the shaft's height; the
level that is right depends on how the frame was made. :func:`tip_bias_sweep` renders in-plane
gelatin frames at other centre frequencies, pulse lengths (bandwidths), beam widths (apertures)
and pixel sizes (the same 51.2 x 38.4 mm field of view) and reports, per setting and per tip
rule, the median signed error along the insertion axis (positive: past the true tip) and the
median distance, in mm.

    from needle_gym.paper.tip_sweep import tip_bias_sweep
    out = tip_bias_sweep(8, seed=0)   # {"base@0.08": {"response@0.35": {...}, ...}, ...}
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from needle_gym.config import LocalizerConfig, load_config
from needle_gym.geometry import ShaftGeometry, axis_direction
from needle_gym.imaging import UltrasoundRenderer
from needle_gym.localization import Localizer
from needle_gym.progress import with_progress

FIELD_MM = (51.2, 38.4)
SETTINGS: dict[str, dict[str, float]] = {
    "base": {}, "5MHz": {"center_frequency_mhz": 5.0}, "15MHz": {"center_frequency_mhz": 15.0},
    "long_pulse": {"bandwidth_frac": 0.25}, "short_pulse": {"bandwidth_frac": 0.9},
    "wide_beam": {"aperture_mm": 4.0}, "narrow_beam": {"aperture_mm": 16.0},
}
PIXELS_MM = (0.05, 0.08, 0.12)
RULES = (("step", 0.5), ("response", 0.35), ("response", 0.5), ("amplitude", 0.5))


def _frame(setting: dict[str, float], pixel_mm: float, rng: np.random.Generator):
    geometry = {"pixel_mm": pixel_mm, "image_width_px": int(round(FIELD_MM[0] / pixel_mm)),
                "image_height_px": int(round(FIELD_MM[1] / pixel_mm))}
    cfg = load_config(medium="gelatin", ultrasound=setting, geometry=geometry)
    a = float(rng.uniform(15.0, 45.0))
    angle = 180.0 - a if rng.integers(2) else a
    d = axis_direction(angle)
    entry = np.array([4.0 if d[0] > 0 else FIELD_MM[0] - 4.0, 3.0])
    tip = entry + float(rng.uniform(15.0, 30.0)) * d
    shaft = ShaftGeometry(np.r_[entry, 0.0], np.r_[tip, 0.0], cfg.needle.diameter_mm)
    renderer = UltrasoundRenderer(cfg, np.random.default_rng(int(rng.integers(2**31))))
    img, truth = renderer.render(shaft=shaft)
    return img, truth.visible_tip_px, angle, d


def tip_bias_sweep(n: int, seed: int, progress: bool = True) -> dict[str, Any]:
    """Per setting (``name@pixel_mm``) and rule (``profile@level``): the fast localizer's
    ``along_median_mm`` (signed, along the axis), ``error_median_mm`` and ``detected``.

    Args:
        n: frames per setting and pixel size (at least 1).
        seed: root seed (frame ``k`` of every setting draws from ``[seed, k]``: the same
            geometry everywhere).
        progress: show a progress bar on stderr.
    """
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    cv2.setNumThreads(1)
    out: dict[str, Any] = {}
    jobs = [(name, px) for name in SETTINGS for px in PIXELS_MM]
    for name, px in with_progress(jobs, desc="tip sweep", disable=not progress):
        locs = {f"{p}@{lv}": Localizer(LocalizerConfig(tip_profile=p, tip_level=lv),
                                       pixel_mm=px) for p, lv in RULES}
        errs: dict[str, list[tuple[float, float]]] = {k: [] for k in locs}
        for k in range(n):
            img, truth, angle, d = _frame(SETTINGS[name], px, np.random.default_rng([seed, k]))
            for key, loc in locs.items():
                res = loc.localize(img, angle)
                if res.detected and truth is not None:
                    diff = (res.tip_px - truth) * px
                    errs[key].append((float(diff @ d), float(np.hypot(*diff))))
        out[f"{name}@{px}"] = {
            key: {"along_median_mm": round(float(np.median([e[0] for e in v])), 3) if v else None,
                  "error_median_mm": round(float(np.median([e[1] for e in v])), 3) if v else None,
                  "detected": len(v)} for key, v in errs.items()}
    return out
