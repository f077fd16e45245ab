"""The tissue FEM and the needle model against analytic solutions: `needle-gym validate-physics`.

Prints a table of each check against its limit (:data:`needle_gym.validation.coupled.LIMITS`);
with ``--json`` the last stdout line is one JSON object with those keys (plain floats and a
bool). The exit code is 1 when a check fails. The work is
:func:`needle_gym.validation.coupled.run_checks`.

    needle-gym validate-physics --json --stability-steps 2000
    needle-gym validate-physics --markdown docs/validation.md   # publish the figures there
"""

from __future__ import annotations

import argparse

import cv2

from needle_gym.commands.options import add_markdown_option, new_parser
from needle_gym.io import format_table, json_line
from needle_gym.pages import publish
from needle_gym.validation.coupled import LIMITS, run_checks, verdict

DESCRIPTION = "Validate the tissue FEM and the needle model against analytic solutions."


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command's options."""
    parser = new_parser(prog, DESCRIPTION)
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument("--stability-steps", type=int, default=10_000,
                        help="steps per case of the coupled stability check")
    add_markdown_option(parser, "docs/validation.md")
    return parser


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run the checks and print them; returns 0, or 1 when a check fails."""
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    if args.stability_steps < 1:
        parser.error("--stability-steps must be >= 1")
    cv2.setNumThreads(1)  # the step timings are single-thread figures
    results = run_checks(args.stability_steps)
    rows = [
        (k, v, "" if LIMITS[k][1] is None else f"{LIMITS[k][0]} {LIMITS[k][1]}", verdict(k, v))
        for k, v in results.items()
    ]
    print(format_table(("check", "value", "limit", "result"), rows))
    if args.markdown is not None:
        print(f"wrote {publish(args.markdown, 'validate_physics', results)}")
    if args.json:
        print(json_line(results))
    return 0 if all(r[3] != "FAIL" for r in rows) else 1
