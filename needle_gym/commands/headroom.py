"""Which scenarios have headroom, from a test-split run of best_classical and upper_bound.

    needle-gym benchmark --scenarios all --agents best_classical,upper_bound --split test
    needle-gym headroom runs/<timestamp>            # the verdict per scenario
    needle-gym headroom runs/<timestamp> --write --markdown docs/baselines.md
    needle-gym headroom runs/<first> runs/<later>    # a scenario added later, in its own run

A scenario has headroom when best_classical's test success is at most 0.85 while upper_bound's
(the same ladder with oracle sensing) is at least 0.95. ``--write`` keeps the verdict in
``configs/benchmark/headroom.yaml`` (``--scenarios headroom`` reads it); each scenario is
measured once, so no scenario may be in two of the runs.
With ``--json`` the last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from needle_gym.benchmark.headroom import (
    headroom_path,
    headroom_verdict,
    merge_verdicts,
    write_headroom,
)
from needle_gym.commands.options import add_markdown_option, new_parser
from needle_gym.io import format_table, json_line
from needle_gym.pages import publish, stamp


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command line of ``needle-gym headroom``."""
    p = new_parser(prog, __doc__.splitlines()[0])
    p.add_argument("run_dirs", type=Path, nargs="+", metavar="RUN_DIR",
                   help="the benchmark's run folder (several: a scenario that joined the suite "
                        "later, measured in a run of its own)")  # fmt: skip
    p.add_argument("--write", action="store_true",
                   help=f"keep the verdict in {headroom_path()}")  # fmt: skip
    add_markdown_option(p, "docs/baselines.md")
    p.add_argument("--json", action="store_true", help="print one JSON object last")
    return p


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run ``needle-gym headroom`` with ``argv``; returns the exit code."""
    p = build_parser(prog)
    args = p.parse_args(argv)
    paths = [d / "results.json" for d in args.run_dirs]
    for d, path in zip(args.run_dirs, paths, strict=True):
        if not path.is_file():
            p.error(f"{path} is missing: is {d} a benchmark's run folder?")
    try:
        verdict = merge_verdicts([headroom_verdict(json.loads(path.read_text()))
                                  for path in paths])  # fmt: skip
    except (ValueError, KeyError) as exc:
        print(f"headroom: {exc}", file=sys.stderr)
        return 2
    rows = [[n, v["best_classical"], f"{v['best_classical_success']:.2f}",
             v["upper_bound"], f"{v['upper_bound_success']:.2f}", v["episodes"],
             "headroom" if v["headroom"] else ("reference" if n == "default" else "retired")]
            for n, v in verdict["scenarios"].items()]  # fmt: skip
    print(format_table(("scenario", "best_classical plays", "success", "upper_bound plays",
                        "success", "episodes", "verdict"), rows))  # fmt: skip
    print(f"{len(verdict['headroom'])} of {len(rows)} scenarios have headroom: "
          f"{', '.join(verdict['headroom']) or 'none'}")  # fmt: skip
    command = ["needle-gym", "headroom", *(argv if argv is not None else sys.argv[1:])]
    verdict["run_dirs"] = [str(d) for d in args.run_dirs]
    stamped = stamp(command)  # before either file is written
    if args.write:
        print(f"wrote {write_headroom(verdict, stamped)}")
    if args.markdown is not None:
        print(f"wrote {publish(args.markdown, 'headroom', verdict, command, stamped=stamped)}")
    if args.json:
        print(json_line(verdict))
    return 0
