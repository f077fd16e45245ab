"""Localizer accuracy and speed on seeded rendered frames: `needle-gym evaluate-localizer`.

Both modes, all five media, in plane, misaligned and needle-free frames
(:func:`needle_gym.paper.localizer_accuracy.evaluate`), and the fast mode along seeded insertions
with the previous frame's result as its prior (:func:`~needle_gym.paper.localizer_accuracy.
evaluate_prior_path`).

``--localizers fast,faithful,hough`` chooses the localizers by name (a built-in or
``module:Class``; default both Gabor modes); each one's keys are prefixed with its name
(``hough_by_medium``, ``hough_misaligned``, ``ms_per_frame_hough``), the fast mode's not.

With ``--json`` the last stdout line is one JSON object: ``by_medium`` (fast mode),
``faithful_by_medium``, ``misaligned`` (fast) and ``faithful_misaligned``, ``ms_per_frame_fast``,
``ms_per_frame_faithful`` and ``fast_speedup``; and ``prior_path``: accuracy along the
insertions, the fraction of frames whose stage 1 ran in the prior's band, and the ms per frame
with and without the prior on the same frames.

With ``--scanner-look`` the frames go through a random scanner display chain first
(:mod:`needle_gym.paper.scanner_look_accuracy`) and the JSON object holds ``scanner_look`` (fast
mode, the insertion angle given; one entry per medium, the keys of ``by_medium``),
``scanner_look_no_angle`` (no angle given) and ``scanner_look_ms_per_frame_fast``; each of the
two gains ``<localizer>.<medium>`` for every localizer of ``--localizers`` (plain frames:
``by_medium.<localizer>.<medium>`` likewise), with ``scanner_look_ms_per_frame_<localizer>``.
``--split test`` draws the cases from the test seeds (block ``--seed``). With
``--tip-sweep N``, ``tip_sweep`` holds the tip's bias over probe settings and pixel sizes
(:func:`needle_gym.paper.tip_sweep.tip_bias_sweep`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from needle_gym.commands.options import add_markdown_option, new_parser
from needle_gym.config import MEDIA
from needle_gym.io import atomic_write, json_line
from needle_gym.pages import LEARNED_PAGE, check_page, publish
from needle_gym.paper.localizer_accuracy import evaluate, evaluate_prior_path
from needle_gym.paper.scanner_look_accuracy import evaluate_scanner_look
from needle_gym.paper.tip_sweep import tip_bias_sweep
from needle_gym.seeds import SPLITS, split_seed

COLUMNS = ("detection_rate", "false_positive_rate", "tip_rmse_mm", "tip_median_mm",
           "tip_p95_mm", "angle_mae_deg")

DESCRIPTION = "Localizer accuracy and speed on seeded rendered frames."


def print_table(out: dict[str, Any]) -> None:
    """The per-group table of every localizer, the speeds, and the prior path's line."""
    names = [k[len("ms_per_frame_"):] for k in out if k.startswith("ms_per_frame_")]
    print(f"{'mode':<9} {'group':<14} {'n':>4} " + " ".join(f"{c[:12]:>12}" for c in COLUMNS))
    for mode in names:
        key = "" if mode == "fast" else f"{mode}_"
        by = out[f"{key}by_medium"]
        groups = {**{m: by[m] for m in MEDIA if m in by}, "misaligned": out[f"{key}misaligned"]}
        for name, s in groups.items():
            vals = " ".join(f"{'-' if s[c] is None else s[c]:>12}" for c in COLUMNS)
            print(f"{mode[:9]:<9} {name:<14} {s['frames']:>4} {vals}")
    speeds = ", ".join(f"{m} {out[f'ms_per_frame_{m}']}" for m in names)
    speedup = f", speedup {out['fast_speedup']}" if "fast_speedup" in out else ""
    print(f"ms/frame {speeds}{speedup} (one OpenCV thread)")
    pp = out.get("prior_path")
    if pp:
        print(f"prior path ({pp['frames']} frames in sequence): detection {pp['detection_rate']}, "
              f"tip RMS {pp['tip_rmse_mm']} mm, median {pp['tip_median_mm']} mm, angle MAE "
              f"{pp['angle_mae_deg']}, band {pp['band_rate']}; ms/frame fast with prior "
              f"{pp['ms_per_frame_fast_prior']}, without {pp['ms_per_frame_fast_no_prior']}")


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command's options."""
    p = new_parser(prog, DESCRIPTION)
    p.add_argument("--n", type=int, default=300, help="number of frames")
    p.add_argument("--seed", type=int, default=0,
                   help="root seed of the cases (with --split: a block of that split)")
    p.add_argument("--split", choices=SPLITS, default=None,
                   help="draw the cases from this seed split (test: the reported figures)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    add_markdown_option(p, "docs/reproduction.md; docs/learned_localizer.md, with "
                           "--scanner-look too")
    p.add_argument("--localizers", default="fast,faithful",
                   help="comma-separated localizer names: fast, faithful, hough, cnn or "
                        "module:Class (--scanner-look: fast always, the others beside it)")
    p.add_argument("--sequences", type=int, default=10,
                   help="insertions for the prior-path evaluation (0: skip it)")
    p.add_argument("--sequence-frames", type=int, default=10,
                   help="frames per insertion (at least 2)")
    p.add_argument("--dump", help="write every frame's result (every localizer) to this JSON file")
    p.add_argument("--scanner-look", action="store_true",
                   help="evaluate on frames through a random scanner display chain instead")
    p.add_argument("--tip-sweep", type=int, default=0, metavar="N",
                   help="also: the tip's bias over probe settings and pixel sizes, N frames each")
    return p


def print_scanner_look(out: dict[str, Any]) -> None:
    """The per-medium table of the scanner-look frames, with and without the angle."""
    print(f"{'angle':<9} {'medium':<14} {'n':>4} " + " ".join(f"{c[:12]:>12}" for c in COLUMNS))
    names = [k for k in out["scanner_look"] if k not in MEDIA] or ["fast"]
    for loc in names:
        for key, name in (("scanner_look", "given"), ("scanner_look_no_angle", "none")):
            by = out[key].get(loc, out[key])
            for medium in MEDIA:
                s = by[medium]
                vals = " ".join(f"{'-' if s[c] is None else s[c]:>12}" for c in COLUMNS)
                print(f"{loc[:6] + ' ' + name:<9} {medium:<14} {s['frames']:>4} {vals}")
    for loc in names:
        print(f"ms/frame {loc} (scanner look, angle given) "
              f"{out[f'scanner_look_ms_per_frame_{loc}']}")


def run_scanner_look(args: argparse.Namespace, records: list[dict[str, Any]] | None,
                     names: list[str], seed: int) -> dict[str, Any]:  # fmt: skip
    """The scanner-look evaluation as the command's JSON object: ``scanner_look`` (fast's, by
    medium) gains ``scanner_look.<localizer>.<medium>`` for every localizer named (fast's too),
    likewise ``scanner_look_no_angle``, and ``scanner_look_ms_per_frame_<localizer>`` (how it is
    timed: ``timing``)."""
    res = evaluate_scanner_look(args.n, seed, records, localizers=names)
    out = {"n_frames": res["n_frames"], "seed": res["seed"], "scanner_look": res["by_medium"],
           "scanner_look_no_angle": res["no_angle_by_medium"],
           "scanner_look_ms_per_frame_fast": res["ms_per_frame_fast"], "timing": res["timing"]}
    for name in names:
        if name == "fast":
            out["scanner_look"]["fast"] = dict(res["by_medium"])
            out["scanner_look_no_angle"]["fast"] = dict(res["no_angle_by_medium"])
            continue
        got = res["by_localizer"][name]
        out["scanner_look"][name] = got["by_medium"]
        out["scanner_look_no_angle"][name] = got["no_angle_by_medium"]
        out[f"scanner_look_ms_per_frame_{name}"] = got["ms_per_frame"]
    return out


def nest_by_localizer(out: dict[str, Any], names: list[str]) -> None:
    """``by_medium.<localizer>.<medium>`` for every localizer evaluated, beside fast's own
    ``by_medium.<medium>`` (kept as it was)."""
    nested = {name: dict(out[f"{'' if name == 'fast' else name + '_'}by_medium"])
              for name in names}  # fmt: skip
    out.setdefault("by_medium", {}).update(nested)


def root_seed(args: argparse.Namespace) -> int:
    """The cases' root seed: ``--seed`` itself, or with ``--split`` the first seed of that
    split's block ``--seed``."""
    return args.seed if args.split is None else split_seed(args.split, args.seed, 0)


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run the evaluation; returns the exit code."""
    p = build_parser(prog)
    args = p.parse_args(argv)
    if args.n < 1:
        p.error("--n must be at least 1")
    records: list[dict[str, Any]] | None = [] if args.dump else None
    names = [x.strip() for x in args.localizers.split(",") if x.strip()]
    try:
        seed = root_seed(args)
    except ValueError as exc:
        p.error(str(exc))
    data = None
    if args.markdown is not None:
        learned = Path(args.markdown).name == LEARNED_PAGE
        if args.scanner_look and not learned:
            p.error("--markdown with --scanner-look publishes to docs/learned_localizer.md; "
                    "docs/reproduction.md takes the plain rendered frames' evaluation")
        data = ("frames_scanner_look" if args.scanner_look else "frames_plain") if learned \
            else "localizer"  # fmt: skip
        try:
            check_page(args.markdown, data)
        except ValueError as exc:
            p.error(str(exc))
    if args.scanner_look:
        try:
            out = run_scanner_look(args, records, names, seed)
        except ValueError as exc:
            p.error(str(exc))
        if args.dump:
            atomic_write(args.dump, json.dumps(records))
        print_scanner_look(out)
        if data is not None:
            print(f"wrote {publish(args.markdown, data, out)}")
        if args.json:
            print(json_line(out))
        return 0
    try:
        out = evaluate(args.n, seed, records, localizers=names)
    except ValueError as exc:
        p.error(str(exc))
    nest_by_localizer(out, names)
    if args.tip_sweep > 0:
        out["tip_sweep"] = tip_bias_sweep(args.tip_sweep, args.seed)
    if args.sequences > 0:
        out["prior_path"] = evaluate_prior_path(args.sequences, max(2, args.sequence_frames),
                                                seed)
    if args.dump:
        atomic_write(args.dump, json.dumps(records))
    print_table(out)
    if "tip_sweep" in out:
        print_tip_sweep(out["tip_sweep"])
    if args.markdown is not None:
        print(f"wrote {publish(args.markdown, data, out)}")
    if args.json:
        print(json_line(out))
    return 0


def print_tip_sweep(sweep: dict[str, Any]) -> None:
    """Median signed tip error along the axis (mm, + past the tip) per setting and rule."""
    rules = list(next(iter(sweep.values())))
    print(f"{'setting@pixel_mm':<22} " + " ".join(f"{r:>16}" for r in rules))
    for name, by_rule in sweep.items():
        vals = [by_rule[r]["along_median_mm"] for r in rules]
        print(f"{name:<22} " + " ".join(f"{'-' if v is None else v:>16}" for v in vals))
