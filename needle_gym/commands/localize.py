"""The needle localizer on image files, folders or a video: `needle-gym localize`.

Examples::

    needle-gym localize ../shared/data/real-phantom-xgts/images --angle 172 \\
        --ground-truth ../shared/data/real-phantom-xgts/ground_truth.csv --out /tmp/ov --json
    needle-gym localize --video run.mp4 --mode faithful

A video runs through the bin-packed pipeline (:mod:`needle_gym.pipeline`) and reports frames per
second (``video.fps`` in the JSON). The work is :mod:`needle_gym.pipeline.frames`; this module
adds the options, the table, and the overlay PNGs of ``--out``.

``--localizer cnn`` (or ``hough``, ``module:Class``) localizes with that plug-in instead of the
Gabor localizer (image files only).

With ``--json`` the last stdout line is one JSON object: ``localizer``, ``mode``, ``angle``,
``roi``, ``results``
(per frame: file, detected, tip_px, angle_deg, confidence, ms, reason when not detected, and
error_px with ground truth), ``video`` with ``--video``, and with ``--ground-truth``
``tip_error_px_median``, ``tip_error_px_p90``, ``detected`` and ``total``. With ``--out`` the
same object is written to ``results.json`` and the rows to ``results.csv`` beside it (``--csv``
writes the CSV anywhere). The scan area (the ultrasound data, without margins, text and rulers)
is found in each frame; ``--roi x,y,w,h`` gives it instead. Bad input exits with 2 and one line
on stderr.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from needle_gym.commands.options import new_parser
from needle_gym.config import (
    LOCALIZER_MODES,
    TIP_PROFILES,
    GeometryConfig,
    LocalizerConfig,
    build_section,
)
from needle_gym.envs.overlay import MARKS, dashed_polygon, draw_legend, draw_mark
from needle_gym.io import atomic_write, atomic_write_png, json_line
from needle_gym.localization import LocalizationResult, Localizer
from needle_gym.localization.plugins import LocalizerPrior, make_localizer
from needle_gym.localization.scan_area import parse_roi
from needle_gym.pages import check_page, learned_data_name, publish
from needle_gym.pipeline.frames import (
    InputError,
    collect_images,
    localize_files,
    localize_video,
    read_ground_truth,
    rows_csv,
    score,
)
from needle_gym.progress import with_progress

DESCRIPTION = "Run the needle localizer on image files, folders or a video; optionally score it."
AXIS_DRAWN_PX = 80  # length of the axis drawn back from the tip in an overlay


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command's options."""
    p = new_parser(prog, DESCRIPTION)
    p.add_argument("paths", nargs="*", help="image files or folders of images")
    p.add_argument("--video", help="a video file, read with OpenCV")
    p.add_argument("--angle", type=float, default=None,
                   help="reference insertion angle in degrees (omitted: estimated per frame)")
    p.add_argument("--pixel-mm", type=float, default=GeometryConfig().pixel_mm,
                   help="pixel spacing (mm/px)")
    p.add_argument("--mode", choices=LOCALIZER_MODES, default="fast", help="localizer mode")
    p.add_argument("--localizer", default="gabor",
                   help="gabor (the paper's, in --mode), fast, faithful, hough, cnn (the learned "
                        "one; the angle is not used) or module:Class; the Gabor options above "
                        "apply to the Gabor modes only")
    p.add_argument("--wall-offset-mm", type=float, default=0.0,
                   help="move the tip this far from the echo away from the probe (0: report "
                        "the echo, as hand-labelled frames mark it; the env uses diameter/2)")
    p.add_argument("--tip-level", type=float, default=0.5,
                   help="--tip-profile response or amplitude: tip where the axis profile falls "
                        "to this fraction (0.5: symmetric blur)")
    p.add_argument("--tip-profile", choices=TIP_PROFILES, default="response",
                   help="how the tip is read: the stage-2 response's fall to --tip-level "
                        "(hand-labelled frames mark the visible end of the echo), the echo "
                        "amplitude's (grey levels turned back by the speckle's 5.57 dB spread), "
                        "or step: the amplitude's least-squares change point (the env's default, "
                        "unbiased on rendered frames across probe settings)")
    p.add_argument("--probe-side", choices=("top", "bottom"),
                   help="where the probe is in the frames (bottom: flipped up/down; omitted: "
                        "a sector fan's narrow end, else the top)")
    p.add_argument("--bins", type=int, default=4, help="pipeline bins for --video")
    p.add_argument("--roi", help="x,y,w,h (px) of the ultrasound data in the frames "
                                 "(omitted: the scan area is found in each frame)")
    p.add_argument("--out", help="folder for overlay PNGs, results.json and results.csv")
    p.add_argument("--csv", help="also write the per-frame results to this CSV file")
    p.add_argument("--ground-truth", help="CSV with columns image, tip_x_px, tip_y_px")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.add_argument("--markdown", type=Path, default=None, metavar="PAGE",
                   help="publish the score against --ground-truth to docs/learned_localizer.md "
                        "(with --angle or without it: two entries)")
    return p


class PluginFrames:
    """A plug-in localizer (``localize(frame, pixel_mm, prior)``) behind the Gabor localizer's
    ``localize(image, angle)``, as the file loop calls it: colour frames are made grey."""

    def __init__(self, plugin: Any, pixel_mm: float) -> None:
        self.plugin = plugin
        self.pixel_mm = pixel_mm

    def localize(self, img: np.ndarray, angle: float | None) -> LocalizationResult:
        if img.ndim == 3 and img.dtype == np.uint8 and img.shape[2] in (3, 4):
            img = cv2.cvtColor(np.ascontiguousarray(img[..., :3]), cv2.COLOR_RGB2GRAY)
        return self.plugin.localize(img, self.pixel_mm, LocalizerPrior(planned_angle_deg=angle))


def _grey_u8(img: np.ndarray) -> np.ndarray:
    g = img if img.ndim == 2 else cv2.cvtColor(img[..., :3].astype(np.float32), cv2.COLOR_RGB2GRAY)
    g = np.nan_to_num(g.astype(np.float32))
    lo, hi = float(g.min()), float(g.max())
    return ((g - lo) * (255.0 / max(hi - lo, 1e-9))).astype(np.uint8)


def draw_overlay(img: np.ndarray, res: LocalizationResult, truth: np.ndarray | None) -> np.ndarray:
    """BGR overlay in the env's picture language: ROI, axis, localizer tip, true tip, legend."""
    out = cv2.cvtColor(_grey_u8(img), cv2.COLOR_GRAY2RGB)
    if res.roi_polygon_px is not None:
        dashed_polygon(out, np.asarray(res.roi_polygon_px, dtype=float), MARKS["roi"].colour)
    if res.detected and res.axis_direction is not None:
        tip = res.tip_px
        back = tip - AXIS_DRAWN_PX * res.axis_direction
        cv2.line(out, tuple(np.round(back).astype(int)), tuple(np.round(tip).astype(int)),
                 MARKS["axis"].colour, 1, cv2.LINE_AA)  # fmt: skip
    if res.detected:
        draw_mark(out, "estimate", res.tip_px)
    if truth is not None:
        draw_mark(out, "true_tip", truth)
    label = "detected" if res.detected else f"not detected: {res.reason}"
    cv2.putText(out, label[:80], (5, out.shape[0] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                (255, 255, 255), 1, cv2.LINE_AA)
    draw_legend(out, ("roi", "axis", "estimate", *(("true_tip",) if truth is not None else ())))
    return cv2.cvtColor(out, cv2.COLOR_RGB2BGR)  # PNGs are written in OpenCV's order


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Localize what the options name; returns the JSON summary.

    Raises:
        InputError: bad input, found before any frame is localized.
    """
    if not args.paths and not args.video:
        raise InputError("give image files, folders, or --video FILE")
    if args.video and not Path(args.video).exists():
        raise InputError(f"no such video: {args.video}")
    if args.bins < 1:
        raise InputError(f"--bins must be at least 1, got {args.bins}")
    files = collect_images(args.paths)
    truth = read_ground_truth(args.ground_truth) if args.ground_truth else None
    gabor = args.localizer in ("gabor", *LOCALIZER_MODES)
    if args.localizer in LOCALIZER_MODES:
        args.mode = args.localizer
    if args.video and not gabor:
        raise InputError("--video runs the Gabor localizer's bin-packed pipeline; "
                         f"--localizer {args.localizer} takes image files")
    try:
        cfg = build_section(LocalizerConfig, {"mode": args.mode, "tip_level": args.tip_level,
                                              "tip_profile": args.tip_profile,
                                              "wall_offset_mm": args.wall_offset_mm})
        roi = parse_roi(args.roi) if args.roi is not None else None
        loc = Localizer(cfg, pixel_mm=args.pixel_mm, scan_rect=roi, probe_side=args.probe_side)
        if not gabor:
            loc = PluginFrames(make_localizer(args.localizer, cfg), args.pixel_mm)
    except ValueError as exc:
        raise InputError(str(exc)) from exc
    out_dir = Path(args.out) if args.out else None
    if out_dir:
        out_dir.mkdir(parents=True, exist_ok=True)
    cv2.setNumThreads(1)
    results = []
    frames = localize_files(files, loc, args.angle, truth)
    for frame in with_progress(frames, desc="localize", total=len(files)):
        if out_dir and frame.result is not None:
            atomic_write_png(out_dir / f"{Path(frame.name).stem}_overlay.png",
                             draw_overlay(frame.image, frame.result, frame.truth_px))
        results.append(frame.row)
    summary: dict[str, Any] = {"localizer": args.localizer, "mode": args.mode,
                               "angle": args.angle, "roi": roi}
    if args.video:
        video_rows, summary["video"] = localize_video(args.video, loc, args.angle, args.bins)
        v = summary["video"]
        print(f"{v['frames']} frames in {v['frames'] / v['fps']:.2f} s through {len(v['bins'])} "
              f"bins: {v['fps']:.1f} frames/s", file=sys.stderr)
        results += video_rows
    summary["results"] = results
    if truth is not None:
        summary.update(score(results, truth))
    write_results(summary, out_dir, args.csv)
    return summary


def write_results(summary: dict[str, Any], out_dir: Path | None, csv_path: str | None) -> None:
    """``results.json`` and ``results.csv`` side by side in ``out_dir``; the CSV at ``csv_path``."""
    table = rows_csv(summary["results"])
    if out_dir:
        atomic_write(out_dir / "results.json", json_line(summary) + "\n")
        atomic_write(out_dir / "results.csv", table)
    if csv_path:
        atomic_write(csv_path, table)


def print_table(summary: dict[str, Any]) -> None:
    """One line per frame, then the score against the ground truth if there is one."""
    print(f"{'file':<28} {'det':>4} {'tip_x':>8} {'tip_y':>8} {'angle':>8} {'conf':>5} {'ms':>7} "
          f"{'err':>6}")
    for r in summary["results"]:
        tip = r["tip_px"] or [float("nan")] * 2
        ang = r["angle_deg"] if r["angle_deg"] is not None else float("nan")
        err = r.get("error_px", float("nan"))
        print(f"{r['file']:<28} {int(r['detected']):>4} {tip[0]:>8.1f} {tip[1]:>8.1f} "
              f"{ang:>8.2f} {r['confidence']:>5.2f} {r['ms']:>7.1f} {err:>6.2f}  "
              f"{r.get('reason', r.get('error', ''))}")
    if "total" in summary:
        print(f"detected {summary['detected']}/{summary['total']}; tip error px median "
              f"{summary['tip_error_px_median']}, p90 {summary['tip_error_px_p90']}")


def markdown_name(args: argparse.Namespace) -> str | None:
    """The page's data file that ``--markdown`` publishes to (None without it).

    Raises:
        InputError: no ground truth to score, or a page or localizer the page does not hold.
    """
    if args.markdown is None:
        return None
    if not args.ground_truth:
        raise InputError("--markdown publishes the score: give --ground-truth")
    name = learned_data_name("phantom", "gabor" if args.localizer in ("gabor", "fast")
                             else args.localizer, args.angle is not None)  # fmt: skip
    try:
        check_page(args.markdown, name)
    except ValueError as exc:
        raise InputError(str(exc)) from exc
    return name


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Localize and print; returns 0, or 2 on bad input (one line on stderr)."""
    args = build_parser(prog).parse_args(argv)
    try:
        data = markdown_name(args)
        summary = run(args)
    except InputError as exc:
        print(f"{prog or 'localize'}: {exc}", file=sys.stderr)
        return 2
    print_table(summary)
    if data is not None:
        scored = {k: v for k, v in summary.items() if k != "results"}
        print(f"wrote {publish(args.markdown, data, scored)}")
    if args.json:
        print(json_line(summary))
    return 0
