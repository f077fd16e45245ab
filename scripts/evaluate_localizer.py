"""Accuracy and speed of the localizer on seeded rendered frames, both modes, all five media.

Frames come from ``needle_gym.imaging.UltrasoundRenderer`` (a fresh seeded scatterer set per
frame): needles entering from the left (15-45 deg) or the right (135-165 deg), in plane or
misaligned (the shaft leaves the image plane, scored against the visible tip), plus needle-free
frames for the false-positive rate. The localizer gets the true insertion angle as its
reference, as the robot's planned angle in the paper.

With ``--json`` the last stdout line is one JSON object: ``by_medium`` (fast mode),
``faithful_by_medium``, ``misaligned`` (fast) and ``faithful_misaligned``, ``ms_per_frame_fast``,
``ms_per_frame_faithful`` and ``fast_speedup``; and ``prior_path``: the fast mode along seeded
insertions (the needle advancing frame by frame in the same tissue), each frame given the
previous frame's result as its ``prior``, as the environment does: accuracy, the fraction of
frames whose stage 1 ran in the prior's band, and the ms per frame with and without the prior on
the same frames.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from needle_gym.config import MEDIA, load_config  # noqa: E402
from needle_gym.geometry import ShaftGeometry, axis_direction  # noqa: E402
from needle_gym.imaging.renderer import UltrasoundRenderer  # noqa: E402
from needle_gym.io import atomic_write  # noqa: E402
from needle_gym.localization.localizer import Localizer  # noqa: E402

KINDS = ("in_plane", "misaligned", "none")


def make_case(i: int, seed: int) -> dict:
    """The i-th case: medium, kind, side, angle, depth, elevation; deterministic in (i, seed)."""
    rng = np.random.default_rng([seed, i])
    kind = KINDS[0] if i % 5 < 3 else KINDS[1] if i % 5 == 3 else KINDS[2]
    right = bool(rng.integers(2))
    angle = float(rng.uniform(15.0, 45.0))
    return {
        "i": i, "medium": MEDIA[(i // 5) % len(MEDIA)], "kind": kind,
        "angle_deg": 180.0 - angle if right else angle,
        "insert_mm": float(rng.uniform(12.0, 40.0)),
        "tip_z_mm": float(rng.uniform(1.0, 3.0) * rng.choice([-1, 1])),
        "render_seed": int(rng.integers(2**31)),
    }


def render_case(case: dict):
    cfg = load_config(medium=case["medium"])
    g = cfg.geometry
    width_mm, height_mm = g.image_width_px * g.pixel_mm, g.image_height_px * g.pixel_mm
    d = axis_direction(case["angle_deg"])
    entry = np.array([4.0 if d[0] > 0 else width_mm - 4.0, 3.0])
    # keep the tip 2 mm inside the frame
    limits = [((width_mm - 2.0 if d[0] > 0 else 2.0) - entry[0]) / d[0],
              (height_mm - 2.0 - entry[1]) / d[1]]
    length = min(case["insert_mm"], *limits)
    tip_xy = entry + length * d
    tip_z = case["tip_z_mm"] if case["kind"] == "misaligned" else 0.0
    shaft = ShaftGeometry(np.r_[entry, 0.0], np.r_[tip_xy, tip_z], cfg.needle.diameter_mm)
    renderer = UltrasoundRenderer(cfg, np.random.default_rng(case["render_seed"]))
    img, truth = renderer.render(shaft=None if case["kind"] == "none" else shaft)
    return img, truth, g.pixel_mm


def stats(rows: list[dict], pixel_mm: float) -> dict:
    """Detection, false positives, tip error (mm) and angle error of one group of frames."""
    needle = [r for r in rows if r["kind"] != "none" and r["truth_px"] is not None]
    free = [r for r in rows if r["kind"] == "none"]
    det = [r for r in needle if r["detected"]]
    err = np.array([np.linalg.norm(r["tip_px"] - r["truth_px"]) * pixel_mm for r in det])
    ang = np.array([abs((r["angle"] - r["ref"] + 90.0) % 180.0 - 90.0) for r in det])

    def rnd(x):
        return None if x is None else round(float(x), 4)

    return {
        "frames": len(needle),
        "detection_rate": rnd(len(det) / len(needle)) if needle else None,
        "false_positive_rate": rnd(np.mean([r["detected"] for r in free])) if free else None,
        "tip_rmse_mm": rnd(np.sqrt(np.mean(err**2))) if err.size else None,
        "tip_median_mm": rnd(np.median(err)) if err.size else None,
        "tip_p95_mm": rnd(np.percentile(err, 95)) if err.size else None,
        "angle_mae_deg": rnd(ang.mean()) if ang.size else None,
    }


def evaluate(n: int, seed: int, dump: list | None = None) -> dict:
    """Run both modes on ``n`` seeded frames; per-frame rows are appended to ``dump`` if given."""
    cv2.setNumThreads(1)
    cases = [make_case(i, seed) for i in range(n)]
    rows: dict[str, list[dict]] = {"fast": [], "faithful": []}
    ms: dict[str, list[float]] = {"fast": [], "faithful": []}
    pixel_mm = 0.08
    for case in tqdm(cases, desc="evaluate", file=sys.stderr):
        img, truth, pixel_mm = render_case(case)
        target = truth.visible_tip_px if case["kind"] != "none" else None
        for mode in ("faithful", "fast"):
            loc = Localizer(mode=mode, pixel_mm=pixel_mm)
            t0 = time.perf_counter()
            res = loc.localize(img, case["angle_deg"])
            ms[mode].append((time.perf_counter() - t0) * 1e3)
            rows[mode].append({**case, "detected": res.detected, "tip_px": res.tip_px,
                               "angle": res.angle_deg, "ref": case["angle_deg"],
                               "truth_px": target, "reason": res.reason})
    if dump is not None:
        dump.extend(_dump_row(mode, r, pixel_mm) for mode in rows for r in rows[mode])
    out: dict = {"n_frames": n, "seed": seed}
    for mode, key in (("fast", ""), ("faithful", "faithful_")):
        plane = [r for r in rows[mode] if r["kind"] in ("in_plane", "none")]
        out[f"{key}by_medium"] = {
            m: stats([r for r in plane if r["medium"] == m], pixel_mm) for m in MEDIA
        }
        out[f"{key}misaligned"] = stats(
            [r for r in rows[mode] if r["kind"] == "misaligned"], pixel_mm)
    out["ms_per_frame_faithful"] = round(float(np.mean(ms["faithful"])), 3)
    out["ms_per_frame_fast"] = round(float(np.mean(ms["fast"])), 3)
    out["fast_speedup"] = round(out["ms_per_frame_faithful"] / out["ms_per_frame_fast"], 3)
    return out


def evaluate_prior_path(n_seq: int, steps_n: int, seed: int) -> dict:
    """Fast mode along ``n_seq`` seeded insertions of ``steps_n`` frames, with and without prior."""
    cv2.setNumThreads(1)
    rows, ms = [], {"prior": [], "no_prior": []}
    banded = 0
    for k in tqdm(range(n_seq), desc="prior path", file=sys.stderr):
        base = {**make_case(5 * k, seed + 1), "kind": "in_plane"}
        loc, prior = Localizer(mode="fast", pixel_mm=0.08), None
        for depth in np.linspace(12.0, 36.0, steps_n):
            case = {**base, "insert_mm": float(depth)}
            img, truth, pixel_mm = render_case(case)
            t0 = time.perf_counter()
            loc.localize(img, case["angle_deg"])
            t1 = time.perf_counter()
            state = loc.start(img, case["angle_deg"], prior)
            for _, step in loc.steps():
                step(state)
            res = loc.finish(state)
            t2 = time.perf_counter()
            ms["no_prior"].append((t1 - t0) * 1e3)
            ms["prior"].append((t2 - t1) * 1e3)
            banded += bool(state.band)
            rows.append({**case, "detected": res.detected, "tip_px": res.tip_px,
                         "angle": res.angle_deg, "ref": case["angle_deg"],
                         "truth_px": truth.visible_tip_px})
            prior = res if res.detected else None
    out = stats(rows, 0.08)
    out["band_rate"] = round(banded / max(1, len(rows)), 4)
    out["ms_per_frame_fast_prior"] = round(float(np.mean(ms["prior"])), 3)
    out["ms_per_frame_fast_no_prior"] = round(float(np.mean(ms["no_prior"])), 3)
    return out


def _dump_row(mode: str, r: dict, pixel_mm: float) -> dict:
    """One frame's result as plain JSON (tip error in mm when both tips exist)."""
    err = None
    if r["detected"] and r["truth_px"] is not None:
        err = round(float(np.linalg.norm(r["tip_px"] - r["truth_px"]) * pixel_mm), 4)

    def pt(x):
        return None if x is None else [round(float(v), 2) for v in x]

    return {"mode": mode, **{k: r[k] for k in ("i", "medium", "kind", "angle_deg", "insert_mm",
                                               "tip_z_mm", "render_seed", "detected", "reason")},
            "tip_px": pt(r["tip_px"]), "truth_px": pt(r["truth_px"]), "angle": r["angle"],
            "tip_error_mm": err}


def write_json_atomic(path: str, obj) -> None:
    """Write ``obj`` as JSON to ``path`` via a temporary file and a rename."""
    atomic_write(path, json.dumps(obj))


def print_table(out: dict) -> None:
    cols = ("detection_rate", "false_positive_rate", "tip_rmse_mm", "tip_median_mm",
            "tip_p95_mm", "angle_mae_deg")
    print(f"{'mode':<9} {'group':<14} {'n':>4} " + " ".join(f"{c[:12]:>12}" for c in cols))
    for mode, key in (("fast", ""), ("faithful", "faithful_")):
        groups = {**out[f"{key}by_medium"], "misaligned": out[f"{key}misaligned"]}
        for name, s in groups.items():
            vals = " ".join(f"{'-' if s[c] is None else s[c]:>12}" for c in cols)
            print(f"{mode:<9} {name:<14} {s['frames']:>4} {vals}")
    print(f"ms/frame faithful {out['ms_per_frame_faithful']}, fast {out['ms_per_frame_fast']}, "
          f"speedup {out['fast_speedup']}")
    pp = out.get("prior_path")
    if pp:
        print(f"prior path ({pp['frames']} frames in sequence): detection {pp['detection_rate']}, "
              f"tip RMS {pp['tip_rmse_mm']} mm, median {pp['tip_median_mm']} mm, angle MAE "
              f"{pp['angle_mae_deg']}, band {pp['band_rate']}; ms/frame fast with prior "
              f"{pp['ms_per_frame_fast_prior']}, without {pp['ms_per_frame_fast_no_prior']}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n", type=int, default=300, help="number of frames")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.add_argument("--sequences", type=int, default=10,
                   help="insertions for the prior-path evaluation (0: skip it)")
    p.add_argument("--sequence-frames", type=int, default=10, help="frames per insertion")
    p.add_argument("--dump", help="write every frame's result (both modes) to this JSON file")
    args = p.parse_args(argv)
    if args.n < 1:
        p.error("--n must be at least 1")
    rows: list[dict] | None = [] if args.dump else None
    out = evaluate(args.n, args.seed, rows)
    if args.sequences > 0:
        out["prior_path"] = evaluate_prior_path(args.sequences, max(2, args.sequence_frames),
                                                args.seed)
    if args.dump:
        write_json_atomic(args.dump, rows)
    print_table(out)
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
