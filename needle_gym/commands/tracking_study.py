"""The paper's tracking simulation: tune the Kalman Q and R on simulated PD insertions.

    needle-gym tracking-study [--runs 50] [--medium gelatin] [--json]

See :mod:`needle_gym.evaluation.tracking` for the study. Writes ``runs/<timestamp>/``:
tracking_grid.png (RMS over the grid), tracker_tuned.yaml (the best Q and R) and study.json.
With ``--json`` the last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import json

import yaml

from needle_gym.commands.options import add_output_options, new_parser
from needle_gym.config import MEDIA
from needle_gym.io import atomic_write, format_table, json_line, new_run_dir


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command line of ``needle-gym tracking-study``."""
    p = new_parser(prog, __doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=50, help="recorded insert-retract episodes")
    p.add_argument("--medium", choices=MEDIA, default="gelatin", help="the medium preset")
    p.add_argument("--seed", type=int, default=0, help="seed of the first run")
    add_output_options(p)
    return p


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run ``needle-gym tracking-study`` with ``argv``; returns the exit code."""
    p = build_parser(prog)
    args = p.parse_args(argv)
    if args.runs < 1:
        p.error("--runs must be at least 1")
    from needle_gym.evaluation.plots import plot_tracking_grid
    from needle_gym.evaluation.tracking import tracking_study, tuned_tracker

    result = tracking_study(args.medium, args.runs, args.seed)
    out = new_run_dir(args.out)
    plot_tracking_grid(result, out / "tracking_grid.png")
    atomic_write(out / "tracker_tuned.yaml", yaml.safe_dump(tuned_tracker(result)))
    atomic_write(out / "study.json", json.dumps(result, indent=1))
    rows = [(k, result[k]) for k in result if not k.startswith("grid")]
    print(format_table(("figure", "value"), rows))
    print("paper: Kalman RMS between 0.25 and 0.84 mm over 50 runs, 11,100 frames")
    print(f"wrote {out}/ (tracking_grid.png, tracker_tuned.yaml, study.json)")
    if args.json:
        print(json_line({**result, "run_dir": str(out)}))
    return 0
