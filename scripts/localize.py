"""Run the needle localizer on image files, folders or a video; optionally score against a CSV.

Examples::

    python scripts/localize.py ../shared/data/real-phantom-xgts/images --angle 172 \\
        --ground-truth ../shared/data/real-phantom-xgts/ground_truth.csv --out /tmp/ov --json
    python scripts/localize.py --video run.mp4 --mode faithful

A video runs through the bin-packed pipeline (needle_gym.pipeline) and reports frames per second
(``video.fps`` in the JSON).

With ``--json`` the last stdout line is one JSON object: ``results`` (per frame: file, detected,
tip_px, angle_deg, ms, and error_px with ground truth) and, with ``--ground-truth``,
``tip_error_px_median``, ``tip_error_px_p90``, ``detected`` and ``total``.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from needle_gym.config import LocalizerConfig
from needle_gym.envs.overlay import dashed_polygon
from needle_gym.io import atomic_write_png
from needle_gym.localization.localizer import LocalizationResult, Localizer
from needle_gym.pipeline.executors import make_executor, pack_bins, time_steps

IMAGE_EXT = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm"}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("paths", nargs="*", help="image files or folders of images")
    p.add_argument("--video", help="a video file, read with OpenCV")
    p.add_argument("--angle", type=float, default=None,
                   help="reference insertion angle in degrees (omitted: estimated per frame)")
    p.add_argument("--pixel-mm", type=float, default=0.08, help="pixel spacing (mm/px)")
    p.add_argument("--mode", choices=("fast", "faithful"), default="fast")
    p.add_argument("--wall-offset-mm", type=float, default=0.0,
                   help="move the tip this far from the echo away from the probe (0: report "
                        "the echo, as hand-labelled frames mark it; the env uses diameter/2)")
    p.add_argument("--tip-level", type=float, default=0.5,
                   help="tip where the axis profile falls to this fraction (0.5: symmetric "
                        "blur; the env's rendered frames are calibrated to 0.35)")
    p.add_argument("--bins", type=int, default=4, help="pipeline bins for --video (default 4)")
    p.add_argument("--out", help="folder for overlay PNGs")
    p.add_argument("--ground-truth", help="CSV with columns image, tip_x_px, tip_y_px")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    return p.parse_args(argv)


def _fail(msg: str) -> None:
    print(f"localize.py: {msg}", file=sys.stderr)
    raise SystemExit(2)


def collect_images(paths: list[str]) -> list[Path]:
    """Files as given, and the image files of folders (sorted); a missing path exits with 2."""
    files: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if not path.exists():
            _fail(f"no such file or folder: {raw}")
        if path.is_dir():
            files += sorted(f for f in path.iterdir() if f.suffix.lower() in IMAGE_EXT)
        else:
            files.append(path)
    return files


def read_image(path: Path) -> np.ndarray | None:
    """Grey or RGB array, or None when OpenCV cannot decode it."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        return None
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    return img


def frames(args: argparse.Namespace) -> Iterator[tuple[str, np.ndarray | None]]:
    for path in collect_images(args.paths):
        yield path.name, read_image(path)


def video_frames(path: str) -> Iterator[tuple[str, np.ndarray]]:
    """Frames of a video as grey uint8 (what the localizer reads), named file#index."""
    cap = cv2.VideoCapture(path)
    if not cap.isOpened():
        _fail(f"cannot read video: {path}")
    try:
        i = 0
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            yield f"{Path(path).name}#{i:05d}", cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            i += 1
    finally:
        cap.release()


def run_video(args: argparse.Namespace, loc: Localizer) -> tuple[list[dict], dict]:
    """A video through the bin-packed pipeline (issue 5): results in order, frames per second.

    The steps are timed on the first frames, packed into ``--bins`` bins, and the stream runs
    through the faster executor by default; the reported ms is the frame's latency.
    """
    named = list(video_frames(args.video))
    if not named:
        _fail(f"no frames in video: {args.video}")
    names, imgs = zip(*named, strict=True)
    start_kwargs = {"reference_angle_deg": args.angle}
    sample = imgs[:: max(1, len(imgs) // 8)]  # spread over the video: the needle moves in it
    timings = time_steps(loc, sample, start_kwargs=start_kwargs)
    bins = pack_bins([t.mean_ms for t in timings], args.bins)
    rows = []
    t0 = time.perf_counter()
    with make_executor(loc, bins) as executor:
        stream = executor.process(imgs, start_kwargs=start_kwargs)
        for out in tqdm(stream, total=len(imgs), desc="video", file=sys.stderr):
            rows.append(result_row(names[out.index], out.result, out.latency_s * 1e3))
    elapsed = time.perf_counter() - t0
    stats = {"fps": round(len(imgs) / elapsed, 2), "bins": bins, "frames": len(imgs)}
    print(f"{len(imgs)} frames in {elapsed:.2f} s through {len(bins)} bins: "
          f"{stats['fps']:.1f} frames/s", file=sys.stderr)
    return rows, stats


def result_row(name: str, res: LocalizationResult, ms: float) -> dict:
    row: dict = {"file": name, "detected": bool(res.detected), "tip_px": None, "angle_deg": None,
                 "ms": round(ms, 3)}
    if res.detected:
        row["tip_px"] = [round(float(v), 2) for v in res.tip_px]
        row["angle_deg"] = round(float(res.angle_deg), 3)
    else:
        row["reason"] = res.reason
    return row


def read_ground_truth(path: str) -> dict[str, np.ndarray]:
    if not Path(path).is_file():
        _fail(f"no such ground-truth file: {path}")
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    try:
        return {r["image"]: np.array([float(r["tip_x_px"]), float(r["tip_y_px"])]) for r in rows}
    except (KeyError, ValueError) as exc:
        _fail(f"{path}: expected columns image, tip_x_px, tip_y_px ({exc})")
    return {}


def _grey_u8(img: np.ndarray) -> np.ndarray:
    g = img if img.ndim == 2 else cv2.cvtColor(img[..., :3].astype(np.float32), cv2.COLOR_RGB2GRAY)
    g = np.nan_to_num(g.astype(np.float32))
    lo, hi = float(g.min()), float(g.max())
    return ((g - lo) * (255.0 / max(hi - lo, 1e-9))).astype(np.uint8)


def draw_overlay(img: np.ndarray, res: LocalizationResult, truth: np.ndarray | None) -> np.ndarray:
    """BGR overlay: ROI (dashed), axis, estimate '*' (red), ground truth '+' (green)."""
    out = cv2.cvtColor(_grey_u8(img), cv2.COLOR_GRAY2BGR)
    if res.roi_polygon_px is not None:
        dashed_polygon(out, np.asarray(res.roi_polygon_px, dtype=float), (0, 200, 255))
    if res.detected:
        tip = res.tip_px
        back = tip - 80 * res.axis_direction
        cv2.line(out, tuple(np.round(back).astype(int)), tuple(np.round(tip).astype(int)),
                 (255, 160, 0), 1, cv2.LINE_AA)
        cv2.drawMarker(out, tuple(np.round(tip).astype(int)), (0, 0, 255), cv2.MARKER_STAR, 12)
    if truth is not None:
        cv2.drawMarker(out, tuple(np.round(truth).astype(int)), (0, 255, 0), cv2.MARKER_CROSS, 12)
    label = "detected" if res.detected else f"not detected: {res.reason}"
    cv2.putText(out, label[:80], (5, out.shape[0] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                (255, 255, 255), 1, cv2.LINE_AA)
    return out


def run(args: argparse.Namespace) -> dict:
    if not args.paths and not args.video:
        _fail("give image files, folders, or --video FILE")
    if args.video and not Path(args.video).exists():
        _fail(f"no such video: {args.video}")
    if args.bins < 1:
        _fail(f"--bins must be at least 1, got {args.bins}")
    collect_images(args.paths)  # missing paths fail before any work
    truth = read_ground_truth(args.ground_truth) if args.ground_truth else None
    out_dir = Path(args.out) if args.out else None
    if out_dir:
        out_dir.mkdir(parents=True, exist_ok=True)
    cv2.setNumThreads(1)
    try:
        cfg = LocalizerConfig(mode=args.mode, wall_offset_mm=args.wall_offset_mm,
                              tip_level=args.tip_level)
    except ValueError as exc:
        _fail(str(exc))
    loc = Localizer(cfg, pixel_mm=args.pixel_mm)
    results = []
    for name, img in tqdm(list(frames(args)), desc="localize", file=sys.stderr):
        if img is None:
            results.append({"file": name, "detected": False, "tip_px": None, "angle_deg": None,
                            "ms": 0.0, "error": "unreadable file"})
            continue
        t0 = time.perf_counter()
        res = loc.localize(img, args.angle)
        row = result_row(name, res, (time.perf_counter() - t0) * 1e3)
        gt = truth.get(name) if truth else None
        if gt is not None and res.detected:
            row["error_px"] = round(float(np.linalg.norm(res.tip_px - gt)), 2)
        if out_dir:
            atomic_write_png(out_dir / f"{Path(name).stem}_overlay.png", draw_overlay(img, res, gt))
        results.append(row)
    summary: dict = {"mode": args.mode, "angle": args.angle}
    if args.video:
        video_rows, summary["video"] = run_video(args, loc)
        results += video_rows
    summary["results"] = results
    if truth is not None:
        scored = [r for r in results if r["file"] in truth]
        errs = np.array([r["error_px"] for r in scored if "error_px" in r])
        summary.update(
            tip_error_px_median=round(float(np.median(errs)), 2) if errs.size else None,
            tip_error_px_p90=round(float(np.percentile(errs, 90)), 2) if errs.size else None,
            detected=int(sum(r["detected"] for r in scored)),
            total=len(scored),
        )
    return summary


def print_table(summary: dict) -> None:
    print(f"{'file':<28} {'det':>4} {'tip_x':>8} {'tip_y':>8} {'angle':>8} {'ms':>7} {'err':>6}")
    for r in summary["results"]:
        tip = r["tip_px"] or [float("nan")] * 2
        ang = r["angle_deg"] if r["angle_deg"] is not None else float("nan")
        err = r.get("error_px", float("nan"))
        print(f"{r['file']:<28} {int(r['detected']):>4} {tip[0]:>8.1f} {tip[1]:>8.1f} "
              f"{ang:>8.2f} {r['ms']:>7.1f} {err:>6.2f}  {r.get('reason', r.get('error', ''))}")
    if "total" in summary:
        print(f"detected {summary['detected']}/{summary['total']}; tip error px median "
              f"{summary['tip_error_px_median']}, p90 {summary['tip_error_px_p90']}")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    summary = run(args)
    print_table(summary)
    if args.json:
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
