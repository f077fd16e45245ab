"""What the subcommands' command lines share: the parser, the run folder and the JSON line."""

from __future__ import annotations

import argparse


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
