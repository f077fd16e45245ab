"""Target detector accuracy per medium on seeded rendered frames: `needle-gym evaluate-target`.

The lesion (tissue media) or bead (fluid media) found by
:class:`needle_gym.localization.TargetDetector` in frames with truth
(:func:`needle_gym.paper.target_accuracy.evaluate_target`), with a calibration-like prior and
without one.

With ``--json`` the last stdout line is one JSON object: ``by_medium`` (with the prior) and
``by_medium_no_prior``, each medium's detection rate (target visible and unshadowed, and
shadowed), centre error median and p95 (mm), radius error and false detections; and
``ms_per_frame``.
"""

from __future__ import annotations

import argparse
from typing import Any

from needle_gym.commands.options import new_parser
from needle_gym.io import json_line
from needle_gym.paper.target_accuracy import evaluate_target

COLUMNS = ("frames_visible", "detection_rate", "detection_rate_shadowed", "centre_median_mm",
           "centre_p95_mm", "false_detections")

DESCRIPTION = "Target detector accuracy per medium on seeded rendered frames."


def print_table(out: dict[str, Any]) -> None:
    """One line per medium, with and without the prior."""
    print(f"{'prior':<9} {'medium':<14} " + " ".join(f"{c[:14]:>14}" for c in COLUMNS))
    for key, name in (("by_medium", "yes"), ("by_medium_no_prior", "no")):
        for medium, s in out[key].items():
            vals = " ".join(f"{'-' if s[c] is None else s[c]:>14}" for c in COLUMNS)
            print(f"{name:<9} {medium:<14} {vals}")
    print(f"ms/frame {out['ms_per_frame']} (prior error std {out['prior_std_mm']} mm)")


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command's options."""
    p = new_parser(prog, DESCRIPTION)
    p.add_argument("--n", type=int, default=500, help="number of frames (100 per medium)")
    p.add_argument("--seed", type=int, default=0, help="root seed of the cases")
    p.add_argument("--prior-std-mm", type=float, default=1.0,
                   help="error of the prior per axis (mm), as a calibration's")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    return p


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run the evaluation; returns the exit code."""
    p = build_parser(prog)
    args = p.parse_args(argv)
    if args.n < 1:
        p.error("--n must be at least 1")
    if not args.prior_std_mm >= 0:
        p.error("--prior-std-mm must be >= 0")
    out = evaluate_target(args.n, args.seed, args.prior_std_mm)
    print_table(out)
    if args.json:
        print(json_line(out))
    return 0
