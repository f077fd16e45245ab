"""The B-mode renderer against its physics, and a gallery: `needle-gym validate-ultrasound`.

    needle-gym validate-ultrasound [--json] [--gallery out.png] [--frames N]
                                   [--markdown docs/validation.md]

Prints a table of :func:`needle_gym.validation.ultrasound.run_checks`; with ``--json`` the last
stdout line is one JSON object with its results. ``ms_per_frame`` is the environment's case: a
tissue stepped at 5 mm/s moves the scatterers inside its mesh (about 20 %), which are
interpolated and passed with the ``movable`` mask as the env's episode does; the table adds
notes (not JSON keys) with the time when all positions are passed and the moved ones found, and
when every scatterer moves. ``--gallery`` writes the five media x (in plane, partly out of
plane, misaligned).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from needle_gym.commands.options import add_markdown_option, new_parser
from needle_gym.io import atomic_write_png, json_line
from needle_gym.pages import publish
from needle_gym.validation.ultrasound import gallery, run_checks

DESCRIPTION = "Validate the B-mode renderer against its physics, and draw a gallery of the media."


def table(res: dict[str, Any], notes: dict[str, float]) -> str:
    """The checks, one per line, then the timing notes."""
    lines = [f"{'check':28s} value"]
    for k, v in res.items():
        if isinstance(v, dict):
            v = ", ".join(f"{a}={b:.2f}" for a, b in v.items())
        elif isinstance(v, list):
            v = " ".join(f"{o:.2f}:{c:.2f}" for o, c in v)
        elif isinstance(v, float):
            v = f"{v:.4f}"
        lines.append(f"{k:28s} {v}")
    lines.append("ms_per_frame*: the env's loop, render(rest_in + W_in @ u, sim.shaft(), "
                 "movable=inside) of a tissue stepped at 5 mm/s (the ~20 % of the scatterers "
                 "inside the mesh move), their interpolation included")
    lines += [f"  note: {k}: {v:.3f}" for k, v in notes.items()]
    return "\n".join(lines)


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command's options."""
    ap = new_parser(prog, DESCRIPTION)
    ap.add_argument("--json", action="store_true", help="print one JSON object last")
    ap.add_argument("--gallery", type=Path, help="write the media x cases gallery PNG here")
    ap.add_argument("--frames", type=int, default=200, help="frames timed per measurement")
    add_markdown_option(ap, "docs/validation.md")
    return ap


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run the checks, print them, write the gallery if asked; returns 0."""
    ap = build_parser(prog)
    args = ap.parse_args(argv)
    if args.frames < 1:
        ap.error("--frames must be >= 1")
    res, notes = run_checks(args.frames)
    print(table(res, notes))
    if args.gallery:
        atomic_write_png(args.gallery, gallery())
        print(f"gallery written to {args.gallery}")
    if args.markdown is not None:
        print(f"wrote {publish(args.markdown, 'validate_ultrasound', res)}")
    if args.json:
        print(json_line(res))
    return 0
