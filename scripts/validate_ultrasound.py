"""Validate the B-mode renderer against its physics, and draw a gallery of the five media.

    python scripts/validate_ultrasound.py [--json] [--gallery out.png] [--frames N]

Prints a table; with ``--json`` the last stdout line is one JSON object with the keys of
issue 3. ``ms_per_frame`` is the environment's case: a tissue stepped at 5 mm/s moves the
scatterers inside its mesh (~20 %), which are interpolated and passed with the ``movable``
mask as needle_gym/episode.py does; the table adds notes (not JSON keys) with the time when all
positions are passed and the moved ones found, and when every scatterer moves. ``--gallery``
writes the five media x (in plane, partly out of plane, misaligned).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from needle_gym.config import MEDIA, load_config
from needle_gym.imaging.renderer import UltrasoundRenderer
from needle_gym.io import atomic_write_png
from needle_gym.validation import ultrasound as uc

CASES = (
    ("in plane", {"offset_mm": 0.0, "tilt_deg": 0.0}),
    ("partly out of plane (tilt 8 deg)", {"offset_mm": 0.0, "tilt_deg": 8.0}),
    ("misaligned (offset -3 mm, tilt 15 deg)", {"offset_mm": -3.0, "tilt_deg": 15.0}),
)


def measure(frames: int) -> tuple[dict, dict]:
    """All the issue's validation numbers, and timing notes that are not JSON keys."""
    steps = tqdm(total=11, desc="validate", leave=False)
    out: dict = {}
    out["speckle_snr"] = uc.speckle_snr()
    steps.update()
    ax, lat = uc.psf_fwhm_rel_err()
    out["psf_axial_fwhm_rel_err"], out["psf_lateral_fwhm_rel_err"] = ax, lat
    steps.update()
    out["needle_cnr_by_medium"] = uc.needle_cnr_by_medium()
    steps.update()
    curve = uc.cnr_vs_offset()
    out["cnr_vs_offset"] = curve
    slice_mm = load_config().ultrasound.slice_thickness_mm
    out["cnr_beyond_slice"] = uc.needle_cnr(load_config(), (2.0 * slice_mm,))[0]
    steps.update()
    out["reverb_spacing_rel_err"] = uc.reverb_spacing_rel_err()
    steps.update()
    out["speckle_shift_ncc"] = uc.speckle_shift_ncc()
    steps.update()
    out["deterministic"] = uc.is_deterministic()
    steps.update()
    # the env's loop: only the scatterers inside the mesh are interpolated and passed, with
    # the movable mask (needle_gym/episode.py does exactly this)
    out["ms_per_frame"] = uc.ms_per_frame(n=frames, subset=True)
    steps.update()
    out["ms_per_frame_by_medium"] = {
        m: uc.ms_per_frame(load_config(medium=m), n=frames, subset=True) for m in MEDIA
    }
    steps.update()
    notes = {"ms_per_frame, all positions passed, moved ones found": uc.ms_per_frame(n=frames)}
    steps.update()
    notes["ms_per_frame, every scatterer moving"] = uc.ms_per_frame_all_moving(n=frames)
    steps.update()
    steps.close()
    return out, notes


def gallery(path: Path, scale: float = 0.5) -> None:
    """Five media (rows) x three needle cases (columns), labelled, written atomically."""
    rows = []
    for m in MEDIA:
        cfg = load_config(medium=m)
        rend = UltrasoundRenderer(cfg, np.random.default_rng(0))
        tiles = []
        for label, kw in CASES:
            frame, truth = rend.render(None, uc.straight_shaft(cfg, **kw))
            tile = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
            if truth.visible_tip_px is not None:
                c, r = (int(round(v)) for v in truth.visible_tip_px)
                cv2.drawMarker(tile, (c, r), (0, 200, 255), cv2.MARKER_CROSS, 14, 1)
            text = f"{m}: {label}"
            cv2.putText(tile, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 255, 0), 1)
            tiles.append(cv2.resize(tile, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA))
        rows.append(np.hstack(tiles))
    img = np.vstack(rows)
    atomic_write_png(path, img)


def table(res: dict, notes: dict) -> str:
    lines = [f"{'check':28s} value"]
    for k, v in res.items():
        if isinstance(v, dict):
            v = ", ".join(f"{a}={b:.2f}" for a, b in v.items())
        elif isinstance(v, list):
            v = " ".join(f"{o:.2f}:{c:.2f}" for o, c in v)
        elif isinstance(v, float):
            v = f"{v:.4f}"
        lines.append(f"{k:28s} {v}")
    lines.append("ms_per_frame*: the env's loop, render(rest_in + W_in @ u, sim.shaft(), "
                 "movable=inside) of a tissue stepped at 5 mm/s (the ~20 % of the scatterers "
                 "inside the mesh move), their interpolation included")
    lines += [f"  note: {k}: {v:.3f}" for k, v in notes.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object last")
    ap.add_argument("--gallery", type=Path, help="write the media x cases gallery PNG here")
    ap.add_argument("--frames", type=int, default=200, help="frames timed per measurement")
    args = ap.parse_args(argv)
    if args.frames < 1:
        ap.error("--frames must be >= 1")
    res, notes = measure(args.frames)
    print(table(res, notes))
    if args.gallery:
        gallery(args.gallery)
        print(f"gallery written to {args.gallery}")
    if args.json:
        print(json.dumps(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
