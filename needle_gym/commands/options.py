"""What the subcommands' command lines share: the parser, the run folder and the JSON line."""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from needle_gym.benchmark.backends import EPISODE_TIMEOUT_S
from needle_gym.seeds import BLOCK, SPLITS, blocks


def new_parser(prog: str | None, description: str) -> argparse.ArgumentParser:
    """An argument parser whose ``--help`` shows every option's default.

    Args:
        prog: The program name in usage lines (``needle-gym NAME``), or None for argv[0].
        description: One line for ``--help``.
    """
    return argparse.ArgumentParser(
        prog=prog, description=description, formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )


def add_output_options(p: argparse.ArgumentParser) -> None:
    """``--out`` (the parent of the run folder) and ``--json`` (one JSON object last)."""
    p.add_argument("--out", default="runs", help="parent folder of the run folder")
    p.add_argument("--json", action="store_true", help="print one JSON object last")


def add_split_options(p: argparse.ArgumentParser) -> None:
    """``--split`` (the seed stream, ``tune`` unless the run is the reported one) and ``--seed``
    (the block of seeds within it)."""
    p.add_argument("--split", choices=SPLITS, default="tune",
                   help="the seed stream: tune (screens, tuning, development), test (the "
                        "reported benchmark only; recorded in the results) or train")  # fmt: skip
    p.add_argument("--seed", type=int, default=0,
                   help=f"the block of {BLOCK:,} episode seeds within the split "
                        f"(0..{blocks('tune') - 1})")  # fmt: skip


def check_split_options(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Exit with the parser's error when ``--seed`` is no block of ``--split``."""
    if not 0 <= args.seed < blocks(args.split):
        p.error(f"--seed must be in 0..{blocks(args.split) - 1} (a block of the "
                f"{args.split} split)")


def add_timeout_option(p: argparse.ArgumentParser) -> None:
    """``--episode-timeout-s``: when an episode counts as stuck."""
    p.add_argument("--episode-timeout-s", type=float, default=EPISODE_TIMEOUT_S,
                   help="an episode still running after this many wall-clock seconds is "
                        "recorded as timed out and its worker replaced (processes, ray)")


def add_markdown_option(p: argparse.ArgumentParser, page: str) -> None:
    """``--markdown PAGE``: publish the result to a docs page (:func:`needle_gym.pages.publish`)."""
    p.add_argument("--markdown", type=Path, default=None, metavar="PAGE",
                   help=f"publish the result to this docs page ({page}): its data file under "
                        "docs/data/, stamped, then the page rebuilt")  # fmt: skip


def command_line(name: str, options: Mapping[str, Any]) -> list[str]:
    """``needle-gym NAME --opt value ...`` from a run's saved options (None left out)."""
    return ["needle-gym", name, *(f"--{k.replace('_', '-')} {v}" for k, v in options.items()
                                  if v is not None)]  # fmt: skip


def restore_options(args: argparse.Namespace, names: Sequence[str], what: str) -> None:
    """With ``--resume DIR``: set ``names`` on ``args`` from DIR/command.json, the options the
    stopped ``what`` (a sweep, a benchmark) ran with (ValueError if the folder has none)."""
    saved = Path(args.resume) / "command.json"
    if not saved.is_file():
        raise ValueError(f"--resume {args.resume}: no command.json there (not a {what}'s run "
                         "folder, or one from before --resume existed)")  # fmt: skip
    options = json.loads(saved.read_text())
    for name in names:
        setattr(args, name, options.get(name, getattr(args, name)))
