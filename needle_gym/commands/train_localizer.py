"""Train the CNN needle localizer on rendered frames: `needle-gym train-localizer`.

    needle-gym train-localizer [--config configs/localizer/cnn.yaml] [--json]
    needle-gym train-localizer --frames 64 --val-frames 16 --epochs 1 --weights /tmp/cnn.pt

Renders the config's training frames (the ``train`` seed split) and validation frames
(``tune``), trains, and writes the weights and their metadata into the package
(``needle_gym/localization/weights/cnn.pt`` and ``cnn.json``; ``--weights`` elsewhere, the
metadata beside it), atomically; ``runs/<timestamp>/`` gets the training curve
(training_curve.png), history.json and summary.json. Progress goes to stderr. With ``--json``
the last stdout line is one JSON object: ``wall_s``, ``frames``, ``final_val_tip_median_mm``,
``final_val_detection_rate``, the false-positive rate, angle error, losses, parameters and the
weights' size. ``--split`` other than ``train`` is refused.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from needle_gym.commands.options import add_output_options, new_parser
from needle_gym.io import format_table, json_line, new_run_dir, write_json
from needle_gym.localization.cnn import WEIGHTS_FILE
from needle_gym.localization.cnn_train import load_train_config, train
from needle_gym.seeds import SPLITS

BUDGET_OPTIONS = ("frames", "val_frames", "epochs", "batch", "workers", "threads")


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command line of ``needle-gym train-localizer``."""
    p = new_parser(prog, __doc__.splitlines()[0])
    p.add_argument("--config", default=None,
                   help="training config (default: the shipped configs/localizer/cnn.yaml)")
    p.add_argument("--split", choices=SPLITS, default="train",
                   help="the seed split of the training frames (only train is accepted)")
    for name in BUDGET_OPTIONS:
        p.add_argument(f"--{name.replace('_', '-')}", type=int, default=None,
                       help=f"override the config's budget.{name}")
    p.add_argument("--weights", type=Path, default=WEIGHTS_FILE,
                   help="where the weights go (the metadata beside them, .json)")
    add_output_options(p)
    return p


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run ``needle-gym train-localizer`` with ``argv``; returns the exit code."""
    p = build_parser(prog)
    args = p.parse_args(argv)
    budget = {k: getattr(args, k) for k in BUDGET_OPTIONS}
    for key, value in budget.items():
        if value is not None and value < (0 if key == "val_frames" else 1):
            p.error(f"--{key.replace('_', '-')} must be at least 1")
    try:
        cfg = load_train_config(args.config, **budget)
        if args.split != "train":
            raise ValueError(f"--split {args.split}: training runs on the train split "
                             "(tune validates; test is for the reported evaluation only)")
    except ValueError as exc:
        p.error(str(exc))
    out = new_run_dir(args.out)
    summary = train(cfg, out, weights=args.weights, meta_path=args.weights.with_suffix(".json"))
    write_json(out / "summary.json", summary)
    print(format_table(("figure", "value"), list(summary.items())))
    print(f"wrote {args.weights} and its metadata; {out}/ (training_curve.png, history.json)")
    if args.json:
        print(json_line(summary))
    return 0
