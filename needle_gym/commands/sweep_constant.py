"""How often a blind constant action succeeds, by action and medium.

    needle-gym sweep-constant [--constants 0.1 0.2 ... 1.0] [--episodes 20] [--workers 2] [--json]

A benchmark whose task a constant action solves cannot rank controllers; this is the check.
The episodes are the benchmark's (the same seeds) for every constant. With ``--json`` the last
stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import os

from needle_gym.benchmark.sweeps import DEFAULT_CONSTANTS, constant_action_sweep
from needle_gym.commands.options import add_split_options, check_split_options, new_parser
from needle_gym.config import CONTROL_MODES, MEDIA
from needle_gym.io import format_table, json_line


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command line of ``needle-gym sweep-constant``."""

    p = new_parser(prog, __doc__.splitlines()[0])
    p.add_argument("--constants", type=float, nargs="+", default=list(DEFAULT_CONSTANTS),
                   help="the constant actions, each in [-1, 1]")  # fmt: skip
    p.add_argument("--episodes", type=int, default=20, help="episodes per constant and medium")
    p.add_argument("--media", nargs="+", choices=MEDIA, default=list(MEDIA), help="media to run")
    p.add_argument("--control-mode", choices=CONTROL_MODES, default="velocity",
                   help="what the action commands")  # fmt: skip
    add_split_options(p)
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                   help="worker processes")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON object last")
    return p


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run ``needle-gym sweep-constant`` with ``argv``; returns the exit code."""
    p = build_parser(prog)
    args = p.parse_args(argv)
    if args.episodes < 1 or args.workers < 1:
        p.error("--episodes and --workers must be at least 1")
    if any(not -1.0 <= c <= 1.0 for c in args.constants):
        p.error("--constants must lie in [-1, 1]")
    check_split_options(p, args)

    result = constant_action_sweep(
        args.constants, args.media, args.episodes,
        seed=args.seed, control_mode=args.control_mode, workers=args.workers, split=args.split,
    )  # fmt: skip
    columns = [*args.media, "overall"]
    rows = [[c, *(row[m] for m in columns)] for c, row in result["success_rate"].items()]
    print(format_table(("constant", *columns), rows))
    print(f"success rate of a constant action, {args.episodes} episodes per cell; "
          f"best overall: {result['max_success_rate']:.3f}")  # fmt: skip
    if args.json:
        print(json_line(result))
    return 0
