"""The paper's tracking simulation: tune the Kalman Q and R on simulated PD insertions.

    needle-gym tracking-study [--protocol paper] [--sensing oracle] [--runs 50] [--json]

``--protocol paper`` (the default; :mod:`needle_gym.paper.protocol`): the paper's
50 runs of 111 PD frames in and 111 out at dt 50 ms, the tip measured through a noise model
(``--sensing oracle``: Gaussian, ``--noise-mm`` 2D RMS, the bench's 1.17 mm; misaligned frames
``--misalignment drop|jump|none``) or by the image localizer (``--sensing image``); Q and R
tuned by an optimizer, RMS held out. Writes ``runs/<timestamp>/``: rms_surface.png (RMS around
the optimum), tip_error.png (the paper's Fig. 4), tracker_tuned.yaml (each model's Q and R)
and study.json. ``--protocol grid``: the older study, the env's own insert-retract episodes
replayed over a fixed Q/R grid (tracking_grid.png). With ``--json`` the last stdout line is
one JSON object.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import yaml

from needle_gym.commands.options import add_markdown_option, add_output_options, new_parser
from needle_gym.config import MEDIA, LocalizerConfig
from needle_gym.config_fields import build_section
from needle_gym.io import atomic_write, format_table, json_line, new_run_dir
from needle_gym.localization.plugins import make_localizer
from needle_gym.pages import LEARNED_PAGE, check_page, learned_data_name, publish
from needle_gym.paper.figures import plot_rms_surface, plot_tip_error_runs, plot_tracking_grid
from needle_gym.paper.kalman_study import paper_tracking_study, tuned_trackers
from needle_gym.paper.protocol import (
    BENCH_TIP_RMS_MM,
    MISALIGNMENT,
    SENSING,
    SHORT_NEEDLE_MM,
    TipNoise,
)
from needle_gym.paper.tracking_grid import tracking_study, tuned_tracker
from needle_gym.seeds import SPLITS, check_split, split_seed

PROTOCOLS = ("paper", "grid")
SHOWN = ("frames", "runs", "run_rmse_min_mm", "run_rmse_max_mm", "rmse_mm", "best_q", "best_r",
         "optimum_inside_range", "rmse_mm_detected", "raw_measurement_rmse_mm_all_frames",
         "raw_measurement_rmse_mm_detected")  # fmt: skip


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command line of ``needle-gym tracking-study``."""

    p = new_parser(prog, __doc__.splitlines()[0])
    p.add_argument("--protocol", choices=PROTOCOLS, default="paper",
                   help="paper: 222-frame runs, tuned Q/R; grid: env episodes, a Q/R grid")
    p.add_argument("--sensing", choices=SENSING, default="oracle",
                   help="paper: the tip noise model (oracle) or the image localizer")
    p.add_argument("--localizer", default="gabor",
                   help="paper, --sensing image: the image localizer (gabor, fast, faithful, "
                        "hough, cnn or module:Class)")
    p.add_argument("--localizer-set", action="append", default=[], metavar="KEY=VALUE",
                   help="paper, --sensing image: a localizer config value (repeatable), e.g. "
                        "entry_min_length_mm=2")
    p.add_argument("--noise-mm", type=float, default=BENCH_TIP_RMS_MM,
                   help="oracle: 2D RMS of the Gaussian tip noise (the bench's 1.17 mm)")
    p.add_argument("--misalignment", choices=MISALIGNMENT, default="drop",
                   help="oracle: what a misaligned frame measures")
    p.add_argument("--runs", type=int, default=50, help="recorded runs")
    p.add_argument("--medium", choices=MEDIA, default="gelatin", help="the medium preset")
    p.add_argument("--split", choices=SPLITS, default="train",
                   help="paper: the seed split of the runs (train: the study fits Q and R; "
                        "tune for development; test is refused)")
    p.add_argument("--seed", type=int, default=0,
                   help="paper: the block of the split (run k resets with its seed k); grid: "
                        "the first run's seed")
    add_output_options(p)
    add_markdown_option(p, "docs/reproduction.md; docs/learned_localizer.md: the detection "
                           "by shaft length")
    return p


def _grid(args: argparse.Namespace, out: Path) -> dict[str, Any]:

    result = tracking_study(args.medium, args.runs, args.seed)
    plot_tracking_grid(result, out / "tracking_grid.png")
    atomic_write(out / "tracker_tuned.yaml", yaml.safe_dump(tuned_tracker(result)))
    atomic_write(out / "study.json", json.dumps(result, indent=1))
    print(format_table(("figure", "value"), [(k, v) for k, v in result.items()
                                             if not k.startswith("grid")]))  # fmt: skip
    print(f"wrote {out}/ (tracking_grid.png, tracker_tuned.yaml, study.json)")
    return result


def _model_rows(summary: dict[str, Any]) -> list[tuple[Any, ...]]:
    return [(m, f"{r['best_q']:.4g} ({r['q_name']})", f"{r['best_r']:.3g}", r["rmse_mm"],
             f"{r['run_rmse_min_mm']:.3f}-{r['run_rmse_max_mm']:.3f}", r["rmse_mm_detected"],
             r["optimum_inside_range"]) for m, r in summary["models"].items()]  # fmt: skip


def _paper(args: argparse.Namespace, out: Path) -> dict[str, Any]:

    noise = TipNoise(args.noise_mm, args.misalignment)
    first = split_seed(args.split, args.seed, 0)  # train block 0: seeds 0, 1, ...
    study = paper_tracking_study(args.medium, args.runs, first, args.sensing, noise,
                                 localizer=args.localizer,
                                 localizer_settings=args.localizer_settings)  # fmt: skip
    s = {**study.summary, "split": args.split, "first_seed": first}
    plot_rms_surface(study.surface, (s["best_q"], s["best_r"]), out / "rms_surface.png")
    plot_tip_error_runs(study.series, out / "tip_error.png")
    atomic_write(out / "tracker_tuned.yaml", yaml.safe_dump(tuned_trackers(s)))
    atomic_write(out / "study.json", json.dumps({**s, "rms_surface": study.surface}, indent=1))
    print(format_table(("figure", "value"), [(k, s[k]) for k in SHOWN if k in s]
                       + [(k, v) for k, v in s.items() if k.startswith("raw_localizer")]))
    print(format_table(("model", "Q", "R (mm)", "RMS (mm)", "runs (mm)", "detected (mm)",
                        "inside"), _model_rows(s)))  # fmt: skip
    if "detection_by_visible_length" in s:
        det = s["detection_by_visible_length"]
        print(format_table(("visible shaft (mm)", "frames", "detected", "insertion",
                            "retraction"), [(_band(b["band_mm"]), b["frames"],
                                             _rate(b), _rate(b["insertion"]),
                                             _rate(b["retraction"])) for b in det["bands"]]))
        print(f"frames showing >= {SHORT_NEEDLE_MM:g} mm of shaft: detected "
              f"{_rate(det[f'at_least_{SHORT_NEEDLE_MM:g}mm'])}")  # fmt: skip
    print("paper: Kalman RMS between 0.25 and 0.84 mm over 50 runs, 11,100 frames")
    print(f"wrote {out}/ (rms_surface.png, tip_error.png, tracker_tuned.yaml, study.json)")
    return s


def localizer_settings(pairs: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings as localizer config values, each checked by the config.

    Raises:
        ValueError: no ``=``, an unknown key or a value out of its range (the config's message).
    """
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--localizer-set {pair!r}: expected KEY=VALUE")
        out[key] = yaml.safe_load(value)
    if out:
        build_section(LocalizerConfig, out)  # unknown keys and bad values are said here
    return out


def _band(band: list[float | None]) -> str:
    lo, hi = band
    return f">= {lo:g}" if hi is None else f"{lo:g}-{hi:g}"


def _rate(row: dict[str, Any]) -> str:
    r = row["detection_rate"]
    return "-" if r is None else f"{r:.2f} ({row['detected']}/{row['frames']})"


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run ``needle-gym tracking-study`` with ``argv``; returns the exit code."""
    p = build_parser(prog)
    args = p.parse_args(argv)
    if args.runs < 1:
        p.error("--runs must be at least 1")
    if not args.noise_mm >= 0:
        p.error("--noise-mm must be at least 0")
    import cv2

    cv2.setNumThreads(1)
    try:
        args.localizer_settings = localizer_settings(args.localizer_set)
    except ValueError as exc:
        p.error(str(exc))
    if args.localizer_settings and (args.protocol != "paper" or args.sensing != "image"):
        p.error("--localizer-set sets the image localizer: --protocol paper --sensing image")
    if args.localizer != "gabor":
        if args.protocol != "paper" or args.sensing != "image":
            p.error("--localizer chooses the image localizer: --protocol paper --sensing image")
        try:
            make_localizer(args.localizer)  # a bad name or missing weights: said here
        except (ValueError, ImportError) as exc:
            p.error(str(exc))
    try:
        check_split(args.split, ("train", "tune"), "the tracking study (it fits Q and R)")
    except ValueError as exc:
        p.error(str(exc))
    if args.markdown is not None and args.protocol != "paper":
        p.error("--markdown publishes the paper's protocol (--protocol paper)")
    data = None
    if args.markdown is not None:
        data = f"tracking_{args.sensing}"
        if Path(args.markdown).name == LEARNED_PAGE:
            entry = args.localizer == "gabor" and list(args.localizer_settings) == [
                "entry_min_length_mm"]  # fmt: skip
            if args.localizer_settings and not entry:
                p.error("--markdown docs/learned_localizer.md publishes a localizer's defaults "
                        "or the Gabor localizer with only --localizer-set entry_min_length_mm")
            data = learned_data_name("short", args.localizer, entry=entry)
        try:
            check_page(args.markdown, data)
        except ValueError as exc:
            p.error(str(exc))
    out = new_run_dir(args.out)
    result = (_paper if args.protocol == "paper" else _grid)(args, out)
    if args.markdown is not None:
        print(f"wrote {publish(args.markdown, data, result)}")
    if args.json:
        print(json_line({**result, "run_dir": str(out)}))
    return 0
